"""07 - Your own re-timing wrapper around the filter, and the commitment it must carry.

A wrapper is a :class:`~splam_filter.core.wrapper.GeneratorWrapper`: it wraps any trajectory
generator (here ``SlamSafetyFilter<FunctionGenerator(turn_then_drive)>``), calls it through
``call_inner`` (checked: typed errors, a Plan with a Trajectory starting at the request's start)
and returns ``wrap_plan(inner_plan, new_trajectory)``.

When the filter vetoes the next step it splices in a recovery arc and *commits* the robot to it
(``Plan.commit``: that arc, the motion it scored, is what the robot runs before replanning).  A
wrapper that changes the trajectory must say where that commitment is on its output -- the required
hook ``carry_commitment`` -- or raise.  This one re-times every sample to a constant speed (in-place
turns at a constant yaw rate): the samples stay, only the times change, so the committed end is the
same sample index.  ``wrap_plan`` then checks that the carried prefix is the committed motion (same end
pose, same path) and refuses anything else with a ``CommitmentError``.

The scorer is the shipped, learned Q table with its threshold for own SLAM, and the map points are
SYNTHETIC (a wall ahead of the robot, seen by the table's 320x240 camera profile), as in example 01.

    python examples/07_user_retiming_wrapper.py [--speed-mps 0.15 --goal-x -2 --goal-y 2]
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

import numpy as np

from splam_filter.core.errors import CommitmentError
from splam_filter.core.filter import FilterConfig, FunctionGenerator, SlamSafetyFilter
from splam_filter.core.shipped import default_table, default_threshold
from splam_filter.core.scorers import QTableScorer
from splam_filter.core.types import CameraModel, Commitment, Goal, Plan, PlanningRequest, Pose2D, Trajectory, camera_mount, wrap_angle
from splam_filter.core.wrapper import GeneratorWrapper
from splam_filter.testing.fakes import fake_wall_perception


@dataclass(frozen=True)
class Args:
    speed_mps: float = 0.15  # the user's robot is slower than the planner assumes
    yaw_rate_radps: float = 0.3
    goal_x: float = -2.0  # behind and to the left: the planner turns ~135 deg in place -> vetoed
    goal_y: float = 2.0
    n_points: int = 2000


# ---------------------------------------------------------------- any planner (plain numpy)
def turn_then_drive(request: PlanningRequest) -> Trajectory:
    """Turn in place to face the goal (0.5 rad/s), then drive straight to it (0.3 m/s)."""
    s, g = request.start, request.goal
    yaw_goal = math.atan2(g.y - s.y, g.x - s.x)
    dist = math.hypot(g.x - s.x, g.y - s.y)
    turn = float(wrap_angle(yaw_goal - s.yaw))
    n_turn, n_line = max(1, int(abs(turn) / math.radians(5.0))), max(1, int(dist / 0.05))
    yaw = s.yaw + turn * np.linspace(0.0, 1.0, n_turn + 1)
    t_turn = abs(turn) / 0.5 * np.linspace(0.0, 1.0, n_turn + 1) + 1e-3 * np.arange(n_turn + 1)
    u = np.linspace(0.0, 1.0, n_line + 1)[1:]
    line = np.column_stack([s.x + u * (g.x - s.x), s.y + u * (g.y - s.y), np.full(n_line, yaw_goal)])
    poses = np.vstack([np.column_stack([np.full(n_turn + 1, s.x), np.full(n_turn + 1, s.y), wrap_angle(yaw)]), line])
    return Trajectory(np.concatenate([t_turn, t_turn[-1] + u * dist / 0.3]), poses, np.ones(len(poses), dtype=np.int8))


# ---------------------------------------------------------------- your wrapper
class ConstantSpeed(GeneratorWrapper):
    """Re-times the inner trajectory: every step at ``speed_mps`` (turns in place at ``yaw_rate_radps``)."""

    def __init__(self, inner, speed_mps: float, yaw_rate_radps: float) -> None:
        super().__init__(inner)  # TypeError unless inner is a TrajectoryGenerator
        if not (speed_mps > 0 and yaw_rate_radps > 0):
            raise ValueError("ConstantSpeed needs speed_mps > 0 and yaw_rate_radps > 0")
        self.speed_mps, self.yaw_rate_radps = speed_mps, yaw_rate_radps

    def _repr_args(self) -> str:
        return f"{self.speed_mps} m/s"

    def plan(self, request: PlanningRequest) -> Plan:
        inner_plan = self.call_inner(request)
        tr = inner_plan.trajectory
        ds = np.hypot(*np.diff(tr.poses[:, :2], axis=0).T)
        dyaw = np.abs(wrap_angle(np.diff(tr.poses[:, 2])))
        dt = np.maximum(np.maximum(ds / self.speed_mps, dyaw / self.yaw_rate_radps), 1e-3)
        retimed = Trajectory(tr.t_s[0] + np.concatenate([[0.0], np.cumsum(dt)]), tr.poses, tr.direction)
        return self.wrap_plan(inner_plan, retimed, info={**inner_plan.info, "retimed_by": repr(self)})

    def carry_commitment(self, inner_plan: Plan, new_trajectory: Trajectory) -> Commitment:
        # the samples are the inner ones, only the times change: the committed prefix ends at the same sample
        c = inner_plan.commit
        return Commitment.prefix(new_trajectory, c.end_index, c.source, c.reason)


class ForgetfulSpeed(ConstantSpeed):
    """The mistake the base refuses: dropping the commitment (the robot would run motion nobody scored)."""

    def carry_commitment(self, inner_plan: Plan, new_trajectory: Trajectory) -> Commitment:
        return None  # type: ignore[return-value]


def main(args: Args) -> dict:
    start = Pose2D(0.0, 0.0, 0.0)
    camera = CameraModel.from_fovy(320, 240, 45.0, camera_mount(0.0, 0.0, 0.3))  # the table's camera profile
    perception = fake_wall_perception(start, n_points=args.n_points, camera=camera)  # SYNTHETIC map points
    table = default_table()
    filt = SlamSafetyFilter(FunctionGenerator(turn_then_drive), QTableScorer(table),
                            FilterConfig(threshold=default_threshold("own", table)))
    stack = ConstantSpeed(filt, args.speed_mps, args.yaw_rate_radps)
    request = PlanningRequest(start, Goal(args.goal_x, args.goal_y), perception=perception)
    print(f"stack     : {stack!r}  (scorer: the shipped, LEARNED table; SYNTHETIC map points)")
    inner = filt.plan(request)
    plan = stack.plan(request)
    d = plan.interventions[-1]
    print(f"filter    : {d.verdict.value} ({d.reason or 'step is safe'})")
    out = {"plan": plan, "inner": inner, "refused": None}
    if plan.commit is None:
        print("commit    : none (nothing was vetoed): the robot runs the first ~1 m and replans")
        return out
    c, ci = plan.commit, inner.commit
    ex, ex_in = plan.prefix_to_execute(1.0), inner.prefix_to_execute(1.0)
    end = ex.end
    print(f"commit    : {c.reason} by {c.source}: samples 0..{c.end_index}, {c.length_m:.3f} m, ends at "
          f"({end.x:.3f}, {end.y:.3f}, {math.degrees(end.yaw):.1f} deg)")
    print(f"carried   : the filter's own plan commits samples 0..{ci.end_index} ({ci.length_m:.3f} m), run in "
          f"{ex_in.duration_s:.1f} s; after {stack!r}: the same arc, run in {ex.duration_s:.1f} s")
    print(f"executed  : plan.prefix_to_execute(1.0) -> {ex}; end pose moved by "
          f"{math.hypot(end.x - ex_in.end.x, end.y - ex_in.end.y):.1e} m")
    try:
        ForgetfulSpeed(filt, args.speed_mps, args.yaw_rate_radps).plan(request)
    except CommitmentError as e:
        out["refused"] = e
        print(f"refused   : a wrapper that drops the commitment -> {type(e).__name__}: {str(e)[:110]}...")
    return out


def parse() -> Args:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for name, default in Args().__dict__.items():
        ap.add_argument(f"--{name.replace('_', '-')}", type=type(default), default=default)
    return Args(**vars(ap.parse_args()))


if __name__ == "__main__":
    main(parse())
