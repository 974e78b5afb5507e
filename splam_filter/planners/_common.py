"""Helpers shared by every planner (Bernstein, ruckig, OMPL, TEB).

Nothing here plans; these are the small geometric pieces every planner needs:

* :func:`check_pose_valid` - reject a start or goal that is not finite, outside
  the map or in collision, with :class:`StartInvalidError` / :class:`GoalInvalidError`.
* :func:`nearest_free_goal` - the free position nearest to a goal within its tolerance (Nav2's planner
  ``tolerance``), for a goal whose own cell is occupied.
* :class:`DistanceField` - metres from a point to the nearest occupied cell
  (signed: negative inside obstacles), bilinear and vectorised, built with
  ``cv2.distanceTransform``.  Its ``xs_m``/``ys_m``/``values_m`` arrays feed a
  casadi ``interpolant`` directly (see :meth:`DistanceField.casadi_data`).
* :func:`smoothstep_fractions` / :func:`spin_in_place` - a rest-to-rest smoothstep move within a rate and an
  acceleration limit, and the turn on the spot built from it (Nav2's ``Spin`` behaviour).
* Path helpers for (N, 3) pose arrays ``[x_m, y_m, yaw_rad]`` and (N,) int
  directions (+1 forward, -1 backward; entry i is the direction of the motion
  from sample i to i+1, the last entry repeats the previous one - the
  convention of :class:`~splam_filter.core.types.Trajectory`):
  :func:`yaw_from_tangent`, :func:`motion_directions`, :func:`cusp_segments`,
  :func:`resample_by_arc_length`, :func:`timed_by_constant_speed`.

Conventions: unknown cells count as free (the paper's navigation explores
with unknown = free); everything outside the grid counts as occupied.
``grid=None`` means free space everywhere.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from splam_filter.core.errors import (
    GoalInvalidError,
    InvalidInputError,
    StartInvalidError,
)
from splam_filter.core.types import Goal, OccupancyGrid, Trajectory, wrap_angle

__all__ = [
    "smoothstep_fractions",
    "spin_in_place",
    "obstacle_mask",
    "check_pose_valid",
    "nearest_free_goal",
    "DistanceField",
    "yaw_from_tangent",
    "motion_directions",
    "cusp_segments",
    "resample_by_arc_length",
    "timed_by_constant_speed",
]


# ------------------------------------------------------------------ validity
def obstacle_mask(grid: OccupancyGrid) -> np.ndarray:
    """(H, W) bool: cells a planner must avoid (occupied and not unknown)."""
    occ = np.asarray(grid.occupied, dtype=bool)
    if grid.unknown is not None:
        occ = occ & ~np.asarray(grid.unknown, dtype=bool)
    return occ


def check_pose_valid(
    grid: OccupancyGrid | None,
    xy,
    radius_m: float,
    what: str = "start",
    *,
    generator: str = "",
) -> None:
    """Raise if the disc of ``radius_m`` around ``xy`` (world metres) is not free.

    ``what`` is ``"start"`` (raises :class:`StartInvalidError`) or ``"goal"``
    (raises :class:`GoalInvalidError`).  Checked, in order: finite
    coordinates, centre inside the grid, no obstacle cell within ``radius_m``
    of the centre (a cell counts when its centre is within
    ``radius_m + resolution/2``, i.e. conservative by up to half a cell).
    ``grid=None`` checks finiteness only.  ``generator`` prefixes the message
    (the planner's repr).  Returns None when valid.
    """
    if what not in ("start", "goal"):
        raise InvalidInputError(f"check_pose_valid: what must be 'start' or 'goal', got {what!r}")
    err = StartInvalidError if what == "start" else GoalInvalidError
    p = np.asarray(xy, dtype=float).reshape(-1)
    if p.size < 2 or not np.all(np.isfinite(p[:2])):
        raise err(f"{what} {p.tolist()} is not a finite (x, y) position; pass finite metres", generator=generator)
    if not math.isfinite(radius_m) or radius_m < 0:
        raise InvalidInputError(f"check_pose_valid: radius_m must be finite and >= 0, got {radius_m}")
    if grid is None:
        return
    x, y = float(p[0]), float(p[1])
    x0, x1, y0, y1 = grid.extent_xy
    if not (x0 <= x < x1 and y0 <= y < y1):
        raise err(
            f"{what} ({x:.3f}, {y:.3f}) is outside the map x in [{x0:.2f}, {x1:.2f}), y in [{y0:.2f}, {y1:.2f}); "
            f"choose a {what} inside the map",
            generator=generator,
        )
    res = grid.resolution_m
    occ = obstacle_mask(grid)
    h, w = occ.shape
    reach = radius_m + 0.5 * res
    c0 = max(0, int(math.floor((x - reach - grid.origin_xy[0]) / res)))
    c1 = min(w - 1, int(math.floor((x + reach - grid.origin_xy[0]) / res)))
    r0 = max(0, int(math.floor((y - reach - grid.origin_xy[1]) / res)))
    r1 = min(h - 1, int(math.floor((y + reach - grid.origin_xy[1]) / res)))
    sub = occ[r0 : r1 + 1, c0 : c1 + 1]
    if sub.any():
        rr, cc = np.nonzero(sub)
        cx = grid.origin_xy[0] + (cc + c0 + 0.5) * res
        cy = grid.origin_xy[1] + (rr + r0 + 0.5) * res
        d = np.hypot(cx - x, cy - y)
        # the cell containing the point itself always counts
        own = (rr + r0 == int(math.floor((y - grid.origin_xy[1]) / res))) & (
            cc + c0 == int(math.floor((x - grid.origin_xy[0]) / res))
        )
        hit = (d <= reach) | own
        if hit.any():
            k = int(np.argmin(np.where(hit, d, np.inf)))
            raise err(
                f"{what} ({x:.3f}, {y:.3f}) is in collision: occupied cell at ({cx[k]:.2f}, {cy[k]:.2f}) is "
                f"{d[k]:.3f} m away, robot radius {radius_m:.3f} m; move the {what} into free space",
                generator=generator,
            )


def nearest_free_goal(grid: OccupancyGrid, xy, radius_m: float, search_radius_m: float) -> tuple[float, float] | None:
    """The cell centre nearest to ``xy`` within ``search_radius_m`` where a disc of ``radius_m`` is free
    (:func:`check_pose_valid` accepts it), or None when there is none.  ``xy`` itself when it is free.

    Ties (equal distance) go to the candidate farther from obstacles.  What Nav2 users expect of a goal that
    lands on an obstacle cell of a live costmap (``tolerance`` of NavFn / Smac): plan to the nearest free
    point within the goal tolerance instead of failing.
    """
    p = np.asarray(xy, dtype=float).reshape(-1)[:2]
    try:
        check_pose_valid(grid, p, radius_m, "goal")
        return float(p[0]), float(p[1])
    except GoalInvalidError:
        pass
    if not (math.isfinite(search_radius_m) and search_radius_m > 0) or not np.all(np.isfinite(p)):
        return None
    res = grid.resolution_m
    occ = obstacle_mask(grid)
    h, w = occ.shape
    x0, y0 = grid.origin_xy
    reach = radius_m + 0.5 * res
    span = search_radius_m + reach + res
    c0, c1 = max(0, int(math.floor((p[0] - span - x0) / res))), min(w - 1, int(math.floor((p[0] + span - x0) / res)))
    r0, r1 = max(0, int(math.floor((p[1] - span - y0) / res))), min(h - 1, int(math.floor((p[1] + span - y0) / res)))
    if c0 > c1 or r0 > r1:
        return None
    rows, cols = np.mgrid[r0 : r1 + 1, c0 : c1 + 1]
    cand = np.column_stack([x0 + (cols.ravel() + 0.5) * res, y0 + (rows.ravel() + 0.5) * res])
    d_goal = np.hypot(cand[:, 0] - p[0], cand[:, 1] - p[1])
    keep = d_goal <= search_radius_m
    cand, d_goal = cand[keep], d_goal[keep]
    orr, occ_c = np.nonzero(occ[r0 : r1 + 1, c0 : c1 + 1])
    if orr.size:
        obs = np.column_stack([x0 + (occ_c + c0 + 0.5) * res, y0 + (orr + r0 + 0.5) * res])
        clear = np.sqrt(((cand[:, None, :] - obs[None, :, :]) ** 2).sum(-1)).min(axis=1)
    else:
        clear = np.full(len(cand), np.inf)
    for k in np.lexsort((-clear, d_goal)):  # nearest first, then the clearest
        if clear[k] <= reach + 1e-9:
            continue
        try:  # the same rule as the planners' own check (edges of the grid, the point's own cell)
            check_pose_valid(grid, cand[k], radius_m, "goal")
        except GoalInvalidError:
            continue
        return float(cand[k, 0]), float(cand[k, 1])
    return None


def resolve_goal(grid: OccupancyGrid | None, goal: Goal, radius_m: float, min_remaining_tolerance_m: float,
                 policy: str, generator: str = "") -> tuple[Goal, dict | None]:
    """A goal whose robot disc is not free in ``grid`` moved to the nearest free cell centre within
    ``goal.tolerance_m - min_remaining_tolerance_m``, with the remaining tolerance (reaching it still reaches
    the original goal), and the record of what was done (None: unchanged).  ``policy`` ``"strict"`` (or no
    grid): the goal unchanged.  No free cell within the tolerance: :class:`GoalInvalidError` saying so.
    What Nav2 users expect of a planner's ``tolerance`` when a live scan marks cells next to the goal."""
    if policy not in ("nearest_free", "strict"):
        raise InvalidInputError(f"goal policy must be 'nearest_free' or 'strict', got {policy!r}")
    if policy == "strict" or grid is None:
        return goal, None
    try:
        check_pose_valid(grid, (goal.x, goal.y), radius_m, "goal")
        return goal, None
    except GoalInvalidError as e:
        why = str(e)
    search = goal.tolerance_m - min_remaining_tolerance_m
    xy = nearest_free_goal(grid, (goal.x, goal.y), radius_m, search) if search > 0 else None
    if xy is None:
        raise GoalInvalidError(f"{why}; and no free position within the goal tolerance ({goal.tolerance_m:.2f} m "
                               f"- {min_remaining_tolerance_m:.2f} m): clear the costmap or move the goal",
                               generator=generator)
    d = math.hypot(xy[0] - goal.x, xy[1] - goal.y)
    adjusted = Goal(xy[0], xy[1], goal.tolerance_m - d, goal.yaw)
    return adjusted, {"original": (goal.x, goal.y, goal.tolerance_m),
                      "adjusted": (adjusted.x, adjusted.y, adjusted.tolerance_m),
                      "distance_m": d, "policy": policy, "reason": why}


def _exact_edt_cells(mask: np.ndarray) -> np.ndarray:
    """(H, W) float64: the exact Euclidean distance, in cells, from each True cell to the nearest False one.

    ``cv2.distanceTransform`` with ``DIST_MASK_PRECISE`` is the exact transform (Felzenszwalb), computed in
    float32 -- and its last bits depend on the heap and the thread count (measured on OpenCV 5.1: 2-3 variants of
    the same map's transform, 1,400-10,400 cells apart by one ulp, whichever run the process made before; the
    Bernstein NLP's parameters inherited them (up to 7e-9 apart), and a navigation run's result depended on which
    runs its worker process had made before).  The exact squared distance between cell centres is an integer, and
    float32 misses it by at most 5e-4 on our maps, so rounding the square recovers it exactly: the square root of
    that integer is the same in every process.  Exact while float32 resolves the square to better than 0.5, i.e.
    for distances up to about 2,000 cells (100 m at 5 cm); beyond that the snap is still applied.
    """
    import cv2  # planners may import cv2; core may not

    d = cv2.distanceTransform(mask.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE).astype(np.float64)
    return np.sqrt(np.rint(np.square(d)))


# ------------------------------------------------------------ distance field
@dataclass(frozen=True, eq=False)
class DistanceField:
    """Signed distance (metres) to the nearest obstacle cell, sampled at cell centres.

    ``values_m[i, j]`` belongs to the point ``(xs_m[j], ys_m[i])``.  Positive in
    free cells: distance from the cell centre to the nearest obstacle cell
    centre minus half a cell (so roughly the distance to the obstacle's edge;
    it over-estimates by at most ``0.21 * resolution`` towards a diagonal
    corner - add that to a clearance margin if it matters).  Negative inside
    obstacles: minus (distance to the nearest free cell centre minus half a
    cell), so gradients push out of obstacles.  Unknown cells are free; with
    ``outside_is_occupied`` (the default) a ring of obstacle cells surrounds
    the grid, so the map boundary is an obstacle.

    A grid without any obstacle yields ``values_m`` filled with a large
    positive value (``1e3`` m).
    """

    xs_m: np.ndarray  # (W',) cell-centre x coordinates
    ys_m: np.ndarray  # (H',) cell-centre y coordinates
    values_m: np.ndarray  # (H', W')
    resolution_m: float

    FREE_SPACE_M = 1e3

    @classmethod
    def from_grid(cls, grid: OccupancyGrid, *, outside_is_occupied: bool = True) -> "DistanceField":
        occ = obstacle_mask(grid)
        res = float(grid.resolution_m)
        x0, y0 = grid.origin_xy
        if outside_is_occupied:
            occ = np.pad(occ, 1, mode="constant", constant_values=True)
            x0, y0 = x0 - res, y0 - res
        h, w = occ.shape
        xs = x0 + (np.arange(w) + 0.5) * res
        ys = y0 + (np.arange(h) + 0.5) * res
        if not occ.any():
            vals = np.full((h, w), cls.FREE_SPACE_M)
        else:
            d_out = _exact_edt_cells(~occ)
            if occ.all():
                d_in = np.full((h, w), float(max(h, w)))
            else:
                d_in = _exact_edt_cells(occ)
            vals = np.where(occ, -(d_in - 0.5), d_out - 0.5) * res
        for a in (xs, ys, vals):
            a.setflags(write=False)
        return cls(xs, ys, vals, res)

    def query(self, xy) -> np.ndarray:
        """Bilinear distance (metres) at (..., 2) world points; clamped to the field's edge outside it."""
        xy = np.asarray(xy, dtype=float)
        res = self.resolution_m
        fx = np.clip((xy[..., 0] - self.xs_m[0]) / res, 0.0, self.xs_m.size - 1.0)
        fy = np.clip((xy[..., 1] - self.ys_m[0]) / res, 0.0, self.ys_m.size - 1.0)
        j0 = np.minimum(np.floor(fx).astype(int), max(self.xs_m.size - 2, 0))
        i0 = np.minimum(np.floor(fy).astype(int), max(self.ys_m.size - 2, 0))
        j1 = np.minimum(j0 + 1, self.xs_m.size - 1)
        i1 = np.minimum(i0 + 1, self.ys_m.size - 1)
        ax = fx - j0
        ay = fy - i0
        v = self.values_m
        return (
            (1 - ax) * (1 - ay) * v[i0, j0]
            + ax * (1 - ay) * v[i0, j1]
            + (1 - ax) * ay * v[i1, j0]
            + ax * ay * v[i1, j1]
        )

    def casadi_data(self) -> tuple[list[np.ndarray], np.ndarray]:
        """``(grid, values)`` for ``casadi.interpolant(name, method, grid, values)``.

        casadi expects the first axis (x) to vary fastest, which is exactly the
        C-order ravel of ``values_m[iy, ix]``.
        """
        return [np.asarray(self.xs_m), np.asarray(self.ys_m)], np.asarray(self.values_m).ravel(order="C")


# -------------------------------------------------------------- path helpers
def _as_xy(poses_or_xy) -> np.ndarray:
    a = np.asarray(poses_or_xy, dtype=float)
    if a.ndim != 2 or a.shape[1] < 2:
        raise InvalidInputError(f"expected an (N, 2) or (N, 3) array of points, got shape {a.shape}")
    return a[:, :2]


def _as_directions(directions, n: int) -> np.ndarray:
    if np.isscalar(directions):
        d = np.full(n, int(directions))
    else:
        d = np.asarray(directions).reshape(-1).astype(int)
    if d.shape != (n,) or not np.all(np.isin(d, (-1, 1))):
        raise InvalidInputError(f"directions must be +1/-1, a scalar or shape ({n},), got {np.asarray(directions).shape}")
    return d


def yaw_from_tangent(xy, directions=1) -> np.ndarray:
    """(N,) yaw in radians from the path tangent; reversed (+pi) where driving backward.

    The tangent at sample i is the chord to sample i+1 (the last sample uses
    the chord from N-2); zero-length chords inherit the previous yaw.  A
    backward sample faces against its motion.
    """
    p = _as_xy(xy)
    n = p.shape[0]
    d = _as_directions(directions, n)
    if n < 2:
        raise InvalidInputError("yaw_from_tangent needs at least 2 points")
    chords = np.diff(p, axis=0)
    chords = np.vstack([chords, chords[-1:]])
    L = np.hypot(chords[:, 0], chords[:, 1])
    yaw = np.arctan2(chords[:, 1], chords[:, 0])
    # zero-length chords: carry the last valid yaw (forward, then backward fill)
    valid = L > 1e-12
    if not valid.any():
        return np.zeros(n)
    idx = np.where(valid, np.arange(n), 0)
    idx = np.maximum.accumulate(idx)
    first = int(np.argmax(valid))
    idx[:first] = first
    yaw = yaw[idx]
    d_used = d[idx]
    yaw = np.where(d_used < 0, yaw + np.pi, yaw)
    return wrap_angle(yaw)


def motion_directions(poses) -> np.ndarray:
    """(N,) int8 +1/-1: whether the motion from pose i to i+1 goes along (+1) or against (-1) its yaw.

    Zero-length steps inherit the previous direction (forward at the start).
    The last entry repeats the previous one.
    """
    P = np.asarray(poses, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 2:
        raise InvalidInputError(f"motion_directions needs (N >= 2, 3) poses, got shape {P.shape}")
    dxy = np.diff(P[:, :2], axis=0)
    along = dxy[:, 0] * np.cos(P[:-1, 2]) + dxy[:, 1] * np.sin(P[:-1, 2])
    d = np.zeros(P.shape[0], dtype=np.int8)
    last = 1
    for i, a in enumerate(along):
        if abs(a) > 1e-12:
            last = 1 if a > 0 else -1
        d[i] = last
    d[-1] = d[-2]
    return d


def cusp_segments(directions) -> list[tuple[int, int, int]]:
    """Split a path at direction changes: list of ``(i0, i1, direction)``, samples i0..i1 inclusive.

    Consecutive segments share their cusp sample (``i1`` of one is ``i0`` of the next).
    """
    d = np.asarray(directions).reshape(-1).astype(int)
    n = d.size
    if n < 2:
        raise InvalidInputError("cusp_segments needs at least 2 samples")
    out = []
    i0 = 0
    for i in range(1, n - 1):
        if d[i] != d[i - 1]:
            out.append((i0, i, int(d[i0])))
            i0 = i
    out.append((i0, n - 1, int(d[i0])))
    return out


def _interp_poses(P: np.ndarray, s: np.ndarray, s_new: np.ndarray) -> np.ndarray:
    yaw = np.unwrap(P[:, 2])
    return np.column_stack([np.interp(s_new, s, P[:, 0]), np.interp(s_new, s, P[:, 1]), wrap_angle(np.interp(s_new, s, yaw))])


def resample_by_arc_length(poses, directions, step_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Resample (N, 3) poses to (almost) equal arc-length spacing <= ``step_m``.

    Each same-direction segment (see :func:`cusp_segments`) is resampled on
    its own, so cusps and both end points are kept exactly.  Positions are
    linear in arc length; yaw is interpolated along the unwrapped angle.
    Zero-length segments (pure rotations) keep their end points.
    Returns ``(poses (M, 3), directions (M,) int8)``.
    """
    if not (math.isfinite(step_m) and step_m > 0):
        raise InvalidInputError(f"resample_by_arc_length: step_m must be > 0, got {step_m}")
    P = np.asarray(poses, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 2:
        raise InvalidInputError(f"resample_by_arc_length needs (N >= 2, 3) poses, got shape {P.shape}")
    d = _as_directions(directions, P.shape[0])
    out_p, out_d = [], []
    for i0, i1, di in cusp_segments(d):
        seg = P[i0 : i1 + 1]
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(seg[:, :2], axis=0).T))])
        if s[-1] < 1e-12:
            new = seg[[0, -1]]
        else:
            # drop repeated arc-length samples so interp is well defined
            keep = np.concatenate([[True], np.diff(s) > 1e-12])
            seg, s = seg[keep], s[keep]
            m = max(1, int(math.ceil(s[-1] / step_m - 1e-9)))
            new = _interp_poses(seg, s, np.linspace(0.0, s[-1], m + 1))
            new[0], new[-1] = seg[0], seg[-1]
        if out_p:
            new = new[1:]
        out_p.append(new)
        out_d.append(np.full(new.shape[0], di, dtype=np.int8))
    Pn = np.vstack(out_p)
    Dn = np.concatenate(out_d)
    Dn[-1] = Dn[-2] if Dn.size > 1 else Dn[-1]
    return Pn, Dn


def timed_by_constant_speed(
    poses,
    directions,
    speed_mps: float,
    *,
    yaw_rate_max_radps: float = 1.0,
    curvature_slowdown_m: float = 0.0,
    t0_s: float = 0.0,
) -> Trajectory:
    """Time a geometric path at constant speed into a :class:`Trajectory`.

    The time of each step is ``max(ds / v, |dyaw| / yaw_rate_max)`` where
    ``v = speed_mps / (1 + curvature_slowdown_m * |kappa|)`` and ``kappa`` is
    the step's discrete curvature ``|dyaw| / ds``: ``curvature_slowdown_m = 0``
    is plain constant speed; a value of ``r`` halves the speed on arcs of
    radius ``r``.  Zero-length, zero-rotation steps (duplicates) are dropped.
    This is a cheap, not jerk-limited timing; use
    :class:`~splam_filter.planners.ruckig_param.RuckigTimeParametrizer` for that.
    """
    for name, v in (("speed_mps", speed_mps), ("yaw_rate_max_radps", yaw_rate_max_radps)):
        if not (math.isfinite(v) and v > 0):
            raise InvalidInputError(f"timed_by_constant_speed: {name} must be > 0, got {v}")
    if not (math.isfinite(curvature_slowdown_m) and curvature_slowdown_m >= 0):
        raise InvalidInputError("timed_by_constant_speed: curvature_slowdown_m must be >= 0")
    P = np.asarray(poses, dtype=float)
    if P.ndim != 2 or P.shape[1] != 3 or P.shape[0] < 2:
        raise InvalidInputError(f"timed_by_constant_speed needs (N >= 2, 3) poses, got shape {P.shape}")
    d = _as_directions(directions, P.shape[0])
    ds = np.hypot(*np.diff(P[:, :2], axis=0).T)
    dyaw = np.abs(wrap_angle(np.diff(P[:, 2])))
    keep_step = (ds > 1e-9) | (dyaw > 1e-9)
    if not keep_step.any():
        raise InvalidInputError("timed_by_constant_speed: the path has no motion (all poses equal)")
    keep = np.concatenate([[True], keep_step])
    # a dropped duplicate at the very end: keep the last pose instead of its twin
    if not keep[-1]:
        last_kept = int(np.nonzero(keep)[0][-1])
        keep[last_kept] = False
        keep[-1] = True
    P, d = P[keep], d[keep]
    ds = np.hypot(*np.diff(P[:, :2], axis=0).T)
    dyaw = np.abs(wrap_angle(np.diff(P[:, 2])))
    kappa = np.where(ds > 1e-9, dyaw / np.maximum(ds, 1e-9), 0.0)
    v = speed_mps / (1.0 + curvature_slowdown_m * kappa)
    dt = np.maximum(ds / v, dyaw / yaw_rate_max_radps)
    dt = np.maximum(dt, 1e-6)
    t = t0_s + np.concatenate([[0.0], np.cumsum(dt)])
    d = d.copy()
    d[-1] = d[-2]
    return Trajectory(t, P, d)


def smoothstep_fractions(total: float, rate_max: float, accel_max: float, dt: float) -> tuple[np.ndarray, float]:
    """``(fractions, T)``: samples in [0, 1] of a rest-to-rest smoothstep move of ``total`` (a distance or an angle)
    taking ``T`` seconds, with peak rate 1.5 total / T <= ``rate_max`` and peak acceleration 6 total / T^2 <=
    ``accel_max``; samples at most ``dt`` apart."""
    T = max(1.5 * total / rate_max, math.sqrt(6.0 * total / accel_max), dt)
    n = max(2, int(math.ceil(T / dt)) + 1)
    u = np.linspace(0.0, 1.0, n)
    return u * u * (3.0 - 2.0 * u), T


def spin_in_place(x: float, y: float, yaw_from: float, yaw_to: float, *, rate_max: float, accel_max: float,
                  dt: float = 0.05, t0: float = 0.0) -> Trajectory:
    """Turn on the spot at (x, y) from ``yaw_from`` to ``yaw_to`` (the shorter way), rest to rest within the limits."""
    d = float(wrap_angle(yaw_to - yaw_from))
    if abs(d) < 1e-9:
        raise InvalidInputError("spin_in_place: the start already faces yaw_to; nothing to turn")
    f, T = smoothstep_fractions(abs(d), rate_max, accel_max, dt)
    yaw = (yaw_from + d * f + math.pi) % (2.0 * math.pi) - math.pi
    P = np.column_stack([np.full(len(f), x), np.full(len(f), y), yaw])
    return Trajectory(t0 + np.linspace(0.0, T, len(f)), P, np.ones(len(f), dtype=np.int8))
