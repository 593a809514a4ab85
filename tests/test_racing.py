"""Iterated racing (designers/racing.py) on cheap synthetic problems with a known optimum."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from scipy import stats

from designers.racing import (
    _CONFIG_CONSTRAINTS,
    IteratedRacing,
    ParameterSpace,
    RacingConfig,
    When,
    _truncnorm,
    categorical,
    friedman_test,
    integer,
    iteration_budget,
    n_configurations,
    n_iterations,
    overall_ranks,
    real,
)
from swarm_envs.errors import DesignError

# --------------------------------------------------------------------------------------------
# A synthetic problem: categorical + integer + conditional reals, instance effects and noise
# --------------------------------------------------------------------------------------------


def space() -> ParameterSpace:
    return ParameterSpace(
        [
            categorical("algo", ("a", "b", "c")),
            integer("n", 1, 10),
            real("x", 0, 1, when=When("algo", "==", "b")),
            real("y", 0, 1, when=When("algo", "==", "c")),
        ]
    )


OPTIMUM = {"algo": "b", "n": 7, "x": 0.7, "y": None}


def true_value(c: dict) -> float:
    v = {"a": 3.0, "b": 8.0, "c": 6.0}[c["algo"]] - 0.5 * abs(c["n"] - 7)
    if c["algo"] == "b":
        v -= 6 * abs(c["x"] - 0.7)
    if c["algo"] == "c":
        v -= 6 * abs(c["y"] - 0.2)
    return v


def score(configs: list[dict], seeds: list[int]) -> np.ndarray:
    out = []
    for c, s in zip(configs, seeds, strict=True):
        instance_effect = np.random.default_rng([s, 1]).uniform(-5, 5)  # shared by all on that instance
        key = [s, c["n"], round(100 * (c["x"] or 0)), round(100 * (c["y"] or 0)), "abc".index(c["algo"])]
        out.append(true_value(c) + instance_effect + np.random.default_rng(key).normal(0, 0.5))
    return np.array(out)


class Counting:
    """score_fn wrapper counting calls and pairs."""

    def __init__(self, fn=score, fail_at: int | None = None):
        self.fn, self.fail_at = fn, fail_at
        self.calls: list[tuple[list[dict], list[int]]] = []

    def __call__(self, configs, seeds):
        if self.fail_at is not None and len(self.calls) == self.fail_at:
            raise KeyboardInterrupt
        self.calls.append((list(configs), list(seeds)))
        return self.fn(configs, seeds)

    @property
    def pairs(self) -> int:
        return sum(len(c) for c, _ in self.calls)


# --------------------------------------------------------------------------------------------
# Finding the optimum
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_finds_the_known_optimum(seed):
    result = IteratedRacing(space(), budget=1500, seed=seed).run(score)
    best = result.best
    assert best["algo"] == "b" and best["y"] is None
    assert abs(best["n"] - 7) <= 1
    assert abs(best["x"] - 0.7) <= 0.1
    assert true_value(best) >= true_value(OPTIMUM) - 1.0
    assert result.best_n_instances >= 5
    assert result.budget_used <= 1500


# --------------------------------------------------------------------------------------------
# irace's formulas
# --------------------------------------------------------------------------------------------


def test_irace_formulas():
    assert [n_iterations(d) for d in (1, 2, 3, 4, 7, 8, 15, 16, 101)] == [2, 3, 3, 4, 4, 5, 5, 6, 8]
    assert iteration_budget(1000, 1, 4) == 250
    assert iteration_budget(1001, 3, 4) == 500
    assert n_configurations(250, 1) == 41  # floor(250 / (5 + 1))
    assert n_configurations(1250, 1) == 208  # Chocolate's first race with 10,000 runs
    # Elites' old results are budget already spent: floor((300 + 4 * 10) / max(5 + 2, 10 + 1)).
    assert n_configurations(300, 2, n_elites=4, n_old_instances=10, new_instances=1) == 30
    assert n_configurations(300, 2, n_elites=4, n_old_instances=2, new_instances=1) == floor_div(308, 7)
    assert n_configurations(300, 7, n_elites=4, n_old_instances=2, new_instances=1) == floor_div(308, 10)
    assert n_configurations(10**6, 1) == 1024


def floor_div(a: int, b: int) -> int:
    return a // b


def test_iterations_and_budget_split_follow_the_formulas():
    budget = 2000
    racer = IteratedRacing(space(), budget=budget, seed=5)
    d = racer.state.d
    assert d == 4
    assert racer.state.n_iterations == n_iterations(d) == 4
    assert racer.state.min_survival == 4
    result = racer.run(score)
    used, prev = 0, None
    for rec in result.history:
        j = rec["iteration"]
        n_iter = max(n_iterations(d), j)  # irace goes on past I while budget is left
        assert rec["n_iterations"] == n_iter
        assert rec["budget_iteration"] == (budget - used) // (n_iter - j + 1)
        if prev is None:
            expected = n_configurations(rec["budget_iteration"], j)
        else:
            expected = n_configurations(
                rec["budget_iteration"],
                j,
                n_elites=len(prev["elites"]),
                n_old_instances=prev["n_instances"],
                new_instances=1,
            )
        assert rec["n_planned"] == expected
        assert rec["n_configurations"] <= expected
        assert rec["evaluations"] <= rec["budget_iteration"]
        assert len(rec["elites"]) <= racer.state.min_survival
        used += rec["evaluations"]
        assert rec["budget_used"] == used
        prev = rec
    assert len(result.history) >= n_iterations(d)
    assert used <= budget


@pytest.mark.parametrize("budget,seed", [(120, 0), (300, 1), (777, 2), (1500, 3)])
def test_budget_is_never_exceeded(budget, seed):
    fn = Counting()
    result = IteratedRacing(space(), budget=budget, seed=seed).run(fn)
    assert fn.pairs == result.budget_used <= budget


def test_too_small_a_budget_is_a_clear_error():
    with pytest.raises(DesignError, match="at least 120"):
        IteratedRacing(space(), budget=100, seed=0).run(score)


def test_a_race_step_is_one_call():
    fn = Counting()
    result = IteratedRacing(space(), budget=1500, seed=4).run(fn)
    multi = 0
    for configs, seeds in fn.calls:
        n_seeds = len(set(seeds))
        assert 1 <= n_seeds <= 5  # the first 5 instances of a race go together (no test between them)
        multi += n_seeds > 1
        # a candidate appears at most once per instance of a call
        assert len({(str(c), s) for c, s in zip(configs, seeds, strict=True)}) == len(configs)
    assert multi <= len(result.history)


# --------------------------------------------------------------------------------------------
# Statistics
# --------------------------------------------------------------------------------------------


def test_friedman_discards_clearly_worse_and_keeps_equal():
    rng = np.random.default_rng(0)
    n = 10
    instance = rng.uniform(0, 100, size=(n, 1))
    good = instance + rng.normal(0, 0.01, size=(n, 1))
    costs = np.hstack([good, good, good, instance + 5 + rng.normal(0, 0.1, (n, 3))])
    res = friedman_test(costs)
    assert res.keep.tolist() == [True, True, True, False, False, False]
    assert res.p_value < 0.05
    # The statistic with its tie correction is Friedman's: same p-value as SciPy's.
    assert res.p_value == pytest.approx(stats.friedmanchisquare(*costs.T).pvalue)


def test_friedman_keeps_everything_when_there_is_no_difference():
    costs = np.tile(np.arange(8.0)[:, None], (1, 5))  # every candidate ties on every instance
    assert friedman_test(costs).keep.all()
    rng = np.random.default_rng(1)
    same = rng.normal(size=(6, 6))
    res = friedman_test(same)
    assert res.p_value > 0.05 and res.keep.all()


def test_two_candidates_switch_to_wilcoxon():
    rng = np.random.default_rng(2)
    a = rng.normal(size=20)
    res = friedman_test(np.column_stack([a, a + 3]))
    assert res.keep.tolist() == [True, False]
    res = friedman_test(np.column_stack([a, a]))
    assert res.keep.all()


def test_overall_ranks_prefer_more_instances():
    nan = np.nan
    costs = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, nan, 0.0]])
    r = overall_ranks(costs)
    assert np.argmin(r) == 2  # the most instances wins, then rank sums
    assert r[0] < r[1]  # both seen on 3 vs 2: column 0 (3 instances) before column 1


def test_truncated_normal_stays_in_range():
    rng = np.random.default_rng(3)
    xs = np.array([_truncnorm(rng, 0.9, 0.3, 0.0, 1.0) for _ in range(2000)])
    assert xs.min() >= 0 and xs.max() <= 1
    far = [_truncnorm(rng, -50.0, 1.0, 0.0, 1.0) for _ in range(100)]  # mass far below the range
    assert min(far) >= 0 and max(far) <= 1
    assert abs(np.mean([_truncnorm(rng, 0.5, 0.1, 0.0, 1.0) for _ in range(2000)]) - 0.5) < 0.01


# --------------------------------------------------------------------------------------------
# The conditional space
# --------------------------------------------------------------------------------------------


def test_conditional_params_are_absent_when_their_condition_fails():
    sp = space()
    rng = np.random.default_rng(0)
    sampled = [sp.sample_uniform(rng) for _ in range(300)]
    fn = Counting()
    IteratedRacing(sp, budget=800, seed=0).run(fn)
    sampled += [c for configs, _ in fn.calls for c in configs]  # also those drawn from the models
    for c in sampled:
        assert (c["x"] is not None) == (c["algo"] == "b")
        assert (c["y"] is not None) == (c["algo"] == "c")
        assert sp.validate(c) == c
        if c["x"] is not None:
            assert c["x"] == round(c["x"], 2)
    with pytest.raises(DesignError, match="must be absent"):
        sp.validate({"algo": "a", "n": 3, "x": 0.5, "y": None})
    with pytest.raises(DesignError, match="missing"):
        sp.validate({"algo": "b", "n": 3, "x": None, "y": None})


def test_dependent_upper_bound():
    sp = ParameterSpace([integer("k", 1, 4), integer("t", 0, 2, when=When("k", ">", 1), high_ref=("k", -2))])
    rng = np.random.default_rng(0)
    for _ in range(300):
        c = sp.sample_uniform(rng)
        assert (c["t"] is None) == (c["k"] == 1)
        if c["t"] is not None:
            assert 0 <= c["t"] <= c["k"] - 2


def test_space_errors_are_clear():
    with pytest.raises(DesignError, match="defined before"):
        ParameterSpace([real("x", 0, 1, when=When("a", "==", 1)), categorical("a", (1, 2))])
    with pytest.raises(DesignError, match="twice"):
        ParameterSpace([real("x", 0, 1), real("x", 0, 2)])
    with pytest.raises(DesignError, match="low <= high"):
        ParameterSpace([real("x", 1, 0)])


# --------------------------------------------------------------------------------------------
# Determinism, resumption, ask/tell
# --------------------------------------------------------------------------------------------


def test_same_seed_same_result():
    a = IteratedRacing(space(), budget=900, seed=11).run(score)
    b = IteratedRacing(space(), budget=900, seed=11).run(score)
    c = IteratedRacing(space(), budget=900, seed=12).run(score)
    assert a.history == b.history and a.best == b.best and a.best_score == b.best_score
    assert a.history != c.history


def test_resume_from_a_pickled_state_gives_the_uninterrupted_result():
    full = IteratedRacing(space(), budget=1500, seed=7).run(score)
    racer = IteratedRacing(space(), budget=1500, seed=7)
    racer.run(score, max_iterations=2)
    blob = pickle.dumps(racer.state)
    resumed = IteratedRacing(space(), budget=1500, seed=7, state=pickle.loads(blob)).run(score)
    assert resumed.history == full.history
    assert resumed.best == full.best and resumed.best_score == full.best_score


def test_resume_after_an_interruption_mid_iteration():
    full = IteratedRacing(space(), budget=1500, seed=8).run(score)
    saved: list[bytes] = []
    racer = IteratedRacing(space(), budget=1500, seed=8)
    with pytest.raises(KeyboardInterrupt):
        racer.run(Counting(fail_at=25), callback=lambda rec, st: saved.append(pickle.dumps(st)))
    assert saved  # at least one iteration finished before the interruption
    resumed = IteratedRacing(space(), budget=1500, seed=8, state=pickle.loads(saved[-1])).run(score)
    assert resumed.history == full.history and resumed.best == full.best


def test_ask_tell_is_the_same_as_run():
    full = IteratedRacing(space(), budget=1000, seed=9).run(score)
    racer = IteratedRacing(space(), budget=1000, seed=9)
    records = []
    while (req := racer.ask()) is not None:
        assert racer.ask() is req  # asking again re-asks the same pairs
        rec = racer.tell(score(req.configs, req.instances))
        if rec is not None:
            records.append(rec)
    assert records == full.history
    assert racer.result().best == full.best


def test_resume_must_be_the_same_design():
    racer = IteratedRacing(space(), budget=900, seed=1)
    racer.run(score, max_iterations=1)
    state = pickle.loads(pickle.dumps(racer.state))
    with pytest.raises(DesignError, match="seed"):
        IteratedRacing(space(), budget=900, seed=2, state=state).run(score)
    with pytest.raises(DesignError, match="budget"):
        IteratedRacing(space(), budget=901, seed=1, state=state).run(score)


def test_bad_scores_are_clear_errors():
    with pytest.raises(DesignError, match="one score per pair"):
        IteratedRacing(space(), budget=500, seed=0).run(lambda c, s: np.zeros(len(c) + 1))
    with pytest.raises(DesignError, match="NaN"):
        IteratedRacing(space(), budget=500, seed=0).run(lambda c, s: np.full(len(c), np.nan))


def test_soft_restart_happens_when_the_model_collapses():
    result = IteratedRacing(space(), budget=1500, seed=3).run(score)
    assert any(rec["soft_restart"] for rec in result.history)


# --------------------------------------------------------------------------------------------
# The config: one declarative table of constraints, each checked
# --------------------------------------------------------------------------------------------

_BAD = {
    "int": [-1, 1.5, "3", True],
    "open01": [0.0, 1.0, 1.5, "x"],
    "bool": [1, None],
    "float_or_none": [-0.1, "x", math.nan],
}


@pytest.mark.parametrize("name", sorted(_CONFIG_CONSTRAINTS))
def test_every_config_field_rejects_bad_values(name):
    kind, lo, _ = _CONFIG_CONSTRAINTS[name]
    bads = list(_BAD[kind])
    if kind == "int" and lo is not None and lo > 0:
        bads.append(int(lo) - 1)
    for bad in bads:
        if kind == "int" and bad == -1 and lo is None:
            continue
        with pytest.raises(DesignError, match=repr(name)):
            RacingConfig(**{name: bad}).validate()


def test_first_test_must_be_a_multiple_of_each_test():
    with pytest.raises(DesignError, match="multiple"):
        RacingConfig(first_test=5, each_test=2).validate()
    assert RacingConfig().validate() == RacingConfig()
