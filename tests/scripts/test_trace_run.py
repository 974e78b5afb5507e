"""scripts/trace_run.py: its listener on real filter decisions (fakes for planner and scorer), and run_one's hook."""

import importlib.util
import io
import math
from pathlib import Path

import pytest

from splam_filter.core.events import EventHub, Kinds
from splam_filter.core.filter import FilterConfig, SlamSafetyFilter
from splam_filter.core.types import Goal, PlanningRequest, Pose2D
from splam_filter.testing.fakes import FakeFunctionScorer, FakeStraightLineGenerator, fake_wall_perception

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "trace_run.py"
DEG = math.pi / 180


def _load():
    spec = importlib.util.spec_from_file_location("trace_run", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_tracer_prints_and_keeps_every_decision_with_the_true_pose():
    mod = _load()
    out = io.StringIO()
    tracer = mod.Tracer(out)
    hub = EventHub()
    hub.subscribe(tracer)
    # safe iff the step turns at most 10 deg (the fake plan turns 90 deg in place first, then drives straight)
    scorer = FakeFunctionScorer(lambda s: 1.0 if s.heading_change_rad <= 10 * DEG + 1e-9 else -1.0)
    f = SlamSafetyFilter(FakeStraightLineGenerator(), scorer, FilterConfig(threshold=0.0), hub)
    hub.emit(Kinds.SIM_FRAME, 0.0, gt_pose=Pose2D(1.0, 2.0, 0.5))
    per = fake_wall_perception()
    f.plan(PlanningRequest(Pose2D(0.0, 0.0, 0.0), Goal(0.0, 3.0), perception=per))  # vetoed
    f.plan(PlanningRequest(Pose2D(0.0, 0.0, 0.0), Goal(3.0, 0.0), perception=per))  # safe
    vetoed, safe = tracer.rows
    assert vetoed["verdict"] == "vetoed_recovered" and safe["verdict"] == "safe"
    assert vetoed["true_pose"] == pytest.approx([1.0, 2.0, math.degrees(0.5)])
    # the unsafe candidates are exactly those turning more than 10 deg, the best-aligned safe one borders them
    assert vetoed["unsafe"] and all(abs(dev) > 10 for _, dev in vetoed["unsafe"])
    assert vetoed["aligned"]["near_unsafe"] is True and abs(vetoed["aligned"]["deviation_deg"]) == 10
    assert vetoed["choice_rule"] == "aligned_margin" and abs(vetoed["chosen"]["deviation_deg"]) == pytest.approx(8)
    text = out.getvalue().splitlines()
    assert text[0].startswith("true ( 1.00, 2.00,") and "vetoed_recovered" in text[0] and "rule aligned_margin" in text[0]
    assert text[1].lstrip().startswith("unsafe") and "safe" in text[3] and "->" not in text[3]
    # each decision's plan starts at the belief: printed once, with its distance from the true pose
    assert text[2].lstrip().startswith("belief ( 0.00, 0.00,   0): 2.24 m from the true pose")
    assert vetoed["belief"] == pytest.approx([0.0, 0.0, 0.0]) and sum(t.lstrip().startswith("belief") for t in text) == 2


def test_run_one_refuses_a_listener_that_is_not_callable():
    from splam_filter.experiments.run import run_one
    from splam_filter.experiments.spec import RunSpec

    with pytest.raises(TypeError, match="listener must be callable"):
        run_one(RunSpec(map="map1", scorer="naive", max_time_s=1.0), listeners=["not a function"])
