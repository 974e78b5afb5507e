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


# ------------------------------------------------------------ ObstacleLayer: a scan laid over the known grid
def _known_wall(x_wall: float):
    """A known 10 m x 10 m grid (0.1 m cells) with a wall column at x = x_wall and a free rest."""
    from splam_filter.core.types import OccupancyGrid

    occ = np.zeros((100, 100), dtype=bool)
    occ[:, int((x_wall + 5.0) / 0.1)] = True
    return OccupancyGrid(occ, 0.1, (-5.0, -5.0))


def test_obstacle_layer_puts_what_the_scan_sees_where_it_is_relative_to_the_believed_pose():
    from splam_filter.planners.costmap import ObstacleLayer

    known = _known_wall(2.05)  # the known wall, drawn in the believed frame: 0.3 m off
    a, r = wall_scan(2.35, n=121)  # what is there: the sensor sees the wall 2.35 m ahead of the believed pose
    g = ObstacleLayer().over(known, Pose2D(0.0, 0.0, 0.0), a, r, 4.0)
    assert g.shape == known.shape and g.resolution_m == known.resolution_m and g.origin_xy == known.origin_xy
    assert g.is_occupied([[2.38, 0.0]])[0]  # the hit
    assert not g.is_occupied([[2.05, 0.0]])[0]  # seen through: the known cell is cleared
    assert g.is_occupied([[2.05, 4.5]])[0]  # outside the 60 deg field of view: the known grid's value
    kept = ObstacleLayer(clear_static=False).over(known, Pose2D(0.0, 0.0, 0.0), a, r, 4.0)
    assert kept.is_occupied([[2.05, 0.0]])[0] and kept.is_occupied([[2.38, 0.0]])[0]  # Nav2's max of the layers
    # nothing within range: the beams clear up to max range, nothing is marked
    empty = ObstacleLayer().over(known, Pose2D(0.0, 0.0, 0.0), a, np.full_like(a, np.inf), 4.0)
    assert not empty.is_occupied([[2.05, 0.0], [2.38, 0.0]]).any()


def test_obstacle_layer_keeps_unknown_only_where_the_scan_did_not_look_and_refuses_bad_input():
    from splam_filter.core.types import OccupancyGrid
    from splam_filter.planners.costmap import ObstacleLayer

    known = _known_wall(2.05)
    unknown = OccupancyGrid(known.occupied, 0.1, known.origin_xy, unknown=np.ones(known.shape, dtype=bool) & ~known.occupied)
    a, r = wall_scan(2.35)
    g = ObstacleLayer().over(unknown, Pose2D(0.0, 0.0, 0.0), a, r, 4.0)
    assert not g.unknown[g.world_to_cell([[1.0, 0.0]])].any() and g.unknown[g.world_to_cell([[-3.0, -3.0]])].all()
    with pytest.raises(InvalidInputError, match="OccupancyGrid"):
        ObstacleLayer().over(np.zeros((10, 10)), Pose2D(0.0, 0.0, 0.0), a, r, 4.0)
    with pytest.raises(InvalidInputError, match="finite"):
        ObstacleLayer().over(known, (0.0, float("nan"), 0.0), a, r, 4.0)
    with pytest.raises(ConfigError, match="clear_static"):
        ObstacleLayer(clear_static=1)


def test_obstacle_layer_observes_the_whole_fan_between_beams_not_only_the_beams():
    """One beam per degree is 7 cm apart 4 m out, more than a 5 cm cell: the polygon of the beam ends is
    observed, so a known ring drawn 4 m out in the believed frame is cleared in every cell, not left dotted."""
    from splam_filter.core.types import OccupancyGrid
    from splam_filter.planners.costmap import ObstacleLayer

    res = 0.05
    n = int(12.0 / res)
    xs = -6.0 + (np.arange(n) + 0.5) * res
    X, Y = np.meshgrid(xs, xs)
    ring = np.abs(np.hypot(X, Y) - 4.0) < 0.03
    known = OccupancyGrid(ring, res, (-6.0, -6.0))
    a = np.arange(360) * (2.0 * math.pi / 360)
    g = ObstacleLayer().over(known, Pose2D(0.0, 0.0, 0.3), a, np.full(360, 5.0), 6.0)
    assert ring.sum() > 100 and not (g.occupied & ring).any()
    assert g.occupied[np.abs(np.hypot(X, Y) - 5.0) < 0.03].mean() > 0.3  # the hits, one cell per beam
    # a 90 deg field of view: the fan from the sensor, the ring outside it kept
    a90 = np.linspace(-math.pi / 4, math.pi / 4, 91)
    g90 = ObstacleLayer().over(known, Pose2D(0.0, 0.0, 0.0), a90, np.full(91, np.inf), 6.0)
    ahead = ring & (X > 0) & (np.abs(Y) < 0.9 * X)
    assert ahead.any() and not (g90.occupied & ahead).any() and g90.occupied[ring & (X < 0)].all()
