"""The closed loop: a (filtered or bare) trajectory generator driving the simulated robot.

Each cycle: build the perception state from the perception source (by default
SLAM: its points and pose mapped into the odometry frame by the SLAM-to-odometry
Sim(3), see :mod:`splam_filter.slam.metric_frame`), plan from the robot's
believed pose, execute the first ``execute_m`` of the plan (or the whole
recovery arc when the filter spliced one in) with the closed-loop step of
:mod:`splam_filter.loop` (every camera frame to the source, then to the one
failure judgement), then replan.  The run ends when the goal is reached, SLAM
fails, the robot collides, planning fails or the time limit passes.

Localisation (``NavigatorConfig.localization``):

* ``"odometry"``: the believed pose is wheel odometry (the paper's "+Odom"
  stacks fuse it; here it is used alone, so SLAM failure does not blind the
  robot -- the run still ends on SLAM failure unless ``stop_on_slam_failure``
  is off).
* ``"slam"``: the believed pose is the source's pose estimate (SLAM's camera
  pose mapped through the metric frame), falling back to odometry while it has
  none it trusts.

Perception: pass a :class:`~splam_filter.core.protocols.SlamBackend` (the
navigator wraps it in a :class:`~splam_filter.slam.session.SlamSession` judged by
a :class:`~splam_filter.slam.session.SlamJudge`, fresh for every run), a user's
:class:`~splam_filter.core.protocols.PerceptionSource` (metric VIO, stereo, a
real robot: nothing judges it, so nothing ends the run for perception) or a
:class:`~splam_filter.loop.Perception` (a source and the judge that evaluates it).

The planned trajectory is expressed in the believed frame; the robot executes
it relative to where it really is (a path-following controller with
perfect tracking), so localisation error shows up as real position error.
Ground truth is used only by the judge and the final scoring.
"""

from __future__ import annotations

import contextlib
import math
import time
from dataclasses import dataclass, field, replace
from enum import Enum
from typing import Any

import numpy as np

from splam_filter.core.errors import ConfigError, NoSafeActionError, PlanningError, StartInvalidError
from splam_filter.core.events import EventHub, Kinds, emit
from splam_filter.core.protocols import PerceptionSource, SlamBackend, TrajectoryGenerator
from splam_filter.core.filter import Verdict
from splam_filter.core.types import (
    Goal,
    OccupancyGrid,
    PlanningRequest,
    PlanStatus,
    Pose2D,
    wrap_angle,
)
from splam_filter.loop import (
    InitRule,
    InitStatus,
    Perception,
    StepStatus,
    TextureSearch,
    execute,
    initialise,
    slam_perception,
    turn_to,
)
from splam_filter.sim.robot import DiffDriveRobot
from splam_filter.slam.failure import FailureConfig, FailureVerdict


class NavOutcome(Enum):
    REACHED = "reached"
    SLAM_FAILED = "slam_failed"
    SLAM_NOT_INITIALIZED = "slam_not_initialized"
    COLLISION = "collision"
    PLANNING_FAILED = "planning_failed"
    TIME_LIMIT = "time_limit"


#: the extra clearance asked of an adjusted start (NavigatorConfig.start_tolerance_m), before settling for none
START_MARGIN_M = 0.05


@dataclass(frozen=True)
class NavigatorConfig:
    """``execute_m``: how much of each plan runs before replanning; None (default): the safety filter's
    ``step_length_m`` (1.0 m, the paper's step; 1.0 m without a filter); see :class:`Navigator`.
    ``max_time_s`` / ``max_cycles``: limits.  ``init_attempts``: initialisation manoeuvres tried.
    ``init_settle``: once initialised, the manoeuvre is repeated (at most this many times, same heading) until the
    perception source offers a perception state, so the first plan is not made blind (``loop.initialise``'s
    ``settle``; recorded in ``InitOutcome.settle_manoeuvres``).
    ``init_texture_search``: when the first manoeuvre (at the start heading) does not initialise, look
    around and run the remaining attempts facing the most textured free headings
    (:class:`~splam_filter.loop.TextureSearch`: camera images and odometry only; the collision check uses the
    known grid, or the costmap after one range scan).  On by default: two built-in tasks (map2 ``back``,
    map3 ``middle_to_east``) start facing a plain wall and never initialise without it; starts that
    initialise at once are unchanged.  None: every manoeuvre at the start heading.
    ``localization``: "odometry" or "slam" (module docstring).  ``stop_on_slam_failure``:
    end the run at the first failure verdict (True: the paper counts a run with a SLAM failure as failed).
    ``plan_time_budget_s``: passed to each request.
    ``stuck_radius_m`` / ``stuck_yaw_rad``: what "the same place" means when the loop counts the cycles that
    ended in a filter's veto, per place, and passes the count as ``PlanningRequest.vetoes_here``
    (``FilterConfig.max_vetoes_at_pose``: the filter's way out of a limit cycle); a cycle the filter let through
    starts that place's count again.
    ``start_tolerance_m``: when the believed start is in collision (a drifting belief next to a wall; the planner
    raises :class:`~splam_filter.core.errors.StartInvalidError`), plan once more from the nearest free cell within
    this distance, as a Nav2 planner's start tolerance does, and record it (``NavResult.start_adjustments``); the
    robot executes the plan's relative motion from where it truly is.  0: fail the run instead.
    ``max_costmap_clears``: with an online costmap (the navigation stack), a cycle whose planning fails (the
    global planner finds no path, or every recovery arc collides in the costmap) clears the costmap to the current
    scan and plans once more -- Nav2's ``ClearCostmap`` recovery: scans integrated at a drifting believed pose
    smear walls across doors and leave stale cells, and a later scan does not undo them in time (Table 2 odom
    runs on map5: 4 of 4 ended "no exact solution" from Informed RRT*).  At most this many clears per run,
    recorded in ``NavResult.costmap_clears``; 0: fail the run at once.  A filter's veto of a scored step is
    never retried this way (no costmap makes an unsafe motion safe).
    ``start_facing``: a function ``(believed start Pose2D, Goal, known OccupancyGrid or None) -> yaw (rad) or None``
    the robot turns in place to face before SLAM starts (the turn is not fed to SLAM; None: keep the start
    heading), e.g. :class:`~splam_filter.planners.global_bernstein.FaceAwayFromRoute`, which turns the camera
    away from the route's first leg so the robot can drive it backwards looking at what it has mapped;
    recorded in ``NavResult.start_turn_deg``.  None (default): the task's start heading.
    ``anchored_perception``: when the source has no perception because its metric frame is untrusted while it still
    tracks (``unusable_reason() == "metric_frame_untrusted"``), plan with the source's ``anchored_perception(belief)``
    instead (:meth:`~splam_filter.slam.session.SlamSession.anchored_perception`: the tracked points relative to
    SLAM's camera, placed at the believed camera pose), so the filter scores the cycle rather than passing it
    unscored; counted in ``NavResult.anchored_cycles``.  False (default): such a cycle is planned without one.
    ``scan_matching``: a :class:`~splam_filter.planners.scan_match.ScanMatchConfig` to localise against the known
    map as well, as a Nav2 robot with a map runs AMCL: before every plan the range scan is matched to the known grid
    from the believed pose (:class:`~splam_filter.planners.scan_match.ScanMatcher`); an accepted match replaces the
    belief, and the correction it implies (an SE(2) from the source's frame to the map's) is kept and applied to
    the source's later poses and perceptions -- the perception's points move with it, so the filter predicts N3D
    in the frame it plans in -- until the next accepted match.  SLAM itself is untouched.  Why: the belief (SLAM's
    pose through the metric frame fitted to wheel odometry) carries the wheels' heading drift; of the map2 runs
    reached by belief in Table 1 at 640x480 most ended 0.31-0.52 m from the goal by ground truth.  Measured so far
    (``docs/results/eval/table1_640det_scan_7ec871f``, partial, paired with ``table1_640det_848e20f``; "One change at
    a time" in ``docs/RESULTS.md``): n3d reaches map2 by ground truth in 7 of 9 seeds against 2, but with an exact
    belief a q run can repeat one limit cycle exactly (map1).  Needs a known grid and a range sensor; counted in
    ``NavResult.scan_matches``.  None (default): the source alone."""

    execute_m: float | None = None
    max_time_s: float = 300.0
    max_cycles: int = 200
    init_attempts: int = 3
    init_distance_m: float = 0.4
    init_texture_search: TextureSearch | None = field(default_factory=TextureSearch)
    localization: str = "odometry"
    stop_on_slam_failure: bool = True
    plan_time_budget_s: float = 2.0
    failure: FailureConfig = field(default_factory=FailureConfig)
    stuck_radius_m: float = 0.3
    stuck_yaw_rad: float = math.radians(20.0)
    start_tolerance_m: float = 0.1
    max_costmap_clears: int = 3
    init_settle: int = 2
    start_facing: Any = None
    anchored_perception: bool = False
    scan_matching: Any = None

    def __post_init__(self) -> None:
        if self.scan_matching is not None:
            from splam_filter.planners.scan_match import ScanMatchConfig

            if not isinstance(self.scan_matching, ScanMatchConfig):
                raise ConfigError(f"NavigatorConfig.scan_matching must be None or a ScanMatchConfig, "
                                  f"got {self.scan_matching!r}")
        if not isinstance(self.anchored_perception, bool):
            raise ConfigError(f"NavigatorConfig.anchored_perception must be a bool, got {self.anchored_perception!r}")
        if isinstance(self.init_settle, bool) or not isinstance(self.init_settle, int) or self.init_settle < 0:
            raise ConfigError(f"NavigatorConfig.init_settle must be an integer >= 0, got {self.init_settle!r}")
        if isinstance(self.max_costmap_clears, bool) or not isinstance(self.max_costmap_clears, int) \
                or self.max_costmap_clears < 0:
            raise ConfigError(f"NavigatorConfig.max_costmap_clears must be an integer >= 0, got {self.max_costmap_clears!r}")
        for name in ("stuck_radius_m", "stuck_yaw_rad", "start_tolerance_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ConfigError(f"NavigatorConfig.{name} must be a finite number >= 0, got {v!r}")
        if self.execute_m is not None and not (isinstance(self.execute_m, (int, float)) and self.execute_m > 0):
            raise ConfigError(f"NavigatorConfig.execute_m must be None (derived) or a number > 0, got {self.execute_m!r}")
        if not (self.max_time_s > 0 and self.max_cycles >= 1 and self.init_attempts >= 1):
            raise ConfigError("NavigatorConfig: max_time_s must be > 0, max_cycles and init_attempts >= 1")
        if self.init_texture_search is not None and not isinstance(self.init_texture_search, TextureSearch):
            raise ConfigError(f"NavigatorConfig.init_texture_search must be a TextureSearch or None, "
                              f"got {self.init_texture_search!r}")
        if self.start_facing is not None and not callable(self.start_facing):
            raise ConfigError(f"NavigatorConfig.start_facing must be None or a function (start, goal, grid) -> yaw, "
                              f"got {self.start_facing!r}")
        if self.localization not in ("odometry", "slam"):
            raise ConfigError(f"NavigatorConfig.localization must be 'odometry' or 'slam', got {self.localization!r}")


@dataclass(frozen=True, eq=False)
class NavResult:
    """The outcome of one run.  ``decisions``: every filter decision of every cycle, in order.
    ``initialisation``: the :class:`~splam_filter.loop.InitOutcome` (attempts, the look-around's headings and
    texture scores).  ``goal_adjustments``: every cycle whose plan moved a goal in collision to the nearest
    free cell (``NavStack``'s ``info["goal_adjustment"]`` with ``cycle`` and ``sim_time_s``)."""

    outcome: NavOutcome
    message: str
    cycles: int
    sim_time_s: float
    wall_time_s: float
    distance_m: float
    final_pose: Pose2D
    final_error_to_goal_m: float
    n_vetoes: int
    decisions: tuple[Any, ...]
    failure: FailureVerdict | None
    executed_xy: np.ndarray
    plan_status: PlanStatus | None = None
    initialisation: Any = None  # the loop.InitOutcome (attempts, look-around headings and texture, steps)
    goal_adjustments: tuple[dict, ...] = ()  # per cycle whose plan moved the goal (NavStack's goal tolerance)
    start_adjustments: tuple[dict, ...] = ()  # per cycle planned from a free cell next to a start in collision
    failure_pose: Pose2D | None = None  # the TRUE base pose at the frame of ``failure`` (None without one)
    costmap_clears: tuple[dict, ...] = ()  # per planning failure answered by clearing the costmap (max_costmap_clears)
    # how the motion during which ``failure`` came was judged: the verdicts (``Verdict.value``) of that cycle's
    # filter decisions, outermost last; () when no filter judged it (naive); None without a failure, or when it
    # came before the first planning cycle (initialisation: ``failure_in_init``)
    failure_decisions: tuple[str, ...] | None = None
    failure_in_init: bool = False
    # the planning cycles whose request had no perception, by the source's ``unusable_reason()`` (``SlamSession``:
    # not_tracking / no_metric_frame / metric_frame_untrusted; ``unknown`` for a source that cannot say)
    blind_cycles: dict[str, int] = field(default_factory=dict)
    start_turn_deg: float | None = None  # NavigatorConfig.start_facing: the in-place turn before SLAM started
    # the planning cycles whose request had an anchored perception instead of none (NavigatorConfig.anchored_perception)
    anchored_cycles: int = 0
    # where the robot believed it was when the run ended (``NavigatorConfig.localization``): REACHED means this was in
    # the goal disc; ``final_pose`` is the truth
    final_belief: Pose2D | None = None
    # NavigatorConfig.scan_matching: the cycles' matches by ScanMatchStatus value, and the accepted corrections'
    # median / largest size (m, deg); None without scan matching
    scan_matches: dict | None = None

    @property
    def success(self) -> bool:
        return self.outcome is NavOutcome.REACHED




class Navigator:
    """Runs ``generator`` in ``robot``'s world until the task ends.

    ``slam``: a :class:`SlamBackend` (wrapped per run in a SLAM session and its failure judge), a user's
    :class:`PerceptionSource` (nothing judges it) or a :class:`~splam_filter.loop.Perception` (a source and its
    judge); module docstring.  A user's source is fed as it is: give each run a fresh one.
    ``grid``: what the planner knows of the map in advance (None: nothing).
    ``range_sensor`` + ``costmap``: the navigation-stack setting: before every
    plan the robot scans with its planar range sensor and the scan is
    integrated into the online costmap at the believed pose; the planner gets
    that costmap (unknown space free), never the map.  ``grid`` + ``range_sensor`` + ``obstacle_layer`` (a
    :class:`~splam_filter.planners.costmap.ObstacleLayer`): the known map with the robot's current scan laid
    over it at the believed pose before every plan (the scan puts what it sees where it is relative to the
    robot; the known grid, in the believed frame, is off by the belief's error).  ``hub``: receives
    ``plan.trajectory`` and ``filter.decision`` events (and the robot's and
    SLAM's if they share it).

    ``config.execute_m`` is resolved here (:attr:`config` holds the result): None derives it from the
    smallest ``FilterConfig.step_length_m`` of the safety filters in ``generator``'s stack (1.0 m without a
    filter); an explicit value larger than that raises :class:`ConfigError` (the robot would drive motion no
    filter scored).  A layer of the stack configured with a smaller robot radius than ``robot``'s raises
    :class:`ConfigError` too.
    """

    def __init__(self, robot: DiffDriveRobot, generator: TrajectoryGenerator,
                 slam: SlamBackend | PerceptionSource | Perception,
                 config: NavigatorConfig | None = None, *, grid: OccupancyGrid | None = None,
                 range_sensor=None, costmap=None, obstacle_layer=None,
                 hub: EventHub | None = None, backend_name: str = "slam") -> None:
        if not isinstance(generator, TrajectoryGenerator):
            raise TypeError(f"Navigator needs a TrajectoryGenerator, got {type(generator).__name__}")
        if not isinstance(slam, Perception) and not hasattr(slam, "track"):
            if not isinstance(slam, PerceptionSource):
                raise TypeError(f"Navigator needs a SlamBackend, a PerceptionSource or a loop.Perception (a source "
                                f"and its judge), got {type(slam).__name__}")
            slam = Perception(slam)  # a source alone: deployment, nothing judges it
        if costmap is not None and obstacle_layer is not None:
            raise ConfigError("Navigator: an online costmap and an obstacle layer exclude each other: the costmap is "
                              "built from scans alone, the obstacle layer lays a scan over the known grid; choose one")
        if (range_sensor is None) != (costmap is None and obstacle_layer is None):
            raise ConfigError("Navigator: pass range_sensor with an online costmap or an obstacle layer, and neither "
                              "without one")
        if grid is not None and costmap is not None:
            raise ConfigError("Navigator: a known grid and an online costmap exclude each other; choose one")
        if obstacle_layer is not None and grid is None:
            raise ConfigError("Navigator: an obstacle layer is laid over the known grid: pass grid= too (or use an "
                              "online costmap when nothing is known in advance)")
        if obstacle_layer is not None and not hasattr(obstacle_layer, "over"):
            raise TypeError(f"Navigator: obstacle_layer must be an ObstacleLayer, got {type(obstacle_layer).__name__}")
        config = config or NavigatorConfig()
        if not isinstance(config, NavigatorConfig):
            raise TypeError(f"Navigator needs a NavigatorConfig, got {type(config).__name__}")
        self.range_sensor = range_sensor
        self.costmap = costmap
        self.obstacle_layer = obstacle_layer
        self.robot = robot
        self.generator = generator
        self.slam = slam
        self.config = replace(config, execute_m=resolve_execute_m(config.execute_m, generator))
        check_robot_radius(generator, robot.config.radius_m)
        self.grid = grid
        self.hub = hub
        self.backend_name = backend_name
        self.scan_matcher = None
        if self.config.scan_matching is not None:
            if grid is None or range_sensor is None:
                raise ConfigError("Navigator: NavigatorConfig.scan_matching localises against the known map with the "
                                  "range sensor: pass grid= and range_sensor= (with an obstacle_layer), or leave "
                                  "scan_matching None")
            from splam_filter.planners.scan_match import ScanMatcher

            self.scan_matcher = ScanMatcher(grid, self.config.scan_matching)

    def _perception(self) -> Perception:
        """The run's perception: a fresh SLAM session and judge around the backend, or the user's."""
        if isinstance(self.slam, Perception):
            return self.slam
        return slam_perception(self.slam, self.robot.world, failure=self.config.failure, hub=self.hub,
                               backend_name=self.backend_name)

    def run(self, start: Pose2D, goal: Goal, rng: np.random.Generator) -> NavResult:
        cfg = self.config
        t_wall = time.perf_counter()
        robot = self.robot
        robot.reset(start)
        if self.costmap is not None:
            self.costmap.reset()
        perception = self._perception()
        st = _State(perception.source)
        xy = [np.array([[start.x, start.y]])]
        init = None

        def finish(outcome: NavOutcome, msg: str, status: PlanStatus | None = None) -> NavResult:
            pose = robot.pose
            pts = np.concatenate(xy)
            dist = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()) if len(pts) > 1 else 0.0
            emit(self.hub, Kinds.TEXT, robot.clock_s, text=f"navigation: {outcome.value}: {msg}",
                 level="info" if outcome is NavOutcome.REACHED else "warn")
            return NavResult(outcome, msg, st.cycles, robot.clock_s, time.perf_counter() - t_wall, dist, pose,
                             math.hypot(pose.x - goal.x, pose.y - goal.y), st.vetoes, tuple(st.decisions),
                             st.failure, pts, status, init, tuple(st.goal_adjustments),
                             tuple(st.start_adjustments), st.failure_pose, tuple(st.costmap_clears),
                             st.failure_decisions, st.failure_in_init, dict(st.blind_cycles), start_turn,
                             st.anchored_cycles, st.belief(robot.odometry, cfg.localization),
                             st.scan_match_summary() if self.scan_matcher is not None else None)

        # ---- monocular initialisation: a short translation, retried (failures before it are not navigation's);
        # first a look around toward texture, collision-checked on what the robot knows (grid, or one scan)
        def scanned_grid() -> OccupancyGrid:  # one scan into the costmap, only if the robot has to look around
            scan = self.range_sensor.scan(robot.pose, rng)
            self.costmap.integrate(robot.odometry, scan.angles_rad, scan.ranges_m)
            return self.costmap.grid()

        start_turn = None
        if cfg.start_facing is not None:  # face where the start strategy says, before SLAM sees anything
            yaw0 = robot.odometry.yaw
            target = cfg.start_facing(robot.odometry, goal, self.grid)
            if target is not None:
                if not (isinstance(target, (int, float)) and math.isfinite(target)):
                    raise ConfigError(f"NavigatorConfig.start_facing returned {target!r}; it must return a finite "
                                      f"yaw in radians or None")
                turn_to(robot, float(target), rng)
                start_turn = math.degrees(math.atan2(math.sin(target - yaw0), math.cos(target - yaw0)))
                emit(self.hub, Kinds.TEXT, robot.clock_s, level="info",
                     text=f"start: turned {start_turn:.0f} deg in place to face {math.degrees(target):.0f} deg "
                          f"({type(cfg.start_facing).__name__}) before initialising")

        init_grid = scanned_grid if self.costmap is not None else self.grid
        init = initialise(robot, rng, perception, attempts=cfg.init_attempts, distance_m=cfg.init_distance_m,
                          rule=InitRule.TRACKED_ONCE, stop_on_failure=cfg.stop_on_slam_failure,
                          texture_search=cfg.init_texture_search, grid=init_grid, settle=cfg.init_settle)
        if init.look_around is not None:
            la = init.look_around
            emit(self.hub, Kinds.TEXT, robot.clock_s, level="info",
                 text=f"initialisation: looked around ({len(la.scores)} headings, texture {list(la.scores)}), "
                      f"manoeuvres at {[round(math.degrees(la.offsets_rad[i])) for i in la.chosen]} deg "
                      f"from the start heading")
        xy.extend(o.true_xy for o in init.steps)
        if init.status is InitStatus.COLLISION:
            return finish(NavOutcome.COLLISION, init.message)
        if not init.initialized:
            return finish(NavOutcome.SLAM_NOT_INITIALIZED, init.message)
        if init.settle_manoeuvres:
            emit(self.hub, Kinds.TEXT, robot.clock_s, level="info",
                 text=f"initialisation: {init.settle_manoeuvres} settle manoeuvre(s) until SLAM's metric frame was "
                      f"usable ({init.message})")
            bad = next((o for o in init.steps[-init.settle_manoeuvres:] if o.failure is not None), None)
            if bad is not None:
                st.failure, st.failure_pose = bad.failure, bad.failure_pose
                st.failure_in_init = True
                if cfg.stop_on_slam_failure:
                    return finish(NavOutcome.SLAM_FAILED, f"SLAM failure in a settle manoeuvre: {bad.message}")

        while True:
            raw = st.raw_belief(robot.odometry, cfg.localization)
            belief = st.in_map_frame(raw)
            scan = None
            if self.scan_matcher is not None:  # localise against the known map (NavigatorConfig.scan_matching)
                scan = self.range_sensor.scan(robot.pose, rng)
                belief = self._match(st, raw, belief, scan, robot)
            if goal.reached_by(belief):
                return finish(NavOutcome.REACHED, f"goal reached after {st.cycles} cycles")
            if robot.clock_s >= cfg.max_time_s or st.cycles >= cfg.max_cycles:
                return finish(NavOutcome.TIME_LIMIT, f"limit reached ({robot.clock_s:.0f} s, {st.cycles} cycles)")
            world_grid = self.grid
            if self.costmap is not None:
                scan = self.range_sensor.scan(robot.pose, rng)
                self.costmap.integrate(belief, scan.angles_rad, scan.ranges_m)
                world_grid = self.costmap.grid()
            elif self.obstacle_layer is not None:  # the known grid with the scan taken now laid over it
                if scan is None:
                    scan = self.range_sensor.scan(robot.pose, rng)
                world_grid = self.obstacle_layer.over(self.grid, belief, scan.angles_rad, scan.ranges_m,
                                                      scan.max_range_m)
            place = st.veto_place(belief, cfg)  # the loop's count of vetoed cycles from here (limit cycles)
            perceived = st.corrected(st.source.perception())
            if perceived is None:
                why = getattr(st.source, "unusable_reason", None)
                why = (why() if callable(why) else None) or "unknown"
                anchor = getattr(st.source, "anchored_perception", None)
                if cfg.anchored_perception and why == "metric_frame_untrusted" and callable(anchor):
                    perceived = anchor(belief)  # the points SLAM tracks now, at the believed camera
                if perceived is None:
                    st.blind_cycles[why] = st.blind_cycles.get(why, 0) + 1
                else:
                    st.anchored_cycles += 1
            req = PlanningRequest(start=belief, goal=goal, world=world_grid, perception=perceived,
                                  seed=int(rng.integers(2**31)), time_budget_s=cfg.plan_time_budget_s,
                                  vetoes_here=int(place[3]) if place is not None else 0,
                                  avoid_xy=tuple(st.avoid_xy))
            try:  # every layer's own plan.trajectory arrives as plan.inner: the cycle publishes one plan.trajectory
                plan = self._plan(req)
            except StartInvalidError as e:
                moved = self._free_start(req, robot.config.radius_m)
                if moved is None:
                    return finish(NavOutcome.PLANNING_FAILED, str(e), e.status)
                d = math.hypot(moved.x - req.start.x, moved.y - req.start.y)
                st.start_adjustments.append({"cycle": st.cycles + 1, "sim_time_s": robot.clock_s, "distance_m": d,
                                             "believed": [req.start.x, req.start.y], "adjusted": [moved.x, moved.y]})
                emit(self.hub, Kinds.TEXT, robot.clock_s, level="warn",
                     text=f"cycle {st.cycles + 1}: believed start in collision, planned from the nearest free cell "
                          f"{d:.2f} m away ({moved.x:.2f}, {moved.y:.2f})")
                req = replace(req, start=moved)
                try:
                    plan = self._plan(req)
                except PlanningError as e2:
                    return finish(NavOutcome.PLANNING_FAILED, str(e2), e2.status)
            except PlanningError as e:
                plan = self._clear_costmap_and_replan(req, e, st, robot, rng, belief)
                if plan is None:
                    return finish(NavOutcome.PLANNING_FAILED, str(e), e.status)
            st.cycles += 1
            new = [d for d in plan.interventions if d.vetoed]
            st.vetoes += len(new)
            # where the vetoed steps would have ended, believed frame: a global planner routes around them
            st.avoid_xy.extend((float(d.step.end_pose.x), float(d.step.end_pose.y)) for d in new if d.step is not None)
            st.count_veto_place(belief, place, vetoed=bool(new),
                                passed=any(d.verdict is Verdict.PASSED_STUCK for d in plan.interventions))
            st.decisions.extend(plan.interventions)
            adj = plan.info.get("goal_adjustment") if isinstance(plan.info, dict) else None
            if adj:  # a navigation stack planned to the nearest free cell: say so and keep it in the result
                st.goal_adjustments.append({"cycle": st.cycles, "sim_time_s": robot.clock_s, **adj})
                emit(self.hub, Kinds.TEXT, robot.clock_s, level="warn",
                     text=f"cycle {st.cycles}: goal in collision in the costmap, planned to the nearest free cell "
                          f"{adj['distance_m']:.2f} m away ({adj['adjusted'][0]:.2f}, {adj['adjusted'][1]:.2f})")
            emit(self.hub, Kinds.PLAN, robot.clock_s, generator=plan.generator, trajectory=plan.trajectory)
            # the committed prefix (a filter's recovery arc, carried through every wrapper) or the first execute_m
            step = plan.prefix_to_execute(cfg.execute_m)
            # the prefix is in the believed frame: the robot executes it relative to where it truly is
            out = execute(robot, step, rng, perception, planned_from=req.start, stop_on_failure=cfg.stop_on_slam_failure)
            xy.append(out.true_xy)
            if st.failure is None:
                st.failure, st.failure_pose = out.failure, out.failure_pose
                if st.failure is not None:  # this cycle's motion broke SLAM: keep how the filter(s) judged it
                    st.failure_decisions = tuple(d.verdict.value for d in plan.interventions)
            if out.status is StepStatus.COLLISION:
                return finish(NavOutcome.COLLISION, out.message)
            if out.status is StepStatus.LIMIT_VIOLATION:
                return finish(NavOutcome.PLANNING_FAILED, f"the plan violates the robot's limits: {out.message}",
                              PlanStatus.INNER_FAILED)
            if st.failure is not None and cfg.stop_on_slam_failure:
                return finish(NavOutcome.SLAM_FAILED, out.message if out.status is StepStatus.FAILED else
                              f"SLAM failure: {st.failure.reason.name}")

    def _match(self, st: "_State", raw: Pose2D, belief: Pose2D, scan, robot) -> Pose2D:
        """One scan match from ``belief`` (the source's ``raw`` belief corrected by the last accepted match): the
        new belief; an accepted match sets the correction from ``raw``."""
        off = float(getattr(getattr(self.range_sensor, "config", None), "forward_offset_m", 0.0) or 0.0)
        res = self.scan_matcher.match(belief, scan.angles_rad, scan.ranges_m, forward_offset_m=off)
        st.scan_results.append(res)
        if not res.accepted:
            emit(self.hub, Kinds.TEXT, robot.clock_s, level="info",
                 text=f"scan matching: {res.status.value} ({res.n_hits} hits, {res.inlier_fraction:.0%} on the map's "
                      f"walls); belief kept")
            return belief
        st.set_correction(res.pose, raw)
        return res.pose

    def _clear_costmap_and_replan(self, req: PlanningRequest, error: PlanningError, st: "_State", robot, rng,
                                  belief: Pose2D):
        """Nav2's ClearCostmap recovery (``NavigatorConfig.max_costmap_clears``): the plan of the cleared costmap,
        or None (no costmap, no clears left, a veto of a scored step, or the replan fails too)."""
        if self.costmap is None or len(st.costmap_clears) >= self.config.max_costmap_clears:
            return None
        if isinstance(error, NoSafeActionError):
            d = error.decision
            if d is None or len(d.candidates) or not len(d.rejected):
                return None  # the filter judged the scored motions unsafe for SLAM: clearing obstacles changes nothing
        scan = self.range_sensor.scan(robot.pose, rng)
        self.costmap.reset()
        self.costmap.integrate(belief, scan.angles_rad, scan.ranges_m)
        req = replace(req, world=self.costmap.grid())
        entry = {"cycle": st.cycles + 1, "sim_time_s": robot.clock_s, "error": f"{type(error).__name__}: {error}"}
        try:
            plan = self._plan(req)
        except PlanningError as e2:
            entry["replanned"] = False
            st.costmap_clears.append(entry)
            emit(self.hub, Kinds.TEXT, robot.clock_s, level="warn",
                 text=f"cycle {st.cycles + 1}: planning failed, costmap cleared to the current scan; failed again: {e2}")
            return None
        entry["replanned"] = True
        st.costmap_clears.append(entry)
        emit(self.hub, Kinds.TEXT, robot.clock_s, level="warn",
             text=f"cycle {st.cycles + 1}: planning failed ({type(error).__name__}); costmap cleared to the current "
                  "scan and replanned")
        return plan

    def _plan(self, req: PlanningRequest):
        with (self.hub.inner_planning() if self.hub is not None else contextlib.nullcontext()):
            return self.generator.plan(req)

    def _free_start(self, req: PlanningRequest, radius_m: float) -> Pose2D | None:
        """The nearest free cell to the believed start within ``start_tolerance_m`` (its heading kept), or None."""
        from splam_filter.planners._common import nearest_free_goal

        tol = self.config.start_tolerance_m
        if tol <= 0 or req.world is None:
            return None
        # with a margin first: a planner's own dense clearance check adds its margin to the radius (Bernstein:
        # 0.191 m for the 0.18 m robot), and a cell free by the grid rule alone failed it (map2, odom run)
        for margin in (START_MARGIN_M, 0.0):
            xy = nearest_free_goal(req.world, (req.start.x, req.start.y), radius_m + margin, tol)
            if xy is not None and (xy[0], xy[1]) != (req.start.x, req.start.y):
                return Pose2D(xy[0], xy[1], req.start.yaw)
        return None


def map_knowledge(spec: Any, world: Any, *, known_map: bool, obstacle_layer: bool = False) -> dict[str, Any]:
    """:class:`Navigator` keyword arguments for what the planner knows of the map ``spec`` in ``world``:
    ``known_map`` -- the ground-truth occupancy grid (``grid``; with ``obstacle_layer`` also a planar range
    sensor whose current scan is laid over it, ``range_sensor`` + ``obstacle_layer``); otherwise nothing in
    advance: a planar range sensor and an empty online costmap covering the map with a 0.5 m margin
    (``range_sensor``, ``costmap``)."""
    from splam_filter.sim.sensors import RangeSensor

    if known_map:
        from splam_filter.sim.grid import map_to_grid

        if not obstacle_layer:
            return {"grid": map_to_grid(spec)}
        from splam_filter.planners.costmap import ObstacleLayer

        return {"grid": map_to_grid(spec), "range_sensor": RangeSensor(world), "obstacle_layer": ObstacleLayer()}
    if obstacle_layer:
        raise ConfigError("map_knowledge: an obstacle layer needs the known map (known_map=True); without it the "
                          "online costmap is built from the same scans")
    from splam_filter.planners.costmap import CostmapConfig, OnlineCostmap

    return {"range_sensor": RangeSensor(world),
            "costmap": OnlineCostmap(CostmapConfig(origin_xy=(-0.5, -0.5), width_m=spec.size_x_m + 1.0,
                                                   height_m=spec.size_y_m + 1.0))}


def _layers(generator: Any) -> list[Any]:
    """Every layer of ``generator``'s stack, outermost first (walks the explicit ``inner`` accessor of every
    wrapper and a navigation stack's ``global_planner`` / ``local_optimizer``)."""
    # every GeneratorWrapper layer (``inner``), plus the parts of a NavStack that plan but are not layers
    out, seen, todo = [], set(), [generator]
    while todo:
        g = todo.pop(0)
        if g is None or id(g) in seen:
            continue
        seen.add(id(g))
        out.append(g)
        todo.extend(getattr(g, name, None) for name in ("inner", "global_planner", "local_optimizer"))
    return out


def _filters_in(generator: Any) -> list[Any]:
    """The safety filters anywhere in ``generator``'s stack, outermost first."""
    from splam_filter.core.filter import SlamSafetyFilter

    return [g for g in _layers(generator) if isinstance(g, SlamSafetyFilter)]


def check_robot_radius(generator: Any, radius_m: float) -> None:
    """Raise :class:`ConfigError` when a layer of the stack plans with a smaller robot radius than the robot's
    (its ``config.robot_radius_m``, or a filter's ``config.recovery.robot_radius_m``): its plans could touch."""
    for g in _layers(generator):
        cfg = getattr(g, "config", None)
        for owner, r in ((cfg, getattr(cfg, "robot_radius_m", None)),
                         (getattr(cfg, "recovery", None), getattr(getattr(cfg, "recovery", None), "robot_radius_m", None))):
            if isinstance(r, (int, float)) and r < radius_m - 1e-12:
                raise ConfigError(f"{g!r} plans with robot_radius_m={r:g} m ({type(owner).__name__}) but the robot's "
                                  f"radius is {radius_m:g} m (RobotConfig.radius_m); give the planner the robot's "
                                  "geometry (splam_filter.core.robot.ROBOT_RADIUS_M by default)")


def resolve_execute_m(execute_m: float | None, generator: Any) -> float:
    """How far each plan is executed: the filters' step length (the motion they scored) unless set smaller.

    None: the smallest ``step_length_m`` of the safety filters in the stack, or 1.0 m (the paper's step)
    without one.  A value larger than a filter's step length raises :class:`ConfigError`.
    """
    steps = [f.config.step_length_m for f in _filters_in(generator)]
    if execute_m is None:
        return float(min(steps)) if steps else 1.0
    if steps and execute_m > min(steps) + 1e-9:
        raise ConfigError(f"NavigatorConfig.execute_m={execute_m:g} m exceeds the safety filter's step length "
                          f"{min(steps):g} m (FilterConfig.step_length_m): the robot would drive motion no filter "
                          "scored; leave execute_m None to derive it, or lengthen the filter's step")
    return float(execute_m)


class _State:
    """What the navigator remembers: the perception source, the first failure verdict and counts."""

    def __init__(self, source: PerceptionSource) -> None:
        self.source = source
        self.failure: FailureVerdict | None = None
        self.failure_pose: Pose2D | None = None  # the true pose at the first failure verdict
        self.failure_decisions: tuple[str, ...] | None = None  # the failing cycle's verdicts (NavResult)
        self.failure_in_init = False
        self.blind_cycles: dict[str, int] = {}  # cycles planned without a perception, by reason (NavResult)
        self.anchored_cycles = 0  # cycles planned with an anchored perception (NavigatorConfig.anchored_perception)
        self.cycles = 0
        self.vetoes = 0
        self.decisions: list[Any] = []
        self.goal_adjustments: list[dict] = []
        self.start_adjustments: list[dict] = []
        self.costmap_clears: list[dict] = []  # NavigatorConfig.max_costmap_clears
        self.veto_places: list[list[float]] = []  # [x, y, yaw, vetoed cycles] (PlanningRequest.vetoes_here)
        self.avoid_xy: list[tuple[float, float]] = []  # vetoed steps' end points (PlanningRequest.avoid_xy)
        self.correction: np.ndarray | None = None  # 3x3 SE(2) map_from_source (NavigatorConfig.scan_matching)
        self.scan_results: list[Any] = []  # every ScanMatchResult, in order

    def veto_place(self, pose: Pose2D, cfg: NavigatorConfig) -> list[float] | None:
        """The nearest remembered place within the stuck radius and yaw of ``pose``, or None."""
        best, best_d = None, math.inf
        for e in self.veto_places:
            d = math.hypot(pose.x - e[0], pose.y - e[1])
            if d <= cfg.stuck_radius_m and abs(float(wrap_angle(pose.yaw - e[2]))) <= cfg.stuck_yaw_rad and d < best_d:
                best, best_d = e, d
        return best

    def count_veto_place(self, pose: Pose2D, place: list[float] | None, *, vetoed: bool, passed: bool) -> None:
        """After a cycle planned from ``pose``: one more veto there, or (let through) its count starts again."""
        if passed and place is not None:
            place[3] = 0.0
        elif vetoed:
            if place is None:
                self.veto_places.append([pose.x, pose.y, pose.yaw, 1.0])
            else:
                place[3] += 1.0

    def raw_belief(self, odom: Pose2D, mode: str) -> Pose2D:
        """The source's belief (``NavigatorConfig.localization``), before any scan-matching correction."""
        if mode == "odometry":
            return odom
        est = self.source.pose_estimate()
        return odom if est is None else est

    def belief(self, odom: Pose2D, mode: str) -> Pose2D:
        """The believed pose: the source's, in the map's frame when a scan match has corrected it."""
        return self.in_map_frame(self.raw_belief(odom, mode))

    def in_map_frame(self, raw: Pose2D) -> Pose2D:
        """A pose of the source's frame in the map's (the last accepted scan match's correction; unchanged without)."""
        if self.correction is None:
            return raw
        T = self.correction @ _se2(raw)
        return Pose2D(float(T[0, 2]), float(T[1, 2]), math.atan2(T[1, 0], T[0, 0]))

    def set_correction(self, matched: Pose2D, raw: Pose2D) -> None:
        self.correction = _se2(matched) @ np.linalg.inv(_se2(raw))

    def corrected(self, perceived: Any) -> Any:
        """A source's perception moved into the map's frame by the current correction (unchanged without one)."""
        if perceived is None or self.correction is None:
            return perceived
        C = self.correction
        T = np.eye(4)
        T[:2, :2], T[:2, 3] = C[:2, :2], C[:2, 2]
        pts = np.asarray(perceived.points_world, dtype=float)
        return replace(perceived, points_world=pts @ T[:3, :3].T + T[:3, 3],
                       world_from_camera=T @ np.asarray(perceived.world_from_camera, dtype=float))

    def scan_match_summary(self) -> dict:
        counts: dict[str, int] = {}
        for r in self.scan_results:
            counts[r.status.value] = counts.get(r.status.value, 0) + 1
        acc = [r for r in self.scan_results if r.accepted]
        out: dict[str, Any] = {"counts": counts}
        if acc:
            out["median_correction_m"] = round(float(np.median([r.correction_m for r in acc])), 4)
            out["max_correction_m"] = round(float(max(r.correction_m for r in acc)), 4)
            out["median_correction_deg"] = round(float(np.median([r.correction_deg for r in acc])), 3)
        return out


def _se2(p: Pose2D) -> np.ndarray:
    c, s = math.cos(p.yaw), math.sin(p.yaw)
    return np.array([[c, -s, p.x], [s, c, p.y], [0.0, 0.0, 1.0]])
