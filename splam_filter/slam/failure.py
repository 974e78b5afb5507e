"""The SLAM failure judgement: one monitor, two rules, for training labels and for evaluation.

A :class:`FailureMonitor` is fed, frame by frame, what the SLAM backend said
(:class:`~splam_filter.core.protocols.SlamOutput`) and the ground-truth
``world_from_camera``.  Under either rule SLAM has failed on a frame when

* the backend reports ``LOST``                                  -> ``LOST``;
* after it had initialised, it reports ``NOT_INITIALIZED`` again (a reset, a
  new map) or a different ``map_id``                            -> ``NOT_INITIALIZED``;
* it has not initialised within ``max_frames_to_initialize`` frames
  (when that limit is set)                                      -> ``NOT_INITIALIZED``.

Then the pose error, judged one of two ways (``FailureConfig.rule``):

* ``FailureRule.STEP`` (the default; training labels and evaluation): the
  error ACCRUED WITHIN THE CURRENT STEP -- the paper's Phi is "a SLAM failure
  caused by the step".  A step starts at :meth:`FailureMonitor.begin_step`
  (the training env and the navigator call it before every executed action or
  committed prefix) or, on a drive with no steps, automatically once the true
  camera has moved ``auto_step_m`` or turned ``auto_step_deg`` since the step
  began.  The step's relative pose error (RPE, as in evo / the TUM benchmark)
  is computed between the step's first tracked frame and the current frame in
  the camera frame of the first: translation ``|s * t_slam - t_gt|`` with
  ``s`` the SLAM-to-true scale fitted (Umeyama) over the tracked frames of the
  ``scale_window_frames`` BEFORE the step (so the step's own error is never
  fitted away, and slow scale drift does not accumulate into the label), and
  rotation ``angle(R_gt^T R_slam)``.  A frame at which the backend reports a map
  correction (``SlamOutput.map_corrected``: ORB-SLAM3's loop closure, merge or
  global BA) re-anchors the step there and restarts the scale window: the pose
  jump of a correction is SLAM improving, not motion.  ORB-SLAM3 raises that flag a few frames AFTER the
  corrected pose arrives (measured on the reference loop: the loop-closure jump at 65.93 s, the flag at
  66.10 s, 5 frames later), so a step error that crosses a bound by a JUMP (one frame adding more than
  ``correction_jump_m`` / ``correction_jump_deg``) is held for up to ``correction_wait_frames`` frames: a
  correction reported meanwhile absorbs it, otherwise it fails on the last frame of the wait (a pose that
  jumped with no correction behind it is a failure; a wait still open when the executed step ends,
  :meth:`FailureMonitor.end_step`, fails that step).  Errors that grow frame by frame fail at once.
  More than ``max_step_translation_error_m``
  -> ``STEP_TRANSLATION_ERROR``; more than ``max_step_rotation_error_deg`` ->
  ``STEP_ROTATION_ERROR``.  Without a usable scale (the true centres of the
  window span less than ``min_scale_extent_m``) only the rotation is judged.
* ``FailureRule.ABSOLUTE`` (kept for navigation scoring and comparison): the
  camera pose, aligned to ground truth by the Sim(3) that best maps the SLAM
  camera centres of the trajectory so far (this map) onto the true ones
  (Umeyama), is more than ``max_position_error_m`` away     -> ``POSITION_ERROR``
  or its orientation more than ``max_angle_error_deg`` off      -> ``ANGLE_ERROR``.
  This rule also fires on slow drift accumulated over tens of metres (own SLAM
  on the harmless reference loop after ~48-66 s): a label that fires because
  of what happened 40 steps earlier, hence not the training default.

Both sets of errors are computed on every frame and reported in the
:class:`FailureVerdict` whichever rule judges, so one run yields both labels.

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
from collections import deque
from dataclasses import dataclass
from enum import Enum

import numpy as np

from splam_filter.core.alignment import RunningRotationAverage, RunningUmeyama, Sim3, rotation_angle_rad, umeyama
from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.core.protocols import SlamOutput
from splam_filter.core.types import TrackingState


class FailureReason(Enum):
    NONE = "none"
    LOST = "lost"
    NOT_INITIALIZED = "not_initialized"
    POSITION_ERROR = "position_error"
    ANGLE_ERROR = "angle_error"
    STEP_TRANSLATION_ERROR = "step_translation_error"
    STEP_ROTATION_ERROR = "step_rotation_error"


class FailureRule(Enum):
    """How the pose error is judged (module docstring)."""

    STEP = "step"  # the error accrued within the current step (training labels, evaluation)
    ABSOLUTE = "absolute"  # the error after a Sim(3) fit of the whole map's trajectory (slow drift counts)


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
    * ``rule = FailureRule.STEP``: judge the error accrued within a step (module docstring);
      ``ABSOLUTE`` judges ``max_position_error_m`` / ``max_angle_error_deg`` above instead.
    * ``max_step_translation_error_m = 0.25``, ``max_step_rotation_error_deg = 6``: the bounds of
      the step rule; for the paper's 1 m step with up to 30 deg of heading change, a quarter of the
      step's length and a fifth of its largest turn.  Measured (``scripts/failure_rule_check.py``,
      docs/RESULTS.md) on the harmless reference loop at 320x240: own SLAM's worst step 0.12 m (its
      local scale wanders by up to ~12 % from one metre to the next) and 3.1 deg, so the bounds sit
      at twice the worst harmless step.
    * ``auto_step_m = 1.0``, ``auto_step_deg = 30``: on a drive without explicit steps, a new step
      begins once the true camera moved / turned this much since the step began (one paper step).
    * ``scale_window_frames = 300`` (10 s at 30 Hz), ``min_scale_extent_m = 0.5``: the frames before
      the step that fix the SLAM-to-true scale of the step's translation, and the spread they need --
      more than the 0.4 m initialisation manoeuvre, so the first step after initialisation is judged on
      tracking and rotation only (with 0.3 m, random walks in ``training`` flagged 3 of 11 first steps
      at 0.254-0.255 m: a scale fitted on the few tracked frames of the manoeuvre, not the step's fault).
    * ``correction_wait_frames = 15`` (0.5 s at 30 Hz), ``correction_jump_m = 0.1``, ``correction_jump_deg = 1.0``:
      how long a step error that crossed its bound by a jump waits for the backend's map-correction flag, and what
      counts as a jump (per frame: 3 m/s or 30 deg/s of error, several times the robot's top speed, while harmless
      tracking changes the step error by ~0.01 m / ~0.1 deg a frame).  Measured with ORB-SLAM3 on the reference loop
      (``scripts/failure_rule_check.py``, trace of the failing step): its loop closure moved the pose by 1.59 m /
      2.2 deg at 65.93 s and ``map_changed`` came 5 frames later; with no wait that was a failure on a harmless drive.
      0 turns the wait off.
    * ``scale_window_m = None``: if set, the scale is fitted on only the most recent frames of the window
      whose true path covers this many metres (at least ``min_scale_extent_m``), so a scale change well
      before the step does not count against it.  Not the default yet: measured in navigation with
      ORB-SLAM3 in ``training`` (walk_ne), the 300-frame window spanned the scale change after
      initialisation (true-to-SLAM scale ~7 -> ~15 within 10 s): fitted 12.3 against ~15 during the step,
      a 0.21 m error at the 0.25 m bound on a drive ATE put at 0.04 m.  Measured side by side since
      (``scripts/failure_rule_shadow.py``, docs/results/failure_rule_shadow/: 6 naive Table 1 runs per backend,
      every rule judging the same frames): a 1 m or 2 m window changed no first failure by more than 0.4 s,
      with ORB-SLAM3 (5 of 6 runs flagged STEP_TRANSLATION_ERROR at 11.5-19.7 s under every window, errors
      0.25-0.27 m, the runs' scale drift 1.3-3.8) or own SLAM (3 of 6 LOST at ~33 s, nothing else).  Those
      failures are the scale changing within the step, not a stale window; the default stays.
    """

    max_position_error_m: float = 0.3
    max_angle_error_deg: float = 10.0
    min_frames_for_alignment: int = 10
    min_extent_m: float = 0.5
    max_consecutive_lost_frames: int = 0
    max_frames_to_initialize: int | None = None
    rule: FailureRule = FailureRule.STEP
    max_step_translation_error_m: float = 0.25
    max_step_rotation_error_deg: float = 6.0
    auto_step_m: float = 1.0
    auto_step_deg: float = 30.0
    scale_window_frames: int = 300
    min_scale_extent_m: float = 0.5
    scale_window_m: float | None = None
    correction_wait_frames: int = 15
    correction_jump_m: float = 0.1
    correction_jump_deg: float = 1.0

    def __post_init__(self) -> None:
        if not (isinstance(self.correction_wait_frames, int) and not isinstance(self.correction_wait_frames, bool)
                and self.correction_wait_frames >= 0):
            raise ConfigError(f"FailureConfig.correction_wait_frames must be an int >= 0 (0: no wait), "
                              f"got {self.correction_wait_frames!r}")
        if self.scale_window_m is not None and not (
                isinstance(self.scale_window_m, (int, float)) and math.isfinite(self.scale_window_m)
                and self.scale_window_m >= self.min_scale_extent_m):
            raise ConfigError(f"FailureConfig.scale_window_m must be None or a finite number >= min_scale_extent_m "
                              f"({self.min_scale_extent_m}), got {self.scale_window_m!r}")
        if not isinstance(self.rule, FailureRule):
            raise ConfigError(f"FailureConfig.rule must be a FailureRule (STEP or ABSOLUTE), got {self.rule!r}")
        if not (isinstance(self.scale_window_frames, int) and not isinstance(self.scale_window_frames, bool)
                and self.scale_window_frames >= 3):
            raise ConfigError(f"FailureConfig.scale_window_frames must be an int >= 3, got {self.scale_window_frames!r}")
        for name in ("max_position_error_m", "max_angle_error_deg", "min_extent_m", "max_step_translation_error_m",
                     "max_step_rotation_error_deg", "auto_step_m", "auto_step_deg", "min_scale_extent_m",
                     "correction_jump_m", "correction_jump_deg"):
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

    ``position_error_m`` / ``angle_error_deg``: the absolute rule's errors;
    ``step_translation_error_m`` / ``step_rotation_error_deg``: the step rule's
    (RPE since the step's first tracked frame); NaN when not computed (no pose,
    alignment or scale not yet possible).  ``aligned`` says whether the absolute
    position check was active, ``step_scaled`` whether the step's translation
    was.  ``step_index``: the step this frame belongs to (0 before the first).
    ``rule``: the rule that judged.  ``pending_correction``: the step error crossed its bound by a jump and
    waits for a map correction (``FailureConfig.correction_wait_frames``); not failed (yet), and its errors count
    nowhere until the wait ends.
    """

    failed: bool
    reason: FailureReason
    position_error_m: float
    angle_error_deg: float
    frame_index: int
    timestamp_s: float
    initialized: bool
    aligned: bool = False
    step_translation_error_m: float = math.nan
    step_rotation_error_deg: float = math.nan
    step_index: int = 0
    step_scaled: bool = False
    rule: FailureRule = FailureRule.STEP
    pending_correction: bool = False

    def failed_under(self, config: "FailureConfig", rule: FailureRule) -> bool:
        """Would this frame fail under ``rule`` with ``config``'s bounds?  (Both rules' errors are in every
        verdict, so a run judged by one rule also yields the other's labels.)  NaN errors never fail."""
        if self.reason in (FailureReason.LOST, FailureReason.NOT_INITIALIZED):
            return True
        if rule is FailureRule.ABSOLUTE:
            return bool((self.aligned and self.position_error_m > config.max_position_error_m)
                        or self.angle_error_deg > config.max_angle_error_deg)
        if self.pending_correction:
            return False
        return bool((self.step_scaled and self.step_translation_error_m > config.max_step_translation_error_m)
                    or self.step_rotation_error_deg > config.max_step_rotation_error_deg)


@dataclass(frozen=True)
class StepSummary:
    """Both rules' evidence over the frames of one step: the largest step errors seen (0 before any),
    and whether any frame failed under the step rule / the absolute rule (with the monitor's bounds)."""

    frames: int = 0
    max_translation_error_m: float = 0.0
    max_rotation_error_deg: float = 0.0
    failed_step_rule: bool = False
    failed_absolute_rule: bool = False

    def add(self, v: FailureVerdict, config: FailureConfig) -> "StepSummary":
        pending = v.pending_correction  # its errors count once the wait ends (the confirming verdict carries them)
        t = v.step_translation_error_m if v.step_scaled and not pending and not math.isnan(
            v.step_translation_error_m) else 0.0
        r = 0.0 if pending or math.isnan(v.step_rotation_error_deg) else v.step_rotation_error_deg
        return StepSummary(self.frames + 1, max(self.max_translation_error_m, t), max(self.max_rotation_error_deg, r),
                           self.failed_step_rule or v.failed_under(config, FailureRule.STEP),
                           self.failed_absolute_rule or v.failed_under(config, FailureRule.ABSOLUTE))


def _check_pose(name: str, T) -> np.ndarray:
    M = np.asarray(T, dtype=float)
    if M.shape != (4, 4) or not np.all(np.isfinite(M)):
        raise InvalidInputError(f"{name} must be a finite 4x4 matrix, got shape {M.shape}")
    return M


class FailureMonitor:
    """Feed it every frame with :meth:`update`; it returns a :class:`FailureVerdict`.

    ``first_failure`` holds the first failed verdict (None until then: the
    episode has not failed).  The absolute alignment covers every tracked pose
    of the current map and is kept as running moments (:class:`RunningUmeyama`,
    :class:`RunningRotationAverage`): O(1) per frame however long the drive.
    The step rule keeps the last ``scale_window_frames`` tracked centres and
    fits the step's scale once per step.  Call :meth:`begin_step` before each
    executed step (action, committed prefix); without calls, steps begin
    automatically (``auto_step_m`` / ``auto_step_deg``).
    """

    def __init__(self, config: FailureConfig | None = None) -> None:
        self.config = config or FailureConfig()
        if not isinstance(self.config, FailureConfig):
            raise ConfigError(f"FailureMonitor needs a FailureConfig, got {type(self.config).__name__}")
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
        self.step_index = 0
        self._window: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=self.config.scale_window_frames)
        self._last_tracked: tuple[np.ndarray, np.ndarray] | None = None  # (slam, gt) 4x4 of the last frame, if tracked
        self._anchor: tuple[np.ndarray, np.ndarray, float | None] | None = None  # step start: slam, gt, scale
        self._explicit_steps = False  # begin_step was called: steps are the caller's, no automatic ones
        self.last_step_scale: float | None = None
        self._step_summary = StepSummary()
        self.corrections = 0  # frames at which the backend reported a map correction (SlamOutput.map_corrected)
        self.absorbed_jumps = 0  # step-error jumps a correction reported within the wait explained
        self._pending: dict | None = None  # a jump across a bound waiting for a correction: reason, errors, frames
        self._last_t = math.nan
        self._last_step_errors: tuple[float, float] | None = None  # (translation or nan, rotation) of the last frame

    @property
    def step_summary(self) -> "StepSummary":
        """Both rules' evidence over the frames of the current step so far (reset by :meth:`begin_step`)."""
        return self._step_summary

    def begin_step(self) -> None:
        """A new step starts now: its error is measured from the last tracked frame (or the next one)."""
        self.step_index += 1
        self._step_summary = StepSummary()
        self._explicit_steps = True
        self._last_step_errors = None
        if self._last_tracked is not None:
            self._set_anchor(*self._last_tracked)
        else:
            self._anchor = None

    def end_step(self) -> FailureVerdict | None:
        """The executed step's frames are over.  A jump still waiting for a map correction is judged now, as a
        failure of this step (no later correction could be told from the next step's motion); returns that failed
        verdict (also ``first_failure`` if it is the first), or None when nothing was waiting."""
        p, self._pending = self._pending, None
        if p is None:
            return None
        return self._verdict(p["reason"], self._last_t, step_t=p["t"], step_r=p["r"], scaled=not math.isnan(p["t"]))

    def _set_anchor(self, T_slam: np.ndarray, T_gt: np.ndarray) -> None:
        scale = None
        window = list(self._window)
        if self.config.scale_window_m is not None and len(window) >= 2:
            g = np.asarray([w[1] for w in window])
            walked = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(g[::-1], axis=0), axis=1))])
            k = int(np.searchsorted(walked, self.config.scale_window_m)) + 1  # most recent frames covering it
            window = window[len(window) - min(k, len(window)):]
        if len(window) >= 3:
            src = np.asarray([w[0] for w in window])
            dst = np.asarray([w[1] for w in window])
            if float(np.linalg.norm(dst.max(axis=0) - dst.min(axis=0))) >= self.config.min_scale_extent_m:
                try:
                    scale = umeyama(src, dst, with_scale=True).scale
                except InvalidInputError:
                    scale = None
        self._anchor = (T_slam, T_gt, scale)
        self.last_step_scale = scale

    def _verdict(self, reason: FailureReason, t: float, pos=math.nan, ang=math.nan, aligned=False,
                 step_t=math.nan, step_r=math.nan, scaled=False, pending=False) -> FailureVerdict:
        if reason in (FailureReason.LOST, FailureReason.NOT_INITIALIZED):
            self._pending = None  # tracking failed anyway: that is the verdict
        v = FailureVerdict(reason is not FailureReason.NONE, reason, float(pos), float(ang), self._frame, float(t),
                           self._initialized, aligned, float(step_t), float(step_r), self.step_index, scaled,
                           self.config.rule, pending)
        if v.failed and self.first_failure is None:
            self.first_failure = v
        self._step_summary = self._step_summary.add(v, self.config)
        return v

    def _wait_for_correction(self, reason: FailureReason, prev: tuple[float, float] | None, step_t: float,
                             step_r: float) -> tuple[FailureReason, bool, float, float]:
        """Hold a step error that crossed its bound by a jump until a correction absorbs it or the wait ends
        (module docstring).  Returns (reason, pending, translation error, rotation error) for this frame's verdict."""
        cfg = self.config
        p = self._pending
        if p is not None:
            p["frames"] += 1
            if not math.isnan(step_t):
                p["t"] = step_t if math.isnan(p["t"]) else max(p["t"], step_t)
            p["r"] = max(p["r"], step_r)
            if p["frames"] >= cfg.correction_wait_frames:  # no correction came: the jump was a failure
                self._pending = None
                return p["reason"], False, p["t"], p["r"]
            return FailureReason.NONE, True, step_t, step_r
        if reason is FailureReason.NONE or prev is None:
            return reason, False, step_t, step_r
        jump_t = not math.isnan(step_t) and not math.isnan(prev[0]) and step_t - prev[0] > cfg.correction_jump_m
        jump_r = step_r - prev[1] > cfg.correction_jump_deg
        if not (jump_t or jump_r) or cfg.correction_wait_frames <= 1:  # a wait of one frame is this frame
            return reason, False, step_t, step_r
        self._pending = {"reason": reason, "frames": 1, "t": step_t, "r": step_r}
        return FailureReason.NONE, True, step_t, step_r

    def _new_map(self, map_id: int) -> None:
        self._map_id = map_id
        self._pending = None
        self._last_step_errors = None
        self._centres.reset()
        self._rotations.reset()
        self._c_gt0 = None
        self._extent = 0.0
        self.last_alignment = None
        self._window.clear()
        self._last_tracked = None
        self._anchor = None

    def update(self, output: SlamOutput, gt_world_from_camera) -> FailureVerdict:
        """Judge one frame: what the backend said and where the camera truly was."""
        cfg = self.config
        self._frame += 1
        t = self._last_t = float(output.timestamp_s)
        gt = _check_pose("gt_world_from_camera", gt_world_from_camera)
        tracking = output.tracking
        if tracking in (TrackingState.OK, TrackingState.RELOCALIZED) and output.slam_from_camera is None:
            raise InvalidInputError("SlamOutput says tracking is OK but has no slam_from_camera pose")

        if tracking is TrackingState.NOT_INITIALIZED:
            self._lost_run = 0
            self._last_tracked = None
            if self._initialized:
                return self._verdict(FailureReason.NOT_INITIALIZED, t)
            if cfg.max_frames_to_initialize is not None and self._frame + 1 > cfg.max_frames_to_initialize:
                return self._verdict(FailureReason.NOT_INITIALIZED, t)
            return self._verdict(FailureReason.NONE, t)

        if tracking is TrackingState.LOST:
            self._lost_run += 1
            self._last_tracked = None
            self._last_step_errors = None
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
        # ---- absolute rule: Sim(3) of the whole map's trajectory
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
        # ---- step rule: the relative pose error since the step's first tracked frame
        if output.map_corrected:  # a loop closure / merge / global BA moved the poses: not motion, re-anchor here
            self.corrections += 1
            if self._pending is not None:  # the jump it was waiting for
                self.absorbed_jumps += 1
                self._pending = None
            self._window.clear()
            self._anchor = None
            self._last_step_errors = None
        if self._anchor is None:  # first tracked frame of the map, begin_step while not tracking, or a correction
            self._set_anchor(T, gt)
        A_slam, A_gt, scale = self._anchor  # type: ignore[misc]
        rel_slam = np.linalg.solve(A_slam, T)
        rel_gt = np.linalg.solve(A_gt, gt)
        step_r = math.degrees(rotation_angle_rad(rel_gt[:3, :3].T @ rel_slam[:3, :3]))
        scaled = scale is not None
        step_t = float(np.linalg.norm(scale * rel_slam[:3, 3] - rel_gt[:3, 3])) if scaled else math.nan
        self._window.append((T[:3, 3].copy(), gt[:3, 3].copy()))
        self._last_tracked = (T, gt)
        reason = FailureReason.NONE
        if cfg.rule is FailureRule.ABSOLUTE:
            if aligned and pos_err > cfg.max_position_error_m:
                reason = FailureReason.POSITION_ERROR
            elif ang_err > cfg.max_angle_error_deg:
                reason = FailureReason.ANGLE_ERROR
        elif scaled and step_t > cfg.max_step_translation_error_m:
            reason = FailureReason.STEP_TRANSLATION_ERROR
        elif step_r > cfg.max_step_rotation_error_deg:
            reason = FailureReason.STEP_ROTATION_ERROR
        prev, self._last_step_errors = self._last_step_errors, (step_t, step_r)
        pending = False
        if cfg.rule is FailureRule.STEP and cfg.correction_wait_frames > 0:
            reason, pending, step_t, step_r = self._wait_for_correction(reason, prev, step_t, step_r)
        v = self._verdict(reason, t, pos_err, ang_err, aligned, step_t, step_r, scaled, pending)
        if not self._explicit_steps and (float(np.linalg.norm(rel_gt[:3, 3])) >= cfg.auto_step_m
                                         or math.degrees(rotation_angle_rad(rel_gt[:3, :3])) >= cfg.auto_step_deg):
            self.step_index += 1  # a drive without explicit steps: this frame ends the step and starts the next
            self._set_anchor(T, gt)
            self._last_step_errors = None
        return v
