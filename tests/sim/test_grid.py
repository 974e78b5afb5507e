"""Occupancy grid, exact obstacle distance, and feasibility of every built-in task."""

from __future__ import annotations

import heapq
import math

import numpy as np
import pytest

from splam_filter.core.errors import InvalidInputError
from splam_filter.sim.grid import map_to_grid, nearest_obstacle, obstacle_distance_m, obstacle_rectangles
from splam_filter.sim.maps import ROBOT_RADIUS_M, list_maps, load_map
from splam_filter.sim.mapspec import Box, MapSpec, Texture, Wall

TEX = Texture("rich")


def _spec(walls=(), boxes=(), size=(20.0, 20.0)) -> MapSpec:
    return MapSpec(name="t", size_x_m=size[0], size_y_m=size[1], walls=tuple(walls), boxes=tuple(boxes), lights=(), tasks=(), floor=TEX)


WALL = Wall(1.0, 2.0, 5.0, 2.0, 0.2, 2.5, TEX)  # solid: x in [0.9, 5.1], y in [1.9, 2.1]
BOX45 = Box(10.0, 10.0, 2.0, 2.0, 1.0, math.radians(45.0), TEX)  # a diamond with corners 1.414 m from the centre


# ------------------------------------------------------------ distance
def test_distance_to_a_wall_matches_hand_computed_values():
    s = _spec([WALL])
    pts = np.array([[3.0, 3.0], [3.0, 0.0], [6.0, 2.0], [6.1, 3.1], [0.0, 2.0], [3.0, 2.0], [3.0, 2.05]])
    want = [0.9, 1.9, 0.9, math.hypot(1.0, 1.0), 0.9, -0.1, -0.05]
    np.testing.assert_allclose(obstacle_distance_m(s, pts), want, atol=1e-12)


def test_distance_to_a_yawed_box_matches_hand_computed_values():
    s = _spec(boxes=[BOX45])
    pts = np.array([[12.0, 10.0], [10.0, 7.0], [10.0, 10.0], [11.0, 11.0]])
    # along x the diamond's corner is at 10 + sqrt(2); along the face normal (1,1)/sqrt2 the face is 1 m away
    want = [2.0 - math.sqrt(2.0), 3.0 - math.sqrt(2.0), -1.0, math.sqrt(2.0) - 1.0]
    np.testing.assert_allclose(obstacle_distance_m(s, pts), want, atol=1e-12)


def test_distance_is_the_minimum_over_obstacles_and_keeps_the_point_shape():
    s = _spec([WALL], [BOX45])
    pts = np.random.default_rng(0).uniform(0, 20, size=(4, 5, 2))
    d = obstacle_distance_m(s, pts)
    assert d.shape == (4, 5)
    d_wall = obstacle_distance_m(_spec([WALL]), pts)
    d_box = obstacle_distance_m(_spec(boxes=[BOX45]), pts)
    np.testing.assert_allclose(d, np.minimum(d_wall, d_box))
    dist, idx = nearest_obstacle(s, pts)
    np.testing.assert_array_equal(idx, np.where(d_wall <= d_box, 0, 1))
    assert obstacle_distance_m(s, [3.0, 3.0]).shape == ()


def test_distance_without_obstacles_is_infinite_and_bad_points_raise():
    assert np.isinf(obstacle_distance_m(_spec(), [[1.0, 1.0]])).all()
    with pytest.raises(InvalidInputError):
        obstacle_distance_m(_spec([WALL]), [1.0, 2.0, 3.0])
    with pytest.raises(InvalidInputError):
        obstacle_distance_m(_spec([WALL]), [np.nan, 1.0])


def test_distance_agrees_with_brute_force_sampling_of_the_footprint():
    rng = np.random.default_rng(3)
    s = _spec([Wall(2.0, 3.0, 8.0, 11.0, 0.15, 2.5, TEX)], [Box(14.0, 6.0, 1.2, 0.5, 1.0, 0.7, TEX)])
    pts = rng.uniform(0, 20, size=(200, 2))
    # dense sample of every footprint's boundary
    bnd = []
    for cx, cy, hx, hy, yaw in obstacle_rectangles(s):
        u = np.linspace(-1, 1, 801)
        local = np.concatenate([np.c_[u * hx, np.full_like(u, hy)], np.c_[u * hx, np.full_like(u, -hy)],
                                np.c_[np.full_like(u, hx), u * hy], np.c_[np.full_like(u, -hx), u * hy]])
        c, sn = math.cos(yaw), math.sin(yaw)
        bnd.append(np.c_[cx + c * local[:, 0] - sn * local[:, 1], cy + sn * local[:, 0] + c * local[:, 1]])
    bnd = np.concatenate(bnd)
    brute = np.min(np.linalg.norm(pts[:, None, :] - bnd[None], axis=-1), axis=1)
    d = obstacle_distance_m(s, pts)
    outside = d > 0
    assert outside.sum() > 150
    np.testing.assert_allclose(d[outside], brute[outside], atol=0.01)


# ---------------------------------------------------------------- grid
def test_grid_marks_a_known_wall_occupied_and_free_space_free():
    s = _spec([WALL], size=(8.0, 5.0))
    g = map_to_grid(s, resolution_m=0.05)
    assert g.shape == (100, 160)
    assert g.extent_xy == (0.0, 8.0, 0.0, 5.0)
    on_wall = np.c_[np.linspace(0.92, 5.08, 50), np.full(50, 2.0)]
    assert g.is_occupied(on_wall).all()
    assert g.is_occupied([[3.0, 1.93], [3.0, 2.07], [0.93, 2.0]]).all()  # the thickness and the square end cap
    assert not g.is_occupied([[3.0, 1.8], [3.0, 2.2], [0.8, 2.0], [5.2, 2.0], [6.0, 4.0], [0.5, 0.5]]).any()
    # the solid's edges lie on cell boundaries: exactly 84 x 4 cells overlap it (touching does not count)
    assert g.occupied.sum() == 84 * 4


def test_grid_rasterises_a_yawed_box_and_a_thin_diagonal_wall_without_gaps():
    thin = Wall(1.0, 1.0, 9.0, 7.0, 0.1, 2.5, TEX)
    s = _spec([thin], [BOX45], size=(20.0, 20.0))
    g = map_to_grid(s, resolution_m=0.1)
    t = np.linspace(0.0, 1.0, 400)
    centre_line = np.c_[1.0 + 8.0 * t, 1.0 + 6.0 * t]
    assert g.is_occupied(centre_line).all()
    assert g.is_occupied([[10.0, 10.0], [11.3, 10.0], [10.0, 8.7]]).all()
    assert not g.is_occupied([[11.1, 11.1], [8.9, 8.9], [11.6, 10.0]]).any()  # outside the diamond's faces/corner


def test_grid_is_consistent_with_the_distance_function():
    spec = load_map("map3")
    res = 0.05
    g = map_to_grid(spec, resolution_m=res)
    h, w = g.shape
    X, Y = np.meshgrid((np.arange(w) + 0.5) * res, (np.arange(h) + 0.5) * res)
    d = obstacle_distance_m(spec, np.stack([X, Y], axis=-1))
    assert g.occupied[d < 0].all()  # a cell whose centre is inside an obstacle is occupied
    assert not g.occupied[d > res * math.sqrt(2) / 2 + 1e-9].any()  # a cell whose square misses every obstacle is free
    gi = map_to_grid(spec, resolution_m=res, inflate_m=ROBOT_RADIUS_M)
    assert gi.occupied[d < ROBOT_RADIUS_M].all() and (gi.occupied >= g.occupied).all()


def test_grid_rejects_bad_resolution():
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(InvalidInputError):
            map_to_grid(_spec([WALL]), resolution_m=bad)
    with pytest.raises(InvalidInputError):
        map_to_grid(_spec([WALL]), inflate_m=-0.1)


# -------------------------------------------------------- feasibility
RES = 0.05


def _free_mask(spec: MapSpec) -> np.ndarray:
    """Cells where a disc of the robot radius centred on the cell centre is collision-free and inside the world."""
    w = int(math.ceil(spec.size_x_m / RES - 1e-9))
    h = int(math.ceil(spec.size_y_m / RES - 1e-9))
    X, Y = np.meshgrid((np.arange(w) + 0.5) * RES, (np.arange(h) + 0.5) * RES)
    d = obstacle_distance_m(spec, np.stack([X, Y], axis=-1))
    r = ROBOT_RADIUS_M
    inside = (X >= r) & (X <= spec.size_x_m - r) & (Y >= r) & (Y <= spec.size_y_m - r)
    return (d >= r) & inside


def _cell(xy):
    return int(xy[1] // RES), int(xy[0] // RES)


def _shortest_path(free: np.ndarray, a, b) -> list[tuple[int, int]] | None:
    """8-connected Dijkstra (no corner cutting) from cell a to cell b; None if unreachable."""
    h, w = free.shape
    dist = np.full(free.shape, np.inf)
    parent = {}
    dist[a] = 0.0
    q = [(0.0, a)]
    steps = [(dr, dc, math.hypot(dr, dc)) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if dr or dc]
    while q:
        d, (r, c) = heapq.heappop(q)
        if (r, c) == b:
            path = [b]
            while path[-1] != a:
                path.append(parent[path[-1]])
            return path[::-1]
        if d > dist[r, c]:
            continue
        for dr, dc, cost in steps:
            rr, cc = r + dr, c + dc
            if 0 <= rr < h and 0 <= cc < w and free[rr, cc] and free[r, cc] and free[rr, c]:
                nd = d + cost
                if nd < dist[rr, cc]:
                    dist[rr, cc] = nd
                    parent[(rr, cc)] = (r, c)
                    heapq.heappush(q, (nd, (rr, cc)))
    return None


def test_every_built_in_task_has_clearance_for_the_robot():
    for m in list_maps():
        spec = load_map(m)
        for t in spec.tasks:
            d = obstacle_distance_m(spec, [[t.start_x, t.start_y], [t.goal_x, t.goal_y]])
            assert (d >= ROBOT_RADIUS_M + 0.07).all(), (m, t.name, d)


@pytest.mark.parametrize("map_name", ["training", "map1", "map2", "map3", "map5", "map6", "map7"])
def test_every_task_is_feasible_for_a_disc_robot(map_name):
    """A grid search on the configuration space (obstacles inflated by the robot radius) connects start and goal."""
    spec = load_map(map_name)
    free = _free_mask(spec)
    from scipy import ndimage

    labels, _ = ndimage.label(free)  # 4-connected flood fill (BFS) of the free space
    for t in spec.tasks:
        a, b = _cell((t.start_x, t.start_y)), _cell((t.goal_x, t.goal_y))
        assert free[a] and free[b], (map_name, t.name)
        assert labels[a] == labels[b] != 0, f"{map_name}:{t.name}: goal not reachable from start"


def _taut(spec: MapSpec, cells: list[tuple[int, int]]) -> np.ndarray:
    """String-pull a cell path into a polyline whose segments keep the robot clear."""
    pts = np.array([((c + 0.5) * RES, (r + 0.5) * RES) for r, c in cells])

    def clear(p, q):
        n = max(2, int(np.linalg.norm(q - p) / 0.02) + 1)
        s = p + np.linspace(0, 1, n)[:, None] * (q - p)
        return bool((obstacle_distance_m(spec, s) >= ROBOT_RADIUS_M - 1e-9).all())

    out, i = [pts[0]], 0
    while i < len(pts) - 1:
        lo, hi = i + 1, len(pts) - 1
        while lo < hi:  # farthest visible vertex (binary search; visibility along a path is nearly monotone)
            mid = (lo + hi + 1) // 2
            if clear(pts[i], pts[mid]):
                lo = mid
            else:
                hi = mid - 1
        i = lo
        out.append(pts[i])
    return np.array(out)


def _max_turn_within(poly: np.ndarray, window_m: float) -> float:
    """Largest net heading change (deg) at the vertices of any stretch of ``window_m`` of path length."""
    seg = np.diff(poly, axis=0)
    L = np.linalg.norm(seg, axis=1)
    keep = L > 1e-9
    seg, L = seg[keep], L[keep]
    heading = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))
    turns = np.diff(heading)  # turn at each interior vertex
    s_vertex = np.cumsum(L)[:-1]  # arc length at each interior vertex
    best = 0.0
    for i in range(len(turns)):
        j = np.searchsorted(s_vertex, s_vertex[i] + window_m, side="right")
        best = max(best, abs(float(np.sum(turns[i:j]))))
    return math.degrees(best)


@pytest.mark.parametrize("map_name", ["map1", "map2", "map3"])
def test_goal_based_maps_need_a_sharp_turn(map_name):
    spec = load_map(map_name)
    t = next(t for t in spec.tasks if t.name == "default")
    free = _free_mask(spec)
    path = _shortest_path(free, _cell((t.start_x, t.start_y)), _cell((t.goal_x, t.goal_y)))
    assert path is not None
    poly = _taut(spec, path)
    assert len(poly) >= 3, "the straight line from start to goal must be blocked"
    assert _max_turn_within(poly, window_m=2.0) >= 60.0
