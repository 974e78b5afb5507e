"""TEB cycle time, cold and warm (target: warm cycle < 30 ms with 20 poses).

A global Informed RRT* path on a built-in map (map5 when splam_filter.sim is
available, else a synthetic grid) is followed cycle by cycle: each cycle the
robot advances along the previous TEB band and the next ``--horizon`` metres
of the global path seed the band.  Times the whole ``optimize`` call
(obstacle association + IPOPT).  Writes benchmarks/results/teb.json.

    python benchmarks/bench_teb.py [--cycles 30] [--poses 20]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import asdict
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from splam_filter.core.types import Goal, OccupancyGrid, Pose2D, PlanningRequest  # noqa: E402
from splam_filter.planners.informed_rrt import InformedRRTConfig, InformedRRTPlanner  # noqa: E402
from splam_filter.demo import machine_info  # noqa: E402
from splam_filter.teb import TebConfig, TebOptimizer  # noqa: E402


def scenario() -> tuple[str, OccupancyGrid, Pose2D, Goal]:
    try:
        from splam_filter.sim.grid import map_to_grid
        from splam_filter.sim.maps import get_task, load_map

        spec = load_map("map5")
        task = get_task(spec, "default")
        return ("map5", map_to_grid(spec, resolution_m=0.05), Pose2D(task.start_x, task.start_y, task.start_yaw_rad),
                Goal(task.goal_x, task.goal_y, task.goal_tolerance_m))
    except ImportError:
        occ = np.zeros((100, 200), dtype=bool)
        occ[40:60, 90:110] = True
        return "synthetic", OccupancyGrid(occ, 0.1), Pose2D(1.0, 5.0, 0.0), Goal(19.0, 5.0)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cycles", type=int, default=30)
    ap.add_argument("--poses", type=int, default=20)
    ap.add_argument("--horizon", type=float, default=2.5)
    ap.add_argument("--advance", type=int, default=2, help="band poses the robot advances per cycle")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results" / "teb.json"))
    args = ap.parse_args()
    name, grid, start, goal = scenario()
    gplan = InformedRRTPlanner(InformedRRTConfig(max_iterations=40000, stop_at_first_solution=True, isolation="in_process")).plan(
        PlanningRequest(start, goal, world=grid, seed=0))
    G = np.asarray(gplan.trajectory.poses)
    s = gplan.trajectory.arc_length_m()
    cfg = TebConfig(n_poses=args.poses)
    t0 = time.perf_counter()
    opt = TebOptimizer(cfg)
    build_s = time.perf_counter() - t0

    def horizon_from(pose):
        j = int(np.argmin(np.hypot(G[:, 0] - pose[0], G[:, 1] - pose[1])))
        k = int(np.searchsorted(s, s[j] + args.horizon))
        seg = G[j : max(k, j + 1) + 1].copy()
        seg[0] = pose
        return seg

    # cold: a fresh solve (no warm start) at several places along the path
    cold = []
    for j in np.linspace(0, len(G) - 10, 10).astype(int):
        opt.reset()
        t = time.perf_counter()
        r = opt.optimize(horizon_from(G[j]), grid, start_velocity=(0.0, 0.0), stop_at_end=False, warm_start=False)
        cold.append({"call_s": time.perf_counter() - t, "ipopt_s": r.solve_time_s, "iterations": r.iterations, "status": r.status})
    # warm: a receding-horizon run
    opt.reset()
    pose = G[0].copy()
    warm = []
    r = opt.optimize(horizon_from(pose), grid, start_velocity=(0.0, 0.0), stop_at_end=False)
    for c in range(args.cycles):
        pose = r.trajectory.poses[args.advance].copy()
        t = time.perf_counter()
        r = opt.optimize(horizon_from(pose), grid, start_velocity=None, stop_at_end=False, warm_start=True)
        warm.append({"call_s": time.perf_counter() - t, "ipopt_s": r.solve_time_s, "iterations": r.iterations,
                     "status": r.status, "warm": r.warm, "min_clearance_m": r.min_clearance_m})
        if np.hypot(*(pose[:2] - G[-1, :2])) < args.horizon:
            break

    def stats(rows, key):
        v = np.array([r[key] for r in rows]) * 1e3
        return {"mean_ms": float(v.mean()), "median_ms": float(np.median(v)), "p90_ms": float(np.percentile(v, 90)),
                "max_ms": float(v.max())}

    summary = {
        "build_ms": build_s * 1e3,
        "cold_call": stats(cold, "call_s"), "cold_ipopt": stats(cold, "ipopt_s"),
        "warm_call": stats(warm, "call_s"), "warm_ipopt": stats(warm, "ipopt_s"),
        "cold_iterations_mean": float(np.mean([r["iterations"] for r in cold])),
        "warm_iterations_mean": float(np.mean([r["iterations"] for r in warm])),
        "warm_cycles": len(warm),
        "warm_target_met": bool(stats(warm, "call_s")["median_ms"] < 30.0),
        "statuses": sorted({r["status"] for r in cold + warm}),
        "min_clearance_m": float(min(r["min_clearance_m"] for r in warm)),
    }
    print(f"scenario {name}, {args.poses} poses, horizon {args.horizon} m, NLP build {summary['build_ms']:.0f} ms")
    print("            mean [ms]  median [ms]  p90 [ms]  max [ms]  iterations")
    for key, rows in (("cold_call", cold), ("warm_call", warm)):
        st = summary[key]
        it = summary[key.split("_")[0] + "_iterations_mean"]
        print(f"{key:10s} {st['mean_ms']:9.1f} {st['median_ms']:11.1f} {st['p90_ms']:9.1f} {st['max_ms']:9.1f} {it:10.1f}")
    print(f"warm target (< 30 ms median) met: {summary['warm_target_met']}; statuses {summary['statuses']}")
    out = {"summary": summary, "cold": cold, "warm": warm, "config": asdict(cfg), "scenario": name,
           "machine": machine_info()}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
