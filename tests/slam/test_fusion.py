"""OdometryBridge: SLAM's pose while it has one, the last fix moved by odometry increments while it does not."""

import math

import pytest

from splam_filter.core.types import Pose2D, TrackingState
from splam_filter.slam.fusion import OdometryBridge


class FakeSource:
    """A perception source whose pose estimate is set by the test (None: lost)."""

    def __init__(self):
        self.pose = None

    def feed(self, frame):
        return None

    def perception(self):
        return None

    @property
    def tracking_state(self):
        return TrackingState.OK if self.pose is not None else TrackingState.LOST

    def pose_estimate(self):
        return self.pose


class FakeFrame:
    def __init__(self, odom):
        self.odometry = odom


def test_before_any_fix_there_is_no_estimate():
    b = OdometryBridge(FakeSource())
    b.feed(FakeFrame(Pose2D(0.0, 0.0, 0.0)))
    assert b.pose_estimate() is None


def test_tracking_passes_the_source_pose_and_loss_bridges_with_odometry_increments():
    src = FakeSource()
    b = OdometryBridge(src)
    # SLAM says (5, 5, 90 deg) while odometry (drifted) says (1, 0, 0)
    src.pose = Pose2D(5.0, 5.0, math.pi / 2)
    b.feed(FakeFrame(Pose2D(1.0, 0.0, 0.0)))
    assert b.pose_estimate() == src.pose
    src.pose = None  # lost; odometry drives 1 m forward and turns 90 deg left
    b.feed(FakeFrame(Pose2D(2.0, 0.0, math.pi / 2)))
    est = b.pose_estimate()
    assert est.x == pytest.approx(5.0) and est.y == pytest.approx(6.0) and math.cos(est.yaw) == pytest.approx(-1.0)
    assert b.bridged_frames == 1 and b.tracking_state is TrackingState.LOST
    src.pose = Pose2D(4.0, 6.5, 3.0)  # tracking again: the source's pose, a new fix
    b.feed(FakeFrame(Pose2D(2.0, 0.0, math.pi / 2)))
    assert b.pose_estimate() == src.pose and b.bridged_frames == 0


def test_refuses_what_is_not_a_source():
    with pytest.raises(TypeError):
        OdometryBridge(object())
