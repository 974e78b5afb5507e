"""Configuration of the TEB-like local optimiser."""

from __future__ import annotations

import math
from dataclasses import dataclass

from splam_filter.core.errors import ConfigError

__all__ = ["TebConfig"]


@dataclass(frozen=True)
class TebConfig:
    """Timed-elastic-band optimiser settings (metres, radians, seconds).

    Robot limits and weights follow teb_local_planner's defaults
    (``teb_config.h``) unless noted:

    * ``n_poses``: poses in the band, start and horizon end included (20).
      teb resizes its band to keep dt near ``dt_ref``; here the number is
      fixed so the NLP is built once and warm-started (dt adapts instead).
    * ``dt_ref``: reference time step for the initial guess (0.3 s, teb).
    * ``dt_min``/``dt_max``: bounds on each time interval (0.01 s / 3 s).
    * ``max_vel_x`` 0.4 m/s, ``max_vel_x_backwards`` 0.2 m/s, ``max_vel_theta``
      0.3 rad/s, ``acc_lim_x`` 0.5 m/s^2, ``acc_lim_theta`` 0.5 rad/s^2 (teb).
    * ``min_turning_radius_m``: 0 for a differential drive (teb); > 0 adds
      the car-like turning-radius constraint.
    * ``min_obstacle_dist_m``: clearance from obstacle points (0.3 m; teb's
      0.5 m is for its own robots: use robot radius + margin).
      ``inflation_dist_m``: a weak buffer beyond it (0.45 m).
    * Weights (teb): ``weight_kinematics_nh`` 1000,
      ``weight_kinematics_forward_drive`` 1, ``weight_kinematics_turning_radius`` 1
      (unused: the radius is a hard constraint here), ``weight_optimaltime`` 1,
      ``weight_obstacle`` 50, ``weight_inflation`` 0.1;
      ``weight_goal`` 100 (ours: soft attraction when ``goal_fixed`` is False).
    * ``penalty_epsilon``: safety margin added to the obstacle penalty (0.05 m, teb).
    * ``obstacles_per_pose``: nearest obstacle points attached to each pose (6);
      ``obstacle_cutoff_m``: farther points are ignored (1.5 m).
    * ``goal_fixed``: the horizon end pose is a hard constraint (True) or
      softly attracted (False).
    * IPOPT: ``ipopt_max_iter`` 200, ``ipopt_tol`` 1e-4,
      ``ipopt_acceptable_tol`` 1e-3, ``feasibility_tol`` 1e-4 (constraint
      violation at which a non-converged IPOPT exit is still accepted).

    Differences from teb_local_planner (g2o, unconstrained least squares):
    velocity, acceleration and turning-radius limits are hard IPOPT
    constraints here (teb penalises them with weights 2/1/1); the
    non-holonomic, forward-drive, time and obstacle terms are weighted
    squared penalties exactly as teb's edges.
    """

    n_poses: int = 20
    dt_ref: float = 0.3
    dt_min: float = 0.01
    dt_max: float = 3.0
    max_vel_x: float = 0.4
    max_vel_x_backwards: float = 0.2
    max_vel_theta: float = 0.3
    acc_lim_x: float = 0.5
    acc_lim_theta: float = 0.5
    min_turning_radius_m: float = 0.0
    min_obstacle_dist_m: float = 0.3
    inflation_dist_m: float = 0.45
    weight_kinematics_nh: float = 1000.0
    weight_kinematics_forward_drive: float = 1.0
    weight_kinematics_turning_radius: float = 1.0
    weight_optimaltime: float = 1.0
    weight_obstacle: float = 50.0
    weight_inflation: float = 0.1
    weight_goal: float = 100.0
    penalty_epsilon: float = 0.05
    obstacles_per_pose: int = 6
    obstacle_cutoff_m: float = 1.5
    goal_fixed: bool = True
    ipopt_max_iter: int = 200
    ipopt_tol: float = 1e-4
    ipopt_acceptable_tol: float = 1e-3
    feasibility_tol: float = 1e-4

    def __post_init__(self) -> None:
        if not (isinstance(self.n_poses, int) and 3 <= self.n_poses <= 200):
            raise ConfigError(f"TebConfig.n_poses must be an int in [3, 200], got {self.n_poses!r}")
        if not (isinstance(self.obstacles_per_pose, int) and 0 <= self.obstacles_per_pose <= 50):
            raise ConfigError(f"TebConfig.obstacles_per_pose must be an int in [0, 50], got {self.obstacles_per_pose!r}")
        if not (isinstance(self.ipopt_max_iter, int) and self.ipopt_max_iter >= 1):
            raise ConfigError(f"TebConfig.ipopt_max_iter must be an int >= 1, got {self.ipopt_max_iter!r}")
        positive = (
            "dt_ref", "dt_min", "dt_max", "max_vel_x", "max_vel_x_backwards", "max_vel_theta", "acc_lim_x",
            "acc_lim_theta", "obstacle_cutoff_m", "ipopt_tol", "ipopt_acceptable_tol", "feasibility_tol",
        )
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"TebConfig.{name} must be a finite number > 0, got {v!r}")
        non_negative = (
            "min_turning_radius_m", "min_obstacle_dist_m", "inflation_dist_m", "weight_kinematics_nh",
            "weight_kinematics_forward_drive", "weight_kinematics_turning_radius", "weight_optimaltime",
            "weight_obstacle", "weight_inflation", "weight_goal", "penalty_epsilon",
        )
        for name in non_negative:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"TebConfig.{name} must be a finite number >= 0, got {v!r}")
        if self.dt_min >= self.dt_max:
            raise ConfigError(f"TebConfig.dt_min ({self.dt_min}) must be < dt_max ({self.dt_max})")
        if not (self.dt_min <= self.dt_ref <= self.dt_max):
            raise ConfigError("TebConfig.dt_ref must lie in [dt_min, dt_max]")
