"""scripts/collect_transitions.py --export and scripts/n3d_report.py on a small hand-written collection log."""

import importlib.util
import json
from pathlib import Path

import pytest

from splam_filter.learning.offline import read_transitions

SCRIPTS = Path(__file__).resolve().parents[2] / "scripts"


def _load(name):
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _step(ep, k, *, failed=False, reason="none", n3d=100, overlap=20, valid="1" * 82):
    return {"kind": "step", "episode": ep, "step": k, "action": 3, "direction": 1, "dtheta_rad": -0.1, "n3d": float(n3d),
            "n3d_ray60": n3d, "n3d_all": [n3d] * 82, "n3d_ray60_all": [n3d] * 82, "valid": valid, "n_points_now": 300,
            "failed": failed, "reason": reason, "absolute_failed": failed, "step_translation_error_m": 0.1,
            "step_rotation_error_deg": 1.0, "frames": 118, "overlap": overlap, "ids_before": 300, "collision": None,
            "terminated": failed, "truncated": False, "wall_s": 1.0}


def _header(extent, resumed=None):
    h = {"kind": "header", "map": "training", "profile": "fast", "backend": "own", "seed": 1, "max_steps": 50,
         "failure": {"min_scale_extent_m": extent}}
    if resumed is not None:
        h["resumed_at_episode"] = resumed
    return h


def test_export_writes_the_offline_schema_and_censors_first_step_scale_failures_of_the_old_rule(tmp_path):
    rows = [_header(0.3),
            _step(0, 1), _step(0, 2, failed=True, reason="lost", n3d=10, overlap=None),
            {"kind": "episode", "episode": 0, "steps": 2, "end": "slam_failure"},
            _step(1, 1, failed=True, reason="step_translation_error"),  # collected under the 0.3 m rule: censored
            {"kind": "episode", "episode": 1, "steps": 1, "end": "slam_failure"},
            _header(0.5, resumed=2),
            _step(2, 1, failed=True, reason="step_translation_error"),  # under today's rule: a real label
            {"kind": "episode", "episode": 2, "steps": 1, "end": "slam_failure"},
            _step(3, 1)]  # a half-written episode: dropped
    log = tmp_path / "log.jsonl"
    log.write_text("".join(json.dumps(r) + "\n" for r in rows))
    mod = _load("collect_transitions")
    out = tmp_path / "t.jsonl"
    counts = mod.export(log, out)
    assert counts == {"steps": 3, "censored": 1, "n3d_field": "n3d"}
    recs = read_transitions(out)
    assert [(r.episode, r.step, r.failed) for r in recs] == [(0, 1, False), (0, 2, True), (2, 1, True)]
    assert recs[0].seed == 100000 and recs[0].heading_change_rad == pytest.approx(0.1)
    assert recs[0].actions_n3d.shape == (82,) and recs[0].actions_valid.all() and recs[0].camera_profile == "fast"


def test_n3d_report_counts_the_ray_rule_and_correlates_prediction_with_overlap(tmp_path):
    rows = [_header(0.5)]
    for ep in range(3):
        for k, n in enumerate((100, 200, 300, 400), 1):
            rows.append(_step(ep, k, n3d=n, overlap=n // 5))
        rows.append({"kind": "episode", "episode": ep, "steps": 4, "end": "max_steps"})
    log = tmp_path / "log.jsonl"
    log.write_text("".join(json.dumps(r) + "\n" for r in rows))
    rep = _load("n3d_report").report(log)
    assert rep["steps"] == 12 and rep["episodes"] == 3
    assert rep["viewing_ray_rule_60deg"]["actions_changed"] == 0
    o = rep["overlap"]
    assert o["pearson"] == pytest.approx(1.0) and o["median_ratio_overlap_over_predicted"] == pytest.approx(0.2)
    assert rep["predicted_n3d_executed"]["median"] == pytest.approx(250)
    assert "overlap_border31" not in rep  # a log from before the border rule was recorded
    for r in rows:
        if r["kind"] == "step":
            r["n3d_border31"] = r["n3d"] // 2  # the border rule predicts half: the overlap is 0.4 of it
    log.write_text("".join(json.dumps(r) + "\n" for r in rows))
    b = _load("n3d_report").report(log)["overlap_border31"]
    assert b["steps"] == 12 and b["median_ratio_overlap_over_predicted"] == pytest.approx(0.4)
