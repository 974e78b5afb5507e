"""Cutting the next step out of a trajectory and computing its features.

The paper parametrises "the immediate subsequent part of the trajectory" as a
state-action pair: direction eta, heading change dtheta and N3D, the number of
map points seen from both the current and the next pose.  Here:

* :func:`next_step` cuts the first ~1 m of arc length of a trajectory, or up to
  its first change of driving direction, whichever comes first, interpolating
  exactly at the cut.
* Heading change: the paper uses |dtheta| between the start and end pose.  A
  planner's step may turn and turn back within 1 m (an S-bend, or an in-place
  rotation followed by a return), which the end-minus-start value hides.
  :class:`StepFeatures` records both; the filter scores the *maximum
  deviation from the start heading within the step* by default (conservative;
  equal to the paper's value on the monotone-heading arcs the paper uses) --
  see ``FilterConfig.heading_mode``.
* N3D prediction: the points of the perception state (map points tracked in
  the current frame, hence visible now) that are visible from the step's END
  camera pose: in front of the camera (z > near), projecting inside the image,
  and within a maximum range.  :func:`predict_n3d` does M poses x N points in
  one matrix product.

Imports numpy only.
"""

from __future__ import annotations

import math
import collections.abc
from dataclasses import dataclass
from enum import Enum
from typing import Sequence

import numpy as np

from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.core.protocols import Step
from splam_filter.core.types import CameraModel, Direction, Pose2D, Trajectory, wrap_angle


class HeadingMode(Enum):
    """Which heading change a step is scored with."""

    MAX_DEVIATION = "max_deviation"  # max |yaw_i - yaw_start| within the step (default, conservative)
    END = "end"  # |yaw_end - yaw_start|, the paper's literal feature


@dataclass(frozen=True)
class N3DConfig:
    """Visibility test for N3D prediction.

    ``near_m``: points closer than this along the optical axis are not seen.
    ``max_range_m``: Euclidean camera-to-point distance beyond which a point is
    not counted (monocular SLAM rarely matches far points; 10 m covers the
    paper's 7 m x 10 m rooms).  ``margin_px``: shrink the image by this many
    pixels on each side (features at the border are rarely matched).
    ``require_visible_now``: also require the point to be visible from the
    current camera (``PerceptionState.points_world`` are the points tracked in
    the current frame, so they are visible now by construction; turn this on
    when feeding a whole map).
    """

    near_m: float = 0.05
    max_range_m: float = 10.0
    margin_px: float = 0.0
    require_visible_now: bool = False

    def __post_init__(self) -> None:
        for name in ("near_m", "max_range_m", "margin_px"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ConfigError(f"N3DConfig.{name} must be a finite number >= 0, got {v!r}")
        if self.max_range_m <= self.near_m:
            raise ConfigError(f"N3DConfig.max_range_m ({self.max_range_m}) must exceed near_m ({self.near_m})")


@dataclass(frozen=True)
class StepFeatures:
    """Everything measured about one step (for scoring and for the record).

    ``heading_change_rad``: the value scored (per the heading mode);
    ``end_heading_change_rad``: |wrap(yaw_end - yaw_start)|;
    ``max_heading_deviation_rad``: max |wrap(yaw_i - yaw_start)| within the step.
    """

    direction: Direction
    heading_change_rad: float
    end_heading_change_rad: float
    max_heading_deviation_rad: float
    n3d: int
    length_m: float
    duration_s: float
    end_pose: Pose2D


def _unchecked_trajectory(t_s: np.ndarray, poses: np.ndarray, direction: np.ndarray) -> Trajectory:
    """A Trajectory from arrays this module built and knows to be valid.

    Skips ``Trajectory.__post_init__`` (about 50 us) on hot paths where the
    arrays are constructed valid by design (strictly increasing time, finite
    poses, +-1 directions).  Tests compare it with the validated constructor.
    """
    tr = object.__new__(Trajectory)
    t = np.ascontiguousarray(t_s, dtype=float)
    p = np.ascontiguousarray(poses, dtype=float)
    d = np.ascontiguousarray(direction, dtype=np.int8)
    for a in (t, p, d):
        a.setflags(write=False)
    object.__setattr__(tr, "t_s", t)
    object.__setattr__(tr, "poses", p)
    object.__setattr__(tr, "direction", d)
    return tr


def next_step(traj: Trajectory, step_length_m: float = 1.0) -> Trajectory:
    """The step about to be executed: the start of ``traj`` up to ``step_length_m``
    of arc length or the first change of driving direction, whichever is first.

    The cut is interpolated exactly (position linearly, yaw along the shortest
    angle, time linearly).  A trajectory shorter than ``step_length_m`` is
    returned whole.  In-place rotations have no arc length, so a rotation at the
    start is always part of the step (and shows in its heading change).
    """
    if not (isinstance(step_length_m, (int, float)) and math.isfinite(step_length_m) and step_length_m > 0):
        raise InvalidInputError(f"step_length_m must be a finite number > 0, got {step_length_m!r}")
    d = traj.direction
    n = len(traj)
    # last sample reachable without a change of direction: d[i] is the motion i -> i+1
    change = np.flatnonzero(d[:-1] != d[0])
    k = int(change[0]) if change.size else n - 1
    s = traj.arc_length_m()
    if s[k] <= step_length_m:
        j_end, frac = k, None
    else:
        j = int(np.searchsorted(s, step_length_m, side="left"))  # first s[j] >= L, j >= 1 since s[0] = 0 < L
        if s[j] == step_length_m:
            j_end, frac = j, None
        else:
            j_end, frac = j - 1, (step_length_m - s[j - 1]) / (s[j] - s[j - 1])
    if frac is None:
        if j_end == n - 1:
            return traj
        dirs = np.concatenate([d[:j_end], [d[j_end - 1]]])  # the last entry repeats the previous one
        return _unchecked_trajectory(traj.t_s[: j_end + 1], traj.poses[: j_end + 1], dirs)
    p0, p1 = traj.poses[j_end], traj.poses[j_end + 1]
    t0, t1 = traj.t_s[j_end], traj.t_s[j_end + 1]
    cut = np.array([
        p0[0] + frac * (p1[0] - p0[0]),
        p0[1] + frac * (p1[1] - p0[1]),
        float(wrap_angle(p0[2] + frac * float(wrap_angle(p1[2] - p0[2])))),
    ])
    t_cut = t0 + frac * (t1 - t0)
    t = np.concatenate([traj.t_s[: j_end + 1], [t_cut]])
    poses = np.vstack([traj.poses[: j_end + 1], cut])
    dirs = np.concatenate([d[: j_end + 1], [d[j_end]]])
    return _unchecked_trajectory(t, poses, dirs)


def heading_changes(step: Trajectory) -> tuple[float, float]:
    """(|wrap(yaw_end - yaw_start)|, max_i |wrap(yaw_i - yaw_start)|) in radians.

    Deviations are wrapped, so each lies in [0, pi]: a full turn in place shows
    as a maximum deviation of pi (and an end change of 0).
    """
    yaw = step.poses[:, 2]
    dev = np.abs(wrap_angle(yaw - yaw[0]))
    return float(dev[-1]), float(dev.max())


def world_from_cameras(end_poses: np.ndarray, camera: CameraModel) -> np.ndarray:
    """(M, 4, 4) camera poses for (M, 3) planar base poses."""
    P = np.asarray(end_poses, dtype=float).reshape(-1, 3)
    m = P.shape[0]
    c, s = np.cos(P[:, 2]), np.sin(P[:, 2])
    T = np.zeros((m, 4, 4))
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
    T[:, 2, 2] = T[:, 3, 3] = 1.0
    T[:, 0, 3], T[:, 1, 3] = P[:, 0], P[:, 1]
    return T @ camera.base_from_camera_matrix()


def visible_mask(points_world: np.ndarray, world_from_camera: np.ndarray, camera: CameraModel,
                 config: N3DConfig | None = None) -> np.ndarray:
    """(N,) bool: which points one camera pose sees (same test as :func:`predict_n3d`)."""
    pts = np.asarray(points_world, dtype=float).reshape(-1, 3)
    wfc = np.asarray(world_from_camera, dtype=float).reshape(1, 4, 4)
    return _visibility(PreparedPoints(pts, wfc[0, :3, 3]), wfc, camera, config or N3DConfig())[0]


class PreparedPoints:
    """Points in the float32 homogeneous layout :func:`predict_n3d` multiplies with.

    ``(5, N)``: x, y, z relative to ``origin_m`` (a world point near the
    cameras, so float32 keeps millimetres), 1, and the squared norm.  Prepare
    once per perception state and reuse across calls (the filter scores the
    step and then its recovery candidates with the same points).
    """

    __slots__ = ("origin_m", "P", "n")

    def __init__(self, points_world: np.ndarray, origin_m: np.ndarray) -> None:
        pts = np.asarray(points_world, dtype=float).reshape(-1, 3)
        o = np.asarray(origin_m, dtype=float).reshape(3)
        P = np.empty((5, pts.shape[0]), dtype=np.float32)
        P[:3] = pts.T
        P[:3] -= o.astype(np.float32)[:, None]
        P[3] = 1.0
        np.multiply(P[0], P[0], out=P[4])
        P[4] += P[1] * P[1]
        P[4] += P[2] * P[2]
        self.origin_m = o
        self.P = P
        self.n = pts.shape[0]


def _visibility(pp: PreparedPoints, wfc: np.ndarray, camera: CameraModel, cfg: N3DConfig) -> np.ndarray:
    """(M, N) bool visibility of N points from M cameras, one (4M x 5) @ (5 x N) product.

    Per camera the rows give, in the camera frame (x right, y down, z ahead),
    ``U = (fx*x + (cx - margin - w/2)*z) / (w/2)``, ``V`` likewise with the
    image height ``h`` (``w``, ``h``: image size less the margins), ``Z = z``,
    and ``D = |p - c|^2 - r^2``.  A point is seen iff ``Z > near``, ``|U| < Z``,
    ``|V| < Z`` (inside the image, no division) and ``D <= 0`` (within range).
    The product and comparisons run in float32 on points centred near the
    cameras: errors of ~1e-3 px at 10 m, ~3x faster than float64.
    """
    m = wfc.shape[0]
    mg = cfg.margin_px
    hw = 0.5 * (camera.width_px - 2.0 * mg)
    hh = 0.5 * (camera.height_px - 2.0 * mg)
    # camera_from_world = [R^T | -R^T t], then the scaled intrinsics S map camera xyz to (U, V, Z)
    T = np.empty((m, 3, 4))
    T[:, :, :3] = np.transpose(wfc[:, :3, :3], (0, 2, 1))
    t = wfc[:, :3, 3] - pp.origin_m  # camera centres relative to the points' origin, (M, 3)
    T[:, :, 3] = -(T[:, :, :3] @ t[:, :, None])[:, :, 0]
    S = np.array([[camera.fx / hw, 0.0, (camera.cx - mg - hw) / hw],
                  [0.0, camera.fy / hh, (camera.cy - mg - hh) / hh],
                  [0.0, 0.0, 1.0]])
    A = np.zeros((4, m, 5))
    A[:3, :, :4] = np.transpose(S @ T, (1, 0, 2))
    A[3, :, :3] = -2.0 * t  # |p|^2 - 2 p.c + |c|^2 - r^2
    A[3, :, 3] = (t * t).sum(axis=1) - cfg.max_range_m ** 2
    A[3, :, 4] = 1.0
    out = (A.reshape(4 * m, 5).astype(np.float32) @ pp.P).reshape(4, m, pp.n)
    U, V, Z, D = out[0], out[1], out[2], out[3]
    np.abs(U, out=U)
    np.abs(V, out=V)
    ok = np.less(U, Z)
    ok &= np.less(V, Z)
    ok &= Z > np.float32(cfg.near_m)
    ok &= D <= 0.0
    return ok


def predict_n3d(points_world: np.ndarray, world_from_cameras_: np.ndarray, camera: CameraModel,
                config: N3DConfig | None = None, *, world_from_camera_now: np.ndarray | None = None) -> np.ndarray:
    """(M,) int: how many of the N points each of M camera poses sees.

    ``points_world``: (N, 3) metres; ``world_from_cameras_``: (M, 4, 4) or (4, 4).
    With ``config.require_visible_now`` (and ``world_from_camera_now`` given),
    only points visible from the current camera are counted.
    """
    cfg = config or N3DConfig()
    pts = np.asarray(points_world, dtype=float).reshape(-1, 3)
    wfc = np.asarray(world_from_cameras_, dtype=float)
    if wfc.ndim == 2:
        wfc = wfc[None]
    if wfc.ndim != 3 or wfc.shape[1:] != (4, 4):
        raise InvalidInputError(f"world_from_cameras must have shape (M, 4, 4), got {wfc.shape}")
    if not (np.all(np.isfinite(pts)) and np.all(np.isfinite(wfc))):
        raise InvalidInputError("predict_n3d: points or poses contain NaN or infinite values")
    return _predict(pts, wfc, camera, cfg, world_from_camera_now)


def _predict(pts, wfc, camera, cfg, world_from_camera_now, prepared: PreparedPoints | None = None) -> np.ndarray:
    if pts.shape[0] == 0 or wfc.shape[0] == 0:
        return np.zeros(wfc.shape[0], dtype=np.int64)
    if cfg.require_visible_now:
        if world_from_camera_now is None:
            raise InvalidInputError("N3DConfig.require_visible_now needs world_from_camera_now (the current camera pose)")
        now = np.asarray(world_from_camera_now, dtype=float).reshape(1, 4, 4)
        pts = pts[_visibility(PreparedPoints(pts, now[0, :3, 3]), now, camera, cfg)[0]]
        prepared = None
        if pts.shape[0] == 0:
            return np.zeros(wfc.shape[0], dtype=np.int64)
    pp = prepared if prepared is not None else PreparedPoints(pts, wfc[0, :3, 3])
    return np.count_nonzero(_visibility(pp, wfc, camera, cfg), axis=1).astype(np.int64)


@dataclass(frozen=True, eq=False)
class FeatureTable:
    """Features of M steps as arrays (the vectorised form of :class:`StepFeatures`)."""

    direction: np.ndarray  # (M,) int8, +1 / -1
    heading_change_rad: np.ndarray  # (M,) the scored value (per heading mode)
    end_heading_change_rad: np.ndarray
    max_heading_deviation_rad: np.ndarray
    n3d: np.ndarray  # (M,) int64
    length_m: np.ndarray
    duration_s: np.ndarray
    end_poses: np.ndarray  # (M, 3)

    def __len__(self) -> int:
        return int(self.direction.shape[0])

    def record(self, i: int) -> StepFeatures:
        e = self.end_poses[i]
        return StepFeatures(
            direction=Direction.FORWARD if self.direction[i] == 1 else Direction.BACKWARD,
            heading_change_rad=float(self.heading_change_rad[i]),
            end_heading_change_rad=float(self.end_heading_change_rad[i]),
            max_heading_deviation_rad=float(self.max_heading_deviation_rad[i]),
            n3d=int(self.n3d[i]),
            length_m=float(self.length_m[i]),
            duration_s=float(self.duration_s[i]),
            end_pose=Pose2D(float(e[0]), float(e[1]), float(e[2])),
        )

    def records(self) -> list[StepFeatures]:
        return [self.record(i) for i in range(len(self))]


def feature_table(steps: Sequence[Trajectory], points_world: np.ndarray | None, camera: CameraModel | None,
                  config: N3DConfig | None = None, heading_mode: HeadingMode = HeadingMode.MAX_DEVIATION,
                  *, world_from_camera_now: np.ndarray | None = None,
                  prepared: PreparedPoints | None = None) -> FeatureTable:
    """Features of several steps, vectorised over all of them (one N3D product).

    Without points or camera (no perception) N3D is 0.  ``prepared``: the
    points already in :class:`PreparedPoints` form (must match ``points_world``).
    """
    m = len(steps)
    if m == 0:
        z = np.zeros(0)
        return FeatureTable(np.zeros(0, np.int8), z, z, z, np.zeros(0, np.int64), z, z, np.zeros((0, 3)))
    if m == 1:
        P = steps[0].poses
        lens = np.array([len(P)])
    else:
        P = np.concatenate([s.poses for s in steps])
        lens = np.fromiter((len(s) for s in steps), dtype=np.intp, count=m)
    last = np.cumsum(lens) - 1
    starts = last - lens + 1
    seg = np.empty(P.shape[0])
    np.hypot(P[1:, 0] - P[:-1, 0], P[1:, 1] - P[:-1, 1], out=seg[:-1])
    seg[last] = 0.0  # no segment across step boundaries
    length = np.add.reduceat(seg, starts)
    yaw0 = np.repeat(P[starts, 2], lens)
    dev = np.abs((P[:, 2] - yaw0 + np.pi) % (2.0 * np.pi) - np.pi)
    max_dev = np.maximum.reduceat(dev, starts)
    end_dev = dev[last]
    ends = P[last]
    if points_world is None or camera is None:
        n3d = np.zeros(m, dtype=np.int64)
    else:
        cfg = config or N3DConfig()
        pts = np.asarray(points_world, dtype=float).reshape(-1, 3)
        n3d = _predict(pts, world_from_cameras(ends, camera), camera, cfg, world_from_camera_now, prepared)
    direction = np.fromiter((s.direction[0] for s in steps), dtype=np.int8, count=m)
    duration = np.fromiter((s.t_s[-1] - s.t_s[0] for s in steps), dtype=float, count=m)
    scored = max_dev if heading_mode is HeadingMode.MAX_DEVIATION else end_dev
    return FeatureTable(direction, scored, end_dev, max_dev, n3d, length, duration, ends)


def step_features(steps: Sequence[Trajectory], points_world: np.ndarray | None, camera: CameraModel | None,
                  config: N3DConfig | None = None, heading_mode: HeadingMode = HeadingMode.MAX_DEVIATION,
                  *, world_from_camera_now: np.ndarray | None = None) -> list[StepFeatures]:
    """:func:`feature_table` as a list of :class:`StepFeatures`."""
    return feature_table(steps, points_world, camera, config, heading_mode,
                         world_from_camera_now=world_from_camera_now).records()


class StepBatch(collections.abc.Sequence):
    """A sequence of :class:`~splam_filter.core.protocols.Step` backed by a :class:`FeatureTable`.

    Scorers may iterate it like any sequence of Steps (built lazily), or read
    the feature arrays directly from :attr:`features` (what the built-in
    scorers do: no per-step Python objects on the hot path).
    """

    __slots__ = ("trajectories", "features", "_steps")

    def __init__(self, trajectories: Sequence[Trajectory], features: FeatureTable) -> None:
        if len(trajectories) != len(features):
            raise InvalidInputError("StepBatch: one trajectory per feature row")
        self.trajectories = trajectories
        self.features = features
        self._steps: list | None = None

    def __len__(self) -> int:
        return len(self.trajectories)

    def _all(self) -> list:
        if self._steps is None:
            f = self.features
            self._steps = [
                Step(tr, Direction.FORWARD if f.direction[i] == 1 else Direction.BACKWARD,
                     float(f.heading_change_rad[i]), int(f.n3d[i]))
                for i, tr in enumerate(self.trajectories)
            ]
        return self._steps

    def __getitem__(self, i):
        return self._all()[i]

    def __iter__(self):
        return iter(self._all())


__all__ = [
    "FeatureTable", "HeadingMode", "N3DConfig", "PreparedPoints", "StepBatch", "StepFeatures", "feature_table",
    "heading_changes", "next_step", "predict_n3d", "step_features", "visible_mask", "world_from_cameras",
]
