"""Runs per hour of the same short evaluation with 1 and 2 worker processes (and Ray with 2 CPUs), side by side.

The evaluation: ``--runs`` real runs shaped like ``eval --quick`` (map1, naive and q alternating, own SLAM,
fast camera, no ``.rrd``) with a ``--max-time`` simulated limit (default 1 s: each run builds its world and
SLAM and drives the initialisation manoeuvre, ~6 s simulated, 180 frames rendered and tracked).  Each
configuration runs the same specs into a fresh results folder through :func:`run_specs`; runs per hour =
runs / wall seconds x 3600, the wall time including the pool's start (spawned workers import everything).
The two pools alternate (``--rounds``: 1 worker, 2 workers, then 2, 1, ...; Ray after them in each round), so
a shared machine's load falls on each alike; the load average before and after each is recorded.  Target (issue 9): 2 workers >= 1.8x the runs per hour of 1 worker.
Ray's ``ray.init`` (a local instance, 2 CPUs, no dashboard; started for Ray's turn only and stopped after it)
is timed apart, not counted in its runs per hour.
Records must not depend on the backend (seeds are in the spec): ``records_identical`` checks that.
``cores_used``: the CPU time of the pool's worker processes (user + system, ``getrusage(RUSAGE_CHILDREN)`` over
the configuration; the workers have exited when ``run_specs`` returns) over its wall time.  One worker that already
keeps more than one core busy (a run renders on its own thread, Mesa's llvmpipe rasterises on several) caps what a
second worker can add on 2 cores at ``2 / cores_used(1 worker)``: that, not the pool, bounds the ratio.  Ray's
workers are not this process's children: not measured (None).

    python benchmarks/bench_eval_scaling.py [--runs 4] [--max-time 1] [--rounds 1] [--no-ray]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")

from splam_filter.demo import machine_info  # noqa: E402
from splam_filter.experiments.runner import ProcessPool, run_specs  # noqa: E402
from splam_filter.experiments.spec import RunSpec  # noqa: E402
from splam_filter.experiments.store import ResultsStore  # noqa: E402

OUT = Path(__file__).resolve().parent / "results" / "eval_scaling.json"


def _strip(recs):
    """The records without what describes the machine rather than the run (wall time, load average)."""
    return sorted(json.dumps({k: v for k, v in r.items() if k not in ("wall_time_s", "load_avg")}, sort_keys=True)
                  for r in recs)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=4, help="runs per configuration (even: naive and q alternate)")
    ap.add_argument("--max-time", type=float, default=1.0, help="simulated time limit per run, seconds")
    ap.add_argument("--rounds", type=int, default=1, help="repetitions of every configuration (order alternates)")
    ap.add_argument("--no-ray", action="store_true", help="skip Ray with 2 CPUs (needs the [ray] extra)")
    args = ap.parse_args()
    specs = [RunSpec(map="map1", scorer=("naive", "q")[i % 2], seed=i // 2, max_time_s=args.max_time)
             for i in range(args.runs)]
    configs = {"1 worker": ProcessPool(1), "2 workers": ProcessPool(2)}
    ray = None
    if not args.no_ray:
        try:
            import ray

            from splam_filter.experiments.ray_backend import WORKER_ENV, RayBackend, RayConfig
        except ImportError:
            print("ray is not installed: Ray left out (pip install 'splam_filter[ray]')", flush=True)
            ray = None
        else:
            configs["ray 2 CPUs"] = RayBackend(RayConfig("local"))
    rows, records, ray_init_s = [], {}, []
    pools = ["1 worker", "2 workers"]
    with tempfile.TemporaryDirectory() as tmp:
        for rnd in range(args.rounds):
            # the pools alternate; Ray's instance runs only for its own turn (its idle processes would load the
            # pools' measurements), its ray.init timed apart
            order = (pools if rnd % 2 == 0 else pools[::-1]) + (["ray 2 CPUs"] if ray is not None else [])
            for name in order:
                if name == "ray 2 CPUs":
                    t0 = time.perf_counter()
                    ray.init(num_cpus=2, include_dashboard=False, runtime_env={"env_vars": dict(WORKER_ENV)},
                             logging_level="WARNING")
                    ray_init_s.append(time.perf_counter() - t0)
                    print(f"round {rnd} ray.init (local, 2 CPUs): {ray_init_s[-1]:.1f} s", flush=True)
                load0 = os.getloadavg()
                ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
                t0 = time.perf_counter()
                try:
                    recs = run_specs(specs, ResultsStore(Path(tmp) / f"{rnd}-{name}", {"bench": name}),
                                     backend=configs[name])
                finally:
                    wall = time.perf_counter() - t0
                    if name == "ray 2 CPUs":
                        ray.shutdown()
                ru1 = resource.getrusage(resource.RUSAGE_CHILDREN)
                cpu = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
                errors = [r["message"] for r in recs if r["outcome"] == "error"]
                records.setdefault(name, _strip(recs))
                row = {"config": name, "round": rnd, "runs": len(recs), "wall_s": wall,
                       "runs_per_hour": 3600.0 * len(recs) / wall,
                       "mean_run_wall_s": sum(r["wall_time_s"] for r in recs) / max(1, len(recs)),
                       "cpu_s": None if name == "ray 2 CPUs" else cpu,
                       "cores_used": None if name == "ray 2 CPUs" else cpu / wall,
                       "errors": errors, "load_avg_before": list(load0), "load_avg_after": list(os.getloadavg())}
                rows.append(row)
                print(f"round {rnd} {name:10s}: {len(recs)} runs in {wall:6.1f} s = {row['runs_per_hour']:6.0f} runs/h "
                      f"(a run {row['mean_run_wall_s']:.1f} s wall; "
                      + (f"{row['cores_used']:.2f} cores busy; " if row["cores_used"] is not None else "")
                      + f"load {load0[0]:.1f} -> {os.getloadavg()[0]:.1f})"
                      + (f"; {len(errors)} errors: {errors[0][:200]}" if errors else ""), flush=True)
    names = list(configs)

    def per_hour(name):
        got = [r for r in rows if r["config"] == name]
        return sum(r["runs"] for r in got) * 3600.0 / sum(r["wall_s"] for r in got) if got else None

    summary = {name: per_hour(name) for name in names}
    ratio = summary["2 workers"] / summary["1 worker"]

    def cores(name):
        got = [r for r in rows if r["config"] == name and r["cpu_s"] is not None]
        return sum(r["cpu_s"] for r in got) / sum(r["wall_s"] for r in got) if got else None

    cores_used = {name: cores(name) for name in names}
    one = cores_used.get("1 worker")
    result = {"benchmark": "eval_scaling", "machine": machine_info(), "runs": args.runs, "max_time_s": args.max_time,
              "rounds": args.rounds, "specs": [s.label() for s in specs], "ray_init_s": ray_init_s or None,
              "runs_per_hour": summary, "ratio_2_vs_1_workers": ratio, "target_ratio": 1.8,
              "cores_used": cores_used,
              "ratio_bound_on_2_cores": (min(2.0, os.cpu_count() or 2) / one) if one else None,
              "ratio_ray2_vs_pool2": (summary["ray 2 CPUs"] / summary["2 workers"]) if "ray 2 CPUs" in summary else None,
              "records_identical": len({json.dumps(v) for v in records.values()}) == 1,
              "note": (f"{os.cpu_count()} cores; 1-minute load average "
                       f"{min(r['load_avg_before'][0] for r in rows):.1f}-{max(r['load_avg_after'][0] for r in rows):.1f} "
                       "around the measurements (this process's own workers included)"),
              "rows": rows}
    print("runs per hour: " + ", ".join(f"{k} {v:.0f}" for k, v in summary.items())
          + f"; 2 vs 1 workers x{ratio:.2f} (target x1.8; one worker keeps {one:.2f} cores busy, so at most "
          f"x{result['ratio_bound_on_2_cores']:.2f} on 2 cores); records identical across backends: "
          f"{result['records_identical']}", flush=True)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(result, indent=2))
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
