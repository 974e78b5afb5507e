"""Plain data types shared by every component.

Frames and units (rule: units in names, metres and radians inside):

* ``world``: the planar metric frame the robot plans in (x, y on the floor, z up).
  In simulation it is the map frame; on a real robot the odometry frame.
* ``base``: the robot, x forward, y left, z up, origin on the floor at the axle centre.
* ``camera``: OpenCV convention, x right, y down, z along the optical axis.
* ``slam``: the arbitrary, scale-free frame of a monocular SLAM map.

Transforms are named ``a_from_b`` (a 4x4 matrix mapping points in ``b`` to ``a``).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from enum import Enum, IntEnum
from typing import TYPE_CHECKING, Any

import numpy as np

from splam_filter.core.errors import InvalidInputError, InvalidTrajectoryError

if TYPE_CHECKING:  # core/filter.py imports this module; the annotation only needs the name
    from splam_filter.core.filter import FilterDecision


def wrap_angle(a):
    """Wrap an angle (or array of angles) in radians to [-pi, pi)."""
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def _finite(name: str, *values: float) -> None:
    for v in values:
        if type(v) is float and math.isfinite(v):  # the common case, checked first (hot paths build poses)
            continue
        if not isinstance(v, (int, float, np.floating, np.integer)) or not math.isfinite(float(v)):
            raise InvalidInputError(f"{name} must be a finite number, got {v!r}")


# ------------------------------------------------------------------- poses
@dataclass(frozen=True)
class Pose2D:
    """A planar robot pose in the world frame: metres and radians."""

    x: float
    y: float
    yaw: float

    def __post_init__(self) -> None:
        _finite("Pose2D", self.x, self.y, self.yaw)

    def as_array(self) -> np.ndarray:
        return np.array([self.x, self.y, self.yaw], dtype=float)

    @classmethod
    def from_array(cls, a) -> "Pose2D":
        a = np.asarray(a, dtype=float).reshape(-1)
        if a.shape != (3,):
            raise InvalidInputError(f"Pose2D.from_array needs 3 values (x, y, yaw), got shape {a.shape}")
        return cls(float(a[0]), float(a[1]), float(a[2]))

    def world_from_base(self) -> np.ndarray:
        """The 4x4 transform of this pose (base frame into world frame)."""
        return se2_to_se3(self.x, self.y, self.yaw)


def se2_to_se3(x: float, y: float, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[0, 3], T[1, 3] = x, y
    return T


@dataclass(frozen=True)
class Goal:
    """A goal position in the world frame; reached within ``tolerance_m``.

    ``yaw`` is optional (None: any final heading).
    """

    x: float
    y: float
    tolerance_m: float = 0.25
    yaw: float | None = None

    def __post_init__(self) -> None:
        _finite("Goal", self.x, self.y, self.tolerance_m)
        if self.yaw is not None:
            _finite("Goal.yaw", self.yaw)
        if self.tolerance_m <= 0:
            raise InvalidInputError(f"Goal.tolerance_m must be > 0, got {self.tolerance_m}")

    def reached_by(self, pose: Pose2D) -> bool:
        return math.hypot(pose.x - self.x, pose.y - self.y) <= self.tolerance_m


class Direction(IntEnum):
    """Driving direction of a trajectory sample (the paper's eta)."""

    FORWARD = 1
    BACKWARD = -1


# -------------------------------------------------------------- trajectory
@dataclass(frozen=True, eq=False)
class Trajectory:
    """A timed planar trajectory.

    ``t_s``: (N,) seconds, strictly increasing.  ``poses``: (N, 3) world-frame
    x [m], y [m], yaw [rad].  ``direction``: (N,) int8, +1 forward / -1
    backward: the direction of the motion from sample i to i+1 (the last entry
    repeats the previous one).  Validated on construction; arrays are made
    read-only.
    """

    t_s: np.ndarray
    poses: np.ndarray
    direction: np.ndarray

    def __post_init__(self) -> None:
        t = np.array(self.t_s, dtype=float).reshape(-1)
        p = np.array(self.poses, dtype=float)
        d = np.array(self.direction).reshape(-1)
        if t.size < 2:
            raise InvalidTrajectoryError(f"a trajectory needs at least 2 samples, got {t.size}")
        if p.shape != (t.size, 3):
            raise InvalidTrajectoryError(f"poses must have shape ({t.size}, 3), got {p.shape}")
        if d.shape != (t.size,):
            raise InvalidTrajectoryError(f"direction must have shape ({t.size},), got {d.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))):
            raise InvalidTrajectoryError("trajectory contains NaN or infinite values")
        if not np.all(np.diff(t) > 0):
            i = int(np.argmax(~(np.diff(t) > 0)))
            raise InvalidTrajectoryError(f"time must be strictly increasing; t[{i}]={t[i]} >= t[{i+1}]={t[i+1]}")
        if not ((d == 1) | (d == -1)).all():
            raise InvalidTrajectoryError("direction entries must be +1 (forward) or -1 (backward)")
        d = d.astype(np.int8)
        for a in (t, p, d):
            a.setflags(write=False)
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "poses", p)
        object.__setattr__(self, "direction", d)

    @classmethod
    def _trusted(cls, t_s: np.ndarray, poses: np.ndarray, direction: np.ndarray) -> "Trajectory":
        """INTERNAL trusted constructor: no validation, no conversion, no copy.

        For hot paths in this package (step cutting, recovery arcs) whose arrays are valid BY
        CONSTRUCTION: ``t_s`` (N,) float64 strictly increasing, ``poses`` (N, 3) float64 finite,
        ``direction`` (N,) int8 of +-1, all C-contiguous, N >= 2, and ALREADY READ-ONLY (views of a
        read-only array are; the caller freezes fresh ones, once per shared buffer).  Saves ~50 us per
        trajectory.  Tests compare its results with the validating constructor; everything else uses
        ``Trajectory(...)``.
        """
        tr = object.__new__(cls)
        object.__setattr__(tr, "t_s", t_s)
        object.__setattr__(tr, "poses", poses)
        object.__setattr__(tr, "direction", direction)
        return tr

    # -- basic properties
    def __len__(self) -> int:
        return int(self.t_s.size)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])

    @property
    def start(self) -> Pose2D:
        return Pose2D.from_array(self.poses[0])

    @property
    def end(self) -> Pose2D:
        return Pose2D.from_array(self.poses[-1])

    def arc_length_m(self) -> np.ndarray:
        """Cumulative path length at each sample, (N,) metres, starting at 0."""
        seg = np.hypot(np.diff(self.poses[:, 0]), np.diff(self.poses[:, 1]))
        return np.concatenate([[0.0], np.cumsum(seg)])

    @property
    def length_m(self) -> float:
        return float(self.arc_length_m()[-1])

    def sample(self, t_s: float) -> Pose2D:
        """Pose at time ``t_s`` (linear in position, shortest-angle in yaw), clamped to the ends."""
        t = float(np.clip(t_s, self.t_s[0], self.t_s[-1]))
        i = int(np.clip(np.searchsorted(self.t_s, t, side="right") - 1, 0, len(self) - 2))
        a = (t - self.t_s[i]) / (self.t_s[i + 1] - self.t_s[i])
        p0, p1 = self.poses[i], self.poses[i + 1]
        yaw = p0[2] + a * float(wrap_angle(p1[2] - p0[2]))
        return Pose2D(float(p0[0] + a * (p1[0] - p0[0])), float(p0[1] + a * (p1[1] - p0[1])), float(wrap_angle(yaw)))

    def shifted(self, dt_s: float) -> "Trajectory":
        return Trajectory(self.t_s + dt_s, self.poses, self.direction)

    def slice(self, i0: int, i1: int) -> "Trajectory":
        """Samples i0..i1 inclusive."""
        return Trajectory(self.t_s[i0 : i1 + 1], self.poses[i0 : i1 + 1], self.direction[i0 : i1 + 1])

    def then(self, other: "Trajectory") -> "Trajectory":
        """This trajectory followed by ``other``, re-timed to start when this one ends.

        ``other`` must start where this one ends (position within 1 cm, heading
        within 1 degree): splices are never silently bridged.
        """
        gap = np.hypot(*(other.poses[0, :2] - self.poses[-1, :2]))
        dyaw = abs(float(wrap_angle(other.poses[0, 2] - self.poses[-1, 2])))
        if gap > 0.01 or dyaw > math.radians(1.0):
            raise InvalidTrajectoryError(
                f"cannot join trajectories: gap {gap:.3f} m, heading jump {math.degrees(dyaw):.2f} deg"
            )
        o = other.shifted(self.t_s[-1] - other.t_s[0])
        d = np.concatenate([self.direction[:-1], [other.direction[0]], o.direction[1:]])
        return Trajectory(
            np.concatenate([self.t_s, o.t_s[1:]]),
            np.concatenate([self.poses, o.poses[1:]]),
            d,
        )

    def __repr__(self) -> str:
        return f"Trajectory(n={len(self)}, duration={self.duration_s:.2f}s, length={self.length_m:.2f}m)"


# ------------------------------------------------------------------- world
@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """What a planner may know of the world: a 2D occupancy grid.

    ``occupied``: (H, W) bool, row = y index, column = x index.  Cell (i, j)
    covers x in [origin_x + j*res, origin_x + (j+1)*res) and likewise for y.
    ``unknown`` (optional, same shape): cells never observed; planners treat
    them as free (the paper's navigation stack explores with unknown = free).
    """

    occupied: np.ndarray
    resolution_m: float
    origin_xy: tuple[float, float] = (0.0, 0.0)
    unknown: np.ndarray | None = None

    def __post_init__(self) -> None:
        occ = np.array(self.occupied, dtype=bool)
        if occ.ndim != 2 or occ.size == 0:
            raise InvalidInputError(f"OccupancyGrid.occupied must be a non-empty 2D array, got shape {occ.shape}")
        _finite("OccupancyGrid.resolution_m", self.resolution_m)
        if self.resolution_m <= 0:
            raise InvalidInputError("OccupancyGrid.resolution_m must be > 0")
        _finite("OccupancyGrid.origin_xy", *self.origin_xy)
        occ.setflags(write=False)
        object.__setattr__(self, "occupied", occ)
        object.__setattr__(self, "origin_xy", (float(self.origin_xy[0]), float(self.origin_xy[1])))
        if self.unknown is not None:
            unk = np.array(self.unknown, dtype=bool)
            if unk.shape != occ.shape:
                raise InvalidInputError("OccupancyGrid.unknown must have the shape of occupied")
            unk.setflags(write=False)
            object.__setattr__(self, "unknown", unk)

    @property
    def shape(self) -> tuple[int, int]:
        return self.occupied.shape  # type: ignore[return-value]

    @property
    def extent_xy(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) in metres."""
        h, w = self.shape
        x0, y0 = self.origin_xy
        return (x0, x0 + w * self.resolution_m, y0, y0 + h * self.resolution_m)

    def world_to_cell(self, xy) -> tuple[np.ndarray, np.ndarray]:
        """(rows, cols) integer indices for (..., 2) world points (may be out of bounds)."""
        xy = np.asarray(xy, dtype=float)
        col = np.floor((xy[..., 0] - self.origin_xy[0]) / self.resolution_m).astype(int)
        row = np.floor((xy[..., 1] - self.origin_xy[1]) / self.resolution_m).astype(int)
        return row, col

    def in_bounds(self, xy) -> np.ndarray:
        r, c = self.world_to_cell(xy)
        h, w = self.shape
        return (r >= 0) & (r < h) & (c >= 0) & (c < w)

    def is_occupied(self, xy) -> np.ndarray:
        """True where a world point is in an occupied cell or outside the grid."""
        r, c = self.world_to_cell(xy)
        h, w = self.shape
        inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
        out = np.ones(r.shape, dtype=bool)
        out[inside] = self.occupied[r[inside], c[inside]]
        return out


# -------------------------------------------------------------- perception
@dataclass(frozen=True)
class CameraModel:
    """A pinhole camera (no distortion) and its mounting on the robot.

    ``base_from_camera``: 4x4, camera frame in OpenCV convention.
    """

    width_px: int
    height_px: int
    fx: float
    fy: float
    cx: float
    cy: float
    base_from_camera: tuple[tuple[float, ...], ...] = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        _finite("CameraModel", self.fx, self.fy, self.cx, self.cy)
        if self.width_px <= 0 or self.height_px <= 0 or self.fx <= 0 or self.fy <= 0:
            raise InvalidInputError("CameraModel needs positive image size and focal lengths")
        if self.base_from_camera is None:
            object.__setattr__(self, "base_from_camera", tuple(map(tuple, camera_mount(0.0, 0.0, 0.3))))
        M = np.asarray(self.base_from_camera, dtype=float)
        if M.shape != (4, 4) or not np.all(np.isfinite(M)):
            raise InvalidInputError("CameraModel.base_from_camera must be a finite 4x4 matrix")

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    def base_from_camera_matrix(self) -> np.ndarray:
        return np.asarray(self.base_from_camera, dtype=float)

    @classmethod
    def from_fovy(cls, width_px: int, height_px: int, fovy_deg: float, base_from_camera=None) -> "CameraModel":
        """Intrinsics exactly as MuJoCo renders a camera with vertical field of view ``fovy_deg``.

        The principal point is the image centre in pixel-centre coordinates, ((W-1)/2, (H-1)/2),
        where MuJoCo puts it (checked against rendered markers in tests/sim/test_world.py).
        """
        f = 0.5 * height_px / math.tan(math.radians(fovy_deg) / 2.0)
        bfc = None if base_from_camera is None else tuple(map(tuple, np.asarray(base_from_camera, dtype=float)))
        return cls(width_px, height_px, f, f, (width_px - 1) / 2.0, (height_px - 1) / 2.0, bfc)  # type: ignore[arg-type]


def camera_mount(x_m: float, y_m: float, z_m: float, pitch_rad: float = 0.0) -> np.ndarray:
    """``base_from_camera`` for a forward-looking camera at (x, y, z) in the base frame.

    ``pitch_rad`` > 0 tilts the optical axis down.
    """
    # camera axes expressed in the base frame: x_cam = -y_base, y_cam = -z_base, z_cam = x_base
    R = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    c, s = math.cos(pitch_rad), math.sin(pitch_rad)
    Ry = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])  # rotate about base y (pitch down for s > 0)
    T = np.eye(4)
    T[:3, :3] = Ry @ R
    T[:3, 3] = (x_m, y_m, z_m)
    return T


class TrackingState(Enum):
    """What a SLAM backend reports for the latest frame."""

    NOT_INITIALIZED = "not_initialized"
    OK = "ok"
    LOST = "lost"
    RELOCALIZED = "relocalized"  # tracking came back after LOST (against the old map)


@dataclass(frozen=True, eq=False)
class PerceptionState:
    """What the filter needs from SLAM, in the metric world frame.

    ``points_world``: (N, 3) map points tracked in the current frame, metres.
    ``world_from_camera``: 4x4 current camera pose.  ``alignment_residual_m``:
    RMS residual of the SLAM-to-world Sim(3) that produced these numbers
    (0 when they come from a metric source; large means do not trust).
    A plain data type: fill it from any SLAM.
    """

    points_world: np.ndarray
    world_from_camera: np.ndarray
    camera: CameraModel
    tracking: TrackingState = TrackingState.OK
    alignment_residual_m: float = 0.0

    def __post_init__(self) -> None:
        pts = np.array(self.points_world, dtype=float).reshape(-1, 3) if np.size(self.points_world) else np.zeros((0, 3))
        T = np.array(self.world_from_camera, dtype=float)
        if T.shape != (4, 4):
            raise InvalidInputError(f"world_from_camera must be 4x4, got {T.shape}")
        if not (np.all(np.isfinite(pts)) and np.all(np.isfinite(T))):
            raise InvalidInputError("PerceptionState contains NaN or infinite values")
        for a in (pts, T):
            a.setflags(write=False)
        object.__setattr__(self, "points_world", pts)
        object.__setattr__(self, "world_from_camera", T)


# ----------------------------------------------------------------- planning
class PlanStatus(Enum):
    SUCCESS = "success"
    START_INVALID = "start_invalid"
    GOAL_INVALID = "goal_invalid"
    NO_PATH = "no_path"
    TIMEOUT = "timeout"
    SOLVER_FAILED = "solver_failed"
    INNER_FAILED = "inner_failed"
    SCORER_FAILED = "scorer_failed"
    NO_SAFE_ACTION = "no_safe_action"
    COMMITMENT_BROKEN = "commitment_broken"


@dataclass(frozen=True, eq=False)
class PlanningRequest:
    """Everything a trajectory generator is given.

    ``world``: the grid the planner may know (None: free space).
    ``perception``: the current SLAM state, for filters and perception-aware planners.
    ``seed``: randomness is passed in; same request, same seed, same plan
    (where the backend allows).  ``time_budget_s``: a soft budget.
    ``vetoes_here``: how many earlier planning cycles of the caller's closed loop, planned from about this
    pose, ended in a filter's veto (the navigator counts; 0 by default): how a stateless filter knows it is in
    a limit cycle (``FilterConfig.max_vetoes_at_pose``).
    ``direction``: the driving direction the plan should have (``Direction.FORWARD`` / ``BACKWARD``; None: the
    generator's own choice).  A generator that can drive both ways honours it (the Bernstein planners do) or
    raises a :class:`~splam_filter.core.errors.PlanningError`; one that cannot may ignore it.  Set by a
    perception-aware layer (:class:`~splam_filter.core.direction.SlamAwareDirection`) that compares the
    directions; ``start_direction`` is different: how the robot arrives at the start.
    ``avoid_xy``: positions ((x, y) pairs, world frame) where steps were vetoed earlier in this run -- the end
    points of the vetoed steps (the navigator collects them; a filter adds its own vetoed step's end to its
    replan): a global planner may route around them (``GridPathConfig.avoid_radius_m``); others ignore them.
    """

    start: Pose2D
    goal: Goal
    world: OccupancyGrid | None = None
    perception: PerceptionState | None = None
    seed: int = 0
    time_budget_s: float = 1.0
    start_direction: Direction | None = None
    vetoes_here: int = 0
    avoid_xy: tuple[tuple[float, float], ...] = ()
    direction: Direction | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.start, Pose2D):
            raise InvalidInputError(f"PlanningRequest.start must be a Pose2D, got {type(self.start).__name__}")
        if self.direction is not None:
            if isinstance(self.direction, bool) or self.direction not in (1, -1):
                raise InvalidInputError(f"PlanningRequest.direction must be Direction.FORWARD, Direction.BACKWARD or "
                                        f"None, got {self.direction!r}")
            object.__setattr__(self, "direction", Direction(int(self.direction)))
        if isinstance(self.vetoes_here, bool) or not isinstance(self.vetoes_here, (int, np.integer)) or self.vetoes_here < 0:
            raise InvalidInputError(f"PlanningRequest.vetoes_here must be an integer >= 0, got {self.vetoes_here!r}")
        try:
            a = np.asarray(self.avoid_xy, dtype=float).reshape(-1, 2) if len(self.avoid_xy) else np.zeros((0, 2))
        except (TypeError, ValueError) as e:
            raise InvalidInputError(f"PlanningRequest.avoid_xy must be (x, y) pairs, got {self.avoid_xy!r}") from e
        if not (isinstance(self.avoid_xy, tuple) and len(a) == len(self.avoid_xy) and np.all(np.isfinite(a))):
            raise InvalidInputError(f"PlanningRequest.avoid_xy must be a tuple of finite (x, y) pairs, got "
                                    f"{self.avoid_xy!r}")
        if not isinstance(self.goal, Goal):
            raise InvalidInputError(f"PlanningRequest.goal must be a Goal, got {type(self.goal).__name__}")
        _finite("PlanningRequest.time_budget_s", self.time_budget_s)


# Tolerances of a commitment against its trajectory (the arc length is recomputed from the samples).
COMMIT_LENGTH_TOL_M = 1e-6


@dataclass(frozen=True)
class Commitment:
    """The prefix of a plan's trajectory the robot must execute before it plans again.

    ``end_index``: the last committed sample of ``Plan.trajectory`` (the
    prefix is samples ``0..end_index`` inclusive, so ``end_index >= 1``).
    ``length_m``: the prefix's arc length (checked against the trajectory by
    :class:`Plan`; 0 for an in-place rotation).  ``source``: repr of the layer
    that made the commitment (e.g. the filter that spliced a recovery arc).
    ``reason``: why, for logs (e.g. ``"recovery arc"``).

    A commitment is what an inner layer scored and promised; a wrapper that
    re-times or reshapes the trajectory must carry it onto its own output
    (:meth:`splam_filter.core.wrapper.GeneratorWrapper.carry_commitment`) or
    raise :class:`~splam_filter.core.errors.CommitmentError`.
    """

    end_index: int
    length_m: float
    source: str
    reason: str = ""

    def __post_init__(self) -> None:
        if isinstance(self.end_index, bool) or not isinstance(self.end_index, (int, np.integer)) or self.end_index < 1:
            raise InvalidInputError(f"Commitment.end_index must be an int >= 1 (the last committed sample), "
                                    f"got {self.end_index!r}")
        object.__setattr__(self, "end_index", int(self.end_index))
        _finite("Commitment.length_m", self.length_m)
        if self.length_m < 0:
            raise InvalidInputError(f"Commitment.length_m must be >= 0, got {self.length_m}")
        object.__setattr__(self, "length_m", float(self.length_m))
        if not isinstance(self.source, str) or not self.source:
            raise InvalidInputError("Commitment.source must name the layer that committed (a non-empty str)")

    @classmethod
    def prefix(cls, trajectory: "Trajectory", end_index: int, source: str, reason: str = "") -> "Commitment":
        """The commitment to samples ``0..end_index`` of ``trajectory`` (its arc length measured there)."""
        if not 1 <= int(end_index) <= len(trajectory) - 1:
            raise InvalidInputError(f"Commitment.prefix: end_index {end_index} outside 1..{len(trajectory) - 1}")
        return cls(int(end_index), float(trajectory.arc_length_m()[int(end_index)]), source, reason)

    def check(self, trajectory: "Trajectory") -> None:
        """Raise :class:`InvalidInputError` unless this commitment describes a prefix of ``trajectory``."""
        n = len(trajectory)
        if self.end_index > n - 1:
            raise InvalidInputError(f"Commitment from {self.source} ends at sample {self.end_index} but the trajectory "
                                    f"has {n} samples; the wrapper that changed the trajectory must carry the "
                                    "commitment (GeneratorWrapper.carry_commitment)")
        s = float(trajectory.arc_length_m()[self.end_index])
        if abs(s - self.length_m) > COMMIT_LENGTH_TOL_M + 1e-9 * self.length_m:
            raise InvalidInputError(f"Commitment from {self.source}: length_m={self.length_m:.6f} but the trajectory's "
                                    f"arc length at sample {self.end_index} is {s:.6f} m; the commitment does not "
                                    "describe this trajectory")


def prefix_by_length(trajectory: "Trajectory", length_m: float) -> "Trajectory":
    """The first ``length_m`` of arc length (at least two samples), cut at a sample.

    The cut is the first sample at or beyond ``length_m``.  A trajectory that
    does not move (an in-place rotation) is returned whole: time decides.
    """
    s = trajectory.arc_length_m()
    if s[-1] <= 1e-9:
        return trajectory
    i = int(np.searchsorted(s, length_m, side="left"))
    i = min(max(i, 1), len(trajectory) - 1)
    return trajectory.slice(0, i)


_DECISION_TYPE: list[type] = []


def _decision_type() -> type:
    """FilterDecision, imported on first use (core/filter.py imports this module) and kept."""
    if not _DECISION_TYPE:
        from splam_filter.core.filter import FilterDecision

        _DECISION_TYPE.append(FilterDecision)
    return _DECISION_TYPE[0]


@dataclass(frozen=True, eq=False)
class Plan:
    """A successful plan: the trajectory plus the record of who made it and how.

    ``generator``: repr of the generator stack.  ``interventions``: every
    :class:`~splam_filter.core.filter.FilterDecision` taken on the way to this
    trajectory, innermost first (outermost last).  ``commit``: the prefix of
    ``trajectory`` the robot must execute before replanning (a filter's
    recovery arc), or None: the caller chooses how much to execute.  Validated
    against the trajectory.  ``info``: free-form numbers for logs (solver
    iterations, planning time).

    The closed loop asks :meth:`prefix_to_execute`; nothing downstream should
    read an inner layer's bookkeeping.
    """

    trajectory: Trajectory
    generator: str
    interventions: "tuple[FilterDecision, ...]" = ()
    commit: Commitment | None = None
    info: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        iv = self.interventions
        if not isinstance(iv, tuple):
            if isinstance(iv, (list,)):
                iv = tuple(iv)
                object.__setattr__(self, "interventions", iv)
            else:
                raise InvalidInputError(f"Plan.interventions must be a tuple of FilterDecision, got {type(iv).__name__}")
        if iv:
            kind = _decision_type()
            bad = [type(x).__name__ for x in iv if not isinstance(x, kind)]
            if bad:
                raise InvalidInputError(f"Plan.interventions must hold FilterDecision records, got {bad}")
        if self.commit is not None:
            if not isinstance(self.commit, Commitment):
                raise InvalidInputError(f"Plan.commit must be a Commitment or None, got {type(self.commit).__name__}")
            if not isinstance(self.trajectory, Trajectory):
                raise InvalidInputError("Plan.commit needs Plan.trajectory to be a Trajectory")
            self.commit.check(self.trajectory)

    @property
    def decisions(self) -> "tuple[FilterDecision, ...]":
        """Deprecated: use :attr:`interventions` (and :attr:`commit` / :meth:`prefix_to_execute` for what to run)."""
        warnings.warn("Plan.decisions is deprecated: read Plan.interventions; execute Plan.prefix_to_execute(...)",
                      DeprecationWarning, stacklevel=2)
        return self.interventions

    def prefix_to_execute(self, default_length_m: float) -> Trajectory:
        """What the robot runs before it plans again.

        The committed prefix (samples ``0..commit.end_index``) when there is a
        commitment, otherwise the first ``default_length_m`` of arc length (cut
        at the first sample at or beyond it; an in-place rotation whole).
        """
        if self.commit is not None:
            return self.trajectory.slice(0, self.commit.end_index)
        _finite("prefix_to_execute.default_length_m", default_length_m)
        if default_length_m <= 0:
            raise InvalidInputError(f"prefix_to_execute needs default_length_m > 0, got {default_length_m}")
        return prefix_by_length(self.trajectory, default_length_m)
