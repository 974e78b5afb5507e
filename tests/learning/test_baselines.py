"""The SVM baseline's fit (scikit-learn) and its numpy scorer."""

import math

import numpy as np
import pytest

from splam_filter.core.errors import InvalidInputError
from splam_filter.core.scorers import SvmScorer, svm_features
from splam_filter.learning.baselines import fit_svm
from splam_filter.learning.calibration import roc_auc


def _data(n=300, seed=0):
    rng = np.random.default_rng(seed)
    d = rng.choice([1, -1], n)
    th = rng.uniform(0, math.radians(30), n)
    n3d = rng.uniform(0, 600, n)
    p_fail = 1 / (1 + np.exp(-(-3.0 + 4.0 * (n3d < 100) + 0.1 * np.degrees(th))))  # few points, big turns
    failed = rng.random(n) < p_fail
    return d, th, n3d, failed


def test_fit_svm_cross_validates_and_the_numpy_scorer_equals_sklearn():
    from sklearn.svm import SVC

    d, th, n3d, failed = _data()
    fit = fit_svm(d, th, n3d, failed, seed=1, n_splits=5, C_grid=(1.0, 10.0), gamma_grid=(0.3, 1.0))
    assert fit.C in (1.0, 10.0) and fit.gamma in (0.3, 1.0) and fit.n_train == 300 and fit.n_failed == failed.sum()
    assert 0.6 < fit.cv_auc <= 1.0
    m = fit.scorer.model
    # refit the same SVC by hand: the numpy decision function must equal scikit-learn's
    X = svm_features(d, th, n3d, 600.0)
    Z = (X - m.mean) / m.scale
    svc = SVC(kernel="rbf", C=fit.C, gamma=fit.gamma, class_weight="balanced").fit(Z, failed.astype(int))
    Xt = svm_features(*_data(100, seed=5)[:3], 600.0)
    np.testing.assert_allclose(m.decision(Xt), svc.decision_function((Xt - m.mean) / m.scale), atol=1e-8)
    # scored so that higher is safer: AUC on fresh data well above chance
    d2, th2, n2, f2 = _data(400, seed=9)
    from splam_filter.core.steps import StepBatch

    steps = StepBatch(d2, th2, n2.astype(np.int64))
    assert roc_auc(fit.scorer.score(steps, None), f2) > 0.7
    assert isinstance(fit.scorer, SvmScorer)


def test_fit_svm_by_episode_groups_and_rejects_too_few_failures():
    d, th, n3d, failed = _data()
    groups = np.repeat(np.arange(30), 10)
    fit = fit_svm(d, th, n3d, failed, groups=groups, n_splits=4, C_grid=(1.0,), gamma_grid=(1.0,))
    assert "grouped by episode" in fit.scorer.model.info
    with pytest.raises(InvalidInputError, match="at least 2 failing"):
        fit_svm(d, th, n3d, np.zeros(300, bool))
    with pytest.raises(InvalidInputError, match="one label per"):
        fit_svm(d, th, n3d, failed[:10])
