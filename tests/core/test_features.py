import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.core.features import N3DConfig, predict_n3d, visible_mask, world_from_cameras
from splam_filter.core.steps import HeadingMode, heading_changes, next_step, step_features
from splam_filter.core.types import CameraModel, Direction, Pose2D, Trajectory, camera_mount, wrap_angle

CAM = CameraModel.from_fovy(640, 480, 60.0, camera_mount(0.0, 0.0, 0.3))  # hfov = 2*atan(320/415.7) ~ 75 deg


def straight(n=41, length=4.0, yaw=0.0, direction=1):
    s = np.linspace(0, length, n)
    P = np.column_stack([direction * s * math.cos(yaw), direction * s * math.sin(yaw), np.full(n, yaw)])
    return Trajectory(np.linspace(0, 10, n), P, np.full(n, direction))


def _trusted(t, poses, direction):
    """Trajectory._trusted of fresh C-contiguous copies (it takes its arrays as they are)."""
    return Trajectory._trusted(np.ascontiguousarray(t, dtype=float), np.ascontiguousarray(poses, dtype=float),
                               np.ascontiguousarray(direction, dtype=np.int8))


def test_trusted_trajectory_equals_validated_one():
    tr = straight()
    u = _trusted(tr.t_s, tr.poses, tr.direction)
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


# ------------------------------------------------ fast paths equal the reference computations
def _reference_next_step(traj, L):
    """The array-based cut (the earlier implementation): the reference for the scalar scan."""
    d = traj.direction
    n = len(traj)
    change = np.flatnonzero(d[:-1] != d[0])
    k = int(change[0]) if change.size else n - 1
    s = traj.arc_length_m()
    if s[k] <= L:
        j_end, frac = k, None
    else:
        j = int(np.searchsorted(s, L, side="left"))
        j_end, frac = (j, None) if s[j] == L else (j - 1, (L - s[j - 1]) / (s[j] - s[j - 1]))
    if frac is None:
        if j_end == n - 1:
            return traj
        return _trusted(traj.t_s[: j_end + 1], traj.poses[: j_end + 1],
                                     np.concatenate([d[:j_end], [d[j_end - 1]]]))
    p0, p1 = traj.poses[j_end], traj.poses[j_end + 1]
    cut = [p0[0] + frac * (p1[0] - p0[0]), p0[1] + frac * (p1[1] - p0[1]),
           float(wrap_angle(p0[2] + frac * float(wrap_angle(p1[2] - p0[2]))))]
    t_cut = traj.t_s[j_end] + frac * (traj.t_s[j_end + 1] - traj.t_s[j_end])
    # not validated: with a cut a rounding error past a sample this reference repeats the sample's time
    return _trusted(np.append(traj.t_s[: j_end + 1], t_cut), np.vstack([traj.poses[: j_end + 1], cut]),
                                 np.append(d[: j_end + 1], d[j_end]))


def _random_trajectory(rng, n, spacing_m):
    """Wiggly, sometimes reversing, sometimes rotating in place, with samples exactly 0.5 m apart now and then."""
    yaw = np.cumsum(rng.normal(0, 0.2, n)) + rng.uniform(-3, 3)
    step = rng.uniform(0, 2 * spacing_m, n - 1)
    step[rng.random(n - 1) < 0.1] = 0.0  # in-place rotations
    if rng.random() < 0.3:
        step[:] = 0.5  # cuts that land exactly on samples
    dirs = np.ones(n, dtype=int)
    if n > 2 and rng.random() < 0.5:
        dirs[int(rng.integers(1, n - 1)):] = -1  # one cusp
    xy = np.zeros((n, 2))
    xy[1:] = np.cumsum(dirs[:-1, None] * step[:, None] * np.column_stack([np.cos(yaw[:-1]), np.sin(yaw[:-1])]), axis=0)
    t = np.cumsum(rng.uniform(0.01, 0.2, n))
    return Trajectory(t, np.column_stack([xy + rng.uniform(-5, 5, 2), wrap_angle(yaw)]), dirs)


def test_scalar_cut_equals_the_array_reference():
    from splam_filter.core.steps import cut_step

    rng = np.random.default_rng(11)
    for _ in range(300):
        n = int(rng.choice([2, 3, 10, 40, 200, 900]))
        tr = _random_trajectory(rng, n, float(rng.choice([0.005, 0.05, 0.3])))
        L = float(rng.choice([0.3, 1.0, 2.5, 1000.0]))
        got, ref = next_step(tr, L), _reference_next_step(tr, L)
        assert (got is tr) == (ref is tr)
        for a, b in ((got.t_s, ref.t_s), (got.poses, ref.poses)):
            assert a.shape == b.shape and a.dtype == b.dtype and not a.flags.writeable
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
        assert got.direction.dtype == np.int8 and np.array_equal(got.direction, ref.direction)
        Trajectory(got.t_s, got.poses, got.direction)  # valid by the validating constructor (time strictly increasing)
        # the features of the scan equal those of the cut trajectory, computed by the array path
        c = cut_step(tr, L)
        f = c.batch(None, None)
        (g,) = step_features([ref, ref], None, None)[:1]
        assert f.record(0).direction is g.direction
        for name in ("heading_change_rad", "end_heading_change_rad", "max_heading_deviation_rad", "length_m",
                     "duration_s"):
            assert getattr(f.record(0), name) == pytest.approx(getattr(g, name), abs=1e-9), name
        np.testing.assert_allclose(f.end_poses[0], ref.poses[-1], atol=1e-12)
        assert c.trajectory() is c.trajectory()  # built once


def test_single_step_table_equals_the_batch_table():
    from splam_filter.core.features import PreparedPoints
    from splam_filter.core.steps import feature_table

    rng = np.random.default_rng(5)
    pts = rng.uniform([-8, -8, 0], [8, 8, 2.5], size=(700, 3))
    for k in range(60):
        tr = _random_trajectory(rng, int(rng.choice([5, 50, 300])), 0.05)  # 300 > the scalar loop's limit
        mode = HeadingMode.END if k % 2 else HeadingMode.MAX_DEVIATION
        one = feature_table([tr], pts, CAM, heading_mode=mode)
        two = feature_table([tr, tr], pts, CAM, heading_mode=mode)
        pp = PreparedPoints(pts, cam_at(*tr.poses[0])[:3, 3])
        prep = feature_table([tr], pts, CAM, heading_mode=mode, prepared=pp)
        for f in (one, prep):
            assert len(f) == 1 and f.direction.dtype == np.int8 and f.n3d.dtype == np.int64
            for name in ("direction", "n3d"):
                assert getattr(f, name)[0] == getattr(two, name)[0], name
            for name in ("heading_change_rad", "end_heading_change_rad", "max_heading_deviation_rad", "length_m",
                         "duration_s"):
                assert getattr(f, name)[0] == pytest.approx(getattr(two, name)[0], abs=1e-9), name
            np.testing.assert_allclose(f.end_poses, two.end_poses[:1], atol=1e-12)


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


def test_a_cut_batch_builds_its_trajectory_on_first_read():
    from splam_filter.core.steps import StepBatch, cut_step

    tr = straight(n=41, length=4.0)
    c = cut_step(tr, 1.0)
    assert c._trajectory is None
    b = c.batch(None, None)
    assert isinstance(b, StepBatch) and len(b) == 1 and c._trajectory is None
    assert b.n3d_config is None  # no perception: N3D 0, predicted with nothing
    assert b.trajectory(0) is b.trajectory(-1) is c.trajectory() and b.trajectories == (c.trajectory(),)
    assert b[0].trajectory is c.trajectory() and [s.n3d for s in b] == [0]
    assert c.trajectory().length_m == pytest.approx(1.0)
    with pytest.raises(IndexError):
        b[1]
    with pytest.raises(IndexError):
        b.trajectory(1)


def test_camera_constants_are_cached_by_camera_value_not_identity():
    from splam_filter.core.features import _camera_rows, _camera_rows_cached

    twin = CameraModel.from_fovy(640, 480, 60.0, camera_mount(0.0, 0.0, 0.3))
    assert twin == CAM and twin is not CAM
    _camera_rows_cached.cache_clear()
    assert _camera_rows(CAM, 0.0) == _camera_rows(twin, 0.0)
    assert _camera_rows_cached.cache_info().hits == 1  # equal cameras share one entry; nothing keyed by id()
    other = CameraModel.from_fovy(320, 240, 60.0, camera_mount(0.0, 0.0, 0.3))
    assert _camera_rows(other, 0.0) != _camera_rows(CAM, 0.0)


def test_a_cut_a_rounding_error_past_a_sample_keeps_time_strictly_increasing():
    tr = Trajectory([1.0, 2.0, 3.0], [[0, 0, 0], [1.0 - 2 ** -53, 0, 0], [2.0, 0, 0]], [1, 1, 1])
    st_ = next_step(tr, 1.0)  # frac ~1e-16: t0 + frac * (t1 - t0) rounds to t0
    assert len(st_) == 3 and st_.t_s[-1] > st_.t_s[-2]
    Trajectory(st_.t_s, st_.poses, st_.direction)
    assert st_.length_m == pytest.approx(1.0)
    # the same on a densely sampled step (the array path of the scan): 50 samples in place, then the cut
    x = np.concatenate([np.zeros(50), [1.0 - 2 ** -53, 2.0]])
    tr = Trajectory(1.0 + np.arange(52.0), np.column_stack([x, np.zeros(52), np.zeros(52)]), np.ones(52))
    st_ = next_step(tr, 1.0)
    assert len(st_) == 52 and st_.t_s[-1] > st_.t_s[-2]
    Trajectory(st_.t_s, st_.poses, st_.direction)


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
