import math

import numpy as np
import pytest

from splam_filter.core.filter import FilterConfig, SlamSafetyFilter, Verdict
from splam_filter.core.qtable import QTable
from splam_filter.core.scorers import QTableScorer
from splam_filter.core.types import Goal, OccupancyGrid, Plan, PlanningRequest, Pose2D, Trajectory
from splam_filter.testing import ContractLimits, check_generator
from splam_filter.testing.fakes import (
    FakeConstantScorer,
    FakeNondeterministicGenerator,
    FakeOffsetStartGenerator,
    FakeRaisingGenerator,
    FakeRandomGenerator,
    FakeReturningGenerator,
    FakeStraightLineGenerator,
    fake_wall_perception,
)


def room() -> OccupancyGrid:
    occ = np.zeros((60, 80), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[25:35, 70:75] = True  # a box off the way
    return OccupancyGrid(occ, 0.1)


def requests(perception=True):
    g = room()
    per = fake_wall_perception(Pose2D(2.0, 3.0, 0.0))
    return [
        PlanningRequest(Pose2D(2.0, 3.0, 0.0), Goal(5.0, 3.0), world=g, perception=per if perception else None, seed=1),
        PlanningRequest(Pose2D(2.0, 3.0, 0.0), Goal(3.0, 5.0), world=g, perception=per if perception else None, seed=2),
        PlanningRequest(Pose2D(2.0, 3.0, 0.5), Goal(4.0, 1.5), world=None, perception=per if perception else None, seed=3),
    ]


def test_a_good_generator_passes():
    rep = check_generator(FakeStraightLineGenerator(), requests(), limits=ContractLimits(0.4, 0.5))
    assert rep.ok, rep.failures
    assert rep.n_requests == 3 and rep.n_checks > 10 and len(rep.plans) == 3
    rep.raise_if_failed()


def test_filter_stacks_over_fakes_pass_including_vetoes():
    f = SlamSafetyFilter(FakeStraightLineGenerator(), QTableScorer(QTable.from_reward_prior()))
    ff = SlamSafetyFilter(f, QTableScorer(QTable.from_reward_prior()))
    for gen in (f, ff):
        rep = check_generator(gen, requests())
        assert rep.ok, rep.failures
    verdicts = [p.interventions[-1].verdict for p in check_generator(f, requests()).plans]
    assert Verdict.VETOED_RECOVERED in verdicts and Verdict.SAFE in verdicts  # both paths were exercised


def test_limits_are_checked():
    rep = check_generator(FakeStraightLineGenerator(speed_mps=1.0), requests()[:1], limits=ContractLimits(0.5, None))
    assert not rep.ok and any("speed" in m and "exceeds 0.5" in m for m in rep.failures)
    rep = check_generator(FakeStraightLineGenerator(turn_rate_radps=2.0), requests()[1:2], limits=ContractLimits(None, 0.5))
    assert any("turn rate" in m for m in rep.failures)


@pytest.mark.parametrize("gen, needle", [
    (FakeNondeterministicGenerator(), "not deterministic|different trajectories"),
    (FakeOffsetStartGenerator(0.3), "from the request's start"),
    (FakeRaisingGenerator(RuntimeError("kaput")), "raised RuntimeError: kaput"),
    (FakeReturningGenerator(None), "returned NoneType, not a Plan"),
    (FakeReturningGenerator(Plan(trajectory="x", generator="g")), "not a Trajectory"),  # type: ignore[arg-type]
    (FakeRandomGenerator(), "was accepted; expected StartInvalidError"),  # ignores the grid
])
def test_each_broken_rule_is_reported(gen, needle):
    rep = check_generator(gen, requests())
    assert not rep.ok
    import re

    assert any(re.search(needle, m) for m in rep.failures), rep.failures
    with pytest.raises(AssertionError, match="breaks the generator contract"):
        rep.raise_if_failed()
    with pytest.raises(AssertionError):
        check_generator(gen, requests(), raise_on_failure=True)


def test_goal_missed_and_relaxations():
    class FakeShortGenerator(FakeStraightLineGenerator):
        def plan(self, request):
            p = super().plan(request)
            tr = p.trajectory
            k = max(2, len(tr) // 2)
            return Plan(tr.slice(0, k - 1), repr(self))

    rep = check_generator(FakeShortGenerator(), requests()[:1])
    assert any("from the goal" in m for m in rep.failures)
    assert check_generator(FakeShortGenerator(), requests()[:1], check_goal=False).ok
    rep = check_generator(FakeNondeterministicGenerator(), requests(), seed_check=False, check_invalid_start=False)
    assert rep.ok, rep.failures


def test_goal_yaw_and_repr_and_non_generators():
    g = Goal(5.0, 3.0, yaw=math.pi / 2)
    r = PlanningRequest(Pose2D(2.0, 3.0, 0.0), g)
    rep = check_generator(FakeStraightLineGenerator(), [r])
    assert any("goal yaw" in m for m in rep.failures)

    class FakeNoRepr:
        def plan(self, request):
            return FakeStraightLineGenerator().plan(request)

    rep = check_generator(FakeNoRepr(), requests()[2:])
    assert any("no repr" in m for m in rep.failures)
    rep = check_generator(object(), requests())  # type: ignore[arg-type]
    assert any("does not implement TrajectoryGenerator" in m for m in rep.failures)


def test_unscored_filter_passes_too():
    f = SlamSafetyFilter(FakeStraightLineGenerator(), FakeConstantScorer(0.0), FilterConfig(threshold=1.0))
    rep = check_generator(f, requests(perception=False))
    assert rep.ok and all(p.interventions[-1].verdict is Verdict.UNSCORED for p in rep.plans)


# ------------------------------------------------------------- every order
def stack_requests():
    per = fake_wall_perception(Pose2D(2.0, 3.0, 0.0))
    return [
        PlanningRequest(Pose2D(2.0, 3.0, 0.0), Goal(5.0, 3.0), perception=per, seed=1),  # straight on: safe
        PlanningRequest(Pose2D(2.0, 3.0, 0.0), Goal(3.0, 5.0), perception=per, seed=2),  # turn away: veto
        PlanningRequest(Pose2D(2.0, 3.0, 0.0), Goal(0.5, 3.5), perception=per, seed=3),  # behind: veto
        PlanningRequest(Pose2D(2.0, 3.0, 0.5), Goal(4.0, 1.5), perception=per, seed=4),
    ]


def nav_stack(global_planner):
    from splam_filter.planners.nav_stack import NavStack, NavStackConfig
    from splam_filter.teb import TebConfig, TebOptimizer

    return NavStack(global_planner, TebOptimizer(TebConfig(n_poses=20, min_obstacle_dist_m=0.3)),
                    NavStackConfig(horizon_m=2.0, warm_start=False))


ORDERS = ["Filter<X>", "Filter<Filter<X>>", "Filter<Ruckig<X>>", "Ruckig<Filter<X>>", "Ruckig<Filter<Ruckig<X>>>",
          "Filter<Ruckig<Filter<X>>>", "NavStack<Filter<X>>", "Filter<NavStack<Filter<X>>>"]


@pytest.mark.parametrize("order", ORDERS)
def test_every_stack_order_passes_the_contract_and_executes_what_a_filter_scored(order):
    from splam_filter.core.wrapper import same_motion
    from splam_filter.testing import check_stack_orders, committing_decision

    rep = check_stack_orders(FakeStraightLineGenerator, lambda: QTableScorer(QTable.from_reward_prior()),
                             stack_requests(), nav_stack=nav_stack, orders=[order])[order]
    assert rep.ok, "\n".join(rep.failures)
    vetoed = [p for p in rep.plans if any(d.vetoed for d in p.interventions)]
    assert vetoed and len(vetoed) < len(rep.plans), order  # both paths exercised
    for p in vetoed:
        # the executed prefix is exactly the recovery arc the committing filter scored (and scored safe)
        d = committing_decision(p)
        ex = p.prefix_to_execute(1.0)
        assert d is not None and d.chosen.safe
        assert np.hypot(*(ex.poses[-1, :2] - d.recovery.poses[-1, :2])) <= 1e-6
        assert abs(float(ex.poses[-1, 2] - d.recovery.poses[-1, 2])) <= 1e-6
        assert same_motion(d.recovery, ex) == ""
        # the committed arc is the first motion of the plan (an outer veto's arc runs before an inner one's)
        np.testing.assert_allclose(d.recovery.poses[0], p.trajectory.poses[0], atol=1e-9)


def test_the_commitment_check_catches_a_retimer_that_loses_the_commitment():
    from splam_filter.core.wrapper import GeneratorWrapper

    class NaiveRetimer(GeneratorWrapper):
        """Today's bug, rebuilt: re-times (times stretched unevenly) and forgets what the inner plan committed."""

        def plan(self, request):
            p = self.call_inner(request)
            t = p.trajectory
            tt = t.t_s[0] + (t.t_s - t.t_s[0]) ** 1.1
            return Plan(Trajectory(tt, t.poses, t.direction), repr(self), p.interventions)

        def carry_commitment(self, inner_plan, new_trajectory):
            raise AssertionError("not called: this wrapper bypasses wrap_plan")

    f = SlamSafetyFilter(FakeStraightLineGenerator(), QTableScorer(QTable.from_reward_prior()))
    rep = check_generator(NaiveRetimer(f), stack_requests(), check_invalid_start=False)
    assert not rep.ok and any("no commitment" in m for m in rep.failures), rep.failures


def test_the_commitment_check_catches_a_prefix_that_is_not_the_scored_arc():
    from splam_filter.core.types import Commitment
    from splam_filter.testing import check_commitment

    f = SlamSafetyFilter(FakeStraightLineGenerator(), QTableScorer(QTable.from_reward_prior()))
    p = f.plan(stack_requests()[2])
    assert p.commit is not None and check_commitment(p) == []
    longer = Plan(p.trajectory, p.generator, p.interventions,
                  Commitment.prefix(p.trajectory, p.commit.end_index + 4, p.commit.source, "moved"))
    assert any("not the recovery arc" in m for m in check_commitment(longer))
    foreign = Plan(p.trajectory, p.generator, p.interventions,
                   Commitment.prefix(p.trajectory, p.commit.end_index, "SomeoneElse", "x"))
    assert any("no vetoed intervention" in m for m in check_commitment(foreign))
