"""A TEB-like local optimiser (timed elastic band, casadi + IPOPT)."""

from splam_filter.teb.config import TebConfig
from splam_filter.teb.optimizer import TebOptimizer, TebResult, obstacle_points_from_grid

__all__ = ["TebConfig", "TebOptimizer", "TebResult", "obstacle_points_from_grid"]
