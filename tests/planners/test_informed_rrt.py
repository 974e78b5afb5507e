"""Informed RRT* in Reeds-Shepp space: exact solutions only, typed errors, seeds, cusps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from splam_filter.core.errors import ConfigError, GoalInvalidError, NoPathError, StartInvalidError
from splam_filter.core.protocols import TrajectoryGenerator
from splam_filter.core.types import Goal, OccupancyGrid, Pose2D, PlanningRequest, wrap_angle
from splam_filter.planners._common import DistanceField
from splam_filter.planners.informed_rrt import InformedRRTConfig, InformedRRTPlanner


def wall_grid() -> OccupancyGrid:
    """6 m x 6 m, a wall x in [2.8, 3.2) from y = 0 to 4 m (the way round is above it)."""
    occ = np.zeros((60, 60), dtype=bool)
    occ[0:40, 28:32] = True
    return OccupancyGrid(occ, 0.1)


def enclosed_goal_grid() -> OccupancyGrid:
    """The goal at (4.5, 3) sits inside a closed box."""
    occ = np.zeros((60, 60), dtype=bool)
    occ[15:45, 35] = occ[15:45, 54] = True
    occ[15, 35:55] = occ[44, 35:55] = True
    return OccupancyGrid(occ, 0.1)


CFG = InformedRRTConfig(max_iterations=300, isolation="in_process")


def test_is_a_trajectory_generator_with_a_name():
    p = InformedRRTPlanner(CFG)
    assert isinstance(p, TrajectoryGenerator)
    assert repr(p) == "InformedRRT*"
    assert repr(InformedRRTPlanner(InformedRRTConfig(planner="rrtstar"))) == "RRT*"


def test_config_is_validated():
    with pytest.raises(ConfigError):
        InformedRRTConfig(planner="prm")
    with pytest.raises(ConfigError):
        InformedRRTConfig(max_iterations=0)
    with pytest.raises(ConfigError):
        InformedRRTConfig(turning_radius_m=-1.0)
    with pytest.raises(ConfigError):
        InformedRRTConfig(isolation="thread")


def test_finds_an_exact_path_around_a_wall_that_stays_clear():
    grid = wall_grid()
    req = PlanningRequest(Pose2D(1.0, 1.0, 0.0), Goal(5.0, 1.0, yaw=0.0), world=grid, seed=1)
    plan = InformedRRTPlanner(CFG).plan(req)
    tr = plan.trajectory
    assert np.allclose(tr.poses[0], [1.0, 1.0, 0.0], atol=1e-9)
    assert math.hypot(tr.poses[-1, 0] - 5.0, tr.poses[-1, 1] - 1.0) <= CFG.goal_threshold_m + 1e-6
    assert abs(float(wrap_angle(tr.poses[-1, 2]))) < 0.1
    # it must go round the top of the wall (y > 4 m) while crossing x = 3
    crossing = np.abs(tr.poses[:, 0] - 3.0) < 0.1
    assert crossing.any() and tr.poses[crossing, 1].min() > 4.0
    # every sample keeps the robot disc clear (allow the bilinear field's half-cell slack)
    d = DistanceField.from_grid(grid).query(tr.poses[:, :2])
    assert d.min() >= CFG.robot_radius_m - 0.05
    assert np.all(np.diff(tr.t_s) > 0)
    assert plan.info["cost_m"] >= 7.0  # a straight line would be 4 m


def test_enclosed_goal_raises_no_path_not_approximate_success():
    req = PlanningRequest(Pose2D(1.0, 3.0, 0.0), Goal(4.5, 3.0), world=enclosed_goal_grid(), seed=0)
    with pytest.raises(NoPathError) as ei:
        InformedRRTPlanner(InformedRRTConfig(max_iterations=150, isolation="in_process")).plan(req)
    assert "approximate" in str(ei.value)
    assert ei.value.status.name == "NO_PATH"


def test_invalid_start_and_goal_raise_typed_errors():
    grid = wall_grid()
    p = InformedRRTPlanner(CFG)
    with pytest.raises(StartInvalidError):
        p.plan(PlanningRequest(Pose2D(3.0, 1.0, 0.0), Goal(5.0, 1.0), world=grid))
    with pytest.raises(GoalInvalidError):
        p.plan(PlanningRequest(Pose2D(1.0, 1.0, 0.0), Goal(3.05, 2.0), world=grid))
    with pytest.raises(GoalInvalidError):
        p.plan(PlanningRequest(Pose2D(1.0, 1.0, 0.0), Goal(9.0, 1.0), world=grid))  # outside the map


def test_same_seed_same_path_in_fresh_processes_and_different_seed_differs():
    cfg = InformedRRTConfig(max_iterations=150, isolation="process")
    p = InformedRRTPlanner(cfg)
    grid = wall_grid()

    def req(seed):
        return PlanningRequest(Pose2D(1.0, 1.0, 0.0), Goal(5.0, 1.0, yaw=0.0), world=grid, seed=seed)

    a, b, c = p.plan(req(7)), p.plan(req(7)), p.plan(req(8))
    assert a.info["seeded"] and b.info["seeded"]
    np.testing.assert_array_equal(a.trajectory.poses, b.trajectory.poses)
    np.testing.assert_array_equal(a.trajectory.t_s, b.trajectory.t_s)
    assert a.trajectory.poses.shape != c.trajectory.poses.shape or not np.array_equal(a.trajectory.poses, c.trajectory.poses)


def test_reeds_shepp_cusp_gives_backward_samples():
    # goal directly behind the start, same heading: the shortest Reeds-Shepp path reverses
    req = PlanningRequest(Pose2D(3.0, 3.0, 0.0), Goal(2.0, 3.0, yaw=0.0), world=OccupancyGrid(np.zeros((60, 60), bool), 0.1))
    plan = InformedRRTPlanner(InformedRRTConfig(max_iterations=200, isolation="in_process")).plan(req)
    tr = plan.trajectory
    assert (tr.direction == -1).sum() > 0.8 * len(tr)
    # backward samples move against their heading
    dxy = np.diff(tr.poses[:, :2], axis=0)
    along = dxy[:, 0] * np.cos(tr.poses[:-1, 2]) + dxy[:, 1] * np.sin(tr.poses[:-1, 2])
    back = tr.direction[:-1] == -1
    assert np.all(along[back] <= 1e-9)


@pytest.mark.parametrize("start_yaw, goal_yaw", [(math.pi, None), (math.pi, math.pi), (-math.pi, 3 * math.pi),
                                                 (-1e-17, -1e-17)])
def test_yaws_on_or_beyond_the_so2_bounds_are_wrapped_not_rejected(start_yaw, goal_yaw):
    """Regression: a start yaw of exactly pi (the training task walk_center, 180 deg) was an OMPL "invalid bounds"
    start and raised StartInvalidError.  (-1e-17 + pi) % 2pi rounds to 2pi: wrapped to -pi, still in bounds."""
    from splam_filter.planners.informed_rrt import _so2_yaw

    for y in (math.pi, -math.pi, 3 * math.pi, -1e-17, 0.5, -3.0):
        w = _so2_yaw(y)
        assert -math.pi <= w < math.pi and abs(float(wrap_angle(w - y))) < 1e-12
    grid = OccupancyGrid(np.zeros((60, 60), bool), 0.1)
    req = PlanningRequest(Pose2D(3.0, 3.0, start_yaw), Goal(1.5, 3.0, yaw=goal_yaw), world=grid, seed=1)
    tr = InformedRRTPlanner(InformedRRTConfig(max_iterations=200, isolation="in_process")).plan(req).trajectory
    np.testing.assert_allclose(tr.poses[0, :2], [3.0, 3.0], atol=1e-9)
    assert abs(float(wrap_angle(tr.poses[0, 2] - start_yaw))) < 1e-9  # the same heading, in [-pi, pi)
    if goal_yaw is not None:
        assert abs(float(wrap_angle(tr.poses[-1, 2] - goal_yaw))) < 0.1
