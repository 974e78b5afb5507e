"""ORB-SLAM3 backend throughput: unpaced and paced tracking rate on KITTI and on rendered frames.

    python benchmarks/bench_orbslam3.py [--repeats 1]

Frames are loaded / rendered before timing; the rate counts ``track`` calls
(child round trip included).  Unpaced runs feed frames as fast as the child
answers (ORB-SLAM3's local mapping then falls behind on 2 cores: see the
tracked fraction); paced runs are capped at the camera rate.  Also times the
child's start-up (spawn + vocabulary load) and a black-frame round trip (IPC
plus ORB extraction of an empty image).  Writes benchmarks/results/orbslam3.json.
ORB-SLAM3 is not deterministic: numbers vary from run to run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
from splam_filter.demo import machine_info  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
KITTI = ROOT / ".." / "shared" / "data" / "kitti_seq1"
RESULTS = ROOT / "benchmarks" / "results" / "orbslam3.json"


def kitti_frames():
    import cv2

    from splam_filter.core.types import CameraModel

    if not KITTI.is_dir():
        return None
    frames = [cv2.imread(str(f), cv2.IMREAD_GRAYSCALE) for f in sorted((KITTI / "image_l").glob("*.png"))]
    return frames, CameraModel(1226, 370, 707.0912, 707.0912, 601.8873, 183.1104), 10.0


def rendered_frames(n: int = 150):
    """A 1.5 m gentle arc in a 6 m x 4 m rich-textured room (benchmark seed 9201), 640x480 at 30 Hz."""
    from splam_filter.core.types import Pose2D
    from splam_filter.sim.mapspec import Light, MapSpec, Texture, Wall
    from splam_filter.sim.world import CameraConfig, World

    seed, sx, sy = 9201, 6.0, 4.0

    def tex(i):
        return Texture("rich", seed=seed * 65536 + i)

    walls = (Wall(0, 0, sx, 0, 0.15, 2.5, tex(2)), Wall(sx, 0, sx, sy, 0.15, 2.5, tex(3)), Wall(sx, sy, 0, sy, 0.15, 2.5, tex(4)), Wall(0, sy, 0, 0, 0.15, 2.5, tex(5)))
    spec = MapSpec("bench_orbslam3", sx, sy, walls, (), (Light(2, 2, 2.4), Light(4, 2, 2.4)), (), Texture("sparse", seed=seed * 65536), seed=seed)
    cam = CameraConfig()
    x, y, th, dt = 1.0, 1.2, 0.25, cam.dt_s
    frames = []
    with World.from_spec(spec, camera=cam) as w:
        for _ in range(n):
            frames.append(w.render(Pose2D(x, y, th)))
            x, y, th = x + 0.3 * math.cos(th) * dt, y + 0.3 * math.sin(th) * dt, th + 0.1 * dt
    return frames, cam.camera_model(), cam.rate_hz


def run(frames, camera, fps: float, pace: bool) -> dict:
    from splam_filter.core.types import TrackingState
    from splam_filter.slam.orbslam3 import OrbSlam3Backend, OrbSlam3Config

    t0 = time.perf_counter()
    with OrbSlam3Backend(camera, OrbSlam3Config(fps=fps, pace=pace)) as b:
        b.track(np.zeros_like(frames[0]), 0.0)  # waits for start-up
        startup_s = time.perf_counter() - t0
        b.reset()  # recycle: a fresh child, started in the background
        b.track(np.zeros_like(frames[0]), 0.0)
        rt = []
        for i in range(1, 6):
            s = time.perf_counter()
            b.track(np.zeros_like(frames[0]), i / fps)
            rt.append(time.perf_counter() - s)
        b.reset()
        b.track(np.zeros_like(frames[0]), 0.0)  # start-up done before timing
        t1 = time.perf_counter()
        outs = [b.track(f, (i + 1) / fps) for i, f in enumerate(frames)]
        dt = time.perf_counter() - t1
    ok = [o.tracking in (TrackingState.OK, TrackingState.RELOCALIZED) for o in outs]
    first = ok.index(True) if any(ok) else len(ok)
    return {
        "frames": len(frames),
        "paced": pace,
        "camera_fps": fps,
        "track_fps": round(len(frames) / dt, 1),
        "tracked_fraction": round(sum(ok) / len(ok), 3),
        "tracked_after_init": round(sum(ok[first:]) / max(1, len(ok) - first), 3),
        "maps": len({o.map_id for o in outs}),
        "startup_s": round(startup_s, 2),
        # only meaningful unpaced (paced calls include the pacing sleep)
        "black_frame_roundtrip_ms": None if pace else round(1000 * float(np.median(rt)), 2),
    }


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeats", type=int, default=1)
    a = ap.parse_args(argv)
    from splam_filter.slam.orbslam3 import require_pyorbslam3

    require_pyorbslam3()
    load0 = round(os.getloadavg()[0], 2)  # other processes compete with ORB-SLAM3's threads
    datasets = {}
    k = kitti_frames()
    if k is not None:
        datasets["kitti_1226x370"] = k
    datasets["render_640x480"] = rendered_frames()
    rows = []
    for name, (frames, cam, fps) in datasets.items():
        for pace in (False, True):
            for r in range(a.repeats):
                res = {"data": name, "repeat": r, **run(frames, cam, fps, pace)}
                rows.append(res)
                print(
                    f"{name:16s} paced={str(pace):5s} fps={res['track_fps']:6.1f}  tracked={res['tracked_fraction']:.2f} "
                    f"(after init {res['tracked_after_init']:.2f})  maps={res['maps']}  start-up={res['startup_s']:.2f}s  "
                    f"black-frame round trip={res['black_frame_roundtrip_ms']} ms"
                )
    out = {
        "benchmark": "orbslam3",
        "machine": machine_info(),
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"),
        "load_average_1min_at_start": load0,
        "load_average_1min_at_end": round(os.getloadavg()[0], 2),
        "results": rows,
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(out, indent=1))
    print(f"wrote {RESULTS}")
    return out


if __name__ == "__main__":
    main()
