"""Informed RRT* global planner in Reeds-Shepp space (OMPL 2, nanobind bindings).

:class:`InformedRRTPlanner` is a :class:`~splam_filter.core.protocols.TrajectoryGenerator`:

* state space: ``ReedsSheppStateSpace(turning_radius_m)`` (forward and
  backward arcs; cusps allowed), bounded by the grid extent;
* validity: the disc of ``robot_radius_m`` is free, read from a
  :class:`~splam_filter.planners._common.DistanceField` (unknown cells are
  free, outside the grid is occupied);
* motion validation: OMPL's discrete motion validator at
  ``collision_check_resolution_m`` along the Reeds-Shepp curve;
* objective: path length;
* termination: an iteration count (reproducible for a seed); an optional
  wall-clock budget on top (not reproducible, see below);
* only an EXACT solution is success: an approximate one raises
  :class:`~splam_filter.core.errors.NoPathError` (the OMPL / Nav2 distinction;
  OMPL's ``PlannerStatus`` is truthy for approximate solutions, so the status
  is compared with ``EXACT_SOLUTION``).

The solution is interpolated along the Reeds-Shepp curves, its per-sample
direction is read from the motion (backward segments between cusps get -1)
and it is timed at constant speed.

Reproducibility (measured with OMPL 2.0.1)
------------------------------------------
OMPL draws every sampler's seed from one process-wide generator, seeded once
by ``ompl.util.RNG.setSeed``; that call is ignored (with an error line) once
any RNG, space or planner exists in the process.  Planners keep private RNGs
the bindings do not expose (``RNG(localSeed)`` instances only seed RNGs *you*
create).  Hence, with ``isolation="process"`` (the default) every request runs
in a fresh child forked from a clean fork server, which calls
``RNG.setSeed(request.seed + 1)`` first: the same request and seed give the
same path bit for bit, whatever ran before.  With ``isolation="in_process"``
the first plan of a process seeds OMPL (if nothing else used OMPL yet) and
later plans continue the same random stream: a process that issues the same
sequence of requests gets the same sequence of paths, but a repeated request
gets a different path.  A ``time_budget_s`` makes either mode
non-deterministic (the iteration reached depends on the machine's speed).
"""

from __future__ import annotations

import math
import os
import pickle
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from splam_filter.core.errors import (
    ConfigError,
    DependencyNotInstalled,
    GoalInvalidError,
    InvalidInputError,
    NoPathError,
    PlannerTimeoutError,
    SolverFailedError,
    StartInvalidError,
)
from splam_filter.core.events import EventHub, Kinds, emit
from splam_filter.core.robot import ROBOT_RADIUS_M
from splam_filter.core.types import OccupancyGrid, Plan, PlanningRequest, Trajectory
from splam_filter.planners._common import (
    DistanceField,
    check_pose_valid,
    motion_directions,
    obstacle_mask,
    timed_by_constant_speed,
)

__all__ = ["InformedRRTConfig", "InformedRRTPlanner", "RRTResult", "solve_rrt"]

_PLANNERS = ("informed_rrtstar", "rrtstar")
_ISOLATION = ("process", "in_process")


@dataclass(frozen=True)
class InformedRRTConfig:
    """Configuration of :class:`InformedRRTPlanner` (metres, radians, seconds).

    * ``planner``: ``"informed_rrtstar"`` (default) or ``"rrtstar"`` (baseline).
    * ``turning_radius_m``: Reeds-Shepp minimum turning radius (0.5 m; the
      paper's robot turns 30 deg over a 1 m step, radius ~1.9 m - use that for
      a car-like base, a small value for a differential drive).
    * ``robot_radius_m``: disc that must be free (:data:`~splam_filter.core.robot.ROBOT_RADIUS_M`, 0.18 m).
    * ``collision_check_resolution_m``: spacing of validity checks along a motion (0.05 m).
    * ``max_iterations``: planner iterations (the reproducible budget; 1000).
    * ``time_budget_s``: optional wall-clock cap on top (None; not reproducible).
    * ``stop_at_first_solution``: return at the first exact solution (False: RRT* keeps improving until the budget).
    * ``range_m``: maximum extension length (0: OMPL's default, 20% of the space extent).
    * ``goal_bias``: probability of sampling the goal (0.05, OMPL's default).
    * ``goal_threshold_m``: Reeds-Shepp distance at which the goal state counts as reached (0.05 m).
    * ``n_goal_headings``: goal headings tried when ``Goal.yaw`` is None (8, evenly spaced).
    * ``simplify``: shorten the solution with OMPL's ``PathSimplifier.simplifyMax`` (True).
    * ``interpolation_step_m``: sample spacing of the returned path (0.05 m).
    * ``speed_mps``, ``yaw_rate_max_radps``: constant-speed timing (0.3 m/s, 0.5 rad/s).
    * ``free_space_margin_m``: bounds around start and goal when the request has no grid (5 m).
    * ``isolation``: ``"process"`` (default, per-request determinism) or ``"in_process"`` (see module doc).
    * ``process_timeout_s``: a child that does not answer in time is killed (120 s).
    """

    planner: str = "informed_rrtstar"
    turning_radius_m: float = 0.5
    robot_radius_m: float = ROBOT_RADIUS_M
    collision_check_resolution_m: float = 0.05
    max_iterations: int = 1000
    time_budget_s: float | None = None
    stop_at_first_solution: bool = False
    range_m: float = 0.0
    goal_bias: float = 0.05
    goal_threshold_m: float = 0.05
    n_goal_headings: int = 8
    simplify: bool = True
    interpolation_step_m: float = 0.05
    speed_mps: float = 0.3
    yaw_rate_max_radps: float = 0.5
    free_space_margin_m: float = 5.0
    isolation: str = "process"
    process_timeout_s: float = 120.0

    def __post_init__(self) -> None:
        if self.planner not in _PLANNERS:
            raise ConfigError(f"InformedRRTConfig.planner must be one of {_PLANNERS}, got {self.planner!r}")
        if self.isolation not in _ISOLATION:
            raise ConfigError(f"InformedRRTConfig.isolation must be one of {_ISOLATION}, got {self.isolation!r}")
        positive = {
            "turning_radius_m": self.turning_radius_m,
            "collision_check_resolution_m": self.collision_check_resolution_m,
            "goal_threshold_m": self.goal_threshold_m,
            "interpolation_step_m": self.interpolation_step_m,
            "speed_mps": self.speed_mps,
            "yaw_rate_max_radps": self.yaw_rate_max_radps,
            "free_space_margin_m": self.free_space_margin_m,
            "process_timeout_s": self.process_timeout_s,
        }
        for name, v in positive.items():
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"InformedRRTConfig.{name} must be a finite number > 0, got {v!r}")
        for name, v in {"robot_radius_m": self.robot_radius_m, "range_m": self.range_m}.items():
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"InformedRRTConfig.{name} must be a finite number >= 0, got {v!r}")
        if not (isinstance(self.max_iterations, int) and self.max_iterations >= 1):
            raise ConfigError(f"InformedRRTConfig.max_iterations must be an int >= 1, got {self.max_iterations!r}")
        if self.time_budget_s is not None and not (math.isfinite(self.time_budget_s) and self.time_budget_s > 0):
            raise ConfigError(f"InformedRRTConfig.time_budget_s must be None or > 0, got {self.time_budget_s!r}")
        if not (0.0 <= self.goal_bias <= 1.0):
            raise ConfigError(f"InformedRRTConfig.goal_bias must be in [0, 1], got {self.goal_bias!r}")
        if not (isinstance(self.n_goal_headings, int) and self.n_goal_headings >= 1):
            raise ConfigError(f"InformedRRTConfig.n_goal_headings must be an int >= 1, got {self.n_goal_headings!r}")


@dataclass(frozen=True, eq=False)
class RRTResult:
    """What one OMPL solve returned (plain data, picklable).

    ``status``: ``"exact"``, ``"approximate"``, ``"none"`` (no solution at all),
    ``"invalid_start"``, ``"invalid_goal"`` or another OMPL status name, lower case.
    ``seeded``: whether ``RNG.setSeed`` took effect in the solving process.
    ``poses``: (M, 3) interpolated solution (empty unless exact).
    """

    status: str
    poses: np.ndarray
    cost_m: float
    iterations: int
    solve_time_s: float
    seeded: bool
    seed_used: int
    n_vertices: int


# ---------------------------------------------------------------- the solve
def _import_ompl():
    try:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou
    except ImportError as e:  # pragma: no cover - ompl is a hard dependency
        raise DependencyNotInstalled("ompl", "all", "InformedRRTPlanner") from e
    return ob, og, ou


def _so2_yaw(yaw: float) -> float:
    """``yaw`` wrapped into OMPL's SO(2) bounds [-pi, pi).

    OMPL rejects a state outside them as "invalid bounds" (a start yaw of
    exactly pi, as ``Pose2D(..., math.pi)``, would be an invalid start).  The
    guard catches ``(a + pi) % 2pi`` rounding up to 2pi for tiny negative ``a``.
    """
    w = (float(yaw) + math.pi) % (2.0 * math.pi) - math.pi
    return -math.pi if w >= math.pi else w


def _validity_fn(field: DistanceField, radius_m: float, bounds: tuple[float, float, float, float]):
    """A fast scalar validity callable (pure Python bilinear lookup, ~1 us)."""
    vals = np.asarray(field.values_m, dtype=float)
    h, w = vals.shape
    flat = vals.ravel().tolist()
    x0c, y0c = float(field.xs_m[0]), float(field.ys_m[0])
    inv = 1.0 / field.resolution_m
    bx0, bx1, by0, by1 = bounds

    def valid(state) -> bool:
        x = state.getX()
        y = state.getY()
        if not (bx0 <= x < bx1 and by0 <= y < by1):
            return False
        fx = (x - x0c) * inv
        fy = (y - y0c) * inv
        j = int(fx)
        i = int(fy)
        if j < 0 or i < 0 or j >= w - 1 or i >= h - 1:
            return False
        ax = fx - j
        ay = fy - i
        k = i * w + j
        d = (1 - ay) * ((1 - ax) * flat[k] + ax * flat[k + 1]) + ay * ((1 - ax) * flat[k + w] + ax * flat[k + w + 1])
        return d >= radius_m

    return valid


def solve_rrt(
    occupied: np.ndarray | None,
    resolution_m: float,
    origin_xy: tuple[float, float],
    bounds: tuple[float, float, float, float],
    start: tuple[float, float, float],
    goal_xy: tuple[float, float],
    goal_yaw: float | None,
    config: InformedRRTConfig,
    seed: int,
) -> RRTResult:
    """Run one OMPL solve on plain arrays (the unit that runs in a child process).

    ``occupied``: (H, W) obstacle mask (unknown already removed) or None
    for free space inside ``bounds`` = (x_min, x_max, y_min, y_max).
    Seeds OMPL with ``seed + 1`` (OMPL treats 0 as "no seed") when this
    process has not used OMPL yet; ``seeded`` in the result says whether it took.
    """
    ob, og, ou = _import_ompl()
    ou.setLogLevel(ou.LOG_NONE)
    want = int(seed) % (2**31 - 2) + 1
    ou.RNG.setSeed(want)
    seeded = ou.RNG.getSeed() == want
    ou.setLogLevel(ou.LOG_WARN)

    bx0, bx1, by0, by1 = bounds
    if occupied is None:
        # free space: a field with only the outer ring as obstacle
        res = 0.1
        w = max(2, int(math.ceil((bx1 - bx0) / res)))
        h = max(2, int(math.ceil((by1 - by0) / res)))
        grid = OccupancyGrid(np.zeros((h, w), dtype=bool), res, (bx0, by0))
    else:
        grid = OccupancyGrid(occupied, resolution_m, origin_xy)
    field = DistanceField.from_grid(grid)

    space = ob.ReedsSheppStateSpace(config.turning_radius_m)
    rb = ob.RealVectorBounds(2)
    rb.setLow(0, bx0)
    rb.setHigh(0, bx1)
    rb.setLow(1, by0)
    rb.setHigh(1, by1)
    space.setBounds(rb)
    si = ob.SpaceInformation(space)
    si.setStateValidityChecker(_validity_fn(field, config.robot_radius_m, bounds))
    si.setStateValidityCheckingResolution(
        min(1.0, config.collision_check_resolution_m / max(space.getMaximumExtent(), 1e-9))
    )
    si.setup()

    s = si.allocState()
    s.setXY(float(start[0]), float(start[1]))
    s.setYaw(_so2_yaw(start[2]))
    pdef = ob.ProblemDefinition(si)
    pdef.addStartState(s)
    goal = ob.GoalStates(si)
    yaws = [_so2_yaw(goal_yaw)] if goal_yaw is not None else [
        -math.pi + 2.0 * math.pi * k / config.n_goal_headings for k in range(config.n_goal_headings)
    ]
    goal_states = []
    for yaw in yaws:
        g = si.allocState()
        g.setXY(float(goal_xy[0]), float(goal_xy[1]))
        g.setYaw(yaw)
        goal.addState(g)
        goal_states.append(g)
    goal.setThreshold(config.goal_threshold_m)
    pdef.setGoal(goal)
    objective = ob.PathLengthOptimizationObjective(si)
    if config.stop_at_first_solution:
        objective.setCostThreshold(ob.Cost(math.inf))
    pdef.setOptimizationObjective(objective)

    planner = og.InformedRRTstar(si) if config.planner == "informed_rrtstar" else og.RRTstar(si)
    if config.range_m > 0:
        planner.setRange(config.range_m)
    planner.setGoalBias(config.goal_bias)
    planner.setProblemDefinition(pdef)
    planner.setup()

    count = [0]
    budget = config.max_iterations
    deadline = None if config.time_budget_s is None else time.perf_counter() + config.time_budget_s

    def terminate() -> bool:
        count[0] += 1
        if count[0] > budget:
            return True
        return deadline is not None and time.perf_counter() > deadline

    t0 = time.perf_counter()
    status = planner.solve(ob.PlannerTerminationCondition(terminate))
    solve_time = time.perf_counter() - t0
    st = status.getStatus()
    T = ob.PlannerStatus.PlannerStatusType
    names = {
        T.EXACT_SOLUTION: "exact",
        T.APPROXIMATE_SOLUTION: "approximate",
        T.INVALID_START: "invalid_start",
        T.INVALID_GOAL: "invalid_goal",
        T.TIMEOUT: "none",
    }
    name = names.get(st, str(st).rsplit(".", 1)[-1].lower())
    iterations = min(count[0], budget)
    data = ob.PlannerData(si)
    planner.getPlannerData(data)
    n_vertices = int(data.numVertices())
    if name != "exact" or not pdef.hasExactSolution():
        return RRTResult(name if name != "exact" else "approximate", np.zeros((0, 3)), math.inf, iterations,
                         solve_time, seeded, want, n_vertices)

    path = og.PathGeometric(pdef.getSolutionPath())
    if config.simplify:
        og.PathSimplifier(si, goal, objective).simplifyMax(path)
    length = float(path.length())
    n = max(2, int(math.ceil(length / config.interpolation_step_m)) + 1)
    path.interpolate(n)
    poses = np.array([[q.getX(), q.getY(), q.getYaw()] for q in path.getStates()], dtype=float)
    return RRTResult("exact", poses, length, iterations, solve_time, seeded, want, n_vertices)


def _child_stdin_main() -> None:  # pragma: no cover - runs in the child process
    """Child entry point: read pickled kwargs on stdin, write a pickled reply on stdout."""
    import pickle
    import sys

    kwargs = pickle.load(sys.stdin.buffer)
    try:
        r = solve_rrt(**kwargs)
        reply = ("ok", {k: getattr(r, k) for k in RRTResult.__dataclass_fields__})
    except BaseException as e:  # report anything to the parent, never hang it
        reply = ("error", f"{type(e).__name__}: {e}")
    sys.stdout.buffer.write(pickle.dumps(reply))
    sys.stdout.buffer.flush()
    sys.stdout.close()
    os._exit(0)  # skip interpreter teardown (nanobind prints leak reports at exit)


# ------------------------------------------------------------------ planner
class InformedRRTPlanner:
    """OMPL Informed RRT* (or RRT*) in Reeds-Shepp space as a TrajectoryGenerator.

    ``plan(request)``: ``request.world`` is the grid (None: free space around
    start and goal), ``request.seed`` seeds OMPL (see the module doc for what
    is deterministic), ``request.goal.yaw`` fixes the final heading (None:
    any of ``n_goal_headings``).  Raises :class:`StartInvalidError`,
    :class:`GoalInvalidError`, :class:`NoPathError` (no exact solution within
    the budget), :class:`PlannerTimeoutError` (the child process hung) or
    :class:`SolverFailedError` (the child crashed).

    ``Plan.info``: ``cost_m``, ``iterations``, ``solve_time_s``, ``seeded``,
    ``n_vertices``, ``path_poses`` ((M, 3) untimed geometric path), ``config``.
    """

    def __init__(self, config: InformedRRTConfig | None = None, *, hub: EventHub | None = None) -> None:
        if config is not None and not isinstance(config, InformedRRTConfig):
            raise TypeError(f"InformedRRTPlanner needs an InformedRRTConfig, got {type(config).__name__}")
        self.config = config or InformedRRTConfig()
        self.hub = hub

    def __repr__(self) -> str:
        return "InformedRRT*" if self.config.planner == "informed_rrtstar" else "RRT*"

    # -- public
    def plan(self, request: PlanningRequest) -> Plan:
        if not isinstance(request, PlanningRequest):
            raise InvalidInputError(f"plan() needs a PlanningRequest, got {type(request).__name__}")
        cfg = self.config
        name = repr(self)
        grid = request.world
        start, goal = request.start, request.goal
        check_pose_valid(grid, (start.x, start.y), cfg.robot_radius_m, "start", generator=name)
        check_pose_valid(grid, (goal.x, goal.y), cfg.robot_radius_m, "goal", generator=name)
        if grid is None:
            m = cfg.free_space_margin_m
            bounds = (min(start.x, goal.x) - m, max(start.x, goal.x) + m, min(start.y, goal.y) - m, max(start.y, goal.y) + m)
            occupied = None
            res, origin = 0.1, (bounds[0], bounds[2])
        else:
            bounds = grid.extent_xy
            occupied = obstacle_mask(grid)
            res, origin = grid.resolution_m, grid.origin_xy
        kwargs = dict(
            occupied=occupied,
            resolution_m=res,
            origin_xy=origin,
            bounds=bounds,
            start=(start.x, start.y, start.yaw),
            goal_xy=(goal.x, goal.y),
            goal_yaw=goal.yaw,
            config=cfg,
            seed=int(request.seed),
        )
        result = self._run(kwargs)
        if result.status == "invalid_start":
            raise StartInvalidError("OMPL rejected the start state; move the start into free space", generator=name)
        if result.status == "invalid_goal":
            raise GoalInvalidError("OMPL rejected the goal state; move the goal into free space", generator=name)
        if result.status != "exact":
            raise NoPathError(
                f"no exact solution after {result.iterations} iterations (status: {result.status}); "
                f"the goal may be enclosed, or raise max_iterations (now {cfg.max_iterations})",
                generator=name,
            )
        traj = self._timed(result.poses)
        info = {
            "cost_m": result.cost_m,
            "iterations": result.iterations,
            "solve_time_s": result.solve_time_s,
            "seeded": result.seeded,
            "seed_used": result.seed_used,
            "n_vertices": result.n_vertices,
            "path_poses": result.poses,
            "config": asdict(cfg),
        }
        emit(self.hub, Kinds.PLAN, float(traj.t_s[0]), generator=name, trajectory=traj)
        return Plan(trajectory=traj, generator=name, info=info)

    # -- internals
    def _timed(self, poses: np.ndarray) -> Trajectory:
        d = motion_directions(poses)
        return timed_by_constant_speed(poses, d, self.config.speed_mps, yaw_rate_max_radps=self.config.yaw_rate_max_radps)

    def _run(self, kwargs: dict[str, Any]) -> RRTResult:
        if self.config.isolation == "in_process":
            return solve_rrt(**kwargs)
        payload = pickle.dumps(kwargs)
        cmd = [sys.executable, "-m", "splam_filter.planners.informed_rrt"]
        env = dict(os.environ, OMP_NUM_THREADS=os.environ.get("OMP_NUM_THREADS", "1"))
        try:
            out = subprocess.run(cmd, input=payload, capture_output=True, timeout=self.config.process_timeout_s, env=env)
        except subprocess.TimeoutExpired:
            raise PlannerTimeoutError(
                f"the OMPL child process gave no answer within {self.config.process_timeout_s} s; "
                "lower max_iterations or raise process_timeout_s",
                generator=repr(self),
            ) from None
        try:
            kind, body = pickle.loads(out.stdout)
        except Exception:
            tail = out.stderr.decode(errors="replace")[-400:]
            raise SolverFailedError(
                f"the OMPL child process died (exit code {out.returncode}) before answering: {tail}",
                generator=repr(self),
            ) from None
        if kind != "ok":
            raise SolverFailedError(f"OMPL solve failed in the child process: {body}", generator=repr(self))
        return RRTResult(**body)


if __name__ == "__main__":  # the child process of isolation="process"
    _child_stdin_main()
