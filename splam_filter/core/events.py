"""Logging through hooks: algorithms emit events, loggers subscribe.

Algorithms never import rerun.  They receive an :class:`EventHub` (or None)
and call ``emit``; the rerun logger (``splam_filter.logging_rerun``) and tests
subscribe to it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable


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

    def subscribe(self, listener: Listener, prefix: str = "") -> Callable[[], None]:
        """Call ``listener`` for every event whose kind starts with ``prefix``.  Returns an unsubscribe function."""
        entry = (prefix, listener)
        self._listeners.append(entry)
        return lambda: self._listeners.remove(entry)

    def emit(self, kind: str, time_s: float = 0.0, **payload: Any) -> None:
        if not self._listeners:
            return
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
    * ``plan.trajectory``: generator (str), trajectory (Trajectory)
    * ``filter.decision``: decision (FilterDecision)
    * ``run.metric``: name (str), value (float)
    * ``run.text``: text (str), level ("info" | "warn" | "error")
    * ``learning.step``: action (int), reward (float), reason (str) and the step's info
      (see :class:`splam_filter.learning.env.StepEnv`)
    * ``learning.episode``: steps (int), return_ (float), termination, truncation
    """

    SIM_FRAME = "sim.frame"
    SLAM_FRAME = "slam.frame"
    PLAN = "plan.trajectory"
    FILTER_DECISION = "filter.decision"
    METRIC = "run.metric"
    TEXT = "run.text"
    LEARNING_STEP = "learning.step"
    LEARNING_EPISODE = "learning.episode"
