"""benchmarks/bench_table_wall_time.py: per-kind wall time from recorded runs, quiet runs only."""

import importlib.util
from pathlib import Path

BENCH = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_table_wall_time.py"


def test_kind_stats_uses_only_runs_finished_on_a_quiet_machine():
    spec = importlib.util.spec_from_file_location("bench_table_wall_time", BENCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    recs = [{"outcome": "slam_failed", "wall_time_s": 40.0, "sim_time_s": 60.0, "load_avg": [1.0, 1.0, 1.0]},
            {"outcome": "reached", "wall_time_s": 80.0, "sim_time_s": 120.0, "load_avg": [2.0, 1.0, 1.0]},
            {"outcome": "reached", "wall_time_s": 500.0, "sim_time_s": 120.0, "load_avg": [6.0, 5.0, 4.0]},  # loaded
            {"outcome": "error", "wall_time_s": 1.0, "sim_time_s": None, "load_avg": [1.0, 1.0, 1.0]},
            {"outcome": "reached", "wall_time_s": 70.0, "sim_time_s": 120.0, "load_avg": None}]  # before it was recorded
    st = mod.kind_stats(recs, quiet_load=2.5)
    assert st["runs"] == 5 and st["quiet_runs"] == 2
    assert st["mean_wall_s"] == 60.0 and st["mean_sim_s"] == 90.0 and st["sim_per_wall"] == 1.5
    assert mod.kind_stats(recs[2:3], quiet_load=2.5) == {"runs": 1, "quiet_runs": 0}
