"""Jerk-limited time parametrisation of a geometric path with ruckig (community edition).

:class:`RuckigTimeParametrizer` is a
:class:`~splam_filter.core.wrapper.GeneratorWrapper`: it wraps an inner
generator and re-times the inner trajectory's geometric path, so wrappers
stack in any order (``Ruckig<Bernstein(degree=7)>``, ``Ruckig<SlamSafetyFilter<...>>``).
``parametrize(poses, directions)`` times a bare path (e.g. an OMPL
Reeds-Shepp path) without any inner generator.

Commitment: when the inner plan commits the robot to a prefix (a filter's
recovery arc), that prefix is re-timed as its own rest-to-rest piece and the
rest after it, so the committed end pose is a sample of the output, reached at
rest; the plan's commitment points at that sample (same path, new times).

How: the path is split at cusps (direction changes) and in-place rotations;
each piece is one 1-DOF problem along its arc length ``s``, solved offline
with ``Ruckig(1).calculate`` from rest to rest (``v = 0`` at the start, the
end and every cusp).  The community edition has no intermediate waypoints
(``max_number_of_waypoints == 0``; asking for them tries a cloud API), hence
one call per piece.

Curvature cap: arc-length parametrisation bounds the speed along the path but
not the lateral acceleration ``v^2 kappa`` nor the yaw rate ``v kappa``.  With
``lateral_accel_max_mps2`` and/or ``yaw_rate_max_radps`` set, every path step
gets a cap ``v <= min(sqrt(a_lat / kappa), omega / kappa)``.  In
``curvature_mode="pieces"`` (default) a cusp-free segment is split where the
cap (rounded *down* to a geometric ladder of levels, so never above the true
cap) changes; each piece gets its own ruckig ``max_velocity``, and the speeds
at piece boundaries come from a forward/backward pass with the exact
distance a jerk-limited rest-acceleration profile needs to change speed, so
each piece's ruckig problem is feasible.  The speed at a boundary never
exceeds either neighbour's cap.  Should a piece still fail, that segment
falls back to ``"global"``: one ruckig call with the segment's smallest cap
(always feasible, conservative: slow on the whole segment).  Pieces meet with
``a = 0``, so acceleration is continuous and jerk stays within ``j_max``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, fields

import numpy as np

from splam_filter.core.errors import (
    ConfigError,
    DependencyNotInstalled,
    InnerGeneratorError,
    InvalidInputError,
    SolverFailedError,
)
from splam_filter.core.events import EventHub
from splam_filter.core.protocols import TrajectoryGenerator
from splam_filter.core.types import Commitment, Plan, PlanningRequest, Trajectory, wrap_angle
from splam_filter.core.wrapper import GeneratorWrapper, commitment_at_end_pose
from splam_filter.planners._common import motion_directions

__all__ = ["RuckigConfig", "RuckigTimeParametrizer"]


def _ruckig():
    try:
        import ruckig
    except ImportError as e:  # pragma: no cover - ruckig is a hard dependency
        raise DependencyNotInstalled("ruckig", "all", "RuckigTimeParametrizer") from e
    return ruckig


@dataclass(frozen=True)
class RuckigConfig:
    """Frozen, validated limits of :class:`RuckigTimeParametrizer`.

    Not from the paper (it gives no dynamics); defaults suit a small indoor
    robot and the 0.3 m/s of the rest of the project.

    * ``v_max_forward_mps`` / ``v_max_backward_mps``: speed limits along the path.
    * ``a_max_mps2``, ``j_max_mps3``: tangential acceleration and jerk limits.
    * ``sample_dt_s``: spacing of the output samples (piece ends are added).
    * ``lateral_accel_max_mps2``: cap ``v^2 |kappa|`` (None: no cap).
    * ``yaw_rate_max_radps``: cap ``v |kappa|`` (None: no cap).
    * ``yaw_accel_max_radps2``: cap the yaw acceleration ``d(v kappa)/dt`` where the curvature changes (2.5,
      below the simulated robot's 3.0 rad/s^2; None: no cap).  A G1 chain of Bezier curves (``GlobalBernstein``) has curvature jumps at its joints: at constant
      speed the yaw rate jumps there, and the robot's limit check (finite differences at the output samples)
      refused such a plan (Table 1 odom runs on map1: 3.2-4.2 rad/s^2 against 3.15, the run ended
      PLANNING_FAILED).  Each path step next to a curvature change ``dk`` gets ``v <= min(a dt / |dk|,
      sqrt(a ds / |dk|))`` with ``a`` this limit and ``dt`` = ``sample_dt_s``: the first bounds a jump seen
      within one output interval, the second a change spread over the path steps.
    * ``curvature_mode``: ``"pieces"`` or ``"global"`` (see the module doc).
    * ``cap_ratio``: ratio between consecutive cap levels in ``"pieces"`` mode.
    * ``min_piece_m``: pieces shorter than this merge into the slower neighbour.
    * ``rotate_yaw_rate_radps``, ``rotate_yaw_accel_radps2``, ``rotate_yaw_jerk_radps3``:
      limits for in-place rotations (zero-length steps that change the yaw).
    """

    v_max_forward_mps: float = 0.3
    v_max_backward_mps: float = 0.2
    a_max_mps2: float = 0.5
    j_max_mps3: float = 1.0
    sample_dt_s: float = 0.05
    lateral_accel_max_mps2: float | None = None
    yaw_rate_max_radps: float | None = None
    yaw_accel_max_radps2: float | None = 2.5
    curvature_mode: str = "pieces"
    cap_ratio: float = 0.8
    min_piece_m: float = 0.1
    rotate_yaw_rate_radps: float = 0.5
    rotate_yaw_accel_radps2: float = 1.0
    rotate_yaw_jerk_radps3: float = 2.0

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> None:
            raise ConfigError(f"RuckigConfig.{name}={getattr(self, name)!r}: {why}")

        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v):
                bad(f.name, "must be finite")
        for name in ("v_max_forward_mps", "v_max_backward_mps", "a_max_mps2", "j_max_mps3", "sample_dt_s",
                     "rotate_yaw_rate_radps", "rotate_yaw_accel_radps2", "rotate_yaw_jerk_radps3"):
            if not getattr(self, name) > 0:
                bad(name, "must be > 0")
        for name in ("lateral_accel_max_mps2", "yaw_rate_max_radps", "yaw_accel_max_radps2"):
            v = getattr(self, name)
            if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                bad(name, "must be None or a finite number > 0")
        if self.curvature_mode not in ("pieces", "global"):
            bad("curvature_mode", "must be 'pieces' or 'global'")
        if not 0.1 <= self.cap_ratio < 1.0:
            bad("cap_ratio", "must be in [0.1, 1)")
        if not self.min_piece_m >= 0:
            bad("min_piece_m", "must be >= 0")


@dataclass(frozen=True)
class _Piece:
    kind: str  # "move" or "rotate"
    i0: int  # first path sample
    i1: int  # last path sample (inclusive)
    direction: int


class RuckigTimeParametrizer(GeneratorWrapper):
    """Re-times paths with jerk-limited 1-DOF ruckig profiles along arc length.

    ``inner``: the generator whose trajectories are re-timed (None: only
    :meth:`parametrize` is available).  ``inner`` is exposed explicitly as
    :attr:`inner`; nothing is forwarded implicitly.  ``hub``: optional event hub.
    """

    wrapper_name = "Ruckig"
    inner_optional = True

    def __init__(self, inner: TrajectoryGenerator | None = None, config: RuckigConfig | None = None, *,
                 hub: EventHub | None = None) -> None:
        super().__init__(inner, hub=hub)
        if config is None:
            config = RuckigConfig()
        if not isinstance(config, RuckigConfig):
            raise TypeError(f"RuckigTimeParametrizer needs a RuckigConfig, got {type(config).__name__}")
        self.config = config
        rk = _ruckig()
        self._rk = rk
        self._otg = rk.Ruckig(1)
        self._inp = rk.InputParameter(1)
        self._traj = rk.Trajectory(1)

    # ------------------------------------------------------------------ API
    def plan(self, request: PlanningRequest) -> Plan:
        """Plan with the inner generator, then re-time its path.

        Planning errors of the inner generator propagate unchanged; any other
        exception from it becomes :class:`InnerGeneratorError`.  A committed
        prefix is re-timed as its own piece (module docstring).
        """
        me = repr(self)
        if self._inner is None:
            raise InnerGeneratorError(
                "no inner generator to plan with; pass inner= or call parametrize(poses, directions)", generator=me
            )
        inner_plan = self.call_inner(request)
        t0 = time.perf_counter()
        inner_tr = inner_plan.trajectory
        t_start = float(inner_tr.t_s[0])
        c = inner_plan.commit
        if c is None:
            traj = self.parametrize(inner_tr.poses, inner_tr.direction, t0_s=t_start)
        else:
            k = c.end_index
            traj = self.parametrize(inner_tr.poses[: k + 1], inner_tr.direction[: k + 1], t0_s=t_start)
            rest = inner_tr.poses[k:]
            if len(rest) >= 2 and _moves(rest):
                traj = traj.then(self.parametrize(rest, inner_tr.direction[k:]))
        info = dict(inner_plan.info)
        info.update({
            "retimed_by": me,
            "inner_duration_s": inner_tr.duration_s,
            "duration_s": traj.duration_s,
            "parametrization_time_s": time.perf_counter() - t0,
        })
        return self.wrap_plan(inner_plan, traj, info=info)

    def carry_commitment(self, inner_plan: Plan, new_trajectory: Trajectory) -> Commitment | None:
        """The committed end pose is the end of the first re-timed piece: that sample is the new commitment."""
        return commitment_at_end_pose(inner_plan, new_trajectory, source=repr(self))

    def parametrize(self, poses, directions=None, *, t0_s: float = 0.0) -> Trajectory:
        """Time a geometric path: (N, 3) poses ``[x_m, y_m, yaw_rad]``, (N,) directions (+1/-1; None: inferred).

        Returns a jerk-limited :class:`Trajectory` sampled every
        ``sample_dt_s`` (plus each piece's end), at rest at the start, the end
        and every cusp, passing through the first and last pose exactly.
        """
        traj, _ = self.parametrize_profile(poses, directions, t0_s=t0_s)
        return traj

    def parametrize_profile(self, poses, directions=None, *, t0_s: float = 0.0) -> tuple[Trajectory, np.ndarray]:
        """Like :meth:`parametrize`, also returning the (N,) cumulative arc length travelled at each sample.

        The arc length is the parameter ruckig controls (monotone, metres;
        rotation pieces add 0), useful to check limits by finite differences.
        """
        cfg = self.config
        P = np.array(poses, dtype=float)
        if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 2 or not np.all(np.isfinite(P)):
            raise InvalidInputError(f"parametrize needs finite (N >= 2, 3) poses, got shape {P.shape}")
        D = motion_directions(P) if directions is None else np.asarray(directions).reshape(-1).astype(int)
        if D.shape != (P.shape[0],) or not np.all((D == 1) | (D == -1)):
            raise InvalidInputError(f"directions must be (N,) entries +1/-1, got shape {np.asarray(directions).shape}")
        # drop exact duplicates (no motion, no rotation)
        ds_all = np.hypot(*np.diff(P[:, :2], axis=0).T)
        dyaw_all = np.abs(wrap_angle(np.diff(P[:, 2])))
        keep = np.concatenate([[True], (ds_all > 1e-9) | (dyaw_all > 1e-9)])
        if not keep[-1]:
            keep[np.nonzero(keep)[0][-1]] = False
            keep[-1] = True
        P, D = P[keep], D[keep]
        if P.shape[0] < 2:
            raise InvalidInputError("parametrize: the path has no motion (all poses equal)")
        ds = np.hypot(*np.diff(P[:, :2], axis=0).T)
        s_cum = np.concatenate([[0.0], np.cumsum(ds)])
        yaw_u = P[0, 2] + np.concatenate([[0.0], np.cumsum(wrap_angle(np.diff(P[:, 2])))])

        t_parts, s_parts, pose_parts, dir_parts = [], [], [], []
        t_off, s_off = 0.0, 0.0
        for piece in self._pieces(ds, D):
            if piece.kind == "rotate":
                yaw0, yaw1 = yaw_u[piece.i0], yaw_u[piece.i1]
                tt, qq = self._rotate_profile(abs(yaw1 - yaw0))
                sgn = 1.0 if yaw1 >= yaw0 else -1.0
                yaw = yaw0 + sgn * qq
                pos = np.column_stack([np.full(tt.size, P[piece.i0, 0]), np.full(tt.size, P[piece.i0, 1]), yaw])
                s_loc = np.zeros(tt.size)
                d_loc = np.full(tt.size, D[piece.i0])
            else:
                s0, s1 = s_cum[piece.i0], s_cum[piece.i1]
                seg_ds = ds[piece.i0 : piece.i1]
                caps = self._caps(P, piece, seg_ds)
                tt, ss = self._move_profile(seg_ds, caps, piece.direction)
                sl = slice(piece.i0, piece.i1 + 1)
                s_abs = np.clip(s0 + ss, s0, s1)
                pos = np.column_stack([
                    np.interp(s_abs, s_cum[sl], P[sl, 0]),
                    np.interp(s_abs, s_cum[sl], P[sl, 1]),
                    np.interp(s_abs, s_cum[sl], yaw_u[sl]),
                ])
                pos[0] = (P[piece.i0, 0], P[piece.i0, 1], yaw_u[piece.i0])
                pos[-1] = (P[piece.i1, 0], P[piece.i1, 1], yaw_u[piece.i1])
                s_loc = ss
                d_loc = np.full(tt.size, piece.direction)
            first = 0 if not t_parts else 1  # the joint sample belongs to the previous piece's end
            if first:
                dir_parts[-1][-1] = d_loc[0]  # the joint's direction is that of the motion leaving it
            t_parts.append(t_off + tt[first:])
            s_parts.append(s_off + s_loc[first:])
            pose_parts.append(pos[first:])
            dir_parts.append(d_loc[first:].copy())
            t_off += float(tt[-1])
            s_off += float(s_loc[-1])
        t = t0_s + np.concatenate(t_parts)
        s = np.concatenate(s_parts)
        poses_out = np.vstack(pose_parts)
        poses_out[:, 2] = wrap_angle(poses_out[:, 2])
        d_out = np.concatenate(dir_parts)
        d_out[-1] = d_out[-2] if d_out.size > 1 else d_out[-1]
        return Trajectory(t, poses_out, d_out), s

    # ------------------------------------------------------------ internals
    def _pieces(self, ds: np.ndarray, D: np.ndarray) -> list[_Piece]:
        """Split at cusps and at in-place rotations (steps with ds ~ 0)."""
        n = ds.size
        kinds = ds > 1e-9  # True: move, False: rotate in place
        d = np.asarray(D[:n])
        change = (kinds[1:] != kinds[:-1]) | (kinds[1:] & (d[1:] != d[:-1]))
        cuts = np.concatenate([[0], np.nonzero(change)[0] + 1, [n]])
        return [
            _Piece("move" if kinds[i0] else "rotate", int(i0), int(i1), int(d[i0]))
            for i0, i1 in zip(cuts[:-1], cuts[1:])
        ]

    def _caps(self, P: np.ndarray, piece: _Piece, seg_ds: np.ndarray) -> np.ndarray:
        """(k,) speed cap per path step of a moving piece."""
        cfg = self.config
        v_max = cfg.v_max_forward_mps if piece.direction > 0 else cfg.v_max_backward_mps
        caps = np.full(seg_ds.size, v_max)
        if cfg.lateral_accel_max_mps2 is None and cfg.yaw_rate_max_radps is None and cfg.yaw_accel_max_radps2 is None:
            return caps
        signed = wrap_angle(np.diff(P[piece.i0 : piece.i1 + 1, 2])) / np.maximum(seg_ds, 1e-12)  # signed curvature
        kappa = np.abs(signed)
        with np.errstate(divide="ignore"):
            if cfg.lateral_accel_max_mps2 is not None:
                caps = np.minimum(caps, np.sqrt(cfg.lateral_accel_max_mps2 / np.maximum(kappa, 1e-12)))
            if cfg.yaw_rate_max_radps is not None:
                caps = np.minimum(caps, cfg.yaw_rate_max_radps / np.maximum(kappa, 1e-12))
            if cfg.yaw_accel_max_radps2 is not None and signed.size >= 2:
                a = cfg.yaw_accel_max_radps2
                dk = np.maximum(np.abs(np.diff(signed)), 1e-12)  # between path steps i and i + 1
                ds = 0.5 * (seg_ds[:-1] + seg_ds[1:])
                c = np.minimum(a * cfg.sample_dt_s / dk, np.sqrt(a * ds / dk))
                caps[:-1] = np.minimum(caps[:-1], c)
                caps[1:] = np.minimum(caps[1:], c)
        return caps

    def _calc(self, dist: float, v0: float, v1: float, v_lim: float, a_max: float, j_max: float):
        """One ruckig problem from (0, v0, 0) to (dist, v1, 0); returns the ruckig Trajectory copy."""
        rk = self._rk
        inp = self._inp
        inp.current_position = [0.0]
        inp.current_velocity = [float(v0)]
        inp.current_acceleration = [0.0]
        inp.target_position = [float(dist)]
        inp.target_velocity = [float(v1)]
        inp.target_acceleration = [0.0]
        inp.max_velocity = [float(v_lim)]
        inp.min_velocity = [0.0]
        inp.max_acceleration = [float(a_max)]
        inp.max_jerk = [float(j_max)]
        traj = rk.Trajectory(1)
        try:
            res = self._otg.calculate(inp, traj)
        except rk.RuckigError as e:
            raise SolverFailedError(
                f"ruckig failed for a piece of {dist:.4f} m from {v0:.3f} to {v1:.3f} m/s (limit {v_lim:.3f}): "
                f"{str(e).strip().splitlines()[0]}",
                generator=repr(self),
            ) from None
        if res not in (rk.Result.Working, rk.Result.Finished):
            raise SolverFailedError(
                f"ruckig returned {res} for a piece of {dist:.4f} m; check the limits in RuckigConfig",
                generator=repr(self),
            )
        return traj

    def _eval(self, traj, t: np.ndarray) -> np.ndarray:
        """Positions of a 1-DOF ruckig trajectory at times ``t`` (vectorised over the 7-phase profile)."""
        pr = traj.profiles[0][0]
        if pr.brake.duration > 0 or pr.accel.duration > 0:  # pragma: no cover - not used from rest states
            return np.array([traj.at_time(float(x))[0][0] for x in t])
        T = np.array(pr.t)
        ends = np.cumsum(T)
        starts = ends - T
        j, a, v, p = np.array(pr.j), np.array(pr.a), np.array(pr.v), np.array(pr.p)
        k = np.clip(np.searchsorted(ends, t, side="right"), 0, 6)
        dt = np.clip(t - starts[k], 0.0, None)
        out = p[k] + v[k] * dt + a[k] * dt**2 / 2 + j[k] * dt**3 / 6
        return np.where(t >= ends[-1], pr.pf, out)

    def _times(self, duration: float) -> np.ndarray:
        dt = self.config.sample_dt_s
        n = int(math.floor(duration / dt - 1e-9))
        tt = np.arange(n + 1) * dt
        if duration - tt[-1] < 0.2 * dt and tt.size > 1:
            tt = tt[:-1]  # keep samples well separated from the end
        return np.concatenate([tt, [duration]])

    def _move_profile(self, seg_ds: np.ndarray, caps: np.ndarray, direction: int) -> tuple[np.ndarray, np.ndarray]:
        """(t, s) samples of a rest-to-rest motion along a cusp-free piece with per-step speed caps."""
        cfg = self.config
        a, j = cfg.a_max_mps2, cfg.j_max_mps3
        total = float(np.sum(seg_ds))
        v_lim = cfg.v_max_forward_mps if direction > 0 else cfg.v_max_backward_mps
        if np.all(caps >= v_lim) or cfg.curvature_mode == "global":
            return self._single(total, float(min(v_lim, caps.min())), a, j)
        try:
            return self._laddered(seg_ds, caps, v_lim, a, j)
        except SolverFailedError:
            return self._single(total, float(caps.min()), a, j)

    def _single(self, total: float, v_lim: float, a: float, j: float):
        traj = self._calc(total, 0.0, 0.0, v_lim, a, j)
        tt = self._times(traj.duration)
        ss = self._eval(traj, tt)
        ss[-1] = total
        return tt, np.maximum.accumulate(ss)

    def _laddered(self, seg_ds, caps, v_lim, a, j):
        cfg = self.config
        r = cfg.cap_ratio
        # level q: cap rounded down to v_lim * r^q
        q = np.ceil(np.log(np.maximum(caps, 1e-9) / v_lim) / math.log(r) - 1e-9).clip(0, 60).astype(int)
        # runs of equal level
        bounds = [0] + [i for i in range(1, q.size) if q[i] != q[i - 1]] + [q.size]
        runs = [[bounds[i], bounds[i + 1], int(q[bounds[i]:bounds[i + 1]].max())] for i in range(len(bounds) - 1)]
        # merge short runs into the slower neighbour (conservative)
        lengths = lambda rr: float(np.sum(seg_ds[rr[0]:rr[1]]))  # noqa: E731
        changed = True
        while changed and len(runs) > 1:
            changed = False
            for i, rr in enumerate(runs):
                if lengths(rr) < cfg.min_piece_m:
                    nb = i - 1 if i == len(runs) - 1 else (i + 1 if i == 0 else (i - 1 if runs[i - 1][2] >= runs[i + 1][2] else i + 1))
                    lo, hi = min(i, nb), max(i, nb)
                    runs[lo] = [runs[lo][0], runs[hi][1], max(runs[lo][2], runs[hi][2])]
                    del runs[hi]
                    changed = True
                    break
        L = np.array([lengths(rr) for rr in runs])
        vcap = np.array([v_lim * r ** rr[2] for rr in runs])
        nb = len(runs)
        vb = np.zeros(nb + 1)
        for i in range(1, nb):
            vb[i] = min(vcap[i - 1], vcap[i])
        for i in range(nb):  # forward: reachable from the previous boundary
            vb[i + 1] = min(vb[i + 1], _reachable(vb[i], L[i], vcap[i], a, j))
        for i in range(nb - 1, -1, -1):  # backward
            vb[i] = min(vb[i], _reachable(vb[i + 1], L[i], vcap[i], a, j))
        t_parts, s_parts = [], []
        t_off = s_off = 0.0
        for i in range(nb):
            traj = self._calc(L[i], vb[i], vb[i + 1], vcap[i], a, j)
            tt = self._times(traj.duration)
            ss = self._eval(traj, tt)
            ss[-1] = L[i]
            first = 0 if i == 0 else 1
            t_parts.append(t_off + tt[first:])
            s_parts.append(s_off + ss[first:])
            t_off += traj.duration
            s_off += L[i]
        return np.concatenate(t_parts), np.maximum.accumulate(np.concatenate(s_parts))

    def _rotate_profile(self, angle: float) -> tuple[np.ndarray, np.ndarray]:
        cfg = self.config
        traj = self._calc(angle, 0.0, 0.0, cfg.rotate_yaw_rate_radps, cfg.rotate_yaw_accel_radps2, cfg.rotate_yaw_jerk_radps3)
        tt = self._times(traj.duration)
        qq = self._eval(traj, tt)
        qq[-1] = angle
        return tt, qq


def _moves(poses: np.ndarray) -> bool:
    """True if a path has any translation or rotation (parametrize refuses one that does not)."""
    return bool(np.any(np.hypot(*np.diff(poses[:, :2], axis=0).T) > 1e-9)
                or np.any(np.abs(wrap_angle(np.diff(poses[:, 2]))) > 1e-9))


def _dist_to_change(v0: float, v1: float, a: float, j: float) -> float:
    """Distance a jerk-limited profile (a = 0 at both ends) needs to go from speed v0 to v1."""
    dv = abs(v1 - v0)
    if dv <= 0:
        return 0.0
    T = dv / a + a / j if dv >= a * a / j else 2.0 * math.sqrt(dv / j)
    return 0.5 * (v0 + v1) * T


def _reachable(v0: float, length: float, v_cap: float, a: float, j: float) -> float:
    """Largest speed <= v_cap reachable from v0 within ``length`` metres (also used backward, by symmetry)."""
    if _dist_to_change(v0, v_cap, a, j) <= length:
        return v_cap
    lo, hi = v0, v_cap
    if hi <= lo:
        return hi
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if _dist_to_change(v0, mid, a, j) <= length:
            lo = mid
        else:
            hi = mid
    return lo * (1 - 1e-9)
