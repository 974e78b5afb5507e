"""GlobalBernstein (planners/global_bernstein.py): the receding horizon that keeps each curve's NLP small, and the
arc it falls back to when no curve can be solved."""

import dataclasses
import math

import numpy as np
import pytest

from splam_filter.bernstein import BernsteinPlanner
from splam_filter.core.errors import ConfigError, NoPathError
from splam_filter.core.types import Direction, Goal, PlanningRequest, Pose2D
from splam_filter.planners._common import DistanceField
from splam_filter.planners.global_bernstein import GlobalBernstein, GridPathConfig, GridPathPlanner
from splam_filter.sim.grid import map_to_grid
from splam_filter.sim.maps import load_map


@pytest.fixture(scope="module")
def map3_grid():
    return map_to_grid(load_map("map3"))


def chords(start, W, goal):
    return list(zip(np.vstack([start, W]), np.vstack([W, goal])))


def min_chord_clearance(grid, a, b):
    d = DistanceField.from_grid(grid).query(a + np.linspace(0, 1, 200)[:, None] * (b - a))
    return float(d[1:-1].min())


def test_the_horizon_cuts_the_waypoints_at_the_first_beyond_it(map3_grid):
    gp = GridPathPlanner(GridPathConfig(max_waypoints=100))
    start, goal = np.array([2.86, 4.33]), np.array([12.0, 8.5])
    W_all, none = gp.within_horizon(map3_grid, start, goal, None)
    W, target = gp.within_horizon(map3_grid, start, goal, 3.0)
    assert none is None and target is not None
    k = len(W)
    assert np.allclose(W, W_all[:k]) and np.allclose(target, W_all[k])  # the waypoints before it, then it
    path = gp.path(map3_grid, start, goal)
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    at = along[int(np.argmin(np.linalg.norm(path - target, axis=1)))]
    before = along[int(np.argmin(np.linalg.norm(path - W[-1], axis=1)))] if k else 0.0
    assert at >= 3.0 > before
    # near the goal the goal itself is the target
    W_end, t_end = gp.within_horizon(map3_grid, np.array([11.0, 7.5]), goal, 3.0)
    assert t_end is None


def test_global_bernstein_plans_to_the_horizon_target_and_says_so(map3_grid):
    """The request of a map3 run from its first bay (12 m to the goal round the bay wall): through every waypoint
    7 IPOPT attempts found no feasible curve; to the horizon target the curve is solved and keeps its clearance."""
    gb = GlobalBernstein()
    req = PlanningRequest(start=Pose2D(2.86, 4.33, 1.02), goal=Goal(12.0, 8.5, 0.3), world=map3_grid, seed=0,
                          time_budget_s=60.0)
    plan = gb.plan(req)
    tgt = plan.info["horizon_target"]
    assert tgt is not None and np.allclose(plan.trajectory.poses[-1, :2], tgt, atol=0.05)
    assert np.linalg.norm(np.asarray(tgt) - [12.0, 8.5]) > 3.0
    clearance = DistanceField.from_grid(map3_grid).query(plan.trajectory.poses[:, :2])
    assert clearance.min() >= 0.18  # the robot radius


def test_horizon_is_validated():
    for bad in (0.0, -1.0, float("nan"), True):
        with pytest.raises(ConfigError, match="horizon_m"):
            GridPathConfig(horizon_m=bad)


class FakeFailingBernstein(BernsteinPlanner):
    """A Bernstein planner whose every solve fails (as from a pose facing away from the path)."""

    def plan_through(self, *a, **k):
        raise NoPathError("fake: every solved curve failed the dense check", generator=repr(self))


@pytest.fixture(scope="module")
def training_grid():
    return map_to_grid(load_map("training"))


def test_when_every_solve_fails_the_plan_is_the_free_arc_that_turns_towards_the_path(training_grid):
    start = Pose2D(3.5, 2.0, math.pi)  # open floor, facing west; the goal is north-east
    req = PlanningRequest(start=start, goal=Goal(5.8, 8.5, 0.3), world=training_grid, seed=0)
    plan = GlobalBernstein(FakeFailingBernstein()).plan(req)
    fb = plan.info["fallback"]
    assert fb["kind"] == "arc" and "fake: every solved curve" in fb["error"]
    assert plan.trajectory.arc_length_m()[-1] == pytest.approx(1.0, abs=1e-3)  # one recovery-family arc
    aim = np.asarray(fb["aim"])

    def off(p):
        b = math.atan2(aim[1] - p.y, aim[0] - p.x)
        return abs(math.atan2(math.sin(b - p.yaw), math.cos(b - p.yaw)))

    assert off(plan.trajectory.end) < off(start) - math.radians(20)  # turned towards the path (30 deg arcs)
    assert DistanceField.from_grid(training_grid).query(plan.trajectory.poses[:, :2]).min() >= 0.18
    with pytest.raises(NoPathError, match="fake"):
        GlobalBernstein(FakeFailingBernstein(), fallback_arcs=None).plan(req)
    with pytest.raises(NoPathError, match="fake"):  # a filter's replan after its recovery: the filter decides
        GlobalBernstein(FakeFailingBernstein()).plan(dataclasses.replace(req, start_direction=Direction.FORWARD))
    with pytest.raises(NoPathError, match="fake"):  # a requested direction: its caller (SlamDirection) decides
        GlobalBernstein(FakeFailingBernstein()).plan(dataclasses.replace(req, direction=Direction.BACKWARD))


def test_a_requested_direction_is_the_curves_driving_direction(training_grid):
    """The same request planned forward and backward: the backward curve is driven with the camera facing away
    from the path (heading = tangent + pi), every sample backward; both reach the same target."""
    req = PlanningRequest(start=Pose2D(3.5, 2.0, math.pi), goal=Goal(1.5, 2.0, 0.3), world=training_grid, seed=0,
                          time_budget_s=30.0)
    gb = GlobalBernstein()
    fwd = gb.plan(dataclasses.replace(req, direction=Direction.FORWARD))
    assert set(fwd.trajectory.direction.tolist()) == {1}
    back = gb.plan(dataclasses.replace(req, start=Pose2D(3.5, 2.0, 0.0), direction=Direction.BACKWARD))
    tr = back.trajectory
    assert set(tr.direction.tolist()) == {-1} and back.info["direction"] == -1
    assert np.allclose(tr.poses[-1, :2], [1.5, 2.0], atol=0.3)
    yaw = tr.poses[:, 2]
    assert np.max(np.abs(np.arctan2(np.sin(yaw), np.cos(yaw)))) < math.radians(20)  # faces east all the way west


def test_a_boxed_in_start_turns_on_the_spot_towards_the_path_or_keeps_the_error(training_grid):
    """training:walk_sw's start, 0.95 m from the west wall, facing the box at (2, 3): no 1 m arc is free, so the
    plan is a spin to face the first waypoint -- a rest-to-rest turn within the robot's limits, on the spot."""
    from splam_filter.planners.ruckig_param import RuckigTimeParametrizer
    from splam_filter.sim.robot import RobotConfig, check_feasibility

    start = Pose2D(0.956, 2.56, -0.005)
    req = PlanningRequest(start=start, goal=Goal(5.8, 8.5, 0.3), world=training_grid, seed=0)
    plan = GlobalBernstein(FakeFailingBernstein()).plan(req)
    fb = plan.info["fallback"]
    assert fb["kind"] == "spin" and "fake: every solved curve" in fb["error"]
    P = plan.trajectory.poses
    assert np.allclose(P[:, :2], [start.x, start.y]) and P[0, 2] == pytest.approx(start.yaw)
    aim = np.asarray(fb["aim"])
    assert P[-1, 2] == pytest.approx(math.atan2(aim[1] - start.y, aim[0] - start.x), abs=1e-9)
    assert abs(math.degrees(start.yaw) - fb["to_yaw_deg"]) > 10
    assert check_feasibility(plan.trajectory, RobotConfig()) == ()
    timed = RuckigTimeParametrizer(GlobalBernstein(FakeFailingBernstein())).plan(req)  # as eval stacks it
    assert timed.trajectory.poses[-1, 2] == pytest.approx(P[-1, 2], abs=1e-6)
    assert check_feasibility(timed.trajectory, RobotConfig()) == ()
    with pytest.raises(NoPathError, match="fake"):
        GlobalBernstein(FakeFailingBernstein(), spin=False).plan(req)
    facing = dataclasses.replace(req, start=Pose2D(start.x, start.y, P[-1, 2]))  # already facing the waypoint
    err = NoPathError("fake: the solve's error")
    with pytest.raises(NoPathError, match="fake: the solve"):  # nothing to turn: the error
        GlobalBernstein(FakeFailingBernstein())._spin(facing, aim, err)
    with pytest.raises(ConfigError, match="spin_rate_radps"):
        GlobalBernstein(spin_rate_radps=0.0)


def test_the_grid_path_routes_around_vetoed_step_ends_and_shortcuts_do_not_cross_them(training_grid):
    # training: a straight run across the open south of the room; a vetoed step's end right on that line
    assert GridPathConfig().avoid_radius_m == 0.0  # off by default (GridPathConfig docstring: measured)
    on_line = (3.5, 2.0)
    start, goal = np.array([1.5, 2.0]), np.array([5.5, 2.0])
    off = GridPathPlanner()
    np.testing.assert_array_equal(off.path(training_grid, start, goal, avoid=(on_line,)), off.path(training_grid, start, goal))
    gp = GridPathPlanner(GridPathConfig(avoid_radius_m=0.5))
    plain = gp.path(training_grid, start, goal)
    assert np.min(np.hypot(*(plain - on_line).T)) < 0.1
    around = gp.path(training_grid, start, goal, avoid=(on_line,))
    r = gp.config.avoid_radius_m
    assert np.min(np.hypot(*(around - on_line).T)) >= r - training_grid.resolution_m  # went around the disc
    assert len(gp.waypoints(training_grid, start, goal)) == 0  # straight: no corner
    W = gp.waypoints(training_grid, start, goal, avoid=(on_line,))
    assert len(W) >= 1
    for a, b in chords(start, W, goal):  # no shortcut cuts through the avoided disc
        pts = a + np.linspace(0, 1, 200)[:, None] * (b - a)
        assert np.min(np.hypot(*(pts - on_line).T)) >= r - 1e-9
    assert len(gp.waypoints(training_grid, start, goal)) == 0  # the cache tells the two apart
    # a whole GlobalBernstein request: the curve bends away from the vetoed end
    plan = GlobalBernstein(global_planner=GridPathPlanner(GridPathConfig(avoid_radius_m=0.5))).plan(PlanningRequest(Pose2D(1.5, 2.0, 0.0), Goal(5.5, 2.0), world=training_grid,
                                                  avoid_xy=(on_line,), time_budget_s=10.0))
    assert plan.info["waypoints"] and np.min(np.hypot(*(plan.trajectory.poses[:, :2] - on_line).T)) > 0.3
    with pytest.raises(ConfigError, match="avoid_radius_m"):
        GridPathConfig(avoid_radius_m=-1.0)


def test_avoid_xy_is_validated():
    from splam_filter.core.errors import InvalidInputError

    for bad in ([(1.0, 2.0)], ((1.0,),), ((1.0, float("nan")),), (("a", 1.0),)):
        with pytest.raises(InvalidInputError, match="avoid_xy"):
            PlanningRequest(Pose2D(0, 0, 0), Goal(1, 1), avoid_xy=bad)
    assert PlanningRequest(Pose2D(0, 0, 0), Goal(1, 1), avoid_xy=((1.0, 2.0),)).avoid_xy == ((1.0, 2.0),)


def test_with_avoidance_off_the_cost_field_is_reused_whatever_avoid_xy_says(training_grid):
    gp = GridPathPlanner()  # avoid_radius_m = 0
    gp.path(training_grid, (1.5, 2.0), (5.5, 2.0))
    field = gp._cache[3]
    gp.path(training_grid, (1.6, 2.0), (5.5, 2.0), avoid=((3.5, 2.0),))
    assert gp._cache[3] is field  # no new Dijkstra for an avoid list that is not used


def test_face_away_from_route_faces_back_along_the_first_leg(training_grid):
    """The first leg runs from the start to the grid path's first corner (or the goal): the strategy's heading is
    that leg's, reversed, so a backward drive along it has the camera looking back; nothing known, or no path:
    None (keep the task's heading)."""
    from splam_filter.planners.global_bernstein import FaceAwayFromRoute

    start, goal = Pose2D(1.2, 1.5, 0.0), Goal(5.8, 8.5, 0.3)
    W = GridPathPlanner().waypoints(training_grid, (start.x, start.y), (goal.x, goal.y))
    aim = W[0] if len(W) else np.array([goal.x, goal.y])
    leg = math.atan2(aim[1] - start.y, aim[0] - start.x)
    yaw = FaceAwayFromRoute()(start, goal, training_grid)
    assert abs(math.atan2(math.sin(yaw - leg - math.pi), math.cos(yaw - leg - math.pi))) < 1e-9
    # an open straight run with no corner: exactly away from the goal
    straight = FaceAwayFromRoute()(Pose2D(1.5, 1.0, 1.0), Goal(5.5, 1.0, 0.3), training_grid)
    assert abs(straight) == pytest.approx(math.pi)
    assert FaceAwayFromRoute()(start, goal, None) is None
    occ = np.array(training_grid.occupied, copy=True)
    occ[:, occ.shape[1] // 2] = True  # a wall from south to north: no path east
    boxed = dataclasses.replace(training_grid, occupied=occ)
    assert FaceAwayFromRoute()(Pose2D(1.2, 1.5, 0.0), Goal(6.0, 1.5, 0.3), boxed) is None


def test_a_goal_the_grid_marks_taken_is_moved_to_the_nearest_free_cell_within_its_tolerance(training_grid):
    """A scan laid over the known grid (ObstacleLayer) can put a real obstacle next to the believed goal: as
    NavStack does (Nav2's planner tolerance), the plan goes to the nearest free cell within the goal's tolerance,
    keeps the remaining tolerance, and says so; ``strict`` keeps the error; none free within it: the error."""
    from splam_filter.core.errors import GoalInvalidError
    from splam_filter.core.types import OccupancyGrid

    goal = Goal(3.5, 6.0, 0.3)
    occ = np.array(training_grid.occupied)
    r, c = training_grid.world_to_cell(np.array([3.5, 6.12]))
    occ[r, c] = True  # one obstacle cell 0.12 m north of the goal: the goal's robot disc is not free
    grid = OccupancyGrid(occ, training_grid.resolution_m, training_grid.origin_xy)
    req = PlanningRequest(start=Pose2D(3.5, 4.0, math.pi / 2), goal=goal, world=grid, seed=0)
    plan = GlobalBernstein().plan(req)
    adj = plan.info["goal_adjustment"]
    assert adj is not None and 0.05 < adj["distance_m"] <= 0.25 and "goal" in adj["reason"]
    end = plan.trajectory.end
    assert math.hypot(end.x - adj["adjusted"][0], end.y - adj["adjusted"][1]) <= adj["adjusted"][2] + 1e-6
    assert math.hypot(end.x - goal.x, end.y - goal.y) <= goal.tolerance_m  # still reaches the original goal
    assert GlobalBernstein().plan(dataclasses.replace(req, world=training_grid)).info["goal_adjustment"] is None
    strict = GlobalBernstein(goal_policy="strict").plan(req)  # the curve refuses the goal: the fallback arc
    assert strict.info["goal_adjustment"] is None and "GoalInvalidError" in strict.info["fallback"]["error"]
    with pytest.raises(GoalInvalidError):
        GlobalBernstein(goal_policy="strict", fallback_arcs=None).plan(req)
    with pytest.raises(GoalInvalidError, match="tolerance"):
        GlobalBernstein().plan(dataclasses.replace(req, goal=Goal(3.5, 6.0, 0.06)))
    with pytest.raises(ConfigError, match="goal_policy"):
        GlobalBernstein(goal_policy="nearest")
    with pytest.raises(ConfigError, match="min_remaining"):
        GlobalBernstein(min_remaining_tolerance_m=0.0)
