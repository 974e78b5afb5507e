"""Configuration of the Bernstein-curve planner."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from splam_filter.core.errors import ConfigError
from splam_filter.core.robot import ROBOT_RADIUS_M

_DIRECTIONS = ("forward", "backward", "auto")


@dataclass(frozen=True)
class BernsteinConfig:
    """Frozen, validated settings of :class:`~splam_filter.bernstein.BernsteinPlanner`.

    The paper (Prasad et al. 2018) uses Bernstein curves (Gopalakrishnan et
    al. 2014) as one trajectory generator but gives none of their parameters;
    these defaults suit a small indoor robot (0.18 m radius, 0.5 m turning
    radius, 0.3 m/s) in rooms of a few metres.

    Geometry
      * ``degree``: Bezier degree per segment (>= 4; 7 is the usual choice).
      * ``max_curvature_per_m``: curvature bound, 1 / minimum turning radius.
      * ``robot_radius_m``: the robot's bounding circle (:data:`~splam_filter.core.robot.ROBOT_RADIUS_M`).
      * ``clearance_margin_m``: added to the radius inside the optimisation
        (the final dense check uses the bare radius, so the margin absorbs
        sampling and distance-field interpolation errors).  0.10 m: radius +
        margin stays the 0.28 m the solver was tuned with when the radius was
        a rounded-up 0.2 m (the real body is 0.18 m).
      * ``curvature_safety``: the NLP bounds curvature by
        ``(1 - curvature_safety) * max_curvature_per_m``; the dense check
        then enforces ``max_curvature_per_m`` exactly.
      * ``n_samples``: constraint sample points per segment (curvature and
        clearance; refined once to twice as many if the dense check fails).
      * ``check_samples``: dense-check points per segment after solving.
      * ``min_speed_ratio``: lower bound on the parametric speed ``|B'(t)|``
        as a fraction of the segment's chord (prevents hidden kinks where
        ``B'`` vanishes).
    Objective
      * ``smoothness_weight``: weight of ``int |B''|^2`` (normalised).
      * ``jerk_weight``: weight of ``int |B'''|^2`` (normalised).
      * ``length_weight``: weight of ``int |B'|^2`` (a length proxy).
    IPOPT
      * ``max_iter``, ``tol``, ``print_level`` (0 = silent), ``mu_strategy``
        (``"adaptive"`` or ``"monotone"``; adaptive needed fewer iterations on
        typical requests here).
    Obstacles
      * ``field_cells``: the distance field is resampled on a fixed
        ``field_cells x field_cells`` window around start, waypoints and goal
        so one NLP (built once) serves every grid.
      * ``window_pad_m``: the window extends this far (at least) beyond the
        bounding box of start, waypoints and goal; the curve stays inside it.
      * ``guess_offsets``: lateral offsets of the initial guesses as
        fractions of the start-goal distance, tried in order of their
        cheap collision cost until one solves (deterministic multi-start).
    Direction
      * ``direction``: ``"forward"``, ``"backward"`` or ``"auto"`` (backward
        when the goal lies behind the robot and within ``auto_backward_max_m``).
      * ``use_goal_yaw``: honour ``Goal.yaw`` when the goal has one.
    Timing
      * ``speed_mps``, ``yaw_rate_max_radps``, ``curvature_slowdown_m`` (see
        :func:`~splam_filter.planners._common.timed_by_constant_speed`),
        ``sample_step_m`` (arc-length spacing of the output samples).
    Warm start
      * ``warm_start``: reuse the previous primal and dual solution
        (``warm_start_init_point=yes``) when the new request has the same
        structure and the same grid object, and start and goal moved by at
        most ``warm_start_max_shift_m``.
    """

    degree: int = 7
    max_curvature_per_m: float = 2.0
    robot_radius_m: float = ROBOT_RADIUS_M
    clearance_margin_m: float = 0.10
    curvature_safety: float = 0.05
    n_samples: int = 20
    check_samples: int = 400
    min_speed_ratio: float = 0.1
    smoothness_weight: float = 1.0
    jerk_weight: float = 0.0
    length_weight: float = 1.0
    max_iter: int = 150
    tol: float = 1e-6
    print_level: int = 0
    mu_strategy: str = "adaptive"
    field_cells: int = 64
    window_pad_m: float = 1.5
    guess_offsets: tuple[float, ...] = (0.0, 0.4, -0.4, 0.8, -0.8)
    direction: str = "auto"
    auto_backward_max_m: float = 1.5
    use_goal_yaw: bool = True
    speed_mps: float = 0.3
    yaw_rate_max_radps: float = 0.5
    curvature_slowdown_m: float = 0.0
    sample_step_m: float = 0.05
    warm_start: bool = True
    warm_start_max_shift_m: float = 0.3

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> None:
            raise ConfigError(f"BernsteinConfig.{name}={getattr(self, name)!r}: {why}")

        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v):
                bad(f.name, "must be finite")
        if not isinstance(self.degree, int) or not 4 <= self.degree <= 15:
            bad("degree", "must be an int in [4, 15] (start and goal tangents need 2 control points each)")
        for name in ("max_curvature_per_m", "speed_mps", "yaw_rate_max_radps", "sample_step_m", "tol", "window_pad_m"):
            if not getattr(self, name) > 0:
                bad(name, "must be > 0")
        for name in ("robot_radius_m", "clearance_margin_m", "curvature_slowdown_m", "warm_start_max_shift_m",
                     "smoothness_weight", "jerk_weight", "length_weight", "auto_backward_max_m"):
            if not getattr(self, name) >= 0:
                bad(name, "must be >= 0")
        if self.smoothness_weight + self.jerk_weight + self.length_weight <= 0:
            bad("length_weight", "at least one objective weight must be > 0")
        if not 0 <= self.curvature_safety < 0.5:
            bad("curvature_safety", "must be in [0, 0.5)")
        if not 0 < self.min_speed_ratio < 1:
            bad("min_speed_ratio", "must be in (0, 1)")
        for name, lo in (("n_samples", 4), ("check_samples", 20), ("max_iter", 1), ("field_cells", 8)):
            v = getattr(self, name)
            if not isinstance(v, int) or v < lo:
                bad(name, f"must be an int >= {lo}")
        if not isinstance(self.print_level, int) or not 0 <= self.print_level <= 12:
            bad("print_level", "must be an int in [0, 12]")
        if self.mu_strategy not in ("adaptive", "monotone"):
            bad("mu_strategy", "must be 'adaptive' or 'monotone'")
        if self.direction not in _DIRECTIONS:
            bad("direction", f"must be one of {_DIRECTIONS}")
        if not isinstance(self.guess_offsets, tuple) or not self.guess_offsets:
            bad("guess_offsets", "must be a non-empty tuple of floats")
        if not all(isinstance(o, (int, float)) and math.isfinite(o) for o in self.guess_offsets):
            bad("guess_offsets", "entries must be finite numbers")
