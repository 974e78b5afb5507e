"""The closed-loop navigator, with a fake SLAM that reads the simulator's ground truth.

FakeGroundTruthSlam reports the true camera pose and the wall points in view,
both in a SLAM frame related to the world by a known Sim(3) (scale 0.2): so the
navigator's metric-frame mapping, planning, filtering and outcome logic are
exercised without depending on a real SLAM's quality.  Real backends are run
in tests/slam and by the demo.
"""

import math

import numpy as np
import pytest

from splam_filter.core import Goal, Pose2D, TrackingState
from splam_filter.core.errors import ConfigError
from splam_filter.core.alignment import Sim3
from splam_filter.core.filter import FilterConfig, SlamSafetyFilter, Verdict
from splam_filter.core.protocols import SlamOutput
from splam_filter.core.qtable import QTable
from splam_filter.core.scorers import N3DScorer, QTableScorer
from splam_filter.sim.grid import map_to_grid
from splam_filter.sim.maps import load_map
from splam_filter.sim.navigator import Navigator, NavigatorConfig, NavOutcome
from splam_filter.sim.robot import DiffDriveRobot
from splam_filter.sim.world import CameraConfig, World
from splam_filter.planners.ruckig_param import RuckigTimeParametrizer
from splam_filter.testing.fakes import FakeStraightLineGenerator


def line():
    """Turn to face the goal, drive straight; jerk-limited by ruckig so the robot can follow it."""
    return RuckigTimeParametrizer(FakeStraightLineGenerator())

WORLD_FROM_SLAM = Sim3(5.0, np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]).T, np.array([1.0, 2.0, 0.3]))


class FakeGroundTruthSlam:
    """A fake SLAM for navigator tests: true pose and visible wall points in a scaled, rotated SLAM frame."""

    def __init__(self, robot: DiffDriveRobot, points_world: np.ndarray, lose_after_s: float | None = None,
                 init_frames: int = 5) -> None:
        self.robot = robot
        self.points_world = points_world
        self.lose_after_s = lose_after_s
        self.init_frames = init_frames
        self.slam_from_world = WORLD_FROM_SLAM.inverse()
        self.n = 0

    def track(self, image_rgb, timestamp_s):
        self.n += 1
        if self.n == 1:
            self.first_t_s = timestamp_s
        if self.n < self.init_frames:
            return SlamOutput(timestamp_s, TrackingState.NOT_INITIALIZED, None, np.zeros((0, 3)))
        if self.lose_after_s is not None and timestamp_s > self.lose_after_s:
            return SlamOutput(timestamp_s, TrackingState.LOST, None, np.zeros((0, 3)))
        world = self.robot.world
        T = world.world_from_camera(self.robot.pose)
        cam = world.camera_model()
        pc = (self.points_world - T[:3, 3]) @ T[:3, :3]
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = cam.fx * pc[:, 0] / z + cam.cx
            v = cam.fy * pc[:, 1] / z + cam.cy
        vis = (z > 0.1) & (z < 8) & (u >= 0) & (u < cam.width_px) & (v >= 0) & (v < cam.height_px)
        return SlamOutput(timestamp_s, TrackingState.OK, self.slam_from_world.transform_pose(T),
                          self.slam_from_world.apply(self.points_world[vis]))

    def reset(self):
        self.n = 0

    def close(self):
        pass


def _wall_points(spec, per_m=30, seed=0, plain=False):
    rng = np.random.default_rng(seed)
    pts = []
    for w in spec.walls:
        if w.texture.kind == "plain" and not plain:
            continue  # featureless: SLAM finds no points there
        n = int(w.length_m * per_m)
        a = rng.random(n)
        pts.append(np.column_stack([w.x0 + a * (w.x1 - w.x0), w.y0 + a * (w.y1 - w.y0), rng.random(n) * 2.0]))
    return np.concatenate(pts)


@pytest.fixture(scope="module")
def world():
    with World.from_spec(load_map("training"), camera=CameraConfig(width_px=64, height_px=48)) as w:
        yield w


START = Pose2D(3.5, 1.2, math.radians(80))  # a free straight line up the middle of the training room
GOAL = Goal(3.5, 8.5, 0.3)


def _run(world, generator, lose_after_s=None, start=START, goal=GOAL, plain_points=False, hub=None, **cfg):
    spec = world.spec
    robot = DiffDriveRobot(world)
    slam = FakeGroundTruthSlam(robot, _wall_points(spec, plain=plain_points), lose_after_s)
    nav = Navigator(robot, generator, slam, NavigatorConfig(**cfg), grid=map_to_grid(spec), hub=hub)
    return nav.run(start, goal, np.random.default_rng(0))


def test_reaches_the_goal_in_one_metre_steps(world):
    res = _run(world, line())
    assert res.outcome is NavOutcome.REACHED, res.message
    assert res.final_error_to_goal_m <= 0.3 + 0.05
    b = res.final_belief  # odometry localisation: the belief is the wheel odometry, in the goal disc
    assert b is not None and GOAL.reached_by(b)
    straight = 8.5 - 1.2
    assert res.cycles >= int(straight)  # replanned about every metre
    assert res.distance_m == pytest.approx(straight + 0.8, abs=0.5)  # + the init manoeuvre


def test_filter_decisions_are_scored_with_metric_perception(world):
    filt = SlamSafetyFilter(line(), N3DScorer(), FilterConfig(threshold=1.0))
    res = _run(world, filt, plain_points=True)  # points on every wall: every step sees some
    assert res.outcome is NavOutcome.REACHED, res.message
    assert res.decisions and all(d.verdict is Verdict.SAFE for d in res.decisions)
    # the perception state was in metres: steps of ~1 m saw wall points
    assert min(d.step.n3d for d in res.decisions) > 0


def test_facing_a_wall_without_points_is_vetoed_and_a_recovery_executed(world):
    filt = SlamSafetyFilter(line(), N3DScorer(), FilterConfig(threshold=1.0))
    # the robot sees the rich east wall; its plan turns 30 deg left to face the plain north wall (no points)
    res = _run(world, filt, max_cycles=1, start=Pose2D(3.5, 7.5, math.radians(60)), goal=Goal(3.5, 9.3, 0.2))
    assert res.decisions[0].step.n3d == 0
    assert res.decisions[0].verdict is Verdict.VETOED_RECOVERED
    assert res.n_vetoes == 1
    chosen = res.decisions[0].chosen
    assert chosen.score >= 1.0 and abs(chosen.deviation_rad) <= math.radians(30) + 1e-9


def test_one_plan_trajectory_per_cycle_on_a_shared_hub(world):
    from splam_filter.core.events import EventHub, Kinds

    hub = EventHub()
    kinds = []
    hub.subscribe(lambda ev: kinds.append(ev.kind), "plan.")
    filt = SlamSafetyFilter(line(), N3DScorer(), FilterConfig(threshold=1.0), hub=hub)
    res = _run(world, filt, max_cycles=1, start=Pose2D(3.5, 7.5, math.radians(60)), goal=Goal(3.5, 9.3, 0.2), hub=hub)
    assert res.cycles == 1 and res.n_vetoes == 1  # the filter replanned: its own plans are inner ones
    assert kinds.count(Kinds.PLAN) == 1 and Kinds.PLAN_INNER in kinds


def test_a_late_initialisation_settles_before_the_first_plan_so_it_is_scored(world):
    """SLAM initialises near the end of the 0.4 m forward-and-back manoeuvre (frame 150 of ~160): too little
    tracked motion for the metric frame, so the navigator repeats the manoeuvre once (``init_settle``) and the
    first plan is scored; with ``init_settle=0`` it was made blind (UNSCORED).  A loss of SLAM during the settle
    manoeuvre is the run's SLAM failure."""
    spec = world.spec

    def run(lose_after_s=None, **cfg):
        robot = DiffDriveRobot(world)
        slam = FakeGroundTruthSlam(robot, _wall_points(spec), lose_after_s, init_frames=150)
        filt = SlamSafetyFilter(line(), N3DScorer(), FilterConfig(threshold=1.0))
        return Navigator(robot, filt, slam, NavigatorConfig(max_cycles=1, **cfg), grid=map_to_grid(spec)).run(
            START, GOAL, np.random.default_rng(0))

    settled, blind = run(), run(init_settle=0)
    assert settled.initialisation.settle_manoeuvres == 1 and blind.initialisation.settle_manoeuvres == 0
    assert settled.decisions[0].verdict is Verdict.SAFE and blind.decisions[0].verdict is Verdict.UNSCORED
    # the blind cycle says why: the metric frame was fitted on too little path to be trusted
    assert settled.blind_cycles == {} and blind.blind_cycles == {"metric_frame_untrusted": 1}
    # with the anchored perception the same cycle is scored: the tracked points placed at the believed camera
    anchored = run(init_settle=0, anchored_perception=True)
    assert anchored.decisions[0].verdict is Verdict.SAFE and anchored.decisions[0].step.n3d > 0
    assert anchored.blind_cycles == {} and anchored.anchored_cycles == 1 and blind.anchored_cycles == 0
    with pytest.raises(ConfigError, match="anchored_perception"):
        NavigatorConfig(anchored_perception=1)
    lost = run(lose_after_s=7.0)  # the first manoeuvre ends at ~5.4 s
    assert lost.outcome is NavOutcome.SLAM_FAILED and "settle manoeuvre" in lost.message
    assert lost.failure is not None and lost.failure.reason.name == "LOST" and lost.cycles == 0
    assert lost.failure_in_init and lost.failure_decisions is None
    assert settled.failure is None and settled.failure_decisions is None and not settled.failure_in_init
    with pytest.raises(ConfigError, match="init_settle"):
        NavigatorConfig(init_settle=-1)


def test_slam_loss_ends_the_run_as_slam_failure(world):
    res = _run(world, line(), lose_after_s=8.0)
    assert res.outcome is NavOutcome.SLAM_FAILED
    assert res.failure is not None and res.failure.reason.name == "LOST"
    assert res.sim_time_s == pytest.approx(8.0, abs=0.2)
    # the true pose at the failure frame (here the run stopped there: where the robot ended)
    assert res.failure_pose is not None
    assert math.hypot(res.failure_pose.x - res.final_pose.x, res.failure_pose.y - res.final_pose.y) < 0.02
    assert res.failure_decisions == () and not res.failure_in_init  # no filter judged the failing motion


def test_a_slam_failure_records_how_the_filter_judged_the_failing_motion(world):
    filt = SlamSafetyFilter(line(), N3DScorer(), FilterConfig(threshold=1.0))
    res = _run(world, filt, lose_after_s=12.0)
    assert res.outcome is NavOutcome.SLAM_FAILED and res.cycles >= 1
    # the fake SLAM tracks the (textured) walls until it is told to lose: the failing motion was scored and passed
    assert res.failure_decisions == (res.decisions[-1].verdict.value,) == ("safe",)


def test_collision_ends_the_run(world):
    res = _run(world, line(), start=Pose2D(1.2, 1.5, 0.0), goal=Goal(5.8, 8.5))  # straight through box_0
    assert res.outcome is NavOutcome.COLLISION and "box_0" in res.message


def _world_spy(seen: list):
    """A generator class that records every request's ``world`` in ``seen`` and plans with its inner one."""

    class Spy:
        def __init__(self, inner):
            self.inner = inner

        def plan(self, request):
            seen.append(request.world)
            return self.inner.plan(request)

    return Spy


def test_online_costmap_from_the_range_sensor_is_what_the_planner_sees(world):
    from splam_filter.planners.costmap import CostmapConfig, OnlineCostmap
    from splam_filter.sim.sensors import RangeSensor

    seen = []
    Spy = _world_spy(seen)

    spec = world.spec
    robot = DiffDriveRobot(world)
    costmap = OnlineCostmap(CostmapConfig(origin_xy=(-1.0, -1.0), width_m=9.0, height_m=12.0))
    nav = Navigator(robot, Spy(line()), FakeGroundTruthSlam(robot, _wall_points(spec)), NavigatorConfig(max_cycles=2),
                    range_sensor=RangeSensor(world), costmap=costmap)
    nav.run(START, GOAL, np.random.default_rng(0))
    assert len(seen) == 2 and seen[0].unknown is not None
    g = seen[-1]
    # the south wall (y = 0) was scanned and is occupied; far corners behind walls stay unknown
    assert g.is_occupied([[3.5, 0.0]])[0]
    assert g.unknown[g.world_to_cell([[7.9, 10.9]])].all()


def test_an_obstacle_layer_lays_the_current_scan_over_the_known_grid_at_the_believed_pose(world):
    """``obstacle_layer``: before every plan the scan taken now is laid over the known grid -- a wall the known grid
    has but the world has not is cleared where the scan sees through it, the real walls the scan hits are marked,
    cells the scan never looked at keep the known grid's value; the robot still knows the map elsewhere."""
    from splam_filter.core.types import OccupancyGrid
    from splam_filter.planners.costmap import ObstacleLayer
    from splam_filter.sim.sensors import RangeSensor

    seen = []
    Spy = _world_spy(seen)

    spec = world.spec
    truth = map_to_grid(spec)
    occ = np.array(truth.occupied)
    occ[truth.world_to_cell(np.array([[x, 5.0] for x in np.arange(2.5, 4.6, 0.05)]))] = True  # a phantom wall
    known = OccupancyGrid(occ, truth.resolution_m, truth.origin_xy)
    robot = DiffDriveRobot(world)
    nav = Navigator(robot, Spy(line()), FakeGroundTruthSlam(robot, _wall_points(spec)), NavigatorConfig(max_cycles=1),
                    grid=known, range_sensor=RangeSensor(world), obstacle_layer=ObstacleLayer())
    nav.run(START, GOAL, np.random.default_rng(0))
    assert len(seen) == 1
    g = seen[0]
    assert g.shape == known.shape and g.origin_xy == known.origin_xy
    phantom = np.array([[x, 5.0] for x in np.arange(2.5, 4.0, 0.05)])  # 2.8 m ahead: 1 beam per 5 cm
    assert not g.is_occupied(phantom).any()  # the phantom wall, seen through, every cell of it
    assert g.is_occupied([[4.3, 5.0]])[0]  # behind the face of box 4 the scan hit: not observed, kept
    assert g.is_occupied([[3.5, 0.0]])[0]  # the south wall the scan hits
    assert known.is_occupied([[3.5, 5.0]])[0]  # the known grid itself is not changed
    with pytest.raises(ConfigError, match="grid"):
        Navigator(robot, line(), FakeGroundTruthSlam(robot, _wall_points(spec)), range_sensor=RangeSensor(world),
                  obstacle_layer=ObstacleLayer())
    with pytest.raises(ConfigError, match="range_sensor"):
        Navigator(robot, line(), FakeGroundTruthSlam(robot, _wall_points(spec)), grid=known,
                  obstacle_layer=ObstacleLayer())
    with pytest.raises(TypeError, match="ObstacleLayer"):
        Navigator(robot, line(), FakeGroundTruthSlam(robot, _wall_points(spec)), grid=known,
                  range_sensor=RangeSensor(world), obstacle_layer="on")


def test_a_planning_failure_on_a_stale_costmap_clears_it_and_replans_once_and_says_so(world):
    """Nav2's ClearCostmap recovery: a blob of stale cells (a scan integrated at a wrong pose) makes the planner
    fail; the navigator clears the costmap to the current scan, replans, and records it.  With no clears
    allowed, the same run ends PLANNING_FAILED at once."""
    from splam_filter.core.errors import NoPathError
    from splam_filter.planners.costmap import CostmapConfig, OnlineCostmap
    from splam_filter.sim.sensors import RangeSensor

    stale = (3.5, 7.5)  # beyond the range sensor's 5 m from START: no scan of the first cycle reaches it

    class FakeBlockedByStaleCells:
        def __init__(self):
            self.inner, self.calls = line(), 0

        def plan(self, request):
            self.calls += 1
            if request.world.is_occupied([stale])[0]:
                raise NoPathError("fake: the stale cells block every path")
            return self.inner.plan(request)

    class FakeStaleCostmap(OnlineCostmap):
        """Its first reset (the navigator's, at the start of the run) leaves a wall where there is none, as a scan
        integrated at a wrong believed pose would; later resets (the recovery's) clear everything."""

        stale_pending = True

        def reset(self):
            super().reset()
            if self.stale_pending:
                self.stale_pending = False
                for _ in range(5):
                    self.integrate(Pose2D(stale[0], stale[1] - 1.0, math.pi / 2), np.array([0.0]), np.array([1.0]))
                assert self.grid().is_occupied([stale])[0]

    def run(clears):
        costmap = FakeStaleCostmap(CostmapConfig(origin_xy=(-1.0, -1.0), width_m=9.0, height_m=12.0))
        gen = FakeBlockedByStaleCells()
        robot = DiffDriveRobot(world)
        nav = Navigator(robot, gen, FakeGroundTruthSlam(robot, _wall_points(world.spec)),
                        NavigatorConfig(max_cycles=2, max_costmap_clears=clears), range_sensor=RangeSensor(world),
                        costmap=costmap)
        return nav.run(START, GOAL, np.random.default_rng(0)), gen

    res, gen = run(3)
    assert len(res.costmap_clears) == 1 and res.costmap_clears[0]["replanned"] and res.costmap_clears[0]["cycle"] == 1
    assert "stale cells" in res.costmap_clears[0]["error"] and res.cycles == 2 and gen.calls == 3
    assert res.outcome is not NavOutcome.PLANNING_FAILED
    res0, _ = run(0)
    assert res0.outcome is NavOutcome.PLANNING_FAILED and res0.costmap_clears == () and "stale cells" in res0.message
    with pytest.raises(ConfigError, match="max_costmap_clears"):
        NavigatorConfig(max_costmap_clears=-1)


def test_time_limit(world):
    res = _run(world, line(), max_cycles=2)
    assert res.outcome is NavOutcome.TIME_LIMIT and res.cycles == 2


def test_veto_everything_reports_no_safe_action_as_planning_failure(world):
    filt = SlamSafetyFilter(line(), QTableScorer(QTable.from_reward_prior()),
                            FilterConfig(threshold=1.0))  # the prior is < 0 everywhere: nothing is safe
    res = _run(world, filt)
    assert res.outcome is NavOutcome.PLANNING_FAILED
    assert res.plan_status.name == "NO_SAFE_ACTION"


def test_slam_localization_uses_the_metric_frame(world):
    res = _run(world, line(), localization="slam")
    assert res.outcome is NavOutcome.REACHED, res.message


def test_execute_m_is_derived_from_the_filter_step_and_a_longer_one_is_refused(world):
    robot = DiffDriveRobot(world)
    slam = FakeGroundTruthSlam(robot, _wall_points(world.spec))
    filt = SlamSafetyFilter(line(), N3DScorer(), FilterConfig(threshold=1.0, step_length_m=0.7))
    assert Navigator(robot, filt, slam).config.execute_m == pytest.approx(0.7)
    assert Navigator(robot, line(), slam).config.execute_m == 1.0  # no filter: the paper's step
    assert Navigator(robot, filt, slam, NavigatorConfig(execute_m=0.5)).config.execute_m == 0.5  # less is scored
    outer = RuckigTimeParametrizer(SlamSafetyFilter(filt, N3DScorer(), FilterConfig(step_length_m=1.0)))
    assert Navigator(robot, outer, slam).config.execute_m == pytest.approx(0.7)  # the smallest scored step
    with pytest.raises(ConfigError, match="step length"):
        Navigator(robot, filt, slam, NavigatorConfig(execute_m=1.0))
    with pytest.raises(ConfigError):
        NavigatorConfig(execute_m=0.0)


def test_a_planner_with_a_smaller_robot_radius_than_the_robot_is_refused(world):
    from splam_filter.core.recovery import RecoveryConfig

    robot = DiffDriveRobot(world)
    slam = FakeGroundTruthSlam(robot, _wall_points(world.spec))
    small = SlamSafetyFilter(line(), N3DScorer(), FilterConfig(recovery=RecoveryConfig(robot_radius_m=0.1)))
    with pytest.raises(ConfigError, match="robot_radius_m=0.1"):
        Navigator(robot, RuckigTimeParametrizer(small), slam)
    Navigator(robot, SlamSafetyFilter(line(), N3DScorer()), slam)  # the defaults are the robot's radius


class PerfectMetricSource:
    """A fake perception source: ground-truth wall points and the true camera pose (no SLAM at all)."""

    def __init__(self, robot, points_world):
        self.robot, self.points, self.n = robot, points_world, 0

    def feed(self, frame):
        self.n += 1

    @property
    def tracking_state(self):
        return TrackingState.OK

    def perception(self):
        from splam_filter.core.types import PerceptionState

        return PerceptionState(self.points, self.robot.world.world_from_camera(self.robot.pose),
                               self.robot.world.camera_model())

    def pose_estimate(self):
        return self.robot.pose


def test_a_users_perception_source_feeds_the_navigator_without_a_judge(world):
    from splam_filter.loop import Perception

    robot = DiffDriveRobot(world)
    src = PerfectMetricSource(robot, _wall_points(world.spec, plain=True))
    filt = SlamSafetyFilter(line(), N3DScorer(), FilterConfig(threshold=1.0))
    nav = Navigator(robot, filt, Perception(src), NavigatorConfig(localization="slam"), grid=map_to_grid(world.spec))
    res = nav.run(START, GOAL, np.random.default_rng(0))
    assert res.outcome is NavOutcome.REACHED, res.message
    assert res.failure is None and src.n > 100 and all(d.verdict is Verdict.SAFE for d in res.decisions)
    assert Navigator(robot, filt, src).slam.source is src and Navigator(robot, filt, src).slam.judge is None
    with pytest.raises(TypeError, match="PerceptionSource"):
        Navigator(robot, filt, object())


def test_a_goal_the_costmap_puts_in_collision_is_planned_to_the_nearest_free_cell_and_recorded(world):
    """The goal 0.17 m from the north wall: its robot disc touches the scanned wall cells.  The Nav2-like stack
    plans to the nearest free cell within the goal tolerance (PLANNING_FAILED 'goal is in collision' before),
    and the run records it."""
    from splam_filter.core.errors import GoalInvalidError
    from splam_filter.core.events import EventHub, Kinds
    from splam_filter.core.types import PlanningRequest
    from splam_filter.planners.costmap import CostmapConfig, OnlineCostmap
    from splam_filter.planners.informed_rrt import InformedRRTConfig, InformedRRTPlanner
    from splam_filter.planners.nav_stack import NavStack, NavStackConfig
    from splam_filter.sim.sensors import RangeSensor
    from splam_filter.teb import TebConfig, TebOptimizer

    hub = EventHub()
    texts, adjusted = [], []
    hub.subscribe(lambda e: texts.append(e.payload["text"]), prefix=Kinds.TEXT)
    hub.subscribe(adjusted.append, prefix=Kinds.PLAN_GOAL_ADJUSTED)
    rrt = InformedRRTPlanner(InformedRRTConfig(max_iterations=300, isolation="in_process", turning_radius_m=0.4))
    stack = NavStack(rrt, TebOptimizer(TebConfig(n_poses=15, min_obstacle_dist_m=0.2)), NavStackConfig(horizon_m=1.5),
                     hub=hub)
    robot = DiffDriveRobot(world)
    costmap = OnlineCostmap(CostmapConfig(origin_xy=(-1.0, -1.0), width_m=9.0, height_m=12.0))
    nav = Navigator(robot, stack, FakeGroundTruthSlam(robot, _wall_points(world.spec)), NavigatorConfig(max_cycles=4),
                    range_sensor=RangeSensor(world), costmap=costmap, hub=hub)
    goal = Goal(3.5, 9.78, 0.3)
    res = nav.run(Pose2D(3.5, 8.6, math.radians(90)), goal, np.random.default_rng(0))
    assert res.outcome is NavOutcome.REACHED, res.message
    assert res.goal_adjustments and adjusted
    first = res.goal_adjustments[0]
    assert first["cycle"] == 1 and 0 < first["distance_m"] <= 0.25 and first["adjusted"][1] < goal.y
    assert any("nearest free cell" in t for t in texts)
    with pytest.raises(GoalInvalidError, match="in collision"):  # what the stack did before: refuse the goal
        NavStack(rrt, TebOptimizer(TebConfig(n_poses=15)), NavStackConfig(goal_policy="strict")).plan(
            PlanningRequest(Pose2D(3.5, 8.6, math.radians(90)), goal, world=costmap.grid()))


def test_map_knowledge_is_the_known_grid_or_a_sensor_and_an_empty_costmap_over_the_map():
    from splam_filter.planners.costmap import OnlineCostmap
    from splam_filter.sim.maps import load_map
    from splam_filter.sim.navigator import map_knowledge
    from splam_filter.sim.sensors import RangeSensor
    from splam_filter.sim.world import CameraConfig, World

    spec = load_map("map1")
    known = map_knowledge(spec, None, known_map=True)
    assert set(known) == {"grid"} and known["grid"].occupied.any()
    with World.from_spec(spec, camera=CameraConfig.fast()) as world:
        unknown = map_knowledge(spec, world, known_map=False)
        assert isinstance(unknown["range_sensor"], RangeSensor) and isinstance(unknown["costmap"], OnlineCostmap)
        assert unknown["costmap"].config.width_m == spec.size_x_m + 1.0


def test_the_loop_counts_vetoed_cycles_per_place_for_the_filter():
    # PlanningRequest.vetoes_here comes from here: cycles that ended in a veto, per place (stuck radius and yaw);
    # a cycle the filter let through (PASSED_STUCK) starts the place's count again
    from splam_filter.sim.navigator import _State

    cfg = NavigatorConfig()
    st = _State(source=None)
    a = Pose2D(2.0, 3.0, 0.5)
    assert st.veto_place(a, cfg) is None
    st.count_veto_place(a, None, vetoed=True, passed=False)
    near = Pose2D(2.2, 3.1, 0.5 + math.radians(15))
    place = st.veto_place(near, cfg)
    assert place is not None and place[3] == 1
    st.count_veto_place(near, place, vetoed=True, passed=False)
    assert st.veto_place(a, cfg)[3] == 2
    assert st.veto_place(Pose2D(2.4, 3.0, 0.5), cfg) is None  # beyond 0.3 m
    assert st.veto_place(Pose2D(2.0, 3.0, 0.5 + math.radians(25)), cfg) is None  # turned beyond 20 deg
    st.count_veto_place(a, st.veto_place(a, cfg), vetoed=False, passed=True)
    assert st.veto_place(a, cfg)[3] == 0
    st.count_veto_place(a, st.veto_place(a, cfg), vetoed=False, passed=False)  # a safe cycle changes nothing
    assert st.veto_place(a, cfg)[3] == 0 and len(st.veto_places) == 1
    with pytest.raises(ConfigError, match="stuck_radius_m"):
        NavigatorConfig(stuck_radius_m=-1.0)


class StartCheckingLine:
    """line(), but refusing a start whose robot disc touches an occupied grid cell, as the real planners do."""

    def __init__(self):
        self.inner = line()
        self.starts = []

    def plan(self, request):
        from splam_filter.planners._common import check_pose_valid

        self.starts.append(request.start)
        check_pose_valid(request.world, [request.start.x, request.start.y], 0.18, "start")
        return self.inner.plan(request)


def test_a_believed_start_in_collision_is_planned_from_the_nearest_free_cell_and_recorded(world):
    """0.183 m from the west wall's face the robot is free, but its disc touches an occupied grid cell (cell
    centres + half a cell): the planner refuses the start.  The loop plans from the nearest free cell instead
    (Nav2's start tolerance) and records it; with start_tolerance_m=0 the run fails as before."""
    start, goal = Pose2D(0.075 + 0.183, 5.0, 0.0), Goal(3.5, 5.0, 0.3)
    gen = StartCheckingLine()
    res = _run(world, gen, start=start, goal=goal)
    assert res.outcome is NavOutcome.REACHED, res.message
    assert res.start_adjustments, "the first plan should have been from an adjusted start"
    a = res.start_adjustments[0]
    assert a["cycle"] == 1 and 0 < a["distance_m"] <= 0.1 and a["adjusted"][0] > a["believed"][0]
    strict = _run(world, StartCheckingLine(), start=start, goal=goal, start_tolerance_m=0.0)
    assert strict.outcome is NavOutcome.PLANNING_FAILED and "in collision" in strict.message


def test_start_facing_turns_in_place_before_slam_starts(world):
    """``NavigatorConfig.start_facing`` turns the robot to the heading it returns before the initialisation
    manoeuvre (none of the turn's frames reach SLAM: the fake counts them); None keeps the start heading; a
    non-callable or a NaN heading is a ConfigError naming the option."""
    from splam_filter.planners.global_bernstein import FaceAwayFromRoute

    asked = []

    def face(start, goal, grid):
        asked.append((start, goal, grid is not None))
        return math.radians(-100.0)

    spec = world.spec
    robot = DiffDriveRobot(world)
    slam = FakeGroundTruthSlam(robot, _wall_points(spec))
    nav = Navigator(robot, line(), slam, NavigatorConfig(max_cycles=1, start_facing=face), grid=map_to_grid(spec))
    res = nav.run(START, GOAL, np.random.default_rng(0))
    assert len(asked) == 1 and asked[0][1] == GOAL and asked[0][2]
    assert res.start_turn_deg == pytest.approx(-180.0, abs=1.0)  # 80 deg -> -100 deg: exactly half a turn, taken clockwise here
    xy = res.initialisation.steps[0].true_xy  # the manoeuvre drives along the new heading
    d = xy[len(xy) // 4] - xy[0]
    assert abs(math.degrees(math.atan2(d[1], d[0])) + 100.0) < 5.0
    assert slam.first_t_s > 6.0  # SLAM's first frame comes after the 180 deg turn at 0.5 rad/s (6.3 s)
    plain = _run(world, line(), max_cycles=1, start_facing=lambda s, g, grid: None)
    assert plain.start_turn_deg is None and _run(world, line(), max_cycles=1).start_turn_deg is None
    # the eval's strategy on a straight open run: the robot ends up facing away from the goal
    away = _run(world, line(), max_cycles=1, start_facing=FaceAwayFromRoute())
    assert abs(abs(away.start_turn_deg) - 180.0) < 15.0
    with pytest.raises(ConfigError, match="start_facing"):
        NavigatorConfig(start_facing=3.0)
    with pytest.raises(ConfigError, match="start_facing returned nan"):
        _run(world, line(), max_cycles=1, start_facing=lambda s, g, grid: float("nan"))


class FakeBiasedSource:
    """A fake perception source for the scan-matching test: its pose is the wheel odometry (noiseless here, so the
    truth) moved by a fixed SE(2) bias -- a belief off by a drift -- and its perception is a few true wall points in
    that same biased frame."""

    BIAS = (0.35, -0.25, math.radians(4.0))

    def __init__(self, points_true: np.ndarray, camera) -> None:
        self.odom = None
        self.points_true = points_true
        self.camera = camera

    def _bias(self, x, y):
        bx, by, byaw = self.BIAS
        c, s = math.cos(byaw), math.sin(byaw)
        return c * x - s * y + bx, s * x + c * y + by

    def feed(self, frame):
        self.odom = frame.odometry

    def pose_estimate(self):
        if self.odom is None:
            return None
        x, y = self._bias(self.odom.x, self.odom.y)
        return Pose2D(x, y, self.odom.yaw + self.BIAS[2])

    def perception(self):
        from splam_filter.core.types import PerceptionState

        x, y = self._bias(self.points_true[:, 0], self.points_true[:, 1])
        return PerceptionState(np.column_stack([x, y, self.points_true[:, 2]]), np.eye(4), self.camera)

    @property
    def tracking_state(self):
        return TrackingState.OK


def test_scan_matching_localises_a_drifted_belief_against_the_known_map(world):
    """``scan_matching``: the belief is off by about 0.26 m and 4 deg; without scan matching the robot stops where it
    believes the goal is, 0.4 m or more from it; with it, every cycle's scan matched to the known grid moves the
    belief onto the truth, the run ends within a few centimetres, and the perception's points move with the belief
    (the filter plans with points in the frame it plans in)."""
    from splam_filter.planners.costmap import ObstacleLayer
    from splam_filter.planners.scan_match import ScanMatchConfig
    from splam_filter.sim.robot import RobotConfig
    from splam_filter.sim.sensors import RangeSensor

    spec = world.spec
    wall = np.array([[3.0, 9.9, 1.0], [4.0, 9.9, 1.0]])  # on the north wall of the training room
    seen = []

    class Spy:
        def __init__(self, inner):
            self.inner = inner

        def plan(self, request):
            seen.append((request.start, request.perception))
            return self.inner.plan(request)

    def run(scan_matching):
        seen.clear()
        robot = DiffDriveRobot(world, config=RobotConfig().noiseless())
        cfg = NavigatorConfig(localization="slam", scan_matching=scan_matching, init_attempts=1)
        nav = Navigator(robot, Spy(line()), FakeBiasedSource(wall, world.camera_model()), cfg, grid=map_to_grid(spec),
                        range_sensor=RangeSensor(world), obstacle_layer=ObstacleLayer())
        return nav.run(START, GOAL, np.random.default_rng(0)), list(seen)

    plain, _ = run(None)
    assert plain.outcome is NavOutcome.REACHED and plain.final_error_to_goal_m > 0.35
    assert plain.scan_matches is None
    matched, requests = run(ScanMatchConfig())
    assert matched.outcome is NavOutcome.REACHED and matched.final_error_to_goal_m < 0.3
    b, p = matched.final_belief, matched.final_pose
    assert math.hypot(b.x - p.x, b.y - p.y) < 0.06
    assert matched.scan_matches["counts"].get("accepted", 0) == matched.cycles + 1  # every cycle, and the last check
    assert matched.scan_matches["max_correction_m"] > 0.2  # the first match removed the bias
    start, perceived = requests[-1]
    assert perceived.points_world[:, :2] == pytest.approx(wall[:, :2], abs=0.06)  # the points moved with the belief
    with pytest.raises(ConfigError, match="scan_matching"):
        NavigatorConfig(scan_matching=True)
    with pytest.raises(ConfigError, match="grid= and range_sensor="):
        robot = DiffDriveRobot(world)
        Navigator(robot, line(), FakeBiasedSource(wall, world.camera_model()), NavigatorConfig(scan_matching=ScanMatchConfig()),
                  grid=map_to_grid(spec))
