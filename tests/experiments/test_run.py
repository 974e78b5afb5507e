"""The stacks and scorer defaults of a run (no simulation here; tests/test_cli.py runs one end to end)."""

from pathlib import Path

import numpy as np
import pytest

from splam_filter.core.errors import ScorerUnavailableError
from splam_filter.core.scorers import N3DScorer, NbvScorer, QTableScorer, SvmModel, SvmScorer
from splam_filter.experiments.run import (
    N3D_THRESHOLD,
    PRIOR_TABLE,
    Q_THRESHOLD,
    build_generator,
    build_scorer,
    run_one,
    unavailable_reason,
)
from splam_filter.experiments.spec import RunSpec

TABLE = Path(__file__).resolve().parents[2] / "docs" / "results" / "steps_till_failure" / "qtable.npz"


def test_q_scores_with_the_shipped_table_at_its_threshold_the_prior_on_request_or_a_given_table():
    from splam_filter.core.shipped import default_threshold

    scorer, th, table = build_scorer(RunSpec(map="map1", scorer="q"))
    assert isinstance(scorer, QTableScorer) and table.startswith("shipped own_fast")
    assert th == pytest.approx(default_threshold("own")) and scorer.table.visits is not None
    scorer, th, table = build_scorer(RunSpec(map="map1", scorer="q", slam="orbslam3"))
    assert th == pytest.approx(default_threshold("own")) and "transferred from own (not measured)" in table
    scorer, th, table = build_scorer(RunSpec(map="map1", scorer="q", table="prior"))
    assert isinstance(scorer, QTableScorer) and th == Q_THRESHOLD and table == PRIOR_TABLE == "reward prior"
    assert "fast camera profile" in unavailable_reason(RunSpec(map="map1", scorer="q", camera="default"))
    scorer, th, table = build_scorer(RunSpec(map="map1", scorer="q", table=str(TABLE)))
    assert table.startswith("learned") and th == pytest.approx(scorer.table.threshold("own"))  # the table's own
    assert build_scorer(RunSpec(map="map1", scorer="q", threshold=-7.0))[1] == -7.0


def test_n3d_default_threshold_and_naive_is_no_filter():
    scorer, th, _ = build_scorer(RunSpec(map="map1", scorer="n3d"))
    assert isinstance(scorer, N3DScorer) and th == N3D_THRESHOLD == 176.0
    gen, th, table = build_generator(RunSpec(map="map1", scorer="naive"))
    assert repr(gen) == "Ruckig<GlobalBernstein<GridPath, Bernstein(degree=7)>>" and th is None and table is None
    gen, _, _ = build_generator(RunSpec(map="map1", scorer="n3d"))
    assert repr(gen).startswith("SlamSafetyFilter<Ruckig<GlobalBernstein<") and gen.config.threshold == 176.0


def test_svm_needs_a_model_and_nbv_a_threshold(tmp_path):
    for spec in (RunSpec(map="map1", scorer="svm"), RunSpec(map="map1", scorer="nbv")):
        assert unavailable_reason(spec)
        with pytest.raises(ScorerUnavailableError):
            build_scorer(spec)
        with pytest.raises(ScorerUnavailableError):
            run_one(spec)  # before any simulation
    model = SvmModel(np.zeros((1, 3)), np.ones(1), 0.0, 0.5, np.zeros(3), np.ones(3))
    path = model.save(tmp_path / "svm.npz")
    scorer, th, _ = build_scorer(RunSpec(map="map1", scorer="svm", table=str(path)))
    assert isinstance(scorer, SvmScorer) and th == 0.0
    scorer, th, _ = build_scorer(RunSpec(map="map1", scorer="nbv", threshold=5.0))
    assert isinstance(scorer, NbvScorer) and th == 5.0 and unavailable_reason(RunSpec(map="map1", scorer="nbv", threshold=5.0)) is None




def test_navstack_stack():
    gen, _, _ = build_generator(RunSpec(map="map5", planner="navstack", scorer="q"))
    assert repr(gen).startswith("SlamSafetyFilter<NavStack<InformedRRT*")
