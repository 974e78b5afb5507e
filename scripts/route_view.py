"""What the camera faces along each evaluation route: the map-file answer to "could any filter get through here?".

    python scripts/route_view.py [--maps map1,map2,map3,map5,map6,map7] [--step 0.25] [--clearance 0.25]
        [--out docs/results/route_view.json]

For each map's default task, the global grid path the Bernstein stack follows (``GridPathPlanner.path`` on the
known grid: shortest, keeping off the walls) is sampled every ``--step`` metres; at each sample the camera is
taken to look along the path's tangent (what a forward-driving robot sees), and
:func:`splam_filter.sim.view.faced_surfaces` says which texture classes its horizontal field of view (the fast
camera profile, 320x240, 45 deg vertical) falls on.  Reported per route: its length, the fraction of the path
where plain surfaces fill at least half / 80 % of the view, and the longest such stretch with where it starts.
``--clearance``: the grid path's preferred clearance (``GridPathConfig.clearance_m``, 0.25 m as the eval's
planner): a larger one keeps the route further off the walls, as a Nav2 inflation layer with a wide cost
scaling would.

Nothing here runs SLAM or the robot: it reads the map files.  A route with long stretches facing plain walls
is one where every forward motion loses the features monocular SLAM tracks -- an action filter can veto them,
but the planner has no other route to offer (the paper's loop replans the same path after a recovery).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from splam_filter.core.types import Pose2D  # noqa: E402
from splam_filter.demo import machine_info  # noqa: E402
from splam_filter.planners.global_bernstein import GridPathConfig, GridPathPlanner  # noqa: E402
from splam_filter.sim.grid import map_to_grid  # noqa: E402
from splam_filter.sim.maps import get_task, load_map  # noqa: E402
from splam_filter.sim.view import faced_surfaces  # noqa: E402

#: the fast camera profile's horizontal field of view: 320x240 with a 45 deg vertical one
HFOV_FAST = 2.0 * math.atan(math.tan(math.radians(45.0) / 2.0) * 320.0 / 240.0)


def route_profile(map_name: str, task: str = "default", step_m: float = 0.25, clearance_m: float | None = None) -> dict:
    spec = load_map(map_name)
    t = get_task(spec, task)
    grid = map_to_grid(spec)
    planner = GridPathPlanner() if clearance_m is None else GridPathPlanner(GridPathConfig(clearance_m=clearance_m))
    path = planner.path(grid, (t.start_x, t.start_y), (t.goal_x, t.goal_y))
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    length = float(s[-1])
    samples = []
    for si in np.arange(0.0, length, step_m):
        i = min(int(np.searchsorted(s, si, side="right")) - 1, len(seg) - 1)
        j = min(i + max(1, int(round(0.5 / max(seg[i], 1e-9)))), len(path) - 1)  # tangent over ~0.5 m ahead
        x, y = path[i] + (si - s[i]) / max(seg[i], 1e-9) * (path[i + 1] - path[i])
        yaw = math.atan2(path[j][1] - path[i][1], path[j][0] - path[i][0])
        v = faced_surfaces(spec, Pose2D(float(x), float(y), yaw), HFOV_FAST)
        vb = faced_surfaces(spec, Pose2D(float(x), float(y), yaw + math.pi), HFOV_FAST)
        samples.append({"s_m": round(float(si), 2), "x": round(float(x), 2), "y": round(float(y), 2),
                        "yaw_deg": round(math.degrees(yaw), 1), "plain": round(v.plain_fraction, 3),
                        "plain_backward": round(vb.plain_fraction, 3),
                        "median_distance_m": None if v.median_distance_m is None else round(v.median_distance_m, 2)})

    def stretch(at_least: float, key=lambda smp: smp["plain"]) -> dict:
        best, cur, start, best_start = 0.0, 0.0, None, None
        for smp in samples:
            if key(smp) >= at_least:
                if cur == 0.0:
                    start = smp
                cur += step_m
                if cur > best:
                    best, best_start = cur, start
            else:
                cur = 0.0
        frac = sum(key(smp) >= at_least for smp in samples) / max(1, len(samples))
        return {"fraction_of_path": round(frac, 3), "longest_m": round(best, 2),
                "longest_starts_at": None if best_start is None else [best_start["x"], best_start["y"],
                                                                       best_start["yaw_deg"]]}

    return {"map": map_name, "task": task, "start": [t.start_x, t.start_y, math.degrees(t.start_yaw_rad)],
            "goal": [t.goal_x, t.goal_y], "path_length_m": round(length, 2), "step_m": step_m,
            "clearance_m": planner.config.clearance_m,
            "plain_at_least_half": stretch(0.5), "plain_at_least_80pct": stretch(0.8),
            "backward": {"plain_at_least_half": stretch(0.5, lambda smp: smp["plain_backward"]),
                         "plain_at_least_80pct": stretch(0.8, lambda smp: smp["plain_backward"])},
            "better_direction": {"plain_at_least_half": stretch(0.5, lambda smp: min(smp["plain"], smp["plain_backward"])),
                                 "plain_at_least_80pct": stretch(0.8, lambda smp: min(smp["plain"], smp["plain_backward"])),
                                 "switches": _switches(samples)},
            "samples": samples}


def _switches(samples: list[dict], margin: float = 0.2) -> int:
    """Driving-direction changes of a rule that drives forward unless the backward view is plainer by less than
    ``margin`` (hysteresis: switch only when the other direction's plain fraction is lower by ``margin``)."""
    forward, n = True, 0
    for smp in samples:
        here, other = (smp["plain"], smp["plain_backward"]) if forward else (smp["plain_backward"], smp["plain"])
        if other < here - margin:
            forward, n = not forward, n + 1
    return n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--maps", default="map1,map2,map3,map5,map6,map7")
    ap.add_argument("--step", type=float, default=0.25)
    ap.add_argument("--clearance", type=float, default=None, help="GridPathConfig.clearance_m (default: the planner's)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "results" / "route_view.json"))
    a = ap.parse_args()
    routes = [route_profile(m.strip(), step_m=a.step, clearance_m=a.clearance) for m in a.maps.split(",") if m.strip()]
    out = {"script": "scripts/route_view.py", "machine": machine_info(), "hfov_deg": round(math.degrees(HFOV_FAST), 2),
           "routes": routes}
    Path(a.out).write_text(json.dumps(out, indent=1))
    for r in routes:
        h, e = r["plain_at_least_half"], r["plain_at_least_80pct"]
        print(f"{r['map']}: {r['path_length_m']:.1f} m; plain >= 50% of the view on {100 * h['fraction_of_path']:.0f}% "
              f"of the path (longest {h['longest_m']:.2f} m from {h['longest_starts_at']}), >= 80% on "
              f"{100 * e['fraction_of_path']:.0f}% (longest {e['longest_m']:.2f} m); backward "
              f"{100 * r['backward']['plain_at_least_half']['fraction_of_path']:.0f}%, the better direction per sample "
              f"{100 * r['better_direction']['plain_at_least_half']['fraction_of_path']:.0f}% "
              f"({r['better_direction']['switches']} switches)")
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
