"""Initialisation that first turns toward texture (loop.TextureSearch): fakes on a tiny world, then real MuJoCo +
our own SLAM on the built-in goal tasks, two of which start facing a plain wall."""

import math

import numpy as np
import pytest

from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.core.types import OccupancyGrid, Pose2D, TrackingState, wrap_angle
from splam_filter.loop import (
    InitRule,
    InitStatus,
    Perception,
    TextureSearch,
    initialise,
    look_around,
    manoeuvre_free,
    slam_perception,
    texture_score,
    turn_to,
)
from splam_filter.sim.maps import get_task, load_map
from splam_filter.sim.robot import DiffDriveRobot, RobotConfig
from splam_filter.sim.world import CameraConfig, World


class FakeNeverSource:
    """A perception source that never initialises; records what it was fed."""

    def __init__(self, camera):
        self.camera, self.fed = camera, []

    def feed(self, frame):
        self.fed.append(frame)

    tracking_state = TrackingState.NOT_INITIALIZED

    def perception(self):
        return None

    def pose_estimate(self):
        return None


def test_texture_score_counts_spread_corners_and_is_zero_on_a_plain_image():
    rng = np.random.default_rng(0)
    plain = np.full((120, 160, 3), 128, np.uint8)
    noisy = rng.integers(0, 255, (120, 160, 3), dtype=np.uint8)
    half = plain.copy()
    half[:, :80] = noisy[:, :80]
    s = TextureSearch()
    assert texture_score(plain, s) == 0
    assert texture_score(noisy, s) > texture_score(half, s) > 0
    assert texture_score(noisy, s) <= s.cells ** 2 * s.cap_per_cell  # capped per cell


def test_manoeuvre_free_checks_the_disc_along_the_forward_drive():
    occ = np.zeros((40, 40), bool)
    occ[:, 30] = True  # a wall at x in [3.0, 3.1)
    g = OccupancyGrid(occ, 0.1)
    assert manoeuvre_free(g, Pose2D(2.0, 2.0, 0.0), 0.4, 0.18)  # reaches x = 2.58: 0.42 m short of the wall
    assert not manoeuvre_free(g, Pose2D(2.5, 2.0, 0.0), 0.4, 0.18)  # x = 2.9 + 0.18 > 3.0
    assert manoeuvre_free(g, Pose2D(2.5, 2.0, math.pi), 0.4, 0.18)  # facing away
    assert not manoeuvre_free(g, Pose2D(0.2, 2.0, math.pi), 0.4, 0.18)  # leaves the grid


def test_config_is_validated():
    for bad in (dict(headings=1), dict(rate_radps=0.0), dict(cells=0), dict(when="sometimes"), dict(clearance_m=-1)):
        with pytest.raises(ConfigError):
            TextureSearch(**bad)
    with pytest.raises(ConfigError):
        initialise(None, np.random.default_rng(0), lambda: None, texture_search="yes")  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def map2():
    with World.from_spec(load_map("map2"), camera=CameraConfig(width_px=160, height_px=120)) as w:
        yield w


def test_look_around_turns_a_full_circle_and_ranks_free_textured_headings_first(map2):
    task = get_task(map2.spec, "back")  # facing the plain dividing wall
    start = Pose2D(task.start_x, task.start_y, task.start_yaw_rad)
    robot = DiffDriveRobot(map2, RobotConfig().noiseless(), start=start)
    from splam_filter.sim.grid import map_to_grid

    la = look_around(robot, np.random.default_rng(0), TextureSearch(), distance_m=0.4, grid=map_to_grid(map2.spec))
    assert len(la.scores) == len(la.offsets_rad) == 8 and la.offsets_rad[0] == 0.0 and la.frames > 100
    assert abs(wrap_angle(robot.pose.yaw - start.yaw)) < 1e-9  # a full circle
    assert (robot.pose.x, robot.pose.y) == (start.x, start.y)
    best = la.order[0]
    assert la.free[best] and la.scores[best] == max(s for s, f in zip(la.scores, la.free) if f)
    assert la.scores[0] < la.scores[best] / 5  # the plain wall ahead shows (almost) nothing


def test_look_around_frames_are_not_fed_and_attempts_use_the_ranked_headings(map2):
    task = get_task(map2.spec, "back")
    start = Pose2D(task.start_x, task.start_y, task.start_yaw_rad)
    robot = DiffDriveRobot(map2, RobotConfig().noiseless(), start=start)
    src = FakeNeverSource(map2.camera_model())
    out = initialise(robot, np.random.default_rng(0), Perception(src), attempts=3, rule=InitRule.TRACKED_ONCE,
                     texture_search=TextureSearch())
    assert out.status is InitStatus.NOT_INITIALIZED and out.attempts == 3
    la = out.look_around
    # attempt 1 at the start heading (no look-around yet), then the two best headings other than the start
    assert la is not None and len(la.chosen) == 2 and 0 not in la.chosen
    assert la.chosen == [i for i in la.order if i != 0][:2]
    assert len(src.fed) == sum(s.frames for s in out.steps)  # only the manoeuvres' frames reached the source
    # "first": the look-around comes before attempt 1, whose heading is the best one
    robot.reset(start)
    out = initialise(robot, np.random.default_rng(0), Perception(FakeNeverSource(map2.camera_model())), attempts=1,
                     texture_search=TextureSearch(when="first"))
    assert out.look_around.chosen == [out.look_around.order[0]]
    # without a search: no look-around, every attempt at the start heading
    robot.reset(start)
    out = initialise(robot, np.random.default_rng(0), Perception(FakeNeverSource(map2.camera_model())), attempts=2)
    assert out.look_around is None and abs(wrap_angle(robot.pose.yaw - start.yaw)) < 1e-6


def test_a_start_heading_blocked_in_the_known_grid_looks_around_at_once():
    """training:walk_ne starts 0.6 m from a box it faces: the manoeuvre there would collide (it did, before)."""
    from splam_filter.sim.grid import map_to_grid

    spec = load_map("training")
    task = get_task(spec, "walk_ne")
    start = Pose2D(task.start_x, task.start_y, task.start_yaw_rad)
    with World.from_spec(spec, camera=CameraConfig(width_px=160, height_px=120)) as world:
        robot = DiffDriveRobot(world, RobotConfig().noiseless(), start=start)
        out = initialise(robot, np.random.default_rng(0), Perception(FakeNeverSource(world.camera_model())), attempts=1)
        assert out.status is InitStatus.COLLISION and "box_1" in out.message  # the fault
        robot.reset(start)
        grid = map_to_grid(spec)
        out = initialise(robot, np.random.default_rng(0), Perception(FakeNeverSource(world.camera_model())), attempts=1,
                         texture_search=TextureSearch(), grid=grid)
        assert out.status is InitStatus.NOT_INITIALIZED  # no collision: it looked around and drove a free heading
        la = out.look_around
        assert la is not None and not la.free[0] and la.chosen == [la.order[0]] and la.free[la.chosen[0]]
        # the navigation stack's grid is a function (one range scan into a costmap): called before the first
        # drive too, so the box blocks it the same way (the closed-loop example drove into it before)
        robot.reset(start)
        calls = []

        def scanned():
            calls.append(1)
            return grid

        out = initialise(robot, np.random.default_rng(0), Perception(FakeNeverSource(world.camera_model())), attempts=1,
                         texture_search=TextureSearch(), grid=scanned)
        assert out.status is InitStatus.NOT_INITIALIZED and not out.look_around.free[0] and len(calls) == 1


# --------------------------------------------------------- real SLAM on the built-in goal tasks (the tables')
# the two plain-wall starts and one that initialises at once (unchanged); every built-in task, both seeds, is
# checked by scripts/init_check.py (docs/results/init_check.json) -- the other four here cost ~48 s of the suite
GOAL_TASKS = [("map1", "default"), ("map2", "back"), ("map3", "middle_to_east")]
FACING_A_PLAIN_WALL = {("map2", "back"), ("map3", "middle_to_east")}


def _init(world, task, search):
    from splam_filter.sim.grid import map_to_grid
    from splam_filter.slam.registry import make_backend

    robot = DiffDriveRobot(world, start=Pose2D(task.start_x, task.start_y, task.start_yaw_rad))
    slam = make_backend("own", world.camera_model(), seed=0)
    try:
        return initialise(robot, np.random.default_rng(0), slam_perception(slam, world, backend_name="own"),
                          attempts=3, distance_m=0.4, rule=InitRule.TRACKED_ONCE, texture_search=search,
                          grid=map_to_grid(world.spec))
    finally:
        slam.close()


#: starts whose 0.4 m manoeuvre looks down a long strip at far scenery: since own SLAM's initialisation rejects pairs
#: whose pixels show under 0.5 deg of parallax no rotation explains (OwnSlamConfig.init_min_observed_parallax_deg:
#: the forward-motion scale collapse came from such a pair), they initialise after the look-around
FAR_SCENERY = {("map1", "default")}


@pytest.mark.slow
@pytest.mark.parametrize("map_name,task_name", GOAL_TASKS)
def test_goal_tasks_initialise_own_slam_with_the_navigators_default(map_name, task_name):
    """The navigator's initialisation (NavigatorConfig's default TextureSearch) initialises our own SLAM in MuJoCo
    from every goal task's start; the two that face a plain wall do not without the look-around."""
    from splam_filter.sim.navigator import NavigatorConfig

    spec = load_map(map_name)
    task = get_task(spec, task_name)
    search = NavigatorConfig().init_texture_search
    assert isinstance(search, TextureSearch)
    with World.from_spec(spec, camera=CameraConfig.fast()) as world:
        out = _init(world, task, search)
        assert out.initialized, (map_name, task_name, out.message, out.look_around and out.look_around.summary())
        if (map_name, task_name) in FACING_A_PLAIN_WALL:
            assert out.attempts >= 2 and out.look_around is not None  # the start heading failed, texture worked
            assert not _init(world, task, None).initialized  # the fault: 3 manoeuvres at the start heading
        elif (map_name, task_name) in FAR_SCENERY:
            assert out.attempts >= 2  # the start heading's manoeuvre shows too little parallax to initialise from
        else:
            assert out.attempts == 1 and out.look_around is None  # unchanged: initialised at the start heading


def test_turn_to_turns_the_shorter_way_to_a_believed_heading(map2):
    """``turn_to`` (the navigator's ``start_facing`` turn): in place, the shorter way, to the heading the robot's
    odometry reads; already facing it: no frame; a NaN heading or a non-positive rate is refused."""
    start = Pose2D(2.0, 1.5, math.radians(170.0))
    robot = DiffDriveRobot(map2, RobotConfig().noiseless(), start=start)
    n = turn_to(robot, math.radians(-170.0), np.random.default_rng(0))  # 20 deg through 180, not 340 back
    assert 0 < n < 60 and abs(math.degrees(wrap_angle(robot.pose.yaw - math.radians(-170.0)))) < 1.0
    assert (robot.pose.x, robot.pose.y) == pytest.approx((start.x, start.y), abs=1e-9)
    assert turn_to(robot, robot.odometry.yaw, np.random.default_rng(0)) == 0
    with pytest.raises(InvalidInputError, match="yaw_rad"):
        turn_to(robot, float("nan"), np.random.default_rng(0))
    with pytest.raises(ConfigError, match="rate_radps"):
        turn_to(robot, 0.0, np.random.default_rng(0), rate_radps=0.0)
