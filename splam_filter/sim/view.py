"""What a camera at a floor pose faces: the surfaces of a map its horizontal field of view falls on.

:func:`faced_surfaces` casts ``n_rays`` rays across the horizontal field of view from a base pose through the
map's wall and box footprints (the same rectangles the occupancy grid and the MuJoCo world use,
:meth:`~splam_filter.sim.mapspec.Wall.footprint`) and returns, per texture class, the fraction of rays whose
first hit has it, and the distance to what they hit.  The floor and ceiling are not counted (every map has a
textured floor, so they do not tell one pose from another); a ray that hits nothing within ``max_range_m`` counts
as ``"none"``.

It is the evaluation's answer to "what was the robot looking at when SLAM failed" (``RunRecord.failure_view``):
a failure facing a plain wall is the motion the filter should have stopped, a failure facing texture is
something else (a fast turn, a scale collapse).  It reads the map file, never anything the robot senses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from splam_filter.core.errors import InvalidInputError
from splam_filter.core.types import Pose2D
from splam_filter.sim.mapspec import MapSpec

__all__ = ["ViewSummary", "faced_surfaces"]


@dataclass(frozen=True)
class ViewSummary:
    """``fractions``: texture class (``rich``, ``sparse``, ``plain``, ``image``, ``none``) -> fraction of rays;
    ``median_distance_m``: median distance of the rays that hit something (None: none hit)."""

    fractions: dict[str, float]
    median_distance_m: float | None
    n_rays: int

    @property
    def plain_fraction(self) -> float:
        return self.fractions.get("plain", 0.0)

    def to_dict(self) -> dict:
        d = {k: round(v, 3) for k, v in sorted(self.fractions.items())}
        d["median_distance_m"] = None if self.median_distance_m is None else round(self.median_distance_m, 3)
        return d


def _rect_edges(cx: float, cy: float, hx: float, hy: float, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    corners = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]]) @ np.array([[c, s], [-s, c]]) + [cx, cy]
    return np.stack([corners, np.roll(corners, -1, axis=0)], axis=1)  # (4, 2, 2): edge start, end


def faced_surfaces(spec: MapSpec, pose: Pose2D, hfov_rad: float, *, n_rays: int = 33,
                   max_range_m: float = 15.0) -> ViewSummary:
    """The surfaces the horizontal field of view ``hfov_rad`` (centred on ``pose.yaw``) falls on (module docstring)."""
    if not isinstance(spec, MapSpec) or not isinstance(pose, Pose2D):
        raise InvalidInputError("faced_surfaces needs a MapSpec and a Pose2D")
    if not (math.isfinite(hfov_rad) and 0 < hfov_rad < math.pi) or n_rays < 1 or not max_range_m > 0:
        raise InvalidInputError(f"faced_surfaces: hfov_rad must be in (0, pi), n_rays >= 1, max_range_m > 0; got "
                                f"{hfov_rad}, {n_rays}, {max_range_m}")
    edges, kinds = [], []
    for solid in (*spec.walls, *spec.boxes):
        e = _rect_edges(*solid.footprint())
        edges.append(e)
        kinds += [solid.texture.kind] * 4
    if not edges:
        return ViewSummary({"none": 1.0}, None, n_rays)
    E = np.concatenate(edges)  # (M, 2, 2)
    p, q = E[:, 0], E[:, 1] - E[:, 0]  # edge: p + u q, u in [0, 1]
    angles = pose.yaw + (np.linspace(-0.5, 0.5, n_rays) * hfov_rad if n_rays > 1 else np.zeros(1))
    counts: dict[str, int] = {}
    dists = []
    o = np.array([pose.x, pose.y])
    for a in angles:
        r = np.array([math.cos(a), math.sin(a)])  # ray: o + t r, t > 0
        den = r[0] * q[:, 1] - r[1] * q[:, 0]
        w = p - o
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (w[:, 0] * q[:, 1] - w[:, 1] * q[:, 0]) / den
            u = (w[:, 0] * r[1] - w[:, 1] * r[0]) / den
        ok = (np.abs(den) > 1e-12) & (t > 1e-9) & (u >= 0) & (u <= 1) & (t <= max_range_m)
        if not ok.any():
            counts["none"] = counts.get("none", 0) + 1
            continue
        i = int(np.argmin(np.where(ok, t, np.inf)))
        counts[kinds[i]] = counts.get(kinds[i], 0) + 1
        dists.append(float(t[i]))
    return ViewSummary({k: v / n_rays for k, v in counts.items()}, float(np.median(dists)) if dists else None, n_rays)
