"""Demo-Cho against Chocolate: median F over 20 fresh seeds, with the same budget per inner design.

    python benchmarks/demo_cho.py                                   # 4 missions, 2,000 runs, 4 iterations
    python benchmarks/demo_cho.py --missions homing --budget 10000 --iterations 50   # the paper's setting

Chocolate designs with the mission's own F. Demo-Cho sees only the shipped demonstrations: each of
its iterations runs Chocolate with the learned reward w . phi(final positions), with the same
budget. Both results are scored with F on the same fresh seeds. Runs are stored under --runs and
resumed or reused when the table is made again.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from common import FRESH, designed

import irl
from designers import chocolate
from designers.evaluator import Evaluator
from irl.apprenticeship import ApprenticeshipConfig
from irl.plots import plot_result
from swarm_envs.mission import load_mission


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--missions", nargs="+", default=["homing", "aac", "sac", "cfa"])
    ap.add_argument("--budget", type=int, default=2000, help="runs per design, the same for both")
    ap.add_argument("--iterations", type=int, default=4)
    ap.add_argument("--mu-runs", type=int, default=10)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--seeds", type=int, default=20, help="fresh seeds per controller")
    ap.add_argument("--runs", type=Path, default=Path("runs/bench"))
    ap.add_argument("--workers", type=int, default=None)
    args = ap.parse_args()

    rows = []
    for name in args.missions:
        mission = load_mission(name)
        with Evaluator(mission, workers=args.workers) as ev:
            plain, _ = designed(mission, "chocolate", args.budget, args.seed, ev, args.runs)
            out = args.runs / f"{name}-democho-b{args.budget}-i{args.iterations}-s{args.seed}"
            demos = irl.load_demonstrations(irl.shipped_demonstrations(name), mission)
            config = ApprenticeshipConfig(iterations=args.iterations, budget=args.budget, mu_runs=args.mu_runs)
            result = irl.learn(
                mission,
                demos,
                irl.landmark_features(mission),
                chocolate.design,
                ev,
                seed=args.seed,
                out_dir=out,
                resume=out.exists(),
                config=config,
                progress=False,
            )
            plot_result(result, mission, demos, out)
            seeds = list(range(FRESH, FRESH + args.seeds))
            f_plain = ev.run([plain] * len(seeds), seeds).mission_scores
            f_demo = ev.run([result.controller] * len(seeds), seeds).mission_scores
        rows.append((name, float(np.median(f_plain)), float(np.median(f_demo)), result.chosen))
        print(f"{name}: Chocolate {rows[-1][1]:.1f}, Demo-Cho {rows[-1][2]:.1f}", flush=True)

    print(
        f"\nmedian F over {args.seeds} fresh seeds; {args.budget} runs per design; Demo-Cho: "
        f"{args.iterations} iterations, mu over {args.mu_runs} runs, shipped demonstrations"
    )
    print(f"{'mission':<8}{'Chocolate (F)':>15}{'Demo-Cho (demos)':>18}{'ratio':>8}{'chosen iter':>13}")
    for name, fp, fd, chosen in rows:
        ratio = fd / fp if fp else float("nan")
        print(f"{name:<8}{fp:>15.1f}{fd:>18.1f}{ratio:>8.2f}{chosen:>13}")
    (args.runs / "demo_cho_table.json").write_text(json.dumps(rows, indent=1) + "\n")


if __name__ == "__main__":
    main()
