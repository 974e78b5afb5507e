"""Online training speed: Algorithm 1 (``learning.train``) in the real StepEnv with 1 and 2 worker processes, side by side.

The learning issue's target: the full training schedule in <= 30 minutes on 2 cores.  This benchmark runs a SHORT
schedule (``--random`` random episodes, then ``--per-eps`` episodes at each of ``--levels`` epsilon levels) in
``training`` with own SLAM at the ``fast`` profile, episodes capped at ``--max-steps``, once with 1 worker and once
with 2 (``--rounds`` alternates the order, so a shared machine's load falls on each alike), and records:

* steps executed, episodes, wall seconds and steps per second of each; the 2-worker / 1-worker ratio of steps per
  second (measured side by side in this run);
* the default schedule's size (``TrainConfig()``: its episode count) and, from the measured 2-worker rate and the
  measured mean episode length, the wall time it would take -- labelled as an ESTIMATE: the default schedule's
  episodes end at SLAM failure or the cap, so their length is not known before it runs;
* whether the learned tables of the two runs are identical (they must be: episodes are merged deterministically
  for a given seed and worker count -- but the worker count is part of that, so "identical" is reported, not
  required).

    python benchmarks/bench_train.py [--random 2] [--per-eps 1] [--levels 2] [--max-steps 10] [--rounds 1]

Writes ``benchmarks/results/train.json``.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from splam_filter.demo import machine_info  # noqa: E402
from splam_filter.learning.env import StepEnv, StepEnvConfig  # noqa: E402
from splam_filter.learning.train import TrainConfig, train  # noqa: E402

OUT = Path(__file__).resolve().parent / "results" / "train.json"


def _one(cfg: TrainConfig, env_cfg: StepEnvConfig, workers: int) -> dict:
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    res = train(env_factory=functools.partial(StepEnv, env_cfg), config=cfg, workers=workers)
    wall = time.perf_counter() - t0
    steps = sum(e.steps for e in res.episodes)
    return {"workers": workers, "episodes": len(res.episodes), "steps": steps, "wall_s": round(wall, 2),
            "steps_per_s": round(steps / wall, 4) if wall > 0 else None,
            "mean_steps_per_episode": round(steps / len(res.episodes), 2) if res.episodes else None,
            "terminations": sorted({str(e.termination or e.truncation) for e in res.episodes}),
            "table_sha": res.table.provenance[:16], "load_before": [round(x, 2) for x in load0],
            "load_after": [round(x, 2) for x in os.getloadavg()]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--random", type=int, default=2, help="random episodes")
    ap.add_argument("--per-eps", type=int, default=1, help="episodes per epsilon level")
    ap.add_argument("--levels", type=int, default=2, help="epsilon levels (0.1, 0.2, ...)")
    ap.add_argument("--max-steps", type=int, default=10, help="step cap per episode")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    cfg = TrainConfig(random_episodes=args.random, episodes_per_epsilon=args.per_eps, epsilon_start=0.1,
                      epsilon_step=0.1, epsilon_max=round(0.1 * args.levels, 6), seed=args.seed)
    env_cfg = StepEnvConfig(map="training", camera_profile="fast", backend="own",
                            max_steps_per_episode=args.max_steps)
    runs = []
    for r in range(args.rounds):
        for w in ((1, 2) if r % 2 == 0 else (2, 1)):
            print(f"round {r + 1}: {w} worker(s) ...", flush=True)
            runs.append(_one(cfg, env_cfg, w))
            print(f"  {runs[-1]['steps']} steps in {runs[-1]['wall_s']:.0f} s ({runs[-1]['steps_per_s']} steps/s)",
                  flush=True)

    def total(w: int, key: str) -> float:
        return sum(x[key] for x in runs if x["workers"] == w)

    rate = {w: total(w, "steps") / total(w, "wall_s") for w in (1, 2)}
    full = TrainConfig()
    n_full = len(full.schedule())
    mean_len = total(2, "steps") / total(2, "episodes")
    est_min = n_full * mean_len / rate[2] / 60.0
    rep = {"benchmark": "online training (learning.train, Algorithm 1) in StepEnv: training map, own SLAM, fast camera",
           "machine": machine_info(), "command": " ".join(["benchmarks/bench_train.py", *sys.argv[1:]]),
           "schedule": cfg.to_dict(), "episode_cap": args.max_steps, "runs": runs,
           "steps_per_s": {"1 worker": round(rate[1], 4), "2 workers": round(rate[2], 4)},
           "ratio_2_over_1": round(rate[2] / rate[1], 3),
           "tables_identical_across_worker_counts": len({x["table_sha"] for x in runs}) == 1,
           "default_schedule": {"episodes": n_full, "target_minutes_on_2_cores": 30.0,
                                "ESTIMATE_minutes_at_measured_2_worker_rate": round(est_min, 1),
                                "estimate_basis": f"{n_full} episodes x {mean_len:.1f} steps (this benchmark's mean "
                                                  f"episode length, capped at {args.max_steps}) / {rate[2]:.3f} steps/s; "
                                                  "the real episodes end at SLAM failure or their cap, so their "
                                                  "length is only known after the run"}}
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(rep, indent=1) + "\n")
    print(json.dumps({k: rep[k] for k in ("steps_per_s", "ratio_2_over_1", "default_schedule")}, indent=1))
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
