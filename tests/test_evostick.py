"""EvoStick: the network's input/output mapping, its JSON form, the evolution's rules, design and resume.

Nothing here runs the simulator: designs are scored by a fake evaluator whose scores follow a known rule.
"""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import designers.store
from designers.base import Policy, controller_from_json, load_controller, make_policy, save_controller
from designers.evostick import EvoStick, EvoStickConfig, breed, design, mutate
from designers.network import (
    N_WEIGHTS,
    Network,
    NetworkPolicy,
    network_inputs,
    outputs_to_actions,
)
from designers.store import DesignStore
from swarm_envs.errors import ControllerError, DesignError

# --------------------------------------------------------------------------------------------
# Network inputs (SPEC §4), one block at a time
# --------------------------------------------------------------------------------------------


def obs_with(**blocks: Any) -> np.ndarray:
    """One observation (22,) of zeros with some blocks set."""
    obs = np.zeros(22, dtype=np.float32)
    where = {"proximity": slice(0, 8), "light": slice(8, 16), "ground": slice(16, 19), "n": 19, "v": slice(20, 22)}
    for name, value in blocks.items():
        obs[where[name]] = value
    return obs


def test_sensor_inputs_are_copied_in_order() -> None:
    prox = np.linspace(0.1, 0.8, 8)
    light = np.linspace(0.9, 0.2, 8)
    ground = [0.0, 0.5, 1.0]
    x = network_inputs(obs_with(proximity=prox, light=light, ground=ground))
    assert x.shape == (25,)
    np.testing.assert_allclose(x[0:8], prox, rtol=1e-6)
    np.testing.assert_allclose(x[8:16], light, rtol=1e-6)
    np.testing.assert_allclose(x[16:19], ground)


@pytest.mark.parametrize("n", [0, 1, 3, 19, 100])
def test_neighbour_input(n: int) -> None:
    expected = 1 - 2 / (1 + math.exp(n)) if n < 700 else 1.0
    assert network_inputs(obs_with(n=n))[19] == pytest.approx(expected, abs=1e-12)


def test_bias_is_one_and_zero_observation_gives_only_bias() -> None:
    x = network_inputs(obs_with())
    assert x[24] == 1.0
    np.testing.assert_array_equal(x[:24], 0.0)


@pytest.mark.parametrize("angle_deg", [0.0, 45.0, 100.0, 135.0, 200.0, 225.0, 300.0, 315.0])
@pytest.mark.parametrize("length", [0.02, 0.3, 3.0])
def test_attraction_inputs(angle_deg: float, length: float) -> None:
    a = math.radians(angle_deg)
    x = network_inputs(obs_with(v=[length * math.cos(a), length * math.sin(a)]))
    scaled = 2 / (1 + math.exp(-length)) - 1  # the rescaled length of V
    for k, u_deg in enumerate([45.0, 135.0, 225.0, 315.0]):
        expected = max(0.0, scaled * math.cos(a - math.radians(u_deg)))
        assert x[20 + k] == pytest.approx(expected, abs=1e-6), (k, u_deg)


def test_attraction_along_a_unit_vector_feeds_only_that_input() -> None:
    length = 0.5
    v = length * np.array([math.cos(math.radians(225)), math.sin(math.radians(225))])
    x = network_inputs(obs_with(v=v))
    np.testing.assert_allclose(x[20:24], [0, 0, 2 / (1 + math.exp(-length)) - 1, 0], atol=1e-6)


def test_inputs_keep_leading_shape() -> None:
    obs = np.random.default_rng(0).random((3, 4, 22))
    x = network_inputs(obs)
    assert x.shape == (3, 4, 25)
    np.testing.assert_allclose(x[1, 2], network_inputs(obs[1, 2]))


def test_inputs_reject_wrong_width() -> None:
    with pytest.raises(ValueError, match="22"):
        network_inputs(np.zeros((2, 21)))


# --------------------------------------------------------------------------------------------
# Outputs and the policy
# --------------------------------------------------------------------------------------------


def test_zero_sum_gives_still_wheels() -> None:
    assert outputs_to_actions(0.0) == 0.0
    policy = NetworkPolicy([Network.zeros()])
    policy.reset(4, [0])
    np.testing.assert_array_equal(policy.act(np.random.default_rng(1).random((1, 4, 22))), 0.0)


def test_large_sums_give_full_speed() -> None:
    w = np.zeros((25, 2))
    w[24] = [5.0, -5.0]  # bias to left wheel +5, to right wheel -5
    policy = NetworkPolicy([Network.from_array(w)])
    policy.reset(2, [0])
    actions = policy.act(np.zeros((1, 2, 22), dtype=np.float32))
    assert actions.shape == (1, 2, 2)
    np.testing.assert_allclose(actions[..., 0], 1.0, atol=1e-6)
    np.testing.assert_allclose(actions[..., 1], -1.0, atol=1e-6)


@pytest.mark.parametrize("x", [-1.0, -0.2, 0.05, 0.3, 2.0])
def test_output_is_sigmoid_mapped_to_minus_one_one(x: float) -> None:
    sigmoid = 1 / (1 + math.exp(-4.924273 * x))
    assert outputs_to_actions(x) == pytest.approx(2 * sigmoid - 1, abs=1e-12)


def per_robot_reference(spec: Network, obs: np.ndarray) -> np.ndarray:
    """The network of one robot, written from the formulas with plain loops."""
    w = np.array(spec.weights).reshape(25, 2)
    x = network_inputs(obs)
    out = []
    for j in range(2):
        s = sum(x[i] * w[i, j] for i in range(25))
        out.append(2 / (1 + math.exp(-4.924273 * s)) - 1)
    return np.array(out)


def random_networks(k: int, seed: int = 0) -> list[Network]:
    rng = np.random.default_rng(seed)
    return [Network.from_array(rng.uniform(-2, 2, N_WEIGHTS)) for _ in range(k)]


def test_batched_policy_equals_per_arena_and_per_robot() -> None:
    rng = np.random.default_rng(2)
    specs = random_networks(3)
    obs = rng.random((3, 5, 22)).astype(np.float32)
    obs[..., 19] = rng.integers(0, 6, (3, 5))
    obs[..., 20:22] = rng.normal(0, 0.1, (3, 5, 2))
    policy = make_policy(specs)  # through the family registry
    assert isinstance(policy, NetworkPolicy) and isinstance(policy, Policy)
    policy.reset(5, [0, 1, 2])
    actions = policy.act(obs)
    assert actions.shape == (3, 5, 2) and np.all(np.abs(actions) <= 1)
    for b, spec in enumerate(specs):
        single = NetworkPolicy([spec])
        single.reset(5, [0])
        np.testing.assert_allclose(actions[b], single.act(obs[b : b + 1])[0], atol=1e-6)
        for r in range(5):
            np.testing.assert_allclose(actions[b, r], per_robot_reference(spec, obs[b, r]), atol=1e-5)


def test_policy_checks_shapes() -> None:
    policy = NetworkPolicy(random_networks(2))
    policy.reset(3, [0, 1])
    with pytest.raises(ValueError, match=r"\(2, N, 22\)"):
        policy.act(np.zeros((3, 3, 22)))
    with pytest.raises(ValueError, match="3 robots"):
        policy.act(np.zeros((2, 4, 22)))
    with pytest.raises(ValueError, match="one seed per arena"):
        policy.reset(3, [0])


# --------------------------------------------------------------------------------------------
# Weights: clipping, validation, JSON
# --------------------------------------------------------------------------------------------


def test_from_array_clips_and_accepts_matrix() -> None:
    w = np.linspace(-8, 8, N_WEIGHTS)
    net = Network.from_array(w.reshape(25, 2))
    assert min(net.weights) == -5.0 and max(net.weights) == 5.0
    np.testing.assert_array_equal(net.matrix.reshape(-1), np.clip(w, -5, 5))
    assert net.matrix[24, 1] == net.weights[49]  # row-major: input 24, right wheel


@pytest.mark.parametrize(
    ("body", "match"),
    [
        ({"weights": [0.0] * 49}, "exactly 50"),
        ({"weights": [0.0] * 51}, "exactly 50"),
        ({"weights": [0.0] * 49 + [5.5]}, r"'weights'\[49\] must be in \[-5, 5\]"),
        ({"weights": [-5.01] + [0.0] * 49}, r"'weights'\[0\] must be in \[-5, 5\]"),
        ({"weights": [0.0] * 10 + [float("nan")] + [0.0] * 39}, r"'weights'\[10\] must be a finite"),
        ({"weights": [0.0] * 3 + [float("inf")] + [0.0] * 46}, r"'weights'\[3\] must be a finite"),
        ({"weights": [0.0] * 49 + ["1"]}, r"'weights'\[49\] .* must be a number"),
        ({"weights": [True] + [0.0] * 49}, r"'weights'\[0\] .* must be a number"),
        ({"weights": "0 0 0"}, "must be a list"),
        ({}, "needs 'weights'"),
        ({"weights": [0.0] * 50, "wieghts": 1}, "unknown key .wieghts."),
    ],
)
def test_from_json_rejects_bad_weights(body: dict[str, Any], match: str) -> None:
    with pytest.raises(ControllerError, match=match):
        Network.from_json(body)


def test_constructor_validates_too() -> None:
    with pytest.raises(ControllerError, match="must be in"):
        Network((6.0,) + (0.0,) * 49)
    assert Network([1, 2] + [0] * 48).weights[:2] == (1.0, 2.0)  # lists and ints are normalised


def test_save_load_round_trip(tmp_path: Path) -> None:
    net = random_networks(1, seed=5)[0]
    path = tmp_path / "controller.json"
    save_controller(net, path)
    data = json.loads(path.read_text())
    assert data["family"] == "network" and len(data["weights"]) == 50
    assert load_controller(path) == net
    assert load_controller(tmp_path) == net  # a design directory holding controller.json
    assert controller_from_json({"family": "network", **net.to_json()}) == net


# --------------------------------------------------------------------------------------------
# Selection and mutation
# --------------------------------------------------------------------------------------------


def test_breed_keeps_elites_and_mutates_copies_of_elites() -> None:
    config = EvoStickConfig()
    rng = np.random.default_rng(3)
    population = rng.uniform(-1, 1, (100, 50))
    fitness = rng.permutation(100).astype(float)
    new, origin = breed(population, fitness, rng, config)
    assert new.shape == (100, 50) and origin.shape == (100,)
    best20 = np.argsort(-fitness)[:20]
    # The 20 elites, unchanged, best first.
    np.testing.assert_array_equal(origin[:20], best20)
    np.testing.assert_array_equal(new[:20], population[best20])
    # Exactly 80 children, each a mutated copy of an elite.
    children, parents = new[20:], origin[20:]
    assert len(children) == 80
    assert set(parents) <= set(best20)
    assert np.all(np.any(children != population[parents], axis=1))
    assert len(set(parents)) > 10  # drawn among all elites, not one
    assert np.all(np.abs(new) <= 5)


def test_breed_ties_keep_population_order() -> None:
    config = EvoStickConfig(population=6, elites=2)
    _, origin = breed(np.zeros((6, 50)), np.array([1.0, 3, 3, 0, 3, 2]), np.random.default_rng(0), config)
    np.testing.assert_array_equal(origin[:2], [1, 2])


def test_normal_mutation_adds_uniform_step() -> None:
    config = EvoStickConfig(severe_probability=0.0)
    parents = np.random.default_rng(4).uniform(-1, 1, (80, 50))
    delta = mutate(parents, np.random.default_rng(5), config) - parents
    assert np.all((delta > -1) & (delta < 1)) and np.all(delta != 0)
    assert delta.min() < -0.95 and delta.max() > 0.95  # spans (-1, 1)


def test_severe_mutation_replaces_about_a_fifth() -> None:
    config = EvoStickConfig(severe_probability=1.0)
    parents = np.full((80, 50), 3.0)  # outside U(-1, 1), so replaced weights are recognisable
    children = mutate(parents, np.random.default_rng(6), config)
    replaced = children != 3.0
    assert 0.17 < replaced.mean() < 0.23
    assert np.all(np.abs(children[replaced]) < 1)


def test_half_of_mutations_are_severe() -> None:
    parents = np.full((400, 50), 3.0)
    children = mutate(parents, np.random.default_rng(7), EvoStickConfig())
    severe = (children == 3.0).mean(axis=1) > 0.5  # a normal mutation moves every weight
    assert 160 < severe.sum() < 240


def test_mutation_clips_to_bounds() -> None:
    parents = np.full((80, 50), 4.9)
    parents[::2] = -4.9
    children = mutate(parents, np.random.default_rng(8), EvoStickConfig(severe_probability=0.0))
    assert children.max() == 5.0 and children.min() == -5.0
    assert np.all(np.abs(children) <= 5)


# --------------------------------------------------------------------------------------------
# A fake evaluator (a known scoring rule, no simulator)
# --------------------------------------------------------------------------------------------

TARGET = np.linspace(-4, 4, N_WEIGHTS)


class FakeEvaluator:
    """Scores a network by a known rule: minus its squared distance to TARGET, plus seed-dependent noise."""

    def __init__(self, noise: float = 0.0, fail_after: int | None = None) -> None:
        self.noise = noise
        self.fail_after = fail_after
        self.calls: list[tuple[int, list[int]]] = []

    def evaluate(self, specs: Any, seeds: Any, objective: Any) -> np.ndarray:
        if self.fail_after is not None and len(self.calls) >= self.fail_after:
            raise KeyboardInterrupt  # as if the user pressed Ctrl-C during a generation
        self.calls.append((len(specs), sorted(set(seeds))))
        w = np.array([s.weights for s in specs])
        noise = np.array([np.random.default_rng(s).normal() for s in seeds])
        return -((w - TARGET) ** 2).sum(axis=1) + self.noise * noise


class FakeObjective:
    name = "fake"


SMALL = EvoStickConfig(population=20, seeds_per_generation=3, elites=4)  # 60 runs a generation


def run(budget: int, seed: int = 0, evaluator: FakeEvaluator | None = None, **kw: Any) -> Any:
    return design(
        "fake-mission", FakeObjective(), budget, seed, evaluator or FakeEvaluator(noise=1.0), progress=False, **kw
    )


# --------------------------------------------------------------------------------------------
# design()
# --------------------------------------------------------------------------------------------


def test_default_budget_gives_generations_of_1000_shared_seed_runs() -> None:
    evaluator = FakeEvaluator()
    result = run(10_999, evaluator=evaluator)  # 10,999 runs = 10 generations
    assert len(evaluator.calls) == 10 and len(result.history) == 10
    for n_pairs, seeds in evaluator.calls:
        assert n_pairs == 1000 and len(seeds) == 10  # 100 individuals x the same 10 seeds
    assert len({tuple(s) for _, s in evaluator.calls}) == 10  # new seeds every generation
    assert [r["runs"] for r in result.history] == list(range(1000, 11_000, 1000))


def test_design_improves_and_returns_best_of_last_generation() -> None:
    result = run(60 * 30, config=SMALL, evaluator=FakeEvaluator(noise=0.0))
    best = [r["best_score"] for r in result.history]
    assert all(b2 >= b1 for b1, b2 in itertools.pairwise(best))  # elites survive a noiseless score
    assert best[-1] > best[0] + 100
    assert result.history[-1]["mean_score"] > result.history[0]["mean_score"]
    assert isinstance(result.controller, Network)
    assert result.score == best[-1]
    assert list(result.controller.weights) == result.history[-1]["best_weights"]
    assert result.score == pytest.approx(-((np.array(result.controller.weights) - TARGET) ** 2).sum())


def test_same_seed_same_design_other_seed_other_design() -> None:
    a, b, c = run(180, 1, config=SMALL), run(180, 1, config=SMALL), run(180, 2, config=SMALL)
    assert a.controller == b.controller and a.history == b.history
    assert a.controller != c.controller


def test_resume_after_interruption_matches_uninterrupted(tmp_path: Path) -> None:
    full = run(60 * 6, config=SMALL, out_dir=tmp_path / "full")
    with pytest.raises(KeyboardInterrupt):
        run(60 * 6, config=SMALL, out_dir=tmp_path / "cut", evaluator=FakeEvaluator(noise=1.0, fail_after=3))
    evaluator = FakeEvaluator(noise=1.0)
    resumed = run(60 * 6, config=SMALL, out_dir=tmp_path / "cut", resume=True, evaluator=evaluator)
    assert len(evaluator.calls) == 3  # only the generations that were not finished
    assert resumed.controller == full.controller
    assert resumed.score == full.score
    assert resumed.history == full.history
    assert load_controller(tmp_path / "cut") == full.controller


def test_resume_with_larger_budget_continues(tmp_path: Path) -> None:
    full = run(60 * 5, config=SMALL)
    run(60 * 2, config=SMALL, out_dir=tmp_path)
    continued = run(60 * 5, config=SMALL, out_dir=tmp_path, resume=True)
    assert continued.controller == full.controller and continued.history == full.history


def test_resume_of_finished_design_evaluates_nothing(tmp_path: Path) -> None:
    first = run(120, config=SMALL, out_dir=tmp_path)
    evaluator = FakeEvaluator(noise=1.0, fail_after=0)
    again = run(120, config=SMALL, out_dir=tmp_path, resume=True, evaluator=evaluator)
    assert again.controller == first.controller and again.history == first.history


def test_resume_recovers_a_record_lost_after_the_state_was_saved(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    class LosingStore(DesignStore):
        def append_history(self, record: Any) -> None:
            if record["generation"] == 1:
                raise KeyboardInterrupt  # interrupted between save_state and append_history
            super().append_history(record)

    full = run(60 * 3, config=SMALL)
    monkeypatch.setattr(designers.store, "DesignStore", LosingStore)
    with pytest.raises(KeyboardInterrupt):
        run(60 * 3, config=SMALL, out_dir=tmp_path)
    monkeypatch.undo()
    assert len(DesignStore(tmp_path).history()) == 1
    resumed = run(60 * 3, config=SMALL, out_dir=tmp_path, resume=True)
    assert resumed.history == full.history
    assert DesignStore(tmp_path).history() == full.history


def test_resume_repairs_a_torn_history_line(tmp_path: Path) -> None:
    full = run(60 * 3, config=SMALL)
    with pytest.raises(KeyboardInterrupt):
        run(60 * 3, config=SMALL, out_dir=tmp_path, evaluator=FakeEvaluator(noise=1.0, fail_after=2))
    with open(tmp_path / "history.jsonl", "a") as f:
        f.write('{"generation": 2, "ru')  # a crash while appending
    run(60 * 3, config=SMALL, out_dir=tmp_path, resume=True)
    assert DesignStore(tmp_path).history() == full.history
    assert json.loads((tmp_path / "scores.json").read_text())["score"] == full.score


def test_resume_refuses_another_design(tmp_path: Path) -> None:
    run(60, config=SMALL, out_dir=tmp_path, seed=1)
    with pytest.raises(DesignError, match="seed"):
        run(120, config=SMALL, out_dir=tmp_path, seed=2, resume=True)
    with pytest.raises(DesignError, match="config"):
        other = EvoStickConfig(population=20, seeds_per_generation=3, elites=5)
        run(120, config=other, out_dir=tmp_path, seed=1, resume=True)
    with pytest.raises(DesignError, match="resume=True"):
        run(120, config=SMALL, out_dir=tmp_path, seed=1)  # would overwrite a design
    run(120, config=SMALL, out_dir=tmp_path / "two")
    with pytest.raises(DesignError, match="budget >= 120"):
        run(60, config=SMALL, out_dir=tmp_path / "two", resume=True)  # fewer generations than it holds


def test_design_argument_errors() -> None:
    with pytest.raises(DesignError, match="'budget' of EvoStick must be an int >= 1000"):
        run(999)
    with pytest.raises(DesignError, match="'seed'"):
        run(1000, seed=1.5)
    with pytest.raises(DesignError, match="out_dir"):
        run(1000, resume=True)


@pytest.mark.parametrize(
    ("name", "bad"),
    [
        ("population", 1),
        ("population", 10.0),
        ("seeds_per_generation", 0),
        ("elites", 0),
        ("elites", 100),
        ("perturbation", 0.0),
        ("perturbation", float("nan")),
        ("severe_probability", 1.5),
        ("severe_fraction", -0.1),
    ],
)
def test_config_rejects_bad_values(name: str, bad: Any) -> None:
    with pytest.raises(DesignError, match=f"The '{name}' parameter of EvoStickConfig must be"):
        EvoStickConfig(**{name: bad}).validate()


def test_ask_tell() -> None:
    evo = EvoStick(SMALL, seed=0)
    specs, seeds = evo.ask()
    assert evo.ask() == (specs, seeds)  # asking again does not draw again
    assert len(specs) == 60 and specs[0] is specs[2] and seeds[:3] == seeds[3:6]
    with pytest.raises(DesignError, match="one score per"):
        evo.tell(np.zeros(59))
    with pytest.raises(DesignError, match="NaN"):
        evo.tell(np.full(60, np.nan))
    record = evo.tell(np.arange(60.0))
    assert record["generation"] == 0 and evo.generation_ == 1
    assert evo.best_ is not None and evo.best_[1] == pytest.approx(np.arange(57.0, 60).mean())
    restored = EvoStick.from_state(json.loads(json.dumps(evo.state_dict())), SMALL)
    assert restored.ask() == evo.ask()


def test_progress_bar_shows_generations(capsys: pytest.CaptureFixture[str]) -> None:
    design("fake-mission", FakeObjective(), 120, 0, FakeEvaluator(), config=SMALL, progress=True)
    err = capsys.readouterr().err
    assert "EvoStick" in err and "2/2" in err
