"""Tests of the Bernstein-curve planner (casadi/IPOPT)."""

import math

import numpy as np
import pytest

from splam_filter.bernstein import BernsteinConfig, BernsteinPlanner, basis
from splam_filter.core.errors import (
    ConfigError,
    GoalInvalidError,
    NoPathError,
    PlanningError,
    StartInvalidError,
)
from splam_filter.core.protocols import TrajectoryGenerator
from splam_filter.core.types import Goal, OccupancyGrid, PlanningRequest, Pose2D, wrap_angle

CFG = BernsteinConfig()


def _room(block=True):
    """10 m x 6 m room, 0.1 m cells; optional 1 m x 2 m block at x in [4.5, 5.5), y in [2, 4)."""
    occ = np.zeros((60, 100), dtype=bool)
    if block:
        occ[20:40, 45:55] = True
    return OccupancyGrid(occ, 0.1, (0.0, 0.0))


def _dist_to_rect(xy, x0, x1, y0, y1):
    dx = np.maximum.reduce([x0 - xy[:, 0], np.zeros(len(xy)), xy[:, 0] - x1])
    dy = np.maximum.reduce([y0 - xy[:, 1], np.zeros(len(xy)), xy[:, 1] - y1])
    return np.hypot(dx, dy)


def _dense_curvature(plan, n=4000):
    Q = plan.info["control_points"]
    deg = Q.shape[1] - 1
    t = np.linspace(0, 1, n)
    ks = []
    for seg in Q:
        d1 = basis.derivative_basis(deg, 1, t) @ seg
        d2 = basis.derivative_basis(deg, 2, t) @ seg
        ks.append(np.abs(basis.curvature(d1, d2)))
    return np.concatenate(ks)


@pytest.fixture(scope="module")
def planner():
    return BernsteinPlanner(CFG)


def _assert_trajectory_ok(plan, start, goal):
    tr = plan.trajectory
    assert np.all(np.diff(tr.t_s) > 0)
    np.testing.assert_allclose(tr.poses[0], [start.x, start.y, wrap_angle(start.yaw)], atol=1e-9)
    np.testing.assert_allclose(tr.poses[-1, :2], [goal.x, goal.y], atol=1e-6)
    steps = np.hypot(*np.diff(tr.poses[:, :2], axis=0).T)
    assert steps.max() <= CFG.sample_step_m + 1e-9


def test_is_a_trajectory_generator_with_repr(planner):
    assert isinstance(planner, TrajectoryGenerator)
    assert repr(planner) == "Bernstein(degree=7)"
    assert repr(BernsteinPlanner(BernsteinConfig(degree=9))) == "Bernstein(degree=9)"


def test_straight_goal_in_free_space(planner):
    s, g = Pose2D(1.0, 3.0, 0.0), Goal(6.0, 3.0)
    plan = planner.plan(PlanningRequest(s, g))
    _assert_trajectory_ok(plan, s, g)
    tr = plan.trajectory
    assert tr.length_m == pytest.approx(5.0, abs=1e-3)
    np.testing.assert_allclose(tr.poses[:, 1], 3.0, atol=1e-6)
    np.testing.assert_allclose(wrap_angle(tr.poses[:, 2]), 0.0, atol=1e-6)
    assert np.all(tr.direction == 1)
    assert tr.duration_s == pytest.approx(5.0 / CFG.speed_mps, rel=1e-6)
    assert plan.generator == "Bernstein(degree=7)"


def test_turning_goal_honours_curvature_and_goal_heading(planner):
    s, g = Pose2D(1.0, 1.0, 0.0), Goal(3.0, 3.5, yaw=math.pi / 2)
    plan = planner.plan(PlanningRequest(s, g, world=_room(block=False)))
    _assert_trajectory_ok(plan, s, g)
    assert abs(wrap_angle(plan.trajectory.poses[-1, 2] - math.pi / 2)) < 1e-6
    k = _dense_curvature(plan)
    assert k.max() <= CFG.max_curvature_per_m * (1 + 1e-6)
    assert plan.info["max_curvature_per_m"] <= CFG.max_curvature_per_m


def test_goal_to_the_side_without_heading(planner):
    s, g = Pose2D(2.0, 3.0, 0.0), Goal(2.0, 4.2)
    plan = planner.plan(PlanningRequest(s, g, world=_room(block=False)))
    _assert_trajectory_ok(plan, s, g)
    assert _dense_curvature(plan).max() <= CFG.max_curvature_per_m * (1 + 1e-6)


def test_start_heading_is_honoured(planner):
    s, g = Pose2D(2.0, 1.0, 0.7), Goal(5.0, 2.0)
    plan = planner.plan(PlanningRequest(s, g, world=_room(block=False)))
    P = plan.trajectory.poses
    assert P[0, 2] == pytest.approx(0.7)
    first = np.arctan2(P[1, 1] - P[0, 1], P[1, 0] - P[0, 0])
    assert abs(wrap_angle(first - 0.7)) < 0.05
    assert abs(wrap_angle(P[1, 2] - 0.7)) < 0.05


def test_obstacle_between_start_and_goal_is_cleared(planner):
    s, g = Pose2D(1.0, 3.0, 0.0), Goal(8.0, 3.0)
    plan = planner.plan(PlanningRequest(s, g, world=_room()))
    _assert_trajectory_ok(plan, s, g)
    xy = plan.trajectory.poses[:, :2]
    d = _dist_to_rect(xy, 4.5, 5.5, 2.0, 4.0)
    assert d.min() >= CFG.robot_radius_m
    # and the dense curve, not only the samples
    Q = plan.info["control_points"][0]
    dense = basis.basis_matrix(CFG.degree, np.linspace(0, 1, 5000)) @ Q
    assert _dist_to_rect(dense, 4.5, 5.5, 2.0, 4.0).min() >= CFG.robot_radius_m
    assert _dense_curvature(plan).max() <= CFG.max_curvature_per_m * (1 + 1e-6)


def test_backward_goal_drives_backward(planner):
    s, g = Pose2D(3.0, 3.0, 0.0), Goal(2.0, 3.3)
    plan = planner.plan(PlanningRequest(s, g, world=_room()))
    tr = plan.trajectory
    _assert_trajectory_ok(plan, s, g)
    assert np.all(tr.direction == -1)
    assert plan.info["direction"] == -1
    # the robot faces against its motion
    motion = np.diff(tr.poses[:, :2], axis=0)
    heading = np.column_stack([np.cos(tr.poses[:-1, 2]), np.sin(tr.poses[:-1, 2])])
    assert np.all(np.sum(motion * heading, axis=1) < 0)


def test_config_backward_forces_backward_and_forward_forces_forward():
    s, g = Pose2D(3.0, 3.0, 0.0), Goal(2.0, 3.3)
    fwd = BernsteinPlanner(BernsteinConfig(direction="forward"))
    plan = fwd.plan(PlanningRequest(s, Goal(2.5, 4.5), world=_room(block=False), time_budget_s=10.0))
    assert np.all(plan.trajectory.direction == 1)
    back = BernsteinPlanner(BernsteinConfig(direction="backward"))
    plan = back.plan(PlanningRequest(s, Goal(1.0, 3.0), world=_room(block=False)))
    assert np.all(plan.trajectory.direction == -1)


def test_invalid_start_and_goal(planner):
    grid = _room()
    with pytest.raises(StartInvalidError, match="collision"):
        planner.plan(PlanningRequest(Pose2D(5.0, 3.0, 0.0), Goal(8.0, 3.0), world=grid))
    with pytest.raises(StartInvalidError, match="outside"):
        planner.plan(PlanningRequest(Pose2D(-1.0, 3.0, 0.0), Goal(8.0, 3.0), world=grid))
    with pytest.raises(GoalInvalidError, match="collision"):
        planner.plan(PlanningRequest(Pose2D(1.0, 3.0, 0.0), Goal(4.4, 3.0), world=grid))
    with pytest.raises(GoalInvalidError, match="outside"):
        planner.plan(PlanningRequest(Pose2D(1.0, 3.0, 0.0), Goal(12.0, 3.0), world=grid))
    with pytest.raises(GoalInvalidError):
        planner.plan(PlanningRequest(Pose2D(1.0, 3.0, 0.0), Goal(1.0, 3.0)))


def test_enclosed_goal_raises_no_path(planner):
    occ = np.zeros((60, 100), dtype=bool)
    occ[20:40, 60:80] = True
    occ[25:35, 65:75] = False  # a hollow box; the goal inside
    grid = OccupancyGrid(occ, 0.1, (0.0, 0.0))
    with pytest.raises(NoPathError) as ei:
        planner.plan(PlanningRequest(Pose2D(1.0, 3.0, 0.0), Goal(7.0, 3.0), world=grid))
    assert ei.value.status.name == "NO_PATH"


def test_unreachable_with_one_curve_fails_typed_and_bounded():
    occ = np.zeros((60, 100), dtype=bool)
    occ[0:45, 48:52] = True  # a wall with a gap only at the top
    grid = OccupancyGrid(occ, 0.1, (0.0, 0.0))
    pl = BernsteinPlanner(BernsteinConfig(max_iter=60))
    with pytest.raises(PlanningError):
        pl.plan(PlanningRequest(Pose2D(2.0, 1.0, 0.0), Goal(8.0, 1.0), world=grid, time_budget_s=2.0))
    # ... and waypoints from a global planner get through the gap
    plan = pl.plan_through(Pose2D(2.0, 1.0, 0.0), [(5.0, 5.2)], Goal(8.0, 1.0), grid)
    xy = plan.trajectory.poses[:, :2]
    assert np.all(~grid.is_occupied(xy))
    assert np.min(_dist_to_rect(xy, 4.8, 5.2, 0.0, 4.5)) >= CFG.robot_radius_m
    assert plan.info["n_segments"] == 2
    # G1 at the waypoint: no heading jump along the trajectory
    dyaw = np.abs(wrap_angle(np.diff(plan.trajectory.poses[:, 2])))
    assert dyaw.max() < CFG.max_curvature_per_m * CFG.sample_step_m * 1.2 + 1e-3


def test_waypoint_in_collision_is_named():
    pl = BernsteinPlanner(CFG)
    with pytest.raises(GoalInvalidError, match="waypoint 0"):
        pl.plan_through(Pose2D(1.0, 3.0, 0.0), [(5.0, 3.0)], Goal(8.0, 3.0), _room())


def test_deterministic_on_fresh_planners_and_without_warm_start():
    req = PlanningRequest(Pose2D(1.0, 3.0, 0.0), Goal(8.0, 3.0), world=_room())
    a = BernsteinPlanner(CFG).plan(req).trajectory
    b = BernsteinPlanner(CFG).plan(req).trajectory
    np.testing.assert_array_equal(a.poses, b.poses)
    np.testing.assert_array_equal(a.t_s, b.t_s)
    cold = BernsteinPlanner(BernsteinConfig(warm_start=False))
    c1, c2 = cold.plan(req), cold.plan(req)
    np.testing.assert_array_equal(c1.trajectory.poses, c2.trajectory.poses)
    np.testing.assert_array_equal(c1.trajectory.poses, a.poses)
    assert not c2.info["warm_started"]


def test_warm_start_gives_the_same_answer():
    grid = _room()
    pl = BernsteinPlanner(CFG)
    req = PlanningRequest(Pose2D(1.0, 3.0, 0.0), Goal(8.0, 3.0), world=grid)
    first = pl.plan(req)
    again = pl.plan(req)
    assert not first.info["warm_started"] and again.info["warm_started"]
    assert again.info["iterations"] <= first.info["iterations"]
    np.testing.assert_allclose(again.trajectory.poses, first.trajectory.poses, atol=1e-5)
    # a slightly moved start is also warm-started and still valid
    moved = pl.plan(PlanningRequest(Pose2D(1.1, 3.05, 0.0), Goal(8.0, 3.0), world=grid))
    assert moved.info["warm_started"]
    assert _dist_to_rect(moved.trajectory.poses[:, :2], 4.5, 5.5, 2.0, 4.0).min() >= CFG.robot_radius_m
    # a different grid object is not
    other = pl.plan(PlanningRequest(Pose2D(1.1, 3.05, 0.0), Goal(8.0, 3.0), world=_room()))
    assert not other.info["warm_started"]
    pl.reset_warm_start()
    assert not pl.plan(req).info["warm_started"]


def test_unknown_cells_are_free(planner):
    occ = _room().occupied
    grid = OccupancyGrid(occ, 0.1, (0.0, 0.0), unknown=occ.copy())
    plan = planner.plan(PlanningRequest(Pose2D(1.0, 3.0, 0.0), Goal(8.0, 3.0), world=grid))
    np.testing.assert_allclose(plan.trajectory.poses[:, 1], 3.0, atol=1e-6)


@pytest.mark.parametrize(
    "kwargs",
    [dict(degree=3), dict(max_curvature_per_m=0.0), dict(robot_radius_m=-1.0), dict(direction="sideways"),
     dict(n_samples=2), dict(guess_offsets=()), dict(tol=float("nan")), dict(curvature_safety=0.7)],
)
def test_config_is_validated(kwargs):
    with pytest.raises(ConfigError):
        BernsteinConfig(**kwargs)


def test_planner_rejects_a_wrong_config_type():
    with pytest.raises(TypeError):
        BernsteinPlanner({"degree": 7})  # type: ignore[arg-type]


def test_random_requests_give_a_valid_plan_or_a_typed_error():
    """Seeded fuzz: every outcome is a valid curve (clearance, curvature, endpoints) or a PlanningError."""
    rng = np.random.default_rng(7)
    grid = _room()
    pl = BernsteinPlanner(BernsteinConfig(max_iter=60))  # bounded by iterations, not by time: deterministic
    ok = 0
    for _ in range(12):
        s = Pose2D(float(rng.uniform(0.5, 4.0)), float(rng.uniform(0.5, 5.5)), float(rng.uniform(-math.pi, math.pi)))
        g = Goal(float(rng.uniform(0.5, 9.5)), float(rng.uniform(0.5, 5.5)))
        try:
            plan = pl.plan(PlanningRequest(s, g, world=grid, time_budget_s=60.0))
        except PlanningError:
            continue
        ok += 1
        _assert_trajectory_ok(plan, s, g)
        Q = plan.info["control_points"]
        dense = np.vstack([basis.basis_matrix(CFG.degree, np.linspace(0, 1, 2000)) @ q for q in Q])
        assert _dist_to_rect(dense, 4.5, 5.5, 2.0, 4.0).min() >= CFG.robot_radius_m
        assert np.all(~grid.is_occupied(dense))
        assert _dense_curvature(plan).max() <= CFG.max_curvature_per_m * (1 + 1e-6)
    assert ok >= 6  # most random requests in this open room are solvable
