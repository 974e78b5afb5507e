"""Online costmap from planar range scans."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.core.types import Pose2D
from splam_filter.planners.costmap import CostmapConfig, OnlineCostmap


def wall_scan(x_wall: float, n: int = 61, fov: float = math.radians(60)):
    """Ranges from the origin (yaw 0) to a wall at x = x_wall."""
    a = np.linspace(-fov / 2, fov / 2, n)
    return a, x_wall / np.cos(a)


CFG = CostmapConfig(resolution_m=0.1, origin_xy=(-5.0, -5.0), width_m=10.0, height_m=10.0, max_range_m=4.0)


def test_starts_all_unknown():
    g = OnlineCostmap(CFG).grid()
    assert g.shape == (100, 100)
    assert g.unknown.all() and not g.occupied.any()


def test_wall_hit_is_marked_and_beam_cells_are_free_and_the_rest_unknown():
    cm = OnlineCostmap(CFG)
    a, r = wall_scan(2.0)
    cm.integrate(Pose2D(0.0, 0.0, 0.0), a, r)
    g = cm.grid()
    assert g.is_occupied(np.array([[2.02, 0.0]]))[0]
    row, col = g.world_to_cell(np.array([2.02, 0.0]))
    assert not g.unknown[row, col]
    # along the beam: free and observed
    row, col = g.world_to_cell(np.array([1.0, 0.0]))
    assert not g.occupied[row, col] and not g.unknown[row, col]
    # behind the wall and behind the sensor: never observed
    for p in ([3.0, 0.0], [-1.0, 0.0]):
        row, col = g.world_to_cell(np.array(p))
        assert g.unknown[row, col] and not g.occupied[row, col]


def test_max_range_beams_clear_but_do_not_mark():
    cm = OnlineCostmap(CFG)
    cm.integrate((0.0, 0.0, math.pi / 2), np.array([0.0]), np.array([np.inf]))
    g = cm.grid()
    assert not g.occupied.any()
    row, col = g.world_to_cell(np.array([0.0, 3.5]))
    assert not g.unknown[row, col]
    row, col = g.world_to_cell(np.array([0.0, 4.5]))
    assert g.unknown[row, col]


def test_log_odds_clearing_frees_a_cleared_obstacle_after_repeated_misses():
    cm = OnlineCostmap(dataclasses.replace(CFG, clearing="log_odds"))
    a, r = wall_scan(2.0, n=5, fov=0.2)
    cm.integrate((0.0, 0.0, 0.0), a, r)
    for _ in range(2):  # 0.85 - 2 * 0.4 > 0: still occupied
        cm.integrate((0.0, 0.0, 0.0), a, np.full_like(r, 3.5))
    assert cm.grid().is_occupied(np.array([[2.02, 0.0]]))[0]
    cm.integrate((0.0, 0.0, 0.0), a, np.full_like(r, 3.5))
    assert not cm.grid().is_occupied(np.array([[2.02, 0.0]]))[0]


def test_raytrace_clearing_frees_a_stale_obstacle_at_the_next_scan_that_sees_through_it():
    """Nav2's obstacle layer: a cell marked many times (a wall seen at a drifting believed pose) is cleared by one
    later beam that passes through it, and a cell hit in the same scan stays marked."""
    cm = OnlineCostmap(CFG)  # clearing="raytrace" by default
    a, r = wall_scan(2.0, n=5, fov=0.2)
    for _ in range(6):  # saturated: log-odds clearing would need ~9 passes
        cm.integrate((0.0, 0.0, 0.0), a, r)
    stale = np.array([[2.02, 0.0]])
    assert cm.grid().is_occupied(stale)[0]
    cm.integrate((0.0, 0.0, 0.0), a, np.full_like(r, 3.5))  # the wall is not there: beams pass through its cells
    g = cm.grid()
    assert not g.is_occupied(stale)[0]
    row, col = g.world_to_cell(stale[0])
    assert not g.unknown[row, col]  # observed free, not forgotten
    assert g.is_occupied(np.array([[3.52, 0.0]]))[0]  # the new hit is marked at once
    # one hit marks a cell that was seen free many times before
    cm2 = OnlineCostmap(CFG)
    for _ in range(5):
        cm2.integrate((0.0, 0.0, 0.0), a, np.full_like(r, 3.5))
    cm2.integrate((0.0, 0.0, 0.0), a, r)
    assert cm2.grid().is_occupied(stale)[0]


def test_inflation_dilates_hits():
    cfg = CostmapConfig(resolution_m=0.1, origin_xy=(-5.0, -5.0), width_m=10.0, height_m=10.0, inflation_radius_m=0.3)
    cm = OnlineCostmap(cfg)
    cm.integrate((0.0, 0.0, 0.0), np.array([0.0]), np.array([2.0]))
    g = cm.grid()
    assert g.is_occupied(np.array([[2.05, 0.25]]))[0]
    assert not g.is_occupied(np.array([[2.05, 0.6]]))[0]


def test_bad_inputs_are_rejected():
    with pytest.raises(ConfigError):
        CostmapConfig(resolution_m=0.0)
    with pytest.raises(ConfigError):
        CostmapConfig(clearing="sometimes")
    cm = OnlineCostmap(CFG)
    with pytest.raises(InvalidInputError):
        cm.integrate((0.0, 0.0, 0.0), np.zeros(3), np.zeros(2))
    with pytest.raises(InvalidInputError):
        cm.integrate((0.0, np.nan, 0.0), np.zeros(1), np.ones(1))
