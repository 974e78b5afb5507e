"""scripts/heldout_map_report.py on tiny synthetic transitions (FakeStepEnv random walks stand in for both maps),
scored by the real shipped artifacts."""

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np

from splam_filter.core.shipped import default_n3d, default_table, default_threshold
from splam_filter.core.scorers import QTableScorer
from splam_filter.learning.calibration import confusion, roc_auc
from splam_filter.learning.offline import record_random_walks, step_batch, write_transitions
from splam_filter.testing.fake_env import FakeStepEnv

SCRIPTS = Path(__file__).resolve().parents[2] / "scripts"


def _load():
    sys.path.insert(0, str(SCRIPTS))
    spec = importlib.util.spec_from_file_location("heldout_map_report", SCRIPTS / "heldout_map_report.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_report_scores_the_held_out_map_with_the_shipped_scorers_and_thresholds(tmp_path):
    held = list(record_random_walks(FakeStepEnv(fail_from_bin=12, max_steps=6), 30, seed=4, map="fakemap", backend="own"))
    own = list(record_random_walks(FakeStepEnv(fail_from_bin=14, max_steps=6), 40, seed=5, map="training", backend="own"))
    p_held = write_transitions(held, tmp_path / "fakemap_fast_own_s4.transitions.jsonl")
    p_own = write_transitions(own, tmp_path / "own.transitions.jsonl")
    out = tmp_path / "heldout_fakemap.json"
    mod = _load()
    assert mod.main(["--log", str(p_held), "--own", str(p_own), "--out-json", str(out), "--n-boot", "50"]) == 0
    rep = json.loads(out.read_text())
    assert out.with_suffix(".png").stat().st_size > 0
    rs = [r for r in held if not r.collision]
    y = np.array([r.failed for r in rs])
    assert rep["inputs"]["held_out_map"]["map"] == "fakemap"
    assert rep["failure_rates"]["held_out_map"]["steps"] == len(rs)
    assert rep["failure_rates"]["held_out_map"]["failures"] == int(y.sum()) > 0
    table = default_table()
    q = np.asarray(QTableScorer(table).score(step_batch(rs), None), float)
    assert np.isclose(rep["auc"]["held_out_map"]["scorers"]["q"]["auc"], roc_auc(q, y), atol=1e-4)
    # judged at the SHIPPED thresholds: nothing is re-chosen on the held-out map
    assert rep["thresholds"]["q"] == default_threshold("own", table)
    assert rep["thresholds"]["n3d"] == default_n3d().threshold
    assert rep["at_shipped_threshold"]["held_out_map"]["q"] == confusion(q, y, default_threshold("own", table)).to_dict()
    assert rep["nbv"] is None  # no replay: said, not invented


def test_an_orbslam3_log_is_judged_at_the_tables_orbslam3_threshold_beside_orbslam3_training_steps(tmp_path):
    held = list(record_random_walks(FakeStepEnv(fail_from_bin=12, max_steps=6), 20, seed=6, map="fakemap",
                                    backend="orbslam3"))
    orb = list(record_random_walks(FakeStepEnv(fail_from_bin=14, max_steps=6), 20, seed=7, map="training",
                                   backend="orbslam3"))
    p_held = write_transitions(held, tmp_path / "fakemap_fast_orbslam3_s6.transitions.jsonl")
    p_orb = write_transitions(orb, tmp_path / "orb.transitions.jsonl")
    mod = _load()
    assert mod.log_backend(p_held) == "orbslam3"
    out = tmp_path / "heldout_fakemap_orbslam3.json"
    assert mod.main(["--log", str(p_held), "--own", str(p_orb), "--out-json", str(out), "--n-boot", "20"]) == 0
    rep = json.loads(out.read_text())
    table = default_table()
    assert rep["backend"] == "orbslam3" and rep["thresholds"]["q"] == default_threshold("orbslam3", table)
    assert default_threshold("orbslam3", table) != default_threshold("own", table)
    assert "transferred" in rep["scorers"]["n3d"]
    # every ORB-SLAM3 training step is held out (the table never learned from ORB-SLAM3)
    assert rep["failure_rates"]["training"]["steps"] == len([r for r in orb if not r.collision])
