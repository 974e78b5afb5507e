"""Scan matching against the known map: accuracy and latency on the built-in maps with the simulator's range sensor.

    python benchmarks/bench_scan_match.py [--poses 200] [--maps map1,map2,map3] [--quick]

Per map: ``--poses`` seeded random free poses (at least 0.3 m from any wall or box), each scanned by the real
:class:`~splam_filter.sim.sensors.RangeSensor` (MuJoCo ray casting, 360 rays, 6 m) and matched by
:class:`~splam_filter.planners.scan_match.ScanMatcher` from a belief off by N(0, 0.3 m) per axis and N(0, 3 deg) --
about the belief's error where Table 1 runs end.  Reported: the share accepted, the position / heading error before
and after (accepted matches; a refused one keeps the belief), and the match's wall time (median, p95).  Writes
``benchmarks/results/scan_match.json`` (machine: commit, date, load, package versions).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from splam_filter.core.types import Pose2D  # noqa: E402
from splam_filter.demo import machine_info  # noqa: E402
from splam_filter.planners.scan_match import ScanMatcher  # noqa: E402
from splam_filter.sim.grid import map_to_grid  # noqa: E402
from splam_filter.sim.maps import load_map  # noqa: E402
from splam_filter.sim.sensors import RangeSensor  # noqa: E402
from splam_filter.sim.world import World  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def run_map(name: str, n: int, seed: int) -> dict:
    spec = load_map(name)
    grid = map_to_grid(spec)
    clear = map_to_grid(spec, inflate_m=0.3)
    rng = np.random.default_rng(seed)
    before, after, yaw_before, yaw_after, times, accepted, statuses = [], [], [], [], [], 0, {}
    with World.from_spec(spec) as world:
        sensor = RangeSensor(world)
        matcher = ScanMatcher(grid)
        for _ in range(n):
            while True:
                p = Pose2D(rng.uniform(0.3, spec.size_x_m - 0.3), rng.uniform(0.3, spec.size_y_m - 0.3),
                           rng.uniform(-math.pi, math.pi))
                if not clear.is_occupied(np.array([[p.x, p.y]]))[0]:
                    break
            scan = sensor.scan(p, rng)
            b = Pose2D(p.x + rng.normal(0, 0.3), p.y + rng.normal(0, 0.3), p.yaw + math.radians(rng.normal(0, 3.0)))
            t0 = time.perf_counter()
            res = matcher.match(b, scan.angles_rad, scan.ranges_m)
            times.append(time.perf_counter() - t0)
            statuses[res.status.value] = statuses.get(res.status.value, 0) + 1
            before.append(math.hypot(b.x - p.x, b.y - p.y))
            yaw_before.append(abs(math.degrees(math.remainder(b.yaw - p.yaw, 2 * math.pi))))
            q = res.pose
            after.append(math.hypot(q.x - p.x, q.y - p.y))
            yaw_after.append(abs(math.degrees(math.remainder(q.yaw - p.yaw, 2 * math.pi))))
            accepted += res.accepted
    med = lambda a: round(float(np.median(a)), 4)  # noqa: E731
    return {"poses": n, "statuses": statuses, "accepted_share": round(accepted / n, 3),
            "position_error_m": {"before_median": med(before), "after_median": med(after),
                                 "after_p95": round(float(np.percentile(after, 95)), 4)},
            "heading_error_deg": {"before_median": med(yaw_before), "after_median": med(yaw_after)},
            "match_ms": {"median": round(1e3 * float(np.median(times)), 3),
                         "p95": round(1e3 * float(np.percentile(times, 95)), 3)}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--poses", type=int, default=200)
    ap.add_argument("--maps", default="map1,map2,map3")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quick", action="store_true", help="10 poses on one map (smoke test), no result file")
    args = ap.parse_args()
    maps = ["map1"] if args.quick else [m for m in args.maps.split(",") if m]
    n = 10 if args.quick else args.poses
    res = {"machine": machine_info(),  # commit, date, platform, python, cpus, load, package versions
           "belief_offset": "N(0, 0.3 m) per axis, N(0, 3 deg)", "maps": {}}
    for i, m in enumerate(maps):
        res["maps"][m] = r = run_map(m, n, args.seed + i)
        pe, he = r["position_error_m"], r["heading_error_deg"]
        print(f"{m}: {r['accepted_share']:.0%} accepted {r['statuses']}; position {pe['before_median']:.3f} -> "
              f"{pe['after_median']:.3f} m (p95 {pe['after_p95']:.3f}), heading {he['before_median']:.2f} -> "
              f"{he['after_median']:.2f} deg; {r['match_ms']['median']:.2f} ms median, {r['match_ms']['p95']:.2f} p95")
    if not args.quick:
        out = ROOT / "benchmarks" / "results" / "scan_match.json"
        out.write_text(json.dumps(res, indent=1) + "\n")
        print(f"wrote {out}")


if __name__ == "__main__":
    main()
