"""The differential-drive robot: ground truth, odometry, feasibility, collisions, helpers."""

import math

import numpy as np
import pytest

from splam_filter.core.errors import ConfigError, InvalidTrajectoryError, SimulationError
from splam_filter.core.events import EventHub, Kinds
from splam_filter.core.types import Direction, Pose2D, Trajectory
from splam_filter.sim.mapspec import Box, Light, MapSpec, Texture, Wall
from splam_filter.sim.robot import (
    DiffDriveRobot,
    DiscCollisionChecker,
    DriveStatus,
    RobotConfig,
    arc,
    check_feasibility,
    init_manoeuvre,
    straight,
    turn_in_place,
)
from splam_filter.sim.world import CameraConfig, World, WorldConfig

X, Y = 7.0, 10.0


def make_room() -> MapSpec:
    segs = [(0, 0, X, 0), (X, 0, X, Y), (X, Y, 0, Y), (0, Y, 0, 0)]
    walls = tuple(Wall(*s, thickness_m=0.1, height_m=2.5, texture=Texture("rich", seed=i)) for i, s in enumerate(segs))
    box = Box(5.5, 2.0, 0.6, 0.6, 0.8, math.radians(30), Texture("rich", seed=9))
    return MapSpec("robot_room", X, Y, walls, (box,), (Light(3.5, 5.0, 2.4, 0.6),), (), Texture("rich", seed=5))


@pytest.fixture(scope="module")
def world():
    cfg = WorldConfig(texture_px_per_m=40, floor_px_per_m=20)
    with World.from_spec(make_room(), CameraConfig(width_px=64, height_px=48), cfg) as w:
        yield w


def test_straight_line_ground_truth_matches_trajectory(world):
    robot = DiffDriveRobot(world, RobotConfig(), start=Pose2D(3.5, 2.0, math.pi / 2))
    traj = straight(robot.pose, 1.0, speed_mps=0.4)
    frames, result = robot.run(traj, np.random.default_rng(0))
    assert result.status is DriveStatus.COMPLETED and result.ok
    assert len(frames) == result.n_frames == int(math.floor(traj.duration_s * 30 + 1e-9)) + 1
    dt = 1.0 / 30
    for k, f in enumerate(frames):
        assert f.index == k and f.timestamp_s == pytest.approx(k * dt)
        expect = traj.sample(traj.t_s[0] + f.timestamp_s)
        np.testing.assert_allclose(f.world_from_base.as_array(), expect.as_array(), atol=1e-9)
        np.testing.assert_allclose(f.world_from_camera, world.world_from_camera(f.world_from_base), atol=1e-12)
        assert f.image.shape == (48, 64, 3) and f.direction is Direction.FORWARD
    np.testing.assert_allclose(robot.pose.as_array(), (3.5, 3.0, math.pi / 2), atol=1e-9)
    assert robot.clock_s == pytest.approx(traj.duration_s)


def _mixed(start: Pose2D) -> Trajectory:
    a = arc(start, 1.0, math.radians(30), 0.4)
    b = turn_in_place(a.end, -0.8)
    return a.then(b).then(arc(b.end, 1.0, math.radians(-20), 0.3, Direction.BACKWARD))


def test_drive_frames_rendered_ahead_equal_renders_at_their_poses(world, monkeypatch):
    """The drive renders each next frame while the caller holds the current one: same images."""
    robot = DiffDriveRobot(world, start=Pose2D(1.0, 1.0, 0.3))
    n_sync = []
    sync_render = world.render
    monkeypatch.setattr(world, "render", lambda pose: n_sync.append(pose) or sync_render(pose))
    frames = list(robot.drive(arc(robot.pose, 0.5, 0.4, speed_mps=0.3), np.random.default_rng(0)))
    monkeypatch.undo()
    assert len(frames) > 20
    assert len(n_sync) == 1  # only the first frame waited for its render
    for fr in frames[::7]:
        assert fr.image.tobytes() == world.render(fr.world_from_base).tobytes()


def test_zero_noise_odometry_equals_ground_truth(world):
    robot = DiffDriveRobot(world, RobotConfig().noiseless(), start=Pose2D(2.0, 4.0, 0.3))
    frames, result = robot.run(_mixed(robot.pose), np.random.default_rng(0))
    assert result.ok
    for f in frames:
        np.testing.assert_allclose(f.odometry.as_array(), f.world_from_base.as_array(), atol=1e-9)
    np.testing.assert_allclose(result.final_odometry.as_array(), result.final_pose.as_array(), atol=1e-9)


def test_noisy_odometry_drifts_and_is_seeded(world):
    start = Pose2D(2.0, 4.0, 0.3)

    def odom(seed):
        robot = DiffDriveRobot(world, RobotConfig(odom_translation_std_per_m=0.05), start=start)
        frames, result = robot.run(_mixed(start), np.random.default_rng(seed))
        assert result.ok
        return np.array([f.odometry.as_array() for f in frames]), np.array([f.world_from_base.as_array() for f in frames])

    a, gt = odom(1)
    b, _ = odom(1)
    c, _ = odom(2)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    err = np.hypot(*(a[-1, :2] - gt[-1, :2]))
    assert 1e-4 < err < 0.5
    np.testing.assert_allclose(a[0], gt[0])  # starts at the start pose


def test_driving_into_a_wall_stops_with_a_collision(world):
    robot = DiffDriveRobot(world, RobotConfig(), start=Pose2D(3.5, 8.0, math.pi / 2))
    frames, result = robot.run(straight(robot.pose, 3.0, 0.5), np.random.default_rng(0))
    assert result.status is DriveStatus.COLLISION
    c = result.collision
    assert c.obstacle == "wall_2" and c.clearance_m < 0
    # stopped at most one collision step before the wall face (y = 9.95) minus the radius
    assert 9.95 - 0.18 - 0.03 < robot.pose.y <= 9.95 - 0.18
    assert all(f.world_from_base.y <= 9.77 for f in frames)
    assert robot.clock_s == pytest.approx(frames[-1].timestamp_s, abs=1.0 / 30)


def test_backing_into_a_rotated_box_collides(world):
    robot = DiffDriveRobot(world, RobotConfig(), start=Pose2D(5.5, 3.5, math.pi / 2))
    _, result = robot.run(straight(robot.pose, 1.5, 0.4, Direction.BACKWARD), np.random.default_rng(0))
    assert result.status is DriveStatus.COLLISION and result.collision.obstacle == "box_0"


def test_infeasible_trajectories_are_not_executed(world):
    robot = DiffDriveRobot(world, RobotConfig(), start=Pose2D(3.5, 5.0, 0.0))
    too_fast = Trajectory([0.0, 1.0], [[3.5, 5.0, 0.0], [4.5, 5.0, 0.0]], [1, 1])
    drive = robot.drive(too_fast, np.random.default_rng(0))
    assert list(drive) == []
    assert drive.result.status is DriveStatus.LIMIT_VIOLATION
    assert drive.result.violation.quantity == "speed" and drive.result.violation.value == pytest.approx(1.0)
    assert robot.pose == Pose2D(3.5, 5.0, 0.0)
    sideways = Trajectory([0.0, 2.0], [[3.5, 5.0, 0.0], [3.5, 5.5, 0.0]], [1, 1])
    assert "lateral_speed" in {v.quantity for v in check_feasibility(sideways, robot.config)}
    wrong_dir = Trajectory([0.0, 4.0], [[3.5, 5.0, 0.0], [4.5, 5.0, 0.0]], [-1, -1])
    assert [v.quantity for v in check_feasibility(wrong_dir, robot.config)] == ["direction"]
    spin = Trajectory([0.0, 0.5], [[3.5, 5.0, 0.0], [3.5, 5.0, 1.0]], [1, 1])
    assert [v.quantity for v in check_feasibility(spin, robot.config)] == ["turn_rate"]
    jerk = Trajectory([0, 0.1, 0.2], [[3.5, 5.0, 0.0], [3.5, 5.0, 0.0], [3.54, 5.0, 0.0]], [1, 1, 1])
    assert [v.quantity for v in check_feasibility(jerk, robot.config)] == ["accel"]


def test_helpers_are_feasible_and_geometrically_right():
    cfg = RobotConfig()
    s = Pose2D(1.0, 1.0, 0.5)
    a = arc(s, 1.0, math.radians(30), 0.5)
    assert check_feasibility(a, cfg) == ()
    assert a.length_m == pytest.approx(1.0, abs=1e-3)
    assert a.end.yaw == pytest.approx(0.5 + math.radians(30))
    chord = 2 * math.sin(math.radians(15)) / math.radians(30)  # chord of a unit-length arc
    assert math.hypot(a.end.x - 1, a.end.y - 1) == pytest.approx(chord, abs=1e-9)
    b = arc(s, 1.0, math.radians(-20), 0.3, Direction.BACKWARD)
    assert check_feasibility(b, cfg) == ()
    assert (b.end.x - s.x) * math.cos(s.yaw) + (b.end.y - s.y) * math.sin(s.yaw) < -0.9  # went backwards
    assert np.all(b.direction == -1)
    t = turn_in_place(s, -2.0, rate_radps=1.0)
    assert check_feasibility(t, cfg) == ()
    assert np.all(t.poses[:, :2] == (1.0, 1.0)) and np.all(t.direction == 1)
    assert t.end.yaw == pytest.approx(0.5 - 2.0)
    m = init_manoeuvre(s, 0.4)
    assert check_feasibility(m, cfg) == ()
    np.testing.assert_allclose(m.end.as_array(), s.as_array(), atol=1e-9)
    assert m.length_m == pytest.approx(0.8, abs=1e-3) and set(m.direction.tolist()) == {1, -1}


def test_clock_and_frame_indices_continue_across_drives_and_early_stop(world):
    hub = EventHub()
    seen = []
    hub.subscribe(lambda ev: seen.append(ev.payload["frame_index"]), prefix=Kinds.SIM_FRAME)
    robot = DiffDriveRobot(world, RobotConfig(), start=Pose2D(2.0, 3.0, math.pi / 2), hub=hub)
    rng = np.random.default_rng(0)
    f1, r1 = robot.run(straight(robot.pose, 0.5, 0.3), rng)
    drive = robot.drive(straight(robot.pose, 1.0, 0.3), rng)
    f2 = [next(drive) for _ in range(5)]
    stopped = drive.stop()
    assert stopped.status is DriveStatus.STOPPED and stopped.n_frames == 5
    assert robot.pose == f2[-1].world_from_base
    f3, r3 = robot.run(turn_in_place(robot.pose, 0.5), rng)
    idx = [f.index for f in f1 + f2 + f3]
    assert idx == list(range(len(idx))) and seen == idx
    ts = np.array([f.timestamp_s for f in f1 + f2 + f3])
    np.testing.assert_allclose(np.diff(ts), 1.0 / 30, atol=1e-9)


def test_drive_must_start_at_the_robot(world):
    robot = DiffDriveRobot(world, RobotConfig(), start=Pose2D(2.0, 3.0, 0.0))
    with pytest.raises(InvalidTrajectoryError):
        robot.drive(straight(Pose2D(2.5, 3.0, 0.0), 0.5), np.random.default_rng(0))
    with pytest.raises(SimulationError):
        robot.reset(Pose2D(0.05, 3.0, 0.0))  # inside the west wall
    with pytest.raises(SimulationError):
        robot.drive(straight(robot.pose, 0.5), np.random.default_rng(0)).result  # not iterated yet


def test_disc_collision_checker_distances():
    chk = DiscCollisionChecker(make_room(), 0.18)
    clearance, idx = chk.clearance_m([[3.5, 1.0], [0.5, 5.0], [3.5, 0.2]])
    np.testing.assert_allclose(clearance, [1.0 - 0.05 - 0.18, 0.5 - 0.05 - 0.18, 0.2 - 0.05 - 0.18], atol=1e-12)
    assert chk.name(int(idx[0])) == "wall_0" and chk.name(int(idx[1])) == "wall_3"


@pytest.mark.parametrize("bad", [dict(radius_m=0.0), dict(max_speed_mps=-1.0), dict(odom_translation_std_per_m=2.0)])
def test_robot_config_validation(bad):
    with pytest.raises(ConfigError):
        RobotConfig(**bad)


def test_collision_checker_agrees_with_the_map_grid_distance():
    from splam_filter.sim.grid import obstacle_distance_m
    from splam_filter.sim.maps import load_map

    spec = load_map("training")
    chk = DiscCollisionChecker(spec, 0.18)
    xy = np.random.default_rng(0).uniform((0.3, 0.3), (spec.size_x_m - 0.3, spec.size_y_m - 0.3), (500, 2))
    clearance, _ = chk.clearance_m(xy)
    expect = np.minimum(obstacle_distance_m(spec, xy), np.min(np.c_[xy, spec.size_x_m - xy[:, 0], spec.size_y_m - xy[:, 1]], axis=1))
    np.testing.assert_allclose(clearance, expect - 0.18, atol=1e-12)
    for task in spec.tasks:  # every task starts collision-free
        assert chk.clearance_m([[task.start_x, task.start_y]])[0][0] > 0, task.name


def test_drive_on_the_training_map():
    from splam_filter.sim.maps import load_map

    spec = load_map("training")
    task = spec.tasks[0]
    with World.from_spec(spec, CameraConfig.fast()) as w:
        robot = DiffDriveRobot(w, RobotConfig(), start=Pose2D(task.start_x, task.start_y, task.start_yaw_rad))
        frames, result = robot.run(init_manoeuvre(robot.pose, 0.3), np.random.default_rng(0))
    assert result.ok, result.message
    assert len(frames) > 30
    gray = frames[0].image.mean(axis=2)
    assert gray.std() > 15  # a textured view, not a blank wall or black sky
