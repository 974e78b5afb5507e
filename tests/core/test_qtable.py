import math

import numpy as np
import pytest

from splam_filter.core.errors import ConfigError, QTableError
from splam_filter.core.qtable import (
    SHAPE,
    PaperReward,
    QTable,
    dtheta_bin,
    n3d_bin,
    q_update,
)
from splam_filter.core.types import Direction


def test_bins_follow_the_paper():
    assert n3d_bin(0) == 0 and n3d_bin(29.9) == 0 and n3d_bin(30) == 1
    assert n3d_bin(599) == 19 and n3d_bin(600) == 19 and n3d_bin(10_000) == 19
    assert dtheta_bin(0.0) == 0 and dtheta_bin(math.radians(1.49)) == 0
    assert dtheta_bin(math.radians(1.5)) == 1  # exact edge goes up
    assert dtheta_bin(math.radians(29.9)) == 19 and dtheta_bin(math.radians(90)) == 19
    assert dtheta_bin(-math.radians(3.1)) == 2  # |dtheta|
    np.testing.assert_array_equal(n3d_bin(np.array([0, 45, 700])), [0, 1, 19])
    with pytest.raises(QTableError):
        n3d_bin(-1)


def test_shape_and_finite_are_validated_with_the_expected_shape_named():
    with pytest.raises(QTableError, match=r"\(20, 2, 20\)"):
        QTable(np.zeros((20, 20)))
    v = np.zeros(SHAPE)
    v[3, 1, 4] = np.nan
    with pytest.raises(QTableError, match=r"\(3, 1, 4\)"):
        QTable(v)
    with pytest.raises(QTableError):
        QTable("not numbers")


def test_value_and_vectorised_values_index_the_right_cell():
    rng = np.random.default_rng(0)
    t = QTable(rng.normal(size=SHAPE))
    assert t.value(95, Direction.BACKWARD, math.radians(7.6)) == t.array[3, 1, 5]
    n = rng.uniform(0, 800, 50)
    d = rng.choice([1, -1], 50)
    th = rng.uniform(-0.6, 0.6, 50)
    got = t.values(n, d, th)
    want = [t.value(a, b, c) for a, b, c in zip(n, d, th)]
    np.testing.assert_array_equal(got, want)
    assert not t.array.flags.writeable


def test_save_load_round_trip(tmp_path):
    t = QTable(np.random.default_rng(1).normal(size=SHAPE), provenance="learned: unit test")
    p = t.save(tmp_path / "q.npz")
    u = QTable.load(p)
    assert u == t and u.provenance == "learned: unit test"


def test_load_rejects_wrong_keys_shape_and_garbage(tmp_path):
    np.savez(tmp_path / "a.npz", values=np.zeros(SHAPE))
    with pytest.raises(QTableError, match="missing keys"):
        QTable.load(tmp_path / "a.npz")
    t = QTable.constant(0.0)
    p = t.save(tmp_path / "b.npz")
    with np.load(p) as z:
        d = dict(z)
    d["values"] = np.zeros((10, 2, 20))
    d["bins"] = np.array([10, 2, 20])
    np.savez(tmp_path / "c.npz", **d)
    with pytest.raises(QTableError, match="bins"):
        QTable.load(tmp_path / "c.npz")
    (tmp_path / "d.npz").write_bytes(b"garbage")
    with pytest.raises(QTableError):
        QTable.load(tmp_path / "d.npz")
    with pytest.raises(QTableError, match="no such"):
        QTable.load(tmp_path / "missing.npz")


def test_paper_reward_eq2():
    r = PaperReward()
    assert r.reward(600, 0, False) == pytest.approx(0.0167 * 600 - 10)
    assert r.reward(0, 30, False) == pytest.approx(-13.0)
    assert r.reward(300, 10, True) == pytest.approx(0.0167 * 300 - 1 - 10 - 10)
    assert r.reward(1200, 0, False) == r.reward(600, 0, False)  # N3D capped at 600
    np.testing.assert_allclose(r.reward(np.array([0, 600]), np.array([0, 0]), np.array([0, 1])), [-10, 0.0167 * 600 - 10 - 10], atol=1e-9)
    with pytest.raises(ConfigError):
        PaperReward(w3d=float("nan"))


def test_reward_prior_is_the_immediate_reward_at_bin_centres_and_says_so():
    t = QTable.from_reward_prior()
    assert "not learned" in t.provenance
    assert t.array[0, 0, 0] == pytest.approx(PaperReward().reward(15, 0.75, False))
    assert t.array[19, 1, 19] == pytest.approx(PaperReward().reward(585, 29.25, False))
    assert np.all(t.array < 0) and t.array.min() > -13.1
    # monotone: more points better, more turning worse
    assert np.all(np.diff(t.array, axis=0) > 0) and np.all(np.diff(t.array, axis=2) < 0)


def test_q_update_matches_eq1_and_terminal_drops_bootstrap():
    t = QTable.constant(-1.0)
    v = t.array.copy()
    v[5] = -2.0
    v[5, 0, 3] = -0.5
    t = QTable(v)
    u = q_update(t, s=2, a=(1, 7), r=-3.0, s_next=5, alpha=0.5, gamma=0.9, terminal=False)
    assert u.array[2, 1, 7] == pytest.approx(-1.0 + 0.5 * (-3.0 + 0.9 * -0.5 - -1.0))
    assert np.count_nonzero(u.array != t.array) == 1 and t.array[2, 1, 7] == -1.0  # pure
    w = q_update(t, s=2, a=(1, 7), r=-3.0, s_next=5, alpha=0.5, gamma=0.9, terminal=True)
    assert w.array[2, 1, 7] == pytest.approx(-1.0 + 0.5 * (-3.0 - -1.0))
    x = q_update(t, s=2, a=(1, 7), r=-3.0, s_next=5, alpha=0.5, gamma=0.9, terminal=False, next_value=-4.0)
    assert x.array[2, 1, 7] == pytest.approx(-1.0 + 0.5 * (-3.0 + 0.9 * -4.0 - -1.0))  # the caller's bootstrap
    with pytest.raises(QTableError, match="next_value"):
        q_update(t, s=2, a=(1, 7), r=-3.0, s_next=5, alpha=0.5, gamma=0.9, terminal=False, next_value=float("nan"))
    with pytest.raises(QTableError):
        q_update(t, s=20, a=(0, 0), r=0.0, s_next=0, alpha=0.5, gamma=0.9, terminal=False)
    with pytest.raises(ConfigError):
        q_update(t, s=0, a=(0, 0), r=0.0, s_next=0, alpha=0.0, gamma=0.9, terminal=False)


def test_q_learning_converges_on_a_tiny_chain():
    # s=3 loops to itself with reward -1; the other actions of s=3 stay at 0, so max_a' Q(3, a') = 0
    # and the fixed point is Q(3, (0, 0)) = -1 (not -1 / (1 - gamma)).
    t = QTable.constant(0.0)
    for _ in range(200):
        t = q_update(t, 3, (0, 0), -1.0, 3, 0.5, 0.5, False)
    assert t.array[3, 0, 0] == pytest.approx(-1.0, abs=1e-9)
