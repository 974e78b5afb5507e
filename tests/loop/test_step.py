"""The closed-loop step (splam_filter.loop) on a tiny MuJoCo world with a scripted fake source and fake judge."""

import math

import numpy as np
import pytest

from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.core.protocols import PerceptionSource, SensorFrame
from splam_filter.core.types import PerceptionState, Pose2D, TrackingState, Trajectory
from splam_filter.loop import (
    InitRule,
    InitStatus,
    Perception,
    StepStatus,
    execute,
    initialise,
    relative_motion,
)
from splam_filter.sim.maps import load_map
from splam_filter.sim.robot import DiffDriveRobot, RobotConfig, straight
from splam_filter.sim.world import CameraConfig, World
from splam_filter.slam.failure import FailureReason, FailureVerdict

START = Pose2D(3.5, 1.2, math.radians(80))  # free straight line up the middle of the training room


@pytest.fixture(scope="module")
def world():
    with World.from_spec(load_map("training"), camera=CameraConfig(width_px=32, height_px=24)) as w:
        yield w


class FakeScriptedSource:
    """A perception source that is NOT_INITIALIZED for ``init_after`` frames, then OK; records what it was fed."""

    def __init__(self, camera, init_after=3):
        self.camera, self.init_after = camera, init_after
        self.fed: list = []

    def feed(self, frame):
        self.fed.append(frame)

    @property
    def tracking_state(self):
        return TrackingState.OK if len(self.fed) > self.init_after else TrackingState.NOT_INITIALIZED

    def perception(self):
        if self.tracking_state is not TrackingState.OK:
            return None
        return PerceptionState(np.zeros((0, 3)), np.eye(4), self.camera)

    def pose_estimate(self):
        return self.fed[-1].odometry if self.fed else None


class FakeJudge:
    """Says failure from the ``fail_at``-th judged frame on (None: never); counts begin_step calls."""

    def __init__(self, fail_at=None):
        self.fail_at, self.n, self.steps, self.gt = fail_at, 0, 0, []

    def begin_step(self):
        self.steps += 1

    def judge(self, frame):
        self.gt.append(frame.world_from_camera)  # the judge sees ground truth
        failed = self.fail_at is not None and self.n >= self.fail_at
        self.n += 1
        return FailureVerdict(failed, FailureReason.LOST if failed else FailureReason.NONE, math.nan, math.nan,
                              self.n - 1, frame.timestamp_s, True)


class FakeHoldingJudge(FakeJudge):
    """Never fails a frame, but holds a verdict back until the step ends (a jump waiting for a map correction)."""

    def end_step(self):
        return FailureVerdict(True, FailureReason.STEP_TRANSLATION_ERROR, math.nan, math.nan, self.n - 1, 9.0, True,
                              step_translation_error_m=1.5, step_scaled=True)


def test_a_verdict_the_judge_held_until_the_step_ended_fails_the_step(world):
    robot = _robot(world)
    out = execute(robot, straight(START, 0.5), np.random.default_rng(0),
                  Perception(FakeScriptedSource(world.camera_model()), FakeHoldingJudge()))
    assert out.status is StepStatus.FAILED and out.failure.reason is FailureReason.STEP_TRANSLATION_ERROR
    assert out.failure.frame_index == out.frames - 1 and out.drive.status.name == "COMPLETED"
    assert out.failure_pose is not None and out.failure_pose.x == pytest.approx(robot.pose.x)
    robot = _robot(world)
    out = execute(robot, straight(START, 0.5), np.random.default_rng(0),
                  Perception(FakeScriptedSource(world.camera_model()), FakeHoldingJudge()), stop_on_failure=False)
    assert out.status is StepStatus.COMPLETED and out.failure is not None and out.failed


def _robot(world, start=START):
    return DiffDriveRobot(world, RobotConfig().noiseless(), start=start)


def test_execute_feeds_sensor_frames_to_the_source_and_ground_truth_to_the_judge(world):
    robot = _robot(world)
    src, judge = FakeScriptedSource(world.camera_model()), FakeJudge()
    assert isinstance(src, PerceptionSource)
    out = execute(robot, straight(START, 0.5), np.random.default_rng(0), Perception(src, judge))
    assert out.status is StepStatus.COMPLETED and not out.failed and out.verdict is not None
    assert out.frames == len(src.fed) == len(judge.gt) > 10 and out.tracked
    assert all(type(f) is SensorFrame and not hasattr(f, "world_from_camera") for f in src.fed)
    assert judge.steps == 1  # begin_step at the start of the executed step
    assert out.true_xy.shape == (out.frames, 2)
    assert math.hypot(robot.pose.x - START.x, robot.pose.y - START.y) == pytest.approx(0.5, abs=1e-9)


def test_the_first_failure_stops_the_drive_or_is_only_recorded(world):
    robot = _robot(world)
    out = execute(robot, straight(START, 0.5), np.random.default_rng(0),
                  Perception(FakeScriptedSource(world.camera_model()), FakeJudge(fail_at=5)))
    assert out.status is StepStatus.FAILED and out.frames == 6 and out.failure.frame_index == 5
    assert out.message.startswith("SLAM failure: LOST at t=") and out.drive.status.name == "STOPPED"
    robot = _robot(world)
    out = execute(robot, straight(START, 0.5), np.random.default_rng(0),
                  Perception(FakeScriptedSource(world.camera_model()), FakeJudge(fail_at=5)), stop_on_failure=False)
    assert out.status is StepStatus.COMPLETED and out.failure.frame_index == 5 and out.frames > 6
    assert out.verdict.frame_index == out.frames - 1  # the last frame's verdict
    # the true pose at the failure frame (the 6th frame), not where the drive ended
    assert out.failure_pose is not None and out.failure_pose.x == pytest.approx(out.true_xy[5, 0])
    assert out.failure_pose.y == pytest.approx(out.true_xy[5, 1]) and out.true_xy[-1, 0] > out.failure_pose.x + 0.05


def test_without_a_judge_nothing_stops_the_loop(world):
    robot = _robot(world)
    out = execute(robot, straight(START, 0.3), np.random.default_rng(0), Perception(FakeScriptedSource(world.camera_model())))
    assert out.status is StepStatus.COMPLETED and out.failure is None and out.verdict is None and out.failure_pose is None


def test_a_prefix_planned_in_the_believed_frame_is_executed_relative_to_the_true_pose(world):
    robot = _robot(world)
    belief = Pose2D(0.0, 0.0, 0.0)  # localisation is off by metres and a heading
    plan = straight(belief, 0.6)  # "drive 0.6 m ahead" in the believed frame
    out = execute(robot, plan, np.random.default_rng(0), Perception(FakeScriptedSource(world.camera_model())),
                  planned_from=belief)
    assert out.status is StepStatus.COMPLETED
    expect = (START.x + 0.6 * math.cos(START.yaw), START.y + 0.6 * math.sin(START.yaw))
    assert (robot.pose.x, robot.pose.y) == pytest.approx(expect, abs=1e-9) and robot.pose.yaw == pytest.approx(START.yaw)
    moved = relative_motion(plan, belief, START)
    np.testing.assert_allclose(moved.poses[0], START.as_array(), atol=1e-12)
    assert moved.arc_length_m()[-1] == pytest.approx(plan.arc_length_m()[-1])


def test_collision_and_limit_violation_are_typed(world):
    robot = _robot(world, Pose2D(2.0, 2.0, math.radians(90)))  # facing box_0 (centre (2, 3)) 0.64 m away
    out = execute(robot, straight(robot.pose, 3.0), np.random.default_rng(0),
                  Perception(FakeScriptedSource(world.camera_model()), FakeJudge()))
    assert out.status is StepStatus.COLLISION and "box_0" in out.collision
    robot = _robot(world)
    fast = Trajectory(np.array([0.0, 0.1]), np.array([START.as_array(), START.as_array() + [0.0, 0.5, 0.0]]),
                      np.array([1, 1], dtype=np.int8))  # 5 m/s sideways-ish: not executed
    out = execute(robot, fast, np.random.default_rng(0), Perception(FakeScriptedSource(world.camera_model())))
    assert out.status is StepStatus.LIMIT_VIOLATION and out.frames == 0 and robot.pose == START
    with pytest.raises(InvalidInputError):
        execute(robot, fast, np.random.default_rng(0), FakeScriptedSource(world.camera_model()))


def test_initialise_with_one_source_stops_once_it_tracked(world):
    robot = _robot(world)
    src = FakeScriptedSource(world.camera_model(), init_after=3)
    init = initialise(robot, np.random.default_rng(0), Perception(src, FakeJudge()), attempts=3, distance_m=0.2)
    assert init.status is InitStatus.INITIALIZED and init.attempts == 1 and init.perception.source is src
    never = FakeScriptedSource(world.camera_model(), init_after=10**9)
    init = initialise(robot, np.random.default_rng(0), Perception(never), attempts=2, distance_m=0.2)
    assert init.status is InitStatus.NOT_INITIALIZED and init.attempts == 2 and len(init.steps) == 2
    assert "2 manoeuvres" in init.message


def test_initialise_with_a_factory_makes_a_fresh_perception_per_attempt_from_the_start(world):
    robot = _robot(world)
    made = []

    def factory():
        # the first two attempts fail on their 3rd frame; the third is ready
        p = Perception(FakeScriptedSource(world.camera_model()), FakeJudge(fail_at=2 if len(made) < 2 else None))
        made.append(p)
        return p

    start = Pose2D(3.5, 2.0, math.radians(80))
    init = initialise(robot, np.random.default_rng(0), factory, attempts=3, distance_m=0.2, rule=InitRule.READY,
                      start=start)
    assert init.initialized and init.attempts == 3 and len(made) == 3 and init.perception is made[-1]
    assert [s.status for s in init.steps] == [StepStatus.FAILED, StepStatus.FAILED, StepStatus.COMPLETED]
    assert all(s.true_xy[0] == pytest.approx([start.x, start.y]) for s in init.steps)  # reset to the start each time


def test_initialise_stops_at_a_collision_and_validates(world):
    robot = _robot(world, Pose2D(2.0, 2.2, math.radians(90)))  # 0.45 m from box_0, facing it: 0.4 m forward hits
    init = initialise(robot, np.random.default_rng(0), Perception(FakeScriptedSource(world.camera_model())),
                      distance_m=0.4)
    assert init.status is InitStatus.COLLISION and init.attempts == 1
    with pytest.raises(ConfigError):
        initialise(robot, np.random.default_rng(0), Perception(FakeScriptedSource(world.camera_model())), attempts=0)
    with pytest.raises(TypeError):
        Perception(object())


class FakeLateMetricSource(FakeScriptedSource):
    """Tracks after ``init_after`` frames, but offers a perception state only after ``usable_after`` frames (a
    SLAM whose metric frame needs more tracked motion than one manoeuvre gave)."""

    def __init__(self, camera, init_after=3, usable_after=10**9):
        super().__init__(camera, init_after)
        self.usable_after = usable_after

    def perception(self):
        return super().perception() if len(self.fed) > self.usable_after else None


def test_initialise_settles_at_the_same_heading_until_the_source_offers_a_perception(world):
    robot = _robot(world)
    probe = FakeLateMetricSource(world.camera_model())
    one = initialise(robot, np.random.default_rng(0), Perception(probe), attempts=1, distance_m=0.2)
    frames_per_manoeuvre = len(probe.fed)
    # usable after 1.5 manoeuvres' frames: one settle manoeuvre gives it
    robot = _robot(world)
    src = FakeLateMetricSource(world.camera_model(), usable_after=int(1.5 * frames_per_manoeuvre))
    init = initialise(robot, np.random.default_rng(0), Perception(src), attempts=3, distance_m=0.2, settle=3)
    assert one.initialized and one.settle_manoeuvres == 0
    assert init.initialized and init.attempts == 1 and init.settle_manoeuvres == 1 and len(init.steps) == 2
    assert src.perception() is not None
    assert robot.pose.yaw == pytest.approx(START.yaw, abs=1e-6)  # same heading: no turn between them
    # never usable: settle manoeuvres run out, initialised all the same; settle=0 is the old behaviour
    robot = _robot(world)
    never = initialise(robot, np.random.default_rng(0), Perception(FakeLateMetricSource(world.camera_model())),
                       distance_m=0.2, settle=2)
    assert never.initialized and never.settle_manoeuvres == 2 and len(never.steps) == 3
    with pytest.raises(ConfigError, match="settle"):
        initialise(robot, np.random.default_rng(0), Perception(src), settle=-1)


def test_a_failure_in_a_settle_manoeuvre_ends_the_settling_and_is_in_its_step(world):
    probe = FakeJudge(fail_at=None)
    first = initialise(_robot(world), np.random.default_rng(0), Perception(FakeLateMetricSource(world.camera_model()),
                                                                           probe), attempts=1, distance_m=0.2)
    judge = FakeJudge(fail_at=probe.n + 2)  # the first manoeuvre passes, the first settle manoeuvre fails
    init = initialise(_robot(world), np.random.default_rng(0), Perception(FakeLateMetricSource(world.camera_model()),
                                                                          judge), attempts=1, distance_m=0.2, settle=3)
    assert first.initialized and first.steps[-1].failure is None
    assert init.initialized and init.settle_manoeuvres == 1 and init.steps[-1].failure is not None
    assert "settle manoeuvre 1" in init.message
