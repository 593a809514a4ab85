"""PPO training throughput next to the engine's raw speed, measured in the same process.

For each mission and number of arenas B (B x 20 robots per env step), one process on one core
(torch limited to one thread) measures, in robot-steps per second:

- engine: ``Engine.step`` with uniform random actions (no reward, no learner);
- vec env: the SB3 adapter (``designers.ppo.SwarmSB3VecEnv``) with the design's reward (the
  mission's F, shaped for Homing and CFA) and random actions;
- PPO: ``PPO.learn`` with ``PPOConfig``'s defaults (n_steps 128, minibatches of 2048, 5 epochs,
  [64, 64] tanh networks, gSDE exploration, reward normalisation), rollouts and updates included; ``collect`` is the
  share of that time spent collecting rollouts (policy inference + stepping), the rest is updates.

    python benchmarks/ppo.py             # homing, aac, cfa at B = 8 and 32 (about 2 minutes)
    python benchmarks/ppo.py --quick     # fewer steps, for a smoke test
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np

ROWS = [(m, b) for m in ("homing", "aac", "cfa") for b in (8, 32)]


def measure(mission_name: str, n_arenas: int, rollouts: int, engine_steps: int) -> dict:
    import torch
    from stable_baselines3.common.callbacks import BaseCallback

    from designers.base import MissionObjective
    from designers.ppo import PPOConfig, SwarmSB3VecEnv, new_model, objective_reward
    from swarm_envs.engine import Engine
    from swarm_envs.mission import load_mission
    from swarm_envs.vector import SwarmVecEnv

    torch.set_num_threads(1)
    mission = load_mission(mission_name)
    N = mission.swarm_size
    rng = np.random.default_rng(0)

    # engine alone, random actions
    engine = Engine(mission, n_arenas)
    engine.reset(list(range(n_arenas)))
    actions = rng.uniform(-1, 1, (engine_steps + 5, n_arenas, N, 2))
    for a in actions[:5]:
        engine.step(a)
    t0 = time.perf_counter()
    for a in actions[5:]:
        engine.step(a)
    engine_rate = engine_steps * n_arenas * N / (time.perf_counter() - t0)

    # the SB3 adapter with the design's reward, random actions
    cfg = PPOConfig(n_arenas=n_arenas)
    reward = objective_reward(MissionObjective(), coverage_grid=cfg.coverage_grid, credit=cfg.credit)
    env = SwarmSB3VecEnv(SwarmVecEnv(mission, n_arenas, reward_fn=reward, seed=0))
    env.reset()
    flat = actions.reshape(len(actions), n_arenas * N, 2)
    t0 = time.perf_counter()
    for a in flat[5:]:
        env.step(a)
    vec_rate = engine_steps * n_arenas * N / (time.perf_counter() - t0)

    # PPO: rollouts + updates
    class Timer(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.collect = 0.0

        def _on_rollout_start(self) -> None:
            self._t = time.perf_counter()

        def _on_rollout_end(self) -> None:
            self.collect += time.perf_counter() - self._t

        def _on_step(self) -> bool:
            return True

    model = new_model(env, cfg, seed=0)  # the design's own PPO
    model.learn(cfg.rollout_size(N))  # warm-up: one rollout and update
    timer = Timer()
    t0 = time.perf_counter()
    model.learn(rollouts * cfg.rollout_size(N), callback=timer, reset_num_timesteps=False)
    wall = time.perf_counter() - t0
    ppo_rate = rollouts * cfg.rollout_size(N) / wall
    return {
        "engine": engine_rate,
        "vec": vec_rate,
        "ppo": ppo_rate,
        "collect": timer.collect / wall,
        "run_s": mission.steps * N / ppo_rate,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer steps per row")
    ap.add_argument("--row", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    rollouts, engine_steps = (1, 60) if args.quick else (4, 300)
    if args.row:
        print(json.dumps(measure(args.row[0], int(args.row[1]), rollouts, engine_steps)))
        return

    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    print("robot-steps per second, one core (PPOConfig defaults: 128-step rollouts, 5 epochs, [64, 64], gSDE)")
    print(
        f"{'mission':<8}{'arenas':>7}{'robots':>7}{'engine':>12}{'vec env':>12}{'PPO learn':>12}"
        f"{'PPO/engine':>11}{'collect':>9}{'run (s)':>9}"
    )
    for m, b in ROWS:
        cmd = [sys.executable, __file__, "--row", m, str(b)] + (["--quick"] if args.quick else [])
        if shutil.which("taskset"):
            cmd = ["taskset", "-c", "0", *cmd]
        out = subprocess.run(cmd, capture_output=True, text=True, env=env)
        if out.returncode != 0:
            print(f"{m:<8}{b:>7}  failed: {out.stderr.strip().splitlines()[-1]}")
            continue
        r = json.loads(out.stdout.strip().splitlines()[-1])
        print(
            f"{m:<8}{b:>7}{b * 20:>7}{r['engine']:>12,.0f}{r['vec']:>12,.0f}{r['ppo']:>12,.0f}"
            f"{r['ppo'] / r['engine']:>11.2f}{r['collect']:>9.0%}{r['run_s']:>9.2f}"
        )
    print("run (s): training seconds per simulation run of budget (one 180 s run of 20 robots)")


if __name__ == "__main__":
    main()
