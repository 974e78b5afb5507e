"""Tests of the vectorised windowed bundle adjustment against a plain dense Levenberg-Marquardt step."""

import numpy as np
import pytest

from splam_filter.slam.own_ba import bundle_adjust, so3_exp

K = np.array([[200.0, 0.0, 160.0], [0.0, 200.0, 120.0], [0.0, 0.0, 1.0]])
HUBER_PX = 2.0


def _pose(rvec, t):
    T = np.eye(4)
    T[:3, :3] = so3_exp(np.asarray(rvec, float))
    T[:3, 3] = t
    return T


def _problem(seed, duplicate):
    """5 cameras (first two fixed) looking at 40 points 4-8 m ahead; every camera sees every point."""
    rng = np.random.default_rng(seed)
    poses = [_pose(rng.normal(0, 0.05, 3), [0.3 * i, rng.normal(0, 0.05), rng.normal(0, 0.05)]) for i in range(5)]
    fixed = np.array([True, True, False, False, False])
    X = np.c_[rng.uniform(-2, 3, 40), rng.uniform(-1.5, 1.5, 40), rng.uniform(4, 8, 40)]
    obs_pose = np.repeat(np.arange(5), 40)
    obs_point = np.tile(np.arange(40), 5)
    uv = np.concatenate([(K @ (T[:3, :3] @ X[obs_point[obs_pose == i]].T + T[:3, 3:])).T for i, T in enumerate(poses)])
    uv = uv[:, :2] / uv[:, 2:]
    if duplicate:  # free pose 3 sees point 7 twice: the (point, pose) block of W must accumulate
        obs_pose = np.r_[obs_pose, 3]
        obs_point = np.r_[obs_point, 7]
        uv = np.r_[uv, uv[(obs_pose[:-1] == 3) & (obs_point[:-1] == 7)] + [0.7, -0.4]]
    return poses, fixed, X, obs_pose, obs_point, uv


def _residuals(poses, X, obs_pose, obs_point, uv):
    out = np.empty((len(obs_pose), 2))
    for n, (i, j) in enumerate(zip(obs_pose, obs_point)):
        Xc = poses[i][:3, :3] @ X[j] + poses[i][:3, 3]
        out[n] = K[0, 0] * Xc[0] / Xc[2] + K[0, 2] - uv[n, 0], K[1, 1] * Xc[1] / Xc[2] + K[1, 2] - uv[n, 1]
    return out.reshape(-1)


def _apply(poses, fixed, X, delta):
    """Left perturbation of the free poses (R <- exp(w) R, t <- t + dt) and additive point update."""
    free = np.flatnonzero(~fixed)
    out = [T.copy() for T in poses]
    for k, i in enumerate(free):
        out[i][:3, :3] = so3_exp(delta[6 * k:6 * k + 3]) @ poses[i][:3, :3]
        out[i][:3, 3] = poses[i][:3, 3] + delta[6 * k + 3:6 * k + 6]
    return out, X + delta[6 * free.size:].reshape(-1, 3)


def _dense_lm_step(poses, fixed, X, obs_pose, obs_point, uv, lam):
    """One LM step on the full damped normal equations, Jacobian by central differences."""
    n_par = 6 * int((~fixed).sum()) + X.size
    r0 = _residuals(poses, X, obs_pose, obs_point, uv)
    J = np.empty((r0.size, n_par))
    h = 1e-6
    for p in range(n_par):
        d = np.zeros(n_par)
        d[p] = h
        rp = _residuals(*_apply(poses, fixed, X, d), obs_pose, obs_point, uv)
        rm = _residuals(*_apply(poses, fixed, X, -d), obs_pose, obs_point, uv)
        J[:, p] = (rp - rm) / (2 * h)
    e = np.linalg.norm(r0.reshape(-1, 2), axis=1)
    w = np.repeat(np.where(e <= HUBER_PX, 1.0, HUBER_PX / np.maximum(e, 1e-12)), 2)
    H = J.T @ (w[:, None] * J)
    b = J.T @ (w * r0)
    damp = lam * np.diag(H)
    damp[6 * int((~fixed).sum()):] += 1e-9  # the point blocks carry a tiny ridge
    return _apply(poses, fixed, X, np.linalg.solve(H + np.diag(damp), -b))


@pytest.mark.parametrize("duplicate", [False, True])
def test_one_iteration_matches_dense_lm_step(duplicate):
    rng = np.random.default_rng(1)
    poses, fixed, X, obs_pose, obs_point, uv = _problem(3, duplicate)
    uv = uv + rng.normal(0, 0.3, uv.shape)
    uv[::17] += 15.0  # a few outliers so that Huber weights below 1 take part
    start = [T.copy() for T in poses]
    for i in np.flatnonzero(~fixed):
        start[i] = _pose(rng.normal(0, 0.01, 3), [0.0, 0.0, 0.0]) @ poses[i]
        start[i][:3, 3] += rng.normal(0, 0.03, 3)
    X0 = X + rng.normal(0, 0.05, X.shape)
    # shuffle the observations: the implementation must not rely on their order
    perm = rng.permutation(len(obs_pose))
    obs_pose, obs_point, uv = obs_pose[perm], obs_point[perm], uv[perm]

    ref_poses, ref_X = _dense_lm_step(start, fixed, X0, obs_pose, obs_point, uv, lam=1e-3)
    ref_cost0 = _residuals(start, X0, obs_pose, obs_point, uv)
    got_poses, got_X, err = bundle_adjust(K, start, fixed, X0, obs_pose, obs_point, uv, HUBER_PX, 1)

    assert max(np.abs(a - b).max() for a, b in zip(got_poses, ref_poses)) < 1e-8
    assert np.abs(got_X - ref_X).max() < 1e-7
    assert not np.allclose(got_X, X0)  # a step was taken (the first try was accepted)
    np.testing.assert_allclose(err, np.linalg.norm(_residuals(got_poses, got_X, obs_pose, obs_point, uv).reshape(-1, 2),
                                                   axis=1), atol=1e-9)
    assert np.linalg.norm(err) < np.linalg.norm(ref_cost0)
    for i in np.flatnonzero(fixed):
        np.testing.assert_array_equal(got_poses[i], start[i])


@pytest.mark.parametrize("duplicate", [False, True])
def test_noise_free_problem_recovers_the_truth(duplicate):
    rng = np.random.default_rng(2)
    poses, fixed, X, obs_pose, obs_point, uv = _problem(4, duplicate=False)
    if duplicate:  # an exact second observation keeps the optimum at the truth
        obs_pose, obs_point, uv = np.r_[obs_pose, 4], np.r_[obs_point, 11], np.r_[uv, uv[4 * 40 + 11:4 * 40 + 12]]
    start = [T.copy() for T in poses]
    for i in np.flatnonzero(~fixed):
        start[i] = _pose(rng.normal(0, 0.01, 3), rng.normal(0, 0.03, 3)) @ poses[i]
    X0 = X + rng.normal(0, 0.05, X.shape)
    got_poses, got_X, err = bundle_adjust(K, start, fixed, X0, obs_pose, obs_point, uv, HUBER_PX, 30)
    assert err.max() < 1e-6
    assert max(np.abs(a - b).max() for a, b in zip(got_poses, poses)) < 1e-6
    assert np.abs(got_X - X).max() < 1e-5


def test_all_poses_fixed_moves_only_points():
    poses, _, X, obs_pose, obs_point, uv = _problem(5, duplicate=False)
    fixed = np.ones(5, bool)
    X0 = X + np.random.default_rng(3).normal(0, 0.05, X.shape)
    got_poses, got_X, err = bundle_adjust(K, poses, fixed, X0, obs_pose, obs_point, uv, HUBER_PX, 20)
    for a, b in zip(got_poses, poses):
        np.testing.assert_array_equal(a, b)
    assert np.abs(got_X - X).max() < 1e-6
    assert err.max() < 1e-6
