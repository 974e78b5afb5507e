"""The closed-loop step: drive a trajectory frame by frame, feed perception, judge, stop on failure.

:func:`execute` is the one body of "the robot drives this; every camera frame goes to the
perception source (sensor data only) and then to the judge (with ground truth); the first
failure verdict stops the drive".  The trajectory may be expressed in the robot's believed
frame (``planned_from``: the believed pose it starts at): the robot then executes the same
relative motion from where it truly is (a path-following controller with perfect tracking, so
localisation error shows up as real position error).

:func:`initialise` runs the monocular initialisation manoeuvre (a short translation forward
and back, :func:`~splam_filter.sim.robot.init_manoeuvre`) until the source is initialised,
retried, with one perception for all attempts (the navigator) or a fresh one per attempt
from a factory (the training environment: a fresh backend each time).

Randomness (the odometry noise of the drive) comes from the ``rng`` passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Callable

import numpy as np

from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.core.types import Pose2D, TrackingState, Trajectory, wrap_angle
from splam_filter.loop.perception import Perception
from splam_filter.sim.robot import DiffDriveRobot, DriveResult, DriveStatus, init_manoeuvre
from splam_filter.slam.failure import FailureVerdict

_TRACKED = (TrackingState.OK, TrackingState.RELOCALIZED)


class StepStatus(Enum):
    """How an executed step ended."""

    COMPLETED = "completed"  # driven to its end (a failure verdict may have been recorded if not stopping on it)
    FAILED = "failed"  # the judge said perception failed and the drive stopped at that frame
    COLLISION = "collision"  # the robot touched an obstacle and stopped at its last free pose
    LIMIT_VIOLATION = "limit_violation"  # the trajectory breaks the robot's limits: not executed at all


@dataclass(frozen=True, eq=False)
class StepOutcome:
    """The outcome of one executed step.

    ``frames``: camera frames fed.  ``failure``: the step's first failed verdict (None: none), also when the
    drive went on; ``verdict``: the last frame's verdict (None without a judge or without frames).
    ``message``: why it ended (the failure, collision or limit, else ``"completed"``).  ``drive``: the
    robot's :class:`~splam_filter.sim.robot.DriveResult`.  ``true_xy``: (frames, 2) true base positions at
    the frames.  ``tracked``: the source reported OK/RELOCALIZED on at least one frame of the step.
    """

    status: StepStatus
    frames: int
    failure: FailureVerdict | None
    verdict: FailureVerdict | None
    message: str
    drive: DriveResult
    true_xy: np.ndarray
    tracked: bool

    @property
    def failed(self) -> bool:
        return self.failure is not None

    @property
    def collision(self) -> str | None:
        """The collision message (obstacle, time, where the robot stopped), None without a collision."""
        return self.drive.message if self.status is StepStatus.COLLISION else None


def relative_motion(trajectory: Trajectory, planned_from: Pose2D, true_pose: Pose2D) -> Trajectory:
    """``trajectory`` (planned in a believed frame, starting at ``planned_from``) moved rigidly so that
    ``planned_from`` lands on ``true_pose``: the same relative motion, executed from where the robot truly is."""
    dyaw = float(wrap_angle(true_pose.yaw - planned_from.yaw))
    c, s = math.cos(dyaw), math.sin(dyaw)
    p = trajectory.poses
    d = p[:, :2] - (planned_from.x, planned_from.y)
    xy = np.column_stack([c * d[:, 0] - s * d[:, 1] + true_pose.x, s * d[:, 0] + c * d[:, 1] + true_pose.y])
    return Trajectory(trajectory.t_s, np.column_stack([xy, wrap_angle(p[:, 2] + dyaw)]), trajectory.direction)


def execute(robot: DiffDriveRobot, trajectory: Trajectory, rng: np.random.Generator, perception: Perception, *,
            planned_from: Pose2D | None = None, stop_on_failure: bool = True) -> StepOutcome:
    """Drive ``trajectory`` with ``robot``, feeding every frame to ``perception`` (source, then judge).

    ``planned_from``: the (believed) pose the trajectory was planned from; the robot executes the motion
    relative to its true pose (:func:`relative_motion`).  None: the trajectory already starts at the robot's
    true pose.  ``stop_on_failure``: stop the drive at the first failed verdict (status FAILED); otherwise
    drive on and only record it.  The judge's ``begin_step()`` (if it has one) is called first.
    """
    if not isinstance(perception, Perception):
        raise InvalidInputError(f"execute needs a Perception (source + judge), got {type(perception).__name__}")
    if planned_from is not None:
        trajectory = relative_motion(trajectory, planned_from, robot.pose)
    source, judge = perception.source, perception.judge
    if judge is not None and hasattr(judge, "begin_step"):  # optional in the Judge protocol (a user's judge may lack it)
        judge.begin_step()
    drive = robot.drive(trajectory, rng)
    xy: list[tuple[float, float]] = []
    failure: FailureVerdict | None = None
    verdict: FailureVerdict | None = None
    tracked = False
    stopped = False
    for fr in drive:
        source.feed(fr.sensors())  # sensor data only: no ground truth into perception
        tracked = tracked or source.tracking_state in _TRACKED
        xy.append((fr.world_from_base.x, fr.world_from_base.y))
        if judge is None:
            continue
        verdict = judge.judge(fr)
        if verdict.failed and failure is None:
            failure = verdict
            if stop_on_failure:
                drive.stop()
                stopped = True
                break
    res = drive.result
    if stopped:
        status = StepStatus.FAILED
        message = f"SLAM failure: {failure.reason.name} at t={failure.timestamp_s:.2f}s"  # type: ignore[union-attr]
    else:
        status = {DriveStatus.COMPLETED: StepStatus.COMPLETED, DriveStatus.COLLISION: StepStatus.COLLISION,
                  DriveStatus.LIMIT_VIOLATION: StepStatus.LIMIT_VIOLATION}[res.status]
        message = res.message
    true_xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    return StepOutcome(status, len(xy), failure, verdict, message, res, true_xy, tracked)


class InitRule(Enum):
    """When the initialisation manoeuvres have done their job.

    * ``TRACKED_ONCE``: the source reported a tracked frame in some manoeuvre so far (one perception for all
      attempts; the navigator's rule: later failures are the navigation's to judge).
    * ``READY``: a manoeuvre completed without a failure verdict and the source offers a perception state
      at its end (the training environment's rule: the first observation needs one).
    """

    TRACKED_ONCE = "tracked_once"
    READY = "ready"


class InitStatus(Enum):
    INITIALIZED = "initialized"
    NOT_INITIALIZED = "not_initialized"  # every attempt ran, none met the rule
    COLLISION = "collision"  # a manoeuvre hit an obstacle (the robot stopped there)


@dataclass(frozen=True, eq=False)
class InitOutcome:
    """``attempts``: manoeuvres run; ``perception``: the one of the last attempt (the initialised one when
    ``status`` is INITIALIZED); ``steps``: every manoeuvre's :class:`StepOutcome`, in order."""

    status: InitStatus
    attempts: int
    perception: Perception | None
    steps: tuple[StepOutcome, ...]
    message: str

    @property
    def initialized(self) -> bool:
        return self.status is InitStatus.INITIALIZED


def initialise(robot: DiffDriveRobot, rng: np.random.Generator, perception: Perception | Callable[[], Perception], *,
               attempts: int = 3, distance_m: float = 0.4, rule: InitRule = InitRule.TRACKED_ONCE,
               start: Pose2D | None = None, stop_on_failure: bool = True) -> InitOutcome:
    """Run up to ``attempts`` initialisation manoeuvres of ``distance_m`` until ``rule`` holds.

    ``perception``: one :class:`Perception` for every attempt, or a factory called before each attempt for a
    fresh one (nothing here closes what a factory opened: the factory owns that).  ``start``: reset the robot
    there before every attempt (None: each manoeuvre starts where the robot is).  A collision ends the
    initialisation at once (status COLLISION).  ``stop_on_failure``: as in :func:`execute`.
    """
    if isinstance(attempts, bool) or not isinstance(attempts, int) or attempts < 1:
        raise ConfigError(f"initialise: attempts must be an integer >= 1, got {attempts!r}")
    if not isinstance(rule, InitRule):
        raise ConfigError(f"initialise: rule must be an InitRule, got {rule!r}")
    factory = None if isinstance(perception, Perception) else perception
    if factory is not None and not callable(factory):
        raise InvalidInputError(f"initialise needs a Perception or a factory of them, got {type(perception).__name__}")
    current = perception if factory is None else None
    steps: list[StepOutcome] = []
    tracked = False
    for k in range(attempts):
        if start is not None:
            robot.reset(start)
        if factory is not None:
            current = factory()
            if not isinstance(current, Perception):
                raise InvalidInputError(f"the perception factory returned {type(current).__name__}, not a Perception")
            tracked = False  # a fresh source starts from nothing
        out = execute(robot, init_manoeuvre(robot.pose, distance_m), rng, current, stop_on_failure=stop_on_failure)  # type: ignore[arg-type]
        steps.append(out)
        if out.status is StepStatus.COLLISION:
            return InitOutcome(InitStatus.COLLISION, k + 1, current, tuple(steps), out.message)
        tracked = tracked or out.tracked
        if rule is InitRule.TRACKED_ONCE:
            ok = tracked
        else:
            ok = (out.status is StepStatus.COMPLETED and out.failure is None
                  and current.source.perception() is not None)  # type: ignore[union-attr]
        if ok:
            return InitOutcome(InitStatus.INITIALIZED, k + 1, current, tuple(steps), "initialised")
    return InitOutcome(InitStatus.NOT_INITIALIZED, attempts, current, tuple(steps),
                       f"SLAM did not initialise in {attempts} manoeuvres")


__all__ = ["InitOutcome", "InitRule", "InitStatus", "StepOutcome", "StepStatus", "execute", "initialise",
           "relative_motion"]
