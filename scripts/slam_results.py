"""Produce the SLAM figures of docs/RESULTS.md: both backends on the reference loop, the plain-wall
turn, and the KITTI clip.  Writes docs/results/slam.json; `python scripts/write_results_md.py` renders it.

    python scripts/slam_results.py [--runs 3] [--profile default] [--kitti ../shared/data/kitti_seq1]

Run it on a quiet machine: ORB-SLAM3 is paced at the camera rate and its threads need the cores.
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

from splam_filter.core.alignment import ate_rmse  # noqa: E402
from splam_filter.core.types import TrackingState  # noqa: E402
from splam_filter.demo import machine_info, run_drive_with_backend, summarise  # noqa: E402
from splam_filter.sim.drives import DRIVES  # noqa: E402
from splam_filter.sim.maps import load_map  # noqa: E402
from splam_filter.sim.world import CameraConfig, World  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def faces_plain_wall_time(drive) -> float:
    """Trajectory time at which the turn has rotated the camera by 90 deg (facing the plain wall)."""
    tr = drive.trajectory
    yaw0 = tr.poses[0, 2]
    turned = np.unwrap(tr.poses[:, 2]) - yaw0
    i = int(np.argmax(turned >= math.pi / 2 - 1e-6))
    return float(tr.t_s[i] - tr.t_s[0])


def run_kitti(folder: Path, backends) -> dict:
    from splam_filter.slam.kitti import load_kitti_clip

    clip = load_kitti_clip(folder)
    out = {}
    for name in backends:
        if name == "own":
            from splam_filter.slam.own import OwnSlam, OwnSlamConfig

            be = OwnSlam(clip.camera, OwnSlamConfig(n_features=2000))
        else:
            from splam_filter.slam.orbslam3 import OrbSlam3Backend, OrbSlam3Config

            be = OrbSlam3Backend(clip.camera, OrbSlam3Config(fps=clip.rate_hz))
        est, gt, n_ok = [], [], 0
        t0 = time.perf_counter()
        try:
            for img, t, T in zip(clip.images, clip.timestamps_s, clip.gt_world_from_camera):
                o = be.track(img, float(t))
                if o.tracking in (TrackingState.OK, TrackingState.RELOCALIZED):
                    n_ok += 1
                    est.append(o.slam_from_camera[:3, 3])
                    gt.append(T[:3, 3])
        finally:
            be.close()
        wall = time.perf_counter() - t0
        g = np.asarray(gt)
        ate = ate_rmse(np.asarray(est), g).rmse_m if len(est) >= 3 else math.nan
        path = float(np.linalg.norm(np.diff(clip.gt_world_from_camera[:, :3, 3], axis=0), axis=1).sum())
        out[name] = {"frames": len(clip.images), "tracked": n_ok, "tracked_fraction": n_ok / len(clip.images),
                     "ate_rmse_m": ate, "path_length_m": path, "ate_percent_of_path": 100 * ate / path, "wall_s": wall}
        print(f"KITTI {name}: tracked {n_ok}/{len(clip.images)}, ATE {ate:.3f} m ({100 * ate / path:.2f}% of {path:.1f} m)")
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--profile", default="default", choices=["default", "fast"])
    ap.add_argument("--backends", default="own,orbslam3")
    ap.add_argument("--kitti", default=str(REPO.parent / "shared" / "data" / "kitti_seq1"))
    ap.add_argument("--out", default=str(REPO / "docs" / "results" / "slam.json"))
    args = ap.parse_args()
    backends = [b for b in args.backends.split(",") if b]
    spec = load_map("training")
    camera = CameraConfig.fast() if args.profile == "fast" else CameraConfig.default()
    res: dict = {"machine": machine_info(), "profile": args.profile, "camera": [camera.width_px, camera.height_px, camera.rate_hz],
                 "runs": args.runs, "drives": {}, "kitti": None, "command": " ".join(sys.argv)}
    with World.from_spec(spec, camera=camera) as world:
        for dname in ("reference_loop", "plain_wall_turn"):
            drive = DRIVES[dname](spec)
            entry = {"length_m": drive.trajectory.length_m, "duration_s": drive.trajectory.duration_s,
                     "events_s": dict(drive.events_s), "backends": {}}
            if dname == "plain_wall_turn":
                entry["events_s"]["faces_plain_wall"] = faces_plain_wall_time(drive)
            for b in backends:
                evs = []
                for r in range(args.runs):
                    ev = run_drive_with_backend(world, drive, b, seed=r)
                    d = ev.as_dict()
                    if dname == "plain_wall_turn" and ev.first_failure_time_s is not None:
                        d["failure_after_facing_plain_wall_s"] = ev.first_failure_time_s - entry["events_s"]["faces_plain_wall"]
                        d["failure_after_turn_start_s"] = ev.first_failure_time_s - entry["events_s"]["turn_start"]
                    evs.append(d)
                    print(f"{dname} {b} run {r + 1}: tracked {100 * ev.tracked_fraction:.1f}%, ATE {ev.ate_rmse_m:.3f} m "
                          f"({ev.ate_percent_of_path:.2f}%), {ev.track_fps:.0f} fps, x{ev.realtime_factor:.2f} real time, "
                          f"failure {ev.first_failure_reason} at {ev.first_failure_time_s}", flush=True)
                entry["backends"][b] = {
                    "runs": evs,
                    "summary": {k: summarise([e.get(k) for e in evs]) for k in (
                        "tracked_fraction", "ate_rmse_m", "ate_percent_of_path", "track_fps", "realtime_factor",
                        "failure_after_facing_plain_wall_s", "failure_after_turn_start_s")},
                }
            res["drives"][dname] = entry
            _save(res, args.out)  # after every drive: a crash later loses nothing measured
    if Path(args.kitti).is_dir():
        try:
            res["kitti"] = run_kitti(Path(args.kitti), backends)
        except Exception as e:  # keep the drives' figures; say what went wrong
            res["kitti"] = {"error": f"{type(e).__name__}: {e}"}
            print(f"KITTI failed: {e}", file=sys.stderr)
    res["machine"]["load_avg_end"] = list(os.getloadavg())  # other jobs on the machine degrade ORB-SLAM3
    _save(res, args.out)
    print(f"wrote {args.out}")
    return 0


def _save(res: dict, out: str) -> None:
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    Path(out).write_text(json.dumps(res, indent=2, default=str))


if __name__ == "__main__":
    sys.exit(main())
