"""Relocalise<inner>: passes the inner plan while SLAM tracks; after loss, a committed drive back, at most twice."""

import math

import numpy as np
import pytest

from splam_filter.core.errors import ConfigError
from splam_filter.core.types import Goal, OccupancyGrid, PlanningRequest, Pose2D
from splam_filter.planners.relocalise import RelocalisationConfig, RelocalisationShim
from splam_filter.sim.robot import RobotConfig
from splam_filter.testing.fakes import FakeStraightLineGenerator, fake_wall_perception


def grid(box=False):
    occ = np.zeros((60, 80), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    if box:
        occ[25:35, 25:35] = True  # between (2.5, 2.5) and (3.5, 3.5)
    return OccupancyGrid(occ, 0.1)


def req(pose, tracked, world=None):
    per = fake_wall_perception(pose, wall_distance_m=3.0, half_width_m=2.0) if tracked else None
    return PlanningRequest(pose, Goal(7.0, 3.0), world=world or grid(), perception=per, seed=0)


def test_tracking_passes_the_inner_plan_unchanged():
    inner = FakeStraightLineGenerator()
    shim = RelocalisationShim(inner)
    r = req(Pose2D(1.0, 3.0, 0.0), True)
    assert np.array_equal(shim.plan(r).trajectory.poses, inner.plan(r).trajectory.poses)
    assert repr(shim) == f"Relocalise<{inner!r}>" and shim.attempts == 0
    # before SLAM ever tracked, a request without perception is the inner generator's too
    fresh = RelocalisationShim(inner)
    assert fresh.plan(req(Pose2D(1.0, 3.0, 0.0), False)).commit is None and fresh.attempts == 0


def test_after_loss_the_robot_backs_up_to_the_last_tracked_pose_facing_its_heading_at_most_twice():
    shim = RelocalisationShim(FakeStraightLineGenerator())
    for x in (1.0, 2.0, 3.0):
        shim.plan(req(Pose2D(x, 3.0, 0.0), True))
    lost = Pose2D(3.8, 3.3, 0.4)
    plan = shim.plan(req(lost, False))
    tr = plan.trajectory
    assert plan.commit is not None and plan.commit.end_index == len(tr) - 1  # the whole manoeuvre
    x, y, yaw = tr.poses[-1]
    assert (x, y) == pytest.approx((3.0, 3.0)) and math.cos(yaw) == pytest.approx(1.0)  # the pose 0.85 m back
    assert tr.poses[0] == pytest.approx([lost.x, lost.y, lost.yaw])
    assert set(tr.direction.tolist()) == {-1}  # driven backwards: the camera keeps looking where it looked
    # within the simulated robot's limits
    rc = RobotConfig()
    dt = np.diff(tr.t_s)
    v = np.hypot(*np.diff(tr.poses[:, :2], axis=0).T) / dt
    w = np.abs((np.diff(tr.poses[:, 2]) + math.pi) % (2 * math.pi) - math.pi) / dt
    assert v.max() <= rc.max_speed_mps and w.max() <= rc.max_turn_rate_radps
    assert shim.attempts == 1 and plan.info["relocalisation"]["attempt"] == 1
    shim.plan(req(lost, False))
    third = shim.plan(req(lost, False))
    assert shim.attempts == 2 and third.commit is None  # the paper's two attempts, then the inner generator


def test_a_drive_back_through_an_obstacle_is_not_tried():
    shim = RelocalisationShim(FakeStraightLineGenerator())
    shim.plan(req(Pose2D(2.0, 3.0, 0.0), True, grid(box=True)))
    plan = shim.plan(req(Pose2D(4.0, 3.0, 0.0), False, grid(box=True)))
    assert plan.commit is None and shim.attempts == 0 and shim.skipped == 1


def test_no_attempt_is_spent_on_a_drive_to_where_the_robot_already_is():
    shim = RelocalisationShim(FakeStraightLineGenerator())
    shim.plan(req(Pose2D(2.0, 3.0, 0.0), True))
    plan = shim.plan(req(Pose2D(2.03, 3.0, 0.05), False))  # 3 cm on, 3 deg turned: nothing to drive back to
    assert plan.commit is None and shim.attempts == 0 and shim.skipped == 1
    turned = shim.plan(req(Pose2D(2.03, 3.0, 1.0), False))  # facing elsewhere: the turn back is worth an attempt
    assert turned.commit is not None and shim.attempts == 1


def test_config_is_validated():
    with pytest.raises(ConfigError):
        RelocalisationConfig(max_attempts=-1)
    with pytest.raises(ConfigError):
        RelocalisationConfig(max_speed_mps=0.0)
