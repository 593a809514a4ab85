"""The evaluator every designer shares: run (controller, seed) pairs and score them.

Seam (designer <-> evaluator)::

    evaluator.run(specs, seeds)                  -> RunOutcome, one row per pair
    evaluator.evaluate(specs, seeds, objective)  -> ndarray (len(specs),), one score per pair

Pairs are packed into engine batches (one arena per pair) and the batches are spread over a
``concurrent.futures.Executor``: by default a local process pool with one worker per core, or any
executor with the same ``submit`` interface (Dask's ``Client.get_executor()``, for example).
Controllers, the mission and the objective travel as plain picklable data; each worker builds and
caches its own engine.

Reproducibility: a run depends only on its controller and seed, and the way pairs are cut into
batches depends only on how many pairs there are, never on the number of workers, so scores are
identical whatever executor runs them.
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Sequence
from concurrent.futures import Executor, ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from designers.base import ControllerSpec, Objective, RunOutcome, make_policy
from swarm_envs.engine import Engine
from swarm_envs.mission import Mission

MAX_BATCH = 64  # arenas per engine batch: the engine's sweet spot (benchmarks/engine.py)
MIN_BATCH = 16

# Where the seeds that score a finished design begin (the CLI's fresh_scores.json, the benchmarks'
# tables). Designers draw their own seeds uniformly from [0, 2**31), so 20 such seeds meet one of
# a 10,000-run design's with probability about 1e-4.
FRESH_SEEDS_START = 10**6


def batch_sizes(n_pairs: int, max_batch: int = MAX_BATCH) -> list[int]:
    """How ``n_pairs`` runs are cut into batches: a function of n_pairs only.

    Small calls are cut in up to 4 batches so that several workers share them; large ones in
    batches of ``max_batch``.
    """
    size = min(max_batch, max(MIN_BATCH, math.ceil(n_pairs / 4)))
    sizes = [size] * (n_pairs // size)
    if n_pairs % size:
        sizes.append(n_pairs % size)
    return sizes


# Each worker keeps its engines (building one costs more than a short run). Per thread, so that a
# thread pool's workers never share one.
_LOCAL = threading.local()


def run_batch(mission: Mission, specs: Sequence[ControllerSpec], seeds: Sequence[int]) -> tuple[RunOutcome, float]:
    """Run ``specs[b]`` on seed ``seeds[b]`` in arena b of one engine; returns the outcome and seconds."""
    t0 = time.perf_counter()
    engines: dict[tuple[Mission, int], Engine] = _LOCAL.__dict__.setdefault("engines", {})
    key = (mission, len(specs))
    engine = engines.get(key)
    if engine is None:
        if len(engines) > 8:
            engines.clear()
        engine = engines[key] = Engine(mission, len(specs))
    policy = make_policy(specs)
    policy.reset(mission.swarm_size, seeds)
    obs = engine.reset(seeds)
    while not engine.done:
        obs = engine.step(policy.act(obs))
    return engine.outcome(), time.perf_counter() - t0


@dataclass
class EvaluatorStats:
    """Where the evaluator's time went: simulation in workers, and wall time of calls."""

    runs: int = 0
    simulation_s: float = 0.0
    wall_s: float = 0.0
    calls: int = 0


class Evaluator:
    """Runs (controller, seed) pairs of one mission, in batches, over an executor.

    workers: number of local processes (default: every core); 1 runs in this process.
    executor: any ``concurrent.futures.Executor``; overrides ``workers``. The caller owns it.
    """

    def __init__(
        self,
        mission: Mission,
        *,
        workers: int | None = None,
        executor: Executor | None = None,
        max_batch: int = MAX_BATCH,
    ):
        if workers is not None and workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}.")
        self.mission = mission
        self.max_batch = max_batch
        self.workers = workers if workers is not None else (os.cpu_count() or 1)
        self._executor = executor
        self._owned = False
        self.stats = EvaluatorStats()

    def _get_executor(self) -> Executor | None:
        if self._executor is None and self.workers > 1:
            self._executor = ProcessPoolExecutor(max_workers=self.workers)
            self._owned = True
        return self._executor

    def run(self, specs: Sequence[ControllerSpec], seeds: Sequence[int]) -> RunOutcome:
        """Run every pair; the outcome's rows follow the order of the pairs."""
        if len(specs) != len(seeds):
            raise ValueError(f"run needs one seed per controller: {len(specs)} controllers, {len(seeds)} seeds.")
        t0 = time.perf_counter()
        chunks, start = [], 0
        for size in batch_sizes(len(specs), self.max_batch):
            chunks.append((list(specs[start : start + size]), [int(s) for s in seeds[start : start + size]]))
            start += size
        ex = self._get_executor()
        if ex is None:
            results = [run_batch(self.mission, sp, sd) for sp, sd in chunks]
        else:
            futures = [ex.submit(run_batch, self.mission, sp, sd) for sp, sd in chunks]
            results = [f.result() for f in futures]
        outcome = RunOutcome(
            np.concatenate([r[0].final_positions for r in results]),
            np.concatenate([r[0].final_headings for r in results]),
            np.concatenate([r[0].mission_scores for r in results]),
        )
        wall = time.perf_counter() - t0
        st = self.stats
        st.runs += len(specs)
        st.calls += 1
        st.simulation_s += sum(r[1] for r in results)
        st.wall_s += wall
        return outcome

    def evaluate(self, specs: Sequence[ControllerSpec], seeds: Sequence[int], objective: Objective) -> np.ndarray:
        """Score of specs[i] on seeds[i] under ``objective``, one simulation run each."""
        return np.asarray(objective(self.run(specs, seeds)), dtype=float)

    def close(self) -> None:
        if self._owned and self._executor is not None:
            self._executor.shutdown(cancel_futures=True)
        self._executor = None
        self._owned = False

    def __enter__(self) -> Evaluator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
