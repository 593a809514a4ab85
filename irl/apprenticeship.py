"""Apprenticeship learning around any designer (SPEC §5; Abbeel and Ng 2004, as Demo-Cho runs it).

The loop, read top to bottom in :func:`learn`::

    demos (n, N, 2) --phi--> mu_E (k,)
    controller_0 (drawn or given) --evaluator: mu_runs fresh runs--> final positions --phi, mean--> mu_0
    for i = 1 .. iterations:
        w_i, t_i = solver(mu_E, [mu_0 .. mu_{i-1}])          # svm | projection | max_margin
        stop if t_i <= epsilon
        controller_i = designer(mission, R = w_i . phi(final state), budget, seed_i)
        mu_i = mean phi over mu_runs fresh runs of controller_i
    return the controller whose mu is closest to mu_E (or the last one)

Seams (the types this loop needs; any designer and any feature map fit)::

    FeatureMap = positions (B, N, 2) -> features (B, k), with .names (k,)            # irl.features
    Designer   = design(mission, objective, budget, seed, evaluator, *, out_dir=None,
                        resume=False, progress=True) -> DesignResult                 # designers.*
    Evaluator  = evaluator.run(specs, seeds) -> RunOutcome, .final_positions (len, N, 2)

Differences from a plain design, and the lines that convert:

- the designer never sees the mission's objective F; it gets ``FinalStateObjective(phi, w)``, which
  scores a run by its final positions only. The F of every mu run is recorded (``mission_score``)
  for the user, never used by the loop.
- a designer with extra options (a config) is adapted with ``functools.partial``::

      designer = functools.partial(designers.evostick.design, config=EvoStickConfig(population=20))

- a feature map that is a plain function gets its names with a small wrapper::

      @dataclass(frozen=True)
      class Phi:
          names: list[str]
          def __call__(self, positions): return my_function(positions)

Seeds: everything random is derived from ``SeedSequence(seed)``: the child with spawn key
(iteration, purpose) seeds the draw of the initial controller, the inner design of that iteration
and the seeds of its mu runs, so no two uses share a stream and a resumed run draws the same seeds.

Storage (with ``out_dir``, through ``designers.store.DesignStore``): ``meta`` (what this run is),
one history record per finished iteration (iteration, w, t, mu, distance ||mu_E - mu||, the
controller's JSON, the seeds, the final positions of the mu runs), the inner design of iteration i
in ``out_dir/iter_XXX``, and the result. ``resume=True`` reloads the records and continues after
the last one: the result is identical to an uninterrupted run's.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from tqdm.auto import tqdm

from designers.base import (
    ControllerSpec,
    DesignResult,
    FinalStateObjective,
    RunOutcome,
    controller_from_json,
    controller_to_json,
)
from irl.demonstrations import load_demonstrations, validate_demonstrations
from irl.features import FeatureMap
from irl.solvers import SOLVERS, get_solver
from swarm_envs.errors import DemonstrationError, DesignError, did_you_mean
from swarm_envs.mission import Mission

__all__ = [
    "ApprenticeshipConfig",
    "ApprenticeshipResult",
    "Designer",
    "Evaluator",
    "learn",
    "feature_expectation",
    "DEFAULT_INITIAL_CONTROLLER",
]

logger = logging.getLogger(__name__)

SEED_RANGE = 2**31  # seeds of runs and designs are drawn in [0, 2**31)
DEFAULT_INITIAL_CONTROLLER = "--nstates 1 --s0 0 --rwm0 50"
"""The initial controller when none is given: AutoMoDe's exploration behaviour alone (random walk,
turning away from obstacles) in a one-state PFSM. It belongs to no designer in particular and
explores the arena, so mu_0 describes a swarm spread by chance: a neutral start for any designer."""

# Purposes of derived seeds: SeedSequence(seed, spawn_key=(iteration, purpose)).
_INITIAL, _DESIGN, _MU = 0, 1, 2


class Evaluator(Protocol):
    """Runs controllers: ``run(specs, seeds)`` -> RunOutcome with final_positions (len(specs), N, 2)."""

    def run(self, specs: Sequence[ControllerSpec], seeds: Sequence[int]) -> RunOutcome: ...


class Designer(Protocol):
    """Designs a controller for an objective (``designers.chocolate.design``, ``designers.evostick.design``)."""

    def __call__(
        self,
        mission: Mission,
        objective: FinalStateObjective,
        budget: int,
        seed: int,
        evaluator: Evaluator,
        *,
        out_dir: str | Path | None = None,
        resume: bool = False,
        progress: bool = True,
    ) -> DesignResult: ...


InitialController = ControllerSpec | Callable[[np.random.Generator], ControllerSpec] | str | None


@dataclass
class ApprenticeshipConfig:
    """The parameters of the outer loop; defaults are the paper's (SPEC §5)."""

    iterations: int = 50
    """Designs after the initial controller (the paper: 50). A resumed run may be given more."""
    epsilon: float | None = None
    """Stop early when the solver's margin t <= epsilon; None never stops early (the paper)."""
    solver: str = "svm"
    """How w is found: "svm" (the paper), "projection" or "max_margin" (irl.solvers)."""
    mu_runs: int = 10
    """Fresh runs per feature-expectation estimate mu; each estimate draws its own seeds."""
    budget: int = 10_000
    """Simulation runs given to each inner design (the paper: 10,000, as for a plain design)."""
    selection: str = "closest"
    """Which controller is returned: "closest" (smallest ||mu_E - mu||, the earliest on ties,
    the initial controller included) or "last"."""

    def validate(self) -> None:
        """Raise DesignError naming the first parameter out of its range."""
        for f in fields(self):
            value = getattr(self, f.name)
            check, allowed = _CONSTRAINTS[f.name]
            if not check(value):
                hint = did_you_mean(value, _CHOICES[f.name]) if f.name in _CHOICES and isinstance(value, str) else ""
                raise DesignError(
                    f"The {f.name!r} parameter of ApprenticeshipConfig must be {allowed}. Got {value!r} instead.{hint}"
                )


def _is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def _is_real(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) and math.isfinite(v)


_CHOICES = {"solver": sorted(SOLVERS), "selection": ["closest", "last"]}
# One declarative table of constraints: name -> (check(value), what is allowed).
_CONSTRAINTS: dict[str, tuple[Callable[[Any], bool], str]] = {
    "iterations": (lambda v: _is_int(v) and v >= 0, "an int >= 0"),
    "epsilon": (lambda v: v is None or (_is_real(v) and v >= 0), "None or a float >= 0"),
    "solver": (lambda v: v in SOLVERS, f"one of {_CHOICES['solver']}"),
    "mu_runs": (lambda v: _is_int(v) and v >= 1, "an int >= 1"),
    "budget": (lambda v: _is_int(v) and v >= 1, "an int >= 1"),
    "selection": (lambda v: v in ("closest", "last"), "one of ['closest', 'last']"),
}


@dataclass
class ApprenticeshipResult:
    """What :func:`learn` returns. Index i = 0 is the initial controller, i >= 1 the i-th design."""

    controller: ControllerSpec
    """The selected controller (``config.selection``)."""
    chosen: int
    """Its index in ``controllers`` / ``mus`` / ``distances``."""
    mu_e: np.ndarray
    """(k,) feature expectation of the demonstrations."""
    mus: np.ndarray
    """(n, k) feature expectation of each controller."""
    distances: np.ndarray
    """(n,) ||mu_E - mu_i||."""
    weights: np.ndarray
    """(n - 1, k): weights[i - 1] is the w controller i was designed for."""
    margins: np.ndarray
    """(n - 1,): margins[i - 1] is the solver's t when w_i was found."""
    controllers: list[ControllerSpec]
    final_positions: np.ndarray
    """(n, mu_runs, N, 2) final positions of the runs that estimated each mu."""
    feature_names: list[str]
    stopped: str | None = None
    """Why the loop stopped before ``iterations`` (t <= epsilon, or w = 0), else None."""
    last_w: np.ndarray | None = None
    """The last w the solver found (the one that stopped the loop, if it stopped early)."""
    history: list[dict[str, Any]] = field(default_factory=list, repr=False)

    @property
    def w(self) -> np.ndarray | None:
        """The weights the chosen controller was designed for (None if it is the initial controller)."""
        return None if self.chosen == 0 else self.weights[self.chosen - 1]


def feature_expectation(
    controller: ControllerSpec, feature_map: FeatureMap, evaluator: Evaluator, seeds: Sequence[int]
) -> tuple[np.ndarray, RunOutcome]:
    """mu = mean of phi(final positions) over one run of ``controller`` per seed; returns (mu (k,), outcome)."""
    outcome = evaluator.run([controller] * len(seeds), list(seeds))
    positions = np.asarray(outcome.final_positions, dtype=float)
    if positions.ndim != 3 or positions.shape[0] != len(seeds) or positions.shape[-1] != 2:
        raise DesignError(
            f"The evaluator returned final_positions of shape {positions.shape} for {len(seeds)} runs; "
            f"expected ({len(seeds)}, N, 2)."
        )
    return np.asarray(feature_map(positions), dtype=float).mean(0), outcome


def _seeds(seed: int, iteration: int, purpose: int, n: int) -> list[int]:
    """n distinct seeds in [0, 2**31) from the child (iteration, purpose) of SeedSequence(seed)."""
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(iteration, purpose)))
    return [int(s) for s in rng.choice(SEED_RANGE, size=n, replace=False)]


def _initial_controller(initial: InitialController, seed: int) -> ControllerSpec:
    if initial is None:
        initial = DEFAULT_INITIAL_CONTROLLER
    if isinstance(initial, str):
        from designers.automode import parse_pfsm  # an AutoMoDe string

        return parse_pfsm(initial)
    if callable(initial) and not hasattr(initial, "to_json"):
        # A sampler of the designer's family, e.g. designers.automode.random_pfsm.
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0, _INITIAL)))
        return initial(rng)
    return initial  # a controller spec


def _demos(demos: np.ndarray | str | Path, mission: Mission) -> np.ndarray:
    if isinstance(demos, (str, Path)):
        return load_demonstrations(demos, mission)
    try:
        return validate_demonstrations(demos, mission, source="<demonstrations passed to learn>")
    except DemonstrationError:
        raise
    except (TypeError, ValueError) as e:  # e.g. ragged lists that are not an array
        raise DemonstrationError(
            f"demonstrations passed to learn: {e}. Give an array of shape (n_demos, N, 2) or a file path."
        ) from None


def _designer_name(designer: Any) -> str:
    func = getattr(designer, "func", designer)  # functools.partial
    return f"{getattr(func, '__module__', '?')}.{getattr(func, '__qualname__', type(func).__name__)}"


def learn(
    mission: Mission,
    demos: np.ndarray | str | Path,
    feature_map: FeatureMap,
    designer: Designer,
    evaluator: Evaluator,
    *,
    budget: int | None = None,
    iterations: int | None = None,
    seed: int = 0,
    out_dir: str | Path | None = None,
    resume: bool = False,
    progress: bool = True,
    config: ApprenticeshipConfig | None = None,
    initial_controller: InitialController = None,
) -> ApprenticeshipResult:
    """Learn a controller from demonstrations by apprenticeship learning around ``designer``.

    Args:
        mission: the mission (its geometry and swarm size; its objective F is never used).
        demos: (n_demos, N, 2) desired final positions, or the path of a demonstration file.
        feature_map: phi, (B, N, 2) -> (B, k), e.g. ``irl.landmark_features(mission)``.
        designer: ``design(mission, objective, budget, seed, evaluator, *, out_dir, resume, progress)``.
        evaluator: runs controllers; ``run(specs, seeds) -> RunOutcome``.
        budget: simulation runs per inner design; overrides ``config.budget``.
        iterations: designs after the initial controller; overrides ``config.iterations``.
        seed: the one seed every other seed derives from.
        out_dir: where to store the run (history, meta, inner designs, result); None keeps nothing.
        resume: continue the run stored in ``out_dir`` after its last finished iteration.
        progress: show a progress bar and one line per iteration; also passed to the designer.
        config: the other parameters (``ApprenticeshipConfig``); defaults are the paper's.
        initial_controller: a controller spec, an AutoMoDe string, or a sampler
            ``rng -> spec`` drawing one at random from the designer's family
            (e.g. ``designers.automode.random_pfsm``); None: ``DEFAULT_INITIAL_CONTROLLER``.

    Returns:
        ApprenticeshipResult with the chosen controller and the history of w, t, mu and distances.
    """
    # --- arguments -------------------------------------------------------------------------
    config = ApprenticeshipConfig(**asdict(config)) if config is not None else ApprenticeshipConfig()
    if budget is not None:
        config.budget = budget
    if iterations is not None:
        config.iterations = iterations
    config.validate()
    if not _is_int(seed) or seed < 0:
        raise DesignError(f"The 'seed' of learn must be an int >= 0. Got {seed!r} instead.")
    if not callable(designer):
        raise DesignError(f"The 'designer' of learn must be a design function; got {designer!r}.")
    if not callable(getattr(evaluator, "run", None)):
        raise DesignError(f"The 'evaluator' of learn must have a run(specs, seeds) method; got {evaluator!r}.")
    solver = get_solver(config.solver)
    demos = _demos(demos, mission)
    mu_e = np.asarray(feature_map(demos), dtype=float).mean(0)
    names = list(feature_map.names)
    if mu_e.shape != (len(names),):
        raise DesignError(
            f"The feature map gives {mu_e.shape[-1]} features but has {len(names)} names; they must agree."
        )
    initial = _initial_controller(initial_controller, seed)
    meta = {
        "designer": "apprenticeship",
        "inner_designer": _designer_name(designer),
        "mission": mission.name,
        "seed": int(seed),
        "solver": config.solver,
        "mu_runs": config.mu_runs,
        "budget": config.budget,
        "feature_names": names,
        "mu_e": mu_e.tolist(),
        "n_demos": int(len(demos)),
        "initial_controller": controller_to_json(initial),
    }

    # --- storage: start, or reload the finished iterations ----------------------------------
    store = None
    records: list[dict[str, Any]] = []
    if out_dir is None:
        if resume:
            raise DesignError("resume=True needs the 'out_dir' of the run to resume; pass out_dir=... .")
    else:
        out_dir = Path(out_dir)
        from designers.store import DesignStore  # imported late: only runs with an out_dir need it

        store = DesignStore(out_dir)
        records = list(store.history())
        if records and not resume:
            raise DesignError(
                f"{out_dir} already holds an apprenticeship run ({len(records)} iterations). "
                "Pass resume=True to continue it, or choose another out_dir."
            )
        if resume:
            store.check_meta(meta)  # the same mission, demonstrations, features, designer, seed and solver
        if len(records) > config.iterations + 1:
            raise DesignError(
                f"{out_dir} already holds {len(records) - 1} iterations, more than iterations={config.iterations}. "
                f"Resume with iterations >= {len(records) - 1}."
            )
        store.write_meta({**meta, "config": asdict(config)})

    # Preallocated history; rows 0 .. done-1 come from the store when resuming.
    n_max = config.iterations + 1
    mus = np.zeros((n_max, len(names)))
    weights = np.zeros((n_max, len(names)))  # row i: the w controller i was designed for (row 0 unused)
    margins = np.full(n_max, np.nan)
    distances = np.full(n_max, np.nan)
    positions: list[np.ndarray] = []
    controllers: list[ControllerSpec] = []
    for r in records:
        i = r["iteration"]
        if i != len(controllers):
            raise DesignError(
                f"{out_dir}: history record {len(controllers)} has iteration {i}; the history is damaged. "
                "Start a new run in another out_dir."
            )
        controllers.append(controller_from_json(r["controller"], f"{out_dir} history, iteration {i}"))
        mus[i] = r["mu"]
        distances[i] = r["distance"]
        positions.append(np.asarray(r["final_positions"], dtype=float))
        if i > 0:
            weights[i] = r["w"]
            margins[i] = r["t"]
    done = len(records)

    def finish(
        i: int, spec: ControllerSpec, w: np.ndarray | None, t: float | None, design: DesignResult | None
    ) -> None:
        """Estimate mu_i, record iteration i, log one line."""
        seeds = _seeds(seed, i, _MU, config.mu_runs)
        mu, outcome = feature_expectation(spec, feature_map, evaluator, seeds)
        mus[i], distances[i] = mu, float(np.linalg.norm(mu_e - mu))
        positions.append(np.asarray(outcome.final_positions, dtype=float))
        controllers.append(spec)
        record = {
            "iteration": i,
            "w": None if w is None else w.tolist(),
            "t": t,
            "mu": mu.tolist(),
            "distance": distances[i],
            "controller": controller_to_json(spec),
            "design_score": None if design is None else float(design.score),
            "design_seed": None if design is None else _seeds(seed, i, _DESIGN, 1)[0],
            "mu_seeds": seeds,
            "mission_score": float(np.mean(outcome.mission_scores)),  # F, for the user; never used here
            "final_positions": positions[-1].tolist(),
        }
        records.append(record)
        if store is not None:
            store.append_history(record)
            # The history is the whole state (mus, w, controllers); this only marks the progress.
            store.save_state({"iterations_finished": i})
        best = int(np.nanargmin(distances[: i + 1]))
        line = (
            f"Iteration {i} finished with t={'-' if t is None else f'{t:.6g}'}, "
            f"||mu_E - mu||={distances[i]:.6g}, F={record['mission_score']:.6g}. "
            f"Best is iteration {best} with ||mu_E - mu||={distances[best]:.6g}."
        )
        logger.info(line)
        if progress:
            tqdm.write(line)

    # --- iteration 0: the initial controller ------------------------------------------------
    if done == 0:
        finish(0, initial, None, None, None)
        done = 1

    # --- iterations 1 ..: weights, design, feature expectation -------------------------------
    stopped: str | None = None
    last_w = weights[done - 1] if done > 1 else None
    bar = tqdm(total=config.iterations, initial=done - 1, desc="Apprenticeship", unit="it", disable=not progress)
    for i in range(done, n_max):
        # Solvers are pure functions of the ordered mus, so a resumed run finds the same w.
        w, t = solver(mu_e, mus[:i])
        last_w = w
        if config.epsilon is not None and t <= config.epsilon:
            stopped = f"t = {t:.6g} <= epsilon = {config.epsilon} before iteration {i}"
            break
        if not np.any(w):
            stopped = f"the solver found no separating w (t = {t:.6g}) before iteration {i}: mu_E is matched"
            break
        objective = FinalStateObjective(feature_map, w)
        design_seed = _seeds(seed, i, _DESIGN, 1)[0]
        inner_dir = None if out_dir is None else out_dir / f"iter_{i:03d}"
        # Only an interrupted iteration's inner design is resumed; a fresh one starts clean.
        inner_resume = bool(resume and inner_dir is not None and inner_dir.exists())
        design = designer(
            mission,
            objective,
            config.budget,
            design_seed,
            evaluator,
            out_dir=inner_dir,
            resume=inner_resume,
            progress=progress,
        )
        weights[i], margins[i] = w, t
        finish(i, design.controller, w, float(t), design)
        bar.update(1)
    bar.close()
    if stopped:
        logger.info("Stopped: %s.", stopped)
        if progress:
            tqdm.write(f"Stopped: {stopped}.")

    # --- result -----------------------------------------------------------------------------
    n = len(controllers)
    chosen = int(np.argmin(distances[:n])) if config.selection == "closest" else n - 1
    result = ApprenticeshipResult(
        controller=controllers[chosen],
        chosen=chosen,
        mu_e=mu_e,
        mus=mus[:n].copy(),
        distances=distances[:n].copy(),
        weights=weights[1:n].copy(),
        margins=margins[1:n].copy(),
        controllers=controllers,
        final_positions=np.stack(positions),
        feature_names=names,
        stopped=stopped,
        last_w=None if last_w is None else np.asarray(last_w),
        history=records,
    )
    if store is not None:
        store.write_result(
            result.controller,
            {
                "chosen_iteration": chosen,
                "distance": float(result.distances[chosen]),
                "selection": config.selection,
                "iterations": n - 1,
                "stopped": stopped,
                "w": None if result.w is None else result.w.tolist(),
                "last_w": None if result.last_w is None else result.last_w.tolist(),
                "mu_e": mu_e.tolist(),
            },
        )
    return result
