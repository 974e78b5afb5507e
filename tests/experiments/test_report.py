"""render_report: the eval table's columns from run records (fake records, no simulation)."""

import dataclasses
import json

from splam_filter.experiments.report import render_report
from splam_filter.experiments.spec import RunSpec
from splam_filter.testing.fake_runs import fake_run_record


def _cell(text, column):
    """The map1 row's cell under ``column`` in a rendered report."""
    header = next(x for x in text.splitlines() if x.startswith("| map:task"))
    row = next(x for x in text.splitlines() if x.startswith("| map1:default"))
    cols = [c.strip() for c in header.strip("|").split("|")]
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert len(cols) == len(cells)
    return cells[cols.index(column)]


def _write(tmp_path, records):
    (tmp_path / "runs.jsonl").write_text("\n".join(json.dumps(r.to_dict()) for r in records) + "\n")
    (tmp_path / "config.json").write_text(json.dumps({"experiment": {"name": "t"}}))


def test_the_first_failure_facing_plain_column_counts_the_runs_that_recorded_a_view(tmp_path):
    views = [{"plain": 0.7, "rich": 0.3, "median_distance_m": 1.2}, {"plain": 0.2, "rich": 0.8, "median_distance_m": 4.0},
             None]
    recs = [dataclasses.replace(fake_run_record(RunSpec(map="map1", scorer="naive", seed=seed)),
                                failure_pose=None if view is None else [1.0, 2.0, 30.0], failure_view=view)
            for seed, view in zip((1, 3, 5), views)]  # odd seeds: fake SLAM failures
    _write(tmp_path, recs)
    assert _cell(render_report(tmp_path), "first failure facing plain") == "1/2"
    _write(tmp_path, recs[2:])  # records without a view (before it was recorded): '-'
    assert _cell(render_report(tmp_path), "first failure facing plain") == "-"

def test_the_decisions_blind_column_counts_unscored_decisions(tmp_path):
    recs = [dataclasses.replace(fake_run_record(RunSpec(map="map1", scorer="q", seed=seed)), verdicts=verdicts)
            for seed, verdicts in zip((0, 1, 2), ({"safe": 3, "unscored": 1}, {"unscored": 2, "vetoed_recovered": 2},
                                                   None))]
    _write(tmp_path, recs)
    assert _cell(render_report(tmp_path), "decisions blind") == "3/8"
    _write(tmp_path, recs[2:])
    assert _cell(render_report(tmp_path), "decisions blind") == "-"


def test_the_failing_motion_column_counts_how_the_failing_motions_were_judged(tmp_path):
    recs = [dataclasses.replace(fake_run_record(RunSpec(map="map1", scorer="q", seed=seed)), failure_decision=fd)
            for seed, fd in zip((1, 3, 5, 7), ("unscored", "safe", "unscored", None))]
    _write(tmp_path, recs)
    assert _cell(render_report(tmp_path), "failing motion judged") == "safe 1, unscored 2"
    _write(tmp_path, recs[3:])
    assert _cell(render_report(tmp_path), "failing motion judged") == "-"


def test_the_decisions_blind_column_says_why_the_cycles_were_blind(tmp_path):
    recs = [dataclasses.replace(fake_run_record(RunSpec(map="map1", scorer="q", seed=seed)), verdicts=verdicts,
                                blind_cycles=why)
            for seed, verdicts, why in zip((0, 1), ({"safe": 3, "unscored": 1}, {"unscored": 2}),
                                           ({"not_tracking": 1}, {"metric_frame_untrusted": 2}))]
    _write(tmp_path, recs)
    assert _cell(render_report(tmp_path), "decisions blind") == "3/6 (untrusted 2, not tracking 1)"


def test_write_report_draws_the_navigation_bars_and_links_them(tmp_path):
    from PIL import Image

    from splam_filter.experiments.report import NAV_PNG, write_report

    recs = [fake_run_record(RunSpec(map=m, scorer=sc, seed=seed)) for m in ("map1", "map2") for sc in ("naive", "q")
            for seed in (0, 1)]
    _write(tmp_path, recs)
    p, text = write_report(tmp_path)
    assert f"![successes and path driven per row]({NAV_PNG})" in text and p.read_text() == text
    img = Image.open(tmp_path / NAV_PNG)
    assert img.size[0] >= 420 and img.size[1] > 400
