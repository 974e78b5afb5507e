"""Informed RRT* vs plain RRT* at the same iteration budget (Reeds-Shepp, OMPL 2).

For each grid (the built-in maps map5, map6, map7 when splam_filter.sim is
available, else synthetic grids) draw random valid start/goal pairs and plan
with both planners, same seed, same budget.  Reports success rate (exact
solutions only), path cost and planning time.  Writes benchmarks/results/rrt.json.

    python benchmarks/bench_rrt.py [--pairs 6] [--iterations 1500]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from dataclasses import asdict
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from splam_filter.core.errors import PlanningError  # noqa: E402
from splam_filter.core.types import Goal, OccupancyGrid, Pose2D, PlanningRequest  # noqa: E402
from splam_filter.planners._common import DistanceField  # noqa: E402
from splam_filter.planners.informed_rrt import InformedRRTConfig, InformedRRTPlanner  # noqa: E402


def grids() -> dict[str, OccupancyGrid]:
    try:
        from splam_filter.sim.grid import map_to_grid
        from splam_filter.sim.maps import load_map

        return {name: map_to_grid(load_map(name), resolution_m=0.05) for name in ("map5", "map6", "map7")}
    except ImportError:
        rng = np.random.default_rng(0)
        out = {}
        for k in range(3):
            occ = np.zeros((200, 200), dtype=bool)
            occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
            for _ in range(12):
                r, c = rng.integers(10, 180, 2)
                occ[r : r + rng.integers(5, 30), c : c + rng.integers(5, 30)] = True
            out[f"synthetic{k}"] = OccupancyGrid(occ, 0.1)
        return out


def sample_pairs(grid: OccupancyGrid, n: int, rng: np.random.Generator, clearance_m: float, min_sep_m: float):
    field = DistanceField.from_grid(grid)
    x0, x1, y0, y1 = grid.extent_xy
    pairs = []
    while len(pairs) < n:
        p = rng.uniform([x0, y0], [x1, y1], size=(2, 2))
        if field.query(p).min() < clearance_m or np.hypot(*(p[0] - p[1])) < min_sep_m:
            continue
        pairs.append((Pose2D(p[0, 0], p[0, 1], float(rng.uniform(-math.pi, math.pi))), Goal(p[1, 0], p[1, 1], tolerance_m=0.3)))
    return pairs


def _machine() -> dict:
    try:
        from splam_filter.demo import machine_info

        return machine_info()  # commit, date, platform, load
    except ImportError:  # the sim extra is absent
        return {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--pairs", type=int, default=6)
    ap.add_argument("--iterations", type=int, default=1500)
    ap.add_argument("--out", default=str(Path(__file__).resolve().parent / "results" / "rrt.json"))
    args = ap.parse_args()
    from splam_filter.core.robot import ROBOT_RADIUS_M

    base = InformedRRTConfig(max_iterations=args.iterations, turning_radius_m=0.5, robot_radius_m=ROBOT_RADIUS_M,
                             isolation="process")
    planners = {
        "informed_rrtstar": InformedRRTPlanner(base),
        "rrtstar": InformedRRTPlanner(InformedRRTConfig(**{**asdict(base), "planner": "rrtstar"})),
    }
    rng = np.random.default_rng(12345)
    rows = []
    for gname, grid in grids().items():
        for i, (start, goal) in enumerate(sample_pairs(grid, args.pairs, rng, clearance_m=0.35, min_sep_m=6.0)):
            for pname, planner in planners.items():
                req = PlanningRequest(start, goal, world=grid, seed=i)
                t0 = time.perf_counter()
                try:
                    plan = planner.plan(req)
                    ok, cost, solve = True, float(plan.info["cost_m"]), float(plan.info["solve_time_s"])
                    err = ""
                except PlanningError as e:
                    ok, cost, solve, err = False, math.nan, math.nan, type(e).__name__
                rows.append({"grid": gname, "pair": i, "planner": pname, "success": ok, "cost_m": cost,
                             "solve_time_s": solve, "wall_time_s": time.perf_counter() - t0, "error": err,
                             "straight_line_m": math.hypot(goal.x - start.x, goal.y - start.y)})
                print(f"{gname:10s} pair {i} {pname:17s} ok={ok!s:5s} cost={cost:7.2f} t={rows[-1]['wall_time_s']:.2f}s {err}")
    summary = {}
    for pname in planners:
        rs = [r for r in rows if r["planner"] == pname]
        succ = [r for r in rs if r["success"]]
        summary[pname] = {
            "success_rate": len(succ) / len(rs),
            "mean_cost_m": float(np.mean([r["cost_m"] for r in succ])) if succ else math.nan,
            "mean_solve_time_s": float(np.mean([r["solve_time_s"] for r in succ])) if succ else math.nan,
        }
    both = [(a, b) for a in rows for b in rows if a["planner"] == "informed_rrtstar" and b["planner"] == "rrtstar"
            and a["grid"] == b["grid"] and a["pair"] == b["pair"] and a["success"] and b["success"]]
    if both:
        summary["cost_ratio_informed_over_plain"] = float(np.mean([a["cost_m"] / b["cost_m"] for a, b in both]))
        summary["pairs_both_solved"] = len(both)
    print("\nplanner            success  mean cost [m]  mean solve [s]")
    for pname in planners:
        s = summary[pname]
        print(f"{pname:17s}  {s['success_rate']:6.2f}  {s['mean_cost_m']:12.2f}  {s['mean_solve_time_s']:12.2f}")
    if both:
        print(f"cost ratio informed/plain over {len(both)} pairs solved by both: {summary['cost_ratio_informed_over_plain']:.3f}")
    out = {"summary": summary, "rows": rows, "config": asdict(base), "iterations": args.iterations,
           "machine": _machine()}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
