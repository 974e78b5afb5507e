"""A whole simulated drive's speed as a multiple of real time, per SLAM backend and camera profile.

Renders the robot's camera along the first ``--seconds`` of the reference loop on ``training``,
drives the robot, tracks with the backend and runs the failure judgement: the closed loop without
planning.  Real time = simulated seconds / wall seconds.  Targets (issue 2): own SLAM at the fast
profile >= 2x real time.  ORB-SLAM3 is paced to the camera rate, so it cannot exceed 1x.

    python benchmarks/bench_closed_loop.py [--seconds 30] [--backends own,orbslam3]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from splam_filter.demo import machine_info, run_drive_with_backend  # noqa: E402
from splam_filter.sim.drives import ScriptedDrive, reference_loop  # noqa: E402
from splam_filter.sim.maps import load_map  # noqa: E402
from splam_filter.sim.world import CameraConfig, World  # noqa: E402

OUT = Path(__file__).resolve().parent / "results" / "closed_loop.json"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--backends", default="own,orbslam3")
    args = ap.parse_args()
    import cv2

    cv2.setNumThreads(1)
    spec = load_map("training")
    full = reference_loop(spec)
    n = int(np.searchsorted(full.trajectory.t_s, full.trajectory.t_s[0] + args.seconds))
    drive = ScriptedDrive("reference_loop_prefix", full.trajectory.slice(0, n), {})
    rows = []
    for profile, cam in (("fast_320x240", CameraConfig.fast()), ("default_640x480", CameraConfig.default())):
        with World.from_spec(spec, camera=cam) as world:
            for b in [x for x in args.backends.split(",") if x]:
                ev = run_drive_with_backend(world, drive, b, seed=0)
                rows.append({"profile": profile, "backend": b, "sim_time_s": ev.sim_time_s, "wall_time_s": ev.wall_time_s,
                             "realtime_factor": ev.realtime_factor, "track_fps": ev.track_fps, "wall_fps": ev.wall_fps,
                             "tracked_fraction": ev.tracked_fraction})
                print(f"{profile:16s} {b:9s} x{ev.realtime_factor:.2f} real time, tracking {ev.track_fps:.0f} fps, "
                      f"loop {ev.wall_fps:.0f} fps, tracked {100 * ev.tracked_fraction:.0f}%", flush=True)
    info = machine_info()
    info["load_avg"] = list(os.getloadavg())
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps({"benchmark": "closed_loop", "machine": info, "seconds": args.seconds, "rows": rows}, indent=2))
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
