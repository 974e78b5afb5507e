"""Map files: parse and validate the TOML map format into a :class:`MapSpec`.

The format is documented in ``docs/MAPS.md``.  Every problem with a file is
reported as a :class:`~splam_filter.core.errors.MapFileError` naming the file,
the field (``walls[3].segment``, ``tasks.default.start``, ...), the problem and
the fix; bad input never escapes as another exception.

Built-in maps live in ``splam_filter/data/maps/<name>.toml``; :func:`load_map`
accepts their name or a path to any ``.toml`` file.
"""

from __future__ import annotations

import difflib
import math
import os
import re
import tomllib
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from splam_filter.core.errors import MapFileError
from splam_filter.core.robot import ROBOT_RADIUS_M as _ROBOT_RADIUS_M
from splam_filter.sim.mapspec import TEXTURE_CLASSES, Box, Light, MapSpec, Task, Texture, Wall

#: robot radius (m) used for the start/goal clearance check: the one value of :mod:`splam_filter.core.robot`
ROBOT_RADIUS_M = _ROBOT_RADIUS_M
#: the only format version so far
FORMAT_VERSION = 1
#: image files a texture may name
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp")

#: surface indices (see :func:`texture_seed`): floor, ceiling, then walls and boxes in file order
FLOOR_SURFACE = 0
CEILING_SURFACE = 1
WALL_SURFACE_BASE = 16
BOX_SURFACE_BASE = 32768
_SEED_STRIDE = 65536
_MAX_WALLS = BOX_SURFACE_BASE - WALL_SURFACE_BASE
_MAX_BOXES = _SEED_STRIDE - BOX_SURFACE_BASE
_MAX_SEED = 2**31 - 1

_BUILTIN_DIR = Path(__file__).resolve().parents[1] / "data" / "maps"
_TASK_NAME = re.compile(r"^[A-Za-z0-9_-]+$")

# key -> (required, default); defaults documented in docs/MAPS.md
_TOP_KEYS = ("map", "defaults", "floor", "ceiling", "walls", "boxes", "lights", "tasks")
_MAP_KEYS = ("name", "description", "size", "seed", "format_version")
_DEFAULTS = {
    "wall_thickness_m": 0.15,
    "wall_height_m": 2.5,
    "wall_texture": "rich",
    "box_height_m": 1.0,
    "box_texture": "rich",
    "goal_tolerance_m": 0.3,
}
_SURFACE_KEYS = ("texture",)
_WALL_KEYS = ("segment", "thickness_m", "height_m", "texture")
_BOX_KEYS = ("center", "size", "height_m", "yaw_deg", "texture")
_LIGHT_KEYS = ("position", "intensity")
_TASK_KEYS = ("start", "goal", "tolerance_m", "description")
_DEFAULT_FLOOR = "sparse"
_DEFAULT_LIGHT_INTENSITY = 0.7


def texture_seed(map_seed: int, surface_index: int) -> int:
    """Seed of a surface's texture: ``map_seed * 65536 + surface_index``.

    Surface indices: floor 0, ceiling 1, wall ``i`` -> ``16 + i``, box ``j`` ->
    ``32768 + j`` (so adding a box never changes a wall's seed).  Unique per
    surface within a map and deterministic.
    """
    return int(map_seed) * _SEED_STRIDE + int(surface_index)


# ------------------------------------------------------------------ lookup
def list_maps() -> list[str]:
    """Names of the built-in maps (sorted)."""
    return sorted(p.stem for p in _BUILTIN_DIR.glob("*.toml"))


def builtin_map_path(name: str) -> Path:
    """Path of the built-in map ``name``; :class:`MapFileError` listing the known names otherwise."""
    p = _BUILTIN_DIR / f"{name}.toml"
    if not isinstance(name, str) or not _TASK_NAME.match(name) or not p.is_file():
        known = list_maps()
        close = difflib.get_close_matches(str(name), known, n=1)
        hint = f"did you mean '{close[0]}'? " if close else ""
        raise MapFileError(
            str(name),
            "name",
            f"unknown map name '{name}'",
            f"{hint}use one of the built-in maps ({', '.join(known)}) or a path to a .toml file",
        )
    return p


def load_map(name_or_path: str | os.PathLike) -> MapSpec:
    """Load a built-in map by name (``training``, ``map1``, ...) or a map file by path."""
    if isinstance(name_or_path, os.PathLike):
        return _load_file(Path(name_or_path))
    s = str(name_or_path)
    looks_like_path = s.endswith(".toml") or "/" in s or os.sep in s
    if looks_like_path or (s not in list_maps() and Path(s).is_file()):
        return _load_file(Path(s))
    return _load_file(builtin_map_path(s))


def validate_map(path: str | os.PathLike) -> MapSpec:
    """Validate a map file (or built-in name): return its :class:`MapSpec` or raise :class:`MapFileError`."""
    return load_map(path)


def get_task(spec: MapSpec, name: str) -> Task:
    """The task ``name`` of a map; :class:`MapFileError` listing the map's tasks otherwise."""
    for t in spec.tasks:
        if t.name == name:
            return t
    names = [t.name for t in spec.tasks]
    close = difflib.get_close_matches(str(name), names, n=1)
    hint = f"did you mean '{close[0]}'? " if close else ""
    raise MapFileError(
        spec.source, f"tasks.{name}", f"map '{spec.name}' has no task '{name}'", f"{hint}use one of: {', '.join(names) or '(none)'}"
    )


def describe_map(spec: MapSpec) -> str:
    """A few lines for ``maps show``: size, walls by texture class, boxes, lights, tasks."""
    kinds = Counter(w.texture.kind for w in spec.walls)
    order = [k for k in (*TEXTURE_CLASSES, "image") if kinds.get(k)]
    wall_len = Counter()
    for w in spec.walls:
        wall_len[w.texture.kind] += w.length_m
    walls = ", ".join(f"{kinds[k]} {k} ({wall_len[k]:.1f} m)" for k in order) or "none"
    lines = [
        f"map '{spec.name}': {spec.size_x_m:g} m x {spec.size_y_m:g} m, seed {spec.seed}  ({spec.source})",
    ]
    if spec.description:
        lines.append(f"  {spec.description}")
    lines += [
        f"  walls: {len(spec.walls)} [{walls}]",
        f"  boxes: {len(spec.boxes)}; lights: {len(spec.lights)}; floor: {spec.floor.kind}"
        + (f"; ceiling: {spec.ceiling.kind}" if spec.ceiling else ""),
        f"  tasks: {len(spec.tasks)}",
    ]
    for t in spec.tasks:
        lines.append(
            f"    {t.name}: start ({t.start_x:g}, {t.start_y:g}, {math.degrees(t.start_yaw_rad):g} deg)"
            f" -> goal ({t.goal_x:g}, {t.goal_y:g}) +- {t.goal_tolerance_m:g} m"
        )
    return "\n".join(lines)


# ----------------------------------------------------------------- parsing
def _load_file(path: Path) -> MapSpec:
    file = str(path)
    if not path.is_file():
        raise MapFileError(
            file, "<file>", "the map file does not exist (or is not a file)", f"check the path, or use a built-in map name ({', '.join(list_maps())})"
        )
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise MapFileError(file, "<file>", f"cannot read the file ({e.strerror})", "check the file's permissions") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise MapFileError(file, "<file>", f"not UTF-8 text (byte {e.start})", "save the map file as UTF-8 TOML") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise _syntax_error(file, str(e)) from None
    try:
        return _Parser(file, path.resolve().parent).parse(data)
    except MapFileError:
        raise
    except Exception as e:  # a loader bug must still not leak a bare traceback to a user
        raise MapFileError(
            file, "<unknown>", f"unexpected {type(e).__name__} while reading the map: {e}", "this is a loader bug; please report it with the file"
        ) from e


def _syntax_error(file: str, msg: str) -> MapFileError:
    m = re.search(r"\(at line (\d+), column (\d+)\)", msg)
    where = f"line {m.group(1)}" if m else "<syntax>"
    dup = re.search(r"Cannot declare \((.*)\) twice", msg)
    if dup:
        parts = [p.strip().strip("'\"") for p in dup.group(1).split(",") if p.strip()]
        field = ".".join(parts)
        if len(parts) == 2 and parts[0] == "tasks":
            return MapFileError(
                file, field, f"duplicate task name '{parts[1]}' ({where})", "give every [tasks.<name>] table a unique name"
            )
        return MapFileError(file, field, f"table declared twice ({where})", "merge the two tables into one")
    return MapFileError(
        file,
        where,
        f"TOML syntax error: {msg}",
        "correct the TOML at that line (strings need quotes, arrays are [a, b], one key = value per line)",
    )


def _kind(v: Any) -> str:
    if isinstance(v, bool):
        return "a boolean"
    if isinstance(v, (int, float)):
        return "a number"
    if isinstance(v, str):
        return "a string"
    if isinstance(v, list):
        return "an array"
    if isinstance(v, dict):
        return "a table"
    return type(v).__name__


class _Parser:
    def __init__(self, file: str, folder: Path) -> None:
        self.file = file
        self.folder = folder
        self.seed = 0

    # -- primitives
    def err(self, field: str, problem: str, fix: str) -> MapFileError:
        return MapFileError(self.file, field, problem, fix)

    def table(self, v: Any, field: str) -> dict:
        if not isinstance(v, dict):
            raise self.err(field, f"expected a table, got {_kind(v)}", f"write it as a [{field}] table")
        return v

    def keys(self, tab: dict, allowed: tuple[str, ...], where: str) -> None:
        for k in tab:
            if k not in allowed:
                close = difflib.get_close_matches(k, allowed, n=1, cutoff=0.5)
                hint = f"did you mean '{close[0]}'? " if close else ""
                field = f"{where}.{k}" if where else k
                raise self.err(field, f"unknown key '{k}'", f"{hint}valid keys here: {', '.join(allowed)}")

    def required(self, tab: dict, key: str, where: str, example: str) -> Any:
        if key not in tab:
            raise self.err(f"{where}.{key}", "missing required field", f"add e.g. {key} = {example}")
        return tab[key]

    def number(self, v: Any, field: str, *, positive: bool = False, nonneg: bool = False) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.err(field, f"expected a number, got {_kind(v)} {v!r}", "write a plain number such as 1.5 (no quotes)")
        try:
            x = float(v)
        except OverflowError:
            x = math.inf
        if not math.isfinite(x):
            raise self.err(field, f"must be finite, got {v!r}", "replace nan/inf with a finite number")
        if positive and x <= 0:
            raise self.err(field, f"must be > 0, got {v!r}", "use a positive value (metres)")
        if nonneg and x < 0:
            raise self.err(field, f"must be >= 0, got {v!r}", "use a value >= 0")
        return x

    def vector(self, v: Any, field: str, n: int, names: str) -> list[float]:
        if not isinstance(v, list) or len(v) != n:
            got = f"{len(v)} values" if isinstance(v, list) else f"{_kind(v)} {v!r}"
            raise self.err(field, f"expected an array of {n} numbers [{names}], got {got}", f"write {field.split('.')[-1]} = [{names}]")
        return [self.number(x, f"{field}[{i}]") for i, x in enumerate(v)]

    def string(self, v: Any, field: str) -> str:
        if not isinstance(v, str):
            raise self.err(field, f"expected a string, got {_kind(v)} {v!r}", 'put the value in double quotes, e.g. "text"')
        return v

    def texture(self, v: Any, field: str, surface: int) -> Texture:
        s = self.string(v, field)
        seed = texture_seed(self.seed, surface)
        if s in TEXTURE_CLASSES:
            return Texture(kind=s, seed=seed)
        looks_like_path = "/" in s or "\\" in s or Path(s).suffix != ""
        if not looks_like_path:
            close = difflib.get_close_matches(s, TEXTURE_CLASSES, n=1, cutoff=0.5)
            hint = f"did you mean '{close[0]}'? " if close else ""
            raise self.err(
                field,
                f"unknown texture class '{s}'",
                f"{hint}use one of {', '.join(TEXTURE_CLASSES)}, or a path to an image file ({', '.join(IMAGE_SUFFIXES)})",
            )
        p = Path(s).expanduser()
        if not p.is_absolute():
            p = self.folder / p
        if p.suffix.lower() not in IMAGE_SUFFIXES:
            raise self.err(field, f"texture image '{s}' is not a supported image type", f"use a {', '.join(IMAGE_SUFFIXES)} file")
        if not p.is_file():
            raise self.err(
                field,
                f"texture image file not found: {p}",
                "check the path (relative paths are resolved against the map file's folder)",
            )
        return Texture(kind="image", image_path=str(p.resolve()), seed=seed)

    # -- sections
    def parse(self, data: dict) -> MapSpec:
        self.keys(data, _TOP_KEYS, "")
        if "map" not in data:
            raise self.err("map", "missing required table [map]", 'start the file with [map] name = "..." size = [x, y]')
        m = self.table(data["map"], "map")
        self.keys(m, _MAP_KEYS, "map")
        version = m.get("format_version", FORMAT_VERSION)
        if isinstance(version, bool) or not isinstance(version, int) or version != FORMAT_VERSION:
            raise self.err("map.format_version", f"unsupported format version {version!r}", f"use format_version = {FORMAT_VERSION}")
        name = self.string(self.required(m, "name", "map", '"my_map"'), "map.name")
        if not name.strip():
            raise self.err("map.name", "must not be empty", 'give the map a name, e.g. name = "lab"')
        description = self.string(m.get("description", ""), "map.description")
        sx, sy = self.vector(self.required(m, "size", "map", "[10.0, 8.0]"), "map.size", 2, "size_x_m, size_y_m")
        for i, v in enumerate((sx, sy)):
            if v <= 0:
                raise self.err(f"map.size[{i}]", f"world size must be > 0 m, got {v:g}", "use a positive size in metres")
        seed_v = m.get("seed", 0)
        if isinstance(seed_v, bool) or not isinstance(seed_v, int) or not (0 <= seed_v <= _MAX_SEED):
            raise self.err("map.seed", f"expected an integer in [0, {_MAX_SEED}], got {seed_v!r}", "use e.g. seed = 7")
        self.seed = seed_v
        self.size = (sx, sy)

        d = dict(_DEFAULTS)
        if "defaults" in data:
            dt = self.table(data["defaults"], "defaults")
            self.keys(dt, tuple(_DEFAULTS), "defaults")
            for k, v in dt.items():
                if k.endswith("_texture"):
                    self.texture(v, f"defaults.{k}", 0)  # validate early
                    d[k] = v
                else:
                    d[k] = self.number(v, f"defaults.{k}", positive=True)

        floor = self.surface(data, "floor", FLOOR_SURFACE, _DEFAULT_FLOOR)
        ceiling = self.surface(data, "ceiling", CEILING_SURFACE, None)
        walls = self.walls(data.get("walls", []), d)
        boxes = self.boxes(data.get("boxes", []), d)
        lights = self.lights(data.get("lights", None), walls)
        tasks, descriptions = self.tasks(data.get("tasks", {}), d, walls, boxes)
        return MapSpec(
            name=name,
            size_x_m=sx,
            size_y_m=sy,
            walls=walls,
            boxes=boxes,
            lights=lights,
            tasks=tasks,
            floor=floor,
            ceiling=ceiling,
            seed=self.seed,
            source=self.file,
            description=description,
            metadata={"format_version": FORMAT_VERSION, "task_descriptions": descriptions, "robot_radius_m": ROBOT_RADIUS_M},
        )

    def surface(self, data: dict, key: str, index: int, default: str | None) -> Texture | None:
        if key not in data:
            return None if default is None else Texture(kind=default, seed=texture_seed(self.seed, index))
        t = self.table(data[key], key)
        self.keys(t, _SURFACE_KEYS, key)
        return self.texture(self.required(t, "texture", key, '"plain"'), f"{key}.texture", index)

    def array_of_tables(self, v: Any, key: str) -> list[dict]:
        if not isinstance(v, list) or not all(isinstance(x, dict) for x in v):
            raise self.err(key, f"expected an array of tables, got {_kind(v)}", f"write each entry as a [[{key}]] table")
        return v

    def inside(self, x: float, y: float, field: str, what: str, fix: str) -> None:
        eps = 1e-9
        if not (-eps <= x <= self.size[0] + eps and -eps <= y <= self.size[1] + eps):
            raise self.err(
                field,
                f"{what} ({x:g}, {y:g}) is outside the world [0, {self.size[0]:g}] x [0, {self.size[1]:g}] m",
                fix,
            )

    def walls(self, v: Any, d: dict) -> tuple[Wall, ...]:
        items = self.array_of_tables(v, "walls")
        if len(items) > _MAX_WALLS:
            raise self.err("walls", f"too many walls ({len(items)} > {_MAX_WALLS})", "merge collinear walls")
        out = []
        for i, w in enumerate(items):
            f = f"walls[{i}]"
            self.keys(w, _WALL_KEYS, f)
            x0, y0, x1, y1 = self.vector(self.required(w, "segment", f, "[0.0, 0.0, 5.0, 0.0]"), f"{f}.segment", 4, "x0, y0, x1, y1")
            if math.hypot(x1 - x0, y1 - y0) < 1e-6:
                raise self.err(f"{f}.segment", "the wall has zero length (both end points coincide)", "give the wall two distinct end points")
            for px, py in ((x0, y0), (x1, y1)):
                self.inside(px, py, f"{f}.segment", "wall end point", "keep wall end points inside the world (or enlarge map.size)")
            thick = self.number(w.get("thickness_m", d["wall_thickness_m"]), f"{f}.thickness_m", positive=True)
            height = self.number(w.get("height_m", d["wall_height_m"]), f"{f}.height_m", positive=True)
            tex = self.texture(w.get("texture", d["wall_texture"]), f"{f}.texture", WALL_SURFACE_BASE + i)
            out.append(Wall(x0, y0, x1, y1, thick, height, tex))
        return tuple(out)

    def boxes(self, v: Any, d: dict) -> tuple[Box, ...]:
        items = self.array_of_tables(v, "boxes")
        if len(items) > _MAX_BOXES:
            raise self.err("boxes", f"too many boxes ({len(items)} > {_MAX_BOXES})", "use fewer boxes")
        out = []
        for j, b in enumerate(items):
            f = f"boxes[{j}]"
            self.keys(b, _BOX_KEYS, f)
            x, y = self.vector(self.required(b, "center", f, "[2.0, 3.0]"), f"{f}.center", 2, "x, y")
            sx, sy = self.vector(self.required(b, "size", f, "[0.6, 0.6]"), f"{f}.size", 2, "size_x_m, size_y_m")
            for k, s in enumerate((sx, sy)):
                if s <= 0:
                    raise self.err(f"{f}.size[{k}]", f"box size must be > 0 m, got {s:g}", "use a positive size in metres")
            height = self.number(b.get("height_m", d["box_height_m"]), f"{f}.height_m", positive=True)
            yaw = math.radians(self.number(b.get("yaw_deg", 0.0), f"{f}.yaw_deg"))
            c, s = math.cos(yaw), math.sin(yaw)
            for ux, uy in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
                px = x + c * ux * sx / 2 - s * uy * sy / 2
                py = y + s * ux * sx / 2 + c * uy * sy / 2
                self.inside(px, py, f"{f}.center", "box corner", "move or shrink the box so it lies inside the world")
            tex = self.texture(b.get("texture", d["box_texture"]), f"{f}.texture", BOX_SURFACE_BASE + j)
            out.append(Box(x, y, sx, sy, height, yaw, tex))
        return tuple(out)

    def lights(self, v: Any, walls: tuple[Wall, ...]) -> tuple[Light, ...]:
        if v is None:
            return default_lights(self.size[0], self.size[1], walls)
        items = self.array_of_tables(v, "lights")
        out = []
        for k, li in enumerate(items):
            f = f"lights[{k}]"
            self.keys(li, _LIGHT_KEYS, f)
            x, y, z = self.vector(self.required(li, "position", f, "[3.0, 4.0, 2.4]"), f"{f}.position", 3, "x, y, z")
            if z <= 0:
                raise self.err(f"{f}.position[2]", f"light height must be > 0 m, got {z:g}", "put the light above the floor")
            inten = self.number(li.get("intensity", _DEFAULT_LIGHT_INTENSITY), f"{f}.intensity", nonneg=True)
            if inten > 1:
                raise self.err(f"{f}.intensity", f"must be in [0, 1], got {inten:g}", "use a diffuse intensity between 0 and 1")
            out.append(Light(x, y, z, inten))
        return tuple(out)

    def tasks(self, v: Any, d: dict, walls, boxes) -> tuple[tuple[Task, ...], dict[str, str]]:
        if not isinstance(v, dict):
            raise self.err("tasks", f"expected a table of named tasks, got {_kind(v)}", "write each task as a [tasks.<name>] table")
        tab = v
        rects = np.asarray([w.footprint() for w in walls] + [b.footprint() for b in boxes], dtype=float).reshape(-1, 5)
        out, descriptions = [], {}
        for name, t in tab.items():
            f = f"tasks.{name}"
            if not _TASK_NAME.match(name):
                raise self.err(f, f"invalid task name '{name}'", "use letters, digits, '_' and '-' only")
            t = self.table(t, f)
            self.keys(t, _TASK_KEYS, f)
            sx, sy, syaw = self.vector(self.required(t, "start", f, "[1.0, 1.0, 0.0]"), f"{f}.start", 3, "x, y, yaw_deg")
            gx, gy = self.vector(self.required(t, "goal", f, "[5.0, 5.0]"), f"{f}.goal", 2, "x, y")
            tol = self.number(t.get("tolerance_m", d["goal_tolerance_m"]), f"{f}.tolerance_m", positive=True)
            descriptions[name] = self.string(t.get("description", ""), f"{f}.description")
            for what, (px, py) in (("start", (sx, sy)), ("goal", (gx, gy))):
                self.task_point(f"{f}.{what}", what, px, py, rects, len(walls))
            out.append(Task(name, sx, sy, math.radians(syaw), gx, gy, tol))
        return tuple(out), descriptions


    def task_point(self, field: str, what: str, px: float, py: float, rects: np.ndarray, n_walls: int) -> None:
        from splam_filter.sim.grid import rectangles_distance_m

        r = ROBOT_RADIUS_M
        X, Y = self.size
        outside = f"{what} ({px:g}, {py:g}) is outside the world"
        if not (0.0 <= px <= X and 0.0 <= py <= Y):
            raise self.err(field, f"{outside} [0, {X:g}] x [0, {Y:g}] m", f"move the {what} inside the world")
        dist, idx = rectangles_distance_m(rects, np.array([px, py]))
        if float(dist) < r:
            i = int(idx)
            obst = f"walls[{i}]" if i < n_walls else f"boxes[{i - n_walls}]"
            raise self.err(
                field,
                f"{what} ({px:g}, {py:g}) is inside obstacle {obst} (clearance {float(dist):.3f} m < robot radius {r} m)",
                f"move the {what} at least {r} m away from every wall surface and box",
            )
        if not (r <= px <= X - r and r <= py <= Y - r):
            raise self.err(
                field,
                f"{outside} for a robot of radius {r} m (it must fit in [0, {X:g}] x [0, {Y:g}] m)",
                f"move the {what} at least {r} m inside the world's edge",
            )


def default_lights(size_x_m: float, size_y_m: float, walls: tuple[Wall, ...] = ()) -> tuple[Light, ...]:
    """Lights used when a file lists none: one per cell of a grid of ~7 m cells (at most 3 x 3).

    Height 0.95 x the tallest wall (2.4 m without walls), intensity 0.7.
    """
    nx = min(3, max(1, math.ceil(size_x_m / 7.0)))
    ny = min(3, max(1, math.ceil(size_y_m / 7.0)))
    z = 0.95 * max(w.height_m for w in walls) if walls else 2.4
    return tuple(
        Light((i + 0.5) * size_x_m / nx, (j + 0.5) * size_y_m / ny, round(z, 3), _DEFAULT_LIGHT_INTENSITY)
        for j in range(ny)
        for i in range(nx)
    )
