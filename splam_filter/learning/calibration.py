"""Threshold calibration and prediction quality of a step scorer on labelled transitions.

Conventions (the paper's): a step is judged SAFE iff ``score >= threshold``
(higher is safer, as every :class:`~splam_filter.core.protocols.StepScorer`),
and the positive class is "safe", so

* false positive (FP) = an UNSAFE step (SLAM failed) judged safe -- the error
  that breaks SLAM;
* false negative (FN) = a safe step judged unsafe -- a needless veto.

ROC: true-positive rate = share of safe steps accepted, false-positive rate =
share of unsafe steps accepted, over all thresholds; the AUC is the
probability that a random safe step scores above a random unsafe one (ties
count one half) -- the same number whichever class is called positive.

The threshold rule (:class:`ThresholdRule`).  The paper chooses the
threshold by "the primary objective of minimizing false positives ... and a
secondary objective of minimizing false negatives".  Taken literally that
rejects everything (no FP at all); in practice the filter must still let the
robot move.  So, by default:

1. feasible thresholds accept at least ``min_safe_acceptance`` of the safe
   steps (default 0.8, ours: at most one safe step in five vetoed -- each veto
   costs a recovery manoeuvre);
2. among them, minimise the number of FP (unsafe steps accepted);
3. among those, minimise the number of FN (the lowest such threshold).

Because FP falls and FN rises with the threshold, this is the lowest
threshold whose FP count equals the FP count at the highest feasible
threshold.  Alternative (``max_unsafe_acceptance`` set,
``min_safe_acceptance=None``): the lowest threshold (fewest FN) whose FP rate
is at most that tolerance -- the Neyman-Pearson form, for when failures are
rare and "as few as possible" should be "at most 5 %".

The threshold returned lies midway between the lowest accepted and the highest
vetoed score (the same confusion on these transitions, the widest margin on
new ones); ``-inf`` scores (vetoed by construction) are always vetoed, ``+inf``
ones always accepted.

Imports numpy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from splam_filter.core.errors import ConfigError, InvalidInputError


def _inputs(scores, failed) -> tuple[np.ndarray, np.ndarray]:
    s = np.asarray(scores, dtype=float).reshape(-1)
    y = np.asarray(failed).reshape(-1)
    if s.shape != y.shape:
        raise InvalidInputError(f"scores and labels need one entry each per transition, got {s.shape} and {y.shape}")
    if np.isnan(s).any():
        raise InvalidInputError(f"scores contain NaN at {np.flatnonzero(np.isnan(s))[:5].tolist()}; a scorer must not return NaN")
    if y.dtype != bool:
        if not np.all((y == 0) | (y == 1)):
            raise InvalidInputError("labels must be booleans (True = SLAM failed)")
        y = y.astype(bool)
    return s, y


@dataclass(frozen=True)
class Confusion:
    """The confusion matrix at ``threshold`` (safe iff score >= threshold; positive = safe).

    ``tp``: safe accepted, ``fp``: unsafe accepted, ``tn``: unsafe vetoed, ``fn``: safe vetoed."""

    threshold: float
    tp: int
    fp: int
    tn: int
    fn: int

    @property
    def n_safe(self) -> int:
        return self.tp + self.fn

    @property
    def n_unsafe(self) -> int:
        return self.fp + self.tn

    @property
    def fp_rate(self) -> float:
        """Share of unsafe steps accepted (nan without unsafe steps)."""
        return self.fp / self.n_unsafe if self.n_unsafe else math.nan

    @property
    def fn_rate(self) -> float:
        """Share of safe steps vetoed (nan without safe steps)."""
        return self.fn / self.n_safe if self.n_safe else math.nan

    @property
    def safe_acceptance(self) -> float:
        return self.tp / self.n_safe if self.n_safe else math.nan

    def to_dict(self) -> dict[str, Any]:
        def num(x: float) -> float | None:
            return None if math.isnan(x) else float(x)

        return {"threshold": self.threshold if math.isfinite(self.threshold) else str(self.threshold),
                "tp_safe_accepted": self.tp, "fp_unsafe_accepted": self.fp, "tn_unsafe_vetoed": self.tn,
                "fn_safe_vetoed": self.fn, "fp_rate": num(self.fp_rate), "fn_rate": num(self.fn_rate),
                "n_safe": self.n_safe, "n_unsafe": self.n_unsafe}


def confusion(scores, failed, threshold: float) -> Confusion:
    """The :class:`Confusion` of ``scores`` against labels ``failed`` (True = SLAM failed) at ``threshold``."""
    s, y = _inputs(scores, failed)
    if math.isnan(threshold):
        raise InvalidInputError("threshold must not be NaN")
    acc = s >= threshold
    return Confusion(float(threshold), int((acc & ~y).sum()), int((acc & y).sum()), int((~acc & y).sum()),
                     int((~acc & ~y).sum()))


def roc_auc(scores, failed) -> float:
    """P(score of a safe step > score of an unsafe one) + 1/2 P(tie): the ROC AUC (nan if a class is empty)."""
    s, y = _inputs(scores, failed)
    n_pos, n_neg = int((~y).sum()), int(y.sum())
    if n_pos == 0 or n_neg == 0:
        return math.nan
    # mid-ranks (ties share their mean rank); infinities rank like any value
    order = np.argsort(s, kind="mergesort")
    ss = s[order]
    ranks = np.empty(s.size)
    edges = np.flatnonzero(np.concatenate(([True], ss[1:] != ss[:-1], [True])))
    for a, b in zip(edges[:-1], edges[1:]):
        ranks[order[a:b]] = 0.5 * (a + b - 1) + 1.0
    r_pos = ranks[~y].sum()
    return float((r_pos - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg))


@dataclass(frozen=True, eq=False)
class RocCurve:
    """``tpr`` (safe accepted) and ``fpr`` (unsafe accepted) per threshold, from (0, 0) to (1, 1);
    ``thresholds[i]``: accept iff score >= thresholds[i] (the first is +inf: nothing finite accepted)."""

    thresholds: np.ndarray
    tpr: np.ndarray
    fpr: np.ndarray
    auc: float

    def to_dict(self) -> dict[str, Any]:
        return {"thresholds": [float(t) if math.isfinite(t) else str(t) for t in self.thresholds],
                "tpr_safe_accepted": self.tpr.tolist(), "fpr_unsafe_accepted": self.fpr.tolist(),
                "auc": None if math.isnan(self.auc) else self.auc}


def _sweep(s: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Distinct finite scores descending ``u`` and, for 'accept iff score >= u[i]', TP and FP counts;
    index 0 of the counts is 'nothing finite accepted' (only +inf scores)."""
    u = np.unique(s[np.isfinite(s)])[::-1]
    safe_sorted = np.sort(s[~y])
    unsafe_sorted = np.sort(s[y])
    cut = np.concatenate(([np.inf], u))
    tp = safe_sorted.size - np.searchsorted(safe_sorted, cut, side="left")
    fp = unsafe_sorted.size - np.searchsorted(unsafe_sorted, cut, side="left")
    return u, tp, fp


def roc_curve(scores, failed) -> RocCurve:
    s, y = _inputs(scores, failed)
    u, tp, fp = _sweep(s, y)
    n_pos, n_neg = int((~y).sum()), int(y.sum())
    th = np.concatenate(([np.inf], u, [-np.inf]))
    tp = np.concatenate((tp, [n_pos]))
    fp = np.concatenate((fp, [n_neg]))
    tpr = tp / n_pos if n_pos else np.full(tp.shape, np.nan)
    fpr = fp / n_neg if n_neg else np.full(fp.shape, np.nan)
    return RocCurve(th, tpr, fpr, roc_auc(s, y))


@dataclass(frozen=True)
class ThresholdRule:
    """How :func:`choose_threshold` picks (module docstring).  Exactly one of:

    * ``min_safe_acceptance`` (default 0.8): accept at least this share of safe steps, then fewest FP,
      then fewest FN;
    * ``max_unsafe_acceptance`` (with ``min_safe_acceptance=None``): accept at most this share of unsafe
      steps, then fewest FN.
    """

    min_safe_acceptance: float | None = 0.8
    max_unsafe_acceptance: float | None = None

    def __post_init__(self) -> None:
        if (self.min_safe_acceptance is None) == (self.max_unsafe_acceptance is None):
            raise ConfigError("ThresholdRule needs exactly one of min_safe_acceptance or max_unsafe_acceptance")
        for name in ("min_safe_acceptance", "max_unsafe_acceptance"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= v <= 1.0):
                raise ConfigError(f"ThresholdRule.{name} must be in [0, 1], got {v!r}")

    def describe(self) -> str:
        if self.min_safe_acceptance is not None:
            return (f"accept >= {self.min_safe_acceptance:.0%} of safe steps, then fewest unsafe steps accepted (FP), "
                    "then fewest safe steps vetoed (FN)")
        return f"accept <= {self.max_unsafe_acceptance:.0%} of unsafe steps (FP rate), then fewest safe steps vetoed (FN)"


@dataclass(frozen=True)
class ThresholdChoice:
    threshold: float
    confusion: Confusion
    rule: ThresholdRule
    feasible: bool  # False: no threshold meets the rule's constraint; the closest one was taken

    def to_dict(self) -> dict[str, Any]:
        return {"threshold": self.threshold if math.isfinite(self.threshold) else str(self.threshold),
                "rule": self.rule.describe(), "feasible": self.feasible, "confusion": self.confusion.to_dict()}


def choose_threshold(scores, failed, rule: ThresholdRule | None = None) -> ThresholdChoice:
    """The calibrated threshold of ``scores`` (higher is safer) for labels ``failed`` under ``rule``."""
    rule = rule or ThresholdRule()
    if not isinstance(rule, ThresholdRule):
        raise ConfigError(f"rule must be a ThresholdRule, got {type(rule).__name__}")
    s, y = _inputs(scores, failed)
    if s.size == 0:
        raise InvalidInputError("choose_threshold needs at least one labelled transition")
    u, tp, fp = _sweep(s, y)
    n_pos, n_neg = int((~y).sum()), int(y.sum())
    if u.size == 0:  # no finite score (e.g. the naive scorer): nothing to choose
        th = 0.0
        return ThresholdChoice(th, confusion(s, y, th), rule, True)
    acc = tp / n_pos if n_pos else np.ones(tp.shape)
    fpr = fp / n_neg if n_neg else np.zeros(fp.shape)
    eps = 1e-12
    if rule.min_safe_acceptance is not None:
        ok = acc >= rule.min_safe_acceptance - eps
        feasible = bool(ok.any())
        if not feasible:
            ok = acc >= acc.max() - eps
        # candidate i (0 = nothing finite accepted); acceptance grows with i: the feasible ones are i >= i0
        i0 = int(np.flatnonzero(ok)[0])
        best_fp = fp[i0]
        i = int(np.flatnonzero(ok & (fp == best_fp))[-1])  # the lowest threshold with that FP: fewest FN
    else:
        ok = fpr <= rule.max_unsafe_acceptance + eps
        feasible = bool(ok.any())
        if not feasible:
            ok = fpr <= fpr.min() + eps
        i = int(np.flatnonzero(ok)[-1])  # fewest FN
    th = _threshold_value(u, i)
    return ThresholdChoice(th, confusion(s, y, th), rule, feasible)


def _threshold_value(u: np.ndarray, i: int) -> float:
    """Candidate ``i`` (0: nothing finite accepted; i >= 1: accept scores >= u[i - 1]) as a threshold midway
    to the next lower distinct score."""
    if i == 0:
        top = float(u[0])
        return top + max(1.0, abs(top)) * 1e-3  # just above every finite score
    lo = float(u[i - 1])
    if i < u.size:
        return 0.5 * (lo + float(u[i]))
    return lo  # the lowest finite score: accept every finite score


__all__ = ["Confusion", "RocCurve", "ThresholdChoice", "ThresholdRule", "choose_threshold", "confusion", "roc_auc",
           "roc_curve"]
