"""The shipped artifacts (core/shipped.py): the Q table loads, says what it is, has a threshold for own SLAM, and for
ORB-SLAM3 exactly what docs/results/orbslam3_transfer.json measured (a threshold, or none when too few failures);
the SVM and NBV baselines load with their metadata and calibrated thresholds, and every malformed file is a typed
error."""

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


def test_each_camera_profile_has_its_own_table_and_n3d_threshold_learned_at_its_resolution():
    """N3D counts points, so a table holds for the resolution it was learned at: the 640x480 (default) profile
    ships its own, learned from 640x480 random walks, and the scorer refuses it with the other camera."""
    from splam_filter.core.shipped import PROFILE_NAMES, default_n3d, default_nbv, is_shipped, name_for_camera
    from splam_filter.sim.world import CameraConfig

    assert name_for_camera("fast") == "own_fast" and name_for_camera("default") == "own_default"
    with pytest.raises(ConfigError, match="shipped for"):
        name_for_camera("fisheye")
    for profile, name in PROFILE_NAMES.items():
        assert all(is_shipped(name, kind) for kind in ("q", "n3d", "svm", "nbv"))
        t = default_table(name)
        assert t.metadata["camera_profile"]["name"] == profile and t.metadata["slam_backend"] == "own"
        assert t.visits is not None and int((t.visits > 0).sum()) > 100 and np.isfinite(t.threshold("own"))
        assert default_n3d(name).metadata["camera_profile"]["name"] == profile
    assert default_nbv("own_default").metadata["camera_profile"]["width_px"] == 640
    assert default_table("own_default").metadata["camera_profile"]["width_px"] == 640
    # each table with the other profile's camera: refused, naming the profile it was learned with
    from splam_filter.core.steps import StepBatch
    from splam_filter.core.types import Trajectory
    from splam_filter.testing.fakes import fake_wall_perception

    tr = Trajectory([0.0, 1.0], [[0, 0, 0], [1, 0, 0]], [1, 1])
    batch = StepBatch([1], [0.0], [300.0], end_poses=np.zeros((1, 3)), trajectories=[tr])
    for name, learned_with, other_camera in (("own_default", "default", CameraConfig.fast()),
                                             ("own_fast", "fast", CameraConfig.default())):
        with pytest.raises(QTableError, match=f"camera profile '{learned_with}'"):
            QTableScorer(default_table(name)).score(batch, fake_wall_perception(camera=other_camera.camera_model()))


def test_backends_without_a_threshold_and_unknown_names_are_refused():
    with pytest.raises(QTableError, match="my_vio"):
        default_threshold("my_vio")
    with pytest.raises(ConfigError, match="own_fast"):
        shipped_table_path("nope")


def test_a_transferred_threshold_warns():
    with pytest.warns(UserWarning, match="assumed, not measured"):
        th = default_threshold("my_vio", transfer_from="own")
    assert th == default_threshold("own")


# ------------------------------------------------------------------ the shipped baselines (SVM, NBV)
def test_the_shipped_svm_is_fitted_on_train_and_thresholded_on_calibration():
    from splam_filter.core.scorers import SvmScorer
    from splam_filter.core.shipped import BASELINE_FIELDS, default_svm

    b = default_svm()
    m = b.metadata
    assert isinstance(b.scorer, SvmScorer) and set(BASELINE_FIELDS) <= set(m) and m["kind"] == "svm"
    assert m["data"]["file"] == "docs/results/transitions/training_fast_own_s7s8.transitions.jsonl"
    assert m["split"]["used"].startswith("train") and m["split"]["seed"] == default_table().metadata["seed"]
    assert m["split"]["train"]["episodes"] == default_table().metadata["episodes"]  # the Q table's train part
    assert m["camera_profile"] == default_table().metadata["camera_profile"]
    assert m["n3d_config"] == default_table().metadata["n3d_config"] and m["slam_backend"] == "own"
    assert m["fit"]["n_train"] > 500 and m["fit"]["C"] > 0 and m["threshold"] == b.threshold
    assert m["calibration"]["auc"] > 0.5 and b.scorer.model.support_vectors.shape[0] > 10
    assert "+dirty" not in m["machine"]["git_commit"]


def test_the_shipped_n3d_threshold_is_chosen_on_the_calibration_part():
    from splam_filter.core.scorers import N3DScorer
    from splam_filter.core.shipped import BASELINE_FIELDS, default_n3d, default_svm

    b = default_n3d()
    m = b.metadata
    assert isinstance(b.scorer, N3DScorer) and set(BASELINE_FIELDS) <= set(m) and m["kind"] == "n3d"
    assert m["data"] == default_svm().metadata["data"] and m["split"]["seed"] == default_table().metadata["seed"]
    assert m["split"]["used"].startswith("calibration") and m["camera_profile"]["name"] == "fast"
    assert m["calibration"]["threshold"] == b.threshold > 0 and m["calibration"]["auc"] > 0.5
    assert "+dirty" not in m["machine"]["git_commit"]


def test_the_shipped_nbv_is_calibrated_on_the_replayed_calibration_part():
    from splam_filter.core.scorers import NbvConfig, NbvScorer
    from splam_filter.core.shipped import default_nbv

    b = default_nbv()
    m = b.metadata
    assert isinstance(b.scorer, NbvScorer) and b.scorer.config == NbvConfig() and m["kind"] == "nbv"
    assert m["split"]["used"].startswith("calibration") and m["camera_profile"]["name"] == "fast"
    r = m["replay"]
    assert r["episodes"] >= 1 and r["steps_replayed"] >= 1 and r["failures_replayed"] >= 1
    assert r["labels_differ"] <= r["steps_replayed"] and 0 < b.threshold


def _svm_file(tmp_path, info):
    from splam_filter.core.scorers import SvmModel

    return SvmModel(np.zeros((1, 3)), np.ones(1), 0.0, 0.5, np.zeros(3), np.ones(3), info=info).save(tmp_path / "s.npz")


def test_baseline_load_errors_name_the_file_and_the_fix(tmp_path):
    import json

    from splam_filter.core.errors import BaselineArtifactError
    from splam_filter.core.shipped import (default_svm, load_n3d_baseline, load_nbv_baseline, load_svm_baseline,
                                           shipped_baseline_path)

    with pytest.raises(BaselineArtifactError, match="no such SVM model file.*ship_baselines"):
        load_svm_baseline(tmp_path / "none.npz")
    (tmp_path / "junk.npz").write_bytes(b"not an npz")
    with pytest.raises(BaselineArtifactError, match="junk.npz"):
        load_svm_baseline(tmp_path / "junk.npz")
    with pytest.raises(BaselineArtifactError, match="kind None"):
        load_svm_baseline(_svm_file(tmp_path, "{}"))  # a plain SvmModel.save file: no metadata
    meta = dict(default_svm().metadata)
    del meta["camera_profile"]
    with pytest.raises(BaselineArtifactError, match="camera_profile"):
        load_svm_baseline(_svm_file(tmp_path, json.dumps(meta)))
    meta = dict(default_svm().metadata, threshold=float("nan"))
    with pytest.raises(BaselineArtifactError, match="finite"):
        load_svm_baseline(_svm_file(tmp_path, json.dumps(meta)))
    with pytest.raises(BaselineArtifactError, match="kind 'svm', expected 'nbv'"):
        p = tmp_path / "n.json"
        p.write_text(json.dumps(default_svm().metadata))
        load_nbv_baseline(p)
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(BaselineArtifactError, match="not a JSON"):
        load_nbv_baseline(tmp_path / "bad.json")
    good = json.loads(shipped_baseline_path("nbv").read_text())
    for broken, text in ((dict(good, version=2), "version"),
                         (dict(good, nbv_config=dict(good["nbv_config"], log_scale_sigma=-1.0)), "not a valid NbvConfig"),
                         (dict(good, nbv_config=dict(good["nbv_config"], extra=1)), "unknown NbvConfig fields")):
        (tmp_path / "b.json").write_text(json.dumps(broken))
        with pytest.raises(BaselineArtifactError, match=text):
            load_nbv_baseline(tmp_path / "b.json")
    with pytest.raises(ConfigError, match="own_fast"):
        shipped_baseline_path("svm", "nope")
    with pytest.raises(ConfigError, match="svm, nbv, n3d"):
        shipped_baseline_path("ppo")
    with pytest.raises(BaselineArtifactError, match="no such N3D threshold file"):
        load_n3d_baseline(tmp_path / "none.json")
    with pytest.raises(BaselineArtifactError, match="kind 'nbv', expected 'n3d'"):
        load_n3d_baseline(shipped_baseline_path("nbv"))
    bad = tmp_path / "n3d.json"
    bad.write_text(json.dumps(dict(json.loads(shipped_baseline_path("n3d").read_text()), version=7)))
    with pytest.raises(BaselineArtifactError, match="version 7"):
        load_n3d_baseline(bad)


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
