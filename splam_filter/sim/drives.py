"""Scripted reference drives used by the demo, the SLAM results and the tests.

Each drive starts with the monocular initialisation manoeuvre (a short slow
translation forward and back) and is built from the robot's primitive
trajectories, so it is exactly reproducible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from splam_filter.core.errors import CollisionError
from splam_filter.core.robot import ROBOT_RADIUS_M
from splam_filter.core.types import Pose2D, Trajectory
from splam_filter.sim.grid import obstacle_distance_m
from splam_filter.sim.mapspec import MapSpec
from splam_filter.sim.maps import get_task
from splam_filter.sim.robot import arc, init_manoeuvre, straight, turn_in_place


@dataclass(frozen=True, eq=False)
class ScriptedDrive:
    """A named drive: the trajectory, and the times of its notable events (trajectory time, s)."""

    name: str
    trajectory: Trajectory
    events_s: dict[str, float]


def _join(parts: list[Trajectory]) -> Trajectory:
    tr = parts[0]
    for p in parts[1:]:
        tr = tr.then(p)
    return tr


def _check_clear(spec: MapSpec, tr: Trajectory, name: str, radius_m: float = ROBOT_RADIUS_M, margin_m: float = 0.1) -> None:
    d = obstacle_distance_m(spec, tr.poses[:, :2])
    i = int(d.argmin())
    if d[i] < radius_m + margin_m:
        x, y = tr.poses[i, :2]
        raise CollisionError(
            f"drive {name!r} passes {d[i]:.2f} m from an obstacle at ({x:.2f}, {y:.2f}) in map {spec.name!r} "
            f"(needs {radius_m + margin_m:.2f} m); the map is not the one the drive was designed for"
        )


def reference_loop(spec: MapSpec, *, x_range_m: tuple[float, float] = (1.0, 6.0),
                   y_range_m: tuple[float, float] = (1.0, 6.4), corner_radius_m: float = 1.8,
                   laps: float = 1.2, speed_mps: float = 0.3) -> ScriptedDrive:
    """A clockwise rounded-rectangle loop with gentle turns, driven ``laps`` times.

    Starts at the ``reference`` task's pose (bottom straight, heading -x, i.e.
    west).  On ``training`` (7 m x 10 m) the loop keeps to the southern,
    textured part of the room (x 1-6 m, y 1-6.4 m): 17.7 m a lap, turns of
    90 deg over 2.8 m (32 deg/m), 1.2 laps = 21.6 m.  Clockwise, the camera
    faces the featureless corner (plain north wall, sparse north-west wall)
    only from afar; counter-clockwise, the north-east turn looks straight into
    it and both backends lost track there (measured).  This drive is the
    baseline SLAM should survive; the plain-wall turn is the failure case.
    """
    task = get_task(spec, "reference")
    x0, x1 = x_range_m
    y0, y1 = y_range_m
    R = corner_radius_m
    start = Pose2D(task.start_x, task.start_y, task.start_yaw_rad)
    if abs(start.y - y0) > 1e-6 or abs(abs(start.yaw) - math.pi) > 1e-6 or not (x0 + R < start.x < x1 - R):
        raise CollisionError(f"the reference task of map {spec.name!r} must start on the loop's bottom straight "
                             f"(y = {y0} m, heading 180 deg, x within {x0 + R:.1f}..{x1 - R:.1f} m)")
    init = init_manoeuvre(start)
    # one lap as (kind, length) legs from the start, clockwise (arcs turn right)
    lap = [("line", (start.x - x0) - R), ("arc", R * math.pi / 2), ("line", (y1 - y0) - 2 * R), ("arc", R * math.pi / 2),
           ("line", (x1 - x0) - 2 * R), ("arc", R * math.pi / 2), ("line", (y1 - y0) - 2 * R), ("arc", R * math.pi / 2),
           ("line", (x1 - start.x) - R)]
    if min(length for _, length in lap) <= 0:
        raise CollisionError(f"map {spec.name!r}: the loop is too small for corner radius {R} m")
    lap_len = sum(length for _, length in lap)
    remaining = laps * lap_len
    parts = [init]
    p = init.end
    while remaining > 1e-6:
        for kind, length in lap:
            d = min(length, remaining)
            if d < 0.05:
                remaining = 0.0
                break
            seg = straight(p, d, speed_mps) if kind == "line" else arc(p, d, -d / R, speed_mps)
            parts.append(seg)
            p = seg.end
            remaining -= d
            if remaining <= 1e-6:
                break
    tr = _join(parts)
    _check_clear(spec, tr, "reference_loop")
    return ScriptedDrive("reference_loop", tr, {"init_end": float(init.duration_s), "lap_length_m": lap_len})


def plain_wall_turn(spec: MapSpec, *, turn_rad: float = math.pi, rate_radps: float = 1.0,
                    pause_s: float = 1.0) -> ScriptedDrive:
    """Initialise facing a textured wall, settle (~0.6 s), then turn sharply in place past a plain wall.

    Starts at the ``plain_wall_turn`` task (on ``training``: facing the rich
    east wall with the plain north wall 1.25 m to the left) and turns left by
    ``turn_rad`` (default 180 deg) at ``rate_radps``: the camera sweeps onto
    the featureless wall, the case the paper's filter exists to prevent.
    ``events_s["turn_start"]``: when the turn begins.
    """
    task = get_task(spec, "plain_wall_turn")
    start = Pose2D(task.start_x, task.start_y, task.start_yaw_rad)
    init = init_manoeuvre(start)
    # stand still for pause_s: a zero-length "arc" is not a trajectory, so use a tiny in-place turn and back
    settle_a = turn_in_place(init.end, math.radians(0.5), rate_radps=math.radians(0.5) / (pause_s / 2) * 2)
    settle_b = turn_in_place(settle_a.end, -math.radians(0.5), rate_radps=math.radians(0.5) / (pause_s / 2) * 2)
    t_turn = float(init.duration_s + settle_a.duration_s + settle_b.duration_s)
    turn = turn_in_place(settle_b.end, turn_rad, rate_radps=rate_radps, accel_radps2=3.0)
    tr = _join([init, settle_a, settle_b, turn])
    _check_clear(spec, tr, "plain_wall_turn")
    return ScriptedDrive("plain_wall_turn", tr, {"init_end": float(init.duration_s), "turn_start": t_turn,
                                                  "turn_end": t_turn + float(turn.duration_s)})


DRIVES = {"reference_loop": reference_loop, "plain_wall_turn": plain_wall_turn}
