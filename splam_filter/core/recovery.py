"""Recovery arcs: the paper's candidate motions when a step is vetoed.

"The recovery actions are trajectories to points at a distance of 1 m from the
current position in both forward and backward directions with 0-30 deg
deviations on either side (left/right)" (Prasad et al. 2018, Navigation
Overview).  Here a candidate is a circular arc of arc length ``length_m``
(1 m) whose heading changes by ``delta`` in ``[-max_deviation, +max_deviation]``
in steps of ``deviation_step`` (2 deg, the authors' resolution), driven forward
and backward.  A circular arc is the simplest car-feasible motion with a given
heading change; its end heading deviates from the start by exactly ``delta``
and its heading is monotone, so the paper's feature |dtheta| is exact.  Arcs
are timed from rest to rest (trapezoidal speed profile, :func:`arc_times`):
the robot stops before a recovery and the planner replans from its end.

Count: the defaults give 31 deviations (-30, -28, ..., +30 deg) x 2 directions
= 62 candidates, the paper's range *inclusive* of +-30 deg.  The issue's
benchmark figure of 58 candidates corresponds to ``max_deviation_rad =
radians(28)`` (29 x 2); the benchmark measures both.

Candidates in collision (a validity callable, or an occupancy grid with the
robot's radius plus a clearance) or beyond the robot's curvature limit are
dropped and reported with the reason.  The start sample is not checked: the
robot is already there, and backing away from a close obstacle must stay
possible.  The grid check is the sampled-footprint check (rings of points
half a cell apart through ``OccupancyGrid.is_occupied``) computed from a
per-cell classification built once per grid and radius (~1 ms for 200x140
cells, cached on the grid object): one lookup per pose, the samples only for
poses next to the decision boundary of arcs not already rejected.

Imports numpy only.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass
from functools import lru_cache
from typing import Callable, Sequence

import numpy as np

from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.core.robot import ROBOT_RADIUS_M
from splam_filter.core.types import Direction, OccupancyGrid, Pose2D, Trajectory

Validity = Callable[[np.ndarray], np.ndarray]
"""(P, 3) world poses -> (P,) bool, True where the robot may be."""


@dataclass(frozen=True)
class RecoveryConfig:
    """Recovery arc generation.  Defaults are the paper's where it gives them.

    ``length_m`` 1.0 (paper), ``max_deviation_rad`` 30 deg (paper),
    ``deviation_step_rad`` 2 deg (the authors), ``directions`` both (paper).
    ``speed_mps`` 0.3 and ``accel_mps2`` 0.5: the arcs are timed with a
    trapezoidal speed profile from rest to rest (the paper's robot stops
    before a recovery and replans after it); ``accel_mps2=None`` times them at
    constant speed (ours: the project's 0.3 m/s; 0.5 m/s^2 like the simulated
    robot's profiles).
    ``sample_spacing_m`` 0.05: arc-length spacing of the samples.
    ``robot_radius_m`` (:data:`~splam_filter.core.robot.ROBOT_RADIUS_M`, 0.18 m: the robot's body) and
    ``min_clearance_m`` 0.05: footprint disc for the grid check (ours).  ``max_curvature_per_m``: robot
    limit, inf by default (a 30 deg, 1 m arc has curvature 0.52 1/m).
    """

    length_m: float = 1.0
    max_deviation_rad: float = math.radians(30.0)
    deviation_step_rad: float = math.radians(2.0)
    directions: tuple[Direction, ...] = (Direction.FORWARD, Direction.BACKWARD)
    speed_mps: float = 0.3
    accel_mps2: float | None = 0.5
    sample_spacing_m: float = 0.05
    robot_radius_m: float = ROBOT_RADIUS_M
    min_clearance_m: float = 0.05
    max_curvature_per_m: float = math.inf

    def __post_init__(self) -> None:
        def pos(name: str, allow_inf: bool = False) -> None:
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or math.isnan(v) or (math.isinf(v) and not allow_inf) or v <= 0:
                raise ConfigError(f"RecoveryConfig.{name} must be a number > 0, got {v!r}")

        for n in ("length_m", "deviation_step_rad", "speed_mps", "sample_spacing_m"):
            pos(n)
        pos("max_curvature_per_m", allow_inf=True)
        if self.accel_mps2 is not None:
            pos("accel_mps2")
        for n in ("max_deviation_rad", "robot_radius_m", "min_clearance_m"):
            v = getattr(self, n)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ConfigError(f"RecoveryConfig.{n} must be a finite number >= 0, got {v!r}")
        if self.max_deviation_rad > math.pi / 2:
            raise ConfigError("RecoveryConfig.max_deviation_rad must be <= 90 deg (the paper uses 30 deg)")
        if self.sample_spacing_m > self.length_m:
            raise ConfigError("RecoveryConfig.sample_spacing_m must not exceed length_m")
        dirs = tuple(Direction(int(d)) for d in self.directions)
        if not dirs or len(set(dirs)) != len(dirs):
            raise ConfigError("RecoveryConfig.directions must be a non-empty tuple of distinct Directions")
        object.__setattr__(self, "directions", dirs)

    def deviations_rad(self) -> np.ndarray:
        """Signed heading changes of the candidates, ascending, symmetric about 0."""
        n = int(math.floor(self.max_deviation_rad / self.deviation_step_rad + 1e-9))
        return self.deviation_step_rad * np.arange(-n, n + 1, dtype=float)

    @property
    def n_candidates(self) -> int:
        return len(self.deviations_rad()) * len(self.directions)


@dataclass(frozen=True, eq=False)
class RecoveryCandidate:
    """One recovery arc: its direction and signed heading change (left > 0)."""

    trajectory: Trajectory
    direction: Direction
    deviation_rad: float


@dataclass(frozen=True)
class RejectedCandidate:
    direction: Direction
    deviation_rad: float
    reason: str  # "collision" or "curvature"


@dataclass(frozen=True, eq=False)
class RecoverySet:
    candidates: tuple[RecoveryCandidate, ...]
    rejected: tuple[RejectedCandidate, ...]


def arc_poses(start: Pose2D, deviations_rad: np.ndarray, direction: int, length_m: float, n_samples: int) -> np.ndarray:
    """(D, K, 3) poses of circular arcs of arc length ``length_m`` from ``start``.

    Chord form (no special case at zero curvature): after arc length ``s = u*L``
    the heading has turned ``phi = delta*u`` and the position has moved
    ``d * s * sinc(phi/2)`` along ``yaw0 + phi/2``.
    """
    dev = np.asarray(deviations_rad, dtype=float).reshape(-1, 1)
    u = np.linspace(0.0, 1.0, n_samples)[None, :]
    phi = dev * u
    half = 0.5 * phi
    chord = direction * length_m * u * np.sinc(half / np.pi)
    ang = start.yaw + half
    out = np.empty((dev.shape[0], n_samples, 3))
    out[..., 0] = start.x + chord * np.cos(ang)
    out[..., 1] = start.y + chord * np.sin(ang)
    out[..., 2] = (start.yaw + phi + np.pi) % (2.0 * np.pi) - np.pi
    return out


def arc_times(s_m: np.ndarray, length_m: float, speed_mps: float, accel_mps2: float | None) -> np.ndarray:
    """Time at arc length ``s_m`` along a rest-to-rest trapezoidal profile (constant speed if no acceleration).

    Accelerate at ``a`` up to ``v`` (or to the peak of a triangle if the arc is
    too short), cruise, decelerate at ``a`` to rest at ``length_m``.
    """
    s = np.asarray(s_m, dtype=float)
    if accel_mps2 is None:
        return s / speed_mps
    a, L = accel_mps2, length_m
    v = min(speed_mps, math.sqrt(a * L))  # triangle peak if the arc is short
    s_acc = 0.5 * v * v / a
    t_acc = v / a
    total = 2.0 * t_acc + (L - 2.0 * s_acc) / v
    return np.where(
        s <= s_acc, np.sqrt(2.0 * np.maximum(s, 0.0) / a),
        np.where(s >= L - s_acc, total - np.sqrt(2.0 * np.maximum(L - s, 0.0) / a), t_acc + (s - s_acc) / v),
    )


@lru_cache(maxsize=32)
def _footprint_offsets(radius_m: float, resolution_m: float) -> np.ndarray:
    """(F, 2) points covering a disc: concentric rings spaced at most half a cell apart."""
    pts = [(0.0, 0.0)]
    step = 0.5 * resolution_m
    n_rings = int(math.ceil(radius_m / step))
    for i in range(1, n_rings + 1):
        rho = min(i * step, radius_m)
        n = max(6, int(math.ceil(2 * math.pi * rho / step)))
        a = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
        pts.extend(zip(rho * np.cos(a), rho * np.sin(a)))
    out = np.array(pts)
    out.setflags(write=False)
    return out


class _FootprintMask:
    """Per-cell classification of a grid for one footprint disc, built once per (grid, radius).

    ``cls[row + pad, col + pad]`` (the grid padded by ``pad`` cells of "off the grid"):
    0 = every pose in the cell passes the sampled-footprint check (no occupied or
    off-grid cell within ``radius`` of any point of the cell, a small float margin added),
    1 = every pose in the cell fails it (an occupied cell's centre is within ``radius`` of
    every point of the cell, so a footprint sample -- spaced < 0.4 cells from any point of
    the disc -- falls in it), 2 = undecided: the sampled check runs for that pose.  So the
    result equals the sampled check; class 0 alone makes it conservative.
    """

    __slots__ = ("cls", "pad", "res", "ox", "oy", "offsets", "grid_ref")

    def __init__(self, grid: OccupancyGrid, radius_m: float, offsets: np.ndarray) -> None:
        res = float(grid.resolution_m)
        rc = radius_m / res  # radius in cells
        pad = int(math.ceil(rc)) + 2
        h, w = grid.shape
        occ = np.ones((h + 2 * pad, w + 2 * pad), dtype=bool)  # off the grid counts as occupied
        occ[pad:pad + h, pad:pad + w] = grid.occupied
        n = int(math.ceil(rc)) + 1
        d = np.arange(-n, n + 1)
        di, dj = np.abs(d)[:, None], np.abs(d)[None, :]
        # min distance between two cells (di, dj) apart, in cells; "may hit" if <= radius (+ float margin)
        gap2 = np.maximum(di - 1, 0) ** 2 + np.maximum(dj - 1, 0) ** 2
        may = _dilate(occ, gap2 <= (rc + 1e-6) ** 2)
        # max distance from any point of a cell to the centre of a cell (di, dj) away, in cells
        far2 = (di + 0.5) ** 2 + (dj + 0.5) ** 2
        sure = far2 <= (rc - 1e-6) ** 2 if rc > 0 else np.zeros_like(far2, dtype=bool)
        sure[n, n] = True  # the footprint's centre sample is the pose itself
        hit = _dilate(occ, sure)
        cls = np.full(occ.shape, 2, dtype=np.int8)
        cls[~may] = 0
        cls[hit] = 1
        cls.setflags(write=False)
        self.cls, self.pad, self.res = cls, pad, res
        self.ox, self.oy = grid.origin_xy
        self.offsets = offsets

    def classify(self, xy: np.ndarray) -> np.ndarray:
        """(P,) int8 class of the cells of (P, 2) world points (1 off the padded grid)."""
        col = np.floor((xy[:, 0] - self.ox) / self.res).astype(np.intp) + self.pad
        row = np.floor((xy[:, 1] - self.oy) / self.res).astype(np.intp) + self.pad
        H, W = self.cls.shape
        inside = (row >= 0) & (row < H) & (col >= 0) & (col < W)
        if inside.all():
            return self.cls[row, col]
        out = np.ones(xy.shape[0], dtype=np.int8)
        out[inside] = self.cls[row[inside], col[inside]]
        return out

    def valid(self, grid: OccupancyGrid, xy: np.ndarray, cls: np.ndarray) -> np.ndarray:
        """(P,) bool: the sampled-footprint check of (P, 2) points of classes ``cls`` (samples only for class 2)."""
        ok = cls == 0
        undecided = np.flatnonzero(cls == 2)
        if undecided.size:
            pts = xy[undecided][:, None, :] + self.offsets[None, :, :]
            ok[undecided] = ~grid.is_occupied(pts).any(axis=1)
        return ok


def _dilate(mask: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """Binary dilation of ``mask`` by a symmetric (2n+1, 2n+1) ``kernel`` whose rows are centred intervals.

    Zero outside ``mask``.  Per kernel row offset ``di`` with half-width ``w``:
    a horizontal running-OR of width ``2w+1`` (prefix sums), shifted by ``di`` rows.
    """
    h, w_ = mask.shape
    n = kernel.shape[0] // 2
    cs = np.zeros((h, w_ + 1), dtype=np.int32)
    np.cumsum(mask, axis=1, out=cs[:, 1:])
    j = np.arange(w_)
    rows: dict[int, np.ndarray] = {}
    out = np.zeros_like(mask)
    for k in range(kernel.shape[0]):
        row = kernel[k]
        if not row.any():
            continue
        hw = int(n - np.argmax(row))  # centred interval [-hw, hw]
        if hw not in rows:
            rows[hw] = (cs[:, np.minimum(j + hw + 1, w_)] - cs[:, np.maximum(j - hw, 0)]) > 0
        hr, di = rows[hw], k - n
        if di >= 0:
            out[: h - di] |= hr[di:]
        else:
            out[-di:] |= hr[: h + di]
    return out


_MASKS: "weakref.WeakKeyDictionary[OccupancyGrid, dict[float, _FootprintMask]]" = weakref.WeakKeyDictionary()


def _footprint_mask(grid: OccupancyGrid, radius_m: float, offsets: np.ndarray) -> _FootprintMask:
    """The cached :class:`_FootprintMask` of ``grid`` (identity-keyed, dropped with the grid)."""
    per = _MASKS.get(grid)
    if per is None:
        per = {}
        _MASKS[grid] = per
    m = per.get(radius_m)
    if m is None:
        m = per[radius_m] = _FootprintMask(grid, radius_m, offsets)
    return m


def _plain_grid(grid: OccupancyGrid) -> bool:
    """True unless a subclass changed what "occupied" means (then the sampled check runs as is)."""
    t = type(grid)
    return t.is_occupied is OccupancyGrid.is_occupied and t.world_to_cell is OccupancyGrid.world_to_cell


def grid_validity(grid: OccupancyGrid, radius_m: float) -> Validity:
    """A validity callable: a pose is valid if no point of its disc is occupied or off the grid.

    ``unknown`` cells count as free (the planners' convention).  The disc is
    sampled (:func:`_footprint_offsets`: rings half a cell apart); the result
    is that sampled check, computed with one lookup per pose in a per-cell
    classification built once per grid and radius (cached on the grid
    object, which is treated as immutable: its arrays are read-only) and the
    samples only for poses in the few cells next to the decision boundary.
    """
    if radius_m < 0 or not math.isfinite(radius_m):
        raise InvalidInputError(f"radius_m must be finite and >= 0, got {radius_m}")
    if not _plain_grid(grid):
        return _sampled_validity(grid, radius_m)
    offs = _footprint_offsets(float(radius_m), float(grid.resolution_m)) if radius_m > 0 else np.zeros((1, 2))
    mask = _footprint_mask(grid, float(radius_m), offs)

    def valid(poses: np.ndarray) -> np.ndarray:
        xy = np.asarray(poses, dtype=float).reshape(-1, 3)[:, :2]
        return mask.valid(grid, xy, mask.classify(xy))

    return valid


def _grid_arcs_free(grid: OccupancyGrid, radius_m: float, arcs: np.ndarray) -> np.ndarray:
    """(D,) bool: which of the (D, K, 3) pose sequences pass the grid check at every pose.

    Equal to ``grid_validity(grid, radius_m)`` over all poses, with the
    sampled check skipped for arcs already decided by a cell that fails.
    """
    n_arcs, k = arcs.shape[:2]
    if not _plain_grid(grid):
        return _sampled_validity(grid, radius_m)(arcs.reshape(-1, 3)).reshape(n_arcs, k).all(axis=1)
    offs = _footprint_offsets(float(radius_m), float(grid.resolution_m)) if radius_m > 0 else np.zeros((1, 2))
    mask = _footprint_mask(grid, float(radius_m), offs)
    xy = arcs[..., :2].reshape(-1, 2)
    c = mask.classify(xy).reshape(n_arcs, k)
    ok = ~(c == 1).any(axis=1)
    undecided = (c == 2) & ok[:, None]
    if undecided.any():
        sel = np.flatnonzero(undecided.reshape(-1))
        v = np.ones(n_arcs * k, dtype=bool)
        v[sel] = mask.valid(grid, xy[sel], np.full(sel.size, 2, dtype=np.int8))
        ok &= v.reshape(n_arcs, k).all(axis=1)
    return ok


def _sampled_validity(grid: OccupancyGrid, radius_m: float) -> Validity:
    """The reference check: every footprint sample through ``OccupancyGrid.is_occupied`` (tests compare with it)."""
    offs = _footprint_offsets(float(radius_m), float(grid.resolution_m)) if radius_m > 0 else np.zeros((1, 2))

    def valid(poses: np.ndarray) -> np.ndarray:
        xy = np.asarray(poses, dtype=float)[:, None, :2] + offs[None, :, :]
        return ~grid.is_occupied(xy).any(axis=1)

    return valid


def recovery_set(
    start: Pose2D,
    config: RecoveryConfig | None = None,
    *,
    t0_s: float = 0.0,
    validity: Validity | None = None,
    grid: OccupancyGrid | None = None,
) -> RecoverySet:
    """All recovery candidates from ``start``, with the rejected ones and why."""
    cfg = config or RecoveryConfig()
    if not isinstance(start, Pose2D):
        raise InvalidInputError(f"start must be a Pose2D, got {type(start).__name__}")
    devs = cfg.deviations_rad()
    k = max(2, int(math.ceil(cfg.length_m / cfg.sample_spacing_m - 1e-9)) + 1)
    t = t0_s + arc_times(np.linspace(0.0, cfg.length_m, k), cfg.length_m, cfg.speed_mps, cfg.accel_mps2)
    t.setflags(write=False)
    checks: list[Validity] = []
    if validity is not None:
        checks.append(validity)
    if grid is not None and not isinstance(grid, OccupancyGrid):
        raise InvalidInputError(f"grid must be an OccupancyGrid, got {type(grid).__name__}")
    curv_ok = np.abs(devs) / cfg.length_m <= cfg.max_curvature_per_m + 1e-12
    arcs = {int(d): arc_poses(start, devs, int(d), cfg.length_m, k) for d in cfg.directions}
    free = {}
    for d, P in arcs.items():
        ok = np.ones(len(devs), dtype=bool)
        if grid is not None:
            ok &= _grid_arcs_free(grid, cfg.robot_radius_m + cfg.min_clearance_m, P[:, 1:, :])
        if checks:
            flat = P[:, 1:, :].reshape(-1, 3)
            for chk in checks:
                v = np.asarray(chk(flat), dtype=bool).reshape(-1)
                if v.shape != (flat.shape[0],):
                    raise InvalidInputError(
                        f"validity callable returned shape {v.shape} for {flat.shape[0]} poses; it must return one bool per pose"
                    )
                ok &= v.reshape(len(devs), k - 1).all(axis=1)
        free[d] = ok
    cands: list[RecoveryCandidate] = []
    rejected: list[RejectedCandidate] = []
    dev_list = devs.tolist()
    curv_list = curv_ok.tolist()
    for d in cfg.directions:
        dirs = np.full(k, int(d), dtype=np.int8)
        dirs.setflags(write=False)
        P = arcs[int(d)]
        P.setflags(write=False)  # views P[i] inherit it
        free_list = free[int(d)].tolist()
        for i, dev in enumerate(dev_list):
            if not curv_list[i]:
                rejected.append(RejectedCandidate(d, dev, "curvature"))
            elif not free_list[i]:
                rejected.append(RejectedCandidate(d, dev, "collision"))
            else:
                # the documented trusted constructor: the arrays are valid and read-only by design (~50 us saved
                # per Trajectory, 62 per veto; tests compare with the validating constructor)
                cands.append(RecoveryCandidate(Trajectory._trusted(t, P[i], dirs), d, dev))
    return RecoverySet(tuple(cands), tuple(rejected))


def recovery_candidates(
    start: Pose2D,
    config: RecoveryConfig | None = None,
    *,
    t0_s: float = 0.0,
    validity: Validity | None = None,
    grid: OccupancyGrid | None = None,
) -> list[Trajectory]:
    """The feasible recovery arcs from ``start`` (see :func:`recovery_set` for the metadata)."""
    return [c.trajectory for c in recovery_set(start, config, t0_s=t0_s, validity=validity, grid=grid).candidates]


__all__: Sequence[str] = [
    "RecoveryCandidate", "RecoveryConfig", "RecoverySet", "RejectedCandidate", "Validity", "arc_poses", "arc_times",
    "grid_validity", "recovery_candidates", "recovery_set",
]
