"""The evaluator: scores do not depend on workers or executor; batches depend on the number of pairs only."""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import numpy as np
import pytest

import irl
from designers.automode import EXAMPLES, parse_pfsm, random_pfsm
from designers.base import FinalStateObjective, MissionObjective
from designers.evaluator import MAX_BATCH, Evaluator, batch_sizes
from designers.network import Network
from swarm_envs.mission import load_mission


def test_batch_sizes_depend_on_pairs_only():
    for n in (1, 5, 17, 64, 65, 100, 1000, 1041):
        sizes = batch_sizes(n)
        assert sum(sizes) == n and max(sizes) <= MAX_BATCH
    assert len(batch_sizes(100)) >= 4  # small calls are shared by several workers
    assert batch_sizes(1000)[0] == MAX_BATCH


def test_scores_identical_whatever_runs_them():
    mission = load_mission("aac", duration=3)
    rng = np.random.default_rng(0)
    specs = [random_pfsm(rng) for _ in range(40)]
    seeds = list(range(100, 140))
    with Evaluator(mission, workers=1) as ev:
        one = ev.evaluate(specs, seeds, MissionObjective())
    with Evaluator(mission, workers=2) as ev:
        two = ev.evaluate(specs, seeds, MissionObjective())
    with ThreadPoolExecutor(3) as pool:
        threads = Evaluator(mission, executor=pool).evaluate(specs, seeds, MissionObjective())
    np.testing.assert_array_equal(one, two)
    np.testing.assert_array_equal(one, threads)
    assert len(set(one.tolist())) > 1


def test_rows_follow_pairs_and_objectives_travel_to_processes():
    mission = load_mission("homing", duration=2)
    phi = irl.landmark_features(mission)
    objective = FinalStateObjective(phi, np.ones(len(phi.names)) / len(phi.names))
    specs = [parse_pfsm(EXAMPLES["exploration"])] * 6
    with ProcessPoolExecutor(2) as pool:
        ev = Evaluator(mission, executor=pool)
        outcome = ev.run(specs, [1, 2, 3, 1, 2, 3])
        scores = ev.evaluate(specs, [1, 2, 3, 1, 2, 3], objective)
    # the same pairs in other arena slots of the batch: the same runs, to rounding (docs/physics.md)
    np.testing.assert_allclose(outcome.final_positions[:3], outcome.final_positions[3:], atol=1e-9)
    np.testing.assert_allclose(scores, phi(outcome.final_positions) @ objective.weights)
    assert ev.stats.runs == 12 and ev.stats.simulation_s > 0


def test_bad_calls():
    ev = Evaluator(load_mission("aac", duration=1), workers=1)
    with pytest.raises(ValueError, match="one seed per controller"):
        ev.run([Network.zeros()], [1, 2])
    with pytest.raises(ValueError, match="workers"):
        Evaluator(load_mission("aac"), workers=0)
