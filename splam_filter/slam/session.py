"""A SLAM backend as a perception source, and the failure judgement as a separate judge.

Deployment and evaluation are two objects:

* :class:`SlamSession` (a :class:`~splam_filter.core.protocols.PerceptionSource`) is
  fed sensor frames only (image, time, wheel odometry -- no ground truth): the
  backend tracks the image, the SLAM pose is paired with the wheel odometry to keep
  the SLAM-to-odometry Sim(3) current
  (:class:`~splam_filter.slam.metric_frame.MetricFrameTracker`), and a ``slam.frame``
  event carries the pose and points mapped into the world frame through that Sim(3)
  (wheel odometry, not ground truth).  What it offers a planner is
  :meth:`SlamSession.perception`: the map points tracked now and the camera pose, in
  metres, in the odometry frame.
* :class:`SlamJudge` is the evaluation side: the ONE failure judgement
  (:class:`~splam_filter.slam.failure.FailureMonitor`) of what the session's backend
  said on a frame against that frame's ground truth -- the only use of ground truth.

The drive evaluation (:mod:`splam_filter.slam.evaluate`) and the closed loop
(:mod:`splam_filter.loop`, used by the navigator and the training environment) compose both.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from splam_filter.core.alignment import Sim3
from splam_filter.core.errors import InvalidInputError
from splam_filter.core.events import EventHub, Kinds, emit
from splam_filter.core.protocols import SlamBackend, SlamOutput
from splam_filter.core.types import CameraModel, PerceptionState, Pose2D, TrackingState
from splam_filter.slam.failure import FailureConfig, FailureMonitor, FailureVerdict
from splam_filter.slam.metric_frame import MetricFrameEstimate, MetricFrameTracker, perception_from_slam

TRACKED = (TrackingState.OK, TrackingState.RELOCALIZED)

#: pairs (SLAM pose, wheel odometry) the closed loop fits the metric frame over (the last 20 s at 30 Hz)
METRIC_WINDOW = 600
#: ... and of those only the ones within the last metres of odometry path (None: no limit); see SlamSession
METRIC_WINDOW_PATH_M: float | None = None


class SlamSession:
    """A SLAM backend fed sensor frames, with the metric frame kept current: a perception source.

    :meth:`feed` takes objects with ``image``, ``timestamp_s``, ``index`` and ``odometry`` (Pose2D) --
    a :class:`~splam_filter.core.protocols.SensorFrame`, or anything carrying those (it reads nothing else).
    ``base_from_camera``: the camera mount (4x4).  ``camera``: the camera model the perception states
    carry (default: none, then :meth:`perception` needs one passed).  ``metric_window``: pairs the metric
    frame is fitted over (None: all of the current map); ``metric_window_path_m``: of those, only the pairs within
    the last metres of odometry path; ``metric_mode``: ``"fit"`` or ``"compass"`` (SLAM's heading steering the
    wheel odometry's distance; :class:`~splam_filter.slam.metric_frame.MetricFrameTracker`).  ``hub`` / ``backend_name``: where ``slam.frame``
    events go and the backend's name in them.  The session does not own the backend: close it yourself.
    """

    def __init__(self, backend: SlamBackend, base_from_camera, camera: CameraModel | None = None, *,
                 metric_window: int | None = METRIC_WINDOW, metric_window_path_m: float | None = METRIC_WINDOW_PATH_M,
                 metric_mode: str = "fit", hub: EventHub | None = None, backend_name: str = "slam") -> None:
        if not hasattr(backend, "track"):
            raise InvalidInputError(f"SlamSession needs a SlamBackend (with track()), got {type(backend).__name__}")
        self.backend = backend
        self.camera = camera
        self.base_from_camera = np.asarray(base_from_camera, dtype=float)
        self.tracker = MetricFrameTracker(base_from_camera, window=metric_window, window_path_m=metric_window_path_m,
                                          mode=metric_mode)
        self.hub = hub
        self.backend_name = backend_name
        self.last: SlamOutput | None = None
        self.initialized = False  # tracked at least once
        self.n_frames = 0
        self.backend_time_s = 0.0  # wall time spent inside backend.track

    def feed(self, frame: Any) -> SlamOutput:
        """Track one frame and update the metric frame; returns the backend's output (also :attr:`last`)."""
        t0 = time.perf_counter()
        out = self.backend.track(frame.image, frame.timestamp_s)
        self.backend_time_s += time.perf_counter() - t0
        self.tracker.observe(out, frame.odometry)
        self.last = out
        self.n_frames += 1
        tracked = out.tracking in TRACKED
        self.initialized = self.initialized or tracked
        if self.hub is not None:
            T = pts = None
            est = self.tracker.estimate
            if tracked and est is not None and out.map_id == self.tracker.map_id:
                w = est.world_from_slam
                T = w.transform_pose(out.slam_from_camera)
                pts = w.apply(out.points_slam) if len(out.points_slam) else np.zeros((0, 3))
            emit(self.hub, Kinds.SLAM_FRAME, frame.timestamp_s, backend=self.backend_name, frame_index=frame.index,
                 tracking=out.tracking, world_from_camera=T, points_world=pts)
        return out

    @property
    def tracking(self) -> bool:
        """The last frame was tracked (OK or RELOCALIZED)."""
        return self.last is not None and self.last.tracking in TRACKED

    @property
    def tracking_state(self) -> TrackingState:
        """What the backend said on the last frame (NOT_INITIALIZED before the first)."""
        return TrackingState.NOT_INITIALIZED if self.last is None else self.last.tracking

    @property
    def metric(self) -> MetricFrameEstimate | None:
        """The current SLAM-to-odometry Sim(3) and its residual (None before the first fit)."""
        return self.tracker.estimate

    def usable(self) -> bool:
        """SLAM's output can be used in the odometry frame: the last frame was tracked and the metric frame is
        trustworthy (:class:`~splam_filter.slam.metric_frame.MetricFrameConfig`).  :meth:`perception` and
        :meth:`pose_estimate` both answer None exactly when this is False."""
        m = self.metric
        return self.tracking and m is not None and m.trustworthy

    def unusable_reason(self) -> str | None:
        """Why :meth:`usable` is False, as one of ``"not_tracking"`` (the last frame was not tracked),
        ``"no_metric_frame"`` (no fit of the current map yet), ``"metric_frame_untrusted"`` (fitted, but the fit
        fails :class:`~splam_filter.slam.metric_frame.MetricFrameConfig`: too few poses or path, or a residual
        above the bound -- SLAM's scale drifting); None when usable.  For reports: a filter decision made
        without a perception says which."""
        if not self.tracking:
            return "not_tracking"
        m = self.metric  # a tracked frame of a new map resets the tracker's estimate: None until its first fit
        if m is None:
            return "no_metric_frame"
        return None if m.trustworthy else "metric_frame_untrusted"

    def perception(self, camera: CameraModel | None = None) -> PerceptionState | None:
        """The map points tracked in the last frame and its camera pose in the odometry frame; None unless
        :meth:`usable` -- the same condition as :meth:`pose_estimate`.

        Why the two agree: a metric frame whose fit has gone bad (residual above 0.1 m: SLAM's scale collapsing)
        maps the points to the wrong places, so a filter scoring with them predicts N3D for a map that is not
        there, and a consumer that reacts to "no perception" (the relocalisation shim) never reacted while the
        pose was already unusable (Table 1 odom runs on map1: the fit stayed untrustworthy from ~34 s on while
        the points were still served)."""
        cam = camera or self.camera
        if cam is None:
            raise InvalidInputError("SlamSession.perception needs a CameraModel (pass it here or to the session)")
        if not self.usable():
            return None
        return perception_from_slam(self.last, self.metric, cam)  # type: ignore[arg-type]

    def anchored_perception(self, world_from_base: Pose2D, camera: CameraModel | None = None) -> PerceptionState | None:
        """The points tracked in the last frame placed around a camera pose the CALLER believes: each point relative
        to SLAM's current camera, at the metric frame's scale, put in front of ``world_from_base`` composed with the
        camera mount.  None unless the last frame was tracked and the current map has a metric fit (trusted or not).

        For a cycle :meth:`perception` answers None because the fit is untrusted (``metric_frame_untrusted``) while
        SLAM still tracks: what decides whether a step keeps the map in view is where the points are relative to the
        camera now, which SLAM still knows; only the fit's mapping of SLAM's pose into the odometry frame is in doubt,
        and this does not use it (its scale, the one number it takes, is what makes it untrusted when SLAM's scale
        drifts -- the perception carries the fit's residual, ``alignment_residual_m``, so a filter with
        ``FilterConfig.max_alignment_residual_m`` still refuses it).  The believed pose keeps the points and the
        planned step in one frame.  Measured (Table 1 at 640x480, ``docs/results/eval/table1_640det_anchored_7f0bdbe``
        paired with ``table1_640det_848e20f``): the failures in such cycles go 3 -> 0 for n3d and for q, but the runs
        then fail later (successes 1 -> 1, 0 -> 1), so the navigator uses it only when asked
        (``NavigatorConfig.anchored_perception``)."""
        cam = camera or self.camera
        if cam is None:
            raise InvalidInputError("SlamSession.anchored_perception needs a CameraModel (pass it here or to the session)")
        if not isinstance(world_from_base, Pose2D):
            raise InvalidInputError(f"anchored_perception needs the believed base pose as a Pose2D, "
                                    f"got {type(world_from_base).__name__}")
        m = self.metric
        out = self.last
        if not self.tracking or m is None or out is None or out.slam_from_camera is None:
            return None
        world_from_camera = Sim3.from_matrix(world_from_base.world_from_base() @ self.base_from_camera)  # believed
        camera_from_slam = Sim3.from_matrix(np.asarray(out.slam_from_camera, dtype=float)).inverse()
        sim = world_from_camera @ Sim3(m.world_from_slam.scale, np.eye(3), np.zeros(3)) @ camera_from_slam
        est = MetricFrameEstimate(sim, m.rms_residual_m, m.n_poses, m.path_length_m, m.trustworthy, m.method)
        return perception_from_slam(out, est, cam)

    def pose_estimate(self) -> Pose2D | None:
        """The base pose SLAM implies, mapped into the odometry frame by the metric frame; None unless the last
        frame was tracked and the metric frame is trustworthy."""
        if not self.usable():
            return None
        m = self.metric
        T = m.world_from_slam.transform_pose(self.last.slam_from_camera) @ np.linalg.inv(self.base_from_camera)  # type: ignore[union-attr]
        return Pose2D(float(T[0, 3]), float(T[1, 3]), math.atan2(T[1, 0], T[0, 0]))

    def __repr__(self) -> str:
        return f"SlamSession({self.backend_name}, {self.n_frames} frames)"


class SlamJudge:
    """The evaluation side: judges what ``session``'s backend said on each frame against the frame's ground truth.

    :meth:`judge` takes the frame just fed to the session (an object with ``world_from_camera``, the true 4x4
    camera pose, e.g. :class:`~splam_filter.sim.robot.Frame`) and returns the one failure judgement's verdict
    (:class:`~splam_filter.slam.failure.FailureMonitor`).  ``first_failure``: the first failed verdict.
    """

    def __init__(self, session: SlamSession, failure: FailureConfig | None = None) -> None:
        if not isinstance(session, SlamSession):
            raise InvalidInputError(f"SlamJudge judges a SlamSession, got {type(session).__name__}")
        self.session = session
        self.monitor = FailureMonitor(failure)

    def judge(self, frame: Any) -> FailureVerdict:
        out = self.session.last
        if out is None:
            raise InvalidInputError("SlamJudge.judge: feed the frame to the session first")
        return self.monitor.update(out, frame.world_from_camera)  # ground truth: the judgement only

    def begin_step(self) -> None:
        """Mark where an executed step (one action / one committed prefix) begins."""
        self.monitor.begin_step()

    def end_step(self) -> FailureVerdict | None:
        """The executed step's frames are over: a verdict still pending is judged now (``FailureMonitor.end_step``)."""
        return self.monitor.end_step()

    @property
    def first_failure(self) -> FailureVerdict | None:
        return self.monitor.first_failure

    def __repr__(self) -> str:
        return f"SlamJudge({self.session.backend_name})"


__all__ = ["METRIC_WINDOW", "METRIC_WINDOW_PATH_M", "SlamJudge", "SlamSession", "TRACKED"]
