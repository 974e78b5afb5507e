import json
import math

import numpy as np
import pytest

from splam_filter.core.errors import ConfigError, QTableError
from splam_filter.core.qtable import (
    METADATA_FIELDS,
    OPTIONAL_METADATA_FIELDS,
    SHAPE,
    UnvisitedRule,
    fallback_values,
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


def test_threshold_provenance_is_optional_merges_per_backend_and_round_trips(tmp_path):
    assert "threshold_provenance" in OPTIONAL_METADATA_FIELDS and "threshold_provenance" not in METADATA_FIELDS
    t = QTable.constant(-5.0).with_metadata(thresholds={"own": -9.0})
    assert "threshold_provenance" not in t.metadata  # older tables lack it and still load
    assert QTable.load(t.save(tmp_path / "old.npz")).threshold("own") == -9.0
    u = t.with_metadata(thresholds={"orbslam3": -8.0}, threshold_provenance={"orbslam3": {"steps": 300, "failures": 12}})
    u = u.with_metadata(threshold_provenance={"own": {"steps": 222, "failures": 10}})  # merged, not replaced
    v = QTable.load(u.save(tmp_path / "new.npz"))
    assert v.metadata["threshold_provenance"] == {"orbslam3": {"steps": 300, "failures": 12},
                                                  "own": {"steps": 222, "failures": 10}}
    assert v.threshold("orbslam3") == -8.0 and v.threshold("own") == -9.0


def test_save_load_round_trip(tmp_path):
    t = QTable(np.random.default_rng(1).normal(size=SHAPE), provenance="learned: unit test")
    p = t.save(tmp_path / "q.npz")
    u = QTable.load(p)
    assert u == t and u.provenance == "learned: unit test"


def _resave(src, dst, **changes):
    with np.load(src) as z:
        d = dict(z)
    for k, v in changes.items():
        if v is None:
            d.pop(k, None)
        else:
            d[k] = v
    np.savez(dst, **d)
    return dst


def _meta(p):
    with np.load(p) as z:
        return json.loads(str(z["metadata_json"]))


def test_round_trip_keeps_values_visits_metadata_and_range(tmp_path):
    rng = np.random.default_rng(2)
    visits = rng.integers(0, 5, SHAPE)
    t = QTable(rng.normal(size=SHAPE), provenance="learned: test", visits=visits, n3d_max=300.0,
               metadata={"gamma": 0.5, "alpha": 0.1, "slam_backend": "own", "map": "training",
                         "camera_profile": {"name": "fast", "width_px": 320, "height_px": 240},
                         "thresholds": {"own": -10.5}})
    p = t.save(tmp_path / "sub" / "q")  # suffix added, folder made
    assert p.name == "q.npz"
    u = QTable.load(p)
    assert u == t and u.n3d_max == 300.0 and np.array_equal(u.visits, visits) and not u.visits.flags.writeable
    m = u.metadata
    assert set(METADATA_FIELDS) <= set(m) and m["gamma"] == 0.5 and m["bins"]["n3d_max"] == 300.0
    assert m["visits_shape"] == [20, 2, 20] and m["version"] == 2 and m["provenance"] == "learned: test"
    assert u.threshold("own") == -10.5
    with pytest.raises(QTableError, match="no calibrated threshold for backend 'orbslam3'"):
        u.threshold("orbslam3")
    v = u.with_metadata(thresholds={"orbslam3": -12.0})
    assert v.threshold("orbslam3") == -12.0 and v.threshold("own") == -10.5
    with pytest.raises(QTableError, match="unknown metadata"):
        u.with_metadata(colour="red")
    with np.load(p, allow_pickle=False) as z:  # arrays only: readable without pickle
        assert set(z.files) == {"values", "visits", "version", "metadata_json"}
    # the range changes the binning: 300 points / 20 bins = 15 per bin
    assert u.state_bin(29.0) == 1 and u.state_bin(300.0) == 19 and u.indices(16.0, 1, 0.0) == (1, 0, 0)
    assert u.value(16.0, 1, 0.0) == u.array[1, 0, 0]
    # a table without visit counts round-trips without them
    assert QTable.load(QTable.constant(-1.0).save(tmp_path / "c.npz")).visits is None


def test_every_load_error_names_the_problem(tmp_path):
    good = QTable(np.zeros(SHAPE), visits=np.ones(SHAPE, int)).save(tmp_path / "good.npz")
    cases = {
        "missing.npz": "no such Q table file",
    }
    (tmp_path / "garbage.npz").write_bytes(b"garbage")
    cases["garbage.npz"] = "not a readable .npz"
    np.savez(tmp_path / "other.npz", weights=np.zeros(3))  # an npz that is not a table
    cases["other.npz"] = r"not a Q table file: missing keys \['metadata_json', 'values', 'version'\]"
    _resave(good, tmp_path / "shape.npz", values=np.zeros((10, 2, 20)))
    cases["shape.npz"] = r"values have shape \(10, 2, 20\), expected \(20, 2, 20\)"
    nan = np.zeros(SHAPE)
    nan[1, 0, 2] = np.nan
    _resave(good, tmp_path / "nan.npz", values=nan)
    cases["nan.npz"] = r"NaN or infinite values \(first at index \(1, 0, 2\)\)"
    m = _meta(good)
    del m["gamma"], m["camera_profile"]
    _resave(good, tmp_path / "field.npz", metadata_json=np.array(json.dumps(m)))
    cases["field.npz"] = r"missing field\(s\) \['camera_profile', 'gamma'\]"
    _resave(good, tmp_path / "nometa.npz", metadata_json=None)
    cases["nometa.npz"] = "missing keys \\['metadata_json'\\]"
    _resave(good, tmp_path / "badjson.npz", metadata_json=np.array("{oops"))
    cases["badjson.npz"] = "not valid JSON"
    m = _meta(good)
    m["bins"]["shape"] = [10, 2, 20]
    _resave(good, tmp_path / "bins.npz", metadata_json=np.array(json.dumps(m)))
    cases["bins.npz"] = "bins"
    _resave(good, tmp_path / "version.npz", version=np.array(7))
    cases["version.npz"] = "file version 7 is not supported"
    _resave(good, tmp_path / "novisits.npz", visits=None)
    cases["novisits.npz"] = "has no 'visits' array"
    _resave(good, tmp_path / "negvisits.npz", visits=-np.ones(SHAPE, int))
    cases["negvisits.npz"] = "visit counts must be >= 0"
    _resave(good, tmp_path / "fracvisits.npz", visits=np.full(SHAPE, 0.5))
    cases["fracvisits.npz"] = "whole numbers"
    for name, match in cases.items():
        with pytest.raises(QTableError, match=match) as e:
            QTable.load(tmp_path / name)
        if name != "missing.npz":
            assert name in str(e.value)


def test_legacy_version_1_files_still_load(tmp_path):
    p = tmp_path / "v1.npz"
    v = np.random.default_rng(0).normal(size=SHAPE)
    np.savez(p, values=v, version=np.array(1), bins=np.array(SHAPE), n3d_range=np.array([0.0, 600.0]),
             dtheta_range_rad=np.array([0.0, math.radians(30)]), provenance=np.array("old"))
    t = QTable.load(p)
    assert np.array_equal(t.array, v) and t.visits is None and t.provenance == "old"
    np.savez(p, values=v, version=np.array(1))
    with pytest.raises(QTableError, match="missing keys"):
        QTable.load(p)


def test_discretisation_edges_with_the_paper_range_and_another():
    assert n3d_bin(0) == 0 and n3d_bin(599.999) == 19 and n3d_bin(600) == 19 and n3d_bin(1e9) == 19
    assert dtheta_bin(math.radians(30.0)) == 19 and dtheta_bin(math.radians(28.5)) == 19
    assert dtheta_bin(math.radians(28.49)) == 18 and dtheta_bin(0.0) == 0
    for bad in (-1e-9, float("nan"), float("inf")):
        with pytest.raises(QTableError):
            n3d_bin(bad)
    with pytest.raises(QTableError):
        dtheta_bin(float("nan"))
    assert n3d_bin(14.99, 300.0) == 0 and n3d_bin(15.0, 300.0) == 1 and n3d_bin(300.0, 300.0) == 19
    with pytest.raises(QTableError, match="n3d_max"):
        QTable(np.zeros(SHAPE), n3d_max=0.0)
    with pytest.raises(QTableError, match="visit counts must have shape"):
        QTable(np.zeros(SHAPE), visits=np.zeros((2, 2)))


def test_q_update_counts_visits():
    t = QTable.constant(0.0)
    assert t.visits is None
    u = q_update(t, 2, (1, 3), -1.0, 0, 0.5, 0.5, False)
    assert u.visits[2, 1, 3] == 1 and u.visits.sum() == 1
    u = q_update(u, 2, (1, 3), -1.0, 0, 0.5, 0.5, True, terminal_value=-46.0)
    assert u.visits[2, 1, 3] == 2
    assert u.array[2, 1, 3] == pytest.approx(-0.5 + 0.5 * (-1.0 + 0.5 * -46.0 - -0.5))  # absorbing bootstrap


def test_unvisited_fallback_rules():
    v = np.full(SHAPE, 0.0)  # the optimistic initial value everywhere
    vis = np.zeros(SHAPE, int)
    v[5, 0, 10], vis[5, 0, 10] = -12.0, 3  # visited: N3D bin 5, 15 deg forward
    v[2, 0, 15], vis[2, 0, 15] = -20.0, 1  # visited: fewer points, more turning (dominated by the first)
    v[8, 1, 4], vis[8, 1, 4] = -7.0, 1  # backward
    t = QTable(v, visits=vis)
    d = fallback_values(t)  # DOMINATED
    assert d[5, 0, 10] == -12.0 and d[2, 0, 15] == -20.0  # visited cells keep their values
    assert d[9, 0, 3] == -12.0  # more points, less turning: the best visited motion at least as risky
    assert d[3, 0, 12] == -20.0  # only (2, 15) is at least as risky
    assert d[5, 0, 11] == -20.0  # (5, 10) turns less: only (2, 15) is at least as risky
    assert d[5, 0, 16] == -math.inf and d[1, 0, 15] == -math.inf  # nothing at least as risky was visited: veto
    assert d[19, 1, 0] == -7.0 and d[19, 0, 0] == -12.0  # directions are separate
    assert d[7, 1, 4] == -math.inf
    assert fallback_values(t, unvisited_score=-50.0)[5, 0, 16] == -50.0
    veto = fallback_values(t, UnvisitedRule.VETO, unvisited_score=-30.0)
    assert veto[9, 0, 3] == -30.0 and veto[5, 0, 10] == -12.0
    prior = fallback_values(t, UnvisitedRule.PRIOR)
    assert prior[9, 0, 3] == QTable.from_reward_prior().array[9, 0, 3]
    assert np.array_equal(fallback_values(t, UnvisitedRule.RAW), v)
    strict = fallback_values(t, min_visits=2)  # (2, 15) and (8, 1, 4) are not trusted with one visit
    assert strict[3, 0, 12] == -math.inf and strict[9, 0, 3] == -12.0
    assert strict[2, 0, 15] == -math.inf  # (5, 10) has more points: not at least as risky as (2, 15)
    assert np.array_equal(fallback_values(QTable(v)), v)  # no visit counts: face value
    with pytest.raises(ConfigError):
        fallback_values(t, min_visits=0)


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


@pytest.mark.parametrize("n3d_max", [600.0, 300.0, 7.0, 1000.0 / 3.0])
def test_the_one_step_cell_equals_the_array_cells_and_the_checked_indices_at_every_edge(n3d_max):
    """QTable.cell (one step, Python numbers), QTable.cells (checked arrays) and QTable.indices / n3d_bin /
    dtheta_bin (the learner's, validating) are one discretisation: the same cell everywhere, edges included."""
    rng = np.random.default_rng(3)
    t = QTable.constant(0.0, n3d_max=n3d_max)
    w = n3d_max / 20
    n3d = np.concatenate([np.arange(22) * w, np.nextafter(np.arange(22) * w, 0), np.round(np.arange(22) * w) + 1,
                          rng.uniform(0, 2 * n3d_max, 300)]).clip(0)
    edges = np.radians(np.arange(0, 33, 1.5))
    th = np.concatenate([edges, np.nextafter(edges, 0), np.nextafter(edges, 1), edges * (1 - 1e-10),
                         rng.uniform(0, 0.7, n3d.size - 4 * edges.size)])
    th = np.resize(th, n3d.size)
    d = rng.choice([1, -1], n3d.size)
    i, j, k = t.cells(n3d, d, th)
    ri, rj, rk = t.indices(n3d, d, th)
    assert np.array_equal(i, ri) and np.array_equal(j, rj) and np.array_equal(k, rk)
    for a in range(n3d.size):
        assert t.cell(float(n3d[a]), int(d[a]), float(th[a])) == (int(i[a]), int(j[a]), int(k[a])), (n3d[a], th[a])
