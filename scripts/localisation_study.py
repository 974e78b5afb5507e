"""How well does the robot know where it is?  The metric frame's fit strategies replayed on recorded eval runs.

    python scripts/localisation_study.py [--map training] [--planner bernstein-dir] [--scorer q]
        [--start-facing away_from_route] [--metric-window 3] [--seeds 0,1,2] [--out docs/results/localisation_study.json]

In plain runs the robot localises with SLAM: its believed pose is SLAM's camera pose mapped into the wheel-odometry
frame by the metric frame, a Sim(3) fitted to odometry (:class:`~splam_filter.slam.metric_frame.MetricFrameTracker`).
That fit inherits the odometry's drift: a window over the last frames matches SLAM's recent path to where the
drifting odometry puts it.  Success is judged by ground truth (the goal disc, 0.3 m) and collisions are real, so
the belief's error decides runs once SLAM survives (map2, ``bernstein-dir`` with ``--start-facing
away_from_route``: SLAM alive through the door, the goal reached by belief 0.35 m off).

This script runs ``splam-filter eval`` runs (:func:`splam_filter.experiments.run.run_one`, unchanged; it only
listens), records every tracked frame's SLAM pose, odometry pose and TRUE pose (ground truth, which the deployed
system does not have) of SLAM's first map, and then replays fit strategies of the metric frame offline on the same
frames -- each refit every 15 frames from only what was known at that frame -- reporting per strategy the
believed camera position's error against the truth (median, 90th percentile, at the end) over the frames where the
fit was trusted, the share trusted, and the raw odometry's error beside them.  Strategies: ``frames600`` (the
session default: the last 600 frames), ``path3`` (the last 3 m of path), ``all`` (every frame of the map), and
``all_weighted`` (every frame, each weighted -- rotation, scale and translation -- by the inverse of its odometry's
expected variance, which grows with the path driven since the map began: the early, accurate odometry anchors the
fit), and ``increments`` (SLAM as visual odometry: rotation and start anchored by the first trusted fit, then
SLAM's own displacements at the latest 3 m window's scale; :func:`_replay_increments`).  Measured on the training
map (``docs/results/localisation_study_training_c.json``, seeds 0-2, the runs of ``_a`` again, identical): increments
is WORSE than every fit, median 0.29-0.58 m against 0.16-0.20 m for path3 -- own SLAM's local scale and rotation do
not dead-reckon 12 m better than the wheel odometry; it stays a replayed strategy, not a mode of the tracker.  Run it on the TRAINING map: a
strategy chosen on the evaluation maps would be tuned on them.  Own SLAM is deterministic per seed (OpenCV on one
thread, as eval); the planners' time budgets make runs on a loaded machine differ.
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
from splam_filter.slam import metric_frame as mf  # noqa: E402

REFIT_EVERY = 15
MIN_POSES = 10
# all_weighted: the odometry's expected position error after ``path`` metres, sigma0 + k * path^1.5 (a heading
# random walk integrates into a position error growing faster than the path); each pair weighted by 1 / sigma^2,
# the rotation average too.  Not fitted to any map: a generic wheel-odometry model.
ODO_SIGMA0_M = 0.05
ODO_SIGMA_PER_M15 = 0.01


class Recorder:
    """Listens to a run (true pose per frame) and wraps ``MetricFrameTracker.observe`` to keep each tracked pair."""

    def __init__(self) -> None:
        self.gt_pose = None
        self.frames: list[dict] = []
        self.map_id = None
        self.base_from_camera = None
        self._orig = None

    def __call__(self, e) -> None:
        if e.kind == Kinds.SIM_FRAME:
            self.gt_pose = e.payload.get("gt_pose")

    def __enter__(self) -> "Recorder":
        rec, orig = self, mf.MetricFrameTracker.observe
        self._orig = orig

        def observe(tracker, output, odom):
            before = (tracker.map_id, len(tracker._slam))
            orig(tracker, output, odom)
            added = tracker.map_id != before[0] or len(tracker._slam) > before[1]
            if not added or rec.gt_pose is None:
                return  # no pair added at this frame (not tracked)
            if rec.map_id is None:
                rec.map_id = tracker.map_id
                rec.base_from_camera = np.asarray(tracker.base_from_camera, dtype=float)
            if tracker.map_id != rec.map_id:
                return  # not a pair of SLAM's first map
            rec.frames.append({"slam": np.asarray(output.slam_from_camera, dtype=float).copy(),
                               "odom": np.asarray(tracker._odom[-1], dtype=float).copy(),
                               "truth": rec.gt_pose.world_from_base()})

        mf.MetricFrameTracker.observe = observe
        return self

    def __exit__(self, *exc) -> None:
        mf.MetricFrameTracker.observe = self._orig


def _fit(S, W, bfc, weights=None):
    """The tracker's fit (rotation average, then scale and translation), optionally weighted per pair."""
    if weights is None:
        return mf.estimate_world_from_slam(S, W, bfc)
    from splam_filter.core.alignment import Sim3, project_to_so3

    Wc = np.asarray([w @ bfc for w in W])
    S = np.asarray(S)
    w = np.asarray(weights, dtype=float) / float(np.sum(weights))
    R = project_to_so3(np.einsum("n,nij->ij", w, np.einsum("nij,nkj->nik", Wc[:, :3, :3], S[:, :3, :3])))
    q, pw = S[:, :3, 3] @ R.T, Wc[:, :3, 3]
    qm, pm = w @ q, w @ pw
    s = float((w[:, None] * (q - qm) * (pw - pm)).sum()) / float((w[:, None] * (q - qm) ** 2).sum())
    T = Sim3(s, R, pm - s * qm)
    res = np.linalg.norm(T.apply(S[:, :3, 3]) - pw, axis=1)
    rms = float(np.sqrt(w @ res**2))
    path = float(np.linalg.norm(np.diff(pw, axis=0), axis=1).sum())
    cfg = mf.MetricFrameConfig()
    trust = len(S) >= cfg.min_poses and path >= cfg.min_path_m and rms <= cfg.max_residual_m and \
        rms <= cfg.max_residual_fraction * path
    return mf.MetricFrameEstimate(T, rms, len(S), path, bool(trust), "weighted")


def replay(frames: list[dict], bfc: np.ndarray) -> dict:
    """Every strategy's believed camera position error against the truth, frame by frame (module docstring)."""
    S = [f["slam"] for f in frames]
    W = [f["odom"] for f in frames]
    G = np.asarray([f["truth"] @ bfc for f in frames])[:, :3, 3]
    O = np.asarray([w @ bfc for w in W])[:, :3, 3]
    path = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(O[:, :2], axis=0), axis=1))])
    out = {"frames": len(frames), "path_m": round(float(path[-1]), 2),
           "odometry_error_m": _stats(np.linalg.norm(O[:, :2] - G[:, :2], axis=1))}

    def first(name, n):
        if name == "frames600":
            return max(0, n - 600)
        if name == "path3":
            k = int(np.searchsorted(path[:n], path[n - 1] - 3.0, side="left"))
            return max(0, min(k, n - MIN_POSES))
        return 0

    for name in ("frames600", "path3", "all", "all_weighted"):
        est, errs, trusted = None, [], 0
        for n in range(1, len(frames) + 1):
            if n >= MIN_POSES and (est is None or (n - MIN_POSES) % REFIT_EVERY == 0):
                a = first(name, n)
                wts = 1.0 / (ODO_SIGMA0_M + ODO_SIGMA_PER_M15 * path[a:n] ** 1.5) ** 2 if name == "all_weighted" else None
                try:
                    est = _fit(S[a:n], W[a:n], bfc, wts)
                except Exception:  # noqa: BLE001 -- degenerate (no motion yet): keep the previous, as the tracker
                    pass
            if est is not None and est.trustworthy:
                trusted += 1
                p = est.world_from_slam.apply(S[n - 1][:3, 3][None])[0]
                errs.append(float(np.hypot(*(p[:2] - G[n - 1, :2]))))
        out[name] = {"trusted_share": round(trusted / len(frames), 3), "error_m": _stats(np.asarray(errs))}
    out["increments"] = _replay_increments(S, W, G, path, bfc)
    out["compass"] = _replay_compass(S, W, G, bfc)
    return out


def _yaw(R: np.ndarray) -> float:
    return float(np.arctan2(R[1, 0], R[0, 0]))


def _replay_compass(S, W, G, bfc) -> dict:
    """``compass``: wheel odometry's distance, SLAM's heading.  The wheel odometry's position error is mostly its
    heading random walk integrated over the path; SLAM's rotation, mapped into the world by the first trusted fit's
    rotation (fitted early, while the odometry's heading is still accurate), replaces it.  From the anchor on, the
    believed base pose moves by each odometry increment's body-frame translation (dx, dy), turned by SLAM's heading
    at the midpoint of the increment; the believed camera is the base through ``bfc``.  A standard visual-compass /
    wheel-odometry dead reckoning: nothing fitted to a map."""
    anchor, pos, errs, trusted = None, None, [], 0
    bfc_R = bfc[:3, :3]
    heading = [None] * len(S)
    for n in range(1, len(S) + 1):
        if anchor is None:
            if n >= MIN_POSES and (n - MIN_POSES) % REFIT_EVERY == 0:
                try:
                    est = _fit(S[:n], W[:n], bfc)
                    if est.trustworthy:
                        anchor = est.world_from_slam
                        pos = (anchor.apply(S[n - 1][:3, 3][None])[0] - (anchor.R @ S[n - 1][:3, :3] @ bfc_R.T)
                               @ bfc[:3, 3])[:2]  # the base origin
                except Exception:  # noqa: BLE001 -- degenerate: no anchor yet
                    pass
            if anchor is None:
                continue
        i = n - 1
        heading[i] = _yaw(anchor.R @ S[i][:3, :3] @ bfc_R.T)
        if heading[i - 1] is not None:
            d = np.linalg.inv(W[i - 1]) @ W[i]  # the odometry's body-frame increment
            mid = heading[i - 1] + 0.5 * float(np.angle(np.exp(1j * (heading[i] - heading[i - 1]))))
            c, s_ = np.cos(mid), np.sin(mid)
            pos = pos + np.array([c * d[0, 3] - s_ * d[1, 3], s_ * d[0, 3] + c * d[1, 3]])
        Rb = np.array([[np.cos(heading[i]), -np.sin(heading[i])], [np.sin(heading[i]), np.cos(heading[i])]])
        cam = pos + Rb @ bfc[:2, 3]
        trusted += 1
        errs.append(float(np.hypot(*(cam - G[i, :2]))))
    return {"trusted_share": round(trusted / len(S), 3), "error_m": _stats(np.asarray(errs))}


def _replay_increments(S, W, G, path, bfc) -> dict:
    """``increments``: SLAM as visual odometry.  The rotation and the start are anchored by the first trusted fit of
    the whole map so far (early, while the odometry is still accurate); from then on the believed position moves
    by SLAM's own camera displacement, rotated by the anchored rotation and scaled by the latest ``path3`` fit's
    scale (refit every 15 frames).  The odometry then gives only the scale, not the heading: its heading drift is
    what a window fit imports (module docstring)."""
    C = np.asarray([s[:3, 3] for s in S])
    anchor, scale, pos, errs, trusted = None, None, None, [], 0
    for n in range(1, len(S) + 1):
        if n >= MIN_POSES and (n - MIN_POSES) % REFIT_EVERY == 0:
            if anchor is None:
                try:
                    est = _fit(S[:n], W[:n], bfc)
                    if est.trustworthy:
                        anchor = est.world_from_slam
                        pos = anchor.apply(C[n - 1][None])[0]
                        scale = anchor.scale
                except Exception:  # noqa: BLE001 -- degenerate: no anchor yet
                    pass
            else:
                k = int(np.searchsorted(path[:n], path[n - 1] - 3.0, side="left"))
                k = max(0, min(k, n - MIN_POSES))
                try:
                    est = _fit(S[k:n], W[k:n], bfc)
                    if est.trustworthy:
                        scale = est.world_from_slam.scale
                except Exception:  # noqa: BLE001
                    pass
        if anchor is None:
            continue
        if pos is None or n - 1 == 0:
            continue
        if errs or trusted:  # move by this frame's SLAM displacement
            pos = pos + scale * (anchor.R @ (C[n - 1] - C[n - 2]))
        trusted += 1
        errs.append(float(np.hypot(*(pos[:2] - G[n - 1, :2]))))
    return {"trusted_share": round(trusted / len(S), 3), "error_m": _stats(np.asarray(errs))}


def _stats(e: np.ndarray) -> dict:
    if not len(e):
        return {"n": 0}
    return {"n": int(len(e)), "median": round(float(np.median(e)), 3), "p90": round(float(np.percentile(e, 90)), 3),
            "max": round(float(e.max()), 3), "last": round(float(e[-1]), 3)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--map", default="training")
    ap.add_argument("--task", default="default")
    ap.add_argument("--planner", default="bernstein-dir")
    ap.add_argument("--scorer", default="q")
    ap.add_argument("--start-facing", default="away_from_route")
    ap.add_argument("--metric-window", type=float, default=3.0)
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--out", default=str(ROOT / "docs" / "results" / "localisation_study.json"))
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    from splam_filter.experiments.run import run_one
    from splam_filter.experiments.spec import RunSpec

    runs = []
    for seed in [int(s) for s in args.seeds.split(",") if s.strip()]:
        spec = RunSpec(map=args.map, task=args.task, planner=args.planner, scorer=args.scorer, seed=seed,
                       start_facing=args.start_facing, metric_window_m=args.metric_window)
        rec = Recorder()
        with rec:
            record = run_one(spec, listeners=[rec])
        row = {"seed": seed, "outcome": record.outcome, "success": record.success,
               "final_error_m": round(record.final_error_m, 3), "path_length_m": round(record.path_length_m, 2)}
        if len(rec.frames) >= MIN_POSES:
            row.update(replay(rec.frames, rec.base_from_camera))
        runs.append(row)
        print(json.dumps(row), flush=True)
    doc = {"script": "scripts/localisation_study.py", "machine": machine_info(),
           "spec": {k: getattr(args, k) for k in ("map", "task", "planner", "scorer", "start_facing", "metric_window")},
           "runs": runs}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
