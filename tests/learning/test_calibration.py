"""Threshold selection, confusion matrix and ROC on hand-made labelled sets with known answers."""

import math

import numpy as np
import pytest

from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.learning.calibration import ThresholdRule, choose_threshold, confusion, roc_auc, roc_curve

# five steps, higher is safer; SLAM failed on the 4.0 and the 1.0 step
S = np.array([5.0, 4.0, 3.0, 2.0, 1.0])
F = np.array([False, True, False, False, True])


def test_confusion_counts_safe_as_positive():
    c = confusion(S, F, 2.5)  # accepts 5, 4, 3
    assert (c.tp, c.fp, c.tn, c.fn) == (2, 1, 1, 1)
    assert c.fp_rate == 0.5 and c.fn_rate == pytest.approx(1 / 3) and c.n_safe == 3 and c.n_unsafe == 2
    assert confusion(S, F, 5.0).tp == 1  # score >= threshold is safe
    d = c.to_dict()
    assert d["fp_unsafe_accepted"] == 1 and d["fn_safe_vetoed"] == 1


def test_auc_by_hand_and_with_ties():
    # safe > unsafe pairs: (5,4) (5,1) (3,1) (2,1) of 6
    assert roc_auc(S, F) == pytest.approx(4 / 6)
    assert roc_auc([1.0, 1.0], [False, True]) == 0.5  # a tie counts one half
    assert roc_auc([3.0, -math.inf], [False, True]) == 1.0
    assert math.isnan(roc_auc([1.0, 2.0], [False, False]))  # no unsafe step
    r = roc_curve(S, F)
    assert r.auc == pytest.approx(4 / 6)
    assert r.tpr[0] == 0 and r.fpr[0] == 0 and r.tpr[-1] == 1 and r.fpr[-1] == 1
    assert np.trapezoid(r.tpr, r.fpr) == pytest.approx(r.auc)
    assert np.all(np.diff(r.tpr) >= 0) and np.all(np.diff(r.fpr) >= 0)


@pytest.mark.parametrize("rule,threshold,counts", [
    # >= 60 % of safe steps accepted: feasible from ">= 3" (2 of 3); fewest FP there is 1; fewest FN with FP 1: ">= 2"
    (ThresholdRule(min_safe_acceptance=0.6), 1.5, (3, 1, 1, 0)),
    # >= 30 %: ">= 5" is feasible with no FP, and no lower threshold keeps FP at 0
    (ThresholdRule(min_safe_acceptance=0.3), 4.5, (1, 0, 2, 2)),
    (ThresholdRule(min_safe_acceptance=1.0), 1.5, (3, 1, 1, 0)),
    (ThresholdRule(min_safe_acceptance=None, max_unsafe_acceptance=0.5), 1.5, (3, 1, 1, 0)),
    (ThresholdRule(min_safe_acceptance=None, max_unsafe_acceptance=0.0), 4.5, (1, 0, 2, 2)),
    (ThresholdRule(min_safe_acceptance=None, max_unsafe_acceptance=1.0), 1.0, (3, 2, 0, 0)),
])
def test_threshold_rule_on_a_hand_made_set(rule, threshold, counts):
    ch = choose_threshold(S, F, rule)
    assert ch.threshold == pytest.approx(threshold) and ch.feasible
    c = ch.confusion
    assert (c.tp, c.fp, c.tn, c.fn) == counts
    assert ch.to_dict()["rule"] == rule.describe()


def test_threshold_with_ties_infinities_and_rare_failures():
    # 20 safe steps scored 0..19 and one at -inf (beyond range); failures scored 3.5 and -inf
    s = np.concatenate([np.arange(20.0), [-np.inf, 3.5, -np.inf]])
    f = np.zeros(23, bool)
    f[[21, 22]] = True
    # >= 70 % of 21 safe steps = 15: ">= 5" and ">= 4" are feasible with FP 0; the lowest of them is ">= 4"
    ch = choose_threshold(s, f, ThresholdRule(min_safe_acceptance=0.7))
    assert ch.threshold == pytest.approx(3.75) and ch.confusion.fp == 0 and ch.confusion.fn == 4 + 1
    # >= 80 % = 17: the failure at 3.5 must be accepted (FP 1); keeping FP at 1 the threshold can fall to ">= 0"
    ch = choose_threshold(s, f)
    assert ch.threshold == 0.0 and ch.confusion.fp == 1 and ch.confusion.fn == 1 and ch.confusion.tn == 1
    # a failure tied with a safe step is accepted with it (score >= threshold)
    tie = choose_threshold([3.0, 3.0, 2.0], [False, True, False], ThresholdRule(min_safe_acceptance=0.5))
    assert tie.threshold == 2.0 and tie.confusion.fp == 1 and tie.confusion.fn == 0  # FP 1 is forced: accept all
    # unreachable constraint: the closest (most accepting) threshold, flagged
    inf_safe = choose_threshold([1.0, -np.inf], [True, False], ThresholdRule(min_safe_acceptance=1.0))
    assert not inf_safe.feasible
    assert choose_threshold(np.full(4, np.inf), [False, True, False, False]).confusion.fp == 1  # naive: accepts all


def test_bad_inputs_are_typed_errors():
    with pytest.raises(InvalidInputError, match="NaN"):
        choose_threshold([1.0, float("nan")], [True, False])
    with pytest.raises(InvalidInputError):
        confusion([1.0, 2.0], [True], 0.0)
    with pytest.raises(InvalidInputError):
        roc_auc([1.0, 2.0], [0.5, 1])
    with pytest.raises(ConfigError):
        ThresholdRule(min_safe_acceptance=0.8, max_unsafe_acceptance=0.1)
    with pytest.raises(ConfigError):
        ThresholdRule(min_safe_acceptance=1.5)
