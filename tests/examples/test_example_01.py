"""Smoke test: example 01 runs with a tiny budget and shows a veto and a pass."""

import importlib.util
import sys
from pathlib import Path

import numpy as np

from splam_filter.core.types import Goal

PATH = Path(__file__).resolve().parents[2] / "examples" / "01_wrap_your_planner.py"


def load():
    spec = importlib.util.spec_from_file_location("example_01", PATH)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look the module up
    spec.loader.exec_module(mod)
    return mod


def test_example_01_vetoes_the_in_place_turn_and_passes_a_straight_step(capsys):
    ex = load()
    out = ex.main(ex.Args(n_points=200))
    text = capsys.readouterr().out
    assert out["verdict"] == "vetoed_recovered" and "LEARNED" in text and "recovery" in text
    plan = out["plan"]
    assert Goal(-2.0, 2.0).reached_by(plan.trajectory.end)
    np.testing.assert_allclose(plan.trajectory.poses[0], [0.0, 0.0, 0.0])
    out = ex.main(ex.Args(goal_x=3.0, goal_y=0.2, n_points=2000))  # 200 points leave ~34 in view at 320x240: vetoed
    assert out["verdict"] == "safe"
