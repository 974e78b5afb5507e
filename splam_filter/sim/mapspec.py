"""The in-memory form of a map file (see docs/MAPS.md for the TOML format).

Plain frozen dataclasses; parsing and validation live in
:mod:`splam_filter.sim.maps`.  World frame: metres, x east, y north, z up,
origin at the lower-left corner of the world rectangle.  Degrees appear only
in the file (start yaw); in memory angles are radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field

#: texture classes a surface may have; anything else must be a path to an image file
TEXTURE_CLASSES = ("rich", "sparse", "plain")


@dataclass(frozen=True)
class Texture:
    """A surface texture: a class name (``rich``/``sparse``/``plain``) or an image path.

    ``seed``: the seed its pattern is generated from (unique per surface in a map).
    """

    kind: str  # "rich" | "sparse" | "plain" | "image"
    image_path: str | None = None
    seed: int = 0


@dataclass(frozen=True)
class Wall:
    """A wall: the line segment (x0, y0)-(x1, y1) on the floor, extruded to ``height_m``."""

    x0: float
    y0: float
    x1: float
    y1: float
    thickness_m: float
    height_m: float
    texture: Texture


@dataclass(frozen=True)
class Box:
    """An axis-aligned box obstacle (before ``yaw_rad``) centred at (x, y) on the floor."""

    x: float
    y: float
    size_x_m: float
    size_y_m: float
    height_m: float
    yaw_rad: float
    texture: Texture


@dataclass(frozen=True)
class Light:
    x: float
    y: float
    z: float
    intensity: float = 0.7  # diffuse, 0..1


@dataclass(frozen=True)
class Task:
    """A named navigation task: start pose and goal."""

    name: str
    start_x: float
    start_y: float
    start_yaw_rad: float
    goal_x: float
    goal_y: float
    goal_tolerance_m: float


@dataclass(frozen=True)
class MapSpec:
    name: str
    size_x_m: float
    size_y_m: float
    walls: tuple[Wall, ...]
    boxes: tuple[Box, ...]
    lights: tuple[Light, ...]
    tasks: tuple[Task, ...]
    floor: Texture
    ceiling: Texture | None = None
    seed: int = 0
    source: str = "<memory>"  # the file it was loaded from
    description: str = ""
    metadata: dict = field(default_factory=dict, compare=False, hash=False)
