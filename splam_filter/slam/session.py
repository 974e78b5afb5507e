"""One SLAM backend fed frame by frame, with the failure judgement and the metric frame kept current.

The loop body that the drive evaluation (:mod:`splam_filter.slam.evaluate`), the
closed-loop navigator (:mod:`splam_filter.sim.navigator`) and the training
environment (:mod:`splam_filter.learning.env`) share, in one place:

1. the backend tracks the frame's image;
2. the ONE failure judgement (:class:`~splam_filter.slam.failure.FailureMonitor`)
   compares what it said with the frame's ground truth -- the only use of
   ground truth here;
3. the SLAM pose is paired with the frame's wheel odometry to keep the
   SLAM-to-odometry Sim(3) current (:class:`~splam_filter.slam.metric_frame.MetricFrameTracker`);
4. a ``slam.frame`` event carries the pose and points mapped into the world
   frame through that Sim(3) (wheel odometry, not ground truth).

What the session offers a planner is :meth:`SlamSession.perception`: the map
points tracked now and the camera pose, in metres, in the odometry frame.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from splam_filter.core.errors import InvalidInputError
from splam_filter.core.events import EventHub, Kinds, emit
from splam_filter.core.protocols import SlamBackend, SlamOutput
from splam_filter.core.types import CameraModel, PerceptionState, TrackingState
from splam_filter.slam.failure import FailureConfig, FailureMonitor, FailureVerdict
from splam_filter.slam.metric_frame import MetricFrameEstimate, MetricFrameTracker, perception_from_slam

TRACKED = (TrackingState.OK, TrackingState.RELOCALIZED)


class SlamSession:
    """Feed it frames (objects with ``image``, ``timestamp_s``, ``index``, ``world_from_camera`` (4x4 ground
    truth) and ``odometry`` (Pose2D), e.g. :class:`~splam_filter.sim.robot.Frame`) with :meth:`feed`.

    ``camera``: the camera model the perception states carry (default: none, then :meth:`perception`
    needs one passed).  ``metric_window``: pairs the metric frame is fitted over (None: all of the current
    map).  ``hub`` / ``backend_name``: where ``slam.frame`` events go and the backend's name in them.
    The session does not own the backend: close it yourself.
    """

    def __init__(self, backend: SlamBackend, base_from_camera, camera: CameraModel | None = None, *,
                 failure: FailureConfig | None = None, metric_window: int | None = 600,
                 hub: EventHub | None = None, backend_name: str = "slam") -> None:
        if not hasattr(backend, "track"):
            raise InvalidInputError(f"SlamSession needs a SlamBackend (with track()), got {type(backend).__name__}")
        self.backend = backend
        self.camera = camera
        self.monitor = FailureMonitor(failure)
        self.tracker = MetricFrameTracker(base_from_camera, window=metric_window)
        self.hub = hub
        self.backend_name = backend_name
        self.last: SlamOutput | None = None
        self.initialized = False  # tracked at least once
        self.n_frames = 0
        self.backend_time_s = 0.0  # wall time spent inside backend.track

    def feed(self, frame: Any) -> FailureVerdict:
        """Track one frame, judge it and update the metric frame; returns the judgement of this frame
        (the SLAM output is :attr:`last`)."""
        t0 = time.perf_counter()
        out = self.backend.track(frame.image, frame.timestamp_s)
        self.backend_time_s += time.perf_counter() - t0
        verdict = self.monitor.update(out, frame.world_from_camera)  # ground truth: the judgement only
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
        return verdict

    @property
    def tracking(self) -> bool:
        """The last frame was tracked (OK or RELOCALIZED)."""
        return self.last is not None and self.last.tracking in TRACKED

    @property
    def metric(self) -> MetricFrameEstimate | None:
        """The current SLAM-to-odometry Sim(3) and its residual (None before the first fit)."""
        return self.tracker.estimate

    @property
    def first_failure(self) -> FailureVerdict | None:
        return self.monitor.first_failure

    def perception(self, camera: CameraModel | None = None) -> PerceptionState | None:
        """The map points tracked in the last frame and its camera pose in the odometry frame; None when the
        last frame was not tracked or the metric frame has no estimate yet."""
        cam = camera or self.camera
        if cam is None:
            raise InvalidInputError("SlamSession.perception needs a CameraModel (pass it here or to the session)")
        if not self.tracking or self.metric is None:
            return None
        return perception_from_slam(self.last, self.metric, cam)  # type: ignore[arg-type]


__all__ = ["SlamSession", "TRACKED"]
