"""The vector face for learners with a shared policy, and the pieces every face shares.

Every robot of every arena is one entry of ONE batch: an engine of B arenas x N robots is seen as
``num_envs = B * N`` robots, in arena-major order (robot i of arena b is entry ``b * N + i``).
All of them run the same policy, as PPO with parameter sharing trains it.

    >>> env = SwarmVecEnv("aac", n_arenas=8, duration=10)
    >>> obs, info = env.reset(seed=0)                    # (160, 22) float32
    >>> obs, rew, term, trunc, info = env.step(policy(obs))   # actions (160, 2) in [-1, 1]

============  ==================================================================================
obs           float32 (B*N, 22): 8 proximity, 8 light, 3 ground, n, attraction x, y (SPEC §1)
actions       (B*N, 2) left and right wheel velocity in [-1, 1] (fractions of 0.12 m/s); values
              outside are clipped, wrong shape or NaN raise ActionError
rewards       float32 (B*N,): ``reward_fn``'s, every robot its arena's (B,) or its own (B, N)
terminated    bool (B*N,), always False: no mission ends early
truncated     bool (B*N,), True for every robot at the mission's time limit (all arenas together)
infos         dict of arrays; see ``SwarmVecEnv.step``
============  ==================================================================================

Autoreset, same step (the SB3 ``VecEnv`` convention): the step that reaches the time limit returns
``truncated`` all True, the *reset* observations of the next runs in ``obs``, and the final
observations in ``infos["final_obs"]``. Bootstrap from ``final_obs``: a time limit is a truncation,
not a terminal state. docs/vector_api.md lists every difference from the Gymnasium API.

Shared by the faces (PettingZoo, Gymnasium, this one): the mission's reward (``MissionReward``),
seed derivation (``ArenaSeeds``), observation bounds (``robot_observation_space``) and mission
resolution (``resolve_mission``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Protocol, TypeAlias

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode

from swarm_envs.engine import Engine
from swarm_envs.errors import ActionError, EpisodeOverError
from swarm_envs.mission import Mission, load_mission
from swarm_envs.observation import ATTRACTION, NEIGHBOURS, OBS_SIZE
from swarm_envs.sensors import RAB_BUFFER

# --- type aliases of the engine <-> faces seam ------------------------------------------------
MissionLike: TypeAlias = str | Path | Mission
"""A shipped mission's name ("aac"), the path of a mission .toml file, or a loaded Mission."""
Seed: TypeAlias = int | Sequence[int] | None
"""A reset seed: one int for the whole batch, one int per arena, or None for fresh entropy."""
RewardFn: TypeAlias = Callable[[Engine], np.ndarray]
"""Called after every engine step; returns the arenas' rewards (B,), which every robot of an arena
gets, or each robot's own (B, N). See ``MissionReward``."""
VecObs: TypeAlias = np.ndarray  # float32 (B*N, 22)
VecStepReturn: TypeAlias = tuple[VecObs, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]
"""(obs (B*N, 22), rewards (B*N,), terminated (B*N,), truncated (B*N,), infos)."""


class ResettableReward(Protocol):
    """A reward_fn with state: ``reset(engine)`` is called after every engine reset."""

    def __call__(self, engine: Engine) -> np.ndarray: ...

    def reset(self, engine: Engine) -> None: ...


# --- the mission's reward -----------------------------------------------------------------------


def is_cumulative(mission: Mission) -> bool:
    """Whether the mission's F sums a per-step count (AAC, SAC) rather than reading the final state."""
    return mission.objective.kind == "count" and mission.objective.cumulative


def mission_return(engine: Engine) -> np.ndarray:
    """The swarm's return so far, per arena (B,): the sum of ``MissionReward``'s rewards.

    Cumulative objectives (AAC, SAC): F so far. Final-state objectives (Homing, CFA): 0 until the
    run's last step, then F of the final state. At the end of a run it is F in every case.
    F of the final-state objectives is not computed before the end (CFA's costs milliseconds).
    """
    if is_cumulative(engine.mission) or engine.done:
        return engine.scores()
    return np.zeros(engine.n_arenas)


class MissionReward:
    """The default reward: the increment of ``mission_return`` at every step, per arena (B,).

    For AAC and SAC that is the number of robots on the target patch after the step (F's summand);
    for Homing and CFA it is 0 on every step but the last, which gets F. Either way a run's rewards
    sum to its F exactly. ``F`` holds the return after the last call (B,).
    """

    def __init__(self) -> None:
        self.F = np.zeros(0)

    def reset(self, engine: Engine) -> None:
        self.F = np.zeros(engine.n_arenas)

    def __call__(self, engine: Engine) -> np.ndarray:
        now = mission_return(engine)
        if self.F.shape != now.shape:  # called before reset(): the run started from 0
            self.F = np.zeros_like(now)
        reward = now - self.F
        self.F = now
        return reward


# --- seeds ----------------------------------------------------------------------------------------


class ArenaSeeds:
    """One ``numpy.random.Generator`` per arena; every engine reset draws each arena's next seed.

    ``seed(int)`` spawns the arenas' generators from ``SeedSequence(seed)`` (independent streams,
    not seed + i); ``seed([s0, s1, ...])`` gives arena b the generator Gymnasium's ``reset(seed=sb)``
    would give a single env, so arena b of a batch replays the single env seeded with sb;
    ``seed(None)`` draws fresh entropy. The engine seed of a run is ``generator.integers(2**63)``.
    """

    def __init__(self, n_arenas: int):
        self.n_arenas = n_arenas
        self.rngs: list[np.random.Generator] | None = None

    def seed(self, seed: Seed) -> None:
        B = self.n_arenas
        if seed is None or isinstance(seed, (int, np.integer)):
            children = np.random.SeedSequence(None if seed is None else int(seed)).spawn(B)
            self.rngs = [np.random.Generator(np.random.PCG64(c)) for c in children]
            return
        seeds = list(seed)
        if len(seeds) != B or not all(isinstance(s, (int, np.integer)) for s in seeds):
            raise ValueError(f"seed must be an int, None, or a list of {B} ints (one per arena); got {seed!r}.")
        self.rngs = [seeding.np_random(int(s))[0] for s in seeds]

    def next(self) -> list[int]:
        """The engine seeds of the next runs, one per arena (seeding from entropy if never seeded)."""
        if self.rngs is None:
            self.seed(None)
        return [engine_seed(rng) for rng in self.rngs]


def engine_seed(rng: np.random.Generator) -> int:
    """The engine seed of one run, drawn from a face's generator (Gymnasium's ``np_random``)."""
    return int(rng.integers(2**63))


# --- spaces and missions -----------------------------------------------------------------------


def observation_bounds(n_robots: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-robot observation bounds (22,), (22,), float32.

    Proximity, light and ground are clipped to [0, 1]. n counts the distinct robots heard in the
    step: [0, N - 1]. Each attraction component sums at most N - 1 messages per step over the
    RAB_BUFFER = 10 kept steps, each of length 1 / (1 + range_cm) <= 1: [-10 (N - 1), 10 (N - 1)].
    """
    low = np.zeros(OBS_SIZE, np.float32)
    high = np.ones(OBS_SIZE, np.float32)
    others = max(n_robots - 1, 0)
    high[NEIGHBOURS] = others
    high[ATTRACTION] = RAB_BUFFER * others
    low[ATTRACTION] = -RAB_BUFFER * others
    return low, high


def robot_observation_space(n_robots: int) -> spaces.Box:
    """One robot's observation space: Box (22,) float32 with the bounds of ``observation_bounds``."""
    low, high = observation_bounds(n_robots)
    return spaces.Box(low, high, dtype=np.float32)


def robot_action_space() -> spaces.Box:
    """One robot's action space: Box(-1, 1, (2,), float32), left and right wheel."""
    return spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)


def resolve_mission(mission: MissionLike = "aac", mission_file: str | Path | None = None, **overrides: Any) -> Mission:
    """The Mission a face runs: ``mission_file`` (a path) if given, else ``mission``, with overrides.

    ``overrides`` go to ``load_mission`` (duration, swarm_size, ...); an unknown one raises
    MissionError listing the allowed keys.
    """
    return load_mission(mission_file if mission_file is not None else mission, **overrides)


def check_actions(actions: Any, shape: tuple[int, ...], what: str = "actions") -> np.ndarray:
    """Actions as a float array of ``shape``, clipped to [-1, 1]; ActionError on a wrong shape or NaN."""
    try:
        a = np.asarray(actions, dtype=float)
    except (TypeError, ValueError):
        got = type(actions).__name__
        raise ActionError(f"{what} must be numbers in [-1, 1] of shape {shape}, got {got}.") from None
    if a.shape != shape:
        raise ActionError(f"{what} must have shape {shape} (left, right wheel in [-1, 1]), got shape {a.shape}.")
    if np.isnan(a).any():
        raise ActionError(f"{what} contain NaN; every wheel command must be a number in [-1, 1].")
    return np.clip(a, -1.0, 1.0)


# --- the learner face ---------------------------------------------------------------------------


class SwarmVecEnv:
    """B arenas x N robots as one batch of B*N robots sharing a policy (see the module's docs).

    Args:
        mission: a shipped mission's name, a mission .toml path or a Mission.
        n_arenas: B, the arenas stepped together in one engine.
        reward_fn: ``reward_fn(engine) -> (B,) or (B, N)`` called after every step, e.g. the mission's
            reward plus potential-based shaping: (B,) gives every robot of arena b reward b, (B, N)
            gives each robot its own (``designers.ppo`` credits robots this way); it reads
            ``engine.positions`` (B, N, 2), ``engine.headings``, ``engine.obs``, ``engine.t``,
            ``engine.done``, ``engine.scores()``. If it has a ``reset(engine)`` method, that is called
            after every engine reset (to store the start's potential). Default: ``MissionReward()``.
        seed: seeds the first ``reset()`` if that gets none (see ``reset``).
        substeps: physics steps per control step (Engine's default 2).
        **overrides: mission overrides for ``load_mission`` (duration, swarm_size).
    """

    metadata: dict[str, Any] = {
        "autoreset_mode": AutoresetMode.SAME_STEP,  # see docs/vector_api.md: final obs in infos["final_obs"]
        "render_modes": ["rgb_array"],
        "render_fps": 10,
    }

    def __init__(
        self,
        mission: MissionLike = "aac",
        n_arenas: int = 8,
        *,
        reward_fn: RewardFn | None = None,
        seed: int | None = None,
        substeps: int = 2,
        **overrides: Any,
    ):
        if not isinstance(n_arenas, (int, np.integer)) or n_arenas < 1:
            raise ValueError(f"n_arenas must be an int >= 1, got {n_arenas!r}.")
        if reward_fn is not None and not callable(reward_fn):
            raise TypeError(f"reward_fn must be callable as reward_fn(engine) -> (B,) or (B, N), got {reward_fn!r}.")
        self.mission = resolve_mission(mission, **overrides)
        self.engine = Engine(self.mission, int(n_arenas), substeps=substeps)
        self.n_arenas = self.engine.n_arenas
        self.n_robots = self.engine.n_robots
        self.num_envs = self.n_arenas * self.n_robots
        self.reward_fn: RewardFn = reward_fn if reward_fn is not None else MissionReward()
        self.single_observation_space = robot_observation_space(self.n_robots)
        self.single_action_space = robot_action_space()
        self.arena_of = np.repeat(np.arange(self.n_arenas), self.n_robots)  # (B*N,) arena of each entry
        self._seeds = ArenaSeeds(self.n_arenas)
        self._pending_seed = seed
        self._ready = False

    # -----------------------------------------------------------------------------------------
    def reset(self, seed: Seed = None) -> tuple[VecObs, dict[str, Any]]:
        """Start new runs in every arena; returns obs (B*N, 22) and infos ({"seeds": engine seeds (B,)}).

        ``seed``: an int (arena generators spawned from ``SeedSequence(seed)``), one int per arena,
        or None (the constructor's seed the first time, else the generators go on: every later
        reset, the automatic ones included, draws fresh runs from them).
        """
        if seed is None and self._pending_seed is not None:
            seed = self._pending_seed
        self._pending_seed = None
        if seed is not None or self._seeds.rngs is None:
            self._seeds.seed(seed)
        obs, seeds = self._reset_engine()
        self._ready = True
        return obs, {"seeds": seeds}

    def step(self, actions: np.ndarray) -> VecStepReturn:
        """Advance every arena one control step with actions (B*N, 2).

        infos (arrays): ``"F"`` (B,) the mission's return so far of each arena's current run
        (``mission_return``); on the step that reaches the time limit, also ``"final_obs"``
        (B*N, 22) the last observations of the runs that ended, ``"final_F"`` (B,) their F,
        ``"final_positions"`` (B, N, 2) and ``"seeds"`` (B,) the engine seeds of the new runs,
        whose first observations ``obs`` holds.
        """
        if not self._ready:
            raise EpisodeOverError("Call reset() before step(); the vector env has no runs yet.")
        a = check_actions(actions, (self.num_envs, 2))
        eng = self.engine
        eng.step(a.reshape(self.n_arenas, self.n_robots, 2))
        reward = np.asarray(self.reward_fn(eng), dtype=np.float32)
        if reward.shape == (self.n_arenas,):
            rewards = np.repeat(reward, self.n_robots)
        elif reward.shape == (self.n_arenas, self.n_robots):
            rewards = reward.reshape(-1).copy()  # never a view of the reward_fn's own array
        else:
            raise ValueError(
                f"reward_fn must return one reward per arena, shape ({self.n_arenas},), or per robot, "
                f"shape ({self.n_arenas}, {self.n_robots}); got {reward.shape}."
            )
        terminated = np.zeros(self.num_envs, bool)
        truncated = np.full(self.num_envs, eng.done)
        F = self.reward_fn.F.copy() if isinstance(self.reward_fn, MissionReward) else mission_return(eng)
        infos: dict[str, Any] = {"F": F}
        if eng.done:
            # All arenas share the duration, so they end together: reset the whole engine now.
            infos["final_obs"] = eng.obs.reshape(self.num_envs, OBS_SIZE).copy()
            infos["final_F"] = F.copy()  # at the end the return is F (mission_return), no recomputation
            infos["final_positions"] = eng.positions.copy()
            obs, infos["seeds"] = self._reset_engine()
        else:
            obs = eng.obs.reshape(self.num_envs, OBS_SIZE).copy()
        return obs, rewards, terminated, truncated, infos

    def render(self, arena: int = 0, size: int = 480) -> np.ndarray:
        """An RGB frame (size, size, 3) uint8 of one arena (``render.render_frame``)."""
        from swarm_envs.render import render_frame

        return render_frame(self.engine, arena, size)

    def close(self) -> None:
        """Nothing to release (no window, no process); present for the usual API."""

    # -----------------------------------------------------------------------------------------
    def _reset_engine(self) -> tuple[VecObs, np.ndarray]:
        seeds = self._seeds.next()
        obs = self.engine.reset(seeds).reshape(self.num_envs, OBS_SIZE).copy()
        reset = getattr(self.reward_fn, "reset", None)
        if callable(reset):
            reset(self.engine)
        return obs, np.array(seeds, dtype=np.int64)

    def __repr__(self) -> str:
        return f"SwarmVecEnv({self.mission.name!r}, n_arenas={self.n_arenas}, n_robots={self.n_robots})"
