"""Own SLAM's scale on forward drives in `training`, next to the reference loop.

    python scripts/own_scale_check.py [--seeds 0] [--drives default_forward,centre_west,east_north,reference_loop]
                                      [--diagnose] [--variants "name:key=value,...;..."] [--out docs/results/own_scale.json]

Drives (training only: map1..map7 are evaluation maps, never tuned on): the initialisation manoeuvre, then
straight forward with the camera looking ahead, from the starts of training:default (diagonal, 45 deg),
training:walk_center (facing the west wall) and training:walk_east (facing north); and the scripted
reference loop (splam_filter.sim.drives.reference_loop).  Every drive is scored by
splam_filter.slam.evaluate.evaluate_frames (tracked fraction, Sim(3) ATE, failure verdict); the script adds the
true-to-SLAM local scales of 0.5 m pieces (core.alignment.local_scales / scale_drift) over the first map.

``--diagnose``: for every triangulation (initialisation and new keyframe points) the candidates' SLAM depths are
compared with the true depth (rendered depth image at the keyframe's true pose), divided by the pair's
SLAM-to-true baseline scale: 1 = the point agrees with the map's current scale; < 1 = put too close.  Reported
per gate: accepted vs rejected candidates (with ``point_parallax_gate="expected"`` the keyframe columns see the
geometric checks only: that gate is applied after them), and the new keyframe points against the map already seen
from the same keyframe (``new_vs_map``; ``expected_gate``: the selection that gate would make, offline).
Before it, the initial pair's relative pose error after the initial bundle adjustment (``init_pair``).

``--variants "name:key=value,key=value;name2:..."``: OwnSlamConfig overrides, run after the defaults
(``current``) on the same drives, for before/after comparisons in one invocation.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from dataclasses import fields, replace
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from splam_filter.core.alignment import local_scales, scale_drift  # noqa: E402
from splam_filter.core.types import Pose2D, TrackingState  # noqa: E402
from splam_filter.demo import machine_info  # noqa: E402
from splam_filter.sim.drives import ScriptedDrive, _check_clear, reference_loop  # noqa: E402
from splam_filter.sim.maps import get_task, load_map  # noqa: E402
from splam_filter.sim.robot import DiffDriveRobot, arc, init_manoeuvre, straight  # noqa: E402
from splam_filter.sim.world import CameraConfig, World  # noqa: E402
from splam_filter.slam.evaluate import evaluate_frames  # noqa: E402
from splam_filter.slam.own import OwnSlam, OwnSlamConfig  # noqa: E402
from splam_filter.slam.own_ba import parallax_deg, project, rotation_residual_deg  # noqa: E402
from splam_filter.slam.registry import make_backend  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SEGMENT_M = 0.5
_TRACKED = (TrackingState.OK, TrackingState.RELOCALIZED)

# (task whose start is used, legs (length m, heading change deg)), clear of the boxes and walls (checked);
# training:default's diagonal is blocked by the box at (2, 3) after 1 m: a gentle right arc passes it
FORWARD = {"default_forward": ("default", ((0.5, 0.0), (1.0, -30.0), (2.5, 0.0))),
           "centre_west": ("walk_center", ((2.5, 0.0),)),
           "east_north": ("walk_east", ((3.5, 0.0),))}


def forward_drive(spec, name: str) -> ScriptedDrive:
    task_name, legs = FORWARD[name]
    task = get_task(spec, task_name)
    start = Pose2D(task.start_x, task.start_y, task.start_yaw_rad)
    init = init_manoeuvre(start)
    tr = init
    for length, dth in legs:
        tr = tr.then(arc(tr.end, length, math.radians(dth), 0.3) if dth else straight(tr.end, length, 0.3))
    _check_clear(spec, tr, name)
    return ScriptedDrive(name, tr, {"init_end": float(init.duration_s)})


class _Recorder:
    """Wraps a backend: keeps every output (the SLAM side of the local scales)."""

    def __init__(self, backend, gts=None) -> None:
        self.backend = backend
        self.outputs = []
        self.gts = gts
        self.init_pair = None

    def track(self, image_rgb, timestamp_s):
        out = self.backend.track(image_rgb, timestamp_s)
        self.outputs.append(out)
        if self.init_pair is None and self.gts is not None and isinstance(self.backend, OwnSlam) and \
                self.backend.n_keyframes >= 2:
            self.init_pair = _init_pair_error(self.backend, self.gts)  # after the initial bundle adjustment
        return out

    def reset(self) -> None:
        self.backend.reset()

    def close(self) -> None:
        self.backend.close()


class _TriangulationLog:
    """Records every candidate set OwnSlam._good_points judges (the poses, pixels and points, and the gate)."""

    def __init__(self, slam: OwnSlam) -> None:
        self.slam = slam
        self.calls = []
        self._orig = slam._good_points
        slam._good_points = self._good_points  # instance attribute: this run only

    def _good_points(self, T1, T2, X, uv1, uv2, min_parallax):
        ok = self._orig(T1, T2, X, uv1, uv2, min_parallax)
        s = self.slam
        if s._state == "init":
            kind, fa, fb = "init", s._init_ref.frame.index, s._frame_index
            ok_geom = ok  # the init's per-point gate is applied afterwards, see analyse()
        else:
            kind = "kf"
            fa = s._kfs[-1].frame_index
            fb = next((kf.frame_index for kf in s._kfs if kf.Tcw is T2), None)
            ok_geom = self._orig(T1, T2, X, uv1, uv2, 0.0)
        ex_uv = ex_X = None
        if kind == "kf" and not any(c["kind"] == "kf" and c["fa"] == fa for c in self.calls):
            a = s._kfs[-1]  # the new keyframe's map points before this triangulation (first pair only)
            m = np.flatnonzero(a.pt >= 0)
            m = m[s._pts.alive[a.pt[m]]]
            ex_uv, ex_X = a.uv[m].copy(), s._pts.X[a.pt[m]].copy()
        self.calls.append({"kind": kind, "fa": fa, "fb": fb, "ex_uv": ex_uv, "ex_X": ex_X, "T1": T1.copy(), "T2": T2.copy(), "X": X.copy(),
                           "uv1": uv1.copy(), "uv2": uv2.copy(), "ok": ok.copy(), "ok_geom": ok_geom.copy()})
        return ok


def _pose_error(T_ba: np.ndarray, G_ba: np.ndarray) -> tuple[float, float]:
    """Rotation error and translation-direction error (degrees) of a relative pose against the truth."""
    rot = math.degrees(math.acos(np.clip((np.trace(T_ba[:3, :3].T @ G_ba[:3, :3]) - 1) / 2, -1, 1)))
    te, tg = T_ba[:3, 3], G_ba[:3, 3]
    ang = math.degrees(math.acos(np.clip(te @ tg / max(np.linalg.norm(te) * np.linalg.norm(tg), 1e-12), -1, 1)))
    return rot, ang


def _init_pair_error(slam: OwnSlam, gts: list) -> dict:
    """The two initial keyframes' relative pose against the truth, after the initial bundle adjustment."""
    a, b = slam._kfs[0], slam._kfs[1]
    T_ba = b.Tcw @ np.linalg.inv(a.Tcw)
    G_ba = _gt_Tcw(gts[b.frame_index]) @ np.asarray(gts[a.frame_index])
    rot, ang = _pose_error(T_ba, G_ba)
    return {"frames": [a.frame_index, b.frame_index], "baseline_m": float(np.linalg.norm(G_ba[:3, 3])),
            "rot_err_deg": rot, "t_dir_err_deg": ang}


def _gt_Tcw(world_from_camera) -> np.ndarray:
    T = np.linalg.inv(np.asarray(world_from_camera))
    return T


def analyse(log: _TriangulationLog, world: World, bases: list, gts: list, cfg: OwnSlamConfig) -> dict:
    """Depth ratio (SLAM depth / (pair scale * true depth)) of accepted vs rejected candidates, per kind."""
    K = log.slam.K
    rows = {"init": {"acc": [], "rej": [], "acc_par": [], "rej_par": []}, "kf": {"acc": [], "rej": [], "acc_par": [], "rej_par": []}}
    per_call = []
    depth_cache: dict[int, np.ndarray] = {}
    map_scale: dict[int, float] = {}
    map_depth: dict[int, float] = {}
    nv = {"acc": [], "all": [], "expected_gate": []}
    for c in log.calls:
        if c["fb"] is None or not c["ok_geom"].any():
            continue
        fa, fb = c["fa"], c["fb"]
        if fa not in depth_cache:
            depth_cache[fa] = world.render_depth(bases[fa])
        D = depth_cache[fa]
        ca_s = -c["T1"][:3, :3].T @ c["T1"][:3, 3]
        cb_s = -c["T2"][:3, :3].T @ c["T2"][:3, 3]
        base_gt = float(np.linalg.norm(np.asarray(gts[fa])[:3, 3] - np.asarray(gts[fb])[:3, 3]))
        if base_gt < 1e-4:
            continue
        s_pair = float(np.linalg.norm(ca_s - cb_s)) / base_gt  # SLAM units per metre
        g = c["ok_geom"]
        X = c["X"][g]
        uv = c["uv1"][g]
        _, z = project(K, c["T1"], X)
        h, w = D.shape
        px = np.clip(np.round(uv).astype(int), 0, [w - 1, h - 1])
        zt = D[px[:, 1], px[:, 0]].astype(float)
        ratio = z / (s_pair * zt)
        par = parallax_deg(c["T1"], c["T2"], X)
        acc = (par >= cfg.init_min_point_parallax_deg) if c["kind"] == "init" else c["ok"][g]
        r = rows[c["kind"]]
        r["acc"] += ratio[acc].tolist()
        r["rej"] += ratio[~acc].tolist()
        r["acc_par"] += par[acc].tolist()
        r["rej_par"] += par[~acc].tolist()
        # the pair's relative pose against the truth, and the true parallax of the candidates (rendered depth)
        T_ba = c["T2"] @ np.linalg.inv(c["T1"])
        G_ba = _gt_Tcw(gts[fb]) @ np.asarray(gts[fa])
        rot_err, t_ang = _pose_error(T_ba, G_ba)
        rays = np.c_[uv, np.ones(len(uv))] @ np.linalg.inv(K).T
        Xa_true = rays * zt[:, None]  # camera-a frame, metres
        par_true = parallax_deg(np.eye(4), G_ba, Xa_true)
        # new points against the map already seen from keyframe a (same keyframe, same true depth image)
        if c["kind"] == "kf":
            if c["ex_uv"] is not None and len(c["ex_uv"]):
                epx = np.clip(np.round(c["ex_uv"]).astype(int), 0, [w - 1, h - 1])
                _, ez = project(K, c["T1"], c["ex_X"])
                map_scale[fa] = float(np.median(ez / D[epx[:, 1], epx[:, 0]]))
                map_depth[fa] = float(np.median(ez))
            if fa in map_scale:
                r_abs = z / zt / map_scale[fa]
                # the expected-parallax gate (offline): each ray's parallax at the map's median depth
                Xexp = rays / np.linalg.norm(rays, axis=1, keepdims=True) * map_depth[fa]
                Xexp_w = (Xexp - c["T1"][:3, 3]) @ c["T1"][:3, :3]
                exp_ok = parallax_deg(c["T1"], c["T2"], Xexp_w) >= cfg.min_point_parallax_deg
                for key, sel in (("acc", acc), ("all", np.ones_like(acc)), ("expected_gate", exp_ok)):
                    nv[key] += r_abs[sel].tolist()
        per_call.append({"kind": c["kind"], "fa": fa, "fb": fb, "baseline_m": base_gt, "rot_err_deg": rot_err,
                         "t_dir_err_deg": t_ang, "parallax_median_deg": float(np.median(par)),
                         "true_parallax_median_deg": float(np.median(par_true)),
                         "rotation_residual_median_deg": float(np.median(rotation_residual_deg(K, uv, c["uv2"][g])[1])),
                         "n_acc": int(acc.sum()),
                         "n_rej": int((~acc).sum()),
                         "acc_ratio_median": float(np.median(ratio[acc])) if acc.any() else None,
                         "all_ratio_median": float(np.median(ratio))})
    out = {}
    for kind, r in rows.items():
        a, j = np.asarray(r["acc"]), np.asarray(r["rej"])
        out[kind] = {"n_acc": int(a.size), "n_rej": int(j.size),
                     "acc_ratio_median": float(np.median(a)) if a.size else None,
                     "rej_ratio_median": float(np.median(j)) if j.size else None,
                     "all_ratio_median": float(np.median(np.r_[a, j])) if a.size + j.size else None,
                     "acc_parallax_median_deg": float(np.median(r["acc_par"])) if a.size else None}
    # new keyframe points' depth / true depth, over the map's ratio seen from the same keyframe (1 = agrees)
    out["new_vs_map"] = {k: {"median": float(np.median(v)) if v else None, "n": len(v)} for k, v in nv.items()}
    # every initialisation attempt that got to triangulation, and the first keyframes' pairs (the file stays small)
    out["per_call"] = [c for c in per_call if c["kind"] == "init"] + [c for c in per_call if c["kind"] == "kf"][:30]
    return out


def run_drive(world, drive, cfg: OwnSlamConfig, seed: int, diagnose: bool, backend_name: str = "own",
              oracle: bool = False) -> dict:
    cam = world.camera_model()
    backend = make_backend(backend_name, cam, seed=seed)
    if cfg is not None and backend_name == "own":
        backend = OwnSlam(cam, replace(cfg, seed=backend.config.seed))  # same seeding as the registry's
    gts, bases = [], []
    rec = _Recorder(backend, gts)
    log = _TriangulationLog(backend) if diagnose else None
    matches = _MatchLog(backend, rec) if oracle and isinstance(backend, OwnSlam) else None
    robot = DiffDriveRobot(world, start=drive.trajectory.start)

    def frames(it):
        for fr in it:
            gts.append(fr.world_from_camera)
            bases.append(fr.world_from_base)
            yield fr

    drv = robot.drive(drive.trajectory, np.random.default_rng(seed))
    try:
        ev = evaluate_frames(frames(drv), rec, backend_name=backend_name, drive_name=drive.name,
                             base_from_camera=world.camera.base_from_camera())
    finally:
        n_kf = getattr(backend, "n_keyframes", None)
        kfs = list(getattr(backend, "_kfs", []))
        rec.close()
    # first map's tracked frames (as evaluate_frames' ATE)
    first_map = next((o.map_id for o in rec.outputs if o.tracking in _TRACKED), None)
    est, gt, rot_err = [], [], []
    for o, g in zip(rec.outputs, gts):
        if o.tracking in _TRACKED and o.map_id == first_map:
            est.append(o.slam_from_camera[:3, 3])
            gt.append(np.asarray(g)[:3, 3])
            rot_err.append((np.asarray(o.slam_from_camera)[:3, :3], np.asarray(g)[:3, :3]))
    ls = local_scales(np.asarray(est), np.asarray(gt), SEGMENT_M) if len(est) >= 2 else np.zeros(0)
    d = {k: v for k, v in ev.as_dict().items() if k in (
        "n_frames", "init_frame", "tracked_fraction", "ate_rmse_m", "path_length_m", "ate_percent_of_path",
        "n_maps", "n_lost_frames", "first_failure_reason", "first_failure_time_s", "track_fps")}
    d["local_scales"] = [round(float(x), 3) for x in ls]
    d["scale_drift"] = scale_drift(np.asarray(est), np.asarray(gt), SEGMENT_M) if len(est) >= 2 else None
    d["rotation_drift"] = rotation_drift(rot_err, np.asarray(gt)) if len(rot_err) >= 2 else None
    if matches is not None and len(rot_err) >= 2:
        d["oracle"] = oracle_pnp(world, backend, matches, kfs, bases, gts, rec.outputs, first_map)
    d["n_keyframes"] = n_kf
    d["init_pair"] = rec.init_pair  # first map's two initial keyframes vs the truth (after the initial BA)
    if log is not None:
        d["triangulation"] = analyse(log, world, bases, gts, backend.config)
    return d


def _camera_turn(R: np.ndarray) -> float:
    """The turn (rad) of a camera rotation about the camera's vertical axis (its y; the robot's z)."""
    return math.atan2(R[0, 2], R[2, 2])


class _MatchLog:
    """Keeps, per frame own SLAM tracked, the map point ids and pixels of its final inliers (``_track_local``)."""

    def __init__(self, slam: OwnSlam, rec: "_Recorder") -> None:
        self.by_frame: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        orig = slam._track_local

        def track_local(frame, preds, allow_fallback):
            res = orig(frame, preds, allow_fallback)
            if res is not None:
                _, ids, ki = res
                self.by_frame[len(rec.outputs)] = (np.asarray(ids).copy(), frame.uv[ki].copy())
            return res

        slam._track_local = track_local  # instance attribute: this run only


def oracle_pnp(world, slam: OwnSlam, matches: _MatchLog, kfs: list, bases: list, gts: list, outputs: list,
               first_map) -> dict:
    """Own SLAM's matches with the TRUE map: every map point placed where its first keyframe's pixel truly is (the
    rendered depth at that keyframe's true pose), then PnP (RANSAC, refined) of each tracked frame's inlier pixels
    against those true points.  If that pose's rotation is right while SLAM's is not, the matches and pixels are
    sound and SLAM's map is what turns the pose; if it is wrong too, the pixels or matches are.  Absolute camera
    yaw error against the truth (deg), and the same turning windows as :func:`rotation_drift` (every 30th frame)."""
    import cv2

    K = slam.K
    first: dict[int, tuple[int, np.ndarray]] = {}
    for kf in kfs:
        for j in np.flatnonzero(kf.pt >= 0):
            first.setdefault(int(kf.pt[j]), (kf.frame_index, kf.uv[j]))
    depth: dict[int, np.ndarray] = {}
    Xtrue: dict[int, np.ndarray] = {}
    for pid, (fi, uv) in first.items():
        if fi not in depth:
            depth[fi] = world.render_depth(bases[fi])
        D = depth[fi]
        r, c = int(round(uv[1])), int(round(uv[0]))
        if not (0 <= r < D.shape[0] and 0 <= c < D.shape[1]) or not np.isfinite(D[r, c]) or D[r, c] <= 0:
            continue
        z = float(D[r, c])
        Xc = np.array([(uv[0] - K[0, 2]) * z / K[0, 0], (uv[1] - K[1, 2]) * z / K[1, 1], z, 1.0])
        Xtrue[pid] = (np.asarray(gts[fi]) @ Xc)[:3]
    yaw = _camera_turn
    frames, errs, true_yaw, o_yaw, s_yaw = [], [], [], [], []
    created = {pid: fi for pid, (fi, _) in first.items()}
    old_yaw: dict[int, float] = {}  # frame -> yaw of a PnP on SLAM's own points created >= 2 s before the frame
    shape: list = []  # every 30th oracle frame: (frame, true turn deg, depth / lateral stretch of SLAM's local map)
    k0 = next(k for k, o in enumerate(outputs) if o.slam_from_camera is not None and o.map_id == first_map)
    Rg0, Rs0 = np.asarray(gts[k0])[:3, :3], outputs[k0].slam_from_camera[:3, :3]
    for k in sorted(matches.by_frame):
        o = outputs[k] if k < len(outputs) else None
        if o is None or o.slam_from_camera is None or o.map_id != first_map:
            continue
        ids, uv = matches.by_frame[k]
        sel = [i for i, p in enumerate(ids) if int(p) in Xtrue]
        if len(sel) < 12:
            continue
        X = np.asarray([Xtrue[int(ids[i])] for i in sel])
        ok, rvec, tvec, inl = cv2.solvePnPRansac(X, uv[sel].astype(np.float64), K, None, iterationsCount=200,
                                                 reprojectionError=2.0, confidence=0.999, flags=cv2.SOLVEPNP_AP3P)
        if not ok or inl is None or len(inl) < 10:
            continue
        inl = inl.ravel()
        rvec, tvec = cv2.solvePnPRefineLM(X[inl], uv[sel][inl].astype(np.float64), K, None, rvec, tvec)
        R_cw = cv2.Rodrigues(rvec)[0]
        Rg = np.asarray(gts[k])[:3, :3]
        E = Rg.T @ R_cw.T
        errs.append(math.degrees(math.acos(float(np.clip((np.trace(E) - 1.0) / 2.0, -1.0, 1.0)))))
        frames.append(k)
        true_yaw.append(math.degrees(yaw(Rg0.T @ Rg)))
        o_yaw.append(math.degrees(yaw(Rg0.T @ R_cw.T)))
        s_yaw.append(math.degrees(yaw(Rs0.T @ o.slam_from_camera[:3, :3])))
        if o.point_ids is not None and len(o.point_ids) == len(ids) and len(frames) % 30 == 1:
            # the map's shape as this camera sees it, on the oracle PnP's inliers (points whose true position
            # agrees with the pixels): SLAM's points in SLAM's camera frame against the true ones in the true camera
            # frame, centred, robust slopes of lateral (x) and depth (z); depth/lateral != 1 is a map stretched or
            # flattened along the view (a bas-relief-like distortion), which turns a pose that turns
            idx = [sel[i] for i in inl]
            Xs_c = (np.asarray(o.points_slam)[idx] - o.slam_from_camera[:3, 3]) @ o.slam_from_camera[:3, :3]
            Xt_c = (X[inl] - np.asarray(gts[k])[:3, 3]) @ Rg
            if len(idx) >= 20 and np.all(np.isfinite(Xs_c)):
                ds, dt_ = Xs_c - np.median(Xs_c, axis=0), Xt_c - np.median(Xt_c, axis=0)

                def slope(a_, b_):
                    m = np.abs(b_) > 0.5 * np.std(b_)  # Theil-Sen-like: the median ratio of the spread-out points
                    return float(np.median(a_[m] / b_[m])) if m.sum() >= 8 else float("nan")

                sx, sz = slope(ds[:, 0], dt_[:, 0]), slope(ds[:, 2], dt_[:, 2])
                if np.isfinite(sx) and np.isfinite(sz) and sx > 0:
                    shape.append([k, round(math.degrees(yaw(Rg0.T @ Rg)), 1), round(sz / sx, 3)])
        if o.point_ids is not None and len(o.point_ids) == len(ids):
            old = [i for i, p in enumerate(ids) if created.get(int(p), k) <= k - 60]
            if len(old) >= 12:
                Xs = np.asarray(o.points_slam)[old]
                ok2, rv2, tv2, inl2 = cv2.solvePnPRansac(Xs, uv[old].astype(np.float64), K, None, iterationsCount=200,
                                                         reprojectionError=2.0, confidence=0.999,
                                                         flags=cv2.SOLVEPNP_AP3P)
                if ok2 and inl2 is not None and len(inl2) >= 10:
                    inl2 = inl2.ravel()
                    rv2, tv2 = cv2.solvePnPRefineLM(Xs[inl2], uv[old][inl2].astype(np.float64), K, None, rv2, tv2)
                    old_yaw[k] = math.degrees(yaw(Rs0.T @ cv2.Rodrigues(rv2)[0].T))
    win = []
    for a in range(0, len(frames) - 30, 30):
        dt = (true_yaw[a + 30] - true_yaw[a] + 180.0) % 360.0 - 180.0
        if abs(dt) > 5.0:
            win.append({"frame": frames[a], "true_deg": round(dt, 2),
                        "oracle_deg": round((o_yaw[a + 30] - o_yaw[a] + 180.0) % 360.0 - 180.0, 2),
                        "slam_deg": round((s_yaw[a + 30] - s_yaw[a] + 180.0) % 360.0 - 180.0, 2),
                        # SLAM's own map, only the points at least 2 s old at each end (None: too few)
                        "slam_old_points_deg": (round((old_yaw[frames[a + 30]] - old_yaw[frames[a]] + 180.0) % 360.0
                                                      - 180.0, 2)
                                                if frames[a] in old_yaw and frames[a + 30] in old_yaw else None)})
    e = np.asarray(errs)
    return {"frames": len(frames), "true_points": len(Xtrue), "of_points": len(first),
            "rotation_error_deg": ({"median": round(float(np.median(e)), 3), "p90": round(float(np.percentile(e, 90)), 3),
                                    "max": round(float(e.max()), 3)} if len(e) else None),
            "turn_windows": win, "map_depth_over_lateral": shape}


def rotation_drift(pairs: list, gt_positions: np.ndarray) -> dict:
    """SLAM's rotation drift over the first map: the angle of the rotation error between SLAM's camera rotation
    relative to its first tracked frame and the true one (deg), after 1, 2, 3 and 5 m of true camera path, at the
    end and at most.  Scale-free: a monocular SLAM's rotations need no metric frame."""
    Rs0, Rg0 = pairs[0]
    ang, yaw_true, yaw_err = [], [], []
    for Rs, Rg in pairs:
        rel_g, rel_s = Rg0.T @ Rg, Rs0.T @ Rs
        E = rel_g.T @ rel_s
        ang.append(math.degrees(math.acos(float(np.clip((np.trace(E) - 1.0) / 2.0, -1.0, 1.0)))))
        # the turn about the camera's vertical axis (its y, the robot's z), true and SLAM's error in it
        yg, ys = _camera_turn(rel_g), _camera_turn(rel_s)
        yaw_true.append(math.degrees(yg))
        yaw_err.append(math.degrees(math.atan2(math.sin(ys - yg), math.cos(ys - yg))))
    ang = np.asarray(ang)
    path = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(gt_positions, axis=0), axis=1))])
    out = {f"at_{m}m": (round(float(ang[int(np.searchsorted(path, m))]), 2) if path[-1] >= m else None) for m in (1, 2, 3, 5)}
    out.update(end=round(float(ang[-1]), 2), max=round(float(ang.max()), 2), path_m=round(float(path[-1]), 2))
    # every 0.5 m of path: (path m, true turn deg, SLAM's error in the turn deg, rotation error deg)
    idx = np.unique(np.searchsorted(path, np.arange(0.0, path[-1], 0.5)))
    out["series"] = [[round(float(path[i]), 2), round(yaw_true[i], 1), round(yaw_err[i], 2), round(float(ang[i]), 2)]
                     for i in idx]
    # turning windows of 30 tracked frames (1 s): the true turn and SLAM's, where the truth turned more than 5 deg;
    # "onset" marks a window whose predecessor turned less than 5 deg (the start of a turn)
    win, prev_turning = [], False
    for a in range(0, len(yaw_true) - 30, 30):
        dt = (yaw_true[a + 30] - yaw_true[a] + 180.0) % 360.0 - 180.0
        if abs(dt) > 5.0:
            ds = dt + yaw_err[a + 30] - yaw_err[a]
            win.append({"tracked_frame": a, "true_deg": round(dt, 2), "slam_deg": round(ds, 2), "onset": not prev_turning})
        prev_turning = abs(dt) > 5.0
    out["turn_windows"] = win
    onset = [w["slam_deg"] / w["true_deg"] for w in win if w["onset"]]
    rest = [w["slam_deg"] / w["true_deg"] for w in win if not w["onset"]]
    out["turn_ratio_onset_median"] = round(float(np.median(onset)), 3) if onset else None
    out["turn_ratio_rest_median"] = round(float(np.median(rest)), 3) if rest else None
    return out


def _brief(xs: list) -> str:
    return str(xs) if len(xs) <= 8 else f"[{', '.join(map(str, xs[:4]))}, ..., {', '.join(map(str, xs[-3:]))}] ({len(xs)})"


def _parse_cfg(items: list[str]) -> dict:
    types = {f.name: f.type for f in fields(OwnSlamConfig)}
    out = {}
    for it in items:
        k, v = it.split("=", 1)
        if k not in types:
            raise SystemExit(f"unknown OwnSlamConfig field {k!r}")
        t = str(types[k])
        out[k] = (v.lower() in ("1", "true", "yes")) if t == "bool" else int(v) if t == "int" else v if t == "str" else float(v)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--drives", default="default_forward,centre_west,east_north,reference_loop")
    ap.add_argument("--diagnose", action="store_true")
    ap.add_argument("--oracle", action="store_true", help="own SLAM's matches against the true map (oracle_pnp)")
    ap.add_argument("--backend", default="own", help="own (the default) or orbslam3: the same drives with ORB-SLAM3 "
                                                     "(no variants, no --diagnose), for the rotation drift beside own's")
    ap.add_argument("--variants", default="", help="name:key=value,key=value;name2:... (OwnSlamConfig overrides); "
                                                    "the default config is always run first as 'current'")
    ap.add_argument("--out", default=str(REPO / "docs" / "results" / "own_scale.json"))
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",") if s]
    variants = {"current": {}}
    for v in [v for v in args.variants.split(";") if v]:
        name, _, kv = v.partition(":")
        variants[name] = _parse_cfg([x for x in kv.split(",") if x])
    spec = load_map("training")
    camera = CameraConfig.fast()
    res = {"what": __doc__.split("\n\n")[0], "machine": machine_info(), "command": " ".join(sys.argv),
           "camera": [camera.width_px, camera.height_px, camera.rate_hz], "segment_m": SEGMENT_M, "seeds": seeds,
           "variants": variants, "runs": {}}
    t0 = time.time()
    with World.from_spec(spec, camera=camera) as world:
        for dname in [d for d in args.drives.split(",") if d]:
            drive = reference_loop(spec) if dname == "reference_loop" else forward_drive(spec, dname)
            for vname, over in variants.items():
                cfg = replace(OwnSlamConfig(), **over) if over else None
                for seed in seeds:
                    r = run_drive(world, drive, cfg, seed, args.diagnose, args.backend, args.oracle)
                    res["runs"].setdefault(dname, {}).setdefault(vname, []).append({"seed": seed, **r})
                    tri = r.get("triangulation")
                    extra = ""
                    if tri:
                        extra = " | " + "; ".join(
                            f"{k}: acc {tri[k]['acc_ratio_median']} rej {tri[k]['rej_ratio_median']} "
                            f"(n {tri[k]['n_acc']}/{tri[k]['n_rej']})" for k in ("init", "kf") if tri[k]["n_acc"])
                        extra += "; new kf points vs map: " + ", ".join(
                            f"{k} {v['median']:.3f}" for k, v in tri["new_vs_map"].items() if v["median"] is not None)
                    ip = r["init_pair"]
                    if ip:
                        extra = (f" | init frames {ip['frames']} ({ip['baseline_m']:.2f} m): rotation "
                                 f"{ip['rot_err_deg']:.2f} deg, translation {ip['t_dir_err_deg']:.1f} deg off") + extra
                    print(f"{dname} {vname} seed {seed}: tracked {100 * r['tracked_fraction']:.1f}%, ATE "
                          f"{r['ate_percent_of_path']:.2f}% of {r['path_length_m']:.1f} m, maps {r['n_maps']}, drift "
                          f"{r['scale_drift'] if r['scale_drift'] is None else round(r['scale_drift'], 2)}, "
                          f"scales {_brief(r['local_scales'])}, rotation drift "
                          f"{ {k: v for k, v in (r['rotation_drift'] or {}).items() if k not in ('series', 'turn_windows')} }, "
                          f"failure {r['first_failure_reason']}{extra}", flush=True)
                    _save(res, args.out)
    res["wall_time_s"] = round(time.time() - t0, 1)
    res["machine"]["load_avg_end"] = list(os.getloadavg())
    _save(res, args.out)
    print(f"wrote {args.out}")
    return 0


def _save(res: dict, out: str) -> None:
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).write_text(json.dumps(res, indent=2, default=str))


if __name__ == "__main__":
    sys.exit(main())
