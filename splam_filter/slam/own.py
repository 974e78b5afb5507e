"""Our own keyframe monocular SLAM (PTAM-like), in OpenCV and numpy.

Pipeline, frame by frame (:meth:`OwnSlam.track`):

1. **Features**: ORB (``cv2.ORB``), ``n_features`` per frame.
2. **Initialisation** (two views): the first frame with enough features is the
   reference; later frames are matched to it (guided by where each reference
   feature was last seen), an essential matrix is fitted with RANSAC and
   decomposed (``recoverPose``); the pair is accepted only if the pixels
   themselves show parallax (the median angle between the matched rays that no
   rotation explains, ``init_min_observed_parallax_deg``), enough inliers survive
   the cheirality/reprojection checks, their median triangulation angle is at
   least ``init_min_parallax_deg`` and at most ``init_max_parallax_ratio`` times
   the observed one (pure rotation and featureless views never pass).  The scale is normalised
   so that the median depth seen from the reference is 1.  Both views become
   keyframes and a bundle adjustment refines them.
3. **Tracking** by projection: the points tracked in the last frame are
   projected under two motion hypotheses (constant velocity, then at rest: a
   ground robot slows to rest before it reverses) and matched within a
   window; the pose with the most ``solvePnPRansac`` + Levenberg–Marquardt
   inliers wins.  Then the whole local map (points of the last
   ``local_keyframes`` keyframes) is projected in a narrow window and the pose
   refined.  When the last frame's points are weak it searches the local map
   in a wider window, then falls back to brute-force matching against the
   local map's descriptors (independent of the prediction).
4. **Keyframes** are inserted when the tracked fraction of the last
   keyframe's points drops or the camera has moved far relative to the scene
   depth, or tracking is weak (``kf_weak_inliers``); new points are
   triangulated against the ``triangulation_neighbors`` previous keyframes,
   nearest first (epipolar, parallax, cheirality and reprojection checks),
   then a windowed bundle adjustment (last ``ba_window`` keyframes, the oldest
   ``ba_fixed_keyframes`` fixed, plus ``ba_anchor_keyframes`` older fixed
   keyframes whose observations anchor pose and scale) refines poses and points.
5. **Lost**: after ``lost_after_frames`` consecutive frames with too few PnP
   inliers the system is LOST.  With relocalisation on it matches each frame
   against the stored keyframes' points (PnP RANSAC) and reports RELOCALIZED
   on the first frame back; with relocalisation off (or after
   ``reloc_give_up_frames`` failures) it starts a new map (``map_id`` + 1).

Every frame without a pose is reported as LOST (or NOT_INITIALIZED while a
map is being initialised): the system never reports a pose it could not
verify.  The first frame with a pose after a reported LOST is RELOCALIZED,
whether the motion model picked the track up again (a drop-out shorter than
``lost_after_frames``) or relocalisation against the keyframes did.

Deterministic for a seed, and the seed matters: ORB and matching are
deterministic, and every RANSAC call sees its correspondences in an order drawn
from ``(seed, frame index, call)`` (OpenCV's RANSAC generator cannot be seeded).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from splam_filter.core.errors import ConfigError, DependencyNotInstalled, InvalidInputError
from splam_filter.core.events import EventHub, emit
from splam_filter.core.protocols import SlamOutput
from splam_filter.core.types import CameraModel, TrackingState
from splam_filter.slam.own_ba import bundle_adjust, parallax_deg, project, rotation_residual_deg, triangulate
from splam_filter.slam.own_match import match_brute_force, match_in_window

try:
    import cv2
except ImportError as e:  # pragma: no cover - opencv is a core dependency
    raise DependencyNotInstalled("opencv-python-headless", "core", "the own SLAM backend") from e


@dataclass(frozen=True)
class OwnSlamConfig:
    """Configuration of :class:`OwnSlam`.  Defaults (not from the paper, which used ORB-SLAM):

    Features: ``n_features=1000`` ORB features, ``scale_factor=1.2``, ``n_levels=8``
    (ORB-SLAM's values), ``fast_threshold=12``; ``detect_oversample=1`` (set >1 to detect that many times more
    and keep the strongest round-robin over ``grid_cell_px=40`` cells
    to spread features; on KITTI it did not help).
    Initialisation: ``init_min_parallax_deg=1.0`` median triangulation angle,
    ``init_min_points=60`` triangulated inliers, each kept with at least
    ``init_min_point_parallax_deg=1.0`` (was tied to ``0.5 * min_point_parallax_deg``; decoupled when
    that was lowered, see below), ``init_max_frames=90`` frames before the reference frame is replaced;
    ``init_min_observed_parallax_deg=0.5``, ``init_max_parallax_ratio=3``.
    Why (forward-motion scale collapse): driving forward from training:default's start the local scale
    (gt/slam, 0.5 m pieces) went 2.19 -> 5.65 in the first piece (drift 2.64, a step failure).  The cause
    was the initial pair, not the keyframes: it was accepted 13 frames in, after 4.3 cm of true forward
    motion (true median parallax 0.09 deg, from rendered depth), because the essential matrix fitted to
    nearly motionless pixels came out with a rotation 2.6 deg wrong and a translation 103 deg off
    (sideways), and the rotation error showed up as 2.36 deg of triangulated parallax: a gate on the
    reconstruction's own parallax selects the decompositions that invented parallax, the same selection
    bias as the per-point gate below, one level up (triangulated init points came out at 0.21 of their
    true depth relative to the baseline).  A sweep over the 0.4 m manoeuvre at that start: the median
    rotation residual of the matched rays (``own_ba.rotation_residual_deg``, pixels only) stays at
    0.5-0.9x the true parallax, while the decomposition's parallax jumps whenever its rotation is wrong
    (9.4 deg triangulated vs 0.93 deg true, rotation 8.6 deg off, at 0.39 m); ratios of good
    decompositions were <= 2.5, bad ones 5-30.  ``init_max_frames`` 60 -> 90 lets the reference span
    the whole 0.4 m forward leg (with 60 the honest gate did not initialise from training:default or
    walk_sw on the plain manoeuvre; with 90 all six free training starts initialise on the first).
    scripts/own_scale_check.py, 320x240 (measured before the seed reached RANSAC: every seed gave the same results then):
    scale drift (ATE % of path, tracked) before -> after: default_forward 2.64, local scales 2.19 -> 5.65
    -> 5.77 (6.30 %, failure STEP_ROTATION_ERROR) -> 1.07, 6.20 -> 5.83 (0.31 %, no failure);
    centre_west 1.06 (0.81 %) unchanged (same initial pair); east_north 1.07 (0.70 %) -> 1.09 (1.70 %)
    (the old pair, 12 frames in, was 64 deg off and happened to recover; the new one at 0.40 m is
    1.4 deg / 13 deg off after BA); reference loop unchanged (same initial pair): ATE 1.78 %, tracked
    100 %, drift 1.47.  The loop's remaining drift (scales 3.30 -> 4.66 over 21.9 m) is gradual, from
    the keyframes (below), not from the initialisation.  Cost: from a start with a far scene the honest
    gate needs more motion; map1:default (not tuned on) now initialises on the second manoeuvre, after the
    look-around, instead of the first (tests/loop/test_texture_search.py and the quick eval in
    tests/test_cli.py fail on that; left for a decision, thresholds not changed for it).
    Tracking: ``search_radius_px=15`` projection window (doubled on a retry),
    ``max_descriptor_distance=64`` Hamming, ``match_ratio=0.9``, PnP
    threshold ``pnp_reprojection_px=3.0``, ``min_inliers=30``.
    Keyframes: a new keyframe when at least ``kf_min_frames=2`` frames passed and
    the tracked fraction of the last keyframe's points is below
    ``kf_tracked_fraction=0.7``, fewer than ``kf_weak_inliers=100`` points are tracked,
    or the baseline exceeds ``kf_baseline_ratio=0.1`` of the median depth, or after
    ``kf_max_frames=20`` frames.  New points are triangulated against the
    ``triangulation_neighbors=6`` previous keyframes whose baseline is at least
    ``triangulation_min_baseline_ratio=0.05`` of the median scene depth, and need
    ``min_point_parallax_deg=0.5`` and ``max_reprojection_px=2.5``; ``point_parallax_gate="triangulated"``
    applies it to the triangulated point, ``"expected"`` (opt-in) to the parallax each ray would see at the
    map's median range (no dependence on the point's own noisy depth; plus half the threshold on the
    triangulated parallax against near-infinite points), at initialisation too.
    Why (scale drift): the per-point parallax is measured on the noisy triangulated point, so a
    threshold on it keeps the points whose noise increased the parallax, i.e. put them too close
    (synthetic, 1 px noise, 1 deg threshold: accepted depths 8 % short, median; no bias without the
    threshold); with nearest-first pairing most points are made just above the threshold, and on the
    training map's reference loop (320x240) new points came out 5-15 % closer than the existing map
    seen from the same keyframe (GT-triangulated check), worst during turns, so the map shrank
    (local scale gt/slam 1.00 -> 1.85 over the loop).  The pair-level baseline gate does not look at the
    point's depth, so it selects without that bias, and the per-point threshold is lowered to reject only
    near-infinite points.  Full reference loop (tracked 100 %, 1 map): ATE 2.93 % -> 1.78 % at 320x240,
    1.09 % -> 0.86 % at 640x480.  (Per-point threshold 0.3-0.4 alone also helped, 1.3-2.6 %, but erratically,
    and let in far noisy points: the short rendered drive's points-in-room check fell below 90 %.)
    The per-point bias is still there but small, and mostly not the threshold's: new keyframe points vs
    the map seen from the same keyframe (true depth from rendering) on the reference loop: accepted 0.946,
    all candidates passing cheirality/reprojection 0.957 (dropping points behind a camera truncates the
    far tail of the near-epipole points), the expected-parallax selection 0.968; synthetic 10 cm forward
    towards a wall, 1 px: 0.90 with the threshold on the triangulated parallax, 0.98 with the expected
    one.  Closed loop, ``"expected"`` vs the default (same run): reference loop ATE 1.78 -> 0.76 %,
    drift 1.47 -> 1.28, tracked 100 % both; default_forward drift 1.07 -> 1.04, east_north 1.09 -> 1.06,
    but centre_west lost track for 3 frames (tracked 99.2 %, driving at the west wall: the gate rejects the
    rays near the focus of expansion, probably where the wall ahead stays in view), and without the half-threshold
    floor the loop lost track too (ATE 1.75 %): promising, one run per drive, not the default yet.
    Bundle adjustment: window ``ba_window=10`` keyframes, oldest
    ``ba_fixed_keyframes=2`` fixed, plus ``ba_anchor_keyframes=10`` older ones fixed
    (on the training map's reference loop at 640x480, 2 neighbours and window 5 lost the
    track after the first arc, starved of new points; 6 neighbours, window 10 and the
    anchors cut the scale drift to 0.35 % ATE over the first map),
    ``ba_max_iterations=5``, Huber ``ba_huber_px=2.0``.  ``global_ba_keyframes=0`` (off): while the map has at most
    this many keyframes, every new keyframe adjusts ALL of them (only the first fixed) instead of the window -- the
    young map revisited, as PTAM's and ORB-SLAM's global adjustments do (an experiment: own SLAM's map made during the
    initialisation and the first straight leg over-rotates the first turn by 8-9 %, ``scripts/own_scale_check.py
    --oracle``, and the window holds the older keyframes fixed).  Measured on the reference loop, seed 0: it does not
    remove that drift (20 / 40 keyframes: 8.0 / 9.9 deg after the loop against 8.7, the 40 one lost track once;
    ``docs/results/own_rotation_drift_gba.json``), so it stays off.
    Lost after ``lost_after_frames=2`` consecutive failures; relocalisation
    needs ``reloc_min_inliers=40`` inliers and gives up (new map) after
    ``reloc_give_up_frames=60`` frames.
    """

    n_features: int = 1000
    scale_factor: float = 1.2
    n_levels: int = 8
    fast_threshold: int = 12
    detect_oversample: float = 1.0
    grid_cell_px: int = 40
    init_min_parallax_deg: float = 1.0
    init_min_points: int = 60
    init_min_point_parallax_deg: float = 1.0
    init_min_observed_parallax_deg: float = 0.5
    init_max_parallax_ratio: float = 3.0
    init_max_frames: int = 90
    init_search_radius_fraction: float = 0.15
    search_radius_px: float = 15.0
    max_descriptor_distance: int = 64
    match_ratio: float = 0.9
    pnp_reprojection_px: float = 3.0
    pnp_iterations: int = 100
    min_inliers: int = 30
    local_keyframes: int = 8
    kf_min_frames: int = 2
    kf_max_frames: int = 20
    kf_tracked_fraction: float = 0.7
    kf_baseline_ratio: float = 0.1
    kf_weak_inliers: int = 100
    triangulation_neighbors: int = 6
    triangulation_min_baseline_ratio: float = 0.05
    min_point_parallax_deg: float = 0.5
    point_parallax_gate: str = "triangulated"
    max_reprojection_px: float = 2.5
    ba_window: int = 10
    ba_fixed_keyframes: int = 2
    ba_anchor_keyframes: int = 10
    ba_max_iterations: int = 5
    global_ba_keyframes: int = 0
    ba_huber_px: float = 2.0
    lost_after_frames: int = 2
    relocalization: bool = True
    reloc_min_inliers: int = 40
    reloc_max_keyframes: int = 30
    reloc_give_up_frames: int = 60
    seed: int = 0

    def __post_init__(self) -> None:
        pos_int = (
            "n_features", "n_levels", "init_min_points", "init_max_frames", "pnp_iterations", "min_inliers",
            "local_keyframes", "kf_min_frames", "kf_max_frames", "kf_weak_inliers", "triangulation_neighbors", "ba_window",
            "lost_after_frames", "reloc_min_inliers", "reloc_max_keyframes", "reloc_give_up_frames",
        )
        for name in pos_int:
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise ConfigError(f"OwnSlamConfig.{name} must be an int >= 1, got {v!r}")
        for name in ("ba_fixed_keyframes", "ba_anchor_keyframes", "ba_max_iterations", "fast_threshold", "seed",
                     "global_ba_keyframes"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 0):
                raise ConfigError(f"OwnSlamConfig.{name} must be an int >= 0, got {v!r}")
        pos_float = (
            "init_min_parallax_deg", "search_radius_px", "pnp_reprojection_px", "min_point_parallax_deg",
            "max_reprojection_px", "ba_huber_px", "kf_baseline_ratio", "init_search_radius_fraction",
            "grid_cell_px", "init_min_point_parallax_deg",
        )
        for name in pos_float:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"OwnSlamConfig.{name} must be a finite number > 0, got {v!r}")
        v = self.triangulation_min_baseline_ratio
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise ConfigError(f"OwnSlamConfig.triangulation_min_baseline_ratio must be a finite number >= 0, got {v!r}")
        v = self.init_min_observed_parallax_deg
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise ConfigError(f"OwnSlamConfig.init_min_observed_parallax_deg must be a finite number >= 0, got {v!r}")
        v = self.init_max_parallax_ratio
        if not (isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 1.0):  # inf: no check
            raise ConfigError(f"OwnSlamConfig.init_max_parallax_ratio must be a number >= 1, got {v!r}")
        if self.point_parallax_gate not in ("expected", "triangulated"):
            raise ConfigError(f"OwnSlamConfig.point_parallax_gate must be 'expected' or 'triangulated', "
                              f"got {self.point_parallax_gate!r}")
        if not (isinstance(self.detect_oversample, (int, float)) and 1.0 <= self.detect_oversample <= 10.0):
            raise ConfigError(f"OwnSlamConfig.detect_oversample must be in [1, 10], got {self.detect_oversample!r}")
        if not 1.0 < self.scale_factor < 2.0:
            raise ConfigError(f"OwnSlamConfig.scale_factor must be in (1, 2), got {self.scale_factor}")
        for name in ("match_ratio", "kf_tracked_fraction"):
            v = getattr(self, name)
            if not 0.0 < v <= 1.0:
                raise ConfigError(f"OwnSlamConfig.{name} must be in (0, 1], got {v}")
        if not 0 < self.max_descriptor_distance <= 256:
            raise ConfigError("OwnSlamConfig.max_descriptor_distance must be in (0, 256]")
        if self.ba_fixed_keyframes >= self.ba_window:
            raise ConfigError(
                f"OwnSlamConfig.ba_fixed_keyframes ({self.ba_fixed_keyframes}) must be < ba_window ({self.ba_window})"
            )
        if self.kf_max_frames < self.kf_min_frames:
            raise ConfigError("OwnSlamConfig.kf_max_frames must be >= kf_min_frames")


# ----------------------------------------------------------------- the map
@dataclass(eq=False)
class _Keyframe:
    id: int
    frame_index: int
    Tcw: np.ndarray  # camera_from_slam
    uv: np.ndarray  # (K, 2) float
    desc: np.ndarray  # (K, 32) uint8
    pt: np.ndarray  # (K,) int64 map point id or -1


class _Points:
    """Growable arrays of map points."""

    def __init__(self) -> None:
        self.n = 0
        self.X = np.zeros((1024, 3))
        self.desc = np.zeros((1024, 32), np.uint8)
        self.alive = np.zeros(1024, bool)
        self.visible = np.zeros(1024, np.int32)
        self.found = np.zeros(1024, np.int32)

    def add(self, X: np.ndarray, desc: np.ndarray) -> np.ndarray:
        m = len(X)
        while self.n + m > len(self.X):
            cap = 2 * len(self.X)
            for name in ("X", "desc", "alive", "visible", "found"):
                a = getattr(self, name)
                b = np.zeros((cap,) + a.shape[1:], a.dtype)
                b[: self.n] = a[: self.n]
                setattr(self, name, b)
        ids = np.arange(self.n, self.n + m)
        self.X[ids] = X
        self.desc[ids] = desc
        self.alive[ids] = True
        self.visible[ids] = 1
        self.found[ids] = 1
        self.n += m
        return ids


@dataclass
class _Frame:
    index: int
    uv: np.ndarray
    desc: np.ndarray


@dataclass
class _InitRef:
    frame: _Frame
    last_uv: np.ndarray  # where each reference feature was last seen


@dataclass
class TrackStats:
    """Numbers of the last frame, for benchmarks and logs."""

    n_features: int = 0
    n_matches: int = 0
    n_inliers: int = 0
    new_keyframe: bool = False
    fallback_used: bool = False
    time_ms: float = 0.0
    extra: dict = field(default_factory=dict)


def _inv(T: np.ndarray) -> np.ndarray:
    R = T[:3, :3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def _pose_from_rt(rvec, tvec) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))[0]
    T[:3, 3] = np.asarray(tvec, dtype=float).reshape(3)
    return T


class OwnSlam:
    """A small keyframe monocular SLAM implementing :class:`~splam_filter.core.protocols.SlamBackend`."""

    name = "own"

    def __init__(self, camera: CameraModel, config: OwnSlamConfig | None = None, hub: EventHub | None = None) -> None:
        if not isinstance(camera, CameraModel):
            raise InvalidInputError(f"OwnSlam needs a CameraModel, got {type(camera).__name__}")
        self.camera = camera
        self.config = config or OwnSlamConfig()
        self.hub = hub
        self.K = camera.K
        c = self.config
        self._orb = cv2.ORB_create(
            nfeatures=c.n_features, scaleFactor=c.scale_factor, nlevels=c.n_levels, fastThreshold=c.fast_threshold
        )
        self._orb_detect = cv2.ORB_create(
            nfeatures=int(c.n_features * c.detect_oversample), scaleFactor=c.scale_factor, nlevels=c.n_levels,
            fastThreshold=c.fast_threshold,
        )
        self._reloc_enabled = c.relocalization
        self._closed = False
        self.map_id = 0
        self.last_stats = TrackStats()
        self.reset()

    # ------------------------------------------------------------ protocol
    def __repr__(self) -> str:
        return f"OwnSlam({self.camera.width_px}x{self.camera.height_px}, map_id={self.map_id}, kfs={len(self._kfs)})"

    def set_relocalization(self, enabled: bool) -> None:
        """Switch relocalisation against stored keyframes on or off (at run time)."""
        self._reloc_enabled = bool(enabled)

    def reset(self) -> None:
        """Forget the map and start over (the next map gets a new ``map_id``)."""
        if getattr(self, "_kfs", None):
            self.map_id += 1
        self._new_map_state()
        self._frame_index = -1
        self._last_reported = TrackingState.NOT_INITIALIZED

    def close(self) -> None:
        self._closed = True
        self._kfs = []
        self._pts = _Points()

    @property
    def n_keyframes(self) -> int:
        return len(self._kfs)

    @property
    def n_map_points(self) -> int:
        return int(self._pts.alive[: self._pts.n].sum())

    def keyframe_poses(self) -> list[np.ndarray]:
        """``slam_from_camera`` of every keyframe of the current map."""
        return [_inv(kf.Tcw) for kf in self._kfs]

    def track(self, image_rgb: np.ndarray, timestamp_s: float) -> SlamOutput:
        """Process one frame: (H, W, 3) RGB uint8 or (H, W) grayscale uint8."""
        if self._closed:
            raise InvalidInputError("OwnSlam.track called after close(); create a new OwnSlam")
        t0 = time.perf_counter()
        gray = self._to_gray(image_rgb)
        self._frame_index += 1
        kps, desc = self._detect(gray)
        if desc is None or len(kps) == 0:
            uv = np.zeros((0, 2))
            desc = np.zeros((0, 32), np.uint8)
        else:
            uv = cv2.KeyPoint_convert(kps).astype(float).reshape(-1, 2)
        frame = _Frame(self._frame_index, uv, desc)
        self.last_stats = TrackStats(n_features=len(uv))
        map_before = self.map_id
        state, Tcw, pts = self._process(frame)
        if state is TrackingState.OK and self._last_reported is TrackingState.LOST and self.map_id == map_before:
            state = TrackingState.RELOCALIZED  # back after a reported loss, in the same map
        self._last_reported = state
        self.last_stats.time_ms = 1000.0 * (time.perf_counter() - t0)
        out = SlamOutput(
            timestamp_s=float(timestamp_s),
            tracking=state,
            slam_from_camera=None if Tcw is None else _inv(Tcw),
            points_slam=pts if pts is not None else np.zeros((0, 3)),
            n_keyframes=len(self._kfs),
            map_id=self.map_id,
            point_ids=(self._last_ids.copy() if state is TrackingState.OK and pts is not None
                       and len(self._last_ids) == len(pts) else None),
        )
        emit(self.hub, "slam.own.frame", float(timestamp_s), frame_index=frame.index, tracking=state,
             n_inliers=self.last_stats.n_inliers, n_keyframes=len(self._kfs), time_ms=self.last_stats.time_ms)
        return out

    # ------------------------------------------------------------ internals
    def _to_gray(self, image: np.ndarray) -> np.ndarray:
        img = np.asarray(image)
        if img.dtype != np.uint8:
            raise InvalidInputError(f"OwnSlam.track needs a uint8 image, got dtype {img.dtype}")
        if img.ndim == 3 and img.shape[2] == 3:
            gray = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
        elif img.ndim == 2:
            gray = img
        else:
            raise InvalidInputError(f"OwnSlam.track needs (H, W, 3) RGB or (H, W) gray, got shape {img.shape}")
        if gray.shape != (self.camera.height_px, self.camera.width_px):
            raise InvalidInputError(
                f"image is {gray.shape[1]}x{gray.shape[0]} but the camera model is "
                f"{self.camera.width_px}x{self.camera.height_px}; resize the image or pass the matching CameraModel"
            )
        return gray

    def _detect(self, gray: np.ndarray):
        """ORB keypoints spread over the image: detect ``oversample`` x more, keep the best per grid cell."""
        c = self.config
        if c.detect_oversample == 1.0:
            return self._orb.detectAndCompute(gray, None)  # one image pyramid (identical to detect + compute)
        kps = self._orb_detect.detect(gray, None)
        if len(kps) > c.n_features:
            h, w = gray.shape
            cell = c.grid_cell_px
            gw = int(math.ceil(w / cell))
            pts = np.array([k.pt for k in kps])
            resp = np.array([k.response for k in kps])
            cid = (pts[:, 1] // cell).astype(np.int64) * gw + (pts[:, 0] // cell).astype(np.int64)
            order = np.lexsort((-resp, cid))
            cs = cid[order]
            first = np.ones(cs.size, bool)
            first[1:] = cs[1:] != cs[:-1]
            starts = np.maximum.accumulate(np.where(first, np.arange(cs.size), 0))
            rank = np.arange(cs.size) - starts  # rank of each keypoint inside its cell
            # round-robin over cells: all rank-0 first (by response), then rank-1, ...
            pick = order[np.lexsort((-resp[order], rank))][: c.n_features]
            kps = [kps[i] for i in np.sort(pick)]
        if not kps:
            return [], None
        return self._orb.compute(gray, kps)

    def _new_map_state(self) -> None:
        self._kfs: list[_Keyframe] = []
        self._pts = _Points()
        self._init_ref: _InitRef | None = None
        self._state = "init"  # init | track | lost
        self._Tcw_last: np.ndarray | None = None
        self._velocity = np.eye(4)
        self._n_fail = 0
        self._n_reloc_fail = 0
        self._frames_since_kf = 0
        self._local_ids = np.zeros(0, np.int64)
        self._last_ids = np.zeros(0, np.int64)  # map points tracked in the last frame
        self._median_depth = 1.0

    def _sample_order(self, n: int, salt: int) -> np.ndarray:
        """A permutation of ``n`` correspondences drawn from ``(seed, frame index, salt)``.

        OpenCV's RANSAC (``solvePnPRansac``; USAC in ``findEssentialMat``) draws its minimal samples from a
        generator with a FIXED state that ``cv2.setRNGSeed`` does not reach (measured on OpenCV 5.1: the same
        inliers for every seed).  Feeding the correspondences in a seeded order makes the samples, and so the
        system's random choices, depend on the seed, as ORB-SLAM's own RANSAC does; the same seed gives the same
        order, so a run stays reproducible.
        """
        rng = np.random.default_rng((self.config.seed, self._frame_index, salt))
        return rng.permutation(n)

    def _process(self, frame: _Frame):
        if self._state == "init":
            return self._initialize(frame)
        if self._state == "track":
            Tcw_pred = self._velocity @ self._Tcw_last
            # a ground robot slows to rest before it reverses: constant velocity, then at rest
            preds = [Tcw_pred, self._Tcw_last] if self._n_fail == 0 else [Tcw_pred]
            res = self._track_local(frame, preds, allow_fallback=True)
            if res is not None:
                Tcw, ids, kp_idx = res
                self._last_ids = ids
                self._n_fail = 0
                self._velocity = Tcw @ _inv(self._Tcw_last)
                self._Tcw_last = Tcw
                self._maybe_keyframe(frame, Tcw, ids, kp_idx)
                return TrackingState.OK, Tcw, self._pts.X[ids].copy()
            self._n_fail += 1
            self._Tcw_last = Tcw_pred  # keep extrapolating through a brief drop-out
            if self._n_fail >= self.config.lost_after_frames:
                self._state = "lost"
                self._n_reloc_fail = 0
                emit(self.hub, "slam.own.lost", 0.0, frame_index=frame.index)
                if not self._reloc_enabled:
                    self._start_new_map()
            return TrackingState.LOST, None, None
        # lost
        if self._reloc_enabled:
            res = self._relocalize(frame)
            if res is not None:
                Tcw, ids, kp_idx = res
                self._state = "track"
                self._n_fail = 0
                self._velocity = np.eye(4)
                self._Tcw_last = Tcw
                emit(self.hub, "slam.own.relocalized", 0.0, frame_index=frame.index)
                return TrackingState.RELOCALIZED, Tcw, self._pts.X[ids].copy()
            self._n_reloc_fail += 1
            if self._n_reloc_fail >= self.config.reloc_give_up_frames:
                self._start_new_map()
        else:
            self._start_new_map()
        return TrackingState.LOST, None, None

    def _start_new_map(self) -> None:
        self.map_id += 1
        self._new_map_state()

    # ---------------------------------------------------------- initialise
    def _initialize(self, frame: _Frame):
        c = self.config
        not_init = TrackingState.NOT_INITIALIZED  # also while building a new map after a loss (as ORB-SLAM3)
        if len(frame.uv) < c.init_min_points * 2:
            if self._init_ref is not None and frame.index - self._init_ref.frame.index > c.init_max_frames:
                self._init_ref = None
            return not_init, None, None
        ref = self._init_ref
        if ref is None or frame.index - ref.frame.index > c.init_max_frames:
            self._init_ref = _InitRef(frame, frame.uv.copy())
            return not_init, None, None
        radius = c.init_search_radius_fraction * max(self.camera.width_px, self.camera.height_px)
        qi, ki = match_brute_force(ref.frame.desc, frame.desc, c.max_descriptor_distance, 0.8)
        near = np.linalg.norm(ref.last_uv[qi] - frame.uv[ki], axis=1) <= radius
        qi, ki = qi[near], ki[near]
        if len(qi) < c.init_min_points:
            self._init_ref = _InitRef(frame, frame.uv.copy())
            return not_init, None, None
        ref.last_uv[qi] = frame.uv[ki]
        p1 = ref.frame.uv[qi]
        p2 = frame.uv[ki]
        order = self._sample_order(len(p1), 1)
        E, mask_o = cv2.findEssentialMat(p1[order], p2[order], self.K, method=cv2.USAC_ACCURATE, prob=0.999,
                                         threshold=1.0)
        if E is None or E.shape != (3, 3):
            return not_init, None, None
        mask = np.empty_like(mask_o)
        mask[order] = mask_o  # back to the order of p1, p2
        inl = mask.ravel() > 0
        # the parallax the pixels show, whatever the decomposition: near-zero motion (forward, near the focus
        # of expansion) fits an essential matrix with a wrong rotation and a sideways translation whose
        # triangulated points show parallax the views do not have
        _, res_deg = rotation_residual_deg(self.K, p1[inl], p2[inl])
        observed = float(np.median(res_deg)) if res_deg.size else 0.0
        self.last_stats.extra = {"init_observed_parallax_deg": observed}
        if observed < c.init_min_observed_parallax_deg:
            return not_init, None, None
        # recoverPose picks (R, t) by cheirality; its own mask drops points farther than 50 baselines,
        # so the points are triangulated and checked here from the essential-matrix inliers
        _, R, t, _ = cv2.recoverPose(E, p1, p2, self.K, mask=mask.copy())
        T1 = np.eye(4)
        T2 = np.eye(4)
        T2[:3, :3] = R
        T2[:3, 3] = t.ravel()
        X = triangulate(self.K, T1, T2, p1[inl], p2[inl])
        ok = self._good_points(T1, T2, X, p1[inl], p2[inl], min_parallax=0.0)
        par = parallax_deg(T1, T2, X[ok])
        self.last_stats.n_matches = int(len(qi))
        self.last_stats.extra.update(init_points=int(ok.sum()), init_parallax_deg=float(np.median(par)) if par.size else 0.0)
        if ok.sum() < c.init_min_points or np.median(par) < c.init_min_parallax_deg:
            return not_init, None, None
        # a decomposition that shows much more parallax than the pixels do has a wrong rotation
        if np.median(par) > c.init_max_parallax_ratio * observed:
            return not_init, None, None
        # keep points with enough individual parallax too
        sel = np.flatnonzero(inl)[ok]
        if c.point_parallax_gate == "expected":
            rng_med = float(np.median(np.linalg.norm(X[ok], axis=1)))  # camera 1 is the origin
            good_par = self._expected_parallax(T1, T2, p1[inl][ok], rng_med) >= c.init_min_point_parallax_deg
        else:
            good_par = par >= c.init_min_point_parallax_deg
        sel, Xg = sel[good_par], X[ok][good_par]
        if len(sel) < c.init_min_points:
            return not_init, None, None
        # normalise scale: median depth in the reference view = 1
        med = float(np.median(Xg[:, 2]))
        Xg = Xg / med
        T2[:3, 3] /= med
        kf0 = _Keyframe(0, ref.frame.index, T1, ref.frame.uv, ref.frame.desc, -np.ones(len(ref.frame.uv), np.int64))
        kf1 = _Keyframe(1, frame.index, T2, frame.uv, frame.desc, -np.ones(len(frame.uv), np.int64))
        ids = self._pts.add(Xg, frame.desc[ki[sel]])
        kf0.pt[qi[sel]] = ids
        kf1.pt[ki[sel]] = ids
        self._kfs = [kf0, kf1]
        self._local_bundle_adjust(initial=True)
        # renormalise after BA (the gauge of a 2-view BA includes scale)
        Tcw0 = self._kfs[0].Tcw
        live = ids[self._pts.alive[ids]]
        depth = (self._pts.X[live] @ Tcw0[:3, :3].T + Tcw0[:3, 3])[:, 2]
        s = float(np.median(depth)) if depth.size else 1.0
        if not s > 0 or live.size < c.init_min_points // 2:
            self._new_map_state()
            return not_init, None, None
        self._pts.X[: self._pts.n] /= s
        self._kfs[1].Tcw[:3, 3] /= s
        self._median_depth = 1.0  # the scale normalisation above
        self._state = "track"
        self._Tcw_last = self._kfs[1].Tcw.copy()
        # constant velocity per frame from the two views (exact when they are consecutive)
        gap = max(1, frame.index - ref.frame.index)
        self._velocity = self._kfs[1].Tcw @ _inv(self._kfs[0].Tcw) if gap == 1 else np.eye(4)
        self._frames_since_kf = 0
        self._update_local_map()
        self.last_stats.n_inliers = int(live.size)
        self.last_stats.new_keyframe = True
        emit(self.hub, "slam.own.initialized", 0.0, frame_index=frame.index, n_points=int(live.size), map_id=self.map_id)
        tracked = self._kfs[1].pt[self._kfs[1].pt >= 0]
        tracked = tracked[self._pts.alive[tracked]]
        self._last_ids = tracked
        return TrackingState.OK, self._kfs[1].Tcw.copy(), self._pts.X[tracked].copy()

    def _good_points(self, T1, T2, X, uv1, uv2, min_parallax: float) -> np.ndarray:
        c = self.config
        if len(X) == 0:
            return np.zeros(0, bool)
        pr1, z1 = project(self.K, T1, X)
        pr2, z2 = project(self.K, T2, X)
        e1 = np.linalg.norm(pr1 - uv1, axis=1)
        e2 = np.linalg.norm(pr2 - uv2, axis=1)
        ok = (z1 > 0) & (z2 > 0) & (e1 < c.max_reprojection_px) & (e2 < c.max_reprojection_px) & np.all(np.isfinite(X), 1)
        if min_parallax > 0:
            ok &= parallax_deg(T1, T2, X) >= min_parallax
        return ok

    # -------------------------------------------------------------- track
    def _update_local_map(self) -> None:
        ids = np.concatenate([kf.pt[kf.pt >= 0] for kf in self._kfs[-self.config.local_keyframes:]])
        ids = np.unique(ids)
        self._local_ids = ids[self._pts.alive[ids]]

    def _project_match(self, frame: _Frame, Tcw: np.ndarray, ids: np.ndarray, radius: float, count_visible: bool):
        c = self.config
        if ids.size == 0 or len(frame.uv) == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        uv, z = project(self.K, Tcw, self._pts.X[ids])
        w, h = self.camera.width_px, self.camera.height_px
        vis = (z > 1e-3) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        vids = ids[vis]
        if count_visible:
            self._pts.visible[vids] += 1
        qi, ki, _ = match_in_window(uv[vis], self._pts.desc[vids], frame.uv, frame.desc, radius,
                                    c.max_descriptor_distance, c.match_ratio)
        return vids[qi], ki

    def _solve_pnp(self, X: np.ndarray, uv: np.ndarray, Tcw_guess: np.ndarray | None, salt: int, iterations: int):
        c = self.config
        if len(X) < max(6, c.min_inliers // 2):
            return None
        order = self._sample_order(len(X), salt)
        ok, rvec, tvec, inl = cv2.solvePnPRansac(
            X[order].astype(np.float64), uv[order].astype(np.float64), self.K, None,
            iterationsCount=iterations, reprojectionError=c.pnp_reprojection_px, confidence=0.999,
            flags=cv2.SOLVEPNP_AP3P,
        )
        if not ok or inl is None or len(inl) < 6:
            return None
        inl = order[inl.ravel()]
        rvec, tvec = cv2.solvePnPRefineLM(X[inl].astype(np.float64), uv[inl].astype(np.float64), self.K, None, rvec, tvec)
        return _pose_from_rt(rvec, tvec)

    def _pose_from_matches(self, X: np.ndarray, uv: np.ndarray, salt: int, iterations: int):
        """PnP RANSAC + refinement: ``(Tcw, n_inliers)``, or None unless at least ``min_inliers`` inliers."""
        Tcw = self._solve_pnp(X, uv, None, salt, iterations)
        if Tcw is None:
            return None
        Tcw, inl = self._refine(Tcw, X, uv)
        n = int(inl.sum())
        return (Tcw, n) if n >= self.config.min_inliers else None

    def _refine(self, Tcw: np.ndarray, X: np.ndarray, uv: np.ndarray):
        """Inliers by reprojection, then LM on them.  Returns (Tcw, inlier mask)."""
        c = self.config
        for _ in range(2):
            pr, z = project(self.K, Tcw, X)
            inl = (z > 0) & (np.linalg.norm(pr - uv, axis=1) < c.pnp_reprojection_px)
            if inl.sum() < 6:
                return Tcw, inl
            rvec = cv2.Rodrigues(Tcw[:3, :3])[0]
            tvec = Tcw[:3, 3].reshape(3, 1).copy()
            rvec, tvec = cv2.solvePnPRefineLM(X[inl], uv[inl], self.K, None, rvec, tvec)
            Tcw = _pose_from_rt(rvec, tvec)
        pr, z = project(self.K, Tcw, X)
        inl = (z > 0) & (np.linalg.norm(pr - uv, axis=1) < c.pnp_reprojection_px)
        return Tcw, inl

    def _track_local(self, frame: _Frame, preds: list[np.ndarray], allow_fallback: bool):
        """Pose of ``frame`` from the local map, starting from one or more predicted poses.

        Pass 1 matches the points tracked in the last frame around each prediction (in order; a
        strong hypothesis ends the search) and keeps the pose with the most PnP inliers; when that
        is weak, the whole local map is searched in a wider window, then (``allow_fallback``) by
        brute force.  Pass 2 projects the whole local map around the pose found, in a narrow window.
        """
        c = self.config
        st = self.last_stats
        r = c.search_radius_px
        best = None  # (Tcw, n_inliers)
        n_best_matches = 0
        last = self._last_ids[self._pts.alive[self._last_ids]] if self._last_ids.size else self._last_ids
        sources = [last] if last.size >= c.min_inliers else []
        for src in sources + [self._local_ids]:
            for k, P in enumerate(preds):
                ids, ki = self._project_match(frame, P, src, r if src is last else 2.5 * r, False)
                n_best_matches = max(n_best_matches, len(ids))
                if len(ids) < c.min_inliers:
                    continue
                res = self._pose_from_matches(self._pts.X[ids], frame.uv[ki], 2 + k, c.pnp_iterations)
                if res is not None and (best is None or res[1] > best[1]):
                    best = res
                if best is not None and best[1] >= max(3 * c.min_inliers, 0.6 * len(src)):
                    break
            if best is not None:
                break
        Tcw = None if best is None else best[0]
        if Tcw is None and allow_fallback and self._local_ids.size:
            # brute force against the local map, independent of the prediction
            st.fallback_used = True
            loc = self._local_ids
            ia, ib = match_brute_force(self._pts.desc[loc], frame.desc, c.max_descriptor_distance, 0.8)
            if len(ia) >= c.min_inliers:
                res = self._pose_from_matches(self._pts.X[loc[ia]], frame.uv[ib], 9, 3 * c.pnp_iterations)
                Tcw = None if res is None else res[0]
        if Tcw is None:
            st.n_matches = int(n_best_matches)
            return None
        # second, narrow pass with the refined pose
        ids, ki = self._project_match(frame, Tcw, self._local_ids, max(4.0, 0.4 * c.search_radius_px), True)
        st.n_matches = int(len(ids))
        if len(ids) < c.min_inliers:
            return None
        Tcw, inl = self._refine(Tcw, self._pts.X[ids], frame.uv[ki])
        st.n_inliers = int(inl.sum())
        if inl.sum() < c.min_inliers:
            return None
        ids, ki = ids[inl], ki[inl]
        self._pts.found[ids] += 1
        return Tcw, ids, ki

    # ------------------------------------------------------------ keyframes
    def _maybe_keyframe(self, frame: _Frame, Tcw: np.ndarray, ids: np.ndarray, kp_idx: np.ndarray) -> None:
        c = self.config
        self._frames_since_kf += 1
        last = self._kfs[-1]
        n_ref = int(np.count_nonzero(last.pt >= 0))
        baseline = float(np.linalg.norm(_inv(Tcw)[:3, 3] - _inv(last.Tcw)[:3, 3]))
        need = self._frames_since_kf >= c.kf_max_frames or (
            self._frames_since_kf >= c.kf_min_frames
            and (len(ids) < c.kf_tracked_fraction * n_ref or baseline > c.kf_baseline_ratio * self._median_depth
                 or len(ids) < c.kf_weak_inliers)
        )
        if not need:
            return
        kf = _Keyframe(last.id + 1, frame.index, Tcw.copy(), frame.uv, frame.desc, -np.ones(len(frame.uv), np.int64))
        kf.pt[kp_idx] = ids
        self._pts.desc[ids] = frame.desc[kp_idx]  # latest appearance
        self._kfs.append(kf)
        self._frames_since_kf = 0
        n_new = 0
        # nearest first (the most similar views match best); a feature without enough parallax there
        # stays free for the next, farther keyframe
        for nb in self._triangulation_partners(kf):
            n_new += self._triangulate_pair(kf, nb)
        self._local_bundle_adjust(initial=False, full=len(self._kfs) <= c.global_ba_keyframes)
        self._cull_points()
        # median depth of the new keyframe's points (keyframe baseline criterion)
        p = kf.pt[kf.pt >= 0]
        p = p[self._pts.alive[p]]
        if p.size:
            self._median_depth = float(np.median((self._pts.X[p] @ kf.Tcw[:3, :3].T + kf.Tcw[:3, 3])[:, 2]))
        self._update_local_map()
        self.last_stats.new_keyframe = True
        self.last_stats.extra["new_points"] = n_new
        emit(self.hub, "slam.own.keyframe", 0.0, frame_index=frame.index, n_keyframes=len(self._kfs), new_points=n_new)

    def _triangulation_partners(self, kf: _Keyframe) -> list[_Keyframe]:
        """The previous ``triangulation_neighbors`` keyframes, nearest first, whose baseline to ``kf`` is at
        least ``triangulation_min_baseline_ratio`` times the median scene depth (a pair-level parallax gate
        that, unlike the per-point parallax, does not depend on the noisy triangulated depth)."""
        c = self.config
        centre = _inv(kf.Tcw)[:3, 3]
        min_baseline = c.triangulation_min_baseline_ratio * self._median_depth
        return [nb for nb in self._kfs[-1 - c.triangulation_neighbors : -1][::-1]
                if nb is not kf and np.linalg.norm(_inv(nb.Tcw)[:3, 3] - centre) >= min_baseline]

    def _triangulate_pair(self, a: _Keyframe, b: _Keyframe) -> int:
        c = self.config
        fa = np.flatnonzero(a.pt < 0)
        fb = np.flatnonzero(b.pt < 0)
        if fa.size < 8 or fb.size < 8:
            return 0
        ia, ib = match_brute_force(a.desc[fa], b.desc[fb], c.max_descriptor_distance, 0.8)
        if ia.size < 8:
            return 0
        ia, ib = fa[ia], fb[ib]
        # epipolar check with the known relative pose
        T_ab = a.Tcw @ _inv(b.Tcw)
        R, t = T_ab[:3, :3], T_ab[:3, 3]
        tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
        Kinv = np.linalg.inv(self.K)
        F = Kinv.T @ tx @ R @ Kinv
        xa = np.c_[a.uv[ia], np.ones(ia.size)]
        xb = np.c_[b.uv[ib], np.ones(ib.size)]
        lines = xb @ F.T  # epipolar lines in a
        d = np.abs((lines * xa).sum(1)) / np.maximum(np.hypot(lines[:, 0], lines[:, 1]), 1e-12)
        ep = d < 2.0 * c.max_reprojection_px
        ia, ib = ia[ep], ib[ep]
        if ia.size == 0:
            return 0
        X = triangulate(self.K, a.Tcw, b.Tcw, a.uv[ia], b.uv[ib])
        if c.point_parallax_gate == "expected":
            # plus half the threshold on the triangulated parallax, to keep out near-infinite points
            ok = self._good_points(a.Tcw, b.Tcw, X, a.uv[ia], b.uv[ib], 0.5 * c.min_point_parallax_deg)
            ok &= self._expected_parallax(a.Tcw, b.Tcw, a.uv[ia], self._map_range(a)) >= c.min_point_parallax_deg
        else:
            ok = self._good_points(a.Tcw, b.Tcw, X, a.uv[ia], b.uv[ib], c.min_point_parallax_deg)
        if not ok.any():
            return 0
        ids = self._pts.add(X[ok], a.desc[ia[ok]])
        a.pt[ia[ok]] = ids
        b.pt[ib[ok]] = ids
        return int(ok.sum())

    def _map_range(self, kf: _Keyframe) -> float:
        """Median distance from ``kf``'s centre to the map points it sees (the scene-depth prior)."""
        m = kf.pt[kf.pt >= 0]
        m = m[self._pts.alive[m]]
        if m.size == 0:
            return self._median_depth
        return float(np.median(np.linalg.norm(self._pts.X[m] @ kf.Tcw[:3, :3].T + kf.Tcw[:3, 3], axis=1)))

    def _expected_parallax(self, T1: np.ndarray, T2: np.ndarray, uv1: np.ndarray, range_: float) -> np.ndarray:
        """Parallax (degrees) each ray of view 1 would see at the distance ``range_`` from camera 1.

        It depends on the pair's baseline and the ray's angle to it, not on the point's own triangulated
        depth, so a threshold on it selects points without favouring those whose noise put them close.
        """
        rays = np.c_[uv1, np.ones(len(uv1))] @ np.linalg.inv(self.K).T
        Xc = rays * (range_ / np.linalg.norm(rays, axis=1, keepdims=True))
        Xw = (Xc - T1[:3, 3]) @ T1[:3, :3]
        return parallax_deg(T1, T2, Xw)

    def _local_bundle_adjust(self, initial: bool, full: bool = False) -> None:
        c = self.config
        window = self._kfs if full else self._kfs[-c.ba_window:]
        if initial or full:
            fixed = np.array([True] + [False] * (len(window) - 1))
        else:
            n_fix = min(c.ba_fixed_keyframes, len(window) - 1) if len(self._kfs) > len(window) else max(1, min(c.ba_fixed_keyframes, len(window) - 1))
            fixed = np.array([i < n_fix for i in range(len(window))])
        # older keyframes, held fixed: their observations of the window's points anchor pose and scale
        n_anchor = min(c.ba_anchor_keyframes, len(self._kfs) - len(window))
        if n_anchor > 0 and not initial:  # (none when full: the window is every keyframe)
            window = self._kfs[-c.ba_window - n_anchor:]
            fixed = np.r_[np.ones(n_anchor, bool), fixed]
        obs_k, obs_p, obs_uv, obs_kp = [], [], [], []
        for j, kf in enumerate(window):
            m = np.flatnonzero(kf.pt >= 0)
            m = m[self._pts.alive[kf.pt[m]]]
            obs_k.append(np.full(m.size, j))
            obs_p.append(kf.pt[m])
            obs_uv.append(kf.uv[m])
            obs_kp.append(m)
        ok_ = np.concatenate(obs_k)
        op = np.concatenate(obs_p)
        ouv = np.concatenate(obs_uv)
        okp = np.concatenate(obs_kp)
        if op.size == 0:
            return
        uniq, local = np.unique(op, return_inverse=True)
        # only points seen at least twice, at least once by a free keyframe, are adjusted
        cnt = np.bincount(local)
        free_cnt = np.bincount(local, weights=(~fixed[ok_]).astype(float), minlength=len(uniq))
        keep = (cnt[local] >= 2) & (free_cnt[local] > 0)
        if not keep.any():
            return
        ok_, op, ouv, okp = ok_[keep], op[keep], ouv[keep], okp[keep]
        uniq, local = np.unique(op, return_inverse=True)
        poses, X, err = bundle_adjust(self.K, [kf.Tcw for kf in window], fixed, self._pts.X[uniq], ok_, local, ouv,
                                      c.ba_huber_px, c.ba_max_iterations)
        for kf, T in zip(window, poses):
            kf.Tcw = T
        self._pts.X[uniq] = X
        # drop outlier observations
        bad = err > 2.0 * c.max_reprojection_px
        for j in np.unique(ok_[bad]):
            sel = bad & (ok_ == j)
            window[j].pt[okp[sel]] = -1
        self.last_stats.extra["ba_obs"] = int(op.size)
        self.last_stats.extra["ba_outliers"] = int(bad.sum())

    def _cull_points(self) -> None:
        p = self._pts
        n = p.n
        bad = p.alive[:n] & (p.visible[:n] >= 6) & (p.found[:n] < 0.25 * p.visible[:n])
        if bad.any():
            p.alive[:n][bad] = False

    # ------------------------------------------------------------ relocalise
    def _relocalize(self, frame: _Frame):
        c = self.config
        if not self._kfs or len(frame.uv) < c.reloc_min_inliers:
            return None
        n = len(self._kfs)
        cand = np.unique(np.linspace(0, n - 1, min(n, c.reloc_max_keyframes)).round().astype(int))[::-1]
        best = None
        for j in cand:
            kf = self._kfs[j]
            has = np.flatnonzero(kf.pt >= 0)
            has = has[self._pts.alive[kf.pt[has]]]
            if has.size < c.reloc_min_inliers:
                continue
            ia, ib = match_brute_force(kf.desc[has], frame.desc, c.max_descriptor_distance, 0.75)
            if ia.size < c.reloc_min_inliers:
                continue
            ids = kf.pt[has[ia]]
            Tcw = self._solve_pnp(self._pts.X[ids], frame.uv[ib], None, 10 + int(j), 300)
            if Tcw is None:
                continue
            Tcw, inl = self._refine(Tcw, self._pts.X[ids], frame.uv[ib])
            if inl.sum() >= c.reloc_min_inliers and (best is None or inl.sum() > best[1]):
                best = (Tcw, int(inl.sum()), j)
        if best is None:
            return None
        Tcw, _, j = best
        # track the local map around that keyframe
        lo = max(0, j - c.local_keyframes // 2)
        ids = np.concatenate([kf.pt[kf.pt >= 0] for kf in self._kfs[lo : lo + c.local_keyframes]])
        ids = np.unique(ids)
        saved = self._local_ids
        self._local_ids = ids[self._pts.alive[ids]]
        saved_last = self._last_ids
        self._last_ids = np.zeros(0, np.int64)
        res = self._track_local(frame, [Tcw], allow_fallback=False)
        self._last_ids = saved_last if res is None else res[1]
        if res is None or self.last_stats.n_inliers < c.reloc_min_inliers:
            self._local_ids = saved
            return None
        return res
