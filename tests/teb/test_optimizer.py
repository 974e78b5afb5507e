"""TEB optimiser: kinematics, limits, clearance, time, warm start."""

from __future__ import annotations

import math

import numpy as np
import pytest

from splam_filter.core.errors import ConfigError, SolverFailedError
from splam_filter.core.types import OccupancyGrid, wrap_angle
from splam_filter.teb import TebConfig, TebOptimizer


@pytest.fixture(scope="module")
def opt():
    return TebOptimizer(TebConfig(n_poses=20))


def straight(x0, x1, n=30, yaw=0.0):
    return np.column_stack([np.linspace(x0, x1, n), np.zeros(n), np.full(n, yaw)])


def kinematics(traj):
    P, t = traj.poses, traj.t_s
    d = np.diff(P[:, :2], axis=0)
    dt = np.diff(t)
    thm = P[:-1, 2] + 0.5 * wrap_angle(np.diff(P[:, 2]))
    v = (d[:, 0] * np.cos(thm) + d[:, 1] * np.sin(thm)) / dt
    lat = (-d[:, 0] * np.sin(thm) + d[:, 1] * np.cos(thm)) / dt
    w = wrap_angle(np.diff(P[:, 2])) / dt
    return v, lat, w, dt


def test_config_validation():
    with pytest.raises(ConfigError):
        TebConfig(n_poses=2)
    with pytest.raises(ConfigError):
        TebConfig(dt_min=1.0, dt_max=0.5)
    with pytest.raises(ConfigError):
        TebConfig(max_vel_x=0.0)


def test_forward_band_respects_limits_and_kinematics(opt):
    c = opt.config
    opt.reset()
    r = opt.optimize(straight(0.0, 2.0), None, start_velocity=(0.0, 0.0))
    v, lat, w, dt = kinematics(r.trajectory)
    assert np.all(np.diff(r.trajectory.t_s) > 0)
    assert np.allclose(r.trajectory.poses[0], [0, 0, 0]) and np.allclose(r.trajectory.poses[-1], [2, 0, 0], atol=1e-6)
    assert v.max() <= c.max_vel_x + 1e-4 and v.min() >= -1e-4
    assert np.abs(lat).max() < 0.01
    assert np.abs(w).max() <= c.max_vel_theta + 1e-4
    acc = np.diff(v) / (0.5 * (dt[1:] + dt[:-1]))
    assert np.abs(acc).max() <= c.acc_lim_x + 1e-3
    # time-optimal: most of the band at (close to) the speed limit; 2 m at 0.4 m/s is 5 s plus ramps
    assert 5.0 < r.trajectory.duration_s < 8.0
    assert (r.trajectory.direction == 1).all()


def test_backward_band_uses_the_backward_limit(opt):
    c = opt.config
    opt.reset()
    r = opt.optimize(straight(0.0, -1.0), None, start_velocity=(0.0, 0.0))
    v, lat, _, _ = kinematics(r.trajectory)
    assert v.min() >= -c.max_vel_x_backwards - 1e-4
    assert v.min() < -0.15  # it does reach close to the backward limit
    assert (r.trajectory.direction[:-1] == -1).all()
    assert np.abs(lat).max() < 0.01
    # headings stay along the motion axis (backing up, not turning round)
    assert np.abs(wrap_angle(r.trajectory.poses[:, 2])).max() < 0.1


def test_headings_follow_a_curve(opt):
    opt.reset()
    s = np.linspace(0, math.pi / 2, 40)
    path = np.column_stack([1.5 * np.sin(s), 1.5 * (1 - np.cos(s)), s])
    r = opt.optimize(path, None)
    _, lat, w, _ = kinematics(r.trajectory)
    assert np.abs(lat).max() < 0.01
    assert np.abs(w).max() <= opt.config.max_vel_theta + 1e-4
    P = r.trajectory.poses
    chord = np.arctan2(np.diff(P[:, 1]), np.diff(P[:, 0]))
    mean_heading = P[:-1, 2] + 0.5 * wrap_angle(np.diff(P[:, 2]))
    assert np.abs(wrap_angle(chord - mean_heading)).max() < 0.05


def test_keeps_clearance_from_an_obstacle_on_the_path(opt):
    opt.reset()
    occ = np.zeros((40, 60), dtype=bool)  # 6 m x 4 m, origin (-1, -2)
    occ[20, 22] = True  # one cell at x in [1.2, 1.3), y in [0, 0.1)
    grid = OccupancyGrid(occ, 0.1, (-1.0, -2.0))
    r = opt.optimize(straight(0.0, 2.5), grid)
    assert r.min_clearance_m >= opt.config.min_obstacle_dist_m - 0.02
    d = np.hypot(r.trajectory.poses[:, 0] - 1.25, r.trajectory.poses[:, 1] - 0.05) - 0.05
    assert d.min() >= opt.config.min_obstacle_dist_m - 0.02
    # without the obstacle the band stays on the straight line
    opt.reset()
    r0 = opt.optimize(straight(0.0, 2.5), None)
    assert np.abs(r0.trajectory.poses[:, 1]).max() < 1e-3


def test_warm_start_gives_a_similar_answer_faster(opt):
    opt.reset()
    obs = np.array([[1.0, 0.15]])
    cold = opt.optimize(straight(0.0, 2.0), obs)
    warm = opt.optimize(straight(0.0, 2.0), obs, warm_start=True)
    assert not cold.warm and warm.warm
    assert np.abs(cold.trajectory.poses - warm.trajectory.poses).max() < 0.02
    assert abs(cold.trajectory.duration_s - warm.trajectory.duration_s) < 0.05
    assert warm.iterations <= cold.iterations
    # a slightly moved start still converges, warm
    path = straight(0.05, 2.0)
    moved = opt.optimize(path, obs, warm_start=True)
    assert moved.warm and np.allclose(moved.trajectory.poses[0], path[0])


def test_infeasible_horizon_raises_solver_failed():
    # 10 m in at most 19 * 0.1 s at 0.4 m/s is impossible with a fixed goal
    opt = TebOptimizer(TebConfig(n_poses=20, dt_max=0.1, dt_ref=0.1, ipopt_max_iter=50))
    with pytest.raises(SolverFailedError):
        opt.optimize(straight(0.0, 10.0), None)
