"""Render a run to a video: MP4 or GIF, by the output path's suffix.

python examples/render_video.py                       # ./out/aac.mp4, 30 s of AAC
python examples/render_video.py /tmp/sac.gif --mission sac --duration 20
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np

import swarm_envs  # noqa: F401  (registers the swarm_envs/... ids)
from swarm_envs.render import write_png, write_video


def walkers(obs: np.ndarray) -> np.ndarray:
    """Actions (N, 2): go straight, spin away from obstacles ahead, stop on black floor."""
    left = obs[:, 0] + obs[:, 1]
    right = obs[:, 6] + obs[:, 7]
    spin = np.where((left > right)[:, None], [1.0, -1.0], [-1.0, 1.0])
    actions = np.where((np.maximum(left, right) > 0.2)[:, None], spin, 1.0)
    actions[obs[:, 17] == 0.0] = 0.0
    return actions.astype(np.float32)


def main(argv: list[str] | None = None) -> Path:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("path", nargs="?", help="output .mp4 or .gif (default: ./out/<mission>.mp4)")
    parser.add_argument("--mission", default="aac", help="shipped mission name or a mission .toml path")
    parser.add_argument("--duration", type=float, default=30.0, help="seconds of simulated time")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    ids = {"homing": "Homing", "aac": "AAC", "sac": "SAC", "cfa": "CFA"}
    kwargs = {"duration": args.duration, "render_mode": "rgb_array"}
    if args.mission.lower() in ids:
        env = gym.make(f"swarm_envs/{ids[args.mission.lower()]}-v0", **kwargs)
    else:
        env = gym.make("swarm_envs/AAC-v0", mission_file=args.mission, **kwargs)
    path = Path(args.path or f"out/{Path(args.mission).stem}.mp4")

    obs, info = env.reset(seed=args.seed)
    frames = [env.render()]
    truncated = False
    while not truncated:
        obs, reward, terminated, truncated, info = env.step(walkers(obs))
        frames.append(env.render())
    write_video(frames, path)
    write_png(frames[-1], path.with_suffix(".png"))
    print(f"wrote {path} ({len(frames)} frames) and {path.with_suffix('.png')}; F = {info['F']:.1f}")
    env.close()
    return path


if __name__ == "__main__":
    main()
