"""Wall time of whole designs, with where it went: simulation, the designer's own work, transfers.

    python benchmarks/design_speed.py                         # Chocolate and EvoStick, AAC, 10,000 runs
    python benchmarks/design_speed.py --budget 2000 --mission homing --designers chocolate

Columns: wall (s) of the design; simulation = seconds the workers spent running batches, divided
by the number of workers (the part that more cores would shrink); designer = time outside the
evaluator (racing, statistics, sampling, evolution); transfer+idle = the rest of the evaluator's
wall time (pickling, process communication, workers waiting for the last batch of a step).
"""

from __future__ import annotations

import argparse
import shutil
import time
from pathlib import Path

from designers.base import MissionObjective
from designers.evaluator import Evaluator
from swarm_envs.mission import load_mission


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mission", default="aac")
    ap.add_argument("--budget", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--designers", nargs="+", default=["chocolate", "evostick"])
    ap.add_argument("--runs", type=Path, default=Path("runs/bench"), help="where the designs are kept")
    args = ap.parse_args()
    from irl.cli import _designer

    mission = load_mission(args.mission)
    rows = []
    for name in args.designers:
        design = _designer(name)
        # Kept where benchmarks/designs.py looks, so the quality table reuses these designs.
        out = args.runs / f"{mission.name}-{name}-b{args.budget}-s{args.seed}"
        shutil.rmtree(out, ignore_errors=True)
        with Evaluator(mission, workers=args.workers) as ev:
            t0 = time.perf_counter()
            result = design(mission, MissionObjective(), args.budget, args.seed, ev, out_dir=out, progress=False)
            wall = time.perf_counter() - t0
            st = ev.stats
            sim = st.simulation_s / ev.workers
            rows.append((name, st.runs, wall, sim, wall - st.wall_s, st.wall_s - sim, result.score))
    print(f"mission {mission.name}, budget {args.budget} runs, {ev.workers} workers")
    print(
        f"{'designer':<11}{'runs':>7}{'wall s':>9}{'simulation':>12}{'designer':>10}{'transfer+idle':>15}{'score':>10}"
    )
    for name, runs, wall, sim, own, comm, score in rows:
        print(f"{name:<11}{runs:>7}{wall:>9.1f}{sim:>12.1f}{own:>10.1f}{comm:>15.1f}{score:>10.1f}")


if __name__ == "__main__":
    main()
