"""Cutting the next step out of a trajectory and computing its features.

The paper parametrises "the immediate subsequent part of the trajectory" as a
state-action pair: direction eta, heading change dtheta and N3D, the number of
map points seen from both the current and the next pose.  Here:

* :func:`next_step` cuts the first ~1 m of arc length of a trajectory, or up to
  its first change of driving direction, whichever comes first, interpolating
  exactly at the cut.  :func:`cut_step` does the same in one scalar scan that
  also yields the step's features (the filter's safe path: no array built
  unless a scorer reads the step's trajectory).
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
  one matrix product; a single planar pose (the safe path) builds its rows
  from Python floats.  Points are prepared once per perception state
  (:func:`prepared_points`).

Imports numpy only.
"""

from __future__ import annotations

import collections.abc
import math
import weakref
from dataclasses import dataclass
from functools import lru_cache
from enum import Enum
from typing import Any, Sequence

import numpy as np

from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.core.protocols import Step
from splam_filter.core.types import CameraModel, Direction, PerceptionState, Pose2D, Trajectory, wrap_angle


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
    ``max_view_angle_deg``: the viewing-ray rule -- a point counts only if
    the angle between its viewing ray from the current camera and from the
    candidate camera is at most this; 60 is ORB-SLAM's ``isInFrustum``
    visibility test (cos >= 0.5) and the authors' N3D predictor.  None (the
    default: the predictor as before the rule, see docs/RESULTS.md for the two
    measured side by side) switches it off.  It needs the current camera pose
    (``world_from_camera_now``): without one the prediction raises rather than
    silently skipping the rule.
    """

    near_m: float = 0.05
    max_range_m: float = 10.0
    margin_px: float = 0.0
    require_visible_now: bool = False
    max_view_angle_deg: float | None = None

    def __post_init__(self) -> None:
        for name in ("near_m", "max_range_m", "margin_px"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ConfigError(f"N3DConfig.{name} must be a finite number >= 0, got {v!r}")
        v = self.max_view_angle_deg
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v < 90):
            raise ConfigError(f"N3DConfig.max_view_angle_deg must be None or within (0, 90) deg, got {v!r}")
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


def _pose(x: float, y: float, yaw: float) -> Pose2D:
    """``Pose2D(x, y, yaw)`` for Python floats already checked finite (skips the per-field validation)."""
    p = object.__new__(Pose2D)
    object.__setattr__(p, "x", x)
    object.__setattr__(p, "y", y)
    object.__setattr__(p, "yaw", yaw)
    return p


def _unchecked_trajectory(t_s: np.ndarray, poses: np.ndarray, direction: np.ndarray) -> Trajectory:
    """A Trajectory from arrays this module built and knows to be valid.

    Skips ``Trajectory.__post_init__`` (about 50 us) on hot paths where the
    arrays are constructed valid by design (strictly increasing time, finite
    poses, +-1 directions).  Tests compare it with the validated constructor.
    """
    return _trusted_trajectory(np.ascontiguousarray(t_s, dtype=float), np.ascontiguousarray(poses, dtype=float),
                               np.ascontiguousarray(direction, dtype=np.int8))


_SCAN_CHUNK = 32  # rows converted to Python floats at a time while scanning for the cut


def _wrap(a: float) -> float:
    """``wrap_angle`` for one Python float (the same arithmetic, bit for bit)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class StepCut:
    """The next step of a trajectory and its geometric features, found by one scalar scan.

    :func:`cut_step` reads the trajectory only up to the cut.  ``trajectory()``
    builds the step (:func:`next_step`'s result) on first use; ``features()``
    gives its :class:`FeatureTable` row without building it.  Fields: ``j_end``
    (last source sample in the step), ``frac`` (None if the step ends on that
    sample, else the fraction of the next segment), ``end`` (x, y, yaw of the
    last pose), ``t_end_s``, ``length_m``, ``end_heading_change_rad``,
    ``max_heading_deviation_rad``, ``direction`` (+1 / -1).
    """

    __slots__ = ("source", "j_end", "frac", "end", "t_end_s", "length_m", "end_heading_change_rad",
                 "max_heading_deviation_rad", "direction", "_trajectory")

    def __init__(self, source: Trajectory, j_end: int, frac: float | None, end: tuple[float, float, float],
                 t_end_s: float, length_m: float, end_dev: float, max_dev: float, direction: int) -> None:
        self.source, self.j_end, self.frac, self.end, self.t_end_s = source, j_end, frac, end, t_end_s
        self.length_m, self.end_heading_change_rad, self.max_heading_deviation_rad = length_m, end_dev, max_dev
        self.direction = direction
        self._trajectory: Trajectory | None = None

    def trajectory(self) -> Trajectory:
        """The step as a :class:`Trajectory` (the source itself if the step is all of it)."""
        if self._trajectory is None:
            self._trajectory = self._build()
        return self._trajectory

    def _build(self) -> Trajectory:
        tr, j = self.source, self.j_end
        P, d, t = tr.poses, tr.direction, tr.t_s
        if self.frac is None:
            if j == P.shape[0] - 1:
                return tr
            dirs = np.concatenate((d[:j], d[j - 1 : j]))  # the last entry repeats the previous one
            return _trusted_trajectory(t[: j + 1], P[: j + 1], dirs)
        return _trusted_trajectory(np.concatenate((t[: j + 1], (self.t_end_s,))),
                                   np.concatenate((P[: j + 1], (self.end,))), np.concatenate((d[: j + 1], d[j : j + 1])))

    def features(self, points_world: np.ndarray | None, camera: CameraModel | None, config: N3DConfig | None = None,
                 heading_mode: HeadingMode = HeadingMode.MAX_DEVIATION, *, world_from_camera_now: np.ndarray | None = None,
                 prepared: PreparedPoints | None = None) -> "FeatureTable":
        """The step's :class:`FeatureTable` (one row), as :func:`feature_table` of :meth:`trajectory` gives it."""
        return _table_from_scalars(self.max_heading_deviation_rad, self.end_heading_change_rad, self.length_m,
                                   self.t_end_s - float(self.source.t_s[0]), self.end, self.direction, points_world,
                                   camera, config, heading_mode, world_from_camera_now, prepared)


def cut_step(traj: Trajectory, step_length_m: float = 1.0) -> StepCut:
    """Find the step :func:`next_step` returns, and its features, in one scalar scan (see :class:`StepCut`).

    Only the samples up to the cut are read (in chunks): the cost does not
    grow with the trajectory's length.
    """
    if not (isinstance(step_length_m, (int, float)) and math.isfinite(step_length_m) and step_length_m > 0):
        raise InvalidInputError(f"step_length_m must be a finite number > 0, got {step_length_m!r}")
    L = float(step_length_m)
    P, d = traj.poses, traj.direction
    n = P.shape[0]
    rows = P[:_SCAN_CHUNK].tolist()
    dl = d[:_SCAN_CHUNK].tolist()
    have = len(rows)
    d0 = dl[0]
    x0, y0, th0 = rows[0]
    yaw_start = th0
    s0 = dev = max_dev = 0.0  # arc length (always < L here) and heading deviation at sample i
    i = 0
    hypot, pi, two_pi = math.hypot, math.pi, 2.0 * math.pi
    while True:
        # d[i] is the motion i -> i+1: a change of direction ends the step at sample i
        if i == n - 1 or dl[i] != d0:
            return StepCut(traj, i, None, (x0, y0, th0), float(traj.t_s[i]), s0, dev, max_dev, d0)
        if i + 1 >= have or (i == 8 and 4.0 * s0 < L):  # densely sampled (> ~32 samples per step): arrays
            return _cut_dense(traj, L, i, s0, dev, max_dev, d0)
        x1, y1, th1 = rows[i + 1]
        s1 = s0 + hypot(x1 - x0, y1 - y0)
        if s1 >= L:
            break
        dev = abs((th1 - yaw_start + pi) % two_pi - pi)
        if dev > max_dev:
            max_dev = dev
        s0, x0, y0, th0, i = s1, x1, y1, th1, i + 1
    if s1 == L:  # the step ends on sample i + 1
        dev = abs(_wrap(th1 - yaw_start))
        return StepCut(traj, i + 1, None, (x1, y1, th1), float(traj.t_s[i + 1]), s1, dev, max(dev, max_dev), d0)
    frac = (L - s0) / (s1 - s0)
    cx, cy = x0 + frac * (x1 - x0), y0 + frac * (y1 - y0)
    cyaw = _wrap(th0 + frac * _wrap(th1 - th0))
    t0, t1 = traj.t_s[i : i + 2].tolist()
    t_cut = t0 + frac * (t1 - t0)
    if t_cut <= t0:  # a cut a rounding error past sample i: keep the time strictly increasing
        t_cut = math.nextafter(t0, math.inf)
    dev = abs(_wrap(cyaw - yaw_start))
    return StepCut(traj, i, frac, (cx, cy, cyaw), t_cut, s0 + math.hypot(cx - x0, cy - y0), dev, max(dev, max_dev), d0)


def _cut_dense(traj: Trajectory, L: float, i: int, s0: float, dev: float, max_dev: float, d0: int) -> StepCut:
    """:func:`cut_step` from sample ``i`` on (arc length ``s0`` < L there) with array operations, in growing windows."""
    P, d = traj.poses, traj.direction
    n = P.shape[0]
    yaw_start = float(P[0, 2])
    k = min(n, i + 4 * _SCAN_CHUNK)
    while True:
        Q = P[i:k]
        s = np.empty(k - i)
        s[0] = s0
        s[1:] = np.hypot(Q[1:, 0] - Q[:-1, 0], Q[1:, 1] - Q[:-1, 1])
        np.cumsum(s, out=s)  # s[q]: arc length at sample i + q, accumulated like the scalar scan
        change = np.flatnonzero(d[i : k - 1] != d0)
        c = int(change[0]) if change.size else -1
        if c >= 0 and s[c] <= L:  # the direction changes before the step length is reached
            j_end, frac = i + c, None
            break
        j = int(np.searchsorted(s, L, side="left"))
        if j < s.size:
            j_end, frac = (i + j, None) if s[j] == L else (i + j - 1, float((L - s[j - 1]) / (s[j] - s[j - 1])))
            break
        if k == n:  # shorter than the step: all of it
            j_end, frac = n - 1, None
            break
        k = min(n, i + 4 * (k - i))
    yaws = P[i : j_end + 1, 2]
    if yaws.size:
        devs = np.abs((yaws - yaw_start + np.pi) % (2.0 * np.pi) - np.pi)
        max_dev = max(max_dev, float(devs.max()))
        dev = float(devs[-1])
    if frac is None:
        x, y, yaw = P[j_end].tolist()
        return StepCut(traj, j_end, None, (x, y, yaw), float(traj.t_s[j_end]), float(s[j_end - i]), dev, max_dev, d0)
    (x0, y0, th0), (x1, y1, th1) = P[j_end : j_end + 2].tolist()
    cx, cy = x0 + frac * (x1 - x0), y0 + frac * (y1 - y0)
    cyaw = _wrap(th0 + frac * _wrap(th1 - th0))
    t0, t1 = traj.t_s[j_end : j_end + 2].tolist()
    t_cut = t0 + frac * (t1 - t0)
    if t_cut <= t0:
        t_cut = math.nextafter(t0, math.inf)
    dev = abs(_wrap(cyaw - yaw_start))
    return StepCut(traj, j_end, frac, (cx, cy, cyaw), t_cut, float(s[j_end - i]) + math.hypot(cx - x0, cy - y0), dev,
                   max(dev, max_dev), d0)


def next_step(traj: Trajectory, step_length_m: float = 1.0) -> Trajectory:
    """The step about to be executed: the start of ``traj`` up to ``step_length_m``
    of arc length or the first change of driving direction, whichever is first.

    The cut is interpolated exactly (position linearly, yaw along the shortest
    angle, time linearly).  A trajectory shorter than ``step_length_m`` is
    returned whole.  In-place rotations have no arc length, so a rotation at the
    start is always part of the step (and shows in its heading change).
    Only the samples up to the cut are read (:func:`cut_step`).
    """
    return cut_step(traj, step_length_m).trajectory()


class LazyStepTrajectories(collections.abc.Sequence):
    """The one-element sequence ``[cut.trajectory()]``, built only if a scorer reads it."""

    __slots__ = ("cut",)

    def __init__(self, cut: StepCut) -> None:
        self.cut = cut

    def __len__(self) -> int:
        return 1

    def __getitem__(self, i):
        return [self.cut.trajectory()][i]


def _trusted_trajectory(t: np.ndarray, poses: np.ndarray, direction: np.ndarray) -> Trajectory:
    """:func:`_unchecked_trajectory` for arrays already float64 / int8 and C-contiguous (slices of
    a Trajectory's own arrays or fresh ones): no conversion, only made read-only."""
    tr = object.__new__(Trajectory)
    for a in (t, poses, direction):
        a.setflags(write=False)
    object.__setattr__(tr, "t_s", t)
    object.__setattr__(tr, "poses", poses)
    object.__setattr__(tr, "direction", direction)
    return tr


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
    return T @ _base_from_camera(camera)


def _base_from_camera(camera: CameraModel) -> np.ndarray:
    """``camera.base_from_camera_matrix()``, converted once per (hashable) camera model (read-only)."""
    try:
        return _base_from_camera_cached(camera)
    except TypeError:  # a camera built with an unhashable matrix: convert every time
        return camera.base_from_camera_matrix()


@lru_cache(maxsize=64)
def _base_from_camera_cached(camera: CameraModel) -> np.ndarray:
    M = camera.base_from_camera_matrix()
    M.setflags(write=False)
    return M


def _image_rows(camera: CameraModel, margin_px: float) -> np.ndarray:
    """(3, 3) scaled intrinsics mapping camera xyz to (U, V, Z) of :func:`_visibility` (read-only)."""
    try:
        return _image_rows_cached(camera, margin_px)
    except TypeError:
        return _image_rows_cached.__wrapped__(camera, margin_px)


@lru_cache(maxsize=64)
def _image_rows_cached(camera: CameraModel, margin_px: float) -> np.ndarray:
    hw = 0.5 * (camera.width_px - 2.0 * margin_px)
    hh = 0.5 * (camera.height_px - 2.0 * margin_px)
    S = np.array([[camera.fx / hw, 0.0, (camera.cx - margin_px - hw) / hw],
                  [0.0, camera.fy / hh, (camera.cy - margin_px - hh) / hh],
                  [0.0, 0.0, 1.0]])
    S.setflags(write=False)
    return S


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

    __slots__ = ("origin_m", "origin_xyz", "P", "n", "radius_m")

    def __init__(self, points_world: np.ndarray, origin_m: np.ndarray) -> None:
        pts = np.asarray(points_world, dtype=float).reshape(-1, 3)
        o = np.asarray(origin_m, dtype=float).reshape(3)
        P = np.empty((5, pts.shape[0]), dtype=np.float32)
        np.subtract(pts.T, o[:, None], out=P[:3], casting="same_kind")  # centred in float64, then rounded
        P[3] = 1.0
        np.multiply(P[0], P[0], out=P[4])
        P[4] += P[1] * P[1]
        P[4] += P[2] * P[2]
        self.origin_m = o
        self.origin_xyz = tuple(o.tolist())
        self.P = P
        self.n = pts.shape[0]
        self.radius_m = float(np.sqrt(P[4].max())) if self.n else 0.0  # farthest point from the origin

    def all_within(self, camera_offset_m: float, max_range_m: float) -> bool:
        """True if every point is certainly within ``max_range_m`` of a camera ``camera_offset_m`` from the origin.

        Triangle inequality with a 0.1 % margin (far above the float32 error of
        the range test), so skipping that test changes no result.
        """
        return self.radius_m + camera_offset_m <= 0.999 * max_range_m


_PREPARED: "weakref.WeakKeyDictionary[PerceptionState, PreparedPoints]" = weakref.WeakKeyDictionary()


def prepared_points(perception: PerceptionState) -> PreparedPoints:
    """The :class:`PreparedPoints` of a perception state (centred on its camera), built once per state.

    A perception state is immutable (its arrays are read-only copies), so the
    prepared points are cached on the object (identity-keyed, dropped with
    it): stacked filters and repeated plans over the same state share them.
    """
    pp = _PREPARED.get(perception)
    if pp is None:
        pp = PreparedPoints(perception.points_world, perception.world_from_camera[:3, 3])
        _PREPARED[perception] = pp
    return pp


def _visibility(pp: PreparedPoints, wfc: np.ndarray, camera: CameraModel, cfg: N3DConfig) -> np.ndarray:
    """(M, N) bool visibility of N points from M cameras, one (4M x 5) @ (5 x N) product.

    Per camera the rows give, in the camera frame (x right, y down, z ahead),
    ``U = (fx*x + (cx - margin - w/2)*z) / (w/2)``, ``V`` likewise with the
    image height ``h`` (``w``, ``h``: image size less the margins), ``Z = z``,
    and ``D = |p - c|^2 - r^2``.  A point is seen iff ``Z > near``, ``|U| < Z``,
    ``|V| < Z`` (inside the image, no division) and ``D <= 0`` (within range).
    The product and comparisons run in float32 on points centred near the
    cameras: errors of ~1e-3 px at 10 m, ~3x faster than float64.  When every
    point is provably within range of every camera (:meth:`PreparedPoints.all_within`,
    a 0.1 % margin far above the float32 error) the ``D`` rows are not computed.
    """
    m = wfc.shape[0]
    S = _image_rows(camera, float(cfg.margin_px))
    # camera_from_world = [R^T | -R^T t], then the scaled intrinsics S map camera xyz to (U, V, Z)
    SRt = S @ np.transpose(wfc[:, :3, :3], (0, 2, 1))  # (M, 3, 3)
    t = wfc[:, :3, 3] - pp.origin_m  # camera centres relative to the points' origin, (M, 3)
    ranged = not pp.all_within(float(np.sqrt((t * t).sum(axis=1).max())), cfg.max_range_m)
    rows = 4 if ranged else 3
    A = np.empty((rows, m, 5 if ranged else 4), dtype=np.float32)
    A[:3, :, :3] = np.transpose(SRt, (1, 0, 2))
    A[:3, :, 3] = -(SRt @ t[:, :, None])[:, :, 0].T
    if ranged:
        A[:3, :, 4] = 0.0
        A[3, :, :3] = -2.0 * t  # |p|^2 - 2 p.c + |c|^2 - r^2
        A[3, :, 3] = (t * t).sum(axis=1) - cfg.max_range_m ** 2
        A[3, :, 4] = 1.0
    out = (A.reshape(rows * m, -1) @ (pp.P if ranged else pp.P[:4])).reshape(rows, m, pp.n)
    U, V, Z = out[0], out[1], out[2]
    np.abs(U, out=U)
    np.abs(V, out=V)
    np.maximum(U, V, out=U)
    np.maximum(U, np.float32(cfg.near_m), out=U)  # |U| < Z, |V| < Z and Z > near in one comparison
    ok = np.less(U, Z)
    if ranged:
        ok &= out[3] <= 0.0
    return ok


_CAMERA_ROWS: dict[tuple[int, float], tuple[CameraModel, Any]] = {}


def _camera_rows(camera: CameraModel, margin_px: float) -> tuple[tuple[tuple[float, ...], ...], tuple[float, ...]]:
    """``(K, c_base)``: ``K = S @ R_bc^T`` (3x3, the image rows of a camera on an unrotated base)
    and the camera centre in the base frame, as Python floats.

    Cached by camera identity (the entry holds the camera, so its id is not
    reused while cached; a frozen CameraModel does not change), at most 32 entries.
    """
    key = (id(camera), margin_px)
    hit = _CAMERA_ROWS.get(key)
    if hit is not None and hit[0] is camera:
        return hit[1]
    B = _base_from_camera(camera)
    K = _image_rows(camera, margin_px) @ B[:3, :3].T
    rows = (tuple(map(tuple, K.tolist())), tuple(B[:3, 3].tolist()))
    if len(_CAMERA_ROWS) >= 32:
        _CAMERA_ROWS.clear()
    _CAMERA_ROWS[key] = (camera, rows)
    return rows


def _n3d_planar(x: float, y: float, yaw: float, camera: CameraModel, cfg: N3DConfig, pp: PreparedPoints) -> int:
    """N3D of one planar base pose (the filter's next step), rows built from Python floats.

    The test of :func:`_visibility` as rows that must all be positive, so that
    one minimum decides: ``Z - U, Z + U, Z - V, Z + V, Z - near`` (> 0) and,
    unless every point is provably in range, ``-D`` (>= 0).
    """
    (k0, k1, k2), (bx, by, bz) = _camera_rows(camera, float(cfg.margin_px))
    c, s = math.cos(yaw), math.sin(yaw)
    o = pp.origin_xyz
    # camera centre relative to the points' origin; camera_from_world rotation rows M = K @ R_base^T
    tx, ty, tz = c * bx - s * by + x - o[0], s * bx + c * by + y - o[1], bz - o[2]
    rows = []
    for k in (k0, k1, k2):
        a0, a1, a2 = k[0] * c - k[1] * s, k[0] * s + k[1] * c, k[2]
        rows.append((a0, a1, a2, -(a0 * tx + a1 * ty + a2 * tz)))
    (u0, u1, u2, u3), (v0, v1, v2, v3), (z0, z1, z2, z3) = rows
    A = [(z0 - u0, z1 - u1, z2 - u2, z3 - u3), (z0 + u0, z1 + u1, z2 + u2, z3 + u3),
         (z0 - v0, z1 - v1, z2 - v2, z3 - v3), (z0 + v0, z1 + v1, z2 + v2, z3 + v3), (z0, z1, z2, z3 - cfg.near_m)]
    if pp.all_within(math.sqrt(tx * tx + ty * ty + tz * tz), cfg.max_range_m):
        out = np.array(A, dtype=np.float32) @ pp.P[:4]
        return int(np.count_nonzero(np.minimum.reduce(out, axis=0) > 0.0))
    A = [r + (0.0,) for r in A]
    A.append((2.0 * tx, 2.0 * ty, 2.0 * tz, cfg.max_range_m ** 2 - (tx * tx + ty * ty + tz * tz), -1.0))  # -D >= 0
    out = np.array(A, dtype=np.float32) @ pp.P
    ok = np.minimum.reduce(out[:5], axis=0) > 0.0
    ok &= out[5] >= 0.0
    return int(np.count_nonzero(ok))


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


def _view_angle_ok(pts: np.ndarray, centre_now: np.ndarray, centres: np.ndarray, max_angle_deg: float) -> np.ndarray:
    """(M, N) bool: the angle between each point's viewing ray from ``centre_now`` and from each of the M
    ``centres`` is at most ``max_angle_deg`` (< 90).  One (M x 3) @ (3 x N) product on coordinates relative to
    ``centre_now``: with q = p - c_now and c = c_m - c_now, ``q.(q - c) >= cos * |q| |q - c|``, squared (both
    sides positive)."""
    q = pts - centre_now
    c = centres - centre_now
    sq = np.einsum("ij,ij->i", q, q)  # (N,) |q|^2
    G = c @ q.T  # (M, N) c.q
    dot = sq - G  # q.(q - c)
    dist2 = G
    np.multiply(G, -2.0, out=dist2)
    dist2 += sq
    dist2 += np.einsum("ij,ij->i", c, c)[:, None]  # |q - c|^2
    cos2 = math.cos(math.radians(max_angle_deg)) ** 2
    ok = dot > 0.0
    dist2 *= sq
    dist2 *= cos2
    ok &= dot * dot >= dist2
    return ok


def _predict(pts, wfc, camera, cfg, world_from_camera_now, prepared: PreparedPoints | None = None) -> np.ndarray:
    if pts.shape[0] == 0 or wfc.shape[0] == 0:
        return np.zeros(wfc.shape[0], dtype=np.int64)
    if (cfg.require_visible_now or cfg.max_view_angle_deg is not None) and world_from_camera_now is None:
        raise InvalidInputError(
            "N3D prediction needs world_from_camera_now (the current camera pose) for "
            + ("N3DConfig.require_visible_now" if cfg.require_visible_now else
               "the viewing-ray rule (N3DConfig.max_view_angle_deg); pass it, or set max_view_angle_deg=None"))
    if cfg.require_visible_now:
        now = np.asarray(world_from_camera_now, dtype=float).reshape(1, 4, 4)
        pts = pts[_visibility(PreparedPoints(pts, now[0, :3, 3]), now, camera, cfg)[0]]
        prepared = None
        if pts.shape[0] == 0:
            return np.zeros(wfc.shape[0], dtype=np.int64)
    pp = prepared if prepared is not None else PreparedPoints(pts, wfc[0, :3, 3])
    vis = _visibility(pp, wfc, camera, cfg)
    if cfg.max_view_angle_deg is not None:
        c_now = np.asarray(world_from_camera_now, dtype=float).reshape(4, 4)[:3, 3]
        vis &= _view_angle_ok(pts, c_now, wfc[:, :3, 3], cfg.max_view_angle_deg)
    return np.count_nonzero(vis, axis=1).astype(np.int64)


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
        x, y, yaw = self.end_poses[i].tolist()
        pose = Pose2D(x, y, yaw) if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(yaw)) else _pose(x, y, yaw)
        return StepFeatures(
            direction=Direction.FORWARD if self.direction[i] == 1 else Direction.BACKWARD,
            heading_change_rad=float(self.heading_change_rad[i]),
            end_heading_change_rad=float(self.end_heading_change_rad[i]),
            max_heading_deviation_rad=float(self.max_heading_deviation_rad[i]),
            n3d=int(self.n3d[i]),
            length_m=float(self.length_m[i]),
            duration_s=float(self.duration_s[i]),
            end_pose=pose,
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
        return _one_step_table(steps[0], points_world, camera, config, heading_mode, world_from_camera_now, prepared)
    return _table_of(steps, points_world, camera, config, heading_mode, world_from_camera_now, prepared)


def _table_of(steps, points_world, camera, config, heading_mode, world_from_camera_now, prepared) -> FeatureTable:
    """:func:`feature_table` vectorised over the steps (concatenated samples, one N3D product)."""
    m = len(steps)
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


_SCALAR_STEP_MAX = 256  # steps up to this many samples get their features from a scalar loop


def _one_step_table(step: Trajectory, points_world, camera, config, heading_mode, world_from_camera_now,
                    prepared) -> FeatureTable:
    """:func:`feature_table` of a single step: the same features from a scalar loop over its samples."""
    P = step.poses
    if P.shape[0] > _SCALAR_STEP_MAX:
        return _table_of([step], points_world, camera, config, heading_mode, world_from_camera_now, prepared)
    rows = P.tolist()
    px, py, yaw0 = rows[0]
    length = max_dev = dev = 0.0
    for x, y, yaw in rows[1:]:
        length += math.hypot(x - px, y - py)
        px, py = x, y
        dev = abs(_wrap(yaw - yaw0))
        if dev > max_dev:
            max_dev = dev
    t = step.t_s
    return _table_from_scalars(max_dev, dev, length, float(t[-1] - t[0]), tuple(rows[-1]), int(step.direction[0]),
                               points_world, camera, config, heading_mode, world_from_camera_now, prepared)


def _table_from_scalars(max_dev: float, end_dev: float, length: float, duration: float, end: tuple[float, float, float],
                        direction: int, points_world, camera, config, heading_mode, world_from_camera_now,
                        prepared) -> FeatureTable:
    """A one-row :class:`FeatureTable` from Python scalars, N3D of the end pose included."""
    ex, ey, eyaw = end
    # one buffer, one view per field: max_dev, end_dev, length, duration, end pose
    buf = np.array((max_dev, end_dev, length, duration, ex, ey, eyaw))
    max_a, end_a, len_a, dur_a, ends = buf[0:1], buf[1:2], buf[2:3], buf[3:4], buf[4:7].reshape(1, 3)
    if points_world is None or camera is None:
        n = 0
    else:
        cfg = config or N3DConfig()
        if prepared is None or cfg.require_visible_now or cfg.max_view_angle_deg is not None:
            pts = np.asarray(points_world, dtype=float).reshape(-1, 3)
            n = int(_predict(pts, world_from_cameras(ends, camera), camera, cfg, world_from_camera_now, prepared)[0])
        else:
            n = _n3d_planar(ex, ey, eyaw, camera, cfg, prepared) if prepared.n else 0
    scored = max_a if heading_mode is HeadingMode.MAX_DEVIATION else end_a
    return FeatureTable(np.array((direction,), dtype=np.int8), scored, end_a, max_a, np.array((n,), dtype=np.int64),
                        len_a, dur_a, ends)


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
    "FeatureTable", "HeadingMode", "LazyStepTrajectories", "N3DConfig", "PreparedPoints", "StepBatch", "StepCut",
    "StepFeatures", "cut_step", "feature_table", "heading_changes", "next_step", "predict_n3d", "prepared_points",
    "step_features", "visible_mask", "world_from_cameras",
]
