"""05 - The closed loop: a filtered planner drives the simulated robot while a real monocular SLAM tracks it.

``Navigator`` runs ``SlamSafetyFilter<NavStack<InformedRRT*, TEB>>`` (or ``SlamSafetyFilter<Ruckig<Bernstein>>``
on the known map) in the MuJoCo ``training`` room: every cycle it builds the perception state from SLAM (map
points and camera pose mapped into the odometry frame by the SLAM-to-odometry Sim(3)), scans with the planar
range sensor into an online costmap (navigation stack only), plans, lets the filter veto or pass the next
~1 m, executes it while SLAM tracks every rendered frame, and judges SLAM failure against ground truth.

The scorer reads the shipped, LEARNED Q table (``splam_filter.core.shipped.default_table()``, learned with own
SLAM at 320x240, the default ``--profile fast``; it refuses another camera) with its threshold calibrated for the
SLAM backend: own SLAM's, or with ORB-SLAM3 the one measured on ORB-SLAM3 random walks when the table records it
(``scripts/orbslam3_transfer.py``, ``docs/results/orbslam3_transfer.json``); a backend without one gets own
SLAM's, with a warning that the transfer is assumed, not measured.  Its measured worth: docs/RESULTS.md.

    python examples/05_closed_loop_navigation.py [--slam own|orbslam3] [--stack navstack|bernstein]
                                                [--profile fast|default] [--max-cycles 40] [--rrd run.rrd]

ORB-SLAM3 is paced to the camera rate, so with it the run takes at least its simulated time.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections import Counter
from dataclasses import dataclass, fields

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from splam_filter.core.events import EventHub  # noqa: E402
from splam_filter.core.filter import FilterConfig, SlamSafetyFilter  # noqa: E402
from splam_filter.core.shipped import default_table, default_threshold  # noqa: E402
from splam_filter.core.scorers import QTableScorer  # noqa: E402
from splam_filter.core.types import Goal, Pose2D  # noqa: E402
from splam_filter.slam.registry import make_backend  # noqa: E402
from splam_filter.sim.maps import get_task, load_map  # noqa: E402
from splam_filter.sim.navigator import Navigator, NavigatorConfig, NavResult, map_knowledge  # noqa: E402
from splam_filter.sim.robot import DiffDriveRobot  # noqa: E402
from splam_filter.sim.world import CameraConfig, World  # noqa: E402


@dataclass(frozen=True)
class Args:
    map: str = "training"
    # walk_ne: the task where the filter kept SLAM alive to the goal (docs/results/eval/training_walk_ne); at the
    # exact start of `default` own SLAM is lost in the initialisation's second manoeuvre, before any plan
    task: str = "walk_ne"
    slam: str = "own"  # own | orbslam3
    stack: str = "navstack"  # navstack (online costmap) | bernstein (known map)
    profile: str = "fast"  # fast 320x240 | default 640x480
    max_cycles: int = 40
    rrt_iterations: int = 600
    threshold: float = float("nan")  # NaN: the shipped table's calibrated threshold
    seed: int = 0
    rrd: str = ""


def build_generator(args: Args, hub: EventHub | None):
    if args.stack == "bernstein":
        from splam_filter.bernstein import BernsteinPlanner
        from splam_filter.planners.ruckig_param import RuckigTimeParametrizer

        inner = RuckigTimeParametrizer(BernsteinPlanner())
    else:
        from splam_filter.planners.informed_rrt import InformedRRTConfig, InformedRRTPlanner
        from splam_filter.planners.nav_stack import NavStack
        from splam_filter.teb import TebConfig, TebOptimizer

        inner = NavStack(InformedRRTPlanner(InformedRRTConfig(max_iterations=args.rrt_iterations)), TebOptimizer(TebConfig()),
                         hub=hub)  # the stack reports a goal it moved out of collision (plan.goal_adjusted)
    table = default_table()
    threshold = (default_threshold(args.slam, table, transfer_from="own") if args.threshold != args.threshold
                 else args.threshold)
    return SlamSafetyFilter(inner, QTableScorer(table), FilterConfig(threshold=threshold), hub=hub)


def run(args: Args) -> NavResult:
    spec = load_map(args.map)
    task = get_task(spec, args.task)
    camera = CameraConfig.fast() if args.profile == "fast" else CameraConfig.default()
    hub = EventHub() if args.rrd else None
    logger = None
    with World.from_spec(spec, camera=camera) as world:
        if hub is not None:
            from splam_filter.rerun_log import RerunLogger

            logger = RerunLogger(args.rrd).attach(hub)
            logger.log_map(spec)
            logger.log_camera(world.camera_model())
        gen = build_generator(args, hub)
        start = Pose2D(task.start_x, task.start_y, task.start_yaw_rad)
        robot = DiffDriveRobot(world, start=start, hub=hub)  # the task's start: a map's centre may be inside a wall
        slam = make_backend(args.slam, world.camera_model(), hub=hub, seed=args.seed)
        kw = map_knowledge(spec, world, known_map=args.stack == "bernstein")  # known grid, or costmap + range sensor
        print(f"{gen!r} with {args.slam} SLAM on {spec.name}:{task.name}, camera {camera.width_px}x{camera.height_px}")
        try:
            nav = Navigator(robot, gen, slam, NavigatorConfig(max_cycles=args.max_cycles), hub=hub,
                            backend_name=args.slam, **kw)
            res = nav.run(start,
                          Goal(task.goal_x, task.goal_y, task.goal_tolerance_m), np.random.default_rng(args.seed))
        finally:
            slam.close()
            if logger is not None:
                logger.close()
    verdicts = Counter(d.verdict.name for d in res.decisions)
    print(f"outcome  : {res.outcome.value} - {res.message}")
    print(f"cycles   : {res.cycles}, vetoes {res.n_vetoes}, decisions {dict(verdicts)}")
    print(f"driven   : {res.distance_m:.1f} m in {res.sim_time_s:.1f} s simulated ({res.wall_time_s:.1f} s wall); "
          f"{res.final_error_to_goal_m:.2f} m from the goal")
    if args.rrd:
        print(f"rerun log: {args.rrd} (open with: rerun {args.rrd})")
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    for f in fields(Args):
        ap.add_argument("--" + f.name.replace("_", "-"), type=type(f.default), default=f.default)
    ns = ap.parse_args(argv)
    run(Args(**{f.name: getattr(ns, f.name) for f in fields(Args)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
