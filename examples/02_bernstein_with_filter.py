"""02 - Bernstein curves, re-timed by Ruckig, under the SLAM safety filter, on a known map.

The stack is ``SlamSafetyFilter<Ruckig<Bernstein(degree=7)>>``: the Bernstein
planner optimises a Bezier curve on the map's known occupancy grid, Ruckig
re-times it with jerk limits, and the filter scores the first 1 m of every plan.

The robot starts as the ``training`` map's ``plain_wall_turn`` task: 1.25 m from
the featureless (plain) north wall, facing the feature-rich east wall.  Two goals:

1. ahead and slightly left: the curve's first metre turns ~16 deg and keeps
   enough of the east wall in view (N3D ~150: the shipped table wants about 150
   points for a forward step) -> SAFE, the plan is returned unchanged;
2. further left, towards the plain wall: the first metre turns ~24 deg and the
   camera would lose most of its map points -> VETOED, a 1 m recovery arc is
   executed instead and Bernstein replans from its end; the decision records
   the verdict, the score, the chosen candidate and the committed prefix (the recovery arc the robot runs).

The perception state is SYNTHETIC: random points on the map's rich (dense) and
sparse (few) walls and boxes -- none on plain ones -- kept where the camera at
the start pose sees them, as a monocular SLAM system would report its tracked
map points (the real ones come from SLAM; occlusion by boxes is ignored here).
The scorer reads the shipped, learned Q table (``splam_filter.core.shipped.default_table()``) with its
threshold calibrated for own SLAM; it was learned with the fast 320x240 camera profile and refuses another
camera, so the synthetic camera here is that profile.  Its measured worth: docs/RESULTS.md.

    python examples/02_bernstein_with_filter.py [--rrd /tmp/02.rrd] [--seed 0]

It runs in about a second (two plans and one replan), so it has no budget knob.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
from dataclasses import dataclass

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from splam_filter.bernstein import BernsteinConfig, BernsteinPlanner  # noqa: E402
from splam_filter.core.events import EventHub, Kinds, emit  # noqa: E402
from splam_filter.core.filter import FilterConfig, FilterDecision, SlamSafetyFilter  # noqa: E402
from splam_filter.core.shipped import default_table, default_threshold  # noqa: E402
from splam_filter.core.scorers import QTableScorer  # noqa: E402
from splam_filter.core.types import (  # noqa: E402
    CameraModel,
    Goal,
    Plan,
    PlanningRequest,
    Pose2D,
    camera_mount,
)
from splam_filter.planners.ruckig_param import RuckigTimeParametrizer  # noqa: E402
from splam_filter.sim.grid import map_to_grid  # noqa: E402
from splam_filter.sim.maps import get_task, load_map  # noqa: E402
from splam_filter.testing.synthetic import synthetic_perception  # noqa: E402


@dataclass(frozen=True)
class Args:
    map: str = "training"
    task: str = "plain_wall_turn"  # its start pose is used; the goals are below
    safe_goal_x: float = 5.0  # ahead, slightly left: a gentle turn
    safe_goal_y: float = 8.8
    turn_goal_x: float = 5.5  # further left: the plan turns towards the plain north wall
    turn_goal_y: float = 9.5
    max_points: int = 2000
    threshold: float = float("nan")  # NaN: the shipped table's calibrated threshold for own SLAM
    seed: int = 0
    rrd: str = ""  # write a rerun log here ("" = none)


# ---------------------------------------------------------------- printing
RULES = {
    "alignment": "the safe arc whose end best aligns with the planned path",
    "aligned_margin": "the best-aligned safe arc lies next to an unsafe one, so the best-aligned safe arc that does not",
    "best_score": "every safe arc lies next to an unsafe one (or the paper's rule was chosen): the highest-scoring safe arc",
    "best_effort": "no arc was safe; the highest-scoring one",
}


def describe(d: FilterDecision, plan: Plan) -> list[str]:
    s = d.step
    lines = [f"  verdict   : {d.verdict.value}  ({d.reason or 'step is safe'})",
             f"  next step : {s.direction.name.lower()} {s.length_m:.2f} m, turns {math.degrees(s.heading_change_rad):.1f} deg, "
             f"N3D {s.n3d}, score {d.step_score:.2f} vs threshold {d.threshold:g}"]
    if d.chosen is not None:
        c = d.chosen
        n_safe = sum(x.safe for x in d.candidates)
        lines.append(f"  recovery  : {c.direction.name.lower()} arc {math.degrees(c.deviation_rad):+.0f} deg, N3D {c.features.n3d}, "
                     f"score {c.score:.2f}; {n_safe}/{len(d.candidates)} candidates safe, {len(d.rejected)} rejected (collision)")
        lines.append(f"  rule      : '{d.choice_rule}' - {RULES.get(d.choice_rule, d.choice_rule)}")
        end = (f"({c.features.end_pose.x:.2f}, {c.features.end_pose.y:.2f}, "
               f"{math.degrees(c.features.end_pose.yaw):.0f} deg)")
        if plan.info.get("replan_error"):  # ReplanFailurePolicy.ARC_ONLY: the arc alone, the next cycle plans
            lines.append(f"  commit    : the recovery arc ({plan.commit.length_m:.2f} m) alone: Bernstein found no "
                         f"plan from its end {end}, so the robot runs the arc and plans again from there")
        else:
            lines.append(f"  commit    : the recovery arc ({plan.commit.length_m:.2f} m, until t = "
                         f"{plan.trajectory.t_s[plan.commit.end_index]:.2f} s) runs first; Bernstein replanned from {end}")
    lines.append(f"  plan      : {plan.trajectory}, ends at ({plan.trajectory.end.x:.2f}, {plan.trajectory.end.y:.2f}); "
                 f"filter {d.elapsed_s * 1e3:.1f} ms, planners {d.inner_elapsed_s * 1e3:.0f} ms")
    return lines


def run(args: Args) -> dict:
    spec = load_map(args.map)
    task = get_task(spec, args.task)
    grid = map_to_grid(spec, resolution_m=0.05)
    hub = EventHub()
    logger = None
    if args.rrd:
        from splam_filter.rerun_log import RerunLogger

        logger = RerunLogger(args.rrd, app_id="splam_filter_example_02").attach(hub)
        logger.log_map(spec)
    # the simulator's fast profile (the shipped table's): 320x240, 45 deg vertical FOV, 0.3 m high, 0.1 m ahead
    camera = CameraModel.from_fovy(320, 240, 45.0, camera_mount(0.1, 0.0, 0.3))
    start = Pose2D(task.start_x, task.start_y, task.start_yaw_rad)
    perception = synthetic_perception(spec, start, camera, np.random.default_rng(args.seed), args.max_points)
    emit(hub, Kinds.SLAM_FRAME, 0.0, backend="synthetic", frame_index=0, tracking=perception.tracking,
         world_from_camera=perception.world_from_camera, points_world=perception.points_world)

    table = default_table()
    threshold = default_threshold("own", table) if math.isnan(args.threshold) else args.threshold
    planner = SlamSafetyFilter(RuckigTimeParametrizer(BernsteinPlanner(BernsteinConfig(), hub=hub)),
                               QTableScorer(table), FilterConfig(threshold=threshold), hub)
    print(f"stack      : {planner!r}")
    print(f"scorer     : {planner.scorer!r}  (the shipped, LEARNED table; threshold calibrated for own SLAM)")
    print(f"perception : {len(perception.points_world)} SYNTHETIC map points on the textured walls in view "
          f"(the real ones come from SLAM)")
    print(f"start      : map '{spec.name}', task '{task.name}' start ({start.x:.2f}, {start.y:.2f}, "
          f"{math.degrees(start.yaw):.0f} deg): facing the rich east wall, the plain north wall to the left")
    out: dict = {"stack": repr(planner), "n_points": len(perception.points_world), "decisions": [], "plans": []}
    base = PlanningRequest(start, Goal(args.safe_goal_x, args.safe_goal_y), world=grid, perception=perception, seed=args.seed)
    for label, goal in (("gentle turn", Goal(args.safe_goal_x, args.safe_goal_y)),
                        ("turn towards the plain wall", Goal(args.turn_goal_x, args.turn_goal_y))):
        plan = planner.plan(dataclasses.replace(base, goal=goal))
        d = plan.interventions[-1]
        print(f"goal ({goal.x:.1f}, {goal.y:.1f}) - {label}:")
        print("\n".join(describe(d, plan)))
        out["decisions"].append(d)
        out["plans"].append(plan)
    if logger is not None:
        logger.close()
        print(f"rerun log  : {args.rrd}  (open with: rerun {args.rrd})")
    return out


def parse(argv: list[str] | None) -> Args:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for f in dataclasses.fields(Args):
        ap.add_argument(f"--{f.name.replace('_', '-')}", type=type(f.default), default=f.default)
    return Args(**vars(ap.parse_args(argv)))


def main(argv: list[str] | None = None) -> int:
    run(parse(argv))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
