"""Table 1 and Table 2 wall times on this machine, from the eval runs already recorded in ``docs/results/eval``.

    python benchmarks/bench_table_wall_time.py [--quiet-load 2.5]

A full table is 150-270 runs of up to 300 simulated seconds each: too long to time as a benchmark.  Every run
``splam-filter eval`` finishes records its own wall time, simulated time and the machine's load average, so this
reads them: per results folder and per kind of run (SLAM backend x planner) the mean wall time per run and the
simulated seconds per wall second, over the runs recorded on a quiet machine (1-minute load average at most
``--quiet-load`` when the run finished; a shared machine stretches wall times, own SLAM's results do not change).
Then the wall time of each complete table, as an ESTIMATE: its planned runs x the mean wall time per run of that
kind, for 1 worker, and for 2 workers divided by the measured 2-worker speed-up of
``benchmarks/results/eval_scaling.json`` (ORB-SLAM3 runs are paced to the camera rate: the table2 ORB-SLAM3 runs
use 1 worker).  Runs end at their first SLAM failure, so a table whose runs survive longer takes longer: the
estimate holds for runs like the recorded ones.  Writes ``benchmarks/results/table_wall_time.json``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from splam_filter.demo import machine_info  # noqa: E402

EVAL = ROOT / "docs" / "results" / "eval"
OUT = Path(__file__).resolve().parent / "results" / "table_wall_time.json"

#: the planned runs of each table (splam_filter.experiments.named): kind -> runs
TABLES = {
    "table1": {("own", "bernstein"): 3 * 5 * 10, ("orbslam3", "bernstein"): 3 * 2 * 10},
    "table2": {("orbslam3", "navstack"): 3 * 2 * 3 * 15},
}


def kind_stats(records: list[dict], quiet_load: float) -> dict:
    quiet = [r for r in records if r.get("outcome") != "error" and r.get("load_avg") and r["load_avg"][0] <= quiet_load]
    if not quiet:
        return {"runs": len(records), "quiet_runs": 0}
    wall = [float(r["wall_time_s"]) for r in quiet]
    sim = [float(r["sim_time_s"]) for r in quiet]
    return {"runs": len(records), "quiet_runs": len(quiet), "mean_wall_s": statistics.mean(wall),
            "mean_sim_s": statistics.mean(sim), "sim_per_wall": sum(sim) / sum(wall),
            "median_load": statistics.median(r["load_avg"][0] for r in quiet)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quiet-load", type=float, default=2.5)
    a = ap.parse_args()
    folders, pooled = {}, {}
    for runs in sorted(EVAL.glob("*/runs.jsonl")):
        recs = [json.loads(line) for line in runs.read_text().splitlines() if line.strip()]
        by_kind: dict[tuple, list] = {}
        for r in recs:
            by_kind.setdefault((r["slam"], r["planner"]), []).append(r)
        folders[runs.parent.name] = {f"{s}/{p}": kind_stats(rs, a.quiet_load) for (s, p), rs in by_kind.items()}
        for k, rs in by_kind.items():
            pooled.setdefault(k, []).extend(rs)
    kinds = {f"{s}/{p}": kind_stats(rs, a.quiet_load) for (s, p), rs in pooled.items()}
    scaling = ROOT / "benchmarks" / "results" / "eval_scaling.json"
    speedup = json.loads(scaling.read_text()).get("ratio_2_vs_1_workers") if scaling.exists() else None
    estimates = {}
    for table, plan in TABLES.items():
        h1 = 0.0
        missing, parts = [], {}
        for (s, p), n in plan.items():
            st = kinds.get(f"{s}/{p}")
            if not st or not st.get("quiet_runs"):
                missing.append(f"{s}/{p}")
                continue
            parts[f"{s}/{p}"] = {"runs": n, "ESTIMATE_hours_1_worker": n * st["mean_wall_s"] / 3600.0}
            h1 += n * st["mean_wall_s"] / 3600.0
        h2 = None
        if speedup and not missing:
            h2 = sum(n * kinds[f"{s}/{p}"]["mean_wall_s"] / 3600.0 / (1.0 if s == "orbslam3" else speedup)
                     for (s, p), n in plan.items())
        estimates[table] = {"planned_runs": sum(plan.values()), "ESTIMATE_hours_1_worker": None if missing else h1,
                            "ESTIMATE_hours_2_workers": h2, "no_quiet_runs_of": missing, "parts": parts}
    out = {"benchmark": "table_wall_time", "machine": machine_info(), "quiet_load": a.quiet_load,
           "speedup_2_workers": speedup, "kinds": kinds, "estimates": estimates, "folders": folders}
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(out, indent=2))
    for k, st in sorted(kinds.items()):
        if st.get("quiet_runs"):
            print(f"{k}: {st['quiet_runs']} quiet runs of {st['runs']}: {st['mean_wall_s']:.0f} s wall, "
                  f"{st['mean_sim_s']:.0f} s simulated per run (x{st['sim_per_wall']:.2f} real time)")
        else:
            print(f"{k}: {st['runs']} runs, none on a quiet machine")
    for t, e in estimates.items():
        h1, h2 = e["ESTIMATE_hours_1_worker"], e["ESTIMATE_hours_2_workers"]
        print(f"{t}: {e['planned_runs']} runs, ESTIMATE " + ("-" if h1 is None else f"{h1:.1f} h with 1 worker")
              + ("" if h2 is None else f", {h2:.1f} h with 2") + (f" (no quiet runs of {e['no_quiet_runs_of']})"
                                                                    if e["no_quiet_runs_of"] else "")
              + "".join(f"; {k}: {v['runs']} runs, ESTIMATE {v['ESTIMATE_hours_1_worker']:.1f} h with 1 worker"
                        for k, v in e["parts"].items()))
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
