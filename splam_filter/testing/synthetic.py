"""Synthetic perception states for examples and tests (not SLAM output).

:func:`synthetic_perception` scatters map points on the textured faces of a
map's walls and boxes that face the camera, with a density by texture class
(none on plain walls), and keeps those inside the camera's view.  No
occlusion is modelled.  In a run, the perception state comes from SLAM
(:func:`splam_filter.slam.metric_frame.perception_from_slam`).
"""

from __future__ import annotations

import math

import numpy as np

from splam_filter.core.features import visible_mask
from splam_filter.core.types import CameraModel, PerceptionState, Pose2D, TrackingState
from splam_filter.sim.mapspec import MapSpec

#: map points per square metre of visible surface, by texture class (plain walls give none)
POINTS_PER_M2 = {"rich": 60.0, "sparse": 8.0, "plain": 0.0, "image": 60.0}


def _faces(spec: MapSpec):
    """Vertical faces: (corner_xy, unit tangent, length_m, height_m, outward normal, texture class)."""
    for w in spec.walls:
        d = np.array([w.x1 - w.x0, w.y1 - w.y0]) / w.length_m
        n = np.array([-d[1], d[0]])
        for side in (1.0, -1.0):
            yield np.array([w.x0, w.y0]) + side * n * w.thickness_m / 2, d, w.length_m, w.height_m, side * n, w.texture.kind
    for b in spec.boxes:
        ex = np.array([math.cos(b.yaw_rad), math.sin(b.yaw_rad)])
        ey = np.array([-ex[1], ex[0]])
        hx, hy = b.size_x_m / 2, b.size_y_m / 2
        for nrm, h_n, tan, h_t in ((ex, hx, ey, hy), (-ex, hx, ey, hy), (ey, hy, ex, hx), (-ey, hy, ex, hx)):
            yield np.array([b.x, b.y]) + nrm * h_n - tan * h_t, tan, 2 * h_t, b.height_m, nrm, b.texture.kind


def synthetic_perception(spec: MapSpec, robot: Pose2D, camera: CameraModel, rng: np.random.Generator,
                         max_points: int = 2000) -> PerceptionState:
    """Random points on the textured faces turned towards the camera, kept where the camera sees them."""
    world_from_camera = robot.world_from_base() @ camera.base_from_camera_matrix()
    eye = world_from_camera[:2, 3]
    parts = [np.zeros((0, 3))]
    for corner, tangent, length, height, normal, kind in _faces(spec):
        if float(np.dot(eye - corner, normal)) <= 0.0:
            continue
        k = int(rng.poisson(POINTS_PER_M2.get(kind, 0.0) * length * height))
        u, z = rng.uniform(0.0, length, k), rng.uniform(0.0, height, k)
        parts.append(np.column_stack([corner[None, :] + u[:, None] * tangent[None, :], z]))
    pts = np.vstack(parts)
    pts = pts[visible_mask(pts, world_from_camera, camera)]
    if len(pts) > max_points:
        pts = pts[rng.choice(len(pts), max_points, replace=False)]
    return PerceptionState(pts, world_from_camera, camera, TrackingState.OK)
