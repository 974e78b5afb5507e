"""A planar range sensor (laser-scanner-like) for the navigation stack's costmap.

Rays are cast with ``mujoco.mj_multiRay`` against the static scene (walls,
boxes), skipping the robot's own geoms and debugging markers.  The scan
plane is horizontal at ``height_m`` above the floor, centred on the robot
(plus ``forward_offset_m``).  360 rays take ~50 µs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.core.types import Pose2D
from splam_filter.sim.world import World


@dataclass(frozen=True)
class RangeSensorConfig:
    """``n_rays`` evenly spaced over ``fov_rad`` (full circle by default), starting at
    ``-fov/2`` (or 0 for a full circle) counter-clockwise from the robot's x axis.
    ``max_range_m`` 6 m (a typical indoor 2D lidar), ``height_m`` 0.2 m,
    ``range_noise_std_m`` Gaussian range noise (0: exact).
    """

    n_rays: int = 360
    max_range_m: float = 6.0
    min_range_m: float = 0.05
    height_m: float = 0.2
    forward_offset_m: float = 0.0
    fov_rad: float = 2.0 * math.pi
    range_noise_std_m: float = 0.0

    def __post_init__(self) -> None:
        if not (isinstance(self.n_rays, int) and 1 <= self.n_rays <= 100_000):
            raise ConfigError(f"n_rays={self.n_rays!r} must be an integer within 1..100000")
        if not (0.0 <= self.min_range_m < self.max_range_m <= 1000.0):
            raise ConfigError("need 0 <= min_range_m < max_range_m <= 1000")
        if not (0.0 < self.height_m <= 3.0):
            raise ConfigError(f"height_m={self.height_m} must be within (0, 3] m")
        if not (0.0 < self.fov_rad <= 2.0 * math.pi + 1e-12):
            raise ConfigError(f"fov_rad={self.fov_rad} must be within (0, 2 pi]")
        if not (0.0 <= self.range_noise_std_m <= 1.0):
            raise ConfigError(f"range_noise_std_m={self.range_noise_std_m} must be within 0..1 m")

    def angles_rad(self) -> np.ndarray:
        """(n_rays,) ray angles in the base frame."""
        if self.fov_rad >= 2.0 * math.pi - 1e-9:
            return np.arange(self.n_rays) * (2.0 * math.pi / self.n_rays)
        if self.n_rays == 1:
            return np.zeros(1)
        return np.linspace(-self.fov_rad / 2, self.fov_rad / 2, self.n_rays)


@dataclass(frozen=True, eq=False)
class RangeScan:
    """One scan.

    ``angles_rad``: (N,) base-frame ray angles.  ``ranges_m``: (N,) distance
    to the first hit, ``inf`` where nothing was hit within ``max_range_m``.
    ``hit``: (N,) bool.  ``points_world``: (N, 3) hit points in the world
    frame; for rays without a hit, the ray's end at ``max_range_m`` (so free
    space can be cleared up to it).  ``origin_world``: (3,) sensor position.
    """

    pose: Pose2D
    origin_world: np.ndarray
    angles_rad: np.ndarray
    ranges_m: np.ndarray
    hit: np.ndarray
    points_world: np.ndarray
    max_range_m: float


class RangeSensor:
    """A planar range sensor on the robot of a :class:`World`."""

    def __init__(self, world: World, config: RangeSensorConfig | None = None) -> None:
        if not isinstance(world, World):
            raise InvalidInputError(f"RangeSensor needs a World, got {type(world).__name__}")
        self.world = world
        self.config = config or RangeSensorConfig()
        self._angles = self.config.angles_rad()
        self._groups = np.zeros(6, dtype=np.uint8)
        self._groups[0] = 1  # the static scene only (robot: group 3, markers: group 2)
        n = self.config.n_rays
        self._geomid = np.zeros(n, dtype=np.int32)
        self._dist = np.zeros(n, dtype=np.float64)

    def scan(self, pose: Pose2D, rng: np.random.Generator | None = None) -> RangeScan:
        """Cast all rays from the robot at ``pose``.  ``rng`` is required when range noise is on."""
        cfg = self.config
        if cfg.range_noise_std_m > 0 and not isinstance(rng, np.random.Generator):
            raise InvalidInputError("range noise is on: pass rng=np.random.default_rng(seed) to scan()")
        w = self.world
        w.set_robot_pose(pose)
        c, s = math.cos(pose.yaw), math.sin(pose.yaw)
        origin = np.array([pose.x + c * cfg.forward_offset_m, pose.y + s * cfg.forward_offset_m, cfg.height_m])
        world_angles = pose.yaw + self._angles
        dirs = np.stack([np.cos(world_angles), np.sin(world_angles), np.zeros_like(world_angles)], axis=1)
        mujoco.mj_multiRay(
            w.model, w.data, origin, dirs.ravel(), self._groups, 1, w.robot_body_id,
            self._geomid, self._dist, None, cfg.n_rays, cfg.max_range_m,
        )
        dist = self._dist.copy()
        hit = (self._geomid >= 0) & (dist >= 0) & (dist <= cfg.max_range_m)
        if cfg.range_noise_std_m > 0:
            dist = np.where(hit, dist + rng.normal(0.0, cfg.range_noise_std_m, dist.shape), dist)  # type: ignore[union-attr]
        hit &= dist >= cfg.min_range_m
        ranges = np.where(hit, dist, np.inf)
        reach = np.where(hit, dist, cfg.max_range_m)
        points = origin[None, :] + dirs * reach[:, None]
        for a in (ranges, hit, points, origin):
            a.setflags(write=False)
        return RangeScan(pose, origin, self._angles, ranges, hit, points, cfg.max_range_m)
