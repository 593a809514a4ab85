"""EvoStick (SPEC §4): neuro-evolution of the 25-input, 2-output network of ``designers.network``.

The loop, one generation at a time::

    population (100, 50) --ask--> 100 x 10 (network, seed) pairs --evaluator--> 1000 scores
               ^                                                                   |
               +--- breed: 20 elites kept, 80 mutated copies of elites <--tell-----+  fitness = mean over seeds

``design(...)`` runs that loop for ``budget // (population * seeds_per_generation)`` generations
(10,000 runs = 10 generations). ``EvoStick`` is the same loop as ask/tell, for callers that own the loop.

Readings of SPEC §4 chosen here (also in ``EvoStickConfig``):

- Fitness of an individual is its mean score over the generation's seeds; each generation draws new
  seeds (distinct, in [0, 2**31)) and every individual, elites included, is re-evaluated on them.
- Ranking: by fitness, descending; ties keep population order (stable sort), and the new population is
  the 20 elites in rank order followed by the 80 children.
- Parents: drawn uniformly with replacement among the 20 elites, one per child.
- Mutation of a child: with probability 1/2 a *normal* mutation adds U(-1, 1) to every weight; otherwise
  a *severe* one replaces each weight, independently with probability 1/5 ("about a fifth"), by a fresh
  U(-1, 1) value and leaves the others unchanged. Then every weight is clipped to [-5, 5].
- The result is the individual with the best mean score in the last evaluated generation, and its score
  is that mean (over the generation's 10 seeds, so it is optimistic: re-evaluate it on fresh seeds for an
  unbiased estimate).

All randomness comes from one ``numpy.random.Generator`` seeded by the design seed, consumed in a fixed
order (initial population; then per generation: breeding when there is a previous generation, then
that generation's seeds). A design saved after each generation therefore resumes to exactly the result
of an uninterrupted run, and a resumed design may be given a larger budget to continue it.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from tqdm.auto import tqdm

from designers.base import DesignResult, Objective
from designers.network import N_WEIGHTS, WEIGHT_BOUND, Network
from designers.store import open_design
from swarm_envs.errors import DesignError

logger = logging.getLogger(__name__)

SEED_RANGE = 2**31  # seeds of runs are drawn in [0, 2**31)
# What must match for resume=True to continue a design (the budget may grow).
_SAME_DESIGN = ("designer", "mission", "objective", "seed", "config")


class PairEvaluator(Protocol):
    """What EvoStick needs of an evaluator: the score of ``specs[i]`` run once on ``seeds[i]``."""

    def evaluate(self, specs: Sequence[Network], seeds: Sequence[int], objective: Objective) -> np.ndarray: ...


@dataclass
class EvoStickConfig:
    """The parameters of the evolution; defaults are SPEC §4's."""

    population: int = 100
    """Individuals per generation."""
    seeds_per_generation: int = 10
    """Runs per individual and generation; all individuals of a generation share these seeds."""
    elites: int = 20
    """Best individuals kept unchanged into the next generation; they are also the only parents."""
    perturbation: float = 1.0
    """Half-width a of the uniform draws U(-a, a): the normal mutation's step, the severe mutation's
    replacement values and the initial weights."""
    severe_probability: float = 0.5
    """Probability that a child gets the severe mutation instead of the normal one."""
    severe_fraction: float = 0.2
    """In a severe mutation, the probability that each weight is replaced (so about this fraction is)."""

    @property
    def runs_per_generation(self) -> int:
        return self.population * self.seeds_per_generation

    def validate(self) -> None:
        """Raise DesignError naming the first parameter out of its range."""
        for f in fields(self):
            value = getattr(self, f.name)
            check, allowed = _CONSTRAINTS[f.name]
            if not check(value, self):
                raise DesignError(
                    f"The {f.name!r} parameter of EvoStickConfig must be {allowed}. Got {value!r} instead."
                )


def _is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def _is_real(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool) and np.isfinite(v)


# One declarative table of constraints: name -> (check(value, config), what is allowed).
_CONSTRAINTS: dict[str, tuple[Callable[[Any, EvoStickConfig], bool], str]] = {
    "population": (lambda v, c: _is_int(v) and v >= 2, "an int >= 2"),
    "seeds_per_generation": (lambda v, c: _is_int(v) and v >= 1, "an int >= 1"),
    "elites": (
        lambda v, c: _is_int(v) and 1 <= v < (c.population if _is_int(c.population) else 2),
        "an int in [1, population - 1]",
    ),
    "perturbation": (lambda v, c: _is_real(v) and 0 < v <= WEIGHT_BOUND, f"a float in (0, {WEIGHT_BOUND:g}]"),
    "severe_probability": (lambda v, c: _is_real(v) and 0 <= v <= 1, "a float in [0, 1]"),
    "severe_fraction": (lambda v, c: _is_real(v) and 0 <= v <= 1, "a float in [0, 1]"),
}


# --------------------------------------------------------------------------------------------
# Variation: the two rules of SPEC §4, as functions of arrays (testable on their own)
# --------------------------------------------------------------------------------------------


def mutate(weights: np.ndarray, rng: np.random.Generator, config: EvoStickConfig) -> np.ndarray:
    """Mutated copies (k, 50) of parents' weights (k, 50), clipped to [-5, 5]."""
    a = config.perturbation
    u = rng.uniform(-a, a, weights.shape)  # the step of a normal mutation, or a severe one's new value
    severe = rng.random(weights.shape[0]) < config.severe_probability
    replaced = rng.random(weights.shape) < config.severe_fraction
    mutated = np.where(severe[:, None], np.where(replaced, u, weights), weights + u)
    return np.clip(mutated, -WEIGHT_BOUND, WEIGHT_BOUND)


def breed(
    population: np.ndarray, fitness: np.ndarray, rng: np.random.Generator, config: EvoStickConfig
) -> tuple[np.ndarray, np.ndarray]:
    """The next population (P, 50) and, for each of its rows, the index of its origin in ``population``.

    Rows 0..elites-1 are the elites, unchanged, best first; the others are mutated copies of parents
    drawn uniformly among the elites.
    """
    ranking = np.argsort(-fitness, kind="stable")  # stable: ties keep population order
    elite_index = ranking[: config.elites]
    parent_index = elite_index[rng.integers(0, config.elites, config.population - config.elites)]
    children = mutate(population[parent_index], rng, config)
    return (
        np.concatenate([population[elite_index], children]),
        np.concatenate([elite_index, parent_index]),
    )


# --------------------------------------------------------------------------------------------
# The evolution as ask/tell
# --------------------------------------------------------------------------------------------


class EvoStick:
    """The evolution, one generation per ``ask`` / ``tell`` pair; its whole state is ``state_dict()``.

    ``ask()`` returns the (network, seed) pairs of the next generation (individual i on seed j at
    position ``i * seeds_per_generation + j``); ``tell(scores)`` takes their scores in the same order and
    returns the generation's history record. Attributes ending in ``_`` are learned state.
    """

    def __init__(self, config: EvoStickConfig | None = None, seed: int = 0) -> None:
        self.config = config if config is not None else EvoStickConfig()
        self.config.validate()
        self.rng = np.random.default_rng(seed)
        a = self.config.perturbation
        self.population_ = self.rng.uniform(-a, a, (self.config.population, N_WEIGHTS))
        self.fitness_: np.ndarray | None = None  # mean scores of population_, once evaluated
        self.generation_ = 0  # generations evaluated so far
        self.best_: tuple[Network, float] | None = None  # best of the last evaluated generation
        self.history_: list[dict[str, Any]] = []  # one record per evaluated generation
        self._seeds: list[int] | None = None  # seeds asked for and not yet told

    def ask(self) -> tuple[list[Network], list[int]]:
        """The pairs to evaluate now; asking again before ``tell`` returns the same pairs."""
        if self._seeds is None:
            if self.fitness_ is not None:
                self.population_, _ = breed(self.population_, self.fitness_, self.rng, self.config)
                self.fitness_ = None
            seeds = self.rng.choice(SEED_RANGE, size=self.config.seeds_per_generation, replace=False)
            self._seeds = [int(s) for s in seeds]
        networks = [Network.from_array(w) for w in self.population_]
        s = self.config.seeds_per_generation
        return [n for n in networks for _ in range(s)], self._seeds * len(networks)

    def tell(self, scores: np.ndarray | Sequence[float]) -> dict[str, Any]:
        """Record the scores of the pairs of ``ask()``; returns this generation's history record."""
        if self._seeds is None:
            raise DesignError("EvoStick.tell was called without a pending ask(); call ask() first.")
        c = self.config
        scores = np.asarray(scores, dtype=float)
        if scores.shape != (c.runs_per_generation,):
            raise DesignError(
                f"The evaluator must return one score per (network, seed) pair, shape "
                f"({c.runs_per_generation},); got shape {scores.shape}."
            )
        if np.isnan(scores).any():
            raise DesignError("The evaluator returned NaN scores; an objective must give a number for every run.")
        self.fitness_ = scores.reshape(c.population, c.seeds_per_generation).mean(axis=1)
        best = int(np.argmax(self.fitness_))
        self.best_ = (Network.from_array(self.population_[best]), float(self.fitness_[best]))
        record = {
            "generation": self.generation_,
            "runs": (self.generation_ + 1) * c.runs_per_generation,
            "best_score": float(self.fitness_[best]),
            "mean_score": float(self.fitness_.mean()),
            "best_weights": list(self.best_[0].weights),
            "seeds": self._seeds,
        }
        self.history_.append(record)
        self.generation_ += 1
        self._seeds = None
        return record

    def state_dict(self) -> dict[str, Any]:
        """Everything needed to continue exactly, as JSON-ready data."""
        return {
            "generation": self.generation_,
            "population": self.population_.tolist(),
            "fitness": None if self.fitness_ is None else self.fitness_.tolist(),
            "pending_seeds": self._seeds,
            "rng": self.rng.bit_generator.state,
            "best": None if self.best_ is None else {"weights": list(self.best_[0].weights), "score": self.best_[1]},
            "history": [dict(r) for r in self.history_],
        }

    @classmethod
    def from_state(cls, state: dict[str, Any], config: EvoStickConfig | None = None) -> EvoStick:
        """The evolution as ``state_dict()`` saved it."""
        evo = cls(config)
        try:
            evo.rng.bit_generator.state = state["rng"]
            evo.population_ = np.asarray(state["population"], dtype=float)
            evo.fitness_ = None if state["fitness"] is None else np.asarray(state["fitness"], dtype=float)
            evo.generation_ = int(state["generation"])
            evo._seeds = None if state["pending_seeds"] is None else [int(s) for s in state["pending_seeds"]]
            best = state["best"]
            evo.best_ = None if best is None else (Network(tuple(best["weights"])), float(best["score"]))
            evo.history_ = [dict(r) for r in state["history"]]
        except (KeyError, TypeError, ValueError) as e:
            raise DesignError(
                f"The saved EvoStick state is incomplete or corrupt ({e!r}); start a new design."
            ) from None
        if evo.population_.shape != (evo.config.population, N_WEIGHTS):
            raise DesignError(
                f"The saved EvoStick population has shape {evo.population_.shape}, but the config asks for "
                f"({evo.config.population}, {N_WEIGHTS}); resume with the config the design was started with."
            )
        return evo


# --------------------------------------------------------------------------------------------
# design(): the loop, with storage, resumption and progress
# --------------------------------------------------------------------------------------------


def design(
    mission: Any,
    objective: Objective,
    budget: int,
    seed: int,
    evaluator: PairEvaluator,
    *,
    out_dir: str | Path | None = None,
    resume: bool = False,
    progress: bool = True,
    config: EvoStickConfig | None = None,
) -> DesignResult:
    """Evolve a network for ``objective`` with ``budget`` simulation runs; see the module docs.

    ``evaluator.evaluate(specs, seeds, objective)`` scores each generation's 1000 pairs in one call
    (it is bound to ``mission``; the mission here only names the design in its metadata). With
    ``out_dir``, each generation's record is appended to the design store and the state saved, and
    ``resume=True`` continues from the last finished generation (same seed and config required; the
    budget may grow). Returns the best individual of the last generation, its mean score, and the history.
    """
    config = config if config is not None else EvoStickConfig()
    config.validate()
    if not _is_int(budget) or budget < config.runs_per_generation:
        raise DesignError(
            f"The 'budget' of EvoStick must be an int >= {config.runs_per_generation} simulation runs "
            f"(one generation: population {config.population} x {config.seeds_per_generation} seeds). "
            f"Got {budget!r} instead."
        )
    if not _is_int(seed):
        raise DesignError(f"The 'seed' of EvoStick must be an int. Got {seed!r} instead.")
    generations = budget // config.runs_per_generation
    meta = {
        "designer": "evostick",
        "mission": str(getattr(mission, "name", mission)),
        "objective": str(getattr(objective, "name", type(objective).__name__)),
        "budget": int(budget),
        "seed": int(seed),
        "config": asdict(config),
    }

    evo: EvoStick | None = None
    store, state = open_design(out_dir, meta, resume=resume, keys=_SAME_DESIGN)
    if store is not None:
        if state is not None:
            evo = EvoStick.from_state(state, config)
            if evo.generation_ > generations:
                raise DesignError(
                    f"{out_dir} already holds {evo.generation_} generations, more than the {generations} that "
                    f"budget={budget} allows. Resume with budget >= {evo.generation_ * config.runs_per_generation}."
                )
            # The state is saved before the record is appended, and a crash may lose or tear the last
            # line: the state's own history is the reference, and the store's is rewritten from it.
            store.reset_history(evo.history_)
        store.write_meta(meta)
    if evo is None:
        evo = EvoStick(config, seed)

    with tqdm(total=generations, initial=evo.generation_, desc="EvoStick", unit="gen", disable=not progress) as bar:
        while evo.generation_ < generations:
            specs, seeds = evo.ask()
            record = evo.tell(evaluator.evaluate(specs, seeds, objective))
            if store is not None:
                store.save_state(evo.state_dict())
                store.append_history(record)
            best_so_far = max(r["best_score"] for r in evo.history_)
            bar.update(1)
            bar.set_postfix(best=f"{record['best_score']:.4g}", mean=f"{record['mean_score']:.4g}")
            logger.info(
                "Generation %d finished (%d runs): best %.6g, mean %.6g. Best so far %.6g.",
                record["generation"],
                record["runs"],
                record["best_score"],
                record["mean_score"],
                best_so_far,
            )

    assert evo.best_ is not None  # at least one generation has been evaluated (budget checked above)
    controller, score = evo.best_
    if store is not None:
        store.write_result(
            controller, {"score": score, "objective": meta["objective"], "generation": evo.generation_ - 1}
        )
    return DesignResult(controller=controller, score=score, history=list(evo.history_))
