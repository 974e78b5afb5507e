"""A timed-elastic-band (TEB) local optimiser as a casadi/IPOPT NLP.

After teb_local_planner (Rösmann et al.): the band is ``n_poses`` poses
``(x_i, y_i, theta_i)`` and ``n_poses - 1`` time intervals ``dt_i``, all
decision variables.  Terms (weights from :class:`TebConfig`):

* non-holonomic kinematics (teb ``EdgeKinematicsDiffDrive``): the chord
  between two poses must be parallel to their mean heading,
  ``w_nh * ((cos th_i + cos th_j) dy - (sin th_i + sin th_j) dx)^2``;
* forward drive: ``w_fd * max(0, -(dx cos th_i + dy sin th_i))^2``;
* time optimality (teb ``EdgeTimeOptimal``): ``w_t * sum dt_i^2``;
* obstacles (teb ``EdgeObstacle`` / ``EdgeInflatedObstacle`` with point
  obstacles): ``w_obs * max(0, d_min + eps - d)^2 + w_infl * max(0, d_infl - d)^2``
  over the nearest obstacle points of each pose;
* soft goal attraction when ``goal_fixed`` is False.

Hard constraints (teb penalises these; IPOPT enforces them): signed
velocity ``v_i = (dx cos th_m + dy sin th_m) / dt_i`` in
``[-max_vel_x_backwards, max_vel_x]`` (``th_m`` the mean heading), yaw rate
in ``[-max_vel_theta, max_vel_theta]``, linear and angular acceleration
(teb ``EdgeAcceleration``, with start and goal variants), the minimum
turning radius for car-like robots, ``dt`` in ``[dt_min, dt_max]``, the start
pose (and the horizon end pose if ``goal_fixed``).

The NLP is built once per optimiser (symbolic SX, two IPOPT instances:
cold and warm).  Obstacle points, start velocity and switches are
parameters, so each cycle only changes numbers; ``warm_start=True`` reuses
the previous primal and dual solution (``warm_start_init_point``).
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass

import numpy as np

from splam_filter.core.errors import DependencyNotInstalled, InvalidInputError, SolverFailedError
from splam_filter.core.types import OccupancyGrid, Trajectory, wrap_angle
from splam_filter.planners._common import motion_directions, obstacle_mask
from splam_filter.teb.config import TebConfig

__all__ = ["TebOptimizer", "TebResult", "obstacle_points_from_grid"]

_FAR_M = 1e3
_ACCEPT_ALWAYS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
_ACCEPT_IF_FEASIBLE = ("Search_Direction_Becomes_Too_Small", "Maximum_Iterations_Exceeded", "Feasible_Point_Found")


def obstacle_points_from_grid(grid: OccupancyGrid) -> np.ndarray:
    """(M, 2) world centres of the obstacle cells (occupied and not unknown)."""
    occ = obstacle_mask(grid)
    r, c = np.nonzero(occ)
    res = grid.resolution_m
    return np.column_stack([grid.origin_xy[0] + (c + 0.5) * res, grid.origin_xy[1] + (r + 0.5) * res])


@dataclass(frozen=True, eq=False)
class TebResult:
    """The optimised band.

    ``trajectory``: timed, ``t_s`` = cumulative dt from ``t0_s``.
    ``status``: IPOPT return status; ``accepted_infeasible`` is never True
    (infeasible exits raise).  ``min_clearance_m``: smallest distance from a
    band pose to an obstacle (cell edge for grids), ``inf`` without obstacles.
    ``max_constraint_violation``: after the solve.
    """

    trajectory: Trajectory
    status: str
    iterations: int
    solve_time_s: float
    warm: bool
    cost: float
    min_clearance_m: float
    max_constraint_violation: float
    dt_s: np.ndarray


class TebOptimizer:
    """Optimise a timed elastic band along an initial path.

    ``optimize(initial_poses, obstacles, ...)`` takes (M >= 2, 3) poses
    (the global path over the horizon, starting at the robot pose), and
    obstacles as an :class:`OccupancyGrid`, an (K, 2) array of points or
    None.  Raises :class:`SolverFailedError` when IPOPT fails at an
    infeasible point.
    """

    def __init__(self, config: TebConfig | None = None) -> None:
        if config is not None and not isinstance(config, TebConfig):
            raise TypeError(f"TebOptimizer needs a TebConfig, got {type(config).__name__}")
        self.config = config or TebConfig()
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        try:
            import casadi as ca
        except ImportError as e:  # pragma: no cover - casadi is a hard dependency
            raise DependencyNotInstalled("casadi", "all", "TebOptimizer") from e
        self._ca = ca
        self._build()
        self._prev: dict | None = None
        self._obs_cache: tuple | None = None

    def __repr__(self) -> str:
        return "TEB"

    def reset(self) -> None:
        """Forget the previous solution (the next solve is cold)."""
        self._prev = None

    @property
    def has_warm_start(self) -> bool:
        return self._prev is not None

    # ------------------------------------------------------------ building
    def _build(self) -> None:
        ca, c = self._ca, self.config
        n, k = c.n_poses, c.obstacles_per_pose
        X = ca.SX.sym("X", 3, n)
        DT = ca.SX.sym("dt", n - 1)
        # parameters: goal(3), v0, w0, start_vel_on, goal_stop, d_min, obstacle points (2, n*k)
        P_goal = ca.SX.sym("goal", 3)
        P_v = ca.SX.sym("v0w0", 2)
        P_sw = ca.SX.sym("switch", 2)
        P_dmin = ca.SX.sym("dmin", 1)
        P_obs = ca.SX.sym("obs", 2, max(n * k, 1))
        x, y, th = X[0, :], X[1, :], X[2, :]
        J = 0
        g, lbg, ubg = [], [], []
        v, w = [], []
        for i in range(n - 1):
            dx, dy = x[i + 1] - x[i], y[i + 1] - y[i]
            c1, s1, c2, s2 = ca.cos(th[i]), ca.sin(th[i]), ca.cos(th[i + 1]), ca.sin(th[i + 1])
            nh = (c1 + c2) * dy - (s1 + s2) * dx
            J += c.weight_kinematics_nh * nh**2
            J += c.weight_kinematics_forward_drive * ca.fmax(0, -(dx * c1 + dy * s1)) ** 2
            J += c.weight_optimaltime * DT[i] ** 2
            thm = 0.5 * (th[i] + th[i + 1])
            vi = (dx * ca.cos(thm) + dy * ca.sin(thm)) / DT[i]
            wi = (th[i + 1] - th[i]) / DT[i]
            v.append(vi)
            w.append(wi)
            g += [vi, wi]
            lbg += [-c.max_vel_x_backwards, -c.max_vel_theta]
            ubg += [c.max_vel_x, c.max_vel_theta]
            if c.min_turning_radius_m > 0:
                g.append(c.min_turning_radius_m**2 * (th[i + 1] - th[i]) ** 2 - (dx**2 + dy**2))
                lbg.append(-ca.inf)
                ubg.append(0.0)
        for i in range(n - 2):
            h = 0.5 * (DT[i] + DT[i + 1])
            g += [(v[i + 1] - v[i]) / h, (w[i + 1] - w[i]) / h]
            lbg += [-c.acc_lim_x, -c.acc_lim_theta]
            ubg += [c.acc_lim_x, c.acc_lim_theta]
        # start (teb EdgeAccelerationStart) and goal (EdgeAccelerationGoal, velocity 0) accelerations
        g += [P_sw[0] * (v[0] - P_v[0]) / DT[0], P_sw[0] * (w[0] - P_v[1]) / DT[0]]
        g += [P_sw[1] * v[-1] / DT[-1], P_sw[1] * w[-1] / DT[-1]]
        lbg += [-c.acc_lim_x, -c.acc_lim_theta] * 2
        ubg += [c.acc_lim_x, c.acc_lim_theta] * 2
        # obstacles (pose 0 is fixed)
        if k > 0:
            for i in range(1, n):
                for j in range(k):
                    o = P_obs[:, i * k + j]
                    d = ca.sqrt((x[i] - o[0]) ** 2 + (y[i] - o[1]) ** 2 + 1e-12)
                    J += c.weight_obstacle * ca.fmax(0, P_dmin + c.penalty_epsilon - d) ** 2
                    if c.inflation_dist_m > c.min_obstacle_dist_m:
                        J += c.weight_inflation * ca.fmax(0, P_dmin + (c.inflation_dist_m - c.min_obstacle_dist_m) - d) ** 2
        if not c.goal_fixed:
            J += c.weight_goal * ((x[-1] - P_goal[0]) ** 2 + (y[-1] - P_goal[1]) ** 2 + 2 * (1 - ca.cos(th[-1] - P_goal[2])))
        z = ca.vertcat(ca.reshape(X, -1, 1), DT)
        p = ca.vertcat(P_goal, P_v, P_sw, P_dmin, ca.reshape(P_obs, -1, 1))
        G = ca.vertcat(*g)
        nlp = {"x": z, "p": p, "f": J, "g": G}
        base = {
            "ipopt.print_level": 0,
            "print_time": False,
            "ipopt.sb": "yes",
            "ipopt.max_iter": c.ipopt_max_iter,
            "ipopt.tol": c.ipopt_tol,
            "ipopt.acceptable_tol": c.ipopt_acceptable_tol,
            "ipopt.linear_solver": "mumps",
        }
        warm = dict(base)
        warm.update({
            "ipopt.warm_start_init_point": "yes",
            "ipopt.warm_start_bound_push": 1e-6,
            "ipopt.warm_start_slack_bound_push": 1e-6,
            "ipopt.warm_start_mult_bound_push": 1e-6,
            "ipopt.mu_init": 1e-4,
        })
        self._solver_cold = ca.nlpsol("teb_cold", "ipopt", nlp, base)
        self._solver_warm = ca.nlpsol("teb_warm", "ipopt", nlp, warm)
        self._g_fn = ca.Function("teb_g", [z, p], [G])
        self._lbg = np.array(lbg, dtype=float)
        self._ubg = np.array(ubg, dtype=float)
        self._nz = 3 * n + n - 1
        self._np = int(p.shape[0])

    # ------------------------------------------------------------ solving
    def initial_band(self, initial_poses) -> tuple[np.ndarray, np.ndarray]:
        """Resample a path to ``n_poses`` poses (equal arc length) and guess dt.

        Returns (poses (n, 3) with unwrapped yaw, dt (n - 1,)).
        """
        c = self.config
        P = np.asarray(initial_poses, dtype=float)
        if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 2 or not np.all(np.isfinite(P)):
            raise InvalidInputError(f"initial_poses must be a finite (M >= 2, 3) array, got shape {P.shape}")
        yaw = np.unwrap(P[:, 2])
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(P[:, :2], axis=0).T))])
        if s[-1] < 1e-9:  # pure rotation: parametrise by yaw instead
            s = np.abs(yaw - yaw[0])
            s = np.maximum.accumulate(s)
        if s[-1] < 1e-12:
            band = np.repeat(P[:1], c.n_poses, axis=0)
        else:
            keep = np.concatenate([[True], np.diff(s) > 1e-12])
            sk = np.linspace(0.0, s[keep][-1], c.n_poses)
            band = np.column_stack([np.interp(sk, s[keep], P[keep, 0]), np.interp(sk, s[keep], P[keep, 1]),
                                    np.interp(sk, s[keep], yaw[keep])])
        band[0] = [P[0, 0], P[0, 1], yaw[0]]
        band[-1] = [P[-1, 0], P[-1, 1], yaw[-1]]
        d = motion_directions(np.column_stack([band[:, :2], band[:, 2]]))
        ds = np.hypot(*np.diff(band[:, :2], axis=0).T)
        vlim = np.where(d[:-1] > 0, c.max_vel_x, c.max_vel_x_backwards)
        dt = np.maximum.reduce([ds / (0.8 * vlim), np.abs(np.diff(band[:, 2])) / (0.8 * c.max_vel_theta),
                                np.full(ds.shape, c.dt_min)])
        return band, np.minimum(dt, c.dt_max)

    def optimize(
        self,
        initial_poses,
        obstacles: OccupancyGrid | np.ndarray | None = None,
        *,
        start_velocity: tuple[float, float] | None = None,
        stop_at_end: bool = True,
        warm_start: bool = True,
        t0_s: float = 0.0,
    ) -> TebResult:
        """Optimise the band from ``initial_poses[0]`` to ``initial_poses[-1]``.

        ``start_velocity``: (v m/s, omega rad/s) of the robot now; None leaves
        the first acceleration free.  ``stop_at_end``: the band ends at rest
        (teb's default ``free_goal_vel=False``; pass False when the horizon end
        is not the final goal).  ``warm_start``: reuse the previous solution's
        primal and dual values if there is one.
        """
        c = self.config
        n, k = c.n_poses, c.obstacles_per_pose
        band, dt = self.initial_band(initial_poses)
        pts, offset, tree = self._obstacles(obstacles)
        # association: k nearest obstacle points to each initial pose
        obs = np.full((2, max(n * k, 1)), _FAR_M)
        if k > 0 and tree is not None:
            kk = min(k, pts.shape[0])
            dist, idx = tree.query(band[:, :2], k=kk, distance_upper_bound=c.obstacle_cutoff_m)
            dist, idx = np.asarray(dist).reshape(n, kk), np.asarray(idx).reshape(n, kk)
            for i in range(n):
                for j in range(kk):
                    if np.isfinite(dist[i, j]):
                        obs[:, i * k + j] = pts[idx[i, j]]
                    else:
                        obs[:, i * k + j] = band[i, :2] + _FAR_M
        sv = (0.0, 0.0) if start_velocity is None else (float(start_velocity[0]), float(start_velocity[1]))
        p = np.concatenate([
            band[-1], sv, [0.0 if start_velocity is None else 1.0, 1.0 if stop_at_end else 0.0],
            [c.min_obstacle_dist_m + offset], obs.ravel(order="F"),
        ])
        z0 = np.concatenate([band.ravel(), dt])  # X column-major == poses row-major
        lbx = np.concatenate([np.full(3 * n, -np.inf), np.full(n - 1, c.dt_min)])
        ubx = np.concatenate([np.full(3 * n, np.inf), np.full(n - 1, c.dt_max)])
        lbx[:3] = ubx[:3] = band[0]
        if c.goal_fixed:
            lbx[3 * (n - 1) : 3 * n] = ubx[3 * (n - 1) : 3 * n] = band[-1]
        warm = bool(warm_start and self._prev is not None)
        args = dict(x0=z0, p=p, lbx=lbx, ubx=ubx, lbg=self._lbg, ubg=self._ubg)
        if warm:
            prev = self._prev
            zw = self._shifted_guess(prev["x"], band, initial_poses)
            args.update(x0=np.clip(zw, lbx, ubx), lam_x0=prev["lam_x"], lam_g0=prev["lam_g"])
            solver = self._solver_warm
        else:
            solver = self._solver_cold
        t0 = time.perf_counter()
        sol = solver(**args)
        solve_time = time.perf_counter() - t0
        stats = solver.stats()
        status = str(stats.get("return_status", "unknown"))
        zopt = np.asarray(sol["x"]).ravel()
        viol = self._violation(zopt, p, lbx, ubx)
        ok = (status in _ACCEPT_ALWAYS and viol <= 10 * c.feasibility_tol) or (
            status in _ACCEPT_IF_FEASIBLE and viol <= c.feasibility_tol
        )
        if not ok or not np.all(np.isfinite(zopt)):
            self._prev = None
            raise SolverFailedError(
                f"IPOPT returned {status} with constraint violation {viol:.2e} after {stats.get('iter_count')} "
                "iterations; the horizon may be infeasible for the limits (raise dt_max or the velocity limits), "
                "or the band starts in collision",
                generator=repr(self),
            )
        self._prev = {"x": zopt, "lam_x": np.asarray(sol["lam_x"]).ravel(), "lam_g": np.asarray(sol["lam_g"]).ravel()}
        poses = zopt[: 3 * n].reshape(n, 3).copy()
        dts = zopt[3 * n :].copy()
        out = poses.copy()
        out[:, 2] = wrap_angle(out[:, 2])
        t = t0_s + np.concatenate([[0.0], np.cumsum(dts)])
        traj = Trajectory(t, out, motion_directions(out))
        clearance = math.inf
        if tree is not None:
            clearance = float(tree.query(poses[:, :2], k=1)[0].min()) - offset
        return TebResult(traj, status, int(stats.get("iter_count", -1)), solve_time, warm, float(sol["f"]),
                         clearance, viol, dts)

    # ------------------------------------------------------------ helpers
    def _shifted_guess(self, z_prev: np.ndarray, band: np.ndarray, initial_poses) -> np.ndarray:
        """Warm primal: the previous band pruned behind the new start (as teb does), extended by the new path."""
        c = self.config
        n = c.n_poses
        prev = z_prev[: 3 * n].reshape(n, 3).copy()
        prev[:, 2] += 2 * math.pi * round((band[0, 2] - prev[0, 2]) / (2 * math.pi))
        m = int(np.argmin(np.hypot(prev[:, 0] - band[0, 0], prev[:, 1] - band[0, 1])))
        kept = prev[m:].copy()
        kept[0] = band[0]
        P = np.asarray(initial_poses, dtype=float).copy()
        P[:, 2] = np.unwrap(P[:, 2])  # the branch of band[0]
        # new path beyond the previous band's end
        j = int(np.argmin(np.hypot(P[:, 0] - kept[-1, 0], P[:, 1] - kept[-1, 1])))
        tail = P[j + 1 :]
        if tail.shape[0]:
            tail = tail.copy()
            tail[:, 2] += 2 * math.pi * np.round((kept[-1, 2] - tail[0, 2]) / (2 * math.pi))
        guess_path = np.vstack([kept, tail]) if tail.shape[0] else kept
        if guess_path.shape[0] < 2:
            guess_path = band
        gb, gdt = self.initial_band(guess_path)
        gb[0] = band[0]
        if c.goal_fixed:
            gb[-1] = band[-1]
        return np.concatenate([gb.ravel(), gdt])

    def _obstacles(self, obstacles):
        """(points, offset, KD-tree or None); the tree of the last grid is cached (grids are immutable)."""
        cached = self._obs_cache
        if cached is not None and cached[0] is obstacles and obstacles is not None:
            return cached[1], cached[2], cached[3]
        pts, offset = self._obstacle_array(obstacles)
        tree = None
        if pts.shape[0] > 0:
            from scipy.spatial import cKDTree

            tree = cKDTree(pts)
        if isinstance(obstacles, OccupancyGrid):
            self._obs_cache = (obstacles, pts, offset, tree)  # holds the grid, so its id cannot be reused
        return pts, offset, tree

    def _obstacle_array(self, obstacles) -> tuple[np.ndarray, float]:
        """(points (M, 2), offset): grid cells become centres, offset = half a cell (centre to edge)."""
        if obstacles is None:
            return np.zeros((0, 2)), 0.0
        if isinstance(obstacles, OccupancyGrid):
            return obstacle_points_from_grid(obstacles), 0.5 * obstacles.resolution_m
        pts = np.asarray(obstacles, dtype=float)
        if pts.size == 0:
            return np.zeros((0, 2)), 0.0
        if pts.ndim != 2 or pts.shape[1] != 2 or not np.all(np.isfinite(pts)):
            raise InvalidInputError(f"obstacles must be an OccupancyGrid, a finite (K, 2) array or None, got {pts.shape}")
        return pts, 0.0

    def _violation(self, z, p, lbx, ubx) -> float:
        gv = np.asarray(self._g_fn(z, p)).ravel()
        vg = np.maximum(np.maximum(self._lbg - gv, gv - self._ubg), 0.0)
        vx = np.maximum(np.maximum(lbx - z, z - ubx), 0.0)
        return float(max(vg.max(initial=0.0), vx.max(initial=0.0)))
