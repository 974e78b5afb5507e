"""Fitting the paper's SVM baseline with scikit-learn (the scorer itself, :class:`~splam_filter.core.scorers.SvmScorer`,
needs numpy only).

"A SVM with a radial basis function (rbf) kernel, implemented using
scikit-learn, is trained to classify trajectories as failing or not. The
distance of samples from the decision boundary are used to give a score to
the trajectories. The same parameters which were used by RL, are used as
inputs for the SVM" (Prasad et al. 2018; they chose the SVM by Monte Carlo
cross-validation).  Here:

* features: eta (+1 / -1), |dtheta| in degrees, N3D capped at the table's
  range (:func:`~splam_filter.core.scorers.svm_features`), standardised;
* ``SVC(kernel="rbf", class_weight="balanced")`` (failures are rare: without
  balancing the SVM learns "never fails"; /work/shared/NOTES-deps.md), label
  1 = SLAM failed;
* C and gamma chosen by Monte Carlo cross-validation (``n_splits`` random
  stratified splits holding out ``test_size``; grouped by episode when
  ``groups`` is given, so that steps of one episode never sit on both sides),
  scored by ROC AUC of ``decision_function``;
* the refit on all data is exported as support vectors, dual coefficients,
  intercept, gamma and the scaler (:class:`~splam_filter.core.scorers.SvmModel`;
  ``.npz``, no pickle), scored as ``-decision_function``: higher is safer.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from splam_filter.core.errors import ConfigError, DependencyNotInstalled, InvalidInputError
from splam_filter.core.qtable import N3D_MAX
from splam_filter.core.scorers import SvmModel, SvmScorer, svm_features

C_GRID = (0.1, 1.0, 10.0, 100.0)
GAMMA_GRID = (0.03, 0.1, 0.3, 1.0, 3.0)  # on standardised features


@dataclass(frozen=True, eq=False)
class SvmFit:
    scorer: SvmScorer
    C: float
    gamma: float
    cv_auc: float  # mean ROC AUC over the Monte Carlo splits at the chosen C, gamma
    cv_auc_std: float
    n_train: int
    n_failed: int


def fit_svm(direction, heading_change_rad, n3d, failed, *, seed: int = 0, groups: Sequence | None = None,
            C_grid: Sequence[float] = C_GRID, gamma_grid: Sequence[float] = GAMMA_GRID, n_splits: int = 20,
            test_size: float = 0.25, n3d_cap: float = N3D_MAX) -> SvmFit:
    """Fit the SVM baseline on labelled transitions (``failed`` True = SLAM failed); see the module docstring."""
    try:
        from sklearn.model_selection import GridSearchCV, GroupShuffleSplit, StratifiedShuffleSplit
        from sklearn.preprocessing import StandardScaler
        from sklearn.svm import SVC
    except ImportError as e:  # pragma: no cover - scikit-learn is in the `learning` extra
        raise DependencyNotInstalled("scikit-learn", "learning", "fitting the SVM baseline") from e
    X = svm_features(direction, heading_change_rad, n3d, n3d_cap)
    y = np.asarray(failed).reshape(-1).astype(bool).astype(int)
    if y.shape[0] != X.shape[0]:
        raise InvalidInputError(f"one label per transition needed: {X.shape[0]} transitions, {y.shape[0]} labels")
    n_fail = int(y.sum())
    if n_fail < 2 or X.shape[0] - n_fail < 2:
        raise InvalidInputError(f"the SVM needs at least 2 failing and 2 safe transitions, got {n_fail} and "
                                f"{X.shape[0] - n_fail}: collect more labelled random-walk steps")
    if not (0.0 < test_size < 1.0) or n_splits < 2:
        raise ConfigError("fit_svm: 0 < test_size < 1 and n_splits >= 2 needed")
    scaler = StandardScaler().fit(X)
    scale = np.where(scaler.scale_ > 0, scaler.scale_, 1.0)
    Z = (X - scaler.mean_) / scale
    if groups is not None:
        g = np.asarray(groups).reshape(-1)
        if g.shape[0] != X.shape[0]:
            raise InvalidInputError("groups must have one entry per transition")
        cv = list(GroupShuffleSplit(n_splits=n_splits, test_size=test_size, random_state=seed).split(Z, y, g))
        cv = [(a, b) for a, b in cv if 0 < y[b].sum() < b.size and 0 < y[a].sum() < a.size]  # both classes each side
        if len(cv) < 2:
            raise InvalidInputError("too few episodes with failures to cross-validate by episode; pass groups=None")
    else:
        cv = StratifiedShuffleSplit(n_splits=n_splits, test_size=test_size, random_state=seed)
    grid = GridSearchCV(SVC(kernel="rbf", class_weight="balanced"),
                        {"C": list(map(float, C_grid)), "gamma": list(map(float, gamma_grid))},
                        scoring="roc_auc", cv=cv, n_jobs=1, refit=True)
    grid.fit(Z, y)
    svc = grid.best_estimator_
    i = grid.best_index_
    auc, sd = float(grid.cv_results_["mean_test_score"][i]), float(grid.cv_results_["std_test_score"][i])
    C, gamma = float(grid.best_params_["C"]), float(grid.best_params_["gamma"])
    info = {"C": C, "gamma": gamma, "cv": "Monte Carlo (%s, %d splits, %.0f%% held out)" % (
        "grouped by episode" if groups is not None else "stratified", len(cv) if isinstance(cv, list) else n_splits,
        100 * test_size), "cv_auc": auc, "cv_auc_std": sd, "n_train": int(X.shape[0]), "n_failed": n_fail,
        "class_weight": "balanced", "features": ["eta", "|dtheta| deg", f"N3D capped at {n3d_cap:g}"]}
    if list(svc.classes_) != [0, 1]:  # pragma: no cover - both classes are present by the check above
        raise InvalidInputError(f"unexpected SVC classes {svc.classes_}")
    model = SvmModel(svc.support_vectors_, svc.dual_coef_[0], float(svc.intercept_[0]), float(svc.gamma),
                     scaler.mean_, scale, float(n3d_cap), json.dumps(info))
    if not math.isfinite(auc):
        auc = math.nan
    return SvmFit(SvmScorer(model), C, gamma, auc, sd, int(X.shape[0]), n_fail)


__all__ = ["C_GRID", "GAMMA_GRID", "SvmFit", "fit_svm"]
