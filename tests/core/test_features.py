import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.core.features import (
    HeadingMode,
    N3DConfig,
    _unchecked_trajectory,
    heading_changes,
    next_step,
    predict_n3d,
    step_features,
    visible_mask,
    world_from_cameras,
)
from splam_filter.core.types import CameraModel, Direction, Pose2D, Trajectory, camera_mount

CAM = CameraModel.from_fovy(640, 480, 60.0, camera_mount(0.0, 0.0, 0.3))  # hfov = 2*atan(320/415.7) ~ 75 deg


def straight(n=41, length=4.0, yaw=0.0, direction=1):
    s = np.linspace(0, length, n)
    P = np.column_stack([direction * s * math.cos(yaw), direction * s * math.sin(yaw), np.full(n, yaw)])
    return Trajectory(np.linspace(0, 10, n), P, np.full(n, direction))


def test_unchecked_trajectory_equals_validated_one():
    tr = straight()
    u = _unchecked_trajectory(tr.t_s, tr.poses, tr.direction)
    for a, b in ((u.t_s, tr.t_s), (u.poses, tr.poses), (u.direction, tr.direction)):
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b) and not a.flags.writeable
    assert u.length_m == tr.length_m and isinstance(u, Trajectory)


def test_next_step_cuts_at_one_metre_exactly():
    tr = straight(n=7, length=3.0)  # samples every 0.5 m -> cut falls on a sample
    st_ = next_step(tr, 1.0)
    assert st_.length_m == pytest.approx(1.0) and len(st_) == 3
    tr = straight(n=4, length=3.0)  # samples every 1 m... use 1.3 m to force interpolation
    st_ = next_step(tr, 1.3)
    assert st_.length_m == pytest.approx(1.3)
    assert st_.t_s[-1] == pytest.approx(10 * 1.3 / 3.0)
    assert np.all(np.diff(st_.t_s) > 0)


def test_next_step_stops_at_a_change_of_direction():
    P = np.array([[0, 0, 0], [0.3, 0, 0], [0.6, 0, 0], [0.3, 0, 0], [0.0, 0, 0]], dtype=float)
    tr = Trajectory(np.arange(5.0), P, [1, 1, -1, -1, -1])
    st_ = next_step(tr, 1.0)
    assert len(st_) == 3 and st_.length_m == pytest.approx(0.6) and set(st_.direction.tolist()) == {1}


def test_short_trajectory_is_its_own_step_and_in_place_rotation_is_kept():
    P = np.array([[0, 0, 0], [0, 0, 0.5], [0, 0, 1.0], [0.2, 0.0, 1.0]])
    tr = Trajectory(np.arange(4.0), P, np.ones(4))
    st_ = next_step(tr, 1.0)
    assert st_ is tr
    end, mx = heading_changes(st_)
    assert end == pytest.approx(1.0) and mx == pytest.approx(1.0)


def test_heading_max_deviation_sees_an_s_bend():
    yaw = np.array([0.0, 0.3, 0.6, 0.3, 0.0])
    P = np.column_stack([np.linspace(0, 0.8, 5), np.zeros(5), yaw])
    tr = Trajectory(np.arange(5.0), P, np.ones(5))
    (f,) = step_features([tr], None, None, heading_mode=HeadingMode.MAX_DEVIATION)
    assert f.end_heading_change_rad == pytest.approx(0.0) and f.max_heading_deviation_rad == pytest.approx(0.6)
    assert f.heading_change_rad == pytest.approx(0.6)
    (g,) = step_features([tr], None, None, heading_mode=HeadingMode.END)
    assert g.heading_change_rad == pytest.approx(0.0) and g.n3d == 0


@settings(max_examples=60, deadline=None, derandomize=True)
@given(st.floats(0.1, 5.0), st.floats(-3.0, 3.0), st.integers(3, 60), st.sampled_from([1, -1]))
def test_next_step_never_longer_than_the_step_and_starts_at_the_start(L, yaw, n, d):
    tr = straight(n=n, length=3.0, yaw=yaw, direction=d)
    st_ = next_step(tr, L)
    assert st_.length_m <= L + 1e-9
    assert st_.length_m == pytest.approx(min(L, 3.0), abs=1e-9)
    np.testing.assert_array_equal(st_.poses[0], tr.poses[0])
    # the cut lies on the original path
    assert abs(st_.poses[-1, 1] * math.cos(yaw) - st_.poses[-1, 0] * math.sin(yaw)) < 1e-9


# --------------------------------------------------------------- N3D
def cam_at(x=0.0, y=0.0, yaw=0.0):
    return Pose2D(x, y, yaw).world_from_base() @ CAM.base_from_camera_matrix()


def test_point_straight_ahead_is_visible_behind_and_outside_fov_are_not():
    pts = np.array([
        [3.0, 0.0, 0.3],   # straight ahead at camera height
        [-3.0, 0.0, 0.3],  # behind
        [1.0, 3.0, 0.3],   # 72 deg to the left: outside the ~75 deg horizontal FOV (half 37.6 deg)
        [3.0, 1.0, 0.3],   # 18 deg left: inside
        [3.0, 0.0, 3.0],   # 42 deg up: outside the 30 deg half vertical FOV
        [20.0, 0.0, 0.3],  # beyond the 10 m range
        [0.02, 0.0, 0.3],  # nearer than near_m
    ])
    m = visible_mask(pts, cam_at(), CAM)
    np.testing.assert_array_equal(m, [True, False, False, True, False, False, False])
    assert predict_n3d(pts, cam_at(), CAM).tolist() == [2]
    # turn around: only the point behind is seen
    assert visible_mask(pts, cam_at(yaw=math.pi), CAM).tolist() == [False, True, False, False, False, False, False]


def test_image_bounds_use_the_intrinsics():
    # a point projecting to u = 639.5 is in, to u = 640.5 is out (z = 2 m)
    f = CAM.fx
    z = 2.0
    for u, want in ((639.5, True), (640.5, False), (0.5, True), (-0.5, False)):
        x_cam = (u - CAM.cx) * z / f
        # camera x is -y_base; camera z is x_base
        p = np.array([[z, -x_cam, 0.3]])
        assert visible_mask(p, cam_at(), CAM).tolist() == [want], u
    m = visible_mask(np.array([[2.0, -(630 - CAM.cx) * 2.0 / f, 0.3]]), cam_at(), CAM, N3DConfig(margin_px=20))
    assert m.tolist() == [False]


def test_predict_n3d_matches_a_per_point_loop():
    rng = np.random.default_rng(3)
    pts = rng.uniform([-6, -6, 0], [6, 6, 2.5], size=(500, 3))
    poses = rng.uniform([-1, -1, -math.pi], [1, 1, math.pi], size=(20, 3))
    W = world_from_cameras(poses, CAM)
    got = predict_n3d(pts, W, CAM)
    K = CAM.K
    for j in range(20):
        cfw = np.linalg.inv(W[j])
        pc = (cfw[:3, :3] @ pts.T).T + cfw[:3, 3]
        n = 0
        for p, pw in zip(pc, pts):
            if p[2] <= 0.05 or np.linalg.norm(pw - W[j][:3, 3]) > 10.0:
                continue
            u, v = (K @ p)[:2] / p[2]
            n += 0 <= u < 640 and 0 <= v < 480
        assert got[j] == n


def test_require_visible_now_and_validation():
    pts = np.array([[3.0, 0.0, 0.3], [0.0, 3.0, 0.3]])
    left = cam_at(yaw=math.pi / 4)  # both points 45 deg off: outside half-FOV 37.6
    assert predict_n3d(pts, left, CAM).tolist() == [0]
    ahead = cam_at()
    assert predict_n3d(pts, ahead, CAM).tolist() == [1]
    cfg = N3DConfig(require_visible_now=True)
    assert predict_n3d(pts, ahead, CAM, cfg, world_from_camera_now=cam_at(yaw=math.pi / 2)).tolist() == [0]
    with pytest.raises(InvalidInputError):
        predict_n3d(pts, ahead, CAM, cfg)
    with pytest.raises(InvalidInputError):
        predict_n3d(pts, np.eye(3), CAM)
    with pytest.raises(ConfigError):
        N3DConfig(max_range_m=0.01)
    assert predict_n3d(np.zeros((0, 3)), world_from_cameras(np.zeros((4, 3)), CAM), CAM).tolist() == [0] * 4


def test_world_from_cameras_matches_pose_transform():
    poses = np.array([[1.0, 2.0, 0.3], [-1.0, 0.5, -2.0]])
    W = world_from_cameras(poses, CAM)
    for p, w in zip(poses, W):
        np.testing.assert_allclose(w, Pose2D(*p).world_from_base() @ CAM.base_from_camera_matrix(), atol=1e-12)


def test_step_features_directions_and_lengths():
    a = straight(n=11, length=1.0)
    b = straight(n=5, length=0.5, direction=-1)
    fa, fb = step_features([a, b], np.array([[3.0, 0, 0.3]]), CAM)
    assert fa.direction is Direction.FORWARD and fb.direction is Direction.BACKWARD
    assert fa.length_m == pytest.approx(1.0) and fb.length_m == pytest.approx(0.5)
    assert fa.n3d == 1 and fb.n3d == 1 and fa.end_pose.x == pytest.approx(1.0)
