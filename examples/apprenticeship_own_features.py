"""The apprenticeship loop (Demo-Cho) with a feature map written by the user.

Any object with `names` and `__call__(positions (B, N, 2)) -> (B, k)` is a feature map; it must be
picklable (a module-level class), since it travels to the evaluator's worker processes. Here the
feature is how close the swarm's robots are, on average, to the point the demonstrations show.
A tiny budget keeps the example to about a minute; a real design uses --budget 10000. Run:

    python examples/apprenticeship_own_features.py
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass

import numpy as np

import irl
from designers import chocolate
from designers.evaluator import Evaluator
from swarm_envs import load_mission


@dataclass(frozen=True)
class CloseTo:
    """Fraction of robots within 0.3 m of `point`, and their mean distance scaled to [0, 1]."""

    point: tuple[float, float]
    names: tuple[str, ...] = ("near", "closeness")

    def __call__(self, positions: np.ndarray) -> np.ndarray:
        d = np.linalg.norm(np.asarray(positions) - np.asarray(self.point), axis=-1)
        return np.stack([(d < 0.3).mean(-1), 1 - np.minimum(d, 2.5).mean(-1) / 2.5], -1)


mission = load_mission("homing", duration=30)  # short runs for the example
demos = irl.load_demonstrations(irl.shipped_demonstrations("homing"), mission)
phi = CloseTo(point=tuple(demos.reshape(-1, 2).mean(0)))

with Evaluator(mission) as ev, tempfile.TemporaryDirectory() as out:
    result = irl.learn(
        mission,
        demos,
        phi,
        chocolate.design,
        ev,
        budget=432,
        iterations=2,
        seed=1,
        out_dir=out,
        config=irl.ApprenticeshipConfig(mu_runs=4),
    )
    print("mu_E", np.round(result.mu_e, 3), "| mu per iteration", np.round(result.mus, 3).tolist())
    print("chosen controller:", result.controller)
