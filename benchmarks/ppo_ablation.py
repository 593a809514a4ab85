"""What makes the PPO baseline learn: credit (per robot or shared) x exploration (gSDE or per-step noise).

    python benchmarks/ppo_ablation.py                       # Homing, 300 runs per variant (8 min on 2 cores)
    python benchmarks/ppo_ablation.py --mission aac --budget 500

Trains the four variants of ``PPOConfig(credit=..., use_sde=...)`` with the same budget and seed
(one process per variant, --workers at a time; designs stored under --runs and reused), then scores
each final policy and the untrained one on the same 20 fresh seeds.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np
from common import FRESH, designed

from designers.evaluator import Evaluator
from designers.ppo import UNTRAINED_MODEL, PPOConfig, PPOPolicySpec
from swarm_envs.mission import load_mission

VARIANTS = [("robot", True), ("robot", False), ("swarm", True), ("swarm", False)]


def train(mission: str, budget: int, seed: int, credit: str, sde: bool, runs: Path) -> str:
    """The model file of one variant's design (stored under ``runs`` and reused)."""
    config = replace(PPOConfig(), credit=credit, use_sde=sde, eval_runs=0)
    tag = f"-{credit}-{'gsde' if sde else 'gauss'}"
    spec, _ = designed(load_mission(mission), "ppo", budget, seed, None, runs, config=config, tag=tag)
    return spec.model_path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mission", default="homing")
    ap.add_argument("--budget", type=int, default=300)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--seeds", type=int, default=20, help="fresh seeds per policy")
    ap.add_argument("--runs", type=Path, default=Path("runs/bench"))
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()

    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        jobs = [pool.submit(train, args.mission, args.budget, args.seed, c, s, args.runs) for c, s in VARIANTS]
        models = [j.result() for j in jobs]
    mission = load_mission(args.mission)
    seeds = list(range(FRESH, FRESH + args.seeds))
    print(f"{mission.name}: PPO, {args.budget} runs per variant, seed {args.seed}; F over fresh seeds {seeds[0]}..")
    print(f"{'credit':<8}{'exploration':<13}{'median F':>10}{'mean F':>10}{'untrained median':>18}")
    with Evaluator(mission, workers=args.workers) as ev:
        for (credit, sde), model in zip(VARIANTS, models, strict=True):
            trained = ev.run([PPOPolicySpec(model)] * len(seeds), seeds).mission_scores
            untrained_model = str(Path(model).parent / UNTRAINED_MODEL)
            untrained = ev.run([PPOPolicySpec(untrained_model)] * len(seeds), seeds).mission_scores
            print(
                f"{credit:<8}{'gSDE' if sde else 'per-step':<13}{np.median(trained):>10.1f}{np.mean(trained):>10.1f}"
                f"{np.median(untrained):>18.1f}"
            )


if __name__ == "__main__":
    main()
