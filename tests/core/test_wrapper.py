"""GeneratorWrapper: the one base of filters, re-timers, NavStack and a user's wrapper; Plan's commitment."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

import splam_filter
from splam_filter.core.errors import (
    CommitmentError,
    InnerGeneratorError,
    InvalidInputError,
    NoPathError,
    PlanningError,
)
from splam_filter.core.events import EventHub, Kinds
from splam_filter.core.filter import FilterConfig, SlamSafetyFilter, Verdict
from splam_filter.core.types import Commitment, Goal, Plan, PlanningRequest, PlanStatus, Pose2D, Trajectory
from splam_filter.core.wrapper import GeneratorWrapper, commitment_at_end_pose, same_motion
from splam_filter.planners.ruckig_param import RuckigTimeParametrizer
from splam_filter.testing.fakes import (
    FakeConstantScorer,
    FakeFunctionScorer,
    FakeOffsetStartGenerator,
    FakeRaisingGenerator,
    FakeReturningGenerator,
    FakeStraightLineGenerator,
    fake_wall_perception,
)

PER = fake_wall_perception()
DEG = math.pi / 180


def req(goal=(0.0, 3.0), start=Pose2D(0.0, 0.0, 0.0)):
    return PlanningRequest(start, Goal(*goal), perception=PER)


def vetoing_filter(inner):
    """Vetoes any step turning more than 10 deg (the fake's in-place turn towards (0, 3))."""
    return SlamSafetyFilter(inner, FakeFunctionScorer(lambda s: 1.0 if s.heading_change_rad <= 10 * DEG + 1e-9 else -1.0),
                            FilterConfig(threshold=0.0))


class Passthrough(GeneratorWrapper):
    """A user's trivial wrapper: returns the inner plan's trajectory unchanged."""

    def plan(self, request):
        inner_plan = self.call_inner(request)
        return self.wrap_plan(inner_plan, inner_plan.trajectory)

    def carry_commitment(self, inner_plan, new_trajectory):
        return inner_plan.commit


class SlowDown(GeneratorWrapper):
    """A user's re-timer: the same samples at half speed (times doubled); the commitment maps sample for sample."""

    def plan(self, request):
        p = self.call_inner(request)
        t = p.trajectory
        return self.wrap_plan(p, Trajectory(t.t_s[0] + 2.0 * (t.t_s - t.t_s[0]), t.poses, t.direction))

    def carry_commitment(self, inner_plan, new_trajectory):
        return commitment_at_end_pose(inner_plan, new_trajectory, source=repr(self))


class Dropper(SlowDown):
    def carry_commitment(self, inner_plan, new_trajectory):
        return None  # not allowed: a commitment is never dropped


class Mover(SlowDown):
    def carry_commitment(self, inner_plan, new_trajectory):
        c = inner_plan.commit
        return Commitment.prefix(new_trajectory, c.end_index + 3, c.source, c.reason)  # runs past the recovery arc


class Bender(GeneratorWrapper):
    """Reshapes the whole path (shifts it sideways after the start) and claims the same commitment: caught."""

    def plan(self, request):
        p = self.call_inner(request)
        P = p.trajectory.poses.copy()
        P[1:, 1] += 0.05
        return self.wrap_plan(p, Trajectory(p.trajectory.t_s, P, p.trajectory.direction))

    def carry_commitment(self, inner_plan, new_trajectory):
        c = inner_plan.commit
        return Commitment.prefix(new_trajectory, c.end_index, c.source, c.reason)


# ---------------------------------------------------------------- the base
def test_constructor_rejects_what_is_not_a_generator():
    for bad, hint in ((object(), ""), (FakeStraightLineGenerator, "instance"), (lambda r: None, "FunctionGenerator"),
                      (None, "None")):
        with pytest.raises(TypeError, match=f"Passthrough wraps a TrajectoryGenerator.*{hint}"):
            Passthrough(bad)
    with pytest.raises(TypeError, match="SlamSafetyFilter wraps a TrajectoryGenerator"):
        SlamSafetyFilter(object(), FakeConstantScorer(0.0))  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="hub"):
        Passthrough(FakeStraightLineGenerator(), hub=object())  # type: ignore[arg-type]


def test_the_commitment_hook_is_required():
    class NoHook(GeneratorWrapper):
        def plan(self, request):
            return self.call_inner(request)

    with pytest.raises(TypeError, match="carry_commitment"):
        NoHook(FakeStraightLineGenerator())  # type: ignore[abstract]


def test_unwrapped_and_repr_through_every_layer():
    x = FakeStraightLineGenerator()
    r = RuckigTimeParametrizer(x)
    f = SlamSafetyFilter(r, FakeConstantScorer(0.0))
    top = Passthrough(RuckigTimeParametrizer(f))
    assert repr(top) == "Passthrough<Ruckig<SlamSafetyFilter<Ruckig<FakeStraightLine>>>>"
    assert top.unwrapped is x and f.unwrapped is x and r.unwrapped is x
    assert top.layers()[-1] is x and len(top.layers()) == 5
    assert repr(RuckigTimeParametrizer()) == "Ruckig" and RuckigTimeParametrizer().unwrapped is None
    assert not hasattr(top, "speed_mps") and not hasattr(f, "speed_mps")  # nothing forwarded


@pytest.mark.parametrize("wrap", [Passthrough, RuckigTimeParametrizer,
                                  lambda g: SlamSafetyFilter(g, FakeConstantScorer(0.0))])
def test_inner_call_checks_are_the_same_for_every_wrapper(wrap):
    r = req(goal=(3.0, 0.0))
    with pytest.raises(NoPathError):  # a planning error passes unchanged
        wrap(FakeRaisingGenerator(NoPathError("no way"))).plan(r)
    with pytest.raises(InnerGeneratorError, match="ZeroDivisionError") as ei:
        wrap(FakeRaisingGenerator(ZeroDivisionError("bug"))).plan(r)
    assert isinstance(ei.value.__cause__, ZeroDivisionError) and ei.value.status is PlanStatus.INNER_FAILED
    with pytest.raises(InnerGeneratorError, match="not a Plan"):
        wrap(FakeReturningGenerator("nope")).plan(r)
    with pytest.raises(InnerGeneratorError, match="not a Trajectory"):
        wrap(FakeReturningGenerator(Plan(trajectory="x", generator="g"))).plan(r)  # type: ignore[arg-type]
    with pytest.raises(InnerGeneratorError, match="request.start"):
        wrap(FakeOffsetStartGenerator(0.2)).plan(r)


# ---------------------------------------------------------- the commitment
def test_plan_validates_its_commitment_and_interventions():
    tr = FakeStraightLineGenerator().plan(req(goal=(3.0, 0.0))).trajectory
    c = Commitment.prefix(tr, 5, "me", "test")
    assert Plan(tr, "g", (), c).prefix_to_execute(1.0).poses.shape == (6, 3)
    with pytest.raises(InvalidInputError, match="samples"):
        Plan(tr, "g", (), Commitment(len(tr), 1.0, "me"))
    with pytest.raises(InvalidInputError, match="arc length"):
        Plan(tr, "g", (), Commitment(5, c.length_m + 0.01, "me"))
    with pytest.raises(InvalidInputError, match="end_index"):
        Commitment(0, 0.0, "me")
    with pytest.raises(InvalidInputError, match="FilterDecision"):
        Plan(tr, "g", ("d",))  # type: ignore[arg-type]
    with pytest.warns(DeprecationWarning, match="interventions"):
        assert Plan(tr, "g").decisions == ()


def test_prefix_to_execute_without_a_commitment_is_todays_rule():
    tr = FakeStraightLineGenerator(spacing_m=0.05).plan(req(goal=(3.0, 0.0))).trajectory
    ex = Plan(tr, "g").prefix_to_execute(1.0)
    assert ex.length_m == pytest.approx(1.0, abs=1e-9) and ex.poses[0].tolist() == tr.poses[0].tolist()
    # an in-place rotation: time decides, the whole of it
    rot = Trajectory([0.0, 1.0, 2.0], [[0, 0, 0], [0, 0, 0.5], [0, 0, 1.0]], [1, 1, 1])
    assert len(Plan(rot, "g").prefix_to_execute(1.0)) == 3
    with pytest.raises(InvalidInputError):
        Plan(tr, "g").prefix_to_execute(0.0)


def test_a_users_retimer_carries_the_filters_commitment():
    f = vetoing_filter(FakeStraightLineGenerator())
    inner = f.plan(req())
    slow = SlowDown(vetoing_filter(FakeStraightLineGenerator())).plan(req())
    assert inner.commit is not None and slow.commit is not None
    assert slow.commit.end_index == inner.commit.end_index and slow.commit.source == inner.commit.source
    rec = slow.interventions[-1].recovery
    assert same_motion(rec, slow.prefix_to_execute(1.0)) == ""
    assert slow.prefix_to_execute(1.0).duration_s == pytest.approx(2.0 * rec.duration_s)


@pytest.mark.parametrize("bad, match", [(Dropper, "returned None"), (Mover, "not the motion"), (Bender, "not the motion")])
def test_a_wrapper_that_drops_or_moves_the_commitment_is_refused(bad, match):
    with pytest.raises(CommitmentError, match=match) as ei:
        bad(vetoing_filter(FakeStraightLineGenerator())).plan(req())
    assert ei.value.status is PlanStatus.COMMITMENT_BROKEN and isinstance(ei.value, PlanningError)
    # without a commitment below, there is nothing to carry: the same wrappers pass
    assert bad(FakeStraightLineGenerator()).plan(req()).commit is None


def test_ruckig_over_a_filter_executes_exactly_the_scored_arc():
    # issue 7's case: Ruckig<Filter<FakeStraightLine>> with a vetoed in-place turn.  The cut used to land 0.019 m
    # from the scored end of the recovery arc; now the committed prefix ends on it, at rest
    plan = RuckigTimeParametrizer(vetoing_filter(FakeStraightLineGenerator())).plan(req())
    d = plan.interventions[-1]
    assert d.verdict is Verdict.VETOED_RECOVERED and plan.commit.source == d.generator
    ex = plan.prefix_to_execute(1.0)
    end = d.recovery.poses[-1]
    assert math.hypot(*(ex.poses[-1, :2] - end[:2])) <= 1e-6 and abs(ex.poses[-1, 2] - end[2]) <= 1e-6
    assert same_motion(d.recovery, ex) == ""
    k = plan.commit.end_index
    v = np.hypot(*np.diff(plan.trajectory.poses[:, :2], axis=0).T) / np.diff(plan.trajectory.t_s)
    assert v[k - 1] < 0.02 and v[k] < 0.02  # at rest at the committed end: the robot stops there and replans


# ------------------------------------------------------------------ events
def test_one_plan_trajectory_per_request_inner_layers_are_plan_inner():
    hub = EventHub()
    seen = []
    hub.subscribe(lambda e: seen.append(e.kind), prefix="plan.")

    class Emitting(FakeStraightLineGenerator):
        def plan(self, request):
            p = super().plan(request)
            hub.emit(Kinds.PLAN, 0.0, generator="x", trajectory=p.trajectory)
            return p

    f = SlamSafetyFilter(RuckigTimeParametrizer(Emitting(), hub=hub), FakeConstantScorer(0.0), hub=hub)
    f.plan(req(goal=(3.0, 0.0)))
    assert seen.count(Kinds.PLAN) == 1 and seen.count(Kinds.PLAN_INNER) == 2
    seen.clear()
    vetoing = SlamSafetyFilter(RuckigTimeParametrizer(Emitting(), hub=hub),
                               FakeFunctionScorer(lambda s: 1.0 if s.heading_change_rad <= 10 * DEG + 1e-9 else -1.0),
                               FilterConfig(threshold=0.0), hub=hub)
    vetoing.plan(req())  # plan, veto, replan: still one plan.trajectory, the spliced one
    assert seen.count(Kinds.PLAN) == 1 and seen.count(Kinds.PLAN_INNER) == 4


def test_every_emitted_event_kind_is_listed_in_kinds():
    root = Path(splam_filter.__file__).parent
    known = set(Kinds.all())
    names = {k: v for k, v in vars(Kinds).items() if k.isupper()}
    pattern = re.compile(r"emit\(\s*[^,()]+,\s*(\"[^\"]+\"|Kinds\.\w+|[A-Z_]+)\s*,")
    found = set()
    for path in root.rglob("*.py"):
        for m in pattern.finditer(path.read_text()):
            tok = m.group(1)
            if tok.startswith('"'):
                found.add(tok.strip('"'))
            elif tok.startswith("Kinds."):
                found.add(names[tok.split(".", 1)[1]])
    assert found and "slam.own.keyframe" in found and "slam.own.lost" in found
    assert "filter.replan_failed" in known
    assert found <= known, sorted(found - known)
