"""core/direction.py: SlamAwareDirection chooses the driving direction from the SLAM points in view."""

import math

import numpy as np
import pytest

from splam_filter.core.direction import DirectionConfig, SlamAwareDirection, plan_view_score
from splam_filter.core.errors import ConfigError, InvalidInputError, NoPathError
from splam_filter.core.events import EventHub, Kinds
from splam_filter.core.types import (Direction, Goal, PerceptionState, Plan, PlanningRequest, Pose2D, Trajectory,
                                     wrap_angle)
from splam_filter.testing.fakes import fake_wall_perception


class FakeTwoWayGenerator:
    """A fake that honours ``request.direction``: turns in place, then drives straight to the goal, facing it
    (forward, the default) or facing away from it (backward).  ``fail``: directions it raises NoPathError for
    (``None`` in it: the request without a direction).  Records every request's direction in ``asked``."""

    def __init__(self, fail=()):
        self.fail = set(fail)
        self.asked = []

    def plan(self, request):
        d = request.direction
        self.asked.append(d)
        if d in self.fail:
            raise NoPathError(f"fake: no path {d}")
        s, g = request.start, request.goal
        sign = -1 if d == Direction.BACKWARD else 1
        bearing = math.atan2(g.y - s.y, g.x - s.x)
        yaw = float(wrap_angle(bearing + (math.pi if sign < 0 else 0.0)))
        turn = float(wrap_angle(yaw - s.yaw))
        t, poses = [0.0], [(s.x, s.y, s.yaw)]
        for i in range(1, 10):
            t.append(0.2 * i)
            poses.append((s.x, s.y, float(wrap_angle(s.yaw + turn * i / 9))))
        dist = math.hypot(g.x - s.x, g.y - s.y)
        for i in range(1, 41):
            a = i / 40
            t.append(2.0 + a * dist / 0.4)
            poses.append((s.x + a * (g.x - s.x), s.y + a * (g.y - s.y), yaw))
        return Plan(Trajectory(np.array(t), np.array(poses), np.full(len(t), sign, dtype=np.int8)), "FakeTwoWay",
                    info={"direction": sign})

    def __repr__(self):
        return "FakeTwoWay"


ROBOT = Pose2D(0.0, 0.0, 0.0)
WALL = fake_wall_perception(ROBOT, wall_distance_m=3.0)  # points on a wall 3 m ahead (+x)


def req(goal_xy, perception=WALL, start=ROBOT, **kw):
    return PlanningRequest(start, Goal(*goal_xy, 0.2), perception=perception, **kw)


def test_goal_behind_drives_backward_facing_the_mapped_wall():
    """Goal 5 m behind: driving forward turns the camera away from every point (score 0), backward keeps the
    wall in view -- the wrapper switches, says so, and keeps backward on the next request (hysteresis)."""
    fake = FakeTwoWayGenerator()
    hub = EventHub()
    texts = []
    hub.subscribe(lambda ev: texts.append(ev) if ev.kind == Kinds.TEXT else None)
    g = SlamAwareDirection(fake, hub=hub)
    plan = g.plan(req((-5.0, 0.0)))
    assert set(plan.trajectory.direction.tolist()) == {-1}
    ch = plan.info["direction_choice"]
    assert ch["switched"] and ch["direction"] == -1 and ch["scores"]["forward"] == 0
    assert ch["scores"]["backward"] >= g.config.enough_points
    assert g.direction == Direction.BACKWARD and g.switches == 1
    assert fake.asked == [Direction.FORWARD, Direction.BACKWARD]
    assert any("backward" in ev.payload["text"] for ev in texts)
    # next request: the current (backward) plan is good enough -> one inner call, no switch
    fake.asked.clear()
    plan2 = g.plan(req((-5.0, 0.0), start=Pose2D(-1.0, 0.0, 0.0)))
    assert fake.asked == [Direction.BACKWARD] and not plan2.info["direction_choice"]["switched"]


def test_goal_towards_the_wall_stays_forward_with_one_inner_call():
    fake = FakeTwoWayGenerator()
    g = SlamAwareDirection(fake)
    plan = g.plan(req((1.5, 0.0)))
    assert fake.asked == [Direction.FORWARD]
    assert set(plan.trajectory.direction.tolist()) == {1} and not plan.info["direction_choice"]["switched"]


def test_a_new_goal_starts_forward_again():
    fake = FakeTwoWayGenerator()
    g = SlamAwareDirection(fake)
    g.plan(req((-5.0, 0.0)))
    assert g.direction == Direction.BACKWARD
    fake.asked.clear()
    g.plan(req((1.5, 0.0)))
    assert fake.asked[0] == Direction.FORWARD and g.direction == Direction.FORWARD


def test_hysteresis_needs_a_clear_gain():
    """A switch needs both the ratio and the absolute gain: with either out of reach nothing switches, however
    poor the current direction (forward scores 0 here, so the ratio alone is met by any score)."""
    g = SlamAwareDirection(FakeTwoWayGenerator(), DirectionConfig(min_gain_points=10**9))
    plan = g.plan(req((-5.0, 0.0)))
    assert set(plan.trajectory.direction.tolist()) == {1} and g.switches == 0
    # points both ways, many more ahead (+x) than behind: forward (towards -x) sees some, backward many
    behind = fake_wall_perception(Pose2D(0.0, 0.0, math.pi), wall_distance_m=3.0, n_points=300)
    both = PerceptionState(np.vstack([WALL.points_world, behind.points_world]), WALL.world_from_camera, WALL.camera)
    always_compare = dict(enough_points=10**9)
    g2 = SlamAwareDirection(FakeTwoWayGenerator(), DirectionConfig(**always_compare))
    ch = g2.plan(req((-2.0, 0.0), perception=both)).info["direction_choice"]
    assert 0 < ch["scores"]["forward"] and ch["scores"]["backward"] > 1.5 * ch["scores"]["forward"] and ch["switched"]
    g3 = SlamAwareDirection(FakeTwoWayGenerator(), DirectionConfig(switch_ratio=1e9, **always_compare))
    g3.plan(req((-2.0, 0.0), perception=both))
    assert g3.switches == 0


def test_no_perception_or_a_set_direction_passes_the_request_unchanged():
    fake = FakeTwoWayGenerator()
    g = SlamAwareDirection(fake)
    g.plan(req((-5.0, 0.0), perception=None))
    g.plan(req((-5.0, 0.0), direction=Direction.FORWARD))
    assert fake.asked == [None, Direction.FORWARD] and g.switches == 0


def test_current_direction_unplannable_and_other_poor_uses_the_inner_fallback():
    """Forward cannot plan and backward would see nothing (no points behind): not a switch -- the inner
    generator's own plan (direction None) is used and the current direction kept."""
    fake = FakeTwoWayGenerator(fail={Direction.FORWARD})
    g = SlamAwareDirection(fake)
    plan = g.plan(req((5.0, 0.0)))  # backward towards +x faces -x: no points there
    assert fake.asked == [Direction.FORWARD, Direction.BACKWARD, None]
    assert "fallback" in plan.info["direction_choice"] and g.direction == Direction.FORWARD
    # ... and when even that fails, the backward plan; when everything fails, the inner error passes
    g2 = SlamAwareDirection(FakeTwoWayGenerator(fail={Direction.FORWARD, None}))
    assert set(g2.plan(req((5.0, 0.0))).trajectory.direction.tolist()) == {-1}
    g3 = SlamAwareDirection(FakeTwoWayGenerator(fail={Direction.FORWARD, Direction.BACKWARD, None}))
    with pytest.raises(NoPathError):
        g3.plan(req((5.0, 0.0)))


def test_current_direction_unplannable_and_other_good_switches():
    fake = FakeTwoWayGenerator(fail={Direction.FORWARD})
    g = SlamAwareDirection(fake)
    plan = g.plan(req((-5.0, 0.0)))
    assert set(plan.trajectory.direction.tolist()) == {-1} and g.direction == Direction.BACKWARD


def test_plan_view_score_is_the_minimum_along_the_horizon():
    """A straight drive towards the wall keeps it in view; a turn away drops the score to 0 at once."""
    fake = FakeTwoWayGenerator()
    towards = fake.plan(req((1.5, 0.0))).trajectory
    away = fake.plan(req((-5.0, 0.0))).trajectory
    assert plan_view_score(towards, WALL) > 100
    assert plan_view_score(away, WALL) == 0
    # the score reads the first horizon_m only: a plan that turns away after 2 m scores well within 1 m
    P = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [2.0, 0.0, math.pi], [1.0, 0.0, math.pi]])
    tr = Trajectory(np.arange(5.0), P, np.ones(5, dtype=np.int8))
    assert plan_view_score(tr, WALL, DirectionConfig(horizon_m=1.0, spacing_m=0.5)) > 100
    assert plan_view_score(tr, WALL, DirectionConfig(horizon_m=3.0, spacing_m=0.5)) == 0


@pytest.mark.parametrize("kw", [dict(horizon_m=0), dict(spacing_m=-1), dict(spacing_m=4.0), dict(switch_ratio=0.5),
                                dict(enough_points=-1), dict(min_gain_points=1.5), dict(horizon_m=float("nan")),
                                dict(n3d="x")])
def test_config_is_validated(kw):
    with pytest.raises(ConfigError):
        DirectionConfig(**kw)


def test_request_direction_is_validated():
    assert PlanningRequest(ROBOT, Goal(1, 0), direction=-1).direction is Direction.BACKWARD
    for bad in (0, 2, True, "backward"):
        with pytest.raises(InvalidInputError, match="direction"):
            PlanningRequest(ROBOT, Goal(1, 0), direction=bad)


def test_the_wrapper_passes_the_generator_contract_and_stacks_in_a_filter():
    from splam_filter.core.filter import SlamSafetyFilter
    from splam_filter.testing.contract import check_generator
    from splam_filter.testing.fakes import FakeConstantScorer

    g = SlamAwareDirection(FakeTwoWayGenerator())
    rep = check_generator(g, [req((-5.0, 0.0)), req((1.5, 0.0))], check_invalid_start=False)
    assert rep.ok, rep
    f = SlamSafetyFilter(SlamAwareDirection(FakeTwoWayGenerator()), FakeConstantScorer(0.0))
    plan = f.plan(req((-5.0, 0.0)))
    assert "SlamDirection<FakeTwoWay>" in repr(f) and set(plan.trajectory.direction.tolist()) == {-1}
