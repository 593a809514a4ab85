"""PPO (Stable-Baselines3) with parameter sharing: the reinforcement-learning baseline designer.

One network drives every robot. The engine's B arenas x N robots are one SB3 ``VecEnv`` of
``num_envs = B * N`` robots (``SwarmSB3VecEnv``, over ``swarm_envs.vector.SwarmVecEnv``); PPO collects
``n_steps`` control steps of all of them per rollout and updates the shared policy.

    >>> from designers.ppo import make_sb3_env
    >>> from stable_baselines3 import PPO
    >>> env = make_sb3_env("homing", n_arenas=8, duration=20)      # 160 robots, shaped F as reward
    >>> model = PPO("MlpPolicy", env, n_steps=100, batch_size=1600).learn(50_000)
    >>> model.save("homing_ppo.zip")        # a controller: PPOPolicySpec("/abs/path/homing_ppo.zip")

The pieces, top to bottom:

- **Rewards from objectives** (``objective_reward``): every reward here is a potential difference
  ``r_t = Phi(s_t) - Phi(s_{t-1})`` per arena, Phi = the design objective evaluated on the run so far.
  For a cumulative objective (AAC's, SAC's F) Phi is F so far, so r_t is the per-step increment of F.
  For a final-state objective (Homing's and CFA's F, the IRL reward ``FinalStateObjective`` w . phi)
  Phi is the objective of the *current* positions: a dense potential-based shaping (Ng et al. 1999)
  whose sum over a run telescopes to ``objective(final state) - objective(start state)``. The start
  term does not depend on the policy, so with gamma = 1 the optimal policies are exactly those of the
  final-state objective. We use the gamma = 1 form ``Phi(s') - Phi(s)`` (not ``gamma Phi(s') - Phi(s)``)
  so that a run's rewards sum to the objective exactly; PPO discounts with ``PPOConfig.gamma`` < 1,
  under which the invariance holds only approximately (the learner values reaching a good state
  early, and a potential lost late costs less than one lost early). CFA's coverage costs ~6 ms per
  arena on its 2 cm grid, so between the first and the last step Phi uses a coarser grid
  (``PPOConfig.coverage_grid``, 10 cm: within ~0.3 cm of the exact value); Phi at t = 0 and at the
  last step is exact, so the telescoping sum is exactly F(final) - F(start). Phi may depend on t
  (the time is part of the state of a finite-horizon run), so this is still potential-based shaping.
- **The SB3 VecEnv** (``SwarmSB3VecEnv``): SB3's ``(obs, rewards, dones, infos)`` with time limits as
  truncations: at the mission's end ``dones`` is True for every robot and each info holds
  ``TimeLimit.truncated = True`` and ``terminal_observation`` (that robot's final observation), so
  SB3 bootstraps through the time limit; ``obs`` already holds the new runs' first observations.
  Each robot gets the reward its reward_fn gives it (see *Credit* below); an arena's ``episode``
  return is the mean return of its robots.
- **Credit** (``PPOConfig.credit``): the rewards of an arena's N robots always sum to the arena's
  reward. With ``"robot"`` (the default) each robot is rewarded for its own term of an objective
  that sums over robots, a ``count`` (Homing: +1 when it enters the home disc, -1 when it leaves;
  AAC, SAC: +1 for each step it spends on the target); an objective that is no such sum (CFA's
  coverage, the IRL reward w . phi) is split equally, reward / N to each robot, as ``"swarm"``
  does for every objective. Shared credit hides which robot earned a reward among twenty: after
  300 Homing runs with gSDE, median F 16.5 (per robot) against 6.0 (shared) on fresh seeds
  (``benchmarks/ppo_ablation.py``).
- **Exploration** (``PPOConfig.use_sde``, ``learn_std``): SB3's generalised state-dependent
  exploration (gSDE), whose noise is a function of the state redrawn every ``sde_sample_freq``
  steps, at a fixed scale. Independent N(0, 1) noise on each step's wheel speeds makes a robot
  jitter in place: over a 180 s Homing run such robots moved 0.18 m from their start (median; 0.55 m
  at most), and none reached the disc, so there was nothing to learn from; with gSDE robots drive
  arcs. When PPO also trained the noise's scale (SB3's default), it shrank within a few hundred runs
  and Homing's policy forgot how to find the disc (1,000 runs: median F 0 on fresh seeds); an
  entropy bonus of 0.01 instead made it grow until AAC's policy was back near its untrained F.
- **The controller family "ppo"** (``PPOPolicySpec``, ``PPOPolicy``): a saved SB3 model file, run with
  one batched ``model.predict(obs.reshape(-1, 22), deterministic=True)`` per control step.
- **The designer** (``design``, ``PPOConfig``): budget in simulation runs, checkpoints, resume.
"""

from __future__ import annotations

import logging
import math
import multiprocessing
import os
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.utils import set_random_seed
from stable_baselines3.common.vec_env import VecEnv, VecNormalize
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvStepReturn
from tqdm.auto import tqdm

from designers.base import (
    Actions,
    DesignResult,
    MissionObjective,
    Objective,
    Observations,
    RunOutcome,
    check_json_keys,
    check_observations,
    check_reset,
    register_family,
)
from designers.store import open_design
from swarm_envs.engine import Engine
from swarm_envs.errors import ControllerError, DesignError
from swarm_envs.mission import Mission
from swarm_envs.objectives import coverage_points, on_patch
from swarm_envs.observation import OBS_SIZE
from swarm_envs.vector import MissionLike, Seed, SwarmVecEnv, resolve_mission

logger = logging.getLogger(__name__)

__all__ = [
    "PotentialReward",
    "MissionPotential",
    "PositionsPotential",
    "OutcomePotential",
    "objective_reward",
    "coverage_estimate",
    "SwarmSB3VecEnv",
    "make_sb3_env",
    "PPOPolicySpec",
    "PPOPolicy",
    "load_model",
    "PPOConfig",
    "design",
]

COVERAGE_GRID = 0.1  # m: the grid of CFA's shaping potential between the first and the last step
CREDITS = ("robot", "swarm")  # how an arena's reward is shared among its robots (see PPOConfig.credit)
# What must match for resume=True to continue a design (the budget may grow).
_SAME_DESIGN = ("designer", "mission", "objective", "seed", "config")


# --------------------------------------------------------------------------------------------
# Rewards from objectives: r_t = Phi(s_t) - Phi(s_{t-1}), usable as SwarmVecEnv's reward_fn
# --------------------------------------------------------------------------------------------


class PotentialReward:
    """A ``SwarmVecEnv`` reward_fn: each robot's increment of a potential Phi at every step, (B, N).

    ``reset(engine)`` (called after every engine reset) stores Phi of the start; each call returns
    ``Phi(now) - Phi(previous step)``, so a run's rewards sum to ``Phi(final) - Phi(start)``.
    Subclasses define ``potential(engine)``: per robot (B, N), each robot's term of Phi, or per
    arena (B,), whose increment is split equally among the arena's robots (1/N each); either way
    the robots' rewards sum to the arena's. Attributes after a call: ``start`` and ``value``, Phi
    of the run's start and of now, and ``final_value`` (B,) the arenas' Phi of the last run's final
    state (set on the step that ends it). Instances are plain picklable objects.
    """

    def __init__(self) -> None:
        self.start: np.ndarray | None = None
        self.value: np.ndarray | None = None
        self.final_value: np.ndarray | None = None

    def potential(self, engine: Engine) -> np.ndarray:
        raise NotImplementedError

    def _phi(self, engine: Engine) -> np.ndarray:
        phi = np.asarray(self.potential(engine), dtype=float)
        B, N = engine.n_arenas, engine.n_robots
        if phi.shape not in ((B,), (B, N)):
            raise ValueError(
                f"{type(self).__name__}.potential must return one value per arena, shape ({B},), "
                f"or per robot, shape ({B}, {N}); got {phi.shape}."
            )
        return phi

    def reset(self, engine: Engine) -> None:
        self.start = self._phi(engine)
        self.value = self.start.copy()

    def __call__(self, engine: Engine) -> np.ndarray:
        if self.value is None or self.value.shape[0] != engine.n_arenas:
            raise RuntimeError(
                f"{type(self).__name__} was called before reset(engine): the start's potential is unknown. "
                "SwarmVecEnv calls reset after every engine reset; call it yourself when stepping an Engine."
            )
        phi = self._phi(engine)
        reward = phi - self.value
        self.value = phi
        if engine.done:
            self.final_value = phi.sum(-1) if phi.ndim == 2 else phi.copy()
        if reward.ndim == 1:  # an arena's potential: each robot gets an equal share
            reward = np.repeat(reward[:, None] / engine.n_robots, engine.n_robots, axis=1)
        return reward


class MissionPotential(PotentialReward):
    """Phi = the mission's own F of the run so far (``engine.scores()``).

    Cumulative F (AAC, SAC): F so far, so each reward is F's per-step summand (robots on the target).
    Final-state F (Homing, CFA): F of the current positions, a dense shaping whose sum over a run
    is F - F(start). For CFA's coverage, steps strictly between the start and the end use
    ``coverage_estimate`` on a ``coverage_grid`` grid (cheap); t = 0 and the last step are exact.

    ``per_robot``: a count F is a sum over robots, so Phi is given per robot: robot i's term is 1
    while it is on the patch (final-state counts), or the steps it has spent there so far
    (cumulative counts). The robots' Phi sum to F, so their rewards sum to the arena's.
    """

    def __init__(self, coverage_grid: float = COVERAGE_GRID, *, per_robot: bool = False) -> None:
        super().__init__()
        self.coverage_grid = float(coverage_grid)
        self.per_robot = bool(per_robot)
        self._robot_steps: np.ndarray | None = None  # (B, N) steps on the patch so far (cumulative counts)
        self._counted_t = -1  # the engine step _robot_steps includes

    def potential(self, engine: Engine) -> np.ndarray:
        mission, obj = engine.mission, engine.mission.objective
        if self.per_robot and obj.kind == "count":
            on = on_patch(mission, engine.positions, obj.patch).astype(float)  # (B, N)
            if not obj.cumulative:
                return on
            if engine.t == 0 or self._robot_steps is None:
                self._robot_steps = np.zeros_like(on)
            elif engine.t != self._counted_t:  # count each step once, however often Phi is asked
                self._robot_steps = self._robot_steps + on
            self._counted_t = engine.t
            return self._robot_steps
        if obj.kind == "coverage" and 0 < engine.t < mission.steps:
            return coverage_estimate(mission, engine.positions, self.coverage_grid)
        return engine.scores()


class PositionsPotential(PotentialReward):
    """Phi = ``objective.of_positions(engine.positions)``, e.g. ``FinalStateObjective`` (w . phi)."""

    def __init__(self, objective: Any) -> None:
        super().__init__()
        self.objective = objective

    def potential(self, engine: Engine) -> np.ndarray:
        return self.objective.of_positions(engine.positions)


class OutcomePotential(PotentialReward):
    """Phi = ``objective(RunOutcome of the run so far)``, for any ``designers.base.Objective``.

    The outcome holds the current positions and headings and ``engine.scores()`` (F so far). This
    is the generic fallback; it computes F every step, which is slow for CFA.
    """

    def __init__(self, objective: Objective) -> None:
        super().__init__()
        self.objective = objective

    def potential(self, engine: Engine) -> np.ndarray:
        outcome = RunOutcome(engine.positions.copy(), engine.headings.copy(), engine.scores())
        return self.objective(outcome)


def objective_reward(
    objective: Objective | None = None, *, coverage_grid: float = COVERAGE_GRID, credit: str = "robot"
) -> PotentialReward:
    """The reward_fn that makes a run's rewards sum to ``objective``'s value minus its start value.

    ``None`` or a ``MissionObjective``: ``MissionPotential`` (F's increments; shaped F for final-state
    missions), per robot for count objectives when ``credit="robot"``. An objective with
    ``of_positions`` (``FinalStateObjective``): ``PositionsPotential``. Any other objective:
    ``OutcomePotential``. Those two are split equally among the robots (``credit="swarm"``).
    """
    if credit not in CREDITS:
        raise DesignError(f"credit must be one of {CREDITS}, got {credit!r}.")
    if objective is None or isinstance(objective, MissionObjective):
        return MissionPotential(coverage_grid, per_robot=credit == "robot")
    if callable(getattr(objective, "of_positions", None)):
        return PositionsPotential(objective)
    if callable(objective):
        return OutcomePotential(objective)
    raise DesignError(f"objective must be a designers.base Objective (callable on a RunOutcome), got {objective!r}.")


def coverage_estimate(mission: Mission, positions: np.ndarray, spacing: float = COVERAGE_GRID) -> np.ndarray:
    """CFA's 250 - E[d] (cm) of positions (B, N, 2) -> (B,), on a ``spacing`` grid (exact F: 2 cm).

    The same rule as ``swarm_envs.objectives.coverage_score`` (robots on excluded patches do not
    count, distances capped), vectorised over arenas.
    """
    obj = mission.objective
    positions = np.asarray(positions, dtype=float)
    counted = np.ones(positions.shape[:-1], bool)
    for p in obj.exclude:
        counted &= ~on_patch(mission, positions, p)
    pts = coverage_points(mission.arena, float(spacing))  # (M, 2)
    # |p - r|^2 = |p|^2 + |r|^2 - 2 p.r, as one matmul over arenas: (B, N, M)
    d2 = (positions**2).sum(-1)[..., None] + (pts**2).sum(-1)[None, None, :] - 2.0 * positions @ pts.T
    d2 = np.where(counted[..., None], d2, np.inf)
    cap = obj.cap / 100.0
    d = np.sqrt(np.maximum(d2.min(axis=1), 0.0))  # (B, M); inf where no robot counts
    return obj.cap - 100.0 * np.minimum(d, cap).mean(axis=-1)


# --------------------------------------------------------------------------------------------
# The SB3 VecEnv over SwarmVecEnv
# --------------------------------------------------------------------------------------------


class SwarmSB3VecEnv(VecEnv):
    """A ``SwarmVecEnv`` (B arenas x N robots) as an SB3 ``VecEnv`` of ``num_envs = B * N`` robots.

    Entry k is robot ``k % N`` of arena ``k // N`` (arena-major), all sharing one policy.
    Observation space Box(22,) (``robot_observation_space``), action space Box(-1, 1, (2,)).

    ``step_wait`` returns SB3's ``(obs, rewards, dones, infos)``. ``dones`` is True only at the
    mission's time limit, for every robot at once; then every ``infos[k]`` holds
    ``"terminal_observation"`` (robot k's last observation) and ``"TimeLimit.truncated": True`` (the
    run was cut by the time limit, not terminated: SB3 bootstraps from the terminal observation), and
    ``obs`` holds the new runs' first observations (the engine was reset on the same step). The info
    of the first robot of each arena (k = b * N) also gets ``"episode"`` = {"r": return (the mean
    return of the arena's robots), "l": length,
    "t": seconds} as SB3's ``Monitor`` writes it, so ``ep_info_buffer`` and ``rollout/ep_rew_mean``
    count arena-runs, not robots.

    Every finished arena-run is also appended to ``finished`` (a list of dicts: ``return`` the mean
    return of its robots, ``F`` the mission's F, ``objective`` the reward's potential at the end, the design
    objective's value, if the reward_fn has ``final_value``); callers drain it.

    Seeds: ``seed(s)`` stages ``s`` for the next ``reset()``, as SB3 does, but the batch is seeded as
    ``SwarmVecEnv.reset(seed=s)`` (``SeedSequence(s).spawn(B)``, independent streams, not s + k);
    later runs (autoresets) draw from those generators. ``last_seeds`` holds the engine seeds of the
    current runs (one per arena).

    The B * N "envs" are views of ONE environment: ``get_attr``/``env_method`` act on the shared
    ``SwarmVecEnv`` once and return its answer for every index asked; ``set_attr`` sets it on the
    shared env and refuses a strict subset of indices (robots cannot differ).
    """

    def __init__(self, env: SwarmVecEnv) -> None:
        if not isinstance(env, SwarmVecEnv):
            raise TypeError(f"SwarmSB3VecEnv wraps a swarm_envs.vector.SwarmVecEnv, got {type(env).__name__}.")
        self.env = env
        self.n_arenas, self.n_robots = env.n_arenas, env.n_robots
        self.finished: list[dict[str, float]] = []
        self.last_seeds = np.zeros(self.n_arenas, np.int64)
        self._actions: np.ndarray | None = None
        self._staged_seed: Seed = None
        self._ep_return = np.zeros(self.n_arenas)
        self._ep_len = 0
        self._ep_t0 = time.perf_counter()
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)

    # ---- SB3 VecEnv ----------------------------------------------------------------------
    def reset(self) -> np.ndarray:
        """First observations (B*N, 22) of new runs in every arena (seeded by a staged ``seed``, if any)."""
        seed, self._staged_seed = self._staged_seed, None
        obs, infos = self.env.reset(seed=seed)
        self.last_seeds = np.asarray(infos["seeds"], np.int64)
        self.reset_infos = [{} for _ in range(self.num_envs)]
        self._start_episode()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise RuntimeError("step_wait() called without step_async(actions).")
        actions, self._actions = self._actions, None
        obs, rew, terminated, truncated, infos = self.env.step(actions.reshape(self.num_envs, 2))
        self._ep_return += rew.reshape(self.n_arenas, self.n_robots).mean(1, dtype=float)
        self._ep_len += 1
        dones = terminated | truncated
        sb3_infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        if dones.any():
            final_obs = infos["final_obs"]
            for k in np.flatnonzero(dones):
                sb3_infos[k]["terminal_observation"] = final_obs[k]
                sb3_infos[k]["TimeLimit.truncated"] = bool(truncated[k] and not terminated[k])
            final_value = getattr(self.env.reward_fn, "final_value", None)
            elapsed = time.perf_counter() - self._ep_t0
            for b in range(self.n_arenas):
                ret = float(self._ep_return[b])
                sb3_infos[b * self.n_robots]["episode"] = {"r": ret, "l": self._ep_len, "t": round(elapsed, 6)}
                self.finished.append(
                    {
                        "return": ret,
                        "F": float(infos["final_F"][b]),
                        "objective": float(final_value[b]) if final_value is not None else float(infos["final_F"][b]),
                    }
                )
            self.last_seeds = np.asarray(infos["seeds"], np.int64)
            self._start_episode()
        return obs, rew, dones, sb3_infos

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Stage ``seed`` for the next ``reset()`` (None: a fresh one from entropy); returns it per robot."""
        if seed is None:
            seed = int(np.random.SeedSequence().generate_state(1)[0])
        self._staged_seed = int(seed)
        return [self._staged_seed] * self.num_envs

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        n = len(list(self._get_indices(indices)))
        if attr_name == "render_mode":  # rendering is on demand (render()), never a window
            return [getattr(self.env, "render_mode", None)] * n
        return [getattr(self.env, attr_name)] * n

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        idx = set(self._get_indices(indices))
        if idx != set(range(self.num_envs)):
            raise ValueError(
                f"set_attr({attr_name!r}) on {len(idx)} of {self.num_envs} robots: every robot is a view of one "
                "shared SwarmVecEnv, so an attribute can only be set for all of them (indices=None)."
            )
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **method_kwargs: Any):
        n = len(list(self._get_indices(indices)))
        result = getattr(self.env, method_name)(*method_args, **method_kwargs)
        return [result] * n

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False] * len(list(self._get_indices(indices)))

    def render(self, mode: str | None = None, arena: int = 0, size: int = 480) -> np.ndarray:  # type: ignore[override]
        """An RGB frame (size, size, 3) of one arena (``SwarmVecEnv.render``)."""
        return self.env.render(arena=arena, size=size)

    # ---- helpers ---------------------------------------------------------------------------
    def _start_episode(self) -> None:
        self._ep_return[:] = 0.0
        self._ep_len = 0
        self._ep_t0 = time.perf_counter()

    def drain_finished(self) -> list[dict[str, float]]:
        """The finished arena-runs since the last drain (and forget them)."""
        out, self.finished = self.finished, []
        return out

    def __repr__(self) -> str:
        return f"SwarmSB3VecEnv({self.env!r})"


def make_sb3_env(
    mission: MissionLike = "homing",
    objective: Objective | None = None,
    n_arenas: int = 8,
    *,
    reward_fn: Callable[[Engine], np.ndarray] | None = None,
    seed: int | None = None,
    credit: str = "robot",
    coverage_grid: float = COVERAGE_GRID,
    **overrides: Any,
) -> SwarmSB3VecEnv:
    """An SB3 VecEnv of ``n_arenas`` x N robots of ``mission`` (overrides: duration, swarm_size, ...).

    The reward is ``reward_fn`` if given, else ``objective_reward(objective, credit=credit)``: the
    mission's F (its increments, or its potential-based shaping for final-state missions) when
    ``objective`` is None, each robot credited with its own share. ``seed`` seeds the first reset.
    """
    if reward_fn is None:
        reward_fn = objective_reward(objective, coverage_grid=coverage_grid, credit=credit)
    env = SwarmVecEnv(mission, n_arenas, reward_fn=reward_fn, seed=seed, **overrides)
    return SwarmSB3VecEnv(env)


# --------------------------------------------------------------------------------------------
# The controller family "ppo": a saved SB3 model, run deterministically on every robot
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PPOPolicySpec:
    """A PPO controller: the path of an SB3 model file (``PPO.save``'s .zip).

    Its JSON form is ``{"family": "ppo", "model_path": "/abs/path/model.zip"}``. A relative path is
    read relative to the current directory, so designs write absolute paths: moving a design
    directory means editing controller.json's ``model_path``.
    """

    model_path: str
    family: ClassVar[str] = "ppo"

    def to_json(self) -> dict[str, Any]:
        return {"model_path": str(self.model_path)}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> PPOPolicySpec:
        """Inverse of ``to_json``; ControllerError naming the key, or the model file that is missing."""
        check_json_keys(data, ["model_path"], "a ppo controller")
        path = data.get("model_path")
        if not isinstance(path, str) or not path:
            raise ControllerError(
                f"A ppo controller needs 'model_path': the path of a Stable-Baselines3 PPO .zip; got {path!r}."
            )
        if not Path(path).is_file():
            raise ControllerError(
                f"The ppo controller's model file {path} does not exist. Point 'model_path' to the model.zip of a "
                "design directory (swarm-demo design MISSION --designer ppo --out DIR writes DIR/model.zip)."
            )
        return cls(path)


UNTRAINED_MODEL = "untrained.zip"  # in the design directory, beside model.zip

_MODELS: dict[str, tuple[tuple[int, int], PPO]] = {}


def load_model(path: str | Path) -> PPO:
    """The SB3 PPO model saved at ``path``, on the CPU; cached per path (reloaded if the file changed).

    In a worker process (an evaluator's pool) torch is limited to one thread: the pool already puts
    one process on every core.
    """
    p = Path(path)
    try:
        st = p.stat()
    except OSError:
        raise ControllerError(
            f"The ppo controller's model file {p} does not exist; was the design directory moved or deleted?"
        ) from None
    key = (st.st_mtime_ns, st.st_size)
    hit = _MODELS.get(str(p))
    if hit is not None and hit[0] == key:
        return hit[1]
    if multiprocessing.parent_process() is not None:
        torch.set_num_threads(1)
    try:
        model = PPO.load(p, device="cpu")
    except Exception as e:  # a foreign or truncated file: name it
        raise ControllerError(
            f"{p}: cannot load it as a Stable-Baselines3 PPO model ({type(e).__name__}: {e})."
        ) from None
    obs_shape = getattr(model.observation_space, "shape", None)
    act_shape = getattr(model.action_space, "shape", None)
    if obs_shape != (OBS_SIZE,) or act_shape != (2,):
        raise ControllerError(
            f"{p}: the model maps observations of shape {obs_shape} to actions of shape {act_shape}; a robot "
            f"controller maps ({OBS_SIZE},) observations to (2,) wheel commands."
        )
    if len(_MODELS) >= 16:
        _MODELS.clear()
    _MODELS[str(p)] = (key, model)
    return model


class PPOPolicy:
    """Runs ``specs[b]`` (a saved model) in arena b: one ``model.predict`` per model and control step.

    Deterministic (the Gaussian's mean, clipped to [-1, 1]) and stateless, so ``reset``'s seeds are
    not used. Arenas sharing a model (the usual case: one spec for the whole batch) are predicted in
    one call on their (B * N, 22) observations.
    """

    def __init__(self, specs: Sequence[PPOPolicySpec]) -> None:
        if len(specs) == 0:
            raise ControllerError("PPOPolicy needs at least one controller (one per arena).")
        for s in specs:
            if not isinstance(s, PPOPolicySpec):
                raise ControllerError(f"PPOPolicy runs PPOPolicySpec controllers only, got {type(s).__name__}.")
        self.specs = list(specs)
        groups: dict[str, list[int]] = {}
        for b, s in enumerate(self.specs):
            groups.setdefault(str(s.model_path), []).append(b)
        self.groups = [(path, np.asarray(idx)) for path, idx in groups.items()]
        self.models = {path: load_model(path) for path, _ in self.groups}
        self.n_robots: int | None = None

    def reset(self, n_robots: int, seeds: Sequence[int]) -> None:
        check_reset(seeds, len(self.specs))
        self.n_robots = int(n_robots)

    def act(self, obs: Observations) -> Actions:
        obs = np.asarray(obs, dtype=np.float32)
        B = len(self.specs)
        check_observations(obs, B, self.n_robots)
        N = obs.shape[1]
        if len(self.groups) == 1:
            actions, _ = self.models[self.groups[0][0]].predict(obs.reshape(-1, OBS_SIZE), deterministic=True)
            return np.asarray(actions, np.float32).reshape(B, N, 2)
        out = np.empty((B, N, 2), np.float32)
        for path, idx in self.groups:
            a, _ = self.models[path].predict(obs[idx].reshape(-1, OBS_SIZE), deterministic=True)
            out[idx] = np.asarray(a, np.float32).reshape(len(idx), N, 2)
        return out


register_family("ppo", PPOPolicySpec.from_json, PPOPolicy)


# --------------------------------------------------------------------------------------------
# The designer's configuration
# --------------------------------------------------------------------------------------------


@dataclass
class PPOConfig:
    """PPO with one policy shared by every robot. Defaults: SB3's PPO, but for the batch sizes,
    exploration (gSDE at a fixed scale) and per-robot credit (module docs).

    A rollout is ``n_steps`` control steps of ``n_arenas x N`` robots (8 x 20 x 128 = 20,480
    robot-steps); each update makes ``n_epochs`` passes over it in minibatches of ``batch_size``.
    The learning rate and clip range are constant (a design is trained in checkpoint-sized
    ``learn`` calls, which would restart a schedule).
    """

    n_arenas: int = 8
    """Arenas stepped together in the training env (B): B x N robots per env step (160 for 20 robots)."""
    n_steps: int = 128
    """Control steps per robot and rollout (PPO's n_steps)."""
    batch_size: int = 2048
    """Robot-steps per minibatch; must not exceed the rollout, n_steps x n_arenas x N."""
    n_epochs: int = 5
    """Passes over each rollout per update."""
    learning_rate: float = 3e-4
    """Adam's step size (constant)."""
    gamma: float = 0.99
    """Discount factor (also VecNormalize's, for the reward scale). The shaping is exact at gamma = 1."""
    gae_lambda: float = 0.95
    """GAE's lambda."""
    clip_range: float = 0.2
    """PPO's ratio clipping (constant)."""
    ent_coef: float = 0.0
    """Entropy bonus coefficient."""
    vf_coef: float = 0.5
    """Value-loss coefficient."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clipping."""
    net_arch: tuple[int, ...] = (64, 64)
    """Hidden layers of the policy network and (separately) of the value network, tanh activations."""
    log_std_init: float = 0.0
    """Log standard deviation of the exploration noise (of gSDE's noise weights with ``use_sde``)."""
    learn_std: bool = False
    """Train the noise's scale with the policy (SB3's default) instead of keeping it at
    ``log_std_init`` (module docs, *Exploration*)."""
    credit: str = "robot"
    """How an arena's reward is shared among its robots (module docs, *Credit*): "robot", each its own
    term of a count objective (others split equally), or "swarm", always split equally (1/N each)."""
    use_sde: bool = True
    """Explore with gSDE (state-dependent noise held for ``sde_sample_freq`` steps) instead of
    independent per-step Gaussian noise (module docs, *Exploration*)."""
    sde_sample_freq: int = 16
    """Control steps between gSDE's noise redraws (1.6 s); -1: once per rollout."""
    normalize_reward: bool = True
    """Scale rewards by a running std of the discounted return (SB3 VecNormalize, observations untouched,
    so the saved model alone is the controller). Its statistics are checkpointed for resuming."""
    coverage_grid: float = COVERAGE_GRID
    """m: grid of CFA's shaping potential between the first and the last step (exact 2 cm at both)."""
    checkpoint_every: int = 100
    """Simulation runs of experience between checkpoints (rounded to whole rollouts, at least one)."""
    eval_runs: int = 10
    """Runs of the final deterministic policy, through the evaluator, that give the design's score;
    0: the score is the mean objective of the training runs of the last checkpoint with finished runs."""
    device: str = "cpu"
    """Torch device for training ("cpu" or "cuda"); controllers always run on the CPU."""
    torch_threads: int | None = 1
    """torch.set_num_threads during the design (restored afterwards); None leaves torch's setting."""

    def validate(self) -> None:
        """Raise DesignError naming the first parameter out of its range."""
        for f in fields(self):
            value = getattr(self, f.name)
            check, allowed = _CONSTRAINTS[f.name]
            if not check(value):
                raise DesignError(f"The {f.name!r} parameter of PPOConfig must be {allowed}. Got {value!r} instead.")

    def rollout_size(self, n_robots: int) -> int:
        """Robot-steps per rollout: n_steps x n_arenas x n_robots."""
        return self.n_steps * self.n_arenas * n_robots


def _is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def _is_real(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) and math.isfinite(v)


_CONSTRAINTS: dict[str, tuple[Callable[[Any], bool], str]] = {
    "n_arenas": (lambda v: _is_int(v) and v >= 1, "an int >= 1"),
    "n_steps": (lambda v: _is_int(v) and v >= 1, "an int >= 1"),
    "batch_size": (lambda v: _is_int(v) and v >= 2, "an int >= 2"),
    "n_epochs": (lambda v: _is_int(v) and v >= 1, "an int >= 1"),
    "learning_rate": (lambda v: _is_real(v) and v > 0, "a float > 0"),
    "gamma": (lambda v: _is_real(v) and 0 < v <= 1, "a float in (0, 1]"),
    "gae_lambda": (lambda v: _is_real(v) and 0 <= v <= 1, "a float in [0, 1]"),
    "clip_range": (lambda v: _is_real(v) and v > 0, "a float > 0"),
    "ent_coef": (lambda v: _is_real(v) and v >= 0, "a float >= 0"),
    "vf_coef": (lambda v: _is_real(v) and v >= 0, "a float >= 0"),
    "max_grad_norm": (lambda v: _is_real(v) and v > 0, "a float > 0"),
    "net_arch": (
        lambda v: isinstance(v, (tuple, list)) and all(_is_int(h) and h >= 1 for h in v),
        "a tuple of layer widths (ints >= 1), e.g. (64, 64)",
    ),
    "log_std_init": (_is_real, "a float"),
    "learn_std": (lambda v: isinstance(v, bool), "True or False"),
    "credit": (lambda v: v in CREDITS, f"one of {CREDITS}"),
    "use_sde": (lambda v: isinstance(v, bool), "True or False"),
    "sde_sample_freq": (lambda v: _is_int(v) and (v >= 1 or v == -1), "an int >= 1, or -1"),
    "normalize_reward": (lambda v: isinstance(v, bool), "True or False"),
    "coverage_grid": (lambda v: _is_real(v) and 0 < v <= 0.5, "a float in (0, 0.5] (metres)"),
    "checkpoint_every": (lambda v: _is_int(v) and v >= 1, "an int >= 1 (simulation runs)"),
    "eval_runs": (lambda v: _is_int(v) and v >= 0, "an int >= 0"),
    "device": (lambda v: isinstance(v, str) and v.split(":")[0] in ("cpu", "cuda", "mps", "auto"), "'cpu' or 'cuda'"),
    "torch_threads": (lambda v: v is None or (_is_int(v) and v >= 1), "None or an int >= 1"),
}


# --------------------------------------------------------------------------------------------
# design(): train, checkpoint, resume, score
# --------------------------------------------------------------------------------------------


class _Progress(BaseCallback):
    """Moves the tqdm bar (simulation runs of experience) after every rollout."""

    def __init__(self, bar: Any, steps_per_run: int) -> None:
        super().__init__()
        self.bar, self.steps_per_run = bar, steps_per_run

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self.bar.n = round(min(self.num_timesteps / self.steps_per_run, self.bar.total), 2)
        self.bar.refresh()


def _seed_int(seed: int, *key: int) -> int:
    """A 31-bit seed from the design seed and a spawn key (independent streams for distinct keys)."""
    return int(np.random.SeedSequence(seed, spawn_key=key).generate_state(1)[0] >> 1)


_TORCH_SEED, _ENV_SEED, _EVAL_SEED = 0, 1, 2


def design(
    mission: MissionLike,
    objective: Objective,
    budget: int,
    seed: int,
    evaluator: Any,
    *,
    out_dir: str | Path | None = None,
    resume: bool = False,
    progress: bool = True,
    config: PPOConfig | None = None,
) -> DesignResult:
    """Train a shared PPO policy for ``objective`` with ``budget`` simulation runs of experience.

    Budget: one run is the mission's duration for its swarm, ``mission.steps x swarm_size``
    robot-steps, so PPO trains on ``budget x steps x N`` robot-steps (SB3 timesteps), rounded up to
    whole rollouts (at most one rollout, ``n_steps x n_arenas / steps`` runs, more).

    Storage (``designers.store.DesignStore`` in ``out_dir``; None: a new temporary directory, which is
    kept and whose path the result's controller names): every ``checkpoint_every`` runs, the model
    (``checkpoints/model_K.zip``, K = rollouts done), the reward-normalisation statistics
    (``checkpoints/vecnormalize_K.pkl``) and the state (rollouts and timesteps done, the history) are
    saved and one history record appended (``runs``, ``timesteps``, ``episodes`` finished arena-runs
    since the last record, ``mean_return`` per robot, ``mean_objective`` the design objective and
    ``mean_F`` the mission's F of those runs, ``losses/...`` of the last update, ``seconds``).
    ``resume=True`` reloads the last checkpoint (``PPO.load(..., env=...)``) and continues with
    ``learn(reset_num_timesteps=False)`` until the budget (which may grow) is spent. A resumed design
    is not bit-identical to an uninterrupted one: it starts fresh runs (the interrupted runs' steps
    stay counted), reseeds torch and the environment from (seed, K), and keeps no rollout buffer.

    At the end: ``out_dir/model.zip`` (loadable with ``stable_baselines3.PPO.load``), its
    ``vecnormalize.pkl``, and the result (``controller.json``: a ``PPOPolicySpec`` with the model's
    absolute path; ``scores.json``). The score is the mean objective of ``config.eval_runs`` runs of
    the deterministic policy through ``evaluator`` on seeds derived from ``seed`` (or, with
    ``eval_runs=0`` or no evaluator, the mean objective of the last training runs).

    Randomness: the environment's runs come from generators seeded from ``seed``; SB3 seeds Python's,
    numpy's and torch's global generators (its ``set_random_seed``), torch's sampling needs them.
    """
    config = config if config is not None else PPOConfig()
    config.validate()
    if not _is_int(budget) or budget < 1:
        raise DesignError(f"The 'budget' of PPO must be an int >= 1 simulation runs. Got {budget!r} instead.")
    if not _is_int(seed):
        raise DesignError(f"The 'seed' of PPO must be an int. Got {seed!r} instead.")
    mission = mission if isinstance(mission, Mission) else resolve_mission(mission)
    T, N = mission.steps, mission.swarm_size
    steps_per_run = T * N
    rollout = config.rollout_size(N)
    if config.batch_size > rollout:
        raise DesignError(
            f"The 'batch_size' parameter of PPOConfig must be at most the rollout, n_steps x n_arenas x N = "
            f"{config.n_steps} x {config.n_arenas} x {N} = {rollout}. Got {config.batch_size} instead."
        )
    n_rollouts = math.ceil(budget * steps_per_run / rollout)
    per_chunk = max(1, round(config.checkpoint_every * steps_per_run / rollout))
    meta = {
        "designer": "ppo",
        "mission": mission.name,
        "objective": str(getattr(objective, "name", type(objective).__name__)),
        "budget": int(budget),
        "seed": int(seed),
        "config": asdict(config),
    }

    # --- the store: a new design, or the checkpoint to resume -----------------------------------
    if out_dir is None and not resume:
        out_dir = tempfile.mkdtemp(prefix=f"swarm-demo-ppo-{mission.name}-")
        logger.info("PPO design of %s stored in %s (out_dir=None: a new directory, kept).", mission.name, out_dir)
    store, state = open_design(out_dir, meta, resume=resume, keys=_SAME_DESIGN)
    history: list[dict[str, Any]] = []
    done = 0
    if state is not None:
        try:
            done, history = int(state["rollouts"]), [dict(r) for r in state["history"]]
            model_file, norm_file = state["model"], state["vecnormalize"]
        except (KeyError, TypeError, ValueError) as e:
            raise DesignError(
                f"The saved PPO state in {out_dir} is incomplete or corrupt ({e!r}); start a new design."
            ) from None
        if done > n_rollouts:
            raise DesignError(
                f"{out_dir} already holds {done} rollouts ({done * rollout / steps_per_run:.1f} runs), more than "
                f"budget={budget} allows. Resume with budget >= {math.ceil(done * rollout / steps_per_run)}."
            )
        store.reset_history(history)  # the state's history is the reference (a crash may tear the file's)
    store.write_meta(meta)

    old_threads = torch.get_num_threads()
    if config.torch_threads is not None:
        torch.set_num_threads(config.torch_threads)
    try:
        # --- the environment and the model ------------------------------------------------------
        reward_fn = objective_reward(objective, coverage_grid=config.coverage_grid, credit=config.credit)
        adapter = SwarmSB3VecEnv(SwarmVecEnv(mission, config.n_arenas, reward_fn=reward_fn))
        if state is None:
            model = new_model(adapter, config, _seed_int(seed, _TORCH_SEED, 0))
            venv = model.get_env()
            # The untrained policy, kept so that what training gained can be measured against it.
            store.path.mkdir(parents=True, exist_ok=True)
            model.save(store.path / UNTRAINED_MODEL)
        else:
            ck = store.path / "checkpoints"
            if norm_file is not None:
                venv = VecNormalize.load(str(ck / norm_file), adapter)
            else:
                venv = adapter
            model = PPO.load(ck / model_file, env=venv, device=config.device)  # resets the env before learning
            _fix_noise_scale(model, config)
            set_random_seed(_seed_int(seed, _TORCH_SEED, done))
            model.action_space.seed(_seed_int(seed, _TORCH_SEED, done))
        adapter.seed(_seed_int(seed, _ENV_SEED, done))  # fresh runs, a stream of their own per (seed, K)

        # --- training, one checkpoint at a time ---------------------------------------------------
        desc = f"PPO {mission.name}"
        with tqdm(total=budget, initial=0, desc=desc, unit="run", disable=not progress) as bar:
            bar.n = round(min(done * rollout / steps_per_run, budget), 2)
            bar.refresh()
            callback = _Progress(bar, steps_per_run)
            while done < n_rollouts:
                t0 = time.perf_counter()
                k = min(per_chunk, n_rollouts - done)
                model.learn(k * rollout, callback=callback, log_interval=None, reset_num_timesteps=False)
                done += k
                record = _record(len(history), done, model, adapter.drain_finished(), steps_per_run, rollout)
                record["seconds"] = time.perf_counter() - t0
                history.append(record)
                _checkpoint(store, model, venv, done, history)
                bar.set_postfix(ret=f"{record['mean_return']:.4g}", F=f"{record['mean_F']:.4g}")
                logger.info(
                    "Checkpoint %d finished (%.1f of %d runs): mean return %.6g, mean objective %.6g, mean F %.6g.",
                    record["checkpoint"],
                    record["runs"],
                    budget,
                    record["mean_return"],
                    record["mean_objective"],
                    record["mean_F"],
                )

        # --- the result -------------------------------------------------------------------------
        model_path = (store.path / "model.zip").resolve()
        _save_model(model, model_path)
        if isinstance(venv, VecNormalize):
            venv.save(str(store.path / "vecnormalize.pkl"))
        spec = PPOPolicySpec(str(model_path))
        scores: dict[str, Any] = {
            "objective": meta["objective"],
            "timesteps": int(model.num_timesteps),
            "runs": model.num_timesteps / steps_per_run,
        }
        if config.eval_runs > 0 and evaluator is not None:
            eval_seeds = [_seed_int(seed, _EVAL_SEED, i) for i in range(config.eval_runs)]
            values = np.asarray(evaluator.evaluate([spec] * len(eval_seeds), eval_seeds, objective), dtype=float)
            score = float(values.mean())
            scores.update({"score": score, "eval_seeds": eval_seeds, "eval_scores": values.tolist()})
        else:
            finished = [r["mean_objective"] for r in history if r["episodes"] > 0]
            score = float(finished[-1]) if finished else float("nan")
            scores.update({"score": score, "from": "mean objective of the last training runs"})
        store.write_result(spec, scores)
        venv.close()
    finally:
        torch.set_num_threads(old_threads)
    return DesignResult(controller=spec, score=score, history=list(history))


def new_model(adapter: SwarmSB3VecEnv, config: PPOConfig, seed: int) -> PPO:
    """An untrained PPO of ``config`` on ``adapter`` (wrapped in VecNormalize when the config asks)."""
    model = PPO(
        "MlpPolicy",
        _wrap(adapter, config),
        learning_rate=config.learning_rate,
        n_steps=config.n_steps,
        batch_size=config.batch_size,
        n_epochs=config.n_epochs,
        gamma=config.gamma,
        gae_lambda=config.gae_lambda,
        clip_range=config.clip_range,
        ent_coef=config.ent_coef,
        vf_coef=config.vf_coef,
        use_sde=config.use_sde,
        sde_sample_freq=config.sde_sample_freq,
        max_grad_norm=config.max_grad_norm,
        policy_kwargs={
            "net_arch": list(config.net_arch),
            "activation_fn": torch.nn.Tanh,
            "log_std_init": config.log_std_init,
        },
        seed=seed,
        device=config.device,
        verbose=0,
    )
    _fix_noise_scale(model, config)
    return model


def _fix_noise_scale(model: PPO, config: PPOConfig) -> None:
    """Keep the exploration noise at exp(log_std_init) unless ``config.learn_std`` (Adam skips a
    parameter without gradient). Not saved with the model, so it is applied again after a load."""
    model.policy.log_std.requires_grad_(config.learn_std)


def _wrap(adapter: SwarmSB3VecEnv, config: PPOConfig) -> VecEnv:
    if not config.normalize_reward:
        return adapter
    return VecNormalize(adapter, norm_obs=False, norm_reward=True, gamma=config.gamma)


def _record(
    i: int, rollouts: int, model: PPO, finished: list[dict[str, float]], steps_per_run: int, rollout: int
) -> dict[str, Any]:
    """One checkpoint's history record (stable metric names)."""

    def mean(key: str) -> float:
        return float(np.mean([r[key] for r in finished])) if finished else float("nan")

    record: dict[str, Any] = {
        "checkpoint": i,
        "rollouts": rollouts,
        "timesteps": int(model.num_timesteps),
        "runs": model.num_timesteps / steps_per_run,
        "episodes": len(finished),
        "mean_return": mean("return"),
        "mean_objective": mean("objective"),
        "mean_F": mean("F"),
    }
    values = model.logger.name_to_value if model.logger is not None else {}
    for key in (
        "value_loss",
        "policy_gradient_loss",
        "entropy_loss",
        "approx_kl",
        "clip_fraction",
        "explained_variance",
        "std",
    ):
        if f"train/{key}" in values:
            record[f"losses/{key}"] = float(values[f"train/{key}"])
    return record


def _save_model(model: PPO, path: Path) -> None:
    """``model.save`` to ``path``, atomically (a temp file in the same directory, then os.replace)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=".zip")
    os.close(fd)
    try:
        model.save(tmp)
        os.chmod(tmp, 0o644)  # mkstemp's 0600 would hide the controller from other users
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def _checkpoint(store: Any, model: PPO, venv: VecEnv, rollouts: int, history: list[dict[str, Any]]) -> None:
    """Model and normalisation files named by K = rollouts, then the state (the commit), then the record."""
    ck = store.path / "checkpoints"
    model_file = f"model_{rollouts:07d}.zip"
    _save_model(model, ck / model_file)
    norm_file = None
    if isinstance(venv, VecNormalize):
        norm_file = f"vecnormalize_{rollouts:07d}.pkl"
        tmp = ck / f".{norm_file}.tmp"
        venv.save(str(tmp))
        os.replace(tmp, ck / norm_file)
    store.save_state(
        {
            "rollouts": rollouts,
            "timesteps": int(model.num_timesteps),
            "model": model_file,
            "vecnormalize": norm_file,
            "history": [dict(r) for r in history],
        }
    )
    store.append_history(history[-1])
    for old in ck.iterdir():  # only the committed checkpoint is kept
        if old.name not in (model_file, norm_file):
            old.unlink()
