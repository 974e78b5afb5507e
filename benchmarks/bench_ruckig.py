"""Ruckig time parametrisation of a 100-waypoint path.

    python benchmarks/bench_ruckig.py [--repeats 300]

Cases: a straight 100-point line (one ruckig call), a 100-point winding path
without a curvature cap, the same with a lateral-acceleration cap in
"pieces" and "global" mode, and a 100-point path with two cusps.  Times
``RuckigTimeParametrizer.parametrize`` (ruckig calls + vectorised sampling +
Trajectory validation).  Target: < 1 ms median for the uncapped 100-waypoint
path.  Writes benchmarks/results/ruckig.json.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import time
from pathlib import Path

import numpy as np

from splam_filter.demo import machine_info
from splam_filter.planners.ruckig_param import RuckigConfig, RuckigTimeParametrizer

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "ruckig.json"


def paths() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    n = 100
    line = np.column_stack([np.linspace(0, 10, n), np.zeros(n), np.zeros(n)])
    s = np.linspace(0, 10, n)
    xy = np.column_stack([s, 0.8 * np.sin(s)])
    yaw = np.arctan2(np.gradient(xy[:, 1]), np.gradient(xy[:, 0]))
    wind = np.column_stack([xy, yaw])
    d = np.ones(n, int)
    cusp = line.copy()
    cusp[34:67, 0] = cusp[33, 0] - (cusp[34:67, 0] - cusp[33, 0])
    cusp[67:, 0] = cusp[66, 0] + (cusp[67:, 0] - cusp[66, 0])
    dc = np.ones(n, int)
    dc[33:66] = -1
    return {"line_100": (line, d), "winding_100": (wind, d), "cusps_100": (cusp, dc)}


def bench(r: RuckigTimeParametrizer, P, d, repeats: int) -> dict:
    r.parametrize(P, d)
    ts = []
    for _ in range(repeats):
        t = time.perf_counter()
        tr = r.parametrize(P, d)
        ts.append(time.perf_counter() - t)
    return {"median_ms": statistics.median(ts) * 1e3, "p90_ms": float(np.percentile(ts, 90)) * 1e3,
            "samples": len(tr), "duration_s": tr.duration_s}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=300)
    args = ap.parse_args()
    ps = paths()
    configs = {
        "default": RuckigConfig(),
        "lat_cap_pieces": RuckigConfig(lateral_accel_max_mps2=0.05, curvature_mode="pieces"),
        "lat_cap_global": RuckigConfig(lateral_accel_max_mps2=0.05, curvature_mode="global"),
    }
    rows = {}
    for pname, (P, d) in ps.items():
        for cname, cfg in configs.items():
            if pname != "winding_100" and cname != "default":
                continue
            rows[f"{pname}/{cname}"] = bench(RuckigTimeParametrizer(config=cfg), P, d, args.repeats)
    print(f"{'case':32s} {'median ms':>10s} {'p90 ms':>8s} {'samples':>8s} {'duration s':>11s}")
    for k, r in rows.items():
        print(f"{k:32s} {r['median_ms']:10.3f} {r['p90_ms']:8.3f} {r['samples']:8d} {r['duration_s']:11.2f}")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    out = {
        "benchmark": "ruckig",
        "configs": {k: {f: getattr(c, f) for f in c.__dataclass_fields__} for k, c in configs.items()},
        "repeats": args.repeats,
        "target_ms": 1.0,
        "machine": machine_info(),  # commit, date, load (other jobs on a shared machine slow it)
        "cases": rows,
    }
    RESULTS.write_text(json.dumps(out, indent=2, default=str))
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
