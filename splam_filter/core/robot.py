"""The robot's footprint: ONE source for its radius (imports nothing heavy).

The simulated robot is a disc of radius :data:`ROBOT_RADIUS_M` = 0.18 m: the MuJoCo body
(:class:`~splam_filter.sim.world.WorldConfig` ``robot_radius_m``, a cylinder of that radius)
and the collision checker of :class:`~splam_filter.sim.robot.DiffDriveRobot` use it, map files
validate starts and goals against it, and the planners (Informed RRT*, Bernstein), the recovery
arcs and the learning action set plan with it by default.  Safety margins are separate, named
fields of each planner (``clearance_margin_m``, ``min_clearance_m``), never a larger radius.

The robot's motion limits live in one place too: :class:`~splam_filter.sim.robot.RobotConfig`
(planners are configured with their own, slower operating speeds, which must stay within them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from splam_filter.core.errors import ConfigError

#: radius (m) of the robot's footprint disc: the MuJoCo body (a TurtleBot-sized cylinder)
ROBOT_RADIUS_M = 0.18


@dataclass(frozen=True)
class RobotGeometry:
    """The robot's footprint as planners see it: a disc of ``radius_m`` (default :data:`ROBOT_RADIUS_M`)."""

    radius_m: float = ROBOT_RADIUS_M

    def __post_init__(self) -> None:
        v = self.radius_m
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not 0 < v <= 2.0:
            raise ConfigError(f"RobotGeometry.radius_m must be a number in (0, 2] m, got {v!r}")


__all__ = ["ROBOT_RADIUS_M", "RobotGeometry"]
