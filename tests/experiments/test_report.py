"""render_report: the eval table's columns from run records (fake records, no simulation)."""

import dataclasses
import json

from splam_filter.experiments.report import render_report
from splam_filter.experiments.spec import RunSpec
from splam_filter.testing.fake_runs import fake_run_record


def test_the_first_failure_facing_plain_column_counts_the_runs_that_recorded_a_view(tmp_path):
    views = [{"plain": 0.7, "rich": 0.3, "median_distance_m": 1.2}, {"plain": 0.2, "rich": 0.8, "median_distance_m": 4.0},
             None]
    lines = []
    for seed, view in zip((1, 3, 5), views):  # odd seeds: fake SLAM failures
        rec = dataclasses.replace(fake_run_record(RunSpec(map="map1", scorer="naive", seed=seed)),
                                  failure_pose=None if view is None else [1.0, 2.0, 30.0], failure_view=view)
        lines.append(json.dumps(rec.to_dict()))
    (tmp_path / "runs.jsonl").write_text("\n".join(lines) + "\n")
    (tmp_path / "config.json").write_text(json.dumps({"experiment": {"name": "t"}}))
    text = render_report(tmp_path)
    header = next(x for x in text.splitlines() if x.startswith("| map:task"))
    row = next(x for x in text.splitlines() if x.startswith("| map1:default"))
    cols = [c.strip() for c in header.strip("|").split("|")]
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert len(cols) == len(cells) and cells[cols.index("first failure facing plain")] == "1/2"
    # records without a view (before it was recorded): '-'
    (tmp_path / "runs.jsonl").write_text(lines[2] + "\n")
    row = next(x for x in render_report(tmp_path).splitlines() if x.startswith("| map1:default"))
    assert [c.strip() for c in row.strip("|").split("|")][cols.index("first failure facing plain")] == "-"


def test_the_decisions_blind_column_counts_unscored_decisions(tmp_path):
    lines = []
    for seed, verdicts in zip((0, 1, 2), ({"safe": 3, "unscored": 1}, {"unscored": 2, "vetoed_recovered": 2}, None)):
        rec = dataclasses.replace(fake_run_record(RunSpec(map="map1", scorer="q", seed=seed)), verdicts=verdicts)
        lines.append(json.dumps(rec.to_dict()))
    (tmp_path / "runs.jsonl").write_text("\n".join(lines) + "\n")
    (tmp_path / "config.json").write_text(json.dumps({"experiment": {"name": "t"}}))
    text = render_report(tmp_path)
    header = next(x for x in text.splitlines() if x.startswith("| map:task"))
    row = next(x for x in text.splitlines() if x.startswith("| map1:default"))
    cols = [c.strip() for c in header.strip("|").split("|")]
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[cols.index("decisions blind")] == "3/8"
    (tmp_path / "runs.jsonl").write_text(lines[2] + "\n")
    row = next(x for x in render_report(tmp_path).splitlines() if x.startswith("| map1:default"))
    assert [c.strip() for c in row.strip("|").split("|")][cols.index("decisions blind")] == "-"
