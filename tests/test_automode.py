"""Chocolate's PFSMs (SPEC §3): the text form, the data classes and the vectorised policy."""

from __future__ import annotations

import math

import numpy as np
import pytest

from designers import base
from designers.automode import (
    EXAMPLES,
    PFSM,
    PFSMPolicy,
    State,
    Transition,
    format_pfsm,
    parse_pfsm,
    random_pfsm,
    vector_to_wheels,
)
from swarm_envs.errors import ControllerError
from swarm_envs.observation import ATTRACTION, GROUND, LIGHT, NEIGHBOURS, OBS_SIZE, PROXIMITY, SENSOR_ANGLES

SENSOR_DEG = [17, 50, 90, 150, 210, 270, 310, 343]


def obs(
    b: int = 1,
    n: int = 1,
    prox: dict | None = None,
    light: dict | None = None,
    ground: float = 0.5,
    neighbours: float = 0.0,
    attraction: tuple = (0.0, 0.0),
) -> np.ndarray:
    """Observations (b, n, 22), every robot alike; prox/light map a sensor angle in degrees to a reading."""
    o = np.zeros((b, n, OBS_SIZE), np.float32)
    for deg, value in (prox or {}).items():
        o[..., PROXIMITY.start + SENSOR_DEG.index(deg)] = value
    for deg, value in (light or {}).items():
        o[..., LIGHT.start + SENSOR_DEG.index(deg)] = value
    o[..., GROUND] = ground
    o[..., NEIGHBOURS] = neighbours
    o[..., ATTRACTION] = attraction
    return o


def policy(specs: list[PFSM] | PFSM | str, n: int = 1, seeds: list[int] | None = None) -> PFSMPolicy:
    if isinstance(specs, str):
        specs = parse_pfsm(specs)
    if isinstance(specs, PFSM):
        specs = [specs]
    p = PFSMPolicy(specs)
    p.reset(n, seeds if seeds is not None else list(range(len(specs))))
    return p


def one_state(behaviour: int, param: float | None = None) -> PFSM:
    return PFSM((State(behaviour, param),))


# --------------------------------------------------------------------------------------------
# Text form and data
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(EXAMPLES))
def test_spec_examples_parse_and_round_trip(name: str) -> None:
    pfsm = parse_pfsm(EXAMPLES[name])
    assert parse_pfsm(format_pfsm(pfsm)) == pfsm
    assert PFSM.from_json(pfsm.to_json()) == pfsm
    assert str(pfsm) == format_pfsm(pfsm)


def test_examples_are_the_spec_strings_in_order() -> None:
    assert list(EXAMPLES) == [
        "exploration",
        "explore-then-stop",
        "attract-then-stop",
        "phototaxis-explore",
        "four-states",
    ]
    assert format_pfsm(parse_pfsm(EXAMPLES["exploration"])) == EXAMPLES["exploration"]


def test_targets_are_converted_to_absolute_indices() -> None:
    p = parse_pfsm(EXAMPLES["four-states"])
    assert [t.target for t in p.states[0].transitions] == [2, 2, 1]
    assert [t.target for t in p.states[1].transitions] == [0, 2, 3, 0]
    assert [t.target for t in p.states[3].transitions] == [2, 0, 0]
    t = p.states[1].transitions[3]
    assert (t.condition, t.param, t.eta) == (3, 2.0, 3.25)
    assert p.states[0] == State(4, 3.29, p.states[0].transitions)
    # and back: state 3's transition to state 2 is written as relative index 2
    assert "--n3x0 2 " in format_pfsm(p)


def test_format_writes_ints_as_ints_and_reals_with_two_decimals() -> None:
    p = PFSM((State(0, 7, (Transition(1, 3, 4, 0.5),)), State(4, 2.0, (Transition(0, 5, 0.125),))))
    assert format_pfsm(p) == (
        "--nstates 2 --s0 0 --rwm0 7 --n0 1 --n0x0 0 --c0x0 3 --p0x0 4 --w0x0 0.50 "
        "--s1 4 --att1 2.00 --n1 1 --n1x0 0 --c1x0 5 --p1x0 0.12"
    )


def test_random_pfsms_round_trip() -> None:
    rng = np.random.default_rng(0)
    for _ in range(300):
        p = random_pfsm(rng)
        assert parse_pfsm(format_pfsm(p)) == p
        assert PFSM.from_json(p.to_json()) == p
        assert base.controller_from_json(base.controller_to_json(p)) == p


def test_json_keeps_exact_values_and_checks_both_forms_agree() -> None:
    p = PFSM((State(5, 1.234567),))
    assert PFSM.from_json(p.to_json()) == p  # "states" is exact; the string is rounded
    assert PFSM.from_json({"automode": "--nstates 1 --s0 1"}) == one_state(1)
    d = p.to_json()
    d["automode"] = "--nstates 1 --s0 1"
    with pytest.raises(ControllerError, match="describe different controllers"):
        PFSM.from_json(d)
    with pytest.raises(ControllerError, match="'automaton'.*Did you mean 'automode'"):
        PFSM.from_json({"automaton": "--nstates 1 --s0 1"})
    with pytest.raises(ControllerError, match=r"states\[0\].*'tua'.*Did you mean 'tau'"):
        PFSM.from_json({"states": [{"behaviour": "exploration", "tua": 3}]})
    with pytest.raises(ControllerError, match="'stpo'.*Did you mean 'stop'"):
        PFSM.from_json({"states": [{"behaviour": "stpo"}]})


def test_registered_family_makes_the_policy() -> None:
    pol = base.make_policy([parse_pfsm(EXAMPLES["exploration"])])
    assert isinstance(pol, PFSMPolicy) and isinstance(pol, base.Policy)
    assert isinstance(base.load_controller(EXAMPLES["four-states"]), PFSM)


ONE = "--nstates 1 --s0 0 --rwm0 50"
TWO = "--nstates 2 --s0 0 --rwm0 50 --n0 1 --n0x0 0 --c0x0 0 --p0x0 0.5 --s1 1"


@pytest.mark.parametrize(
    "text, message",
    [
        (ONE + " --foo 3", "--foo: unknown option"),
        (ONE.replace("--rwm0", "--rwn0"), "--rwn0: unknown option.*Did you mean '--rwm0'"),
        ("--nstates 1 --s0 0", "--rwm0 is missing: state 0 runs behaviour 0 .exploration."),
        ("", "--nstates is missing"),
        ("--nstates 2 --s0 1", "--s1 is missing"),
        (TWO.replace("--n0x0 0", "--n0x0 1"), r"--n0x0 1: the target of transition 0 of state 0 .* in 0\.\.0"),
        (TWO.replace("0.5", "1.7"), r"^--p0x0 1\.7: beta of condition 0 \(black-floor\) must be in \[0, 1\]"),
        (TWO.replace("0.5", "abc"), "--p0x0 abc: beta of condition 0"),
        (ONE.replace("50", "nan"), "--rwm0 nan: tau"),
        (ONE.replace("50", "50.5"), r"--rwm0 50\.5: tau of behaviour 0 \(exploration\) must be an integer in 1\.\.100"),
        (ONE.replace("50", "0"), "--rwm0 0: tau"),
        ("--nstates 1 --s0 4 --att0 0.5", r"--att0 0\.5: alpha of behaviour 4 \(attraction\) must be in \[1, 5\]"),
        ("--nstates 1 --s0 5 --att0 2", "--rep0 is missing"),
        ("--nstates 5 --s0 1", "--nstates 5: the number of states must be an integer in 1..4"),
        ("--nstates 1 --s0 6", "--s0 6: the behaviour of state 0"),
        ("--nstates 1 --s0 1 --s0 1", "--s0 1: given twice"),
        ("--nstates 1 --s0 1 7", "7: a value without an option"),
        ("--nstates 1 --s0", "--s0: missing value"),
        ("--nstates 1 --s0 --rwm0 5", "--s0: missing value"),
        ("--nstates 1 --s0 1 --rwm0 50", "--rwm0 50: state 0 runs behaviour 1 .stop., which takes no parameter"),
        ("--nstates 1 --s0 1 --s1 1", "--s1 1: state 1 does not exist"),
        ("--nstates 1 --s0 1 --n0 1", "--n0 1: the number of transitions of state 0 .a single state has none."),
        (TWO.replace("--n0 1", "--n0 5"), "--n0 5: the number of transitions of state 0 must be an integer in 0..4"),
        (TWO + " --w0x0 3", r"--w0x0 3: condition 0 \(black-floor\) takes no eta"),
        (TWO + " --n0x1 0", "--n0x1 0: transition 1 of state 0 does not exist"),
        (
            TWO.replace("--c0x0 0", "--c0x0 3").replace("0.5", "2"),
            "--w0x0 is missing: transition 0 of state 0 uses condition 3",
        ),
        (TWO.replace("--c0x0 0", "--c0x0 3").replace("0.5", "2.5") + " --w0x0 1", "--p0x0 2.5: xi of condition 3"),
        (TWO.replace("--c0x0 0", "--c0x0 4").replace("0.5", "2") + " --w0x0 21", "--w0x0 21: eta of condition 4"),
        (TWO.replace("--c0x0 0", "--c0x0 6"), "--c0x0 6: the condition of transition 0 of state 0"),
        (TWO.replace(" --c0x0 0", ""), "--c0x0 is missing"),
    ],
)
def test_malformed_strings_name_the_token_and_rule(text: str, message: str) -> None:
    with pytest.raises(ControllerError, match=message):
        parse_pfsm(text)


def test_absent_transition_count_means_none_and_n0_0_is_allowed() -> None:
    assert parse_pfsm("--nstates 2 --s0 1 --s1 1") == PFSM((State(1), State(1)))
    assert parse_pfsm("--nstates 1 --s0 1 --n0 0") == one_state(1)


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda: Transition(1, 3, 2.0), "needs eta"),
        (lambda: Transition(1, 0, 0.5, eta=1.0), "takes no eta"),
        (lambda: Transition(1, 0, 1.5), r"beta must be in \[0, 1\]"),
        (lambda: Transition(1, 3, 2.5, 1.0), "xi must be an integer in 0..10"),
        (lambda: Transition(1, True, 0.5), "condition must be an integer"),
        (lambda: State(0), "needs its parameter tau"),
        (lambda: State(1, 3.0), "takes no parameter"),
        (lambda: State(5, 6.0), r"alpha must be in \[1, 5\]"),
        (lambda: State(1, None, tuple(Transition(1, 5, 0.5) for _ in range(5))), "at most 4 transitions"),
        (lambda: PFSM(()), "1 to 4 states"),
        (lambda: PFSM(tuple(State(1) for _ in range(5))), "1 to 4 states"),
        (lambda: PFSM((State(1, None, (Transition(1, 5, 0.5),)),)), "single state there are no transitions"),
        (lambda: PFSM((State(1, None, (Transition(0, 5, 0.5),)), State(1))), "must be another state"),
        (lambda: PFSM((State(1, None, (Transition(2, 5, 0.5),)), State(1))), "must be another state"),
    ],
)
def test_invalid_dataclasses_raise(make, message: str) -> None:
    with pytest.raises(ControllerError, match=message):
        make()


def test_dataclasses_normalise_and_hash() -> None:
    s = State(0, 5, [Transition(1, 5, 1)])  # a list and ints come in; a tuple and floats are stored
    assert s.transitions == (Transition(1, 5, 1.0),) and isinstance(s.param, float)
    assert hash(PFSM((s, State(1)))) == hash(PFSM((s, State(1))))


# --------------------------------------------------------------------------------------------
# Behaviours
# --------------------------------------------------------------------------------------------


def test_vector_to_wheels_rule() -> None:
    angles = np.radians([0.0, 50.0, 90.0, 180.0, 270.0, 310.0])
    v = np.stack([np.cos(angles), np.sin(angles)], -1) * 0.3
    v[3] = (-0.3, 0.0)  # exactly pi (np.sin(pi) is 1e-16, on the left): the "else" branch
    w = vector_to_wheels(v)
    c = np.cos(angles)
    np.testing.assert_allclose(w[:, 0], [1, c[1], c[2], 1, 1, 1], atol=1e-12)  # left
    np.testing.assert_allclose(w[:, 1], [1, 1, 1, -1, c[4], c[5]], atol=1e-12)  # right


def test_stop_gives_zeros() -> None:
    a = policy(one_state(1), n=3).act(obs(1, 3, prox={17: 1.0}, light={50: 1.0}))
    assert a.shape == (1, 3, 2) and a.dtype == np.float32 and not a.any()


@pytest.mark.parametrize(
    "light, expected",
    [
        ({50: 0.8}, (math.cos(math.radians(50)), 1.0)),  # ahead-left: turn left
        ({310: 0.8}, (1.0, math.cos(math.radians(310)))),  # ahead-right: turn right
        ({17: 0.8, 343: 0.8}, (1.0, 1.0)),  # ahead: straight
        ({}, (1.0, 1.0)),  # no light: vector too short, straight
        ({90: 0.05}, (1.0, 1.0)),  # length 0.05 < 0.1: straight
    ],
)
def test_phototaxis(light: dict, expected: tuple) -> None:
    a = policy(one_state(2)).act(obs(light=light))
    np.testing.assert_allclose(a[0, 0], expected, atol=1e-6)


def test_phototaxis_avoids_obstacles_and_anti_phototaxis_flees() -> None:
    # Light ahead-left, obstacle on the left: light - 5 prox points right/back.
    a = policy(one_state(2)).act(obs(light={50: 0.5}, prox={90: 0.5}))
    v = 0.5 * np.array([np.cos(SENSOR_ANGLES[1]), np.sin(SENSOR_ANGLES[1])]) - 2.5 * np.array([0.0, 1.0])
    np.testing.assert_allclose(a[0, 0], vector_to_wheels(v), atol=1e-6)
    assert a[0, 0, 0] > a[0, 0, 1]  # turns right
    # Anti-phototaxis with light on the left-behind (150 deg): vector at -30 deg, turn right.
    a = policy(one_state(3)).act(obs(light={150: 0.6}))
    np.testing.assert_allclose(a[0, 0], (1.0, math.cos(math.radians(-30))), atol=1e-6)


def test_attraction_and_repulsion_scale_by_alpha() -> None:
    neighbours_left = obs(attraction=(0.0, 0.05))
    np.testing.assert_allclose(policy(one_state(4, 5.0)).act(neighbours_left)[0, 0], (0.0, 1.0), atol=1e-6)
    np.testing.assert_allclose(policy(one_state(5, 5.0)).act(neighbours_left)[0, 0], (1.0, 0.0), atol=1e-6)
    # alpha 1: 0.05 is shorter than 0.1, go straight
    np.testing.assert_allclose(policy(one_state(4, 1.0)).act(neighbours_left)[0, 0], (1.0, 1.0), atol=1e-6)


def test_attraction_uses_the_capped_proximity_vector() -> None:
    # Reference model: aggregated proximity has value min(1, length); here the raw length is ~1.9.
    o = obs(prox={17: 1.0, 50: 1.0}, attraction=(1.0, -0.6))
    p = o[0, 0, PROXIMITY] @ np.stack([np.cos(SENSOR_ANGLES), np.sin(SENSOR_ANGLES)], -1)
    expected = vector_to_wheels(3.0 * np.array([1.0, -0.6]) - 6.0 * p / np.linalg.norm(p))
    np.testing.assert_allclose(policy(one_state(4, 3.0)).act(o)[0, 0], expected, atol=1e-6)


def test_exploration_turns_away_for_drawn_steps_then_straight() -> None:
    n, tau = 3000, 4
    pol = policy(one_state(0, tau), n=n)
    first = pol.act(obs(1, n, prox={50: 0.5}))[0]  # obstacle ahead-left, only on this step
    clear = obs(1, n)
    later = np.stack([pol.act(clear)[0] for _ in range(tau + 3)])  # (steps, n, 2)
    seq = np.concatenate([first[None], later])
    turning = (seq == (1.0, -1.0)).all(-1)  # turning right: left +1, right -1
    straight = (seq == (1.0, 1.0)).all(-1)
    assert (turning | straight).all()
    counts = turning.sum(0)
    # each robot turns for its k steps first, then goes straight
    assert (turning == (np.arange(len(seq))[:, None] < counts)).all()
    freq = np.bincount(counts, minlength=tau + 1) / n
    assert len(freq) == tau + 1  # k in 0..tau
    np.testing.assert_allclose(freq, 1 / (tau + 1), atol=0.04)


def test_exploration_directions_and_what_it_ignores() -> None:
    def first_action(**kw) -> np.ndarray:
        return policy(one_state(0, 100), seeds=[3]).act(obs(**kw))[0, 0]

    # tau 100 with seed 3 draws k > 0 (checked by the right-turn case)
    np.testing.assert_array_equal(first_action(prox={50: 0.5}), (1, -1))  # left obstacle -> right turn
    np.testing.assert_array_equal(first_action(prox={310: 0.5}), (-1, 1))  # right obstacle -> left turn
    np.testing.assert_array_equal(first_action(prox={90: 0.5}), (1, -1))  # at +90 deg still "ahead"
    np.testing.assert_array_equal(first_action(prox={270: 0.5}), (-1, 1))  # at -90 deg too
    np.testing.assert_array_equal(first_action(prox={150: 0.9}), (1, 1))  # behind: ignored
    np.testing.assert_array_equal(first_action(prox={50: 0.09}), (1, 1))  # below 0.1: ignored


def test_exploration_does_not_recheck_while_turning() -> None:
    pol = policy(one_state(0, 100), seeds=[3])
    assert (pol.act(obs(prox={50: 0.5}))[0, 0] == (1, -1)).all()
    # obstacle now on the right: a robot already turning keeps its direction
    assert (pol.act(obs(prox={310: 0.9}))[0, 0] == (1, -1)).all()


def test_entering_a_state_resets_exploration() -> None:
    # s0 explores and leaves for s1 (also exploration) on its second step; s1 starts walking straight.
    spec = PFSM((State(0, 100, (Transition(1, 5, 1.0),)), State(0, 100)))
    n = 500
    pol = policy(spec, n=n)
    a0 = pol.act(obs(1, n, prox={50: 0.5}))[0]
    a1 = pol.act(obs(1, n))[0]
    a2 = pol.act(obs(1, n))[0]
    long_turn = (a0 == (1, -1)).all(-1) & (a1 == (1, -1)).all(-1)  # k >= 2: still turning at step 1
    assert long_turn.mean() > 0.9
    assert (a2[long_turn] == 1).all()


# --------------------------------------------------------------------------------------------
# Conditions and PFSM semantics
# --------------------------------------------------------------------------------------------


def _logistic(xi: float, eta: float, n: float) -> float:
    return 1 / (1 + math.exp(eta * (xi - n)))


@pytest.mark.parametrize(
    "condition, param, eta, ground, neighbours, expected",
    [
        (0, 0.3, None, 0.0, 0, 0.3),
        (0, 0.3, None, 0.5, 0, 0.0),
        (0, 0.3, None, 0.1, 0, 0.3),  # float32 0.1 still counts as black
        (1, 0.6, None, 0.5, 0, 0.6),
        (1, 0.6, None, 0.0, 0, 0.0),
        (1, 0.6, None, 1.0, 0, 0.0),
        (2, 0.8, None, 1.0, 0, 0.8),
        (2, 0.8, None, 0.95, 0, 0.8),
        (2, 0.8, None, 0.5, 0, 0.0),
        (3, 3, 0.5, 0.5, 0, _logistic(3, 0.5, 0)),
        (3, 3, 0.5, 0.5, 3, 0.5),
        (3, 3, 0.5, 0.5, 5, _logistic(3, 0.5, 5)),
        (3, 10, 20.0, 0.5, 0, 0.0),
        (4, 3, 0.5, 0.5, 1, 1 - _logistic(3, 0.5, 1)),
        (4, 2, 1.7, 0.5, 4, 1 - _logistic(2, 1.7, 4)),
        (5, 0.25, None, 0.5, 0, 0.25),
        (5, 1.0, None, 0.5, 0, 1.0),
        (5, 0.0, None, 0.5, 0, 0.0),
    ],
)
def test_condition_firing_rate(condition, param, eta, ground, neighbours, expected) -> None:
    n = 4000
    spec = PFSM((State(1, None, (Transition(1, condition, param, eta),)), State(1)))
    pol = policy(spec, n=n)
    o = obs(1, n, ground=ground, neighbours=neighbours)
    pol.act(o)
    assert (pol.current_state == 0).all()  # first step in a state: no transition
    pol.act(o)
    rate = (pol.current_state == 1).mean()
    assert abs(rate - expected) < 4 * math.sqrt(expected * (1 - expected) / n) + 1e-9


def test_no_transition_on_first_step_and_target_active_from_next_step() -> None:
    spec = PFSM((State(1, None, (Transition(1, 5, 1.0),)), State(0, 10, (Transition(0, 5, 1.0),))))
    pol = policy(spec, n=4)
    o = obs(1, 4)
    states, actions = [], []
    for _ in range(6):
        actions.append(pol.act(o)[0, 0].tolist())
        states.append(int(pol.current_state[0, 0]))
    assert states == [0, 1, 1, 0, 0, 1]  # after each step: the state the next step runs
    assert actions == [[0, 0], [0, 0], [1, 1], [1, 1], [0, 0], [0, 0]]


def test_random_order_first_firing_wins() -> None:
    n = 8000
    # two transitions that always fire: each target half the time
    spec = PFSM((State(1, None, (Transition(1, 5, 1.0), Transition(2, 5, 1.0))), State(1), State(1)))
    pol = policy(spec, n=n)
    pol.act(obs(1, n))
    pol.act(obs(1, n))
    assert abs((pol.current_state == 1).mean() - 0.5) < 0.03
    assert (pol.current_state != 0).all()
    # p = 0.5 to state 1 and p = 1 to state 2: state 1 only when tried first and fired, 1/4
    spec = PFSM((State(1, None, (Transition(1, 5, 0.5), Transition(2, 5, 1.0))), State(1), State(1)))
    pol = policy(spec, n=n)
    pol.act(obs(1, n))
    pol.act(obs(1, n))
    assert abs((pol.current_state == 1).mean() - 0.25) < 0.03
    assert abs((pol.current_state == 2).mean() - 0.75) < 0.03


def test_each_arena_runs_its_own_pfsm() -> None:
    specs = [one_state(0, 10), one_state(1), one_state(2), parse_pfsm(EXAMPLES["four-states"])]
    pol = policy(specs, n=5)
    a = pol.act(obs(len(specs), 5, light={50: 0.8}))
    np.testing.assert_array_equal(a[0], 1.0)  # exploration, nothing ahead: straight
    np.testing.assert_array_equal(a[1], 0.0)  # stop
    np.testing.assert_allclose(a[2], np.broadcast_to((math.cos(math.radians(50)), 1.0), (5, 2)), atol=1e-6)
    np.testing.assert_allclose(a[3], 1.0)  # attraction, alone: straight


def _random_obs(seed: int, n: int, steps: int) -> np.ndarray:
    """(steps, n, 22) observations of one arena: weak readings, ground classes, a few neighbours."""
    rng = np.random.default_rng(seed)
    o = rng.random((steps, n, OBS_SIZE)).astype(np.float32) * 0.4
    o[..., GROUND] = rng.choice([0.0, 0.5, 1.0], size=(steps, n, 1))
    o[..., NEIGHBOURS] = rng.integers(0, 6, size=(steps, n))
    return o


def _rollout(
    specs: list[PFSM], seeds: list[int], obs_seeds: list[int] | None = None, n: int = 6, steps: int = 60
) -> np.ndarray:
    # arena b sees the same observations whatever shares its batch
    o = np.stack([_random_obs(s, n, steps) for s in (obs_seeds or seeds)], 1)
    pol = policy(specs, n=n, seeds=seeds)
    return np.stack([pol.act(o[t]) for t in range(steps)])


def test_seeds_determine_the_run_and_only_their_own_arena() -> None:
    rng = np.random.default_rng(5)
    specs = [random_pfsm(rng) for _ in range(8)] + [parse_pfsm(EXAMPLES["four-states"])] * 2
    seeds = list(range(100, 110))
    a = _rollout(specs, seeds)
    assert a.shape == (60, 10, 6, 2) and np.abs(a).max() <= 1.0
    np.testing.assert_array_equal(a, _rollout(specs, seeds))
    other = _rollout(specs, [s + 1000 for s in seeds], obs_seeds=seeds)  # same observations
    assert not np.array_equal(a[:, -1], other[:, -1])
    # the same (spec, seed) alone in its batch gives the same actions as inside the batch
    alone = _rollout([specs[-1]], [seeds[-1]])
    np.testing.assert_array_equal(a[:, -1], alone[:, 0])


def test_policy_rejects_bad_calls() -> None:
    pol = PFSMPolicy([one_state(1)])
    with pytest.raises(ControllerError, match="call reset"):
        pol.act(obs())
    with pytest.raises(ControllerError, match="one seed per arena"):
        pol.reset(2, [1, 2])
    pol.reset(2, [1])
    with pytest.raises(ControllerError, match=r"shape \(1, 2, 22\)"):
        pol.act(obs(1, 3))
    with pytest.raises(ControllerError, match="must be a PFSM"):
        PFSMPolicy(["--nstates 1 --s0 1"])


# --------------------------------------------------------------------------------------------
# The compiled step against the numpy reference
# --------------------------------------------------------------------------------------------


def _realistic_obs(rng: np.random.Generator, b: int, n: int, dtype: type) -> np.ndarray:
    """Observations like the engine's: sparse proximity (often >= 0.1 ahead, sometimes > 1 in all),
    light in [0, 1], ground classes and the exact thresholds, 0..10 neighbours, small attraction."""
    o = np.zeros((b, n, OBS_SIZE), dtype)
    o[..., PROXIMITY] = rng.random((b, n, 8)) * (rng.random((b, n, 8)) < 0.3)
    o[..., LIGHT] = rng.random((b, n, 8)) * (rng.random((b, n, 1)) < 0.8)
    o[..., GROUND] = rng.choice([0.0, 0.5, 1.0, 0.1, 0.95], p=[0.3, 0.3, 0.3, 0.05, 0.05], size=(b, n, 1))
    o[..., NEIGHBOURS] = rng.integers(0, 11, size=(b, n))
    o[..., ATTRACTION] = rng.normal(0.0, 0.1, size=(b, n, 2)) * (rng.random((b, n, 1)) < 0.7)
    return o


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_compiled_step_matches_the_numpy_reference(dtype: type) -> None:
    rng = np.random.default_rng(11)
    specs = [random_pfsm(rng) for _ in range(60)] + [parse_pfsm(text) for text in EXAMPLES.values()]
    n, seeds = 12, list(range(500, 500 + len(specs)))
    fast, reference = policy(specs, n=n, seeds=seeds), policy(specs, n=n, seeds=seeds)
    ran, moves, turns = set(), 0, 0
    for _ in range(300):
        o = _realistic_obs(rng, len(specs), n, dtype)
        before = fast.current_state
        ran.update(fast._behaviour[np.arange(len(specs))[:, None], before].ravel().tolist())
        a = fast.act(o)
        assert a.dtype == np.float32 and a.shape == (len(specs), n, 2)
        np.testing.assert_allclose(a, reference._act_numpy(o), rtol=0, atol=1e-6)
        np.testing.assert_array_equal(fast.current_state, reference.current_state)
        np.testing.assert_array_equal(fast._steps, reference._steps)
        np.testing.assert_array_equal(fast._turn, reference._turn)
        np.testing.assert_array_equal(fast._turn_dir, reference._turn_dir)
        moves += int((fast.current_state != before).sum())
        turns += int((fast._turn > 0).sum())
    assert ran == set(range(6)) and moves > 1000 and turns > 1000  # every path of the step was run
