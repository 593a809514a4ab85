"""Chocolate (designers/chocolate.py) and the design store (designers/store.py), with fake evaluators.

No simulator here: a fake evaluator scores PFSMs by a known rule, so these tests are fast and
independent of the engine.
"""

from __future__ import annotations

import json
import pickle

import numpy as np
import pytest

from designers.automode import PFSM, PHOTOTAXIS, State, Transition, format_pfsm, parse_pfsm
from designers.base import load_controller
from designers.chocolate import config_to_pfsm, design, pfsm_space, pfsm_to_config
from designers.racing import IteratedRacing, n_iterations
from designers.store import DesignStore
from swarm_envs.errors import ControllerError, DesignError


class Objective:
    name = "fake-F"


class FakeEvaluator:
    """Rewards a phototaxis initial state and few states; noise depends on the seed only."""

    def __init__(self, fail_at_call: int | None = None):
        self.fail_at_call = fail_at_call
        self.calls: list[tuple[list[PFSM], list[int]]] = []

    def evaluate(self, specs, seeds, objective):
        assert objective.name == "fake-F"
        if self.fail_at_call is not None and len(self.calls) == self.fail_at_call:
            raise KeyboardInterrupt
        self.calls.append((list(specs), list(seeds)))
        out = []
        for p, s in zip(specs, seeds, strict=True):
            assert isinstance(p, PFSM)
            v = 10.0 * (p.states[0].behaviour == PHOTOTAXIS) - 0.5 * len(p.states)
            out.append(v + np.random.default_rng([s, 3]).normal(0, 1.0))
        return np.array(out)


# --------------------------------------------------------------------------------------------
# The grammar as a parameter space
# --------------------------------------------------------------------------------------------


def test_space_is_automode_chocolates():
    sp = pfsm_space()
    assert sp.d == 101  # NumStates + 4 x 5 per state + 16 x 5 per transition
    assert n_iterations(sp.d) == 8


def _sampled_configs(n_uniform: int = 1500) -> list[dict]:
    sp = pfsm_space()
    rng = np.random.default_rng(0)
    configs = [sp.sample_uniform(rng) for _ in range(n_uniform)]
    seen: list[dict] = []

    def collect(cs, seeds):
        seen.extend(cs)
        noise = [np.random.default_rng(s).normal() for s in seeds]
        return np.array([float(c["NumStates"]) for c in cs]) + noise

    IteratedRacing(sp, budget=1200, seed=1).run(collect)  # configurations sampled from the models too
    return configs + seen


def test_every_sampled_config_is_a_valid_pfsm_and_round_trips():
    sp = pfsm_space()
    for c in _sampled_configs():
        pfsm = config_to_pfsm(c)
        text = format_pfsm(pfsm)
        assert parse_pfsm(text) == pfsm, text
        assert pfsm_to_config(pfsm) == c
        n = c["NumStates"]
        assert len(pfsm.states) == n
        for k, s in enumerate(pfsm.states):
            assert (len(s.transitions) > 0) == (n > 1)
            assert all(t.target != k and 0 <= t.target < n for t in s.transitions)
        assert sp.validate(c) == c


def test_relative_targets_become_absolute():
    text = (
        "--nstates 3 --s0 1 --n0 2 --n0x0 0 --c0x0 5 --p0x0 0.5 --n0x1 1 --c0x1 5 --p0x1 0.5 "
        "--s1 2 --n1 2 --n1x0 0 --c1x0 3 --p1x0 4 --w1x0 2.5 --n1x1 1 --c1x1 0 --p1x1 0.25 "
        "--s2 0 --rwm2 7 --n2 1 --n2x0 1 --c2x0 2 --p2x0 1"
    )
    c = pfsm_to_config(parse_pfsm(text))
    assert (c["N1x0"], c["N1x1"], c["N2x0"]) == (0, 1, 1)
    assert (c["B1x0"], c["W1x0"], c["P1x0"]) == (4, 2.5, None)
    pfsm = config_to_pfsm(c)
    assert [t.target for t in pfsm.states[0].transitions] == [1, 2]
    assert [t.target for t in pfsm.states[1].transitions] == [0, 2]
    assert [t.target for t in pfsm.states[2].transitions] == [1]
    assert pfsm.states[2].param == 7


def test_spec_examples():
    inside = [
        "--nstates 1 --s0 0 --rwm0 50",
        "--nstates 2 --s0 2 --n0 1 --n0x0 0 --c0x0 2 --p0x0 0.11 --s1 0 --rwm1 4 --n1 1 --n1x0 0 --c1x0 0 --p1x0 0.18",
        "--nstates 4 --s0 4 --att0 3.29 --n0 3 --n0x0 1 --c0x0 1 --p0x0 0.89 --n0x1 1 --c0x1 0 --p0x1 0.12 --n0x2 0 "
        "--c0x2 0 --p0x2 0.53 --s1 0 --rwm1 46 --n1 4 --n1x0 0 --c1x0 5 --p1x0 0.21 --n1x1 1 --c1x1 5 --p1x1 0.47 "
        "--n1x2 2 --c1x2 5 --p1x2 0.19 --n1x3 0 --c1x3 3 --p1x3 2 --w1x3 3.25 --s2 0 --rwm2 57 --n2 1 --n2x0 0 "
        "--c2x0 5 --p2x0 0.46 --s3 1 --n3 3 --n3x0 2 --c3x0 2 --p3x0 0.05 --n3x1 0 --c3x1 1 --p3x1 0.92 --n3x2 0 "
        "--c3x2 3 --p3x2 9 --w3x2 14.84",
    ]
    for text in inside:
        pfsm = parse_pfsm(text)
        assert config_to_pfsm(pfsm_to_config(pfsm)) == pfsm
    # A multi-state PFSM with a state without transitions is valid AutoMoDe, but outside Chocolate's
    # space (AutoMoDe's irace file gives every state 1..4 transitions).
    outside = parse_pfsm("--nstates 2 --s0 0 --rwm0 50 --n0 1 --n0x0 0 --c0x0 0 --p0x0 1.0 --s1 1")
    with pytest.raises(ControllerError, match="no transition"):
        pfsm_to_config(outside)


# --------------------------------------------------------------------------------------------
# design()
# --------------------------------------------------------------------------------------------


def test_design_finds_a_phototaxis_initial_state():
    ev = FakeEvaluator()
    result = design("homing", Objective(), 1000, 0, ev, progress=False)
    assert result.controller.states[0].behaviour == PHOTOTAXIS
    assert result.score > 8
    assert result.history and result.history[-1]["budget_used"] <= 1000
    assert sum(len(s) for s, _ in ev.calls) == result.history[-1]["budget_used"]
    for _, seeds in ev.calls:  # one call per race step: one seed, or the first 5 of a race
        assert 1 <= len(set(seeds)) <= 5


def test_design_writes_the_store(tmp_path):
    out = tmp_path / "design"
    result = design("homing", Objective(), 600, 2, FakeEvaluator(), out_dir=out, progress=False)
    for name in ("meta.json", "state.pkl", "history.jsonl", "controller.json", "controller.txt", "scores.json"):
        assert (out / name).is_file(), name
    assert load_controller(out) == result.controller
    assert parse_pfsm((out / "controller.txt").read_text()) == result.controller
    meta = json.loads((out / "meta.json").read_text())
    assert {k: meta[k] for k in ("designer", "mission", "objective", "budget", "seed")} == {
        "designer": "chocolate",
        "mission": "homing",
        "objective": "fake-F",
        "budget": 600,
        "seed": 2,
    }
    scores = json.loads((out / "scores.json").read_text())
    assert scores["score"] == pytest.approx(result.score)
    store = DesignStore(out)
    assert store.history() == json.loads(json.dumps(result.history))
    assert len((out / "history.jsonl").read_text().splitlines()) == len(result.history)
    assert store.load_state().finished


def test_resume_after_an_interruption_matches_the_uninterrupted_design(tmp_path):
    ev = FakeEvaluator()
    full = design("homing", Objective(), 1000, 5, ev, out_dir=tmp_path / "a", progress=False)
    with pytest.raises(KeyboardInterrupt):  # Ctrl-C in the middle of the design
        design(
            "homing",
            Objective(),
            1000,
            5,
            FakeEvaluator(fail_at_call=len(ev.calls) // 2),
            out_dir=tmp_path / "b",
            progress=False,
        )
    partial = DesignStore(tmp_path / "b")
    n_done = len(partial.history())
    assert 0 < n_done < len(full.history)
    resumed = design(
        "homing", Objective(), 1000, 5, FakeEvaluator(), out_dir=tmp_path / "b", resume=True, progress=False
    )
    assert resumed.controller == full.controller
    assert resumed.score == full.score
    assert resumed.history == full.history
    assert (tmp_path / "b" / "history.jsonl").read_text() == (tmp_path / "a" / "history.jsonl").read_text()
    # Resuming a finished design returns its result without evaluating anything.
    ev = FakeEvaluator()
    again = design("homing", Objective(), 1000, 5, ev, out_dir=tmp_path / "b", resume=True, progress=False)
    assert again.controller == full.controller and not ev.calls


def test_resume_refuses_another_design(tmp_path):
    out = tmp_path / "d"
    design("homing", Objective(), 500, 1, FakeEvaluator(), out_dir=out, progress=False)
    with pytest.raises(DesignError, match="already holds a design"):
        design("homing", Objective(), 500, 1, FakeEvaluator(), out_dir=out, progress=False)
    with pytest.raises(DesignError, match="seed"):
        design("homing", Objective(), 500, 2, FakeEvaluator(), out_dir=out, resume=True, progress=False)
    with pytest.raises(DesignError, match="mission"):
        design("aac", Objective(), 500, 1, FakeEvaluator(), out_dir=out, resume=True, progress=False)
    with pytest.raises(DesignError, match="out_dir"):
        design("homing", Objective(), 500, 1, FakeEvaluator(), resume=True, progress=False)


def test_bad_arguments_are_clear_errors():
    with pytest.raises(DesignError, match="'budget'"):
        design("homing", Objective(), 0, 1, FakeEvaluator(), progress=False)
    with pytest.raises(DesignError, match="at least"):
        design("homing", Objective(), 100, 1, FakeEvaluator(), progress=False)
    with pytest.raises(DesignError, match="'seed'"):
        design("homing", Objective(), 500, 1.5, FakeEvaluator(), progress=False)


def test_initial_controllers_join_the_first_race():
    seed_pfsm = PFSM((State(PHOTOTAXIS, None, (Transition(1, 0, 0.5),)), State(1)))
    with pytest.raises(ControllerError):  # state 1 has no transition: outside the space
        design("homing", Objective(), 500, 1, FakeEvaluator(), progress=False, initial=[seed_pfsm])
    seed_pfsm = PFSM((State(PHOTOTAXIS),))
    ev = FakeEvaluator()
    design("homing", Objective(), 500, 1, ev, progress=False, initial=[seed_pfsm])
    assert seed_pfsm in ev.calls[0][0]


# --------------------------------------------------------------------------------------------
# The store on its own
# --------------------------------------------------------------------------------------------


def test_store_round_trips_and_tolerates_a_torn_history_line(tmp_path):
    store = DesignStore(tmp_path / "s")
    assert store.load_state() is None and store.history() == [] and store.read_meta() is None
    store.save_state({"a": np.arange(3)})
    assert store.load_state()["a"].tolist() == [0, 1, 2]
    store.append_history({"iteration": 1, "best": np.float64(2.5), "v": np.int64(3)})
    store.append_history({"iteration": 2, "nan": float("nan")})
    with (tmp_path / "s" / "history.jsonl").open("a") as f:
        f.write('{"iteration": 3, "trunc')  # a crash while appending
    assert store.history() == [{"iteration": 1, "best": 2.5, "v": 3}, {"iteration": 2, "nan": None}]
    store.reset_history([{"iteration": 1}])
    assert store.history() == [{"iteration": 1}]
    assert not list((tmp_path / "s").glob("*.tmp"))  # atomic writes leave no temp files


def test_store_check_meta_names_the_difference(tmp_path):
    store = DesignStore(tmp_path)
    store.write_meta({"designer": "chocolate", "budget": 10})
    store.check_meta({"designer": "chocolate", "budget": 10})
    with pytest.raises(DesignError, match="budget is 10, this call's is 11"):
        store.check_meta({"designer": "chocolate", "budget": 11})


def test_store_reports_an_unreadable_state(tmp_path):
    (tmp_path / "state.pkl").write_bytes(pickle.dumps({"x": 1})[:5])
    with pytest.raises(DesignError, match="cannot read"):
        DesignStore(tmp_path).load_state()
