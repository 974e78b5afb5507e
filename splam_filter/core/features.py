"""N3D prediction: how many of the current frame's map points each candidate end pose will see.

The paper's state is N3D, the number of map points seen from both the current
and the next pose.  Here: the points of the perception state (map points
tracked in the current frame, hence visible now) that are visible from the
step's END camera pose -- in front of the camera (z > near), projecting inside
the image, and within a maximum range (:class:`N3DConfig`).

* :func:`predict_n3d` does M poses x N points in one float32 matrix product
  (:func:`_visibility`).  :func:`n3d_of_end_poses` is what the step features
  (:mod:`splam_filter.core.steps`) call: for ONE planar pose with prepared
  points (the filter's safe path) it builds the same test's rows from Python
  floats (:func:`_n3d_planar`; kept for speed: the array path makes the
  filter's whole safe path 1.8x slower, measured with
  ``benchmarks/bench_filter.py``-style runs, 2000 points).  Tests check both
  against a per-point float64 loop.
* Points are prepared once per perception state (:func:`prepared_points`,
  cached on a weak reference to the state).  Per-camera constants are cached
  by the (frozen, hashable) :class:`~splam_filter.core.types.CameraModel`
  value (``functools.lru_cache``), never by ``id()``.

Step cutting and the scorer input live in :mod:`splam_filter.core.steps`.

Imports numpy only.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.core.types import CameraModel, PerceptionState


@dataclass(frozen=True)
class N3DConfig:
    """Visibility test for N3D prediction.

    ``near_m``: points closer than this along the optical axis are not seen.
    ``max_range_m``: Euclidean camera-to-point distance beyond which a point is
    not counted (monocular SLAM rarely matches far points; 10 m covers the
    paper's 7 m x 10 m rooms).  ``margin_px``: shrink the image by this many
    pixels on each side (features at the border are rarely matched).
    ``require_visible_now``: also require the point to be visible from the
    current camera (``PerceptionState.points_world`` are the points tracked in
    the current frame, so they are visible now by construction; turn this on
    when feeding a whole map).
    ``max_view_angle_deg``: the viewing-ray rule -- a point counts only if
    the angle between its viewing ray from the current camera and from the
    candidate camera is at most this; 60 is ORB-SLAM's ``isInFrustum``
    visibility test (cos >= 0.5) and the authors' N3D predictor.  None (the
    default: the predictor as before the rule, see docs/RESULTS.md for the two
    measured side by side) switches it off.  It needs the current camera pose
    (``world_from_camera_now``): without one the prediction raises rather than
    silently skipping the rule.
    """

    near_m: float = 0.05
    max_range_m: float = 10.0
    margin_px: float = 0.0
    require_visible_now: bool = False
    max_view_angle_deg: float | None = None

    def __post_init__(self) -> None:
        for name in ("near_m", "max_range_m", "margin_px"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ConfigError(f"N3DConfig.{name} must be a finite number >= 0, got {v!r}")
        v = self.max_view_angle_deg
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 < v < 90):
            raise ConfigError(f"N3DConfig.max_view_angle_deg must be None or within (0, 90) deg, got {v!r}")
        if self.max_range_m <= self.near_m:
            raise ConfigError(f"N3DConfig.max_range_m ({self.max_range_m}) must exceed near_m ({self.near_m})")



def world_from_cameras(end_poses: np.ndarray, camera: CameraModel) -> np.ndarray:
    """(M, 4, 4) camera poses for (M, 3) planar base poses."""
    P = np.asarray(end_poses, dtype=float).reshape(-1, 3)
    m = P.shape[0]
    c, s = np.cos(P[:, 2]), np.sin(P[:, 2])
    T = np.zeros((m, 4, 4))
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
    T[:, 2, 2] = T[:, 3, 3] = 1.0
    T[:, 0, 3], T[:, 1, 3] = P[:, 0], P[:, 1]
    return T @ _base_from_camera(camera)


def _base_from_camera(camera: CameraModel) -> np.ndarray:
    """``camera.base_from_camera_matrix()``, converted once per (hashable) camera model (read-only)."""
    try:
        return _base_from_camera_cached(camera)
    except TypeError:  # a camera built with an unhashable matrix: convert every time
        return camera.base_from_camera_matrix()


@lru_cache(maxsize=64)
def _base_from_camera_cached(camera: CameraModel) -> np.ndarray:
    M = camera.base_from_camera_matrix()
    M.setflags(write=False)
    return M


def _image_rows(camera: CameraModel, margin_px: float) -> np.ndarray:
    """(3, 3) scaled intrinsics mapping camera xyz to (U, V, Z) of :func:`_visibility` (read-only)."""
    try:
        return _image_rows_cached(camera, margin_px)
    except TypeError:
        return _image_rows_cached.__wrapped__(camera, margin_px)


@lru_cache(maxsize=64)
def _image_rows_cached(camera: CameraModel, margin_px: float) -> np.ndarray:
    hw = 0.5 * (camera.width_px - 2.0 * margin_px)
    hh = 0.5 * (camera.height_px - 2.0 * margin_px)
    S = np.array([[camera.fx / hw, 0.0, (camera.cx - margin_px - hw) / hw],
                  [0.0, camera.fy / hh, (camera.cy - margin_px - hh) / hh],
                  [0.0, 0.0, 1.0]])
    S.setflags(write=False)
    return S


def visible_mask(points_world: np.ndarray, world_from_camera: np.ndarray, camera: CameraModel,
                 config: N3DConfig | None = None) -> np.ndarray:
    """(N,) bool: which points one camera pose sees (same test as :func:`predict_n3d`)."""
    pts = np.asarray(points_world, dtype=float).reshape(-1, 3)
    wfc = np.asarray(world_from_camera, dtype=float).reshape(1, 4, 4)
    return _visibility(PreparedPoints(pts, wfc[0, :3, 3]), wfc, camera, config or N3DConfig())[0]


class PreparedPoints:
    """Points in the float32 homogeneous layout :func:`predict_n3d` multiplies with.

    ``(5, N)``: x, y, z relative to ``origin_m`` (a world point near the
    cameras, so float32 keeps millimetres), 1, and the squared norm.  Prepare
    once per perception state and reuse across calls (the filter scores the
    step and then its recovery candidates with the same points).
    """

    __slots__ = ("origin_m", "origin_xyz", "P", "n", "radius_m")

    def __init__(self, points_world: np.ndarray, origin_m: np.ndarray) -> None:
        pts = np.asarray(points_world, dtype=float).reshape(-1, 3)
        o = np.asarray(origin_m, dtype=float).reshape(3)
        P = np.empty((5, pts.shape[0]), dtype=np.float32)
        np.subtract(pts.T, o[:, None], out=P[:3], casting="same_kind")  # centred in float64, then rounded
        P[3] = 1.0
        np.multiply(P[0], P[0], out=P[4])
        P[4] += P[1] * P[1]
        P[4] += P[2] * P[2]
        self.origin_m = o
        self.origin_xyz = tuple(o.tolist())
        self.P = P
        self.n = pts.shape[0]
        self.radius_m = float(np.sqrt(P[4].max())) if self.n else 0.0  # farthest point from the origin

    def all_within(self, camera_offset_m: float, max_range_m: float) -> bool:
        """True if every point is certainly within ``max_range_m`` of a camera ``camera_offset_m`` from the origin.

        Triangle inequality with a 0.1 % margin (far above the float32 error of
        the range test), so skipping that test changes no result.
        """
        return self.radius_m + camera_offset_m <= 0.999 * max_range_m


_PREPARED: "weakref.WeakKeyDictionary[PerceptionState, PreparedPoints]" = weakref.WeakKeyDictionary()


def prepared_points(perception: PerceptionState) -> PreparedPoints:
    """The :class:`PreparedPoints` of a perception state (centred on its camera), built once per state.

    A perception state is immutable (its arrays are read-only copies), so the
    prepared points are cached on the object (identity-keyed, dropped with
    it): stacked filters and repeated plans over the same state share them.
    """
    pp = _PREPARED.get(perception)
    if pp is None:
        pp = PreparedPoints(perception.points_world, perception.world_from_camera[:3, 3])
        _PREPARED[perception] = pp
    return pp


def _visibility(pp: PreparedPoints, wfc: np.ndarray, camera: CameraModel, cfg: N3DConfig) -> np.ndarray:
    """(M, N) bool visibility of N points from M cameras, one (4M x 5) @ (5 x N) product.

    Per camera the rows give, in the camera frame (x right, y down, z ahead),
    ``U = (fx*x + (cx - margin - w/2)*z) / (w/2)``, ``V`` likewise with the
    image height ``h`` (``w``, ``h``: image size less the margins), ``Z = z``,
    and ``D = |p - c|^2 - r^2``.  A point is seen iff ``Z > near``, ``|U| < Z``,
    ``|V| < Z`` (inside the image, no division) and ``D <= 0`` (within range).
    The product and comparisons run in float32 on points centred near the
    cameras: errors of ~1e-3 px at 10 m, ~3x faster than float64.  When every
    point is provably within range of every camera (:meth:`PreparedPoints.all_within`,
    a 0.1 % margin far above the float32 error) the ``D`` rows are not computed.
    """
    m = wfc.shape[0]
    S = _image_rows(camera, float(cfg.margin_px))
    # camera_from_world = [R^T | -R^T t], then the scaled intrinsics S map camera xyz to (U, V, Z)
    SRt = S @ np.transpose(wfc[:, :3, :3], (0, 2, 1))  # (M, 3, 3)
    t = wfc[:, :3, 3] - pp.origin_m  # camera centres relative to the points' origin, (M, 3)
    ranged = not pp.all_within(float(np.sqrt((t * t).sum(axis=1).max())), cfg.max_range_m)
    rows = 4 if ranged else 3
    A = np.empty((rows, m, 5 if ranged else 4), dtype=np.float32)
    A[:3, :, :3] = np.transpose(SRt, (1, 0, 2))
    A[:3, :, 3] = -(SRt @ t[:, :, None])[:, :, 0].T
    if ranged:
        A[:3, :, 4] = 0.0
        A[3, :, :3] = -2.0 * t  # |p|^2 - 2 p.c + |c|^2 - r^2
        A[3, :, 3] = (t * t).sum(axis=1) - cfg.max_range_m ** 2
        A[3, :, 4] = 1.0
    out = (A.reshape(rows * m, -1) @ (pp.P if ranged else pp.P[:4])).reshape(rows, m, pp.n)
    U, V, Z = out[0], out[1], out[2]
    np.abs(U, out=U)
    np.abs(V, out=V)
    np.maximum(U, V, out=U)
    np.maximum(U, np.float32(cfg.near_m), out=U)  # |U| < Z, |V| < Z and Z > near in one comparison
    ok = np.less(U, Z)
    if ranged:
        ok &= out[3] <= 0.0
    return ok


def _camera_rows(camera: CameraModel, margin_px: float) -> tuple[tuple[tuple[float, ...], ...], tuple[float, ...]]:
    """``(K, c_base)``: ``K = S @ R_bc^T`` (3x3, the image rows of a camera on an unrotated base)
    and the camera centre in the base frame, as Python floats.

    Cached by the camera's VALUE (a frozen, hashable CameraModel), like :func:`_image_rows`.
    """
    try:
        return _camera_rows_cached(camera, margin_px)
    except TypeError:  # an unhashable camera-like object: compute every time
        return _camera_rows_cached.__wrapped__(camera, margin_px)


@lru_cache(maxsize=64)
def _camera_rows_cached(camera: CameraModel, margin_px: float) -> tuple[tuple[tuple[float, ...], ...], tuple[float, ...]]:
    B = _base_from_camera(camera)
    K = _image_rows(camera, margin_px) @ B[:3, :3].T
    return tuple(map(tuple, K.tolist())), tuple(B[:3, 3].tolist())


def _n3d_planar(x: float, y: float, yaw: float, camera: CameraModel, cfg: N3DConfig, pp: PreparedPoints) -> int:
    """N3D of one planar base pose (the filter's next step), rows built from Python floats.

    The test of :func:`_visibility` as rows that must all be positive, so that
    one minimum decides: ``Z - U, Z + U, Z - V, Z + V, Z - near`` (> 0) and,
    unless every point is provably in range, ``-D`` (>= 0).
    """
    (k0, k1, k2), (bx, by, bz) = _camera_rows(camera, float(cfg.margin_px))
    c, s = math.cos(yaw), math.sin(yaw)
    o = pp.origin_xyz
    # camera centre relative to the points' origin; camera_from_world rotation rows M = K @ R_base^T
    tx, ty, tz = c * bx - s * by + x - o[0], s * bx + c * by + y - o[1], bz - o[2]
    rows = []
    for k in (k0, k1, k2):
        a0, a1, a2 = k[0] * c - k[1] * s, k[0] * s + k[1] * c, k[2]
        rows.append((a0, a1, a2, -(a0 * tx + a1 * ty + a2 * tz)))
    (u0, u1, u2, u3), (v0, v1, v2, v3), (z0, z1, z2, z3) = rows
    A = [(z0 - u0, z1 - u1, z2 - u2, z3 - u3), (z0 + u0, z1 + u1, z2 + u2, z3 + u3),
         (z0 - v0, z1 - v1, z2 - v2, z3 - v3), (z0 + v0, z1 + v1, z2 + v2, z3 + v3), (z0, z1, z2, z3 - cfg.near_m)]
    if pp.all_within(math.sqrt(tx * tx + ty * ty + tz * tz), cfg.max_range_m):
        out = np.array(A, dtype=np.float32) @ pp.P[:4]
        return int(np.count_nonzero(np.minimum.reduce(out, axis=0) > 0.0))
    A = [r + (0.0,) for r in A]
    A.append((2.0 * tx, 2.0 * ty, 2.0 * tz, cfg.max_range_m ** 2 - (tx * tx + ty * ty + tz * tz), -1.0))  # -D >= 0
    out = np.array(A, dtype=np.float32) @ pp.P
    ok = np.minimum.reduce(out[:5], axis=0) > 0.0
    ok &= out[5] >= 0.0
    return int(np.count_nonzero(ok))


def predict_n3d(points_world: np.ndarray, world_from_cameras_: np.ndarray, camera: CameraModel,
                config: N3DConfig | None = None, *, world_from_camera_now: np.ndarray | None = None) -> np.ndarray:
    """(M,) int: how many of the N points each of M camera poses sees.

    ``points_world``: (N, 3) metres; ``world_from_cameras_``: (M, 4, 4) or (4, 4).
    With ``config.require_visible_now`` (and ``world_from_camera_now`` given),
    only points visible from the current camera are counted.
    """
    cfg = config or N3DConfig()
    pts = np.asarray(points_world, dtype=float).reshape(-1, 3)
    wfc = np.asarray(world_from_cameras_, dtype=float)
    if wfc.ndim == 2:
        wfc = wfc[None]
    if wfc.ndim != 3 or wfc.shape[1:] != (4, 4):
        raise InvalidInputError(f"world_from_cameras must have shape (M, 4, 4), got {wfc.shape}")
    if not (np.all(np.isfinite(pts)) and np.all(np.isfinite(wfc))):
        raise InvalidInputError("predict_n3d: points or poses contain NaN or infinite values")
    return _predict(pts, wfc, camera, cfg, world_from_camera_now)


def _view_angle_ok(pts: np.ndarray, centre_now: np.ndarray, centres: np.ndarray, max_angle_deg: float) -> np.ndarray:
    """(M, N) bool: the angle between each point's viewing ray from ``centre_now`` and from each of the M
    ``centres`` is at most ``max_angle_deg`` (< 90).  One (M x 3) @ (3 x N) product on coordinates relative to
    ``centre_now``: with q = p - c_now and c = c_m - c_now, ``q.(q - c) >= cos * |q| |q - c|``, squared (both
    sides positive)."""
    q = pts - centre_now
    c = centres - centre_now
    sq = np.einsum("ij,ij->i", q, q)  # (N,) |q|^2
    G = c @ q.T  # (M, N) c.q
    dot = sq - G  # q.(q - c)
    dist2 = G
    np.multiply(G, -2.0, out=dist2)
    dist2 += sq
    dist2 += np.einsum("ij,ij->i", c, c)[:, None]  # |q - c|^2
    cos2 = math.cos(math.radians(max_angle_deg)) ** 2
    ok = dot > 0.0
    dist2 *= sq
    dist2 *= cos2
    ok &= dot * dot >= dist2
    return ok


def _predict(pts, wfc, camera, cfg, world_from_camera_now, prepared: PreparedPoints | None = None) -> np.ndarray:
    if pts.shape[0] == 0 or wfc.shape[0] == 0:
        return np.zeros(wfc.shape[0], dtype=np.int64)
    if (cfg.require_visible_now or cfg.max_view_angle_deg is not None) and world_from_camera_now is None:
        raise InvalidInputError(
            "N3D prediction needs world_from_camera_now (the current camera pose) for "
            + ("N3DConfig.require_visible_now" if cfg.require_visible_now else
               "the viewing-ray rule (N3DConfig.max_view_angle_deg); pass it, or set max_view_angle_deg=None"))
    if cfg.require_visible_now:
        now = np.asarray(world_from_camera_now, dtype=float).reshape(1, 4, 4)
        pts = pts[_visibility(PreparedPoints(pts, now[0, :3, 3]), now, camera, cfg)[0]]
        prepared = None
        if pts.shape[0] == 0:
            return np.zeros(wfc.shape[0], dtype=np.int64)
    pp = prepared if prepared is not None else PreparedPoints(pts, wfc[0, :3, 3])
    vis = _visibility(pp, wfc, camera, cfg)
    if cfg.max_view_angle_deg is not None:
        c_now = np.asarray(world_from_camera_now, dtype=float).reshape(4, 4)[:3, 3]
        vis &= _view_angle_ok(pts, c_now, wfc[:, :3, 3], cfg.max_view_angle_deg)
    return np.count_nonzero(vis, axis=1).astype(np.int64)


def n3d_of_end_poses(end_poses: np.ndarray, points_world: np.ndarray | None, camera: CameraModel | None,
                     config: N3DConfig | None = None, *, world_from_camera_now: np.ndarray | None = None,
                     prepared: PreparedPoints | None = None) -> np.ndarray:
    """(M,) int64 N3D of M planar base END poses ((M, 3) x, y, yaw): the step features' N3D column.

    Without points or camera (no perception) every N3D is 0.  ``prepared``: the points already in
    :class:`PreparedPoints` form (must match ``points_world``).  One pose with prepared points and
    neither ``require_visible_now`` nor the viewing-ray rule: :func:`_n3d_planar` (the filter's safe
    path); otherwise one :func:`_visibility` product over all poses.
    """
    m = end_poses.shape[0]
    if points_world is None or camera is None:
        return np.zeros(m, dtype=np.int64)
    cfg = config or N3DConfig()
    if m == 1 and prepared is not None and not cfg.require_visible_now and cfg.max_view_angle_deg is None:
        x, y, yaw = end_poses[0].tolist()
        return np.array((_n3d_planar(x, y, yaw, camera, cfg, prepared) if prepared.n else 0,), dtype=np.int64)
    pts = np.asarray(points_world, dtype=float).reshape(-1, 3)
    return _predict(pts, world_from_cameras(end_poses, camera), camera, cfg, world_from_camera_now, prepared)


__all__ = ["N3DConfig", "PreparedPoints", "n3d_of_end_poses", "predict_n3d", "prepared_points", "visible_mask",
           "world_from_cameras"]
