"""Chocolate (SPEC §3): iterated racing over the PFSM grammar of AutoMoDe.

The search space is the conditional parameter space of AutoMoDe-Chocolate's irace parameter file
(d = 101 parameters that are not fixed, hence irace's I = floor(2 + log2 101) = 8 iterations and
races that stop at 8 survivors)::

    name        type         range        present when             AutoMoDe option
    NumStates   integer      1..4         always                   --nstates
    S{K}        categorical  0..5         NumStates > K            --sK      behaviour of state K
    RWM{K}      integer      1..100       S{K} == 0 (exploration)  --rwmK    tau
    ATT{K}      real         [1, 5]       S{K} == 4 (attraction)   --attK    alpha
    REP{K}      real         [1, 5]       S{K} == 5 (repulsion)    --repK    alpha
    NumConn{K}  integer      1..4         NumStates > max(K, 1)    --nK      transitions of state K
    N{K}x{J}    integer      0..NumStates-2  NumConn{K} > J        --nKxJ    target, relative
    C{K}x{J}    categorical  0..5         NumConn{K} > J           --cKxJ    condition
    P{K}x{J}    real         [0, 1]       C{K}x{J} in {0,1,2,5}    --pKxJ    beta
    B{K}x{J}    integer      0..10        C{K}x{J} in {3,4}        --pKxJ    xi
    W{K}x{J}    real         [0, 20]      C{K}x{J} in {3,4}        --wKxJ    eta

(K = 0..3, J = 0..3; reals to 2 decimals.) The target N{K}x{J} is an index among the states other
than K in increasing order, as in AutoMoDe's text form; its upper bound depends on NumStates
(irace's dependent domain), so every configuration is a valid PFSM. ``config_to_pfsm`` and
``pfsm_to_config`` convert between a configuration and a :class:`~designers.automode.PFSM`.

An instance is a seed of the mission; the score of a configuration on an instance is the
objective of one simulation run, obtained from ``evaluator.evaluate(specs, seeds, objective)``:
one call per race step, with every alive candidate on the next seed.
"""

from __future__ import annotations

import logging
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from tqdm.auto import tqdm

from designers.automode import (
    ATTRACTION_B,
    EXPLORATION,
    INVERTED_NEIGHBOR_COUNT,
    MAX_STATES,
    MAX_TRANSITIONS,
    NEIGHBOR_COUNT,
    PFSM,
    REPULSION,
    State,
    Transition,
)
from designers.base import DesignResult, Objective
from designers.racing import (
    IteratedRacing,
    ParameterSpace,
    RacingConfig,
    RacingState,
    When,
    categorical,
    integer,
    real,
)
from designers.store import open_design
from swarm_envs.errors import ControllerError, DesignError

logger = logging.getLogger(__name__)

N_BEHAVIOURS = 6
N_CONDITIONS = 6
_XI_CONDITIONS = (NEIGHBOR_COUNT, INVERTED_NEIGHBOR_COUNT)  # take xi (integer) and eta
_BETA_CONDITIONS = tuple(c for c in range(N_CONDITIONS) if c not in _XI_CONDITIONS)


class PairEvaluator(Protocol):
    """What Chocolate needs of an evaluator (``designers.evaluator.Evaluator`` is one)."""

    def evaluate(self, specs: Sequence[PFSM], seeds: Sequence[int], objective: Objective) -> np.ndarray: ...


# --------------------------------------------------------------------------------------------
# The grammar as a conditional parameter space, and the mapping to PFSMs
# --------------------------------------------------------------------------------------------


def pfsm_space() -> ParameterSpace:
    """AutoMoDe-Chocolate's parameter space (see the module docs), in sampling order."""
    params = [integer("NumStates", 1, MAX_STATES)]
    for k in range(MAX_STATES):
        s = f"S{k}"
        params += [
            categorical(s, range(N_BEHAVIOURS), when=When("NumStates", ">", k)),
            integer(f"RWM{k}", 1, 100, when=When(s, "==", EXPLORATION)),
            real(f"ATT{k}", 1, 5, when=When(s, "==", ATTRACTION_B)),
            real(f"REP{k}", 1, 5, when=When(s, "==", REPULSION)),
            integer(f"NumConn{k}", 1, MAX_TRANSITIONS, when=When("NumStates", ">", max(k, 1))),
        ]
        for j in range(MAX_TRANSITIONS):
            t = f"{k}x{j}"
            present = When(f"NumConn{k}", ">", j)
            params += [
                integer(f"N{t}", 0, MAX_STATES - 2, when=present, high_ref=("NumStates", -2)),
                categorical(f"C{t}", range(N_CONDITIONS), when=present),
                real(f"P{t}", 0, 1, when=When(f"C{t}", "in", _BETA_CONDITIONS)),
                integer(f"B{t}", 0, 10, when=When(f"C{t}", "in", _XI_CONDITIONS)),
                real(f"W{t}", 0, 20, when=When(f"C{t}", "in", _XI_CONDITIONS)),
            ]
    return ParameterSpace(params)


def config_to_pfsm(config: Mapping[str, Any]) -> PFSM:
    """The PFSM a configuration of :func:`pfsm_space` describes (relative targets made absolute)."""
    n = int(config["NumStates"])
    states = []
    for k in range(n):
        b = int(config[f"S{k}"])
        param = {
            EXPLORATION: config.get(f"RWM{k}"),
            ATTRACTION_B: config.get(f"ATT{k}"),
            REPULSION: config.get(f"REP{k}"),
        }.get(b)
        transitions = []
        for j in range(int(config.get(f"NumConn{k}") or 0) if n > 1 else 0):
            t = f"{k}x{j}"
            rel = int(config[f"N{t}"])
            c = int(config[f"C{t}"])
            if c in _XI_CONDITIONS:
                transitions.append(Transition(_absolute(rel, k), c, float(config[f"B{t}"]), float(config[f"W{t}"])))
            else:
                transitions.append(Transition(_absolute(rel, k), c, float(config[f"P{t}"])))
        states.append(State(b, None if param is None else float(param), tuple(transitions)))
    return PFSM(tuple(states))


def pfsm_to_config(pfsm: PFSM) -> dict[str, Any]:
    """The configuration of :func:`pfsm_space` describing ``pfsm`` (e.g. to seed a race with it).

    Raises ControllerError for a PFSM outside Chocolate's space: with several states, each state
    needs 1 to 4 transitions (AutoMoDe's NumConnections range).
    """
    space = pfsm_space()
    c: dict[str, Any] = {name: None for name in space.names}
    n = len(pfsm.states)
    c["NumStates"] = n
    for k, s in enumerate(pfsm.states):
        c[f"S{k}"] = s.behaviour
        if s.behaviour == EXPLORATION:
            c[f"RWM{k}"] = int(round(s.param))
        elif s.behaviour == ATTRACTION_B:
            c[f"ATT{k}"] = round(float(s.param), 2)
        elif s.behaviour == REPULSION:
            c[f"REP{k}"] = round(float(s.param), 2)
        if n > 1:
            if not s.transitions:
                raise ControllerError(
                    f"State {k} has no transition; Chocolate's space gives every state of a multi-state PFSM "
                    f"1 to {MAX_TRANSITIONS} transitions (AutoMoDe's --n{k} range). Add a transition to state {k}."
                )
            c[f"NumConn{k}"] = len(s.transitions)
        for j, tr in enumerate(s.transitions):
            t = f"{k}x{j}"
            c[f"N{t}"] = tr.target if tr.target < k else tr.target - 1
            c[f"C{t}"] = tr.condition
            if tr.condition in _XI_CONDITIONS:
                c[f"B{t}"] = int(round(tr.param))
                c[f"W{t}"] = round(float(tr.eta), 2)
            else:
                c[f"P{t}"] = round(float(tr.param), 2)
    return space.validate(c, digits=2)


def _absolute(relative: int, k: int) -> int:
    # The encoding indexes the states other than k in increasing order.
    return relative if relative < k else relative + 1


# --------------------------------------------------------------------------------------------
# design()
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
    config: RacingConfig | None = None,
    initial: Sequence[PFSM] = (),
) -> DesignResult:
    """Design a PFSM for ``objective`` by iterated racing with ``budget`` simulation runs.

    ``evaluator.evaluate(specs, seeds, objective)`` is bound to ``mission`` (here the mission only
    names the design in its metadata). With ``out_dir`` the state is saved and a history record
    appended after every iteration; ``resume=True`` continues from the last finished iteration
    (same mission, objective, budget, seed and config) and ends exactly as an uninterrupted design.
    ``initial`` PFSMs join the first race (irace's configurations file). Returns the best elite,
    its mean score over the seeds it was raced on, and one history record per iteration.
    """
    config = (config if config is not None else RacingConfig()).validate()
    if isinstance(budget, bool) or not isinstance(budget, numbers.Integral) or budget < 1:
        raise DesignError(f"The 'budget' of Chocolate must be an int >= 1 simulation run. Got {budget!r} instead.")
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
        raise DesignError(f"The 'seed' of Chocolate must be an int. Got {seed!r} instead.")
    space = pfsm_space()
    meta = {
        "designer": "chocolate",
        "mission": str(getattr(mission, "name", mission)),
        "objective": str(getattr(objective, "name", type(objective).__name__)),
        "budget": int(budget),
        "seed": int(seed),
        "config": asdict(config),
    }
    initial_configs = [pfsm_to_config(p) for p in initial]

    store, state = open_design(out_dir, meta, resume=resume)
    if state is not None and not isinstance(state, RacingState):
        raise DesignError(f"{out_dir} holds the state of another designer, not Chocolate's.")

    racer = IteratedRacing(space, int(budget), int(seed), config, state=state, initial=initial_configs)
    state = racer.state  # validates the budget (too small a budget fails here, before any file is written)
    if store is not None:
        store.write_meta(meta)
        if store.history() != _json_round_trip(state.history):
            store.reset_history(state.history)  # the state is the reference: drop a record it lacks

    with tqdm(total=budget, initial=state.budget_used, desc="Chocolate", unit="run", disable=not progress) as bar:
        pfsms: dict[tuple, PFSM] = {}  # a configuration is raced on many seeds: build its PFSM once

        def to_pfsm(c: dict[str, Any]) -> PFSM:
            key = space.key(c)
            if key not in pfsms:
                pfsms[key] = config_to_pfsm(c)
            return pfsms[key]

        def score_fn(configs: list[dict[str, Any]], seeds: list[int]) -> np.ndarray:
            scores = evaluator.evaluate([to_pfsm(c) for c in configs], seeds, objective)
            bar.update(len(configs))
            return scores

        try:
            while not racer.finished:
                record = racer.step(score_fn)
                if record is None:
                    break
                if store is not None:
                    store.save_state(racer.state)
                    store.append_history(record)
                bar.set_postfix(best=f"{record['best_score']:.4g}", it=record["iteration"])
                logger.info(
                    "Iteration %d finished: %d/%d runs, %d configurations raced on %d instances. "
                    "Best is configuration %d with mean %.6g over %d runs.",
                    record["iteration"],
                    record["budget_used"],
                    budget,
                    record["n_configurations"],
                    record["instances_raced"],
                    record["best_id"],
                    record["best_score"],
                    record["elites"][0]["n_instances"],
                )
        except KeyboardInterrupt:
            if store is not None:
                logger.warning(
                    "Interrupted. %s holds the design after iteration %d; resume it with resume=True.",
                    out_dir,
                    racer.state.iteration - 1,
                )
            raise

    if store is not None:
        store.save_state(racer.state)  # records that the design is finished
    result = racer.result()
    controller = config_to_pfsm(result.best)
    if store is not None:
        store.write_result(
            controller,
            {
                "objective": meta["objective"],
                "score": result.best_score,
                "n_runs": result.best_n_instances,
                "budget_used": result.budget_used,
                "iterations": len(result.history),
                "stop_reason": result.stop_reason,
                "configuration_id": result.best_id,
            },
        )
    return DesignResult(controller=controller, score=result.best_score, history=result.history)


def _json_round_trip(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    import json

    from designers.store import to_json

    return [json.loads(to_json(r)) for r in records]
