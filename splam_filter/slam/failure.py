"""The SLAM failure judgement: ONE rule for training labels and for evaluation.

A :class:`FailureMonitor` is fed, frame by frame, what the SLAM backend said
(:class:`~splam_filter.core.protocols.SlamOutput`) and the ground-truth
``world_from_camera``.  It says SLAM has failed on a frame when

* the backend reports ``LOST``                                  -> ``LOST``;
* after it had initialised, it reports ``NOT_INITIALIZED`` again (a reset, a
  new map) or a different ``map_id``                            -> ``NOT_INITIALIZED``;
* it has not initialised within ``max_frames_to_initialize`` frames
  (when that limit is set)                                      -> ``NOT_INITIALIZED``;
* its camera pose, aligned to ground truth by the Sim(3) that best maps the
  SLAM camera centres of the trajectory so far (this map) onto the true ones
  (Umeyama), is more than ``max_position_error_m`` away     -> ``POSITION_ERROR``
  or its orientation more than ``max_angle_error_deg`` off      -> ``ANGLE_ERROR``.

Position error needs a well-conditioned alignment: it is judged only once
``min_frames_for_alignment`` poses were tracked AND the true camera centres
span at least ``min_extent_m`` (an in-place turn right after initialisation
is judged on the angle only).  The angle error uses the rotation that best
aligns the orientations so far (chordal mean of ``R_gt_i R_slam_i^T``), not
the Umeyama rotation: on a straight drive the camera centres are collinear
and leave the rotation about the line of motion undetermined, while the
orientations fix all three axes without any baseline.

Ground truth is used only here and in scoring, never by the filter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from splam_filter.core.alignment import RunningRotationAverage, RunningUmeyama, Sim3, rotation_angle_rad
from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.core.protocols import SlamOutput
from splam_filter.core.types import TrackingState


class FailureReason(Enum):
    NONE = "none"
    LOST = "lost"
    NOT_INITIALIZED = "not_initialized"
    POSITION_ERROR = "position_error"
    ANGLE_ERROR = "angle_error"


@dataclass(frozen=True)
class FailureConfig:
    """When SLAM counts as failed.  Defaults, chosen for a ground robot in a room-sized world:

    * ``max_position_error_m = 0.3``: a third of the paper's 1 m step; a pose
      that far off no longer predicts which map points a 1 m step will see.
    * ``max_angle_error_deg = 10``: a third of the paper's largest heading
      change (30 deg) per step.
    * ``min_frames_for_alignment = 10``, ``min_extent_m = 0.5``: the Sim(3)
      needs a few poses spread over half a metre to be meaningful (below that
      only the angle is judged).
    * ``max_consecutive_lost_frames = 0``: the first LOST frame is a failure
      (set >0 to tolerate brief drop-outs).
    * ``max_frames_to_initialize = None``: never fail for a slow start (set an
      integer to count "never initialised" as failure).
    """

    max_position_error_m: float = 0.3
    max_angle_error_deg: float = 10.0
    min_frames_for_alignment: int = 10
    min_extent_m: float = 0.5
    max_consecutive_lost_frames: int = 0
    max_frames_to_initialize: int | None = None

    def __post_init__(self) -> None:
        for name in ("max_position_error_m", "max_angle_error_deg", "min_extent_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"FailureConfig.{name} must be a finite number > 0, got {v!r}")
        if not (isinstance(self.min_frames_for_alignment, int) and self.min_frames_for_alignment >= 3):
            raise ConfigError(
                f"FailureConfig.min_frames_for_alignment must be an int >= 3, got {self.min_frames_for_alignment!r}"
            )
        if not (isinstance(self.max_consecutive_lost_frames, int) and self.max_consecutive_lost_frames >= 0):
            raise ConfigError("FailureConfig.max_consecutive_lost_frames must be an int >= 0")
        if self.max_frames_to_initialize is not None and not (
            isinstance(self.max_frames_to_initialize, int) and self.max_frames_to_initialize >= 1
        ):
            raise ConfigError("FailureConfig.max_frames_to_initialize must be None or an int >= 1")


@dataclass(frozen=True)
class FailureVerdict:
    """The judgement of one frame.

    ``position_error_m`` / ``angle_error_deg`` are NaN when not computed
    (no pose, or alignment not yet possible).  ``aligned`` says whether the
    position check was active.
    """

    failed: bool
    reason: FailureReason
    position_error_m: float
    angle_error_deg: float
    frame_index: int
    timestamp_s: float
    initialized: bool
    aligned: bool = False


def _check_pose(name: str, T) -> np.ndarray:
    M = np.asarray(T, dtype=float)
    if M.shape != (4, 4) or not np.all(np.isfinite(M)):
        raise InvalidInputError(f"{name} must be a finite 4x4 matrix, got shape {M.shape}")
    return M


class FailureMonitor:
    """Feed it every frame with :meth:`update`; it returns a :class:`FailureVerdict`.

    ``first_failure`` holds the first failed verdict (None until then: the
    episode has not failed).  The alignment covers every tracked pose of the
    current map and is kept as running moments (:class:`RunningUmeyama`,
    :class:`RunningRotationAverage`): O(1) per frame however long the drive.
    """

    def __init__(self, config: FailureConfig | None = None) -> None:
        self.config = config or FailureConfig()
        self.reset()

    def reset(self) -> None:
        self._frame = -1
        self._initialized = False
        self._map_id: int | None = None
        self._lost_run = 0
        self._centres = RunningUmeyama()  # SLAM camera centres -> true ones
        self._rotations = RunningRotationAverage()  # R_gt R_slam^T
        self._c_gt0: np.ndarray | None = None
        self._extent = 0.0
        self.first_failure: FailureVerdict | None = None
        self.last_alignment: Sim3 | None = None

    def _verdict(self, reason: FailureReason, t: float, pos=math.nan, ang=math.nan, aligned=False) -> FailureVerdict:
        v = FailureVerdict(reason is not FailureReason.NONE, reason, float(pos), float(ang), self._frame, float(t),
                           self._initialized, aligned)
        if v.failed and self.first_failure is None:
            self.first_failure = v
        return v

    def _new_map(self, map_id: int) -> None:
        self._map_id = map_id
        self._centres.reset()
        self._rotations.reset()
        self._c_gt0 = None
        self._extent = 0.0
        self.last_alignment = None

    def update(self, output: SlamOutput, gt_world_from_camera) -> FailureVerdict:
        """Judge one frame: what the backend said and where the camera truly was."""
        cfg = self.config
        self._frame += 1
        t = float(output.timestamp_s)
        gt = _check_pose("gt_world_from_camera", gt_world_from_camera)
        tracking = output.tracking
        if tracking in (TrackingState.OK, TrackingState.RELOCALIZED) and output.slam_from_camera is None:
            raise InvalidInputError("SlamOutput says tracking is OK but has no slam_from_camera pose")

        if tracking is TrackingState.NOT_INITIALIZED:
            self._lost_run = 0
            if self._initialized:
                return self._verdict(FailureReason.NOT_INITIALIZED, t)
            if cfg.max_frames_to_initialize is not None and self._frame + 1 > cfg.max_frames_to_initialize:
                return self._verdict(FailureReason.NOT_INITIALIZED, t)
            return self._verdict(FailureReason.NONE, t)

        if tracking is TrackingState.LOST:
            self._lost_run += 1
            if not self._initialized or self._lost_run > cfg.max_consecutive_lost_frames:
                return self._verdict(FailureReason.LOST, t)
            return self._verdict(FailureReason.NONE, t)

        # OK or RELOCALIZED: a pose
        self._lost_run = 0
        if not self._initialized:
            self._initialized = True
            self._new_map(int(output.map_id))
        elif self._map_id != int(output.map_id):
            # a new map after initialisation: the old one was abandoned
            self._new_map(int(output.map_id))
            return self._verdict(FailureReason.NOT_INITIALIZED, t)
        T = _check_pose("slam_from_camera", output.slam_from_camera)
        self._centres.add(T[:3, 3], gt[:3, 3])
        self._rotations.add(gt[:3, :3] @ T[:3, :3].T)
        if self._c_gt0 is None:
            self._c_gt0 = gt[:3, 3].copy()
        self._extent = max(self._extent, float(np.linalg.norm(gt[:3, 3] - self._c_gt0)))
        n = self._centres.n
        pos_err = math.nan
        aligned = False
        if n >= cfg.min_frames_for_alignment and self._extent >= cfg.min_extent_m and self._centres.src_extent.max() > 0:
            try:
                S = self._centres.solve(with_scale=True)
            except InvalidInputError:
                S = None
            if S is not None:
                aligned = True
                self.last_alignment = S
                pos_err = float(np.linalg.norm(S.apply(T[:3, 3]) - gt[:3, 3]))
        R_align = self._rotations.mean()
        ang_err = math.degrees(rotation_angle_rad(gt[:3, :3].T @ R_align @ T[:3, :3]))
        if aligned and pos_err > cfg.max_position_error_m:
            return self._verdict(FailureReason.POSITION_ERROR, t, pos_err, ang_err, aligned)
        if ang_err > cfg.max_angle_error_deg:
            return self._verdict(FailureReason.ANGLE_ERROR, t, pos_err, ang_err, aligned)
        return self._verdict(FailureReason.NONE, t, pos_err, ang_err, aligned)
