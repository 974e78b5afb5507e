"""Tests of the shared planner helpers (validity, distance field, path helpers)."""

import math

import numpy as np
import pytest

from splam_filter.core.errors import GoalInvalidError, InvalidInputError, StartInvalidError
from splam_filter.core.types import OccupancyGrid
from splam_filter.planners._common import (
    DistanceField,
    check_pose_valid,
    cusp_segments,
    motion_directions,
    resample_by_arc_length,
    timed_by_constant_speed,
    yaw_from_tangent,
)


def _grid_with_block(res=0.1):
    occ = np.zeros((40, 60), dtype=bool)  # 6 m x 4 m
    occ[15:25, 25:35] = True  # block x in [2.5, 3.5), y in [1.5, 2.5)
    return OccupancyGrid(occ, res, (0.0, 0.0))


def test_check_pose_valid_accepts_free_and_rejects_each_failure():
    g = _grid_with_block()
    check_pose_valid(g, (1.0, 1.0), 0.2, "start")
    with pytest.raises(StartInvalidError, match="outside the map"):
        check_pose_valid(g, (-0.5, 1.0), 0.2, "start")
    with pytest.raises(GoalInvalidError, match="collision"):
        check_pose_valid(g, (3.0, 2.0), 0.2, "goal")
    with pytest.raises(GoalInvalidError, match="collision"):
        check_pose_valid(g, (2.35, 2.0), 0.2, "goal")  # 0.15 m from the block edge, radius 0.2
    check_pose_valid(g, (2.2, 2.0), 0.2, "goal")  # 0.3 m away
    with pytest.raises(StartInvalidError, match="finite"):
        check_pose_valid(g, (float("nan"), 1.0), 0.2, "start")
    with pytest.raises(StartInvalidError):
        check_pose_valid(None, (float("inf"), 1.0), 0.2, "start")
    check_pose_valid(None, (1e6, -1e6), 0.2, "goal")
    with pytest.raises(InvalidInputError):
        check_pose_valid(g, (1.0, 1.0), 0.2, "middle")


def test_unknown_cells_are_free():
    g = _grid_with_block()
    unk = np.zeros_like(g.occupied)
    unk[15:25, 25:35] = True
    g2 = OccupancyGrid(g.occupied, g.resolution_m, g.origin_xy, unknown=unk)
    check_pose_valid(g2, (3.0, 2.0), 0.2, "goal")
    df = DistanceField.from_grid(g2, outside_is_occupied=False)
    assert np.all(df.values_m == DistanceField.FREE_SPACE_M)


def test_distance_field_matches_geometry():
    g = _grid_with_block()
    df = DistanceField.from_grid(g, outside_is_occupied=False)
    # points left of the block at y = 2.0 (block edge at x = 2.5)
    xs = np.array([1.05, 1.55, 2.05])
    d = df.query(np.column_stack([xs, np.full(3, 2.05)]))
    np.testing.assert_allclose(d, 2.5 - xs, atol=0.06)
    # inside the block: negative
    assert df.query(np.array([3.05, 2.05])) < 0
    # vectorised shape
    assert df.query(np.zeros((4, 5, 2)) + 1.0).shape == (4, 5)


def test_distance_field_is_the_exact_transform_and_the_same_whatever_opencv_threads():
    """OpenCV's precise transform is float32 and its last bits vary with the heap and the thread count (a map3 grid:
    1 thread and 2 threads give different bytes); the field snaps it to the exact integer squared distance, so a
    navigation run does not depend on what its process did before."""
    import cv2

    rng = np.random.default_rng(3)
    occ = rng.random((70, 90)) < 0.04
    g = OccupancyGrid(occ, 0.05, (0.0, 0.0))
    df = DistanceField.from_grid(g, outside_is_occupied=False)
    oy, ox = np.nonzero(occ)
    fy, fx = np.nonzero(~occ)
    brute = np.sqrt(np.min((fy[:, None] - oy[None]) ** 2 + (fx[:, None] - ox[None]) ** 2, axis=1))
    np.testing.assert_array_equal(df.values_m[~occ], (brute - 0.5) * 0.05)  # exact, not within a tolerance

    from splam_filter.sim.grid import map_to_grid
    from splam_filter.sim.maps import load_map

    big = map_to_grid(load_map("map3"))
    before = cv2.getNumThreads()
    try:
        fields = []
        for n in (1, 2):
            cv2.setNumThreads(n)
            fields.append(DistanceField.from_grid(big).values_m)
    finally:
        cv2.setNumThreads(before)
    np.testing.assert_array_equal(fields[0], fields[1])


def test_distance_field_outside_is_occupied_sees_the_border():
    occ = np.zeros((20, 20), dtype=bool)
    g = OccupancyGrid(occ, 0.1, (0.0, 0.0))
    df = DistanceField.from_grid(g)
    np.testing.assert_allclose(df.query(np.array([0.55, 1.0])), 0.55, atol=0.06)
    np.testing.assert_allclose(df.query(np.array([1.0, 1.85])), 0.15, atol=0.06)


def test_casadi_data_order_matches_query():
    import casadi as ca

    g = _grid_with_block()
    df = DistanceField.from_grid(g)
    axes, vals = df.casadi_data()
    f = ca.interpolant("d", "linear", axes, vals)
    rng = np.random.default_rng(0)
    pts = rng.uniform([0.0, 0.0], [6.0, 4.0], size=(50, 2))
    ours = df.query(pts)
    theirs = np.array([float(f(p)) for p in pts])
    np.testing.assert_allclose(ours, theirs, atol=1e-9)


def test_yaw_from_tangent_forward_and_backward():
    xy = np.array([[0, 0], [1, 0], [1, 1], [1, 1], [0, 1]], dtype=float)
    yaw = yaw_from_tangent(xy, 1)
    np.testing.assert_allclose(yaw, [0.0, math.pi / 2, math.pi / 2, -math.pi, -math.pi], atol=1e-12)  # zero chord inherits
    yb = yaw_from_tangent(xy, -1)
    np.testing.assert_allclose(np.cos(yb - yaw), -1.0, atol=1e-12)


def test_motion_directions_and_cusps():
    P = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [1.5, 0, 0], [1.0, 0, 0], [1.5, 0, 0]], dtype=float)
    d = motion_directions(P)
    np.testing.assert_array_equal(d, [1, 1, -1, -1, 1, 1])
    assert cusp_segments(d) == [(0, 2, 1), (2, 4, -1), (4, 5, 1)]


def test_resample_keeps_cusps_and_endpoints():
    P = np.array([[0, 0, 0], [2, 0, 0], [1, 0, 0]], dtype=float)
    d = np.array([1, -1, -1])
    Pn, dn = resample_by_arc_length(P, d, 0.3)
    assert np.any(np.all(np.isclose(Pn, [2, 0, 0]), axis=1))
    np.testing.assert_allclose(Pn[0], P[0])
    np.testing.assert_allclose(Pn[-1], P[-1])
    steps = np.hypot(*np.diff(Pn[:, :2], axis=0).T)
    assert steps.max() <= 0.3 + 1e-9
    assert cusp_segments(dn)[0][2] == 1 and cusp_segments(dn)[-1][2] == -1


def test_timed_by_constant_speed_monotone_and_slows_on_curves():
    th = np.linspace(0, math.pi / 2, 30)
    arc = np.column_stack([np.cos(th), np.sin(th), th + math.pi / 2])
    line = np.column_stack([np.linspace(0, math.pi / 2, 30), np.zeros(30), np.zeros(30)])
    t_arc = timed_by_constant_speed(arc, 1, 0.5, curvature_slowdown_m=1.0)
    t_line = timed_by_constant_speed(line, 1, 0.5, curvature_slowdown_m=1.0)
    assert np.all(np.diff(t_arc.t_s) > 0)
    assert t_arc.duration_s == pytest.approx(2 * t_line.duration_s, rel=0.02)
    # duplicates are dropped, in-place rotation gets time
    P = np.array([[0, 0, 0], [0, 0, 0], [0, 0, 1.0], [1, 0, 1.0]])
    tr = timed_by_constant_speed(P, 1, 1.0, yaw_rate_max_radps=0.5)
    assert len(tr) == 3 and tr.t_s[1] == pytest.approx(2.0)
