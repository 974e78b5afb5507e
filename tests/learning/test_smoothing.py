"""The monotone projection of a learned Q table (learning/smoothing.py)."""

import numpy as np
import pytest

from splam_filter.core.errors import ConfigError
from splam_filter.core.qtable import SHAPE, QTable
from splam_filter.learning.smoothing import is_monotone, isotonic_1d, monotone_projection


def test_isotonic_1d_hand_computed():
    # 3, 1 pool to their weighted mean (3*1 + 1*3)/4 = 1.5; the rest already increases
    y = np.array([0.0, 3.0, 1.0, 4.0])
    w = np.array([1.0, 1.0, 3.0, 1.0])
    np.testing.assert_allclose(isotonic_1d(y, w), [0.0, 1.5, 1.5, 4.0])
    np.testing.assert_allclose(isotonic_1d(y[::-1], w[::-1], increasing=False), [4.0, 1.5, 1.5, 0.0])


def test_isotonic_1d_refuses_bad_weights():
    with pytest.raises(ConfigError):
        isotonic_1d(np.zeros(3), np.array([1.0, 0.0, 1.0]))


def test_projection_keeps_a_monotone_table_and_fixes_a_violation():
    n = np.arange(SHAPE[0])[:, None, None]
    t = np.arange(SHAPE[2])[None, None, :]
    base = (1.0 * n - 0.5 * t) * np.ones(SHAPE)
    visits = np.full(SHAPE, 5)
    q = QTable(base, visits=visits, provenance="test")
    np.testing.assert_allclose(monotone_projection(q).array, base, atol=1e-7)
    bad = base.copy()
    bad[3, 0, 4] = 40.0  # a lucky cell: far above its neighbours at higher N3D
    out = monotone_projection(QTable(bad, visits=visits, provenance="test"))
    assert is_monotone(out.array)
    assert not is_monotone(bad)
    assert out.array[3, 0, 4] < 40.0
    np.testing.assert_allclose(out.array[:, 1, :], base[:, 1, :], atol=1e-7)  # the other direction is untouched


def test_unvisited_cells_are_filled_by_their_visited_neighbours():
    vals = np.zeros(SHAPE)  # the optimistic all-zero start
    visits = np.zeros(SHAPE, dtype=int)
    vals[10, 0, :] = -10.0
    visits[10, 0, :] = 4
    vals[12, 0, :] = -5.0
    visits[12, 0, :] = 4
    out = monotone_projection(QTable(vals, visits=visits, provenance="test")).array
    # cells below the visited row at -10 pool with it (their tiny weight moves it by < 0.03);
    # cell 11 lies between -10 and -5; cells above the -5 row keep their 0 (no constraint against it)
    assert np.all(out[:11, 0, :] <= -9.97)
    assert np.all((out[11, 0, :] >= -10.0) & (out[11, 0, :] <= -4.99))
    np.testing.assert_allclose(out[12, 0, :], -5.0, atol=0.01)
    np.testing.assert_allclose(out[13:, 0, :], 0.0)


def test_projection_needs_visits():
    with pytest.raises(ConfigError, match="visit counts"):
        monotone_projection(QTable(np.zeros(SHAPE), provenance="test"))
