"""Chocolate's controllers (SPEC §3): probabilistic finite-state machines over AutoMoDe's modules.

A PFSM has 1 to 4 states; state 0 is the initial one. Each state runs one behaviour and has 0 to 4
outgoing transitions (none with a single state), each guarded by one condition.

Behaviours (id: name, parameter)::

    0 exploration      tau, integer 1..100  straight; obstacle ahead -> turn away for U{0..tau} steps
    1 stop             -                    both wheels 0
    2 phototaxis       -                    follow light - 5 * proximity
    3 anti-phototaxis  -                    follow -light - 5 * proximity
    4 attraction       alpha, real [1, 5]   follow alpha * attraction - 6 * proximity
    5 repulsion        alpha, real [1, 5]   follow -alpha * attraction - 5 * proximity

Conditions (id: name, parameters, probability of firing)::

    0 black-floor              beta [0, 1]          beta if ground <= 0.1
    1 gray-floor               beta [0, 1]          beta if 0.1 < ground < 0.95
    2 white-floor              beta [0, 1]          beta if ground >= 0.95
    3 neighbor-count           xi 0..10, eta [0,20]  1 / (1 + exp(eta * (xi - n)))
    4 inverted-neighbor-count  xi 0..10, eta [0,20]  1 - 1 / (1 + exp(eta * (xi - n)))
    5 fixed-probability        beta [0, 1]          beta

Text form (AutoMoDe's command line), e.g.
``--nstates 2 --s0 0 --rwm0 50 --n0 1 --n0x0 0 --c0x0 0 --p0x0 1.00 --s1 1 --n1 0``. In the text the
target of a transition of state K is an index among the states other than K, in increasing order;
``Transition.target`` is the absolute state index. ``parse_pfsm`` and ``format_pfsm`` convert.

Choices where SPEC §3 leaves room (AutoMoDe's code is the reference):

- exploration turns from the step it senses the obstacle on, for k ~ U{0..tau} steps (k = 0: no turn;
  it looks again next step). AutoMoDe goes straight on that step and then turns max(1, k) steps with
  k ~ U{0..tau-1}. An obstacle dead ahead (angle 0) makes it turn right, as in AutoMoDe.
- phototaxis and anti-phototaxis subtract the raw vector sum of the proximity readings; attraction and
  repulsion subtract the reference model's aggregated proximity (length capped at 1), as AutoMoDe's
  modules do.
- the text form accepts ``--nK`` absent (no transitions, as in SPEC §3's examples) and ``--n0 0`` with
  one state; ``format_pfsm`` always writes ``--nK`` when there are several states.

Shapes of ``PFSMPolicy``::

    obs      (B, N, 22)  SPEC §1 order (see ``swarm_envs.observation``); arena b runs specs[b]
    actions  (B, N, 2)   in [-1, 1], (left, right) as fractions of 0.12 m/s
"""

from __future__ import annotations

import math
import numbers
import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numba import njit

from designers.base import Actions, Observations, check_json_keys, register_family
from swarm_envs.errors import ControllerError, did_you_mean
from swarm_envs.observation import (
    ATTRACTION,
    GROUND,
    LIGHT,
    NEIGHBOURS,
    OBS_SIZE,
    PROXIMITY,
    SENSOR_DIRECTIONS,
    aggregate,
)
from swarm_envs.random import ArenaUniforms

MAX_STATES = 4
MAX_TRANSITIONS = 4

BEHAVIOURS = ("exploration", "stop", "phototaxis", "anti-phototaxis", "attraction", "repulsion")
CONDITIONS = (
    "black-floor",
    "gray-floor",
    "white-floor",
    "neighbor-count",
    "inverted-neighbor-count",
    "fixed-probability",
)
EXPLORATION, STOP, PHOTOTAXIS, ANTI_PHOTOTAXIS, ATTRACTION_B, REPULSION = range(6)
BLACK_FLOOR, GRAY_FLOOR, WHITE_FLOOR, NEIGHBOR_COUNT, INVERTED_NEIGHBOR_COUNT, FIXED_PROBABILITY = range(6)

# Reference-model thresholds (AutoMoDe's modules).
PROXIMITY_THRESHOLD = 0.1  # exploration: an obstacle is "ahead" from this aggregated value on
FALLBACK_LENGTH = 0.1  # vector-following behaviours go straight when their vector is shorter
BLACK_MAX = 0.1  # ground <= 0.1 is black
WHITE_MIN = 0.95  # ground >= 0.95 is white; in between is grey
_EPS = 1e-9  # slack for threshold tests on values computed in floating point (angles, lengths)

# The controller's own random stream must differ from the engine's for the same seed.
_SALT = 0x50F5
# Uniforms drawn per robot per step: exploration turn length, 4 order keys, 4 firing tests.
_DRAWS = 1 + 2 * MAX_TRANSITIONS


@dataclass(frozen=True)
class _Range:
    """A parameter's name, flag in the text form and allowed values."""

    name: str
    flag: str
    lo: float
    hi: float
    integer: bool

    def holds(self, value: float) -> bool:
        ok = math.isfinite(value) and self.lo <= value <= self.hi
        return ok and (not self.integer or value == round(value))

    def describe(self) -> str:
        if self.integer:
            return f"an integer in {self.lo:g}..{self.hi:g}"
        return f"in [{self.lo:g}, {self.hi:g}]"

    def format(self, value: float) -> str:
        return str(round(value)) if self.integer else f"{value:.2f}"

    def to_json(self, value: float) -> int | float:
        return round(value) if self.integer else float(value)


# Parameter of each behaviour that has one, and of each condition.
_BEHAVIOUR_PARAM = {
    EXPLORATION: _Range("tau", "rwm", 1, 100, True),
    ATTRACTION_B: _Range("alpha", "att", 1, 5, False),
    REPULSION: _Range("alpha", "rep", 1, 5, False),
}
_BETA = _Range("beta", "p", 0, 1, False)
_XI = _Range("xi", "p", 0, 10, True)
_ETA = _Range("eta", "w", 0, 20, False)
_NEEDS_ETA = (NEIGHBOR_COUNT, INVERTED_NEIGHBOR_COUNT)


def _condition_param(condition: int) -> _Range:
    return _XI if condition in _NEEDS_ETA else _BETA


def _behaviour_label(b: int) -> str:
    return f"behaviour {b} ({BEHAVIOURS[b]})"


def _condition_label(c: int) -> str:
    return f"condition {c} ({CONDITIONS[c]})"


def _as_int(value: Any, what: str, lo: int, hi: int) -> int:
    # bool is an Integral in Python; a True behaviour id is a bug, not a 1.
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not lo <= value <= hi:
        raise ControllerError(f"{what} must be an integer in {lo}..{hi}, got {value!r}.")
    return int(value)


def _as_param(value: Any, rng: _Range, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not rng.holds(float(value)):
        raise ControllerError(f"{what} must be {rng.describe()}, got {value!r}.")
    return float(value)


# --------------------------------------------------------------------------------------------
# The controller as data
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Transition:
    """An outgoing transition: to state ``target`` (absolute index) when ``condition`` fires."""

    target: int  # ABSOLUTE index of the target state (not the encoding's relative index)
    condition: int  # 0..5, SPEC §3 table
    param: float  # beta in [0,1] for conditions 0,1,2,5; xi (integer 0..10, stored as float) for 3,4
    eta: float | None = None  # only for conditions 3,4, in [0,20]

    def __post_init__(self) -> None:
        target = _as_int(self.target, "Transition: target", 0, MAX_STATES - 1)
        c = _as_int(self.condition, "Transition: condition", 0, len(CONDITIONS) - 1)
        where = f"Transition({_condition_label(c)})"
        param_range = _condition_param(c)
        param = _as_param(self.param, param_range, f"{where}: {param_range.name}")
        if c in _NEEDS_ETA:
            if self.eta is None:
                raise ControllerError(f"{where}: needs eta ({_ETA.describe()}); got none.")
            eta = _as_param(self.eta, _ETA, f"{where}: eta")
        elif self.eta is not None:
            raise ControllerError(
                f"{where}: takes no eta (only conditions 3 and 4 do); got eta={self.eta!r}. Remove it."
            )
        else:
            eta = None
        for name, value in (("target", target), ("condition", c), ("param", param), ("eta", eta)):
            object.__setattr__(self, name, value)


@dataclass(frozen=True)
class State:
    """A state: the behaviour it runs, that behaviour's parameter, its outgoing transitions."""

    behaviour: int  # 0..5
    param: float | None = None  # tau (int 1..100) for exploration, alpha [1,5] for attraction/repulsion
    transitions: tuple[Transition, ...] = ()

    def __post_init__(self) -> None:
        b = _as_int(self.behaviour, "State: behaviour", 0, len(BEHAVIOURS) - 1)
        where = f"State({_behaviour_label(b)})"
        rng = _BEHAVIOUR_PARAM.get(b)
        if rng is None:
            if self.param is not None:
                raise ControllerError(f"{where}: takes no parameter; got param={self.param!r}. Remove it.")
            param = None
        else:
            if self.param is None:
                raise ControllerError(f"{where}: needs its parameter {rng.name} ({rng.describe()}); got none.")
            param = _as_param(self.param, rng, f"{where}: {rng.name}")
        transitions = tuple(self.transitions)
        if len(transitions) > MAX_TRANSITIONS:
            raise ControllerError(f"{where}: has at most {MAX_TRANSITIONS} transitions, got {len(transitions)}.")
        for t in transitions:
            if not isinstance(t, Transition):
                raise ControllerError(f"{where}: transitions must be Transition objects, got {t!r}.")
        object.__setattr__(self, "behaviour", b)
        object.__setattr__(self, "param", param)
        object.__setattr__(self, "transitions", transitions)


@dataclass(frozen=True)
class PFSM:
    """A probabilistic finite-state machine of 1 to 4 states; state 0 is the initial state."""

    states: tuple[State, ...]
    family: ClassVar[str] = "pfsm"

    def __post_init__(self) -> None:
        states = tuple(self.states)
        if not 1 <= len(states) <= MAX_STATES:
            raise ControllerError(f"PFSM: must have 1 to {MAX_STATES} states, got {len(states)}.")
        for k, s in enumerate(states):
            if not isinstance(s, State):
                raise ControllerError(f"PFSM: state {k} must be a State, got {s!r}.")
            if len(states) == 1 and s.transitions:
                raise ControllerError(
                    f"PFSM: with a single state there are no transitions; state 0 has {len(s.transitions)}."
                )
            for j, t in enumerate(s.transitions):
                if t.target == k or t.target >= len(states):
                    raise ControllerError(
                        f"PFSM: the target of transition {j} of state {k} must be another state, in "
                        f"0..{len(states) - 1} other than {k}; got {t.target}."
                    )
        object.__setattr__(self, "states", states)

    def __str__(self) -> str:
        return format_pfsm(self)

    def to_json(self) -> dict[str, Any]:
        """The AutoMoDe string (for AutoMoDe and people) and the same machine spelled out."""
        return {"automode": format_pfsm(self), "states": [_state_to_json(s) for s in self.states]}

    @staticmethod
    def from_json(data: dict[str, Any]) -> PFSM:
        """Read ``to_json``'s form: "states" (exact values) and/or "automode" (a string).

        With both, they must describe the same machine (up to the string's 2 decimals), so that an
        edit to one of them is never silently ignored.
        """
        if not isinstance(data, dict):
            raise ControllerError(f"A PFSM in JSON is an object, got {type(data).__name__}.")
        unknown = sorted(set(data) - {"automode", "states"})
        if unknown:
            raise ControllerError(
                f"PFSM JSON: unknown key {unknown[0]!r}; the keys are 'automode' and 'states'."
                + did_you_mean(unknown[0], ["automode", "states"])
            )
        if "states" not in data and "automode" not in data:
            raise ControllerError("PFSM JSON: needs 'automode' (an AutoMoDe string) or 'states'.")
        text = data.get("automode")
        if text is not None and not isinstance(text, str):
            raise ControllerError(f"PFSM JSON: 'automode' must be a string, got {text!r}.")
        if "states" not in data:
            return parse_pfsm(text)
        raw = data["states"]
        if not isinstance(raw, list):
            raise ControllerError(f"PFSM JSON: 'states' must be a list, got {type(raw).__name__}.")
        pfsm = PFSM(tuple(_state_from_json(s, f"states[{k}]") for k, s in enumerate(raw)))
        if text is not None and parse_pfsm(text) != parse_pfsm(format_pfsm(pfsm)):
            raise ControllerError(
                f"PFSM JSON: 'automode' ({text!r}) and 'states' ({format_pfsm(pfsm)!r}) describe "
                "different controllers. Keep the one you edited and delete the other."
            )
        return pfsm


def _state_to_json(s: State) -> dict[str, Any]:
    out: dict[str, Any] = {"behaviour": BEHAVIOURS[s.behaviour]}
    if s.behaviour in _BEHAVIOUR_PARAM:
        rng = _BEHAVIOUR_PARAM[s.behaviour]
        out[rng.name] = rng.to_json(s.param)
    out["transitions"] = []
    for t in s.transitions:
        rng = _condition_param(t.condition)
        tj: dict[str, Any] = {"target": t.target, "condition": CONDITIONS[t.condition]}
        tj[rng.name] = rng.to_json(t.param)
        if t.eta is not None:
            tj["eta"] = t.eta
        out["transitions"].append(tj)
    return out


def _name_or_id(value: Any, names: tuple[str, ...], what: str) -> int:
    if isinstance(value, str):
        if value not in names:
            raise ControllerError(f"{what}: unknown name {value!r}; one of {list(names)}." + did_you_mean(value, names))
        return names.index(value)
    return _as_int(value, what, 0, len(names) - 1)


def _state_from_json(d: Any, where: str) -> State:
    check_json_keys(d, ["behaviour", "tau", "alpha", "transitions"], where)
    if "behaviour" not in d:
        raise ControllerError(f"{where}: needs 'behaviour', one of {list(BEHAVIOURS)}.")
    b = _name_or_id(d["behaviour"], BEHAVIOURS, f"{where}.behaviour")
    rng = _BEHAVIOUR_PARAM.get(b)
    check_json_keys(d, ["behaviour", "transitions"] + ([rng.name] if rng else []), where)
    transitions = d.get("transitions", [])
    if not isinstance(transitions, list):
        raise ControllerError(f"{where}.transitions: must be a list, got {transitions!r}.")
    try:
        parsed = [_transition_from_json(t, f"{where}.transitions[{j}]") for j, t in enumerate(transitions)]
        return State(b, d.get(rng.name) if rng else None, tuple(parsed))
    except ControllerError as e:
        raise ControllerError(f"{where}: {e}") from None


def _transition_from_json(d: Any, where: str) -> Transition:
    check_json_keys(d, ["target", "condition", "beta", "xi", "eta"], where)
    for key in ("target", "condition"):
        if key not in d:
            raise ControllerError(f"{where}: needs {key!r}.")
    c = _name_or_id(d["condition"], CONDITIONS, f"{where}.condition")
    rng = _condition_param(c)
    check_json_keys(d, ["target", "condition", rng.name] + (["eta"] if c in _NEEDS_ETA else []), where)
    if rng.name not in d:
        raise ControllerError(f"{where}: {_condition_label(c)} needs {rng.name!r} ({rng.describe()}).")
    return Transition(d["target"], c, d[rng.name], d.get("eta"))


# --------------------------------------------------------------------------------------------
# The text form (AutoMoDe's command line)
# --------------------------------------------------------------------------------------------

# Every option: --nstates, --sK, --rwmK, --attK, --repK, --nK, --nKxJ, --cKxJ, --pKxJ, --wKxJ.
# No leading zeros, so each option has one spelling and duplicates are string-equal.
_OPTION = re.compile(r"--(?:(nstates)|(s|rwm|att|rep|n)(0|[1-9]\d*)|(n|c|p|w)(0|[1-9]\d*)x(0|[1-9]\d*))")
_OPTION_FORMS = "--nstates, --sK, --rwmK, --attK, --repK, --nK, --nKxJ, --cKxJ, --pKxJ, --wKxJ"
# Concrete options of the largest machine, for "did you mean".
_ALL_OPTIONS = (
    ["--nstates"]
    + [f"--{o}{k}" for k in range(MAX_STATES) for o in ("s", "rwm", "att", "rep", "n")]
    + [f"--{o}{k}x{j}" for k in range(MAX_STATES) for j in range(MAX_TRANSITIONS) for o in "ncpw"]
)


def format_pfsm(pfsm: PFSM) -> str:
    """AutoMoDe's command-line form; real values to 2 decimals, integers as integers."""
    n = len(pfsm.states)
    parts = ["--nstates", str(n)]
    for k, s in enumerate(pfsm.states):
        parts += [f"--s{k}", str(s.behaviour)]
        if s.behaviour in _BEHAVIOUR_PARAM:
            rng = _BEHAVIOUR_PARAM[s.behaviour]
            parts += [f"--{rng.flag}{k}", rng.format(s.param)]
        if n > 1:
            parts += [f"--n{k}", str(len(s.transitions))]
        for j, t in enumerate(s.transitions):
            relative = t.target if t.target < k else t.target - 1  # index among the states other than k
            rng = _condition_param(t.condition)
            parts += [f"--n{k}x{j}", str(relative), f"--c{k}x{j}", str(t.condition), f"--p{k}x{j}", rng.format(t.param)]
            if t.eta is not None:
                parts += [f"--w{k}x{j}", _ETA.format(t.eta)]
    return " ".join(parts)


def _tokenise(text: str) -> dict[str, str]:
    """Option -> value, in the order given; unknown, repeated or value-less options are errors."""
    tokens = text.split()
    args: dict[str, str] = {}
    i = 0
    while i < len(tokens):
        tok = tokens[i]
        if not tok.startswith("--"):
            where = f"after {tokens[i - 2]} {tokens[i - 1]}" if i >= 2 else "at the start"
            raise ControllerError(f"{tok}: a value without an option ({where}); each option takes exactly one value.")
        if not _OPTION.fullmatch(tok):
            raise ControllerError(
                f"{tok}: unknown option; the options are {_OPTION_FORMS} (K a state, J a transition)."
                + did_you_mean(tok, _ALL_OPTIONS)
            )
        if i + 1 == len(tokens) or tokens[i + 1].startswith("--"):
            raise ControllerError(f"{tok}: missing value.")
        if tok in args:
            raise ControllerError(f"{tok} {tokens[i + 1]}: given twice (first as {tok} {args[tok]}).")
        args[tok] = tokens[i + 1]
        i += 2
    return args


class _Reader:
    """Takes options' values from the tokenised string, checking each against its rule."""

    def __init__(self, args: dict[str, str]):
        self.args = args
        self.used: set[str] = set()

    def get(self, flag: str) -> str | None:
        if flag in self.args:
            self.used.add(flag)
        return self.args.get(flag)

    def require(self, flag: str, why: str) -> str:
        raw = self.get(flag)
        if raw is None:
            raise ControllerError(f"{flag} is missing: {why}.")
        return raw

    @staticmethod
    def number(flag: str, raw: str, subject: str, rng: _Range) -> float:
        try:
            value = float(raw)
        except ValueError:
            value = math.nan
        if not rng.holds(value):
            raise ControllerError(f"{flag} {raw}: {subject} must be {rng.describe()}.")
        return value

    def integer(self, flag: str, raw: str, subject: str, lo: int, hi: int) -> int:
        return int(self.number(flag, raw, subject, _Range(subject, flag, lo, hi, True)))


def parse_pfsm(text: str) -> PFSM:
    """Read AutoMoDe's command-line form (SPEC §3). Errors name the option and the rule it breaks."""
    if not isinstance(text, str):
        raise ControllerError(f"A PFSM string must be a str, got {type(text).__name__}.")
    r = _Reader(_tokenise(text))
    raw = r.require("--nstates", "a controller string starts with --nstates <1..4>")
    n = r.integer("--nstates", raw, "the number of states", 1, MAX_STATES)
    states = []
    for k in range(n):
        b = r.integer(
            f"--s{k}",
            r.require(f"--s{k}", f"--nstates {n} declares state {k}, which needs --s{k} <behaviour 0..5>"),
            f"the behaviour of state {k}",
            0,
            len(BEHAVIOURS) - 1,
        )
        param = None
        if b in _BEHAVIOUR_PARAM:
            rng = _BEHAVIOUR_PARAM[b]
            flag = f"--{rng.flag}{k}"
            why = f"state {k} runs {_behaviour_label(b)}, which needs {flag} <{rng.name}, {rng.describe()}>"
            param = r.number(flag, r.require(flag, why), f"{rng.name} of {_behaviour_label(b)}", rng)
        m = 0
        raw = r.get(f"--n{k}")
        if raw is not None:
            # With one state only "--n0 0" makes sense; AutoMoDe strings leave --nK out for no transitions.
            hi = 0 if n == 1 else MAX_TRANSITIONS
            what = f"the number of transitions of state {k}" + (" (a single state has none)" if n == 1 else "")
            m = r.integer(f"--n{k}", raw, what, 0, hi)
        transitions = []
        for j in range(m):
            why = (
                f"--n{k} {m} declares transition {j} of state {k}, which needs --n{k}x{j} <target>, "
                f"--c{k}x{j} <condition> and --p{k}x{j} <parameter>"
            )
            flag = f"--n{k}x{j}"
            relative = r.integer(
                flag,
                r.require(flag, why),
                f"the target of transition {j} of state {k} (an index among the {n - 1} other states)",
                0,
                n - 2,
            )
            flag = f"--c{k}x{j}"
            c = r.integer(flag, r.require(flag, why), f"the condition of transition {j} of state {k}", 0, 5)
            rng = _condition_param(c)
            flag = f"--p{k}x{j}"
            p = r.number(flag, r.require(flag, why), f"{rng.name} of {_condition_label(c)}", rng)
            eta = None
            if c in _NEEDS_ETA:
                flag = f"--w{k}x{j}"
                why = (
                    f"transition {j} of state {k} uses {_condition_label(c)}, "
                    f"which needs {flag} <eta, {_ETA.describe()}>"
                )
                eta = r.number(flag, r.require(flag, why), f"eta of {_condition_label(c)}", _ETA)
            target = relative if relative < k else relative + 1  # back to the absolute index
            transitions.append(Transition(target, c, p, eta))
        states.append(State(b, param, tuple(transitions)))
    for flag, raw in r.args.items():
        if flag not in r.used:
            raise ControllerError(f"{flag} {raw}: {_why_unused(flag, states)}")
    return PFSM(tuple(states))


def _why_unused(flag: str, states: list[State]) -> str:
    """Why an option that parsed has no place in the machine the other options describe."""
    n = len(states)
    m = _OPTION.fullmatch(flag)
    if m is None or m.group(1):  # cannot happen: _tokenise lets only options through, --nstates is read
        return "not expected here."
    kind = m.group(2) or m.group(4)
    k = int(m.group(3) or m.group(5))
    if k >= n:
        return f"state {k} does not exist; --nstates {n} gives states 0..{n - 1}."
    b = states[k].behaviour
    if kind in ("rwm", "att", "rep"):
        rng = _BEHAVIOUR_PARAM.get(b)
        if rng is None:
            return f"state {k} runs {_behaviour_label(b)}, which takes no parameter."
        return f"state {k} runs {_behaviour_label(b)}, whose parameter is --{rng.flag}{k}, not --{kind}{k}."
    if m.group(6) is None:  # --sK and --nK of an existing state are always read
        return "not expected here."
    j = int(m.group(6))
    count = len(states[k].transitions)
    if n == 1:
        return "with --nstates 1 there are no transitions."
    if j >= count:
        return f"transition {j} of state {k} does not exist; state {k} has {count} (set by --n{k}, 0 when absent)."
    c = states[k].transitions[j].condition
    return f"{_condition_label(c)} takes no eta; only conditions 3 and 4 (neighbor counts) do."


def random_pfsm(rng: np.random.Generator) -> PFSM:
    """A PFSM drawn uniformly over the grammar's choices, real values on the 2-decimal grid."""

    def value(r: _Range) -> float:
        return float(rng.integers(r.lo, r.hi + 1)) if r.integer else round(float(rng.uniform(r.lo, r.hi)), 2)

    n = int(rng.integers(1, MAX_STATES + 1))
    states = []
    for k in range(n):
        b = int(rng.integers(len(BEHAVIOURS)))
        param = value(_BEHAVIOUR_PARAM[b]) if b in _BEHAVIOUR_PARAM else None
        transitions = []
        for _ in range(0 if n == 1 else int(rng.integers(MAX_TRANSITIONS + 1))):
            target = int(rng.choice([s for s in range(n) if s != k]))
            c = int(rng.integers(len(CONDITIONS)))
            eta = value(_ETA) if c in _NEEDS_ETA else None
            transitions.append(Transition(target, c, value(_condition_param(c)), eta))
        states.append(State(b, param, tuple(transitions)))
    return PFSM(tuple(states))


# Named examples: the controllers of SPEC §3, in order.
EXAMPLES: dict[str, str] = {
    "exploration": "--nstates 1 --s0 0 --rwm0 50",
    "explore-then-stop": "--nstates 2 --s0 0 --rwm0 50 --n0 1 --n0x0 0 --c0x0 0 --p0x0 1.0 --s1 1",
    "attract-then-stop": "--nstates 2 --s0 4 --att0 5 --n0 1 --n0x0 0 --c0x0 0 --p0x0 0.03 --s1 1",
    "phototaxis-explore": (
        "--nstates 2 --s0 2 --n0 1 --n0x0 0 --c0x0 2 --p0x0 0.11 --s1 0 --rwm1 4 --n1 1 --n1x0 0 --c1x0 0 --p1x0 0.18"
    ),
    "four-states": (
        "--nstates 4 --s0 4 --att0 3.29 --n0 3 --n0x0 1 --c0x0 1 --p0x0 0.89 --n0x1 1 --c0x1 0 "
        "--p0x1 0.12 --n0x2 0 --c0x2 0 --p0x2 0.53 --s1 0 --rwm1 46 --n1 4 --n1x0 0 --c1x0 5 "
        "--p1x0 0.21 --n1x1 1 --c1x1 5 --p1x1 0.47 --n1x2 2 --c1x2 5 --p1x2 0.19 --n1x3 0 --c1x3 3 "
        "--p1x3 2 --w1x3 3.25 --s2 0 --rwm2 57 --n2 1 --n2x0 0 --c2x0 5 --p2x0 0.46 --s3 1 --n3 3 "
        "--n3x0 2 --c3x0 2 --p3x0 0.05 --n3x1 0 --c3x1 1 --p3x1 0.92 --n3x2 0 --c3x2 3 --p3x2 9 "
        "--w3x2 14.84"
    ),
}


# --------------------------------------------------------------------------------------------
# Running a batch of PFSMs
# --------------------------------------------------------------------------------------------


def vector_to_wheels(vector: np.ndarray) -> np.ndarray:
    """AutoMoDe's rule: (..., 2) vectors in the robot frame -> (..., 2) (left, right) in [-1, 1].

    With theta the vector's angle in [0, 2 pi): theta in (0, pi) (the vector points left, y > 0)
    gives right = 1, left = cos theta; otherwise right = cos theta, left = 1. The larger magnitude is 1.
    """
    x, y = vector[..., 0], vector[..., 1]
    length = np.hypot(x, y)
    cos = np.divide(x, length, out=np.ones_like(length), where=length > 0)
    left_half = y > 0  # exactly theta in (0, pi), with no angle wrapping to get wrong
    return np.stack([np.where(left_half, cos, 1.0), np.where(left_half, 1.0, cos)], -1)


def firing_probability(
    condition: np.ndarray, param: np.ndarray, eta: np.ndarray, ground: np.ndarray, neighbours: np.ndarray
) -> np.ndarray:
    """Probability that each condition fires (SPEC §3), all arrays broadcast together.

    ``ground`` is compared in its own dtype, so a float32 0.1 counts as black as it should.
    """
    black = np.asarray(BLACK_MAX, ground.dtype)
    white = np.asarray(WHITE_MIN, ground.dtype)
    with np.errstate(over="ignore"):  # exp overflow -> inf -> probability 0, which is right
        logistic = 1.0 / (1.0 + np.exp(eta * (param - neighbours)))
    return np.select(
        [condition == c for c in range(len(CONDITIONS))],
        [
            np.where(ground <= black, param, 0.0),
            np.where((ground > black) & (ground < white), param, 0.0),
            np.where(ground >= white, param, 0.0),
            logistic,
            1.0 - logistic,
            param,
        ],
    )


# One step of every robot, compiled. Why: at 64 arenas x 20 robots the numpy version (kept below as
# ``PFSMPolicy._act_numpy``, the reference the tests hold this kernel to) spent ~1 ms a step, more
# than the physics, on dozens of small array operations that evaluate every behaviour and condition
# for every robot. One loop over (arena, robot) runs only the active behaviour and the active state's
# transitions, with the same uniforms, each used as there, and the same formulas. It skips the trip
# through polar form (length * cos(arctan2(y, x)) is x) and takes sqrt for hypot: the two agree to
# float rounding, which the thresholds' _EPS slack absorbs (tests: same states, actions to 1e-6).

_PROX0, _LIGHT0, _GROUND0, _ATTRACTION0 = PROXIMITY.start, LIGHT.start, GROUND.start, ATTRACTION.start
_ORDER_KEY0 = 1  # u[..., 1:5], the transitions' order keys; u[..., 0] is the turn length
_FIRING_TEST0 = 1 + MAX_TRANSITIONS  # u[..., 5:9], the transitions' firing tests


@njit(cache=True, inline="always")
def _vector_sum(obs, b, i, start, directions):
    """The vector sum (x, y) of one robot's 8 readings from obs[b, i, start]: ``aggregate`` unpolarised."""
    x = 0.0
    y = 0.0
    for s in range(directions.shape[0]):
        r = np.float64(obs[b, i, start + s])
        x += r * directions[s, 0]
        y += r * directions[s, 1]
    return x, y


@njit(cache=True, inline="always")
def _firing_one(condition, param, eta, ground, neighbours, black, white):
    """``firing_probability`` of one transition; black, white: the thresholds in ground's dtype."""
    if condition == BLACK_FLOOR:
        return param if ground <= black else 0.0
    if condition == GRAY_FLOOR:
        return param if black < ground < white else 0.0
    if condition == WHITE_FLOOR:
        return param if ground >= white else 0.0
    if condition == FIXED_PROBABILITY:
        return param
    logistic = 1.0 / (1.0 + math.exp(eta * (param - neighbours)))  # exp overflow -> inf -> 0
    return logistic if condition == NEIGHBOR_COUNT else 1.0 - logistic


@njit(cache=True)
def _pfsm_step(
    obs, u, black, white, directions, behaviour, param, t_valid, t_target, t_condition, t_param, t_eta,
    state, steps, turn, turn_dir, out,
):  # fmt: skip
    """Advance every robot one step (state, steps, turn, turn_dir in place); its wheels into out (B, N, 2).

    Same step as ``PFSMPolicy._act_numpy``: reset exploration on entry, run the behaviour, then from
    the second step in a state on, of the transitions that fire the one with the smallest key wins.
    """
    n_arenas, n_robots = state.shape
    for b in range(n_arenas):
        for i in range(n_robots):
            k = state[b, i]
            entered = steps[b, i] == 0
            if entered:
                turn[b, i] = 0  # resetting exploration: it starts walking straight
            beh = behaviour[b, k]
            p = param[b, k]  # tau or alpha

            if beh == STOP:
                left = 0.0
                right = 0.0
            elif beh == EXPLORATION:
                px, py = _vector_sum(obs, b, i, _PROX0, directions)
                # the aggregated proximity has value >= 0.1 at an angle in [-pi/2, pi/2], with the
                # same slack: |angle| <= pi/2 + eps is x >= -sin(eps) * length, and sin(eps) = eps
                prox_len = math.sqrt(px * px + py * py)  # hypot to rounding, and 7x cheaper
                ahead = prox_len >= PROXIMITY_THRESHOLD - _EPS and px >= -_EPS * prox_len
                if turn[b, i] == 0 and ahead:
                    turn[b, i] = np.int64(min(math.floor(u[b, i, 0] * (p + 1.0)), p))
                    turn_dir[b, i] = 1 if py < 0 else -1  # obstacle on the left (angle >= 0) -> turn right
                if turn[b, i] > 0:
                    turn[b, i] -= 1
                    left = np.float64(-turn_dir[b, i])
                    right = np.float64(turn_dir[b, i])
                else:
                    left = 1.0
                    right = 1.0
            else:
                px, py = _vector_sum(obs, b, i, _PROX0, directions)
                if beh == PHOTOTAXIS or beh == ANTI_PHOTOTAXIS:
                    lx, ly = _vector_sum(obs, b, i, _LIGHT0, directions)
                    sign = 1.0 if beh == PHOTOTAXIS else -1.0
                    vx = sign * lx - 5.0 * px  # the raw vector sum of the proximity readings
                    vy = sign * ly - 5.0 * py
                else:
                    prox_len = math.sqrt(px * px + py * py)
                    capped = 1.0 if prox_len <= 1.0 else 1.0 / prox_len  # reference model: length capped at 1
                    alpha = p if beh == ATTRACTION_B else -p
                    weight = 6.0 if beh == ATTRACTION_B else 5.0
                    vx = alpha * np.float64(obs[b, i, _ATTRACTION0]) - weight * (px * capped)
                    vy = alpha * np.float64(obs[b, i, _ATTRACTION0 + 1]) - weight * (py * capped)
                length = math.sqrt(vx * vx + vy * vy)
                if length < FALLBACK_LENGTH:  # nothing worth following: straight ahead
                    vx, vy, length = 1.0, 0.0, 1.0
                cos = vx / length if length > 0 else 1.0  # vector_to_wheels
                if vy > 0:
                    left, right = cos, 1.0
                else:
                    left, right = 1.0, cos
            out[b, i, 0] = min(1.0, max(-1.0, left))
            out[b, i, 1] = min(1.0, max(-1.0, right))

            moved = False
            if not entered:
                ground = np.float64(obs[b, i, _GROUND0])  # all three report the windowed class
                neighbours = np.float64(obs[b, i, NEIGHBOURS])
                best_key = np.inf
                first = 0
                for j in range(MAX_TRANSITIONS):
                    if not t_valid[b, k, j]:
                        continue
                    probability = _firing_one(
                        t_condition[b, k, j], t_param[b, k, j], t_eta[b, k, j], ground, neighbours, black, white
                    )
                    key = u[b, i, _ORDER_KEY0 + j]
                    if u[b, i, _FIRING_TEST0 + j] < probability and key < best_key:  # ties: the first, as argmin
                        best_key = key
                        first = j
                        moved = True
            if moved:
                state[b, i] = t_target[b, k, first]
                steps[b, i] = 0
            else:
                steps[b, i] += 1


class PFSMPolicy:
    """Runs ``specs[b]`` in arena b for every robot, all arenas and robots in one compiled step.

    The PFSMs are packed into padded arrays (4 states x 4 transitions, a mask for the real ones);
    each robot keeps its current state, its steps in that state and its exploration turn.
    ``act`` runs ``_pfsm_step``; ``_act_numpy`` is the same step in array operations, the reference.
    """

    def __init__(self, specs: Sequence[PFSM]):
        specs = list(specs)
        if not specs:
            raise ControllerError("PFSMPolicy needs at least one PFSM (one per arena).")
        for b, s in enumerate(specs):
            if not isinstance(s, PFSM):
                raise ControllerError(f"PFSMPolicy: specs[{b}] must be a PFSM, got {type(s).__name__}.")
        self.specs = specs
        shape_s, shape_t = (len(specs), MAX_STATES), (len(specs), MAX_STATES, MAX_TRANSITIONS)
        self._behaviour = np.full(shape_s, STOP, np.int64)  # padding states are never entered
        self._param = np.zeros(shape_s)
        self._t_valid = np.zeros(shape_t, bool)
        self._t_target = np.zeros(shape_t, np.int64)
        self._t_condition = np.zeros(shape_t, np.int64)
        self._t_param = np.zeros(shape_t)
        self._t_eta = np.zeros(shape_t)
        for b, pfsm in enumerate(specs):
            for k, s in enumerate(pfsm.states):
                self._behaviour[b, k] = s.behaviour
                self._param[b, k] = 0.0 if s.param is None else s.param
                for j, t in enumerate(s.transitions):
                    self._t_valid[b, k, j] = True
                    self._t_target[b, k, j] = t.target
                    self._t_condition[b, k, j] = t.condition
                    self._t_param[b, k, j] = t.param
                    self._t_eta[b, k, j] = 0.0 if t.eta is None else t.eta
        self._rows = np.arange(len(specs))[:, None]  # (B, 1), pairs with (B, N) state indices
        self._uniforms: ArenaUniforms | None = None

    @property
    def current_state(self) -> np.ndarray:
        """(B, N) index of each robot's active state (the one the next ``act`` runs)."""
        self._check_reset()
        return self._state.copy()

    def reset(self, n_robots: int, seeds: Sequence[int]) -> None:
        """Start a run: every robot in state 0, just entered; ``seeds[b]`` drives arena b's draws."""
        seeds = list(seeds)
        if len(seeds) != len(self.specs):
            raise ControllerError(f"PFSMPolicy.reset: need one seed per arena ({len(self.specs)}), got {len(seeds)}.")
        n = _as_int(n_robots, "PFSMPolicy.reset: n_robots", 1, 10**9)
        shape = (len(self.specs), n)
        self._uniforms = ArenaUniforms(seeds, per_step=(n, _DRAWS), salt=_SALT)
        self._state = np.zeros(shape, np.int64)
        self._steps = np.zeros(shape, np.int64)  # steps already run in the current state; 0 = just entered
        self._turn = np.zeros(shape, np.int64)  # exploration: turning steps left
        self._turn_dir = np.ones(shape, np.int64)  # exploration: +1 turn left (ccw), -1 turn right

    def act(self, obs: Observations) -> Actions:
        """Actions (B, N, 2) in [-1, 1] for observations (B, N, 22); advances every robot one step."""
        obs, u = self._step_inputs(obs)
        # The floor thresholds in the observations' dtype (a float32 0.1 is black), as float64 exactly.
        black, white = (float(np.asarray(v, obs.dtype)) for v in (BLACK_MAX, WHITE_MIN))
        if obs.dtype not in (np.float32, np.float64):
            obs = obs.astype(np.float64)  # what the array operations compute in; one compiled kernel less
        out = np.empty((*self._state.shape, 2), np.float32)
        _pfsm_step(
            np.ascontiguousarray(obs), u, black, white, SENSOR_DIRECTIONS,
            self._behaviour, self._param, self._t_valid, self._t_target, self._t_condition, self._t_param,
            self._t_eta, self._state, self._steps, self._turn, self._turn_dir, out,
        )  # fmt: skip
        return out

    def _step_inputs(self, obs: Observations) -> tuple[np.ndarray, np.ndarray]:
        """The checked observations and this step's uniforms (B, N, _DRAWS)."""
        self._check_reset()
        obs = np.asarray(obs)
        expected = (*self._state.shape, OBS_SIZE)
        if obs.shape != expected:
            raise ControllerError(f"PFSMPolicy.act: observations must have shape {expected}, got {obs.shape}.")
        return obs, self._uniforms.next()  # u: [turn length, 4 order keys, 4 firing tests]

    def _act_numpy(self, obs: Observations) -> Actions:
        """``act`` in array operations: the reference implementation that ``_pfsm_step`` must match."""
        obs, u = self._step_inputs(obs)
        entered = self._steps == 0
        self._turn[entered] = 0  # resetting exploration: it starts walking straight
        wheels = self._behaviours(obs, u[..., 0])
        self._transitions(obs, entered, u[..., 1 : 1 + MAX_TRANSITIONS], u[..., 1 + MAX_TRANSITIONS :])
        return np.clip(wheels, -1.0, 1.0).astype(np.float32)

    def _check_reset(self) -> None:
        if self._uniforms is None:
            raise ControllerError("PFSMPolicy: call reset(n_robots, seeds) before act().")

    def _behaviours(self, obs: np.ndarray, u_turn: np.ndarray) -> np.ndarray:
        """Every behaviour's command for every robot, then each robot's pick by its state."""
        behaviour = self._behaviour[self._rows, self._state]  # (B, N)
        param = self._param[self._rows, self._state]  # tau or alpha, (B, N)
        prox_len, prox_angle = aggregate(obs[..., PROXIMITY])
        light_len, light_angle = aggregate(obs[..., LIGHT])
        prox_dir = np.stack([np.cos(prox_angle), np.sin(prox_angle)], -1)
        prox_sum = prox_len[..., None] * prox_dir  # the raw vector sum (phototaxis uses it)
        prox_ref = np.minimum(prox_len, 1.0)[..., None] * prox_dir  # reference model: value capped at 1
        light_sum = light_len[..., None] * np.stack([np.cos(light_angle), np.sin(light_angle)], -1)
        attraction = obs[..., ATTRACTION].astype(np.float64)
        alpha = param[..., None]

        vector = np.select(
            [(behaviour == b)[..., None] for b in (PHOTOTAXIS, ANTI_PHOTOTAXIS, ATTRACTION_B, REPULSION)],
            [
                light_sum - 5.0 * prox_sum,
                -light_sum - 5.0 * prox_sum,
                alpha * attraction - 6.0 * prox_ref,
                -alpha * attraction - 5.0 * prox_ref,
            ],
            default=np.array([1.0, 0.0]),
        )
        short = np.hypot(vector[..., 0], vector[..., 1]) < FALLBACK_LENGTH
        vector[short] = (1.0, 0.0)  # nothing worth following: straight ahead
        wheels = vector_to_wheels(vector)

        # Exploration: a robot walking straight that senses an obstacle ahead starts turning away
        # for U{0..tau} steps (this one included); while turning it does not look again.
        exploring = behaviour == EXPLORATION
        ahead = (prox_len >= PROXIMITY_THRESHOLD - _EPS) & (np.abs(prox_angle) <= np.pi / 2 + _EPS)
        start = exploring & (self._turn == 0) & ahead
        steps = np.minimum(np.floor(u_turn * (param + 1.0)), param).astype(np.int64)
        self._turn = np.where(start, steps, self._turn)
        # Obstacle on the left (angle >= 0, as AutoMoDe) -> turn right (-1); on the right -> left (+1).
        self._turn_dir = np.where(start, np.where(prox_angle < 0, 1, -1), self._turn_dir)
        turning = exploring & (self._turn > 0)
        self._turn = np.where(turning, self._turn - 1, self._turn)
        spin = np.stack([-self._turn_dir, self._turn_dir], -1).astype(np.float64)
        wheels = np.where(exploring[..., None], np.where(turning[..., None], spin, 1.0), wheels)
        return np.where((behaviour == STOP)[..., None], 0.0, wheels)

    def _transitions(self, obs: np.ndarray, entered: np.ndarray, keys: np.ndarray, tests: np.ndarray) -> None:
        """From a state's second step on, the first of its transitions to fire, in random order, wins.

        Drawing every firing test at once and taking the fired transition with the smallest random
        key is the same in distribution as testing them one by one in a shuffled order.
        """
        cur = self._state
        probability = firing_probability(
            self._t_condition[self._rows, cur],  # (B, N, 4)
            self._t_param[self._rows, cur],
            self._t_eta[self._rows, cur],
            obs[..., GROUND][..., :1],  # all three report the windowed class; (B, N, 1)
            obs[..., NEIGHBOURS, None].astype(np.float64),
        )
        fires = self._t_valid[self._rows, cur] & (tests < probability) & ~entered[..., None]
        first = np.where(fires, keys, np.inf).argmin(-1)  # (B, N)
        moved = fires.any(-1)
        self._state = np.where(moved, self._t_target[self._rows, cur, first], cur)
        self._steps = np.where(moved, 0, self._steps + 1)


register_family("pfsm", PFSM.from_json, PFSMPolicy)
