import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from splam_filter.core.errors import (
    ConfigError,
    InnerGeneratorError,
    NoPathError,
    NoSafeActionError,
    PlannerTimeoutError,
    ScorerError,
)
from splam_filter.core.events import EventHub
from splam_filter.core.steps import next_step, step_features
from splam_filter.core.filter import (
    EVENT_DECISION,
    EVENT_REPLAN_FAILED,
    FilterConfig,
    FunctionGenerator,
    NearUnsafeChoice,
    NoPerceptionPolicy,
    NoSafePolicy,
    ReplanFailurePolicy,
    SlamSafetyFilter,
    Verdict,
    slam_safety_filter,
)
from splam_filter.core.qtable import QTable
from splam_filter.core.recovery import RecoveryConfig
from splam_filter.core.scorers import N3DScorer, QTableScorer
from splam_filter.core.types import (
    Direction,
    Goal,
    OccupancyGrid,
    PerceptionState,
    Plan,
    PlanningRequest,
    Pose2D,
    TrackingState,
    Trajectory,
    wrap_angle,
)
from splam_filter.testing.fakes import (
    FakeConstantScorer,
    FakeFailOnCallGenerator,
    FakeFunctionScorer,
    FakeNaNScorer,
    FakeOffsetStartGenerator,
    FakeRaisingGenerator,
    FakeRaisingScorer,
    FakeRandomGenerator,
    FakeReturningGenerator,
    FakeSlowGenerator,
    FakeStraightLineGenerator,
    FakeWrongLengthScorer,
    fake_wall_perception,
)

PER = fake_wall_perception()
DEG = math.pi / 180


def req(goal=(3.0, 0.0), start=Pose2D(0.0, 0.0, 0.0), perception=PER, **kw):
    return PlanningRequest(start, Goal(*goal), perception=perception, **kw)


def heading_scorer(limit_deg=10.0):
    """Safe (score 1) iff the step turns at most limit_deg; else -1.  Threshold 0."""
    return FakeFunctionScorer(lambda s: 1.0 if s.heading_change_rad <= limit_deg * DEG + 1e-9 else -1.0)


CFG0 = FilterConfig(threshold=0.0)


def assert_continuous(tr: Trajectory, at_index: int):
    p = tr.poses
    assert np.hypot(*(p[at_index + 1, :2] - p[at_index, :2])) < 0.1
    assert abs(float(wrap_angle(p[at_index + 1, 2] - p[at_index, 2]))) < 10 * DEG


# ---------------------------------------------------------------- basics
def test_plan_rejects_a_non_request():
    from splam_filter.core.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="PlanningRequest"):
        SlamSafetyFilter(FakeStraightLineGenerator(), N3DScorer()).plan("go")  # type: ignore[arg-type]


def test_repr_type_checks_and_explicit_inner():
    inner = FakeStraightLineGenerator()
    f = SlamSafetyFilter(inner, FakeConstantScorer(0.0))
    assert repr(f) == "SlamSafetyFilter<FakeStraightLine>"
    assert f.inner is inner and f.unwrapped is inner
    ff = SlamSafetyFilter(f, N3DScorer())
    assert repr(ff) == "SlamSafetyFilter<SlamSafetyFilter<FakeStraightLine>>" and ff.unwrapped is inner
    assert not hasattr(f, "speed_mps")  # no attribute forwarding
    with pytest.raises(TypeError, match="FunctionGenerator"):
        SlamSafetyFilter(lambda r: None, N3DScorer())  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        SlamSafetyFilter(object(), N3DScorer())  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        SlamSafetyFilter(FakeStraightLineGenerator, N3DScorer())  # a class, not an instance
    with pytest.raises(TypeError):
        SlamSafetyFilter(inner, object())  # type: ignore[arg-type]


def test_config_validation():
    for bad in (dict(threshold=float("nan")), dict(step_length_m=0.0), dict(unsafe_margin_rad=-1.0),
                dict(start_tolerance_m=0.5), dict(max_step_heading_change_rad=10 * DEG),
                dict(no_safe_policy="raise")):
        with pytest.raises(ConfigError):
            FilterConfig(**bad)
    assert FilterConfig().threshold == -10.0 and FilterConfig().no_safe_policy is NoSafePolicy.RAISE


@settings(max_examples=30, deadline=None, derandomize=True)
@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(-3.1, 3.1), st.integers(0, 10_000))
def test_accept_everything_changes_nothing(gx, gy, yaw, seed):
    inner = FakeRandomGenerator()
    hub = EventHub()
    seen = []
    hub.subscribe(seen.append, prefix="filter.")
    f = SlamSafetyFilter(inner, FakeConstantScorer(1e9), FilterConfig(threshold=0.0), hub)
    r = req((gx + 0.01, gy), Pose2D(0.0, 0.0, yaw), seed=seed)
    base = inner.plan(r)
    out = f.plan(r)
    np.testing.assert_array_equal(out.trajectory.poses, base.trajectory.poses)
    np.testing.assert_array_equal(out.trajectory.t_s, base.trajectory.t_s)
    (d,) = out.interventions
    assert d.verdict is Verdict.SAFE and d.step_score == 1e9 and d.threshold == 0.0
    assert [e.kind for e in seen] == [EVENT_DECISION] and seen[0].payload["decision"] is d


def test_safe_returns_the_same_trajectory_object():
    traj = FakeStraightLineGenerator().plan(req()).trajectory
    f = SlamSafetyFilter(FunctionGenerator(lambda r: traj, "fixed"), FakeConstantScorer(5.0), CFG0)
    out = f.plan(req())
    assert out.trajectory is traj and out.generator == "SlamSafetyFilter<FunctionGenerator(fixed)>"


# ---------------------------------------------------------------- vetoes
def test_veto_splices_a_safe_recovery_and_replans_from_its_end():
    inner = FakeStraightLineGenerator()
    sc = heading_scorer(10.0)
    f = SlamSafetyFilter(inner, sc, CFG0)
    r = req(goal=(0.0, 3.0))  # the inner plan turns 90 deg in place first
    out = f.plan(r)
    d = out.interventions[-1]
    assert d.verdict is Verdict.VETOED_RECOVERED and d.step.heading_change_rad == pytest.approx(math.pi / 2)
    assert d.step_score == -1.0 and "threshold" in d.reason
    assert len(sc.batches) == 2 and len(sc.batches[1]) == 62  # one batched call for all candidates
    rec = d.recovery
    assert rec is not None and d.chosen.safe and d.chosen.chosen
    assert sum(c.chosen for c in d.candidates) == 1
    assert d.chosen.trajectory is rec and all(c.trajectory is not None and len(c.trajectory) > 2 for c in d.candidates)
    assert d.score == d.step_score  # the alias loggers read
    assert abs(d.chosen.deviation_rad) <= 10 * DEG + 1e-9
    # the output starts with the recovery arc, then continues from its end
    k = len(rec)
    np.testing.assert_allclose(out.trajectory.poses[:k], rec.poses)
    # the plan commits the robot to exactly the recovery arc: that is what the closed loop executes
    assert out.commit is not None and out.commit.end_index == k - 1 and out.commit.source == repr(f)
    assert out.commit.length_m == pytest.approx(rec.length_m)
    ex = out.prefix_to_execute(5.0)
    np.testing.assert_array_equal(ex.poses, rec.poses)
    np.testing.assert_array_equal(ex.t_s, rec.t_s)
    assert_continuous(out.trajectory, k - 1)
    assert Goal(0.0, 3.0).reached_by(out.trajectory.end)
    assert inner.calls == 2
    # the replanned part is what inner plans from the recovery's end
    again = inner.plan(dataclasses.replace(r, start=rec.end))
    np.testing.assert_allclose(out.trajectory.poses[k - 1:], again.trajectory.poses, atol=1e-12)
    # the best-aligned safe arc (+10 deg forward, towards the goal) is adjacent to the unsafe +12 deg one, so it is
    # discarded (never re-picked) and the default rule takes the best-aligned safe arc that is not next to an unsafe
    # one (+8 deg)
    safe = [c for c in d.candidates if c.safe]
    aligned = min(safe, key=lambda c: c.alignment_cost)
    assert aligned.near_unsafe and aligned.direction is Direction.FORWARD and aligned.deviation_rad == pytest.approx(10 * DEG)
    assert d.choice_rule == "aligned_margin" and d.chosen is not aligned and d.chosen.chosen and not d.chosen.near_unsafe
    assert d.chosen.alignment_cost == min(c.alignment_cost for c in safe if not c.near_unsafe)
    assert d.chosen.direction is Direction.FORWARD and d.chosen.deviation_rad == pytest.approx(8 * DEG)
    # the paper's literal rule takes the best score among the other safe arcs; all safe scores tie here, and ties
    # go to the best-aligned of those: the same arc, by the other rule
    fb = SlamSafetyFilter(inner, sc, dataclasses.replace(CFG0, near_unsafe_choice=NearUnsafeChoice.BEST_SCORE))
    db = fb.plan(r).interventions[-1]
    assert db.choice_rule == "best_score"
    assert db.chosen.alignment_cost == min(c.alignment_cost for c in safe if c is not aligned)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.floats(-4, 4), st.floats(-4, 4), st.floats(-3.1, 3.1), st.floats(2.0, 30.0), st.booleans())
def test_filtered_trajectory_never_starts_with_a_vetoed_step(gx, gy, yaw, limit_deg, backward_only):
    if math.hypot(gx, gy) < 0.5:
        gx += 1.0
    sc = heading_scorer(limit_deg)
    rc = RecoveryConfig(directions=(Direction.BACKWARD,)) if backward_only else RecoveryConfig()
    f = SlamSafetyFilter(FakeStraightLineGenerator(), sc, FilterConfig(threshold=0.0, recovery=rc))
    out = f.plan(req((gx, gy), Pose2D(0.0, 0.0, yaw)))
    d = out.interventions[-1]
    tr = out.trajectory
    np.testing.assert_allclose(tr.poses[0], [0.0, 0.0, yaw], atol=1e-9)
    if d.verdict is Verdict.SAFE:
        (feat,) = step_features([next_step(tr, 1.0)], None, None)
        assert feat.heading_change_rad <= limit_deg * DEG + 1e-9
    else:
        assert d.verdict is Verdict.VETOED_RECOVERED
        k = len(d.recovery)
        np.testing.assert_array_equal(tr.poses[:k], d.recovery.poses)
        assert d.chosen.safe and d.chosen.features.heading_change_rad <= limit_deg * DEG + 1e-9
        assert d.recovery.length_m == pytest.approx(1.0, abs=1e-3)
        assert np.all(np.abs(wrap_angle(d.recovery.poses[:, 2] - yaw)) <= 30 * DEG + 1e-9)
        assert_continuous(tr, k - 1)
        if backward_only:
            assert d.chosen.direction is Direction.BACKWARD


def test_stacked_filters_record_both_decisions():
    inner = FakeStraightLineGenerator()
    f1 = SlamSafetyFilter(inner, heading_scorer(10.0), CFG0)
    f2 = SlamSafetyFilter(f1, FakeConstantScorer(1.0), CFG0)
    out = f2.plan(req(goal=(0.0, 3.0)))
    assert [d.generator for d in out.interventions] == [repr(f1), repr(f2)]
    assert [d.verdict for d in out.interventions] == [Verdict.VETOED_RECOVERED, Verdict.SAFE]
    assert out.generator == repr(f2)


def test_stacked_outer_veto_keeps_the_discarded_inner_decisions_as_superseded():
    inner = FakeStraightLineGenerator()
    f1 = SlamSafetyFilter(inner, FakeConstantScorer(1.0), CFG0)
    # outer vetoes anything turning > 10 deg
    f2 = SlamSafetyFilter(f1, heading_scorer(10.0), CFG0)
    out = f2.plan(req(goal=(0.0, 3.0)))
    assert [d.generator for d in out.interventions] == [repr(f1), repr(f2)]
    d2 = out.interventions[-1]
    assert d2.verdict is Verdict.VETOED_RECOVERED
    assert [d.generator for d in d2.superseded] == [repr(f1)]  # f1's decision on the discarded plan


def test_nested_vetoes_put_every_splice_on_the_output_timeline():
    inner = FakeStraightLineGenerator()
    # the inner filter vetoes any turn > 10 deg; the outer one any backward step (the inner's choice here, by the
    # paper's best-score rule)
    f1 = SlamSafetyFilter(inner, heading_scorer(10.0),
                          dataclasses.replace(CFG0, near_unsafe_choice=NearUnsafeChoice.BEST_SCORE))
    f2 = SlamSafetyFilter(f1, FakeFunctionScorer(lambda s: 1.0 if s.direction is Direction.FORWARD else -1.0), CFG0)
    out = f2.plan(req(goal=(0.0, 3.0)))
    d1, d2 = out.interventions
    assert d1.vetoed and d2.vetoed and d2.chosen.direction is Direction.FORWARD
    assert d2.superseded[0].chosen.direction is Direction.BACKWARD
    tr = out.trajectory
    for d in (d1, d2):
        k0 = int(np.searchsorted(tr.t_s, d.recovery.t_s[0] - 1e-9))
        np.testing.assert_allclose(tr.t_s[k0:k0 + len(d.recovery)], d.recovery.t_s, atol=1e-9)
        np.testing.assert_allclose(tr.poses[k0:k0 + len(d.recovery)], d.recovery.poses, atol=1e-9)
    assert d2.recovery.t_s[-1] < d1.recovery.t_s[-1]  # the outer recovery runs first
    # and it is the one committed: the robot executes f2's arc, then plans again
    assert out.commit.source == repr(f2) and out.commit.end_index == len(d2.recovery) - 1
    np.testing.assert_array_equal(out.prefix_to_execute(1.0).poses, d2.recovery.poses)


def test_choose_never_re_picks_the_discarded_aligned_candidate():
    # issue 8's case: candidate 0 is the best aligned safe one but lies next to an unsafe one; the paper discards it
    # and takes the best Q value among the rest -- candidate 1 here, although 0 has the same score
    T, F = True, False
    chosen, rule = SlamSafetyFilter._choose(np.array([-5.0, -5.0, -20.0]), np.array([T, T, F]),
                                            np.array([0.1, 0.5, 0.0]), np.array([T, F, F]))
    assert (chosen, rule) == (1, "best_score")
    assert SlamSafetyFilter._choose(np.array([-5.0, -5.0, -20.0]), np.array([T, T, F]), np.array([0.1, 0.5, 0.0]),
                                    np.array([T, F, F]), NearUnsafeChoice.ALIGNED_MARGIN) == (1, "aligned_margin")
    # not near: alignment wins
    assert SlamSafetyFilter._choose(np.array([-5.0, -5.0, -20.0]), np.array([T, T, F]),
                                    np.array([0.1, 0.5, 0.0]), np.array([F, F, F])) == (0, "alignment")
    # the discarded one was the only safe arc: kept after all, and said so
    assert SlamSafetyFilter._choose(np.array([-5.0, -20.0]), np.array([T, F]), np.array([0.1, 0.0]),
                                    np.array([T, F])) == (0, "alignment_near_unsafe")
    # a better score elsewhere wins over alignment among the rest; ties among the rest go to the better aligned
    assert SlamSafetyFilter._choose(np.array([-1.0, -5.0, -2.0, -2.0]), np.array([T, T, T, T]),
                                    np.array([0.1, 0.2, 0.9, 0.4]), np.array([T, F, F, F])) == (3, "best_score")
    # the default rule instead keeps alignment first: the best-aligned of the arcs not next to an unsafe one,
    # whatever their scores; when every other safe arc is near an unsafe one too, the paper's rule decides
    AM = NearUnsafeChoice.ALIGNED_MARGIN
    assert SlamSafetyFilter._choose(np.array([-1.0, -5.0, -2.0, -2.0]), np.array([T, T, T, T]),
                                    np.array([0.1, 0.2, 0.9, 0.4]), np.array([T, F, F, F]), AM) == (1, "aligned_margin")
    assert SlamSafetyFilter._choose(np.array([-1.0, -5.0, -2.0, -2.0]), np.array([T, T, T, T]),
                                    np.array([0.1, 0.2, 0.9, 0.4]), np.array([T, T, F, T]), AM) == (2, "aligned_margin")
    assert SlamSafetyFilter._choose(np.array([-1.0, -5.0, -2.0, -3.0]), np.array([T, T, T, T]),
                                    np.array([0.1, 0.2, 0.9, 0.4]), np.array([T, T, T, T]), AM) == (2, "best_score")
    assert SlamSafetyFilter._choose(np.array([-5.0, -20.0]), np.array([T, F]), np.array([0.1, 0.0]),
                                    np.array([T, F]), AM) == (0, "alignment_near_unsafe")
    assert SlamSafetyFilter._choose(np.array([-5.0, -5.0]), np.array([F, F]), np.array([0.1, 0.2]),
                                    np.array([F, F])) == (None, "")


def test_too_close_to_unsafe_takes_the_best_score_with_the_papers_rule():
    # safe iff deviation in [4, 30] deg to the left, forward; score grows with deviation.
    def score(s):
        if s.direction is Direction.BACKWARD or s.heading_change_rad > 30 * DEG + 1e-9:
            return -1.0
        yaw_end = s.trajectory.poses[-1, 2]
        return yaw_end / DEG if yaw_end >= 4 * DEG - 1e-9 else -1.0

    # goal straight ahead with a tiny left offset: the best-aligned safe arc is +4 deg, adjacent to unsafe +2 deg
    inner = FunctionGenerator(lambda r: _with_kink(r), "kinked")
    f = SlamSafetyFilter(inner, FakeFunctionScorer(score),
                         FilterConfig(threshold=0.0, near_unsafe_choice=NearUnsafeChoice.BEST_SCORE))
    d = f.plan(req(goal=(4.0, 0.0))).interventions[-1]
    assert d.verdict is Verdict.VETOED_RECOVERED
    assert d.choice_rule == "best_score" and d.chosen.deviation_rad == pytest.approx(30 * DEG)
    # the default rule keeps to the path: +6 deg, the best-aligned safe arc with safe neighbours
    fd = SlamSafetyFilter(inner, FakeFunctionScorer(score), FilterConfig(threshold=0.0))
    dd = fd.plan(req(goal=(4.0, 0.0))).interventions[-1]
    assert dd.choice_rule == "aligned_margin" and dd.chosen.deviation_rad == pytest.approx(6 * DEG)
    assert dd.chosen.direction is Direction.FORWARD
    near = [c for c in d.candidates if c.safe and c.near_unsafe]
    assert [round(c.deviation_rad / DEG) for c in near] == [4]
    # with the margin off, alignment wins: +4 deg
    f0 = SlamSafetyFilter(inner, FakeFunctionScorer(score), FilterConfig(threshold=0.0, unsafe_margin_rad=0.0))
    d0 = f0.plan(req(goal=(4.0, 0.0))).interventions[-1]
    assert d0.choice_rule == "alignment" and d0.chosen.deviation_rad == pytest.approx(4 * DEG)


def _with_kink(r: PlanningRequest) -> Trajectory:
    """A straight path to the goal with a 90 deg in-place wiggle at the start (vetoed by any sane scorer)."""
    base = FakeStraightLineGenerator().plan(r).trajectory
    s = r.start
    wig = np.array([[s.x, s.y, s.yaw], [s.x, s.y, s.yaw + math.pi / 2], [s.x, s.y, s.yaw]])
    return Trajectory(np.concatenate([[0.0, 1.0], 2.0 + base.t_s]), np.vstack([wig[:2], base.poses]),
                      np.ones(len(base) + 2))


def test_no_safe_action_raises_with_the_decision_by_default():
    hub = EventHub()
    seen = []
    hub.subscribe(seen.append)
    f = SlamSafetyFilter(FakeStraightLineGenerator(), FakeConstantScorer(-5.0), CFG0, hub)
    with pytest.raises(NoSafeActionError) as ei:
        f.plan(req())
    d = ei.value.decision
    assert d.verdict is Verdict.VETOED_NO_SAFE and d.chosen is None and d.recovery is None
    assert len(d.candidates) == 62 and not any(c.safe for c in d.candidates)
    assert ei.value.status.name == "NO_SAFE_ACTION"
    assert seen[-1].kind == EVENT_DECISION and seen[-1].payload["decision"] is d


def test_no_safe_best_effort_executes_the_best_candidate_and_marks_it():
    def score(s):  # all unsafe (< 0); backward arcs turning right score best
        return -1.0 - (0.0 if s.direction is Direction.BACKWARD and s.trajectory.poses[-1, 2] < -25 * DEG else 1.0)

    f = SlamSafetyFilter(FakeStraightLineGenerator(), FakeFunctionScorer(score),
                         FilterConfig(threshold=0.0, no_safe_policy=NoSafePolicy.BEST_EFFORT))
    out = f.plan(req())
    d = out.interventions[-1]
    assert d.verdict is Verdict.VETOED_NO_SAFE and d.choice_rule == "best_effort" and "best effort" in d.reason
    assert d.chosen.direction is Direction.BACKWARD and d.chosen.deviation_rad < -25 * DEG and not d.chosen.safe
    np.testing.assert_array_equal(out.trajectory.poses[: len(d.recovery)], d.recovery.poses)


def test_all_candidates_in_collision_raise_even_with_best_effort():
    occ = np.ones((100, 100), dtype=bool)
    occ[45:55, 45:55] = False  # a 0.5 m free box around the robot at (0, 0)
    g = OccupancyGrid(occ, 0.05, (-2.5, -2.5))
    f = SlamSafetyFilter(FakeStraightLineGenerator(), FakeConstantScorer(-5.0),
                         FilterConfig(threshold=0.0, no_safe_policy=NoSafePolicy.BEST_EFFORT))
    r = PlanningRequest(Pose2D(0.0, 0.0, 0.0), Goal(0.1, 0.0), world=None, perception=PER)
    r = dataclasses.replace(r, world=g)
    with pytest.raises(NoSafeActionError, match="rejected") as ei:
        f.plan(r)
    assert len(ei.value.decision.rejected) == 62 and len(ei.value.decision.candidates) == 0


def test_recovery_respects_the_request_grid():
    occ = np.zeros((100, 100), dtype=bool)
    occ[:, 60:] = True  # wall at x >= 0.5
    g = OccupancyGrid(occ, 0.05, (-2.5, -2.5))
    f = SlamSafetyFilter(FakeStraightLineGenerator(), heading_scorer(10.0), CFG0)
    out = f.plan(PlanningRequest(Pose2D(0.0, 0.0, 0.0), Goal(0.0, 1.5), world=g, perception=PER))
    d = out.interventions[-1]
    assert d.chosen.direction is Direction.BACKWARD and len(d.rejected) > 0
    assert all(c.direction is Direction.BACKWARD for c in d.candidates)


# ---------------------------------------------------------------- faults
@pytest.mark.parametrize("inner, cause", [
    (FakeRaisingGenerator(RuntimeError("boom")), RuntimeError),
    (FakeRaisingGenerator(ZeroDivisionError()), ZeroDivisionError),
    (FakeReturningGenerator(None), None),
    (FakeReturningGenerator("a plan"), None),
    (FakeReturningGenerator(Plan(trajectory=np.zeros((3, 3)), generator="x")), None),  # type: ignore[arg-type]
    (FakeOffsetStartGenerator(0.5), None),
])
def test_inner_failures_become_inner_generator_error(inner, cause):
    f = SlamSafetyFilter(inner, FakeConstantScorer(1.0), CFG0)
    with pytest.raises(InnerGeneratorError) as ei:
        f.plan(req())
    assert repr(inner) in str(ei.value) and ei.value.status.name == "INNER_FAILED"
    if cause is not None:
        assert isinstance(ei.value.__cause__, cause)


def test_planning_errors_propagate_unchanged():
    for exc in (NoPathError("no path"), PlannerTimeoutError("too slow")):
        f = SlamSafetyFilter(FakeRaisingGenerator(exc), FakeConstantScorer(1.0), CFG0)
        with pytest.raises(type(exc)) as ei:
            f.plan(req())
        assert ei.value is exc
    f = SlamSafetyFilter(FakeSlowGenerator(0.05), FakeConstantScorer(1.0), CFG0)
    with pytest.raises(PlannerTimeoutError):
        f.plan(req(time_budget_s=0.01))


def test_replan_failure_propagates_and_is_emitted_with_the_raise_policy():
    hub = EventHub()
    seen = []
    hub.subscribe(seen.append)
    exc = NoPathError("blocked after recovery")
    cfg = dataclasses.replace(CFG0, replan_failure_policy=ReplanFailurePolicy.RAISE)
    f = SlamSafetyFilter(FakeFailOnCallGenerator(exc, fail_on=[2]), heading_scorer(10.0), cfg, hub)
    with pytest.raises(NoPathError) as ei:
        f.plan(req(goal=(0.0, 3.0)))
    assert ei.value is exc and seen[-1].kind == EVENT_REPLAN_FAILED


def test_by_default_a_failed_replan_leaves_the_recovery_arc_alone_committed():
    """The paper's robot executes the recovery, then plans again: a planner that cannot continue from the arc's end
    (in the arc's direction) does not end the run; the arc is the plan, committed whole, and the error is kept."""
    hub = EventHub()
    seen = []
    hub.subscribe(seen.append)
    exc = NoPathError("blocked after recovery")
    f = SlamSafetyFilter(FakeFailOnCallGenerator(exc, fail_on=[2]), heading_scorer(10.0), CFG0, hub)
    plan = f.plan(req(goal=(0.0, 3.0)))
    d = plan.interventions[-1]
    assert d.verdict in (Verdict.VETOED_RECOVERED, Verdict.VETOED_NO_SAFE) and "recovery arc alone" in d.reason
    assert plan.trajectory is d.recovery and plan.commit.end_index == len(plan.trajectory) - 1
    assert plan.info["replan_error"] == str(exc) and plan.prefix_to_execute(0.5).arc_length_m()[-1] == (
        pytest.approx(plan.trajectory.arc_length_m()[-1]))  # the whole arc, whatever the execute length
    assert [e.kind for e in seen].count(EVENT_REPLAN_FAILED) == 1 and seen[-1].kind == "plan.trajectory"


@pytest.mark.parametrize("scorer, match", [
    (FakeNaNScorer(), "NaN"),
    (FakeWrongLengthScorer(), "shape"),
    (FakeRaisingScorer(), "raised RuntimeError"),
    (FakeFunctionScorer(lambda s: "x"), "non-numeric|raised"),
])
def test_scorer_failures_become_scorer_error(scorer, match):
    f = SlamSafetyFilter(FakeStraightLineGenerator(), scorer, CFG0)
    with pytest.raises(ScorerError, match=match) as ei:
        f.plan(req())
    assert ei.value.status.name == "SCORER_FAILED"


def test_scorer_failing_only_on_candidates_is_caught_too():
    class FakeStepThenNaN:
        n = 0

        def score(self, steps, perception):
            self.n += 1
            return np.full(len(steps), -1.0 if self.n == 1 else np.nan)

    f = SlamSafetyFilter(FakeStraightLineGenerator(), FakeStepThenNaN(), CFG0)
    with pytest.raises(ScorerError, match="NaN"):
        f.plan(req())


# ---------------------------------------------------------------- perception
def test_no_perception_passes_through_recorded_unscored_or_raises():
    inner = FakeStraightLineGenerator()
    sc = FakeConstantScorer(-100.0)
    f = SlamSafetyFilter(inner, sc, CFG0)
    out = f.plan(req(perception=None))
    (d,) = out.interventions
    assert d.verdict is Verdict.UNSCORED and d.step is None and "no perception" in d.reason and sc.calls == 0
    pre = PerceptionState(np.zeros((0, 3)), PER.world_from_camera, PER.camera, TrackingState.NOT_INITIALIZED)
    assert f.plan(req(perception=pre)).interventions[-1].verdict is Verdict.UNSCORED
    off = PerceptionState(PER.points_world, PER.world_from_camera, PER.camera, alignment_residual_m=0.8)
    with pytest.raises(NoSafeActionError):  # the residual is not checked by default: scored (and vetoed) as usual
        f.plan(req(perception=off))
    fa = SlamSafetyFilter(inner, sc, FilterConfig(threshold=0.0, max_alignment_residual_m=0.5))
    d = fa.plan(req(perception=off)).interventions[-1]
    assert d.verdict is Verdict.UNSCORED and "residual" in d.reason
    fr = SlamSafetyFilter(inner, sc, FilterConfig(threshold=0.0, no_perception_policy=NoPerceptionPolicy.RAISE))
    with pytest.raises(ScorerError, match="perception"):
        fr.plan(req(perception=None))


def test_qtable_prior_vetoes_a_turn_away_from_the_wall_and_recovers_towards_it():
    f = SlamSafetyFilter(FakeStraightLineGenerator(), QTableScorer(QTable.from_reward_prior()))
    # the goal is behind: the inner plan turns 180 deg in place -> out of the table's range -> -inf
    out = f.plan(req(goal=(-3.0, 0.0)))
    d = out.interventions[-1]
    assert d.step_score == -math.inf and d.verdict is Verdict.VETOED_RECOVERED
    assert d.chosen.features.n3d > 0 and d.chosen.score >= -10.0
    # a straight step towards the wall is safe and unchanged
    assert f.plan(req(goal=(2.0, 0.0))).interventions[-1].verdict is Verdict.SAFE


def test_n3d_scorer_counts_points_and_uses_a_point_threshold():
    f = SlamSafetyFilter(FakeStraightLineGenerator(), N3DScorer(), FilterConfig(threshold=100.0))
    d = f.plan(req(goal=(2.0, 0.0))).interventions[-1]
    assert d.verdict is Verdict.SAFE and d.step_score == d.step.n3d > 100
    empty = PerceptionState(np.zeros((0, 3)), PER.world_from_camera, PER.camera)
    with pytest.raises(NoSafeActionError):
        f.plan(req(goal=(2.0, 0.0), perception=empty))


def test_max_step_heading_option_vetoes_large_turns_whatever_the_score():
    f = SlamSafetyFilter(FakeStraightLineGenerator(), FakeConstantScorer(1.0),
                         FilterConfig(threshold=0.0, max_step_heading_change_rad=30 * DEG))
    d = f.plan(req(goal=(0.0, 3.0))).interventions[-1]
    assert d.verdict is Verdict.VETOED_RECOVERED and "heading change" in d.reason


# ---------------------------------------------------------------- decorator
def test_decorator_wraps_a_plain_function():
    @slam_safety_filter(heading_scorer(10.0), FilterConfig(threshold=0.0))
    def my_planner(request):
        return FakeStraightLineGenerator().plan(request).trajectory

    assert isinstance(my_planner, SlamSafetyFilter)
    assert repr(my_planner) == "SlamSafetyFilter<FunctionGenerator(my_planner)>"
    out = my_planner(req(goal=(0.0, 3.0)))
    assert isinstance(out, Plan) and out.interventions[-1].verdict is Verdict.VETOED_RECOVERED

    @slam_safety_filter(FakeConstantScorer(1.0), FilterConfig(threshold=0.0))
    def bad(request):
        return [1, 2, 3]

    with pytest.raises(InnerGeneratorError, match="Trajectory or a Plan"):
        bad.plan(req())


def test_decision_times_split_filter_and_inner():
    f = SlamSafetyFilter(FakeSlowGenerator(0.03), FakeConstantScorer(1.0), CFG0)
    d = f.plan(req()).interventions[-1]
    assert d.inner_elapsed_s >= 0.03 and 0.0 < d.elapsed_s < d.inner_elapsed_s
    f = SlamSafetyFilter(FakeSlowGenerator(0.03), heading_scorer(10.0), CFG0)
    d = f.plan(req(goal=(0.0, 3.0))).interventions[-1]
    assert d.vetoed and d.inner_elapsed_s >= 0.06  # plan and replan


def test_seeded_fuzz_invariants_over_random_tables_clouds_and_goals():
    """200 seeded random cases: random Q tables, point clouds, starts, goals and thresholds."""
    rng = np.random.default_rng(12345)
    from splam_filter.core.steps import feature_table
    from splam_filter.core.qtable import SHAPE

    n_veto = n_safe = n_none = 0
    for _ in range(200):
        table = QTable(rng.uniform(-15, 0, size=SHAPE))
        scorer = QTableScorer(table)
        start = Pose2D(*rng.uniform([-2, -2, -math.pi], [2, 2, math.pi]))
        # half the goals lie within 25 deg of the heading (no in-place turn beyond the table's range)
        bearing = start.yaw + (rng.uniform(-25, 25) * DEG if rng.random() < 0.5 else rng.uniform(-math.pi, math.pi))
        dist = rng.uniform(0.5, 4.0)
        goal = Goal(start.x + dist * math.cos(bearing), start.y + dist * math.sin(bearing))
        per = fake_wall_perception(Pose2D(*rng.uniform([-2, -2, -math.pi], [2, 2, math.pi])),
                                   n_points=int(rng.integers(0, 800)), seed=int(rng.integers(1 << 30)))
        thr = float(rng.uniform(-14, 1))  # above 0 nothing in the table is safe
        f = SlamSafetyFilter(FakeStraightLineGenerator(), scorer, FilterConfig(threshold=thr))
        r = PlanningRequest(start, goal, perception=per)
        try:
            out = f.plan(r)
        except NoSafeActionError as e:
            d = e.decision
            assert d.verdict is Verdict.VETOED_NO_SAFE and not any(c.safe for c in d.candidates)
            assert d.step_score < thr
            n_none += 1
            continue
        d = out.interventions[-1]
        tr = out.trajectory
        np.testing.assert_allclose(tr.poses[0], start.as_array(), atol=1e-9)
        assert goal.reached_by(tr.end)
        if d.verdict is Verdict.SAFE:
            assert d.step_score >= thr
            n_safe += 1
            continue
        n_veto += 1
        assert d.verdict is Verdict.VETOED_RECOVERED and d.step_score < thr
        rec = d.recovery
        # re-score the executed recovery arc from scratch: it is safe
        ft = feature_table([rec], per.points_world, per.camera)
        assert scorer.score(ft, per)[0] >= thr
        assert d.chosen.score == pytest.approx(table.value(ft.n3d[0], int(ft.direction[0]), ft.heading_change_rad[0]))
        np.testing.assert_array_equal(tr.poses[: len(rec)], rec.poses)
        assert abs(rec.length_m - 1.0) < 1e-3
        assert_continuous(tr, len(rec) - 1)
        # the rule: chosen is the best-aligned safe candidate, or (if that one is next to an unsafe one) the best score
        safe = [c for c in d.candidates if c.safe]
        aligned = min(safe, key=lambda c: c.alignment_cost)
        if d.choice_rule == "alignment":
            assert d.chosen.alignment_cost == aligned.alignment_cost and not d.chosen.near_unsafe
        elif d.choice_rule == "alignment_near_unsafe":
            assert safe == [aligned] and d.chosen is aligned
        elif d.choice_rule == "aligned_margin":  # the aligned one is discarded and never re-picked
            assert aligned.near_unsafe and d.chosen is not aligned and not d.chosen.near_unsafe
            assert d.chosen.alignment_cost == min(c.alignment_cost for c in safe if not c.near_unsafe)
        else:  # every other safe arc is near an unsafe one too: the paper's rule
            assert d.choice_rule == "best_score" and aligned.near_unsafe and d.chosen is not aligned
            assert all(c.near_unsafe for c in safe)
            assert d.chosen.score == max(c.score for c in safe if c is not aligned)
    assert n_veto > 20 and n_safe > 10 and n_none > 5, (n_veto, n_safe, n_none)


def test_decision_summary_is_json_ready():
    import json

    f = SlamSafetyFilter(FakeStraightLineGenerator(), heading_scorer(10.0), CFG0)
    d = f.plan(req(goal=(0.0, 3.0))).interventions[-1]
    s = json.loads(json.dumps(d.summary()))
    assert s["verdict"] == "vetoed_recovered" and s["n_candidates"] == 62 and s["chosen"]["safe"] is True
    assert s["chosen"]["deviation_deg"] == pytest.approx(8.0) and s["step"]["heading_change_deg"] == pytest.approx(90.0)
    u = SlamSafetyFilter(FakeStraightLineGenerator(), heading_scorer(10.0), CFG0).plan(req(perception=None))
    assert json.loads(json.dumps(u.interventions[-1].summary()))["step"] is None


def test_scores_are_copied_not_frozen_in_the_scorer():
    class FakeCachingScorer:
        def __init__(self):
            self.buf = np.zeros(100)

        def score(self, steps, perception):
            self.buf[: len(steps)] = -1.0 if len(steps) == 1 else 1.0
            return self.buf[: len(steps)]

    sc = FakeCachingScorer()
    f = SlamSafetyFilter(FakeStraightLineGenerator(), sc, CFG0)
    d = f.plan(req(goal=(0.0, 3.0))).interventions[-1]
    assert d.vetoed and sc.buf.flags.writeable
    sc.buf[:] = 7.0
    assert all(c.score == 1.0 for c in d.candidates)


def test_scorer_iterating_the_steps_sees_the_next_step_trajectory():
    seen = []

    class FakeRecordingScorer:
        def score(self, steps, perception):
            seen.append([(s.trajectory, s.direction, s.heading_change_rad, s.n3d) for s in steps])
            return np.ones(len(steps))

    f = SlamSafetyFilter(FakeStraightLineGenerator(), FakeRecordingScorer(), CFG0)
    out = f.plan(req(goal=(3.0, 1.0)))
    d = out.interventions[-1]
    assert d.verdict is Verdict.SAFE and len(seen) == 1 and len(seen[0]) == 1
    tr, direction, th, n3d = seen[0][0]
    ref = next_step(out.trajectory, 1.0)
    np.testing.assert_array_equal(tr.poses, ref.poses)
    np.testing.assert_array_equal(tr.t_s, ref.t_s)
    (feat,) = step_features([ref], PER.points_world, PER.camera)
    assert direction is feat.direction and th == pytest.approx(feat.heading_change_rad) and n3d == feat.n3d
    assert d.step.n3d == feat.n3d and d.step.end_pose.x == pytest.approx(ref.poses[-1, 0])


def test_safe_step_features_equal_the_batch_features_on_random_requests():
    """The safe path's scalar features and N3D equal those of the batch path (the candidates' path)."""
    from splam_filter.core.steps import feature_table

    rng = np.random.default_rng(99)
    f = SlamSafetyFilter(FakeStraightLineGenerator(), FakeConstantScorer(1.0), CFG0)
    for _ in range(40):
        start = Pose2D(*rng.uniform([-2, -2, -math.pi], [2, 2, math.pi]))
        per = fake_wall_perception(Pose2D(*rng.uniform([-2, -2, -math.pi], [2, 2, math.pi])),
                                   wall_distance_m=float(rng.uniform(1, 12)), n_points=int(rng.integers(0, 600)),
                                   seed=int(rng.integers(1 << 30)))
        r = PlanningRequest(start, Goal(*rng.uniform(-4, 4, 2)), perception=per)
        out = f.plan(r)
        d = out.interventions[-1]
        st_ = next_step(out.trajectory, 1.0)
        ft = feature_table([st_, st_], per.points_world, per.camera)  # the vectorised path
        assert d.step.n3d == int(ft.n3d[0])
        assert d.step.heading_change_rad == pytest.approx(float(ft.heading_change_rad[0]), abs=1e-12)
        assert d.step.length_m == pytest.approx(float(ft.length_m[0]), abs=1e-9)


def test_a_step_vetoed_again_and_again_from_one_place_is_let_through():
    from splam_filter.core.errors import InvalidInputError

    # the closed loop counts the cycles vetoed from about this pose (PlanningRequest.vetoes_here); the filter stays
    # a pure function of the request: below the limit the usual veto, at it the unsafe step is let through
    inner = FakeStraightLineGenerator()
    assert FilterConfig().max_vetoes_at_pose is None  # off by default (FilterConfig docstring: measured)
    assert CFG0.max_vetoes_at_pose is None and all(
        SlamSafetyFilter(inner, heading_scorer(10.0), CFG0).plan(req(goal=(0.0, 3.0), vetoes_here=9)).interventions[-1].vetoed
        for _ in range(2))
    f = SlamSafetyFilter(inner, heading_scorer(10.0), dataclasses.replace(CFG0, max_vetoes_at_pose=2))
    r = req(goal=(0.0, 3.0))
    assert [f.plan(dataclasses.replace(r, vetoes_here=n)).interventions[-1].verdict for n in (0, 1)] == \
        [Verdict.VETOED_RECOVERED] * 2
    out = f.plan(dataclasses.replace(r, vetoes_here=2))
    d = out.interventions[-1]
    assert d.verdict is Verdict.PASSED_STUCK and not d.vetoed and d.recovery is None and d.checked is not None
    assert d.step_score < d.threshold and "2 earlier cycles from here were vetoed" in d.reason
    # let through means unchanged: the inner plan, as SAFE returns it
    np.testing.assert_array_equal(out.trajectory.poses, inner.plan(r).trajectory.poses)
    assert out.commit is None
    # a safe step stays SAFE whatever the count; None never lets through
    assert f.plan(req(goal=(3.0, 0.0), vetoes_here=5)).interventions[-1].verdict is Verdict.SAFE
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ConfigError, match="max_vetoes_at_pose"):
            FilterConfig(max_vetoes_at_pose=bad)
    with pytest.raises(InvalidInputError, match="vetoes_here"):
        req(vetoes_here=-1)
