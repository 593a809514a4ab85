"""Make the shipped demonstrations: five desired final states per mission, placed as a person would.

Run ``python -m irl.demos.make_demos`` (or this file) to rewrite ``irl/demos/<mission>.toml``; the
output depends only on the seed below. How each mission's five demonstrations are made:

- Homing: the swarm packed on the home disc. A hexagonal lattice of spacing s (drawn in
  [0.078, 0.09] m, so neighbours' bodies are 8 to 20 mm apart), randomly rotated and shifted; the
  20 lattice points inside the disc (centre at least 0.02 m inside its rim) nearest to a focus
  drawn within 0.08 m of the disc's centre; each coordinate jittered by up to 2 mm.
- AAC: the same on the black disc.
- SAC: as many robots as fit in the shelter (two rows of an axis-aligned lattice, clear of its
  walls), the rest gathered at its entrance: the lattice points north of the opening nearest to
  the entrance's middle.
- CFA: spread over the arena, off the forbidden discs: a centroidal Voronoi layout (k-means with
  20 centres of 20,000 points uniform over the free floor, i.e. the arena less the discs grown by
  a robot's radius), each centre that falls too close to a disc or a wall moved to the nearest
  free sample point, then each nudged by up to 0.12 m (staying on free floor, 0.15 m from the others)
  so that the five demonstrations differ as a person's would.

Every demonstration is checked by ``irl.demonstrations.validate_demonstrations`` (inside the
arena, off the obstacles, no two robots overlapping) before it is written.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
from sklearn.cluster import KMeans

from irl.demonstrations import save_demonstrations
from swarm_envs.mission import Mission, Rectangle, load_mission
from swarm_envs.observation import ROBOT_RADIUS

SEED = 2022  # the year of the paper
N_DEMOS = 5
JITTER = 0.002  # m, each coordinate; lattice spacing - 2 * sqrt(2) * JITTER stays >= 2 * radius + 2 mm
NUDGE = 0.12  # m, CFA: how far a robot may be moved off the k-means layout
HERE = Path(__file__).parent


def hex_lattice(spacing: float, extent: float, rng: np.random.Generator, rotate: bool = True) -> np.ndarray:
    """Points (M, 2) of a hexagonal lattice covering [-extent, extent]^2, randomly shifted (and rotated)."""
    n = int(extent / spacing) + 2
    i, j = np.meshgrid(np.arange(-n, n + 1), np.arange(-n, n + 1))
    pts = np.stack([(i + 0.5 * (j % 2)) * spacing, j * spacing * np.sqrt(3) / 2], -1).reshape(-1, 2)
    if rotate:
        a = rng.uniform(0, np.pi / 3)
        pts = pts @ np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
    return pts + rng.uniform(-spacing / 2, spacing / 2, 2)


def jitter(points: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return points + rng.uniform(-JITTER, JITTER, points.shape)


def placeable(mission: Mission, points: np.ndarray) -> np.ndarray:
    """Whether a robot centred at each point (M, 2) clears the walls and the obstacles by 3 mm."""
    clear = ROBOT_RADIUS + 0.003
    ok = mission.arena.contains(points, margin=clear)
    for o in mission.obstacles:
        ok &= ~Rectangle(o.center, (o.size[0] + 2 * clear, o.size[1] + 2 * clear), "black", o.angle).contains(points)
    return ok


def pick(mission: Mission, points: np.ndarray, key: np.ndarray, what: str) -> np.ndarray:
    """The swarm_size placeable points of smallest finite key."""
    n = mission.swarm_size
    key = np.where(placeable(mission, points), key, np.inf)
    order = np.argsort(key, kind="stable")
    chosen = order[:n]
    if not np.isfinite(key[chosen]).all():
        raise RuntimeError(f"only {np.isfinite(key).sum()} lattice points fit {what}; need {n}")
    return points[chosen]


def packed_on_disc(mission: Mission, patch: str, rng: np.random.Generator) -> np.ndarray:
    """The swarm packed on a disc patch around a focus near its centre."""
    disc = mission.patches[mission.patch_index(patch)]
    c = np.asarray(disc.center)
    pts = c + hex_lattice(rng.uniform(0.078, 0.09), disc.radius + 0.1, rng)
    focus = c + rng.uniform(-0.08, 0.08, 2)
    on = np.linalg.norm(pts - c, axis=-1) <= disc.radius - 0.02
    key = np.where(on, np.linalg.norm(pts - focus, axis=-1), np.inf)
    return jitter(pick(mission, pts, key, f"on {patch}"), rng)


def homing(mission: Mission, rng: np.random.Generator) -> np.ndarray:
    return packed_on_disc(mission, "home", rng)


def aac(mission: Mission, rng: np.random.Generator) -> np.ndarray:
    return packed_on_disc(mission, "black_disc", rng)


def sac(mission: Mission, rng: np.random.Generator) -> np.ndarray:
    """Fill the shelter (two rows, clear of its walls), then gather the rest at its entrance."""
    shelter = mission.patches[mission.patch_index("shelter")]
    (cx, cy), (w, h) = shelter.center, shelter.size
    clear = ROBOT_RADIUS + 0.004  # from a wall's face, with room for the jitter
    s = rng.uniform(0.078, 0.08)
    # Axis-aligned rows so that two rows fit between the south wall and the opening.
    pts = hex_lattice(s, 1.0, rng, rotate=False)
    pts[:, 1] += (cy - h / 2 + clear) - pts[np.argmin(np.abs(pts[:, 1] - (cy - h / 2 + clear))), 1]
    inside = (
        (np.abs(pts[:, 0] - cx) <= w / 2 - clear) & (pts[:, 1] >= cy - h / 2 + clear - 1e-9) & (pts[:, 1] <= cy + h / 2)
    )
    entrance = np.array([cx + rng.uniform(-0.05, 0.05), cy + h / 2])
    north = pts[:, 1] > cy + h / 2  # outside the shelter, on the open side
    # Shelter points first (in random order), then the entrance points nearest to its middle.
    to_entrance = np.where(north, 1 + np.linalg.norm(pts - entrance, axis=-1), np.inf)
    key = np.where(inside, rng.uniform(0, 0.01, len(pts)), to_entrance)
    return jitter(pick(mission, pts, key, "in and at the shelter"), rng)


def cfa(mission: Mission, rng: np.random.Generator) -> np.ndarray:
    """An even spread over the free floor: a centroidal Voronoi layout by k-means."""
    arena, discs = mission.arena, mission.patches
    xy = rng.uniform(-arena.circumradius, arena.circumradius, (60000, 2))
    wall_clear = ROBOT_RADIUS + 0.03
    free = arena.contains(xy, margin=wall_clear)
    for d in discs:
        free &= d.distance(xy) > ROBOT_RADIUS + 0.02  # body entirely off the forbidden disc
    xy = xy[free][:20000]
    km = KMeans(mission.swarm_size, n_init=4, random_state=int(rng.integers(2**31))).fit(xy)
    centres = km.cluster_centers_
    ok = arena.contains(centres, margin=wall_clear)
    for d in discs:
        ok &= d.distance(centres) > ROBOT_RADIUS + 0.02
    for i in np.flatnonzero(~ok):  # a cell's centroid can fall on a disc it wraps: move it onto free floor
        centres[i] = xy[np.argmin(np.linalg.norm(xy - centres[i], axis=-1))]
    # People do not place robots on the exact optimum: nudge each by up to NUDGE, keeping it on free
    # floor and at least 0.15 m from the others (else it stays where it is).
    for i in range(len(centres)):
        for _ in range(50):
            r, a = NUDGE * np.sqrt(rng.uniform()), rng.uniform(0, 2 * np.pi)
            p = centres[i] + r * np.array([np.cos(a), np.sin(a)])
            others = np.delete(centres, i, axis=0)
            if (
                arena.contains(p, margin=wall_clear)
                and all(d.distance(p) > ROBOT_RADIUS + 0.02 for d in discs)
                and np.linalg.norm(others - p, axis=-1).min() >= 0.15
            ):
                centres[i] = p
                break
    return centres


MAKERS: dict[str, tuple[Callable[[Mission, np.random.Generator], np.ndarray], str]] = {
    "homing": (homing, "the swarm packed on the home disc"),
    "aac": (aac, "the swarm packed on the black disc"),
    "sac": (sac, "the shelter filled, the other robots gathered at its entrance"),
    "cfa": (cfa, "the robots spread evenly over the arena, off the three forbidden discs"),
}


def make(mission_name: str, seed: int = SEED, out_dir: Path = HERE) -> Path:
    """Write out_dir/<mission>.toml with N_DEMOS demonstrations; returns its path."""
    mission = load_mission(mission_name)
    maker, what = MAKERS[mission_name]
    children = np.random.SeedSequence([seed, sorted(MAKERS).index(mission_name)]).spawn(N_DEMOS)
    demos = np.stack([maker(mission, np.random.default_rng(c)) for c in children])
    return save_demonstrations(
        out_dir / f"{mission_name}.toml",
        demos,
        mission,
        names=[f"{mission_name} {i}" for i in range(N_DEMOS)],
        description=f"Five demonstrations for {mission_name}: {what}.",
        comment=(
            f"Demonstrations for the {mission_name} mission: {what}.\n"
            "Each [[demonstrations]] table lists the desired final (x, y) of every robot, in metres.\n"
            f"Made by irl/demos/make_demos.py (seed {seed}); the format is described in irl/demos/README.md."
        ),
        decimals=4,
    )


def main() -> None:
    for name in MAKERS:
        print(make(name))


if __name__ == "__main__":
    main()
