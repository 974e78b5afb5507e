"""SLAM pose bridged by wheel odometry: localisation that keeps going through tracking loss.

:class:`OdometryBridge` wraps a :class:`~splam_filter.core.protocols.PerceptionSource` (a
:class:`~splam_filter.slam.session.SlamSession`) and changes only :meth:`~OdometryBridge.pose_estimate`:

* while the source has a pose it trusts, that pose (and it is remembered, with the wheel odometry of the
  same frame, as the last fix);
* while it has none (lost, re-initialising, the metric frame not trustworthy yet), the last fix moved by
  the wheel-odometry increment since it: ``fix (+) (odom_fix^-1 (+) odom_now)``;
* before the first fix, None (a navigator then uses wheel odometry itself).

This is the simplest SLAM + odometry fusion (a complementary switch, no covariances): it stands in for the
paper's "+Odom" (SLAM fused with wheel odometry) until an EKF or pose graph lands.  Perception (map
points) and the tracking state are the wrapped source's, unchanged; the failure judgement of the wrapped
session is unaffected.
"""

from __future__ import annotations

import math
from typing import Any

from splam_filter.core.protocols import PerceptionSource
from splam_filter.core.types import PerceptionState, Pose2D, TrackingState, wrap_angle

__all__ = ["OdometryBridge"]


def _between(a: Pose2D, b: Pose2D) -> tuple[float, float, float]:
    """``a^-1 (+) b``: b in a's base frame (dx, dy, dyaw)."""
    c, s = math.cos(a.yaw), math.sin(a.yaw)
    dx, dy = b.x - a.x, b.y - a.y
    return c * dx + s * dy, -s * dx + c * dy, wrap_angle(b.yaw - a.yaw)


def _compose(a: Pose2D, d: tuple[float, float, float]) -> Pose2D:
    c, s = math.cos(a.yaw), math.sin(a.yaw)
    return Pose2D(a.x + c * d[0] - s * d[1], a.y + s * d[0] + c * d[1], wrap_angle(a.yaw + d[2]))


class OdometryBridge:
    """A perception source whose pose estimate is the wrapped source's, bridged by wheel odometry (module
    docstring).  ``source``: the wrapped source (exposed explicitly).  ``bridged_frames``: frames whose
    estimate came from odometry since the last fix."""

    def __init__(self, source: PerceptionSource) -> None:
        if not isinstance(source, PerceptionSource):
            raise TypeError(f"OdometryBridge wraps a PerceptionSource, got {type(source).__name__}")
        self.source = source
        self._odom: Pose2D | None = None
        self._fix: tuple[Pose2D, Pose2D] | None = None  # (source pose, odometry) of the last trusted frame
        self.bridged_frames = 0
        self.total_bridged_frames = 0

    def feed(self, frame: Any):
        out = self.source.feed(frame)
        self._odom = frame.odometry
        est = self.source.pose_estimate()
        if est is not None:
            self._fix = (est, frame.odometry)
            self.bridged_frames = 0
        elif self._fix is not None:
            self.bridged_frames += 1
            self.total_bridged_frames += 1
        return out

    def perception(self) -> PerceptionState | None:
        return self.source.perception()

    @property
    def tracking_state(self) -> TrackingState:
        return self.source.tracking_state

    def pose_estimate(self) -> Pose2D | None:
        est = self.source.pose_estimate()
        if est is not None:
            return est
        if self._fix is None or self._odom is None:
            return None
        pose_fix, odom_fix = self._fix
        return _compose(pose_fix, _between(odom_fix, self._odom))

    def __repr__(self) -> str:
        return f"OdometryBridge<{self.source!r}>"
