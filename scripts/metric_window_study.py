"""How long a stretch of path should the metric frame be fitted over?  Paired navigation runs, one per window.

    python scripts/metric_window_study.py [--map training] [--tasks default,walk_ne,walk_center,walk_east]
        [--seeds 0,1,2] [--windows none,3,5] [--scorer q] [--planner bernstein] [--out docs/results/metric_window_study.json]

The filter sees SLAM's map points in metres through the metric frame: a Sim(3) from SLAM's frame to the odometry
frame, fitted over the last 600 frames (20 s) and trusted only while its RMS residual stays within 0.1 m
(:class:`~splam_filter.slam.metric_frame.MetricFrameConfig`).  Monocular scale drifts along the path, so over a
long stretch no single Sim(3) fits: the fit becomes untrustworthy, the session serves no perception, and the
filter passes every step unscored (Table 1 traces on map3: residual 0.10 -> 0.19 m over 20 s while SLAM still
tracked).  ``MetricFrameTracker(window_path_m=)`` fits only the last metres of odometry path.

Each (task, seed) runs once per window with everything else equal (own SLAM is deterministic per seed; OpenCV is
pinned to one thread here so the runs reproduce ``splam-filter eval``'s).  Reported per window: successes,
outcomes, mean SLAM-alive time, the fraction of filter decisions made blind (``unscored``), vetoes.  Run it on the
TRAINING map (the default): a window chosen on the evaluation maps would be tuned on them.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")
ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import cv2  # noqa: E402

from splam_filter.demo import machine_info  # noqa: E402
from splam_filter.experiments.run import run_one  # noqa: E402
from splam_filter.experiments.spec import RunSpec  # noqa: E402


def parse_window(text: str) -> float | None:
    return None if text.strip().lower() == "none" else float(text)


def summarise(records: list[dict]) -> dict:
    """Per-window totals of the records (each has ``window`` and the RunRecord fields)."""
    out: dict[str, dict] = {}
    for r in records:
        w = "none" if r["window"] is None else f"{r['window']:g}"
        s = out.setdefault(w, {"runs": 0, "successes": 0, "outcomes": {}, "alive_s": [], "unscored": 0,
                               "decisions": 0, "vetoes": 0})
        s["runs"] += 1
        s["successes"] += int(bool(r["success"]))
        s["outcomes"][r["outcome"]] = s["outcomes"].get(r["outcome"], 0) + 1
        s["alive_s"].append(r["failure_time_s"] if r["failure_time_s"] is not None else r["sim_time_s"])
        v = r.get("verdicts") or {}
        s["unscored"] += int(v.get("unscored", 0))
        s["decisions"] += int(sum(v.values()))
        s["vetoes"] += int(r.get("vetoes") or 0)
    for s in out.values():
        a = [x for x in s.pop("alive_s") if x is not None]
        s["mean_alive_s"] = round(sum(a) / len(a), 1) if a else None
        s["unscored_fraction"] = round(s["unscored"] / s["decisions"], 3) if s["decisions"] else None
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--map", default="training")
    ap.add_argument("--tasks", default="default,walk_ne,walk_center,walk_east")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--windows", default="none,3,5", help="metres of odometry path, comma-separated; none = no limit")
    ap.add_argument("--scorer", default="q")
    ap.add_argument("--planner", default="bernstein")
    ap.add_argument("--max-time", type=float, default=300.0)
    ap.add_argument("--out", default=str(ROOT / "docs" / "results" / "metric_window_study.json"))
    a = ap.parse_args()
    cv2.setNumThreads(1)
    windows = [parse_window(w) for w in a.windows.split(",")]
    out_path = Path(a.out)
    done: list[dict] = []
    if out_path.exists():  # resumable: runs already in the file are kept
        done = json.loads(out_path.read_text()).get("records", [])
    have = {(r["task"], r["seed"], r["window"]) for r in done}
    machine = machine_info()
    for task in a.tasks.split(","):
        for seed in (int(x) for x in a.seeds.split(",")):
            for w in windows:
                if (task, seed, w) in have:
                    continue
                spec = RunSpec(map=a.map, task=task, planner=a.planner, scorer=a.scorer, slam="own", seed=seed,
                               max_time_s=a.max_time, camera="fast")
                rec = run_one(spec, metric_window_path_m=w).to_dict()
                rec["window"] = w
                done.append(rec)
                print(f"{task} seed {seed} window {w}: {rec['outcome']} at {rec['sim_time_s']:.0f} s, "
                      f"verdicts {rec['verdicts']}", flush=True)
                out_path.write_text(json.dumps({"script": "scripts/metric_window_study.py", "machine": machine,
                                                "args": vars(a), "summary": summarise(done), "records": done},
                                               indent=1))
    summary = summarise(done)
    for w, s in summary.items():
        print(f"window {w}: {s['successes']}/{s['runs']} successes, outcomes {s['outcomes']}, alive {s['mean_alive_s']} s "
              f"mean, unscored {s['unscored']}/{s['decisions']} decisions, {s['vetoes']} vetoes")
    print(f"wrote {out_path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
