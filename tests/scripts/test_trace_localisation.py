"""scripts/trace_localisation.py on one real odom-variant run (map1, 36 s: the initialisation and the first metres)."""

import importlib.util
from pathlib import Path

import pytest

from splam_filter.experiments.spec import RunSpec
from splam_filter.slam import fusion, session

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "trace_localisation.py"


@pytest.mark.slow
def test_the_trace_reports_each_source_against_ground_truth_and_restores_what_it_instrumented():
    spec_ = importlib.util.spec_from_file_location("trace_localisation", SCRIPT)
    mod = importlib.util.module_from_spec(spec_)
    spec_.loader.exec_module(mod)
    judge0, feed0 = session.SlamJudge.judge, fusion.OdometryEkf.feed
    rec, rows = mod.trace(RunSpec(map="map1", scorer="naive", variant="odom", max_time_s=36.0))
    assert (session.SlamJudge.judge, fusion.OdometryEkf.feed) == (judge0, feed0)
    assert rec.variant == "odom" and rec.fusion is not None and len(rows) >= 10  # one per second of frames fed (the look-around feeds none)
    assert rows[0]["odometry_error_m"] == pytest.approx(0.0, abs=1e-9)  # odometry starts at the true start
    assert rows[0]["ekf_error_m"] is None  # no estimate before SLAM's first fix
    fixed = [r for r in rows if r["ekf_error_m"] is not None]
    assert fixed, "SLAM initialises on map1 within 36 s"
    assert all(0 <= r["ekf_error_m"] < 1.0 for r in fixed)
