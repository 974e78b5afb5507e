"""An online occupancy costmap built from planar range scans.

:class:`OnlineCostmap` never knows the map in advance: it starts all
unknown and integrates scans (sensor pose, beam angles, ranges) - a beam's
end point marks its cell occupied, the cells it passes through (up to half a
cell short of the hit) are cleared.  ``CostmapConfig.clearing``: ``"raytrace"``
(default, as Nav2's obstacle layer: one beam through a cell clears it, one hit
marks it, so an obstacle cell marked at a drifting believed pose is gone at
the next scan that sees through it) or ``"log_odds"`` (hits and misses add
log-odds, a cell marked by k hits needs about 2k misses to clear).  :meth:`OnlineCostmap.grid`
returns an :class:`~splam_filter.core.types.OccupancyGrid` whose
``unknown`` mask holds the never-observed cells (planners treat them as
free, as the paper's navigation stack does).

It consumes plain arrays, not a sensor object: any planar range sensor
(simulated MuJoCo rays, a real laser) fits.

:class:`ObstacleLayer` is the other use of a scan: a robot that knows the map in advance (the Table 1
setting, ``GlobalBernstein`` on the known grid) still carries a range sensor, and Nav2 combines its static
layer with an obstacle layer from that sensor.  Our robot localises with monocular SLAM, so the known grid,
drawn in the believed frame, is off by the belief's error (0.2-0.6 m at a run's end on the training map,
``scripts/localisation_study.py``), while a scan taken now and laid down at the believed pose puts every
obstacle it sees where it is *relative to the robot*.  :meth:`ObstacleLayer.over` returns the known grid with
the current scan laid over it: cells the scan hits are occupied, cells its beams pass through are free
(``clear_static``; False keeps every known obstacle too, Nav2's maximum of the layers), every cell the scan
did not observe keeps the known grid's value.  One scan only, nothing accumulated: scans at a drifting belief
would smear (the online costmap's ClearCostmap).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.core.types import OccupancyGrid, Pose2D

__all__ = ["CostmapConfig", "ObstacleLayer", "OnlineCostmap"]


@dataclass(frozen=True)
class CostmapConfig:
    """Online costmap settings (metres).

    * ``resolution_m``: cell size (0.05 m).
    * ``origin_xy``, ``width_m``, ``height_m``: the covered world rectangle
      ((-10, -10), 20 m x 20 m).
    * ``max_range_m``: beams at or beyond this range (or inf/NaN) are
      misses: free space up to it, no hit (5 m).
    * ``mark_free``: clear the cells along each beam (True).
    * ``clearing``: ``"raytrace"`` (Nav2's obstacle layer; default) or ``"log_odds"`` (module docstring).
    * ``inflation_radius_m``: dilate occupied cells in :meth:`OnlineCostmap.grid`
      (0: planners inflate by the robot radius themselves).
    * ``log_odds_hit`` 0.85, ``log_odds_miss`` -0.4, clamped to
      ``[log_odds_min, log_odds_max]`` = [-2, 3.5]; a cell is occupied when its
      log-odds is > ``occupied_threshold`` (0).
    """

    resolution_m: float = 0.05
    origin_xy: tuple[float, float] = (-10.0, -10.0)
    width_m: float = 20.0
    height_m: float = 20.0
    max_range_m: float = 5.0
    mark_free: bool = True
    clearing: str = "raytrace"
    inflation_radius_m: float = 0.0
    log_odds_hit: float = 0.85
    log_odds_miss: float = -0.4
    log_odds_min: float = -2.0
    log_odds_max: float = 3.5
    occupied_threshold: float = 0.0

    def __post_init__(self) -> None:
        for name in ("resolution_m", "width_m", "height_m", "max_range_m", "log_odds_hit"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"CostmapConfig.{name} must be a finite number > 0, got {v!r}")
        if self.clearing not in ("raytrace", "log_odds"):
            raise ConfigError(f"CostmapConfig.clearing must be 'raytrace' or 'log_odds', got {self.clearing!r}")
        if not (math.isfinite(self.inflation_radius_m) and self.inflation_radius_m >= 0):
            raise ConfigError("CostmapConfig.inflation_radius_m must be >= 0")
        if not (self.log_odds_miss < 0 and self.log_odds_min < self.occupied_threshold < self.log_odds_max):
            raise ConfigError("CostmapConfig: need log_odds_miss < 0 and log_odds_min < occupied_threshold < log_odds_max")
        if len(self.origin_xy) != 2 or not all(math.isfinite(float(v)) for v in self.origin_xy):
            raise ConfigError("CostmapConfig.origin_xy must be two finite numbers")
        if self.width_m / self.resolution_m * self.height_m / self.resolution_m > 4e7:
            raise ConfigError("CostmapConfig: more than 4e7 cells; raise resolution_m or shrink the extent")


def _check_scan(sensor_pose, angles_rad, ranges_m, max_range_m) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """One scan's inputs as arrays (pose (3,), angles (N,), ranges (N,), max range), or InvalidInputError naming
    what is wrong: a non-finite pose, angles and ranges of different lengths, non-finite angles, negative ranges,
    a max range that is not > 0."""
    pose = sensor_pose.as_array() if isinstance(sensor_pose, Pose2D) else np.asarray(sensor_pose, dtype=float).reshape(-1)
    if pose.shape != (3,) or not np.all(np.isfinite(pose)):
        raise InvalidInputError(f"sensor_pose must be a finite Pose2D or (x, y, yaw), got {pose!r}")
    a = np.asarray(angles_rad, dtype=float).reshape(-1)
    r = np.asarray(ranges_m, dtype=float).reshape(-1)
    if a.shape != r.shape:
        raise InvalidInputError(f"angles_rad {a.shape} and ranges_m {r.shape} must have the same length")
    if not np.all(np.isfinite(a)):
        raise InvalidInputError("angles_rad must be finite")
    rmax = float(max_range_m)
    if not (math.isfinite(rmax) and rmax > 0):
        raise InvalidInputError(f"max_range_m must be > 0, got {max_range_m}")
    if np.any(r[np.isfinite(r)] < 0):
        raise InvalidInputError("ranges_m must be >= 0")
    return pose, a, r, rmax


class OnlineCostmap:
    """Integrates planar range scans into an occupancy grid (world frame)."""

    def __init__(self, config: CostmapConfig | None = None) -> None:
        if config is not None and not isinstance(config, CostmapConfig):
            raise TypeError(f"OnlineCostmap needs a CostmapConfig, got {type(config).__name__}")
        self.config = config or CostmapConfig()
        c = self.config
        self._w = int(math.ceil(c.width_m / c.resolution_m - 1e-9))
        self._h = int(math.ceil(c.height_m / c.resolution_m - 1e-9))
        self._logodds = np.zeros((self._h, self._w), dtype=np.float32)
        self._seen = np.zeros((self._h, self._w), dtype=bool)
        self.n_scans = 0

    def __repr__(self) -> str:
        return f"OnlineCostmap({self._w}x{self._h} @ {self.config.resolution_m} m, {self.n_scans} scans)"

    def reset(self) -> None:
        self._logodds[:] = 0.0
        self._seen[:] = False
        self.n_scans = 0

    # ------------------------------------------------------------ updates
    def integrate(self, sensor_pose, angles_rad, ranges_m, max_range_m: float | None = None) -> None:
        """Add one scan.

        ``sensor_pose``: the sensor's world pose (:class:`Pose2D` or (x, y, yaw)).
        ``angles_rad``: (N,) beam angles in the sensor frame (0 = forward, CCW).
        ``ranges_m``: (N,) measured ranges; inf, NaN or >= ``max_range_m``
        (default: the config's) mean no hit within range.
        """
        c = self.config
        pose, a, r, rmax = _check_scan(sensor_pose, angles_rad, ranges_m,
                                       c.max_range_m if max_range_m is None else max_range_m)
        hit = np.isfinite(r) & (r < rmax)
        r_free = np.where(hit, r, rmax)
        ang = pose[2] + a
        ca, sa = np.cos(ang), np.sin(ang)
        res = c.resolution_m
        x0, y0 = c.origin_xy
        if c.mark_free and a.size:
            # supersampled ray march (half a cell), stopping half a cell short of the hit
            step = 0.5 * res
            ns = int(math.ceil(float(r_free.max()) / step)) + 1
            t = np.arange(ns) * step
            valid = t[None, :] < (r_free[:, None] - 0.5 * res)
            px = pose[0] + t[None, :] * ca[:, None]
            py = pose[1] + t[None, :] * sa[:, None]
            cols = np.floor((px[valid] - x0) / res).astype(np.int64)
            rows = np.floor((py[valid] - y0) / res).astype(np.int64)
            inside = (rows >= 0) & (rows < self._h) & (cols >= 0) & (cols < self._w)
            lin = np.unique(rows[inside] * self._w + cols[inside])
            flat = self._logodds.reshape(-1)
            if c.clearing == "raytrace":
                flat[lin] = min(c.log_odds_min, c.occupied_threshold)  # seen through: free, however often it was hit
            else:
                flat[lin] = np.maximum(flat[lin] + c.log_odds_miss, c.log_odds_min)
            self._seen.reshape(-1)[lin] = True
        if hit.any():
            hx = pose[0] + r[hit] * ca[hit]
            hy = pose[1] + r[hit] * sa[hit]
            cols = np.floor((hx - x0) / res).astype(np.int64)
            rows = np.floor((hy - y0) / res).astype(np.int64)
            inside = (rows >= 0) & (rows < self._h) & (cols >= 0) & (cols < self._w)
            lin = np.unique(rows[inside] * self._w + cols[inside])
            flat = self._logodds.reshape(-1)
            base = np.maximum(flat[lin], c.occupied_threshold) if c.clearing == "raytrace" else flat[lin]
            flat[lin] = np.minimum(base + c.log_odds_hit, c.log_odds_max)  # raytrace: one hit marks it
            self._seen.reshape(-1)[lin] = True
        self.n_scans += 1

    # ------------------------------------------------------------ output
    def grid(self) -> OccupancyGrid:
        """The current grid: occupied cells (inflated if configured), ``unknown`` = never observed."""
        c = self.config
        occ = self._logodds > c.occupied_threshold
        if c.inflation_radius_m > 0 and occ.any():
            import cv2

            rad = int(math.ceil(c.inflation_radius_m / c.resolution_m))
            yy, xx = np.mgrid[-rad : rad + 1, -rad : rad + 1]
            kernel = ((xx**2 + yy**2) <= rad**2).astype(np.uint8)
            occ = cv2.dilate(occ.astype(np.uint8), kernel) > 0
        unknown = ~self._seen & ~occ
        return OccupancyGrid(occ, c.resolution_m, tuple(c.origin_xy), unknown=unknown)

    @property
    def log_odds(self) -> np.ndarray:
        """(H, W) log-odds, a read-only copy."""
        out = self._logodds.copy()
        out.setflags(write=False)
        return out


@dataclass(frozen=True)
class ObstacleLayer:
    """The current range scan laid over a known grid at the believed pose (module docstring).

    ``clear_static``: cells the scan's beams pass through are free even where the known grid has an obstacle
    (True: the known grid is drawn in the believed frame and off by its error; the scan sees what is there).
    False: only add the scan's hits (Nav2's maximum of the static and obstacle layers).
    """

    clear_static: bool = True

    def __post_init__(self) -> None:
        if not isinstance(self.clear_static, bool):
            raise ConfigError(f"ObstacleLayer.clear_static must be True or False, got {self.clear_static!r}")

    def over(self, grid: OccupancyGrid, sensor_pose, angles_rad, ranges_m, max_range_m: float) -> OccupancyGrid:
        """``grid`` with one scan (taken at ``sensor_pose``, the believed pose) laid over it, same geometry.

        Observed: the polygon of the beams' ends (each pulled back half a cell; the sensor is a vertex when the
        beams do not close a full circle), filled -- one beam per degree leaves cells unvisited between beams
        beyond ~3 m at 5 cm cells, and a known wall drawn there would survive as a dotted line the planner's
        inflation closes -- plus the cells of the hits, which are occupied.  Beams at or beyond ``max_range_m``
        (inf/NaN) observe free space up to it."""
        import cv2

        if not isinstance(grid, OccupancyGrid):
            raise InvalidInputError(f"ObstacleLayer.over needs the known OccupancyGrid, got {type(grid).__name__}")
        pose, a, r, rmax = _check_scan(sensor_pose, angles_rad, ranges_m, max_range_m)
        if a.size == 0:
            raise InvalidInputError("ObstacleLayer.over needs at least one beam (angles_rad and ranges_m are empty)")
        h, w = grid.shape
        res = grid.resolution_m
        x0, y0 = grid.origin_xy
        order = np.argsort(a, kind="stable")  # a scan's beams in angle order (a fan stays one piece)
        a, r = a[order], r[order]
        hit = np.isfinite(r) & (r < rmax)
        reach = np.maximum(np.where(hit, r, rmax) - 0.5 * res, 0.0)
        ang = pose[2] + a
        # cell coordinates with cv2's convention (integer = cell centre)
        u = (pose[0] + reach * np.cos(ang) - x0) / res - 0.5
        v = (pose[1] + reach * np.sin(ang) - y0) / res - 0.5
        gaps = np.diff(np.concatenate([a, [a[0] + 2.0 * math.pi]]))
        closed = a.size >= 3 and gaps.max() <= 2.5 * float(np.median(gaps))  # the beams go all the way round
        poly = np.column_stack([u, v])
        if not closed:
            poly = np.vstack([[(pose[0] - x0) / res - 0.5, (pose[1] - y0) / res - 0.5], poly])
        shift = 4
        pts = np.round(np.clip(poly, -1e5, 1e5) * (1 << shift)).astype(np.int32).reshape(-1, 1, 2)
        seen = np.zeros((h, w), dtype=np.uint8)
        cv2.fillPoly(seen, [pts], 1, lineType=cv2.LINE_8, shift=shift)
        seen = seen.astype(bool)
        hits = np.zeros((h, w), dtype=bool)
        if hit.any():
            hx = pose[0] + r[hit] * np.cos(ang[hit])
            hy = pose[1] + r[hit] * np.sin(ang[hit])
            cols = np.floor((hx - x0) / res).astype(np.int64)
            rows = np.floor((hy - y0) / res).astype(np.int64)
            inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
            hits[rows[inside], cols[inside]] = True
        seen |= hits
        known = np.asarray(grid.occupied)
        occ = hits | (known & ~seen if self.clear_static else known)
        unknown = None if grid.unknown is None else (np.asarray(grid.unknown) & ~seen & ~occ)
        return OccupancyGrid(occ, res, tuple(grid.origin_xy), unknown=unknown)
