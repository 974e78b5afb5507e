"""Is the metric frame's residual SLAM's fault or the wheel odometry's?  Measured on the training map.

    python scripts/metric_residual_check.py [--map training] [--tasks default,walk_ne,walk_center,walk_east]
        [--seeds 0,1,2] [--scorer q] [--out docs/results/metric_residual_check.json]

The filter sees SLAM's map points through the metric frame, a Sim(3) from SLAM's frame to the wheel-odometry frame
fitted over the last 600 frames (:class:`~splam_filter.slam.metric_frame.MetricFrameTracker`) and trusted only
while its RMS residual is at most ``MetricFrameConfig.max_residual_m``.  The residual mixes two errors: SLAM's own
(its trajectory is not a similarity of the true one: scale drifting within the window, a bad pose) and the
odometry's (wheel odometry drifts, and a drifting heading bends its trajectory, so no Sim(3) fits it to any
correct one).  Only the first is a reason to distrust SLAM's map points; the filter is blind while the fit is
distrusted (Table 1, map3: 40-50 % of the q filter's decisions).

For every refit of the metric frame during ``splam-filter eval`` runs (:func:`splam_filter.experiments.run.run_one`,
unchanged; this script only listens), the same fit is repeated against the TRUE base poses of the same frames
(ground truth, which the deployed system does not have): ``residual vs truth`` is SLAM's own inconsistency,
``residual vs odometry`` what the trust test sees.  Reported: their distributions, and at each candidate bound
the share of healthy windows (SLAM consistent with the truth within ``--healthy`` m) it rejects and of
inconsistent ones (beyond ``--bad`` m) it accepts.  Run on the TRAINING map: a bound chosen on the evaluation
maps would be tuned on them.  Own SLAM is deterministic per seed (OpenCV pinned to one thread here, as eval).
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
import numpy as np  # noqa: E402

from splam_filter.core.events import Kinds  # noqa: E402
from splam_filter.demo import machine_info  # noqa: E402
from splam_filter.experiments.run import run_one  # noqa: E402
from splam_filter.experiments.spec import RunSpec  # noqa: E402
from splam_filter.slam import metric_frame as mf  # noqa: E402

BOUNDS = (0.1, 0.15, 0.2, 0.25, 0.3)


class Probe:
    """Listens to a run (true pose per frame) and wraps ``MetricFrameTracker.observe`` while it runs."""

    def __init__(self) -> None:
        self.gt_pose = None
        self.t = 0.0
        self.samples: list[dict] = []
        self._orig = None

    def __call__(self, e) -> None:
        if e.kind == Kinds.SIM_FRAME:
            self.gt_pose, self.t = e.payload.get("gt_pose"), float(e.time_s)

    def __enter__(self) -> "Probe":
        probe, orig = self, mf.MetricFrameTracker.observe
        self._orig = orig

        def observe(tracker, output, odom):
            before = (tracker.map_id, len(tracker._slam), tracker.estimate)
            orig(tracker, output, odom)
            gts = tracker.__dict__.setdefault("_probe_gt", [])
            if tracker.map_id != before[0]:
                gts.clear()
            if len(tracker._slam) > before[1]:  # a pair was added: keep the true base pose of the same frame
                gts.append(probe.gt_pose)
            est = tracker.estimate
            if est is None or est is before[2] or len(gts) != len(tracker._slam):
                return  # no new fit at this frame
            first = tracker.first_fitted()
            try:
                truth = mf.estimate_world_from_slam(tracker._slam[first:], np.asarray(
                    [mf._world_from_base(p) for p in gts[first:]]), tracker.base_from_camera, tracker.config)
            except Exception:  # noqa: BLE001 -- a degenerate window: nothing to compare
                return
            probe.samples.append({"t": round(probe.t, 2), "pairs": int(est.n_poses), "path_m": round(est.path_length_m, 2),
                                  "residual_odom_m": round(est.rms_residual_m, 4),
                                  "residual_truth_m": round(truth.rms_residual_m, 4), "trusted": bool(est.trustworthy)})

        mf.MetricFrameTracker.observe = observe
        return self

    def __exit__(self, *exc) -> None:
        mf.MetricFrameTracker.observe = self._orig


def summarise(samples: list[dict], healthy: float, bad: float) -> dict:
    ro = np.array([s["residual_odom_m"] for s in samples])
    rt = np.array([s["residual_truth_m"] for s in samples])
    if not len(ro):
        return {"fits": 0}
    pct = lambda a: {p: round(float(np.percentile(a, p)), 4) for p in (50, 90, 95, 99)} if len(a) else None  # noqa: E731
    h, b = rt <= healthy, rt > bad
    out = {"fits": int(len(ro)), "healthy_fits": int(h.sum()), "inconsistent_fits": int(b.sum()),
           "residual_odom_pct": pct(ro), "residual_truth_pct": pct(rt),
           "residual_odom_pct_when_healthy": pct(ro[h]), "by_bound": []}
    for bd in BOUNDS:
        out["by_bound"].append({"bound_m": bd,
                                "healthy_rejected": round(float((ro[h] > bd).mean()), 4) if h.any() else None,
                                "inconsistent_accepted": round(float((ro[b] <= bd).mean()), 4) if b.any() else None,
                                "all_rejected": round(float((ro > bd).mean()), 4)})
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--map", default="training")
    ap.add_argument("--tasks", default="default,walk_ne,walk_center,walk_east")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--scorer", default="q")
    ap.add_argument("--max-time", type=float, default=300.0)
    ap.add_argument("--healthy", type=float, default=0.05, help="residual vs truth of a healthy window, m")
    ap.add_argument("--bad", type=float, default=0.1, help="residual vs truth of an inconsistent window, m")
    ap.add_argument("--out", default=str(ROOT / "docs" / "results" / "metric_residual_check.json"))
    a = ap.parse_args(argv)
    cv2.setNumThreads(1)
    out = Path(a.out)
    done = json.loads(out.read_text()).get("runs", []) if out.exists() else []  # resumable
    have = {(r["task"], r["seed"]) for r in done}
    machine = machine_info()
    for task in a.tasks.split(","):
        for seed in (int(x) for x in a.seeds.split(",")):
            if (task, seed) in have:
                continue
            spec = RunSpec(map=a.map, task=task, scorer=a.scorer, slam="own", seed=seed, max_time_s=a.max_time)
            probe = Probe()
            with probe:
                rec = run_one(spec, listeners=[probe])
            done.append({"task": task, "seed": seed, "outcome": rec.outcome, "sim_time_s": rec.sim_time_s,
                         "git_commit": rec.git_commit, "samples": probe.samples})
            s = summarise(probe.samples, a.healthy, a.bad)
            print(f"{task} seed {seed}: {rec.outcome} at {rec.sim_time_s:.0f} s, {s.get('fits')} fits, residual vs "
                  f"odometry {s.get('residual_odom_pct')}, vs truth {s.get('residual_truth_pct')}", flush=True)
            allsamples = [x for r in done for x in r["samples"]]
            out.write_text(json.dumps({"script": "scripts/metric_residual_check.py", "machine": machine,
                                       "args": vars(a), "summary": summarise(allsamples, a.healthy, a.bad),
                                       "runs": done}, indent=1))
    print(json.dumps(json.loads(out.read_text())["summary"], indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
