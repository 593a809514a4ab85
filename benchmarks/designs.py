"""How good designs are: median F over 20 fresh seeds, per mission and controller.

    python benchmarks/designs.py                                   # 10,000-run designs, 4 missions
    python benchmarks/designs.py --missions aac homing --designers chocolate evostick ppo:500

A designer may carry its own budget (``ppo:500``); the others take --budget. For PPO the table
also scores its untrained policy (the initial network of the same design), to show what training gained.

Designs are stored under --runs (default runs/bench) and resumed or reused when the table is made
again, so an interrupted benchmark loses at most one iteration. Every controller, designed or
built in (SPEC §3's example PFSMs, the all-zero network), is scored on the same fresh seeds,
which no design saw.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from common import FRESH, designed

from designers.automode import EXAMPLES, parse_pfsm
from designers.evaluator import Evaluator
from designers.network import Network
from swarm_envs.mission import load_mission


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--missions", nargs="+", default=["homing", "aac", "sac", "cfa"])
    ap.add_argument("--designers", nargs="+", default=["chocolate", "evostick"])
    ap.add_argument("--budget", type=int, default=10_000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--seeds", type=int, default=20, help="fresh seeds per controller")
    ap.add_argument("--runs", type=Path, default=Path("runs/bench"))
    ap.add_argument("--workers", type=int, default=None)
    args = ap.parse_args()

    baselines = {name: parse_pfsm(s) for name, s in EXAMPLES.items()}
    baselines["zero-network"] = Network.zeros()
    table = []
    for mname in args.missions:
        mission = load_mission(mname)
        with Evaluator(mission, workers=args.workers) as ev:
            controllers = {}
            for entry in args.designers:
                d, _, b = entry.partition(":")
                budget = int(b) if b else args.budget
                spec, seconds = designed(mission, d, budget, args.seed, ev, args.runs)
                controllers[f"{d} ({budget} runs)"] = spec
                if seconds is not None:
                    print(f"{mname}: {d} designed in {seconds:.0f} s", flush=True)
                if d == "ppo":
                    from designers.ppo import UNTRAINED_MODEL, PPOPolicySpec

                    untrained = Path(spec.model_path).parent / UNTRAINED_MODEL
                    controllers["ppo (untrained)"] = PPOPolicySpec(str(untrained))
            controllers.update(baselines)
            seeds = list(range(FRESH, FRESH + args.seeds))
            for label, spec in controllers.items():
                f = ev.run([spec] * len(seeds), seeds).mission_scores
                table.append((mname, label, float(np.median(f)), float(np.mean(f)), float(f.max())))
    print(f"\nmedian F over {args.seeds} fresh seeds (seeds {FRESH}..{FRESH + args.seeds - 1})")
    print(f"{'mission':<8} {'controller':<26}{'median F':>10}{'mean F':>10}{'best':>10}")
    for row in table:
        print(f"{row[0]:<8} {row[1]:<26}{row[2]:>10.1f}{row[3]:>10.1f}{row[4]:>10.1f}")
    args.runs.mkdir(parents=True, exist_ok=True)
    (args.runs / "table.json").write_text(json.dumps(table, indent=1) + "\n")


if __name__ == "__main__":
    main()
