"""Logging through hooks: algorithms emit events, loggers subscribe.

Algorithms never import rerun.  They receive an :class:`EventHub` (or None)
and call ``emit``; the rerun logger (:class:`splam_filter.rerun_log.RerunLogger`)
and tests subscribe to it.  Every kind is listed, with its payload, in :class:`Kinds`.

One request, one ``plan.trajectory``: a wrapper (:mod:`splam_filter.core.wrapper`)
calls its inner generator inside :meth:`EventHub.inner_planning`, so the inner
layers' ``plan.trajectory`` events arrive as ``plan.inner`` and only the
outermost layer's plan (the one the caller gets) is ``plan.trajectory``.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator


@dataclass(frozen=True, eq=False)
class Event:
    """An event: a ``kind`` (e.g. ``"filter.decision"``, ``"slam.frame"``), a time, a payload."""

    kind: str
    time_s: float = 0.0
    payload: dict[str, Any] = field(default_factory=dict)


Listener = Callable[[Event], None]


class EventHub:
    """A synchronous publish/subscribe hub.  Listeners run in subscription order."""

    def __init__(self) -> None:
        self._listeners: list[tuple[str, Listener]] = []
        self._inner_depth = 0

    def subscribe(self, listener: Listener, prefix: str = "") -> Callable[[], None]:
        """Call ``listener`` for every event whose kind starts with ``prefix``.  Returns an unsubscribe function."""
        entry = (prefix, listener)
        self._listeners.append(entry)
        return lambda: self._listeners.remove(entry)

    @contextmanager
    def inner_planning(self) -> Iterator["EventHub"]:
        """While inside, ``plan.trajectory`` events are published as ``plan.inner`` (an inner layer's plan)."""
        self._inner_depth += 1
        try:
            yield self
        finally:
            self._inner_depth -= 1

    def emit(self, kind: str, time_s: float = 0.0, **payload: Any) -> None:
        if not self._listeners:
            return
        if self._inner_depth and kind == Kinds.PLAN:
            kind = Kinds.PLAN_INNER
        ev = Event(kind, time_s, payload)
        for prefix, fn in list(self._listeners):
            if ev.kind.startswith(prefix):
                fn(ev)


def emit(hub: EventHub | None, kind: str, time_s: float = 0.0, **payload: Any) -> None:
    """Emit on ``hub`` if there is one (algorithms take ``hub=None`` by default)."""
    if hub is not None:
        hub.emit(kind, time_s, **payload)


class Kinds:
    """The event kinds emitted across the project and their payloads (one place).

    * ``sim.frame``: frame_index, image (H,W,3) uint8 or None, gt_world_from_camera (4x4),
      gt_pose (Pose2D), odom_pose (Pose2D)
    * ``slam.frame``: backend (str), frame_index, tracking (TrackingState),
      world_from_camera (4x4 or None, the SLAM pose mapped to the world frame),
      points_world ((N,3), may be empty)
    * ``plan.trajectory``: generator (str), trajectory (Trajectory) -- once per request: the
      outermost layer's plan (what the caller gets)
    * ``plan.inner``: the same payload, for a plan made by an inner layer of a stack (a
      wrapper's inner generator, NavStack's global planner) while the outer layer plans
    * ``plan.goal_adjusted``: generator (str), original (Goal), adjusted (Goal), distance_m (float),
      reason (str) -- a navigation stack moved a goal in collision to the nearest free position within
      its tolerance (:class:`splam_filter.planners.nav_stack.NavStack`)
    * ``filter.decision``: decision (FilterDecision), generator (str)
    * ``filter.replan_failed``: error (PlanningError), recovery (Trajectory, the chosen arc),
      generator (str) -- the filter's replan from the recovery's end failed (the error is raised)
    * ``slam.own.frame``: frame_index, tracking (TrackingState), n_inliers, n_keyframes, time_ms
    * ``slam.own.initialized``: frame_index, n_points, map_id
    * ``slam.own.keyframe``: frame_index, n_keyframes, new_points
    * ``slam.own.lost``: frame_index
    * ``slam.own.relocalized``: frame_index
    * ``run.metric``: name (str), value (float)
    * ``run.text``: text (str), level ("info" | "warn" | "error")
    * ``learning.step``: action (int), reward (float), reason (str) and the step's info
      (see :class:`splam_filter.learning.env.StepEnv`)
    * ``learning.episode``: steps (int), return_ (float), termination, truncation
    """

    SIM_FRAME = "sim.frame"
    SLAM_FRAME = "slam.frame"
    PLAN = "plan.trajectory"
    PLAN_INNER = "plan.inner"
    PLAN_GOAL_ADJUSTED = "plan.goal_adjusted"
    FILTER_DECISION = "filter.decision"
    FILTER_REPLAN_FAILED = "filter.replan_failed"
    SLAM_OWN_FRAME = "slam.own.frame"
    SLAM_OWN_INITIALIZED = "slam.own.initialized"
    SLAM_OWN_KEYFRAME = "slam.own.keyframe"
    SLAM_OWN_LOST = "slam.own.lost"
    SLAM_OWN_RELOCALIZED = "slam.own.relocalized"
    METRIC = "run.metric"
    TEXT = "run.text"
    LEARNING_STEP = "learning.step"
    LEARNING_EPISODE = "learning.episode"

    @classmethod
    def all(cls) -> tuple[str, ...]:
        """Every kind listed here."""
        return tuple(v for k, v in vars(cls).items() if k.isupper() and isinstance(v, str))
