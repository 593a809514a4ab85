"""Iterated racing (irace's I/F-race, elitist, as irace 3.5 runs it by default), generic.

It tunes a configuration of a *conditional parameter space* (categorical, integer and real
parameters, each optionally present only when a condition on earlier parameters holds) so as to
**maximise** a noisy score. It knows nothing of robots: an *instance* is an integer seed that the
racer hands out in order (instance k has seed ``instance_seed(seed, k)``), and scoring is delegated::

    score_fn(configs: list[dict], instances: list[int]) -> ndarray (len(configs),)
        # score of configs[i] on instance seed instances[i]; higher is better

One race step (every alive candidate on the next instance; the first ``first_test`` instances of a
race together, as no test falls between them) is ONE call of ``score_fn``, so that a caller can
pack the pairs into simulator batches.

Algorithm (irace 3.5 defaults; d = number of parameters that are not fixed; SPEC §3)::

    I = floor(2 + log2 d) iterations, races stop at <= floor(2 + log2 d) = min_survival alive
    iteration j: B_j = floor(B_left / (I - j + 1))
                 N_j = min(1024, floor((B_j + n_elites * n_old_instances)
                                       / max(mu + min(5, j), n_old_instances + new_instances)))
    j = 1: N_j configurations sampled uniformly
    j > 1: the elites' models are updated, N_j - n_elites new configurations are sampled from them
           (parent drawn among the elites with weight (n_e - rank + 1) / (n_e (n_e + 1) / 2));
           soft restart of the models of near-duplicates
    race: elites first (their old results kept), on 1 new instance, then the old ones shuffled,
          then new ones; from the 5th instance on, after each one, a Friedman test (0.95) with
          Conover's post-hoc drops the candidates worse than the best; elites are protected while
          they still have old results; the race stops when <= min_survival are alive, when its
          budget cannot pay the next step, or after elitist_limit = 2 tests without elimination.
    elites = the best min(n_alive, min_survival) of the race (more instances ranks first, then
             Friedman rank sums); the design returns the best elite.
    After I iterations irace goes on while budget is left (I grows), exactly as irace does.

Sampling models (per elite configuration, inherited by its children like irace)::

    categorical: probabilities, initially uniform; update at iteration j:
        p *= 1 - (j - 1) / I;  p[value of the elite] += (j - 1) / I;  p /= sum
        p = min(p, 0.2 ** (1 / d));  p /= sum
    numerical:   sd, initially (high - low) / 2; update: sd *= (1 / N_new) ** (1 / d);
                 value ~ normal(parent value, sd) truncated to the range (integers: sampled in
                 [low, high + 1) around value + 0.5, then floored); reals rounded to ``digits``.
    soft restart (the new configurations repeat the elites up to ``soft_restart_threshold``):
        categorical p = 0.9 p + 0.1 max(p), renormalised;
        numerical sd = min(sd * N_new ** (2 / d), (high - low) / 2 * (1 / N_new) ** (1 / d)).

Usage::

    space = ParameterSpace([categorical("algo", ("a", "b")), real("x", 0, 1, when=When("algo", "==", "b"))])
    racer = IteratedRacing(space, budget=2000, seed=1)
    result = racer.run(score_fn)                       # or: step(score_fn) once per iteration
    req = racer.ask(); racer.tell(score(req.configs, req.instances))   # or own the loop (ask/tell)

``racer.state`` (a picklable :class:`RacingState`) holds everything needed to resume after any
finished iteration; ``IteratedRacing(space, budget, seed, state=pickle.loads(...))`` continues it
and ends exactly where an uninterrupted run ends.

Differences from irace 3.5, and why:

- No configuration is evaluated twice: a sampled configuration equal to one generated before is
  redrawn (up to ``max_resamples`` times, then dropped). irace evaluates such duplicates and only
  removes duplicated elites; with Chocolate's 2-decimal reals a collapsed model repeats itself, and
  every repeat costs simulations. The history records irace's N_j (``n_planned``) and the number raced.
- The first ``first_test`` instances of a race go to ``score_fn`` in one call. No test falls
  between them, so the results are those of instance-by-instance evaluation; the batches are larger.
- A race never spends more than its iteration's budget, even before the first test (irace relies
  on a pre-check that assumes elites have results on every old instance).
- Instances are seeds derived from the design seed (``instance_seed``), not a list of instance
  files; randomness comes from numpy, so a seed does not reproduce an R run of irace.
- Only what irace's default scenario uses: elitist racing, the Friedman test, categorical, integer
  and real parameters (no ordinal or log-scale ones, capping, forbidden configurations or time budget).
- A dependent upper bound (``high_ref``) narrows sampling; the model's spread and the similarity
  test use the parameter's widest range.
"""

from __future__ import annotations

import copy
import math
import numbers
import operator
from collections.abc import Callable, Generator, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from scipy import special, stats

from swarm_envs.errors import DesignError

Config = dict[str, Any]
ScoreFn = Callable[[list[Config], list[int]], Any]

# --------------------------------------------------------------------------------------------
# The parameter space
# --------------------------------------------------------------------------------------------

_OPS: dict[str, Callable[[Any, Any], bool]] = {
    "==": operator.eq,
    "!=": operator.ne,
    "<": operator.lt,
    "<=": operator.le,
    ">": operator.gt,
    ">=": operator.ge,
    "in": lambda a, b: a in b,
}


@dataclass(frozen=True)
class When:
    """Condition ``config[name] <op> value``; False when ``name`` is absent (irace's NA rule)."""

    name: str
    op: Literal["==", "!=", "<", "<=", ">", ">=", "in"]
    value: Any

    def __post_init__(self) -> None:
        if self.op not in _OPS:
            raise DesignError(f"When: 'op' must be one of {list(_OPS)}, got {self.op!r}.")

    def __call__(self, config: Mapping[str, Any]) -> bool:
        v = config.get(self.name)
        return v is not None and bool(_OPS[self.op](v, self.value))

    def refs(self) -> set[str]:
        return {self.name}

    def __str__(self) -> str:
        return f"{self.name} {self.op} {self.value!r}"


@dataclass(frozen=True)
class AllOf:
    """Conjunction of conditions."""

    conditions: tuple[Any, ...]

    def __call__(self, config: Mapping[str, Any]) -> bool:
        return all(c(config) for c in self.conditions)

    def refs(self) -> set[str]:
        return set().union(*(getattr(c, "refs", lambda: set())() for c in self.conditions))

    def __str__(self) -> str:
        return " and ".join(str(c) for c in self.conditions)


Kind = Literal["categorical", "integer", "real"]


@dataclass(frozen=True)
class Param:
    """One parameter. Build with :func:`categorical`, :func:`integer` or :func:`real`.

    ``low``/``high`` are the widest bounds (the model's spread and similarity use them);
    ``high_ref=(name, offset)`` narrows the upper bound of a configuration to
    ``min(high, config[name] + offset)`` (irace's dependent domains), e.g. a target state index
    in 0..nstates-2.
    """

    name: str
    kind: Kind
    values: tuple[Any, ...] = ()
    low: float = 0.0
    high: float = 0.0
    condition: Callable[[Mapping[str, Any]], bool] | None = None
    high_ref: tuple[str, float] | None = None

    @property
    def fixed(self) -> bool:
        """A parameter with a single possible value is not tuned (irace's ``isFixed``)."""
        if self.kind == "categorical":
            return len(self.values) == 1
        return self.low == self.high

    @property
    def span(self) -> float:
        return float(self.high - self.low)

    def active(self, config: Mapping[str, Any]) -> bool:
        return self.condition is None or bool(self.condition(config))

    def bounds(self, config: Mapping[str, Any]) -> tuple[float, float]:
        """Bounds of a numerical parameter given the earlier values of ``config``."""
        hi = self.high
        if self.high_ref is not None:
            ref = config.get(self.high_ref[0])
            if ref is not None:
                hi = min(hi, ref + self.high_ref[1])
        return self.low, max(self.low, hi)


def categorical(name: str, values: Iterable[Any], *, when: Callable | None = None) -> Param:
    """A categorical parameter; ``when`` is its condition (e.g. ``When("nstates", ">", 1)``)."""
    return Param(name, "categorical", values=tuple(values), condition=when)


def integer(
    name: str, low: int, high: int, *, when: Callable | None = None, high_ref: tuple[str, float] | None = None
) -> Param:
    """An integer parameter in low..high (both included)."""
    return Param(name, "integer", low=int(low), high=int(high), condition=when, high_ref=high_ref)


def real(name: str, low: float, high: float, *, when: Callable | None = None) -> Param:
    """A real parameter in [low, high], rounded to the racer's ``digits``."""
    return Param(name, "real", low=float(low), high=float(high), condition=when)


class ParameterSpace:
    """An ordered list of parameters in which conditions only refer to earlier parameters."""

    def __init__(self, params: Sequence[Param]):
        self.params: tuple[Param, ...] = tuple(params)
        seen: set[str] = set()
        for p in self.params:
            if not isinstance(p, Param):
                raise DesignError(f"ParameterSpace: expected Param objects, got {p!r}.")
            if p.name in seen:
                raise DesignError(f"ParameterSpace: parameter {p.name!r} is defined twice.")
            if p.kind not in ("categorical", "integer", "real"):
                raise DesignError(
                    f"Parameter {p.name!r}: kind must be 'categorical', 'integer' or 'real', got {p.kind!r}."
                )
            if p.kind == "categorical" and not p.values:
                raise DesignError(f"Parameter {p.name!r}: a categorical parameter needs at least one value.")
            if p.kind != "categorical" and not p.low <= p.high:
                raise DesignError(f"Parameter {p.name!r}: needs low <= high, got [{p.low}, {p.high}].")
            refs = set(getattr(p.condition, "refs", lambda: set())())
            if p.high_ref is not None:
                refs.add(p.high_ref[0])
            later = sorted(refs - seen)
            if later:
                raise DesignError(
                    f"Parameter {p.name!r}: its condition or bound refers to {later}, which must be defined "
                    "before it. Reorder the parameters so that conditions only refer to earlier ones."
                )
            seen.add(p.name)
        self.names: tuple[str, ...] = tuple(p.name for p in self.params)
        self.by_name: dict[str, Param] = {p.name: p for p in self.params}
        self.tuned: tuple[Param, ...] = tuple(p for p in self.params if not p.fixed)

    @property
    def d(self) -> int:
        """Number of parameters that are not fixed (irace's ``nbVariable``)."""
        return len(self.tuned)

    def __len__(self) -> int:
        return len(self.params)

    def key(self, config: Mapping[str, Any]) -> tuple[Any, ...]:
        """A hashable identity of a configuration (to avoid evaluating duplicates)."""
        return tuple(config.get(n) for n in self.names)

    def sample_uniform(self, rng: np.random.Generator, digits: int = 2) -> Config:
        """One configuration drawn uniformly, parameter by parameter (irace's ``sampleUniform``)."""
        c: Config = {}
        for p in self.params:
            if not p.active(c):
                c[p.name] = None
            elif p.fixed:
                c[p.name] = p.values[0] if p.kind == "categorical" else _as_value(p, p.low, digits)
            elif p.kind == "categorical":
                c[p.name] = p.values[int(rng.integers(len(p.values)))]
            else:
                lo, hi = p.bounds(c)
                if p.kind == "integer":
                    c[p.name] = int(min(hi, math.floor(rng.uniform(lo, hi + 1))))
                else:
                    c[p.name] = _as_value(p, rng.uniform(lo, hi), digits)
        return c

    def validate(self, config: Mapping[str, Any], digits: int | None = None) -> Config:
        """Check a configuration: every parameter present exactly when its condition holds, in range."""
        unknown = sorted(set(config) - set(self.names))
        if unknown:
            raise DesignError(f"Configuration {dict(config)!r}: unknown parameter {unknown[0]!r}.")
        c: Config = {}
        for p in self.params:
            v = config.get(p.name)
            if not p.active(c):
                if v is not None:
                    raise DesignError(
                        f"Configuration: parameter {p.name!r} must be absent (None) because its condition "
                        f"({p.condition}) does not hold; got {v!r}."
                    )
                c[p.name] = None
                continue
            if v is None:
                raise DesignError(f"Configuration: parameter {p.name!r} is missing (its condition holds).")
            if p.kind == "categorical":
                if v not in p.values:
                    raise DesignError(f"Configuration: {p.name!r} must be one of {list(p.values)}, got {v!r}.")
            else:
                lo, hi = p.bounds(c)
                ok = isinstance(v, numbers.Real) and not isinstance(v, bool) and lo <= v <= hi
                if p.kind == "integer":
                    ok = ok and float(v) == int(v)
                if not ok:
                    what = "an integer" if p.kind == "integer" else "a number"
                    raise DesignError(f"Configuration: {p.name!r} must be {what} in [{lo:g}, {hi:g}], got {v!r}.")
                v = int(v) if p.kind == "integer" else (float(v) if digits is None else round(float(v), digits))
            c[p.name] = v
        return c


def _as_value(p: Param, x: float, digits: int) -> int | float:
    return int(x) if p.kind == "integer" else round(float(x), digits)


# --------------------------------------------------------------------------------------------
# The racing configuration (irace 3.5 defaults)
# --------------------------------------------------------------------------------------------


@dataclass
class RacingConfig:
    """Settings of iterated racing; the defaults are irace 3.5's (elitist irace)."""

    first_test: int = 5
    """Instances every candidate of a race sees before the first statistical test (irace ``firstTest``)."""
    each_test: int = 1
    """Instances between two tests after the first (irace ``eachTest``)."""
    confidence: float = 0.95
    """Confidence level of the Friedman test and its post-hoc comparison (irace ``confidence``)."""
    mu: int = 5
    """Base of the instance count that sets N_j: max(mu, first_test) + min(5, j) (irace ``mu``)."""
    n_iterations: int = 0
    """Iterations I; 0 means floor(2 + log2 d). irace goes on past I while budget is left."""
    min_survival: int = 0
    """A race stops with at most this many alive; 0 means floor(2 + log2 d) (irace ``minNbSurvival``)."""
    max_configurations: int = 1024
    """Cap on the number of configurations of one race (irace's 1024)."""
    elitist_new_instances: int = 1
    """New instances an elitist race evaluates before the old ones (irace ``elitistNewInstances``)."""
    elitist_limit: int = 2
    """Tests without elimination (once no elite is protected) after which a race stops; 0: no limit."""
    soft_restart: bool = True
    """Reinitialise the models of elites whose new configurations repeat them (irace ``softRestart``)."""
    soft_restart_threshold: float | None = None
    """Largest normalised difference of numerical values that counts as a repeat; None: 10^-digits."""
    digits: int = 2
    """Decimal digits of real parameters (Chocolate's 2; irace ``digits``)."""
    max_resamples: int = 100
    """Draws to find a configuration never generated before, then it is dropped (irace's 100 retries)."""

    def validate(self) -> RacingConfig:
        for name, (kind, lo, hi) in _CONFIG_CONSTRAINTS.items():
            _check_field(name, getattr(self, name), kind, lo, hi)
        if self.first_test % self.each_test:
            raise DesignError(
                f"The 'first_test' parameter of RacingConfig must be a multiple of 'each_test' "
                f"({self.each_test}). Got {self.first_test} instead."
            )
        return self


# Declarative constraints: field -> (kind, low, high); used by validate() and its tests.
_CONFIG_CONSTRAINTS: dict[str, tuple[str, float | None, float | None]] = {
    "first_test": ("int", 1, None),
    "each_test": ("int", 1, None),
    "confidence": ("open01", 0.0, 1.0),
    "mu": ("int", 1, None),
    "n_iterations": ("int", 0, None),
    "min_survival": ("int", 0, None),
    "max_configurations": ("int", 2, None),
    "elitist_new_instances": ("int", 0, None),
    "elitist_limit": ("int", 0, None),
    "soft_restart": ("bool", None, None),
    "soft_restart_threshold": ("float_or_none", 0.0, None),
    "digits": ("int", 0, 15),
    "max_resamples": ("int", 1, None),
}


def _check_field(name: str, value: Any, kind: str, lo: float | None, hi: float | None) -> None:
    where = f"The {name!r} parameter of RacingConfig"
    if kind == "bool":
        if not isinstance(value, bool):
            raise DesignError(f"{where} must be a bool. Got {value!r} instead.")
        return
    if kind == "float_or_none" and value is None:
        return
    is_int = isinstance(value, numbers.Integral) and not isinstance(value, bool)
    is_real = isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)
    if kind == "int":
        ok = is_int and (lo is None or value >= lo) and (hi is None or value <= hi)
        rng = f"[{lo if lo is not None else '-inf'}, {hi if hi is not None else 'inf'}]"
        if not ok:
            raise DesignError(f"{where} must be an int in the range {rng}. Got {value!r} instead.")
    elif kind == "open01":
        if not (is_real and lo < value < hi):
            raise DesignError(f"{where} must be a float in the range ({lo}, {hi}). Got {value!r} instead.")
    else:  # float_or_none
        if not (is_real and value >= lo):
            raise DesignError(f"{where} must be None or a float in the range [{lo}, inf). Got {value!r} instead.")


# --------------------------------------------------------------------------------------------
# irace's formulas
# --------------------------------------------------------------------------------------------


def n_iterations(d: int) -> int:
    """floor(2 + log2 d): irace's default number of iterations and of survivors of a race."""
    return int(math.floor(2 + math.log2(max(1, d))))


def iteration_budget(remaining: int, iteration: int, n_iter: int) -> int:
    """B_j = floor(B_left / (I - j + 1))."""
    return int(remaining // (n_iter - iteration + 1))


def n_configurations(
    budget: int,
    iteration: int,
    *,
    mu: int = 5,
    each_test: int = 1,
    n_elites: int = 0,
    n_old_instances: int = 0,
    new_instances: int = 0,
    max_configurations: int = 1024,
) -> int:
    """N_j = min(1024, floor((B_j + elites * old) / max(mu + each_test * min(5, j), old + new)))."""
    saved = n_elites * n_old_instances
    per = max(mu + each_test * min(5, iteration), -(-(n_old_instances + new_instances) // each_test) * each_test)
    return int(min((budget + saved) // per, max_configurations))


def instance_seed(seed: int, index: int) -> int:
    """Seed of instance ``index`` of the design seeded ``seed``: a stream independent of everything else."""
    return int(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, 0x1A5CE, int(index)]).generate_state(1)[0] >> 1)


# --------------------------------------------------------------------------------------------
# Statistics: Friedman test with Conover's post-hoc, as irace's aux2.friedman (costs: lower wins)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class TestResult:
    """Outcome of an elimination test on a (n_instances, k) cost matrix."""

    keep: np.ndarray  # (k,) bool
    ranks: np.ndarray  # (k,) rank sums (Friedman) or (1, 2) (Wilcoxon)
    p_value: float


def friedman_test(costs: np.ndarray, confidence: float = 0.95) -> TestResult:
    """Friedman test over the columns of ``costs`` (n_instances, k), lower is better.

    When it rejects equality at ``confidence``, Conover's comparison of rank sums keeps the
    candidates whose rank sum is within t of the best's (irace's ``aux2.friedman``); with 2
    candidates, a paired Wilcoxon test (irace's switch). Ties get average ranks.
    """
    y = np.asarray(costs, dtype=float)
    n, k = y.shape
    keep = np.ones(k, dtype=bool)
    alpha = 1.0 - confidence
    if k == 2:
        d = y[:, 0] - y[:, 1]
        med = float(np.median(d))
        p = math.nan
        if np.any(d != 0):
            try:
                p = float(
                    stats.wilcoxon(y[:, 0], y[:, 1], zero_method="wilcox", correction=True, method="approx").pvalue
                )
            except ValueError:
                p = math.nan
        ranks = np.array([1.0, 2.0]) if med < 0 else np.array([2.0, 1.0])
        if not math.isnan(p) and p < alpha:
            keep[int(np.argmax(ranks))] = False
        return TestResult(keep, ranks, p)
    r = stats.rankdata(y, axis=1)
    R = r.sum(axis=0)
    ties = 0.0
    for row in y:
        _, counts = np.unique(row, return_counts=True)
        ties += float(np.sum(counts.astype(float) ** 3 - counts))
    denom = n * k * (k + 1) - ties / (k - 1)
    if denom <= 0:  # every instance ties every candidate: nothing to tell apart
        return TestResult(keep, R, math.nan)
    statistic = 12.0 * float(np.sum((R - n * (k + 1) / 2.0) ** 2)) / denom
    p = float(stats.chi2.sf(statistic, k - 1))
    if p < alpha:
        A = float(np.sum(r**2))
        spread = 2.0 * (n * A - float(np.sum(R**2))) / ((n - 1) * (k - 1))
        t = float(stats.t.ppf(1 - alpha / 2, (n - 1) * (k - 1))) * math.sqrt(max(spread, 0.0))
        keep = np.abs(R - R.min()) <= t
    return TestResult(keep, R, p)


def overall_ranks(costs: np.ndarray) -> np.ndarray:
    """irace's ``overall.ranks``: more instances ranks better; ties by Friedman rank sums (NaN = not run)."""
    x = np.asarray(costs, dtype=float)
    k = x.shape[1]
    if k == 1:
        return np.ones(1)
    counts = np.sum(~np.isnan(x), axis=0)
    ranks = np.full(k, np.inf)
    last = 0.0
    for c in sorted(set(counts.tolist()), reverse=True):
        cols = np.flatnonzero(counts == c)
        r = np.ones(len(cols))
        if len(cols) > 1:
            y = x[:, cols]
            y = y[~np.isnan(y).any(axis=1)]
            r = stats.rankdata(y, axis=1).sum(axis=0) if len(y) else np.ones(len(cols))
        r = r + last
        last = float(r.max())
        ranks[cols] = r
    return ranks


def _truncnorm(rng: np.random.Generator, mean: float, sd: float, lo: float, hi: float) -> float:
    """One draw of normal(mean, sd) truncated to [lo, hi], by inversion (tails done on the near side)."""
    if not sd > 0 or lo >= hi:
        return float(min(max(mean, lo), hi))
    a, b = (lo - mean) / sd, (hi - mean) / sd
    u = rng.random()
    if a > 0:  # all mass in the upper tail: mirror for precision
        pa, pb = special.ndtr(-a), special.ndtr(-b)
        x = -special.ndtri(pa - u * (pa - pb)) if pa > pb else a
    else:
        pa, pb = special.ndtr(a), special.ndtr(b)
        x = special.ndtri(pa + u * (pb - pa)) if pb > pa else (b if b < 0 else a)
    if not math.isfinite(x):
        x = a if x < 0 else b
    return float(min(max(mean + sd * x, lo), hi))


# --------------------------------------------------------------------------------------------
# State, requests, results
# --------------------------------------------------------------------------------------------


@dataclass
class RacingState:
    """Everything a racer needs to resume after a finished iteration. Picklable plain data.

    ``results[i]`` maps instance index -> score of configuration i (higher is better);
    ``model[i]`` is elite i's sampling model: param -> probabilities (categorical) or
    ``[sd, last known value or nan]`` (numerical).
    """

    seed: int
    budget: int
    config: RacingConfig
    param_names: tuple[str, ...]
    d: int
    n_iterations: int
    min_survival: int
    rng_state: dict[str, Any]
    iteration: int = 1  # the next iteration to run (1-based)
    budget_used: int = 0
    n_instances: int = 0  # instances 0..n_instances-1 have been handed out
    configurations: list[Config] = field(default_factory=list)
    parents: list[int | None] = field(default_factory=list)
    results: list[dict[int, float]] = field(default_factory=list)
    elites: list[int] = field(default_factory=list)  # best first
    model: dict[int, dict[str, np.ndarray]] = field(default_factory=dict)
    history: list[dict[str, Any]] = field(default_factory=list)
    finished: bool = False
    stop_reason: str = ""

    def mean_score(self, cid: int) -> float:
        r = self.results[cid]
        return float(np.mean(list(r.values()))) if r else math.nan


@dataclass(frozen=True)
class EvaluationRequest:
    """Pairs to score: ``configs[i]`` on instance seed ``instances[i]`` (ids and indices for bookkeeping)."""

    configs: list[Config]
    instances: list[int]
    config_ids: list[int]
    instance_indices: list[int]

    def __len__(self) -> int:
        return len(self.configs)


@dataclass
class RacingResult:
    """The best elite, its mean score over the instances it saw, the elites and the history."""

    best: Config
    best_id: int
    best_score: float
    best_n_instances: int
    elites: list[dict[str, Any]]
    history: list[dict[str, Any]]
    budget_used: int
    stop_reason: str


@dataclass
class _RaceOutcome:
    ranked: list[int]  # positions (into the race's candidates) of the alive ones, best first
    n_alive: int
    used: int
    n_tasks: int
    stop_reason: str
    executed: list[tuple[int, int, float]]  # (position, instance index, score)
    last_instance: int


# --------------------------------------------------------------------------------------------
# The racer
# --------------------------------------------------------------------------------------------


class IteratedRacing:
    """Elitist iterated racing over ``space``, maximising scores, with ``budget`` evaluations.

    Parameters
    ----------
    space : ParameterSpace or sequence of Param
    budget : int, total number of evaluations (one configuration on one instance).
    seed : int, seeds the racer's generator and the instance stream.
    config : RacingConfig, irace's settings (defaults: irace 3.5).
    state : RacingState, to resume a racer from a state saved after a finished iteration.
    initial : configurations to race in the first iteration (irace's ``configurationsFile``).
    """

    def __init__(
        self,
        space: ParameterSpace | Sequence[Param],
        budget: int,
        seed: int,
        config: RacingConfig | None = None,
        *,
        state: RacingState | None = None,
        initial: Sequence[Mapping[str, Any]] = (),
    ):
        self.space = space
        self.budget = budget
        self.seed = seed
        self.config = config
        self.initial = initial
        self._state = state
        self._rng: np.random.Generator | None = None
        self._gen: Generator[EvaluationRequest, np.ndarray, dict[str, Any] | None] | None = None
        self._pending: EvaluationRequest | None = None
        self._ready = False

    # ---- setup and validation (on first use, as scikit-learn's fit) ----------------------

    def _setup(self) -> None:
        if self._ready:
            return
        space = self.space if isinstance(self.space, ParameterSpace) else ParameterSpace(self.space)
        cfg = (self.config if self.config is not None else RacingConfig()).validate()
        if isinstance(self.budget, bool) or not isinstance(self.budget, numbers.Integral) or self.budget < 1:
            raise DesignError(f"The 'budget' of iterated racing must be an int >= 1 evaluation. Got {self.budget!r}.")
        if isinstance(self.seed, bool) or not isinstance(self.seed, numbers.Integral):
            raise DesignError(f"The 'seed' of iterated racing must be an int. Got {self.seed!r} instead.")
        if space.d == 0:
            raise DesignError("The parameter space has no parameter to tune (every parameter is fixed).")
        self.space, self.config = space, cfg
        if self._state is None:
            self._state = self._new_state()
        else:
            self._check_state(self._state)
        self._rng = np.random.default_rng()
        self._rng.bit_generator.state = copy.deepcopy(self._state.rng_state)
        self._initial = [space.validate(c, cfg.digits) for c in self.initial]
        self._ready = True

    def _new_state(self) -> RacingState:
        cfg, space = self.config, self.space
        d = space.d
        n_iter = cfg.n_iterations or n_iterations(d)
        min_surv = cfg.min_survival or n_iterations(d)
        b1 = iteration_budget(int(self.budget), 1, n_iter)
        mu = max(cfg.mu, cfg.first_test)
        if (
            n_configurations(b1, 1, mu=mu, each_test=cfg.each_test, max_configurations=cfg.max_configurations)
            <= min_surv
        ):
            need = n_iter * (mu + cfg.each_test) * (min_surv + 1)
            raise DesignError(
                f"The 'budget' of iterated racing is too small: {self.budget} evaluations over {n_iter} "
                f"iterations cannot race more than the minimum of {min_surv} configurations on {mu + cfg.each_test} "
                f"instances in the first iteration ({d} parameters). Give a budget of at least {need}, or "
                "set a smaller min_survival or n_iterations in RacingConfig."
            )
        rng = np.random.default_rng(np.random.SeedSequence([int(self.seed) & 0xFFFFFFFF, 0x5ACE]))
        return RacingState(
            seed=int(self.seed),
            budget=int(self.budget),
            config=cfg,
            param_names=space.names,
            d=d,
            n_iterations=n_iter,
            min_survival=min_surv,
            rng_state=rng.bit_generator.state,
        )

    def _check_state(self, st: RacingState) -> None:
        if not isinstance(st, RacingState):
            raise DesignError(f"state must be a RacingState, got {type(st).__name__}.")
        if st.param_names != self.space.names:
            raise DesignError("The saved racing state belongs to another parameter space; resume with the same space.")
        for what, saved, now in (
            ("budget", st.budget, self.budget),
            ("seed", st.seed, self.seed),
            ("config", st.config, self.config),
        ):
            if saved != now:
                raise DesignError(
                    f"The saved racing state has {what} {saved!r}, this racer {now!r}. Resume with the same "
                    f"{what}, or start a new design."
                )

    # ---- public API ------------------------------------------------------------------------

    @property
    def state(self) -> RacingState:
        """The state after the last finished iteration (what to pickle to resume)."""
        self._setup()
        return self._state

    @property
    def finished(self) -> bool:
        self._setup()
        return self._state.finished

    def ask(self) -> EvaluationRequest | None:
        """The next pairs to score, or None when the design is over. Asking again re-asks the same."""
        self._setup()
        while self._pending is None:
            if self._state.finished:
                return None
            self._gen = self._iteration()
            self._advance(None)
        return self._pending

    def tell(self, scores: Any) -> dict[str, Any] | None:
        """Scores of the last request; returns the iteration's record when this finished an iteration."""
        if self._pending is None:
            raise DesignError("tell() without a pending request: call ask() first.")
        s = np.asarray(scores, dtype=float).reshape(-1)
        if s.shape != (len(self._pending),):
            raise DesignError(
                f"score_fn must return one score per pair: expected shape ({len(self._pending)},), got "
                f"{np.shape(scores)}."
            )
        if np.isnan(s).any():
            i = int(np.flatnonzero(np.isnan(s))[0])
            raise DesignError(
                f"score_fn returned NaN for configuration {self._pending.configs[i]} on instance "
                f"{self._pending.instances[i]}; scores must be numbers."
            )
        return self._advance(s)

    def step(self, score_fn: ScoreFn) -> dict[str, Any] | None:
        """Run one whole iteration; returns its record, or None when the design is over."""
        while True:
            req = self.ask()
            if req is None:
                return None
            record = self.tell(score_fn(req.configs, req.instances))
            if record is not None:
                return record

    def run(
        self,
        score_fn: ScoreFn,
        *,
        max_iterations: int | None = None,
        callback: Callable[[dict[str, Any], RacingState], None] | None = None,
    ) -> RacingResult:
        """Iterate until the budget is spent (or ``max_iterations`` more); ``callback(record, state)`` after each."""
        done = 0
        while max_iterations is None or done < max_iterations:
            record = self.step(score_fn)
            if record is None:
                break
            done += 1
            if callback is not None:
                callback(record, self._state)
        return self.result()

    def result(self) -> RacingResult:
        """The best elite so far (after at least one iteration)."""
        st = self.state
        if not st.elites:
            raise DesignError("No iteration has finished yet: there is no result.")
        best = st.elites[0]
        return RacingResult(
            best=dict(st.configurations[best]),
            best_id=best,
            best_score=st.mean_score(best),
            best_n_instances=len(st.results[best]),
            elites=self._elite_records(st.elites),
            history=list(st.history),
            budget_used=st.budget_used,
            stop_reason=st.stop_reason,
        )

    def instance_seed(self, index: int) -> int:
        return instance_seed(self.seed, index)

    # ---- driving the iteration generator ----------------------------------------------------

    def _advance(self, scores: np.ndarray | None) -> dict[str, Any] | None:
        try:
            self._pending = next(self._gen) if scores is None else self._gen.send(scores)
            return None
        except StopIteration as stop:
            self._gen, self._pending = None, None
            return stop.value

    # ---- one iteration ----------------------------------------------------------------------

    def _iteration(self) -> Generator[EvaluationRequest, np.ndarray, dict[str, Any] | None]:
        """One iteration of irace(): budget, sampling, race; commits to the state at the end only."""
        st, cfg, space = self._state, self.config, self.space
        rng = self._rng
        j = st.iteration
        remaining = st.budget - st.budget_used
        if remaining <= 0:
            return self._finish("budget exhausted")
        n_iter = max(st.n_iterations, j)  # irace keeps iterating while budget is left
        budget_j = iteration_budget(remaining, j, n_iter)
        first = not st.elites
        n_el = len(st.elites)
        mu = max(cfg.mu, cfg.first_test)
        n_conf = n_configurations(
            budget_j,
            j,
            mu=mu,
            each_test=cfg.each_test,
            n_elites=0 if first else n_el,
            n_old_instances=0 if first else st.n_instances,
            new_instances=0 if first else cfg.elitist_new_instances,
            max_configurations=cfg.max_configurations,
        )
        if n_conf <= st.min_survival:
            return self._finish(f"not enough budget to race more than the minimum ({st.min_survival}) configurations")
        if not first and n_conf <= n_el:
            return self._finish("not enough budget to race newly sampled configurations")
        if (n_conf - n_el) * mu + n_el * min(cfg.elitist_new_instances, mu) > budget_j:
            return self._finish("not enough budget to race all configurations up to the first test")

        # ---- sampling ----
        raced = {space.key(c) for c in st.configurations}  # never evaluate a configuration twice
        soft_restart = False
        model = st.model
        if first:
            new, parents = self._sample_first(n_conf, set(raced), rng)
        else:
            n_new = n_conf - n_el
            model = self._update_model(st.model, j, n_iter, n_new)
            new, parents = self._sample_model(model, n_new, set(raced), rng)
            if cfg.soft_restart and new:
                similar = self._similar(st.elites, new, parents)
                if similar:
                    soft_restart = True
                    self._restart(model, similar, n_new)
                    new, parents = self._sample_model(model, n_new, set(raced), rng)
        cand_configs = [st.configurations[e] for e in st.elites] + new
        if len(cand_configs) <= st.min_survival:
            return self._finish("sampling found no configuration that was not raced already")

        # ---- race ----
        base_id = len(st.configurations)
        cand_ids = list(st.elites) + [base_id + i for i in range(len(new))]
        out = yield from self._race(cand_configs, cand_ids, n_el, budget_j, 0 if first else cfg.elitist_new_instances)
        if out.used == 0:  # cannot happen with irace's budget checks above; never loop without progress
            return self._finish("no evaluation fits in the remaining budget")

        # ---- commit (the only place the state changes) ----
        st.configurations.extend(new)
        st.parents.extend(parents)
        st.results.extend({} for _ in new)
        for pos, inst, score in out.executed:
            st.results[cand_ids[pos]][inst] = score
        st.budget_used += out.used
        st.n_instances = max(st.n_instances, out.last_instance + 1)
        st.elites = [cand_ids[p] for p in out.ranked[: min(out.n_alive, st.min_survival)]]
        st.model = self._initial_model(st.elites) if first else model
        st.n_iterations = n_iter
        st.iteration = j + 1
        st.rng_state = copy.deepcopy(rng.bit_generator.state)
        best = st.elites[0]
        record = {
            "iteration": j,
            "n_iterations": n_iter,
            "budget_iteration": budget_j,
            "evaluations": out.used,
            "budget_used": st.budget_used,
            "budget": st.budget,
            "n_planned": n_conf,  # N_j of irace's formula
            "n_configurations": len(cand_ids),  # raced: N_j less the draws that repeated raced ones
            "n_new": len(new),
            "n_alive": out.n_alive,
            "instances_raced": out.n_tasks,
            "n_instances": st.n_instances,
            "soft_restart": soft_restart,
            "race_stop": out.stop_reason,
            "best_id": best,
            "best_score": st.mean_score(best),
            "best_config": dict(st.configurations[best]),
            "elites": self._elite_records(st.elites),
        }
        st.history.append(record)
        return record

    def _finish(self, reason: str) -> None:
        self._state.finished = True
        self._state.stop_reason = reason
        return None

    def _elite_records(self, ids: Sequence[int]) -> list[dict[str, Any]]:
        st = self._state
        return [
            {
                "id": int(e),
                "mean_score": st.mean_score(e),
                "n_instances": len(st.results[e]),
                "config": dict(st.configurations[e]),
            }
            for e in ids
        ]

    # ---- the race (irace's race(), elitist) ---------------------------------------------------

    def _race(
        self, configs: list[Config], ids: list[int], n_elites: int, max_exp: int, new_instances: int
    ) -> Generator[EvaluationRequest, np.ndarray, _RaceOutcome]:
        st, cfg, rng = self._state, self.config, self._rng
        k = len(configs)
        first_test, each_test = cfg.first_test, cfg.each_test
        # Instance order: new ones, the old ones shuffled, then more new ones (first race: 0, 1, 2, ...).
        if n_elites:
            prefix = list(range(st.n_instances, st.n_instances + new_instances))
            prefix += [int(i) for i in rng.permutation(st.n_instances)]
            future = st.n_instances + new_instances
        else:
            prefix, future = [], st.n_instances

        def instance(t: int) -> int:  # t is 1-based
            return prefix[t - 1] if t <= len(prefix) else future + t - 1 - len(prefix)

        # Results (rows: tasks in race order; cols: candidates), costs = -scores; elites' old results kept.
        elite_safe = len(prefix) if n_elites else 0
        R = np.full((max(elite_safe, first_test), k), np.nan)
        for pos in range(n_elites):
            res = st.results[ids[pos]]
            for row in range(new_instances, elite_safe):
                if prefix[row] in res:
                    R[row, pos] = -res[prefix[row]]
        # is_elite[c]: old results of c still ahead in this race; protected from elimination while > 0.
        is_elite = np.sum(~np.isnan(R[:elite_safe]), axis=0).astype(int)
        alive = np.ones(k, dtype=bool)
        no_elim, used, t = 0, 0, 1
        stop: str | None = None
        executed: list[tuple[int, int, float]] = []
        last_instance = st.n_instances - 1
        n_tasks = 0

        while stop is None:
            # Plan the tasks up to the next test: no elimination happens between them, so the
            # evaluations are known in advance and go to score_fn in one call.
            block: list[tuple[int, np.ndarray]] = []
            test_due = False
            while True:
                if t > R.shape[0]:
                    R = np.vstack([R, np.full((max(8, R.shape[0]), k), np.nan)])
                which_alive = np.flatnonzero(alive)
                which_exe = which_alive
                if np.any(is_elite > 0):
                    which_exe = np.flatnonzero(alive & np.isnan(R[t - 1]))
                    if len(which_exe) == 0:  # only elites alive, and they know this instance: skip it
                        is_elite[is_elite > 0] -= 1
                        n_tasks = t
                        t += 1
                        continue
                if t > first_test:
                    if len(which_alive) <= st.min_survival:
                        stop = f"{len(which_alive)} alive <= min_survival ({st.min_survival})"
                        break
                    if (t - 1) % each_test == 0 and used + len(which_exe) * each_test > max_exp:
                        stop = "the iteration's budget cannot pay the next test"
                        break
                if len(which_alive) < 2:
                    stop = "fewer than 2 alive"
                    break
                if cfg.elitist_limit and no_elim >= cfg.elitist_limit:
                    stop = f"{no_elim} tests without elimination (elitist_limit)"
                    break
                if used + len(which_exe) > max_exp:  # guard: never spend more than the iteration's budget
                    stop = "the iteration's budget is spent"
                    break
                block.append((t, which_exe))
                executed_elites = which_exe[is_elite[which_exe] > 0]
                passing = is_elite > 0  # elites whose old result for this instance is now behind them
                passing[executed_elites] = False
                is_elite[passing] -= 1
                used += len(which_exe)
                if t >= first_test and t % each_test == 0:
                    test_due = True
                    break
                t += 1
            if not block:
                break
            req_pos = [(row, int(p)) for row, exe in block for p in exe]
            request = EvaluationRequest(
                configs=[configs[p] for _, p in req_pos],
                instances=[self.instance_seed(instance(row)) for row, _ in req_pos],
                config_ids=[ids[p] for _, p in req_pos],
                instance_indices=[instance(row) for row, _ in req_pos],
            )
            scores = yield request
            for (row, p), s in zip(req_pos, scores, strict=True):
                R[row - 1, p] = -float(s)
                executed.append((p, instance(row), float(s)))
                last_instance = max(last_instance, instance(row))
            n_tasks = max(n_tasks, block[-1][0])
            if not test_due:
                break  # the planning stopped the race
            # ---- elimination test after task t ----
            which_alive = np.flatnonzero(alive)
            res = friedman_test(R[:t, which_alive], cfg.confidence)
            new_alive = np.zeros(k, dtype=bool)
            new_alive[which_alive[res.keep]] = True
            if n_elites and np.any(is_elite > 0):
                new_alive |= is_elite > 0
            if not np.any(is_elite > 0) and t > first_test and t % each_test == 0:
                no_elim = no_elim + 1 if new_alive.sum() == len(which_alive) else 0
            alive = new_alive
            t += 1

        if stop is None:
            stop = "all planned instances evaluated"
        alive_idx = np.flatnonzero(alive)
        ranks = overall_ranks(R[:, alive_idx])
        ranked = [int(alive_idx[i]) for i in np.argsort(ranks, kind="stable")]
        return _RaceOutcome(
            ranked=ranked,
            n_alive=len(alive_idx),
            used=used,
            n_tasks=n_tasks,
            stop_reason=stop,
            executed=executed,
            last_instance=last_instance,
        )

    # ---- sampling ------------------------------------------------------------------------------

    def _fresh(
        self, draw: Callable[[], tuple[Config, int | None]], n: int, known: set
    ) -> tuple[list[Config], list[int | None]]:
        """n configurations never generated before (each retried up to max_resamples, then dropped)."""
        out: list[Config] = []
        parents: list[int | None] = []
        for _ in range(n):
            for _ in range(self.config.max_resamples):
                c, parent = draw()
                key = self.space.key(c)
                if key not in known:
                    known.add(key)
                    out.append(c)
                    parents.append(parent)
                    break
        return out, parents

    def _sample_first(self, n: int, known: set, rng: np.random.Generator) -> tuple[list[Config], list[int | None]]:
        initial = []
        for c in self._initial[:n]:
            key = self.space.key(c)
            if key not in known:
                known.add(key)
                initial.append(dict(c))
        new, parents = self._fresh(
            lambda: (self.space.sample_uniform(rng, self.config.digits), None), n - len(initial), known
        )
        return initial + new, [None] * len(initial) + parents

    def _sample_model(
        self, model: dict[int, dict[str, np.ndarray]], n: int, known: set, rng: np.random.Generator
    ) -> tuple[list[Config], list[int | None]]:
        st = self._state
        elites = st.elites
        ne = len(elites)
        weights = np.arange(ne, 0, -1, dtype=float) / (ne * (ne + 1) / 2)
        digits = self.config.digits

        def draw() -> tuple[Config, int | None]:
            parent = elites[int(rng.choice(ne, p=weights))]
            pconf = st.configurations[parent]
            pmodel = model[parent]
            c: Config = {}
            for p in self.space.params:
                if not p.active(c):
                    c[p.name] = None
                elif p.fixed:
                    c[p.name] = p.values[0] if p.kind == "categorical" else _as_value(p, p.low, digits)
                elif p.kind == "categorical":
                    c[p.name] = p.values[int(rng.choice(len(p.values), p=pmodel[p.name]))]
                else:
                    sd, last = pmodel[p.name]
                    mean = pconf[p.name] if pconf[p.name] is not None else (None if np.isnan(last) else last)
                    lo, hi = p.bounds(c)
                    if mean is None:  # the parent never had this parameter: sample uniformly
                        if p.kind == "integer":
                            c[p.name] = int(min(hi, math.floor(rng.uniform(lo, hi + 1))))
                        else:
                            c[p.name] = _as_value(p, rng.uniform(lo, hi), digits)
                    elif p.kind == "integer":
                        m = min(max(float(mean), lo), hi) + 0.5  # centre of [v, v + 1), see irace's sample.norm
                        c[p.name] = int(min(hi, math.floor(_truncnorm(rng, m, float(sd), lo, hi + 1))))
                    else:
                        m = min(max(float(mean), lo), hi)
                        c[p.name] = _as_value(p, _truncnorm(rng, m, float(sd), lo, hi), digits)
            return c, parent

        return self._fresh(draw, n, known)

    # ---- models (irace's model.R) ---------------------------------------------------------------

    def _initial_model(self, elites: Sequence[int]) -> dict[int, dict[str, np.ndarray]]:
        st = self._state
        model: dict[int, dict[str, np.ndarray]] = {}
        for e in elites:
            m: dict[str, np.ndarray] = {}
            for p in self.space.tuned:
                if p.kind == "categorical":
                    m[p.name] = np.full(len(p.values), 1.0 / len(p.values))
                else:
                    v = st.configurations[e][p.name]
                    m[p.name] = np.array([p.span / 2.0, np.nan if v is None else float(v)])
            model[e] = m
        return model

    def _update_model(
        self, old: dict[int, dict[str, np.ndarray]], j: int, n_iter: int, n_new: int
    ) -> dict[int, dict[str, np.ndarray]]:
        st = self._state
        d = st.d
        shift = (j - 1) / n_iter
        cap = 0.2 ** (1.0 / d)
        shrink = (1.0 / n_new) ** (1.0 / d)
        new: dict[int, dict[str, np.ndarray]] = {}
        for e in st.elites:
            conf = st.configurations[e]
            own = old.get(e)
            src = own if own is not None else old[st.parents[e]]  # new elites inherit their parent's model
            m: dict[str, np.ndarray] = {}
            for p in self.space.tuned:
                vec = src[p.name].copy()
                value = conf[p.name]
                if p.kind == "categorical":
                    if value is not None:
                        vec *= 1.0 - shift
                        vec[p.values.index(value)] += shift
                        vec /= vec.sum()
                        vec = np.minimum(vec, cap)  # elitist irace: keep every value possible
                        vec /= vec.sum()
                else:
                    if own is None and value is not None:
                        vec[1] = float(value)
                    vec[0] *= shrink
                m[p.name] = vec
            new[e] = m
        return new

    def _similar(self, elites: Sequence[int], new: Sequence[Config], parents: Sequence[int | None]) -> set[int]:
        """Model owners (elites) of race configurations that repeat another one (irace's similarConfigurations)."""
        st, space = self._state, self.space
        thr = self.config.soft_restart_threshold
        thr = 10.0 ** (-self.config.digits) if thr is None else thr
        confs = [st.configurations[e] for e in elites] + list(new)
        owners = list(elites) + list(parents)
        cat = [p for p in space.tuned if p.kind == "categorical"]
        num = [p for p in space.tuned if p.kind != "categorical"]
        groups: dict[tuple, list[int]] = {}
        for i, c in enumerate(confs):
            groups.setdefault(tuple(c[p.name] for p in cat), []).append(i)
        similar: set[int] = set()
        for members in groups.values():
            for a_i, a in enumerate(members):
                for b in members[a_i + 1 :]:
                    if all(_close(confs[a][p.name], confs[b][p.name], p.span, thr) for p in num):
                        similar.update((owners[a], owners[b]))
        return similar

    def _restart(self, model: dict[int, dict[str, np.ndarray]], owners: set[int], n_new: int) -> None:
        d = self._state.d
        for e in owners:
            for p in self.space.tuned:
                vec = model[e][p.name]
                if p.kind == "categorical":
                    vec = 0.9 * vec + 0.1 * vec.max()
                    model[e][p.name] = vec / vec.sum()
                else:
                    vec = vec.copy()
                    vec[0] = min(vec[0] * n_new ** (2.0 / d), p.span / 2.0 * (1.0 / n_new) ** (1.0 / d))
                    model[e][p.name] = vec


def _close(x: Any, y: Any, span: float, threshold: float) -> bool:
    if x is None and y is None:
        return True
    if x is None or y is None:
        return False
    return abs(float(x) - float(y)) / span <= threshold if span > 0 else x == y


__all__ = [
    "AllOf",
    "EvaluationRequest",
    "IteratedRacing",
    "Param",
    "ParameterSpace",
    "RacingConfig",
    "RacingResult",
    "RacingState",
    "TestResult",
    "When",
    "categorical",
    "friedman_test",
    "instance_seed",
    "integer",
    "iteration_budget",
    "n_configurations",
    "n_iterations",
    "overall_ranks",
    "real",
]
