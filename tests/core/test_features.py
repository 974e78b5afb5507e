"""N3D prediction (splam_filter.core.features)."""

import math

import numpy as np
import pytest

from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.core.features import N3DConfig, predict_n3d, visible_mask, world_from_cameras
from splam_filter.core.types import CameraModel, Pose2D, camera_mount

CAM = CameraModel.from_fovy(640, 480, 60.0, camera_mount(0.0, 0.0, 0.3))  # hfov = 2*atan(320/415.7) ~ 75 deg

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


def _loop_n3d(pts, wfc, cam=CAM, near=0.05, max_range=10.0):
    """Float64, one point at a time: the definition of N3D."""
    cfw = np.linalg.inv(wfc)
    pc = (cfw[:3, :3] @ pts.T).T + cfw[:3, 3]
    n = 0
    for p, pw in zip(pc, pts):
        if p[2] <= near or np.linalg.norm(pw - wfc[:3, 3]) > max_range:
            continue
        u, v = (cam.K @ p)[:2] / p[2]
        n += 0 <= u < cam.width_px and 0 <= v < cam.height_px
    return n


@pytest.mark.parametrize("extent_m", [3.0, 14.0])  # all within range (range rows skipped), some beyond range
def test_n3d_of_one_planar_pose_and_of_a_batch_equal_the_per_point_loop(extent_m):
    from splam_filter.core.features import PreparedPoints, _n3d_planar

    rng = np.random.default_rng(int(extent_m))
    pts = rng.uniform([-extent_m, -extent_m, 0], [extent_m, extent_m, 2.5], size=(400, 3))
    poses = rng.uniform([-1, -1, -math.pi], [1, 1, math.pi], size=(25, 3))
    W = world_from_cameras(poses, CAM)
    batch = predict_n3d(pts, W, CAM)
    pp = PreparedPoints(pts, np.array([0.2, -0.1, 0.3]))
    assert pp.all_within(math.sqrt(2.0) + 0.3, 10.0) == (extent_m < 5)
    for j, (x, y, yaw) in enumerate(poses):
        ref = _loop_n3d(pts, W[j])
        assert batch[j] == ref
        assert _n3d_planar(float(x), float(y), float(yaw), CAM, N3DConfig(), pp) == ref


def test_prepared_points_are_cached_per_perception_state():
    import gc
    import weakref

    from splam_filter.core.features import PreparedPoints, prepared_points
    from splam_filter.core.types import PerceptionState

    pts = np.random.default_rng(0).uniform(-3, 3, (50, 3))
    per = PerceptionState(pts, cam_at(), CAM)
    pp = prepared_points(per)
    assert isinstance(pp, PreparedPoints) and prepared_points(per) is pp and pp.n == 50
    np.testing.assert_allclose(pp.origin_m, per.world_from_camera[:3, 3])
    other = PerceptionState(pts, cam_at(1.0), CAM)
    assert prepared_points(other) is not pp
    ref = weakref.ref(per)
    del per
    gc.collect()
    assert ref() is None  # the cache does not keep perception states alive


def test_camera_constants_are_cached_by_camera_value_not_identity():
    from splam_filter.core.features import _camera_rows, _camera_rows_cached

    twin = CameraModel.from_fovy(640, 480, 60.0, camera_mount(0.0, 0.0, 0.3))
    assert twin == CAM and twin is not CAM
    _camera_rows_cached.cache_clear()
    assert _camera_rows(CAM, 0.0) == _camera_rows(twin, 0.0)
    assert _camera_rows_cached.cache_info().hits == 1  # equal cameras share one entry; nothing keyed by id()
    other = CameraModel.from_fovy(320, 240, 60.0, camera_mount(0.0, 0.0, 0.3))
    assert _camera_rows(other, 0.0) != _camera_rows(CAM, 0.0)


def test_viewing_ray_rule_matches_a_per_point_angle_loop():
    """N3DConfig.max_view_angle_deg: a point counts only if its viewing rays from now and from the candidate
    differ by at most the angle (ORB-SLAM's 60 deg visibility test)."""
    rng = np.random.default_rng(11)
    pts = rng.uniform([-4, -4, 0], [4, 4, 2.5], size=(400, 3))
    poses = rng.uniform([-2, -2, -math.pi], [2, 2, math.pi], size=(15, 3))
    W = world_from_cameras(poses, CAM)
    now = world_from_cameras(np.array([[0.1, -0.2, 0.3]]), CAM)[0]
    for angle in (20.0, 60.0):
        cfg = N3DConfig(max_view_angle_deg=angle)
        got = predict_n3d(pts, W, CAM, cfg, world_from_camera_now=now)
        for j in range(15):
            seen = [bool(x) for x in np.atleast_2d(visible_mask(pts, W[j], CAM))[0]]
            n = 0
            for p, ok in zip(pts, seen):
                a, b = p - now[:3, 3], p - W[j][:3, 3]
                ang = math.degrees(math.acos(np.clip(a @ b / np.linalg.norm(a) / np.linalg.norm(b), -1, 1)))
                n += ok and ang <= angle
            assert got[j] == n
        assert got.sum() < predict_n3d(pts, W, CAM).sum()  # the rule removes points on these random poses


def test_viewing_ray_rule_drops_a_point_seen_from_the_side_and_needs_the_current_pose():
    pts = np.array([[2.0, 0.0, 0.3]])
    now = cam_at()  # looking along +x at the point, 2 m away
    side = world_from_cameras(np.array([[2.0, -2.0, math.pi / 2]]), CAM)  # 90 deg around the point: same pixel row
    assert predict_n3d(pts, side, CAM).tolist() == [1]
    cfg = N3DConfig(max_view_angle_deg=60.0)
    assert predict_n3d(pts, side, CAM, cfg, world_from_camera_now=now).tolist() == [0]
    assert predict_n3d(pts, now, CAM, cfg, world_from_camera_now=now).tolist() == [1]
    with pytest.raises(InvalidInputError, match="world_from_camera_now"):
        predict_n3d(pts, side, CAM, cfg)
    for bad in (0, 90, -5, True, float("nan")):
        with pytest.raises(ConfigError):
            N3DConfig(max_view_angle_deg=bad)
