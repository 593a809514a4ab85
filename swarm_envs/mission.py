"""Missions as data: the file format, its loader and validator.

A mission is a TOML file. The four missions of the paper ship inside the package
(``swarm_envs/missions/*.toml``); ``load_mission("aac")`` loads one by name and
``load_mission("path/to/my_mission.toml")`` loads a user's file. The format is documented in
``swarm_envs/missions/README.md``; every shipped file is a commented example of it.

All lengths are metres, angles degrees in the file (radians inside), durations seconds.
"""

from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from swarm_envs.errors import MissionError, UnknownMissionError, did_you_mean
from swarm_envs.observation import ROBOT_RADIUS

COLORS = {"black": 0.0, "white": 1.0}
FLOOR_GREY = 0.5


@dataclass(frozen=True)
class Circle:
    """A floor patch: a disc."""

    center: tuple[float, float]
    radius: float
    color: str
    name: str = ""

    def contains(self, xy: np.ndarray) -> np.ndarray:
        """Whether points (..., 2) lie inside (boundary included)."""
        d = xy - np.asarray(self.center)
        return (d**2).sum(-1) <= self.radius**2

    def distance(self, xy: np.ndarray) -> np.ndarray:
        """Distance from points (..., 2) to the patch, 0 inside."""
        d = np.linalg.norm(xy - np.asarray(self.center), axis=-1)
        return np.maximum(d - self.radius, 0.0)

    def scaled(self, k: float) -> Circle:
        return dataclasses.replace(self, center=_mul(self.center, k), radius=self.radius * k)


@dataclass(frozen=True)
class Rectangle:
    """A floor patch: a rectangle of ``size`` (width, height) rotated by ``angle`` radians."""

    center: tuple[float, float]
    size: tuple[float, float]
    color: str
    angle: float = 0.0
    name: str = ""

    def _local(self, xy: np.ndarray) -> np.ndarray:
        c, s = math.cos(self.angle), math.sin(self.angle)
        d = xy - np.asarray(self.center)
        return np.stack([d[..., 0] * c + d[..., 1] * s, -d[..., 0] * s + d[..., 1] * c], -1)

    def contains(self, xy: np.ndarray) -> np.ndarray:
        loc = np.abs(self._local(xy))
        return (loc[..., 0] <= self.size[0] / 2) & (loc[..., 1] <= self.size[1] / 2)

    def distance(self, xy: np.ndarray) -> np.ndarray:
        loc = np.abs(self._local(xy)) - np.asarray(self.size) / 2
        return np.linalg.norm(np.maximum(loc, 0.0), axis=-1)

    def corners(self) -> np.ndarray:
        """The 4 corners (4, 2), counter-clockwise."""
        w, h = self.size[0] / 2, self.size[1] / 2
        loc = np.array([[-w, -h], [w, -h], [w, h], [-w, h]])
        c, s = math.cos(self.angle), math.sin(self.angle)
        return np.asarray(self.center) + loc @ np.array([[c, s], [-s, c]])

    def scaled(self, k: float) -> Rectangle:
        return dataclasses.replace(self, center=_mul(self.center, k), size=_mul(self.size, k))


Patch = Circle | Rectangle


@dataclass(frozen=True)
class Obstacle:
    """A wall or box inside the arena: a rectangle of ``size`` rotated by ``angle``, ``height`` tall."""

    center: tuple[float, float]
    size: tuple[float, float]
    height: float
    angle: float = 0.0

    def corners(self) -> np.ndarray:
        return Rectangle(self.center, self.size, "black", self.angle).corners()

    def scaled(self, k: float) -> Obstacle:
        return dataclasses.replace(self, center=_mul(self.center, k), size=_mul(self.size, k))


@dataclass(frozen=True)
class Light:
    position: tuple[float, float, float]
    intensity: float
    on: bool = True


@dataclass(frozen=True)
class Arena:
    """A regular polygon of ``sides`` sides whose walls' inner faces are ``apothem`` from the centre."""

    sides: int = 12
    apothem: float = 1.231
    wall_height: float = 0.08

    @property
    def circumradius(self) -> float:
        return self.apothem / math.cos(math.pi / self.sides)

    @property
    def diameter(self) -> float:
        """The largest distance between two points of the arena (corner to corner)."""
        return (
            2 * self.circumradius if self.sides % 2 == 0 else self.circumradius * (1 + math.cos(math.pi / self.sides))
        )

    @property
    def area(self) -> float:
        return self.sides * self.apothem**2 * math.tan(math.pi / self.sides)

    def vertices(self) -> np.ndarray:
        """Corners (sides, 2), counter-clockwise; a wall's centre lies on the +y axis for even sides."""
        k = np.arange(self.sides)
        a = np.pi / 2 + np.pi / self.sides + 2 * np.pi * k / self.sides
        return self.circumradius * np.stack([np.cos(a), np.sin(a)], -1)

    def contains(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Whether points (..., 2) lie inside, at least ``margin`` from every wall."""
        k = np.arange(self.sides)
        normals_angle = np.pi / 2 + 2 * np.pi * k / self.sides  # outward normals of the walls
        n = np.stack([np.cos(normals_angle), np.sin(normals_angle)], -1)
        return ((xy[..., None, :] * n).sum(-1) <= self.apothem - margin).all(-1)


@dataclass(frozen=True)
class StartRegion:
    """Robots start uniform over a disc of ``radius`` about ``center``, where y >= ``y_min``."""

    radius: float = 1.2
    center: tuple[float, float] = (0.0, 0.0)
    y_min: float = -math.inf
    y_max: float = math.inf


@dataclass(frozen=True)
class Objective:
    """The mission's own objective F.

    ``kind`` is ``"count"`` (robots whose centre lies on ``patch``; ``cumulative`` sums it over
    every control step, otherwise it is read at the end) or ``"coverage"`` (250 - E[d] in cm,
    the mean distance from points of the arena to the nearest robot not on an excluded patch,
    capped at ``cap`` cm).
    """

    kind: str
    patch: int = -1
    cumulative: bool = False
    exclude: tuple[int, ...] = ()
    cap: float = 250.0


@dataclass(frozen=True)
class Mission:
    name: str
    description: str
    arena: Arena
    patches: tuple[Patch, ...]
    obstacles: tuple[Obstacle, ...]
    light: Light | None
    start: StartRegion
    objective: Objective
    swarm_size: int = 20
    duration: float = 180.0
    source: str = field(default="", compare=False)

    @property
    def steps(self) -> int:
        """Control steps in one run (10 per second)."""
        return int(round(self.duration * 10))

    def patch_index(self, name: str) -> int:
        return [p.name for p in self.patches].index(name)

    def scaled(self, swarm_size: int) -> Mission:
        """The same mission with ``swarm_size`` robots, every length scaled to keep the density."""
        k = math.sqrt(swarm_size / self.swarm_size)
        s = self.start
        light = self.light
        if light is not None:
            light = dataclasses.replace(light, position=(*_mul(light.position[:2], k), light.position[2]))
        return dataclasses.replace(
            self,
            name=f"{self.name}-x{swarm_size}",
            swarm_size=swarm_size,
            arena=dataclasses.replace(self.arena, apothem=self.arena.apothem * k),
            patches=tuple(p.scaled(k) for p in self.patches),
            obstacles=tuple(o.scaled(k) for o in self.obstacles),
            light=light,
            start=dataclasses.replace(
                s, radius=s.radius * k, center=_mul(s.center, k), y_min=s.y_min * k, y_max=s.y_max * k
            ),
        )


def _mul(v: tuple[float, ...], k: float) -> tuple[float, ...]:
    return tuple(float(x) * k for x in v)


# --------------------------------------------------------------------------------------------
# Loading and validation
# --------------------------------------------------------------------------------------------

MISSIONS_DIR = resources.files("swarm_envs") / "missions"


def shipped_missions() -> list[str]:
    """Names of the missions that ship with the package."""
    return sorted(p.name[:-5] for p in MISSIONS_DIR.iterdir() if p.name.endswith(".toml"))


def load_mission(name_or_path: str | Path | Mission, **overrides: Any) -> Mission:
    """Load a shipped mission by name (``"aac"``) or a user's mission file by path.

    ``overrides`` replace top-level fields, e.g. ``load_mission("aac", duration=60)``.
    """
    if isinstance(name_or_path, Mission):
        mission = name_or_path
    else:
        text, source = _read(name_or_path)
        mission = _parse(text, source)
    if overrides:
        allowed = {"swarm_size", "duration", "description", "name"}
        bad = set(overrides) - allowed
        if bad:
            key = sorted(bad)[0]
            raise MissionError(
                f"Unknown mission override {key!r}; allowed: {sorted(allowed)}.{did_you_mean(key, sorted(allowed))}"
            )
        mission = dataclasses.replace(mission, **overrides)
        _check_values(mission, mission.source or mission.name, "")
    return mission


def _read(name_or_path: str | Path) -> tuple[str, str]:
    s = str(name_or_path)
    looks_like_path = s.endswith(".toml") or "/" in s or "\\" in s
    if not looks_like_path:
        names = shipped_missions()
        key = s.lower()
        if key in names:
            return (MISSIONS_DIR / f"{key}.toml").read_text(), f"<shipped mission {key}>"
        raise UnknownMissionError(
            f"Unknown mission {s!r}. Shipped missions: {', '.join(names)}.{did_you_mean(key, names)} "
            "To load your own mission, pass the path of its .toml file."
        )
    path = Path(s)
    if not path.is_file():
        raise UnknownMissionError(
            f"Mission file {s!r} does not exist. Shipped missions: {', '.join(shipped_missions())}."
        )
    return path.read_text(), str(path)


# Schema: table -> {key: (type, required)}. "patches" and "obstacles" are arrays of tables.
_NUM = (int, float)
_SCHEMA: dict[str, dict[str, tuple[Any, bool]]] = {
    "": {
        "name": (str, True),
        "description": (str, True),
        "swarm_size": (int, True),
        "duration": (_NUM, True),
        "arena": (dict, True),
        "start": (dict, True),
        "objective": (dict, True),
        "light": (dict, False),
        "patches": (list, False),
        "obstacles": (list, False),
    },
    "arena": {"sides": (int, False), "apothem": (_NUM, True), "wall_height": (_NUM, False)},
    "start": {"radius": (_NUM, True), "center": (list, False), "y_min": (_NUM, False), "y_max": (_NUM, False)},
    "light": {"position": (list, True), "intensity": (_NUM, True), "on": (bool, False)},
    "patches": {
        "name": (str, False),
        "shape": (str, True),
        "color": (str, True),
        "center": (list, True),
        "radius": (_NUM, False),
        "size": (list, False),
        "angle": (_NUM, False),
    },
    "obstacles": {"center": (list, True), "size": (list, True), "height": (_NUM, True), "angle": (_NUM, False)},
    "objective": {
        "kind": (str, True),
        "patch": (str, False),
        "cumulative": (bool, False),
        "exclude": (list, False),
        "cap_cm": (_NUM, False),
    },
}


class _Ctx:
    """Where in the file we are, to name the file, the key and the line in errors."""

    def __init__(self, text: str, source: str):
        self.lines = text.splitlines()
        self.source = source

    def line_of(self, table: str, key: str, index: int = 0) -> int | None:
        start = 0
        if table:
            pattern = re.compile(rf"^\s*\[\[?\s*{re.escape(table)}\s*\]\]?")
            hits = [i for i, line in enumerate(self.lines) if pattern.match(line)]
            if index < len(hits):
                start = hits[index]
        key_re = re.compile(rf"^\s*{re.escape(key)}\s*=")
        for i in range(start, len(self.lines)):
            if i > start and table and self.lines[i].lstrip().startswith("["):
                break
            if not table and self.lines[i].lstrip().startswith("["):
                break
            if key_re.match(self.lines[i]):
                return i + 1
        return start + 1 if table else None

    def fail(self, table: str, key: str, msg: str, index: int = 0) -> MissionError:
        where = f"[{table}]" if table else "top level"
        if table in ("patches", "obstacles"):
            where = f"{table}[{index}]"
        line = self.line_of(table, key, index)
        at = f", line {line}" if line else ""
        return MissionError(f"{self.source}{at}: {where} key {key!r}: {msg}")


def _check_table(ctx: _Ctx, table: str, data: dict, index: int = 0) -> None:
    schema = _SCHEMA[table]
    for key in data:
        if key not in schema:
            raise ctx.fail(
                table, key, f"unknown key.{did_you_mean(key, list(schema))} Allowed keys: {', '.join(schema)}.", index
            )
    for key, (typ, required) in schema.items():
        if key not in data:
            if required:
                raise ctx.fail(table, key, "missing; add it (see swarm_envs/missions/README.md).", index)
            continue
        value = data[key]
        ok = isinstance(value, typ) and not (typ is int and isinstance(value, bool))
        if typ == _NUM:
            ok = isinstance(value, _NUM) and not isinstance(value, bool)
        if not ok:
            tname = "number" if typ == _NUM else typ.__name__
            raise ctx.fail(table, key, f"must be a {tname}, got {value!r}.", index)


def _vec(ctx: _Ctx, table: str, key: str, value: Any, n: int, index: int = 0) -> tuple[float, ...]:
    if not (
        isinstance(value, list)
        and len(value) == n
        and all(isinstance(v, _NUM) and not isinstance(v, bool) for v in value)
    ):
        raise ctx.fail(table, key, f"must be a list of {n} numbers, got {value!r}.", index)
    return tuple(float(v) for v in value)


def _parse(text: str, source: str) -> Mission:
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise MissionError(f"{source}: not valid TOML: {e}") from None
    ctx = _Ctx(text, source)
    _check_table(ctx, "", data)
    for t in ("arena", "start", "objective", "light"):
        if t in data:
            _check_table(ctx, t, data[t])

    a = data["arena"]
    arena = Arena(sides=a.get("sides", 12), apothem=float(a["apothem"]), wall_height=float(a.get("wall_height", 0.08)))
    if arena.sides < 3:
        raise ctx.fail("arena", "sides", f"must be at least 3, got {arena.sides}.")
    if arena.apothem <= 0:
        raise ctx.fail("arena", "apothem", f"must be positive, got {arena.apothem}.")

    patches: list[Patch] = []
    for i, p in enumerate(data.get("patches", [])):
        if not isinstance(p, dict):
            raise ctx.fail("", "patches", "must be an array of tables ([[patches]]).")
        _check_table(ctx, "patches", p, i)
        color = p["color"]
        if color not in COLORS:
            raise ctx.fail("patches", "color", f"must be 'black' or 'white', got {color!r}.", i)
        center = _vec(ctx, "patches", "center", p["center"], 2, i)
        name = p.get("name", f"patch{i}")
        if p["shape"] == "circle":
            if "radius" not in p:
                raise ctx.fail("patches", "radius", "missing; a circle needs a radius.", i)
            if "size" in p or "angle" in p:
                raise ctx.fail(
                    "patches", "size" if "size" in p else "angle", "a circle takes only center and radius.", i
                )
            if p["radius"] <= 0:
                raise ctx.fail("patches", "radius", f"must be positive, got {p['radius']}.", i)
            patch: Patch = Circle(center, float(p["radius"]), color, name)
            far = math.hypot(*center) - patch.radius
        elif p["shape"] == "rectangle":
            if "size" not in p:
                raise ctx.fail("patches", "size", "missing; a rectangle needs size = [width, height].", i)
            if "radius" in p:
                raise ctx.fail("patches", "radius", "a rectangle takes center, size and angle, not radius.", i)
            size = _vec(ctx, "patches", "size", p["size"], 2, i)
            if min(size) <= 0:
                raise ctx.fail("patches", "size", f"width and height must be positive, got {list(size)}.", i)
            patch = Rectangle(center, size, color, math.radians(p.get("angle", 0.0)), name)
            far = float(np.linalg.norm(patch.corners(), axis=1).min())
        else:
            raise ctx.fail("patches", "shape", f"must be 'circle' or 'rectangle', got {p['shape']!r}.", i)
        if not arena.contains(np.asarray(center)) or far > arena.apothem:
            raise ctx.fail("patches", "center", f"the patch lies outside the arena (apothem {arena.apothem} m).", i)
        patches.append(patch)
    names = [p.name for p in patches]
    for i, n in enumerate(names):
        if names.index(n) != i:
            raise ctx.fail("patches", "name", f"duplicate patch name {n!r}; names must be unique.", i)

    obstacles = []
    for i, o in enumerate(data.get("obstacles", [])):
        _check_table(ctx, "obstacles", o, i)
        size = _vec(ctx, "obstacles", "size", o["size"], 2, i)
        if min(size) <= 0:
            raise ctx.fail("obstacles", "size", f"width and height must be positive, got {list(size)}.", i)
        if o["height"] <= 0:
            raise ctx.fail("obstacles", "height", f"must be positive, got {o['height']}.", i)
        ob = Obstacle(
            _vec(ctx, "obstacles", "center", o["center"], 2, i),
            size,
            float(o["height"]),
            math.radians(o.get("angle", 0.0)),
        )
        if not arena.contains(ob.corners()).all():
            raise ctx.fail("obstacles", "center", "the obstacle reaches outside the arena.", i)
        obstacles.append(ob)

    light = None
    if "light" in data:
        li = data["light"]
        light = Light(
            _vec(ctx, "light", "position", li["position"], 3), float(li["intensity"]), bool(li.get("on", True))
        )
        if light.intensity <= 0:
            raise ctx.fail("light", "intensity", f"must be positive, got {light.intensity}.")
        if light.position[2] < 0:
            raise ctx.fail("light", "position", f"the light's height (z) must be >= 0, got {light.position[2]}.")

    s = data["start"]
    start = StartRegion(
        radius=float(s["radius"]),
        center=_vec(ctx, "start", "center", s["center"], 2) if "center" in s else (0.0, 0.0),
        y_min=float(s.get("y_min", -math.inf)),
        y_max=float(s.get("y_max", math.inf)),
    )

    ob = data["objective"]
    kind = ob["kind"]
    if kind == "count":
        if "patch" not in ob:
            raise ctx.fail("objective", "patch", "missing; a count objective names the patch robots must be on.")
        if ob["patch"] not in names:
            raise ctx.fail(
                "objective",
                "patch",
                f"no patch is named {ob['patch']!r}; patches: {names}.{did_you_mean(ob['patch'], names)}",
            )
        for k in ("exclude", "cap_cm"):
            if k in ob:
                raise ctx.fail("objective", k, "only a coverage objective takes this key.")
        objective = Objective("count", patch=names.index(ob["patch"]), cumulative=bool(ob.get("cumulative", False)))
    elif kind == "coverage":
        for k in ("patch", "cumulative"):
            if k in ob:
                raise ctx.fail("objective", k, "only a count objective takes this key.")
        exclude = ob.get("exclude", [])
        for e in exclude:
            if e not in names:
                raise ctx.fail("objective", "exclude", f"no patch is named {e!r}; patches: {names}.")
        objective = Objective(
            "coverage", exclude=tuple(names.index(e) for e in exclude), cap=float(ob.get("cap_cm", 250.0))
        )
    else:
        raise ctx.fail("objective", "kind", f"must be 'count' or 'coverage', got {kind!r}.")

    mission = Mission(
        name=data["name"],
        description=data["description"],
        arena=arena,
        patches=tuple(patches),
        obstacles=tuple(obstacles),
        light=light,
        start=start,
        objective=objective,
        swarm_size=data["swarm_size"],
        duration=float(data["duration"]),
        source=source,
    )
    _check_values(mission, source, text)
    return mission


def _check_values(m: Mission, source: str, text: str) -> None:
    ctx = _Ctx(text, source)
    if m.swarm_size < 1:
        raise ctx.fail("", "swarm_size", f"must be at least 1, got {m.swarm_size}.")
    if not m.duration > 0 or m.steps < 1:
        raise ctx.fail("", "duration", f"must be at least 0.1 s, got {m.duration}.")
    s = m.start
    if s.radius <= 0:
        raise ctx.fail("start", "radius", f"must be positive, got {s.radius}.")
    area = start_region_area(m)
    # Random sequential placement jams near 55 % of the plane; stay well below it.
    capacity = int(0.35 * area / (math.pi * ROBOT_RADIUS**2))
    if m.swarm_size > capacity:
        raise ctx.fail(
            "",
            "swarm_size",
            f"{m.swarm_size} robots do not fit in the start region (about {area:.2f} m^2 free, room for {capacity}); "
            "lower swarm_size or enlarge [start].",
        )


def start_region_area(m: Mission, samples: int = 20000) -> float:
    """Free area of the start region (inside the arena, off obstacles), estimated on a fixed grid."""
    s = m.start
    g = np.linspace(-s.radius, s.radius, int(math.sqrt(samples)))
    xy = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2) + np.asarray(s.center)
    ok = start_region_mask(m, xy)
    return float(ok.mean() * (2 * s.radius) ** 2)


def start_region_mask(m: Mission, xy: np.ndarray) -> np.ndarray:
    """Whether robot centres (..., 2) are valid start positions (ignoring other robots)."""
    s = m.start
    d2 = ((xy - np.asarray(s.center)) ** 2).sum(-1)
    ok = (d2 <= s.radius**2) & (xy[..., 1] >= s.y_min) & (xy[..., 1] <= s.y_max)
    ok &= m.arena.contains(xy, margin=ROBOT_RADIUS)
    for o in m.obstacles:
        grown = Rectangle(o.center, (o.size[0] + 2 * ROBOT_RADIUS, o.size[1] + 2 * ROBOT_RADIUS), "black", o.angle)
        ok &= ~grown.contains(xy)
    return ok
