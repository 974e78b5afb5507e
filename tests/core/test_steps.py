"""Step cutting, step features and the scorer input (splam_filter.core.steps)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from splam_filter.core.errors import InvalidInputError
from splam_filter.core.steps import HeadingMode, StepBatch, heading_changes, next_step, step_features
from splam_filter.core.types import CameraModel, Direction, Pose2D, Trajectory, camera_mount, wrap_angle

CAM = CameraModel.from_fovy(640, 480, 60.0, camera_mount(0.0, 0.0, 0.3))  # hfov = 2*atan(320/415.7) ~ 75 deg


def cam_at(x=0.0, y=0.0, yaw=0.0):
    return Pose2D(x, y, yaw).world_from_base() @ CAM.base_from_camera_matrix()

def straight(n=41, length=4.0, yaw=0.0, direction=1):
    s = np.linspace(0, length, n)
    P = np.column_stack([direction * s * math.cos(yaw), direction * s * math.sin(yaw), np.full(n, yaw)])
    return Trajectory(np.linspace(0, 10, n), P, np.full(n, direction))


def _trusted(t, poses, direction):
    """Trajectory._trusted of fresh C-contiguous read-only copies (it takes its arrays as they are)."""
    arrays = (np.array(t, dtype=float), np.array(poses, dtype=float), np.array(direction, dtype=np.int8))
    for a in arrays:
        a.setflags(write=False)
    return Trajectory._trusted(*arrays)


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


TR = Trajectory([0.0, 1.0], [[0, 0, 0], [1, 0, 0]], [1, 1])


def test_a_step_batch_is_validated_and_is_a_sequence_of_steps():
    b = StepBatch([1, -1], [0.1, 0.2], [3, 4], trajectories=[TR, None])
    assert len(b) == 2 and b.direction.dtype == np.int8 and b.n3d.dtype == np.int64
    assert not b.n3d.flags.writeable and np.isnan(b.end_poses).all() and np.isnan(b.length_m).all()
    assert [(s.direction, s.n3d, s.trajectory) for s in b] == [(Direction.FORWARD, 3, TR), (Direction.BACKWARD, 4, None)]
    assert b[-1] is b[1] and b.trajectory(0) is TR and b.n3d_config is None
    built = []
    lazy = StepBatch([1], [0.0], [0], trajectories=lambda i: built.append(i) or TR)
    assert built == [] and lazy.trajectory(0) is TR and lazy.trajectory(0) is TR and built == [0]
    for bad in (dict(direction=[0]), dict(n3d=[-1]), dict(n3d=[1.5]), dict(heading_change_rad=[np.nan])):
        kw = {"direction": [1], "heading_change_rad": [0.0], "n3d": [1], **bad}
        with pytest.raises(InvalidInputError):
            StepBatch(kw["direction"], kw["heading_change_rad"], kw["n3d"])
    with pytest.raises(InvalidInputError):
        StepBatch([1, 1], [0.0], [1, 1])
    with pytest.raises(InvalidInputError):
        StepBatch([1], [0.0], [1], trajectories=[TR, TR])
