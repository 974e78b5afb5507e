"""SlamSafetyFilter latency: one vetoed decision (58 / 62 recovery candidates, 2000 map points) and the
pass-through overhead of a safe step, over a cheap fake inner generator and over real planners.

    python benchmarks/bench_filter.py [--repeats 300] [--quick]

"decision" is the filter's own time (``FilterDecision.elapsed_s``: next-step cut, features and N3D
prediction, scoring, recovery arcs, choice, splice), the inner generator's time excluded; "plan" is the
whole ``plan()`` call.  Wall and process-CPU times are both reported: on a shared 2-core machine the
wall time includes waiting for the CPU.  Targets: decision < 2 ms with 58 candidates and 2000 points;
pass-through overhead tiny next to any real planner.  Writes benchmarks/results/filter.json.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

from splam_filter.core.features import predict_n3d, world_from_cameras
from splam_filter.core.filter import FilterConfig, SlamSafetyFilter, Verdict
from splam_filter.demo import machine_info  # noqa: E402
from splam_filter.core.qtable import QTable
from splam_filter.core.recovery import RecoveryConfig, recovery_set
from splam_filter.core.scorers import QTableScorer
from splam_filter.core.types import Goal, OccupancyGrid, PlanningRequest, Pose2D
from splam_filter.testing.fakes import FakeStraightLineGenerator, fake_wall_perception

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "filter.json"


def stats_us(xs) -> dict:
    a = np.asarray(xs) * 1e6
    return {"median_us": float(np.median(a)), "p95_us": float(np.percentile(a, 95)), "min_us": float(a.min()), "n": int(a.size)}


def timed(fn, repeats: int, warmup: int = 10):
    for _ in range(warmup):
        fn()
    wall, cpu, outs = [], [], []
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        outs.append(fn())
        cpu.append(time.process_time() - c)
        wall.append(time.perf_counter() - w)
    return wall, cpu, outs


def decision_bench(n_candidates_deg: float, n_points: int, repeats: int) -> dict:
    per = fake_wall_perception(n_points=n_points)
    cfg = FilterConfig(recovery=RecoveryConfig(max_deviation_rad=math.radians(n_candidates_deg)))
    f = SlamSafetyFilter(FakeStraightLineGenerator(), QTableScorer(QTable.from_reward_prior()), cfg)
    req = PlanningRequest(Pose2D(0.0, 0.0, 0.0), Goal(3.0, 2.0), perception=per)  # turns 34 deg in place: vetoed
    wall, cpu, plans = timed(lambda: f.plan(req), repeats)
    d = plans[-1].interventions[-1]
    assert d.verdict is Verdict.VETOED_RECOVERED, d.verdict
    own = [p.interventions[-1].elapsed_s for p in plans]
    inner = [p.interventions[-1].inner_elapsed_s for p in plans]
    return {
        "n_candidates": len(d.candidates), "n_points": n_points,
        "decision_wall": stats_us(own), "plan_wall": stats_us(wall), "plan_cpu": stats_us(cpu),
        "inner_wall": stats_us(inner),
    }


def component_bench(repeats: int) -> dict:
    per = fake_wall_perception(n_points=2000)
    rc = RecoveryConfig(max_deviation_rad=math.radians(28))
    rs = recovery_set(Pose2D(0, 0, 0), rc)
    W = world_from_cameras(np.array([c.trajectory.poses[-1] for c in rs.candidates]), per.camera)
    w1, _, _ = timed(lambda: predict_n3d(per.points_world, W, per.camera), repeats)
    w2, _, _ = timed(lambda: recovery_set(Pose2D(0, 0, 0), rc), repeats)
    return {"predict_n3d_58x2000": stats_us(w1), "recovery_set_58": stats_us(w2)}


def passthrough_bench(name: str, inner, req: PlanningRequest, repeats: int) -> dict:
    f = SlamSafetyFilter(inner, QTableScorer(QTable.from_reward_prior()))
    p = f.plan(req)
    assert p.interventions[-1].verdict is Verdict.SAFE, (name, p.interventions[-1].verdict, p.interventions[-1].reason)
    # interleave bare and filtered calls so machine load hits both alike
    bare, filt, own = [], [], []
    for _ in range(repeats):
        t = time.perf_counter()
        inner.plan(req)
        bare.append(time.perf_counter() - t)
        t = time.perf_counter()
        out = f.plan(req)
        filt.append(time.perf_counter() - t)
        own.append(out.interventions[-1].elapsed_s)
    b, fl = float(np.median(bare)), float(np.median(filt))
    return {"inner": name, "bare_wall": stats_us(bare), "filtered_wall": stats_us(filt), "filter_own_wall": stats_us(own),
            "overhead_ratio_median": fl / b, "overhead_us_median": float(np.median(own)) * 1e6}


def real_planners(quick: bool):
    out = []
    occ = np.zeros((60, 80), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    grid = OccupancyGrid(occ, 0.1)
    per = fake_wall_perception(Pose2D(2.0, 3.0, 0.0), wall_distance_m=3.5, half_width_m=2.5)
    req = PlanningRequest(Pose2D(2.0, 3.0, 0.0), Goal(5.5, 3.0), world=grid, perception=per, seed=1)
    try:
        from splam_filter.bernstein import BernsteinConfig, BernsteinPlanner
        from splam_filter.planners.ruckig_param import RuckigTimeParametrizer

        out.append(("Ruckig<Bernstein> (warm)", RuckigTimeParametrizer(BernsteinPlanner(BernsteinConfig())), req,
                    5 if quick else 30))
    except ImportError as e:  # planners written in parallel may be absent
        print(f"skipping Bernstein: {e}")
    try:
        from splam_filter.planners.informed_rrt import InformedRRTConfig, InformedRRTPlanner

        out.append(("InformedRRT* (in-process, 300 it)",
                    InformedRRTPlanner(InformedRRTConfig(max_iterations=300, isolation="in_process")), req,
                    3 if quick else 10))
    except ImportError as e:
        print(f"skipping InformedRRT*: {e}")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=300)
    ap.add_argument("--quick", action="store_true", help="tiny budget (smoke test)")
    args = ap.parse_args()
    n = 20 if args.quick else args.repeats
    res: dict = {"machine": machine_info()}  # commit, date, platform, python, cpus, load
    res["decision_58"] = decision_bench(28.0, 2000, n)
    res["decision_62"] = decision_bench(30.0, 2000, n)
    res["components"] = component_bench(n)
    per = fake_wall_perception(n_points=2000)
    cheap = PlanningRequest(Pose2D(0.0, 0.0, 0.0), Goal(2.5, 0.0), perception=per)
    res["passthrough"] = [passthrough_bench("FakeStraightLine", FakeStraightLineGenerator(), cheap, n)]
    for name, gen, req, reps in real_planners(args.quick):
        res["passthrough"].append(passthrough_bench(name, gen, req, reps))
    res["load_avg_after"] = os.getloadavg() if hasattr(os, "getloadavg") else None

    print(f"{'case':48s} {'median':>10s} {'p95':>10s}")
    for key in ("decision_58", "decision_62"):
        r = res[key]
        print(f"{key + ' decision (own, wall)':48s} {r['decision_wall']['median_us']:8.0f}us {r['decision_wall']['p95_us']:8.0f}us")
        print(f"{key + ' plan() (cpu, incl. 2 inner calls)':48s} {r['plan_cpu']['median_us']:8.0f}us {r['plan_cpu']['p95_us']:8.0f}us")
    for k, v in res["components"].items():
        print(f"{k:48s} {v['median_us']:8.0f}us {v['p95_us']:8.0f}us")
    for r in res["passthrough"]:
        print(f"{'pass-through over ' + r['inner']:48s} +{r['overhead_us_median']:7.0f}us  x{r['overhead_ratio_median']:.3f} "
              f"(bare {r['bare_wall']['median_us'] / 1e3:.2f} ms)")
    if not args.quick:
        RESULTS.parent.mkdir(parents=True, exist_ok=True)
        RESULTS.write_text(json.dumps(res, indent=2))
        print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
