"""How well does the robot know where it is?  The metric frame's fit strategies replayed on recorded eval runs.

    python scripts/localisation_study.py [--map training] [--planner bernstein-dir] [--scorer q] [--slam own]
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
not dead-reckon 12 m better than the wheel odometry; it stays a replayed strategy, not a mode of the tracker.  ``compass`` (odometry's distance, SLAM's heading
anchored by the first trusted fit) and ``compass_avg`` (the anchor's yaw offset a weighted mean over every frame)
measured on seeds 0, 2, 4 (``localisation_study_training_d024.json``, 2026-12-18): no better than the odometry
(compass_avg median 0.25 / 0.23 / 0.02 m vs path3 0.16 / 0.19 / 0.05 m; at the end 0.50 / 0.48 / 0.02 vs 0.20 /
0.44 / 0.27; compass, anchored by the first fit, median 0.42 / 0.26 / 0.03),
because own SLAM's heading is not better than the wheels': it over-rotates at turn onsets and ends 8.7 deg off
after the training map's reference loop, ORB-SLAM3 0.4-0.7 (``scripts/own_scale_check.py`` reports that drift per
drive, ``rotation_drift``).  With ORB-SLAM3 (``--slam orbslam3``, ``localisation_study_training_orbslam3.json``, seeds
0-2, f2bdac2, alone on the machine): compass median 0.20 / 0.07 / 0.09 m against path3 0.12 / 0.19 / 0.22 m (at the
end 0.46 / 0.04 / 0.16 vs 0.17 / 0.20 / 0.50) -- better by 2.6-2.7x in two runs (75 m and 8.5 m), worse in seed 0,
whose first trusted fit put SLAM's heading 2.9 deg off (the odometry's was 1.2 deg there); compass_avg 0.13 / 0.09 /
0.14.  With a good SLAM heading the anchor decides.  It is now the tracker's ``mode="compass"`` (``--metric-mode
compass``); ``tracker_fit`` / ``tracker_compass`` replay the deployed tracker itself (600 pairs, 3 m path window)
and ``--replay DIR`` reruns every strategy on frames saved with ``--frames-dir``: on three more ORB-SLAM3 runs
(``docs/results/localisation_frames_orbslam3_1992b7f``, ``localisation_study_training_orbslam3_b_replay.json``)
tracker_compass 0.046 / 0.060 / 0.163 m median against tracker_fit 0.041 / 0.174 / 0.238 m (2.35 m, 75 m, 8.6 m
driven); the anchor carries the odometry's heading error at the map's first frame (1.2-2.2 deg there, after the
in-place start turn).  Run it on the TRAINING map: a
strategy chosen on the evaluation maps would be tuned on them.  Own SLAM is deterministic per seed (OpenCV on one
thread, as eval); the planners' time budgets make runs on a loaded machine differ.
"""

from __future__ import annotations

import argparse
import json
import math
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
    out["compass"] = _replay_compass(S, W, G, bfc, [f["truth"][:3, :3] for f in frames])
    out["compass_avg"] = _replay_compass_avg(S, W, G, bfc, [f["truth"][:3, :3] for f in frames])
    for mode in mf.TRACKER_MODES:
        out[f"tracker_{mode}"] = _replay_tracker(S, W, G, bfc, mode)
    return out


def _replay_tracker(S, W, G, bfc, mode: str, window_path_m: float = 3.0) -> dict:
    """``tracker_fit`` / ``tracker_compass``: the deployed :class:`~splam_filter.slam.metric_frame.MetricFrameTracker`
    itself (the session's 600-pair window, ``window_path_m`` 3 m as the runs use, ``mode``) fed the recorded
    pairs: what a run with ``--metric-mode`` would have believed on these frames."""
    from splam_filter.core.protocols import SlamOutput
    from splam_filter.core.types import TrackingState
    from splam_filter.slam.session import METRIC_WINDOW

    tr = mf.MetricFrameTracker(bfc, window=METRIC_WINDOW, window_path_m=window_path_m, mode=mode)
    errs = []
    for i, (s_, w) in enumerate(zip(S, W)):
        tr.observe(SlamOutput(float(i), TrackingState.OK, s_, np.zeros((0, 3))), w)
        est = tr.estimate
        if est is not None and est.trustworthy:
            p = est.world_from_slam.apply(s_[:3, 3][None])[0]
            errs.append(float(np.hypot(*(p[:2] - G[i, :2]))))
    return {"trusted_share": round(len(errs) / len(S), 3), "error_m": _stats(np.asarray(errs))}


def _yaw(R: np.ndarray) -> float:
    return float(np.arctan2(R[1, 0], R[0, 0]))


def _replay_compass(S, W, G, bfc, truth_R) -> dict:
    """``compass``: wheel odometry's distance, SLAM's heading.  The wheel odometry's position error is mostly its
    heading random walk integrated over the path; SLAM's rotation, mapped into the world by the first trusted fit's
    rotation (fitted early, while the odometry's heading is still accurate), replaces it.  From the anchor on, the
    believed base pose moves by each odometry increment's body-frame translation (dx, dy), turned by SLAM's heading
    at the midpoint of the increment; the believed camera is the base through ``bfc``.  A standard visual-compass /
    wheel-odometry dead reckoning: nothing fitted to a map."""
    anchor, pos, errs, trusted = None, None, [], 0
    herr, oerr = [], []  # heading errors (deg) of SLAM's anchored heading and of the odometry, against the truth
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
        true_h = _yaw(truth_R[i])
        herr.append(abs(float(np.degrees(np.angle(np.exp(1j * (heading[i] - true_h)))))))
        oerr.append(abs(float(np.degrees(np.angle(np.exp(1j * (_yaw(W[i][:3, :3]) - true_h)))))))
        Rb = np.array([[np.cos(heading[i]), -np.sin(heading[i])], [np.sin(heading[i]), np.cos(heading[i])]])
        cam = pos + Rb @ bfc[:2, 3]
        trusted += 1
        errs.append(float(np.hypot(*(cam - G[i, :2]))))
    return {"trusted_share": round(trusted / len(S), 3), "error_m": _stats(np.asarray(errs)),
            "slam_heading_error_deg": _stats(np.asarray(herr)), "odometry_heading_error_deg": _stats(np.asarray(oerr))}


# compass_avg: the odometry's expected heading variance (rad^2) at a frame, sigma0^2 + k_rad^2 |turned| + k_m^2 path
# (the robot model's noise terms, RobotConfig's defaults: a designer knows roughly how its wheels drift)
ODO_HEADING_SIGMA0_RAD = math.radians(0.5)
ODO_HEADING_STD_PER_RAD = 0.02
ODO_HEADING_STD_PER_M = 0.01


def _replay_compass_avg(S, W, G, bfc, truth_R) -> dict:
    """``compass_avg``: as ``compass``, but SLAM's heading is tied to the world by a constant yaw offset estimated
    from EVERY frame of the map so far -- the weighted circular mean of (odometry yaw - SLAM yaw), each frame
    weighted by the inverse of the odometry heading's expected variance (it grows with the angle turned and the
    path since the map began) -- refitted every 15 frames, and the base position re-integrated from the map's first
    frame (the odometry's pose there) with the corrected heading and the odometry's body-frame increments.  Measured
    first with ``compass``: SLAM's yaw stays within ~1 deg of a constant offset over a run, while the first
    trusted fit's rotation was off by 4-6 deg."""
    n_all = len(S)
    bfc_R = bfc[:3, :3]
    # SLAM's frame is its first camera's (z forward, y down): levelled by the first pair (the camera's known mounting
    # on the odometry's planar pose); what yaw error that leaves is the constant offset estimated below
    R_fix = W[0][:3, :3] @ bfc_R @ S[0][:3, :3].T
    slam_yaw = np.unwrap(np.asarray([_yaw(R_fix @ s[:3, :3] @ bfc_R.T) for s in S]))  # base yaw, levelled SLAM frame
    odo_yaw = np.asarray([_yaw(w[:3, :3]) for w in W])
    inc = np.asarray([(np.linalg.inv(W[i - 1]) @ W[i])[:2, 3] for i in range(1, n_all)])  # body-frame dx, dy
    turned = np.concatenate([[0.0], np.cumsum(np.abs(np.angle(np.exp(1j * np.diff(np.unwrap(odo_yaw))))))])
    path = np.concatenate([[0.0], np.cumsum(np.linalg.norm(inc, axis=1))])
    var = ODO_HEADING_SIGMA0_RAD ** 2 + ODO_HEADING_STD_PER_RAD ** 2 * turned + ODO_HEADING_STD_PER_M ** 2 * path
    wts = 1.0 / var
    diff = np.exp(1j * (odo_yaw - slam_yaw))
    p0 = W[0][:2, 3]
    errs, herr, offset, pos = [], [], None, None
    cum_w, cum_d = np.cumsum(wts), np.cumsum(wts * diff)
    for n in range(MIN_POSES, n_all + 1):
        if offset is None or (n - MIN_POSES) % REFIT_EVERY == 0:
            offset = float(np.angle(cum_d[n - 1] / cum_w[n - 1]))
            h = slam_yaw[:n] + offset
            mid = 0.5 * (h[1:] + h[:-1])
            d = inc[: n - 1]
            steps = np.column_stack([np.cos(mid) * d[:, 0] - np.sin(mid) * d[:, 1],
                                     np.sin(mid) * d[:, 0] + np.cos(mid) * d[:, 1]])
            pos = p0 + np.concatenate([[np.zeros(2)], np.cumsum(steps, axis=0)])
            upto = n
        i = n - 1
        if i >= upto:  # between refits: extend with the current offset
            hi, hp = slam_yaw[i] + offset, slam_yaw[i - 1] + offset
            m = 0.5 * (hi + hp)
            dx, dy = inc[i - 1]
            pos = np.vstack([pos, pos[-1] + [np.cos(m) * dx - np.sin(m) * dy, np.sin(m) * dx + np.cos(m) * dy]])
            upto = i + 1
        h = slam_yaw[i] + offset
        cam = pos[i] + np.array([[np.cos(h), -np.sin(h)], [np.sin(h), np.cos(h)]]) @ bfc[:2, 3]
        errs.append(float(np.hypot(*(cam - G[i, :2]))))
        herr.append(abs(float(np.degrees(np.angle(np.exp(1j * (h - _yaw(truth_R[i]))))))))
    return {"trusted_share": round(len(errs) / n_all, 3), "error_m": _stats(np.asarray(errs)),
            "slam_heading_error_deg": _stats(np.asarray(herr))}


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
    ap.add_argument("--slam", default="own", help="the SLAM backend of the recorded runs (own, orbslam3)")
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--out", default=str(ROOT / "docs" / "results" / "localisation_study.json"))
    ap.add_argument("--frames-dir", default=None,
                    help="also save each run's recorded frames (SLAM, odometry, truth; npz) here, for offline replays")
    ap.add_argument("--replay", default=None, metavar="DIR",
                    help="no runs: replay the strategies on the frames saved by an earlier --frames-dir DIR "
                         "(frames_seed<S>.npz for each --seeds)")
    args = ap.parse_args(argv)
    cv2.setNumThreads(1)
    if args.replay:
        return _main_replay(args)
    from splam_filter.experiments.run import run_one
    from splam_filter.experiments.spec import RunSpec

    runs = []
    for seed in [int(s) for s in args.seeds.split(",") if s.strip()]:
        spec = RunSpec(map=args.map, task=args.task, planner=args.planner, scorer=args.scorer, seed=seed,
                       slam=args.slam, start_facing=args.start_facing, metric_window_m=args.metric_window)
        rec = Recorder()
        with rec:
            record = run_one(spec, listeners=[rec])
        row = {"seed": seed, "outcome": record.outcome, "success": record.success,
               "final_error_m": round(record.final_error_m, 3), "path_length_m": round(record.path_length_m, 2)}
        if len(rec.frames) >= MIN_POSES:
            row.update(replay(rec.frames, rec.base_from_camera))
        if args.frames_dir and rec.frames:
            Path(args.frames_dir).mkdir(parents=True, exist_ok=True)
            np.savez_compressed(Path(args.frames_dir) / f"frames_seed{seed}.npz", base_from_camera=rec.base_from_camera,
                                **{k: np.asarray([f[k] for f in rec.frames]) for k in ("slam", "odom", "truth")})
        runs.append(row)
        print(json.dumps(row), flush=True)
    doc = {"script": "scripts/localisation_study.py", "machine": machine_info(),
           "spec": {k: getattr(args, k) for k in ("map", "task", "planner", "scorer", "slam", "start_facing",
                                                  "metric_window")},
           "runs": runs}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


def _main_replay(args) -> int:
    """``--replay DIR``: every strategy on saved frames (the runs' outcomes are in the study that saved them)."""
    runs = []
    for seed in [int(s) for s in args.seeds.split(",") if s.strip()]:
        d = np.load(Path(args.replay) / f"frames_seed{seed}.npz")
        frames = [{"slam": s_, "odom": w, "truth": g} for s_, w, g in zip(d["slam"], d["odom"], d["truth"])]
        row = {"seed": seed, **replay(frames, d["base_from_camera"])}
        runs.append(row)
        print(json.dumps({"seed": seed, **{k: row[k]["error_m"].get("median") for k in row
                                          if isinstance(row[k], dict) and "error_m" in row[k]}}), flush=True)
    doc = {"script": "scripts/localisation_study.py --replay", "machine": machine_info(), "frames": str(args.replay),
           "runs": runs}
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
