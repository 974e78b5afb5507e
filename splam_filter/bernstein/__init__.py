"""Bernstein-polynomial (Bezier) trajectory generator, optimised with casadi/IPOPT.

``BernsteinPlanner(BernsteinConfig()).plan(request)`` for one curve;
``plan_through(start, waypoints, goal, grid)`` for a G1 chain through
waypoints supplied by a global planner.
"""

from splam_filter.bernstein.config import BernsteinConfig
from splam_filter.bernstein.planner import BernsteinCurve, BernsteinPlanner

__all__ = ["BernsteinConfig", "BernsteinPlanner", "BernsteinCurve"]
