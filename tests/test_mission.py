"""Mission files: the shipped ones load, and every kind of bad input gets one clear error."""

import math

import pytest

from swarm_envs.errors import MissionError, UnknownMissionError
from swarm_envs.mission import MISSIONS_DIR, load_mission, shipped_missions


def test_shipped_missions_load():
    assert shipped_missions() == ["aac", "cfa", "homing", "sac"]
    for name in shipped_missions():
        m = load_mission(name)
        assert m.name == name and m.swarm_size == 20 and m.steps == 1800
        assert math.isclose(m.arena.apothem, 1.231)
        assert math.isclose(m.arena.area, 4.87, abs_tol=0.01)
    assert load_mission("AAC").light.intensity == 3.0
    sac = load_mission("sac")
    assert [p.name for p in sac.patches][0] == "shelter" and len(sac.obstacles) == 3
    assert load_mission("cfa").objective.kind == "coverage"


def test_user_file_and_overrides(tmp_path):
    text = (MISSIONS_DIR / "aac.toml").read_text().replace('name = "aac"', 'name = "mine"')
    path = tmp_path / "mine.toml"
    path.write_text(text)
    m = load_mission(str(path), duration=10)
    assert m.name == "mine" and m.steps == 100
    with pytest.raises(MissionError, match="Unknown mission override 'durration'.*Did you mean 'duration'"):
        load_mission("aac", durration=10)


def test_unknown_mission_name_lists_shipped():
    with pytest.raises(UnknownMissionError, match="Shipped missions: aac, cfa, homing, sac.*Did you mean 'homing'"):
        load_mission("homming")
    with pytest.raises(UnknownMissionError, match="does not exist"):
        load_mission("no/such/file.toml")


def _bad(tmp_path, old, new, base="aac"):
    text = (MISSIONS_DIR / f"{base}.toml").read_text()
    assert old in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, 1))
    with pytest.raises(MissionError) as err:
        load_mission(str(path))
    msg = str(err.value)
    assert str(path) in msg  # names the file
    return msg


def test_unknown_key(tmp_path):
    msg = _bad(tmp_path, "radius = 0.3", "radius = 0.3\nradious = 2")
    assert "'radious'" in msg and "unknown key" in msg and "line" in msg


def test_missing_field(tmp_path):
    msg = _bad(tmp_path, "swarm_size = 20\n", "")
    assert "'swarm_size'" in msg and "missing" in msg


def test_negative_radius(tmp_path):
    msg = _bad(tmp_path, "radius = 0.3", "radius = -0.3")
    assert "'radius'" in msg and "positive" in msg and "line 26" in msg  # the line of the first patch's radius


def test_patch_outside_arena(tmp_path):
    msg = _bad(tmp_path, "center = [0.0, 0.6]", "center = [0.0, 3.0]")
    assert "outside the arena" in msg and "patches[0]" in msg


def test_light_below_floor(tmp_path):
    msg = _bad(tmp_path, "position = [0.0, -1.5, 0.4]", "position = [0.0, -1.5, -0.4]")
    assert "'position'" in msg and "height" in msg


def test_wrong_type_and_bad_toml(tmp_path):
    assert "must be a number" in _bad(tmp_path, "duration = 180.0", 'duration = "long"')
    assert "not valid TOML" in _bad(tmp_path, "duration = 180.0", "duration = = 1")


def test_too_many_robots(tmp_path):
    msg = _bad(tmp_path, "swarm_size = 20", "swarm_size = 500", base="homing")
    assert "do not fit in the start region" in msg and "'swarm_size'" in msg


def test_objective_names_unknown_patch(tmp_path):
    msg = _bad(tmp_path, 'patch = "black_disc"', 'patch = "blak_disc"')
    assert "Did you mean 'black_disc'" in msg


def test_scaled_mission_keeps_density():
    m = load_mission("aac")
    big = m.scaled(1000)
    assert big.swarm_size == 1000
    assert math.isclose(big.arena.area / 1000, m.arena.area / 20, rel_tol=1e-9)
