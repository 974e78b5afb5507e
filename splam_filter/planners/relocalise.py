"""``Relocalise<inner>``: after SLAM loses tracking, drive back to face a previously seen part of the map.

The paper's "+Reloc" runs: "when a failure occurs, the robot is given a goal facing a previously visible
scene, thus allowing relocalisation ... only 2 relocalisation attempts".  Like Nav2's rotation-shim
controller, :class:`RelocalisationShim` wraps a generator and takes over only while its condition holds:

* every request with a perception state (SLAM tracking, metric frame trustworthy: `SlamSession.usable`) records its start pose as a
  well-tracked pose, then the inner generator plans as usual (its plan passes unchanged);
* a request WITHOUT a perception state after at least one with one (SLAM lost it, or its metric frame went bad) -- while attempts remain
  (``max_attempts``, 2 as in the paper) -- gets the shim's own plan instead: turn so the back points at the
  most recent well-tracked pose at least ``min_backtrack_m`` away, drive backwards to it, and turn to its
  heading, so the camera sees what it saw when SLAM last tracked.  The plan commits the robot to the whole
  manoeuvre (``Plan.commit``); its ``info["relocalisation"]`` and a ``text`` event say what was done;
* a manoeuvre whose straight segment would touch an obstacle of the request's grid is not tried (the
  inner generator plans instead; the skipped attempt is counted in :attr:`skipped`), nor one that would end
  where the robot already is: every well-tracked pose closer than ``min_backtrack_m`` and the heading within
  10 deg (a Table 1 run spent its second attempt on a 0.03 m "drive").

The start poses are the navigator's believed poses (SLAM bridged by odometry in the ``reloc-odom``
variant), so the robot drives back by odometry while SLAM is lost.  Motion profile: rest-to-rest smoothstep
pieces within ``max_speed_mps`` / ``max_turn_rate_radps`` and their accelerations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from splam_filter.core.errors import CommitmentError, ConfigError, PlanningError
from splam_filter.core.events import EventHub, Kinds, emit
from splam_filter.core.robot import ROBOT_RADIUS_M
from splam_filter.core.types import Commitment, OccupancyGrid, Plan, PlanningRequest, Pose2D, Trajectory, wrap_angle
from splam_filter.core.wrapper import GeneratorWrapper
from splam_filter.planners._common import smoothstep_fractions

__all__ = ["RelocalisationConfig", "RelocalisationShim"]


@dataclass(frozen=True)
class RelocalisationConfig:
    """``max_attempts``: manoeuvres per run (2, the paper's).  ``min_backtrack_m``: drive back at least this far
    (0.5 m).  Speeds and accelerations of the manoeuvre (within the simulated robot's limits); ``sample_dt_s``;
    ``robot_radius_m`` for the collision check on the request's grid."""

    max_attempts: int = 2
    min_backtrack_m: float = 0.5
    max_speed_mps: float = 0.15
    max_accel_mps2: float = 0.5
    max_turn_rate_radps: float = 0.4
    max_angular_accel_radps2: float = 1.5
    sample_dt_s: float = 0.05
    robot_radius_m: float = ROBOT_RADIUS_M

    def __post_init__(self) -> None:
        if not (isinstance(self.max_attempts, int) and self.max_attempts >= 0):
            raise ConfigError(f"RelocalisationConfig.max_attempts must be an int >= 0, got {self.max_attempts!r}")
        for name in ("min_backtrack_m", "max_speed_mps", "max_accel_mps2", "max_turn_rate_radps",
                     "max_angular_accel_radps2", "sample_dt_s", "robot_radius_m"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 or \
                    (v == 0 and name != "min_backtrack_m"):
                raise ConfigError(f"RelocalisationConfig.{name} must be a finite number > 0, got {v!r}")


class RelocalisationShim(GeneratorWrapper):
    """``Relocalise<inner>``: module docstring.  :attr:`attempts`: manoeuvres planned this run; :meth:`reset`
    forgets the run (a fresh shim per run is simplest)."""

    wrapper_name = "Relocalise"

    def __init__(self, inner, config: RelocalisationConfig | None = None, *, hub: EventHub | None = None) -> None:
        super().__init__(inner, hub=hub)
        config = config or RelocalisationConfig()
        if not isinstance(config, RelocalisationConfig):
            raise TypeError(f"RelocalisationShim needs a RelocalisationConfig, got {type(config).__name__}")
        self.config = config
        self.reset()

    def reset(self) -> None:
        self.tracked: list[Pose2D] = []
        self.attempts = 0
        self.skipped = 0
        self.manoeuvres: list[dict] = []

    def plan(self, request: PlanningRequest) -> Plan:
        if request.perception is not None:
            self.tracked.append(request.start)
        elif self.tracked and self.attempts < self.config.max_attempts:
            plan = self._relocalise(request)
            if plan is not None:
                return plan
        inner = self.call_inner(request)
        return self.wrap_plan(inner, inner.trajectory)

    def carry_commitment(self, inner_plan: Plan, new_trajectory: Trajectory) -> Commitment | None:
        raise CommitmentError("Relocalise passes the inner plan unchanged; it never re-times it", generator=repr(self))

    # ------------------------------------------------------------ the manoeuvre
    def _target(self, start: Pose2D) -> Pose2D:
        for p in reversed(self.tracked):
            if math.hypot(p.x - start.x, p.y - start.y) >= self.config.min_backtrack_m:
                return p
        return self.tracked[0]

    def manoeuvre(self, start: Pose2D, target: Pose2D, t0: float = 0.0) -> Trajectory:
        """Turn the back towards ``target``, drive backwards to it, turn to its heading (rest to rest)."""
        c = self.config
        dx, dy = target.x - start.x, target.y - start.y
        dist = math.hypot(dx, dy)
        yaw_back = wrap_angle(math.atan2(dy, dx) + math.pi) if dist > 1e-6 else start.yaw
        ts, poses, dirs = [np.array([t0])], [np.array([[start.x, start.y, start.yaw]])], [-1]
        t, x, y, yaw = t0, start.x, start.y, start.yaw

        def turn(to: float) -> None:
            nonlocal t, yaw
            d = wrap_angle(to - yaw)
            if abs(d) < 1e-6:
                return
            f, T = smoothstep_fractions(abs(d), c.max_turn_rate_radps, c.max_angular_accel_radps2, c.sample_dt_s)
            ts.append(t + np.linspace(0.0, T, len(f))[1:])
            poses.append(np.column_stack([np.full(len(f) - 1, x), np.full(len(f) - 1, y), yaw + d * f[1:]]))
            dirs.extend([-1] * (len(f) - 1))
            t, yaw = t + T, yaw + d

        turn(yaw_back)
        if dist > 1e-6:
            f, T = smoothstep_fractions(dist, c.max_speed_mps, c.max_accel_mps2, c.sample_dt_s)
            ts.append(t + np.linspace(0.0, T, len(f))[1:])
            poses.append(np.column_stack([x + dx * f[1:], y + dy * f[1:], np.full(len(f) - 1, yaw)]))
            dirs.extend([-1] * (len(f) - 1))
            t, x, y = t + T, target.x, target.y
        turn(target.yaw)
        P = np.vstack(poses)
        P[:, 2] = (P[:, 2] + math.pi) % (2.0 * math.pi) - math.pi
        return Trajectory(np.concatenate(ts), P, np.array(dirs, dtype=np.int8))

    def _clear(self, world, start: Pose2D, target: Pose2D) -> bool:
        if not isinstance(world, OccupancyGrid):
            return True
        from splam_filter.planners._common import check_pose_valid

        n = max(2, int(math.ceil(math.hypot(target.x - start.x, target.y - start.y) / 0.05)) + 1)
        for s in np.linspace(0.0, 1.0, n)[1:]:
            try:
                check_pose_valid(world, (start.x + s * (target.x - start.x), start.y + s * (target.y - start.y)),
                                 self.config.robot_radius_m, "goal")
            except PlanningError:
                return False
        return True

    def _relocalise(self, request: PlanningRequest) -> Plan | None:
        start = request.start
        target = self._target(start)
        if (math.hypot(target.x - start.x, target.y - start.y) < self.config.min_backtrack_m
                and abs(wrap_angle(target.yaw - start.yaw)) < math.radians(10.0)):
            self.skipped += 1  # already where SLAM last tracked, facing the same way: nothing to drive back to
            return None
        if not self._clear(request.world, start, target):
            self.skipped += 1
            return None
        self.attempts += 1
        traj = self.manoeuvre(start, target)
        length = float(traj.arc_length_m()[-1])
        info = {"attempt": self.attempts, "from": [start.x, start.y, start.yaw],
                "to": [target.x, target.y, target.yaw], "length_m": length}
        self.manoeuvres.append(info)
        me = repr(self)
        emit(self.hub, Kinds.TEXT, float(traj.t_s[0]), level="warn",
             text=f"relocalisation attempt {self.attempts}/{self.config.max_attempts}: back {length:.2f} m to "
                  f"({target.x:.2f}, {target.y:.2f}) facing {math.degrees(target.yaw):.0f} deg")
        emit(self.hub, Kinds.PLAN, float(traj.t_s[0]), generator=me, trajectory=traj)
        commit = Commitment(len(traj) - 1, length, me, f"relocalisation attempt {self.attempts}")
        return Plan(traj, me, (), commit, {"relocalisation": info})
