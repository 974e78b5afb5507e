"""One base for every generator that wraps another: filters, re-timers, reshapers, a user's own.

A :class:`GeneratorWrapper` *is* a :class:`~splam_filter.core.protocols.TrajectoryGenerator`
around an ``inner`` one, so wrappers stack in any order
(``SlamSafetyFilter<Ruckig<Bernstein(...)>>``, ``Ruckig<SlamSafetyFilter<...>>``,
``NavStack<SlamSafetyFilter<...>, TEB(...)>``).  The base owns what every wrapper needs:

* the constructor rejects an ``inner`` that is not a TrajectoryGenerator (``TypeError``);
* :meth:`call_inner`: the checked call of the inner generator -- a
  :class:`~splam_filter.core.errors.PlanningError` passes unchanged, any other
  exception becomes :class:`~splam_filter.core.errors.InnerGeneratorError`
  (with the cause), a result that is not a :class:`Plan` with a
  :class:`Trajectory`, or a trajectory that does not start at the request's
  start (within ``start_tolerance_m`` / ``start_tolerance_rad``), is rejected;
  inner ``plan.trajectory`` events on the wrapper's hub arrive as ``plan.inner``;
* :attr:`inner`, :attr:`unwrapped` (through every wrapper layer) and a repr
  showing the stack; nothing is forwarded implicitly;
* the **commitment contract**.  An inner plan may commit the robot to a prefix
  of its trajectory (:class:`~splam_filter.core.types.Commitment`: a filter's
  recovery arc, which is exactly what the filter scored).  A wrapper that
  returns a *different* trajectory must say where that prefix is on its own
  output: the required hook :meth:`carry_commitment` returns the commitment
  on the new trajectory, or raises :class:`~splam_filter.core.errors.CommitmentError`.
  :meth:`wrap_plan` calls it (only when the inner plan has a commitment) and
  then checks what it returned: the committed end pose must be unchanged
  (1e-6 m, 1e-6 rad) and the prefix must run along the committed path
  (every sample within ``COMMIT_PATH_TOL_M`` of it), so a hook that moves the
  committed motion is caught, not executed.

A re-timer keeps the path and changes the times: it maps the committed end to
the matching sample of its output (:func:`commitment_at_end_pose`; re-time the
committed prefix as its own rest-to-rest piece so that sample exists, as
:class:`~splam_filter.planners.ruckig_param.RuckigTimeParametrizer` does).  A
reshaper that cannot guarantee the prefix must keep it verbatim and reshape
only after it (:class:`~splam_filter.planners.nav_stack.NavStack`), or raise.

Imports numpy only.
"""

from __future__ import annotations

import abc
import math
import time
from typing import Any

import numpy as np

from splam_filter.core.errors import CommitmentError, InnerGeneratorError, InvalidInputError, PlanningError
from splam_filter.core.events import EventHub, Kinds, emit
from splam_filter.core.protocols import TrajectoryGenerator
from splam_filter.core.types import Commitment, Plan, PlanningRequest, Trajectory, wrap_angle

#: how far a carried commitment's end pose may move (metres / radians)
COMMIT_END_TOL_M = 1e-6
COMMIT_END_TOL_RAD = 1e-6
#: how far a carried prefix may leave the committed path (metres; re-sampling a polyline stays on it)
COMMIT_PATH_TOL_M = 1e-6


class GeneratorWrapper(abc.ABC):
    """Base of every generator that wraps an ``inner`` :class:`TrajectoryGenerator`.

    Subclasses implement :meth:`plan` (use :meth:`call_inner` for every inner
    call and :meth:`wrap_plan` to build the returned plan) and the required
    hook :meth:`carry_commitment`.  ``hub``: optional :class:`EventHub`; the
    plan returned through :meth:`wrap_plan` is published as ``plan.trajectory``.
    ``wrapper_name``: the name in the repr (``Name<inner>``; the class name by default).
    """

    wrapper_name: str = ""
    #: a subclass that also works without an inner generator (e.g. a bare re-timer) sets this
    inner_optional: bool = False

    def __init__(self, inner: TrajectoryGenerator | None, *, hub: EventHub | None = None,
                 start_tolerance_m: float = 0.01, start_tolerance_rad: float = math.radians(1.0)) -> None:
        cls = type(self).__name__
        if inner is None and not self.inner_optional:
            raise TypeError(f"{cls} wraps a TrajectoryGenerator (an object with plan(request) -> Plan), got None")
        if inner is not None and (not isinstance(inner, TrajectoryGenerator) or isinstance(inner, type)):
            hint = (" (wrap a plain function with splam_filter.core.filter.FunctionGenerator)"
                    if callable(inner) and not isinstance(inner, type) else
                    " (pass an instance, not the class)" if isinstance(inner, type) else "")
            raise TypeError(f"{cls} wraps a TrajectoryGenerator (an object with plan(request) -> Plan), "
                            f"got {type(inner).__name__}{hint}")
        if hub is not None and not isinstance(hub, EventHub):
            raise TypeError(f"{cls}: hub must be an EventHub or None, got {type(hub).__name__}")
        for name, v in (("start_tolerance_m", start_tolerance_m), ("start_tolerance_rad", start_tolerance_rad)):
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise TypeError(f"{cls}: {name} must be a finite number >= 0, got {v!r}")
        self._inner = inner
        self.hub = hub
        self._start_tol_m = float(start_tolerance_m)
        self._start_tol_rad = float(start_tolerance_rad)

    # ------------------------------------------------------------ the stack
    @property
    def inner(self) -> TrajectoryGenerator | None:
        """The wrapped generator (explicit; no attribute forwarding)."""
        return self._inner

    @property
    def unwrapped(self) -> Any:
        """The innermost generator below every wrapper layer (filters, re-timers, NavStack, a user's)."""
        g: Any = self._inner
        while isinstance(g, GeneratorWrapper) and g.inner is not None:
            g = g.inner
        return g

    def layers(self) -> tuple[Any, ...]:
        """This wrapper and every layer below it, outermost first (the innermost generator last)."""
        out: list[Any] = [self]
        g: Any = self._inner
        while g is not None:
            out.append(g)
            g = g.inner if isinstance(g, GeneratorWrapper) else None
        return tuple(out)

    def _repr_args(self) -> str:
        """Extra text after the inner generator in the repr (``Name<inner, extra>``); none by default."""
        return ""

    def __repr__(self) -> str:
        name = self.wrapper_name or type(self).__name__
        if self._inner is None:
            return name
        extra = self._repr_args()
        return f"{name}<{self._inner!r}{', ' + extra if extra else ''}>"

    # ------------------------------------------------------------ the calls
    @abc.abstractmethod
    def plan(self, request: PlanningRequest) -> Plan:
        """Plan (call the inner generator through :meth:`call_inner`; return :meth:`wrap_plan`'s result)."""

    @abc.abstractmethod
    def carry_commitment(self, inner_plan: Plan, new_trajectory: Trajectory) -> Commitment | None:
        """Required: the inner plan's commitment expressed on ``new_trajectory``, or raise.

        Called by :meth:`wrap_plan` only when ``inner_plan.commit`` is not None.
        Return a :class:`Commitment` whose prefix of ``new_trajectory`` is the
        committed motion (same end pose, same path; the times may differ), or
        raise :class:`~splam_filter.core.errors.CommitmentError` when the
        wrapper cannot keep it.  Never return None to drop a commitment: a
        plan without one lets the caller execute motion nobody scored.
        """

    def call_inner(self, request: PlanningRequest, *, inner: TrajectoryGenerator | None = None,
                   clock: list[float] | None = None) -> Plan:
        """Call the inner generator (or ``inner``), checked; see the module docstring.

        ``clock``: a one-element list the call's wall time is added to (the caller's own timing).
        """
        g = self._inner if inner is None else inner
        if g is None:
            raise InnerGeneratorError(f"{type(self).__name__} has no inner generator to plan with", generator=repr(self))
        t0 = time.perf_counter()
        try:
            if self.hub is not None:
                with self.hub.inner_planning():
                    out = g.plan(request)
            else:
                out = g.plan(request)
        except PlanningError:
            raise
        except Exception as e:  # noqa: BLE001 - any other failure of the inner generator is wrapped, with its cause
            raise InnerGeneratorError(f"inner generator {g!r} raised {type(e).__name__}: {e}", generator=repr(self)) from e
        finally:
            if clock is not None:
                clock[0] += time.perf_counter() - t0
        if not isinstance(out, Plan):
            raise InnerGeneratorError(f"inner generator {g!r} returned {type(out).__name__}, not a Plan; "
                                      "generators must return a Plan or raise a PlanningError", generator=repr(self))
        tr = out.trajectory
        if not isinstance(tr, Trajectory):
            raise InnerGeneratorError(f"inner generator {g!r} returned a Plan whose trajectory is a "
                                      f"{type(tr).__name__}, not a Trajectory", generator=repr(self))
        x0, y0, yaw0 = tr.poses[0].tolist()
        s = request.start
        gap = math.hypot(x0 - s.x, y0 - s.y)
        dyaw = abs((yaw0 - s.yaw + math.pi) % (2.0 * math.pi) - math.pi)
        if gap > self._start_tol_m or dyaw > self._start_tol_rad:
            raise InnerGeneratorError(
                f"inner generator {g!r} returned a trajectory starting {gap:.3f} m / {math.degrees(dyaw):.2f} deg "
                f"from the request's start (tolerance {self._start_tol_m} m / {math.degrees(self._start_tol_rad):.2f} "
                "deg); it must start at request.start", generator=repr(self))
        return out

    def wrap_plan(self, inner_plan: Plan, trajectory: Trajectory, *, info: dict[str, Any] | None = None,
                  interventions: tuple | None = None, publish: bool = True, generator: str | None = None) -> Plan:
        """The wrapper's plan over ``trajectory``: the inner plan's commitment carried (and checked),
        its interventions kept (or ``interventions``), ``info`` (default: a copy of the inner plan's),
        published as ``plan.trajectory`` on the hub when ``publish``.  ``generator``: ``repr(self)``
        if not given (pass it when already computed)."""
        me = repr(self) if generator is None else generator
        commit = None
        if inner_plan.commit is not None:
            if trajectory is inner_plan.trajectory:
                commit = inner_plan.commit  # the very same trajectory: nothing to carry
            else:
                commit = self.carry_commitment(inner_plan, trajectory)
                if commit is None:
                    raise CommitmentError(
                        f"carry_commitment returned None for the commitment of {inner_plan.commit.source} "
                        f"({inner_plan.commit.reason or 'a committed prefix'}); a wrapper must carry it onto its "
                        "trajectory or raise CommitmentError", generator=me)
                check_carried(inner_plan, trajectory, commit, generator=me)
        out = Plan(trajectory, me, tuple(inner_plan.interventions) if interventions is None else tuple(interventions),
                   commit, dict(inner_plan.info) if info is None else info)
        if publish:
            emit(self.hub, Kinds.PLAN, float(trajectory.t_s[0]), generator=me, trajectory=trajectory)
        return out


# ------------------------------------------------------------------ helpers
def committed_prefix(plan: Plan) -> Trajectory:
    """The committed prefix of ``plan`` (it must have a commitment)."""
    if plan.commit is None:
        raise InvalidInputError("committed_prefix: the plan has no commitment")
    return plan.trajectory.slice(0, plan.commit.end_index)


def _path_distance(points_xy: np.ndarray, path_xy: np.ndarray) -> np.ndarray:
    """(P,) distance of each point to the polyline ``path_xy`` (S, 2)."""
    if len(path_xy) == 1:
        return np.hypot(points_xy[:, 0] - path_xy[0, 0], points_xy[:, 1] - path_xy[0, 1])
    a = path_xy[:-1][None, :, :]
    b = path_xy[1:][None, :, :] - a
    L2 = (b * b).sum(-1)
    e = points_xy[:, None, :] - a
    t = np.clip((e * b).sum(-1) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
    d = e - t[..., None] * b
    return np.sqrt((d * d).sum(-1).min(axis=1))


def same_motion(a: Trajectory, b: Trajectory, *, end_tol_m: float = COMMIT_END_TOL_M,
                end_tol_rad: float = COMMIT_END_TOL_RAD, path_tol_m: float = COMMIT_PATH_TOL_M) -> str:
    """"" when ``b`` is the motion ``a`` (same start and end pose within the end tolerances, every sample of
    ``b`` on ``a``'s path within ``path_tol_m`` and the same driving directions along it), else what differs."""
    for what, i in (("start", 0), ("end", -1)):
        pa, pb = a.poses[i], b.poses[i]
        gap = float(math.hypot(pa[0] - pb[0], pa[1] - pb[1]))
        dyaw = abs(float(wrap_angle(pa[2] - pb[2])))
        if gap > end_tol_m or dyaw > end_tol_rad:
            return f"{what} pose differs by {gap:.3g} m / {dyaw:.3g} rad"
    d = _path_distance(b.poses[:, :2], a.poses[:, :2])
    if d.size and float(d.max()) > path_tol_m:
        return f"leaves the committed path by up to {float(d.max()):.3g} m"
    # moving samples must drive in a direction the committed motion uses
    if a.length_m > 0 and not set(np.unique(b.direction[:-1]).tolist()) <= set(np.unique(a.direction[:-1]).tolist()):
        return "drives in a direction the committed motion does not"
    return ""


def check_carried(inner_plan: Plan, trajectory: Trajectory, commit: Commitment, *, generator: str = "") -> None:
    """Raise :class:`CommitmentError` unless ``commit`` on ``trajectory`` is the inner plan's committed motion."""
    if not isinstance(commit, Commitment):
        raise CommitmentError(f"carry_commitment returned {type(commit).__name__}, not a Commitment", generator=generator)
    try:
        commit.check(trajectory)
    except InvalidInputError as e:
        raise CommitmentError(str(e), generator=generator) from None
    why = same_motion(committed_prefix(inner_plan), trajectory.slice(0, commit.end_index))
    if why:
        c = inner_plan.commit
        raise CommitmentError(f"the carried commitment is not the motion {c.source} committed to ({c.reason}): "
                              f"the new prefix {why}; keep the committed prefix (re-time it, or keep it verbatim "
                              "and reshape only after it) or raise", generator=generator)


def commitment_at_end_pose(inner_plan: Plan, new_trajectory: Trajectory, *, source: str = "",
                           tol_m: float = COMMIT_END_TOL_M, tol_rad: float = COMMIT_END_TOL_RAD) -> Commitment:
    """For re-timers: the sample of ``new_trajectory`` where the committed end pose is, as a commitment.

    Among the samples that match the committed end pose (within ``tol_m`` /
    ``tol_rad``), the one whose arc length is closest to the committed
    length.  Raises :class:`CommitmentError` if no sample matches (re-time the
    committed prefix as its own piece so its end is a sample).
    """
    c = inner_plan.commit
    if c is None:
        raise InvalidInputError("commitment_at_end_pose: the inner plan has no commitment")
    end = inner_plan.trajectory.poses[c.end_index]
    P = new_trajectory.poses
    gap = np.hypot(P[1:, 0] - end[0], P[1:, 1] - end[1])
    dyaw = np.abs(wrap_angle(P[1:, 2] - end[2]))
    hits = np.flatnonzero((gap <= tol_m) & (dyaw <= tol_rad)) + 1
    if hits.size == 0:
        raise CommitmentError(
            f"no sample of the new trajectory is at the committed end pose ({end[0]:.4f}, {end[1]:.4f}, "
            f"{end[2]:.4f}) of {c.source} (closest {float(gap.min()):.3g} m); re-time the committed prefix as its "
            "own piece", generator=source)
    s = new_trajectory.arc_length_m()
    k = int(hits[np.argmin(np.abs(s[hits] - c.length_m))])
    return Commitment(k, float(s[k]), c.source, c.reason)


__all__ = ["COMMIT_END_TOL_M", "COMMIT_END_TOL_RAD", "COMMIT_PATH_TOL_M", "GeneratorWrapper", "check_carried",
           "commitment_at_end_pose", "committed_prefix", "same_motion"]
