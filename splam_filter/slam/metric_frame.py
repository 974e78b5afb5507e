"""The metric frame for the filter: ``world_from_slam`` from SLAM and wheel odometry.

Monocular SLAM lives in an arbitrary, scale-free frame.  The filter needs map
points in metres in the world (odometry) frame, so we estimate the Sim(3)
``world_from_slam`` from two trajectories of the same camera: SLAM's
``slam_from_camera`` poses and wheel odometry's ``world_from_base`` poses
composed with the known mounting ``base_from_camera``.  Ground truth is not
used.

A straight drive leaves a position-only Sim(3) under-determined (any rotation
about the line of motion fits).  We use what is known instead:

* ``method="rotation_average"`` (default): the rotation is the chordal mean
  over frames of ``R_world_cam(odom)_i @ R_slam_cam_i^T`` — every frame
  constrains all three rotation axes, no baseline needed; then scale and
  translation by linear least squares on the camera centres.
* ``method="planar_umeyama"``: the camera's up axis in the SLAM frame is
  taken from the mounting (the camera's up vector ``-y`` expressed in the base
  frame and its world counterpart +z), averaged over frames; then the yaw
  about world z, the scale and the translation come from positions
  (:func:`~splam_filter.core.alignment.umeyama_planar`).

Quality: RMS position residual [m], number of poses, odometry path length
[m] and ``trustworthy`` (enough poses and path, small residual).

:class:`MetricFrameTracker` keeps the estimate current as frames arrive, in one of :data:`TRACKER_MODES`:
``"fit"`` (the Sim(3) refitted over a window of recent pairs: SLAM's pose inherits the wheel odometry's heading
drift through the fit) or ``"compass"`` (odometry's distance, SLAM's heading: see the class).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from splam_filter.core.alignment import Sim3, project_to_so3, rotation_average, umeyama_planar
from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.core.protocols import SlamOutput
from splam_filter.core.types import CameraModel, PerceptionState, Pose2D, TrackingState


@dataclass(frozen=True)
class MetricFrameConfig:
    """Trust criteria for ``world_from_slam``.

    * ``min_poses = 10``: fewer pose pairs are too noisy.
    * ``min_path_m = 0.5``: the scale needs baseline (half of a paper step).
    * ``max_residual_m = 0.1`` and ``max_residual_fraction = 0.1`` (of the
      path length): the fit must be good in absolute and relative terms.
    """

    min_poses: int = 10
    min_path_m: float = 0.5
    max_residual_m: float = 0.1
    max_residual_fraction: float = 0.1
    method: str = "rotation_average"

    def __post_init__(self) -> None:
        if not (isinstance(self.min_poses, int) and self.min_poses >= 2):
            raise ConfigError(f"MetricFrameConfig.min_poses must be an int >= 2, got {self.min_poses!r}")
        for name in ("min_path_m", "max_residual_m", "max_residual_fraction"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"MetricFrameConfig.{name} must be a finite number > 0, got {v!r}")
        if self.method not in ("rotation_average", "planar_umeyama"):
            raise ConfigError(
                f"MetricFrameConfig.method must be 'rotation_average' or 'planar_umeyama', got {self.method!r}"
            )


@dataclass(frozen=True, eq=False)
class MetricFrameEstimate:
    """``world_from_slam`` and how far to trust it."""

    world_from_slam: Sim3
    rms_residual_m: float
    n_poses: int
    path_length_m: float
    trustworthy: bool
    method: str


def _world_from_base(p) -> np.ndarray:
    if isinstance(p, Pose2D):
        return p.world_from_base()
    a = np.asarray(p, dtype=float)
    if a.shape == (3,):
        return Pose2D.from_array(a).world_from_base()
    if a.shape == (4, 4):
        return a
    raise InvalidInputError(f"odometry poses must be Pose2D, (3,) x/y/yaw or 4x4, got shape {a.shape}")


def _odom_world_from_camera(odom: Sequence, base_from_camera: np.ndarray) -> np.ndarray:
    if isinstance(odom, np.ndarray) and odom.ndim == 3 and odom.shape[1:] == (4, 4):
        return odom.astype(float) @ base_from_camera  # already stacked 4x4 poses: one batched product
    return np.asarray([_world_from_base(p) @ base_from_camera for p in odom])


def estimate_world_from_slam(
    slam_from_camera: Sequence[np.ndarray],
    odom_world_from_base: Sequence,
    base_from_camera,
    config: MetricFrameConfig | None = None,
) -> MetricFrameEstimate:
    """Estimate the Sim(3) ``world_from_slam`` from paired SLAM and odometry poses.

    ``slam_from_camera``: N 4x4 SLAM camera poses; ``odom_world_from_base``: N
    odometry poses (Pose2D, (3,) arrays or 4x4) of the same frames;
    ``base_from_camera``: 4x4 mounting.  Raises InvalidInputError for fewer
    than 2 pairs or degenerate input (all SLAM positions identical).
    """
    cfg = config or MetricFrameConfig()
    bfc = np.asarray(base_from_camera, dtype=float)
    if bfc.shape != (4, 4):
        raise InvalidInputError(f"base_from_camera must be 4x4, got {bfc.shape}")
    S = np.asarray([np.asarray(T, dtype=float) for T in slam_from_camera])
    if S.ndim != 3 or S.shape[1:] != (4, 4):
        raise InvalidInputError(f"slam_from_camera must be a sequence of 4x4 matrices, got shape {S.shape}")
    W = _odom_world_from_camera(odom_world_from_base, bfc)
    if len(S) != len(W):
        raise InvalidInputError(f"need as many SLAM poses as odometry poses, got {len(S)} and {len(W)}")
    n = len(S)
    if n < 2:
        raise InvalidInputError(f"estimate_world_from_slam needs at least 2 pose pairs, got {n}")
    if not (np.all(np.isfinite(S)) and np.all(np.isfinite(W))):
        raise InvalidInputError("estimate_world_from_slam: poses contain NaN or infinite values")
    ps, pw = S[:, :3, 3], W[:, :3, 3]
    if cfg.method == "rotation_average":
        R = rotation_average(np.einsum("nij,nkj->nik", W[:, :3, :3], S[:, :3, :3]))
        q = ps @ R.T
        qc = q - q.mean(axis=0)
        den = float((qc**2).sum())
        if den <= 1e-300:
            raise InvalidInputError("estimate_world_from_slam: the SLAM camera never moved; scale is undefined")
        s = float((qc * (pw - pw.mean(axis=0))).sum()) / den
        if not s > 0:
            raise InvalidInputError(
                "estimate_world_from_slam: SLAM and odometry trajectories disagree (negative scale); "
                "check that the poses are paired frame by frame"
            )
        T = Sim3(s, R, pw.mean(axis=0) - s * q.mean(axis=0))
    else:
        # camera up axis (-y_cam) in the world is the mounting's -y column rotated by the odometry yaw;
        # in SLAM it is -y of each SLAM camera.  Average the implied up of the SLAM frame.
        up_world_in_cam = np.einsum("nji,j->ni", W[:, :3, :3], np.array([0.0, 0.0, 1.0]))  # R_wc^T z
        up_slam = np.einsum("nij,nj->ni", S[:, :3, :3], up_world_in_cam).mean(axis=0)
        T = umeyama_planar(ps, pw, up_src=up_slam, up_dst=(0.0, 0.0, 1.0))
    res = np.linalg.norm(T.apply(ps) - pw, axis=1)
    rms = float(np.sqrt(np.mean(res**2)))
    path = float(np.linalg.norm(np.diff(pw, axis=0), axis=1).sum())
    trust = (
        n >= cfg.min_poses
        and path >= cfg.min_path_m
        and rms <= cfg.max_residual_m
        and rms <= cfg.max_residual_fraction * path
    )
    return MetricFrameEstimate(T, rms, n, path, bool(trust), cfg.method)


def perception_from_slam(
    slam_output: SlamOutput,
    world_from_slam: Sim3 | MetricFrameEstimate,
    camera: CameraModel,
) -> PerceptionState:
    """Map a SLAM output's points and camera pose into the world frame.

    Raises InvalidInputError when the output has no pose (tracking not OK):
    the caller decides what perception means without SLAM.
    """
    residual = 0.0
    if isinstance(world_from_slam, MetricFrameEstimate):
        residual = world_from_slam.rms_residual_m
        world_from_slam = world_from_slam.world_from_slam
    if not isinstance(world_from_slam, Sim3):
        raise InvalidInputError(f"world_from_slam must be a Sim3 or MetricFrameEstimate, got {type(world_from_slam).__name__}")
    if slam_output.slam_from_camera is None or slam_output.tracking not in (TrackingState.OK, TrackingState.RELOCALIZED):
        raise InvalidInputError(
            f"perception_from_slam needs a tracked frame (OK/RELOCALIZED with a pose), got {slam_output.tracking.name}"
        )
    pts = np.asarray(slam_output.points_slam, dtype=float).reshape(-1, 3)
    T = world_from_slam.transform_pose(slam_output.slam_from_camera)
    T[:3, :3] = project_to_so3(T[:3, :3])
    return PerceptionState(
        points_world=world_from_slam.apply(pts) if len(pts) else np.zeros((0, 3)),
        world_from_camera=T,
        camera=camera,
        tracking=slam_output.tracking,
        alignment_residual_m=residual,
    )


#: how :class:`MetricFrameTracker` maps SLAM into the odometry frame
TRACKER_MODES = ("fit", "compass")


def _yaw(R: np.ndarray) -> float:
    return math.atan2(R[1, 0], R[0, 0])


class MetricFrameTracker:
    """Keeps ``world_from_slam`` current while frames arrive.

    Each tracked frame's SLAM pose is paired with the wheel-odometry pose of the
    same frame (current map only: a new SLAM map starts the pairing over).  Once
    ``config.min_poses`` pairs are in, the Sim(3) is fitted, then refitted every
    ``refit_every`` pairs over the last ``window`` pairs (None: all of them) and, with ``window_path_m``, only
    those within the last ``window_path_m`` metres of odometry path: monocular scale drifts along the path, so
    one Sim(3) over a long stretch fits none of it well (:meth:`first_fitted`).
    A degenerate fit (no motion yet) keeps the previous estimate.

    ``mode="compass"``: a wheel-odometry position error is mostly its heading random walk integrated over the
    path, and a window fit hands that heading error to SLAM's pose.  A SLAM whose heading drifts less than the
    wheels' (ORB-SLAM3: 0.4-0.7 deg after the training map's reference loop, own SLAM 8.7, the wheels several)
    can steer the dead reckoning instead, a visual compass.  Until the current map's first trustworthy fit the
    estimate is the fit, as in ``"fit"``; that fit's rotation (a rotation average over the map's first pairs,
    while the odometry heading is still close to the truth) then anchors SLAM's frame to the world for the rest
    of the map.  From there the believed base position moves by each wheel-odometry increment's body-frame
    translation turned by SLAM's anchored heading at the increment's midpoint, and the estimate is the Sim(3)
    with the anchored rotation, the window fit's scale, and the translation that puts the current SLAM camera at
    the believed position -- so the points around the robot and its pose stay one consistent, metric map.
    Trust is the window fit's (a drifting scale still makes it untrustworthy).  Measured on recorded ORB-SLAM3
    runs of the training map (``scripts/localisation_study.py --replay``, this tracker fed the saved frames of
    ``docs/results/localisation_frames_orbslam3_1992b7f``): the believed camera a median 0.046 / 0.060 / 0.163 m
    off against 0.041 / 0.174 / 0.238 m with ``"fit"`` (3 m window).  The anchor carries the odometry's heading
    error when the map starts (1.2-2.2 deg there, after the in-place start turn), which no later frame corrects.
    Own SLAM's heading is worse than the wheels': keep ``"fit"`` there.
    """

    def __init__(self, base_from_camera, config: MetricFrameConfig | None = None, *, refit_every: int = 15,
                 window: int | None = None, window_path_m: float | None = None, mode: str = "fit") -> None:
        if mode not in TRACKER_MODES:
            raise ConfigError(f"MetricFrameTracker mode must be one of {', '.join(TRACKER_MODES)}, got {mode!r}")
        self.mode = mode
        self.base_from_camera = np.asarray(base_from_camera, dtype=float)
        self.config = config or MetricFrameConfig()
        self.refit_every = int(refit_every)
        self.window = window
        if window_path_m is not None and (isinstance(window_path_m, bool) or not isinstance(window_path_m, (int, float))
                                          or not math.isfinite(window_path_m) or window_path_m < self.config.min_path_m):
            raise ConfigError(f"MetricFrameTracker window_path_m must be None or a finite number >= the config's "
                              f"min_path_m ({self.config.min_path_m} m), got {window_path_m!r}")
        self.window_path_m = None if window_path_m is None else float(window_path_m)
        self.map_id: int | None = None
        self.estimate: MetricFrameEstimate | None = None
        self._slam: list[np.ndarray] = []
        self._odom: list = []
        self._path: list[float] = []  # odometry path length of the base up to each pair (current map)
        self._since_fit = 0
        self.fit: MetricFrameEstimate | None = None  # the latest window fit (in "fit" mode also the estimate)
        self._anchor: np.ndarray | None = None  # compass: world_from_slam rotation of the map's first trusted fit
        self._pos: np.ndarray | None = None  # compass: the believed base position (x, y)
        self._heading: float | None = None  # compass: SLAM's anchored base heading at the last pair

    @property
    def n_poses(self) -> int:
        return len(self._slam)

    def first_fitted(self) -> int:
        """Index of the oldest pair the next fit uses: the last ``window`` pairs, and of those only the ones within
        the last ``window_path_m`` of odometry path (but at least ``config.min_poses`` pairs)."""
        n = len(self._slam)
        first = max(0, n - self.window) if self.window else 0
        if self.window_path_m is not None and n:
            k = int(np.searchsorted(np.asarray(self._path), self._path[-1] - self.window_path_m, side="left"))
            first = max(first, min(k, n - self.config.min_poses))
        return max(0, first)

    def observe(self, output: SlamOutput, odom_world_from_base) -> None:
        if output.tracking not in (TrackingState.OK, TrackingState.RELOCALIZED) or output.slam_from_camera is None:
            return
        if output.map_id != self.map_id:
            self.map_id = output.map_id
            self._slam, self._odom, self._path, self.estimate = [], [], [], None
            self.fit, self._anchor, self._pos, self._heading = None, None, None, None
        self._slam.append(np.asarray(output.slam_from_camera))
        T = _world_from_base(odom_world_from_base)
        self._path.append(0.0 if not self._odom else
                          self._path[-1] + float(np.hypot(*(T[:2, 3] - self._odom[-1][:2, 3]))))
        self._odom.append(T)
        self._since_fit += 1
        if len(self._slam) >= self.config.min_poses and (self.fit is None or self._since_fit >= self.refit_every):
            self._since_fit = 0
            first = self.first_fitted()
            try:
                self.fit = estimate_world_from_slam(self._slam[first:], np.asarray(self._odom[first:]),
                                                    self.base_from_camera, self.config)
            except InvalidInputError:
                pass
        if self.mode == "compass" and self.fit is not None:
            self.estimate = self._compass()
        else:
            self.estimate = self.fit

    def _compass(self) -> MetricFrameEstimate:
        """The compass estimate at the pair just added (class docstring); the fit itself until it is trusted."""
        fit = self.fit
        assert fit is not None
        bfc = self.base_from_camera
        S = self._slam[-1]
        if self._anchor is None:
            if not fit.trustworthy:
                return fit
            self._anchor = fit.world_from_slam.R
            B = fit.world_from_slam.transform_pose(S) @ np.linalg.inv(bfc)  # the base pose the fit implies now
            self._pos = B[:2, 3].copy()
            self._heading = _yaw(self._anchor @ S[:3, :3] @ bfc[:3, :3].T)
        else:
            h = _yaw(self._anchor @ S[:3, :3] @ bfc[:3, :3].T)
            d = np.linalg.solve(self._odom[-2], self._odom[-1])[:2, 3]  # the odometry's body-frame increment
            mid = self._heading + 0.5 * math.remainder(h - self._heading, 2 * math.pi)
            c, s_ = math.cos(mid), math.sin(mid)
            self._pos = self._pos + np.array([c * d[0] - s_ * d[1], s_ * d[0] + c * d[1]])
            self._heading = h
        c, s_ = math.cos(self._heading), math.sin(self._heading)
        cam = np.array([self._pos[0] + c * bfc[0, 3] - s_ * bfc[1, 3], self._pos[1] + s_ * bfc[0, 3] + c * bfc[1, 3],
                        (self._odom[-1] @ bfc)[2, 3]])
        scale = fit.world_from_slam.scale
        sim = Sim3(scale, self._anchor, cam - scale * (self._anchor @ S[:3, 3]))
        return MetricFrameEstimate(sim, fit.rms_residual_m, fit.n_poses, fit.path_length_m, fit.trustworthy, "compass")
