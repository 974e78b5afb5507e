"""Bernstein-curve planner solve time: cold (compiled NLP, no warm start) and warm, on typical requests.

    python benchmarks/bench_bernstein.py [--repeats 15]

"first call" includes compiling the NLP (once per planner and structure);
"cold" re-solves with a compiled NLP and no warm start; "warm" re-solves a
request whose start moved by a few centimetres with the previous primal and
dual solution (``warm_start_init_point=yes``), as when a navigator replans.
Wall and process-CPU medians are both reported: on a shared 2-core machine
the wall time includes waiting for the CPU.  Target: < 50 ms median.
Writes benchmarks/results/bernstein.json.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
from splam_filter.demo import machine_info  # noqa: E402

from splam_filter.bernstein import BernsteinConfig, BernsteinPlanner
from splam_filter.core.types import Goal, OccupancyGrid, PlanningRequest, Pose2D

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "bernstein.json"


def requests() -> dict[str, tuple[Pose2D, Goal, OccupancyGrid | None]]:
    occ = np.zeros((60, 100), dtype=bool)  # 10 m x 6 m room, 0.1 m cells
    occ[20:40, 45:55] = True  # a 1 m x 2 m block in the middle
    room = OccupancyGrid(occ, 0.1, (0.0, 0.0))
    return {
        "straight_free": (Pose2D(1.0, 3.0, 0.0), Goal(6.0, 3.0), None),
        "turn_goal_yaw": (Pose2D(1.0, 1.0, 0.0), Goal(3.0, 3.5, yaw=math.pi / 2), room),
        "around_block": (Pose2D(1.0, 3.0, 0.0), Goal(8.0, 3.0), room),
        "diagonal_past_block": (Pose2D(1.0, 1.0, 0.0), Goal(4.0, 5.0, yaw=math.pi / 2), room),
        "backward_1m": (Pose2D(3.0, 3.0, 0.0), Goal(2.0, 3.3), room),
        "recovery_arc_1m_30deg": (Pose2D(2.0, 1.5, 0.0), Goal(2.0 + math.cos(math.pi / 6), 1.5 + math.sin(math.pi / 6), yaw=math.pi / 6), room),
    }


def timed(fn):
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=15)
    args = ap.parse_args()
    cfg = BernsteinConfig()
    rows = {}
    all_cold, all_warm = [], []
    for name, (start, goal, grid) in requests().items():
        cold_planner = BernsteinPlanner(BernsteinConfig(warm_start=False))
        req = PlanningRequest(start, goal, world=grid)
        plan, first_w, first_c = timed(lambda: cold_planner.plan(req))
        cold_w, cold_c = [], []
        for _ in range(args.repeats):
            _, w, c = timed(lambda: cold_planner.plan(req))
            cold_w.append(w)
            cold_c.append(c)
        warm_planner = BernsteinPlanner(cfg)
        warm_planner.plan(req)
        warm_w, warm_c, warm_used = [], [], []
        for i in range(args.repeats):
            dx = 0.02 * ((i % 3) - 1)
            moved = PlanningRequest(Pose2D(start.x + dx, start.y + 0.01 * ((i % 2) * 2 - 1), start.yaw), goal, world=grid)
            p, w, c = timed(lambda: warm_planner.plan(moved))
            warm_w.append(w)
            warm_c.append(c)
            warm_used.append(bool(p.info["warm_started"]))
        rows[name] = {
            "first_call_ms": first_w * 1e3,
            "cold_median_ms": statistics.median(cold_w) * 1e3,
            "cold_cpu_median_ms": statistics.median(cold_c) * 1e3,
            "warm_median_ms": statistics.median(warm_w) * 1e3,
            "warm_cpu_median_ms": statistics.median(warm_c) * 1e3,
            "warm_fraction_used": sum(warm_used) / len(warm_used),
            "iterations_cold": plan.info["iterations"],
            "attempts_cold": list(plan.info["attempts"]),
            "length_m": plan.trajectory.length_m,
        }
        all_cold += cold_w
        all_warm += warm_w
    summary = {
        "cold_median_ms_all": statistics.median(all_cold) * 1e3,
        "warm_median_ms_all": statistics.median(all_warm) * 1e3,
        "target_ms": 50.0,
    }
    print(f"{'request':24s} {'first':>8s} {'cold':>8s} {'cold cpu':>9s} {'warm':>8s} {'warm cpu':>9s} {'iters':>6s}")
    for name, r in rows.items():
        print(f"{name:24s} {r['first_call_ms']:8.1f} {r['cold_median_ms']:8.1f} {r['cold_cpu_median_ms']:9.1f} "
              f"{r['warm_median_ms']:8.1f} {r['warm_cpu_median_ms']:9.1f} {r['iterations_cold']:6d}")
    print(f"all requests: cold median {summary['cold_median_ms_all']:.1f} ms, warm median {summary['warm_median_ms_all']:.1f} ms "
          f"(target < {summary['target_ms']:.0f} ms)")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    out = {
        "benchmark": "bernstein",
        "config": {k: getattr(cfg, k) for k in cfg.__dataclass_fields__},
        "repeats": args.repeats,
        "machine": machine_info(),
        "requests": rows,
        "summary": summary,
    }
    RESULTS.write_text(json.dumps(out, indent=2, default=str))
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
