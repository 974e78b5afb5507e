"""The navigation stack: a global planner, then a TEB refinement of the first horizon.

:class:`NavStack` is a :class:`~splam_filter.core.protocols.TrajectoryGenerator`
(so a SLAM safety filter can wrap it):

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

Errors of either stage propagate unchanged (typed ``PlanningError``s); a
failed TEB solve is never replaced by the raw global path silently.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from splam_filter.core.errors import ConfigError
from splam_filter.core.events import EventHub, Kinds, emit
from splam_filter.core.protocols import TrajectoryGenerator
from splam_filter.core.types import Plan, PlanningRequest, Trajectory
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
    """

    horizon_m: float = 2.5
    append_remaining: bool = True
    start_at_rest: bool = True
    warm_start: bool = True
    min_horizon_poses: int = 2

    def __post_init__(self) -> None:
        if not (math.isfinite(self.horizon_m) and self.horizon_m > 0):
            raise ConfigError(f"NavStackConfig.horizon_m must be > 0, got {self.horizon_m!r}")
        if not (isinstance(self.min_horizon_poses, int) and self.min_horizon_poses >= 2):
            raise ConfigError("NavStackConfig.min_horizon_poses must be an int >= 2")


class NavStack:
    """``NavStack<global, local>``: plan globally, refine the first horizon with TEB."""

    def __init__(
        self,
        global_planner: TrajectoryGenerator,
        local_optimizer: TebOptimizer,
        config: NavStackConfig | None = None,
        *,
        hub: EventHub | None = None,
    ) -> None:
        if not isinstance(global_planner, TrajectoryGenerator):
            raise TypeError(f"global_planner must be a TrajectoryGenerator, got {type(global_planner).__name__}")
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
        self.global_planner = global_planner
        self.local_optimizer = local_optimizer
        self.hub = hub

    def __repr__(self) -> str:
        return f"NavStack<{self.global_planner!r}, {self.local_optimizer!r}>"

    def plan(self, request: PlanningRequest) -> Plan:
        cfg = self.config
        gplan = self.global_planner.plan(request)
        gtraj = gplan.trajectory
        s = gtraj.arc_length_m()
        last = len(gtraj) - 1
        i_h = int(np.searchsorted(s, cfg.horizon_m, side="left"))
        i_h = min(max(i_h, cfg.min_horizon_poses - 1), last)
        reaches_goal = i_h == last
        teb = self.local_optimizer.optimize(
            gtraj.poses[: i_h + 1],
            request.world,
            start_velocity=(0.0, 0.0) if cfg.start_at_rest else None,
            stop_at_end=reaches_goal,
            warm_start=cfg.warm_start,
            t0_s=float(gtraj.t_s[0]),
        )
        traj: Trajectory = teb.trajectory
        if cfg.append_remaining and not reaches_goal:
            traj = traj.then(gtraj.slice(i_h, last))
        info = {
            "global_path": np.asarray(gtraj.poses),
            "global_trajectory": gtraj,
            "global_info": gplan.info,
            "horizon_index": i_h,
            "horizon_samples": len(teb.trajectory),
            "teb": {
                "status": teb.status,
                "iterations": teb.iterations,
                "solve_time_s": teb.solve_time_s,
                "warm": teb.warm,
                "min_clearance_m": teb.min_clearance_m,
                "cost": teb.cost,
            },
            "config": asdict(cfg),
        }
        emit(self.hub, Kinds.PLAN, float(traj.t_s[0]), generator=repr(self), trajectory=traj)
        return Plan(trajectory=traj, generator=repr(self), decisions=gplan.decisions, info=info)
