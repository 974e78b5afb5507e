"""Check that every built-in task's start initialises monocular SLAM, as the navigator does it.

    python scripts/init_check.py [--backend own] [--profile fast|default] [--seeds 0] [--maps map1,map2]
                                 [--no-baseline] [--out docs/results/init_check.json]

For every task of every built-in map (or ``--maps``): the navigator's initialisation (``loop.initialise``,
``InitRule.TRACKED_ONCE``, 3 manoeuvres of 0.4 m, one SLAM session judged against ground truth) from the task's
start, twice: without a look-around (``baseline``: the manoeuvre at the start heading, the behaviour before
``TextureSearch``) and with the default :class:`~splam_filter.loop.TextureSearch` (the navigator's default),
collision-checked on the known grid.  Writes the table with the commit and machine (``demo.machine_info``).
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

from splam_filter.core.types import Pose2D  # noqa: E402
from splam_filter.demo import machine_info, make_backend  # noqa: E402
from splam_filter.loop import InitRule, TextureSearch, initialise, slam_perception  # noqa: E402
from splam_filter.sim.grid import map_to_grid  # noqa: E402
from splam_filter.sim.maps import list_maps, load_map  # noqa: E402
from splam_filter.sim.robot import DiffDriveRobot  # noqa: E402
from splam_filter.sim.world import CameraConfig, World  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def check_task(world: World, grid, task, backend: str, seed: int, search: TextureSearch | None) -> dict:
    """One initialisation from ``task``'s start; a plain dict for the JSON table."""
    robot = DiffDriveRobot(world, start=Pose2D(task.start_x, task.start_y, task.start_yaw_rad))
    slam = make_backend(backend, world.camera_model(), seed=seed)
    t0 = time.perf_counter()
    try:
        out = initialise(robot, np.random.default_rng(seed), slam_perception(slam, world, backend_name=backend),
                         attempts=3, distance_m=0.4, rule=InitRule.TRACKED_ONCE, texture_search=search, grid=grid)
    finally:
        slam.close()
    row = {"initialised": out.initialized, "status": out.status.value, "attempts": out.attempts,
           "sim_time_s": round(robot.clock_s, 2), "wall_time_s": round(time.perf_counter() - t0, 1),
           "message": out.message}
    if out.look_around is not None:
        la = out.look_around
        row["look_around"] = la.summary()
        row["headings_used_deg"] = [round(math.degrees(la.offsets_rad[i]), 1) for i in la.chosen]
    return row


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--backend", default="own")
    ap.add_argument("--profile", default="fast", choices=("fast", "default"))
    ap.add_argument("--seeds", default="0", help="comma-separated seeds (one run per seed and task)")
    ap.add_argument("--maps", default="", help="comma-separated map names (default: every built-in map)")
    ap.add_argument("--no-baseline", action="store_true", help="skip the run without a look-around")
    ap.add_argument("--out", default=str(REPO / "docs" / "results" / "init_check.json"))
    ns = ap.parse_args(argv)
    seeds = [int(s) for s in ns.seeds.split(",") if s.strip()]
    maps = [m for m in ns.maps.split(",") if m] or list_maps()
    camera = CameraConfig.fast() if ns.profile == "fast" else CameraConfig.default()
    modes = {"texture_search": TextureSearch()} if ns.no_baseline else {"baseline": None,
                                                                        "texture_search": TextureSearch()}
    machine = machine_info()  # the commit the run started from
    rows = []
    t_all = time.perf_counter()
    for name in maps:
        spec = load_map(name)
        grid = map_to_grid(spec)
        with World.from_spec(spec, camera=camera) as world:
            for task in spec.tasks:
                for seed in seeds:
                    row = {"map": name, "task": task.name, "seed": seed,
                           "start": [task.start_x, task.start_y, round(math.degrees(task.start_yaw_rad), 1)]}
                    for mode, search in modes.items():
                        row[mode] = check_task(world, grid, task, ns.backend, seed, search)
                    rows.append(row)
                    print(f"{name:9s} {task.name:16s} seed {seed}: " + ", ".join(
                        f"{m} {'OK ' if row[m]['initialised'] else 'NO '}({row[m]['attempts']} att, "
                        f"{row[m]['wall_time_s']:.0f} s)" for m in modes), flush=True)
    summary = {m: {"initialised": sum(r[m]["initialised"] for r in rows), "runs": len(rows),
                   "not_initialised": [f"{r['map']}:{r['task']} (seed {r['seed']})" for r in rows
                                       if not r[m]["initialised"]]} for m in modes}
    result = {"what": "monocular SLAM initialisation from every built-in task's start (loop.initialise, "
                      "TRACKED_ONCE, 3 manoeuvres of 0.4 m)",
              "backend": ns.backend, "camera": {"profile": ns.profile, "width_px": camera.width_px,
                                                "height_px": camera.height_px, "rate_hz": camera.rate_hz},
              "texture_search": TextureSearch().__dict__, "seeds": seeds, "machine": machine,
              "wall_time_s": round(time.perf_counter() - t_all, 1), "summary": summary, "rows": rows}
    out = Path(ns.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
