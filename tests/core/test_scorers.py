import dataclasses
import math
import warnings

import numpy as np
import pytest

from splam_filter.core.errors import ConfigError, NoSafeActionError, QTableError, ScorerError
from splam_filter.core.features import N3DConfig
from splam_filter.core.steps import StepBatch
from splam_filter.core.filter import FilterConfig, SlamSafetyFilter, Verdict
from splam_filter.core.protocols import Step, StepScorer
from splam_filter.core.qtable import SHAPE, QTable, UnvisitedRule, camera_profile_dict
from splam_filter.core.scorers import (
    N3DScorer,
    NaiveScorer,
    NbvConfig,
    NbvScorer,
    OnMismatch,
    QTableScorer,
    SvmModel,
    SvmScorer,
)
from splam_filter.core.types import CameraModel, Direction, Goal, PlanningRequest, Pose2D, Trajectory, camera_mount
from splam_filter.testing.fakes import FakeStraightLineGenerator, fake_wall_perception

TR = Trajectory([0.0, 1.0], [[0, 0, 0], [1, 0, 0]], [1, 1])


def step(n3d, d, th):
    return Step(TR, Direction(d), th, n3d)


def batch(*steps):
    return StepBatch.of_steps(steps)


def test_qtable_scorer_returns_the_table_values():
    t = QTable(np.random.default_rng(0).normal(size=SHAPE))
    sc = QTableScorer(t)
    assert isinstance(sc, StepScorer)
    steps = batch(step(100, 1, 0.1), step(700, -1, math.radians(29)), step(0, 1, 0.0))
    np.testing.assert_array_equal(sc.score(steps, None), [t.value(100, 1, 0.1), t.array[19, 1, 19], t.array[0, 0, 0]])
    assert sc.score(batch(), None).shape == (0,)


def test_beyond_30_deg_is_the_worst_score_or_clipped():
    t = QTable.from_reward_prior()
    s = batch(step(600, 1, math.radians(30.0)), step(600, 1, math.radians(31.0)))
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
    np.testing.assert_array_equal(sc.score(batch(step(5, 1, 0.0), step(300, -1, 0.4)), None), [5.0, 300.0])


def _edge_cases(rng, m):
    """Heading changes and N3D values at and around every bin edge, and random ones."""
    edges = np.radians(np.arange(0, 31.5, 1.5))
    th = np.concatenate([rng.uniform(0, math.radians(35), m), edges, edges + 1e-12, edges - 1e-12,
                         np.nextafter(edges, 1.0), [math.radians(30) + 1e-10, math.radians(30) + 1e-8]])
    th = np.abs(th)
    n3d = rng.integers(0, 900, th.size)
    k = min(th.size, 63)
    n3d[:k] = np.concatenate([np.arange(0, 630, 30), np.arange(29, 630, 30), np.arange(1, 631, 30)])[:k]
    return th, n3d, rng.choice(np.array([1, -1], dtype=np.int8), th.size)


@pytest.mark.parametrize("n3d_max", [600.0, 300.0, 7.0, 1000.0 / 3.0])
def test_the_scorer_bins_with_the_tables_one_discretisation(n3d_max):
    """QTableScorer looks up exactly the cell QTable.indices (the learner's binning) gives, at every edge,
    for batches of many steps and for the filter's single step."""
    rng = np.random.default_rng(7)
    th, n3d, d = _edge_cases(rng, 400)
    t = QTable(rng.normal(size=SHAPE), n3d_max=n3d_max)
    sc = QTableScorer(t, beyond_range_score=None)
    ref = t.array[t.indices(n3d, d, th)]
    got = sc.score(StepBatch(d, th, n3d), None)
    np.testing.assert_array_equal(got, ref)
    for i in range(th.size):  # one step at a time (the filter's safe path: QTable.cell)
        one = sc.score(StepBatch(d[i:i + 1], th[i:i + 1], n3d[i:i + 1]), None)
        assert one.shape == (1,) and one.dtype == float and one[0] == ref[i], (th[i], n3d[i], d[i])
    beyond = QTableScorer(t).score(StepBatch(d, th, n3d), None)
    assert np.array_equal(np.isneginf(beyond), th > math.radians(30) + 1e-9)
    np.testing.assert_array_equal(N3DScorer().score(StepBatch(d, th, n3d), None), n3d.astype(float))


# ------------------------------------------------------------------ unvisited cells, configuration checks
PER = fake_wall_perception()


def _batch(n3d, d, th, n3d_config=None):
    n = len(n3d)
    return StepBatch(d, th, n3d, end_poses=np.zeros((n, 3)), trajectories=[TR] * n, n3d_config=n3d_config)


def test_an_unvisited_cell_is_not_safe_by_default():
    v = np.zeros(SHAPE)  # all-zero start: optimistic
    vis = np.zeros(SHAPE, int)
    v[10, 0, 0], vis[10, 0, 0] = -8.0, 4  # forward straight with ~300 points was tried
    t = QTable(v, visits=vis)
    b = _batch([305, 400, 305, 100], [1, 1, -1, 1], [0.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(QTableScorer(t).score(b, None), [-8.0, -8.0, -np.inf, -np.inf])
    np.testing.assert_array_equal(QTableScorer(t).score(StepBatch.of_steps(list(b)), None), [-8.0, -8.0, -np.inf, -np.inf])
    np.testing.assert_array_equal(QTableScorer(t, unvisited=UnvisitedRule.RAW).score(b, None), [-8.0, 0.0, 0.0, 0.0])
    one = QTableScorer(t).score(_batch([100], [1], [0.0]), None)  # the filter's single-step path
    assert one.tolist() == [-np.inf]
    assert "unvisited=dominated" in repr(QTableScorer(t))


def _recorded(n3d=None, camera=None):
    meta = {"n3d_config": dataclasses.asdict(n3d or N3DConfig()),
            "camera_profile": camera_profile_dict(camera or PER.camera, "test")}
    return QTable.from_reward_prior().with_metadata(**meta)


def test_the_scorer_refuses_or_warns_on_another_n3d_configuration_or_camera():
    t = _recorded()
    QTableScorer(t, n3d=N3DConfig())  # the same: fine
    with pytest.raises(QTableError, match="max_range_m=10.0 \\(table\\) vs 5.0"):
        QTableScorer(t, n3d=N3DConfig(max_range_m=5.0))
    with pytest.warns(UserWarning, match="another N3D configuration"):
        QTableScorer(t, n3d=N3DConfig(margin_px=8.0), on_mismatch=OnMismatch.WARN)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        QTableScorer(t, n3d=N3DConfig(margin_px=8.0), on_mismatch=OnMismatch.IGNORE)
    small = CameraModel.from_fovy(320, 240, 60.0, camera_mount(0.0, 0.0, 0.3))
    other = fake_wall_perception(camera=small)
    sc = QTableScorer(t)
    b = _batch([300], [1], [0.0])
    assert sc.score(b, PER).shape == (1,)  # the recorded camera
    with pytest.raises(QTableError, match="width_px 640 \\(table\\) vs 320"):
        sc.score(b, other)
    f = SlamSafetyFilter(FakeStraightLineGenerator(), sc)
    with pytest.raises(ScorerError, match="camera profile 'test'"):
        f.plan(PlanningRequest(Pose2D(0, 0, 0), Goal(2.0, 0.0), perception=other))
    warn = QTableScorer(t, on_mismatch=OnMismatch.WARN)
    with pytest.warns(UserWarning):
        warn.score(b, other)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warn.score(b, other)  # once per camera
    QTableScorer(QTable.from_reward_prior()).score(b, other)  # a table that records nothing is not checked


def test_the_filter_tells_the_scorer_its_n3d_configuration():
    """Without ``n3d=`` the scorer still checks: every batch carries the N3D configuration it was predicted with."""
    t = _recorded()
    sc = QTableScorer(t)
    assert sc.score(_batch([300], [1], [0.0], N3DConfig()), PER).shape == (1,)
    with pytest.raises(QTableError, match="max_range_m=10.0 \\(table\\) vs 5.0.*FilterConfig\\(n3d=") as ei:
        sc.score(_batch([300], [1], [0.0], N3DConfig(max_range_m=5.0)), PER)
    assert "retrain" in str(ei.value)
    req = PlanningRequest(Pose2D(0, 0, 0), Goal(2.0, 0.0), perception=PER)
    ok = SlamSafetyFilter(FakeStraightLineGenerator(), QTableScorer(t), FilterConfig(threshold=-1e6)).plan(req)
    assert ok.interventions[-1].verdict is Verdict.SAFE
    f = SlamSafetyFilter(FakeStraightLineGenerator(), QTableScorer(t), FilterConfig(n3d=N3DConfig(max_view_angle_deg=60.0)))
    with pytest.raises(ScorerError, match="max_view_angle_deg=None \\(table\\) vs 60.0"):
        f.plan(req)
    warn = SlamSafetyFilter(FakeStraightLineGenerator(), QTableScorer(t, on_mismatch=OnMismatch.WARN),
                            FilterConfig(threshold=-1e6, n3d=N3DConfig(margin_px=4.0)))
    with pytest.warns(UserWarning, match="margin_px=0.0 \\(table\\) vs 4.0"):
        warn.plan(req)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warn.plan(req)  # once per configuration
    sc.score(_batch([300], [1], [0.0], None), PER)  # a batch that does not say (logged steps): not checked


# ------------------------------------------------------------------ naive, SVM (numpy), NBV
def test_naive_scorer_accepts_everything_and_the_filter_changes_nothing():
    sc = NaiveScorer()
    assert isinstance(sc, StepScorer) and np.all(np.isposinf(sc.score(_batch([0, 5], [1, -1], [0.0, 1.0]), None)))
    inner = FakeStraightLineGenerator()
    f = SlamSafetyFilter(inner, sc, FilterConfig(threshold=1e9))
    r = PlanningRequest(Pose2D(0, 0, 0), Goal(-3.0, 0.0), perception=PER)  # a 180 deg turn: accepted anyway
    out = f.plan(r)
    assert out.interventions[-1].verdict is Verdict.SAFE
    assert np.array_equal(out.trajectory.poses, inner.plan(r).trajectory.poses)


def _tiny_svm():
    # one "failure" support vector at (forward, 20 deg, 50 points), one "safe" one at (forward, 0 deg, 500 points)
    mean, scale = np.array([0.0, 10.0, 300.0]), np.array([1.0, 10.0, 200.0])
    sv = (np.array([[1.0, 20.0, 50.0], [1.0, 0.0, 500.0]]) - mean) / scale
    return SvmModel(sv, np.array([1.0, -1.0]), 0.0, 0.5, mean, scale, 600.0)


def test_svm_scorer_is_the_negated_rbf_decision_function_and_round_trips(tmp_path):
    m = _tiny_svm()
    sc = SvmScorer(m)
    b = _batch([50, 500, 300], [1, 1, 1], np.radians([20.0, 0.0, 10.0]))
    got = sc.score(b, None)
    z = (np.array([[1, 20, 50], [1, 0, 500], [1, 10, 300]], float) - m.mean) / m.scale
    k = np.exp(-0.5 * ((z[:, None, :] - m.support_vectors[None]) ** 2).sum(-1))
    np.testing.assert_allclose(got, -(k @ m.dual_coef + m.intercept), atol=1e-12)
    assert got[1] > got[2] > got[0]  # the safe prototype scores highest
    back = SvmScorer.load(m.save(tmp_path / "svm.npz"))
    np.testing.assert_array_equal(back.score(b, None), got)
    with np.load(tmp_path / "svm.npz", allow_pickle=False) as zf:
        assert str(zf["kind"]) == "svm_rbf"
    np.savez(tmp_path / "bad.npz", values=np.zeros(3))
    with pytest.raises(Exception, match="not an SVM model"):
        SvmModel.load(tmp_path / "bad.npz")
    with pytest.raises(Exception, match="NaN"):
        SvmModel(np.full((1, 3), np.nan), np.ones(1), 0.0, 1.0, np.zeros(3), np.ones(3))


def test_svm_scorer_does_not_extrapolate_beyond_the_action_sets_heading_changes():
    # far from every support vector the RBF decision decays to the intercept: with a "safe-side" intercept a
    # 90 deg turn into a blank view (N3D 0) would score safe
    m = _tiny_svm()
    m = SvmModel(m.support_vectors, m.dual_coef, -1.5, m.gamma, m.mean, m.scale, m.n3d_cap)
    b = _batch([0, 0, 0], [1, -1, 1], np.radians([90.0, -45.0, 30.0]))
    raw = SvmScorer(m, beyond_range_score=None).score(b, None)
    assert raw[0] > 1.4 and raw[1] > 1.4  # what the rule prevents: the intercept's verdict
    got = SvmScorer(m).score(b, None)
    assert np.isneginf(got[0]) and np.isneginf(got[1])
    assert got[2] == raw[2]  # 30 deg is inside the action set: scored by the SVM
    np.testing.assert_array_equal(SvmScorer(m, beyond_range_score=-7.0).score(b, None)[:2], [-7.0, -7.0])
    with pytest.raises(ConfigError, match="beyond_range_score"):
        SvmScorer(m, beyond_range_score=float("nan"))


def test_nbv_score_trades_baseline_against_recognisability():
    sc = NbvScorer()
    # poses: stay (no baseline), 1 m forward towards the wall, 1 m sideways, turned 60 deg away
    ends = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, math.radians(60)]])
    n = len(ends)
    b = StepBatch(np.ones(n), np.zeros(n), np.zeros(n, np.int64), end_poses=ends, trajectories=[TR] * n)
    s = sc.score(b, PER)
    assert s[0] < 0.01 * s[2]  # no triangulation angle: no localisation quality (float32: alpha to ~0.02 deg)
    assert s[2] > s[1] > 0  # sideways gives more triangulation angle than moving along the rays
    assert s[3] < s[2]  # turning away loses visible points
    assert np.all(sc.score(b, None) == 0)  # no perception: nothing to judge
    # only points visible from the end pose count: the features module's test
    from splam_filter.core.features import predict_n3d, world_from_cameras

    n3d = predict_n3d(PER.points_world, world_from_cameras(ends, PER.camera), PER.camera)
    assert np.all(s <= n3d + 1e-6)
    with pytest.raises(ConfigError):
        NbvConfig(log_scale_sigma=0.0)


@pytest.mark.parametrize("name", ["q", "q_visits", "n3d", "svm", "nbv", "naive"])
def test_each_scorer_plugs_into_the_filter(name):
    """One protocol: each scorer decides the filter's verdict through its own threshold, scores recorded."""
    vis = np.zeros(SHAPE, int)
    vis[:, :, :10] = 1  # visited up to 15 deg
    scorers = {"q": (QTableScorer(QTable.from_reward_prior()), -10.0),
               "q_visits": (QTableScorer(QTable(QTable.from_reward_prior().array, visits=vis)), -10.0),
               "n3d": (N3DScorer(), 100.0), "svm": (SvmScorer(_tiny_svm()), 0.0), "nbv": (NbvScorer(), 5.0),
               "naive": (NaiveScorer(), 0.0)}
    sc, th = scorers[name]
    f = SlamSafetyFilter(FakeStraightLineGenerator(), sc, FilterConfig(threshold=th))
    safe = f.plan(PlanningRequest(Pose2D(0, 0, 0), Goal(2.0, 0.3), perception=PER))  # a gentle step to the wall
    d = safe.interventions[-1]
    assert d.step_score is not None and d.verdict in (Verdict.SAFE, Verdict.VETOED_RECOVERED)
    assert (d.step_score >= th) == (d.verdict is Verdict.SAFE)
    if name != "naive":
        # turning around, away from every mapped point: vetoed; a recovery towards the wall is chosen
        try:
            out = f.plan(PlanningRequest(Pose2D(0, 0, 0), Goal(-3.0, 0.0), perception=PER))
        except NoSafeActionError as e:
            d2 = e.decision
        else:
            d2 = out.interventions[-1]
            assert d2.chosen.score >= th and d2.chosen.safe
        assert d2.vetoed and d2.step_score < th
        assert len(d2.candidates) > 0 and np.all(np.isfinite(d2.candidates.score) | np.isneginf(d2.candidates.score))
