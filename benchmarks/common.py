"""What the design benchmarks share: fresh seeds, and designs stored so that they are made once."""

from __future__ import annotations

import time
from pathlib import Path

from designers.base import MissionObjective, load_controller
from designers.evaluator import FRESH_SEEDS_START, Evaluator
from designers.store import DesignStore

FRESH = FRESH_SEEDS_START  # the same fresh seeds as `swarm-demo design` reports F on


def designed(mission, name: str, budget: int, seed: int, ev: Evaluator, runs: Path):
    """The controller of a stored design, designing (or resuming) it first if needed."""
    from irl.cli import _designer

    out = runs / f"{mission.name}-{name}-b{budget}-s{seed}"
    if (out / "scores.json").exists():
        return load_controller(out), None
    t0 = time.perf_counter()
    resume = DesignStore(out).has_state() if out.exists() else False
    result = _designer(name)(mission, MissionObjective(), budget, seed, ev, out_dir=out, resume=resume)
    return result.controller, time.perf_counter() - t0
