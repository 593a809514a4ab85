"""Feature maps phi: final robot positions -> feature vectors (SPEC §5).

A feature map is plain numpy in, numpy out, with no designer or engine types, so it can be used
outside this project (for example to score positions produced by another simulator)::

    positions : ndarray of shape (N, 2)     ->  features : ndarray of shape (k,)
    positions : ndarray of shape (B, N, 2)  ->  features : ndarray of shape (B, k)
    names     : list[str] of length k       # "<block>[<rank>]", e.g. "home[0]", "peer[19]"

N is the number of robots, B the number of final states (runs or demonstrations), k the number of
features. Maps are small picklable objects (dataclasses of arrays), so they travel to the worker
processes of an evaluator.

The paper's map is :func:`landmark_features`; :func:`concat` puts several maps side by side. Any
object with ``__call__`` and ``names`` as above works with the apprenticeship loop, e.g.::

    @dataclass(frozen=True)
    class Spread:                       # one feature: mean distance from the swarm's centroid
        names: list[str] = field(default_factory=lambda: ["spread[0]"])

        def __call__(self, positions):
            p = np.asarray(positions, float)
            c = p.mean(-2, keepdims=True)
            return np.linalg.norm(p - c, axis=-1).mean(-1, keepdims=True)

    phi = concat(landmark_features(mission), Spread())
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from swarm_envs.mission import Circle, Mission, Rectangle

__all__ = ["FeatureMap", "LandmarkFeatures", "ConcatFeatures", "landmark_features", "concat", "split_names"]

# A segment counts as blocked when it runs at least this far (metres) through an obstacle's interior:
# a path that only grazes a wall's face or corner is not blocked.
_BLOCK_TOL = 1e-9


@runtime_checkable
class FeatureMap(Protocol):
    """phi: positions (N, 2) -> (k,), or (B, N, 2) -> (B, k); ``names`` has length k."""

    names: list[str]

    def __call__(self, positions: np.ndarray) -> np.ndarray: ...


def _as_batch(positions: np.ndarray, n_robots: int | None, who: str) -> tuple[np.ndarray, bool]:
    """(B, N, 2) float array and whether the input was a single configuration (N, 2)."""
    p = np.asarray(positions, dtype=float)
    single = p.ndim == 2
    if single:
        p = p[None]
    if p.ndim != 3 or p.shape[-1] != 2:
        raise ValueError(
            f"{who} expects positions of shape (N, 2) or (B, N, 2); got an array of shape {np.shape(positions)}. "
            "Give the (x, y) of every robot."
        )
    if n_robots is not None and p.shape[1] != n_robots:
        raise ValueError(
            f"{who} was built for {n_robots} robots; got positions of {p.shape[1]} robots (shape {p.shape}). "
            "Build the map for this swarm size, e.g. landmark_features(mission.scaled(n))."
        )
    if not np.isfinite(p).all():
        raise ValueError(f"{who}: positions contain NaN or infinity.")
    return p, single


@dataclass(frozen=True, eq=False)
class LandmarkFeatures:
    """The paper's landmark-distance features (SPEC §5), held as plain arrays.

    For each landmark (a floor patch) and each robot: x = distance from the robot's centre to the
    patch (0 inside it), feature 10^(-2x/d); 0 when the straight segment from the robot to the
    patch's nearest point passes through an obstacle. A last block holds, for each robot, the
    distance to its nearest peer (centre to centre, never blocked) with the same scaling; with a
    single robot that block is 0. Each block is sorted in descending order and the blocks are
    concatenated landmark by landmark, peers last: k = N x (landmarks + 1).

    Attributes (P patches, M obstacles; built by :func:`landmark_features`, or by hand):
        n_robots: N.
        diameter: d, the arena's diameter (m).
        patch_names: (P,) names, used in ``names``.
        patch_is_circle: (P,) bool; circles use ``patch_radius``, rectangles ``patch_half``/``patch_rot``.
        patch_center: (P, 2).
        patch_radius: (P,) radius of circles (unused for rectangles).
        patch_half: (P, 2) half width and half height of rectangles (unused for circles).
        patch_rot: (P, 2) (cos, sin) of each rectangle's rotation.
        obstacle_corners: (M, C, 2) corners of each convex obstacle, counter-clockwise; their edges
            are the walls that block.
    """

    n_robots: int
    diameter: float
    patch_names: tuple[str, ...]
    patch_is_circle: np.ndarray
    patch_center: np.ndarray
    patch_radius: np.ndarray
    patch_half: np.ndarray
    patch_rot: np.ndarray
    obstacle_corners: np.ndarray
    names: list[str] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        blocks = [*self.patch_names, "peer"]
        object.__setattr__(self, "names", [f"{b}[{r}]" for b in blocks for r in range(self.n_robots)])

    @property
    def n_features(self) -> int:
        """k = N x (patches + 1)."""
        return self.n_robots * (len(self.patch_names) + 1)

    # --- per robot, per landmark -------------------------------------------------------------

    def patch_distances(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distances (B, N, P) from robot centres p (B, N, 2) to each patch, and nearest points (B, N, P, 2)."""
        d = p[:, :, None, :] - self.patch_center  # (B, N, P, 2)
        # Circles.
        r = np.linalg.norm(d, axis=-1)
        dist_c = np.maximum(r - self.patch_radius, 0.0)
        scale = np.where(r > self.patch_radius, self.patch_radius / np.maximum(r, 1e-300), 1.0)
        near_c = self.patch_center + d * scale[..., None]
        # Rectangles: rotate into the patch's frame, clamp to the box, rotate back.
        c, s = self.patch_rot[:, 0], self.patch_rot[:, 1]
        loc = np.stack([d[..., 0] * c + d[..., 1] * s, -d[..., 0] * s + d[..., 1] * c], -1)
        clamped = np.clip(loc, -self.patch_half, self.patch_half)
        dist_r = np.linalg.norm(loc - clamped, axis=-1)
        near_r = self.patch_center + np.stack(
            [clamped[..., 0] * c - clamped[..., 1] * s, clamped[..., 0] * s + clamped[..., 1] * c], -1
        )
        circle = self.patch_is_circle
        return np.where(circle, dist_c, dist_r), np.where(circle[:, None], near_c, near_r)

    def blocked(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Whether segments a -> b (both (..., 2)) pass through the interior of any obstacle: (...,) bool.

        Cyrus-Beck clipping of each segment against each convex obstacle: the part of the segment
        inside every edge's inner half-plane is [t_in, t_out]; the segment is blocked when that
        part is longer than a nanometre (grazing a face or a corner does not block).
        """
        corners = self.obstacle_corners
        if corners.shape[0] == 0:
            return np.zeros(a.shape[:-1], dtype=bool)
        edges = np.roll(corners, -1, axis=1) - corners  # (M, C, 2)
        normals = np.stack([edges[..., 1], -edges[..., 0]], -1)  # outward for counter-clockwise corners
        seg = b - a
        length = np.linalg.norm(seg, axis=-1)
        # Point a + t (b - a) is inside edge e when num + t den < 0.
        num = ((a[..., None, None, :] - corners) * normals).sum(-1)  # (..., M, C)
        den = (seg[..., None, None, :] * normals).sum(-1)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -num / den
        t_in = np.maximum(np.where(den < 0, t, -np.inf).max(-1), 0.0)  # (..., M)
        t_out = np.minimum(np.where(den > 0, t, np.inf).min(-1), 1.0)
        never_inside = ((den == 0) & (num >= 0)).any(-1)  # parallel to an edge, outside it
        through = ~never_inside & ((t_out - t_in) * length[..., None] > _BLOCK_TOL)
        return through.any(-1)

    def landmark_values(self, p: np.ndarray) -> np.ndarray:
        """Unsorted landmark features (B, N, P) for positions (B, N, 2)."""
        dist, nearest = self.patch_distances(p)
        value = 10.0 ** (-2.0 * dist / self.diameter)
        blocked = self.blocked(np.broadcast_to(p[:, :, None, :], nearest.shape), nearest)
        return np.where(blocked, 0.0, value)

    def peer_values(self, p: np.ndarray) -> np.ndarray:
        """Unsorted nearest-peer features (B, N) for positions (B, N, 2); 0 for a lone robot."""
        diff = p[:, :, None, :] - p[:, None, :, :]
        dist = np.linalg.norm(diff, axis=-1)
        n = p.shape[1]
        dist[:, np.arange(n), np.arange(n)] = np.inf  # a robot is not its own peer
        return 10.0 ** (-2.0 * dist.min(-1) / self.diameter)

    def __call__(self, positions: np.ndarray) -> np.ndarray:
        """Features for positions (N, 2) -> (k,) or (B, N, 2) -> (B, k)."""
        p, single = _as_batch(positions, self.n_robots, "LandmarkFeatures")
        land = self.landmark_values(p).transpose(0, 2, 1)  # (B, P, N)
        blocks = np.concatenate([land, self.peer_values(p)[:, None, :]], axis=1)  # (B, P + 1, N)
        # Robots are interchangeable: sort each block in descending order.
        phi = -np.sort(-blocks, axis=-1)
        phi = phi.reshape(p.shape[0], -1)
        return phi[0] if single else phi


def landmark_features(mission: Mission, n_robots: int | None = None) -> LandmarkFeatures:
    """The paper's feature map for ``mission``: its patches in file order, then the nearest peer.

    ``n_robots`` defaults to the mission's swarm size. d is the arena's diameter; the obstacles'
    edges (``Obstacle.corners``) are the walls that block a robot's view of a patch. The arena's
    outer walls never block: robot and patch are both inside the convex arena.
    """
    patches = mission.patches
    names = tuple(p.name or f"patch{i}" for i, p in enumerate(patches))
    is_circle = np.array([isinstance(p, Circle) for p in patches], dtype=bool)
    center = np.array([p.center for p in patches], dtype=float).reshape(-1, 2)
    radius = np.array([p.radius if isinstance(p, Circle) else 0.0 for p in patches], dtype=float)
    half = np.array(
        [np.asarray(p.size) / 2 if isinstance(p, Rectangle) else (0.0, 0.0) for p in patches], dtype=float
    ).reshape(-1, 2)
    rot = np.array(
        [(math.cos(p.angle), math.sin(p.angle)) if isinstance(p, Rectangle) else (1.0, 0.0) for p in patches],
        dtype=float,
    ).reshape(-1, 2)
    corners = np.array([o.corners() for o in mission.obstacles], dtype=float).reshape(-1, 4, 2)
    return LandmarkFeatures(
        n_robots=int(n_robots if n_robots is not None else mission.swarm_size),
        diameter=float(mission.arena.diameter),
        patch_names=names,
        patch_is_circle=is_circle,
        patch_center=center,
        patch_radius=radius,
        patch_half=half,
        patch_rot=rot,
        obstacle_corners=corners,
    )


@dataclass(frozen=True, eq=False)
class ConcatFeatures:
    """Several feature maps side by side: phi(p) = [phi_1(p), phi_2(p), ...]; names concatenated."""

    maps: tuple[FeatureMap, ...]
    names: list[str] = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "names", [n for m in self.maps for n in m.names])

    def __call__(self, positions: np.ndarray) -> np.ndarray:
        """Features for positions (N, 2) -> (k,) or (B, N, 2) -> (B, k), k = sum of the maps' k."""
        p, single = _as_batch(positions, None, "ConcatFeatures")
        phi = np.concatenate([np.asarray(m(p), dtype=float).reshape(p.shape[0], -1) for m in self.maps], axis=-1)
        return phi[0] if single else phi


def concat(*maps: FeatureMap) -> ConcatFeatures:
    """Compose feature maps: their features concatenated in the order given, names likewise."""
    if not maps:
        raise ValueError("concat needs at least one feature map; got none.")
    for i, m in enumerate(maps):
        if not (callable(m) and hasattr(m, "names")):
            raise ValueError(
                f"concat: argument {i} ({type(m).__name__}) is not a feature map; it must be callable "
                "on positions (B, N, 2) and have a 'names' list."
            )
    return ConcatFeatures(tuple(maps))


def split_names(names: list[str]) -> list[tuple[str, list[int]]]:
    """Group feature names of the form ``"<block>[<rank>]"`` into blocks, in order of first appearance.

    Returns [(block, [feature indices in rank order])]. A name without ``[rank]`` is a block of its
    own. Used to draw weights as a heat map (rows = blocks, columns = rank).
    """
    blocks: dict[str, list[tuple[int, int]]] = {}
    for i, name in enumerate(names):
        block, rank = name, 0
        if name.endswith("]") and "[" in name:
            head, _, tail = name[:-1].rpartition("[")
            if tail.isdigit():
                block, rank = head, int(tail)
        blocks.setdefault(block, []).append((rank, i))
    return [(b, [i for _, i in sorted(v)]) for b, v in blocks.items()]
