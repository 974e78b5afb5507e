"""scripts/metric_window_study.py: per-window totals of paired runs (the runs themselves are eval runs)."""


def test_summarise_counts_per_window(load_script):
    mod = load_script("metric_window_study")
    assert mod.parse_window("none") is None and mod.parse_window("3") == 3.0
    recs = [
        {"window": None, "success": False, "outcome": "slam_failed", "failure_time_s": 40.0, "sim_time_s": 40.0,
         "verdicts": {"safe": 2, "unscored": 6}, "vetoes": 1},
        {"window": None, "success": True, "outcome": "reached", "failure_time_s": None, "sim_time_s": 80.0,
         "verdicts": {"safe": 8}, "vetoes": 0},
        {"window": 3.0, "success": True, "outcome": "reached", "failure_time_s": None, "sim_time_s": 90.0,
         "verdicts": {"safe": 9, "unscored": 1}, "vetoes": 2},
    ]
    s = mod.summarise(recs)
    assert s["none"] == {"runs": 2, "successes": 1, "outcomes": {"slam_failed": 1, "reached": 1}, "unscored": 6,
                         "decisions": 16, "vetoes": 1, "mean_alive_s": 60.0, "unscored_fraction": 0.375}
    assert s["3"]["successes"] == 1 and s["3"]["unscored_fraction"] == 0.1
