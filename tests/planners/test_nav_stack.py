"""NavStack<InformedRRT*, TEB> end to end on small grids (and on an online costmap)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from splam_filter.core.errors import ConfigError, NoPathError
from splam_filter.core.protocols import TrajectoryGenerator
from splam_filter.core.types import Goal, OccupancyGrid, Pose2D, PlanningRequest
from splam_filter.planners._common import DistanceField
from splam_filter.planners.costmap import CostmapConfig, OnlineCostmap
from splam_filter.planners.informed_rrt import InformedRRTConfig, InformedRRTPlanner
from splam_filter.planners.nav_stack import NavStack, NavStackConfig
from splam_filter.teb import TebConfig, TebOptimizer


def box_grid() -> OccupancyGrid:
    """8 m x 4 m room (walls on the border), a 0.6 m box in the middle of the way."""
    occ = np.zeros((40, 80), dtype=bool)
    occ[0, :] = occ[-1, :] = True
    occ[:, 0] = occ[:, -1] = True
    occ[14:26, 37:43] = True  # x in [3.7, 4.3), y in [1.4, 2.6)
    return OccupancyGrid(occ, 0.1)


@pytest.fixture(scope="module")
def teb():
    return TebOptimizer(TebConfig(n_poses=20, min_obstacle_dist_m=0.3))


def rrt(max_iterations=400):
    return InformedRRTPlanner(InformedRRTConfig(max_iterations=max_iterations, isolation="in_process", turning_radius_m=0.4))


def test_repr_and_protocol(teb):
    ns = NavStack(rrt(), teb)
    assert repr(ns) == "NavStack<InformedRRT*, TEB>"
    assert isinstance(ns, TrajectoryGenerator)
    with pytest.raises(TypeError):
        NavStack(object(), teb)  # type: ignore[arg-type]
    with pytest.raises(ConfigError):
        NavStack(rrt(), TebOptimizer(TebConfig(n_poses=5, goal_fixed=False)))


def test_end_to_end_reaches_the_goal_with_a_refined_clear_horizon(teb):
    grid = box_grid()
    ns = NavStack(rrt(), teb, NavStackConfig(horizon_m=2.0))
    req = PlanningRequest(Pose2D(1.0, 2.0, 0.0), Goal(7.0, 2.0), world=grid, seed=2)
    plan = ns.plan(req)
    tr = plan.trajectory
    assert plan.generator == "NavStack<InformedRRT*, TEB>"
    assert np.allclose(tr.poses[0], [1.0, 2.0, 0.0], atol=1e-6)
    assert req.goal.reached_by(tr.end)
    assert np.all(np.diff(tr.t_s) > 0)
    gp = plan.info["global_path"]
    assert gp.shape[1] == 3 and np.allclose(gp[0], tr.poses[0], atol=1e-6)
    n_h = plan.info["horizon_samples"]
    assert n_h == teb.config.n_poses
    # the TEB part respects the forward speed limit and keeps clear of the walls and the box
    h = tr.poses[:n_h]
    v = np.hypot(*np.diff(h[:, :2], axis=0).T) / np.diff(tr.t_s[:n_h])
    assert v.max() <= teb.config.max_vel_x * 1.01
    assert DistanceField.from_grid(grid).query(tr.poses[:, :2]).min() > 0.15
    assert plan.info["teb"]["min_clearance_m"] >= 0.25


def test_horizon_only_mode_and_replanning_warm(teb):
    grid = box_grid()
    ns = NavStack(rrt(), teb, NavStackConfig(horizon_m=1.5, append_remaining=False))
    p1 = ns.plan(PlanningRequest(Pose2D(1.0, 2.0, 0.0), Goal(7.0, 2.0), world=grid, seed=2))
    assert len(p1.trajectory) == teb.config.n_poses
    assert 1.0 < p1.trajectory.length_m < 2.5
    # next cycle from a little further on: TEB warm-starts from the previous band
    p2 = ns.plan(PlanningRequest(Pose2D.from_array(p1.trajectory.poses[3]), Goal(7.0, 2.0), world=grid, seed=3))
    assert p2.info["teb"]["warm"]


def test_global_failure_propagates(teb):
    occ = np.zeros((40, 80), dtype=bool)
    occ[:, 50] = True  # a wall across the room
    ns = NavStack(rrt(max_iterations=100), teb)
    with pytest.raises(NoPathError):
        ns.plan(PlanningRequest(Pose2D(1.0, 2.0, 0.0), Goal(7.0, 2.0), world=OccupancyGrid(occ, 0.1)))


def fake_scan(grid: OccupancyGrid, pose, n=180, max_range=4.0):
    """A FakeRangeSensor in a function: ray-march the true grid."""
    a = np.linspace(-math.pi, math.pi, n, endpoint=False)
    t = np.arange(0.0, max_range, 0.02)
    ang = pose[2] + a
    pts = np.stack([pose[0] + t[None, :] * np.cos(ang)[:, None], pose[1] + t[None, :] * np.sin(ang)[:, None]], -1)
    hit = grid.is_occupied(pts)
    first = np.where(hit.any(axis=1), hit.argmax(axis=1), -1)
    r = np.where(first >= 0, t[np.maximum(first, 0)], np.inf)
    return a, r


def test_plans_on_an_online_costmap_built_from_scans(teb):
    truth = box_grid()
    cm = OnlineCostmap(CostmapConfig(resolution_m=0.1, origin_xy=(0.0, 0.0), width_m=8.0, height_m=4.0, max_range_m=4.0))
    start = (1.0, 2.0, 0.0)
    a, r = fake_scan(truth, start)
    cm.integrate(start, a, r)
    grid = cm.grid()
    assert grid.unknown.any() and grid.occupied.any()
    ns = NavStack(rrt(), teb, NavStackConfig(horizon_m=2.0))
    plan = ns.plan(PlanningRequest(Pose2D(*start), Goal(7.0, 2.0), world=grid, seed=4))
    # the box was seen (its front face): the plan clears it in the true map
    assert DistanceField.from_grid(truth).query(plan.trajectory.poses[: plan.info["horizon_samples"], :2]).min() > 0.15


def test_global_planner_bugs_come_out_typed(teb):
    from splam_filter.core.errors import InnerGeneratorError
    from splam_filter.testing.fakes import FakeRaisingGenerator

    ns = NavStack(FakeRaisingGenerator(KeyError("oops")), teb)
    with pytest.raises(InnerGeneratorError, match="KeyError") as ei:
        ns.plan(PlanningRequest(Pose2D(1.0, 2.0, 0.0), Goal(7.0, 2.0), world=box_grid()))
    assert isinstance(ei.value.__cause__, KeyError)
    assert ns.inner is ns.global_planner and ns.unwrapped is ns.global_planner


def test_a_committed_prefix_is_kept_verbatim_and_teb_refines_after_it(teb):
    from splam_filter.core.filter import FilterConfig, SlamSafetyFilter
    from splam_filter.core.wrapper import same_motion
    from splam_filter.testing.fakes import FakeFunctionScorer, FakeStraightLineGenerator, fake_wall_perception

    # the filter vetoes the fake's in-place turn towards the goal and commits to a recovery arc
    f = SlamSafetyFilter(FakeStraightLineGenerator(),
                         FakeFunctionScorer(lambda s: 1.0 if s.heading_change_rad <= math.radians(10) + 1e-9 else -1.0),
                         FilterConfig(threshold=0.0))
    ns = NavStack(f, teb, NavStackConfig(horizon_m=2.0, warm_start=False))
    req = PlanningRequest(Pose2D(2.0, 2.0, 0.0), Goal(2.0, 0.8), world=box_grid(), perception=fake_wall_perception(
        Pose2D(2.0, 2.0, 0.0)), seed=1)
    plan = ns.plan(req)
    gplan_commit = plan.info["committed_index"]
    d = plan.interventions[-1]
    assert d.vetoed and plan.commit is not None and plan.commit.end_index == gplan_commit == len(d.recovery) - 1
    ex = plan.prefix_to_execute(1.0)
    np.testing.assert_array_equal(ex.poses, d.recovery.poses)  # verbatim
    assert same_motion(d.recovery, ex) == ""
    assert plan.info["horizon_samples"] == teb.config.n_poses  # TEB refined the part after it
    assert req.goal.reached_by(plan.trajectory.end)


def test_one_cycle_publishes_one_plan_trajectory(teb):
    from splam_filter.core.events import EventHub, Kinds

    hub = EventHub()
    kinds = []
    hub.subscribe(lambda e: kinds.append(e.kind), prefix="plan.")
    planner = InformedRRTPlanner(InformedRRTConfig(max_iterations=400, isolation="in_process", turning_radius_m=0.4),
                                 hub=hub)
    ns = NavStack(planner, teb, NavStackConfig(horizon_m=2.0), hub=hub)
    ns.plan(PlanningRequest(Pose2D(1.0, 2.0, 0.0), Goal(7.0, 2.0), world=box_grid(), seed=2))
    assert kinds == [Kinds.PLAN_INNER, Kinds.PLAN]  # the global path is an inner plan; the stack's plan once


def grid_with_a_cell_next_to_the_goal() -> OccupancyGrid:
    """box_grid plus one occupied cell 0.16 m from the goal (7.0, 2.0): a stale costmap mark, say."""
    occ = np.array(box_grid().occupied)
    occ[19, 71] = True  # x in [7.1, 7.2), y in [1.9, 2.0): centre 0.158 m from the goal, inside the robot disc
    return OccupancyGrid(occ, 0.1)


def test_a_goal_in_collision_is_moved_to_the_nearest_free_cell_within_its_tolerance(teb):
    """Nav2's planner tolerance: plan to the nearest free point within the goal tolerance, record it, emit it."""
    from splam_filter.core.errors import GoalInvalidError
    from splam_filter.core.events import EventHub, Kinds
    from splam_filter.planners._common import check_pose_valid

    grid = grid_with_a_cell_next_to_the_goal()
    goal = Goal(7.0, 2.0, 0.3)
    with pytest.raises(GoalInvalidError):  # what the global planner alone says
        rrt().plan(PlanningRequest(Pose2D(1.0, 2.0, 0.0), goal, world=grid, seed=2))
    hub = EventHub()
    events = []
    hub.subscribe(events.append, prefix=Kinds.PLAN_GOAL_ADJUSTED)
    ns = NavStack(rrt(), teb, NavStackConfig(horizon_m=2.0), hub=hub)
    plan = ns.plan(PlanningRequest(Pose2D(1.0, 2.0, 0.0), goal, world=grid, seed=2))
    adj = plan.info["goal_adjustment"]
    assert adj is not None and "in collision" in adj["reason"]
    ax, ay, atol = adj["adjusted"]
    assert 0 < adj["distance_m"] <= goal.tolerance_m - 0.05 + 1e-9
    assert math.isclose(math.hypot(ax - 7.0, ay - 2.0), adj["distance_m"]) and math.isclose(atol, 0.3 - adj["distance_m"])
    check_pose_valid(grid, (ax, ay), 0.18, "goal")  # free
    assert goal.reached_by(plan.trajectory.end)  # reaching the adjusted goal reaches the original one
    assert len(events) == 1 and events[0].payload["original"] == goal
    assert events[0].payload["adjusted"].tolerance_m == pytest.approx(atol)
    # a free goal is left alone (and recorded as unchanged)
    assert ns.plan(PlanningRequest(Pose2D(1.0, 2.0, 0.0), goal, world=box_grid(), seed=2)).info["goal_adjustment"] is None
    # strict: the planner's own error
    with pytest.raises(GoalInvalidError):
        NavStack(rrt(), teb, NavStackConfig(goal_policy="strict")).plan(
            PlanningRequest(Pose2D(1.0, 2.0, 0.0), goal, world=grid, seed=2))
    # no free position within the tolerance: a typed error that says so
    with pytest.raises(GoalInvalidError, match="no free position within the goal tolerance"):
        ns.plan(PlanningRequest(Pose2D(1.0, 2.0, 0.0), Goal(7.0, 2.0, 0.1), world=grid, seed=2))
    with pytest.raises(ConfigError):
        NavStackConfig(goal_policy="maybe")
