"""The small protocols everything plugs into.

* :class:`TrajectoryGenerator`: one method, ``plan``.  Planners, time
  parametrisers and the :class:`~splam_filter.core.filter.SlamSafetyFilter`
  all implement it, so they stack.
* :class:`StepScorer`: judges candidate steps (Q table, SVM, N3D, NBV), given as one
  :class:`~splam_filter.core.steps.StepBatch`.
* :class:`SlamBackend`: a monocular SLAM system fed frame by frame.
* :class:`PerceptionSource`: where perception comes from in a closed loop (fed
  :class:`SensorFrame` objects, which carry no ground truth); the SLAM session
  is one, a user's metric VIO, stereo rig or real robot can be another.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from splam_filter.core.types import (
    Direction,
    PerceptionState,
    Plan,
    PlanningRequest,
    Pose2D,
    TrackingState,
    Trajectory,
)

if TYPE_CHECKING:  # the scorer input lives with the step measurement (it imports Step from here)
    from splam_filter.core.steps import StepBatch


@runtime_checkable
class TrajectoryGenerator(Protocol):
    """Turns a :class:`PlanningRequest` into a :class:`Plan`.

    Must raise a :class:`~splam_filter.core.errors.PlanningError` subclass on
    failure (never return None).  ``repr()`` names the generator (and, for
    wrappers, the stack: ``<SlamSafetyFilter<Ruckig<Bernstein>>>``).
    """

    def plan(self, request: PlanningRequest) -> Plan: ...


@dataclass(frozen=True, eq=False)
class Step:
    """One candidate motion the robot may execute next (about 1 m), as a per-step scorer sees it.

    ``trajectory``: the world-frame motion (None for steps read from a log, which carry none).
    Features are the paper's state-action parametrisation: ``direction`` (eta),
    ``heading_change_rad`` (|delta theta|, per the filter's heading mode) and
    ``n3d`` (map points of the current frame predicted visible from the end pose).
    Iterating a :class:`~splam_filter.core.steps.StepBatch` yields these.
    """

    trajectory: Trajectory
    direction: Direction
    heading_change_rad: float
    n3d: int


@runtime_checkable
class StepScorer(Protocol):
    """Scores candidate steps; higher is safer.  Returns (len(steps),) floats, never NaN.

    ``steps`` is always a :class:`~splam_filter.core.steps.StepBatch`: feature arrays
    (``direction``, ``heading_change_rad``, ``n3d``, ``length_m``, ``end_poses``, ...), the
    ``n3d_config`` they were predicted with, ``trajectory(i)`` built on first access, and
    iteration over :class:`Step` objects.  So a scorer is either vectorised::

        def score(self, steps, perception):
            return steps.n3d - 10.0 * np.degrees(steps.heading_change_rad)

    or written per step::

        def score(self, steps, perception):
            return np.array([my_rule(s.trajectory, s.n3d) for s in steps])

    ``perception``: the current :class:`~splam_filter.core.types.PerceptionState` (None when the
    caller has none, e.g. scoring logged steps).  The filter compares scores to its threshold.
    """

    def score(self, steps: StepBatch, perception: PerceptionState | None) -> np.ndarray: ...


@dataclass(frozen=True, eq=False)
class SlamOutput:
    """What a SLAM backend reports after a frame.

    ``slam_from_camera``: 4x4 camera pose in the SLAM frame (None unless
    tracking is OK/RELOCALIZED).  ``points_slam``: (N, 3) map points tracked
    in this frame, SLAM frame.  ``timestamp_s``: the frame's time.
    ``point_ids``: (N,) int ids of those map points, stable within a map, when
    the backend exposes them (own SLAM does; ORB-SLAM3's bindings do not: None).
    Used to measure the overlap a step actually achieved.
    ``map_corrected``: the backend corrected its map at this frame (ORB-SLAM3: a loop closure, map merge or
    global bundle adjustment, its ``map_changed``): the pose may jump within the same ``map_id``, and poses
    before and after are not comparable by motion.
    """

    timestamp_s: float
    tracking: TrackingState
    slam_from_camera: np.ndarray | None
    points_slam: np.ndarray
    n_keyframes: int = 0
    map_id: int = 0
    point_ids: np.ndarray | None = None
    map_corrected: bool = False


@runtime_checkable
class SlamBackend(Protocol):
    """A monocular SLAM system.  ``track`` takes an RGB (H, W, 3) uint8 image."""

    def track(self, image_rgb: np.ndarray, timestamp_s: float) -> SlamOutput: ...

    def reset(self) -> None: ...

    def close(self) -> None: ...


@dataclass(frozen=True, eq=False)
class SensorFrame:
    """What the robot's sensors deliver with one camera frame -- and nothing else (no ground truth).

    ``index``: frame number (0-based, on the robot's clock).  ``timestamp_s``: the robot's clock.
    ``image``: (H, W, 3) uint8 RGB.  ``odometry``: the wheel-odometry pose of the base (odometry frame).
    """

    index: int
    timestamp_s: float
    image: np.ndarray
    odometry: Pose2D


@runtime_checkable
class PerceptionSource(Protocol):
    """Where a closed loop's perception comes from (deployment: sensors only, never ground truth).

    :meth:`feed` is called with every :class:`SensorFrame` the robot produces, in order.
    :meth:`perception` is what the planner and the filter get: the points and camera pose in the
    odometry (metric world) frame, or None when the source cannot say (not tracking, no metric frame it
    trusts).  A source whose pose is not trusted should not serve points mapped through that pose either:
    the SLAM session answers None from both exactly together.
    :attr:`tracking_state` is the state after the last frame.  :meth:`pose_estimate` is the source's
    estimate of the robot BASE pose in the odometry frame, or None when it has none it trusts (a
    navigator localising from the source then falls back to wheel odometry).

    Judging the source against ground truth is a separate object (the loop composes both).
    Two optional methods the navigator uses when a source has them (``SlamSession`` does; the fusions pass them
    through): ``unusable_reason() -> str | None``, why :meth:`perception` is None, for reports; and
    ``anchored_perception(believed_base_pose) -> PerceptionState | None``, the tracked points placed at a pose the
    caller believes (``NavigatorConfig.anchored_perception``).
    """

    def feed(self, frame: SensorFrame) -> None: ...

    def perception(self) -> PerceptionState | None: ...

    @property
    def tracking_state(self) -> TrackingState: ...

    def pose_estimate(self) -> Pose2D | None: ...
