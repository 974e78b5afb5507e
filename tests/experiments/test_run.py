"""The stacks and scorer defaults of a run (no simulation here; tests/test_cli.py runs one end to end)."""

from pathlib import Path

import numpy as np
import pytest

from splam_filter.core.errors import ScorerUnavailableError
from splam_filter.core.scorers import N3DScorer, NbvScorer, QTableScorer, SvmModel, SvmScorer
from splam_filter.experiments.run import (
    PRIOR_TABLE,
    Q_THRESHOLD,
    build_generator,
    build_scorer,
    default_threshold,
    run_one,
    unavailable_reason,
)
from splam_filter.experiments.spec import RunSpec

TABLE = Path(__file__).resolve().parents[2] / "docs" / "results" / "steps_till_failure" / "qtable.npz"


def test_q_scores_with_the_shipped_table_at_its_threshold_the_prior_on_request_or_a_given_table(tmp_path):
    from splam_filter.core.shipped import default_table, default_threshold

    scorer, th, table = build_scorer(RunSpec(map="map1", scorer="q"))
    assert isinstance(scorer, QTableScorer) and table.startswith("shipped own_fast")
    assert th == pytest.approx(default_threshold("own")) and scorer.table.visits is not None
    # ORB-SLAM3's own threshold, measured on ORB-SLAM3 transitions (scripts/orbslam3_transfer.py --record-table)
    scorer, th, table = build_scorer(RunSpec(map="map1", scorer="q", slam="orbslam3"))
    assert th == pytest.approx(default_threshold("orbslam3")) and th != pytest.approx(default_threshold("own"))
    assert "threshold measured for orbslam3" in table
    # a table without one for the backend: own SLAM's, and the record says it is transferred
    own_only = default_table()
    meta = dict(own_only.metadata)
    meta["thresholds"] = {"own": own_only.threshold("own")}
    meta.pop("threshold_provenance", None)
    path = type(own_only)(own_only.array, provenance=own_only.provenance, visits=own_only.visits, metadata=meta,
                          n3d_max=own_only.n3d_max).save(tmp_path / "own_only.npz")
    scorer, th, table = build_scorer(RunSpec(map="map1", scorer="q", slam="orbslam3", table=str(path)))
    assert th == pytest.approx(default_threshold("own")) and "transferred from own (not measured)" in table
    scorer, th, table = build_scorer(RunSpec(map="map1", scorer="q", table="prior"))
    assert isinstance(scorer, QTableScorer) and th == Q_THRESHOLD and table == PRIOR_TABLE == "reward prior"
    # the 640x480 camera scores with the table learned at 640x480, at its own calibrated threshold
    scorer, th, table = build_scorer(RunSpec(map="map1", scorer="q", camera="default"))
    assert table.startswith("shipped own_default") and scorer.table.metadata["camera_profile"]["width_px"] == 640
    assert th == pytest.approx(default_table("own_default").threshold("own")) and th != default_threshold("own")
    scorer, th, table = build_scorer(RunSpec(map="map1", scorer="q", table=str(TABLE)))
    assert table.startswith("learned") and th == pytest.approx(scorer.table.threshold("own"))  # the table's own
    assert build_scorer(RunSpec(map="map1", scorer="q", threshold=-7.0))[1] == -7.0


def test_n3d_defaults_to_the_shipped_threshold_and_naive_is_no_filter():
    from splam_filter.core.shipped import default_n3d

    shipped = default_n3d()
    scorer, th, desc = build_scorer(RunSpec(map="map1", scorer="n3d"))
    assert isinstance(scorer, N3DScorer) and th == pytest.approx(shipped.threshold) and th > 0
    assert desc.startswith("shipped n3d_own_fast.json") and "calibration" in desc
    at640 = build_scorer(RunSpec(map="map1", scorer="n3d", camera="default"))  # calibrated at 640x480
    assert at640[2].startswith("shipped n3d_own_default.json") and at640[1] == pytest.approx(default_n3d("own_default").threshold)
    assert unavailable_reason(RunSpec(map="map1", scorer="n3d", camera="default", threshold=300.0)) is None
    assert build_scorer(RunSpec(map="map1", scorer="n3d", threshold=42.0))[1] == 42.0
    gen, th0, table = build_generator(RunSpec(map="map1", scorer="naive"))
    assert repr(gen) == "Ruckig<GlobalBernstein<GridPath, Bernstein(degree=7)>>" and th0 is None and table is None
    gen, _, _ = build_generator(RunSpec(map="map1", scorer="n3d"))
    assert repr(gen).startswith("SlamSafetyFilter<Ruckig<GlobalBernstein<") and gen.config.threshold == th
    from splam_filter.core.filter import NoSafePolicy

    assert gen.config.no_safe_policy is NoSafePolicy.RAISE  # plain: no safe recovery stops the run
    for variant in ("odom", "reloc-odom"):  # they keep going through SLAM failures, and through that too
        g, _, _ = build_generator(RunSpec(map="map1", scorer="q", variant=variant))
        assert g.config.no_safe_policy is NoSafePolicy.BEST_EFFORT


def test_svm_and_nbv_default_to_the_shipped_baselines_at_their_calibrated_thresholds(tmp_path, monkeypatch):
    from splam_filter.core import shipped
    from splam_filter.core.shipped import default_nbv, default_svm

    scorer, th, desc = build_scorer(RunSpec(map="map1", scorer="svm"))
    assert isinstance(scorer, SvmScorer) and th == pytest.approx(default_svm().threshold) and th != 0.0
    assert desc.startswith("shipped svm_own_fast.npz") and "calibration" in desc
    scorer, th, desc = build_scorer(RunSpec(map="map1", scorer="nbv"))
    assert isinstance(scorer, NbvScorer) and th == pytest.approx(default_nbv().threshold)
    assert desc.startswith("shipped nbv_own_fast.json")
    assert scorer.config == default_nbv().scorer.config
    for sc in ("svm", "nbv"):
        spec = RunSpec(map="map1", scorer=sc)
        assert unavailable_reason(spec) is None and default_threshold(spec) == build_scorer(spec)[1]
        assert build_scorer(RunSpec(map="map1", scorer=sc, threshold=5.0))[1] == 5.0  # spec.threshold overrides
        _, _, d = build_scorer(RunSpec(map="map1", scorer=sc, slam="orbslam3"))
        assert "transferred from own (not measured)" in d
    assert default_threshold(RunSpec(map="map1", scorer="nbv", camera="default")) == default_nbv("own_default").threshold
    # a camera profile that ships no NBV (640x480 with it taken away): refused before any run, naming what ships
    monkeypatch.setitem(shipped.SHIPPED_BASELINES, "own_default",
                        {k: v for k, v in shipped.SHIPPED_BASELINES["own_default"].items() if k != "nbv"})
    other = RunSpec(map="map1", scorer="nbv", camera="default")
    why = unavailable_reason(other)
    assert "default camera profile" in why and "shipped for: fast" in why
    with pytest.raises(ScorerUnavailableError):
        build_scorer(other)
    with pytest.raises(ScorerUnavailableError):
        run_one(other)
    assert build_scorer(RunSpec(map="map1", scorer="svm", camera="default"))[2].startswith("shipped svm_own_default.npz")
    assert unavailable_reason(RunSpec(map="map1", scorer="nbv", camera="default", threshold=5.0)) is None
    # a given SvmModel file: its recorded threshold, or the decision boundary when it records none
    model = SvmModel(np.zeros((1, 3)), np.ones(1), 0.0, 0.5, np.zeros(3), np.ones(3))
    path = model.save(tmp_path / "svm.npz")
    scorer, th, desc = build_scorer(RunSpec(map="map1", scorer="svm", table=str(path)))
    assert isinstance(scorer, SvmScorer) and th == 0.0 and "decision boundary" in desc
    from splam_filter.core.shipped import shipped_baseline_path

    scorer, th, desc = build_scorer(RunSpec(map="map1", scorer="svm", table=str(shipped_baseline_path("svm")),
                                            camera="default"))
    assert th == pytest.approx(default_svm().threshold) and desc == "svm model svm_own_fast.npz"


def test_config_json_records_the_sha256_of_every_shipped_artifact_used(tmp_path):
    import hashlib

    from splam_filter.core.shipped import shipped_baseline_path, shipped_table_path
    from splam_filter.experiments.named import ExperimentConfig, Group, plan_experiment
    from splam_filter.experiments.runner import experiment_config

    sha = lambda p: hashlib.sha256(p.read_bytes()).hexdigest()[:16]  # noqa: E731
    cfg = ExperimentConfig("t", (Group(("map1",), scorers=("naive", "n3d", "svm", "nbv", "q")),), rrd=False)
    d = experiment_config(plan_experiment(cfg, tmp_path))["artifacts_sha256"]
    assert d == {"q (shipped)": sha(shipped_table_path()), "svm (shipped)": sha(shipped_baseline_path("svm")),
                 "nbv (shipped)": sha(shipped_baseline_path("nbv")), "n3d (shipped)": sha(shipped_baseline_path("n3d"))}
    d = experiment_config(plan_experiment(ExperimentConfig("t", (Group(("map1",), scorers=("naive", "n3d")),)),
                                          tmp_path))["artifacts_sha256"]
    assert d == {"n3d (shipped)": sha(shipped_baseline_path("n3d"))}
    d = experiment_config(plan_experiment(ExperimentConfig("t", (Group(("map1",), scorers=("naive", "n3d")),),
                                                           thresholds=(("n3d", 100.0),)), tmp_path))["artifacts_sha256"]
    assert d == {}  # a given threshold: no shipped file used
    # the 640x480 artifacts under their own keys (the 320x240 ones keep theirs, as folders before them did)
    d = experiment_config(plan_experiment(ExperimentConfig("t", (Group(("map1",), scorers=("naive", "q", "n3d")),),
                                                           camera="default"), tmp_path))["artifacts_sha256"]
    assert d == {"q (shipped own_default)": sha(shipped_table_path("own_default")),
                 "n3d (shipped own_default)": sha(shipped_baseline_path("n3d", "own_default"))}


def test_navstack_stack():
    gen, _, _ = build_generator(RunSpec(map="map5", planner="navstack", scorer="q"))
    assert repr(gen).startswith("SlamSafetyFilter<NavStack<InformedRRT*")


def test_shadow_rules_judge_the_same_frames_and_steps_without_touching_the_run():
    """_TrajectoryJudge feeds every shadow FailureMonitor what the run's own judge saw; a shadow's failure
    is reported, never returned (the run's verdict is its own judge's)."""
    from types import SimpleNamespace

    from splam_filter.core.protocols import SlamOutput, TrackingState
    from splam_filter.experiments.run import _TrajectoryJudge
    from splam_filter.slam.failure import FailureConfig

    class FakeInnerJudge:  # the run's own judge: never fails, counts steps
        def __init__(self):
            self.steps = 0

        def judge(self, frame):
            return "own verdict"

        def begin_step(self):
            self.steps += 1

    session = SimpleNamespace(last=None)
    inner = FakeInnerJudge()
    j = _TrajectoryJudge(inner, session, {"lenient": FailureConfig(), "strict": FailureConfig(
        max_step_translation_error_m=0.01)})
    for i in range(120):
        if i in (40, 80):
            j.begin_step()
        T_gt = np.eye(4)
        T_gt[0, 3] = 0.02 * i
        T_slam = T_gt.copy()
        T_slam[0, 3] = 0.02 * i if i < 80 else 1.6 + 0.024 * (i - 80)  # the last step 20% too long: 0.16 m in 0.8 m
        session.last = SlamOutput(timestamp_s=i / 30.0, tracking=TrackingState.OK, slam_from_camera=T_slam,
                                  points_slam=np.zeros((0, 3)), map_id=0)
        assert j.judge(SimpleNamespace(world_from_camera=T_gt)) == "own verdict"
    rep = j.shadow_report()
    assert inner.steps == 2 and rep["lenient"]["failure_time_s"] is None and rep["lenient"]["steps"] == 2
    assert rep["strict"]["failure_reason"] == "step_translation_error" and rep["strict"]["steps_flagged"] == 1
    assert rep["strict"]["failure_time_s"] > 80 / 30.0
    assert _TrajectoryJudge(inner, session).shadow_report() is None


def test_bernstein_dir_stack_and_the_records_direction_switch_count():
    """``bernstein-dir`` puts SlamDirection inside the filter (it chooses, the filter scores what it chose); the
    record counts its switches (None for stacks without it)."""
    from splam_filter.core.direction import SlamAwareDirection
    from splam_filter.experiments.run import _direction_switches

    gen, _, _ = build_generator(RunSpec(map="map1", planner="bernstein-dir", scorer="q"))
    assert repr(gen).startswith("SlamSafetyFilter<SlamDirection<Ruckig<GlobalBernstein")
    layer = next(g for g in gen.layers() if isinstance(g, SlamAwareDirection))
    layer.switches = 3
    assert _direction_switches(gen) == 3
    naive, _, _ = build_generator(RunSpec(map="map1", planner="bernstein-dir", scorer="naive"))
    assert repr(naive).startswith("SlamDirection<") and _direction_switches(naive) == 0
    plain, _, _ = build_generator(RunSpec(map="map1", planner="bernstein", scorer="q"))
    assert _direction_switches(plain) is None


def test_failure_errors_keep_the_first_verdicts_errors_and_none_where_not_computed():
    """``RunRecord.failure_errors``: the first failure verdict's step and absolute errors, NaN as None; no failure:
    None (how far over its bound a failure was: the random walks' step translation errors sit at 0.25-0.27 m)."""
    import math

    from splam_filter.experiments.run import _failure_errors
    from splam_filter.slam.failure import FailureReason, FailureVerdict

    assert _failure_errors(None) is None
    v = FailureVerdict(True, FailureReason.STEP_TRANSLATION_ERROR, math.nan, 2.5, 120, 4.0, True,
                       step_translation_error_m=0.26123, step_rotation_error_deg=1.5)
    assert _failure_errors(v) == {"step_translation_error_m": 0.2612, "step_rotation_error_deg": 1.5,
                                  "position_error_m": None, "angle_error_deg": 2.5}


def test_run_one_pins_blas_to_one_thread_for_the_run_and_records_it(monkeypatch):
    """A closed-loop run is chaotic and OpenBLAS's sums depend on its thread count (the same spec drove 17.26 m with
    one thread, 16.81 m with two): run_one computes every run with RUN_BLAS_THREADS, wherever it is called."""
    from threadpoolctl import threadpool_info, threadpool_limits

    from splam_filter.experiments import run as run_mod
    from splam_filter.testing.fake_runs import fake_run_record

    seen = []

    def fake(spec, **kw):  # a fake run: what BLAS thread count it was computed with
        seen.append({p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"})
        return fake_run_record(spec)

    monkeypatch.setattr(run_mod, "_run_one", fake)
    with threadpool_limits(limits=2, user_api="blas"):
        rec = run_mod.run_one(RunSpec(map="map1", scorer="naive"))
        after = {p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"}
    assert seen == [{run_mod.RUN_BLAS_THREADS}] and rec.blas_threads == run_mod.RUN_BLAS_THREADS == 1
    assert after == {2} or after == {1}  # the caller's setting is given back (a 1-core machine caps it at 1)
