"""A small slice of scripts/fuzz_stacks.py (the full run is a script, not a timed test)."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

from splam_filter.core.wrapper import commitment_at_end_pose
from splam_filter.planners.ruckig_param import RuckigTimeParametrizer

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "fuzz_stacks.py"


@pytest.fixture(scope="module")
def fuzz():
    spec = importlib.util.spec_from_file_location("fuzz_stacks", SCRIPT)
    m = importlib.util.module_from_spec(spec)
    sys.modules["fuzz_stacks"] = m  # dataclasses look their module up
    spec.loader.exec_module(m)
    return m


def test_a_slice_of_the_fuzz_finds_no_violation(fuzz, tmp_path):
    out = tmp_path / "fuzz.json"
    assert fuzz.main(["--cases", "500", "--seed", "7", "--out", str(out), "--progress-every", "0"]) == 0
    res = json.loads(out.read_text())
    assert res["cases"] == 500 and res["violations"] == 0, res["violation_examples"][:3]
    assert res["outcomes"].get("vetoed", 0) > 50 and res["outcomes"].get("safe", 0) > 5  # both paths exercised
    assert len(res["orders"]) >= 6
    for key in ("seed", "wall_time_s", "machine", "date_utc", "git"):
        assert key in res


def test_the_fuzz_catches_a_retimer_that_does_not_keep_the_commitment(fuzz, monkeypatch):
    # the bug issue 7 describes: re-time the whole path in one piece, then look for the committed end pose in it
    def naive_plan(self, request):
        p = self.call_inner(request)
        tr = self.parametrize(p.trajectory.poses, p.trajectory.direction, t0_s=float(p.trajectory.t_s[0]))
        return self.wrap_plan(p, tr)

    monkeypatch.setattr(RuckigTimeParametrizer, "plan", naive_plan)
    monkeypatch.setattr(RuckigTimeParametrizer, "carry_commitment",
                        lambda self, ip, tr: commitment_at_end_pose(ip, tr, source=repr(self)))
    res = fuzz.run(fuzz.Args(cases=150, seed=3, out=None, progress_every=0))
    assert res["violations"] > 0
    assert any("CommitmentError" in m for v in res["violation_examples"] for m in v["messages"])
