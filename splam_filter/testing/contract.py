"""The trajectory generator contract, checked (after Gymnasium's ``check_env``).

:func:`check_generator` runs a generator over a list of requests and checks,
for each: it returns a :class:`Plan` with a valid :class:`Trajectory`
(finite, strictly increasing time), starting at the request's start
(position and heading) and ending at the goal (within the goal's tolerance,
and its yaw if given); the same request planned twice gives the identical
trajectory (``seed_check``; relax with ``determinism_atol`` or turn off for
backends that cannot be seeded); speed and turn rate stay within ``limits``
if given; ``repr`` is non-empty; and a start inside an obstacle or off the
grid raises :class:`~splam_filter.core.errors.StartInvalidError` (checked for
requests that carry a grid with an occupied cell).

The commitment rules (:func:`check_commitment`, on by default): a plan's
``commit`` describes a prefix of its trajectory; a plan with a vetoed
intervention has a commitment; and the committed prefix -- what
``plan.prefix_to_execute`` gives the robot -- is exactly the recovery arc the
committing filter scored (same end pose within 1e-6 m / 1e-6 rad, same
geometric path, whatever re-timed or reshaped it on the way out).

:func:`stack_orders` builds every wrapping order of filters, ruckig and
NavStack over one inner generator (``Filter<Ruckig<X>>``, ``Ruckig<Filter<X>>``,
``NavStack<Filter<X>>``, ``Filter<Filter<X>>``, ...); :func:`check_stack_orders`
runs the contract over all of them.

Failures are collected in a :class:`ContractReport`; ``report.raise_if_failed()``
(or ``check_generator(..., raise_on_failure=True)``) raises one
``AssertionError`` listing all of them.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import numpy as np

from splam_filter.core.errors import PlanningError, StartInvalidError
from splam_filter.core.protocols import TrajectoryGenerator
from splam_filter.core.filter import FilterDecision, Verdict
from splam_filter.core.types import Plan, PlanningRequest, Pose2D, Trajectory, wrap_angle
from splam_filter.core.wrapper import same_motion


@dataclass(frozen=True)
class ContractLimits:
    """Kinematic limits to check (finite differences between samples; None: not checked)."""

    max_speed_mps: float | None = None
    max_turn_rate_radps: float | None = None
    rel_tolerance: float = 0.05  # allowed overshoot, relative


@dataclass
class ContractReport:
    """What :func:`check_generator` found.  ``failures``: one message per broken rule."""

    generator: str
    n_requests: int = 0
    n_checks: int = 0
    failures: list[str] = field(default_factory=list)
    plans: list[Plan] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.failures

    def raise_if_failed(self) -> "ContractReport":
        if self.failures:
            lines = "\n  - ".join(self.failures)
            raise AssertionError(f"{self.generator} breaks the generator contract ({len(self.failures)} failures):\n  - {lines}")
        return self

    def __str__(self) -> str:
        return f"ContractReport({self.generator}: {self.n_checks} checks over {self.n_requests} requests, {len(self.failures)} failures)"


def _invalid_starts(request: PlanningRequest) -> list[tuple[str, PlanningRequest]]:
    """Requests whose start is inside an obstacle / off the grid (when the request has a grid)."""
    g = request.world
    if g is None:
        return []
    out = []
    occ = np.argwhere(g.occupied)
    if occ.size:
        r, c = occ[len(occ) // 2]
        x = g.origin_xy[0] + (c + 0.5) * g.resolution_m
        y = g.origin_xy[1] + (r + 0.5) * g.resolution_m
        out.append(("inside an obstacle", dataclasses.replace(request, start=Pose2D(float(x), float(y), request.start.yaw))))
    x0, x1, y0, y1 = g.extent_xy
    out.append(("off the grid", dataclasses.replace(request, start=Pose2D(x1 + 5.0, y1 + 5.0, request.start.yaw))))
    return out


def check_trajectory(traj: Trajectory, request: PlanningRequest, *, start_tol_m: float = 0.01,
                     start_tol_rad: float = math.radians(1.0), limits: ContractLimits | None = None,
                     check_goal: bool = True) -> list[str]:
    """The per-trajectory rules (messages for the broken ones)."""
    f: list[str] = []
    t, P = np.asarray(traj.t_s), np.asarray(traj.poses)
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(P))):
        f.append("trajectory contains NaN or infinite values")
        return f
    if not np.all(np.diff(t) > 0):
        f.append("time is not strictly increasing")
    s = request.start
    gap = math.hypot(P[0, 0] - s.x, P[0, 1] - s.y)
    dyaw = abs(float(wrap_angle(P[0, 2] - s.yaw)))
    if gap > start_tol_m:
        f.append(f"starts {gap:.3f} m from the request's start (tolerance {start_tol_m} m)")
    if dyaw > start_tol_rad:
        f.append(f"starts with heading {math.degrees(dyaw):.2f} deg off the request's start (tolerance "
                 f"{math.degrees(start_tol_rad):.2f} deg)")
    if check_goal:
        g = request.goal
        end_gap = math.hypot(P[-1, 0] - g.x, P[-1, 1] - g.y)
        if end_gap > g.tolerance_m + 1e-9:
            f.append(f"ends {end_gap:.3f} m from the goal (tolerance {g.tolerance_m} m)")
        if g.yaw is not None:
            e = abs(float(wrap_angle(P[-1, 2] - g.yaw)))
            if e > math.radians(5.0):
                f.append(f"ends with heading {math.degrees(e):.1f} deg off the goal yaw (tolerance 5 deg)")
    if limits is not None and len(t) > 1:
        dt = np.diff(t)
        if limits.max_speed_mps is not None:
            v = np.hypot(np.diff(P[:, 0]), np.diff(P[:, 1])) / dt
            lim = limits.max_speed_mps * (1 + limits.rel_tolerance)
            if v.max() > lim:
                i = int(np.argmax(v))
                f.append(f"speed {v[i]:.3f} m/s at t={t[i]:.2f} s exceeds {limits.max_speed_mps} m/s")
        if limits.max_turn_rate_radps is not None:
            w = np.abs(wrap_angle(np.diff(P[:, 2]))) / dt
            lim = limits.max_turn_rate_radps * (1 + limits.rel_tolerance)
            if w.max() > lim:
                i = int(np.argmax(w))
                f.append(f"turn rate {w[i]:.3f} rad/s at t={t[i]:.2f} s exceeds {limits.max_turn_rate_radps} rad/s")
    return f


def committing_decision(plan: Plan) -> FilterDecision | None:
    """The intervention that made ``plan.commit`` (the last vetoed decision of the committing filter), or None."""
    c = plan.commit
    if c is None:
        return None
    for d in reversed(plan.interventions):
        if d.generator == c.source and d.recovery is not None and d.vetoed:
            return d
    return None


def check_commitment(plan: Plan, *, default_length_m: float = 1.0, end_tol_m: float = 1e-6,
                     end_tol_rad: float = 1e-6, path_tol_m: float = 1e-6) -> list[str]:
    """The commitment rules (messages for the broken ones); see the module docstring."""
    f: list[str] = []
    tr = plan.trajectory
    vetoed = [d for d in plan.interventions if isinstance(d, FilterDecision) and d.verdict is Verdict.VETOED_RECOVERED]
    c = plan.commit
    if c is None:
        if vetoed:
            f.append(f"{len(vetoed)} vetoed intervention(s) ({vetoed[0].generator}) but no commitment: the robot would "
                     "execute an unscored prefix instead of the recovery arc")
        return f
    if c.end_index > len(tr) - 1:
        f.append(f"commitment ends at sample {c.end_index} of a {len(tr)}-sample trajectory")
        return f
    s = float(tr.arc_length_m()[c.end_index])
    if abs(s - c.length_m) > 1e-6:
        f.append(f"commitment length {c.length_m:.6f} m but the prefix is {s:.6f} m long")
    d = committing_decision(plan)
    if d is None:
        f.append(f"commitment from {c.source} ({c.reason}) but no vetoed intervention of that filter in the plan")
        return f
    ex = plan.prefix_to_execute(default_length_m)
    why = same_motion(d.recovery, ex, end_tol_m=end_tol_m, end_tol_rad=end_tol_rad, path_tol_m=path_tol_m)
    if why:
        f.append(f"the executed prefix is not the recovery arc {c.source} scored: it {why}")
    if d.chosen is not None and not d.chosen.safe and d.verdict is Verdict.VETOED_RECOVERED:
        f.append("the committed recovery arc was not scored safe")
    return f


def check_generator(
    gen: TrajectoryGenerator,
    requests: Sequence[PlanningRequest],
    *,
    seed_check: bool = True,
    determinism_atol: float = 0.0,
    limits: ContractLimits | None = None,
    start_tol_m: float = 0.01,
    start_tol_rad: float = math.radians(1.0),
    check_goal: bool = True,
    check_invalid_start: bool = True,
    check_commit: bool = True,
    raise_on_failure: bool = False,
) -> ContractReport:
    """Check ``gen`` against the generator contract over ``requests`` (all must be solvable).

    ``determinism_atol``: 0 demands bit-identical trajectories for the same
    request and seed; > 0 allows that absolute difference (e.g. solver noise).
    """
    name = repr(gen) if type(gen).__repr__ is not object.__repr__ else ""
    rep = ContractReport(generator=name or type(gen).__name__)
    rep.n_checks += 1
    if not name.strip():
        rep.failures.append(f"{type(gen).__name__} has no repr naming it (define __repr__)")
    rep.n_checks += 1
    if not isinstance(gen, TrajectoryGenerator):
        rep.failures.append(f"{type(gen).__name__} does not implement TrajectoryGenerator (plan(request) -> Plan)")
        return rep.raise_if_failed() if raise_on_failure else rep
    for k, req in enumerate(requests):
        rep.n_requests += 1
        tag = f"request {k} (start {req.start.x:.2f},{req.start.y:.2f} goal {req.goal.x:.2f},{req.goal.y:.2f} seed {req.seed})"
        rep.n_checks += 1
        try:
            plan = gen.plan(req)
        except Exception as e:  # noqa: BLE001 - every failure is reported
            rep.failures.append(f"{tag}: plan() raised {type(e).__name__}: {e}")
            continue
        if not isinstance(plan, Plan):
            rep.failures.append(f"{tag}: plan() returned {type(plan).__name__}, not a Plan")
            continue
        if not isinstance(plan.trajectory, Trajectory):
            rep.failures.append(f"{tag}: Plan.trajectory is a {type(plan.trajectory).__name__}, not a Trajectory")
            continue
        rep.plans.append(plan)
        rep.n_checks += 1
        rep.failures.extend(f"{tag}: {m}" for m in check_trajectory(
            plan.trajectory, req, start_tol_m=start_tol_m, start_tol_rad=start_tol_rad, limits=limits,
            check_goal=check_goal))
        if check_commit:
            rep.n_checks += 1
            rep.failures.extend(f"{tag}: {m}" for m in check_commitment(plan))
        if seed_check:
            rep.n_checks += 1
            try:
                again = gen.plan(req)
            except Exception as e:  # noqa: BLE001
                rep.failures.append(f"{tag}: second plan() with the same seed raised {type(e).__name__}: {e}")
                continue
            a, b = plan.trajectory, getattr(again, "trajectory", None)
            if not isinstance(b, Trajectory):
                rep.failures.append(f"{tag}: second plan() returned no Trajectory")
            elif a.t_s.shape != b.t_s.shape:
                rep.failures.append(f"{tag}: same request and seed gave {len(a)} then {len(b)} samples (not deterministic)")
            else:
                dt = float(np.max(np.abs(a.t_s - b.t_s)))
                dp = float(np.max(np.abs(a.poses - b.poses)))
                same_dir = bool(np.array_equal(a.direction, b.direction))
                if max(dt, dp) > determinism_atol or not same_dir:
                    rep.failures.append(f"{tag}: same request and seed gave different trajectories (max |dt| {dt:.3g}, "
                                        f"max |dpose| {dp:.3g}, directions equal: {same_dir}); seed the backend or "
                                        "relax determinism_atol")
        if check_invalid_start:
            for what, bad in _invalid_starts(req):
                rep.n_checks += 1
                try:
                    gen.plan(bad)
                except StartInvalidError:
                    pass
                except PlanningError as e:
                    rep.failures.append(f"{tag}: start {what} raised {type(e).__name__}, expected StartInvalidError")
                except Exception as e:  # noqa: BLE001
                    rep.failures.append(f"{tag}: start {what} raised untyped {type(e).__name__}: {e}")
                else:
                    rep.failures.append(f"{tag}: start {what} was accepted; expected StartInvalidError")
    if raise_on_failure:
        rep.raise_if_failed()
    return rep


# --------------------------------------------------------------- stack orders
def stack_orders(
    make_inner: Callable[[], Any],
    make_scorer: Callable[[], Any],
    *,
    filter_config: Any = None,
    ruckig_config: Any = None,
    nav_stack: Callable[[Any], Any] | None = None,
    orders: Sequence[str] | None = None,
) -> dict[str, Any]:
    """Every wrapping order over a fresh ``make_inner()``: name -> generator.

    Names: ``"Filter<X>"``, ``"Filter<Filter<X>>"``, ``"Filter<Ruckig<X>>"``,
    ``"Ruckig<Filter<X>>"``, ``"Ruckig<Filter<Ruckig<X>>>"``,
    ``"Filter<Ruckig<Filter<X>>>"`` and, with ``nav_stack`` (a function
    ``global_planner -> NavStack``), ``"NavStack<Filter<X>>"`` and
    ``"Filter<NavStack<Filter<X>>>"``.  ``orders`` selects some of them.
    Ruckig and NavStack are imported here (they need the planner extras).
    """
    from splam_filter.core.filter import FilterConfig, SlamSafetyFilter
    from splam_filter.planners.ruckig_param import RuckigTimeParametrizer

    def F(g):
        return SlamSafetyFilter(g, make_scorer(), filter_config or FilterConfig())

    def R(g):
        return RuckigTimeParametrizer(g, ruckig_config)

    build: dict[str, Callable[[], Any]] = {
        "Filter<X>": lambda: F(make_inner()),
        "Filter<Filter<X>>": lambda: F(F(make_inner())),
        "Filter<Ruckig<X>>": lambda: F(R(make_inner())),
        "Ruckig<Filter<X>>": lambda: R(F(make_inner())),
        "Ruckig<Filter<Ruckig<X>>>": lambda: R(F(R(make_inner()))),
        "Filter<Ruckig<Filter<X>>>": lambda: F(R(F(make_inner()))),
    }
    if nav_stack is not None:
        build["NavStack<Filter<X>>"] = lambda: nav_stack(F(make_inner()))
        build["Filter<NavStack<Filter<X>>>"] = lambda: F(nav_stack(F(make_inner())))
    names = list(build) if orders is None else list(orders)
    unknown = [n for n in names if n not in build]
    if unknown:
        raise KeyError(f"unknown stack order(s) {unknown}; known: {sorted(build)}")
    return {n: build[n]() for n in names}


def check_stack_orders(make_inner: Callable[[], Any], make_scorer: Callable[[], Any],
                       requests: Sequence[PlanningRequest], *, nav_stack: Callable[[Any], Any] | None = None,
                       orders: Sequence[str] | None = None, filter_config: Any = None, ruckig_config: Any = None,
                       limits: ContractLimits | None = None, seed_check: bool = True,
                       determinism_atol: float = 0.0, check_goal: bool = True,
                       check_invalid_start: bool = True) -> dict[str, ContractReport]:
    """:func:`check_generator` (commitment rules included) over every order of :func:`stack_orders`:
    order name -> report."""
    gens = stack_orders(make_inner, make_scorer, filter_config=filter_config, ruckig_config=ruckig_config,
                        nav_stack=nav_stack, orders=orders)
    return {name: check_generator(gen, requests, seed_check=seed_check, determinism_atol=determinism_atol,
                                  limits=limits, check_goal=check_goal, check_invalid_start=check_invalid_start)
            for name, gen in gens.items()}


__all__ = ["ContractLimits", "ContractReport", "check_commitment", "check_generator", "check_stack_orders",
           "check_trajectory", "committing_decision", "stack_orders"]
