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
from splam_filter.core.events import EventHub
from splam_filter.core.protocols import SlamBackend
from splam_filter.core.types import TrackingState
from splam_filter.slam.failure import FailureConfig, FailureVerdict
from splam_filter.slam.session import SlamJudge, SlamSession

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
    session = SlamSession(backend, base_from_camera, metric_window=None, hub=hub,
                          backend_name=backend_name)  # metric frame from wheel odometry: what the filter would see
    judge = SlamJudge(session, failure)  # ground truth: the judgement (and the ATE below) only
    first_fail: FailureVerdict | None = None
    first_map_metric = None  # the metric frame's last estimate on the first map (its residual is reported)
    t0_wall = time.perf_counter()
    n = 0
    init_frame = None
    n_after = n_tracked = n_lost = 0
    map_ids: list[int] = []
    est_c, gt_c = [], []  # first map only
    t_first = t_last = 0.0
    for fr in frames:
        if n == 0:
            t_first = float(fr.timestamp_s)
        t_last = float(fr.timestamp_s)
        out = session.feed(fr)  # tracks, keeps the metric frame, emits slam.frame
        verdict = judge.judge(fr)
        n += 1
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
        if tracked and map_ids and out.map_id == map_ids[0]:
            est_c.append(np.asarray(out.slam_from_camera)[:3, 3].copy())
            gt_c.append(np.asarray(fr.world_from_camera)[:3, 3].copy())
            first_map_metric = session.metric
    wall = time.perf_counter() - t0_wall
    t_track = session.backend_time_s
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
        metric_frame_residual_m=None if first_map_metric is None else first_map_metric.rms_residual_m,
    )
