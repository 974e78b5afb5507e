"""Trajectories over the top-down map: one naive and one filtered run of the same Table 1 task and seed.

    python scripts/draw_trajectories.py [--map map1] [--task default] [--seed 0] [--scorers naive,q]
        [--out docs/results/trajectories_map1_s0.png]

Each run is exactly ``splam-filter eval``'s (:func:`splam_filter.experiments.run.run_one` on a
:class:`~splam_filter.experiments.spec.RunSpec`; OpenCV pinned to one thread, as eval, so own SLAM reproduces the
eval records of the same commit); this script only listens to its events and keeps the TRUE base position of
every frame (every 5th drawn).  The picture: the map (walls by texture class), the task's start and goal, each
run's true path, and a cross where its first SLAM failure was judged.  Also written: a JSON with each run's record
and the drawn paths (beside the PNG).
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

from splam_filter.core.events import Kinds  # noqa: E402
from splam_filter.demo import machine_info  # noqa: E402
from splam_filter.experiments.run import run_one  # noqa: E402
from splam_filter.experiments.spec import RunSpec  # noqa: E402
from splam_filter.sim.maps import load_map  # noqa: E402
from splam_filter.sim.topdown import PathOverlay, draw_map_png  # noqa: E402

COLOURS = {"naive": (220, 30, 30), "q": (30, 90, 220), "n3d": (0, 150, 120), "svm": (150, 60, 180), "nbv": (200, 120, 0)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--map", default="map1")
    ap.add_argument("--task", default="default")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scorers", default="naive,q")
    ap.add_argument("--slam", default="own")
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    cv2.setNumThreads(1)
    out = Path(a.out or ROOT / "docs" / "results" / f"trajectories_{a.map}_s{a.seed}.png")
    overlays, runs = [], []
    for sc in a.scorers.split(","):
        xy: list[list[float]] = []

        def listen(e, xy=xy):
            if e.kind == Kinds.SIM_FRAME and e.payload.get("frame_index", 0) % 5 == 0:
                p = e.payload.get("gt_pose")
                if p is not None:
                    xy.append([round(float(p.x), 3), round(float(p.y), 3)])

        rec = run_one(RunSpec(map=a.map, task=a.task, scorer=sc, slam=a.slam, seed=a.seed), listeners=[listen])
        fp = rec.failure_pose
        label = f"{sc}: {rec.outcome}, {rec.path_length_m:.1f} m"
        overlays.append(PathOverlay(label, xy, COLOURS.get(sc, (0, 0, 0)), None if fp is None else (fp[0], fp[1])))
        runs.append({"scorer": sc, "record": rec.to_dict(), "xy": xy})
        print(f"{sc}: {rec.outcome} ({rec.message}); {rec.path_length_m:.1f} m, {rec.sim_time_s:.0f} s sim", flush=True)
    spec = load_map(a.map)
    draw_map_png(spec, out, paths=overlays,
                 title=f"task {a.task}, seed {a.seed}, {a.slam} SLAM: true paths ({', '.join(a.scorers.split(','))})")
    out.with_suffix(".json").write_text(json.dumps({"script": "scripts/draw_trajectories.py", "machine": machine_info(),
                                                    "args": vars(a), "runs": runs}, indent=1))
    print(f"wrote {out} and {out.with_suffix('.json')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
