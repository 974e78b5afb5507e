"""Tests of core.alignment: Umeyama, planar Umeyama, ATE."""

import math

import numpy as np
import pytest

from splam_filter.core.alignment import (
    RunningRotationAverage,
    RunningUmeyama,
    Sim3,
    ate_rmse,
    project_to_so3,
    rotation_angle_rad,
    rotation_average,
    umeyama,
    umeyama_planar,
)
from splam_filter.core.errors import InvalidInputError


def random_rotation(rng):
    return project_to_so3(rng.normal(size=(3, 3)))


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


@pytest.mark.parametrize("seed", range(5))
def test_umeyama_recovers_random_sim3(seed):
    rng = np.random.default_rng(seed)
    T = Sim3(float(rng.uniform(0.1, 10)), random_rotation(rng), rng.normal(size=3) * 5)
    src = rng.normal(size=(50, 3))
    dst = T.apply(src) + rng.normal(scale=1e-3, size=(50, 3))
    est = umeyama(src, dst)
    assert est.scale == pytest.approx(T.scale, rel=1e-2)
    assert rotation_angle_rad(est.R.T @ T.R) < 1e-2
    assert np.allclose(est.t, T.t, atol=0.05 * max(1, T.scale))


def test_umeyama_without_scale_keeps_unit_scale():
    rng = np.random.default_rng(1)
    T = Sim3(1.0, random_rotation(rng), [1, 2, 3])
    src = rng.normal(size=(20, 3))
    est = umeyama(src, T.apply(src), with_scale=False)
    assert est.scale == 1.0
    assert np.allclose(est.matrix(), T.matrix(), atol=1e-9)


def test_sim3_inverse_compose_and_matrix():
    rng = np.random.default_rng(2)
    a = Sim3(2.5, random_rotation(rng), rng.normal(size=3))
    b = Sim3(0.3, random_rotation(rng), rng.normal(size=3))
    p = rng.normal(size=(10, 3))
    assert np.allclose(a.inverse().apply(a.apply(p)), p)
    assert np.allclose((a @ b).apply(p), a.apply(b.apply(p)))
    ph = np.c_[p, np.ones(10)]
    assert np.allclose((ph @ a.matrix().T)[:, :3], a.apply(p))
    assert np.allclose(Sim3.from_matrix(a.matrix()).matrix(), a.matrix())


def test_sim3_rejects_bad_input():
    with pytest.raises(InvalidInputError):
        Sim3(-1.0, np.eye(3), np.zeros(3))
    with pytest.raises(InvalidInputError):
        Sim3(1.0, np.diag([1.0, 1.0, -1.0]), np.zeros(3))
    with pytest.raises(InvalidInputError):
        umeyama(np.zeros((5, 3)), np.zeros((5, 3)))
    with pytest.raises(InvalidInputError):
        umeyama(np.zeros((5, 2)), np.zeros((5, 2)))


@pytest.mark.parametrize("seed", range(4))
def test_umeyama_planar_recovers_yaw_on_a_straight_line(seed):
    rng = np.random.default_rng(seed)
    # the source frame's "up" is its -y axis (a camera frame); map it to world +z
    R_up = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])  # maps (0,-1,0) to (0,0,1)
    R = rot_z(rng.uniform(-math.pi, math.pi)) @ R_up
    T = Sim3(float(rng.uniform(0.5, 4)), R, rng.normal(size=3))
    # straight line in the source frame, perpendicular to up
    d = np.array([1.0, 0.0, 0.3])
    src = np.outer(np.linspace(0, 2, 30), d)
    dst = T.apply(src) + rng.normal(scale=1e-3, size=src.shape)
    est = umeyama_planar(src, dst, up_src=(0, -1, 0))
    assert rotation_angle_rad(est.R.T @ T.R) < 2e-2
    assert est.scale == pytest.approx(T.scale, rel=1e-2)
    assert np.allclose(est.apply(src), dst, atol=1e-2)


def test_umeyama_planar_matches_umeyama_when_constraint_holds():
    rng = np.random.default_rng(7)
    T = Sim3(1.7, rot_z(0.8), [1, -2, 0.5])
    src = rng.normal(size=(40, 3))
    dst = T.apply(src) + rng.normal(scale=1e-2, size=src.shape)
    a = umeyama(src, dst)
    b = umeyama_planar(src, dst, up_src=(0, 0, 1))
    assert rotation_angle_rad(a.R.T @ b.R) < 1e-2
    assert a.scale == pytest.approx(b.scale, rel=1e-2)


def test_ate_is_zero_for_a_similar_copy_and_grows_with_noise():
    rng = np.random.default_rng(3)
    gt = np.cumsum(rng.normal(size=(100, 3)), axis=0)
    T = Sim3(0.2, random_rotation(rng), [3, 2, 1])
    est = T.inverse().apply(gt)
    assert ate_rmse(est, gt).rmse_m < 1e-9
    noisy = est + rng.normal(scale=0.5, size=est.shape)  # est is 5x gt: 0.1 m per axis
    r = ate_rmse(noisy, gt)
    assert 0.12 < r.rmse_m < 0.22  # ~0.1 * sqrt(3)
    assert r.aligned.shape == gt.shape
    # without scale correction the error is large
    assert ate_rmse(est, gt, align="se3").rmse_m > 1.0
    assert ate_rmse(gt, gt, align="none").rmse_m == 0.0
    with pytest.raises(InvalidInputError):
        ate_rmse(est, gt, align="bogus")


def test_rotation_average_of_noisy_copies():
    rng = np.random.default_rng(4)
    R = random_rotation(rng)
    from_noise = []
    for _ in range(50):
        w = rng.normal(scale=0.02, size=3)
        th = np.linalg.norm(w)
        k = w / th
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        from_noise.append((np.eye(3) + math.sin(th) * K + (1 - math.cos(th)) * K @ K) @ R)
    assert rotation_angle_rad(rotation_average(from_noise).T @ R) < 0.01


def test_running_umeyama_equals_the_batch_solution_far_from_the_origin():
    rng = np.random.default_rng(3)
    true = Sim3(2.5, random_rotation(rng), [1e3, -2e3, 5e2])  # large offsets: the moments are kept relative
    x = rng.normal(size=(500, 3)) * [3.0, 2.0, 0.1] + [4e3, 1e3, 0.0]
    y = true.apply(x) + rng.normal(scale=0.01, size=x.shape)
    run = RunningUmeyama()
    for i in range(len(x)):
        run.add(x[i], y[i])
        if i in (5, 50, 499):
            a, b = run.solve(), umeyama(x[: i + 1], y[: i + 1])
            assert abs(a.scale - b.scale) < 1e-6 * b.scale
            assert np.allclose(a.R, b.R, atol=1e-7) and np.allclose(a.t, b.t, atol=1e-4)
    assert np.allclose(run.src_extent, np.ptp(x, axis=0))
    with pytest.raises(InvalidInputError):
        RunningUmeyama().solve()
    with pytest.raises(InvalidInputError, match="finite"):
        run.add([np.nan, 0, 0], [0, 0, 0])
    same = RunningUmeyama()
    for _ in range(3):
        same.add([1.0, 2.0, 3.0], [0.0, 0.0, 0.0])
    with pytest.raises(InvalidInputError, match="coincide"):
        same.solve()


def test_running_rotation_average_equals_the_batch_mean():
    rng = np.random.default_rng(4)
    base = random_rotation(rng)
    Rs = np.array([project_to_so3(base + 0.1 * rng.normal(size=(3, 3))) for _ in range(40)])
    run = RunningRotationAverage()
    for R in Rs:
        run.add(R)
    assert np.allclose(run.mean(), rotation_average(Rs), atol=1e-12)
    with pytest.raises(InvalidInputError):
        RunningRotationAverage().mean()


def test_local_scales_see_a_scale_that_collapses_and_not_a_steady_one():
    from splam_filter.core.alignment import local_scales, scale_drift

    gt = np.column_stack([np.linspace(0.0, 3.0, 301), np.zeros(301), np.zeros(301)])
    steady = 0.2 * gt + np.array([1.0, 2.0, 3.0])  # one unknown scale (5) and an offset: no drift
    s = local_scales(steady, gt, 0.5)
    assert s.size == 6 and np.allclose(s, 5.0)
    assert scale_drift(steady, gt) == pytest.approx(1.0)
    # the estimate's step length shrinks from 1 to 1/3 of the truth over the drive (own SLAM on training:default
    # went from ~2 to ~6.3 within 7 s): segment scales rise from 1 towards 3
    k = np.linspace(1.0, 1.0 / 3.0, 300)
    collapsing = np.vstack([[0.0, 0.0, 0.0], np.cumsum(np.column_stack([0.01 * k, np.zeros(300), np.zeros(300)]), axis=0)])
    d = scale_drift(collapsing, gt, 0.5)
    assert 2.0 < d < 3.0
    assert scale_drift(steady[:40], gt[:40]) is None  # 0.39 m: no segment
    with pytest.raises(InvalidInputError):
        local_scales(steady, gt[:-1])
