"""The Table 1 planner's configurations on the planning requests of real navigation runs in ``training``.

    python benchmarks/bench_global_bernstein.py [--tasks default,walk_ne,walk_sw,walk_center] [--seed 0]

1. Collect: naive runs with own SLAM on the ``training`` tasks (never an evaluation map), each judged by a lenient
   rule that stops only on lost tracking (so a run plans for as long as it can), every PlanningRequest kept.
2. Replay every request through ``GlobalBernstein`` with each configuration (receding horizon 3 m or none;
   waypoint spacing 1.0 m or 0.6 m), side by side in this one process: solved / requests, solve time (median,
   max), the planned trajectory's least clearance (median, min) and IPOPT attempts per solved request.

Writes ``benchmarks/results/global_bernstein.json`` (machine, commit, date).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

import splam_filter.experiments.run as run  # noqa: E402
from splam_filter.core.errors import PlanningError  # noqa: E402
from splam_filter.demo import machine_info  # noqa: E402
from splam_filter.experiments.spec import RunSpec  # noqa: E402
from splam_filter.planners._common import DistanceField  # noqa: E402
from splam_filter.planners.global_bernstein import GlobalBernstein, GridPathConfig, GridPathPlanner  # noqa: E402
from splam_filter.slam.failure import FailureConfig  # noqa: E402

OUT = Path(__file__).resolve().parent / "results" / "global_bernstein.json"
LENIENT = FailureConfig(max_step_translation_error_m=1e6, max_step_rotation_error_deg=1e6)
CONFIGS = {"horizon 3 m, spacing 1.0 m (default)": GridPathConfig(),
           "horizon 3 m, spacing 0.6 m": GridPathConfig(min_waypoint_spacing_m=0.6),
           "no horizon, spacing 1.0 m": GridPathConfig(horizon_m=None)}


class _Recorder:
    """Wraps the run's generator stack and keeps every request it is asked to plan."""

    def __init__(self, inner, requests: list) -> None:
        self.inner, self.requests = inner, requests

    def plan(self, request):
        self.requests.append(request)
        return self.inner.plan(request)

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def __repr__(self) -> str:
        return repr(self.inner)


def collect(tasks: list[str], seed: int) -> tuple[list, list[dict]]:
    requests: list = []
    runs = []
    build = run.build_generator

    def recording(spec, hub=None):
        gen, threshold, table = build(spec, hub)
        return _Recorder(gen, requests), threshold, table

    run.build_generator = recording
    try:
        for task in tasks:
            n0 = len(requests)
            rec = run.run_one(RunSpec(map="training", task=task, scorer="naive", slam="own", seed=seed,
                                      max_time_s=120.0), failure=LENIENT)
            runs.append({"task": task, "outcome": rec.outcome, "requests": len(requests) - n0,
                         "path_m": round(rec.path_length_m, 2)})
            print(f"training:{task}: {rec.outcome}, {len(requests) - n0} requests", flush=True)
    finally:
        run.build_generator = build
    return requests, runs


def replay(requests: list, config: GridPathConfig) -> dict:
    gb = GlobalBernstein(global_planner=GridPathPlanner(config))
    times, clear, attempts, solved = [], [], [], 0
    for req in requests:
        gb.local_optimizer.reset_warm_start()
        t = time.perf_counter()
        try:
            plan = gb.plan(req)
        except PlanningError:
            times.append(time.perf_counter() - t)
            continue
        times.append(time.perf_counter() - t)
        solved += 1
        clear.append(float(DistanceField.from_grid(req.world).query(plan.trajectory.poses[:, :2]).min()))
        attempts.append(len(plan.info["attempts"]))
    return {"solved": solved, "requests": len(requests), "solve_s_median": float(np.median(times)),
            "solve_s_max": float(np.max(times)), "clearance_m_median": float(np.median(clear)) if clear else None,
            "clearance_m_min": float(np.min(clear)) if clear else None,
            "attempts_mean": float(np.mean(attempts)) if attempts else None}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", default="default,walk_ne,walk_sw,walk_center")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(OUT))
    args = ap.parse_args(argv)
    machine = machine_info()
    requests, runs = collect(args.tasks.split(","), args.seed)
    results = {}
    for name, cfg in CONFIGS.items():
        results[name] = replay(requests, cfg)
        print(name, results[name], flush=True)
    Path(args.out).write_text(json.dumps({"machine": machine, "runs": runs, "configs": results,
                                          "note": "requests collected with the default configuration"},
                                         indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
