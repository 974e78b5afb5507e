"""Smoke test of examples/05_closed_loop_navigation.py with a tiny budget (own SLAM, 2 cycles)."""

import importlib.util
import sys
from pathlib import Path

import pytest

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "05_closed_loop_navigation.py"


@pytest.mark.slow
def test_closed_loop_example_runs_and_logs(tmp_path, capsys):
    from rerun.chunk import RrdReader

    spec = importlib.util.spec_from_file_location("example05", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["example05"] = mod  # dataclasses look their module up
    spec.loader.exec_module(mod)
    rrd = tmp_path / "run.rrd"
    assert mod.main(["--max-cycles", "2", "--rrt-iterations", "200", "--rrd", str(rrd)]) == 0
    out = capsys.readouterr().out
    assert "SlamSafetyFilter<NavStack<InformedRRT*, TEB>>" in out and "outcome" in out
    paths = {str(c.entity_path) for c in RrdReader(rrd).stream()}
    assert any("slam/own" in p for p in paths) and any("plan" in p for p in paths)
    # a real closed-loop run, read back: the entities a person needs and the stored default blueprint
    from splam_filter.rerun_log import Paths, inspect_rrd

    c = inspect_rrd(rrd)
    for p in (Paths.MAP, Paths.CAMERA, Paths.ROBOT_GT, Paths.TRAJ_GT + "/0000", Paths.PLAN, Paths.STEP, Paths.Q,
              Paths.N3D, Paths.slam_metric("own", "state"), Paths.slam("own", "points")):
        assert p in c.entities, (p, sorted(c.entities))
    assert c.n_blueprints == 1 and c.time_panel_timeline == Paths.TIMELINE_SIM and len(c.views) >= 6
