"""One robot radius: the MuJoCo body's, read by the simulator, the maps, the planners, the recovery arcs and the actions."""

import math

import numpy as np
import pytest

from splam_filter.core.errors import ConfigError, StartInvalidError
from splam_filter.core.robot import ROBOT_RADIUS_M, RobotGeometry


def test_geometry_is_validated():
    assert RobotGeometry().radius_m == ROBOT_RADIUS_M == 0.18
    for bad in (0.0, -0.1, math.nan, 3.0, True, "0.2"):
        with pytest.raises(ConfigError):
            RobotGeometry(bad)


def test_every_default_radius_is_the_mujoco_body():
    import mujoco

    from splam_filter.bernstein.config import BernsteinConfig
    from splam_filter.core.recovery import RecoveryConfig
    from splam_filter.learning.actions import ActionSet
    from splam_filter.planners.informed_rrt import InformedRRTConfig
    from splam_filter.sim import maps
    from splam_filter.sim.robot import RobotConfig
    from splam_filter.sim.world import CameraConfig, World, WorldConfig

    with World.from_spec(maps.load_map("training"), CameraConfig(width_px=32, height_px=24)) as w:
        body = mujoco.mj_name2id(w.model, mujoco.mjtObj.mjOBJ_BODY, "robot")
        geoms = [g for g in range(w.model.ngeom) if w.model.geom_bodyid[g] == body]
        assert len(geoms) == 1 and w.model.geom_type[geoms[0]] == mujoco.mjtGeom.mjGEOM_CYLINDER
        measured = float(w.model.geom_size[geoms[0]][0])
    assert measured == pytest.approx(ROBOT_RADIUS_M)
    for value in (WorldConfig().robot_radius_m, RobotConfig().radius_m, RobotConfig().geometry.radius_m,
                  maps.ROBOT_RADIUS_M, RecoveryConfig().robot_radius_m, InformedRRTConfig().robot_radius_m,
                  BernsteinConfig().robot_radius_m, ActionSet().robot_radius_m):
        assert value == ROBOT_RADIUS_M


def test_a_start_just_beyond_the_radius_is_accepted_by_the_map_rule_and_the_planners():
    """The map validates starts against the robot radius; the planners used to plan with 0.2 m and refused them.

    On a grid the planners' check is conservative by half a cell (``check_pose_valid``), so the point is
    half a cell plus 5 mm beyond the radius: valid for the map, the RRT* and Bernstein, refused at 0.2 m."""
    from splam_filter.bernstein.config import BernsteinConfig
    from splam_filter.planners._common import check_pose_valid
    from splam_filter.planners.informed_rrt import InformedRRTConfig
    from splam_filter.sim.grid import map_to_grid, obstacle_distance_m
    from splam_filter.sim.maps import load_map

    spec = load_map("training")
    grid = map_to_grid(spec, 0.05)
    ys = np.linspace(0.1, 0.5, 4001)
    d = obstacle_distance_m(spec, np.column_stack([np.full_like(ys, 3.5), ys]))
    y = float(ys[np.argmax(d >= ROBOT_RADIUS_M + 0.5 * grid.resolution_m + 0.005)])  # just clear of the south wall
    assert ROBOT_RADIUS_M <= float(obstacle_distance_m(spec, np.array([[3.5, y]]))[0]) < 0.2 + 0.5 * grid.resolution_m
    for r in (InformedRRTConfig().robot_radius_m, BernsteinConfig().robot_radius_m):
        check_pose_valid(grid, (3.5, y), r, "start")  # accepted
    with pytest.raises(StartInvalidError):
        check_pose_valid(grid, (3.5, y), 0.2, "start")  # the old planner radius refused it
