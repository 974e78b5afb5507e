"""SLAM pose bridged by wheel odometry: localisation that keeps going through tracking loss.

:class:`OdometryBridge` wraps a :class:`~splam_filter.core.protocols.PerceptionSource` (a
:class:`~splam_filter.slam.session.SlamSession`) and changes only :meth:`~OdometryBridge.pose_estimate`:

* while the source has a pose it trusts, that pose (and it is remembered, with the wheel odometry of the
  same frame, as the last fix);
* while it has none (lost, re-initialising, the metric frame not trustworthy yet), the last fix moved by
  the wheel-odometry increment since it: ``fix (+) (odom_fix^-1 (+) odom_now)``;
* before the first fix, None (a navigator then uses wheel odometry itself).

This is the simplest SLAM + odometry fusion (a complementary switch, no covariances).

:class:`OdometryEkf` is the fusion the eval's ``odom`` / ``reloc-odom`` variants use (the paper's "+Odom"): an
extended Kalman filter on the planar pose ``(x, y, yaw)``.  Every frame it PREDICTS with the wheel-odometry
increment (body-frame ``(dx, dy, dyaw)``, noise growing with the distance driven and the angle turned:
:class:`FusionConfig`) and, when the wrapped source has a pose, UPDATES with it as a direct measurement of the
pose (``H = I``, noise ``slam_std_m`` / ``slam_std_rad``), unless the update fails the innovation gate: a SLAM
pose whose Mahalanobis distance from the prediction exceeds ``gate_chi2`` (chi-square, 3 degrees of freedom) is
rejected and counted (``rejected_frames``) -- the jump of a re-initialised map, or a pose running away with a
collapsing monocular scale, the two ways a SLAM that still "tracks" misleads a robot (own SLAM: the naive map1
runs of the ``odom`` variant drove into the divider with the switch above).  While rejected or lost the
estimate runs on odometry, its covariance growing, so a SLAM that comes back consistent is accepted again.
Perception (map points) and the tracking state are the wrapped source's, unchanged; the failure judgement of
the wrapped session is unaffected.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from splam_filter.core.errors import ConfigError
from splam_filter.core.protocols import PerceptionSource
from splam_filter.core.types import PerceptionState, Pose2D, TrackingState, wrap_angle

__all__ = ["FusionConfig", "OdometryBridge", "OdometryEkf"]


def _between(a: Pose2D, b: Pose2D) -> tuple[float, float, float]:
    """``a^-1 (+) b``: b in a's base frame (dx, dy, dyaw)."""
    c, s = math.cos(a.yaw), math.sin(a.yaw)
    dx, dy = b.x - a.x, b.y - a.y
    return c * dx + s * dy, -s * dx + c * dy, wrap_angle(b.yaw - a.yaw)


def _compose(a: Pose2D, d: tuple[float, float, float]) -> Pose2D:
    c, s = math.cos(a.yaw), math.sin(a.yaw)
    return Pose2D(a.x + c * d[0] - s * d[1], a.y + s * d[0] + c * d[1], wrap_angle(a.yaw + d[2]))


class _WrappedSource:
    """What a fusion passes through unchanged: the wrapped source's perception and tracking state."""

    source: PerceptionSource

    def perception(self) -> PerceptionState | None:
        return self.source.perception()

    def anchored_perception(self, world_from_base: Pose2D) -> PerceptionState | None:
        """The wrapped source's perception placed at a believed pose (``SlamSession.anchored_perception``), or None
        when it offers none."""
        anchor = getattr(self.source, "anchored_perception", None)
        return anchor(world_from_base) if callable(anchor) else None

    def unusable_reason(self) -> str | None:
        """The wrapped source's reason for serving no perception (``SlamSession.unusable_reason``), if it has one."""
        why = getattr(self.source, "unusable_reason", None)
        return why() if callable(why) else None

    @property
    def tracking_state(self) -> TrackingState:
        return self.source.tracking_state


class OdometryBridge(_WrappedSource):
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


@dataclass(frozen=True)
class FusionConfig:
    """Noise model of :class:`OdometryEkf`.

    * Odometry, per increment (variances add): along-track ``odom_std_per_sqrt_m^2 * d``, cross-track
      ``odom_lateral_std_per_sqrt_m^2 * d``, heading ``odom_yaw_std_per_sqrt_rad^2 * |dyaw| + odom_yaw_std_per_sqrt_m^2 * d``
      with ``d`` the distance driven.  Defaults: twice the simulated robot's odometry noise
      (:class:`~splam_filter.sim.robot.RobotConfig`: 0.02 m after 1 m, 0.02 rad per rad, 0.01 rad per m) --
      a filter does not know its robot's noise exactly, and an over-confident prediction would reject good
      SLAM poses.
    * SLAM pose: ``slam_std_m`` per axis, ``slam_std_rad`` in heading (a metric-frame SLAM pose at 320x240:
      own SLAM's ATE on the harmless reference drives is a few centimetres, docs/RESULTS.md).
    * ``gate_chi2``: the innovation gate (chi-square with 3 degrees of freedom; 11.34 = 99 %).  None: never gate.
    * ``initial_std_m`` / ``initial_std_rad``: the covariance at the first SLAM fix.
    * ``consistency_window_m``, ``max_scale_error``, ``max_window_yaw_error_rad``: the odometry-consistency
      check.  The innovation gate alone does not catch a monocular scale that collapses gradually: successive
      SLAM poses are not independent measurements, and an EKF that treats them so follows a pose running away
      a few millimetres per frame (tested: with the gate alone, 0.83 m off after 1.5 m at 1.6x scale).  So
      a SLAM pose is used only if SLAM's own displacement over the last ``consistency_window_m`` of wheel
      travel agrees with odometry's within ``max_scale_error`` (relative) and its heading change within
      ``max_window_yaw_error_rad``; otherwise it is rejected like a gated one.  Wheel odometry over half a
      metre is good to a few percent; a SLAM whose scale is off by a quarter over it is not a measurement.
      None (window): no check.
    """

    odom_std_per_sqrt_m: float = 0.04
    odom_lateral_std_per_sqrt_m: float = 0.02
    odom_yaw_std_per_sqrt_rad: float = 0.04
    odom_yaw_std_per_sqrt_m: float = 0.02
    slam_std_m: float = 0.05
    slam_std_rad: float = math.radians(2.0)
    gate_chi2: float | None = 11.34
    initial_std_m: float = 0.05
    initial_std_rad: float = math.radians(2.0)
    consistency_window_m: float | None = 0.5
    max_scale_error: float = 0.25
    max_window_yaw_error_rad: float = math.radians(5.0)

    def __post_init__(self) -> None:
        for name in ("odom_std_per_sqrt_m", "odom_lateral_std_per_sqrt_m", "odom_yaw_std_per_sqrt_rad",
                     "odom_yaw_std_per_sqrt_m", "slam_std_m", "slam_std_rad", "initial_std_m", "initial_std_rad",
                     "max_scale_error", "max_window_yaw_error_rad"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and v > 0):
                raise ConfigError(f"FusionConfig.{name} must be a finite number > 0, got {v!r}")
        g = self.gate_chi2
        if g is not None and (isinstance(g, bool) or not isinstance(g, (int, float)) or not (math.isfinite(g) and g > 0)):
            raise ConfigError(f"FusionConfig.gate_chi2 must be None (no gate) or a finite number > 0, got {g!r}")
        w = self.consistency_window_m
        if w is not None and (isinstance(w, bool) or not isinstance(w, (int, float)) or not (math.isfinite(w) and w > 0)):
            raise ConfigError(f"FusionConfig.consistency_window_m must be None (no check) or a number > 0, got {w!r}")


class OdometryEkf(_WrappedSource):
    """A perception source whose pose estimate is an EKF of wheel odometry and the wrapped source's pose
    (module docstring).  ``source``: the wrapped source.  ``rejected_frames`` / ``accepted_frames``: SLAM poses
    the gate rejected / used; ``bridged_frames``: frames since the last accepted SLAM pose (odometry only).
    ``covariance``: the current 3x3 covariance (None before the first fix)."""

    def __init__(self, source: PerceptionSource, config: FusionConfig | None = None) -> None:
        if not isinstance(source, PerceptionSource):
            raise TypeError(f"OdometryEkf wraps a PerceptionSource, got {type(source).__name__}")
        self.config = config or FusionConfig()
        if not isinstance(self.config, FusionConfig):
            raise TypeError(f"OdometryEkf needs a FusionConfig, got {type(self.config).__name__}")
        self.source = source
        self._x: np.ndarray | None = None
        self._P: np.ndarray | None = None
        self._odom: Pose2D | None = None
        self._travel = 0.0  # wheel distance driven since the start
        self._history: deque[tuple[float, Pose2D, Pose2D]] = deque()  # (travel, odometry, SLAM pose) per SLAM frame
        self.accepted_frames = self.rejected_frames = self.bridged_frames = 0
        self.inconsistent_frames = 0  # SLAM poses rejected by the odometry-consistency check

    @property
    def covariance(self) -> np.ndarray | None:
        return None if self._P is None else self._P.copy()

    def _predict(self, odom: Pose2D) -> None:
        c = self.config
        dx, dy, dth = _between(self._odom, odom)
        d = math.hypot(dx, dy)
        x, y, th = self._x
        ct, st = math.cos(th), math.sin(th)
        self._x = np.array([x + ct * dx - st * dy, y + st * dx + ct * dy, wrap_angle(th + dth)])
        F = np.array([[1.0, 0.0, -st * dx - ct * dy], [0.0, 1.0, ct * dx - st * dy], [0.0, 0.0, 1.0]])
        G = np.array([[ct, -st, 0.0], [st, ct, 0.0], [0.0, 0.0, 1.0]])  # body-frame noise into the world
        Qb = np.diag([c.odom_std_per_sqrt_m ** 2 * d, c.odom_lateral_std_per_sqrt_m ** 2 * d,
                      c.odom_yaw_std_per_sqrt_rad ** 2 * abs(dth) + c.odom_yaw_std_per_sqrt_m ** 2 * d])
        self._P = F @ self._P @ F.T + G @ Qb @ G.T

    def _update(self, z: Pose2D) -> bool:
        c = self.config
        R = np.diag([c.slam_std_m ** 2, c.slam_std_m ** 2, c.slam_std_rad ** 2])
        nu = np.array([z.x - self._x[0], z.y - self._x[1], wrap_angle(z.yaw - self._x[2])])
        S = self._P + R
        Si = np.linalg.inv(S)
        if c.gate_chi2 is not None and float(nu @ Si @ nu) > c.gate_chi2:
            return False
        K = self._P @ Si
        x = self._x + K @ nu
        self._x = np.array([x[0], x[1], wrap_angle(x[2])])
        I_K = np.eye(3) - K
        self._P = I_K @ self._P @ I_K.T + K @ R @ K.T  # Joseph form: stays symmetric positive definite
        return True

    def _consistent(self, odom: Pose2D, z: Pose2D) -> bool:
        """SLAM's displacement over the last window of wheel travel agrees with odometry's (FusionConfig)."""
        c = self.config
        if c.consistency_window_m is None:
            return True
        self._history.append((self._travel, odom, z))
        while len(self._history) > 1 and self._travel - self._history[1][0] >= c.consistency_window_m:
            self._history.popleft()  # keep the newest entry at least one window back
        t0, o0, z0 = self._history[0]
        if self._travel - t0 < c.consistency_window_m:
            return True  # not a window of travel yet: nothing to compare
        do = math.hypot(odom.x - o0.x, odom.y - o0.y)
        dz = math.hypot(z.x - z0.x, z.y - z0.y)
        yaw_err = abs(wrap_angle((z.yaw - z0.yaw) - (odom.yaw - o0.yaw)))
        if do > 0.5 * c.consistency_window_m and abs(dz / do - 1.0) > c.max_scale_error:
            return False
        return yaw_err <= c.max_window_yaw_error_rad

    def feed(self, frame: Any):
        out = self.source.feed(frame)
        odom = frame.odometry
        if self._odom is not None:
            self._travel += math.hypot(odom.x - self._odom.x, odom.y - self._odom.y)
        z = self.source.pose_estimate()
        if z is not None and not self._consistent(odom, z):
            self.inconsistent_frames += 1
            self.rejected_frames += 1
            z = None
        if self._x is None:
            if z is not None:  # the first fix starts the filter
                c = self.config
                self._x = np.array([z.x, z.y, z.yaw])
                self._P = np.diag([c.initial_std_m ** 2, c.initial_std_m ** 2, c.initial_std_rad ** 2])
                self.accepted_frames += 1
                self.bridged_frames = 0
        else:
            self._predict(odom)
            if z is not None and self._update(z):
                self.accepted_frames += 1
                self.bridged_frames = 0
            else:
                self.rejected_frames += int(z is not None)
                self.bridged_frames += 1
        self._odom = odom
        return out

    def pose_estimate(self) -> Pose2D | None:
        if self._x is None:
            return None
        return Pose2D(float(self._x[0]), float(self._x[1]), float(self._x[2]))

    def stats(self) -> dict[str, int]:
        """Frame counts: SLAM poses used, rejected (gate or consistency), rejected as inconsistent with odometry."""
        return {"accepted_frames": self.accepted_frames, "rejected_frames": self.rejected_frames,
                "inconsistent_frames": self.inconsistent_frames}

    def __repr__(self) -> str:
        return f"OdometryEkf<{self.source!r}>"
