"""Episode-grouped cross-validation of scorers (learning/crossval.py)."""

import numpy as np
import pytest

from splam_filter.core.errors import InvalidInputError
from splam_filter.core.scorers import N3DScorer, NaiveScorer
from splam_filter.learning.crossval import cross_validate, episode_folds
from splam_filter.learning.offline import StepRecord


def _records(n_eps=20, steps=10, seed=0):
    """Hand-made walks: a step fails exactly when its N3D is below 50 (so N3D ranks perfectly)."""
    rng = np.random.default_rng(seed)
    out = []
    for e in range(n_eps):
        for s in range(1, steps + 1):
            n3d = float(rng.integers(0, 400))
            out.append(StepRecord(episode=e, seed=0, step=s, direction=1, heading_change_rad=0.1, n3d=n3d,
                                  failed=n3d < 50, actions_n3d=np.zeros(82), map="m", backend="b"))
    return out


def test_folds_hold_every_episode_out_exactly_once():
    recs = _records()
    folds = episode_folds(recs, 4, seed=3)
    keys = [{r.episode_key for r in f} for f in folds]
    assert sum(len(k) for k in keys) == 20
    assert set().union(*keys) == {r.episode_key for r in recs}
    assert all(not (a & b) for i, a in enumerate(keys) for b in keys[i + 1:])
    with pytest.raises(InvalidInputError, match="folds"):
        episode_folds(recs, 50)


class _FitCounter:
    """A fake factory that records the training episodes it was given and returns N3DScorer."""

    def __init__(self):
        self.seen = []

    def __call__(self, train):
        self.seen.append({r.episode_key for r in train})
        return N3DScorer()


def test_scores_are_out_of_fold_and_aucs_are_what_the_labels_say():
    recs = _records()
    fit = _FitCounter()

    def broken(train):
        raise RuntimeError("boom")

    cv = cross_validate(recs, {"n3d": fit, "naive": lambda t: NaiveScorer(), "broken": broken}, k=5, seed=1,
                        n_boot=200)
    assert len(fit.seen) == 5
    for f, seen in enumerate(fit.seen):  # the scorer fitted for fold f never saw fold f's episodes
        held = {r.episode_key for r in episode_folds(recs, 5, seed=1)[f]}
        assert not (seen & held)
    s = cv.summary()
    assert s["scorers"]["n3d"]["auc"] == pytest.approx(1.0)
    assert s["scorers"]["naive"]["auc"] == pytest.approx(0.5)
    assert s["pairs"]["n3d - naive"]["ci95"][0] > 0.3
    assert "broken" in s["errors"] and "boom" in s["errors"]["broken"]
    assert s["steps"] == len(recs) and s["failures"] == sum(r.failed for r in recs)
