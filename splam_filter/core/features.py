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
from dataclasses import dataclass
from enum import Enum
from typing import Sequence

import numpy as np

from splam_filter.core.errors import ConfigError, InvalidInputError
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
    return _visibility(np.asarray(points_world, dtype=float).reshape(-1, 3),
                       np.asarray(world_from_camera, dtype=float).reshape(1, 4, 4), camera, config or N3DConfig())[0]


def _visibility(points_world: np.ndarray, wfc: np.ndarray, camera: CameraModel, cfg: N3DConfig) -> np.ndarray:
    """(M, N) bool visibility of N points from M cameras, one (4M x 4) @ (4 x N) product.

    Rows of the stacked matrix give, per camera, ``U' = fx*x + (cx - margin)*z``,
    ``V'`` likewise, ``Z = z`` (camera frame) and ``D = |p|^2 - 2 p.c``; the
    image test ``0 <= U'/Z < W - 2*margin`` is done without division.  Points
    and cameras are first centred on the mean camera position, then the
    product and comparisons run in float32 (errors of ~1e-3 px at 10 m: far
    below the pixel; ~3x faster than float64).
    """
    m = wfc.shape[0]
    origin = wfc[:, :3, 3].mean(axis=0)
    R = wfc[:, :3, :3]  # world_from_camera rotation
    t = wfc[:, :3, 3] - origin
    Rt = np.transpose(R, (0, 2, 1))  # camera_from_world rotation, (M, 3, 3)
    tc = -np.einsum("mij,mj->mi", Rt, t)  # (M, 3)
    fx, fy, cx, cy = camera.fx, camera.fy, camera.cx, camera.cy
    mg = cfg.margin_px
    A = np.empty((4, m, 4))
    A[0, :, :3] = fx * Rt[:, 0] + (cx - mg) * Rt[:, 2]
    A[0, :, 3] = fx * tc[:, 0] + (cx - mg) * tc[:, 2]
    A[1, :, :3] = fy * Rt[:, 1] + (cy - mg) * Rt[:, 2]
    A[1, :, 3] = fy * tc[:, 1] + (cy - mg) * tc[:, 2]
    A[2, :, :3] = Rt[:, 2]
    A[2, :, 3] = tc[:, 2]
    A[3, :, :3] = -2.0 * t
    A[3, :, 3] = 0.0
    pc = points_world - origin
    n = pc.shape[0]
    P = np.empty((4, n), dtype=np.float32)
    P[:3] = pc.T
    P[3] = 1.0
    out = (A.reshape(4 * m, 4).astype(np.float32) @ P).reshape(4, m, n)
    U, V, Z, D = out[0], out[1], out[2], out[3]
    w_eff = np.float32(camera.width_px - 2.0 * mg)
    h_eff = np.float32(camera.height_px - 2.0 * mg)
    ok = Z > np.float32(cfg.near_m)
    ok &= U >= 0.0
    ok &= U < w_eff * Z
    ok &= V >= 0.0
    ok &= V < h_eff * Z
    # |p - c|^2 <= r^2  <=>  |p|^2 - 2 p.c <= r^2 - |c|^2
    D += np.einsum("ij,ij->i", pc, pc).astype(np.float32)[None, :]
    lim = (cfg.max_range_m ** 2 - np.einsum("mi,mi->m", t, t)).astype(np.float32)
    ok &= D <= lim[:, None]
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
    if cfg.require_visible_now:
        if world_from_camera_now is None:
            raise InvalidInputError("N3DConfig.require_visible_now needs world_from_camera_now (the current camera pose)")
        pts = pts[_visibility(pts, np.asarray(world_from_camera_now, dtype=float).reshape(1, 4, 4), camera, cfg)[0]]
    if pts.shape[0] == 0 or wfc.shape[0] == 0:
        return np.zeros(wfc.shape[0], dtype=np.int64)
    return np.count_nonzero(_visibility(pts, wfc, camera, cfg), axis=1).astype(np.int64)


def step_features(steps: Sequence[Trajectory], points_world: np.ndarray | None, camera: CameraModel | None,
                  config: N3DConfig | None = None, heading_mode: HeadingMode = HeadingMode.MAX_DEVIATION,
                  *, world_from_camera_now: np.ndarray | None = None) -> list[StepFeatures]:
    """Features of several steps, vectorised over all of them (one N3D product).

    Without points or camera (no perception) N3D is 0.
    """
    if not steps:
        return []
    lens = np.fromiter((len(s) for s in steps), dtype=np.intp, count=len(steps))
    starts = np.concatenate([[0], np.cumsum(lens)[:-1]])
    last = starts + lens - 1
    P = np.concatenate([s.poses for s in steps]) if len(steps) > 1 else steps[0].poses
    seg = np.hypot(np.diff(P[:, 0]), np.diff(P[:, 1]))
    seg = np.append(seg, 0.0)
    seg[last] = 0.0  # no segment across step boundaries
    length = np.add.reduceat(seg, starts)
    yaw0 = np.repeat(P[starts, 2], lens)
    dev = np.abs((P[:, 2] - yaw0 + np.pi) % (2.0 * np.pi) - np.pi)
    max_dev = np.maximum.reduceat(dev, starts)
    end_dev = dev[last]
    ends = P[last]
    if points_world is None or camera is None:
        n3d = np.zeros(len(steps), dtype=np.int64)
    else:
        n3d = predict_n3d(points_world, world_from_cameras(ends, camera), camera, config,
                          world_from_camera_now=world_from_camera_now)
    scored = max_dev if heading_mode is HeadingMode.MAX_DEVIATION else end_dev
    fwd, bwd = Direction.FORWARD, Direction.BACKWARD
    out = []
    for i, s in enumerate(steps):
        e = ends[i]
        out.append(StepFeatures(
            direction=fwd if s.direction[0] == 1 else bwd,
            heading_change_rad=float(scored[i]),
            end_heading_change_rad=float(end_dev[i]),
            max_heading_deviation_rad=float(max_dev[i]),
            n3d=int(n3d[i]),
            length_m=float(length[i]),
            duration_s=float(s.t_s[-1] - s.t_s[0]),
            end_pose=Pose2D(float(e[0]), float(e[1]), float(e[2])),
        ))
    return out


__all__ = [
    "HeadingMode", "N3DConfig", "StepFeatures", "heading_changes", "next_step", "predict_n3d",
    "step_features", "visible_mask", "world_from_cameras",
]
