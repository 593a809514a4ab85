"""A PettingZoo loop: every e-puck runs a hand-written policy, one agent per robot.

The policy walks straight, turns away from what its front proximity sensors see, and stops on black
floor, so in AAC the swarm gathers on the black disc. Run:

    python examples/pettingzoo_loop.py            # AAC, 60 s
    python examples/pettingzoo_loop.py sac 180    # any mission, any duration (seconds)
"""

from __future__ import annotations

import sys

import numpy as np

import swarm_envs


def walker(obs: np.ndarray) -> np.ndarray:
    """One robot's action (left, right) in [-1, 1] from its 22 readings (layout: swarm_envs.observation)."""
    proximity, ground = obs[0:8], obs[17]
    if ground == 0.0:  # the ground window says black: stay
        return np.zeros(2, np.float32)
    left = proximity[0] + proximity[1]  # sensors at 17 and 50 degrees (counter-clockwise from ahead)
    right = proximity[6] + proximity[7]  # sensors at 310 and 343 degrees
    if max(left, right) > 0.2:  # something ahead: spin away from the nearer side
        return np.array([1.0, -1.0] if left > right else [-1.0, 1.0], np.float32)
    return np.ones(2, np.float32)


def main(mission: str = "aac", duration: float = 60.0) -> float:
    env = swarm_envs.parallel_env(mission, duration=duration)
    observations, infos = env.reset(seed=42)
    total = 0.0
    while env.agents:
        actions = {agent: walker(observations[agent]) for agent in env.agents}
        observations, rewards, terminations, truncations, infos = env.step(actions)
        total += rewards["epuck_0"]  # every robot gets the swarm's reward
    F = infos["epuck_0"]["F"]
    print(f"{env.metadata['name']}: {env.mission.steps} steps, return {total:.0f}, F = {F:.1f}")
    env.close()
    return F


if __name__ == "__main__":
    args = sys.argv[1:]
    main(args[0] if args else "aac", float(args[1]) if len(args) > 1 else 60.0)
