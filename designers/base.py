"""The seams every designer shares: controllers, objectives, design results.

Type aliases (shapes are part of the contract)::

    Observations = ndarray (B, N, 22) float32   # B arenas, N robots, SPEC §1 order
    Actions      = ndarray (B, N, 2)  in [-1, 1] # left, right wheel as fractions of 0.12 m/s

A *controller spec* is plain, picklable, immutable data describing one controller (a PFSM, a set of
network weights, a policy file). A *policy* runs a batch of specs of one family, one spec per arena,
with array operations over (B, N): ``policy = family.make_policy(specs)``, then
``policy.reset(n_robots, seeds)`` and ``actions = policy.act(obs)`` every control step.

An *objective* turns what a run produced into one score per arena. The mission's own F and the IRL
reward w . phi(final positions) are both objectives.
"""

from __future__ import annotations

import importlib
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from swarm_envs.engine import RunOutcome
from swarm_envs.errors import ControllerError, did_you_mean
from swarm_envs.observation import OBS_SIZE

__all__ = ["RunOutcome"]  # re-exported: the outcome of runs is the engine's

Observations = np.ndarray
Actions = np.ndarray


@runtime_checkable
class Policy(Protocol):
    """Runs B controllers of one family on B arenas of N robots."""

    def reset(self, n_robots: int, seeds: Sequence[int]) -> None:
        """Start a run; ``seeds`` (one per arena) seed the controllers' own random draws."""

    def act(self, obs: Observations) -> Actions:
        """Actions (B, N, 2) in [-1, 1] for observations (B, N, 22)."""


def check_reset(seeds: Sequence[int], n_arenas: int) -> None:
    """ValueError unless ``seeds`` holds one seed per arena (a policy's ``reset``)."""
    if len(seeds) != n_arenas:
        raise ValueError(f"reset needs one seed per arena ({n_arenas}), got {len(seeds)}.")


def check_observations(obs: np.ndarray, n_arenas: int, n_robots: int | None) -> None:
    """ValueError unless ``obs`` is (n_arenas, N, 22), N = ``n_robots`` as given to reset (if known)."""
    if obs.ndim != 3 or obs.shape[0] != n_arenas or obs.shape[2] != OBS_SIZE:
        raise ValueError(f"act expects observations of shape ({n_arenas}, N, {OBS_SIZE}), got {obs.shape}.")
    if n_robots is not None and obs.shape[1] != n_robots:
        raise ValueError(f"act expects {n_robots} robots (as given to reset), got {obs.shape[1]}.")


class ControllerSpec(Protocol):
    """One controller, as plain data. ``family`` names the registry entry that runs it."""

    family: ClassVar[str]

    def to_json(self) -> dict[str, Any]: ...


# family name -> (spec from json, policy from list of specs)
_FAMILIES: dict[str, tuple[Any, Any]] = {}


def register_family(name: str, from_json: Any, make_policy: Any) -> None:
    """Register a controller family: ``from_json(dict) -> spec`` and ``make_policy(specs) -> Policy``."""
    _FAMILIES[name] = (from_json, make_policy)


def make_policy(specs: Sequence[ControllerSpec]) -> Policy:
    """A policy running ``specs[b]`` in arena b. All specs must be of one family."""
    families = {s.family for s in specs}
    if len(families) != 1:
        raise ControllerError(f"A batch runs controllers of one family; got {sorted(families)}.")
    _ensure_families()
    return _FAMILIES[families.pop()][1](list(specs))


def controller_to_json(spec: ControllerSpec) -> dict[str, Any]:
    return {"family": spec.family, **spec.to_json()}


def controller_from_json(data: dict[str, Any], source: str = "<json>") -> ControllerSpec:
    _ensure_families()
    family = data.get("family")
    if isinstance(family, str) and family not in _FAMILIES and family.isidentifier():
        # Families outside the built-ins (ppo: torch and SB3) register when their module loads.
        try:
            importlib.import_module(f"designers.{family}")
        except ModuleNotFoundError:
            pass
    if family not in _FAMILIES:
        raise ControllerError(f"{source}: 'family' must be one of {sorted(_FAMILIES)}, got {family!r}.")
    body = {k: v for k, v in data.items() if k != "family"}
    return _FAMILIES[family][0](body)


def check_json_keys(data: Any, allowed: Sequence[str], where: str) -> None:
    """Every controller family's JSON check: an object whose keys are all in ``allowed``."""
    if not isinstance(data, dict):
        raise ControllerError(f"{where}: must be a JSON object, got {type(data).__name__}.")
    for key in data:
        if key not in allowed:
            raise ControllerError(
                f"{where}: unknown key {key!r}; allowed here: {list(allowed)}." + did_you_mean(str(key), list(allowed))
            )


def save_controller(spec: ControllerSpec, path: str | Path) -> None:
    Path(path).write_text(json.dumps(controller_to_json(spec), indent=2) + "\n")


def load_controller(text_or_path: str | Path) -> ControllerSpec:
    """A controller from a saved JSON file, a design directory, or an AutoMoDe string."""
    _ensure_families()
    s = str(text_or_path).strip()
    if s.startswith("--"):
        from designers.automode import parse_pfsm

        return parse_pfsm(s)
    path = Path(s)
    if path.is_dir():
        path = path / "controller.json"
    if path.is_file():
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as e:
            raise ControllerError(f"{path}: not valid JSON ({e}).") from None
        return controller_from_json(data, str(path))
    raise ControllerError(
        f"Controller {s!r} is neither an AutoMoDe string (starting with '--nstates'), nor a controller "
        "JSON file, nor a design directory holding controller.json."
    )


def _ensure_families() -> None:
    # Families register on import; import the built-in ones lazily to keep layers light.
    if not _FAMILIES:
        import designers.automode
        import designers.network  # noqa: F401


# --------------------------------------------------------------------------------------------
# Objectives
# --------------------------------------------------------------------------------------------


class Objective(Protocol):
    """Scores runs; ``cumulative`` objectives are sums over steps, the others read the final state."""

    name: str

    def __call__(self, outcome: RunOutcome) -> np.ndarray: ...


@dataclass(frozen=True)
class MissionObjective:
    """The mission's own objective F, computed by the engine."""

    name: str = "F"

    def __call__(self, outcome: RunOutcome) -> np.ndarray:
        return outcome.mission_scores


@dataclass(frozen=True)
class FinalStateObjective:
    """R(final state) = weights . feature_map(final positions), the apprenticeship-learning reward."""

    feature_map: Any  # a callable (B, N, 2) -> (B, k), picklable
    weights: np.ndarray = field(repr=False)
    name: str = "w.phi"

    def __call__(self, outcome: RunOutcome) -> np.ndarray:
        return self.of_positions(outcome.final_positions)

    def of_positions(self, positions: np.ndarray) -> np.ndarray:
        """R for positions (B, N, 2): usable at any step (e.g. as a shaping potential)."""
        return np.asarray(self.feature_map(positions)) @ np.asarray(self.weights)


@dataclass
class DesignResult:
    """What a designer returns: the controller, its score on the design objective, a history."""

    controller: ControllerSpec
    score: float
    history: list[dict[str, Any]] = field(default_factory=list)
