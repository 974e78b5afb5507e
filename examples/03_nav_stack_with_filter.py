"""03 - The navigation stack (Informed RRT* + TEB) on an online costmap, under the SLAM safety filter.

The map is NOT given to the planner: a simulated planar range sensor
(``splam_filter.sim.sensors.RangeSensor``, MuJoCo rays in the ``map5`` office
world, fast 320x240 camera profile) takes a few scans, an ``OnlineCostmap``
integrates them (unknown cells count as free, as the paper's navigation stack
does), and ``SlamSafetyFilter<NavStack<InformedRRT*, TEB>>`` plans on that grid:
OMPL's Informed RRT* in Reeds-Shepp space finds the global path, TEB refines
its first 2 m, and the filter scores the first 1 m before anything moves.

The perception state is SYNTHETIC: random points on the map's rich and sparse
walls and boxes (none on plain ones) in view of the camera at the start pose,
standing in for the map points a monocular SLAM system tracks (the real ones
come from SLAM; occlusion by boxes is ignored).  The scorer reads the shipped, learned Q table
(``splam_filter.core.shipped.default_table()``) with its threshold calibrated for own SLAM.

Informed RRT* runs with ``isolation="process"`` (each request in a fresh child
process, so a seed gives the same path whatever ran before); its iteration
budget is the reproducible one.

    python examples/03_nav_stack_with_filter.py [--quick] [--iterations 1000] [--rrd /tmp/03.rrd]

``--quick``: 200 RRT iterations (a few seconds in all, mostly building the MuJoCo world).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import time
from dataclasses import dataclass

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from splam_filter.core.events import EventHub, Kinds, emit  # noqa: E402
from splam_filter.core.filter import FilterConfig, SlamSafetyFilter  # noqa: E402
from splam_filter.core.shipped import default_table, default_threshold  # noqa: E402
from splam_filter.core.scorers import QTableScorer  # noqa: E402
from splam_filter.core.types import Goal, PlanningRequest, Pose2D  # noqa: E402
from splam_filter.planners.costmap import CostmapConfig, OnlineCostmap  # noqa: E402
from splam_filter.planners.informed_rrt import InformedRRTConfig, InformedRRTPlanner  # noqa: E402
from splam_filter.planners.nav_stack import NavStack, NavStackConfig  # noqa: E402
from splam_filter.sim.maps import get_task, load_map  # noqa: E402
from splam_filter.sim.sensors import RangeSensor  # noqa: E402
from splam_filter.sim.world import CameraConfig, World  # noqa: E402
from splam_filter.teb import TebConfig, TebOptimizer  # noqa: E402
from splam_filter.testing.synthetic import synthetic_perception  # noqa: E402


@dataclass(frozen=True)
class Args:
    map: str = "map5"
    task: str = "default"  # its start pose (south-west room, facing east); the goal is below
    goal_x: float = 8.0  # across the south-west room, past the box at (7, 5)
    goal_y: float = 6.0
    iterations: int = 1000  # Informed RRT* iterations (InformedRRTConfig's default)
    quick: bool = False  # 200 iterations
    seed: int = 1
    rrd: str = ""  # write a rerun log here ("" = none)


#: the poses the range sensor scans from: the start, 2 m ahead, and 3 m to its left facing north (base frame offsets)
SCAN_OFFSETS = ((0.0, 0.0, 0.0), (2.0, 0.0, 0.0), (0.0, 3.0, math.pi / 2))

def _offset(p: Pose2D, dx: float, dy: float, dyaw: float) -> Pose2D:
    c, s = math.cos(p.yaw), math.sin(p.yaw)
    return Pose2D(p.x + c * dx - s * dy, p.y + s * dx + c * dy, p.yaw + dyaw)


def run(args: Args) -> dict:
    spec = load_map(args.map)
    task = get_task(spec, args.task)
    start = Pose2D(task.start_x, task.start_y, task.start_yaw_rad)
    hub = EventHub()
    logger = None
    if args.rrd:
        from splam_filter.rerun_log import RerunLogger

        logger = RerunLogger(args.rrd, app_id="splam_filter_example_03").attach(hub)
        logger.log_map(spec)

    t0 = time.perf_counter()
    with World.from_spec(spec, CameraConfig.fast()) as world:
        t_world = time.perf_counter() - t0
        sensor = RangeSensor(world)
        costmap = OnlineCostmap(CostmapConfig(origin_xy=(0.0, 0.0), width_m=spec.size_x_m, height_m=spec.size_y_m,
                                              max_range_m=sensor.config.max_range_m))
        for off in SCAN_OFFSETS:
            pose = _offset(start, *off)
            scan = sensor.scan(pose)
            costmap.integrate(pose, scan.angles_rad, scan.ranges_m, max_range_m=scan.max_range_m)
        camera = world.camera_model()
    grid = costmap.grid()
    known = 1.0 - float(grid.unknown.mean())
    print(f"world      : {world!r} built in {t_world:.1f} s")
    print(f"costmap    : {costmap!r}: {int(grid.occupied.sum())} occupied cells, {100 * known:.0f}% of the map observed "
          f"(unknown = free for the planner)")

    iterations = 200 if args.quick else args.iterations
    rrt = InformedRRTPlanner(InformedRRTConfig(max_iterations=iterations, turning_radius_m=0.4, isolation="process"), hub=hub)
    teb = TebOptimizer(TebConfig(n_poses=20, min_obstacle_dist_m=0.3))
    table = default_table()
    stack = SlamSafetyFilter(NavStack(rrt, teb, NavStackConfig(horizon_m=2.0), hub=hub),
                             QTableScorer(table), FilterConfig(threshold=default_threshold("own", table)), hub)
    perception = synthetic_perception(spec, start, camera, np.random.default_rng(args.seed))
    emit(hub, Kinds.SLAM_FRAME, 0.0, backend="synthetic", frame_index=0, tracking=perception.tracking,
         world_from_camera=perception.world_from_camera, points_world=perception.points_world)
    print(f"stack      : {stack!r}  (Informed RRT*: {iterations} iterations, one child process per request)")
    print(f"scorer     : {stack.scorer!r}  (the shipped, LEARNED table; threshold calibrated for own SLAM)")
    print(f"perception : {len(perception.points_world)} SYNTHETIC map points in view (the real ones come from SLAM)")

    request = PlanningRequest(start, Goal(args.goal_x, args.goal_y), world=grid, perception=perception, seed=args.seed)
    plan = stack.plan(request)
    d = plan.interventions[-1]
    s = d.step
    print(f"request    : ({start.x:.1f}, {start.y:.1f}, {math.degrees(start.yaw):.0f} deg) -> goal ({args.goal_x:.1f}, {args.goal_y:.1f})")
    print(f"verdict    : {d.verdict.value}  ({d.reason or 'step is safe'})")
    print(f"next step  : {s.direction.name.lower()} {s.length_m:.2f} m, turns {math.degrees(s.heading_change_rad):.1f} deg, "
          f"N3D {s.n3d}, score {d.step_score:.2f} vs threshold {d.threshold:g}")
    if d.chosen is not None:
        c = d.chosen
        print(f"recovery   : {c.direction.name.lower()} arc {math.degrees(c.deviation_rad):+.0f} deg, score {c.score:.2f} "
              f"('{d.choice_rule}'), committed ({plan.commit.length_m:.2f} m), then the stack replanned")
    info = plan.info
    print(f"plan       : {plan.trajectory}; global path {len(info['global_path'])} poses, TEB refined "
          f"{info['horizon_samples']} poses ({info['teb']['status']}, {info['teb']['iterations']} IPOPT iterations)")
    print(f"time       : planners {d.inner_elapsed_s:.2f} s, filter {d.elapsed_s * 1e3:.1f} ms")
    if logger is not None:
        logger.close()
        print(f"rerun log  : {args.rrd}  (open with: rerun {args.rrd})")
    return {"stack": repr(stack), "decision": d, "plan": plan, "grid": grid}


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
