"""01 - Wrap your own planner with the SLAM safety filter.

Your planner is a plain function ``request -> Trajectory``; ``@slam_safety_filter``
turns it into a ``SlamSafetyFilter<FunctionGenerator(...)>`` that scores the next
~1 m of every plan and, when it would hurt monocular SLAM, splices in a 1 m
recovery arc and replans from its end.

The scorer reads the shipped, learned Q table (``splam_filter.core.shipped.default_table()``: offline
Q-learning on labelled random walks in the ``training`` map with own SLAM at 320x240) and the filter uses
its calibrated threshold for own SLAM.  What it is worth is measured in docs/RESULTS.md (on held-out walks it
ranks failing steps below safe ones, and N3D alone ranks them better).  Turns beyond the table's 30 deg score
-inf (vetoed).  The table refuses a camera other than the one it was learned with, so the synthetic camera
here is that profile (320x240, 45 deg vertical field of view).

The perception state is synthetic: 2000 map points on a wall 3 m ahead of the
robot, as a SLAM system tracking a textured wall would report them.

    python examples/01_wrap_your_planner.py [--goal-x -2 --goal-y 2 --n-points 2000]
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

import numpy as np

from splam_filter.core.filter import FilterConfig, slam_safety_filter
from splam_filter.core.shipped import default_table, default_threshold
from splam_filter.core.scorers import QTableScorer
from splam_filter.core.types import (
    CameraModel,
    Goal,
    PerceptionState,
    PlanningRequest,
    Pose2D,
    Trajectory,
    camera_mount,
    wrap_angle,
)


@dataclass(frozen=True)
class Args:
    goal_x: float = -2.0  # the goal is behind and to the left: the naive planner turns ~135 deg in place
    goal_y: float = 2.0
    n_points: int = 2000
    seed: int = 0


# ---------------------------------------------------------------- your planner (plain numpy)
SPEED_MPS, TURN_RATE_RADPS = 0.3, 0.5


def turn_then_drive(request: PlanningRequest) -> Trajectory:
    """Turn in place to face the goal, then drive straight to it (reverse if the goal is close behind)."""
    s, g = request.start, request.goal
    yaw_goal = math.atan2(g.y - s.y, g.x - s.x)
    dist = math.hypot(g.x - s.x, g.y - s.y)
    turn = float(wrap_angle(yaw_goal - s.yaw))
    n_turn = max(1, int(abs(turn) / math.radians(5.0)))
    n_line = max(1, int(dist / 0.05))
    yaw = s.yaw + turn * np.linspace(0.0, 1.0, n_turn + 1)
    t_turn = abs(turn) / TURN_RATE_RADPS * np.linspace(0.0, 1.0, n_turn + 1) + 1e-3 * np.arange(n_turn + 1)
    u = np.linspace(0.0, 1.0, n_line + 1)[1:]
    line = np.column_stack([s.x + u * (g.x - s.x), s.y + u * (g.y - s.y), np.full(n_line, yaw_goal)])
    poses = np.vstack([np.column_stack([np.full(n_turn + 1, s.x), np.full(n_turn + 1, s.y), wrap_angle(yaw)]), line])
    t = np.concatenate([t_turn, t_turn[-1] + u * dist / SPEED_MPS])
    return Trajectory(t, poses, np.ones(len(t), dtype=np.int8))


# ---------------------------------------------------------------- a synthetic SLAM state
def wall_of_points(robot: Pose2D, n_points: int, seed: int) -> PerceptionState:
    rng = np.random.default_rng(seed)
    camera = CameraModel.from_fovy(320, 240, 45.0, camera_mount(0.0, 0.0, 0.3))  # the table's camera profile
    lateral = rng.uniform(-3.0, 3.0, n_points)
    height = rng.uniform(0.0, 2.0, n_points)
    c, s = math.cos(robot.yaw), math.sin(robot.yaw)
    pts = np.column_stack([robot.x + 3.0 * c - lateral * s, robot.y + 3.0 * s + lateral * c, height])
    return PerceptionState(pts, robot.world_from_base() @ camera.base_from_camera_matrix(), camera)


def main(args: Args) -> dict:
    table = default_table()
    planner = slam_safety_filter(QTableScorer(table), FilterConfig(threshold=default_threshold("own", table)))(turn_then_drive)
    start = Pose2D(0.0, 0.0, 0.0)
    request = PlanningRequest(start, Goal(args.goal_x, args.goal_y), perception=wall_of_points(start, args.n_points, args.seed))
    plan = planner(request)
    d = plan.interventions[-1]
    print(f"generator : {plan.generator}")
    print(f"scorer    : {planner.scorer!r}  (the shipped, LEARNED table; threshold calibrated for own SLAM)")
    print(f"verdict   : {d.verdict.value}  ({d.reason or 'step is safe'})")
    print(f"next step : {d.step.direction.name.lower()}, turns {math.degrees(d.step.heading_change_rad):.1f} deg, "
          f"N3D {d.step.n3d}, score {d.step_score:.2f} vs threshold {d.threshold}")
    if d.chosen is not None:
        c = d.chosen
        n_safe = sum(x.safe for x in d.candidates)
        print(f"recovery  : {c.direction.name.lower()} arc, {math.degrees(c.deviation_rad):+.0f} deg, N3D {c.features.n3d}, "
              f"score {c.score:.2f} ({d.choice_rule}); {n_safe}/{len(d.candidates)} candidates safe")
        print(f"commit    : the robot executes the recovery arc ({plan.commit.length_m:.2f} m, samples "
              f"0..{plan.commit.end_index}), then plans again; replanned from ({c.features.end_pose.x:.2f}, "
              f"{c.features.end_pose.y:.2f})")
    print(f"trajectory: {plan.trajectory}; filter time {d.elapsed_s * 1e3:.2f} ms (first call: includes warm-up)")
    return {"verdict": d.verdict.value, "plan": plan}


def parse() -> Args:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for name, default in Args().__dict__.items():
        ap.add_argument(f"--{name.replace('_', '-')}", type=type(default), default=default)
    return Args(**vars(ap.parse_args()))


if __name__ == "__main__":
    main(parse())
