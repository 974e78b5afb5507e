"""Own SLAM throughput on one core: KITTI resized to 640x480 / 320x240 and rendered MuJoCo drives.

    python benchmarks/bench_own_slam.py [--repeats 2] [--no-world]

``cv2.setNumThreads(1)``, ``OMP_NUM_THREADS=1``.  Frames are loaded / rendered
before timing; times are per ``track`` call.  "steady" = frames tracked OK that
did not insert a keyframe (the brief's >= 30 fps target); keyframe frames
(triangulation + windowed BA) are reported separately, as is the mean over all
frames after initialisation.  KITTI at native size uses ``n_features=2000``
(ORB-SLAM's KITTI setting); resized images use the default 1000 (and 2000 at
640x480: with 1000 the 10 Hz, 1.2 m-per-frame clip is lost after ~20 frames).  Also reports
tracked fraction and Sim(3) ATE.  The minimum over repeats of each timing
statistic is kept (other processes share the machine).  
The scripted drives (``--drives``, default ``reference_loop`` and
``plain_wall_turn`` on ``training``, at 640x480 and 320x240, ``--seeds 0 1 2``)
run the closed loop live: render, drive, own SLAM, failure judgement
(``slam.evaluate.evaluate_frames``, as ``splam-filter drive``); reported per run:
tracked fraction after initialisation, maps, Sim(3) ATE % of the first map's
path, first failure verdict, steady / keyframe / mean SLAM time per frame and
the real-time factor of the whole loop.  Writes benchmarks/results/own_slam.json.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from dataclasses import asdict
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import cv2
import numpy as np

from splam_filter.core.alignment import ate_rmse
from splam_filter.core.types import CameraModel, Pose2D, TrackingState
from splam_filter.slam.own import OwnSlam, OwnSlamConfig

ROOT = Path(__file__).resolve().parents[1]
KITTI = ROOT / ".." / "shared" / "data" / "kitti_seq1"
RESULTS = ROOT / "benchmarks" / "results" / "own_slam.json"


def kitti_case(size):
    files = sorted((KITTI / "image_l").glob("*.png"))
    gt = np.loadtxt(KITTI / "poses.txt").reshape(-1, 3, 4)
    gts = [np.vstack([g, [0, 0, 0, 1]]) for g in gt]
    imgs = [cv2.imread(str(f), cv2.IMREAD_GRAYSCALE) for f in files]
    w0, h0 = 1226, 370
    w, h = size or (w0, h0)
    sx, sy = w / w0, h / h0
    cam = CameraModel(w, h, 707.0912 * sx, 707.0912 * sy, 601.8873 * sx, 183.1104 * sy)
    if size:
        imgs = [cv2.resize(im, (w, h), interpolation=cv2.INTER_AREA) for im in imgs]
    return imgs, gts, cam, 10.0


def world_case(fast: bool):
    from splam_filter.sim.mapspec import Light, MapSpec, Texture, Wall
    from splam_filter.sim.world import CameraConfig, World

    X, Y = 7.0, 10.0
    segs = [(0, 0, X, 0), (X, 0, X, Y), (X, Y, 0, Y), (0, Y, 0, 0)]
    walls = [Wall(*s, thickness_m=0.1, height_m=2.5, texture=Texture("rich", seed=10 + i)) for i, s in enumerate(segs)]
    spec = MapSpec("bench_room", X, Y, tuple(walls), (), (Light(2.0, 3.0, 2.4, 0.5), Light(5.0, 7.0, 2.4, 0.5)), (),
                   Texture("rich", seed=99))
    cam = CameraConfig.fast() if fast else CameraConfig.default()
    # 3 m at 0.3 m/s with a gentle left arc, 30 Hz
    poses, x, y, th = [], 3.5, 2.0, math.pi / 2
    for _ in range(300):
        poses.append(Pose2D(x, y, th))
        x += 0.01 * math.cos(th)
        y += 0.01 * math.sin(th)
        th += 0.002
    with World.from_spec(spec, cam) as w:
        imgs = [w.render(p) for p in poses]
        gts = [w.world_from_camera(p) for p in poses]
    return imgs, gts, cam.camera_model(), cam.rate_hz


def run_once(imgs, gts, cam, config):
    slam = OwnSlam(cam, config)
    times, kinds, est, gt = [], [], [], []
    initialised = False
    for i, im in enumerate(imgs):
        t0 = time.perf_counter()
        o = slam.track(im, float(i))
        dt = time.perf_counter() - t0
        ok = o.tracking in (TrackingState.OK, TrackingState.RELOCALIZED)
        if ok:
            est.append(o.slam_from_camera[:3, 3])
            gt.append(gts[i][:3, 3])
        if initialised:
            kinds.append("kf" if slam.last_stats.new_keyframe else ("steady" if ok else "lost"))
            times.append(dt)
        initialised = initialised or ok
    times = np.asarray(times)
    kinds = np.asarray(kinds)
    out = {"frames": len(imgs), "tracked_fraction": len(est) / len(imgs), "n_keyframes": slam.n_keyframes}
    out["ate_sim3_m"] = float(ate_rmse(np.asarray(est), np.asarray(gt)).rmse_m) if len(est) >= 3 else None
    out["path_m"] = float(np.linalg.norm(np.diff(np.asarray([g[:3, 3] for g in gts]), axis=0), axis=1).sum())
    st = times[kinds == "steady"]
    kf = times[kinds == "kf"]
    out["steady_ms_median"] = float(np.median(st) * 1e3) if st.size else None
    out["steady_fps_median"] = float(1.0 / np.median(st)) if st.size else None
    out["keyframe_ms_median"] = float(np.median(kf) * 1e3) if kf.size else None
    out["all_after_init_fps_mean"] = float(len(times) / times.sum()) if times.size else None
    return out


def bench(name, case, config, repeats):
    imgs, gts, cam, rate = case
    runs = [run_once(imgs, gts, cam, config) for _ in range(repeats)]
    best = dict(runs[0])
    for k in ("steady_ms_median", "keyframe_ms_median"):
        vals = [r[k] for r in runs if r[k] is not None]
        best[k] = min(vals) if vals else None
    for k in ("steady_fps_median", "all_after_init_fps_mean"):
        vals = [r[k] for r in runs if r[k] is not None]
        best[k] = max(vals) if vals else None
    best["image"] = f"{cam.width_px}x{cam.height_px}"
    best["n_features"] = config.n_features
    best["camera_rate_hz"] = rate
    best["name"] = name
    return best


def drive_case(drive_name: str, fast: bool, seed: int) -> dict:
    """One closed-loop run of a scripted drive on ``training``: render + SLAM + failure judgement."""
    from splam_filter.sim.drives import DRIVES
    from splam_filter.sim.maps import load_map
    from splam_filter.sim.robot import DiffDriveRobot
    from splam_filter.sim.world import CameraConfig, World
    from splam_filter.slam.evaluate import evaluate_frames

    spec = load_map("training")
    drive = DRIVES[drive_name](spec)
    cam = CameraConfig.fast() if fast else CameraConfig.default()
    times, kinds = [], []
    with World.from_spec(spec, camera=cam) as world:
        slam = OwnSlam(world.camera_model(), OwnSlamConfig(seed=seed))

        class Timed:  # per-frame SLAM time and kind, as the backend sees it
            def track(self, image, t):
                out = slam.track(image, t)
                times.append(slam.last_stats.time_ms)
                ok = out.tracking in (TrackingState.OK, TrackingState.RELOCALIZED)
                kinds.append("kf" if slam.last_stats.new_keyframe else ("steady" if ok else "other"))
                return out

        robot = DiffDriveRobot(world, start=drive.trajectory.start)
        frames = robot.drive(drive.trajectory, np.random.default_rng(seed))
        ev = evaluate_frames(frames, Timed(), backend_name="own", drive_name=drive_name,
                             base_from_camera=world.camera.base_from_camera())
    t = np.asarray(times)
    k = np.asarray(kinds)
    after = t[ev.init_frame:] if ev.init_frame is not None else t
    return {
        "name": drive_name, "image": f"{cam.width_px}x{cam.height_px}", "seed": seed, "frames": ev.n_frames,
        "tracked_fraction_after_init": ev.tracked_fraction, "init_frame": ev.init_frame, "n_maps": ev.n_maps,
        "n_lost_frames": ev.n_lost_frames, "ate_m": ev.ate_rmse_m, "ate_percent": ev.ate_percent_of_path,
        "first_map_path_m": ev.path_length_m, "first_failure": ev.first_failure_reason,
        "first_failure_time_s": ev.first_failure_time_s, "events_s": drive.events_s,
        "n_keyframes_inserted": int((k == "kf").sum()),
        "steady_ms_median": float(np.median(t[k == "steady"])) if (k == "steady").any() else None,
        "steady_fps_median": float(1e3 / np.median(t[k == "steady"])) if (k == "steady").any() else None,
        "keyframe_ms_median": float(np.median(t[k == "kf"])) if (k == "kf").any() else None,
        "slam_ms_mean_after_init": float(after.mean()) if after.size else None,
        "realtime_factor_closed_loop": ev.realtime_factor,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--no-world", action="store_true", help="skip the rendered MuJoCo cases")
    ap.add_argument("--drives", nargs="*", default=["reference_loop", "plain_wall_turn"],
                    help="scripted drives on training, run closed-loop at both profiles")
    ap.add_argument("--seeds", nargs="*", type=int, default=[0, 1, 2])
    ap.add_argument("--profiles", nargs="*", default=["default", "fast"], choices=["default", "fast"])
    ap.add_argument("--no-clips", action="store_true", help="skip the KITTI and short room cases")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    drives = []
    for name in args.drives:
        for prof in args.profiles:
            for seed in args.seeds:
                r = drive_case(name, prof == "fast", seed)
                drives.append(r)
                f = lambda v, fmt: (fmt % v) if v is not None else "-"  # noqa: E731
                print(f"{name:16s} {r['image']:>8s} seed {seed}: tracked {100 * r['tracked_fraction_after_init']:5.1f}% "
                      f"maps {r['n_maps']} ATE {r['ate_percent']:.2f}% of {r['first_map_path_m']:.1f} m, "
                      f"failure {r['first_failure'] or 'none'}{'' if r['first_failure_time_s'] is None else ' at %.1f s' % r['first_failure_time_s']}, "
                      f"steady {f(r['steady_fps_median'], '%.0f')} fps, kf {f(r['keyframe_ms_median'], '%.0f')} ms, "
                      f"mean {f(r['slam_ms_mean_after_init'], '%.1f')} ms, loop x{r['realtime_factor_closed_loop']:.2f} real time",
                      flush=True)
    results = []
    if args.no_clips:
        pass
    elif KITTI.is_dir():
        results.append(bench("kitti_native", kitti_case(None), OwnSlamConfig(n_features=2000), args.repeats))
        results.append(bench("kitti_640x480", kitti_case((640, 480)), OwnSlamConfig(), args.repeats))
        results.append(bench("kitti_640x480", kitti_case((640, 480)), OwnSlamConfig(n_features=2000), args.repeats))
        results.append(bench("kitti_320x240", kitti_case((320, 240)), OwnSlamConfig(), args.repeats))
    else:
        print(f"KITTI clip not found at {KITTI}: skipped")
    if not args.no_world and not args.no_clips:
        try:
            results.append(bench("world_640x480", world_case(False), OwnSlamConfig(), args.repeats))
            results.append(bench("world_320x240", world_case(True), OwnSlamConfig(), args.repeats))
        except ImportError as e:
            print(f"world not available ({e}): skipped")
    hdr = f"{'case':16s} {'image':>9s} {'feat':>5s} {'tracked':>7s} {'ATE m':>7s} {'path m':>6s} {'steady ms':>9s} {'fps':>6s} {'kf ms':>6s} {'mean fps':>8s}"
    print(hdr)
    for r in results:
        f = lambda v, fmt: (fmt % v) if v is not None else "-"  # noqa: E731
        print(f"{r['name']:16s} {r['image']:>9s} {r['n_features']:5d} {r['tracked_fraction']:7.2f} "
              f"{f(r['ate_sim3_m'], '%7.3f')} {r['path_m']:6.1f} {f(r['steady_ms_median'], '%9.1f')} "
              f"{f(r['steady_fps_median'], '%6.1f')} {f(r['keyframe_ms_median'], '%6.1f')} {f(r['all_after_init_fps_mean'], '%8.1f')}")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    meta = {"machine": platform.processor() or platform.machine(), "python": platform.python_version(),
            "opencv": cv2.__version__, "threads": 1, "load_avg_at_end": os.getloadavg(),
            "config_default": asdict(OwnSlamConfig())}
    from splam_filter.demo import machine_info

    meta["machine_info"] = machine_info()
    RESULTS.write_text(json.dumps({"meta": meta, "drives": drives, "results": results}, indent=2))
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
