"""Small fake generators and scorers for tests (every one is named Fake...).

Not for production use: they exist so the filter and the contract checker can
be tested against known behaviour and against each failure mode.
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable, Sequence

import numpy as np

from splam_filter.core.errors import PlannerTimeoutError, StartInvalidError
from splam_filter.core.protocols import Step
from splam_filter.core.steps import StepBatch
from splam_filter.core.types import (
    CameraModel,
    Goal,
    PerceptionState,
    Plan,
    PlanningRequest,
    Pose2D,
    Trajectory,
    camera_mount,
    wrap_angle,
)


def _turn_then_straight(start: Pose2D, goal: Goal, speed_mps: float, turn_rate_radps: float, spacing_m: float,
                        t0_s: float = 0.0) -> Trajectory:
    dx, dy = goal.x - start.x, goal.y - start.y
    dist = math.hypot(dx, dy)
    yaw_goal = math.atan2(dy, dx) if dist > 1e-9 else start.yaw
    turn = float(wrap_angle(yaw_goal - start.yaw))
    t, poses = [t0_s], [(start.x, start.y, start.yaw)]
    n_turn = int(math.ceil(abs(turn) / math.radians(5.0)))
    for i in range(1, n_turn + 1):
        t.append(t0_s + abs(turn) / turn_rate_radps * i / n_turn)
        poses.append((start.x, start.y, float(wrap_angle(start.yaw + turn * i / n_turn))))
    n_lin = max(1, int(math.ceil(dist / spacing_m)))
    t_turn = t[-1]
    for i in range(1, n_lin + 1):
        a = i / n_lin
        t.append(t_turn + dist / speed_mps * a if dist > 0 else t_turn + 0.1 * a)
        poses.append((start.x + a * dx, start.y + a * dy, yaw_goal))
    return Trajectory(np.array(t), np.array(poses), np.ones(len(t), dtype=np.int8))


class FakeStraightLineGenerator:
    """Turns in place to face the goal, then drives straight to it (deterministic).

    With a grid, raises StartInvalidError when the start cell is occupied or
    off the grid (so the contract's invalid-start check has something to find).
    Counts its calls in ``calls``.
    """

    def __init__(self, speed_mps: float = 0.4, turn_rate_radps: float = 0.5, spacing_m: float = 0.05) -> None:
        self.speed_mps = speed_mps
        self.turn_rate_radps = turn_rate_radps
        self.spacing_m = spacing_m
        self.calls = 0

    def plan(self, request: PlanningRequest) -> Plan:
        self.calls += 1
        if request.world is not None and bool(request.world.is_occupied(np.array([request.start.x, request.start.y]))):
            raise StartInvalidError(f"start ({request.start.x:.2f}, {request.start.y:.2f}) is occupied or off the grid",
                                    generator=repr(self))
        tr = _turn_then_straight(request.start, request.goal, self.speed_mps, self.turn_rate_radps, self.spacing_m)
        return Plan(tr, repr(self), info={"calls": self.calls})

    def __repr__(self) -> str:
        return "FakeStraightLine"


class FakeRandomGenerator:
    """Turn in place, then a straight line with seeded lateral noise in its middle: same seed, same plan.

    The noise moves only the straight part (the in-place turn stays in place), sideways to the line.
    """

    def plan(self, request: PlanningRequest) -> Plan:
        rng = np.random.default_rng(request.seed)
        tr = _turn_then_straight(request.start, request.goal, 0.4, 0.5, 0.05)
        P = np.array(tr.poses)
        n = len(P)
        moving = np.flatnonzero(np.hypot(P[:, 0] - P[0, 0], P[:, 1] - P[0, 1]) > 0)
        if moving.size >= 2:
            i0 = int(moving[0]) - 1  # the last in-place sample
            m = n - i0
            bump = np.sin(np.linspace(0, np.pi, m)) ** 2 * rng.normal(0, 0.05)
            yaw = P[-1, 2]
            P[i0:, 0] += -math.sin(yaw) * bump
            P[i0:, 1] += math.cos(yaw) * bump
        return Plan(Trajectory(tr.t_s, P, tr.direction), repr(self))

    def __repr__(self) -> str:
        return "FakeRandom"


class FakeSmoothCurveGenerator:
    """A smooth forward curve (cubic Hermite) leaving the start along its heading and reaching the goal.

    No in-place turns: the heading follows the tangent, so a plan spliced after a recovery arc joins it
    without a rotation (what a re-timer must handle without a natural break at the splice).  Constant
    speed ``speed_mps``; ``bend`` scales the tangents (curvier for larger values).
    """

    def __init__(self, speed_mps: float = 0.3, spacing_m: float = 0.05, bend: float = 1.0) -> None:
        self.speed_mps = speed_mps
        self.spacing_m = spacing_m
        self.bend = bend

    def plan(self, request: PlanningRequest) -> Plan:
        s, g = request.start, request.goal
        d = math.hypot(g.x - s.x, g.y - s.y)
        p0, p1 = np.array([s.x, s.y]), np.array([g.x, g.y])
        k = self.bend * max(d, 1e-3)
        m0 = k * np.array([math.cos(s.yaw), math.sin(s.yaw)])
        m1 = k * (p1 - p0) / max(d, 1e-9)
        u = np.linspace(0.0, 1.0, 400)[:, None]
        h00, h10, h01, h11 = 2 * u**3 - 3 * u**2 + 1, u**3 - 2 * u**2 + u, -2 * u**3 + 3 * u**2, u**3 - u**2
        xy = h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1
        seg = np.hypot(*np.diff(xy, axis=0).T)
        sc = np.concatenate([[0.0], np.cumsum(seg)])
        n = max(2, int(math.ceil(sc[-1] / self.spacing_m)) + 1)
        si = np.linspace(0.0, sc[-1], n)
        P = np.column_stack([np.interp(si, sc, xy[:, 0]), np.interp(si, sc, xy[:, 1])])
        dP = np.gradient(P, axis=0)
        yaw = np.arctan2(dP[:, 1], dP[:, 0])
        yaw[0] = s.yaw
        t = si / self.speed_mps
        return Plan(Trajectory(t, np.column_stack([P, wrap_angle(yaw)]), np.ones(n, dtype=np.int8)), repr(self))

    def __repr__(self) -> str:
        return "FakeSmoothCurve"


class FakeNondeterministicGenerator(FakeRandomGenerator):
    """Ignores the seed (draws fresh noise each call): fails the contract's determinism check."""

    def __init__(self) -> None:
        self._rng = np.random.default_rng()

    def plan(self, request: PlanningRequest) -> Plan:
        import dataclasses

        return super().plan(dataclasses.replace(request, seed=int(self._rng.integers(1 << 30))))

    def __repr__(self) -> str:
        return "FakeNondeterministic"


class FakeRaisingGenerator:
    """Raises the given exception on every call."""

    def __init__(self, exc: BaseException) -> None:
        self.exc = exc

    def plan(self, request: PlanningRequest) -> Plan:
        raise self.exc

    def __repr__(self) -> str:
        return f"FakeRaising({type(self.exc).__name__})"


class FakeReturningGenerator:
    """Returns a fixed object (None, a bare Trajectory, anything) instead of a Plan."""

    def __init__(self, value: Any) -> None:
        self.value = value

    def plan(self, request: PlanningRequest) -> Any:
        return self.value

    def __repr__(self) -> str:
        return "FakeReturning"


class FakeOffsetStartGenerator(FakeStraightLineGenerator):
    """A valid Plan whose trajectory starts ``offset_m`` away from the request's start."""

    def __init__(self, offset_m: float = 0.5) -> None:
        super().__init__()
        self.offset_m = offset_m

    def plan(self, request: PlanningRequest) -> Plan:
        import dataclasses

        s = request.start
        moved = Pose2D(s.x + self.offset_m, s.y, s.yaw)
        return super().plan(dataclasses.replace(request, start=moved))

    def __repr__(self) -> str:
        return "FakeOffsetStart"


class FakeSlowGenerator(FakeStraightLineGenerator):
    """Sleeps, then raises PlannerTimeoutError if the sleep exceeded the request's budget."""

    def __init__(self, sleep_s: float) -> None:
        super().__init__()
        self.sleep_s = sleep_s

    def plan(self, request: PlanningRequest) -> Plan:
        t0 = time.perf_counter()
        time.sleep(self.sleep_s)
        if time.perf_counter() - t0 > request.time_budget_s:
            raise PlannerTimeoutError(f"exceeded the budget of {request.time_budget_s} s", generator=repr(self))
        return super().plan(request)

    def __repr__(self) -> str:
        return "FakeSlow"


class FakeFailOnCallGenerator(FakeStraightLineGenerator):
    """Plans normally, but raises ``exc`` on the listed call numbers (1-based): e.g. fail the replan."""

    def __init__(self, exc: BaseException, fail_on: Sequence[int]) -> None:
        super().__init__()
        self.exc = exc
        self.fail_on = set(fail_on)

    def plan(self, request: PlanningRequest) -> Plan:
        if self.calls + 1 in self.fail_on:
            self.calls += 1
            raise self.exc
        return super().plan(request)


# ----------------------------------------------------------------- scorers
class FakeConstantScorer:
    """Scores every step ``value``; counts calls and steps."""

    def __init__(self, value: float) -> None:
        self.value = float(value)
        self.calls = 0
        self.steps_seen = 0

    def score(self, steps: StepBatch, perception: PerceptionState | None) -> np.ndarray:
        self.calls += 1
        self.steps_seen += len(steps)
        return np.full(len(steps), self.value)

    def __repr__(self) -> str:
        return f"FakeConstant({self.value})"


class FakeFunctionScorer:
    """Scores each step with ``fn(step) -> float`` (a per-step scorer: iterates the batch's Steps); records every
    batch in ``batches`` (as lists of Steps)."""

    def __init__(self, fn: Callable[[Step], float]) -> None:
        self.fn = fn
        self.batches: list[list[Step]] = []

    def score(self, steps: StepBatch, perception: PerceptionState | None) -> np.ndarray:
        self.batches.append(list(steps))
        return np.array([float(self.fn(s)) for s in steps], dtype=float)

    def __repr__(self) -> str:
        return "FakeFunction"


class FakeNaNScorer:
    def score(self, steps, perception):
        return np.full(len(steps), np.nan)


class FakeWrongLengthScorer:
    def score(self, steps, perception):
        return np.zeros(len(steps) + 1)


class FakeRaisingScorer:
    def __init__(self, exc: BaseException | None = None) -> None:
        self.exc = exc or RuntimeError("fake scorer failure")

    def score(self, steps, perception):
        raise self.exc


# -------------------------------------------------------------- perception
def fake_wall_perception(
    robot: Pose2D = Pose2D(0.0, 0.0, 0.0),
    *,
    wall_distance_m: float = 3.0,
    n_points: int = 2000,
    half_width_m: float = 3.0,
    height_m: tuple[float, float] = (0.0, 2.0),
    seed: int = 0,
    camera: CameraModel | None = None,
) -> PerceptionState:
    """A synthetic perception state: ``n_points`` random points on a wall facing the robot.

    The wall is ``wall_distance_m`` ahead of ``robot`` (perpendicular to its
    heading), ``2 * half_width_m`` wide.  The camera: 640x480, 60 deg vertical
    field of view, 0.3 m above the axle.
    """
    rng = np.random.default_rng(seed)
    cam = camera or CameraModel.from_fovy(640, 480, 60.0, camera_mount(0.0, 0.0, 0.3))
    c, s = math.cos(robot.yaw), math.sin(robot.yaw)
    lat = rng.uniform(-half_width_m, half_width_m, n_points)
    z = rng.uniform(height_m[0], height_m[1], n_points)
    x = robot.x + wall_distance_m * c - lat * s
    y = robot.y + wall_distance_m * s + lat * c
    pts = np.column_stack([x, y, z])
    wfc = robot.world_from_base() @ cam.base_from_camera_matrix()
    return PerceptionState(pts, wfc, cam)


__all__ = [
    "FakeConstantScorer", "FakeFailOnCallGenerator", "FakeFunctionScorer", "FakeNaNScorer", "FakeNondeterministicGenerator",
    "FakeOffsetStartGenerator", "FakeRaisingGenerator", "FakeRaisingScorer", "FakeRandomGenerator", "FakeReturningGenerator",
    "FakeSlowGenerator", "FakeSmoothCurveGenerator", "FakeStraightLineGenerator", "FakeWrongLengthScorer", "fake_wall_perception",
]
