"""Where the online training's wall time goes, and what scheduling alone could recover, from a training log.

    python scripts/train_schedule_check.py [--log docs/results/train_online/train_log.json]
        [--out docs/results/train_online/schedule_check.json]

``splam-filter train`` runs ``round_episodes`` episodes per round from one table snapshot on its workers; a round
ends when its last episode does, so a worker that finished early waits.  This script reads a finished run's log
(every episode's own wall time and steps) and reports, with no new runs:

* the per-episode cost split: a least-squares fit ``wall_s = a * steps + b`` (``a``: seconds per step -- render,
  SLAM, features, planning; ``b``: the reset -- start sampling and SLAM initialisation);
* the wall time the same episodes would take on the same workers under other schedules that keep the result a
  deterministic function of the seed: rounds of ``k`` episodes (each round from one snapshot, dispatched to the
  first free worker as now), and a pipeline with lag ``L`` (episode ``i`` starts from the table with episodes
  ``0 .. i-L`` merged, in order, as soon as a worker is free and those have finished);
* the floor: the episodes' total time over the workers (no idle worker at all).

The episodes' times are replayed as measured: under another schedule the table, hence the episodes, would differ,
so these are the scheduling idle times of THIS run's episodes, not predictions of another run.
"""

from __future__ import annotations

import argparse
import heapq
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from splam_filter.demo import machine_info  # noqa: E402


def rounds_wall_s(times: list[float], k: int, workers: int) -> float:
    """Rounds of ``k`` episodes, each dispatched to the first free worker; a round waits for its last episode."""
    t = 0.0
    for i in range(0, len(times), k):
        free = [t] * workers
        end = t
        for x in times[i:i + k]:
            s = heapq.heappop(free)
            heapq.heappush(free, s + x)
            end = max(end, s + x)
        t = end
    return t


def pipeline_wall_s(times: list[float], lag: int, workers: int) -> float:
    """Episode ``i`` starts when a worker is free and episodes ``0 .. i-lag`` have finished (merged in order)."""
    fin: list[float] = []
    done_upto = []  # max finish time of episodes 0..j
    free = [0.0] * workers
    for i, x in enumerate(times):
        w = min(range(workers), key=lambda j: free[j])
        ready = done_upto[i - lag] if i - lag >= 0 else 0.0
        s = max(free[w], ready)
        fin.append(s + x)
        free[w] = s + x
        done_upto.append(max(done_upto[-1], s + x) if done_upto else s + x)
    return max(fin) if fin else 0.0


def check(log: dict, workers: int | None = None) -> dict:
    eps = log["episodes"]
    times = [float(e["wall_s"]) for e in eps]
    steps = np.asarray([int(e["steps"]) for e in eps], dtype=float)
    W = int(workers or log.get("workers") or 2)
    A = np.column_stack([steps, np.ones_like(steps)])
    (a, b), *_ = np.linalg.lstsq(A, np.asarray(times), rcond=None)
    k_now = int((log.get("config") or {}).get("round_episodes", 2))
    total = float(sum(times))
    return {
        "episodes": len(eps), "steps": int(steps.sum()), "workers": W, "round_episodes": k_now,
        "episode_time_sum_s": round(total, 1),
        "measured_wall_s_total": log.get("wall_s_total"),
        "fit": {"s_per_step": round(float(a), 3), "s_per_reset": round(float(b), 2),
                "reset_share": round(float(b) * len(eps) / total, 3),
                "corr_steps_wall": round(float(np.corrcoef(steps, times)[0, 1]), 3)},
        "replayed_min": {
            "rounds": {str(k): round(rounds_wall_s(times, k, W) / 60, 1) for k in (1, 2, 4, 6, 10, 20)},
            "pipeline_lag": {str(L): round(pipeline_wall_s(times, L, W) / 60, 1) for L in (1, 2, 3, 4, 6)},
            "floor_no_idle": round(total / W / 60, 1),
        },
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--log", default=str(ROOT / "docs" / "results" / "train_online" / "train_log.json"))
    ap.add_argument("--out", default=str(ROOT / "docs" / "results" / "train_online" / "schedule_check.json"))
    ap.add_argument("--workers", type=int, default=None, help="workers to replay on (default: the log's)")
    args = ap.parse_args(argv)
    res = check(json.loads(Path(args.log).read_text()), args.workers)
    doc = {"script": "scripts/train_schedule_check.py", "machine": machine_info(), "log": args.log, **res}
    Path(args.out).write_text(json.dumps(doc, indent=1) + "\n")
    print(json.dumps(res, indent=1))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
