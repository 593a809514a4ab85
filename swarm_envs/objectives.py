"""The missions' objective functions F, for every arena of a batch.

``count`` objectives read the robots whose centre lies on a patch, either at the end (Homing) or
summed over every control step (AAC, SAC; the engine accumulates the per-step counts).
``coverage`` (CFA) is 250 - E[d] in cm, E[d] the mean distance from points uniform in the arena to
the nearest robot not on an excluded patch, capped at ``cap`` cm. The points are a fixed 2 cm
grid over the arena, so F is a deterministic function of the final positions.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from swarm_envs.mission import Arena, Mission

COVERAGE_GRID = 0.02  # m between sample points of E[d]


@lru_cache(maxsize=16)
def coverage_points(arena: Arena, spacing: float = COVERAGE_GRID) -> np.ndarray:
    """Points (M, 2) of a square grid, offset half a cell, that lie inside the arena."""
    r = arena.circumradius
    g = np.arange(-r + spacing / 2, r, spacing)
    xy = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    return xy[arena.contains(xy)]


def on_patch(mission: Mission, positions: np.ndarray, patch: int) -> np.ndarray:
    """Whether each robot (..., 2) has its centre on patch ``patch``."""
    return mission.patches[patch].contains(positions)


def coverage_score(mission: Mission, positions: np.ndarray) -> np.ndarray:
    """250 - E[d] (cm) for positions (B, N, 2) -> (B,)."""
    obj = mission.objective
    positions = np.asarray(positions, dtype=float)
    counted = np.ones(positions.shape[:-1], bool)
    for p in obj.exclude:
        counted &= ~on_patch(mission, positions, p)
    pts = coverage_points(mission.arena)
    cap = obj.cap / 100.0
    out = np.empty(positions.shape[0])
    for b in range(positions.shape[0]):  # one (M, N) distance table per arena bounds memory
        robots = positions[b][counted[b]]
        if len(robots) == 0:  # every distance capped: E[d] = cap
            out[b] = 0.0
            continue
        d2 = ((pts[:, None, :] - robots[None, :, :]) ** 2).sum(-1).min(1)
        out[b] = obj.cap - 100.0 * np.minimum(np.sqrt(d2), cap).mean()
    return out


def mission_scores(mission: Mission, positions: np.ndarray, patch_steps: np.ndarray) -> np.ndarray:
    """F of every arena: positions (B, N, 2); patch_steps (B, P) the per-patch counts summed over steps."""
    obj = mission.objective
    if obj.kind == "count":
        if obj.cumulative:
            return patch_steps[:, obj.patch].astype(float)
        return on_patch(mission, positions, obj.patch).sum(-1).astype(float)
    return coverage_score(mission, positions)
