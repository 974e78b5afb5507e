"""Smoke test: example 07's user re-timing wrapper carries the filter's commitment; one that drops it is refused."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from splam_filter.core.errors import CommitmentError
from splam_filter.core.filter import Verdict

PATH = Path(__file__).resolve().parents[2] / "examples" / "07_user_retiming_wrapper.py"


def load():
    spec = importlib.util.spec_from_file_location("example_07", PATH)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look the module up
    spec.loader.exec_module(mod)
    return mod


def test_example_07_carries_the_commitment(capsys):
    ex = load()
    out = ex.main(ex.Args(n_points=200))
    text = capsys.readouterr().out
    assert "ConstantSpeed<SlamSafetyFilter<FunctionGenerator(turn_then_drive)>, 0.15 m/s>" in text
    assert "LEARNED" in text and "SYNTHETIC" in text and "carried" in text
    plan, inner = out["plan"], out["inner"]
    d = plan.interventions[-1]
    assert d.verdict is Verdict.VETOED_RECOVERED and plan.commit is not None
    ex_out, ex_in = plan.prefix_to_execute(1.0), inner.prefix_to_execute(1.0)
    np.testing.assert_array_equal(ex_out.poses, d.recovery.poses)  # the scored arc, sample for sample
    np.testing.assert_array_equal(ex_in.poses, ex_out.poses)
    assert ex_out.duration_s > ex_in.duration_s  # re-timed: slower
    assert isinstance(out["refused"], CommitmentError)


def test_example_07_without_a_veto_has_no_commitment():
    ex = load()
    out = ex.main(ex.Args(goal_x=3.0, goal_y=0.1, n_points=2000))  # 200 points leave too few in view at 320x240
    assert out["plan"].commit is None and out["plan"].interventions[-1].verdict is Verdict.SAFE


def test_the_wrapper_rejects_a_non_generator():
    ex = load()
    with pytest.raises(TypeError, match="TrajectoryGenerator"):
        ex.ConstantSpeed(object(), 0.2, 0.3)
