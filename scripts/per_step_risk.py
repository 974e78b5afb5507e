"""The risk a filter leaves: how often a step it accepts still breaks SLAM, and what that means for a whole route.

    python scripts/per_step_risk.py [--eval DIR ...] [--out docs/results/per_step_risk.json]

A filter vetoes the motions it predicts will break SLAM; the ones it accepts still fail at some rate.  Over a
navigation run that rate compounds: a route of N one-metre steps survives with probability about (1 - p)^N if
every step fails independently with p -- more steps (longer routes, recoveries, limit cycles) mean less
survival whatever the filter.  This script puts the two side by side, from files already in the repository:

1. **Per accepted step, random walks** (labelled transitions, nothing re-run): the confusion counts at each
   shipped scorer's threshold in ``docs/results/heldout_map1.json`` (own SLAM, map1: a map the scorers never saw)
   and ``docs/results/orbslam3_transfer.json`` (ORB-SLAM3 in ``training``, the own-SLAM threshold): failures among
   the steps the scorer accepts, with a Wilson 95 % interval, and the survival that rate implies for the length
   of each Table 1 route (``docs/results/route_view.json``, 1 m per step) -- a MODEL (independent steps, a random
   walk's mix of motions), labelled as such, not a measurement of navigation.
2. **Per metre driven, navigation** (``--eval`` folders written by ``splam-filter eval``): per row, the runs'
   SLAM failures per metre driven (the path includes recoveries and the initialisation manoeuvres; a metre is the paper's step,
   so the rate compares with the random walks' per-step one -- a planning cycle does not: an unfiltered planner
   executes more than a metre per cycle), the cycles per run, and where the failing motion came from
   (``RunRecord.failure_decision``).

Output: a JSON file (``--out``) that ``scripts/write_results_md.py`` renders.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import Counter, defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from splam_filter.demo import machine_info  # noqa: E402

RESULTS = ROOT / "docs" / "results"


def wilson(k: int, n: int, z: float = 1.96) -> list[float] | None:
    """Wilson score interval of a proportion k/n (None for n = 0)."""
    if n <= 0:
        return None
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return [round(max(0.0, c - h), 4), round(min(1.0, c + h), 4)]


def accepted_risk(confusion: dict) -> dict:
    """Failures among the steps a scorer accepts (``fp_unsafe_accepted`` of ``tp + fp``), from one confusion entry."""
    acc = int(confusion["tp_safe_accepted"]) + int(confusion["fp_unsafe_accepted"])
    fail = int(confusion["fp_unsafe_accepted"])
    vetoed = int(confusion["tn_unsafe_vetoed"]) + int(confusion["fn_safe_vetoed"])
    return {"threshold": confusion.get("threshold"), "accepted_steps": acc, "accepted_failures": fail,
            "failure_rate_accepted": round(fail / acc, 4) if acc else None, "wilson95": wilson(fail, acc),
            "vetoed_steps": vetoed, "vetoed_failures": int(confusion["tn_unsafe_vetoed"]),
            "failure_rate_vetoed": round(int(confusion["tn_unsafe_vetoed"]) / vetoed, 4) if vetoed else None}


def survival(p: float | None, steps: float) -> float | None:
    return None if p is None else round((1.0 - p) ** steps, 3)


def random_walk_section(routes: dict[str, float]) -> list[dict]:
    rows = []
    held = json.loads((RESULTS / "heldout_map1.json").read_text()) if (RESULTS / "heldout_map1.json").exists() else None
    if held:
        n = held["failure_rates"]["held_out_map"]
        bare = {"accepted_steps": n["steps"], "accepted_failures": n["failures"], "failure_rate_accepted": n["rate"],
                "wilson95": n["rate_wilson95"]}
        rows.append({"data": "own SLAM, random walks in map1 (held out)", "file": "docs/results/heldout_map1.json",
                     "commit": held.get("commit"), "scorer": "naive (every step)", **bare})
        for sc, cf in held["at_shipped_threshold"]["held_out_map"].items():
            rows.append({"data": "own SLAM, random walks in map1 (held out)", "file": "docs/results/heldout_map1.json",
                         "commit": held.get("commit"), "scorer": sc, **accepted_risk(cf)})
    orb = json.loads((RESULTS / "orbslam3_transfer.json").read_text()) if (RESULTS / "orbslam3_transfer.json").exists() else None
    if orb:
        n = orb["failure_rates"]["orbslam3"]
        rows.append({"data": "ORB-SLAM3, random walks in training", "file": "docs/results/orbslam3_transfer.json",
                     "commit": orb.get("commit"), "scorer": "naive (every step)", "accepted_steps": n["steps"],
                     "accepted_failures": n["failures"], "failure_rate_accepted": n["rate"],
                     "wilson95": n["rate_wilson95"]})
        rows.append({"data": "ORB-SLAM3, random walks in training", "file": "docs/results/orbslam3_transfer.json",
                     "commit": orb.get("commit"), "scorer": "q (own-SLAM threshold)",
                     **accepted_risk(orb["threshold"]["own_threshold_on_these"])})
    for r in rows:
        r["implied_route_survival"] = {m: survival(r["failure_rate_accepted"], L) for m, L in routes.items()}
    return rows


def navigation_section(folder: Path) -> dict:
    runs = [json.loads(x) for x in (folder / "runs.jsonl").read_text().splitlines() if x.strip()]
    rows: dict[str, list[dict]] = defaultdict(list)
    for r in runs:
        rows[f"{r['map']}:{r['task']} {r['planner']} {r['slam']} {r['variant']} {r['scorer']}"].append(r)
    out = []
    for k in sorted(rows):
        rs = [r for r in rows[k] if r.get("outcome") != "error"]
        cycles = sum(int(r.get("cycles") or 0) for r in rs)
        metres = sum(float(r.get("path_length_m") or 0.0) for r in rs)
        fails = sum(1 for r in rs if r.get("failure_reason"))
        out.append({"row": k, "runs": len(rs), "successes": sum(bool(r.get("success")) for r in rs),
                    "cycles": cycles, "cycles_per_run": round(cycles / len(rs), 1) if rs else None,
                    "path_m": round(metres, 1), "path_m_per_run": round(metres / len(rs), 1) if rs else None,
                    "slam_failures": fails, "failures_per_metre": round(fails / metres, 4) if metres else None,
                    "recoveries_per_run": round(sum(int(r.get("recoveries") or 0) for r in rs) / len(rs), 1) if rs else None,
                    "failing_motion": dict(sorted(Counter(r["failure_decision"] for r in rs
                                                          if r.get("failure_decision")).items())),
                    "commits": sorted({str(r.get("git_commit")) for r in rs})})
    return {"folder": str(folder.resolve().relative_to(ROOT)) if folder.resolve().is_relative_to(ROOT) else str(folder),
            "rows": out}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--eval", action="append", default=[], help="an eval results folder (repeatable)")
    ap.add_argument("--out", default=str(RESULTS / "per_step_risk.json"))
    a = ap.parse_args(argv)
    rv = json.loads((RESULTS / "route_view.json").read_text())
    routes = {r["map"]: float(r["path_length_m"]) for r in rv["routes"] if r["map"] in ("map1", "map2", "map3")}
    rep = {"script": "scripts/per_step_risk.py", "machine": machine_info(),
           "route_length_m": routes, "model": "survival = (1 - p)^(route length / 1 m): independent 1 m steps",
           "random_walks": random_walk_section(routes), "navigation": [navigation_section(Path(d)) for d in a.eval]}
    Path(a.out).write_text(json.dumps(rep, indent=1))
    for r in rep["random_walks"]:
        print(f"{r['data']:42s} {r['scorer']:24s} accepted {r['accepted_steps']:4d} failed {r['accepted_failures']:3d} "
              f"p={r['failure_rate_accepted']} {r['wilson95']} survival {r['implied_route_survival']}")
    for nav in rep["navigation"]:
        for r in nav["rows"]:
            print(f"{r['row']:45s} {r['runs']} runs, {r['path_m_per_run']} m/run, {r['failures_per_metre']} "
                  f"failures/m, {r['cycles_per_run']} cycles/run, failing motion {r['failing_motion']}")
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
