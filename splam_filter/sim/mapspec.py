"""The in-memory form of a map file (see docs/MAPS.md for the TOML format).

Plain frozen dataclasses; parsing and validation live in
:mod:`splam_filter.sim.maps`.  World frame: metres, x east, y north, z up,
origin at the lower-left corner of the world rectangle.  Degrees appear only
in the file (start yaw); in memory angles are radians.
"""

from __future__ import annotations

import math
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

    @property
    def length_m(self) -> float:
        """Length of the centre-line segment."""
        return math.hypot(self.x1 - self.x0, self.y1 - self.y0)

    def footprint(self) -> tuple[float, float, float, float, float]:
        """The solid's floor rectangle: (cx, cy, half_length_m, half_thickness_m, yaw_rad).

        The solid extends ``thickness_m / 2`` past each end point (square caps), so two
        walls that share an end point close the corner.  This is the geometry the
        occupancy grid, the distance function and the MuJoCo world all use.
        """
        return (
            0.5 * (self.x0 + self.x1),
            0.5 * (self.y0 + self.y1),
            0.5 * (self.length_m + self.thickness_m),
            0.5 * self.thickness_m,
            math.atan2(self.y1 - self.y0, self.x1 - self.x0),
        )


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

    def footprint(self) -> tuple[float, float, float, float, float]:
        """The floor rectangle: (cx, cy, half_size_x_m, half_size_y_m, yaw_rad)."""
        return (self.x, self.y, 0.5 * self.size_x_m, 0.5 * self.size_y_m, self.yaw_rad)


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
