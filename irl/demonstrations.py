"""Demonstrations: files of desired final robot positions, validated against their mission (SPEC §5).

File format (TOML; the same structure in JSON is read from files ending in ``.json``)::

    # Five demonstrations for the Homing mission: the swarm packed on the home disc.
    mission = "homing"              # the mission the positions are for (its ``name``)
    description = "..."             # optional, free text

    [[demonstrations]]              # one table per demonstration, in order (index 0, 1, ...)
    name = "packed centre"          # optional label
    positions = [                   # the final (x, y) of every robot, metres, one pair per robot
      [0.012, -0.694],
      [0.091, -0.701],
      ...
    ]

Rules a file must follow, checked by :func:`load_demonstrations` (each breach raises one
``DemonstrationError`` naming the file, the demonstration and the robot, and saying what to do):

- ``mission`` names the mission it is loaded for; at least one demonstration;
- every demonstration gives one ``[x, y]`` of finite numbers for each of the mission's robots;
- every robot lies inside the arena, its body (radius 0.035 m) clear of the walls and of the obstacles;
- no two robots overlap (centres at least 0.07 m apart).

Placements are checked with a tolerance of 1 mm, so positions rounded to the millimetre pass.
The robots' order within a demonstration does not matter (features sort them).
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from swarm_envs.errors import DemonstrationError, did_you_mean
from swarm_envs.mission import Mission, Rectangle, load_mission
from swarm_envs.observation import ROBOT_RADIUS

__all__ = ["load_demonstrations", "save_demonstrations", "shipped_demonstrations", "validate_demonstrations"]

TOLERANCE = 1e-3  # m: how far a placement may break a rule, e.g. after rounding to the millimetre
DEMOS_DIR = resources.files("irl") / "demos"
_TOP_KEYS = ("mission", "description", "demonstrations")
_DEMO_KEYS = ("name", "positions")
_FIX = "Fix the file"


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _demo_lines(text: str) -> list[int]:
    """1-based line numbers of the ``[[demonstrations]]`` headers of a TOML file, to point at them."""
    pattern = re.compile(r"^\s*\[\[\s*demonstrations\s*\]\]")
    return [i + 1 for i, line in enumerate(text.splitlines()) if pattern.match(line)]


class _Where:
    """Names the file and the demonstration (with its line, when known) in error messages."""

    def __init__(self, source: str, lines: list[int]):
        self.source = source
        self.lines = lines

    def demo(self, i: int) -> str:
        line = f" (line {self.lines[i]})" if i < len(self.lines) else ""
        return f"{self.source}: demonstration {i}{line}"


def _mission(mission: Mission | str | Path) -> Mission:
    return mission if isinstance(mission, Mission) else load_mission(mission)


def _parse(path: Path) -> tuple[dict[str, Any], list[int]]:
    if not path.is_file():
        raise DemonstrationError(
            f"Demonstration file {str(path)!r} does not exist. Give the path of a .toml (or .json) file, or use "
            "irl.shipped_demonstrations(mission_name) for the shipped ones."
        )
    text = path.read_text()
    try:
        if path.suffix.lower() == ".json":
            data, lines = json.loads(text), []
        else:
            data, lines = tomllib.loads(text), _demo_lines(text)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError) as e:
        kind = "JSON" if path.suffix.lower() == ".json" else "TOML"
        raise DemonstrationError(f"{path}: not valid {kind}: {e}. See irl/demos/README.md for the format.") from None
    if not isinstance(data, dict):
        raise DemonstrationError(f"{path}: the file must hold a table with keys {list(_TOP_KEYS)}.")
    return data, lines


def load_demonstrations(path: str | Path, mission: Mission | str | Path) -> np.ndarray:
    """Read and validate a demonstration file for ``mission`` (a Mission, a shipped name or a file).

    Returns:
        demos : ndarray of shape (n_demos, N, 2), float64: demonstration d puts robot j at demos[d, j].

    Raises:
        DemonstrationError: one message naming the file, the demonstration and the robot at fault.
    """
    path = Path(path)
    mission = _mission(mission)
    data, lines = _parse(path)
    where = _Where(str(path), lines)
    if not data:
        raise DemonstrationError(
            f'{path}: the file is empty. It must hold mission = "{mission.name}" and one [[demonstrations]] table '
            "per demonstration (see irl/demos/README.md)."
        )
    for key in data:
        if key not in _TOP_KEYS:
            raise DemonstrationError(
                f"{path}: unknown key {key!r}.{did_you_mean(key, _TOP_KEYS)} Allowed keys: {', '.join(_TOP_KEYS)}."
            )
    if "mission" not in data:
        raise DemonstrationError(f"{path}: the key 'mission' is missing; add mission = \"{mission.name}\" at the top.")
    if data["mission"] != mission.name:
        raise DemonstrationError(
            f"{path}: the file holds demonstrations for mission {data['mission']!r}, not for {mission.name!r}. "
            f"Load it with mission {data['mission']!r}, or give the demonstrations of {mission.name!r}."
        )
    raw = data.get("demonstrations")
    if not raw:
        raise DemonstrationError(
            f"{path}: the file holds no demonstrations. Add at least one [[demonstrations]] table with "
            f"positions = [[x, y], ...], one pair for each of the {mission.swarm_size} robots."
        )
    if not isinstance(raw, list):
        raise DemonstrationError(f"{path}: 'demonstrations' must be a list of tables ([[demonstrations]] in TOML).")
    demos = np.empty((len(raw), mission.swarm_size, 2))
    for i, d in enumerate(raw):
        demos[i] = _read_demo(d, i, mission, where)
    validate_demonstrations(demos, mission, source=str(path), lines=lines)
    return demos


def _read_demo(d: Any, i: int, mission: Mission, where: _Where) -> np.ndarray:
    at = where.demo(i)
    if not isinstance(d, dict):
        raise DemonstrationError(f"{at}: must be a table with 'positions' (and optionally 'name').")
    for key in d:
        if key not in _DEMO_KEYS:
            raise DemonstrationError(
                f"{at}: unknown key {key!r}.{did_you_mean(key, _DEMO_KEYS)} Allowed keys: {', '.join(_DEMO_KEYS)}."
            )
    if "name" in d and not isinstance(d["name"], str):
        raise DemonstrationError(f"{at}: 'name' must be a string, got {d['name']!r}.")
    pos = d.get("positions")
    if not isinstance(pos, list):
        raise DemonstrationError(f"{at}: 'positions' is missing or not a list; give positions = [[x, y], ...].")
    n = mission.swarm_size
    if len(pos) != n:
        raise DemonstrationError(
            f"{at}: has {len(pos)} robots, but mission {mission.name!r} has {n}. "
            f"Give exactly one [x, y] for each of the {n} robots."
        )
    for j, xy in enumerate(pos):
        if not (isinstance(xy, list) and len(xy) == 2 and all(_is_number(v) for v in xy)):
            raise DemonstrationError(
                f"{at}, robot {j}: the position must be a pair of finite numbers [x, y] in metres; got {xy!r}."
            )
    return np.asarray(pos, dtype=float)


def validate_demonstrations(
    demos: np.ndarray, mission: Mission | str | Path, *, source: str = "<demonstrations>", lines: Sequence[int] = ()
) -> np.ndarray:
    """Check that demos (n_demos, N, 2) could be real final positions in ``mission``; return them as floats.

    Raises DemonstrationError (naming ``source``, the demonstration and the robot) when the shape is
    wrong, a value is not a finite number, a robot is outside the arena or inside an obstacle, or
    two robots overlap.
    """
    mission = _mission(mission)
    where = _Where(source, list(lines))
    n = mission.swarm_size
    demos = np.asarray(demos, dtype=float)
    if demos.ndim == 2:
        demos = demos[None]
    if demos.ndim != 3 or demos.shape[-1] != 2 or demos.shape[0] == 0:
        raise DemonstrationError(
            f"{source}: demonstrations must be an array of shape (n_demos, {n}, 2) with n_demos >= 1; "
            f"got shape {demos.shape}."
        )
    if demos.shape[1] != n:
        raise DemonstrationError(
            f"{where.demo(0)}: has {demos.shape[1]} robots, but mission {mission.name!r} has {n}. "
            f"Give exactly one (x, y) for each of the {n} robots."
        )
    r = ROBOT_RADIUS
    for i, demo in enumerate(demos):
        at = where.demo(i)
        bad = ~np.isfinite(demo).all(-1)
        if bad.any():
            j = int(np.argmax(bad))
            raise DemonstrationError(
                f"{at}, robot {j}: the position {demo[j].tolist()} is not a pair of finite numbers; "
                "give [x, y] in metres."
            )
        inside = mission.arena.contains(demo, margin=r - TOLERANCE)
        if not inside.all():
            j = int(np.argmin(inside))
            raise DemonstrationError(
                f"{at}, robot {j}: ({demo[j, 0]:.3f}, {demo[j, 1]:.3f}) is outside the arena or closer than the "
                f"robot's radius ({r} m) to a wall (walls {mission.arena.apothem} m from the centre). "
                "Move the robot inside the arena."
            )
        for k, o in enumerate(mission.obstacles):
            grown = Rectangle(o.center, (o.size[0] + 2 * (r - TOLERANCE), o.size[1] + 2 * (r - TOLERANCE)), "", o.angle)
            hit = grown.contains(demo)
            if hit.any():
                j = int(np.argmax(hit))
                raise DemonstrationError(
                    f"{at}, robot {j}: ({demo[j, 0]:.3f}, {demo[j, 1]:.3f}) overlaps obstacle {k} "
                    f"(centre {list(o.center)}, size {list(o.size)}). Move the robot off the obstacle."
                )
        dist = np.linalg.norm(demo[:, None] - demo[None], axis=-1)
        dist[np.arange(n), np.arange(n)] = np.inf
        close = dist < 2 * r - TOLERANCE
        if close.any():
            j, k = sorted(int(v) for v in np.unravel_index(np.argmax(close), close.shape))
            raise DemonstrationError(
                f"{at}, robot {j}: overlaps robot {k} (centres {dist[j, k]:.3f} m apart; robots are discs of radius "
                f"{r} m, so centres must be at least {2 * r:.3f} m apart). Move one of them."
            )
    return demos


def save_demonstrations(
    path: str | Path,
    demos: np.ndarray,
    mission: Mission | str | Path,
    *,
    names: Sequence[str] | None = None,
    description: str = "",
    comment: str = "",
    decimals: int = 4,
) -> Path:
    """Validate demos (n_demos, N, 2) for ``mission`` and write them in the format above.

    TOML unless ``path`` ends in ``.json``. ``names`` labels each demonstration; ``comment`` (TOML
    only) is written as ``#`` lines at the top; positions are rounded to ``decimals`` places
    (default 0.1 mm). The written file is read back and validated, so it always loads.
    """
    path = Path(path)
    mission = _mission(mission)
    demos = validate_demonstrations(np.round(np.asarray(demos, dtype=float), decimals), mission, source=str(path))
    if names is not None and len(names) != len(demos):
        raise DemonstrationError(f"save_demonstrations: {len(names)} names for {len(demos)} demonstrations.")
    if path.suffix.lower() == ".json":
        data: dict[str, Any] = {"mission": mission.name}
        if description:
            data["description"] = description
        data["demonstrations"] = [
            {**({"name": names[i]} if names is not None else {}), "positions": d.tolist()} for i, d in enumerate(demos)
        ]
        path.write_text(json.dumps(data, indent=1) + "\n")
    else:
        out = [f"# {line}".rstrip() for line in comment.splitlines()]
        out.append(f"mission = {json.dumps(mission.name)}")
        if description:
            out.append(f"description = {json.dumps(description)}")
        for i, d in enumerate(demos):
            out += ["", "[[demonstrations]]"]
            if names is not None:
                out.append(f"name = {json.dumps(names[i])}")
            out.append("positions = [")
            out += [f"  [{x:.{decimals}f}, {y:.{decimals}f}]," for x, y in d]
            out.append("]")
        path.write_text("\n".join(out) + "\n")
    load_demonstrations(path, mission)
    return path


def shipped_demonstrations(mission_name: str) -> Path:
    """The path of the five demonstrations shipped for a mission ("homing", "aac", "sac", "cfa").

    Load them with ``load_demonstrations(shipped_demonstrations("aac"), "aac")``. How they were made:
    ``irl/demos/README.md`` and ``irl/demos/make_demos.py``.
    """
    names = sorted(p.name.rsplit(".", 1)[0] for p in DEMOS_DIR.iterdir() if p.name.endswith(".toml"))
    key = str(mission_name).lower()
    if key not in names:
        raise DemonstrationError(
            f"No demonstrations ship for mission {mission_name!r}; they ship for: {', '.join(names)}."
            f"{did_you_mean(key, names)} For your own mission, write a demonstration file (irl/demos/README.md)."
        )
    return Path(str(DEMOS_DIR / f"{key}.toml"))
