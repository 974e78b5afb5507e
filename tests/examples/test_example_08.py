"""Smoke test of examples/08_custom_perception_source.py with a tiny budget (2 cycles): a user's source feeds the navigator."""

import importlib.util
import sys
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "08_custom_perception_source.py"


@pytest.mark.slow
def test_custom_source_drives_the_navigator_and_its_points_drive_the_filter(capsys):
    from splam_filter.core.filter import Verdict

    spec = importlib.util.spec_from_file_location("example08", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["example08"] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    res, source = mod.run(mod.Args(max_cycles=2))
    out = capsys.readouterr().out
    assert "fed by OdometryPriorMapSource" in out and "outcome" in out
    assert res.cycles == 2 and res.failure is None and source.n_frames > 100  # init manoeuvre + two steps
    first = res.decisions[0]  # facing the plain north wall: no cloud point in view at the step's end
    assert first.step.n3d == 0 and first.verdict is Verdict.VETOED_RECOVERED
    assert mod.main(["--max-cycles", "1"]) == 0
