"""The engine: sensors against hand-computed cases, physics, objectives, determinism."""

import math
from pathlib import Path

import numpy as np
import pytest

from swarm_envs.engine import Engine
from swarm_envs.errors import ActionError, EpisodeOverError
from swarm_envs.mission import Rectangle, load_mission
from swarm_envs.observation import ROBOT_RADIUS

R = ROBOT_RADIUS
# Chipmunk detects a contact once bodies overlap, so a robot may sink into a wall or a robot by up
# to what it travels in one physics substep (0.12 m/s x 0.05 s = 6 mm) before it is pushed back.
TRAVEL_PER_SUBSTEP = 0.12 * 0.1 / 2
QUIET = dict(sensor_noise=0.0, wheel_noise=0.0, message_loss=0.0)


def prox_model(d):
    return float(np.clip(298.701 * d**2 - 36.8961 * d + 1.08212, 0, 1))


def place(mission, positions, headings, **kw):
    """An engine with one arena whose robots stand at the given poses."""
    positions = np.asarray(positions, float)
    m = load_mission(mission, swarm_size=len(positions))
    eng = Engine(m, 1, **{**QUIET, **kw})
    obs = eng.reset([0], positions=positions[None], headings=np.asarray(headings, float)[None])
    return eng, obs[0]


def test_wall_ahead_gives_spec_proximity_on_front_sensors():
    gap = 0.02  # from the robot's edge to the wall's inner face (y = 1.231), straight ahead
    y = 1.231 - R - gap
    _, obs = place("aac", [[0.0, y]], [math.pi / 2])
    obs = obs[0]
    # rays at +-11.25 deg (k=0) and -33.75 deg (k=7) start on the body edge at their own angle
    a0, a7 = math.radians(11.25), math.radians(-33.75)
    d0 = (1.231 - y - R * math.cos(a0)) / math.cos(a0)
    d7 = (1.231 - y - R * math.cos(a7)) / math.cos(a7)
    assert obs[0] == pytest.approx(prox_model(d0), abs=1e-5)
    assert obs[7] == pytest.approx(prox_model(d7), abs=1e-5)
    assert obs[0] > obs[7] > 0
    assert np.all(obs[2:6] == 0)  # sensors at the side and back see nothing


def test_robot_ahead_is_seen_and_far_robot_is_not():
    _, obs = place("aac", [[0, 0], [0.1, 0.0], [0.0, 0.5]], [0, 0, 0])
    d = 0.1 - 2 * R  # edge to edge straight ahead; ray k=0 at 11.25 deg hits a little further
    assert 0.1 < obs[0, 0] <= prox_model(d) + 1e-6
    assert obs[2, :8].max() == 0


def test_light_reading_for_known_pose():
    # AAC: light at (0, -1.5, 0.4), intensity 3. Robot at the centre facing the light.
    _, obs = place("aac", [[0.0, 0.0]], [-math.pi / 2])
    r = math.sqrt(1.5**2 + (0.4 - 0.03) ** 2) / 3
    base = math.exp(-2 * r)
    light = obs[0, 8:16]
    assert light[0] == pytest.approx(base * (1 - 2 * math.radians(17) / math.pi), abs=1e-5)
    assert light[7] == pytest.approx(light[0], abs=1e-6)  # 343 deg is symmetric to 17 deg
    assert light[2] == pytest.approx(0, abs=1e-6) and light[4] == 0  # 90 deg and behind
    _, off = place("homing", [[0.0, 0.0]], [0.0])  # no light in Homing
    assert np.all(off[0, 8:16] == 0)


def test_shelter_wall_blocks_light():
    # SAC: light north at (0, 1.5, 0.4); just south of the 0.2 m high south wall the light is hidden.
    _, obs = place("sac", [[0.0, -0.2], [0.0, 0.6]], [math.pi / 2, math.pi / 2])
    assert obs[0, 8:16].max() == 0
    assert obs[1, 8:16].max() > 0.2


@pytest.mark.parametrize("xy, expected", [((0.0, 0.6), 0.0), ((0.0, 0.0), 0.5), ((0.0, -0.6), 1.0)])
def test_ground_class_after_window(xy, expected):
    eng, obs = place("aac", [xy], [0.0])
    for _ in range(6):
        obs = eng.step(np.zeros((1, 1, 2)))[0]
    assert np.all(obs[0, 16:19] == expected)


def test_ground_window_with_noise_reads_black_mostly():
    eng = Engine(load_mission("aac", swarm_size=1), 1, wheel_noise=0.0)
    eng.reset([3], positions=np.array([[[0.0, 0.6]]]), headings=np.zeros((1, 1)))
    seen = [eng.step(np.zeros((1, 1, 2)))[0, 0, 16] for _ in range(200)]
    # P(reading < 0.03) = 0.8 per sample; "more than 10 of 15" then holds ~84 % of the time.
    assert set(seen) <= {0.0, 0.5} and 0.7 < np.mean(np.array(seen) == 0) < 0.95


def test_neighbour_count_without_and_with_loss():
    pos = [[0, 0], [0.3, 0], [0, 0.4], [1.0, 0.3]]  # the last is over 0.7 m from all others
    _, obs = place("aac", pos, [0, 0, 0, 0])
    assert obs[:, 19].tolist() == [2, 2, 2, 0]
    eng, obs = place("aac", pos, [0, 0, 0, 0], message_loss=0.85)
    heard = [eng.step(np.zeros((1, 4, 2)))[0, 0, 19] for _ in range(1000)]
    assert np.mean(heard) / 2 == pytest.approx(0.15, abs=0.02)


def test_attraction_vector_points_at_neighbour():
    _, obs = place("aac", [[0, 0], [0.3, 0.3]], [0.0, 0.0])
    assert math.degrees(math.atan2(obs[0, 21], obs[0, 20])) == pytest.approx(45, abs=1e-4)
    d = math.hypot(0.3, 0.3)
    assert math.hypot(obs[0, 20], obs[0, 21]) == pytest.approx(1 / (1 + 100 * d - 7), rel=1e-5)
    _, obs = place("aac", [[0, 0], [0.3, 0.3]], [math.pi / 2, 0.0])  # receiver turned left
    assert math.degrees(math.atan2(obs[0, 21], obs[0, 20])) == pytest.approx(-45, abs=1e-4)


def test_attraction_buffer_keeps_messages_ten_steps():
    eng, obs = place("aac", [[0, 0], [0.3, 0.0]], [0.0, 0.0])
    one = obs[0, 20]
    for k in range(2, 12):
        obs = eng.step(np.zeros((1, 2, 2)))[0]
        assert obs[0, 20] == pytest.approx(min(k, 10) * one, rel=1e-4)


def test_full_speed_covers_distance():
    eng, _ = place("aac", [[0.0, -0.6]], [math.pi / 2])
    for _ in range(100):  # 10 s
        eng.step(np.ones((1, 1, 2)))
    # The motor acts from the second substep on (Chipmunk moves a body before it applies forces),
    # so the robot drives 10 s less one 0.05 s substep.
    assert eng.positions[0, 0, 1] - (-0.6) == pytest.approx(0.12 * (10 - 0.05), rel=1e-3)
    assert eng.positions[0, 0, 0] == pytest.approx(0, abs=1e-6)


def test_turning_on_the_spot_keeps_position():
    eng, _ = place("aac", [[0.0, 0.0]], [0.0])
    for _ in range(10):
        eng.step(np.array([[[-1.0, 1.0]]]))
    w = 2 * 0.12 / 0.053
    assert eng.headings[0, 0] == pytest.approx(w * (1.0 - 0.05), rel=1e-6)  # see above: one substep late
    assert np.abs(eng.positions[0, 0]).max() < 1e-9


@pytest.mark.parametrize("mission", ["aac", "sac"])
def test_random_driving_never_leaves_arena_or_overlaps(mission):
    m = load_mission(mission, duration=60)
    eng = Engine(m, 4)
    eng.reset([1, 2, 3, 4])
    rng = np.random.default_rng(0)
    worst_overlap = 0.0
    a = rng.uniform(-1, 1, (4, 20, 2))
    while not eng.done:
        if eng.t % 10 == 0:
            a = rng.uniform(-1, 1, (4, 20, 2))
            a[:, :5] = 1.0  # some robots always drive hard, into walls and each other
        eng.step(a)
        p = eng.positions
        assert m.arena.contains(p, margin=R - TRAVEL_PER_SUBSTEP - 0.001).all()
        for o in m.obstacles:
            box = Rectangle(o.center, o.size, "black", o.angle)
            assert (box.distance(p) > R - TRAVEL_PER_SUBSTEP - 0.001).all()
        d = np.linalg.norm(p[:, :, None] - p[:, None], axis=-1) + np.eye(20) * 9
        worst_overlap = max(worst_overlap, 2 * R - d.min())
    assert worst_overlap < 1.5 * TRAVEL_PER_SUBSTEP


def test_homing_count_objective():
    m = load_mission("homing", swarm_size=4)
    eng = Engine(m, 1)
    pos = np.array([[[0, -0.7], [0.2, -0.7], [0.0, -0.45], [0.0, 0.5]]])  # 3 on the home disc
    eng.reset([0], positions=pos, headings=np.zeros((1, 4)))
    assert eng.scores().tolist() == [3.0]


def test_aac_counts_accumulate_per_step():
    eng, _ = place("aac", [[0, 0.6], [0.1, 0.6], [0, -0.6]], [0, 0, 0])
    for _ in range(7):
        eng.step(np.zeros((1, 3, 2)))
    assert eng.scores().tolist() == [14.0]


def test_cfa_coverage_for_one_robot_at_centre():
    # One robot at the centre, the others on forbidden discs: E[d] is the mean distance from the
    # centre over the dodecagon, (a/3) (sec t tan t + ln(sec t + tan t)) / tan t with t = pi/12.
    m = load_mission("cfa", swarm_size=3)
    t = math.pi / 12
    sec, tan = 1 / math.cos(t), math.tan(t)
    mean_d = 1.231 / 3 * (sec * tan + math.log(sec + tan)) / tan
    eng = Engine(m, 1)
    eng.reset([0], positions=np.array([[[0, 0], [0.5, 0.5], [-0.5, 0.0]]]), headings=np.zeros((1, 3)))
    assert eng.scores()[0] == pytest.approx(250 - 100 * mean_d, abs=0.2)
    eng.reset([0], positions=np.array([[[0.5, -0.5], [0.5, 0.5], [-0.5, 0.0]]]), headings=np.zeros((1, 3)))
    assert eng.scores()[0] == 0.0  # nobody counts: every distance capped at 250 cm


def test_same_seed_same_run_different_seed_different():
    m = load_mission("aac", duration=20)

    def run(seeds):
        eng = Engine(m, len(seeds))
        obs = eng.reset(seeds)
        trace = []
        while not eng.done:
            a = np.where(obs[..., :1] > 0.1, [1.0, -1.0], [1.0, 0.8])
            obs = eng.step(a)
            trace.append(eng.positions.copy())
        return np.array(trace), obs

    t1, o1 = run([7, 8])
    t2, o2 = run([7, 8])
    t3, _ = run([9, 8])
    np.testing.assert_array_equal(t1, t2)
    np.testing.assert_array_equal(o1, o2)
    assert not np.allclose(t1[:, 0], t3[:, 0])
    # Arena 1 kept its seed: its noise streams are its own. (Its trajectory matches to rounding only:
    # the arenas share one contact solver, whose order of work depends on the whole batch.)
    np.testing.assert_allclose(t1[:, 1], t3[:, 1], atol=1e-6)


def test_start_region_respected():
    m = load_mission("homing")
    eng = Engine(m, 8)
    eng.reset(list(range(8)))
    p = eng.positions
    assert (p[..., 1] >= 0.6).all() and (np.linalg.norm(p, axis=-1) <= 1.2).all()
    d = np.linalg.norm(p[:, :, None] - p[:, None], axis=-1) + np.eye(20)
    assert d.min() >= 2 * R


def test_bad_actions_and_step_after_end():
    eng = Engine(load_mission("aac", duration=0.2), 2)
    with pytest.raises(EpisodeOverError, match="reset"):
        eng.step(np.zeros((2, 20, 2)))
    eng.reset(0)
    with pytest.raises(ActionError, match=r"\(2, 20, 2\)"):
        eng.step(np.zeros((20, 2)))
    bad = np.zeros((2, 20, 2))
    bad[1, 3, 0] = np.nan
    with pytest.raises(ActionError, match="NaN"):
        eng.step(bad)
    eng.step(np.full((2, 20, 2), 5.0))  # out of range is clipped to [-1, 1]
    eng.step(np.zeros((2, 20, 2)))
    assert eng.done
    with pytest.raises(EpisodeOverError):
        eng.step(np.zeros((2, 20, 2)))


def test_step_profile_benchmark_splits_the_whole_step() -> None:
    import importlib.util

    from swarm_envs import sensors

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "step_profile.py"
    spec = importlib.util.spec_from_file_location("step_profile", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    import time

    original = sensors.sense
    mission = load_mission("aac", duration=2)
    t0 = time.perf_counter()
    row = bench.profile(mission, "exploration", 2)
    wall = time.perf_counter() - t0
    assert sensors.sense is original  # the timing wrapper is taken off again
    # each part was timed, so each wrapper sat on the engine's own calls ...
    assert min(row[k] for k in ("controller", "physics", "sensing", "engine")) > 0
    # ... and what they timed is part of the call's wall time
    assert row["total"] * 2 * mission.swarm_size * mission.steps / 1e6 <= wall
