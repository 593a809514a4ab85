"""What the design benchmarks share: fresh seeds, and designs stored so that they are made once."""

from __future__ import annotations

import time
from pathlib import Path

from designers.base import MissionObjective, load_controller
from designers.evaluator import FRESH_SEEDS_START, Evaluator
from designers.store import DesignStore

FRESH = FRESH_SEEDS_START  # the same fresh seeds as `swarm-demo design` reports F on


def designed(mission, name: str, budget: int, seed: int, ev: Evaluator | None, runs: Path, *, config=None, tag=""):
    """The controller of a stored design, designing (or resuming) it first if needed, and its seconds
    (None when it was stored). ``config``: the designer's config (default: its own); ``tag`` tells
    designs with another config apart in the directory name."""
    from irl.cli import _designer

    out = runs / f"{mission.name}-{name}-b{budget}-s{seed}{tag}"
    if (out / "scores.json").exists():
        return load_controller(out), None
    t0 = time.perf_counter()
    resume = DesignStore(out).has_state() if out.exists() else False
    kwargs = {} if config is None else {"config": config}
    result = _designer(name)(mission, MissionObjective(), budget, seed, ev, out_dir=out, resume=resume, **kwargs)
    return result.controller, time.perf_counter() - t0
