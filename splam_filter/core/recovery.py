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
possible.

Imports numpy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import Callable, Sequence

import numpy as np

from splam_filter.core.errors import ConfigError, InvalidInputError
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
    ``robot_radius_m`` 0.2 and ``min_clearance_m`` 0.05: footprint disc for the
    grid check (ours; a TurtleBot-sized robot).  ``max_curvature_per_m``: robot
    limit, inf by default (a 30 deg, 1 m arc has curvature 0.52 1/m).
    """

    length_m: float = 1.0
    max_deviation_rad: float = math.radians(30.0)
    deviation_step_rad: float = math.radians(2.0)
    directions: tuple[Direction, ...] = (Direction.FORWARD, Direction.BACKWARD)
    speed_mps: float = 0.3
    accel_mps2: float | None = 0.5
    sample_spacing_m: float = 0.05
    robot_radius_m: float = 0.2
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


def grid_validity(grid: OccupancyGrid, radius_m: float) -> Validity:
    """A validity callable: a pose is valid if no point of its disc is occupied or off the grid.

    ``unknown`` cells count as free (the planners' convention).
    """
    if radius_m < 0 or not math.isfinite(radius_m):
        raise InvalidInputError(f"radius_m must be finite and >= 0, got {radius_m}")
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
    if grid is not None:
        checks.append(grid_validity(grid, cfg.robot_radius_m + cfg.min_clearance_m))
    curv_ok = np.abs(devs) / cfg.length_m <= cfg.max_curvature_per_m + 1e-12
    arcs = {int(d): arc_poses(start, devs, int(d), cfg.length_m, k) for d in cfg.directions}
    free = {}
    for d, P in arcs.items():
        ok = np.ones(len(devs), dtype=bool)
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
    new, setattr_ = object.__new__, object.__setattr__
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
                # trusted construction (the arrays are valid by design; ~50 us saved per Trajectory, 62 per veto;
                # tests compare with the validating constructor) and the fields of the frozen RecoveryCandidate
                tr = new(Trajectory)
                setattr_(tr, "t_s", t)
                setattr_(tr, "poses", P[i])
                setattr_(tr, "direction", dirs)
                c = new(RecoveryCandidate)
                setattr_(c, "trajectory", tr)
                setattr_(c, "direction", d)
                setattr_(c, "deviation_rad", dev)
                cands.append(c)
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
