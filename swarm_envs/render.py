"""Pictures and videos of a run: one arena of an engine drawn as an RGB image.

``render_frame(engine, arena=0, size=480)`` draws, top-down with north up:

- the floor, grey inside the arena, with the mission's patches in black or white (later patches over
  earlier ones, as the ground sensors read them);
- the arena's walls (a band just outside the dodecagon's inner faces) and every obstacle, in brown;
- the light, a yellow disc at its (x, y) when on, a dimmed one when off (missions without a light
  draw none); the view is widened so that a light outside the arena stays in the picture;
- every robot, a blue disc of the e-puck's radius with a white line from its centre along its heading;
- the mission's name and the time, top left.

The static part (floor, patches, walls, light) is drawn once per mission and size and cached, so a
frame costs about a millisecond. ``write_video`` writes MP4 (imageio-ffmpeg) or GIF (Pillow) by the
path's suffix; ``write_png`` writes one frame. ``HumanViewer`` shows frames in a matplotlib window,
opened lazily the first time a face renders in ``"human"`` mode.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from functools import lru_cache
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from PIL import Image, ImageDraw

from swarm_envs.mission import Circle, Mission
from swarm_envs.observation import CONTROL_DT, ROBOT_RADIUS

if TYPE_CHECKING:
    from swarm_envs.engine import Engine

RENDER_FPS = 10  # one frame per control step: real time
SUPERSAMPLE = 2  # drawn at 2x and downsampled: smooth edges at little cost

BACKGROUND = (38, 40, 48)
FLOOR = (128, 128, 128)
PATCH_COLORS = {"black": (0, 0, 0), "white": (255, 255, 255)}
WALL = (150, 105, 60)
LIGHT_ON = (255, 214, 0)
LIGHT_OFF = (105, 95, 45)
ROBOT = (40, 110, 235)
ROBOT_EDGE = (10, 20, 45)
HEADING = (255, 255, 255)
TEXT = (235, 235, 235)

WALL_DRAWN = 0.05  # m, the visible thickness of the arena's walls
LIGHT_RADIUS = 0.06  # m, the light's marker


class _View:
    """World (metres, y up) to pixels (y down) for one mission at one size."""

    def __init__(self, mission: Mission, size: int):
        a = mission.arena
        reach = (a.apothem + WALL_DRAWN) / math.cos(math.pi / a.sides)
        if mission.light is not None:
            reach = max(reach, math.hypot(*mission.light.position[:2]) + LIGHT_RADIUS)
        self.extent = reach + 0.04
        self.scale = size / (2 * self.extent)

    def px(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=float)
        return np.stack([(xy[..., 0] + self.extent) * self.scale, (self.extent - xy[..., 1]) * self.scale], -1)

    def length(self, metres: float) -> float:
        return metres * self.scale


@lru_cache(maxsize=8)
def _background(mission: Mission, size: int) -> Image.Image:
    """Floor, patches, walls, obstacles and light at SUPERSAMPLE x ``size`` (cached: drawn once)."""
    big = size * SUPERSAMPLE
    view = _View(mission, big)
    img = Image.new("RGB", (big, big), BACKGROUND)
    draw = ImageDraw.Draw(img)
    a = mission.arena
    inner = a.vertices()
    outer = inner * (a.apothem + WALL_DRAWN) / a.apothem
    draw.polygon([tuple(p) for p in view.px(outer)], fill=WALL)
    draw.polygon([tuple(p) for p in view.px(inner)], fill=FLOOR)
    for patch in mission.patches:  # in file order: later patches cover earlier ones, as the floor reads
        color = PATCH_COLORS[patch.color]
        if isinstance(patch, Circle):
            cx, cy = view.px(patch.center)
            r = view.length(patch.radius)
            draw.ellipse([cx - r, cy - r, cx + r, cy + r], fill=color)
        else:
            draw.polygon([tuple(p) for p in view.px(patch.corners())], fill=color)
    for obstacle in mission.obstacles:
        draw.polygon([tuple(p) for p in view.px(obstacle.corners())], fill=WALL, outline=ROBOT_EDGE)
    if mission.light is not None:
        cx, cy = view.px(mission.light.position[:2])
        r = view.length(LIGHT_RADIUS)
        on = mission.light.on
        draw.ellipse([cx - r, cy - r, cx + r, cy + r], fill=LIGHT_ON if on else LIGHT_OFF, outline=ROBOT_EDGE)
    return img


def render_frame(engine: Engine, arena: int = 0, size: int = 480) -> np.ndarray:
    """Draw arena ``arena`` of ``engine`` as it is now: a uint8 array of shape (size, size, 3).

    Before the engine's first reset the arena is drawn without robots.
    """
    if not 0 <= arena < engine.n_arenas:
        raise ValueError(f"arena must be in 0..{engine.n_arenas - 1} for this engine, got {arena}.")
    if not (isinstance(size, int) and size >= 16):
        raise ValueError(f"size must be an int >= 16 (pixels), got {size!r}.")
    mission = engine.mission
    img = _background(mission, size).copy()
    draw = ImageDraw.Draw(img)
    view = _View(mission, size * SUPERSAMPLE)
    if engine.space is not None:  # robots exist only once the engine was reset
        centres = view.px(engine.positions[arena])
        r = view.length(ROBOT_RADIUS)
        h = engine.headings[arena]
        tips = centres + 0.95 * r * np.stack([np.cos(h), -np.sin(h)], -1)  # pixel y points down
        edge = max(1, round(SUPERSAMPLE * 0.75))
        line = max(1, round(r / 3))
        for (cx, cy), (tx, ty) in zip(centres.tolist(), tips.tolist(), strict=True):
            draw.ellipse([cx - r, cy - r, cx + r, cy + r], fill=ROBOT, outline=ROBOT_EDGE, width=edge)
            draw.line([cx, cy, tx, ty], fill=HEADING, width=line)
    img = img.resize((size, size), Image.Resampling.BOX)
    ImageDraw.Draw(img).text((6, 4), f"{mission.name}  t = {engine.t * CONTROL_DT:5.1f} s", fill=TEXT)
    return np.asarray(img, dtype=np.uint8)


# ------------------------------------------------------------------------------------------------
# Files
# ------------------------------------------------------------------------------------------------

VIDEO_SUFFIXES = (".mp4", ".gif")


def _check_frame(frame: np.ndarray, index: int | None = None) -> np.ndarray:
    frame = np.asarray(frame)
    where = "frame" if index is None else f"frame {index}"
    if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
        raise ValueError(
            f"{where} must be a uint8 array of shape (H, W, 3), as render_frame returns; "
            f"got dtype {frame.dtype} and shape {frame.shape}."
        )
    return frame


def write_png(frame: np.ndarray, path: str | Path) -> Path:
    """Write one frame (H, W, 3) uint8 as a PNG file; returns the path. Parent folders are created."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(_check_frame(frame)).save(path, format="PNG")
    return path


def write_video(frames: Iterable[np.ndarray], path: str | Path, fps: float = RENDER_FPS) -> Path:
    """Write frames (each (H, W, 3) uint8, all the same shape) as a video; returns the path.

    The suffix picks the format: ``.mp4`` (H.264 through imageio-ffmpeg; frames are streamed, so a
    generator of frames needs no memory for the whole run) or ``.gif`` (Pillow, looping).
    ``fps`` defaults to 10, the control rate: the video plays in real time.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValueError(
            f"video path must end in one of {VIDEO_SUFFIXES}, got {str(path)!r}; use write_png for one frame."
        )
    if not fps > 0:
        raise ValueError(f"fps must be a positive number, got {fps!r}.")
    path.parent.mkdir(parents=True, exist_ok=True)
    count = 0
    shape = None

    def checked() -> Iterable[np.ndarray]:
        nonlocal count, shape
        for i, frame in enumerate(frames):
            frame = _check_frame(frame, i)
            if shape is None:
                shape = frame.shape
            elif frame.shape != shape:
                raise ValueError(f"frame {i} has shape {frame.shape}, frame 0 had {shape}; every frame must match.")
            count += 1
            yield frame

    if suffix == ".mp4":
        import imageio.v2 as imageio  # imported here: only video writing needs ffmpeg

        # macro_block_size=2: H.264 in yuv420p needs even sides; imageio pads odd ones.
        with imageio.get_writer(path, format="FFMPEG", fps=fps, codec="libx264", macro_block_size=2) as writer:
            for frame in checked():
                writer.append_data(frame)
        if count == 0:
            path.unlink(missing_ok=True)
    else:
        images = [Image.fromarray(f) for f in checked()]
        if images:
            images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)
    if count == 0:
        raise ValueError("write_video got no frames; pass a non-empty sequence of frames.")
    return path


# ------------------------------------------------------------------------------------------------
# "human" render mode
# ------------------------------------------------------------------------------------------------


def face_render(render_mode: str | None, engine: Engine, viewer: HumanViewer, how_to: str) -> np.ndarray | None:
    """What a single-arena face's ``render()`` does: the frame for "rgb_array", a window for "human".

    ``how_to`` completes the warning given when no render mode was chosen (how to make the env).
    """
    if render_mode is None:
        from gymnasium import logger

        logger.warn(
            f"You are calling render() without a render_mode; pass render_mode='rgb_array' or 'human' {how_to}."
        )
        return None
    frame = render_frame(engine)
    if render_mode == "rgb_array":
        return frame
    viewer.show(frame)
    return None


class HumanViewer:
    """A matplotlib window that shows frames as they come (``render_mode="human"``).

    matplotlib is imported on the first ``show``, so faces that never render in human mode never
    import it, and headless machines are unaffected unless human mode is asked for.
    """

    def __init__(self, title: str = "swarm_envs", fps: float = RENDER_FPS):
        self.title = title
        self.fps = fps
        self._fig = None
        self._image = None

    def show(self, frame: np.ndarray) -> None:
        import matplotlib.pyplot as plt

        if self._fig is None or not plt.fignum_exists(self._fig.number):
            plt.ion()
            self._fig, ax = plt.subplots(figsize=(6, 6))
            self._fig.canvas.manager.set_window_title(self.title)
            ax.set_axis_off()
            self._fig.tight_layout(pad=0)
            self._image = ax.imshow(frame)
        else:
            self._image.set_data(frame)
        self._fig.canvas.draw_idle()
        plt.pause(1.0 / self.fps)  # lets the GUI draw, and paces the run at real time

    def close(self) -> None:
        if self._fig is not None:
            import matplotlib.pyplot as plt

            plt.close(self._fig)
            self._fig = None
            self._image = None
