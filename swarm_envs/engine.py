"""The batched engine: B arenas x N e-puck robots stepped together.

One Pymunk space holds every arena of the batch side by side, far enough apart never to touch, so
that one ``space.step`` advances them all; ``pymunk.batch`` reads and writes every body's state in
one call. Robot state lives in numpy arrays of shape (B, N, ...); the sensors and the
reference-model processing run over the whole batch in one compiled call (``sensors.sense``).

Physics (differences from ARGoS3 are deliberate, see docs/physics.md):

- each control step (0.1 s) sets every robot's body velocity to the one its wheels command
  (differential drive with N(0, 0.05) multiplicative noise per wheel, the chord of the step's arc so
  that an unobstructed robot lands exactly where the kinematics say), then advances the space in
  ``substeps`` physics steps, re-imposing the commanded velocity before each. Contacts are resolved
  by Chipmunk's solver: a robot is stopped by walls and pushes other robots, sharing its momentum
  with them, instead of ARGoS3's pivot and gear joints limited to 1.5 N. The joints cost ~2x the
  physics time and change no design result we measured.
- ``substeps = 2`` by default: a robot moves at most 12 mm per control step, 6 mm per substep, far
  less than its 35 mm radius and the 50 mm wall radius, so nothing tunnels; the overlap left after a
  step stays under 2 mm (tests/test_engine.py checks both over long random runs).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pymunk
import pymunk.batch as pb

from swarm_envs import sensors
from swarm_envs.errors import ActionError, EpisodeOverError
from swarm_envs.mission import Circle, Mission, start_region_mask
from swarm_envs.objectives import mission_scores
from swarm_envs.observation import CONTROL_DT, MAX_SPEED, OBS_SIZE, ROBOT_RADIUS, WHEEL_DISTANCE

ROBOT_MASS = 0.4  # kg
ROBOT_INERTIA = pymunk.moment_for_circle(ROBOT_MASS, 0, ROBOT_RADIUS)
FRICTION = 0.7
WALL_RADIUS = 0.05  # m, arena walls are segments this thick on each side of their centre line
COLLISION_SLOP = 5e-4  # m of overlap Chipmunk tolerates before pushing bodies apart


@dataclass(frozen=True)
class RunOutcome:
    """What a batch of B runs produced: final poses, and the mission's F of each arena."""

    final_positions: np.ndarray  # (B, N, 2)
    final_headings: np.ndarray  # (B, N)
    mission_scores: np.ndarray  # (B,)


def wall_faces(mission: Mission) -> tuple[np.ndarray, np.ndarray]:
    """The faces robots see: segments (S, 4) as x0, y0, x1, y1 and their heights (S,).

    The arena's walls are its polygon's edges; each obstacle contributes its 4 edges.
    """
    v = mission.arena.vertices()
    segs = [np.concatenate([v, np.roll(v, -1, axis=0)], 1)]
    heights = [np.full(len(v), mission.arena.wall_height)]
    for o in mission.obstacles:
        c = o.corners()
        segs.append(np.concatenate([c, np.roll(c, -1, axis=0)], 1))
        heights.append(np.full(4, o.height))
    return np.concatenate(segs).astype(float), np.concatenate(heights).astype(float)


def _patch_arrays(mission: Mission) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    kinds, params, colors = [], [], []
    for p in mission.patches:
        if isinstance(p, Circle):
            kinds.append(0)
            params.append([*p.center, p.radius, 0.0, 1.0, 0.0])
        else:
            kinds.append(1)
            params.append([*p.center, p.size[0] / 2, p.size[1] / 2, math.cos(p.angle), math.sin(p.angle)])
        colors.append(0.0 if p.color == "black" else 1.0)
    return (
        np.asarray(kinds, np.int64).reshape(-1),
        np.asarray(params, float).reshape(-1, 6),
        np.asarray(colors, float).reshape(-1),
    )


class Engine:
    """B arenas of one mission, N robots each, advanced one control step at a time.

    >>> eng = Engine(load_mission("aac"), n_arenas=4)
    >>> obs = eng.reset(seeds=[1, 2, 3, 4])          # (4, 20, 22) float32
    >>> obs = eng.step(np.ones((4, 20, 2)))           # all robots full speed ahead
    >>> eng.scores()                                  # F of each arena so far
    """

    def __init__(
        self,
        mission: Mission,
        n_arenas: int = 1,
        *,
        substeps: int = 2,
        sensor_noise: float = sensors.NOISE,
        wheel_noise: float = 0.05,
        message_loss: float = sensors.MESSAGE_LOSS,
    ):
        if n_arenas < 1:
            raise ValueError(f"n_arenas must be >= 1, got {n_arenas}.")
        if substeps < 1:
            raise ValueError(f"substeps must be >= 1, got {substeps}.")
        self.mission = mission
        self.n_arenas = n_arenas
        self.n_robots = mission.swarm_size
        self.substeps = substeps
        self.sensor_noise, self.wheel_noise, self.message_loss = sensor_noise, wheel_noise, message_loss
        self.segs, self.seg_heights = wall_faces(mission)
        self.patch_kinds, self.patch_params, self.patch_colors = _patch_arrays(mission)
        li = mission.light
        self.light = np.array([*li.position, li.intensity, float(li.on)] if li else [0, 0, 0, 1, 0], float)
        self.half_extent = mission.arena.circumradius + 0.1
        spacing = 2 * (mission.arena.circumradius + WALL_RADIUS) + 1.0
        cols = math.ceil(math.sqrt(n_arenas))
        b = np.arange(n_arenas)
        self.offsets = np.stack([(b % cols) * spacing, (b // cols) * spacing], -1).astype(float)  # (B, 2)
        B, N = n_arenas, self.n_robots
        self.positions = np.zeros((B, N, 2))
        self.headings = np.zeros((B, N))
        self.obs = np.zeros((B, N, OBS_SIZE), np.float32)
        self.patch_counts = np.zeros((B, len(mission.patches)), np.int64)
        self.patch_steps = np.zeros_like(self.patch_counts)
        self._ground_win = np.zeros((B, N, sensors.GROUND_WINDOW, 3))
        self._rab_ring = np.zeros((B, N, sensors.RAB_BUFFER, 2))
        self._vel = np.zeros((B * N, 3))
        self._force = np.zeros((B * N, 3))  # fx, fy, torque
        self._force_buf = pb.Buffer()
        self._force_buf.set_float_buf(self._force)
        self._now_buf = pb.Buffer()
        self._inertia = np.array([ROBOT_MASS, ROBOT_MASS, ROBOT_INERTIA])
        self._state_buf = pb.Buffer()
        self._fields_state = pb.BodyFields.ANGLE | pb.BodyFields.POSITION
        self._fields_vel = pb.BodyFields.VELOCITY | pb.BodyFields.ANGULAR_VELOCITY
        self._fields_force = pb.BodyFields.FORCE | pb.BodyFields.TORQUE
        self.keys = np.zeros(B, np.uint64)
        self.t = 0
        self.space: pymunk.Space | None = None

    # ---------------------------------------------------------------------------------------
    @property
    def done(self) -> bool:
        """True once the mission's duration has elapsed (a time limit: truncation)."""
        return self.t >= self.mission.steps

    def reset(
        self,
        seeds: int | Sequence[int],
        positions: np.ndarray | None = None,
        headings: np.ndarray | None = None,
    ) -> np.ndarray:
        """Start new runs. ``seeds``: one per arena, or one int spawning independent arena seeds.

        ``positions`` (B, N, 2) and ``headings`` (B, N), if given, replace the random start poses
        (arena-local coordinates). Returns the observations (B, N, 22). The space is rebuilt, so a
        run depends on its seed (and given poses) only.
        """
        if np.isscalar(seeds):
            ss = np.random.SeedSequence(int(seeds)).spawn(self.n_arenas)
            seeds = [int(s.generate_state(1)[0]) for s in ss]
        seeds = [int(s) for s in seeds]
        if len(seeds) != self.n_arenas:
            raise ValueError(f"reset needs one seed per arena ({self.n_arenas}), got {len(seeds)}.")
        for b, s in enumerate(seeds):
            rng = np.random.default_rng(s)
            self.positions[b], self.headings[b] = self._start_poses(rng)
            self.keys[b] = np.uint64(rng.integers(0, 2**63))
        shape = (self.n_arenas, self.n_robots)
        if positions is not None:
            positions = np.asarray(positions, float)
            if positions.shape != (*shape, 2):
                raise ValueError(f"positions must have shape {(*shape, 2)}, got {positions.shape}.")
            self.positions[:] = positions
        if headings is not None:
            headings = np.asarray(headings, float)
            if headings.shape != shape:
                raise ValueError(f"headings must have shape {shape}, got {headings.shape}.")
            self.headings[:] = headings
        self._build_space()
        self.t = 0
        self.patch_steps[:] = 0
        self._sense()
        return self.obs

    def step(self, actions: np.ndarray) -> np.ndarray:
        """Advance one control step with wheel commands (B, N, 2) in [-1, 1]; returns observations."""
        if self.space is None:
            raise EpisodeOverError("Call reset(seeds) before step().")
        if self.done:
            raise EpisodeOverError(f"The runs ended after {self.mission.steps} steps; call reset() to start new ones.")
        a = np.asarray(actions, dtype=float)
        if a.shape != (self.n_arenas, self.n_robots, 2):
            raise ActionError(
                f"actions must have shape (n_arenas, n_robots, 2) = ({self.n_arenas}, {self.n_robots}, 2), "
                f"got {a.shape}."
            )
        if np.isnan(a).any():
            raise ActionError("actions contain NaN; every wheel command must be a number in [-1, 1].")
        sensors.wheel_velocities(
            a, self.headings, self.keys, self.t, MAX_SPEED, WHEEL_DISTANCE, CONTROL_DT, self.wheel_noise, self._vel
        )
        dt = CONTROL_DT / self.substeps
        for _ in range(self.substeps):
            # Chipmunk moves bodies with last substep's solved velocity, then integrates forces and
            # solves contacts: a force that brings each body to its commanded velocity leaves the
            # contact solver the last word, so robots never push into walls or through each other.
            self._now_buf.clear()
            pb.get_space_bodies(self.space, self._fields_vel, self._now_buf)
            now = np.frombuffer(self._now_buf.float_buf(), dtype=np.float64)[: self._vel.size].reshape(-1, 3)
            np.subtract(self._vel, now, out=self._force)
            self._force *= self._inertia / dt
            pb.set_space_bodies(self.space, self._fields_force, self._force_buf)
            self.space.step(dt)
        self._read_state()
        self.t += 1
        self._sense()
        self.patch_steps += self.patch_counts
        return self.obs

    def scores(self) -> np.ndarray:
        """The mission's F of every arena (B,): so far for cumulative objectives, else of the current state."""
        return mission_scores(self.mission, self.positions, self.patch_steps)

    def outcome(self) -> RunOutcome:
        return RunOutcome(self.positions.copy(), self.headings.copy(), self.scores())

    # ---------------------------------------------------------------------------------------
    def _start_poses(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Area-uniform positions over the start disc, re-drawn while overlapping a robot or a wall."""
        m, N = self.mission, self.n_robots
        placed = np.empty((N, 2))
        k = 0
        for _ in range(1000):
            r = m.start.radius * np.sqrt(rng.random(4 * N))
            a = 2 * np.pi * rng.random(4 * N)
            cand = np.asarray(m.start.center) + np.stack([r * np.cos(a), r * np.sin(a)], -1)
            for p in cand[start_region_mask(m, cand)]:
                if k and (((placed[:k] - p) ** 2).sum(-1) < (2 * ROBOT_RADIUS) ** 2).any():
                    continue
                placed[k] = p
                k += 1
                if k == N:
                    return placed, 2 * np.pi * rng.random(N)
        raise RuntimeError(f"Could not place {N} robots in the start region of mission {m.name!r}.")

    def _build_space(self) -> None:
        space = pymunk.Space()
        space.collision_slop = COLLISION_SLOP
        static = space.static_body
        m = self.mission
        ring = m.arena.vertices() * (m.arena.apothem + WALL_RADIUS) / m.arena.apothem
        bodies = []
        for b in range(self.n_arenas):
            off = self.offsets[b]
            for i in range(len(ring)):
                seg = pymunk.Segment(static, tuple(ring[i] + off), tuple(ring[(i + 1) % len(ring)] + off), WALL_RADIUS)
                seg.friction = FRICTION
                space.add(seg)
            for o in m.obstacles:
                box = pymunk.Poly(static, [tuple(c + off) for c in o.corners()])
                box.friction = FRICTION
                space.add(box)
            for i in range(self.n_robots):
                body = pymunk.Body(ROBOT_MASS, ROBOT_INERTIA)
                body.position = tuple(self.positions[b, i] + off)
                body.angle = float(self.headings[b, i])
                shape = pymunk.Circle(body, ROBOT_RADIUS)
                shape.friction = FRICTION
                shape.elasticity = 0.0
                space.add(body, shape)
                bodies.append(body)
        self.space = space
        # pymunk.batch walks bodies in its native order: check it is ours (insertion order).
        ids = pb.Buffer()
        pb.get_space_bodies(space, pb.BodyFields.BODY_ID, ids)
        got = np.frombuffer(ids.int_buf(), dtype=np.int64)[: len(bodies)]
        if not np.array_equal(got, np.array([bd.id for bd in bodies], dtype=np.int64)):
            raise RuntimeError("pymunk.batch body order differs from insertion order; the engine needs updating.")

    def _read_state(self) -> None:
        self._state_buf.clear()
        pb.get_space_bodies(self.space, self._fields_state, self._state_buf)
        B, N = self.n_arenas, self.n_robots
        st = np.frombuffer(self._state_buf.float_buf(), dtype=np.float64)[: B * N * 3].reshape(B, N, 3)
        self.headings[:] = st[..., 0]
        self.positions[:] = st[..., 1:] - self.offsets[:, None, :]

    def _sense(self) -> None:
        sensors.sense(
            self.positions,
            self.headings,
            self.keys,
            self.t,
            self.segs,
            self.seg_heights,
            self.light,
            self.patch_kinds,
            self.patch_params,
            self.patch_colors,
            self.half_extent,
            self.sensor_noise,
            self.message_loss,
            self._ground_win,
            self._rab_ring,
            self.obs,
            self.patch_counts,
        )
