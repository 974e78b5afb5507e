"""04 - Jerk-limited re-timing of an OMPL path with ruckig.

Informed RRT* (OMPL, Reeds-Shepp space, on the ``training`` map's known grid)
returns a geometric path, timed at a constant 0.3 m/s: the speed jumps from 0
to cruise at the start, at every cusp and at the end, so acceleration and jerk
are unbounded.  ``RuckigTimeParametrizer.parametrize`` re-times the same
poses with ruckig (community edition) along arc length: rest to rest, a stop
at every cusp, speed, acceleration and jerk within the limits of its
``RuckigConfig``.  The planner is used bare (no filter): this example is only
about timing.

The geometric path is ``Plan.info["path_poses"]``; the limits are checked by
finite differences of the arc length ruckig controls
(``parametrize_profile`` = ``parametrize`` plus that arc-length profile).

    python examples/04_ruckig_over_ompl_path.py [--quick] [--iterations 1000] [--rrd /tmp/04.rrd]

``--quick``: 200 RRT iterations.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
from dataclasses import dataclass

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from splam_filter.core.events import EventHub, Kinds, emit  # noqa: E402
from splam_filter.core.types import Goal, PlanningRequest, Pose2D  # noqa: E402
from splam_filter.planners.informed_rrt import InformedRRTConfig, InformedRRTPlanner  # noqa: E402
from splam_filter.planners.ruckig_param import RuckigConfig, RuckigTimeParametrizer  # noqa: E402
from splam_filter.sim.grid import map_to_grid  # noqa: E402
from splam_filter.sim.maps import get_task, load_map  # noqa: E402


@dataclass(frozen=True)
class Args:
    map: str = "training"
    task: str = "walk_east"  # near the east wall facing north, goal at the west wall: the path reverses once (a cusp)
    iterations: int = 1000
    quick: bool = False  # 200 iterations
    seed: int = 3
    rrd: str = ""


def derivatives(t_s: np.ndarray, s_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Speed, acceleration and jerk along arc length by finite differences (m/s, m/s^2, m/s^3)."""
    v = np.gradient(s_m, t_s)
    a = np.gradient(v, t_s)
    return v, a, np.gradient(a, t_s)


def _summary(traj, s_m: np.ndarray) -> dict[str, float]:
    """Maxima of speed (per direction), |acceleration|, |jerk|, and the speeds where the robot must be at rest."""
    v, a, j = derivatives(traj.t_s, s_m)
    d = traj.direction[:-1]
    seg_v = np.diff(s_m) / np.diff(traj.t_s)  # mean speed of each sample interval
    cusps = np.flatnonzero(d[1:] != d[:-1]) + 1  # sample indices where the direction flips
    at_cusps = [max(seg_v[i - 1], seg_v[i]) for i in cusps]
    return {
        "v max forward (m/s)": float(seg_v[d > 0].max()) if (d > 0).any() else 0.0,
        "v max backward (m/s)": float(seg_v[d < 0].max()) if (d < 0).any() else 0.0,
        "|a| max (m/s^2)": float(np.abs(a).max()),
        "|j| max (m/s^3)": float(np.abs(j).max()),
        "speed at start, end (m/s)": float(max(seg_v[0], seg_v[-1])),
        "speed at cusps (m/s)": float(max(at_cusps)) if at_cusps else 0.0,
    }


def run(args: Args) -> dict:
    spec = load_map(args.map)
    task = get_task(spec, args.task)
    grid = map_to_grid(spec, resolution_m=0.05)
    hub = EventHub()
    logger = None
    if args.rrd:
        from splam_filter.rerun_log import RerunLogger

        logger = RerunLogger(args.rrd, app_id="splam_filter_example_04").attach(hub)
        logger.log_map(spec)
    iterations = 200 if args.quick else args.iterations
    rrt = InformedRRTPlanner(InformedRRTConfig(max_iterations=iterations, turning_radius_m=0.5), hub=hub)
    request = PlanningRequest(Pose2D(task.start_x, task.start_y, task.start_yaw_rad),
                              Goal(task.goal_x, task.goal_y, task.goal_tolerance_m), world=grid, seed=args.seed)
    plan = rrt.plan(request)
    path = plan.info["path_poses"]
    print(f"planner    : {rrt!r} (bare), {plan.info['iterations']} iterations, map '{spec.name}' task '{task.name}'")
    print(f"path       : {len(path)} poses, {plan.info['cost_m']:.2f} m, "
          f"{int(np.count_nonzero(np.diff(plan.trajectory.direction[:-1]) != 0))} cusp(s)")

    cfg = RuckigConfig()
    ruckig = RuckigTimeParametrizer(config=cfg)
    traj, s = ruckig.parametrize_profile(path)
    emit(hub, Kinds.PLAN, 0.0, generator=repr(ruckig), trajectory=traj)
    rows = {"constant speed": _summary(plan.trajectory, plan.trajectory.arc_length_m()), "ruckig": _summary(traj, s)}
    limits = {"v max forward (m/s)": cfg.v_max_forward_mps, "v max backward (m/s)": cfg.v_max_backward_mps,
              "|a| max (m/s^2)": cfg.a_max_mps2, "|j| max (m/s^3)": cfg.j_max_mps3,
              "speed at start, end (m/s)": 0.0, "speed at cusps (m/s)": 0.0}
    print(f"{'':28s}{'constant speed':>16s}{'ruckig':>10s}{'limit':>8s}")
    for key, lim in limits.items():
        print(f"{key:28s}{rows['constant speed'][key]:16.3f}{rows['ruckig'][key]:10.3f}{lim:8.3f}")
    print(f"{'duration (s)':28s}{plan.trajectory.duration_s:16.2f}{traj.duration_s:10.2f}")
    print("  (constant speed: the robot is at rest before t0 and after the end, so the speed jumps there and at cusps;")
    print("   maxima are finite differences of the sampled profiles: ~1% above a limit at ruckig's piece joints is sampling)")
    print(f"endpoints  : start {np.allclose(traj.poses[0], path[0])}, end {np.allclose(traj.poses[-1], path[-1])} "
          f"(the re-timed trajectory passes through both exactly)")
    if logger is not None:
        logger.close()
        print(f"rerun log  : {args.rrd}  (open with: rerun {args.rrd})")
    return {"plan": plan, "trajectory": traj, "arc_length_m": s, "config": cfg, "rows": rows}


def parse(argv: list[str] | None) -> Args:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for f in dataclasses.fields(Args):
        if isinstance(f.default, bool):
            ap.add_argument(f"--{f.name.replace('_', '-')}", action="store_true")
        else:
            ap.add_argument(f"--{f.name.replace('_', '-')}", type=type(f.default), default=f.default)
    return Args(**vars(ap.parse_args(argv)))


def main(argv: list[str] | None = None) -> int:
    run(parse(argv))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
