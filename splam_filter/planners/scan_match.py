"""Localisation against the known map: a planar range scan matched to an occupancy grid.

A robot that knows its map and carries a 2D range sensor localises against it -- Nav2 users run AMCL for that.
:class:`ScanMatcher` does the single-hypothesis part of it, as scan-to-map matchers (e.g. the likelihood-field
model, Hector SLAM's scan matcher) do: from a believed pose, it moves the pose so the scan's hit points lie on the
map's occupied-cell boundary, by Gauss-Newton on the points' signed distances to that boundary (a bilinearly
interpolated signed distance field of the grid), Huber-weighted against points the map does not explain, with a
prior on the correction so a direction the scan does not constrain (a long corridor's axis) stays at the belief.
The result says whether the match is trusted (:class:`ScanMatchStatus`); an untrusted one changes nothing.

Measured (``benchmarks/bench_scan_match.py``, 2026-12-25, 2 cores, quiet; ``benchmarks/results/scan_match.json``; 200 random free poses
per map, beliefs off by N(0, 0.3 m) per axis and N(0, 3 deg), the simulator's 360-ray range sensor): accepted 98 /
100 / 100 % on map1 / map2 / map3, median position error 0.31-0.36 m -> 0.021-0.022 m (p95 0.03 / 0.11 / 0.13 m),
heading 1.9-2.2 -> 0.12-0.15 deg, 0.6-1.2 ms per match (median; p95 under 2 ms).  The ~2 cm that remains is the grid: a cell is occupied
when it overlaps a wall, so the boundary lies up to one 5 cm cell off the surface.

It corrects where the robot is; it does not touch SLAM.  Used by the navigator's ``scan_matching``
(:class:`~splam_filter.sim.navigator.NavigatorConfig`): why and what it measured are there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.core.types import OccupancyGrid, Pose2D, wrap_angle


class ScanMatchStatus(Enum):
    ACCEPTED = "accepted"
    TOO_FEW_HITS = "too_few_hits"  # fewer usable hit points than ScanMatchConfig.min_hits
    POOR_FIT = "poor_fit"  # too few hit points on the map's walls after matching
    TOO_LARGE = "too_large"  # the correction exceeds ScanMatchConfig.max_correction_m / _rad


@dataclass(frozen=True)
class ScanMatchConfig:
    """``iterations``: Gauss-Newton iterations at most (stops earlier below 1 mm / 0.01 deg).
    ``huber_m``: residuals beyond this are down-weighted (points on things the map does not have).
    ``inlier_m`` / ``min_inlier_fraction``: the match is trusted when at least this fraction of the hit points
    ends within ``inlier_m`` of a wall of the map (0.6 of them within 0.1 m).  ``min_hits``: fewer hit points say
    too little (30).  ``max_correction_m`` / ``max_correction_deg``: a match moving the believed pose further is
    refused (the belief is not that wrong; a far match is a wrong one: 1.0 m, 15 deg).
    ``prior_sigma_m`` / ``prior_sigma_deg``: how far the belief is thought to be off (0.5 m, 5 deg): the prior that
    keeps an unconstrained direction at the belief; ``residual_sigma_m``: the scan points' own spread against the
    map (0.05 m: a 5 cm grid)."""

    iterations: int = 15
    huber_m: float = 0.1
    inlier_m: float = 0.1
    min_inlier_fraction: float = 0.6
    min_hits: int = 30
    max_correction_m: float = 1.0
    max_correction_deg: float = 15.0
    prior_sigma_m: float = 0.5
    prior_sigma_deg: float = 5.0
    residual_sigma_m: float = 0.05

    def __post_init__(self) -> None:
        if isinstance(self.iterations, bool) or not isinstance(self.iterations, int) or self.iterations < 1:
            raise ConfigError(f"ScanMatchConfig.iterations must be an integer >= 1, got {self.iterations!r}")
        if isinstance(self.min_hits, bool) or not isinstance(self.min_hits, int) or self.min_hits < 3:
            raise ConfigError(f"ScanMatchConfig.min_hits must be an integer >= 3, got {self.min_hits!r}")
        for name in ("huber_m", "inlier_m", "max_correction_m", "max_correction_deg", "prior_sigma_m",
                     "prior_sigma_deg", "residual_sigma_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ConfigError(f"ScanMatchConfig.{name} must be a finite number > 0, got {v!r}")
        f = self.min_inlier_fraction
        if isinstance(f, bool) or not isinstance(f, (int, float)) or not 0 < f <= 1:
            raise ConfigError(f"ScanMatchConfig.min_inlier_fraction must be within (0, 1], got {f!r}")


@dataclass(frozen=True)
class ScanMatchResult:
    """``pose``: the matched pose (the belief itself unless ACCEPTED).  ``correction_m`` / ``correction_deg``: how
    far the match moved the belief.  ``inlier_fraction``: hit points within ``inlier_m`` of a wall after matching;
    ``n_hits``: hit points used."""

    status: ScanMatchStatus
    pose: Pose2D
    correction_m: float
    correction_deg: float
    inlier_fraction: float
    n_hits: int

    @property
    def accepted(self) -> bool:
        return self.status is ScanMatchStatus.ACCEPTED


def signed_distance_field(grid: OccupancyGrid) -> np.ndarray:
    """Per cell, metres from its centre to the boundary between occupied and free cells: positive in free cells,
    negative in occupied ones (so a point inside a wall is pushed out, not scored as on it)."""
    from scipy.ndimage import distance_transform_edt

    occ = np.asarray(grid.occupied, dtype=bool)
    res = grid.resolution_m
    if not occ.any():
        raise InvalidInputError("ScanMatcher: the grid has no occupied cell; there is nothing to match a scan to")
    outside = distance_transform_edt(~occ) * res  # free cell -> nearest occupied centre
    inside = distance_transform_edt(occ) * res  # occupied cell -> nearest free centre
    # the boundary lies half a cell from the centres on either side of it
    return np.where(occ, -(inside - 0.5 * res), outside - 0.5 * res)


class ScanMatcher:
    """Matches range scans to one known grid (the signed distance field is computed once)."""

    def __init__(self, grid: OccupancyGrid, config: ScanMatchConfig | None = None) -> None:
        if not isinstance(grid, OccupancyGrid):
            raise InvalidInputError(f"ScanMatcher needs an OccupancyGrid, got {type(grid).__name__}")
        self.grid = grid
        self.config = config or ScanMatchConfig()
        if not isinstance(self.config, ScanMatchConfig):
            raise ConfigError(f"ScanMatcher config must be a ScanMatchConfig, got {type(self.config).__name__}")
        self._sdf = signed_distance_field(grid)
        gy, gx = np.gradient(self._sdf, grid.resolution_m)  # d/drow (y), d/dcol (x)
        self._gx, self._gy = gx, gy

    def _sample(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Signed distance and its gradient at world points (bilinear; outside the grid: the border's values)."""
        from scipy.ndimage import map_coordinates

        res = self.grid.resolution_m
        col = (xy[:, 0] - self.grid.origin_xy[0]) / res - 0.5  # cell centres at integer coordinates
        row = (xy[:, 1] - self.grid.origin_xy[1]) / res - 0.5
        coords = np.vstack([row, col])
        return tuple(map_coordinates(f, coords, order=1, mode="nearest") for f in (self._sdf, self._gx, self._gy))

    def match(self, belief: Pose2D, angles_rad, ranges_m, *, forward_offset_m: float = 0.0) -> ScanMatchResult:
        """Match one scan taken at the (unknown) true pose, starting from ``belief``.  ``angles_rad`` / ``ranges_m``:
        base-frame ray angles and ranges, ``inf`` (or NaN) for rays without a hit; ``forward_offset_m``: the
        sensor's offset along the base x axis."""
        if not isinstance(belief, Pose2D):
            raise InvalidInputError(f"ScanMatcher.match needs the believed pose as a Pose2D, got {belief!r}")
        a = np.asarray(angles_rad, dtype=float).ravel()
        r = np.asarray(ranges_m, dtype=float).ravel()
        if a.shape != r.shape:
            raise InvalidInputError(f"ScanMatcher.match: {a.size} angles but {r.size} ranges; pass one range per ray")
        cfg = self.config
        ok = np.isfinite(r) & np.isfinite(a) & (r > 0)
        px = forward_offset_m + r[ok] * np.cos(a[ok])
        py = r[ok] * np.sin(a[ok])
        n = int(ok.sum())
        if n < cfg.min_hits:
            return ScanMatchResult(ScanMatchStatus.TOO_FEW_HITS, belief, 0.0, 0.0, 0.0, n)
        x0 = np.array([belief.x, belief.y, belief.yaw])
        x = x0.copy()
        # information of the prior, in units of the residuals' variance
        prior = np.diag([1.0 / cfg.prior_sigma_m ** 2, 1.0 / cfg.prior_sigma_m ** 2,
                         1.0 / math.radians(cfg.prior_sigma_deg) ** 2]) * cfg.residual_sigma_m ** 2
        for _ in range(cfg.iterations):
            c, s = math.cos(x[2]), math.sin(x[2])
            w = np.column_stack([x[0] + c * px - s * py, x[1] + s * px + c * py])
            d, gx, gy = self._sample(w)
            J = np.column_stack([gx, gy, gx * (-s * px - c * py) + gy * (c * px - s * py)])
            ad = np.abs(d)
            wt = np.where(ad <= cfg.huber_m, 1.0, cfg.huber_m / np.maximum(ad, 1e-12))
            dx0 = x - x0
            dx0[2] = float(wrap_angle(dx0[2]))
            H = (J * wt[:, None]).T @ J + prior
            g = (J * wt[:, None]).T @ d + prior @ dx0
            step = -np.linalg.solve(H, g)
            x = x + step
            if math.hypot(step[0], step[1]) < 1e-3 and abs(step[2]) < math.radians(0.01):
                break
        c, s = math.cos(x[2]), math.sin(x[2])
        w = np.column_stack([x[0] + c * px - s * py, x[1] + s * px + c * py])
        d = self._sample(w)[0]
        inl = float(np.mean(np.abs(d) <= cfg.inlier_m))
        dm = math.hypot(x[0] - x0[0], x[1] - x0[1])
        dyaw = math.degrees(abs(float(wrap_angle(x[2] - x0[2]))))
        pose = Pose2D(float(x[0]), float(x[1]), float(wrap_angle(x[2])))
        if dm > cfg.max_correction_m or dyaw > cfg.max_correction_deg:
            return ScanMatchResult(ScanMatchStatus.TOO_LARGE, belief, dm, dyaw, inl, n)
        if inl < cfg.min_inlier_fraction:
            return ScanMatchResult(ScanMatchStatus.POOR_FIT, belief, dm, dyaw, inl, n)
        return ScanMatchResult(ScanMatchStatus.ACCEPTED, pose, dm, dyaw, inl, n)

    def __repr__(self) -> str:
        h, w = self.grid.shape
        return f"ScanMatcher({w}x{h} cells at {self.grid.resolution_m:g} m)"
