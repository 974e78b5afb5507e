"""Trace the localisation of one ``odom``-variant eval run: the fused (EKF) estimate, SLAM's pose and wheel odometry
against ground truth, once per simulated second.

    python scripts/trace_localisation.py --map map1 [--scorer naive] [--seed 0] [--max-time 60] [--variant odom]

Why: in the first ``odom`` runs the robots drove into walls after SLAM had failed; this shows by how much each
source was off when.  How: it instruments two methods for the duration of the run (``SlamJudge.judge`` sees each
frame with its ground truth, ``OdometryEkf.feed`` each frame's estimate) and only reads what they see; the run
itself is ``experiments.run.run_one`` unchanged.  Prints the run's outcome and fusion counts, then one line per
second: true position, the EKF's, SLAM's and odometry's position error (m), and how many SLAM poses the EKF has
rejected so far.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
os.environ.setdefault("MUJOCO_GL", "egl")

from splam_filter.experiments.run import run_one  # noqa: E402
from splam_filter.experiments.spec import RunSpec  # noqa: E402
from splam_filter.slam import fusion, session  # noqa: E402


def trace(spec: RunSpec, every_s: float = 1.0):
    truth: dict[float, tuple] = {}
    est: dict[float, tuple] = {}
    judge0, feed0 = session.SlamJudge.judge, fusion.OdometryEkf.feed

    def judge(self, frame):
        b, o = frame.world_from_base, frame.odometry
        truth[round(frame.timestamp_s, 4)] = (b.x, b.y, o.x, o.y)
        return judge0(self, frame)

    def feed(self, frame):
        out = feed0(self, frame)
        e, z = self.pose_estimate(), self.source.pose_estimate()
        est[round(frame.timestamp_s, 4)] = (e, z, self.rejected_frames)
        return out

    session.SlamJudge.judge, fusion.OdometryEkf.feed = judge, feed
    try:
        rec = run_one(spec)
    finally:
        session.SlamJudge.judge, fusion.OdometryEkf.feed = judge0, feed0
    rows, next_t = [], -1.0
    for t in sorted(set(truth) & set(est)):
        if t < next_t:
            continue
        next_t = t + every_s
        tx, ty, ox, oy = truth[t]
        e, z, rej = est[t]
        err = (lambda p: None if p is None else math.hypot(p.x - tx, p.y - ty))
        rows.append({"t": t, "true": (tx, ty), "ekf_error_m": err(e), "slam_error_m": err(z),
                     "odometry_error_m": math.hypot(ox - tx, oy - ty), "rejected": rej})
    return rec, rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--map", required=True)
    ap.add_argument("--task", default="default")
    ap.add_argument("--scorer", default="naive")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--variant", default="odom", choices=("odom", "reloc-odom"))
    ap.add_argument("--max-time", type=float, default=60.0)
    a = ap.parse_args(argv)
    rec, rows = trace(RunSpec(map=a.map, task=a.task, scorer=a.scorer, seed=a.seed, variant=a.variant,
                              max_time_s=a.max_time))
    print(f"{rec.outcome}: {rec.message[:160]}; fusion {rec.fusion}; first SLAM failure {rec.failure_reason} at "
          f"{rec.failure_time_s}")
    f = (lambda v: "    -" if v is None else f"{v:5.2f}")
    for r in rows:
        print(f"t={r['t']:6.1f} s  true ({r['true'][0]:5.2f}, {r['true'][1]:5.2f})  error m: ekf {f(r['ekf_error_m'])}  "
              f"slam {f(r['slam_error_m'])}  odometry {f(r['odometry_error_m'])}  rejected {r['rejected']}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
