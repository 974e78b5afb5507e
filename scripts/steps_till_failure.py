"""The paper's "steps till SLAM failure" experiment (Fig. 5): each scorer filters a random walk in `training`.

    python scripts/steps_till_failure.py [--table docs/results/steps_till_failure/qtable.npz] [--episodes 10]
        [--max-steps 30] [--seed 2] [--scorers naive,n3d,q] [--n3d-threshold T] [--out DIR] [--max-minutes M]

Per episode index ``i`` every scorer starts from the same seeded pose (:func:`splam_filter.learning.evaluation.
filtered_random_walk`); the episode runs until SLAM fails (the step rule), the robot collides or ``--max-steps``
steps pass.  Thresholds: the Q table's own (``metadata.thresholds[backend]``, chosen on held-out transitions by
``scripts/learning_report.py``), the N3D threshold given (default: the one in ``docs/results/learning_report.json``),
0 for naive.  One JSON line per (scorer, episode) in ``OUT/episodes.jsonl``; resumable (finished pairs are kept);
``OUT/summary.json`` summarises what is there, with its counts.  Seeds for this experiment are kept apart from the
collection's (seed 1).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from splam_filter.core.qtable import QTable  # noqa: E402
from splam_filter.core.scorers import N3DScorer, NaiveScorer, QTableScorer  # noqa: E402
from splam_filter.demo import machine_info  # noqa: E402
from splam_filter.learning.env import StepEnv, StepEnvConfig  # noqa: E402
from splam_filter.learning.evaluation import filtered_random_walk  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def summarise(rows: list[dict]) -> dict:
    out = {}
    for name in sorted({r["scorer"] for r in rows}):
        rs = sorted((r for r in rows if r["scorer"] == name), key=lambda r: r["episode"])
        s = np.array([r["steps"] for r in rs])
        fails = sum(r["termination"] == "slam_failure" for r in rs)
        dist = float(sum(r["distance_m"] for r in rs))
        out[name] = {"episodes": len(rs), "threshold": rs[0]["threshold"], "steps_mean": float(s.mean()),
                     "steps_std": float(s.std()), "steps_min": int(s.min()), "steps_max": int(s.max()),
                     "slam_failures": int(fails), "capped": int(sum(r["truncation"] == "max_steps" for r in rs)),
                     "collisions": int(sum(r["termination"] == "collision" for r in rs)),
                     "distance_m": dist, "distance_per_failure_m": dist / fails if fails else None,
                     "no_safe_steps": int(sum(r["no_safe_steps"] for r in rs))}
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--table", default=str(REPO / "docs" / "results" / "steps_till_failure" / "qtable.npz"))
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--max-steps", type=int, default=30)
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--scorers", default="naive,n3d,q")
    ap.add_argument("--n3d-threshold", type=float, default=None)
    ap.add_argument("--backend", default="own")
    ap.add_argument("--out", default=str(REPO / "docs" / "results" / "steps_till_failure"))
    ap.add_argument("--max-minutes", type=float, default=math.inf)
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    log = out / "episodes.jsonl"
    rows = [json.loads(x) for x in log.read_text().splitlines() if x.strip()] if log.exists() else []
    done = {(r["scorer"], r["episode"]) for r in rows}
    table = QTable.load(args.table)
    n3d_th = args.n3d_threshold
    if n3d_th is None:
        rep = json.loads((REPO / "docs" / "results" / "learning_report.json").read_text())
        n3d_th = float(rep["scorers"]["n3d"]["calibration"]["threshold"])
    scorers = {"naive": (NaiveScorer(), 0.0), "n3d": (N3DScorer(), n3d_th),
               "q": (QTableScorer(table), float(table.threshold(args.backend)))}
    names = [s for s in args.scorers.split(",") if s]
    cfg = StepEnvConfig(map="training", camera_profile="fast", backend=args.backend, max_steps_per_episode=args.max_steps)
    t0 = time.perf_counter()
    with StepEnv(cfg) as env, log.open("a") as f:
        for i in range(args.episodes):
            for name in names:
                if (name, i) in done:
                    continue
                if (time.perf_counter() - t0) / 60 > args.max_minutes:
                    print("time budget reached; rerun to resume", flush=True)
                    break
                sc, th = scorers[name]
                te = time.perf_counter()
                res = filtered_random_walk(env, sc, th, episodes=1, seed=args.seed, start_episode=i)
                e = res.episodes[0]
                row = {"scorer": name, "episode": i, "threshold": th, "steps": e.steps, "termination": e.termination,
                       "truncation": e.truncation, "distance_m": e.distance_m, "no_safe_steps": e.no_safe_steps,
                       "env_seed": e.env_seed, "wall_s": round(time.perf_counter() - te, 1)}
                f.write(json.dumps(row) + "\n")
                f.flush()
                rows.append(row)
                print(f"{name} episode {i}: {e.steps} steps, {e.termination or e.truncation}", flush=True)
                write_summary(out, args, table, rows)  # after every episode: an interrupted run keeps its summary
    print(json.dumps(write_summary(out, args, table, rows)["scorers"], indent=1))
    return 0


def write_summary(out: Path, args, table: QTable, rows: list[dict]) -> dict:
    summary = {"machine": machine_info(), "table": args.table, "table_provenance": table.provenance,
               "seed": args.seed, "max_steps": args.max_steps, "map": "training", "profile": "fast",
               "backend": args.backend, "scorers": summarise(rows) if rows else {}}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    return summary


if __name__ == "__main__":
    sys.exit(main())
