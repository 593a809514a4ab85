"""The apprenticeship loop (irl.apprenticeship) with a fake designer and a fake evaluator.

No simulator: the fake controller ``Gather(x, y)`` ends every run with the swarm packed around
(x, y) (plus noise drawn from the run's seed), and the fake designer picks, among ``budget``
random points, the one whose final state scores best under the objective it is given. With the
Homing demonstrations (the swarm packed on the home disc) the loop should find the home disc.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest

import designers.automode  # noqa: F401  (register the built-in families before the fake one)
import irl
from designers.base import DesignResult, RunOutcome, controller_to_json, register_family
from irl.apprenticeship import ApprenticeshipConfig, learn
from swarm_envs.errors import DemonstrationError, DesignError
from swarm_envs.mission import load_mission


@dataclass(frozen=True)
class Gather:
    """Fake controller: the swarm ends packed around (x, y)."""

    family: ClassVar[str] = "test_gather"
    x: float
    y: float

    def to_json(self) -> dict[str, Any]:
        return {"x": self.x, "y": self.y}


register_family("test_gather", lambda d: Gather(**d), None)

# 20 robots on a hexagonal patch 0.08 m apart, centred on the origin.
_g = np.array([(i + 0.5 * (j % 2), j * np.sqrt(3) / 2) for j in range(-2, 3) for i in range(-2, 3)])
LAYOUT = (_g[np.argsort(np.linalg.norm(_g, axis=1), kind="stable")][:20] - 0.0) * 0.08


class FakeEvaluator:
    """run(specs, seeds): each run ends with the swarm around its controller's point, jittered by its seed."""

    def __init__(self) -> None:
        self.seeds: list[int] = []

    def run(self, specs, seeds) -> RunOutcome:
        self.seeds += list(seeds)
        pos = []
        for spec, seed in zip(specs, seeds, strict=True):
            shift = np.random.default_rng(seed).normal(0, 0.02, 2)
            pos.append(np.array([spec.x, spec.y]) + shift + LAYOUT)
        pos = np.stack(pos)
        f = (np.linalg.norm(pos - (0.0, -0.7), axis=-1) <= 0.3).sum(-1).astype(float)  # robots on home
        return RunOutcome(pos, np.zeros(pos.shape[:2]), f)


def fake_design(mission, objective, budget, seed, evaluator, *, out_dir=None, resume=False, progress=True):
    """Random search: the best of ``budget`` random points under ``objective``."""
    rng = np.random.default_rng(seed)
    points = rng.uniform(-0.8, 0.8, (budget, 2))
    specs = [Gather(float(x), float(y)) for x, y in points]
    scores = objective(evaluator.run(specs, rng.integers(2**31, size=budget)))
    best = int(np.argmax(scores))
    if out_dir is not None:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        (Path(out_dir) / "fake_design.txt").write_text(f"{specs[best]} {scores[best]}\n")
    return DesignResult(specs[best], float(scores[best]), [])


MISSION = load_mission("homing")
DEMOS = irl.load_demonstrations(irl.shipped_demonstrations("homing"), MISSION)
PHI = irl.landmark_features(MISSION)
START = Gather(0.0, 0.7)  # the swarm far north of the home disc
CONFIG = ApprenticeshipConfig(mu_runs=3)


def run(**kw):
    args = dict(budget=150, iterations=4, seed=7, progress=False, config=CONFIG, initial_controller=START)
    args.update(kw)
    return learn(MISSION, DEMOS, PHI, args.pop("designer", fake_design), args.pop("evaluator", FakeEvaluator()), **args)


def same(a: irl.ApprenticeshipResult, b: irl.ApprenticeshipResult) -> None:
    assert a.controller == b.controller and a.chosen == b.chosen
    for field in ("mus", "distances", "weights", "margins", "final_positions", "mu_e"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert a.controllers == b.controllers
    assert a.history == b.history


def test_loop_finds_the_home_disc():
    result = run(iterations=5)
    assert len(result.controllers) == 6 and result.mus.shape == (6, PHI.n_features)
    assert result.weights.shape == (5, PHI.n_features) and result.margins.shape == (5,)
    np.testing.assert_allclose(np.linalg.norm(result.weights, axis=1), 1.0)
    assert result.distances[result.chosen] == result.distances.min() < result.distances[0] / 3
    assert np.hypot(result.controller.x, result.controller.y + 0.7) < 0.15
    # The first w points from mu_0 to mu_E: more weight where the demonstrations score higher.
    assert result.weights[0] @ (result.mu_e - result.mus[0]) > 0
    np.testing.assert_array_equal(result.w, result.weights[result.chosen - 1])


@pytest.mark.parametrize("solver", sorted(irl.SOLVERS))
def test_every_solver_runs(solver):
    result = run(iterations=2, config=ApprenticeshipConfig(mu_runs=2, solver=solver))
    assert len(result.controllers) == 3 and result.distances.min() < result.distances[0]


def test_seeds_never_repeat_and_depend_on_the_seed():
    ev = FakeEvaluator()
    result = run(evaluator=ev, iterations=3)
    mu_seeds = [s for r in result.history for s in r["mu_seeds"]]
    design_seeds = [r["design_seed"] for r in result.history[1:]]
    assert len(set(mu_seeds + design_seeds)) == len(mu_seeds) + len(design_seeds)
    assert len(mu_seeds) == 4 * CONFIG.mu_runs
    same(result, run(iterations=3))  # same seed, same run
    assert run(iterations=3, seed=8).history[0]["mu_seeds"] != result.history[0]["mu_seeds"]


def test_epsilon_and_selection():
    stopped = run(config=ApprenticeshipConfig(mu_runs=2, epsilon=1e9))
    assert len(stopped.controllers) == 1 and "epsilon" in stopped.stopped
    assert stopped.controller == START and stopped.w is None
    last = run(iterations=2, config=ApprenticeshipConfig(mu_runs=2, selection="last"))
    assert last.chosen == 2


def test_history_and_resume(tmp_path):
    pytest.importorskip("designers.store", reason="designers.store (DesignStore) is not written yet")
    full = run(out_dir=tmp_path / "full")
    history = list(__import__("designers.store").store.DesignStore(tmp_path / "full").history())
    assert [r["iteration"] for r in history] == [0, 1, 2, 3, 4]
    assert history[1]["controller"] == controller_to_json(full.controllers[1])
    assert set(history[2]) >= {"iteration", "w", "t", "mu", "distance", "controller"}
    assert (tmp_path / "full" / "iter_003" / "fake_design.txt").is_file()

    # Interrupt during the design of iteration 3, then resume.
    calls = {"n": 0}

    @functools.wraps(fake_design)  # the same designer, as far as the stored run can tell
    def flaky(*args, **kw):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        return fake_design(*args, **kw)

    with pytest.raises(KeyboardInterrupt):
        run(out_dir=tmp_path / "cut", designer=flaky)
    with pytest.raises(DesignError, match="Pass resume=True"):
        run(out_dir=tmp_path / "cut")
    with pytest.raises(DesignError, match="its seed is 7, this call's is 8"):
        run(out_dir=tmp_path / "cut", resume=True, seed=8)
    same(run(out_dir=tmp_path / "cut", resume=True), full)

    # A finished run resumed with more iterations continues it, as if run that long at once.
    same(run(out_dir=tmp_path / "full", resume=True, iterations=5), run(iterations=5))


def test_plots(tmp_path):
    import irl.plots

    result = run(iterations=2)
    paths = irl.plots.plot_result(result, MISSION, DEMOS, tmp_path)
    assert [p.name for p in paths] == ["weights.png", "convergence.png", "positions.png"]
    assert all(p.stat().st_size > 1000 and p.read_bytes()[:4] == b"\x89PNG" for p in paths)


@pytest.mark.parametrize(
    "param, bad",
    [("iterations", -1), ("epsilon", -0.1), ("solver", "svn"), ("mu_runs", 0), ("budget", 0), ("selection", "best")],
)
def test_every_config_parameter_is_checked(param, bad):
    with pytest.raises(DesignError, match=f"The '{param}' parameter of ApprenticeshipConfig must be"):
        run(config=ApprenticeshipConfig(**{param: bad}), budget=None, iterations=None)


def test_bad_arguments():
    with pytest.raises(DemonstrationError, match="has 19 robots"):
        learn(MISSION, DEMOS[:, :19], PHI, fake_design, FakeEvaluator(), seed=0, progress=False)
    with pytest.raises(DesignError, match="resume=True needs the 'out_dir'"):
        run(resume=True)
    with pytest.raises(DesignError, match="run\\(specs, seeds\\)"):
        run(evaluator=object())


def test_default_initial_controller_is_exploration():
    from irl.apprenticeship import _initial_controller

    spec = _initial_controller(None, 0)
    assert spec.family == "pfsm" and len(spec.states) == 1
    drawn = _initial_controller(designers.automode.random_pfsm, 5)
    assert drawn == _initial_controller(designers.automode.random_pfsm, 5)
