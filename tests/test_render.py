"""Rendering: frames of every mission, robots that move in the picture, video and PNG files, render modes."""

from __future__ import annotations

import dataclasses
import warnings

import gymnasium as gym
import imageio.v2 as imageio
import matplotlib
import numpy as np
import pytest
from PIL import Image

import swarm_envs
from swarm_envs.engine import Engine
from swarm_envs.mission import load_mission
from swarm_envs.render import LIGHT_OFF, LIGHT_ON, ROBOT, SUPERSAMPLE, _View, render_frame, write_png, write_video

matplotlib.use("Agg")  # human mode must work headless


def engine_at(mission: str = "aac", seed: int = 0, **overrides) -> Engine:
    eng = Engine(load_mission(mission, **overrides), n_arenas=2)
    eng.reset(seed)
    return eng


def pixel(engine: Engine, xy, size: int = 480) -> tuple[int, int]:
    """The pixel (row, col) of world point xy."""
    view = _View(engine.mission, size * SUPERSAMPLE)
    col, row = view.px(np.asarray(xy, float)) / SUPERSAMPLE
    return int(row), int(col)


def robot_coloured(frame: np.ndarray, rc: tuple[int, int], reach: int = 3) -> bool:
    """Whether robot blue shows within ``reach`` pixels of rc (the centre itself carries the heading line)."""
    r, c = rc
    patch = frame[r - reach : r + reach + 1, c - reach : c + reach + 1].astype(int)
    return bool((np.abs(patch - ROBOT).max(-1) < 40).any())


@pytest.mark.parametrize("mission", ["homing", "aac", "sac", "cfa"])
def test_frame_shape_dtype(mission):
    eng = engine_at(mission)
    frame = render_frame(eng)
    assert frame.shape == (480, 480, 3) and frame.dtype == np.uint8
    assert render_frame(eng, arena=1, size=200).shape == (200, 200, 3)
    assert not np.array_equal(frame, render_frame(eng, arena=1))  # arenas differ


def test_robot_moves_in_the_picture():
    eng = engine_at("cfa")
    pos = eng.positions[0]
    gaps = np.linalg.norm(pos[:, None] - pos[None], axis=-1) + np.eye(len(pos)) * 9
    k = int(gaps.min(1).argmax())  # the most isolated robot: nothing else is drawn near it
    p = pos[k].copy()
    before = render_frame(eng)
    assert robot_coloured(before, pixel(eng, p))
    # Move it by hand to a free spot: its old place shows floor, its new one the robot.
    grid = np.stack(np.meshgrid(np.linspace(-0.9, 0.9, 10), np.linspace(-0.9, 0.9, 10)), -1).reshape(-1, 2)
    free = grid[np.linalg.norm(grid[:, None] - pos[None], axis=-1).min(1).argmax()]
    eng.positions[0, k] = free
    after = render_frame(eng)
    assert not robot_coloured(after, pixel(eng, p))
    assert robot_coloured(after, pixel(eng, free))
    assert not robot_coloured(before, pixel(eng, free))


def test_stepping_moves_the_robot_pixels():
    eng = engine_at("aac")
    before = render_frame(eng)
    start = eng.positions[0].copy()
    for _ in range(20):
        eng.step(np.ones((2, eng.n_robots, 2)))  # full speed ahead: 0.24 m in 2 s when unobstructed
    after = render_frame(eng)
    moved = np.linalg.norm(eng.positions[0] - start, axis=-1).argmax()
    for xy in (start[moved], eng.positions[0, moved]):
        r, c = pixel(eng, xy)
        assert not np.array_equal(before[r - 4 : r + 5, c - 4 : c + 5], after[r - 4 : r + 5, c - 4 : c + 5])
    assert robot_coloured(after, pixel(eng, eng.positions[0, moved]))


def test_heading_line_points_along_the_heading():
    eng = engine_at("cfa")
    eng.positions[0, 0] = (0.0, -0.9)
    eng.headings[0, 0] = 0.0  # east
    frame = render_frame(eng, size=960)
    r, c = pixel(eng, (0.0, -0.9), size=960)
    assert frame[r, c + 6].min() > 200  # white line to the east of the centre
    assert robot_coloured(frame, (r, c - 6), reach=0)  # plain disc to the west


def test_light_marker_on_off_and_before_reset():
    mission = load_mission("aac")
    eng = Engine(mission)
    frame = render_frame(eng)  # before reset: the arena without robots
    assert not (np.abs(frame.astype(int) - ROBOT).max(-1) < 30).any()
    rc = pixel(eng, mission.light.position[:2])
    assert np.abs(frame[rc].astype(int) - LIGHT_ON).max() < 30
    off = Engine(dataclasses.replace(mission, light=dataclasses.replace(mission.light, on=False)))
    assert np.abs(render_frame(off)[rc].astype(int) - LIGHT_OFF).max() < 30
    with pytest.raises(ValueError, match="arena"):
        render_frame(eng, arena=1)
    with pytest.raises(ValueError, match="size"):
        render_frame(eng, size=4)


def test_files(tmp_path):
    eng = engine_at("sac")
    frames = []
    for _ in range(5):
        frames.append(render_frame(eng, size=120))
        eng.step(np.ones((2, eng.n_robots, 2)))
    png = write_png(frames[0], tmp_path / "sub" / "f.png")
    np.testing.assert_array_equal(np.asarray(Image.open(png).convert("RGB")), frames[0])
    gif = write_video(frames, tmp_path / "run.gif", fps=10)
    assert Image.open(gif).n_frames == 5
    mp4 = write_video(iter(frames), tmp_path / "run.mp4")  # a generator streams
    back = imageio.mimread(mp4)
    assert len(back) == 5 and back[0].shape == (120, 120, 3)
    with pytest.raises(ValueError, match=r"\.mp4"):
        write_video(frames, tmp_path / "run.avi")
    with pytest.raises(ValueError, match="frame 1"):
        write_video([frames[0], frames[1][:, :, 0]], tmp_path / "bad.gif")
    with pytest.raises(ValueError, match="no frames"):
        write_video([], tmp_path / "empty.gif")


def test_render_modes_of_the_faces():
    pz = swarm_envs.parallel_env("aac", render_mode="rgb_array", duration=1)
    pz.reset(seed=0)
    assert pz.render().shape == (480, 480, 3)
    env = gym.make("swarm_envs/AAC-v0", render_mode="rgb_array", duration=1)
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (480, 480, 3) and frame.dtype == np.uint8
    plain = swarm_envs.parallel_env("aac", duration=1)
    plain.reset(seed=0)
    with warnings.catch_warnings(record=True):
        warnings.simplefilter("always")
        assert plain.render() is None


def test_human_mode_headless():
    env = swarm_envs.parallel_env("homing", render_mode="human", duration=0.2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # Agg warns that it cannot show a window
        env.reset(seed=0)
        while env.agents:
            env.step({a: np.ones(2) for a in env.agents})
    assert env._viewer._fig is not None  # the window opened on the first frame
    env.close()
    assert env._viewer._fig is None
