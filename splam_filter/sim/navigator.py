"""The closed loop: a (filtered or bare) trajectory generator driving the simulated robot.

Each cycle: build the perception state from SLAM (its points and pose mapped
into the odometry frame by the SLAM-to-odometry Sim(3), see
:mod:`splam_filter.slam.metric_frame`), plan from the robot's believed pose,
execute the first ``execute_m`` of the plan (or the whole recovery arc when
the filter spliced one in), feeding every camera frame to SLAM and the one
failure judgement, then replan.  The run ends when the goal is reached, SLAM
fails, the robot collides, planning fails or the time limit passes.

Localisation (``NavigatorConfig.localization``):

* ``"odometry"``: the believed pose is wheel odometry (the paper's "+Odom"
  stacks fuse it; here it is used alone, so SLAM failure does not blind the
  robot -- the run still ends on SLAM failure unless ``stop_on_slam_failure``
  is off).
* ``"slam"``: the believed pose is SLAM's camera pose mapped through the
  metric frame, falling back to odometry until that frame is trustworthy.

The planned trajectory is expressed in the believed frame; the robot executes
it relative to where it really is (a path-following controller with
perfect tracking), so localisation error shows up as real position error.
Ground truth is used only by the failure judgement and the final scoring.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from splam_filter.core.errors import ConfigError, PlanningError
from splam_filter.core.events import EventHub, Kinds, emit
from splam_filter.core.protocols import SlamBackend, TrajectoryGenerator
from splam_filter.core.types import (
    Goal,
    OccupancyGrid,
    PlanningRequest,
    PlanStatus,
    Pose2D,
    Trajectory,
    wrap_angle,
)
from splam_filter.sim.robot import DiffDriveRobot, DriveStatus, init_manoeuvre
from splam_filter.slam.failure import FailureConfig, FailureVerdict
from splam_filter.slam.session import SlamSession


class NavOutcome(Enum):
    REACHED = "reached"
    SLAM_FAILED = "slam_failed"
    SLAM_NOT_INITIALIZED = "slam_not_initialized"
    COLLISION = "collision"
    PLANNING_FAILED = "planning_failed"
    TIME_LIMIT = "time_limit"


@dataclass(frozen=True)
class NavigatorConfig:
    """``execute_m``: how much of each plan runs before replanning (1.0 m, the paper's step).
    ``max_time_s`` / ``max_cycles``: limits.  ``init_attempts``: initialisation manoeuvres tried.
    ``localization``: "odometry" or "slam" (module docstring).  ``stop_on_slam_failure``:
    end the run at the first failure verdict (True: the paper counts a run with a SLAM failure as failed).
    ``plan_time_budget_s``: passed to each request."""

    execute_m: float = 1.0
    max_time_s: float = 300.0
    max_cycles: int = 200
    init_attempts: int = 3
    init_distance_m: float = 0.4
    localization: str = "odometry"
    stop_on_slam_failure: bool = True
    plan_time_budget_s: float = 2.0
    failure: FailureConfig = field(default_factory=FailureConfig)

    def __post_init__(self) -> None:
        if not (self.execute_m > 0 and self.max_time_s > 0 and self.max_cycles >= 1 and self.init_attempts >= 1):
            raise ConfigError("NavigatorConfig: execute_m and max_time_s must be > 0, max_cycles and init_attempts >= 1")
        if self.localization not in ("odometry", "slam"):
            raise ConfigError(f"NavigatorConfig.localization must be 'odometry' or 'slam', got {self.localization!r}")


@dataclass(frozen=True, eq=False)
class NavResult:
    """The outcome of one run.  ``decisions``: every filter decision of every cycle, in order."""

    outcome: NavOutcome
    message: str
    cycles: int
    sim_time_s: float
    wall_time_s: float
    distance_m: float
    final_pose: Pose2D
    final_error_to_goal_m: float
    n_vetoes: int
    decisions: tuple[Any, ...]
    failure: FailureVerdict | None
    executed_xy: np.ndarray
    plan_status: PlanStatus | None = None

    @property
    def success(self) -> bool:
        return self.outcome is NavOutcome.REACHED


def _relative_transform(true: Pose2D, belief: Pose2D):
    """Maps belief-frame poses to true-frame poses so that ``belief`` lands on ``true``."""
    dyaw = float(wrap_angle(true.yaw - belief.yaw))
    c, s = math.cos(dyaw), math.sin(dyaw)

    def apply(poses: np.ndarray) -> np.ndarray:
        d = poses[:, :2] - (belief.x, belief.y)
        xy = np.column_stack([c * d[:, 0] - s * d[:, 1] + true.x, s * d[:, 0] + c * d[:, 1] + true.y])
        return np.column_stack([xy, wrap_angle(poses[:, 2] + dyaw)])

    return apply


class Navigator:
    """Runs ``generator`` in ``robot``'s world with ``slam`` until the task ends.

    ``grid``: what the planner knows of the map in advance (None: nothing).
    ``range_sensor`` + ``costmap``: the navigation-stack setting: before every
    plan the robot scans with its planar range sensor and the scan is
    integrated into the online costmap at the believed pose; the planner gets
    that costmap (unknown space free), never the map.  ``hub``: receives
    ``plan.trajectory`` and ``filter.decision`` events (and the robot's and
    SLAM's if they share it).
    """

    def __init__(self, robot: DiffDriveRobot, generator: TrajectoryGenerator, slam: SlamBackend,
                 config: NavigatorConfig | None = None, *, grid: OccupancyGrid | None = None,
                 range_sensor=None, costmap=None,
                 hub: EventHub | None = None, backend_name: str = "slam") -> None:
        if not isinstance(generator, TrajectoryGenerator):
            raise TypeError(f"Navigator needs a TrajectoryGenerator, got {type(generator).__name__}")
        if (range_sensor is None) != (costmap is None):
            raise ConfigError("Navigator: pass both range_sensor and costmap (online costmap) or neither")
        if grid is not None and costmap is not None:
            raise ConfigError("Navigator: a known grid and an online costmap exclude each other; choose one")
        self.range_sensor = range_sensor
        self.costmap = costmap
        self.robot = robot
        self.generator = generator
        self.slam = slam
        self.config = config or NavigatorConfig()
        self.grid = grid
        self.hub = hub
        self.backend_name = backend_name

    def run(self, start: Pose2D, goal: Goal, rng: np.random.Generator) -> NavResult:
        cfg = self.config
        t_wall = time.perf_counter()
        robot = self.robot
        robot.reset(start)
        if self.costmap is not None:
            self.costmap.reset()
        st = _State(SlamSession(self.slam, robot.world.camera.base_from_camera(), robot.world.camera_model(),
                                failure=cfg.failure, metric_window=600, hub=self.hub, backend_name=self.backend_name))
        xy = [(start.x, start.y)]

        def feed(traj: Trajectory) -> tuple[DriveStatus, str]:
            drive = robot.drive(traj, rng)
            for fr in drive:
                verdict = st.session.feed(fr)
                xy.append((fr.world_from_base.x, fr.world_from_base.y))
                if verdict.failed and st.failure is None:
                    st.failure = verdict
                    if cfg.stop_on_slam_failure:
                        drive.stop()
                        return DriveStatus.STOPPED, f"SLAM failure: {verdict.reason.name} at t={verdict.timestamp_s:.2f}s"
            res = drive.result
            return res.status, res.message

        def finish(outcome: NavOutcome, msg: str, status: PlanStatus | None = None) -> NavResult:
            pose = robot.pose
            pts = np.asarray(xy)
            dist = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()) if len(pts) > 1 else 0.0
            emit(self.hub, Kinds.TEXT, robot.clock_s, text=f"navigation: {outcome.value}: {msg}",
                 level="info" if outcome is NavOutcome.REACHED else "warn")
            return NavResult(outcome, msg, st.cycles, robot.clock_s, time.perf_counter() - t_wall, dist, pose,
                             math.hypot(pose.x - goal.x, pose.y - goal.y), st.vetoes, tuple(st.decisions),
                             st.failure, pts, status)

        # ---- monocular initialisation: a short translation, retried
        for _ in range(cfg.init_attempts):
            status, msg = feed(init_manoeuvre(robot.pose, cfg.init_distance_m))
            if status is DriveStatus.COLLISION:
                return finish(NavOutcome.COLLISION, msg)
            if st.session.initialized:
                break
        if not st.session.initialized:
            return finish(NavOutcome.SLAM_NOT_INITIALIZED, f"SLAM did not initialise in {cfg.init_attempts} manoeuvres")
        st.failure = None  # failures before initialisation are not failures of navigation

        while True:
            belief = st.belief(robot.odometry, robot.world.camera.base_from_camera(), cfg.localization)
            if goal.reached_by(belief):
                return finish(NavOutcome.REACHED, f"goal reached after {st.cycles} cycles")
            if robot.clock_s >= cfg.max_time_s or st.cycles >= cfg.max_cycles:
                return finish(NavOutcome.TIME_LIMIT, f"limit reached ({robot.clock_s:.0f} s, {st.cycles} cycles)")
            world_grid = self.grid
            if self.costmap is not None:
                scan = self.range_sensor.scan(robot.pose, rng)
                self.costmap.integrate(belief, scan.angles_rad, scan.ranges_m)
                world_grid = self.costmap.grid()
            req = PlanningRequest(start=belief, goal=goal, world=world_grid, perception=st.session.perception(),
                                  seed=int(rng.integers(2**31)), time_budget_s=cfg.plan_time_budget_s)
            try:
                plan = self.generator.plan(req)
            except PlanningError as e:
                return finish(NavOutcome.PLANNING_FAILED, str(e), e.status)
            st.cycles += 1
            new = [d for d in plan.interventions if d.vetoed]
            st.vetoes += len(new)
            st.decisions.extend(plan.interventions)
            emit(self.hub, Kinds.PLAN, robot.clock_s, generator=plan.generator, trajectory=plan.trajectory)
            # the committed prefix (a filter's recovery arc, carried through every wrapper) or the first execute_m
            step = plan.prefix_to_execute(cfg.execute_m)
            to_true = _relative_transform(robot.pose, belief)
            step_true = Trajectory(step.t_s, to_true(step.poses), step.direction)
            status, msg = feed(step_true)
            if status is DriveStatus.COLLISION:
                return finish(NavOutcome.COLLISION, msg)
            if status is DriveStatus.LIMIT_VIOLATION:
                return finish(NavOutcome.PLANNING_FAILED, f"the plan violates the robot's limits: {msg}",
                              PlanStatus.INNER_FAILED)
            if st.failure is not None and cfg.stop_on_slam_failure:
                return finish(NavOutcome.SLAM_FAILED, msg if status is DriveStatus.STOPPED else
                              f"SLAM failure: {st.failure.reason.name}")


class _State:
    """What the navigator remembers: the SLAM session (last output, failure judgement, metric frame) and counts."""

    def __init__(self, session: SlamSession) -> None:
        self.session = session
        self.failure: FailureVerdict | None = None
        self.cycles = 0
        self.vetoes = 0
        self.decisions: list[Any] = []

    def belief(self, odom: Pose2D, base_from_camera: np.ndarray, mode: str) -> Pose2D:
        s = self.session
        if mode == "odometry" or s.metric is None or not s.metric.trustworthy or not s.tracking:
            return odom
        T = s.metric.world_from_slam.transform_pose(s.last.slam_from_camera) @ np.linalg.inv(base_from_camera)
        return Pose2D(float(T[0, 3]), float(T[1, 3]), math.atan2(T[1, 0], T[0, 0]))
