"""scripts/ship_baselines.py on a tiny synthetic transitions file: the SVM fitted on the train part with its
threshold from the calibration part, the NBV threshold from a replay log, both loadable with their metadata."""

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from splam_filter.core.shipped import BASELINE_FIELDS, load_nbv_baseline, load_svm_baseline
from splam_filter.learning.calibration import ThresholdRule, choose_threshold
from splam_filter.learning.offline import episodes, record_random_walks, split_episodes, step_batch, write_transitions
from splam_filter.testing.fake_env import FakeStepEnv

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "ship_baselines.py"


def _load():
    spec = importlib.util.spec_from_file_location("ship_baselines", SCRIPT)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def transitions(tmp_path_factory):
    # the fake fails every step with |dtheta| bin >= 12, whatever N3D
    recs = list(record_random_walks(FakeStepEnv(fail_from_bin=12, max_steps=6), 40, seed=1, map="fake",
                                    backend="own", camera_profile="fast"))
    return write_transitions(recs, tmp_path_factory.mktemp("t") / "fake.transitions.jsonl"), recs


def test_svm_is_fitted_on_train_and_thresholded_on_calibration(tmp_path, transitions):
    path, recs = transitions
    out = tmp_path / "svm.npz"
    assert _load().main([str(path), "--only", "svm", "--svm", str(out), "--cv-splits", "2"]) == 0
    b = load_svm_baseline(out)
    m = b.metadata
    assert set(BASELINE_FIELDS) <= set(m) and m["kind"] == "svm" and m["slam_backend"] == "own"
    assert m["camera_profile"]["name"] == "fast" and m["camera_profile"]["width_px"] == 320
    parts = split_episodes(recs, (0.6, 0.2, 0.2), seed=0)
    assert m["split"]["train"]["steps"] == len(parts[0]) and m["fit"]["n_train"] == len([r for r in parts[0] if not r.collision])
    assert m["data"]["steps"] == len(recs) and len(m["data"]["sha256"]) == 64
    cal = [r for r in parts[1] if not r.collision]
    want = choose_threshold(b.scorer.score(step_batch(cal), None), [r.failed for r in cal], ThresholdRule()).threshold
    assert b.threshold == pytest.approx(want)
    assert m["fit"]["C"] > 0 and m["fit"]["gamma"] > 0 and m["fit"]["cv"].startswith("Monte Carlo")
    s = b.scorer.score(step_batch(cal), None)  # the label is |dtheta| only: the SVM separates it
    y = np.array([r.failed for r in cal])
    assert s[y].max() < s[~y].min()


def test_nbv_threshold_is_chosen_on_the_replay_log(tmp_path, transitions):
    path, recs = transitions
    mod = _load()
    parts = split_episodes(recs, (0.6, 0.2, 0.2), seed=0)
    cal = episodes(parts[1])
    log = tmp_path / "replay.jsonl"
    from splam_filter.core.scorers import NbvConfig

    rows = [{"kind": "header", "seed": -1, "episode": -1, "nbv_config": mod._nbv_config_dict(NbvConfig())}]
    scores, labels = [], []
    for (mp, be, seed, ep), steps in cal.items():  # a replay that agrees with the log; score = 100 - 5 * |dtheta| bin
        for r in steps:
            sc = 100.0 - 5.0 * round(np.degrees(r.heading_change_rad) / 1.5)
            rows.append({"kind": "step", "map": mp, "backend": be, "seed": seed, "episode": ep, "step": r.step,
                         "action": r.action, "score": sc, "failed": r.failed, "collision": r.collision, "n3d": r.n3d,
                         "logged_failed": r.failed, "logged_n3d": r.n3d})
            if not r.collision:
                scores.append(sc)
                labels.append(r.failed)
        rows.append({"kind": "episode", "seed": seed, "episode": ep, "steps_replayed": len(steps),
                     "steps_logged": len(steps), "labels_differ": 0, "n3d_differ": 0, "max_n3d_abs_diff": 0.0,
                     "failures_replayed": sum(r.failed for r in steps), "failures_logged": sum(r.failed for r in steps)})
    log.write_text("".join(json.dumps(r) + "\n" for r in rows))
    out = tmp_path / "nbv.json"
    assert mod.main([str(path), "--only", "nbv", "--nbv", str(out), "--replay-log", str(log)]) == 0  # nothing to replay
    b = load_nbv_baseline(out)
    assert b.threshold == pytest.approx(choose_threshold(scores, labels, ThresholdRule()).threshold)
    m = b.metadata
    assert m["replay"]["complete"] and m["replay"]["episodes"] == len(cal) and m["replay"]["labels_differ"] == 0
    assert m["split"]["used"] == "calibration (replayed)" and b.scorer.config == NbvConfig()
