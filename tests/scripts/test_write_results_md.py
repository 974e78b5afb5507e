"""scripts/write_results_md.py: the paired table of one change on the same runs (paired_changes_section)."""

import json


def _folder(root, name, runs):
    d = root / "docs" / "results" / "eval" / name
    d.mkdir(parents=True)
    (d / "config.json").write_text("{}")
    (d / "runs.jsonl").write_text("".join(json.dumps(r) + "\n" for r in runs))


def _run(seed, *, success=False, reached=None, failed_at=None, sim=100.0, decision=None, blind=0):
    return {"map": "map1", "scorer": "n3d", "seed": seed, "success": success,
            "outcome": "reached" if (reached if reached is not None else success) else "slam_failed",
            "failure_time_s": failed_at, "sim_time_s": sim, "failure_decision": decision,
            "blind_cycles": {"metric_frame_untrusted": blind} if blind else {}}


def test_paired_changes_pair_by_map_scorer_and_seed_and_count_what_changed(load_script, tmp_path, monkeypatch):
    m = load_script("write_results_md")
    monkeypatch.setattr(m, "REPO", tmp_path)
    monkeypatch.setattr(m, "PAIRED_CHANGES", (("change X", "before", "after", ("n3d",), "what X does"),))
    _folder(tmp_path, "before", [_run(0, failed_at=50.0, decision="unscored", blind=2),
                                 _run(1, failed_at=30.0), _run(2, success=True, sim=90.0), _run(3, failed_at=40.0),
                                 _run(9, failed_at=10.0)])  # seed 9: not in "after", not paired
    _folder(tmp_path, "after", [_run(0, success=True, sim=120.0),  # failed before, no failure after: longer
                                _run(1, failed_at=20.0),  # died sooner
                                _run(2, reached=True, sim=80.0),  # reached by belief, missed by truth, no failure
                                _run(3, failed_at=40.2)])  # within half a second: the same
    lines = []
    m.paired_changes_section(lines)
    row = next(x for x in lines if x.startswith("| change X"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[1:] == ["n3d", "4", "1 -> 1 (1.00)", "1 -> 2", "52 -> 65", "1 / 2 / 1 (1.00)", "1 -> 0", "2 -> 0"]
    assert "* change X: what X does." in lines


def test_paired_changes_skip_a_change_whose_folders_are_missing(load_script, tmp_path, monkeypatch):
    m = load_script("write_results_md")
    monkeypatch.setattr(m, "REPO", tmp_path)
    monkeypatch.setattr(m, "PAIRED_CHANGES", (("change X", "before", "after", ("n3d",), "x"),))
    _folder(tmp_path, "before", [_run(0)])
    lines = []
    m.paired_changes_section(lines)
    assert lines == []


def test_belief_at_goal_counts_reached_runs_the_truth_puts_in_the_goal(load_script, tmp_path, monkeypatch):
    m = load_script("write_results_md")
    monkeypatch.setattr(m, "REPO", tmp_path)
    runs = [_run(0, success=True), _run(1, reached=True), _run(2, reached=True), _run(3, failed_at=5.0)]
    for r, err in zip(runs, (0.1, 0.4, 0.35, 6.0)):
        r["final_error_m"] = err
    _folder(tmp_path, "t_a", runs)
    lines = []
    m.belief_at_goal_section(lines, "t_*")
    assert "| map1 | 4 | 3 | 1 | 0.35-0.40 (median 0.40) |" in lines
