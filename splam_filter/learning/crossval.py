"""Episode-grouped cross-validation of scorers, with bootstrap confidence intervals.

A single train / calibration / test split of a few thousand logged steps leaves
only a handful of failures in the test part (8 of 42 in the first 1,057 steps),
so an AUC difference of 0.03 between two scorers says nothing.  Here every
episode is held out exactly once:

* the episodes are split into ``k`` folds (seeded; BY EPISODE, never by row, so
  the steps of one walk never sit on both sides);
* for each fold, every scorer is FITTED on the other ``k - 1`` folds (a factory
  ``fit(train_records) -> scorer``: the Q table learned offline, the SVM
  trained, N3D and naive fit nothing) and scores the held-out fold;
* the out-of-fold scores of all folds are pooled: one score per logged step,
  each from a scorer that never saw its episode.

Reported per scorer: the pooled ROC AUC, the mean of the per-fold AUCs, and a
95 % bootstrap interval of the pooled AUC resampling EPISODES (with
replacement, ``n_boot`` times, seeded); and per pair of scorers the bootstrap
interval of the AUC difference on the same resamples (paired: an interval that
excludes 0 is a difference the data carry).  Pooling scores from tables learned
on different folds assumes their scales agree, which holds for tables learned
from the same reward by the same schedule; the per-fold mean is there to
check it.

Imports numpy only (the factories bring their own dependencies).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from splam_filter.core.errors import InvalidInputError
from splam_filter.learning.calibration import roc_auc
from splam_filter.learning.offline import StepRecord, episodes, step_batch

ScorerFactory = Callable[[Sequence[StepRecord]], Any]


@dataclass(frozen=True)
class CrossValidation:
    """``scores[name]``: out-of-fold scores aligned with ``failed`` and ``episode`` (one per usable step)."""

    k: int
    seed: int
    n_boot: int
    failed: np.ndarray
    episode: np.ndarray
    fold: np.ndarray
    scores: Mapping[str, np.ndarray]
    errors: Mapping[str, str]

    def auc(self, name: str) -> float:
        return roc_auc(self.scores[name], self.failed)

    def fold_aucs(self, name: str) -> list[float]:
        out = []
        for f in range(self.k):
            m = self.fold == f
            if self.failed[m].any() and (~self.failed[m]).any():
                out.append(roc_auc(self.scores[name][m], self.failed[m]))
        return out

    def _boot_index(self) -> list[np.ndarray]:
        rng = np.random.default_rng(self.seed + 7919)
        ids = np.unique(self.episode)
        rows = {e: np.flatnonzero(self.episode == e) for e in ids}
        out = []
        for _ in range(self.n_boot):
            pick = rng.choice(ids, size=ids.size, replace=True)
            out.append(np.concatenate([rows[e] for e in pick]))
        return out

    def summary(self) -> dict[str, Any]:
        """JSON-able: per scorer the pooled AUC, its 95 % episode-bootstrap interval, the per-fold mean; per
        pair the paired bootstrap interval of the difference."""
        names = list(self.scores)
        boots = self._boot_index()
        dist: dict[str, np.ndarray] = {}
        for n in names:
            vals = []
            for idx in boots:
                y = self.failed[idx]
                vals.append(roc_auc(self.scores[n][idx], y) if y.any() and (~y).any() else math.nan)
            dist[n] = np.array(vals)
        per: dict[str, Any] = {}
        for n in names:
            d = dist[n][np.isfinite(dist[n])]
            fa = self.fold_aucs(n)
            per[n] = {"auc": _num(self.auc(n)), "auc_ci95": [_num(np.percentile(d, 2.5)), _num(np.percentile(d, 97.5))]
                      if d.size else None, "fold_auc_mean": _num(float(np.mean(fa))) if fa else None,
                      "fold_aucs": [round(a, 4) for a in fa]}
        pairs: dict[str, Any] = {}
        for i, a in enumerate(names):
            for b in names[i + 1:]:
                diff = dist[a] - dist[b]
                diff = diff[np.isfinite(diff)]
                if diff.size:
                    pairs[f"{a} - {b}"] = {"auc_diff": _num(self.auc(a) - self.auc(b)),
                                          "ci95": [_num(np.percentile(diff, 2.5)), _num(np.percentile(diff, 97.5))],
                                          "p_a_better": _num(float(np.mean(diff > 0)))}
        return {"k": self.k, "seed": self.seed, "n_boot": self.n_boot, "steps": int(self.failed.size),
                "failures": int(self.failed.sum()), "episodes": int(np.unique(self.episode).size),
                "scorers": per, "pairs": pairs, "errors": dict(self.errors)}


def _num(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else round(float(x), 4)


def episode_folds(records: Sequence[StepRecord], k: int, *, seed: int = 0) -> list[list[StepRecord]]:
    """``k`` folds of whole episodes (seeded permutation of the sorted episode keys)."""
    eps = episodes(records)
    if isinstance(k, bool) or not isinstance(k, int) or k < 2:
        raise InvalidInputError(f"k must be an integer >= 2, got {k!r}")
    if len(eps) < k:
        raise InvalidInputError(f"{len(eps)} episodes cannot make {k} folds; collect more episodes or lower k")
    keys = sorted(eps)
    order = np.random.default_rng(seed).permutation(len(keys))
    return [[r for i in order[f::k] for r in eps[keys[i]]] for f in range(k)]


def cross_validate(records: Sequence[StepRecord], factories: Mapping[str, ScorerFactory], *, k: int = 5,
                   seed: int = 0, n_boot: int = 1000) -> CrossValidation:
    """Out-of-fold scores of every scorer (module docstring).  Collisions are not scored (they are not labels).
    A factory that raises on a fold is recorded in ``errors`` and that scorer dropped."""
    folds = episode_folds(records, k, seed=seed)
    keys = sorted(episodes(records))
    ep_id = {key: i for i, key in enumerate(keys)}
    failed, episode, fold = [], [], []
    scores: dict[str, list[np.ndarray]] = {n: [] for n in factories}
    errors: dict[str, str] = {}
    for f, held in enumerate(folds):
        train = [r for g, part in enumerate(folds) if g != f for r in part]
        test = [r for r in held if not r.collision]
        if not test:
            continue
        batch = step_batch(test)
        for name, fit in factories.items():
            if name in errors:
                continue
            try:
                s = np.asarray(fit(train).score(batch, None), dtype=float)
            except Exception as e:  # noqa: BLE001 - recorded, not hidden
                errors[name] = f"fold {f}: {type(e).__name__}: {e}"
                continue
            if s.shape != (len(test),):
                raise InvalidInputError(f"scorer {name!r} returned {s.shape} scores for {len(test)} steps")
            scores[name].append(s)
        failed.append(np.array([r.failed for r in test], dtype=bool))
        episode.append(np.array([ep_id[r.episode_key] for r in test]))
        fold.append(np.full(len(test), f))
    kept = {n: np.concatenate(v) for n, v in scores.items() if n not in errors}
    return CrossValidation(k, seed, n_boot, np.concatenate(failed), np.concatenate(episode), np.concatenate(fold),
                           kept, errors)


__all__ = ["CrossValidation", "ScorerFactory", "cross_validate", "episode_folds"]
