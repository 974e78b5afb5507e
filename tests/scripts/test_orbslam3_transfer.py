"""scripts/orbslam3_transfer.py on tiny synthetic transitions (FakeStepEnv random walks standing in for both SLAMs)."""

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from splam_filter.core.qtable import QTable
from splam_filter.core.scorers import QTableScorer
from splam_filter.learning.calibration import choose_threshold
from splam_filter.learning.offline import record_random_walks, step_batch, write_transitions
from splam_filter.testing.fake_env import FakeStepEnv

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "orbslam3_transfer.py"


def _load():
    spec = importlib.util.spec_from_file_location("orbslam3_transfer", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["orbslam3_transfer"] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture()
def files(tmp_path):
    # the fakes fail every step with |dtheta| bin >= 12 (own) / >= 14 (the "ORB-SLAM3" stand-in)
    own = list(record_random_walks(FakeStepEnv(fail_from_bin=12, max_steps=6), 40, seed=1, map="fake", backend="own"))
    orb = list(record_random_walks(FakeStepEnv(fail_from_bin=14, max_steps=6), 40, seed=2, map="fake", backend="orbslam3"))
    p_own, p_orb = write_transitions(own, tmp_path / "own.jsonl"), write_transitions(orb, tmp_path / "orb.jsonl")
    mod = _load()
    prior = QTable.from_reward_prior()
    _tr, calib, _te = mod.split_episodes(own, mod.SPLIT_FRACTIONS, seed=mod.SPLIT_SEED)
    rs = mod.usable(calib)
    th_own = choose_threshold(QTableScorer(prior).score(step_batch(rs), None), [r.failed for r in rs]).threshold
    table = prior.with_metadata(thresholds={"own": th_own})
    p_table = table.save(tmp_path / "q.npz")
    return mod, p_own, p_orb, p_table, orb


def test_the_orbslam3_threshold_is_chosen_by_the_rule_recorded_with_provenance_and_reproducible(files, tmp_path):
    mod, p_own, p_orb, p_table, orb = files
    out = tmp_path / "r.json"
    assert mod.main(["--orb", str(p_orb), "--orb-log", "", "--own", str(p_own), "--own-log", "", "--table", str(p_table),
                     "--out-json", str(out), "--out-png", str(tmp_path / "r.png"), "--no-svm", "--n-boot", "50",
                     "--record-table", str(p_table)]) == 0
    rep = json.loads(out.read_text())
    fo = rep["failure_rates"]["orbslam3"]
    assert fo["steps"] == sum(not r.collision for r in orb) and fo["failures"] == sum(r.failed for r in orb if not r.collision)
    assert sum(b["steps"] for b in fo["by_n3d"]) == fo["steps"] == sum(b["steps"] for b in fo["by_direction"])
    assert set(rep["auc"]["orbslam3"]["scorers"]) == {"q", "n3d", "prior"} and "nbv" in rep["not_evaluated"]
    lo, hi = rep["auc"]["orbslam3"]["scorers"]["q"]["auc_ci95"]
    assert lo <= rep["auc"]["orbslam3"]["scorers"]["q"]["auc"] <= hi
    assert rep["own_threshold_provenance"]["matches"]
    th = rep["threshold"]
    assert th["measured"] and th["failures"] >= 10
    # the recorded threshold is the rule's choice on exactly these transitions, and its confusion is the recorded one
    rs = mod.usable(orb)
    scores = QTableScorer(QTable.load(p_table)).score(step_batch(rs), None)
    assert choose_threshold(scores, [r.failed for r in rs]).threshold == pytest.approx(th["threshold"])
    t = QTable.load(p_table)
    assert t.threshold("orbslam3") == pytest.approx(th["threshold"]) and t.threshold("own") == th["own_threshold"]
    prov = t.metadata["threshold_provenance"]
    assert prov["orbslam3"]["steps"] == th["steps"] and prov["orbslam3"]["failures"] == th["failures"]
    assert prov["orbslam3"]["transitions"].endswith("orb.jsonl") and "FP" in prov["orbslam3"]["rule"]
    assert prov["orbslam3"]["difference_from_own"] == pytest.approx(th["threshold"] - th["own_threshold"], abs=1e-4)
    assert prov["own"]["steps"] == rep["own_threshold_provenance"]["steps"]


def test_too_few_failures_keep_the_transfer_and_refuse_to_record(files, tmp_path):
    mod, p_own, p_orb, p_table, orb = files
    n_fail = sum(r.failed for r in orb if not r.collision)
    args = ["--orb", str(p_orb), "--orb-log", "", "--own", str(p_own), "--own-log", "", "--table", str(p_table),
            "--out-json", str(tmp_path / "r.json"), "--out-png", str(tmp_path / "r.png"), "--no-svm", "--n-boot", "20",
            "--min-failures", str(n_fail + 1)]
    assert mod.main(args) == 0
    th = json.loads((tmp_path / "r.json").read_text())["threshold"]
    assert th["threshold"] is None and not th["measured"] and "too few" in th["reason"]
    with pytest.raises(SystemExit, match="too few"):
        mod.main(args + ["--record-table", str(p_table)])
    assert "orbslam3" not in QTable.load(p_table).metadata["thresholds"]
    assert np.isfinite(QTable.load(p_table).threshold("own"))
