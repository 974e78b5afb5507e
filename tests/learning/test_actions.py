"""The action set: the paper's 1 m arcs, their Q-table indices and their collision check."""

import math

import numpy as np
import pytest

from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.core.qtable import DTHETA_BINS, QTable
from splam_filter.core.recovery import grid_validity
from splam_filter.core.types import Direction, OccupancyGrid, Pose2D, wrap_angle
from splam_filter.learning.actions import ActionSet


def test_default_set_has_82_actions_over_every_table_bin():
    a = ActionSet()
    assert a.n_actions == 82 and a.n_headings == 41
    assert np.allclose(np.degrees(a.heading_changes_rad), np.arange(-30.0, 30.01, 1.5))
    j, k = a.table_indices
    assert set(k.tolist()) == set(range(DTHETA_BINS))
    assert np.all(j[:41] == 0) and np.all(j[41:] == 1)
    assert a.decode(0) == (Direction.FORWARD, pytest.approx(-math.radians(30)))
    assert a.decode(81) == (Direction.BACKWARD, pytest.approx(math.radians(30)))
    for action in range(a.n_actions):
        d, th = a.decode(action)
        _, jj, kk = QTable.index(0.0, d, th)
        assert a.table_index(action) == (jj, kk) == (j[action], k[action])


@pytest.mark.parametrize("action", [0, 10, 20, 35, 41, 61, 81])
def test_arc_geometry(action):
    a = ActionSet()
    start = Pose2D(2.0, 3.0, 0.7)
    tr = a.trajectory(start, action, t0_s=5.0)
    d, th = a.decode(action)
    assert tr.poses[0] == pytest.approx(start.as_array())
    assert tr.arc_length_m()[-1] == pytest.approx(1.0, abs=2e-3)
    assert float(wrap_angle(tr.poses[-1, 2] - start.yaw)) == pytest.approx(th, abs=1e-9)
    # the end lies on the side of the motion: ahead when forward, behind when backward
    dx, dy = tr.poses[-1, 0] - start.x, tr.poses[-1, 1] - start.y
    along = dx * math.cos(start.yaw) + dy * math.sin(start.yaw)
    assert np.sign(along) == int(d) and abs(along) > 0.95
    assert np.all(tr.direction == int(d))
    assert tr.t_s[0] == 5.0 and np.all(np.diff(tr.t_s) > 0)
    assert a.end_poses(start)[action] == pytest.approx(tr.poses[-1])
    # heading is monotone along the arc, so the paper's |dtheta| is exact
    dev = np.abs(wrap_angle(tr.poses[:, 2] - start.yaw))
    assert np.all(np.diff(dev) >= -1e-12)


def test_valid_mask_matches_the_pose_check_and_blocks_walls():
    # a wall 0.3 m ahead of the robot (x = 1.6..1.8 m), free elsewhere
    occ = np.zeros((60, 60), bool)
    occ[:, 32:36] = True
    grid = OccupancyGrid(occ, 0.05)
    a = ActionSet()
    start = Pose2D(1.3, 1.5, 0.0)
    valid = a.valid_mask(start, grid)
    fwd, back = valid[:41], valid[41:]
    assert not fwd.any() and back.all()
    check = grid_validity(grid, a.robot_radius_m + a.min_clearance_m)
    P = a.all_poses(start)[:, 1:, :]
    assert np.array_equal(valid, check(P.reshape(-1, 3)).reshape(82, -1).all(axis=1))
    assert a.valid_mask(Pose2D(1.3, 1.5, math.pi / 2), grid).sum() > 0


def test_q_values_read_the_table_per_action():
    a = ActionSet()
    table = QTable(np.random.default_rng(0).normal(size=(20, 2, 20)))
    n3d = np.linspace(0, 700, 82)
    q = a.q_values(table, n3d)
    for i in (0, 17, 40, 41, 81):
        d, th = a.decode(i)
        assert q[i] == table.value(n3d[i], d, th)
    with pytest.raises(InvalidInputError):
        a.q_values(table, np.zeros(5))


@pytest.mark.parametrize("kw", [dict(step_length_m=0.0), dict(max_heading_change_rad=math.radians(40)),
                                dict(heading_step_rad=-1.0), dict(directions=()), dict(recovery="slow"),
                                dict(step_length_m=0.01),
                                dict(directions=(Direction.FORWARD, Direction.FORWARD))])
def test_config_validation(kw):
    with pytest.raises(ConfigError):
        ActionSet(**kw)


def test_bad_actions_are_rejected():
    a = ActionSet()
    for bad in (-1, 82, 1.5, True, "3"):
        with pytest.raises(InvalidInputError):
            a.decode(bad)


def test_timing_and_footprint_are_read_from_the_recovery_config():
    from splam_filter.core.recovery import RecoveryConfig
    from splam_filter.core.robot import ROBOT_RADIUS_M

    a = ActionSet()
    assert a.robot_radius_m == RecoveryConfig().robot_radius_m == ROBOT_RADIUS_M  # the robot body, one value
    rec = RecoveryConfig(speed_mps=0.2, accel_mps2=None, robot_radius_m=0.3, min_clearance_m=0.0)
    b = ActionSet(recovery=rec)
    assert (b.speed_mps, b.accel_mps2, b.robot_radius_m, b.min_clearance_m) == (0.2, None, 0.3, 0.0)
    assert b.times_s[-1] == pytest.approx(1.0 / 0.2)  # constant speed over the 1 m arc
