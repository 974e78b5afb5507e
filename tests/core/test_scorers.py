import math

import numpy as np
import pytest

from splam_filter.core.errors import ConfigError
from splam_filter.core.protocols import Step, StepScorer
from splam_filter.core.qtable import SHAPE, QTable
from splam_filter.core.scorers import N3DScorer, QTableScorer
from splam_filter.core.types import Direction, Trajectory

TR = Trajectory([0.0, 1.0], [[0, 0, 0], [1, 0, 0]], [1, 1])


def step(n3d, d, th):
    return Step(TR, Direction(d), th, n3d)


def test_qtable_scorer_returns_the_table_values():
    t = QTable(np.random.default_rng(0).normal(size=SHAPE))
    sc = QTableScorer(t)
    assert isinstance(sc, StepScorer)
    steps = [step(100, 1, 0.1), step(700, -1, math.radians(29)), step(0, 1, 0.0)]
    np.testing.assert_array_equal(sc.score(steps, None), [t.value(100, 1, 0.1), t.array[19, 1, 19], t.array[0, 0, 0]])
    assert sc.score([], None).shape == (0,)


def test_beyond_30_deg_is_the_worst_score_or_clipped():
    t = QTable.from_reward_prior()
    s = [step(600, 1, math.radians(30.0)), step(600, 1, math.radians(31.0))]
    q = QTableScorer(t).score(s, None)
    assert q[0] == t.array[19, 0, 19] and q[1] == -math.inf
    q = QTableScorer(t, beyond_range_score=None).score(s, None)
    assert q[1] == t.array[19, 0, 19]
    with pytest.raises(ConfigError):
        QTableScorer(t, beyond_range_score=float("nan"))
    with pytest.raises(ConfigError):
        QTableScorer(np.zeros(SHAPE))  # type: ignore[arg-type]


def test_n3d_scorer():
    sc = N3DScorer()
    assert isinstance(sc, StepScorer)
    np.testing.assert_array_equal(sc.score([step(5, 1, 0.0), step(300, -1, 0.4)], None), [5.0, 300.0])


def test_fast_path_over_a_step_batch_equals_the_generic_path():
    from splam_filter.core.features import FeatureTable, StepBatch

    rng = np.random.default_rng(7)
    m = 500
    th = np.concatenate([rng.uniform(0, math.radians(35), m - 40), np.radians(np.arange(0, 30, 1.5)),
                         np.radians(np.arange(0, 30, 1.5)) + 1e-12])
    n3d = rng.integers(0, 900, m)
    n3d[:20] = np.arange(0, 600, 30)  # exact bin edges
    d = rng.choice(np.array([1, -1], dtype=np.int8), m)
    z = np.zeros(m)
    ft = FeatureTable(d, th, th, th, n3d, z, z, np.zeros((m, 3)))
    batch = StepBatch([TR] * m, ft)
    sc = QTableScorer(QTable(rng.normal(size=SHAPE)))
    fast = sc.score(batch, None)
    slow = sc.score(list(batch), None)  # plain Steps: the generic path
    np.testing.assert_array_equal(fast, slow)
    assert np.isneginf(fast).sum() == np.sum(th > math.radians(30) + 1e-9)
    np.testing.assert_array_equal(N3DScorer().score(batch, None), n3d.astype(float))


def test_single_step_fast_path_equals_the_generic_path():
    from splam_filter.core.features import FeatureTable, StepBatch

    rng = np.random.default_rng(8)
    th_all = np.concatenate([rng.uniform(0, math.radians(35), 200), np.radians(np.arange(0, 31, 1.5)),
                             [math.radians(30) + 1e-10, math.radians(30) + 1e-8]])
    for beyond in (-math.inf, None, -99.0):
        sc = QTableScorer(QTable(rng.normal(size=SHAPE)), beyond_range_score=beyond)
        for th in th_all:
            n3d, d = int(rng.choice([0, 29, 30, 599, 600, 5000])), int(rng.choice([1, -1]))
            ft = FeatureTable(np.array([d], np.int8), np.array([th]), np.array([th]), np.array([th]),
                              np.array([n3d]), np.zeros(1), np.zeros(1), np.zeros((1, 3)))
            fast = sc.score(StepBatch([TR], ft), None)
            slow = sc.score([step(n3d, d, float(th))], None)
            assert fast.shape == (1,) and fast.dtype == float and np.array_equal(fast, slow), (th, n3d, d, beyond)
