"""Feature maps (irl.features) and demonstration files (irl.demonstrations)."""

from __future__ import annotations

import dataclasses
import json
import pickle

import numpy as np
import pytest

import irl
from irl.demonstrations import load_demonstrations, save_demonstrations, shipped_demonstrations
from irl.features import concat, landmark_features, split_names
from swarm_envs.errors import DemonstrationError
from swarm_envs.mission import load_mission

MISSIONS = ["homing", "aac", "sac", "cfa"]


def spread(n: int, y: float = 1.0) -> np.ndarray:
    """n robots on a row far from every patch, 0.1 m apart."""
    return np.stack([np.linspace(-0.05 * (n - 1), 0.05 * (n - 1), n), np.full(n, y)], -1)


# --- features -------------------------------------------------------------------------------


@pytest.mark.parametrize("name", MISSIONS)
def test_dimension_names_and_batching(name):
    mission = load_mission(name)
    phi = landmark_features(mission)
    n, p = mission.swarm_size, len(mission.patches)
    assert phi.n_features == n * (p + 1) == len(phi.names)
    assert phi.names[0] == f"{mission.patches[0].name}[0]" and phi.names[-1] == f"peer[{n - 1}]"
    pos = np.random.default_rng(0).uniform(-0.8, 0.8, (7, n, 2))
    batch = phi(pos)
    assert batch.shape == (7, n * (p + 1))
    np.testing.assert_array_equal(batch[3], phi(pos[3]))
    assert ((batch >= 0) & (batch <= 1)).all()
    # Each block is sorted in descending order.
    blocks = batch.reshape(7, p + 1, n)
    assert (np.diff(blocks, axis=-1) <= 0).all()
    # Picklable: it travels to worker processes.
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(phi))(pos), batch)


def test_inside_patch_gives_one_and_known_distance_gives_the_scaling():
    mission = load_mission("homing")  # home: disc r 0.3 at (0, -0.7)
    phi = landmark_features(mission)
    d = mission.arena.diameter
    pos = spread(20)
    pos[0] = (0.0, -0.7)  # inside the disc
    pos[1] = (0.0, -0.7 + 0.3 + 0.2)  # 0.2 m from the disc's rim
    values = phi.landmark_values(pos[None])[0, :, 0]
    assert values[0] == 1.0
    assert values[1] == pytest.approx(10 ** (-2 * 0.2 / d))
    far = np.linalg.norm(pos[2:] - (0, -0.7), axis=-1) - 0.3
    np.testing.assert_allclose(values[2:], 10 ** (-2 * far / d))
    f = phi(pos)
    assert f[0] == 1.0 and f[1] == pytest.approx(10 ** (-2 * 0.2 / d))  # sorted: inside first


def test_peer_block_uses_nearest_peer_distance():
    mission = load_mission("homing")
    phi = landmark_features(mission)
    d = mission.arena.diameter
    pos = spread(20)  # neighbours 0.1 m apart
    pos[0] = (-1.0, 0.0)
    pos[1] = (-1.0, 0.08)  # robots 0 and 1 are 0.08 m apart, far from the row
    peer = phi(pos)[-20:]
    assert peer[0] == peer[1] == pytest.approx(10 ** (-2 * 0.08 / d))
    assert peer[2] == pytest.approx(10 ** (-2 * 0.1 / d))


def test_rectangle_and_wall_blocking_in_sac():
    mission = load_mission("sac")  # patches: shelter, black_south, black_west, black_east
    phi = landmark_features(mission)
    d = mission.arena.diameter
    pos = spread(20, y=0.8)
    pos[0] = (0.0, -0.3)  # behind the shelter's south wall
    pos[1] = (0.0, 0.0)  # inside the shelter
    pos[2] = (0.0, 0.3)  # north of the opening, in view of the shelter
    pos[3] = (-0.6, 0.0)  # west of the west wall
    v = phi.landmark_values(pos[None])[0]
    assert v[0, 0] == 0.0  # shelter hidden behind the south wall
    assert v[0, 1] == pytest.approx(10 ** (-2 * 0.05 / d))  # black_south 0.05 m away, in view
    assert v[1, 0] == 1.0
    assert v[1, 1] == 0.0  # black floor behind the wall, seen from inside
    assert v[2, 0] == pytest.approx(10 ** (-2 * 0.225 / d))  # 0.3 - 0.075
    assert v[3, 0] == 0.0 and v[3, 2] == pytest.approx(10 ** (-2 * 0.15 / d))
    # Without the obstacles nothing is blocked.
    open_phi = landmark_features(dataclasses.replace(mission, obstacles=()))
    assert open_phi.landmark_values(pos[None])[0, 0, 0] > 0


def test_bad_positions_are_refused():
    phi = landmark_features(load_mission("homing"))
    with pytest.raises(ValueError, match="20 robots"):
        phi(np.zeros((19, 2)))
    with pytest.raises(ValueError, match=r"\(N, 2\) or \(B, N, 2\)"):
        phi(np.zeros((20, 3)))


def test_concat_and_split_names():
    a = landmark_features(load_mission("homing"))
    b = landmark_features(load_mission("aac"))
    both = concat(a, b)
    pos = np.random.default_rng(1).uniform(-0.8, 0.8, (3, 20, 2))
    np.testing.assert_array_equal(both(pos), np.concatenate([a(pos), b(pos)], -1))
    assert both.names == a.names + b.names
    assert both(pos[0]).shape == (a.n_features + b.n_features,)
    blocks = split_names(a.names)
    assert [name for name, _ in blocks] == ["home", "peer"]
    assert blocks[1][1] == list(range(20, 40))
    pickle.loads(pickle.dumps(both))


# --- demonstrations -------------------------------------------------------------------------


@pytest.mark.parametrize("name", MISSIONS)
def test_shipped_demonstrations_load(name):
    mission = load_mission(name)
    demos = load_demonstrations(shipped_demonstrations(name), mission)
    assert demos.shape == (5, 20, 2)
    if name in ("homing", "aac"):
        target = mission.patches[0]
        assert target.contains(demos).all()
    elif name == "sac":
        assert (mission.patches[mission.patch_index("shelter")].contains(demos).sum(-1) >= 12).all()
    else:
        for disc in mission.patches:
            assert (disc.distance(demos) > 0.035).all()


def test_shipped_demonstrations_unknown_name():
    with pytest.raises(DemonstrationError, match="Did you mean 'homing'"):
        shipped_demonstrations("homign")


@pytest.fixture
def good(tmp_path):
    mission = load_mission("homing")
    demos = load_demonstrations(shipped_demonstrations("homing"), mission)
    return mission, demos, tmp_path


def test_save_load_round_trip(good):
    mission, demos, tmp = good
    for suffix in (".toml", ".json"):
        path = save_demonstrations(tmp / f"d{suffix}", demos, mission, names=[f"d{i}" for i in range(5)])
        np.testing.assert_allclose(load_demonstrations(path, mission), demos, atol=1e-4)


def write(tmp, text: str):
    path = tmp / "demo.toml"
    path.write_text(text)
    return path


def as_toml(mission_name: str, demos: list[list[list]]) -> str:
    out = [f'mission = "{mission_name}"']
    for d in demos:
        out += ["[[demonstrations]]", f"positions = {json.dumps(d)}"]
    return "\n".join(out) + "\n"


def _set(demo: int, robot: int, value):
    return lambda d: d[demo].__setitem__(robot, value)


@pytest.mark.parametrize(
    "change, pattern",
    [
        (lambda d: d[1].pop(), r"demonstration 1 \(line \d+\): has 19 robots, but mission 'homing' has 20"),
        (_set(2, 4, [5.0, 0.0]), r"demonstration 2 .*robot 4: \(5\.000, 0\.000\) is outside the arena"),
        (_set(2, 4, [0.0, 1.21]), r"demonstration 2 .*robot 4: .*closer than the robot's radius"),
        (lambda d: _set(0, 7, list(np.add(d[0][3], [0.03, 0.0])))(d), r"demonstration 0 .*robot 3: overlaps robot 7"),
        (_set(3, 2, ["a", 0.0]), r"demonstration 3 .*robot 2: the position must be a pair of finite numbers"),
        (_set(3, 2, [0.1]), r"demonstration 3 .*robot 2: the position must be a pair"),
    ],
)
def test_bad_demonstrations(good, change, pattern):
    mission, demos, tmp = good
    d = demos.round(4).tolist()
    change(d)
    path = write(tmp, as_toml("homing", d))
    with pytest.raises(DemonstrationError, match=pattern) as e:
        load_demonstrations(path, mission)
    assert str(path) in str(e.value)


def test_bad_files(good):
    mission, demos, tmp = good
    d = demos.round(4).tolist()
    with pytest.raises(DemonstrationError, match="for mission 'aac', not for 'homing'"):
        load_demonstrations(write(tmp, as_toml("aac", d)), mission)
    with pytest.raises(DemonstrationError, match="holds no demonstrations"):
        load_demonstrations(write(tmp, 'mission = "homing"\n'), mission)
    with pytest.raises(DemonstrationError, match="holds no demonstrations"):
        load_demonstrations(write(tmp, 'mission = "homing"\ndemonstrations = []\n'), mission)
    with pytest.raises(DemonstrationError, match="the file is empty"):
        load_demonstrations(write(tmp, ""), mission)
    with pytest.raises(DemonstrationError, match="'mission' is missing"):
        load_demonstrations(write(tmp, "[[demonstrations]]\npositions = []\n"), mission)
    with pytest.raises(DemonstrationError, match="not valid TOML"):
        load_demonstrations(write(tmp, "mission = \n"), mission)
    with pytest.raises(DemonstrationError, match="unknown key 'demonstration'. Did you mean 'demonstrations'"):
        load_demonstrations(write(tmp, 'mission = "homing"\ndemonstration = []\n'), mission)
    with pytest.raises(DemonstrationError, match="does not exist"):
        load_demonstrations(tmp / "missing.toml", mission)


def test_robot_on_an_obstacle_is_refused(tmp_path):
    mission = load_mission("sac")
    demos = load_demonstrations(shipped_demonstrations("sac"), mission).round(4).tolist()
    demos[0][5] = [0.0, -0.1]  # on the shelter's south wall
    with pytest.raises(DemonstrationError, match=r"robot 5: .*overlaps obstacle 0"):
        load_demonstrations(write(tmp_path, as_toml("sac", demos)), mission)


def test_public_api():
    assert callable(irl.learn) and set(irl.SOLVERS) == {"svm", "projection", "max_margin"}


def test_arrays_are_validated_too():
    mission = load_mission("homing")
    demos = load_demonstrations(shipped_demonstrations("homing"), mission)
    demos[1, 6] = np.nan
    with pytest.raises(DemonstrationError, match=r"demonstration 1, robot 6: .*not a pair of finite numbers"):
        irl.validate_demonstrations(demos, mission)
