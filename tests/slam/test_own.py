"""Tests of our own keyframe monocular SLAM on synthetic scenes, the KITTI clip and MuJoCo renders."""

import math
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from splam_filter.core.alignment import ate_rmse
from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.core.protocols import SlamBackend
from splam_filter.core.types import CameraModel, TrackingState
from splam_filter.slam.failure import FailureMonitor, FailureReason
from splam_filter.slam.own import OwnSlam, OwnSlamConfig
from splam_filter.slam.own_ba import bundle_adjust, project
from splam_filter.slam.own_match import hamming, match_brute_force, match_in_window

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
CAM = CameraModel.from_fovy(320, 240, 60.0)


# ------------------------------------------------------- a synthetic scene
def _texture(rng, w, h):
    img = np.full((h, w), 128, np.uint8)
    n = w * h // 150
    for x, y, r, c, sq in zip(rng.integers(0, w, n), rng.integers(0, h, n), rng.integers(2, 9, n),
                              rng.integers(0, 256, n), rng.random(n) < 0.5):
        if sq:
            cv2.rectangle(img, (int(x - r), int(y - r)), (int(x + r), int(y + r)), int(c), -1)
        else:
            cv2.circle(img, (int(x), int(y)), int(r), int(c), -1, cv2.LINE_AA)
    return cv2.GaussianBlur(img, (3, 3), 0.8)


def make_planes(seed=0, ppm=100):
    """Textured planes (a back wall, a floor, a box front) in the scene frame (camera axes at the start)."""
    rng = np.random.default_rng(seed)
    planes = [
        (np.array([-6.0, -3.0, 7.0]), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), 12.0, 4.2),
        (np.array([-6.0, 1.2, 7.0]), np.array([1.0, 0, 0]), np.array([0, 0, -1.0]), 12.0, 6.0),
        (np.array([-2.5, -1.0, 4.0]), np.array([1.0, 0, 0]), np.array([0, 1.0, 0]), 2.0, 2.2),
    ]
    return [(o, u, v, a, b, _texture(rng, int(a * ppm), int(b * ppm)), ppm) for o, u, v, a, b in planes]


def render_planes(K, Tcw, planes, wh=(320, 240)):
    """Gray image of the planes seen from ``Tcw`` (camera_from_scene), drawn back to front."""
    img = np.zeros((wh[1], wh[0]), np.uint8)
    R, t = Tcw[:3, :3], Tcw[:3, 3]
    for o, u, v, a, b, tex, ppm in planes:
        H = K @ np.c_[R @ u, R @ v, R @ o + t] @ np.diag([1 / ppm, 1 / ppm, 1.0])
        warped = cv2.warpPerspective(tex, H, wh, flags=cv2.INTER_LINEAR)
        mask = cv2.warpPerspective(np.full(tex.shape, 255, np.uint8), H, wh, flags=cv2.INTER_NEAREST)
        img[mask > 0] = warped[mask > 0]
    return img


def scene_from_camera(i):
    """Camera i: forward and sideways 1.2 cm per frame, turning 0.11 deg per frame."""
    a = 0.002 * i
    T = np.eye(4)
    T[:3, :3] = [[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]]
    T[:3, 3] = [0.012 * i, 0.0, 0.012 * i]
    return T


@pytest.fixture(scope="module")
def synthetic():
    planes = make_planes()
    gts = [scene_from_camera(i) for i in range(100)]
    imgs = [render_planes(CAM.K, np.linalg.inv(T), planes) for T in gts]
    return imgs, gts


def run(slam, imgs, t0=0):
    return [slam.track(im, (t0 + i) / 30.0) for i, im in enumerate(imgs)]


def tracked_ate(outs, gts):
    est = np.array([o.slam_from_camera[:3, 3] for o in outs if o.slam_from_camera is not None])
    gt = np.array([g[:3, 3] for o, g in zip(outs, gts) if o.slam_from_camera is not None])
    return ate_rmse(est, gt), len(est)


# ------------------------------------------------------------------ units
def test_config_is_validated():
    with pytest.raises(ConfigError):
        OwnSlamConfig(n_features=0)
    with pytest.raises(ConfigError):
        OwnSlamConfig(ba_window=2, ba_fixed_keyframes=2)
    with pytest.raises(ConfigError):
        OwnSlamConfig(match_ratio=1.5)
    with pytest.raises(ConfigError, match="global_ba_keyframes"):
        OwnSlamConfig(global_ba_keyframes=-1)
    with pytest.raises(InvalidInputError):
        OwnSlam("not a camera")  # type: ignore[arg-type]


def test_rejects_images_of_the_wrong_size_or_type():
    slam = OwnSlam(CAM)
    with pytest.raises(InvalidInputError):
        slam.track(np.zeros((100, 100), np.uint8), 0.0)
    with pytest.raises(InvalidInputError):
        slam.track(np.zeros((240, 320), np.float32), 0.0)


def test_implements_the_slam_backend_protocol():
    assert isinstance(OwnSlam(CAM), SlamBackend)


def test_reset_starts_a_new_map_and_events_are_emitted(synthetic):
    from splam_filter.core.events import EventHub

    imgs, _ = synthetic
    hub = EventHub()
    kinds = []
    hub.subscribe(lambda ev: kinds.append(ev.kind), prefix="slam.own")
    slam = OwnSlam(CAM, hub=hub)
    outs = run(slam, imgs[:40])
    assert "slam.own.initialized" in kinds and kinds.count("slam.own.frame") == 40
    assert outs[-1].tracking is TrackingState.OK and slam.n_keyframes >= 2
    slam.reset()
    o = slam.track(imgs[0], 2.0)
    assert o.tracking is TrackingState.NOT_INITIALIZED and o.map_id == outs[-1].map_id + 1 and o.n_keyframes == 0
    slam.close()
    with pytest.raises(InvalidInputError):
        slam.track(imgs[0], 3.0)


def test_window_matching_agrees_with_brute_force():
    rng = np.random.default_rng(0)
    desc = rng.integers(0, 256, (300, 32), dtype=np.uint8)
    uv = rng.uniform(0, 300, (300, 2))
    # the frame: the same descriptors with a few flipped bits, shifted by < 5 px, shuffled
    perm = rng.permutation(300)
    noisy = desc.copy()
    noisy[:, :2] ^= rng.integers(0, 4, (300, 2), dtype=np.uint8)
    kp_uv, kp_desc = uv[perm] + rng.uniform(-4, 4, (300, 2)), noisy[perm]
    qi, ki, d = match_in_window(uv, desc, kp_uv, kp_desc, 10.0, 64, 0.9)
    assert len(qi) > 280
    assert np.all(perm[ki] == qi)
    assert np.array_equal(d, hamming(desc[qi], kp_desc[ki]))
    ia, ib = match_brute_force(desc, kp_desc, 64, 0.8)
    assert len(ia) > 280 and np.all(perm[ib] == ia)
    # nothing within the window: no matches
    assert len(match_in_window(uv, desc, kp_uv + 100.0, kp_desc, 10.0, 64, 0.9)[0]) < 10


def test_bundle_adjustment_reduces_reprojection_error():
    rng = np.random.default_rng(1)
    K = CAM.K
    X = np.c_[rng.uniform(-2, 2, 200), rng.uniform(-1, 1, 200), rng.uniform(4, 8, 200)]
    poses = []
    for i in range(4):
        T = np.eye(4)
        T[:3, 3] = [-0.1 * i, 0.0, 0.0]
        poses.append(T)
    obs_pose = np.repeat(np.arange(4), 200)
    obs_point = np.tile(np.arange(200), 4)
    obs_uv = np.vstack([project(K, T, X)[0] for T in poses]) + rng.normal(0, 0.3, (800, 2))
    noisy = [T.copy() for T in poses]
    for T in noisy[2:]:
        T[:3, 3] += rng.normal(0, 0.01, 3)
    Xn = X + rng.normal(0, 0.03, X.shape)
    fixed = np.array([True, True, False, False])
    _, _, e0 = bundle_adjust(K, noisy, fixed, Xn, obs_pose, obs_point, obs_uv, 2.0, 0)
    out, X2, e1 = bundle_adjust(K, noisy, fixed, Xn, obs_pose, obs_point, obs_uv, 2.0, 10)
    assert np.median(e1) < 0.5 < np.median(e0)
    assert np.allclose(out[0], noisy[0]) and np.allclose(out[1], noisy[1])  # fixed stay fixed
    assert np.abs(out[3][:3, 3] - poses[3][:3, 3]).max() < 0.01


# ------------------------------------------------------------- sequences
def test_initialises_and_tracks_a_synthetic_sequence(synthetic):
    imgs, gts = synthetic
    slam = OwnSlam(CAM)
    outs = run(slam, imgs)
    states = [o.tracking for o in outs]
    first = states.index(TrackingState.OK)
    assert first < 30
    assert states[first:].count(TrackingState.OK) >= 0.9 * (len(states) - first)
    res, n = tracked_ate(outs, gts)
    path = np.linalg.norm(gts[-1][:3, 3] - gts[first][:3, 3])
    assert res.rmse_m < 0.05 * path, (res.rmse_m, path)
    assert outs[-1].n_keyframes >= 2 and len(outs[-1].points_slam) >= 30
    for o in outs:
        if o.tracking is TrackingState.OK:
            assert o.slam_from_camera.shape == (4, 4) and np.all(np.isfinite(o.points_slam))
        else:
            assert o.slam_from_camera is None


def test_the_young_maps_full_adjustment_tracks_as_well(synthetic):
    """``global_ba_keyframes`` (an experiment, off by default): every keyframe of a young map adjusted together, only
    the first fixed.  It changes the keyframes (not a no-op) and still tracks the synthetic sequence."""
    imgs, gts = synthetic
    seen = []
    slam = OwnSlam(CAM, OwnSlamConfig(global_ba_keyframes=50))
    orig = slam._local_bundle_adjust
    slam._local_bundle_adjust = lambda initial, full=False: (seen.append(full), orig(initial, full))[1]
    outs = run(slam, imgs)
    assert any(seen)  # the full adjustment ran
    first = [o.tracking for o in outs].index(TrackingState.OK)
    res, _ = tracked_ate(outs, gts)
    assert res.rmse_m < 0.05 * np.linalg.norm(gts[-1][:3, 3] - gts[first][:3, 3])
    default = run(OwnSlam(CAM), imgs)
    assert any(x.slam_from_camera is not None and y.slam_from_camera is not None
               and not np.array_equal(x.slam_from_camera, y.slam_from_camera) for x, y in zip(outs, default))


def test_same_frames_same_poses(synthetic):
    imgs, _ = synthetic
    a = run(OwnSlam(CAM, OwnSlamConfig(seed=3)), imgs[:50])
    b = run(OwnSlam(CAM, OwnSlamConfig(seed=3)), imgs[:50])
    assert [o.tracking for o in a] == [o.tracking for o in b]
    for x, y in zip(a, b):
        if x.slam_from_camera is not None:
            assert np.array_equal(x.slam_from_camera, y.slam_from_camera)
            assert np.array_equal(x.points_slam, y.points_slam)


def test_pure_rotation_in_front_of_a_blank_image_never_gives_a_pose():
    rng = np.random.default_rng(0)
    slam = OwnSlam(CAM)
    for i in range(40):  # blank with sensor noise: nothing to track, whatever the rotation
        img = np.clip(128 + rng.normal(0, 1.0, (240, 320)), 0, 255).astype(np.uint8)
        o = slam.track(img, i / 30.0)
        assert o.tracking in (TrackingState.NOT_INITIALIZED, TrackingState.LOST)
        assert o.slam_from_camera is None


def test_pure_rotation_in_a_textured_scene_does_not_initialise():
    planes = make_planes()
    slam = OwnSlam(CAM)
    for i in range(45):  # 0.57 deg per frame about the camera centre: no parallax, no map
        a = 0.01 * i
        G = np.eye(4)
        G[:3, :3] = [[math.cos(a), 0, math.sin(a)], [0, 1, 0], [-math.sin(a), 0, math.cos(a)]]
        o = slam.track(render_planes(CAM.K, np.linalg.inv(G), planes), i / 30.0)
        assert o.tracking is TrackingState.NOT_INITIALIZED and o.slam_from_camera is None
    # it matched features, but found no parallax (the pixels show none: rejected before decomposing)
    assert slam.last_stats.extra["init_observed_parallax_deg"] < 0.5


def test_a_single_dropped_frame_is_lost_then_relocalised(synthetic):
    imgs, _ = synthetic
    seq = imgs[:40] + [np.full((240, 320), 128, np.uint8)] + imgs[41:50]
    outs = run(OwnSlam(CAM), seq)
    assert outs[39].tracking is TrackingState.OK
    assert outs[40].tracking is TrackingState.LOST and outs[40].slam_from_camera is None
    assert outs[41].tracking is TrackingState.RELOCALIZED and outs[41].map_id == outs[39].map_id
    assert all(o.tracking is TrackingState.OK for o in outs[42:])


@pytest.mark.slow
def test_blank_frames_after_tracking_mean_lost_then_relocalised(synthetic):
    imgs, gts = synthetic
    blank = [np.full((240, 320), 128, np.uint8)] * 5
    seq = imgs[:70] + blank + imgs[40:70]
    slam = OwnSlam(CAM)
    outs = run(slam, seq)
    states = [o.tracking for o in outs]
    assert all(s is TrackingState.LOST for s in states[70:75])
    assert TrackingState.RELOCALIZED in states[75:]
    k = 75 + states[75:].index(TrackingState.RELOCALIZED)
    assert outs[k].map_id == outs[60].map_id
    # the relocalised pose is right: align the first pass to ground truth, compare at the same place
    res, _ = tracked_ate(outs[:70], gts[:70])
    j = 40 + (k - 75)
    err = np.linalg.norm(res.sim3.apply(outs[k].slam_from_camera[:3, 3]) - gts[j][:3, 3])
    path = np.linalg.norm(gts[69][:3, 3] - gts[0][:3, 3])
    assert err < 0.1 * path, (err, path)  # as good as the map it relocalises in (its ATE is ~5 %)
    # without relocalisation a new map is started
    slam2 = OwnSlam(CAM, OwnSlamConfig(relocalization=False))
    outs2 = run(slam2, seq)
    assert outs2[-1].map_id > outs2[60].map_id
    assert TrackingState.RELOCALIZED not in [o.tracking for o in outs2]


# ------------------------------------------------------------------ KITTI
@pytest.mark.slow
def test_tracks_the_kitti_clip():
    d = DATA / "kitti_seq1"
    if not (d / "poses.txt").exists():
        pytest.skip(f"KITTI clip not found at {d}")
    from splam_filter.slam.kitti import load_kitti_clip

    clip = load_kitti_clip(d)
    gt = clip.gt_world_from_camera[:, :3, :]
    slam = OwnSlam(clip.camera, OwnSlamConfig(n_features=2000))  # 1226 px wide: ORB-SLAM's KITTI setting
    outs = [slam.track(img, float(t)) for img, t in zip(clip.images, clip.timestamps_s)]
    ok = [o.slam_from_camera is not None for o in outs]
    tracked = sum(ok) / len(ok)
    est = np.array([o.slam_from_camera[:3, 3] for o in outs if o.slam_from_camera is not None])
    res = ate_rmse(est, gt[np.array(ok), :, 3])
    path = float(np.linalg.norm(np.diff(gt[:, :, 3], axis=0), axis=1).sum())
    print(f"KITTI: tracked {tracked:.2f}, ATE {res.rmse_m:.2f} m over {path:.1f} m")
    assert tracked >= 0.9
    assert res.rmse_m < KITTI_MAX_ATE_FRACTION * path


KITTI_MAX_ATE_FRACTION = 0.02  # measured: 0.31 m over 60 m (0.5 %)


# ---------------------------------------------------------- MuJoCo world
def _world():
    os.environ.setdefault("MUJOCO_GL", "egl")
    try:
        from splam_filter.sim.mapspec import Light, MapSpec, Texture, Wall
        from splam_filter.sim.world import CameraConfig, World
    except ImportError as e:  # pragma: no cover
        pytest.skip(f"simulation world not available: {e}")
    return Light, MapSpec, Texture, Wall, CameraConfig, World


def _room(kinds, floor):
    Light, MapSpec, Texture, Wall, _, _ = _world()
    X, Y = 7.0, 10.0
    segs = [(0, 0, X, 0), (X, 0, X, Y), (X, Y, 0, Y), (0, Y, 0, 0)]  # south, east, north, west
    walls = [Wall(*s, thickness_m=0.1, height_m=2.5, texture=Texture(k, seed=10 + i)) for i, (s, k) in enumerate(zip(segs, kinds))]
    return MapSpec("slam_room", X, Y, tuple(walls), (), (Light(2.0, 3.0, 2.4, 0.5), Light(5.0, 7.0, 2.4, 0.5)), (),
                   Texture(floor, seed=99))


def _render(spec, poses):
    *_, CameraConfig, World = _world()
    cam = CameraConfig.fast()
    with World.from_spec(spec, cam) as w:
        return [w.render(p) for p in poses], [w.world_from_camera(p) for p in poses], cam.camera_model()


@pytest.mark.slow
def test_initialises_and_tracks_a_rendered_drive():
    from splam_filter.core.types import Pose2D

    from splam_filter.slam.metric_frame import estimate_world_from_slam, perception_from_slam

    poses = [Pose2D(3.5, 3.0 + 0.01 * i, math.pi / 2) for i in range(120)]  # 1.2 m at 0.3 m/s, 30 Hz
    imgs, gts, cam = _render(_room(("rich",) * 4, "rich"), poses)
    outs = run(OwnSlam(cam), imgs)
    states = [o.tracking for o in outs]
    assert TrackingState.OK in states
    first = states.index(TrackingState.OK)
    assert first < 80
    assert all(s is TrackingState.OK for s in states[first:])
    res, _ = tracked_ate(outs, gts)
    assert res.rmse_m < 0.05
    # the metric frame from SLAM + (here exact) odometry on this straight drive, and the perception it gives
    tr = [i for i in range(len(outs)) if outs[i].slam_from_camera is not None]
    est = estimate_world_from_slam([outs[i].slam_from_camera for i in tr], [poses[i] for i in tr],
                                   cam.base_from_camera_matrix())
    assert est.trustworthy, est
    ps = perception_from_slam(outs[-1], est, cam)
    assert np.linalg.norm(ps.world_from_camera[:3, 3] - gts[-1][:3, 3]) < 0.05
    assert np.degrees(np.arccos(np.clip((np.trace(ps.world_from_camera[:3, :3].T @ gts[-1][:3, :3]) - 1) / 2, -1, 1))) < 2.0
    # the tracked points lie in the room (walls at x = 0, 7 and y = 0, 10; floor z = 0; walls 2.5 m high),
    # within 1 m: points on the wall 6 m straight ahead have little parallax after a 1 m forward drive
    p = ps.points_world
    m = 1.0
    inside = (p[:, 0] > -m) & (p[:, 0] < 7 + m) & (p[:, 1] > -m) & (p[:, 1] < 10 + m) & (p[:, 2] > -m) & (p[:, 2] < 2.5 + m)
    assert len(p) >= 30 and inside.mean() > 0.9, inside.mean()


@pytest.mark.slow
def test_fails_on_an_in_place_turn_towards_a_plain_wall():
    from splam_filter.core.types import Pose2D

    # initialise on a short drive facing the rich west wall, then turn right on the spot towards the
    # plain north wall (plain floor too) at 0.5 rad/s
    drive = [Pose2D(4.5 - 0.01 * i, 7.5, math.pi) for i in range(60)]
    turn = [Pose2D(3.9, 7.5, math.pi - 0.5 / 30 * i) for i in range(1, 95)]
    imgs, gts, cam = _render(_room(("rich", "rich", "plain", "rich"), "plain"), drive + turn)
    outs = run(OwnSlam(cam), imgs)
    mon = FailureMonitor()
    verdicts = [mon.update(o, g) for o, g in zip(outs, gts)]
    states = [o.tracking for o in outs]
    assert TrackingState.OK in states[:60]
    assert any(s in (TrackingState.LOST, TrackingState.NOT_INITIALIZED) for s in states[60:])
    assert mon.first_failure is not None and mon.first_failure.frame_index >= 60
    # never a confident wrong pose: every failure is reported by SLAM itself, not found by the judge
    assert not any(v.reason in (FailureReason.POSITION_ERROR, FailureReason.ANGLE_ERROR) for v in verdicts)


@pytest.mark.slow
def test_tracks_the_first_25_s_of_the_reference_loop_without_loss():
    """The scripted reference drive on ``training`` at 320x240: initialisation manoeuvre (forward, then
    backward: the constant-velocity prediction is wrong at the reversal), the first straight, the first
    arc and the straight after it, with no loss, no new map and no failure verdict after initialisation."""
    _world()
    from splam_filter.sim.drives import reference_loop
    from splam_filter.sim.maps import load_map
    from splam_filter.sim.robot import DiffDriveRobot
    from splam_filter.sim.world import CameraConfig, World

    spec = load_map("training")
    drive = reference_loop(spec)
    cam = CameraConfig.fast()
    with World.from_spec(spec, cam) as world:
        robot = DiffDriveRobot(world, start=drive.trajectory.start)
        frames = []
        for fr in robot.drive(drive.trajectory, np.random.default_rng(0)):
            if fr.timestamp_s > 25.0:
                break
            frames.append((fr.image, fr.timestamp_s, fr.world_from_camera))
        slam = OwnSlam(world.camera_model())
    mon = FailureMonitor()
    outs = []
    for im, t, gt in frames:
        outs.append(slam.track(im, t))
        mon.update(outs[-1], gt)
    states = [o.tracking for o in outs]
    first = states.index(TrackingState.OK)
    assert first < 90  # initialised during the forward part of the manoeuvre (3 s)
    after = states[first:]
    assert all(s is TrackingState.OK for s in after), [(first + i, s.name) for i, s in enumerate(after) if s is not TrackingState.OK][:5]
    assert len({o.map_id for o in outs[first:]}) == 1
    assert mon.first_failure is None, mon.first_failure


def test_the_seed_changes_the_ransac_samples(synthetic):
    """OpenCV's RANSAC ignores cv2.setRNGSeed; own SLAM orders its correspondences by seed, so seeds differ."""
    imgs, _ = synthetic
    a = run(OwnSlam(CAM, OwnSlamConfig(seed=3)), imgs[:50])
    b = run(OwnSlam(CAM, OwnSlamConfig(seed=4)), imgs[:50])
    both = [(x, y) for x, y in zip(a, b) if x.slam_from_camera is not None and y.slam_from_camera is not None]
    assert len(both) >= 10
    assert any(not np.array_equal(x.slam_from_camera, y.slam_from_camera) for x, y in both)
