"""Run a SLAM backend along a driven trajectory and score it.

This is where ground truth meets SLAM: the frames' ground-truth camera poses
go only into the :class:`~splam_filter.slam.failure.FailureMonitor` and the
ATE; the world-frame poses emitted for logging come from the wheel-odometry
metric frame (:mod:`splam_filter.slam.metric_frame`), as the filter would see them.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Iterable

import numpy as np

from splam_filter.core.alignment import ate_rmse
from splam_filter.core.events import EventHub, Kinds, emit
from splam_filter.core.protocols import SlamBackend
from splam_filter.core.types import TrackingState
from splam_filter.slam.failure import FailureConfig, FailureMonitor, FailureVerdict
from splam_filter.slam.metric_frame import MetricFrameTracker

_TRACKED = (TrackingState.OK, TrackingState.RELOCALIZED)


@dataclass(frozen=True)
class DriveEvaluation:
    """Scores of one backend on one drive.

    ``tracked_fraction``: frames with a pose / frames from the first pose on.
    ``ate_*``: Sim(3)-aligned ATE of camera centres over the tracked frames of
    the first map.  ``first_failure_*``: the failure judgement's first
    verdict (``None``: it never failed).  ``track_fps``: frames per second of
    the backend's ``track`` calls alone; ``wall_fps``: of the whole loop
    (render, drive, SLAM).
    """

    backend: str
    drive: str
    n_frames: int
    init_frame: int | None
    n_after_init: int
    n_tracked_after_init: int
    tracked_fraction: float
    ate_rmse_m: float
    path_length_m: float
    ate_percent_of_path: float
    track_fps: float
    wall_fps: float
    sim_time_s: float
    wall_time_s: float
    n_lost_frames: int
    n_maps: int
    first_failure_reason: str | None
    first_failure_time_s: float | None
    metric_frame_residual_m: float | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def realtime_factor(self) -> float:
        return self.sim_time_s / self.wall_time_s if self.wall_time_s > 0 else math.inf

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["realtime_factor"] = self.realtime_factor
        return d


def evaluate_frames(
    frames: Iterable[Any],
    backend: SlamBackend,
    *,
    backend_name: str,
    drive_name: str,
    base_from_camera: np.ndarray,
    failure: FailureConfig | None = None,
    hub: EventHub | None = None,
) -> DriveEvaluation:
    """Feed ``frames`` (objects with ``image``, ``timestamp_s``, ``index``,
    ``world_from_camera`` (4x4 ground truth) and ``odometry`` (Pose2D), e.g. :class:`~splam_filter.sim.robot.Frame`) to ``backend`` and score it.
    """
    monitor = FailureMonitor(failure or FailureConfig())
    first_fail: FailureVerdict | None = None
    t_track = 0.0
    t0_wall = time.perf_counter()
    n = 0
    init_frame = None
    n_after = n_tracked = n_lost = 0
    map_ids: list[int] = []
    est_c, gt_c = [], []  # first map only
    metric = MetricFrameTracker(base_from_camera)  # wheel odometry, not ground truth: what the filter would see
    t_first = t_last = 0.0
    for fr in frames:
        if n == 0:
            t_first = float(fr.timestamp_s)
        t_last = float(fr.timestamp_s)
        a = time.perf_counter()
        out = backend.track(fr.image, fr.timestamp_s)
        t_track += time.perf_counter() - a
        n += 1
        verdict = monitor.update(out, fr.world_from_camera)
        if verdict.failed and first_fail is None:
            first_fail = verdict
        tracked = out.tracking in _TRACKED
        if init_frame is None and tracked:
            init_frame = n - 1
        if init_frame is not None:
            n_after += 1
            n_tracked += int(tracked)
            n_lost += int(out.tracking is TrackingState.LOST)
        if tracked and out.map_id not in map_ids:
            map_ids.append(out.map_id)
        first_map = tracked and map_ids and out.map_id == map_ids[0]
        if first_map:
            est_c.append(np.asarray(out.slam_from_camera)[:3, 3].copy())
            gt_c.append(np.asarray(fr.world_from_camera)[:3, 3].copy())
            metric.observe(out, fr.odometry)
        if hub is not None:
            T = pts = None
            if first_map and metric.estimate is not None:
                world_from_slam = metric.estimate.world_from_slam
                T = world_from_slam.transform_pose(out.slam_from_camera)
                pts = world_from_slam.apply(out.points_slam) if len(out.points_slam) else np.zeros((0, 3))
            emit(hub, Kinds.SLAM_FRAME, fr.timestamp_s, backend=backend_name, frame_index=fr.index,
                 tracking=out.tracking, world_from_camera=T, points_world=pts)
    wall = time.perf_counter() - t0_wall
    if len(est_c) >= 3:
        ate = ate_rmse(np.asarray(est_c), np.asarray(gt_c), align="sim3").rmse_m
        g = np.asarray(gt_c)
        path = float(np.linalg.norm(np.diff(g, axis=0), axis=1).sum())
    else:
        ate, path = math.nan, 0.0
    return DriveEvaluation(
        backend=backend_name,
        drive=drive_name,
        n_frames=n,
        init_frame=init_frame,
        n_after_init=n_after,
        n_tracked_after_init=n_tracked,
        tracked_fraction=(n_tracked / n_after) if n_after else 0.0,
        ate_rmse_m=float(ate),
        path_length_m=path,
        ate_percent_of_path=(100.0 * ate / path) if path > 0 else math.nan,
        track_fps=(n / t_track) if t_track > 0 else math.inf,
        wall_fps=(n / wall) if wall > 0 else math.inf,
        sim_time_s=t_last - t_first,
        wall_time_s=wall,
        n_lost_frames=n_lost,
        n_maps=len(map_ids),
        first_failure_reason=None if first_fail is None else first_fail.reason.name,
        first_failure_time_s=None if first_fail is None else float(first_fail.timestamp_s),
        metric_frame_residual_m=None if metric.estimate is None else metric.estimate.rms_residual_m,
    )
