"""Rendering speed of the simulated world (python benchmarks/bench_render.py).

Measures, on the built-in ``training`` map (7 m x 10 m): world build time,
RGB render fps at 640x480 (default profile) and 320x240 (fast profile),
depth fps, robot frames/s while driving (render + bookkeeping), the range
sensor's scan time, and texture generation time per kind for a 10 m wall
atlas.  Writes ``benchmarks/results/render.json``.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from splam_filter.core.types import Pose2D  # noqa: E402
from splam_filter.sim.maps import load_map
from splam_filter.demo import machine_info  # noqa: E402
from splam_filter.sim.robot import DiffDriveRobot, RobotConfig, arc  # noqa: E402
from splam_filter.sim.sensors import RangeSensor  # noqa: E402
from splam_filter.sim.textures import make_texture  # noqa: E402
from splam_filter.sim.world import CameraConfig, World, WorldConfig  # noqa: E402

N_FRAMES = 150


def _poses(spec, n: int) -> list[Pose2D]:
    task = spec.tasks[0]
    x0, y0, yaw0 = task.start_x, task.start_y, task.start_yaw_rad
    return [Pose2D(x0 + 0.003 * i * math.cos(yaw0), y0 + 0.003 * i * math.sin(yaw0), yaw0 + 0.01 * i) for i in range(n)]


def _fps(fn, poses) -> float:
    fn(poses[0])  # warm-up
    t = time.perf_counter()
    for p in poses:
        fn(p)
    return len(poses) / (time.perf_counter() - t)


def main() -> dict:
    spec = load_map("training")
    results: dict = {"map": spec.name, "n_frames": N_FRAMES, "machine": machine_info(),
                     "mujoco_gl": os.environ.get("MUJOCO_GL"), "world_config": asdict(WorldConfig()),
                     "load_average_1min_before": os.getloadavg()[0]}
    poses = _poses(spec, N_FRAMES)
    for profile, cam in (("default_640x480", CameraConfig.default()), ("fast_320x240", CameraConfig.fast())):
        t = time.perf_counter()
        world = World.from_spec(spec, cam)
        build_s = time.perf_counter() - t
        with world:
            row = {"build_s": build_s, "rgb_fps": _fps(world.render, poses), "depth_fps": _fps(world.render_depth, poses)}
            robot = DiffDriveRobot(world, RobotConfig(), start=poses[0])
            traj = arc(robot.pose, 1.0, math.radians(20), 0.5)
            t = time.perf_counter()
            frames, res = robot.run(traj, np.random.default_rng(0))
            row["drive_fps"] = len(frames) / (time.perf_counter() - t)
            row["drive_status"] = res.status.value
            if profile.startswith("default"):
                sensor = RangeSensor(world)
                sensor.scan(poses[0])
                t = time.perf_counter()
                for p in poses:
                    sensor.scan(p)
                results["range_scan_360_us"] = (time.perf_counter() - t) / len(poses) * 1e6
        results[profile] = row
    # what anti-aliasing costs at the training profile: the two worlds rendered alternately, pose by pose, so load
    # changes hit both (images differ at edges, so this is a cost, not a free speed-up: SLAM sees other pixels)
    worlds = {m: World.from_spec(spec, CameraConfig.fast(), WorldConfig(msaa_samples=m)) for m in (4, 0)}
    try:
        spent = {m: 0.0 for m in worlds}
        for w in worlds.values():
            w.render(poses[0])  # warm-up
        for p in poses:
            for m, w in worlds.items():
                t = time.perf_counter()
                w.render(p)
                spent[m] += time.perf_counter() - t
    finally:
        for w in worlds.values():
            w.close()
    results["fast_320x240_msaa"] = {f"msaa{m}_rgb_fps": len(poses) / v for m, v in spent.items()}
    results["fast_320x240_msaa"]["speedup_msaa0_over_msaa4"] = spent[4] / spent[0]
    tex = {}
    for kind in ("rich", "sparse", "plain"):
        make_texture(kind, 0, 64, 64)
        t = time.perf_counter()
        for seed in range(5):
            make_texture(kind, seed, 1616, 816)  # a 10 m x 2.5 m wall atlas at 160 px/m
        tex[kind] = (time.perf_counter() - t) / 5 * 1e3
    results["texture_ms_1616x816"] = tex
    results["load_average_1min_after"] = os.getloadavg()[0]
    return results


if __name__ == "__main__":
    r = main()
    print(f"map {r['map']}: {r['n_frames']} frames per measurement; load average {r['load_average_1min_before']:.1f}"
          f" -> {r['load_average_1min_after']:.1f} (other processes slow everything down)")
    print(f"{'profile':<18}{'build s':>9}{'rgb fps':>10}{'depth fps':>11}{'drive fps':>11}")
    for p in ("default_640x480", "fast_320x240"):
        row = r[p]
        print(f"{p:<18}{row['build_s']:>9.2f}{row['rgb_fps']:>10.1f}{row['depth_fps']:>11.1f}{row['drive_fps']:>11.1f}")
    print(f"range scan (360 rays): {r['range_scan_360_us']:.0f} us")
    ms = r["fast_320x240_msaa"]
    print(f"fast 320x240 rgb fps, interleaved: msaa 4 {ms['msaa4_rgb_fps']:.1f}, msaa 0 {ms['msaa0_rgb_fps']:.1f} "
          f"(x{ms['speedup_msaa0_over_msaa4']:.2f})")
    print("texture 1616x816 ms: " + ", ".join(f"{k} {v:.1f}" for k, v in r["texture_ms_1616x816"].items()))
    out = Path(__file__).resolve().parent / "results" / "render.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(r, indent=2))
    print(f"wrote {out}")
