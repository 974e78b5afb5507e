"""Bernstein curves through the waypoints of a global path on the known grid: the paper's goal-based planner.

One Bernstein curve stalls on long, winding goals (a U-bend, an S-bend): the paper's goal-based runs feed
it waypoints from a global path.  :class:`GlobalBernstein` is a
:class:`~splam_filter.core.protocols.TrajectoryGenerator` that does exactly that on every request:

1. :class:`GridPathPlanner` finds the shortest 8-connected path on ``request.world`` (Dijkstra from the
   goal over the free cells, every cell whose clearance is at least the robot radius; cells closer than
   ``robot_radius_m + clearance_m`` to an obstacle cost more, so the path keeps off the walls where it
   can).  The cost-to-goal field is kept for the last (grid, goal) pair, so replanning every cycle on the
   same known grid costs one descent;
2. the path is shortened by line of sight (a segment is kept straight while every point of it has
   ``clearance_m + robot_radius_m`` of room) and its corners, at least ``min_waypoint_spacing_m`` apart,
   become the waypoints (all of them: a curve from a dropped corner to the goal would cut through walls);
3. :meth:`BernsteinPlanner.plan_through <splam_filter.bernstein.BernsteinPlanner.plan_through>` plans a
   G1 chain of Bezier curves from the start pose through the waypoints to the goal -- a receding horizon:
   only through the waypoints of the first ``GridPathConfig.horizon_m`` (3 m) of the path, to the first
   waypoint beyond (``Plan.info["horizon_target"]``; None once the goal is within reach).

When no curve can be solved from the start (a Bernstein chain cannot turn on the spot: a start facing a box, the end
of a backward recovery arc facing away from the path), the plan is one collision-free arc of the recovery family
(1 m forward or backward, up to 30 deg) whose end faces the first waypoint best, recorded in
``Plan.info["fallback"]`` -- as Nav2's recovery behaviours back up or spin -- and the next request plans from
there (``fallback_arcs=None``: the error instead; a request with ``start_direction`` set, a filter's replan
after its own recovery arc, or one with ``direction`` set, always gets the error: the caller decides).
``request.direction`` is the curve's driving direction (backward: the camera looks back along the path).  No free arc (the robot boxed in, or
believed to be: a drifting localisation puts it next to a wall): a turn on the spot to face the first waypoint
(``spin=True``, Nav2's ``Spin``; a disc robot's turn sweeps no new cell, so it is free whenever the start is;
rest to rest within ``spin_rate_radps`` / ``spin_accel_radps2``; ``info["fallback"]["kind"] == "spin"``).  Why:
Table 1 reloc-odom runs on map3 ended PLANNING_FAILED ("IPOPT did not converge") after a relocalisation drive
left the robot where no arc was free.  A spin is a poor motion for monocular SLAM, and the filter scores it like
any plan (a turn on the spot is outside the 0-30 deg per metre action set: vetoed or let through by the filter's
rules).  Already facing the waypoint (within 10 deg), or ``spin=False``: the error.

No waypoint (a straight run to the goal) is the plain Bernstein plan.  Wrap it as usual:
``SlamSafetyFilter<Ruckig<GlobalBernstein<GridPath, Bernstein(degree=7)>>>``.

Errors: :class:`~splam_filter.core.errors.StartInvalidError` / :class:`GoalInvalidError` (no free cell
near the start or goal), :class:`NoPathError` (start and goal not connected), and every error of the
Bernstein planner.
"""

from __future__ import annotations

import dataclasses
import heapq
import math
from dataclasses import dataclass

import numpy as np

from splam_filter.core.errors import (ConfigError, GoalInvalidError, InvalidInputError, NoPathError, PlanningError,
                                      StartInvalidError)
from splam_filter.core.robot import ROBOT_RADIUS_M
from splam_filter.core.types import Goal, OccupancyGrid, Plan, PlanningRequest
from splam_filter.planners._common import DistanceField, check_pose_valid, resolve_goal

__all__ = ["FaceAwayFromRoute", "GlobalBernstein", "GridPathConfig", "GridPathPlanner"]

_NEIGHBOURS = ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1))


@dataclass(frozen=True)
class GridPathConfig:
    """Settings of :class:`GridPathPlanner` (not from the paper, which names no global planner for its Bernstein runs).

    * ``robot_radius_m``: a cell is free when its clearance is at least this (the robot's radius).
    * ``clearance_m``: extra room the path prefers (cells closer than radius + this cost up to
      ``1 + clearance_weight`` times their length) and line-of-sight shortcuts keep (0.25 m).
    * ``min_waypoint_spacing_m``: corners closer than this to the previous waypoint are dropped (1.0 m:
      the Bernstein chain needs room to turn within its 0.5 m radius).  The chord that replaces dropped
      corners may cut a wall's end: the curve keeps its clearance by its own constraints (keeping such
      corners was tried: around map1's divider end it left three pass-through points 0.45-0.6 m apart and
      every solve failed its curvature check).
    * ``max_waypoints``: more corners than this (within the horizon, when there is one) raise
      :class:`NoPathError` (12: a bigger NLP per cycle would take too long to be useful).
    * ``horizon_m``: :class:`GlobalBernstein` plans the curve only through the waypoints of the first
      ``horizon_m`` of the grid path, to the first waypoint beyond it (the goal once it is within reach);
      None: through every waypoint to the goal.  3.0 m: the navigator executes 1 m and replans, and one
      NLP through a whole winding path failed where short ones succeed (map3 from its first bay, 12 m to
      the goal: through every waypoint, 7 IPOPT attempts in 66 s without a feasible curve; 3 m, 1 waypoint:
      solved at the first attempt in 0.5 s; 4 m, 2 waypoints: 1.0 s; 6 m, 4 waypoints: failed).
    * ``avoid_radius_m`` / ``avoid_weight``: the request's ``avoid_xy`` (where a filter vetoed steps earlier in
      the run) cost ``1 + avoid_weight`` times their length within ``avoid_radius_m`` of each, and a
      line-of-sight shortcut may not cross them: the path goes around a vetoed motion's end when there is
      another way, and through it (at a cost) when there is none.  Why: after a veto and a recovery arc the
      same path brought the robot back to the same vetoed step (Table 1, own SLAM: map2 q seed 0 went back and
      forth eleven times).  Off by default (radius 0); 0.5 m (half a step) and 20 (a detour of a few metres is
      cheaper) when on -- not tuned.  Measured against the default on 9 paired Table 1 q runs with own SLAM,
      seeds 0-2 (docs/results/eval/table1_own_q_avoid beside table1_own): no success either way; SLAM kept
      alive longer in 3 (map2 s1: 300 s without a failure, the time limit, 72 m driven and still in the west
      room, vs 225 s; map2 s2 225 vs 118 s; map3 s0 63 vs 51 s), shorter in 2 (map2 s0 25 vs 103 s; map3 s2
      80 vs 147 s), the same in 4; the final distance to the goal never smaller.  A wash, so the default stays
      the paper's (replan without memory) and this is an option (``GridPathConfig(avoid_radius_m=0.5)``).
    """

    robot_radius_m: float = ROBOT_RADIUS_M
    clearance_m: float = 0.25
    clearance_weight: float = 4.0
    min_waypoint_spacing_m: float = 1.0
    max_waypoints: int = 12
    horizon_m: float | None = 3.0
    avoid_radius_m: float = 0.0
    avoid_weight: float = 20.0

    def __post_init__(self) -> None:
        if self.horizon_m is not None and not (isinstance(self.horizon_m, (int, float)) and not isinstance(
                self.horizon_m, bool) and math.isfinite(self.horizon_m) and self.horizon_m > 0):
            raise ConfigError(f"GridPathConfig.horizon_m must be None or a finite number > 0, got {self.horizon_m!r}")
        for name in ("robot_radius_m", "clearance_m", "clearance_weight", "min_waypoint_spacing_m", "avoid_radius_m",
                     "avoid_weight"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ConfigError(f"GridPathConfig.{name} must be a finite number >= 0, got {v!r}")
        if not (isinstance(self.max_waypoints, int) and self.max_waypoints >= 0):
            raise ConfigError(f"GridPathConfig.max_waypoints must be an int >= 0, got {self.max_waypoints!r}")


class GridPathPlanner:
    """Shortest clearance-weighted path on an :class:`OccupancyGrid` (Dijkstra from the goal; module docstring).

    Not a trajectory generator: :meth:`path` returns positions, :meth:`waypoints` the corners handed to a
    curve planner.  Keeps the last (grid, goal) cost field (the grid object itself, compared by identity
    while it is held here); not thread-safe.
    """

    def __init__(self, config: GridPathConfig | None = None) -> None:
        config = config or GridPathConfig()
        if not isinstance(config, GridPathConfig):
            raise TypeError(f"GridPathPlanner needs a GridPathConfig, got {type(config).__name__}")
        self.config = config
        self._cache: tuple | None = None  # (grid, goal cell, field, cost-to-goal)

    def __repr__(self) -> str:
        return "GridPath"

    def _field(self, grid: OccupancyGrid) -> DistanceField:
        if self._cache is not None and self._cache[0] is grid:
            return self._cache[2]
        return DistanceField.from_grid(grid)

    def _avoid_mask(self, grid: OccupancyGrid, avoid: tuple) -> np.ndarray | None:
        """(h, w) bool: cells within ``avoid_radius_m`` of an ``avoid`` position (None: nothing to avoid)."""
        if not avoid or self.config.avoid_radius_m <= 0:
            return None
        h, w = grid.occupied.shape
        x0, y0 = grid.origin_xy
        res = grid.resolution_m
        xs = x0 + (np.arange(w) + 0.5) * res
        ys = y0 + (np.arange(h) + 0.5) * res
        m = np.zeros((h, w), dtype=bool)
        r2 = self.config.avoid_radius_m ** 2
        for ax, ay in avoid:
            m |= ((ys[:, None] - ay) ** 2 + (xs[None, :] - ax) ** 2) <= r2
        return m

    def _cost_to_goal(self, grid: OccupancyGrid, goal_rc: tuple[int, int],
                      avoid: tuple = ()) -> tuple[DistanceField, np.ndarray]:
        if self._cache is not None and self._cache[0] is grid and self._cache[1] == (goal_rc, avoid):
            return self._cache[2], self._cache[3]
        field = self._field(grid)
        cfg = self.config
        clear = np.asarray(field.values_m)[1:-1, 1:-1]  # the field is padded by one ring of outside cells
        free = clear >= cfg.robot_radius_m
        want = cfg.robot_radius_m + cfg.clearance_m
        penalty = 1.0 + cfg.clearance_weight * np.clip((want - clear) / max(cfg.clearance_m, 1e-9), 0.0, 1.0)
        mask = self._avoid_mask(grid, avoid)
        if mask is not None:
            penalty = penalty + cfg.avoid_weight * mask
        h, w = free.shape
        cost = np.full((h, w), np.inf)
        r0, c0 = goal_rc
        cost[r0, c0] = 0.0
        heap = [(0.0, r0, c0)]
        pen = penalty.tolist()
        fr = free.tolist()
        cl = cost.tolist()
        while heap:
            d, r, c = heapq.heappop(heap)
            if d > cl[r][c]:
                continue
            for dr, dc in _NEIGHBOURS:
                rr, cc = r + dr, c + dc
                if 0 <= rr < h and 0 <= cc < w and fr[rr][cc]:
                    step = (1.4142135623730951 if dr and dc else 1.0) * 0.5 * (pen[r][c] + pen[rr][cc])
                    nd = d + step
                    if nd < cl[rr][cc]:
                        cl[rr][cc] = nd
                        heapq.heappush(heap, (nd, rr, cc))
        cost = np.array(cl)
        self._cache = (grid, (goal_rc, avoid), field, cost)
        return field, cost

    def _free_cell(self, grid: OccupancyGrid, field: DistanceField, xy, what: str) -> tuple[int, int]:
        """The cell of ``xy`` if free, else the free cell nearest to it within one robot radius."""
        clear = np.asarray(field.values_m)[1:-1, 1:-1]
        r, c = (int(v) for v in grid.world_to_cell(np.asarray(xy, dtype=float)))
        h, w = clear.shape
        err = StartInvalidError if what == "start" else GoalInvalidError
        if not (0 <= r < h and 0 <= c < w):
            raise err(f"{what} ({xy[0]:.2f}, {xy[1]:.2f}) is outside the grid", generator=repr(self))
        rad = self.config.robot_radius_m
        if clear[r, c] >= rad:
            return r, c
        k = max(1, int(math.ceil(rad / grid.resolution_m)))
        r0, r1, c0, c1 = max(0, r - k), min(h, r + k + 1), max(0, c - k), min(w, c + k + 1)
        sub = clear[r0:r1, c0:c1] >= rad
        if not sub.any():
            raise err(f"{what} ({xy[0]:.2f}, {xy[1]:.2f}) has no free cell within {rad:.2f} m", generator=repr(self))
        rr, cc = np.nonzero(sub)
        j = int(np.argmin((rr + r0 - r) ** 2 + (cc + c0 - c) ** 2))
        return int(rr[j] + r0), int(cc[j] + c0)

    def path(self, grid: OccupancyGrid, start_xy, goal_xy, avoid: tuple = ()) -> np.ndarray:
        """(k, 2) world positions from ``start_xy`` to ``goal_xy`` (both included), cell centres in between;
        ``avoid``: positions to route around (``GridPathConfig.avoid_radius_m``)."""
        if not isinstance(grid, OccupancyGrid):
            raise InvalidInputError(f"GridPathPlanner needs an OccupancyGrid (the known map), got {type(grid).__name__}")
        field = self._field(grid)
        goal_rc = self._free_cell(grid, field, goal_xy, "goal")
        avoid = tuple(avoid) if self.config.avoid_radius_m > 0 else ()  # off: one cached field, as before
        field, cost = self._cost_to_goal(grid, goal_rc, avoid)
        r, c = self._free_cell(grid, field, start_xy, "start")
        if not np.isfinite(cost[r, c]):
            raise NoPathError(f"no path on the grid from ({start_xy[0]:.2f}, {start_xy[1]:.2f}) to "
                              f"({goal_xy[0]:.2f}, {goal_xy[1]:.2f}): they lie in different free regions",
                              generator=repr(self))
        h, w = cost.shape
        cells = [(r, c)]
        while (r, c) != goal_rc:
            best, nxt = cost[r, c], None
            for dr, dc in _NEIGHBOURS:
                rr, cc = r + dr, c + dc
                if 0 <= rr < h and 0 <= cc < w and cost[rr, cc] < best:
                    best, nxt = cost[rr, cc], (rr, cc)
            if nxt is None:  # pragma: no cover - a Dijkstra field always descends to its source
                raise NoPathError("the grid path descent stalled", generator=repr(self))
            r, c = nxt
            cells.append(nxt)
        rc = np.array(cells, dtype=float)
        x0, y0 = grid.origin_xy
        res = grid.resolution_m
        xy = np.column_stack([x0 + (rc[:, 1] + 0.5) * res, y0 + (rc[:, 0] + 0.5) * res])
        xy[0] = start_xy
        xy[-1] = goal_xy
        return xy

    def waypoints(self, grid: OccupancyGrid, start_xy, goal_xy, avoid: tuple = ()) -> np.ndarray:
        """(k, 2) corners of the line-of-sight shortened path, start and goal excluded (module docstring)."""
        return self._check_count(self._waypoints(grid, start_xy, goal_xy, avoid)[0])

    def within_horizon(self, grid: OccupancyGrid, start_xy, goal_xy,
                       horizon_m: float | None, avoid: tuple = ()) -> tuple[np.ndarray, np.ndarray | None]:
        """The waypoints of the first ``horizon_m`` of the path and the local target: ``(waypoints, target)``.

        ``target`` is the first waypoint at least ``horizon_m`` along the grid path (the waypoints before it are
        returned), or None when the goal itself is within the horizon (then every waypoint is returned).
        ``horizon_m=None``: the whole path (:meth:`waypoints`, target None)."""
        W, along, total = self._waypoints(grid, start_xy, goal_xy, avoid)
        if horizon_m is not None:
            for k, a in enumerate(along):
                if a >= horizon_m and total - a >= self.config.min_waypoint_spacing_m:
                    return self._check_count(W[:k]), W[k].copy()
        return self._check_count(W), None

    def _waypoints(self, grid: OccupancyGrid, start_xy, goal_xy,
                   avoid: tuple = ()) -> tuple[np.ndarray, list[float], float]:
        """The waypoints, the path length from the start to each, and the path's whole length."""
        cfg = self.config
        avoid = tuple(avoid)
        xy = self.path(grid, start_xy, goal_xy, avoid)
        field = self._field(grid)
        need = cfg.robot_radius_m + cfg.clearance_m
        along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
        A = np.asarray(avoid, dtype=float).reshape(-1, 2) if avoid and cfg.avoid_radius_m > 0 else None

        def clear_line(a: np.ndarray, b: np.ndarray) -> bool:
            n = max(2, int(math.ceil(np.linalg.norm(b - a) / (0.5 * grid.resolution_m))) + 1)
            pts = a[None, :] + np.linspace(0.0, 1.0, n)[:, None] * (b - a)[None, :]
            d = field.query(pts)
            # the ends may sit closer to a wall than the margin (the robot is where it is): judge the inside
            if not np.all(d[1:-1] >= min(need, float(min(d[0], d[-1])) if n > 2 else need)):
                return False
            if A is None:
                return True
            # a shortcut may not newly enter an avoided disc (the grid path went around it, or through it if it must)
            da = np.sqrt(((pts[:, None, :] - A[None, :, :]) ** 2).sum(axis=2)).min(axis=1)
            return bool(np.all(da[1:-1] > min(cfg.avoid_radius_m, float(min(da[0], da[-1])))))

        corners = []
        i, last = 0, len(xy) - 1
        while i < last:
            j = last
            while j > i + 1 and not clear_line(xy[i], xy[j]):
                j = (i + j) // 2 if j - i > 8 else j - 1
            corners.append(j)
            i = j
        idx = corners[:-1]  # the last corner is the goal
        out: list[np.ndarray] = []
        out_along: list[float] = []
        prev = np.asarray(start_xy, dtype=float)
        for ci in idx:
            p = xy[ci]
            if (np.linalg.norm(p - prev) >= cfg.min_waypoint_spacing_m
                    and np.linalg.norm(p - xy[-1]) >= cfg.min_waypoint_spacing_m):
                out.append(p)
                out_along.append(float(along[ci]))
                prev = p
        return np.array(out).reshape(-1, 2), out_along, float(along[-1])

    def _check_count(self, W: np.ndarray) -> np.ndarray:
        if len(W) > self.config.max_waypoints:
            raise NoPathError(f"the grid path has {len(W)} corners, more than max_waypoints={self.config.max_waypoints}"
                              + ("" if self.config.horizon_m is None else f" within the {self.config.horizon_m} m horizon"),
                              generator=repr(self))
        return W


class GlobalBernstein:
    """``GlobalBernstein<GridPath, Bernstein>``: Bernstein curves through a global grid path's waypoints.

    A :class:`~splam_filter.core.protocols.TrajectoryGenerator` (module docstring).  ``global_planner`` /
    ``local_optimizer`` expose the two parts explicitly (the navigator checks their robot radius).
    The request's ``world`` must be the known grid (an :class:`OccupancyGrid`).  ``goal_policy``
    ``"nearest_free"`` (default): a goal the grid rule refuses -- a scan laid over the grid
    (:class:`~splam_filter.planners.costmap.ObstacleLayer`) can mark the cells next to the believed goal -- is moved
    to the nearest free cell within ``Goal.tolerance_m - min_remaining_tolerance_m``, first one with the curve's own
    clearance (radius + ``clearance_margin_m``), recorded in ``Plan.info["goal_adjustment"]`` as NavStack records
    it; ``"strict"``: the curve planner refuses it (and the fallback arc runs).
    """

    def __init__(self, bernstein=None, global_planner: GridPathPlanner | None = None, *,
                 fallback_arcs: "RecoveryConfig | None | str" = "default", spin: bool = True,
                 spin_rate_radps: float = 0.4, spin_accel_radps2: float = 1.5, goal_policy: str = "nearest_free",
                 min_remaining_tolerance_m: float = 0.05) -> None:
        from splam_filter.bernstein import BernsteinPlanner
        from splam_filter.core.recovery import RecoveryConfig

        if isinstance(fallback_arcs, str) and fallback_arcs == "default":
            fallback_arcs = RecoveryConfig()
        if fallback_arcs is not None and not isinstance(fallback_arcs, RecoveryConfig):
            raise TypeError(f"GlobalBernstein fallback_arcs must be a RecoveryConfig or None, got "
                            f"{type(fallback_arcs).__name__}")
        self.fallback_arcs = fallback_arcs
        for name, v in (("spin_rate_radps", spin_rate_radps), ("spin_accel_radps2", spin_accel_radps2)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ConfigError(f"GlobalBernstein {name} must be a finite number > 0, got {v!r}")
        self.spin, self.spin_rate_radps, self.spin_accel_radps2 = bool(spin), float(spin_rate_radps), float(spin_accel_radps2)
        if goal_policy not in ("nearest_free", "strict"):
            raise ConfigError(f"GlobalBernstein goal_policy must be 'nearest_free' or 'strict', got {goal_policy!r}")
        v = min_remaining_tolerance_m
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
            raise ConfigError(f"GlobalBernstein min_remaining_tolerance_m must be a finite number > 0, got {v!r}")
        self.goal_policy, self.min_remaining_tolerance_m = goal_policy, float(v)

        bernstein = bernstein if bernstein is not None else BernsteinPlanner()
        if not isinstance(bernstein, BernsteinPlanner):
            raise TypeError(f"GlobalBernstein needs a BernsteinPlanner, got {type(bernstein).__name__}")
        global_planner = global_planner if global_planner is not None else GridPathPlanner(
            GridPathConfig(robot_radius_m=bernstein.config.robot_radius_m))
        if not isinstance(global_planner, GridPathPlanner):
            raise TypeError(f"GlobalBernstein needs a GridPathPlanner, got {type(global_planner).__name__}")
        self.global_planner = global_planner
        self.local_optimizer = bernstein

    def __repr__(self) -> str:
        return f"GlobalBernstein<{self.global_planner!r}, {self.local_optimizer!r}>"

    def plan(self, request: PlanningRequest) -> Plan:
        if not isinstance(request, PlanningRequest):
            raise InvalidInputError(f"plan needs a PlanningRequest, got {type(request).__name__}")
        if not isinstance(request.world, OccupancyGrid):
            raise InvalidInputError(f"{self!r} plans on the known grid: the request's world must be an OccupancyGrid, "
                                    f"got {type(request.world).__name__}")
        s = request.start
        # a goal the request's grid marks as taken (a scan laid over the known grid: ObstacleLayer) is moved to
        # the nearest free cell within its tolerance, as NavStack does (Nav2's planner tolerance)
        # only a goal the grid rule refuses (bare radius) moves; it moves to a cell with the curve's own clearance
        # (radius + clearance margin, 0.28 m: the NLP keeps it along the whole curve) if there is one in reach,
        # else to one free by the grid rule
        bcfg = self.local_optimizer.config
        r0 = self.global_planner.config.robot_radius_m
        g, goal_adjustment = request.goal, None
        try:
            check_pose_valid(request.world, (g.x, g.y), r0, "goal")
        except GoalInvalidError:
            for radius in (max(r0, bcfg.robot_radius_m) + bcfg.clearance_margin_m, r0):
                try:
                    g, goal_adjustment = resolve_goal(request.world, request.goal, radius,
                                                      self.min_remaining_tolerance_m, self.goal_policy,
                                                      generator=repr(self))
                    break
                except GoalInvalidError:
                    if radius == r0:
                        raise
        if goal_adjustment is not None:
            request = dataclasses.replace(request, goal=g)
        wps, target = self.global_planner.within_horizon(request.world, (s.x, s.y), (g.x, g.y),
                                                         self.global_planner.config.horizon_m,
                                                         tuple(tuple(map(float, p)) for p in request.avoid_xy))
        local = g if target is None else Goal(float(target[0]), float(target[1]), g.tolerance_m)
        try:
            plan = self.local_optimizer.plan_through(s, wps, local, request.world, time_budget_s=request.time_budget_s,
                                                     direction=request.direction)
        except PlanningError as e:
            if self.fallback_arcs is None or request.start_direction is not None or request.direction is not None:
                raise
            aim = wps[0] if len(wps) else np.array([local.x, local.y])
            fb = self._fallback_arc(request, np.asarray(aim, dtype=float), e)
            return Plan(fb.trajectory, fb.generator, fb.interventions, fb.commit,
                        {**fb.info, "goal_adjustment": goal_adjustment})
        info = dict(plan.info)
        info["waypoints"] = wps.tolist()
        info["horizon_target"] = None if target is None else target.tolist()
        info["fallback"] = None
        info["goal_adjustment"] = goal_adjustment
        return Plan(plan.trajectory, repr(self), plan.interventions, plan.commit, info)

    def _fallback_arc(self, request: PlanningRequest, aim: np.ndarray, error: Exception) -> Plan:
        """A Bernstein chain cannot turn on the spot: from a pose facing away from the path (a start facing a box,
        the end of a backward recovery arc) every solve can fail.  Then, as Nav2's recovery behaviours back up or
        spin, the plan is one collision-free arc of the recovery family (1 m forward or backward, up to 30 deg)
        whose end faces the first waypoint best; the next request plans from there.  None free: the error."""
        from splam_filter.core.recovery import recovery_set

        cands = recovery_set(request.start, self.fallback_arcs, grid=request.world).candidates
        if not cands:
            return self._spin(request, aim, error)
        best, best_cost = None, math.inf
        for c in cands:
            e = c.trajectory.end
            bearing = math.atan2(aim[1] - e.y, aim[0] - e.x)
            off = abs(math.atan2(math.sin(bearing - e.yaw), math.cos(bearing - e.yaw)))
            cost = off + 0.1 * math.hypot(aim[0] - e.x, aim[1] - e.y) + (0.01 if int(c.direction) < 0 else 0.0)
            if cost < best_cost:
                best, best_cost = c, cost
        info = {"fallback": {"kind": "arc", "direction": int(best.direction),
                             "deviation_deg": math.degrees(best.deviation_rad), "aim": aim.tolist(),
                             "error": f"{type(error).__name__}: {error}"},
                "waypoints": [], "horizon_target": None}
        return Plan(best.trajectory, repr(self), (), None, info)

    def _spin(self, request: PlanningRequest, aim: np.ndarray, error: Exception) -> Plan:
        """No arc is free: turn on the spot to face ``aim`` (class docstring), or re-raise ``error``."""
        from splam_filter.planners._common import check_pose_valid, spin_in_place

        st = request.start
        want = math.atan2(aim[1] - st.y, aim[0] - st.x)
        if not self.spin or abs(math.atan2(math.sin(want - st.yaw), math.cos(want - st.yaw))) < math.radians(10.0):
            raise error
        check_pose_valid(request.world, (st.x, st.y), self.global_planner.config.robot_radius_m, "start")
        traj = spin_in_place(st.x, st.y, st.yaw, want, rate_max=self.spin_rate_radps, accel_max=self.spin_accel_radps2)
        info = {"fallback": {"kind": "spin", "from_yaw_deg": math.degrees(st.yaw), "to_yaw_deg": math.degrees(want),
                             "aim": aim.tolist(), "error": f"{type(error).__name__}: {error}"},
                "waypoints": [], "horizon_target": None}
        return Plan(traj, repr(self), (), None, info)


@dataclass(frozen=True)
class FaceAwayFromRoute:
    """A start strategy for :class:`~splam_filter.sim.navigator.NavigatorConfig` ``start_facing``: face away from
    the route's first leg, so the robot can drive it backwards with the camera on what it has just seen.

    The route is the :class:`GridPathPlanner`'s path on the known grid, shortened by line of sight; its first leg
    runs from the start to the first corner (the goal when there is none).  Returns that leg's heading plus pi,
    or None -- keep the start heading -- when nothing is known (no grid: the navigation stack's online costmap)
    or the grid has no path from the start (the run's own planning reports that).

    Why: a forward-looking monocular camera on a route that faces plain walls or an unmapped room has nothing to
    track; looking back along the route it sees the surfaces it initialised on.  ``scripts/route_view.py``
    measures it from the map files (the share of the route with plain surfaces over half the view: forward /
    backward 48 / 2 % on map1, 42 / 33 % on map2, 30 / 5 % on map3), and a perception-aware direction layer
    (:class:`~splam_filter.core.direction.SlamAwareDirection`, the eval's ``bernstein-dir``) drives backward
    only when the camera already looks back: from a start facing along the route a backward plan must first
    turn the robot round, which its N3D score rightly rates 0.  The turn happens before SLAM starts, so it
    costs SLAM nothing.
    """

    grid_path: GridPathConfig = GridPathConfig()

    def __call__(self, start, goal, grid: OccupancyGrid | None) -> float | None:
        if grid is None:
            return None
        try:
            W = GridPathPlanner(self.grid_path).waypoints(grid, (start.x, start.y), (goal.x, goal.y))
        except PlanningError:
            return None
        aim = W[0] if len(W) else np.array([goal.x, goal.y])
        dx, dy = float(aim[0] - start.x), float(aim[1] - start.y)
        if math.hypot(dx, dy) < 1e-9:
            return None
        return math.atan2(-dy, -dx)
