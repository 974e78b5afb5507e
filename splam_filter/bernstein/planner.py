"""A Bernstein-polynomial (Bezier) trajectory generator optimised with casadi/IPOPT.

After the Bernstein-curve planner of Gopalakrishnan et al. (2014, "time
scaled collision cone"), which Prasad et al. (2018) use as one of the
trajectory generators under their SLAM-aware action filter.

The path is one Bezier curve of degree ``n`` (or, through
:meth:`BernsteinPlanner.plan_through`, a G1-continuous chain of them) from the
start pose to the goal:

* control point 0 is the start position, control point 1 lies on the start
  heading at a distance ``a >= 0`` (a decision variable), so the start heading
  is honoured exactly; likewise for the goal heading when the goal has one;
* at an intermediate waypoint both neighbouring segments share a tangent
  direction (a decision variable) with free lengths on either side (G1);
* objective: ``w_s int|B''|^2 + w_j int|B'''|^2 + w_l int|B'|^2`` (exact
  quadratic forms in the control points, in coordinates normalised by a
  reference length ``L`` so the NLP is well scaled for any map size);
* constraints at ``n_samples`` points per segment: curvature
  ``|cross(B', B'')| <= kappa_max |B'|^3`` (two smooth inequalities; the
  squared form converged more slowly), a minimum
  parametric speed ``|B'| >= min_speed_ratio * chord`` (a vanishing ``B'``
  would hide a kink from the curvature constraint), and obstacle clearance
  ``d(B(t)) >= radius + margin``; between consecutive samples the tangents
  stay within 90 degrees and the chord-wise turning obeys the curvature bound
  (so no cusp or sharp turn hides between samples, which are half uniform,
  half clustered towards the ends where short tangents invite such tricks);
  every free control point stays inside the planning window (the curve lies
  in the convex hull of its control points).

The curve ends exactly at the goal position (``Goal.tolerance_m`` is not
used); ``PlanningRequest.start_direction`` and ``seed`` are ignored.

Limits (measured): a U-turn to a goal far behind (forward only) or a loop to
a goal just ahead with the opposite heading needs hundreds of IPOPT
iterations or fails within the time budget; for those, let ``direction="auto"``
drive backward (goal behind within ``auto_backward_max_m``) or supply
waypoints from a global planner.

Obstacle model (the choice, and why): the grid's signed distance field
(:class:`~splam_filter.planners._common.DistanceField`) is resampled on a
fixed ``field_cells x field_cells`` window around the problem and enters
the NLP through a casadi *parametric* linear interpolant.  Because the
window values are an NLP parameter, one compiled NLP serves every grid and
every request of the same structure (building it costs tens of ms; solving
a few ms), and the constraint count does not grow with the number of
occupied cells (circle obstacles from occupied cells would need one
constraint per sample and circle).  casadi's B-spline interpolant is smooth
but with parametric values it costs ~40 ms per evaluation here, so the
linear one is used; its piecewise-constant gradient is harmless in practice.
A distance field has local minima (the curve may be pushed to either side
of an obstacle), so several initial guesses, bent to either side by
``guess_offsets``, are ordered by a cheap collision cost and tried in turn:
deterministic multi-start.

Every accepted curve is checked after solving on ``check_samples`` points
per segment against the exact curvature bound and the full-resolution
distance field (sampled constraints can hide kinks); a failing curve is
re-solved once with twice the constraint samples, then rejected with
:class:`NoPathError`.

Waypoints: :meth:`plan_through` takes intermediate (x, y) waypoints, e.g.
from a global planner (the navigator feeds them later); ``plan`` is
``plan_through`` with none.  Core types are unchanged.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from splam_filter.bernstein import basis
from splam_filter.bernstein.config import BernsteinConfig
from splam_filter.core.errors import (
    DependencyNotInstalled,
    GoalInvalidError,
    InvalidInputError,
    NoPathError,
    PlannerTimeoutError,
    SolverFailedError,
)
from splam_filter.core.events import EventHub, Kinds, emit
from splam_filter.core.types import Goal, OccupancyGrid, Plan, PlanningRequest, Pose2D, wrap_angle
from splam_filter.planners._common import (
    DistanceField,
    check_pose_valid,
    resample_by_arc_length,
    timed_by_constant_speed,
)

__all__ = ["BernsteinPlanner", "BernsteinCurve"]

_ACCEPT_IF_FEASIBLE = {
    "Solve_Succeeded",
    "Solved_To_Acceptable_Level",
    "Search_Direction_Becomes_Too_Small",
    "Feasible_Point_Found",
}
_INFEASIBLE = {"Infeasible_Problem_Detected", "Restoration_Failed", "Converged_To_Local_Infeasibility"}


def _sample_params(K: int) -> np.ndarray:
    """Constraint sample parameters in [0, 1]: half uniform, half cosine-clustered towards the ends.

    Near the ends the optimiser can hide a sharp turn between uniform samples
    (short tangent, fast turn); the clustered half catches it.
    """
    j = np.arange(K)
    uni = j / (K - 1)
    cos = 0.5 * (1.0 - np.cos(np.pi * j / (K - 1)))
    return np.where(j % 2 == 0, uni, cos) if K > 2 else uni


def _casadi():
    try:
        import casadi
    except ImportError as e:  # pragma: no cover - casadi is a hard dependency
        raise DependencyNotInstalled("casadi", "all", "BernsteinPlanner") from e
    return casadi


@dataclass(frozen=True, eq=False)
class BernsteinCurve:
    """The solved geometry: ``control_points`` (m, n+1, 2) world metres, one row per segment.

    ``direction`` is +1 (forward) or -1 (backward): the robot's heading is the
    curve tangent, reversed when backward.
    """

    control_points: np.ndarray
    direction: int

    def sample(self, n_per_segment: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Dense ``(xy, d1, d2)`` arrays of shape (m*n_per_segment - (m-1), 2): positions, 1st, 2nd derivative."""
        m, n1, _ = self.control_points.shape
        t = np.linspace(0.0, 1.0, n_per_segment)
        B0, B1, B2 = (basis.derivative_basis(n1 - 1, r, t) for r in (0, 1, 2))
        xs, d1s, d2s = [], [], []
        for k in range(m):
            Q = self.control_points[k]
            sl = slice(0 if k == 0 else 1, None)
            xs.append((B0 @ Q)[sl])
            d1s.append((B1 @ Q)[sl])
            d2s.append((B2 @ Q)[sl])
        return np.vstack(xs), np.vstack(d1s), np.vstack(d2s)


@dataclass
class _Structure:
    """One compiled NLP: ``m`` segments, goal tangent fixed or free, ``K`` samples per segment."""

    m: int
    goal_fixed: bool
    K: int
    solver_cold: object
    solver_warm: object | None
    ctrl_fn: object  # (x, p) -> (m*(n+1), 2) normalised control points
    nx: int
    ng: int
    np_: int
    idx_a: slice
    idx_b: slice
    idx_th: slice
    idx_free: slice
    n_free_per_seg: list
    # g layout
    g_kinds: list  # (name, start, stop) tuples
    lbg: np.ndarray
    ubg: np.ndarray
    build_s: float


class BernsteinPlanner:
    """Plans a Bezier curve from the start pose to the goal with IPOPT.

    Implements :class:`~splam_filter.core.protocols.TrajectoryGenerator`.
    Raises :class:`StartInvalidError` / :class:`GoalInvalidError` for a start
    or goal that is not finite, outside the map or in collision,
    :class:`NoPathError` when no curve satisfying the constraints was found
    (also when start and goal lie in different free regions of the grid),
    :class:`SolverFailedError` (message carries IPOPT's return statuses) when
    IPOPT did not converge for any initial guess.

    The planner caches compiled NLPs, the last grid's distance field and the
    last solution (for warm starts); it is not thread-safe.
    """

    def __init__(self, config: BernsteinConfig | None = None, *, hub: EventHub | None = None) -> None:
        if config is None:
            config = BernsteinConfig()
        if not isinstance(config, BernsteinConfig):
            raise TypeError(f"BernsteinPlanner needs a BernsteinConfig, got {type(config).__name__}")
        self.config = config
        self._hub = hub
        self._structures: dict[tuple, _Structure] = {}
        self._grid_cache: tuple | None = None  # (grid, DistanceField, labels)
        self._last: dict | None = None
        self._extra_opts: dict = {}
        n = config.degree
        self._H = (
            config.smoothness_weight * basis.energy_matrix(n, 2)
            + config.jerk_weight * basis.energy_matrix(n, 3)
            + config.length_weight * basis.energy_matrix(n, 1)
        )

    def __repr__(self) -> str:
        return f"Bernstein(degree={self.config.degree})"

    def reset_warm_start(self) -> None:
        """Forget the previous solution (the next plan starts cold)."""
        self._last = None

    # ----------------------------------------------------------- public API
    def plan(self, request: PlanningRequest) -> Plan:
        """One Bezier curve from ``request.start`` to ``request.goal`` in ``request.world``.

        ``request.seed`` is unused (IPOPT is deterministic given its inputs);
        ``request.start_direction`` is ignored; ``request.direction``, when set,
        is the driving direction (else the config's and the goal's position decide).
        """
        if not isinstance(request, PlanningRequest):
            raise InvalidInputError(f"plan needs a PlanningRequest, got {type(request).__name__}")
        return self.plan_through(request.start, (), request.goal, request.world, time_budget_s=request.time_budget_s,
                                 direction=request.direction)

    def plan_through(
        self,
        start: Pose2D,
        waypoints: Sequence[Sequence[float]],
        goal: Goal,
        grid: OccupancyGrid | None = None,
        *,
        time_budget_s: float | None = None,
        direction: int | None = None,
    ) -> Plan:
        """A G1 chain of Bezier curves through ``waypoints`` ((k, 2) world metres) to ``goal``.

        For long or winding goals that one curve cannot reach: a global
        planner supplies the waypoints (positions only; the tangent
        direction at each waypoint is optimised).  All segments share one
        driving direction.  A waypoint in collision or outside the map
        raises :class:`GoalInvalidError` naming it.

        ``time_budget_s`` (soft): no further initial guess is tried once it is
        spent; if nothing was accepted by then, :class:`PlannerTimeoutError`.
        A single IPOPT solve is bounded by ``max_iter`` only, so results stay
        deterministic unless the budget runs out.

        ``direction``: +1 / -1 drive forward / backward (the robot's heading is the
        tangent, reversed when backward); None: ``BernsteinConfig.direction`` decides.
        """
        t_wall = time.perf_counter()
        if direction is not None and (isinstance(direction, bool) or direction not in (1, -1)):
            raise InvalidInputError(f"plan_through direction must be +1, -1 or None, got {direction!r}")
        cfg = self.config
        me = repr(self)
        if not isinstance(start, Pose2D) or not isinstance(goal, Goal):
            raise InvalidInputError("plan_through needs a Pose2D start and a Goal")
        W = np.asarray(waypoints, dtype=float).reshape(-1, 2) if len(waypoints) else np.zeros((0, 2))
        check_pose_valid(grid, (start.x, start.y), cfg.robot_radius_m, "start", generator=me)
        check_pose_valid(grid, (goal.x, goal.y), cfg.robot_radius_m, "goal", generator=me)
        for i, w in enumerate(W):
            try:
                check_pose_valid(grid, w, cfg.robot_radius_m, "goal", generator=me)
            except GoalInvalidError as e:
                raise GoalInvalidError(f"waypoint {i}: {e}", generator=me) from None
        s_xy = np.array([start.x, start.y])
        g_xy = np.array([goal.x, goal.y])
        pts = np.vstack([s_xy, W, g_xy])
        if np.any(np.hypot(*np.diff(pts, axis=0).T) < 1e-3):
            raise GoalInvalidError(
                "start, waypoints and goal must be at least 1 mm apart (a goal at the start needs no curve; "
                "drop repeated waypoints)",
                generator=me,
            )
        direction = int(direction) if direction is not None else self._choose_direction(start, goal, W)
        h_s = direction * np.array([math.cos(start.yaw), math.sin(start.yaw)])
        goal_fixed = bool(cfg.use_goal_yaw and goal.yaw is not None)
        h_g = (
            direction * np.array([math.cos(goal.yaw), math.sin(goal.yaw)]) if goal_fixed else np.array([1.0, 0.0])
        )

        field, labels = self._field_for(grid)
        self._check_connected(grid, field, labels, pts)

        m = W.shape[0] + 1
        L = max(float(np.sum(np.hypot(*np.diff(pts, axis=0).T))), 0.5)
        origin = s_xy.copy()
        win = self._window(grid, pts)
        p_vec, req_info = self._parameters(m, L, origin, pts, h_s, h_g, win, field)

        key_base = (m, goal_fixed)
        attempts: list[str] = []
        dense_failures: list[str] = []
        accepted = None
        warm_used = False
        warm = self._warm_candidate(key_base, grid, pts, direction, L, origin)

        def candidates():
            # lazily: the cold guesses are only built if the warm start fails
            if warm is not None:
                yield "warm", warm
            for x0 in self._ordered_guesses(m, goal_fixed, L, origin, pts, h_s, h_g, p_vec, field):
                yield "cold", x0

        iters_total = 0
        timed_out = False
        for kind, cand in candidates():
            if attempts and time_budget_s is not None and time.perf_counter() - t_wall > time_budget_s:
                timed_out = True
                break
            K = cfg.n_samples
            if kind == "warm":
                x0, lam_x0, lam_g0, K = cand
                st = self._structure(m, goal_fixed, K)
                res = self._solve(st, p_vec, x0, lam_x0, lam_g0)
            else:
                st = self._structure(m, goal_fixed, K)
                res = self._solve(st, p_vec, cand, None, None)
            iters_total += res["iters"]
            attempts.append(f"{kind}:{res['status']}")
            if res["status"] not in _ACCEPT_IF_FEASIBLE or not res["g_feasible"]:
                continue
            curve = self._curve(st, res["x"], p_vec, L, origin, direction)
            ok, why, metrics = self._dense_check(curve, field, pts, grid)
            if not ok:
                # refine once with twice the samples, warm-started from this solution
                st2 = self._structure(m, goal_fixed, 2 * cfg.n_samples if K == cfg.n_samples else K)
                res2 = self._solve(st2, p_vec, res["x"], None, None)
                iters_total += res2["iters"]
                attempts.append(f"refine:{res2['status']}")
                if res2["status"] in _ACCEPT_IF_FEASIBLE and res2["g_feasible"]:
                    curve2 = self._curve(st2, res2["x"], p_vec, L, origin, direction)
                    ok, why, metrics = self._dense_check(curve2, field, pts, grid)
                    if ok:
                        curve, res, st = curve2, res2, st2
                if not ok:
                    dense_failures.append(why)
                    continue
            accepted = (curve, res, st, metrics)
            warm_used = kind == "warm"
            break

        if accepted is None:
            statuses = ", ".join(attempts)
            if timed_out:
                raise PlannerTimeoutError(
                    f"time budget {time_budget_s:.3f} s spent after {len(attempts)} IPOPT attempts ({statuses}) "
                    "without a feasible curve; raise PlanningRequest.time_budget_s or supply waypoints",
                    generator=me,
                )
            if dense_failures:
                raise NoPathError(
                    f"every solved curve failed the dense check ({'; '.join(dense_failures)}); IPOPT: {statuses}. "
                    "Supply waypoints (plan_through), relax max_curvature_per_m or move the goal",
                    generator=me,
                )
            if all(a.split(":", 1)[1] in _INFEASIBLE for a in attempts):
                raise NoPathError(
                    f"no curve satisfies clearance and curvature (IPOPT: {statuses}); the goal may be enclosed or "
                    "unreachable with one curve: supply waypoints (plan_through) or move the goal",
                    generator=me,
                )
            raise SolverFailedError(
                f"IPOPT did not converge to a feasible curve for any initial guess (return statuses: {statuses}); "
                "raise max_iter, add waypoints or check the request",
                generator=me,
            )

        curve, res, st, metrics = accepted
        self._last = {
            "key": key_base,
            "grid": grid,
            "pts": pts.copy(),
            "direction": direction,
            "L": L,
            "origin": origin,
            "x": np.array(res["x"]),
            "lam_x": np.array(res["lam_x"]),
            "lam_g": np.array(res["lam_g"]),
            "K": st.K,
        }
        traj = self._timed(curve, start, goal_fixed)
        info = {
            "return_status": res["status"],
            "attempts": tuple(attempts),
            "iterations": iters_total,
            "warm_started": warm_used,
            "solve_time_s": time.perf_counter() - t_wall,
            "n_segments": m,
            "direction": direction,
            "min_clearance_m": metrics["min_clearance_m"],
            "max_curvature_per_m": metrics["max_curvature_per_m"],
            "control_points": curve.control_points,
            "objective": float(res["f"]),
        }
        emit(self._hub, Kinds.PLAN, float(traj.t_s[0]), generator=me, trajectory=traj)
        return Plan(trajectory=traj, generator=me, info=info)

    # ------------------------------------------------------------ internals
    def _choose_direction(self, start: Pose2D, goal: Goal, W: np.ndarray) -> int:
        cfg = self.config
        if cfg.direction == "forward":
            return 1
        if cfg.direction == "backward":
            return -1
        first = W[0] if W.shape[0] else np.array([goal.x, goal.y])
        dx, dy = first[0] - start.x, first[1] - start.y
        ahead = dx * math.cos(start.yaw) + dy * math.sin(start.yaw)
        dist = math.hypot(goal.x - start.x, goal.y - start.y)
        if W.shape[0] == 0 and ahead < 0 and dist <= cfg.auto_backward_max_m:
            return -1
        return 1

    def _field_for(self, grid: OccupancyGrid | None):
        if grid is None:
            return None, None
        if self._grid_cache is not None and self._grid_cache[0] is grid:
            return self._grid_cache[1], self._grid_cache[2]
        import cv2

        field = DistanceField.from_grid(grid)
        free = (field.values_m > self.config.robot_radius_m).astype(np.uint8)
        _, labels = cv2.connectedComponents(free, connectivity=8)
        self._grid_cache = (grid, field, labels)
        return field, labels

    def _check_connected(self, grid, field, labels, pts: np.ndarray) -> None:
        """NoPathError when two consecutive points lie in different free regions (e.g. an enclosed goal)."""
        if field is None:
            return
        res = field.resolution_m
        cols = np.floor((pts[:, 0] - field.xs_m[0]) / res + 0.5).astype(int)
        rows = np.floor((pts[:, 1] - field.ys_m[0]) / res + 0.5).astype(int)
        lab = labels[np.clip(rows, 0, labels.shape[0] - 1), np.clip(cols, 0, labels.shape[1] - 1)]
        for i in range(len(pts) - 1):
            if lab[i] > 0 and lab[i + 1] > 0 and lab[i] != lab[i + 1]:
                what = "goal" if i + 1 == len(pts) - 1 else f"waypoint {i}"
                raise NoPathError(
                    f"the {what} at ({pts[i + 1, 0]:.2f}, {pts[i + 1, 1]:.2f}) is not reachable: obstacles separate it "
                    f"from ({pts[i, 0]:.2f}, {pts[i, 1]:.2f}) for a robot of radius {self.config.robot_radius_m} m; "
                    "choose a goal in the robot's free region",
                    generator=repr(self),
                )

    def _window(self, grid, pts: np.ndarray) -> tuple[float, float, float, float]:
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        span = float(np.max(hi - lo))
        pad = max(self.config.window_pad_m, 0.3 * span)
        x0, y0 = lo - pad
        x1, y1 = hi + pad
        if grid is not None:
            ex0, ex1, ey0, ey1 = grid.extent_xy
            x0, x1, y0, y1 = max(x0, ex0), min(x1, ex1), max(y0, ey0), min(y1, ey1)
        return float(x0), float(x1), float(y0), float(y1)

    def _parameters(self, m, L, origin, pts, h_s, h_g, win, field):
        cfg = self.config
        nf = cfg.field_cells
        K = cfg.n_samples  # the clearance ramp is recomputed per structure (see _req)
        x0, x1, y0, y1 = win
        if field is None:
            vals = np.full(nf * nf, DistanceField.FREE_SPACE_M / L)
        else:
            xs = np.linspace(x0, x1, nf)
            ys = np.linspace(y0, y1, nf)
            XX, YY = np.meshgrid(xs, ys)  # (nf_y, nf_x)
            vals = (field.query(np.stack([XX, YY], axis=-1)) / L).ravel(order="C")
        n = lambda v: (np.asarray(v, dtype=float) - origin) / L  # noqa: E731
        P = n(pts)
        chords = np.hypot(*np.diff(pts, axis=0).T)
        clr = (cfg.robot_radius_m + cfg.clearance_margin_m) / L
        kb = cfg.max_curvature_per_m * (1.0 - cfg.curvature_safety) * L
        vmin2 = (cfg.min_speed_ratio * chords / L) ** 2
        # distance at each fixed point (normalised), for the clearance ramp near start/waypoints/goal
        d_fixed = (field.query(pts) / L) if field is not None else np.full(len(pts), DistanceField.FREE_SPACE_M / L)
        base = {
            "s0": P[0],
            "hs": h_s,
            "W": P[1:-1].ravel(),
            "G": P[-1],
            "hg": h_g,
            "win": np.array([(x0 - origin[0]) / L, (x1 - origin[0]) / L, (y0 - origin[1]) / L, (y1 - origin[1]) / L]),
            "kb": np.array([kb]),
            "vmin2": vmin2,
            "field": vals,
        }
        req_info = {"clr": clr, "d_fixed": d_fixed, "chords_n": chords / L}
        return (base, req_info), req_info

    def _req(self, req_info, m: int, K: int) -> np.ndarray:
        """(m*K,) required normalised clearance per sample: ``radius + margin``, ramped near fixed points."""
        t = _sample_params(K)
        out = []
        for k in range(m):
            ds, dg = req_info["d_fixed"][k], req_info["d_fixed"][k + 1]
            c = req_info["chords_n"][k]
            r = np.minimum(req_info["clr"], np.minimum(ds - 1e-4 + t * c, dg - 1e-4 + (1 - t) * c))
            out.append(r)
        return np.concatenate(out)

    def _pvec(self, st: _Structure, p_pack) -> np.ndarray:
        base, req_info = p_pack
        parts = [base["s0"], base["hs"], base["W"], base["G"], base["hg"], base["win"], base["kb"], base["vmin2"],
                 self._req(req_info, st.m, st.K), base["field"]]
        return np.concatenate([np.asarray(p, dtype=float).ravel() for p in parts])

    def _structure(self, m: int, goal_fixed: bool, K: int) -> _Structure:
        key = (m, goal_fixed, K)
        st = self._structures.get(key)
        if st is None:
            st = self._build(m, goal_fixed, K)
            self._structures[key] = st
        return st

    def _build(self, m: int, goal_fixed: bool, K: int) -> _Structure:
        ca = _casadi()
        t_build = time.perf_counter()
        cfg = self.config
        n = cfg.degree
        nf = cfg.field_cells
        # parameters
        s0 = ca.MX.sym("s0", 2)
        hs = ca.MX.sym("hs", 2)
        Wp = ca.MX.sym("W", 2 * (m - 1))
        G = ca.MX.sym("G", 2)
        hg = ca.MX.sym("hg", 2)
        win = ca.MX.sym("win", 4)
        kb = ca.MX.sym("kb", 1)
        vmin2 = ca.MX.sym("vmin2", m)
        req = ca.MX.sym("req", m * K)
        fld = ca.MX.sym("field", nf * nf)
        p = ca.vertcat(s0, hs, Wp, G, hg, win, kb, vmin2, req, fld)
        # variables
        nb = (m - 1) + (1 if goal_fixed else 0)
        n_free = [(n - 3) + (1 if (k == m - 1 and not goal_fixed) else 0) for k in range(m)]
        a = ca.MX.sym("a", m)
        b = ca.MX.sym("b", nb)
        th = ca.MX.sym("th", m - 1)
        fr = ca.MX.sym("free", 2 * sum(n_free))
        x = ca.vertcat(a, b, th, fr)
        nx = x.shape[0]
        off = 0
        ctrl = []
        for k in range(m):
            Q0 = s0 if k == 0 else Wp[2 * (k - 1) : 2 * k]
            u_in = hs if k == 0 else ca.vertcat(ca.cos(th[k - 1]), ca.sin(th[k - 1]))
            Qn = Wp[2 * k : 2 * k + 2] if k < m - 1 else G
            pts = [Q0, Q0 + a[k] * u_in]
            nfk = n_free[k]
            for i in range(nfk):
                pts.append(fr[off + 2 * i : off + 2 * i + 2])
            off += 2 * nfk
            if k < m - 1:
                pts.append(Qn - b[k] * ca.vertcat(ca.cos(th[k]), ca.sin(th[k])))
            elif goal_fixed:
                pts.append(G - b[nb - 1] * hg)
            pts.append(Qn)
            assert len(pts) == n + 1
            ctrl.append(ca.horzcat(*pts).T)  # (n+1, 2)
        Qall = ca.vertcat(*ctrl)
        ctrl_fn = ca.Function("ctrl", [x, p], [Qall])

        t = _sample_params(K)
        B0 = basis.basis_matrix(n, t)
        B1 = basis.derivative_basis(n, 1, t)
        B2 = basis.derivative_basis(n, 2, t)
        H = self._H
        interp = ca.interpolant("dist", "linear", [np.linspace(0, 1, nf), np.linspace(0, 1, nf)], 1, {})
        interp_map = interp.map(K)
        f = 0
        g_curv, g_speed, g_dot, g_turn, g_clr, g_box = [], [], [], [], [], []
        dt = ca.DM(np.diff(t))
        for k in range(m):
            Q = ctrl[k]
            f = f + ca.sum1(ca.sum2(Q * ca.mtimes(H, Q)))
            P = ca.mtimes(B0, Q)
            D1 = ca.mtimes(B1, Q)
            D2 = ca.mtimes(B2, Q)
            cross = D1[:, 0] * D2[:, 1] - D1[:, 1] * D2[:, 0]
            sp2 = D1[:, 0] ** 2 + D1[:, 1] ** 2
            sp3 = sp2 ** 1.5  # sp2 > 0 by the speed constraint
            g_curv.append(ca.vertcat(cross / kb - sp3, -cross / kb - sp3))  # |cross| <= kb |B'|^3
            g_speed.append(sp2 - vmin2[k])  # >= 0
            # consecutive tangents less than 90 deg apart: no reversal (cusp) between samples
            g_dot.append(D1[:-1, 0] * D1[1:, 0] + D1[:-1, 1] * D1[1:, 1])  # >= 0
            # turning between samples j, j+1 (chord curvature): sin(dpsi) <= kb * dt * harmonic_mean(|B'_j|, |B'_j+1|),
            # squared and multiplied out: cross^2 (s_a + s_b) <= 2 (kb dt)^2 (s_a s_b)^2 with s = |B'|^2
            ca_ = D1[:-1, 0] * D1[1:, 1] - D1[:-1, 1] * D1[1:, 0]
            sa, sb = sp2[:-1], sp2[1:]
            g_turn.append(ca_**2 * (sa + sb) - 2.0 * (kb**2) * (dt**2) * (sa * sb) ** 2)  # <= 0
            u = (P[:, 0] - win[0]) / (win[1] - win[0])
            v = (P[:, 1] - win[2]) / (win[3] - win[2])
            d = interp_map(ca.horzcat(u, v).T, fld).T
            g_clr.append(d - req[k * K : (k + 1) * K])  # >= 0
            inner = [1] + list(range(2, n))  # control points that are not fixed positions
            for i in inner:
                qx, qy = Q[i, 0], Q[i, 1]
                g_box.append(ca.vertcat(qx - win[0], win[1] - qx, qy - win[2], win[3] - qy))
        g_parts = [("curvature", ca.vertcat(*g_curv), -np.inf, 0.0), ("speed", ca.vertcat(*g_speed), 0.0, np.inf),
                   ("tangent", ca.vertcat(*g_dot), 0.0, np.inf),
                   ("turning", ca.vertcat(*g_turn), -np.inf, 0.0),
                   ("clearance", ca.vertcat(*g_clr), 0.0, np.inf), ("box", ca.vertcat(*g_box), 0.0, np.inf)]
        kinds, lbg, ubg, gs = [], [], [], []
        pos = 0
        for name, expr, lo, hi in g_parts:
            ln = expr.shape[0]
            kinds.append((name, pos, pos + ln))
            lbg.append(np.full(ln, lo))
            ubg.append(np.full(ln, hi))
            gs.append(expr)
            pos += ln
        g = ca.vertcat(*gs)
        nlp = {"x": x, "p": p, "f": f, "g": g}
        base_opts = {
            "print_time": False,
            "ipopt.print_level": cfg.print_level,
            "ipopt.sb": "yes",
            "ipopt.max_iter": cfg.max_iter,
            "ipopt.tol": cfg.tol,
            "ipopt.linear_solver": "mumps",
            "ipopt.mu_strategy": cfg.mu_strategy,
        }
        base_opts.update(self._extra_opts)
        cold = ca.nlpsol("bernstein_cold", "ipopt", nlp, base_opts)
        warm = None
        if cfg.warm_start:
            wopts = dict(base_opts)
            wopts.update({
                "ipopt.warm_start_init_point": "yes",
                "ipopt.warm_start_bound_push": 1e-9,
                "ipopt.warm_start_slack_bound_push": 1e-9,
                "ipopt.warm_start_mult_bound_push": 1e-9,
                "ipopt.mu_init": 1e-6,
            })
            warm = ca.nlpsol("bernstein_warm", "ipopt", nlp, wopts)
        return _Structure(
            m=m, goal_fixed=goal_fixed, K=K, solver_cold=cold, solver_warm=warm, ctrl_fn=ctrl_fn, nx=nx,
            ng=pos, np_=p.shape[0], idx_a=slice(0, m), idx_b=slice(m, m + nb), idx_th=slice(m + nb, m + nb + m - 1),
            idx_free=slice(m + nb + m - 1, nx), n_free_per_seg=n_free, g_kinds=kinds,
            lbg=np.concatenate(lbg), ubg=np.concatenate(ubg), build_s=time.perf_counter() - t_build,
        )

    def _bounds(self, st: _Structure, p_pack) -> tuple[np.ndarray, np.ndarray]:
        base, req_info = p_pack
        lbx = np.full(st.nx, -np.inf)
        ubx = np.full(st.nx, np.inf)
        chords = req_info["chords_n"]
        # tangent lengths: a_k and b_k in [min_speed_ratio * chord / n, 2 * chord]
        n = self.config.degree
        a_lo = self.config.min_speed_ratio * chords / n
        lbx[st.idx_a] = a_lo
        ubx[st.idx_a] = 2.0 * chords
        nb = st.idx_b.stop - st.idx_b.start
        b_chords = chords[:nb] if nb == st.m - 1 else chords
        lbx[st.idx_b] = self.config.min_speed_ratio * b_chords / n
        ubx[st.idx_b] = 2.0 * b_chords
        lbx[st.idx_th] = -4 * math.pi
        ubx[st.idx_th] = 4 * math.pi
        wx0, wx1, wy0, wy1 = base["win"]
        nfree = st.idx_free.stop - st.idx_free.start
        lbx[st.idx_free] = np.tile([wx0, wy0], nfree // 2)
        ubx[st.idx_free] = np.tile([wx1, wy1], nfree // 2)
        return lbx, ubx

    def _solve(self, st: _Structure, p_pack, x0, lam_x0, lam_g0) -> dict:
        p = self._pvec(st, p_pack)
        lbx, ubx = self._bounds(st, p_pack)
        x0 = np.clip(np.asarray(x0, dtype=float), lbx, ubx)
        args = {"x0": x0, "p": p, "lbx": lbx, "ubx": ubx, "lbg": st.lbg, "ubg": st.ubg}
        solver = st.solver_cold
        if lam_x0 is not None and lam_g0 is not None and st.solver_warm is not None:
            solver = st.solver_warm
            args["lam_x0"] = lam_x0
            args["lam_g0"] = lam_g0
        try:
            sol = solver(**args)
            stats = solver.stats()
            status = str(stats.get("return_status", "unknown"))
            iters = int(stats.get("iter_count", 0))
        except RuntimeError as e:  # casadi raises on evaluation errors
            return {"status": f"exception({str(e).splitlines()[0][:80]})", "g_feasible": False, "iters": 0}
        xs = np.array(sol["x"]).ravel()
        g = np.array(sol["g"]).ravel()
        viol = np.maximum(st.lbg - g, 0.0) + np.maximum(g - st.ubg, 0.0)
        viol = np.where(np.isfinite(viol), viol, np.inf)
        feasible = bool(np.all(np.isfinite(xs)) and np.max(viol, initial=0.0) <= 1e-6)
        return {
            "status": status,
            "g_feasible": feasible,
            "iters": iters,
            "x": xs,
            "lam_x": np.array(sol["lam_x"]).ravel(),
            "lam_g": np.array(sol["lam_g"]).ravel(),
            "f": float(sol["f"]),
        }

    def _curve(self, st: _Structure, x, p_pack, L, origin, direction) -> BernsteinCurve:
        Q = np.array(st.ctrl_fn(x, self._pvec(st, p_pack)))
        n1 = self.config.degree + 1
        Q = Q.reshape(st.m, n1, 2) * L + origin
        Q.setflags(write=False)
        return BernsteinCurve(Q, direction)

    def _dense_check(self, curve: BernsteinCurve, field, pts, grid) -> tuple[bool, str, dict]:
        cfg = self.config
        Ns = cfg.check_samples
        xy, d1, d2 = curve.sample(Ns)
        kappa = np.abs(basis.curvature(d1, d2))
        kmax = float(np.max(kappa))
        metrics = {"max_curvature_per_m": kmax, "min_clearance_m": float("inf")}
        if not np.isfinite(kmax) or kmax > cfg.max_curvature_per_m * (1 + 1e-6):
            return False, f"curvature {kmax:.3f} 1/m exceeds {cfg.max_curvature_per_m:.3f} 1/m", metrics
        # a cusp where B' passes through zero along a straight line has zero curvature: check the turning
        psi = np.arctan2(d1[:, 1], d1[:, 0])
        dpsi = np.abs(wrap_angle(np.diff(psi)))
        ds = np.hypot(*np.diff(xy, axis=0).T)
        over = dpsi - (cfg.max_curvature_per_m * ds * 1.05 + 1e-3)
        if np.any(over > 0):
            i = int(np.argmax(over))
            return False, f"kink: heading turns {math.degrees(dpsi[i]):.1f} deg over {ds[i]:.4f} m at ({xy[i, 0]:.2f}, {xy[i, 1]:.2f})", metrics
        if grid is not None:
            if not np.all(grid.in_bounds(xy)):
                return False, "curve leaves the map", metrics
            d = field.query(xy)
            # required clearance: the radius, ramped down near fixed points that are themselves closer
            m = curve.control_points.shape[0]
            t = np.linspace(0, 1, Ns)
            d_fixed = field.query(pts)
            chords = np.hypot(*np.diff(pts, axis=0).T)
            reqs = []
            for k in range(m):
                r = np.minimum(cfg.robot_radius_m, np.minimum(d_fixed[k] + t * chords[k], d_fixed[k + 1] + (1 - t) * chords[k]))
                reqs.append(r if k == 0 else r[1:])
            # the field over-estimates by up to 0.21 cells towards a cell's corner: be conservative
            req = np.concatenate(reqs) + 0.21 * field.resolution_m * (np.concatenate(reqs) >= cfg.robot_radius_m)
            metrics["min_clearance_m"] = float(np.min(d))
            if np.any(d < req):
                i = int(np.argmin(d - req))
                return False, f"clearance {d[i]:.3f} m < {req[i]:.3f} m at ({xy[i, 0]:.2f}, {xy[i, 1]:.2f})", metrics
        return True, "", metrics

    def _warm_candidate(self, key_base, grid, pts, direction, L, origin):
        cfg = self.config
        last = self._last
        if not cfg.warm_start or last is None:
            return None
        if last["key"] != key_base or last["grid"] is not grid or last["direction"] != direction:
            return None
        if last["pts"].shape != pts.shape or np.max(np.hypot(*(last["pts"] - pts).T)) > cfg.warm_start_max_shift_m:
            return None
        st = self._structure(key_base[0], key_base[1], last["K"])
        x = last["x"].copy()
        scale = last["L"] / L
        x[st.idx_a] *= scale
        x[st.idx_b] *= scale
        fr = x[st.idx_free].reshape(-1, 2)
        fr = (fr * last["L"] + last["origin"] - origin) / L
        x[st.idx_free] = fr.ravel()
        return x, last["lam_x"], last["lam_g"], last["K"]

    def _ordered_guesses(self, m, goal_fixed, L, origin, pts, h_s, h_g, p_pack, field):
        """Initial guesses bent sideways by ``guess_offsets``, cheapest collision cost first (stable)."""
        cfg = self.config
        n = cfg.degree
        P = (pts - origin) / L
        st = self._structure(m, goal_fixed, cfg.n_samples)
        out = []
        seen = []
        for off in cfg.guess_offsets:
            a = np.zeros(m)
            b = []
            th = []
            free = []
            for k in range(m):
                A, Bp = P[k], P[k + 1]
                chord = Bp - A
                c = float(np.hypot(*chord))
                nrm = np.array([-chord[1], chord[0]]) / max(c, 1e-12)
                # tangent directions at both ends of this segment
                if k == 0:
                    t_in = h_s
                else:
                    dv = P[k + 1] - P[k - 1]
                    t_in = dv / max(float(np.hypot(*dv)), 1e-12)
                if k < m - 1:
                    dv = P[k + 2] - P[k]
                    t_out = dv / max(float(np.hypot(*dv)), 1e-12)
                    th.append(math.atan2(t_out[1], t_out[0]))
                elif goal_fixed:
                    t_out = h_g
                else:
                    t_out = chord / max(c, 1e-12)
                # a cubic Hermite-like guess honouring both tangents, bent sideways by `off`, elevated to degree n
                alpha = 0.4 * c
                C = np.array([A, A + alpha * t_in + off * c * nrm, Bp - alpha * t_out + off * c * nrm, Bp])
                Qg = basis.elevate(C, n)
                a[k] = max(float(np.dot(Qg[1] - A, t_in)), c / n)
                if k < m - 1 or goal_fixed:
                    b.append(max(float(np.dot(Bp - Qg[n - 1], t_out)), c / n))
                n_fk = st.n_free_per_seg[k]
                free.extend(Qg[2 : 2 + n_fk].ravel())
            x0 = np.concatenate([a, np.array(b), np.array(th), np.array(free)])
            if any(np.allclose(x0, s) for s in seen):
                continue
            seen.append(x0)
            out.append(x0)
        if field is None or len(out) == 1:
            return out
        costs = []
        for x0 in out:
            curve = self._curve(st, x0, p_pack, L, origin, 1)
            xy, _, _ = curve.sample(60)
            d = field.query(xy)
            costs.append(float(np.sum(np.maximum(cfg.robot_radius_m + cfg.clearance_margin_m - d, 0.0))))
        order = sorted(range(len(out)), key=lambda i: (round(costs[i], 9), i))
        return [out[i] for i in order]

    def _timed(self, curve: BernsteinCurve, start: Pose2D, goal_fixed: bool):
        cfg = self.config
        xy, d1, _ = curve.sample(cfg.check_samples)
        yaw = np.arctan2(d1[:, 1], d1[:, 0])
        if curve.direction < 0:
            yaw = yaw + math.pi
        poses = np.column_stack([xy, wrap_angle(yaw)])
        poses[0] = (start.x, start.y, float(wrap_angle(start.yaw)))
        dirs = np.full(len(poses), curve.direction, dtype=np.int8)
        P, D = resample_by_arc_length(poses, dirs, cfg.sample_step_m)
        return timed_by_constant_speed(
            P, D, cfg.speed_mps, yaw_rate_max_radps=cfg.yaw_rate_max_radps, curvature_slowdown_m=cfg.curvature_slowdown_m
        )
