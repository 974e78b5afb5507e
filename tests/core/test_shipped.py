"""The shipped Q table (core/shipped.py): it loads, says what it is, has a threshold for own SLAM, and for
ORB-SLAM3 exactly what docs/results/orbslam3_transfer.json measured (a threshold, or none when too few failures)."""

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from splam_filter.core.errors import ConfigError, QTableError
from splam_filter.core.qtable import SHAPE, QTable
from splam_filter.core.scorers import QTableScorer
from splam_filter.core.shipped import default_table, default_threshold, shipped_table_path, threshold_provenance
from splam_filter.learning.calibration import choose_threshold, confusion
from splam_filter.learning.offline import read_transitions, step_batch

ROOT = Path(__file__).resolve().parents[2]
REPORT = ROOT / "docs" / "results" / "orbslam3_transfer.json"


def test_the_shipped_table_is_learned_and_described():
    t = default_table()
    assert t.array.shape == SHAPE and np.all(np.isfinite(t.array))
    assert t.visits is not None and int((t.visits > 0).sum()) > 100  # learned from data, not a prior
    assert t.provenance.startswith("learned")
    m = t.metadata
    assert m["map"] == "training" and m["slam_backend"] == "own"
    assert m["camera_profile"]["name"] == "fast" and m["camera_profile"]["width_px"] == 320
    assert m["n3d_config"]["max_range_m"] == 10.0  # the N3D rule the transitions were predicted with
    assert m["gamma"] == 0.5 and m["alpha"] == 0.1
    assert not np.allclose(t.array, QTable.from_reward_prior().array)
    th = default_threshold("own", t)
    assert np.isfinite(th) and t.array.min() <= th <= t.array.max()


def test_backends_without_a_threshold_and_unknown_names_are_refused():
    with pytest.raises(QTableError, match="my_vio"):
        default_threshold("my_vio")
    with pytest.raises(ConfigError, match="own_fast"):
        shipped_table_path("nope")


def test_a_transferred_threshold_warns():
    with pytest.warns(UserWarning, match="assumed, not measured"):
        th = default_threshold("my_vio", transfer_from="own")
    assert th == default_threshold("own")


def test_the_orbslam3_threshold_is_what_the_committed_transfer_report_measured():
    rep = json.loads(REPORT.read_text())
    th, t = rep["threshold"], default_table()
    # the report's counts are those of the committed ORB-SLAM3 transitions
    recs = [r for r in read_transitions(ROOT / rep["inputs"]["orbslam3"]["file"]) if not r.collision]
    failed = [r.failed for r in recs]
    assert (th["steps"], th["failures"]) == (len(recs), sum(failed)) and all(r.backend == "orbslam3" for r in recs)
    scores = QTableScorer(t).score(step_batch(recs), None)
    if th["measured"]:
        assert th["failures"] >= th["min_failures"] >= 10
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # measured: no "transfer assumed" warning
            got = default_threshold("orbslam3", t, transfer_from="own")
        assert got == pytest.approx(th["threshold"]) == pytest.approx(choose_threshold(scores, failed).threshold)
        prov = threshold_provenance("orbslam3", t)
        assert prov["transitions"] == rep["inputs"]["orbslam3"]["file"] and prov["failures"] == th["failures"]
        assert prov["steps"] == th["steps"] and prov["own_threshold"] == pytest.approx(default_threshold("own", t))
        assert prov["confusion"] == confusion(scores, failed, got).to_dict()
    else:  # too few failures: no threshold is invented, the transfer stays assumed and says so
        assert th["threshold"] is None and th["failures"] < th["min_failures"]
        with pytest.raises(QTableError, match="orbslam3"):
            default_threshold("orbslam3", t)
        with pytest.warns(UserWarning, match="assumed, not measured"):
            assert default_threshold("orbslam3", t, transfer_from="own") == default_threshold("own", t)
        assert threshold_provenance("orbslam3", t) is None
    own = confusion(scores, failed, default_threshold("own", t)).to_dict()
    assert th["own_threshold_on_these"] == own  # what own's threshold does on ORB-SLAM3 steps
