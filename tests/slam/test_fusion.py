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


# ---------------------------------------------------------------- OdometryEkf
import numpy as np  # noqa: E402

from splam_filter.core.errors import ConfigError  # noqa: E402
from splam_filter.slam.fusion import FusionConfig, OdometryEkf  # noqa: E402


def _drive(ekf, src, n, step_m, slam_of):
    """Drive straight along +x in ``n`` frames of ``step_m``; odometry exact, SLAM ``slam_of(true_x)`` or None."""
    for k in range(1, n + 1):
        x = k * step_m
        src.pose = slam_of(x)
        ekf.feed(FakeFrame(Pose2D(x, 0.0, 0.0)))
    return x


def _started():
    """A fake source and its EKF after one frame at the origin, SLAM and odometry agreeing."""
    src = FakeSource()
    ekf = OdometryEkf(src)
    src.pose = Pose2D(0.0, 0.0, 0.0)
    ekf.feed(FakeFrame(Pose2D(0.0, 0.0, 0.0)))
    return src, ekf


def test_ekf_follows_consistent_slam_and_odometry_and_bridges_loss_with_odometry():
    src, ekf = _started()
    _drive(ekf, src, 60, 0.01, lambda x: Pose2D(x, 0.0, 0.0))
    est = ekf.pose_estimate()
    assert est.x == pytest.approx(0.6, abs=1e-6) and ekf.accepted_frames == 61 and ekf.rejected_frames == 0
    _drive(ekf, src, 30, 0.01, lambda x: None)  # lost: odometry alone (here exact)
    assert ekf.pose_estimate().x == pytest.approx(0.3, abs=1e-6)  # the drive restarted at x=0 in odometry
    assert ekf.bridged_frames == 30 and ekf.tracking_state is TrackingState.LOST


def test_ekf_rejects_a_slam_jump_and_keeps_to_odometry():
    src, ekf = _started()
    _drive(ekf, src, 30, 0.01, lambda x: Pose2D(x, 0.0, 0.0))
    # a re-initialised map placed 1 m off: every later SLAM pose is rejected, the estimate follows odometry
    _drive(ekf, src, 10, 0.01, lambda x: Pose2D(x, 1.0, 0.0))
    est = ekf.pose_estimate()
    assert abs(est.y) < 0.01 and ekf.rejected_frames == 10
    # the switch (OdometryBridge) would have taken the jump as it is
    b = OdometryBridge(src)
    b.feed(FakeFrame(Pose2D(0.1, 0.0, 0.0)))
    assert b.pose_estimate().y == pytest.approx(1.0)


def test_ekf_does_not_run_away_with_a_collapsing_scale():
    """SLAM reports 1.6x the motion from 0.5 m on (a monocular scale collapsing); odometry is right.  The EKF's
    estimate stays near the odometry; the switch follows SLAM 0.6 m off after 1.5 m."""
    src = FakeSource()
    ekf, sw = OdometryEkf(src), OdometryBridge(src)
    slam = lambda x: Pose2D(x if x <= 0.5 else 0.5 + 1.6 * (x - 0.5), 0.0, 0.0)  # noqa: E731
    for k in range(0, 201):
        x = k * 0.01
        src.pose = slam(x)
        for s in (ekf, sw):
            s.feed(FakeFrame(Pose2D(x, 0.0, 0.0)))
    assert sw.pose_estimate().x - 2.0 == pytest.approx(0.9, abs=1e-6)
    assert abs(ekf.pose_estimate().x - 2.0) < 0.3 and ekf.rejected_frames > 0


def test_ekf_covariance_stays_symmetric_positive_definite_and_turns_are_composed():
    src = FakeSource()
    ekf = OdometryEkf(src)
    assert ekf.pose_estimate() is None and ekf.covariance is None
    src.pose = Pose2D(1.0, 1.0, math.pi / 2)
    ekf.feed(FakeFrame(Pose2D(0.0, 0.0, 0.0)))
    src.pose = None  # odometry: 1 m forward in its own frame = +y in the fixed frame
    ekf.feed(FakeFrame(Pose2D(1.0, 0.0, 0.0)))
    est = ekf.pose_estimate()
    assert est.x == pytest.approx(1.0) and est.y == pytest.approx(2.0)
    P = ekf.covariance
    assert np.allclose(P, P.T) and np.all(np.linalg.eigvalsh(P) > 0)
    c = FusionConfig()
    assert P[1, 1] == pytest.approx(c.initial_std_m ** 2 + c.odom_std_per_sqrt_m ** 2)  # along-track (now +y) noise
    assert P[0, 0] > c.initial_std_m ** 2 + c.odom_lateral_std_per_sqrt_m ** 2  # + the heading error's lever arm


@pytest.mark.parametrize("kw", [dict(slam_std_m=0.0), dict(gate_chi2=-1.0), dict(odom_std_per_sqrt_m=float("nan")),
                                dict(gate_chi2=True)])
def test_fusion_config_is_validated(kw):
    with pytest.raises(ConfigError):
        FusionConfig(**kw)


def test_fusions_pass_the_anchored_perception_through():
    from splam_filter.slam.fusion import OdometryEkf

    class FakeAnchoringSource(FakeSource):
        def anchored_perception(self, world_from_base):
            return ("anchored at", world_from_base)

    at = Pose2D(1.0, 2.0, 0.5)
    for fusion in (OdometryBridge, OdometryEkf):
        assert fusion(FakeAnchoringSource()).anchored_perception(at) == ("anchored at", at)
        assert fusion(FakeSource()).anchored_perception(at) is None  # a source without one
