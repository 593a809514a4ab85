"""A Gymnasium vector loop: 8 arenas of AAC in one batched engine, the whole swarm as one agent.

`gymnasium.make_vec` uses the native vector env (`vector_entry_point`), not 8 copies of the env.
Autoreset is NEXT_STEP: after the step that truncates, the next step starts new runs and ignores
its actions. Run:

    python examples/gymnasium_make_vec.py           # 8 arenas, 60 s runs
    python examples/gymnasium_make_vec.py 16 180
"""

from __future__ import annotations

import sys

import gymnasium as gym
import numpy as np

import swarm_envs  # noqa: F401  (registers the swarm_envs/... ids)


def walkers(obs: np.ndarray) -> np.ndarray:
    """Actions (..., N, 2) for observations (..., N, 22): go straight, avoid, stop on black floor."""
    left = obs[..., 0] + obs[..., 1]
    right = obs[..., 6] + obs[..., 7]
    turn = np.maximum(left, right) > 0.2
    spin = np.where((left > right)[..., None], [1.0, -1.0], [-1.0, 1.0])
    actions = np.where(turn[..., None], spin, 1.0)
    actions[obs[..., 17] == 0.0] = 0.0  # on black: stay
    return actions.astype(np.float32)


def main(num_envs: int = 8, duration: float = 60.0) -> np.ndarray:
    envs = gym.make_vec("swarm_envs/AAC-v0", num_envs=num_envs, duration=duration)
    print(envs, "autoreset:", envs.metadata["autoreset_mode"])
    obs, info = envs.reset(seed=0)
    returns = np.zeros(num_envs)
    while True:
        obs, rewards, terminated, truncated, info = envs.step(walkers(obs))
        returns += rewards
        if truncated.all():  # every arena shares the duration: they all end on this step
            break
    print(f"F per arena: {np.array2string(info['F'], precision=0)}  (mean {info['F'].mean():.1f})")
    obs, rewards, terminated, truncated, info = envs.step(walkers(obs))  # NEXT_STEP: new runs start
    assert not truncated.any() and (rewards == 0).all()
    envs.close()
    return returns


if __name__ == "__main__":
    args = sys.argv[1:]
    main(int(args[0]) if args else 8, float(args[1]) if len(args) > 1 else 60.0)
