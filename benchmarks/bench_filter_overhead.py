"""Planning time of each planner bare vs wrapped in SlamSafetyFilter when the step is SAFE, measured side by side.

    python benchmarks/bench_filter_overhead.py [--quick] [--scale 1.0]

For every planner (Bernstein warm-started and cold, Ruckig<Bernstein>, Informed RRT* in-process with a fixed iteration
budget, NavStack<InformedRRT*, TEB>, Ruckig over a simple straight-line generator) the same request
(training map's known grid, a 2000-point perception state, so the N3D prediction really runs over
2000 points) is planned alternately bare and through the filter (order swapped every repeat, so drift
and machine load hit both alike).  The filter's scorer is the real ``QTableScorer`` over
``QTable.from_reward_prior()`` (a PRIOR, not a learned table) with a threshold that accepts every step
(``-1e6``, turns beyond 30 deg clipped to the last bin): every decision is SAFE -- asserted -- and the
overhead is the whole pass-through cost (next-step cut, features, N3D over 2000 points, scoring, record).

Reported per planner: median wall time bare and filtered, the ratio of the medians (wall and process
CPU time), and the filter's
own time (``FilterDecision.elapsed_s``, inner generator excluded) as a fraction of the bare median --
the robust estimate when the planner's own time varies from call to call (in-process RRT* continues
one random stream, so every call plans a different tree).  Target: overhead < 5 % when safe.
For context, one vetoed decision with recovery (62 candidates at 2 deg steps up to 30 deg, 2000 points)
is timed too, with and without the recovery arcs' collision check on the grid.

Writes benchmarks/results/filter_overhead.json (not with --quick) with the machine (platform, cpus,
load average before/after, date).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np
from splam_filter.demo import machine_info  # noqa: E402

from splam_filter.bernstein import BernsteinConfig, BernsteinPlanner  # noqa: E402
from splam_filter.core.filter import FilterConfig, SlamSafetyFilter, Verdict  # noqa: E402
from splam_filter.core.qtable import QTable  # noqa: E402
from splam_filter.core.scorers import QTableScorer  # noqa: E402
from splam_filter.core.types import Goal, PlanningRequest, Pose2D  # noqa: E402
from splam_filter.planners.informed_rrt import InformedRRTConfig, InformedRRTPlanner  # noqa: E402
from splam_filter.planners.nav_stack import NavStack, NavStackConfig  # noqa: E402
from splam_filter.planners.ruckig_param import RuckigTimeParametrizer  # noqa: E402
from splam_filter.sim.grid import map_to_grid  # noqa: E402
from splam_filter.sim.maps import load_map  # noqa: E402
from splam_filter.teb import TebConfig, TebOptimizer  # noqa: E402
from splam_filter.testing.fakes import FakeStraightLineGenerator, fake_wall_perception  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "filter_overhead.json"
N_POINTS = 2000
RRT_ITERATIONS = 300
TARGET_OVERHEAD = 0.05


def machine() -> dict:
    return {**machine_info(), "numpy": np.__version__, "cpu_count": os.cpu_count(),
            "omp_num_threads": os.environ.get("OMP_NUM_THREADS")}


def stats_ms(xs) -> dict:
    a = np.asarray(xs, dtype=float) * 1e3
    return {"median_ms": float(np.median(a)), "p10_ms": float(np.percentile(a, 10)), "p90_ms": float(np.percentile(a, 90)),
            "min_ms": float(a.min()), "n": int(a.size)}


def accept_all_filter(inner) -> SlamSafetyFilter:
    """The real scoring path, a threshold that accepts everything: every decision SAFE."""
    return SlamSafetyFilter(inner, QTableScorer(QTable.from_reward_prior(), beyond_range_score=None),
                            FilterConfig(threshold=-1e6))


def side_by_side(name: str, inner, request: PlanningRequest, repeats: int, warmup: int) -> dict:
    filt = accept_all_filter(inner)
    for _ in range(warmup):
        inner.plan(request)
        filt.plan(request)
    bare_w, filt_w, bare_c, filt_c, own = [], [], [], [], []

    def call_bare():
        w, c = time.perf_counter(), time.process_time()
        inner.plan(request)
        bare_c.append(time.process_time() - c)
        bare_w.append(time.perf_counter() - w)

    def call_filtered():
        w, c = time.perf_counter(), time.process_time()
        plan = filt.plan(request)
        filt_c.append(time.process_time() - c)
        filt_w.append(time.perf_counter() - w)
        d = plan.interventions[-1]
        assert d.verdict is Verdict.SAFE, (name, d.verdict, d.reason)
        own.append(d.elapsed_s)

    for i in range(repeats):
        first, second = (call_bare, call_filtered) if i % 2 == 0 else (call_filtered, call_bare)
        first()
        second()
    bare_med, filt_med, own_med = float(np.median(bare_w)), float(np.median(filt_w)), float(np.median(own))
    return {
        "planner": name,
        "stack": repr(filt),
        "repeats": repeats,
        "bare_wall": stats_ms(bare_w),
        "filtered_wall": stats_ms(filt_w),
        "bare_cpu": stats_ms(bare_c),
        "filtered_cpu": stats_ms(filt_c),
        "filter_own_wall": stats_ms(own),
        "overhead_ratio_of_medians": filt_med / bare_med - 1.0,
        "overhead_ratio_cpu_medians": float(np.median(filt_c)) / float(np.median(bare_c)) - 1.0,
        "filter_own_over_bare": own_med / bare_med,
        "meets_target": own_med / bare_med < TARGET_OVERHEAD,
    }


def vetoed_decision(name: str, inner, request: PlanningRequest, config: FilterConfig, repeats: int) -> dict:
    filt = SlamSafetyFilter(inner, QTableScorer(QTable.from_reward_prior()), config)
    filt.plan(request)
    own, whole, inner_t = [], [], []
    d = None
    for _ in range(repeats):
        t = time.perf_counter()
        plan = filt.plan(request)
        whole.append(time.perf_counter() - t)
        d = plan.interventions[-1]
        assert d.verdict is Verdict.VETOED_RECOVERED, (name, d.verdict, d.reason)
        own.append(d.elapsed_s)
        inner_t.append(d.inner_elapsed_s)
    return {"case": name, "n_candidates": len(d.candidates), "n_rejected": len(d.rejected), "n_points": N_POINTS,
            "reason": d.reason, "filter_own_wall": stats_ms(own), "plan_wall": stats_ms(whole),
            "inner_wall": stats_ms(inner_t), "collision_check": config.check_recovery_collisions}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a few repeats each, no JSON (smoke run)")
    ap.add_argument("--scale", type=float, default=1.0, help="multiply every repeat count")
    args = ap.parse_args(argv)
    res: dict = {"machine": machine(), "target_overhead": TARGET_OVERHEAD, "n_points": N_POINTS}

    spec = load_map("training")
    grid = map_to_grid(spec, resolution_m=0.05)
    start = Pose2D(1.0, 2.0, 0.0)  # south of the room, facing the rich east wall 6 m away; a straight 4.5 m run
    perception = fake_wall_perception(start, wall_distance_m=6.0, n_points=N_POINTS, half_width_m=3.0)
    request = PlanningRequest(start, Goal(5.5, 2.0), world=grid, perception=perception, seed=1)

    def reps(n: int) -> int:
        return max(2, int(round((2 if args.quick else n) * args.scale)))

    rrt_cfg = InformedRRTConfig(max_iterations=RRT_ITERATIONS, isolation="in_process", turning_radius_m=0.4)
    cases = [
        ("Bernstein (warm start)", lambda: BernsteinPlanner(BernsteinConfig()), 150, 3),
        ("Bernstein (cold: warm_start=False)", lambda: BernsteinPlanner(BernsteinConfig(warm_start=False)), 40, 2),
        ("Ruckig<Bernstein> (warm start)", lambda: RuckigTimeParametrizer(BernsteinPlanner(BernsteinConfig())), 150, 3),
        (f"InformedRRT* (in-process, {RRT_ITERATIONS} it)", lambda: InformedRRTPlanner(rrt_cfg), 25, 1),
        (f"NavStack<InformedRRT* ({RRT_ITERATIONS} it), TEB>",
         lambda: NavStack(InformedRRTPlanner(rrt_cfg), TebOptimizer(TebConfig(n_poses=20, min_obstacle_dist_m=0.3)),
                          NavStackConfig(horizon_m=2.0)), 20, 1),
        ("Ruckig<FakeStraightLine>", lambda: RuckigTimeParametrizer(FakeStraightLineGenerator()), 300, 10),
    ]
    res["safe"] = []
    for name, make, n, warm in cases:
        r = side_by_side(name, make(), request, reps(n), warm)
        res["safe"].append(r)
        print(f"  {name}: bare {r['bare_wall']['median_ms']:.2f} ms, filtered {r['filtered_wall']['median_ms']:.2f} ms", flush=True)

    # context: one vetoed decision with recovery (62 candidates), 2000 points
    v_start = Pose2D(5.0, 2.0, 0.0)
    v_per = fake_wall_perception(v_start, wall_distance_m=2.0, n_points=N_POINTS, half_width_m=3.0)
    res["vetoed"] = [
        vetoed_decision("FakeStraightLine, no grid (in-place turn of 34 deg)", FakeStraightLineGenerator(),
                        PlanningRequest(Pose2D(0, 0, 0), Goal(3.0, 2.0), perception=fake_wall_perception(n_points=N_POINTS)),
                        FilterConfig(), reps(100)),
        vetoed_decision("Ruckig<Bernstein>, training grid, arcs collision-checked",
                        RuckigTimeParametrizer(BernsteinPlanner(BernsteinConfig())),
                        PlanningRequest(v_start, Goal(5.5, 4.0), world=grid, perception=v_per, seed=1), FilterConfig(), reps(30)),
        vetoed_decision("Ruckig<Bernstein>, training grid, no arc collision check",
                        RuckigTimeParametrizer(BernsteinPlanner(BernsteinConfig())),
                        PlanningRequest(v_start, Goal(5.5, 4.0), world=grid, perception=v_per, seed=1),
                        FilterConfig(check_recovery_collisions=False), reps(30)),
    ]
    res["machine"]["load_avg_after"] = list(os.getloadavg()) if hasattr(os, "getloadavg") else None

    print()
    print(f"SAFE steps, {N_POINTS} points; machine: {os.cpu_count()} cpus, load {res['machine']['load_avg']} -> "
          f"{res['machine']['load_avg_after']}")
    print(f"{'planner':44s} {'bare':>10s} {'filtered':>10s} {'ratio-1':>8s} {'cpu r-1':>8s} {'filter own':>11s} "
          f"{'own/bare':>9s} {'n':>4s}")
    for r in res["safe"]:
        print(f"{r['planner']:44s} {r['bare_wall']['median_ms']:8.2f}ms {r['filtered_wall']['median_ms']:8.2f}ms "
              f"{100 * r['overhead_ratio_of_medians']:+7.1f}% {100 * r['overhead_ratio_cpu_medians']:+7.1f}% "
              f"{r['filter_own_wall']['median_ms']:9.3f}ms "
              f"{100 * r['filter_own_over_bare']:8.2f}% {r['repeats']:4d}")
    print()
    print(f"{'vetoed decision (context)':60s} {'cands':>5s} {'filter own':>11s} {'whole plan':>11s}")
    for r in res["vetoed"]:
        print(f"{r['case']:60s} {r['n_candidates']:5d} {r['filter_own_wall']['median_ms']:9.2f}ms "
              f"{r['plan_wall']['median_ms']:9.2f}ms")
    if not args.quick:
        RESULTS.parent.mkdir(parents=True, exist_ok=True)
        RESULTS.write_text(json.dumps(res, indent=2))
        print(f"wrote {RESULTS.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
