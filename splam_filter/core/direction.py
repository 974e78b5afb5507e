"""``SlamDirection<inner>``: drive in the direction whose camera keeps the SLAM map in view.

A monocular camera looks where the robot drives.  Driving towards a plain wall (or into an unmapped room) takes
away the points SLAM tracks, and an action filter can only veto that motion: the paper's loop then runs a recovery
arc and the planner proposes the same motion again.  Driving the same path *backwards* the camera looks at what it
has just mapped.  Measured on our maps from the map files alone (``scripts/route_view.py``): plain surfaces fill at
least half of a forward-looking view on 48 / 42 / 30 % of the Table 1 routes (map1 / map2 / map3), a
backward-looking one on 2 / 33 / 5 %.

:class:`SlamAwareDirection` wraps any generator that honours ``PlanningRequest.direction`` (the Bernstein planners
do) and chooses that direction from the request's perception alone -- the map points SLAM tracks now, no map file,
no ground truth:

1. it plans in the current direction (forward at the start of a run and for every new goal) and scores the plan by
   the N3D predicted at poses along its first ``horizon_m`` (every ``spacing_m``; the minimum: where the camera
   would see fewest of today's points);
2. if that score is at least ``enough_points`` the plan is returned (one inner call, the usual case);
3. else it plans in the other direction and switches iff the other plan scores at least ``switch_ratio`` times as
   many points and ``min_gain_points`` more (hysteresis: a choice is kept until the other is clearly better);
4. when the current direction does not plan (a ``PlanningError``), the other is taken only if it scores at least
   ``enough_points``; otherwise the inner generator is called without a direction (its own fallbacks, e.g.
   ``GlobalBernstein``'s recovery arc or spin; the current direction is kept), then the other direction's plan
   if that fails too, else the inner generator's error passes.  Why: switching where the path goes on the same
   way turns the robot around (a Bernstein chain reversing from a pose facing along the path loops back), which
   the N3D score rates near 0; a switch pays off where the path bends back, as map1's U-bend.

No perception (SLAM lost, or not initialised yet), or a request whose ``direction`` is already set by an outer
layer: the request passes unchanged.  The returned plan is the inner plan itself (commitment and interventions
kept); ``Plan.info["direction_choice"]`` says what was compared, and a switch is published as a ``run.text``
event.  Place it inside the filter (``SlamSafetyFilter<SlamDirection<Ruckig<GlobalBernstein>>>``) so the filter
scores the chosen plan, as it scores any other.  State: the current direction and goal (``reset`` forgets them; a
fresh wrapper per run is simplest).

Imports numpy only.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from splam_filter.core.errors import CommitmentError, ConfigError, PlanningError
from splam_filter.core.events import EventHub, Kinds, emit
from splam_filter.core.features import N3DConfig, n3d_of_end_poses
from splam_filter.core.types import Commitment, Direction, Plan, PlanningRequest, Trajectory
from splam_filter.core.wrapper import GeneratorWrapper

__all__ = ["DirectionConfig", "SlamAwareDirection", "plan_view_score"]


@dataclass(frozen=True)
class DirectionConfig:
    """The rule of :class:`SlamAwareDirection` (module docstring).  ``n3d``: the N3D prediction (use the filter's).

    Defaults: a 3 m look-ahead (the global Bernstein planner's receding horizon) sampled every 0.5 m; a plan that
    keeps 100 predicted points everywhere is good enough (the shipped N3D baseline's threshold is far lower, and
    the first probe's failures were below ~50); switch at 1.5 times and 20 points more."""

    horizon_m: float = 3.0
    spacing_m: float = 0.5
    enough_points: int = 100
    switch_ratio: float = 1.5
    min_gain_points: int = 20
    n3d: N3DConfig = field(default_factory=N3DConfig)

    def __post_init__(self) -> None:
        for name in ("horizon_m", "spacing_m", "switch_ratio"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ConfigError(f"DirectionConfig.{name} must be a finite number > 0, got {v!r}")
        if self.switch_ratio < 1.0:
            raise ConfigError(f"DirectionConfig.switch_ratio must be >= 1 (a switch needs a better plan), got "
                              f"{self.switch_ratio!r}")
        if self.spacing_m > self.horizon_m:
            raise ConfigError(f"DirectionConfig.spacing_m ({self.spacing_m}) must not exceed horizon_m "
                              f"({self.horizon_m})")
        for name in ("enough_points", "min_gain_points"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise ConfigError(f"DirectionConfig.{name} must be an integer >= 0, got {v!r}")
        if not isinstance(self.n3d, N3DConfig):
            raise ConfigError(f"DirectionConfig.n3d must be an N3DConfig, got {type(self.n3d).__name__}")


def plan_view_score(trajectory: Trajectory, perception, config: DirectionConfig | None = None) -> int:
    """The smallest N3D predicted at the poses every ``spacing_m`` of arc length along the first ``horizon_m`` of
    ``trajectory`` (and its end, if shorter), from ``perception``'s tracked points.  A trajectory that does not
    move scores its start pose."""
    cfg = config or DirectionConfig()
    s = trajectory.arc_length_m()
    P = trajectory.poses
    total = float(s[-1])
    at = np.arange(cfg.spacing_m, min(cfg.horizon_m, total) + 1e-9, cfg.spacing_m)
    if total < cfg.horizon_m and (at.size == 0 or total - at[-1] > 1e-6):
        at = np.append(at, total)
    if at.size == 0:
        at = np.array([0.0])
    idx = np.minimum(np.searchsorted(s, at, side="left"), len(s) - 1)
    n = n3d_of_end_poses(P[idx], perception.points_world, perception.camera, cfg.n3d,
                         world_from_camera_now=perception.world_from_camera)
    return int(n.min())


class SlamAwareDirection(GeneratorWrapper):
    """``SlamDirection<inner>``: module docstring.  :attr:`direction`: the current choice; :attr:`switches`:
    how many times it changed this run."""

    wrapper_name = "SlamDirection"

    def __init__(self, inner, config: DirectionConfig | None = None, *, hub: EventHub | None = None) -> None:
        super().__init__(inner, hub=hub)
        config = config or DirectionConfig()
        if not isinstance(config, DirectionConfig):
            raise TypeError(f"SlamAwareDirection needs a DirectionConfig, got {type(config).__name__}")
        self.config = config
        self.reset()

    def reset(self) -> None:
        self.direction = Direction.FORWARD
        self.switches = 0
        self._goal: tuple[float, float] | None = None

    def carry_commitment(self, inner_plan: Plan, new_trajectory: Trajectory) -> Commitment | None:
        raise CommitmentError("SlamDirection returns the inner plan unchanged; it never re-times it",
                              generator=repr(self))

    def _try(self, request: PlanningRequest, d: Direction) -> tuple[Plan | None, int | None, PlanningError | None]:
        try:
            plan = self.call_inner(_with_direction(request, d))
        except PlanningError as e:
            return None, None, e
        return plan, plan_view_score(plan.trajectory, request.perception, self.config), None

    def plan(self, request: PlanningRequest) -> Plan:
        goal = (request.goal.x, request.goal.y)
        if self._goal is None or math.hypot(goal[0] - self._goal[0], goal[1] - self._goal[1]) > 1e-9:
            self._goal, self.direction = goal, Direction.FORWARD
        if request.perception is None or request.direction is not None:
            inner = self.call_inner(request)
            return self.wrap_plan(inner, inner.trajectory)
        cfg = self.config
        cur = self.direction
        plan, score, err = self._try(request, cur)
        choice = {"current": int(cur), "scores": {_name(cur): score}, "switched": False}
        if plan is not None and score >= cfg.enough_points:
            return self._out(plan, choice, cur)
        other = Direction(-int(cur))
        plan_o, score_o, _ = self._try(request, other)
        choice["scores"][_name(other)] = score_o
        if plan is not None and plan_o is not None:
            switch = score_o >= cfg.switch_ratio * score and score_o - score >= cfg.min_gain_points
        else:  # the current direction does not plan: the other only if it keeps enough points in view
            switch = plan_o is not None and score_o >= cfg.enough_points
        if switch:
            self.direction = other
            self.switches += 1
            choice["switched"] = True
            emit(self.hub, Kinds.TEXT, float(plan_o.trajectory.t_s[0]), level="info",
                 text=f"SlamDirection: drive {_name(other)} (predicted N3D {score_o} vs {score} {_name(cur)})")
            return self._out(plan_o, choice, other)
        if plan is not None:
            return self._out(plan, choice, cur)
        # the current direction does not plan and the other is no better: the inner generator's own choice and
        # fallbacks (e.g. GlobalBernstein's recovery arc), else the other direction's plan, else the inner's error
        try:
            inner = self.call_inner(request)
        except PlanningError:
            if plan_o is None:
                raise
            inner = plan_o
        choice["fallback"] = f"{type(err).__name__}: {err}"
        return self._out(inner, choice, None)

    def _out(self, plan: Plan, choice: dict, d: Direction | None) -> Plan:
        info = dict(plan.info)
        choice["direction"] = None if d is None else int(d)
        info["direction_choice"] = choice
        return self.wrap_plan(plan, plan.trajectory, info=info)


def _name(d: Direction) -> str:
    return "forward" if int(d) > 0 else "backward"


def _with_direction(request: PlanningRequest, d: Direction) -> PlanningRequest:
    return dataclasses.replace(request, direction=d)
