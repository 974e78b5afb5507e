"""Ground-truth geometry of a map: occupancy grid and exact obstacle distance.

Every obstacle is a rectangle on the floor (its *footprint*): a wall is the
rectangle around its centre line, extended by half its thickness past each end
point (see :meth:`Wall.footprint`), a box is its yawed rectangle.  The
simulator's collision checks and planners that know the map use these
functions, so they agree exactly with the MuJoCo world built from the same
:class:`~splam_filter.sim.mapspec.MapSpec`.
"""

from __future__ import annotations

import math

import numpy as np

from splam_filter.core.errors import InvalidInputError
from splam_filter.core.types import OccupancyGrid
from splam_filter.sim.mapspec import MapSpec

#: points per chunk in the (points x obstacles) distance computation (bounds memory)
_CHUNK = 65536


def obstacle_rectangles(spec: MapSpec) -> np.ndarray:
    """Footprints of every obstacle, walls first then boxes: (M, 5) rows (cx, cy, half_x_m, half_y_m, yaw_rad).

    Row ``i < len(spec.walls)`` is ``spec.walls[i]``; row ``len(spec.walls) + j`` is ``spec.boxes[j]``.
    Compute it once and pass it to :func:`rectangles_distance_m` in hot loops.
    """
    rows = [w.footprint() for w in spec.walls] + [b.footprint() for b in spec.boxes]
    if not rows:
        return np.zeros((0, 5), dtype=float)
    return np.asarray(rows, dtype=float)


def _as_points(xy) -> tuple[np.ndarray, tuple[int, ...]]:
    pts = np.asarray(xy, dtype=float)
    if pts.ndim == 0 or pts.shape[-1] != 2:
        raise InvalidInputError(f"points must have shape (..., 2) (x, y in metres), got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise InvalidInputError("points must be finite (no NaN or inf)")
    return pts.reshape(-1, 2), pts.shape[:-1]


def _per_rect_distance(rects: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Signed distance (N, M) from N points to M rectangles (negative inside)."""
    c, s = np.cos(rects[:, 4]), np.sin(rects[:, 4])
    dx = pts[:, 0:1] - rects[None, :, 0]
    dy = pts[:, 1:2] - rects[None, :, 1]
    qx = np.abs(dx * c + dy * s) - rects[None, :, 2]  # along the rectangle's x axis
    qy = np.abs(-dx * s + dy * c) - rects[None, :, 3]
    outside = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0))
    inside = np.minimum(np.maximum(qx, qy), 0.0)
    return outside + inside


def rectangles_distance_m(rects: np.ndarray, xy) -> tuple[np.ndarray, np.ndarray]:
    """Signed distance (m) from points ``xy`` (..., 2) to the nearest of ``rects`` (M, 5), and its row index.

    Returns ``(distance, index)`` with the shape of ``xy`` without its last axis.
    Distance is negative inside an obstacle (minus the penetration depth) and
    ``+inf`` (index -1) when there are no obstacles.
    """
    pts, shape = _as_points(xy)
    rects = np.asarray(rects, dtype=float).reshape(-1, 5)
    if rects.shape[0] == 0:
        return np.full(shape, np.inf), np.full(shape, -1, dtype=int)
    dist = np.empty(len(pts))
    idx = np.empty(len(pts), dtype=int)
    for k in range(0, len(pts), _CHUNK):
        d = _per_rect_distance(rects, pts[k : k + _CHUNK])
        i = np.argmin(d, axis=1)
        idx[k : k + _CHUNK] = i
        dist[k : k + _CHUNK] = d[np.arange(len(i)), i]
    return dist.reshape(shape), idx.reshape(shape)


def obstacle_distance_m(spec: MapSpec, xy) -> np.ndarray:
    """Exact signed distance (m) from points ``xy`` (..., 2) to the nearest obstacle surface.

    Negative inside an obstacle, ``+inf`` if the map has no obstacles.  The world
    rectangle itself is not an obstacle (maps list their boundary walls).  A disc
    robot of radius r at ``p`` collides iff ``obstacle_distance_m(spec, p) < r``.
    """
    return rectangles_distance_m(obstacle_rectangles(spec), xy)[0]


def nearest_obstacle(spec: MapSpec, xy) -> tuple[np.ndarray, np.ndarray]:
    """(signed distance, obstacle index) for points ``xy`` (..., 2).

    Index ``i < len(spec.walls)`` names ``spec.walls[i]``, otherwise
    ``spec.boxes[i - len(spec.walls)]``; -1 if there are no obstacles.
    """
    return rectangles_distance_m(obstacle_rectangles(spec), xy)


def map_to_grid(spec: MapSpec, resolution_m: float = 0.05, inflate_m: float = 0.0) -> OccupancyGrid:
    """Rasterise the map's obstacles into an :class:`OccupancyGrid` covering the world rectangle.

    A cell is occupied when its square overlaps an obstacle footprint (walls with
    their thickness, boxes with their yaw; touching an edge does not count), or,
    with ``inflate_m > 0``, when its centre is closer than ``inflate_m`` to an
    obstacle (``inflate_m`` = robot radius gives the configuration space of a
    disc robot).  Origin (0, 0); ``ceil(size / resolution)`` cells per axis.
    """
    if not (isinstance(resolution_m, (int, float)) and math.isfinite(resolution_m) and resolution_m > 0):
        raise InvalidInputError(f"resolution_m must be a finite number > 0, got {resolution_m!r}")
    if not (isinstance(inflate_m, (int, float)) and math.isfinite(inflate_m) and inflate_m >= 0):
        raise InvalidInputError(f"inflate_m must be a finite number >= 0, got {inflate_m!r}")
    res = float(resolution_m)
    w = max(1, int(math.ceil(spec.size_x_m / res - 1e-9)))
    h = max(1, int(math.ceil(spec.size_y_m / res - 1e-9)))
    occ = np.zeros((h, w), dtype=bool)
    rects = obstacle_rectangles(spec)
    r = 0.5 * res
    eps = 1e-9
    pad = float(inflate_m)
    for cx, cy, hx, hy, yaw in rects:
        c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
        ex = hx * c + hy * s  # half extent of the rectangle along world x
        ey = hx * s + hy * c
        j0 = max(0, int(math.floor((cx - ex - pad) / res)) - 1)
        j1 = min(w, int(math.ceil((cx + ex + pad) / res)) + 1)
        i0 = max(0, int(math.floor((cy - ey - pad) / res)) - 1)
        i1 = min(h, int(math.ceil((cy + ey + pad) / res)) + 1)
        if j0 >= j1 or i0 >= i1:
            continue
        px = (np.arange(j0, j1) + 0.5) * res
        py = (np.arange(i0, i1) + 0.5) * res
        PX, PY = np.meshgrid(px, py)
        dx, dy = PX - cx, PY - cy
        cu, su = math.cos(yaw), math.sin(yaw)
        lx, ly = dx * cu + dy * su, -dx * su + dy * cu  # cell centres in the rectangle's frame
        hit = (
            (np.abs(dx) < r + ex - eps)
            & (np.abs(dy) < r + ey - eps)
            & (np.abs(lx) < hx + r * (c + s) - eps)
            & (np.abs(ly) < hy + r * (c + s) - eps)
        )
        if pad > 0:
            qx, qy = np.abs(lx) - hx, np.abs(ly) - hy
            d = np.hypot(np.maximum(qx, 0.0), np.maximum(qy, 0.0)) + np.minimum(np.maximum(qx, qy), 0.0)
            hit |= d < pad
        occ[i0:i1, j0:j1] |= hit
    return OccupancyGrid(occupied=occ, resolution_m=res, origin_xy=(0.0, 0.0))
