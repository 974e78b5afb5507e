"""Tests of the SLAM-to-world metric frame estimated from SLAM and wheel odometry."""

import math

import numpy as np
import pytest

from splam_filter.core.alignment import Sim3, project_to_so3, rotation_angle_rad
from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.core.protocols import SlamOutput
from splam_filter.core.types import CameraModel, Pose2D, TrackingState, camera_mount
from splam_filter.slam.metric_frame import MetricFrameConfig, estimate_world_from_slam, perception_from_slam


def odometry(n, speed=0.05, turn=0.0):
    out, x, y, th = [], 1.0, 2.0, 0.3
    for _ in range(n):
        out.append(Pose2D(x, y, th))
        x += speed * math.cos(th)
        y += speed * math.sin(th)
        th += turn
    return out


def make_case(seed, turn, pitch=0.0, noise_m=0.0, noise_rad=0.0):
    rng = np.random.default_rng(seed)
    mount = camera_mount(0.1, 0.0, 0.3, pitch)
    world_from_slam = Sim3(float(rng.uniform(0.5, 5.0)), project_to_so3(rng.normal(size=(3, 3))), rng.normal(size=3))
    slam_from_world = world_from_slam.inverse()
    odo = odometry(60, turn=turn)
    slam = []
    for p in odo:
        T = slam_from_world.transform_pose(p.world_from_base() @ mount)
        T[:3, 3] += rng.normal(scale=noise_m / world_from_slam.scale, size=3)
        w = rng.normal(scale=noise_rad, size=3)
        th = np.linalg.norm(w)
        if th > 0:
            k = w / th
            K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
            T[:3, :3] = (np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K) @ T[:3, :3]
        slam.append(T)
    return world_from_slam, slam, odo, mount


@pytest.mark.parametrize("method", ["rotation_average", "planar_umeyama"])
@pytest.mark.parametrize("turn", [0.0, 0.03])
@pytest.mark.parametrize("seed", range(3))
def test_recovers_the_sim3_straight_and_curved(method, turn, seed):
    truth, slam, odo, mount = make_case(seed, turn, pitch=0.1, noise_m=0.005, noise_rad=0.003)
    est = estimate_world_from_slam(slam, odo, mount, MetricFrameConfig(method=method))
    assert rotation_angle_rad(est.world_from_slam.R.T @ truth.R) < math.radians(1.0)
    assert est.world_from_slam.scale == pytest.approx(truth.scale, rel=0.03)
    assert est.rms_residual_m < 0.02
    assert est.n_poses == 60 and est.path_length_m == pytest.approx(2.95, rel=0.01)
    assert est.trustworthy


def test_short_or_bad_fits_are_not_trustworthy():
    truth, slam, odo, mount = make_case(0, 0.0)
    est = estimate_world_from_slam(slam[:5], odo[:5], mount)
    assert not est.trustworthy  # 5 poses, 0.2 m
    # the SLAM trajectory wobbles by 30 cm: residual too large
    rng = np.random.default_rng(1)
    bad = [T.copy() for T in slam]
    for T in bad:
        T[:3, 3] += rng.normal(scale=0.3 / truth.scale, size=3)
    assert not estimate_world_from_slam(bad, odo, mount).trustworthy


def test_input_validation():
    truth, slam, odo, mount = make_case(0, 0.0)
    with pytest.raises(InvalidInputError):
        estimate_world_from_slam(slam[:3], odo[:4], mount)
    with pytest.raises(InvalidInputError):
        estimate_world_from_slam([slam[0]] * 10, odo[:10], mount)
    with pytest.raises(ConfigError):
        MetricFrameConfig(method="magic")


def test_perception_from_slam_maps_points_and_pose():
    truth, slam, odo, mount = make_case(2, 0.03)
    cam = CameraModel.from_fovy(640, 480, 60.0, mount)
    pts_world = np.array([[3.0, 2.0, 0.5], [4.0, 1.0, 1.0]])
    pts_slam = truth.inverse().apply(pts_world)
    o = SlamOutput(1.0, TrackingState.OK, slam[10], pts_slam, 3, 0)
    ps = perception_from_slam(o, truth, cam)
    assert np.allclose(ps.points_world, pts_world)
    assert np.allclose(ps.world_from_camera, odo[10].world_from_base() @ mount, atol=1e-9)
    est = estimate_world_from_slam(slam, odo, mount)
    assert perception_from_slam(o, est, cam).alignment_residual_m == est.rms_residual_m
    with pytest.raises(InvalidInputError):
        perception_from_slam(SlamOutput(1.0, TrackingState.LOST, None, np.zeros((0, 3))), truth, cam)


def test_tracker_fits_after_min_poses_and_starts_over_on_a_new_map():
    from splam_filter.slam.metric_frame import MetricFrameTracker

    mount = camera_mount(0.1, 0.0, 0.3)
    slam_from_world = Sim3(0.25, np.eye(3), np.array([0.5, -1.0, 2.0]))
    tracker = MetricFrameTracker(mount)

    def frame(i, map_id=0):
        odom = Pose2D(0.05 * i, 0.01 * i * i / 20, 0.02 * i)
        T = slam_from_world.transform_pose(odom.world_from_base() @ mount)
        return SlamOutput(i / 30, TrackingState.OK, T, np.zeros((0, 3)), map_id=map_id), odom

    for i in range(9):
        tracker.observe(*frame(i))
    assert tracker.estimate is None  # fewer than min_poses pairs
    tracker.observe(*frame(9))
    est = tracker.estimate
    assert est is not None and est.world_from_slam.scale == pytest.approx(4.0, rel=1e-6)
    assert est.rms_residual_m < 1e-9
    tracker.observe(SlamOutput(1.0, TrackingState.LOST, None, np.zeros((0, 3))), Pose2D(0, 0, 0))
    assert tracker.n_poses == 10  # a frame without a pose is not paired
    tracker.observe(*frame(10, map_id=1))
    assert tracker.map_id == 1 and tracker.n_poses == 1 and tracker.estimate is None


def test_a_path_window_keeps_the_fit_trustworthy_under_scale_drift():
    """SLAM's scale drifts 6 % per metre (monocular drift) along 8 m of straight-ish driving: one Sim(3) over all
    of it leaves a residual above 0.1 m (untrustworthy: the filter would go blind), the last 3 m fit it within
    0.1 m and at the scale SLAM has now."""
    from splam_filter.slam.metric_frame import MetricFrameTracker

    mount = camera_mount(0.1, 0.0, 0.3)
    full, windowed = MetricFrameTracker(mount, refit_every=1), MetricFrameTracker(mount, refit_every=1, window_path_m=3.0)
    slam_pos = np.zeros(3)
    prev = None
    for i in range(400):  # 2 cm per frame: 8 m
        odom = Pose2D(0.02 * i, 0.3 * math.sin(0.01 * i), 0.003 * math.cos(0.01 * i))
        T = odom.world_from_base() @ mount
        scale = 1.0 + 0.06 * (0.02 * i)  # SLAM units per metre
        if prev is not None:
            slam_pos = slam_pos + scale * (T[:3, 3] - prev[:3, 3])
        prev = T
        S = T.copy()
        S[:3, 3] = slam_pos
        out = SlamOutput(i / 30, TrackingState.OK, S, np.zeros((0, 3)))
        full.observe(out, odom)
        windowed.observe(out, odom)
    assert not full.estimate.trustworthy and full.estimate.rms_residual_m > 0.1
    w = windowed.estimate
    assert w.trustworthy and w.rms_residual_m < 0.02 and 2.9 <= w.path_length_m <= 3.1
    assert 1.0 / w.world_from_slam.scale == pytest.approx(1.0 + 0.06 * 6.5, rel=0.02)  # the scale of the last 3 m
    assert 245 <= windowed.first_fitted() <= 255  # 3 m of ~2 cm frames before the last


def test_path_window_is_validated_and_keeps_min_poses():
    from splam_filter.slam.metric_frame import MetricFrameTracker

    mount = camera_mount(0.1, 0.0, 0.3)
    for bad in (0.1, -1.0, float("nan"), True, "3"):
        with pytest.raises(ConfigError, match="window_path_m"):
            MetricFrameTracker(mount, window_path_m=bad)
    t = MetricFrameTracker(mount, window_path_m=0.5)
    for i in range(30):  # 30 poses, 10 cm each: the last 0.5 m holds 6 pairs, fewer than min_poses (10)
        odom = Pose2D(0.1 * i, 0.0, 0.0)
        t.observe(SlamOutput(i / 30, TrackingState.OK, odom.world_from_base() @ mount, np.zeros((0, 3))), odom)
    assert t.first_fitted() == 30 - 10


def _drifting_odometry_drive(n=500, step=0.02, bias_rad_per_m=math.radians(0.6)):
    """A 10 m curving drive: the true base poses, wheel odometry whose heading drifts ``bias_rad_per_m`` per metre
    (exact distances), and SLAM poses of the true camera in a scaled, rotated frame (a perfect heading)."""
    mount = camera_mount(0.1, 0.0, 0.3)
    slam_from_world = Sim3(0.4, project_to_so3(np.array([[0.9, -0.4, 0.1], [0.4, 0.9, 0.0], [0.0, 0.1, 1.0]])),
                           np.array([0.3, -0.2, 1.0]))
    truth, odo, slam = [], [], []
    x = y = 0.0
    th = 0.2
    ox, oy, oth = x, y, th
    for i in range(n):
        truth.append(Pose2D(x, y, th))
        odo.append(Pose2D(ox, oy, oth))
        slam.append(slam_from_world.transform_pose(truth[-1].world_from_base() @ mount))
        turn = 0.004 * math.sin(i / 60.0)
        x, y, th = x + step * math.cos(th), y + step * math.sin(th), th + turn
        ox, oy = ox + step * math.cos(oth), oy + step * math.sin(oth)
        oth += turn + bias_rad_per_m * step
    return mount, truth, odo, slam


def _believed_camera_errors(tracker, mount, truth, odo, slam):
    errs = []
    for i, (t, o, s) in enumerate(zip(truth, odo, slam)):
        tracker.observe(SlamOutput(i / 30, TrackingState.OK, s, np.zeros((0, 3))), o)
        est = tracker.estimate
        if est is not None and est.trustworthy:
            p = est.world_from_slam.transform_pose(s)[:3, 3]
            errs.append(float(np.hypot(*(p[:2] - (t.world_from_base() @ mount)[:2, 3]))))
    return np.asarray(errs)


def test_compass_mode_keeps_slams_heading_where_a_window_fit_takes_the_odometrys_drift():
    """Odometry drifting 0.6 deg per metre over 10 m, SLAM's heading exact: a 3 m window fit carries the
    odometry's position error (0.5 m at the end); the compass (odometry distances, SLAM's anchored heading)
    stays within the anchor's small early error."""
    from splam_filter.slam.metric_frame import MetricFrameTracker

    mount, truth, odo, slam = _drifting_odometry_drive()
    fit = _believed_camera_errors(MetricFrameTracker(mount, window_path_m=3.0), mount, truth, odo, slam)
    comp = _believed_camera_errors(MetricFrameTracker(mount, window_path_m=3.0, mode="compass"), mount, truth, odo, slam)
    odo_end = float(np.hypot(odo[-1].x - truth[-1].x, odo[-1].y - truth[-1].y))
    assert odo_end > 0.4  # the drive drifts the wheels' position this much
    assert fit[-1] > 0.4  # measured 0.51
    assert np.max(comp) < 0.08  # measured 0.043: the anchor's early heading error (~0.15 deg) over 10 m
    assert len(comp) == len(fit)  # the same trust (the window fit's)


def test_compass_estimate_is_one_consistent_sim3_and_starts_over_on_a_new_map():
    from splam_filter.slam.metric_frame import MetricFrameTracker

    mount, truth, odo, slam = _drifting_odometry_drive(n=120)
    tr = MetricFrameTracker(mount, mode="compass")
    for i in range(9):
        tr.observe(SlamOutput(i / 30, TrackingState.OK, slam[i], np.zeros((0, 3))), odo[i])
    assert tr.estimate is None
    for i in range(9, 120):
        tr.observe(SlamOutput(i / 30, TrackingState.OK, slam[i], np.zeros((0, 3))), odo[i])
    est = tr.estimate
    assert est.method == "compass" and est.trustworthy
    assert est.world_from_slam.scale == pytest.approx(tr.fit.world_from_slam.scale)
    # the believed camera is the pose the SAME Sim(3) maps the SLAM camera to: points and pose agree
    B = est.world_from_slam.transform_pose(slam[119]) @ np.linalg.inv(mount)
    assert math.atan2(B[1, 0], B[0, 0]) == pytest.approx(truth[119].yaw, abs=math.radians(0.5))
    tr.observe(SlamOutput(5.0, TrackingState.OK, slam[0], np.zeros((0, 3)), map_id=1), odo[0])
    assert tr.estimate is None and tr.fit is None and tr._anchor is None


def test_compass_mode_follows_the_fit_until_it_is_trusted_and_mode_is_validated():
    from splam_filter.slam.metric_frame import MetricFrameTracker

    mount = camera_mount(0.1, 0.0, 0.3)
    with pytest.raises(ConfigError, match="mode"):
        MetricFrameTracker(mount, mode="gyro")
    tr = MetricFrameTracker(mount, mode="compass")
    for i in range(12):  # 12 pairs 1 mm apart: fitted, not trusted (under min_path_m)
        odom = Pose2D(0.001 * i, 0.0, 0.0)
        tr.observe(SlamOutput(i / 30, TrackingState.OK, odom.world_from_base() @ mount, np.zeros((0, 3))), odom)
    assert tr.estimate is tr.fit and not tr.estimate.trustworthy
