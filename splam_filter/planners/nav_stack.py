"""The navigation stack: a global planner, then a TEB refinement of the first horizon.

:class:`NavStack` is a :class:`~splam_filter.core.wrapper.GeneratorWrapper` around
its global planner (so a SLAM safety filter can wrap it, and it can wrap one:
``NavStack<SlamSafetyFilter<InformedRRT*>, TEB>``):

1. the global planner (Informed RRT* by default) plans on ``request.world``
   - in the navigation loop, the online costmap's grid (unknown = free);
2. the first ``horizon_m`` of the global path seeds a :class:`TebOptimizer`
   band (start fixed at the robot pose, end fixed on the global path),
   optimised against the obstacle cells of the same grid;
3. with ``append_remaining`` (the default) the rest of the global path is
   appended, timed at the global planner's constant speed, so the plan
   always reaches the goal; otherwise the plan is the horizon only.  The
   navigator replans every cycle either way, so only the first part is
   ever executed.

Goal tolerance (what Nav2 users expect of a planner's ``tolerance``): the online costmap, integrated at a
drifting believed pose, can mark a cell next to the goal occupied.  With ``goal_policy="nearest_free"``
(the default) a goal whose robot disc is not free in ``request.world`` is moved to the nearest free cell
centre within ``Goal.tolerance_m - min_remaining_tolerance_m``; the inner planner gets that goal with the
remaining tolerance (so reaching it still reaches the original goal), the plan's ``info["goal_adjustment"]``
records what was done and a ``plan.goal_adjusted`` event is emitted.  No free cell within the tolerance:
:class:`~splam_filter.core.errors.GoalInvalidError` saying so.  ``"strict"``: the request goes on unchanged.

Errors of either stage propagate as typed ``PlanningError``s (any other
exception of the global planner becomes ``InnerGeneratorError``, with its
cause); a failed TEB solve is never replaced by the raw global path silently.

Commitment: TEB reshapes the path, so it cannot promise to keep a committed
prefix (a filter's recovery arc from the global planner's plan).  When the
global plan has one, NavStack keeps that prefix verbatim, refines only the
horizon after it (from the committed end pose, at rest), and the plan's
commitment is the same prefix.  One cycle publishes one ``plan.trajectory``
(the global planner's plan arrives as ``plan.inner`` on a shared hub).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import asdict, dataclass

import numpy as np

from splam_filter.core.errors import ConfigError
from splam_filter.core.events import EventHub, Kinds, emit
from splam_filter.core.protocols import TrajectoryGenerator
from splam_filter.core.robot import ROBOT_RADIUS_M
from splam_filter.core.types import Commitment, Plan, PlanningRequest, Trajectory
from splam_filter.planners._common import resolve_goal
from splam_filter.core.wrapper import GeneratorWrapper
from splam_filter.teb.optimizer import TebOptimizer

__all__ = ["NavStackConfig", "NavStack"]


@dataclass(frozen=True)
class NavStackConfig:
    """Navigation stack settings.

    * ``horizon_m``: length of the global path refined by TEB (2.5 m).
    * ``append_remaining``: append the rest of the global path (True) or
      return the horizon only (False).
    * ``start_at_rest``: the robot starts each plan at rest (True, the
      paper's robot stops between steps); False leaves the first
      acceleration free.
    * ``warm_start``: warm-start TEB from the previous cycle's solution (True).
    * ``min_horizon_poses``: a global path shorter than this many samples over
      the horizon is still refined (TEB resamples it; 2).
    * ``goal_policy``: ``"nearest_free"`` (default; module docstring) or ``"strict"``.
    * ``robot_radius_m``: the disc that must be free at the (adjusted) goal
      (:data:`~splam_filter.core.robot.ROBOT_RADIUS_M`; use the global planner's radius).
    * ``min_remaining_tolerance_m``: tolerance the adjusted goal keeps (0.05 m, the
      Informed RRT* goal threshold): the search radius is ``Goal.tolerance_m`` minus this.
    """

    horizon_m: float = 2.5
    append_remaining: bool = True
    start_at_rest: bool = True
    warm_start: bool = True
    min_horizon_poses: int = 2
    goal_policy: str = "nearest_free"
    robot_radius_m: float = ROBOT_RADIUS_M
    min_remaining_tolerance_m: float = 0.05

    def __post_init__(self) -> None:
        if self.goal_policy not in ("nearest_free", "strict"):
            raise ConfigError(f"NavStackConfig.goal_policy must be 'nearest_free' or 'strict', got {self.goal_policy!r}")
        for name in ("robot_radius_m", "min_remaining_tolerance_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"NavStackConfig.{name} must be a number > 0, got {v!r}")
        if not (math.isfinite(self.horizon_m) and self.horizon_m > 0):
            raise ConfigError(f"NavStackConfig.horizon_m must be > 0, got {self.horizon_m!r}")
        if not (isinstance(self.min_horizon_poses, int) and self.min_horizon_poses >= 2):
            raise ConfigError("NavStackConfig.min_horizon_poses must be an int >= 2")


class NavStack(GeneratorWrapper):
    """``NavStack<global, local>``: plan globally, refine the first horizon with TEB."""

    def __init__(
        self,
        global_planner: TrajectoryGenerator,
        local_optimizer: TebOptimizer,
        config: NavStackConfig | None = None,
        *,
        hub: EventHub | None = None,
    ) -> None:
        super().__init__(global_planner, hub=hub)
        if not isinstance(local_optimizer, TebOptimizer):
            raise TypeError(f"local_optimizer must be a TebOptimizer, got {type(local_optimizer).__name__}")
        if config is not None and not isinstance(config, NavStackConfig):
            raise TypeError(f"config must be a NavStackConfig, got {type(config).__name__}")
        self.config = config or NavStackConfig()
        if self.config.append_remaining and not local_optimizer.config.goal_fixed:
            raise ConfigError(
                "NavStack with append_remaining=True needs TebConfig(goal_fixed=True): the remaining global path "
                "must start where the TEB band ends (splices are never bridged)"
            )
        self.local_optimizer = local_optimizer

    @property
    def global_planner(self) -> TrajectoryGenerator:
        """The global planner (the wrapped generator, also :attr:`inner`)."""
        return self._inner  # type: ignore[return-value]

    def _repr_args(self) -> str:
        return repr(self.local_optimizer)

    def _resolve_goal(self, request: PlanningRequest) -> tuple[PlanningRequest, dict | None]:
        """The request with its goal moved to the nearest free cell when it is in collision (module docstring),
        and the record of what was done (None: unchanged)."""
        cfg = self.config
        goal, record = resolve_goal(request.world, request.goal, cfg.robot_radius_m, cfg.min_remaining_tolerance_m,
                                    cfg.goal_policy, generator=repr(self))
        if record is None:
            return request, None
        emit(self.hub, Kinds.PLAN_GOAL_ADJUSTED, 0.0, generator=repr(self), original=request.goal, adjusted=goal,
             distance_m=record["distance_m"], reason=record["reason"])
        return dataclasses.replace(request, goal=goal), record

    def plan(self, request: PlanningRequest) -> Plan:
        cfg = self.config
        request, goal_adjustment = self._resolve_goal(request)
        gplan = self.call_inner(request)
        gtraj = gplan.trajectory
        last = len(gtraj) - 1
        k = 0 if gplan.commit is None else gplan.commit.end_index  # the committed prefix is kept verbatim
        traj: Trajectory | None = None
        teb = None
        i_h = k
        if k < last:
            free = gtraj.slice(k, last) if k else gtraj
            s = free.arc_length_m()
            n_last = len(free) - 1
            j = int(np.searchsorted(s, cfg.horizon_m, side="left"))
            j = min(max(j, cfg.min_horizon_poses - 1), n_last)
            reaches_goal = j == n_last
            teb = self.local_optimizer.optimize(
                free.poses[: j + 1],
                request.world,
                start_velocity=(0.0, 0.0) if (cfg.start_at_rest or k) else None,
                stop_at_end=reaches_goal,
                warm_start=cfg.warm_start,
                t0_s=float(free.t_s[0]),
            )
            traj = teb.trajectory
            if cfg.append_remaining and not reaches_goal:
                traj = traj.then(free.slice(j, n_last))
            i_h = k + j
        if k:
            prefix = gtraj.slice(0, k)
            traj = prefix if traj is None else prefix.then(traj)
        assert traj is not None
        info = {
            "global_path": np.asarray(gtraj.poses),
            "global_trajectory": gtraj,
            "global_info": gplan.info,
            "horizon_index": i_h,
            "committed_index": k,
            "horizon_samples": 0 if teb is None else len(teb.trajectory),
            "teb": None if teb is None else {
                "status": teb.status,
                "iterations": teb.iterations,
                "solve_time_s": teb.solve_time_s,
                "warm": teb.warm,
                "min_clearance_m": teb.min_clearance_m,
                "cost": teb.cost,
            },
            "config": asdict(cfg),
            "goal_adjustment": goal_adjustment,
        }
        return self.wrap_plan(gplan, traj, info=info)

    def carry_commitment(self, inner_plan: Plan, new_trajectory: Trajectory) -> Commitment | None:
        """The committed prefix is kept verbatim (samples ``0..end_index``): the same commitment, re-measured."""
        c = inner_plan.commit
        assert c is not None
        return Commitment.prefix(new_trajectory, c.end_index, c.source, c.reason)
