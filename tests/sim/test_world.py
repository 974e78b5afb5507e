"""The MuJoCo world: deterministic rendering, exact intrinsics, textured faces, depth."""

import dataclasses
import math

import cv2
import numpy as np
import pytest

from splam_filter.core.errors import ConfigError, InvalidInputError, SimulationError
from splam_filter.core.types import Pose2D
from splam_filter.sim.mapspec import Box, Light, MapSpec, Texture, Wall
from splam_filter.sim.world import CameraConfig, World, WorldConfig

ROOM_X, ROOM_Y = 7.0, 10.0


def make_room(kinds=("rich", "rich", "rich", "rich"), floor="rich", inner_wall=False, boxes=()) -> MapSpec:
    """A 7 m x 10 m room; walls south, east, north, west with the given texture kinds."""
    segs = [(0, 0, ROOM_X, 0), (ROOM_X, 0, ROOM_X, ROOM_Y), (ROOM_X, ROOM_Y, 0, ROOM_Y), (0, ROOM_Y, 0, 0)]
    walls = [Wall(*s, thickness_m=0.1, height_m=2.5, texture=Texture(k, seed=10 + i)) for i, (s, k) in enumerate(zip(segs, kinds))]
    if inner_wall:
        walls.append(Wall(2.0, 5.0, 5.0, 5.0, thickness_m=0.2, height_m=2.0, texture=Texture("rich", seed=42)))
    return MapSpec(
        "test_room", ROOM_X, ROOM_Y, tuple(walls), tuple(boxes),
        (Light(2.0, 3.0, 2.4, 0.5), Light(5.0, 7.0, 2.4, 0.5)), (), Texture(floor, seed=99),
    )


@pytest.fixture(scope="module")
def fast_world():
    with World.from_spec(make_room(inner_wall=True, boxes=(Box(5.5, 2.0, 0.6, 0.6, 0.8, 0.3, Texture("rich", seed=7)),)),
                         CameraConfig.fast()) as w:
        yield w


def test_render_is_deterministic_and_rgb_uint8(fast_world):
    p, q = Pose2D(3.5, 2.0, 1.2), Pose2D(1.0, 8.0, -0.4)
    a = fast_world.render(p)
    fast_world.render(q)
    b = fast_world.render(p)
    assert a.shape == (240, 320, 3) and a.dtype == np.uint8
    assert a.tobytes() == b.tobytes()
    assert not np.array_equal(a, fast_world.render(q))
    assert a.mean() > 40  # lit, not black


def test_async_renders_in_any_order_equal_the_synchronous_ones(fast_world):
    poses = [Pose2D(3.5, 2.0, 1.2), Pose2D(1.0, 8.0, -0.4), Pose2D(2.0, 5.0, 3.0)]
    sync = [fast_world.render(p) for p in poses]
    futs = [fast_world.render_async(p) for p in reversed(poses)]  # queued back to back, reversed
    got = [f.result() for f in reversed(futs)]
    assert all(a.tobytes() == b.tobytes() for a, b in zip(sync, got))
    with pytest.raises(InvalidInputError, match="Pose2D"):
        fast_world.render_async((1.0, 2.0, 0.0))


def test_world_from_camera_matches_mujoco(fast_world):
    pose = Pose2D(2.0, 3.0, 2.1)
    fast_world.set_robot_pose(pose)
    np.testing.assert_allclose(fast_world.world_from_camera_mujoco(), fast_world.world_from_camera(pose), atol=1e-9)


@pytest.mark.parametrize("camera", [CameraConfig(pitch_rad=0.1), CameraConfig.fast()])
def test_intrinsics_project_markers_where_mujoco_renders_them(camera):
    from scipy import ndimage

    pose = Pose2D(3.0, 3.0, 0.9)
    c, s = math.cos(0.9), math.sin(0.9)
    pts = [(3 + 2 * c + dx, 3 + 2 * s + dy, z) for dx, dy, z in [(0, 0, 0.3), (0.5, -0.3, 0.6), (-0.6, 0.2, 0.1), (0.3, 0.5, 0.05)]]
    room = make_room(("plain",) * 4, floor="plain")
    with World.from_spec(room, camera) as w0, World.from_spec(room, camera, markers_xyz=pts, marker_radius_m=0.01) as w1:
        mask = np.abs(w0.render(pose).astype(int) - w1.render(pose).astype(int)).sum(axis=2) > 30
        cm = w1.camera_model()
        camera_from_world = np.linalg.inv(w1.world_from_camera(pose))
    labels, n = ndimage.label(mask)
    assert n == len(pts)
    centroids = np.array(ndimage.center_of_mass(mask, labels, range(1, n + 1)))[:, ::-1]  # (u, v)
    for p in pts:
        pc = camera_from_world @ np.array([*p, 1.0])
        uv = np.array([cm.fx * pc[0] / pc[2] + cm.cx, cm.fy * pc[1] / pc[2] + cm.cy])
        err = np.min(np.linalg.norm(centroids - uv, axis=1))
        assert err < 0.5, (p, uv, err)


def test_camera_model_matches_config():
    cm = CameraConfig.default().camera_model()
    assert (cm.width_px, cm.height_px) == (640, 480)
    assert cm.fx == pytest.approx(240.0 / math.tan(math.radians(22.5)))
    assert (cm.cx, cm.cy) == (319.5, 239.5)
    np.testing.assert_allclose(cm.base_from_camera_matrix()[:3, 3], (0.1, 0.0, 0.3))


def _wall_keypoints(kind: str) -> np.ndarray:
    """ORB keypoints on the north wall seen head-on from 2 m at 640x480 (floor plain)."""
    room = make_room(("plain", "plain", kind, "plain"), floor="plain")
    with World.from_spec(room, CameraConfig.default()) as w:
        img = w.render(Pose2D(3.5, ROOM_Y - 0.05 - 2.0 - 0.1, math.pi / 2))  # camera 2 m from the wall face
    kps = cv2.ORB_create(nfeatures=3000).detect(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY), None)
    xy = np.array([k.pt for k in kps]).reshape(-1, 2)
    return xy[xy[:, 1] < 320]  # the wall is everything above the wall-floor line (row ~327)


def test_rich_wall_gives_hundreds_of_spread_keypoints_plain_almost_none():
    rich, sparse, plain = (_wall_keypoints(k) for k in ("rich", "sparse", "plain"))
    assert len(rich) > 300, len(rich)
    occupied = np.histogram2d(rich[:, 0], rich[:, 1], bins=(8, 4), range=((0, 640), (0, 320)))[0] > 0
    assert occupied.mean() >= 0.9
    assert len(rich) > 3 * len(sparse) and len(sparse) > 3 * max(len(plain), 1)
    assert len(plain) < 10, len(plain)


def test_both_faces_and_end_of_a_wall_are_textured_differently(fast_world):
    def gray(pose):
        return cv2.cvtColor(fast_world.render(pose), cv2.COLOR_RGB2GRAY)[:150].astype(float)

    south = gray(Pose2D(3.5, 3.5, math.pi / 2))  # 1.4 m from the south face of the inner wall
    north = gray(Pose2D(3.5, 6.5, -math.pi / 2))  # same distance from the north face
    assert south.std() > 25 and north.std() > 25
    assert abs(np.corrcoef(south.ravel(), north.ravel())[0, 1]) < 0.2
    end = cv2.cvtColor(fast_world.render(Pose2D(5.6, 5.0, math.pi)), cv2.COLOR_RGB2GRAY)
    assert end[:, 100:220].astype(float).std() > 15  # the 0.2 m end cap is textured, not a smear


def test_depth_of_a_wall_straight_ahead(fast_world):
    pose = Pose2D(3.5, 7.0, math.pi / 2)  # north wall inner face at y = 9.95
    depth = fast_world.render_depth(pose)
    assert depth.shape == (240, 320) and depth.dtype == np.float32
    expected = 9.95 - (7.0 + CameraConfig.fast().forward_offset_m)
    assert depth[100, 160] == pytest.approx(expected, abs=0.01)


def test_closed_world_refuses_to_render():
    w = World.from_spec(make_room(floor="plain"), CameraConfig.fast(), WorldConfig(floor_px_per_m=20))
    w.close()
    with pytest.raises(SimulationError):
        w.render(Pose2D(1, 1, 0))
    w.close()  # idempotent


@pytest.mark.parametrize(
    "bad",
    [dict(width_px=0), dict(fovy_deg=200.0), dict(rate_hz=0.0), dict(pitch_rad=2.0), dict(width_px=320.5)],
)
def test_camera_config_validation(bad):
    with pytest.raises(ConfigError):
        CameraConfig(**bad)


def test_world_config_validation():
    with pytest.raises(ConfigError):
        WorldConfig(max_texture_px=10)
    with pytest.raises(ConfigError):
        dataclasses.replace(WorldConfig(), msaa_samples=3)


def test_range_sensor_distance_to_known_walls(fast_world):
    from splam_filter.sim.sensors import RangeSensor, RangeSensorConfig

    sensor = RangeSensor(fast_world, RangeSensorConfig(n_rays=360, max_range_m=6.0))
    scan = sensor.scan(Pose2D(1.0, 8.0, math.pi / 2))  # 1.95 m below the north wall, 0.95 m from the west wall
    assert scan.ranges_m.shape == (360,) and scan.points_world.shape == (360, 3)
    # ray 0 points along the robot's x axis (north): wall inner face at y = 9.95
    assert scan.ranges_m[0] == pytest.approx(9.95 - 8.0, abs=1e-6)
    assert scan.ranges_m[90] == pytest.approx(1.0 - 0.05, abs=1e-6)  # left = west wall at x = 0.05
    np.testing.assert_allclose(scan.points_world[0], (1.0, 9.95, 0.2), atol=1e-6)
    # the robot's own body (radius 0.18) is never hit, no ray is shorter than the nearest wall
    assert np.nanmin(scan.ranges_m) >= 0.95 - 1e-6
    # rays towards the far south-east corner run out of range: inf, end point at max range
    far = ~scan.hit
    assert far.any() and np.all(np.isinf(scan.ranges_m[far]))
    np.testing.assert_allclose(np.linalg.norm(scan.points_world[far] - scan.origin_world, axis=1), 6.0)


def test_range_sensor_noise_needs_rng(fast_world):
    from splam_filter.core.errors import InvalidInputError
    from splam_filter.sim.sensors import RangeSensor, RangeSensorConfig

    sensor = RangeSensor(fast_world, RangeSensorConfig(range_noise_std_m=0.01))
    with pytest.raises(InvalidInputError):
        sensor.scan(Pose2D(3.0, 3.0, 0.0))
    a = sensor.scan(Pose2D(3.0, 3.0, 0.0), np.random.default_rng(3)).ranges_m
    b = sensor.scan(Pose2D(3.0, 3.0, 0.0), np.random.default_rng(3)).ranges_m
    np.testing.assert_array_equal(a, b)


def test_rendered_solids_match_the_map_footprints():
    from splam_filter.sim.grid import obstacle_rectangles
    from splam_filter.sim.maps import load_map
    from splam_filter.sim.world import obstacle_prisms

    spec = load_map("training")
    rects = obstacle_rectangles(spec)
    prisms = obstacle_prisms(spec)
    assert len(prisms) == len(rects)
    for p, r in zip(prisms, rects):
        np.testing.assert_allclose([p.cx, p.cy, p.size_a_m / 2, p.size_b_m / 2], r[:4], atol=1e-12)
        assert math.isclose(math.cos(p.yaw_rad - r[4]), 1.0, abs_tol=1e-12) or p.size_a_m == p.size_b_m


def test_every_builtin_map_builds_and_renders():
    from splam_filter.sim.maps import list_maps, load_map

    cfg = WorldConfig(texture_px_per_m=32, floor_px_per_m=16)  # low density: this checks structure, not looks
    for name in list_maps():
        spec = load_map(name)
        with World.from_spec(spec, CameraConfig(width_px=64, height_px=48), cfg) as w:
            t = spec.tasks[0]
            img = w.render(Pose2D(t.start_x, t.start_y, t.start_yaw_rad))
            assert img.shape == (48, 64, 3) and img.std() > 5, name


def test_orb_matches_between_consecutive_frames_of_a_rich_wall():
    """Trackability, not just corners: ORB matches survive a 5 cm move with geometric consistency."""
    room = make_room(("rich",) * 4, floor="sparse")
    with World.from_spec(room, CameraConfig.default()) as w:
        a = cv2.cvtColor(w.render(Pose2D(3.5, 7.0, math.pi / 2 + 0.1)), cv2.COLOR_RGB2GRAY)
        b = cv2.cvtColor(w.render(Pose2D(3.5, 7.05, math.pi / 2 + 0.12)), cv2.COLOR_RGB2GRAY)
    orb = cv2.ORB_create(nfeatures=1500)
    ka, da = orb.detectAndCompute(a, None)
    kb, db = orb.detectAndCompute(b, None)
    matches = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True).match(da, db)
    pa = np.float32([ka[m.queryIdx].pt for m in matches])
    pb = np.float32([kb[m.trainIdx].pt for m in matches])
    _, inliers = cv2.findFundamentalMat(pa, pb, cv2.FM_RANSAC, 1.0, 0.999)
    assert int(inliers.sum()) > 300, int(inliers.sum())
