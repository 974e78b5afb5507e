"""scripts/learning_report.py end to end on a tiny synthetic transitions file (FakeStepEnv random walks)."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from splam_filter.learning.offline import record_random_walks, write_transitions
from splam_filter.testing.fake_env import FakeStepEnv

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "learning_report.py"


def _load():
    spec = importlib.util.spec_from_file_location("learning_report", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_report_counts_failure_rates_and_evaluates_scorers_on_held_out_episodes(tmp_path, capsys):
    # the fake fails every step with |dtheta| bin >= 12 (18 deg and more), whatever N3D
    recs = list(record_random_walks(FakeStepEnv(fail_from_bin=12, max_steps=6), 60, seed=1, map="fake", backend="none"))
    p = write_transitions(recs, tmp_path / "t.jsonl")
    mod = _load()
    out_json, out_png = tmp_path / "r.json", tmp_path / "r.png"
    assert mod.main([str(p), "--out-json", str(out_json), "--out-png", str(out_png), "--passes", "5",
                     "--sweep", "0.9:absorbing", "--cv", "3", "--n-boot", "100"]) == 0
    rep = json.loads(out_json.read_text())
    fr = rep["failure_rates"]
    assert fr["steps"] == len(recs) and fr["failures"] == sum(r.failed for r in recs)
    by = fr["by_dtheta_bin"]
    assert all(b["rate"] in (None, 0.0) for b in by[:12]) and all(b["rate"] in (None, 1.0) for b in by[12:])
    assert sum(b["steps"] for b in fr["by_n3d_bin"]) == fr["steps"] == sum(b["steps"] for b in fr["by_direction"])
    hm = np.array(fr["heatmap_n3d_bin_x_dtheta_bin"]["forward"]["steps"])
    assert hm.shape == (20, 20) and hm.sum() == fr["by_direction"][0]["steps"]
    s = rep["split"]
    assert s["train"]["episodes"] + s["calibration"]["episodes"] + s["test"]["episodes"] == 60
    assert set(rep["scorers"]) == {"q", "q[monotone]", "n3d", "naive", "svm", "q[gamma=0.9,absorbing]",
                                   "q[gamma=0.9,absorbing,monotone]"} and "nbv" in rep["not_evaluated"]
    cv = rep["cross_validation"]  # every episode held out once; the label is |dtheta| only
    assert cv["k"] == 3 and cv["episodes"] == 60 and cv["steps"] == fr["steps"] - fr.get("collisions_excluded", 0)
    assert cv["scorers"]["q"]["auc"] > 0.8 and cv["scorers"]["n3d"]["auc"] < 0.75  # out of fold: 0.89 here
    assert cv["pairs"]["q - n3d"]["ci95"][0] > 0
    # the label depends on |dtheta| only: the Q table and the SVM separate it, N3D cannot
    assert rep["scorers"]["q"]["test"]["auc"] > 0.9 and rep["scorers"]["svm"]["test"]["auc"] > 0.9
    assert rep["scorers"]["n3d"]["test"]["auc"] < 0.75
    assert rep["scorers"]["naive"]["test"]["confusion"]["fn_safe_vetoed"] == 0
    q = rep["scorers"]["q"]["test"]
    assert q["mean_score_failed"] < q["mean_score_safe"]
    c = q["confusion"]
    assert c["n_safe"] + c["n_unsafe"] == s["test"]["steps"] and c["n_unsafe"] == s["test"]["failures"]
    assert out_png.exists() and out_png.stat().st_size > 1000
    printed = capsys.readouterr().out
    assert "failure rate per |dtheta| bin" in printed and "AUC test" in printed


def test_save_table_writes_the_learned_table_with_its_calibrated_threshold(tmp_path):
    from splam_filter.core.qtable import QTable

    recs = list(record_random_walks(FakeStepEnv(fail_from_bin=12, max_steps=6), 40, seed=2, map="fake", backend="none"))
    p = write_transitions(recs, tmp_path / "t.jsonl")
    mod = _load()
    q = tmp_path / "q.npz"
    assert mod.main([str(p), "--out-json", str(tmp_path / "r.json"), "--out-png", str(tmp_path / "r.png"),
                     "--passes", "3", "--cv", "0", "--save-table", str(q)]) == 0
    t = QTable.load(q)
    rep = json.loads((tmp_path / "r.json").read_text())
    vc = t.metadata["variant_choice"]  # raw or monotone: the better ranking of the calibration part, ties monotone
    auc = {k: rep["scorers"][n]["calibration"]["auc"] for k, n in (("raw", "q"), ("monotone", "q[monotone]"))}
    assert vc["calibration_auc"] == auc
    assert vc["shipped"] == ("monotone" if auc["monotone"] >= auc["raw"] else "raw")
    name = "q[monotone]" if vc["shipped"] == "monotone" else "q"
    assert t.threshold("none") == pytest.approx(rep["scorers"][name]["calibration"]["threshold"])
    assert ("smoothing" in t.metadata) == (vc["shipped"] == "monotone")
    assert t.visits is not None and t.visits.sum() > 0 and t.metadata["map"] == "fake"
    assert t.metadata["camera_profile"] is None  # the fake names no camera: unknown, not invented
