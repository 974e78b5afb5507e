"""A differential-drive robot that executes trajectories in a :class:`~splam_filter.sim.world.World`.

The robot is kinematic: it follows the commanded :class:`Trajectory` exactly
(ground truth), at the camera rate, after checking that the trajectory is
something a non-holonomic robot can do.  Per frame it yields a :class:`Frame`:
the rendered image, ground truth and wheel odometry.

Time
    Frames lie on a fixed grid ``t_k = k / rate_hz`` of the robot's clock
    (``k`` = frame index), independent of where trajectories start and stop:
    a drive covers clock times ``(clock, clock + duration]`` (plus ``t = 0``
    itself on the very first drive), and the robot ends exactly at the
    trajectory's end pose.

Feasibility (:func:`check_feasibility`)
    On the trajectory's own samples: forward speed, turn rate, linear and
    angular acceleration within the :class:`RobotConfig` limits (relative
    tolerance ``limit_tolerance``), lateral speed ~0 (non-holonomic) and the
    sign of the forward speed matching the trajectory's ``direction``.
    An infeasible trajectory is not executed: the drive ends at once with
    :attr:`DriveStatus.LIMIT_VIOLATION` and the violation (quantity, time,
    value, limit).

Collisions
    The robot disc against the map's walls (square-capped rectangles) and
    boxes (yawed rectangles), checked exactly every ``collision_step_m`` of
    travel.  On contact the robot stops at the last free pose and the drive
    ends with :attr:`DriveStatus.COLLISION`.

Odometry
    Integrated from noisy increments of the true motion (the relative SE(2)
    pose between consecutive poses in the body frame): forward component
    noise std ``odom_translation_std_per_m * sqrt(d)`` and heading noise std
    ``sqrt(rot_per_rad^2 |dtheta| + rot_per_m^2 d)``: the error after 1 m is
    ``odom_translation_std_per_m`` whatever the frame rate.  Zero noise gives
    odometry equal to ground truth.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import Enum
from typing import Iterator

import numpy as np

from splam_filter.core.errors import ConfigError, InvalidInputError, InvalidTrajectoryError, SimulationError
from splam_filter.core.events import EventHub, Kinds, emit
from splam_filter.core.protocols import SensorFrame
from splam_filter.core.robot import ROBOT_RADIUS_M, RobotGeometry
from splam_filter.core.types import Direction, Pose2D, Trajectory, wrap_angle
from splam_filter.sim.grid import obstacle_rectangles, rectangles_distance_m
from splam_filter.sim.mapspec import MapSpec
from splam_filter.sim.world import World


# ------------------------------------------------------------------ config
@dataclass(frozen=True)
class RobotConfig:
    """Limits and noise of the differential-drive robot (Turtlebot-like defaults).

    ``max_speed_mps`` applies forward and backward (0.5 m/s).
    ``max_turn_rate_radps`` 1.0 rad/s; ``max_accel_mps2`` 1.0 m/s^2;
    ``max_angular_accel_radps2`` 3.0 rad/s^2.  ``limit_tolerance``: relative
    slack on every limit (5%).  ``max_lateral_speed_mps``: allowed sideways
    speed from sampling (plus ``limit_tolerance`` x forward speed).
    Odometry noise (modest, seedable): ``odom_translation_std_per_m`` m after
    1 m, ``odom_rotation_std_per_rad`` rad after 1 rad of turning,
    ``odom_rotation_std_per_m`` rad of heading drift after 1 m.
    ``collision_step_m``: spacing of the exact collision checks.  ``radius_m``: the footprint disc
    (:data:`~splam_filter.core.robot.ROBOT_RADIUS_M`, the MuJoCo body's radius); :attr:`geometry` is what
    planners should be given.
    """

    radius_m: float = ROBOT_RADIUS_M
    max_speed_mps: float = 0.5
    max_turn_rate_radps: float = 1.0
    max_accel_mps2: float = 1.0
    max_angular_accel_radps2: float = 3.0
    limit_tolerance: float = 0.05
    max_lateral_speed_mps: float = 0.02
    odom_translation_std_per_m: float = 0.02
    odom_rotation_std_per_rad: float = 0.02
    odom_rotation_std_per_m: float = 0.01
    collision_step_m: float = 0.02

    def __post_init__(self) -> None:
        positive = ("radius_m", "max_speed_mps", "max_turn_rate_radps", "max_accel_mps2",
                    "max_angular_accel_radps2", "max_lateral_speed_mps", "collision_step_m")
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"RobotConfig.{name} must be a positive finite number, got {v!r}")
        for name in ("limit_tolerance", "odom_translation_std_per_m", "odom_rotation_std_per_rad", "odom_rotation_std_per_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 <= v <= 1):
                raise ConfigError(f"RobotConfig.{name} must be within 0..1, got {v!r}")

    @property
    def geometry(self) -> RobotGeometry:
        """The footprint as planners see it."""
        return RobotGeometry(self.radius_m)

    def noiseless(self) -> "RobotConfig":
        """The same robot with perfect odometry."""
        return replace(self, odom_translation_std_per_m=0.0, odom_rotation_std_per_rad=0.0, odom_rotation_std_per_m=0.0)


# ------------------------------------------------------------------ records
class DriveStatus(Enum):
    COMPLETED = "completed"
    COLLISION = "collision"
    LIMIT_VIOLATION = "limit_violation"
    STOPPED = "stopped"  # the caller stopped the drive early (Drive.stop)


@dataclass(frozen=True)
class LimitViolation:
    """Where and why a trajectory is infeasible: the first offending sample."""

    quantity: str  # "speed" | "turn_rate" | "accel" | "angular_accel" | "lateral_speed" | "direction"
    time_s: float  # trajectory time
    value: float
    limit: float

    def __str__(self) -> str:
        return f"{self.quantity} {self.value:.3f} exceeds limit {self.limit:.3f} at t={self.time_s:.3f}s"


@dataclass(frozen=True)
class CollisionInfo:
    """The robot would touch ``obstacle`` at ``time_s`` (trajectory time); it stopped at ``stopped_at``."""

    time_s: float
    contact_pose: Pose2D
    stopped_at: Pose2D
    obstacle: str  # "wall_i" | "box_i" | "boundary"
    clearance_m: float  # signed distance of the disc's edge at contact (< 0)


@dataclass(frozen=True, eq=False)
class Frame:
    """One camera frame with ground truth and odometry.

    ``image``: (H, W, 3) uint8 RGB.  ``world_from_base``: true robot pose.
    ``world_from_camera``: true 4x4 camera pose (OpenCV axes).
    ``odometry``: wheel-odometry pose (starts at the start pose).
    """

    index: int
    timestamp_s: float
    image: np.ndarray
    world_from_base: Pose2D
    world_from_camera: np.ndarray
    odometry: Pose2D
    direction: Direction

    def sensors(self) -> SensorFrame:
        """What the robot's sensors deliver with this frame (image, time, odometry): no ground truth."""
        return SensorFrame(self.index, self.timestamp_s, self.image, self.odometry)


@dataclass(frozen=True)
class DriveResult:
    status: DriveStatus
    n_frames: int
    final_pose: Pose2D
    final_odometry: Pose2D
    end_time_s: float  # robot clock when the drive ended
    violation: LimitViolation | None = None
    collision: CollisionInfo | None = None

    @property
    def ok(self) -> bool:
        return self.status is DriveStatus.COMPLETED

    @property
    def message(self) -> str:
        if self.violation is not None:
            return f"trajectory not executed: {self.violation}"
        if self.collision is not None:
            c = self.collision
            return f"collision with {c.obstacle} at t={c.time_s:.2f}s; stopped at ({c.stopped_at.x:.2f}, {c.stopped_at.y:.2f})"
        return self.status.value


# ------------------------------------------------------------- feasibility
def _segment_velocities(traj: Trajectory) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per segment: (dt, forward speed, lateral speed, turn rate)."""
    p = traj.poses
    dt = np.diff(traj.t_s)
    dyaw = wrap_angle(np.diff(p[:, 2]))
    ym = p[:-1, 2] + 0.5 * dyaw
    dx, dy = np.diff(p[:, 0]), np.diff(p[:, 1])
    c, s = np.cos(ym), np.sin(ym)
    return dt, (dx * c + dy * s) / dt, (-dx * s + dy * c) / dt, dyaw / dt


def check_feasibility(traj: Trajectory, config: RobotConfig) -> tuple[LimitViolation, ...]:
    """Every kind of limit the trajectory breaks (first offending sample each); empty if feasible."""
    if not isinstance(traj, Trajectory):
        raise InvalidInputError(f"expected a Trajectory, got {type(traj).__name__}")
    tol = 1.0 + config.limit_tolerance
    dt, v, lat, w = _segment_velocities(traj)
    t0 = traj.t_s[:-1]
    out: list[LimitViolation] = []

    def first(name: str, values: np.ndarray, limits, times: np.ndarray) -> None:
        limits = np.broadcast_to(np.asarray(limits, float), values.shape)
        bad = np.abs(values) > limits + 1e-9
        if np.any(bad):
            i = int(np.argmax(bad))
            out.append(LimitViolation(name, float(times[i]), float(abs(values[i])), float(limits[i])))

    first("speed", v, config.max_speed_mps * tol, t0)
    first("turn_rate", w, config.max_turn_rate_radps * tol, t0)
    first("lateral_speed", lat, config.max_lateral_speed_mps + config.limit_tolerance * np.abs(v), t0)
    moving = np.abs(v) > max(0.01, config.max_lateral_speed_mps)
    wrong = moving & (np.sign(v) != traj.direction[:-1])
    if np.any(wrong):
        i = int(np.argmax(wrong))
        out.append(LimitViolation("direction", float(t0[i]), float(v[i]), 0.0))
    if len(dt) >= 2:
        dtm = 0.5 * (dt[:-1] + dt[1:])
        first("accel", np.diff(v) / dtm, config.max_accel_mps2 * tol, traj.t_s[1:-1])
        first("angular_accel", np.diff(w) / dtm, config.max_angular_accel_radps2 * tol, traj.t_s[1:-1])
    return tuple(out)


# -------------------------------------------------------------- collision
class DiscCollisionChecker:
    """Exact clearance of a disc robot to a map's walls and boxes.

    Uses the map's footprints (:func:`splam_filter.sim.grid.obstacle_rectangles`:
    walls extended by half their thickness past both ends, as in the MuJoCo
    world).  ``clearance_m(xy)`` is the signed distance from the disc's edge to
    the nearest obstacle (negative = penetrating); leaving the world rectangle
    counts as a collision with ``"boundary"``.
    """

    def __init__(self, spec: MapSpec, radius_m: float) -> None:
        self.names = [f"wall_{i}" for i in range(len(spec.walls))] + [f"box_{i}" for i in range(len(spec.boxes))]
        self.radius_m = float(radius_m)
        self._rects = obstacle_rectangles(spec)
        self._size = (spec.size_x_m, spec.size_y_m)

    def clearance_m(self, xy) -> tuple[np.ndarray, np.ndarray]:
        """(signed clearance (N,), index of the nearest obstacle (N,), -1 = boundary) for points (N, 2)."""
        pts = np.asarray(xy, dtype=float).reshape(-1, 2)
        boundary = np.minimum.reduce([pts[:, 0], pts[:, 1], self._size[0] - pts[:, 0], self._size[1] - pts[:, 1]])
        dmin, i = rectangles_distance_m(self._rects, pts)
        use_boundary = boundary < dmin
        return np.where(use_boundary, boundary, dmin) - self.radius_m, np.where(use_boundary, -1, i)

    def name(self, index: int) -> str:
        return "boundary" if index < 0 else self.names[index]


# ------------------------------------------------------------------ robot
def _relative(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    """Pose b in the frame of pose a: (dx_body, dy_body, dtheta)."""
    c, s = math.cos(a[2]), math.sin(a[2])
    dx, dy = b[0] - a[0], b[1] - a[1]
    return c * dx + s * dy, -s * dx + c * dy, float(wrap_angle(b[2] - a[2]))


def _compose(p: Pose2D, dx: float, dy: float, dth: float) -> Pose2D:
    c, s = math.cos(p.yaw), math.sin(p.yaw)
    return Pose2D(float(p.x + c * dx - s * dy), float(p.y + s * dx + c * dy), float(wrap_angle(p.yaw + dth)))


class DiffDriveRobot:
    """The simulated robot: drives trajectories in a world, yields camera frames.

    >>> robot = DiffDriveRobot(world, RobotConfig(), start=Pose2D(1, 1, 0))
    >>> drive = robot.drive(trajectory, rng)
    >>> for frame in drive: slam.track(frame.image, frame.timestamp_s)
    >>> drive.result.status
    """

    def __init__(self, world: World, config: RobotConfig | None = None, start: Pose2D | None = None,
                 hub: EventHub | None = None) -> None:
        if not isinstance(world, World):
            raise InvalidInputError(f"DiffDriveRobot needs a World, got {type(world).__name__}")
        self.world = world
        self.config = config or RobotConfig()
        self.hub = hub
        self.collision_checker = DiscCollisionChecker(world.spec, self.config.radius_m)
        self.reset(start if start is not None else Pose2D(world.spec.size_x_m / 2, world.spec.size_y_m / 2, 0.0))

    @property
    def dt_s(self) -> float:
        return self.world.camera.dt_s

    def reset(self, start: Pose2D) -> None:
        """Place the robot at ``start`` (odometry too) and restart the clock at 0."""
        clearance, idx = self.collision_checker.clearance_m([[start.x, start.y]])
        if clearance[0] < 0:
            raise SimulationError(
                f"start pose ({start.x:.2f}, {start.y:.2f}) puts the robot in collision with "
                f"{self.collision_checker.name(int(idx[0]))}; choose a free start pose"
            )
        self.pose = start
        self.odometry = start
        self.clock_s = 0.0
        self.next_frame_index = 0

    def drive(self, trajectory: Trajectory, rng: np.random.Generator) -> "Drive":
        """Execute ``trajectory`` (which must start at the robot's pose); iterate the result for frames."""
        if not isinstance(rng, np.random.Generator):
            raise InvalidInputError("drive needs a numpy.random.Generator (np.random.default_rng(seed))")
        start = trajectory.poses[0]
        gap = math.hypot(start[0] - self.pose.x, start[1] - self.pose.y)
        dyaw = abs(float(wrap_angle(start[2] - self.pose.yaw)))
        if gap > 0.01 or dyaw > math.radians(1.0):
            raise InvalidTrajectoryError(
                f"trajectory starts {gap:.3f} m / {math.degrees(dyaw):.1f} deg away from the robot at "
                f"({self.pose.x:.2f}, {self.pose.y:.2f}, {self.pose.yaw:.2f}); plan from robot.pose"
            )
        return Drive(self, trajectory, rng)

    def run(self, trajectory: Trajectory, rng: np.random.Generator) -> tuple[list[Frame], DriveResult]:
        """Drive to the end and collect every frame."""
        d = self.drive(trajectory, rng)
        frames = list(d)
        return frames, d.result

    # -- used by Drive
    def _advance(self, traj: Trajectory, s_cum: np.ndarray, tau0: float, tau1: float,
                 rng: np.random.Generator) -> CollisionInfo | None:
        """Move along traj from trajectory time tau0 to tau1: collision check and odometry."""
        length = float(np.interp(tau1, traj.t_s, s_cum) - np.interp(tau0, traj.t_s, s_cum))
        n = max(1, int(math.ceil(length / self.config.collision_step_m)))
        taus = np.linspace(tau0, tau1, n + 1)[1:]
        poses = np.array([traj.sample(t).as_array() for t in taus])
        clearance, idx = self.collision_checker.clearance_m(poses[:, :2])
        hit = np.flatnonzero(clearance < 0)
        m = int(hit[0]) if hit.size else len(taus)
        for k in range(m):
            self._integrate(poses[k], rng)
        if hit.size:
            contact = Pose2D.from_array(poses[m])
            return CollisionInfo(float(taus[m]), contact, self.pose, self.collision_checker.name(int(idx[m])),
                                 float(clearance[m]))
        return None

    def _integrate(self, new_pose: np.ndarray, rng: np.random.Generator) -> None:
        cfg = self.config
        dx, dy, dth = _relative(self.pose.as_array(), new_pose)
        d = math.hypot(dx, dy)
        n_t, n_r = rng.standard_normal(2)
        dx_n = dx + n_t * cfg.odom_translation_std_per_m * math.sqrt(d)
        dth_n = dth + n_r * math.sqrt(cfg.odom_rotation_std_per_rad**2 * abs(dth) + cfg.odom_rotation_std_per_m**2 * d)
        self.odometry = _compose(self.odometry, dx_n, dy, dth_n)
        self.pose = Pose2D.from_array(new_pose)

    def _frame(self, tau: float, traj: Trajectory, prefetched=None) -> Frame:
        """The frame at the robot's current pose.  ``prefetched``: ``(pose_array, future)`` of an image
        rendered ahead; used when the robot did end up at exactly that pose."""
        i = int(np.clip(np.searchsorted(traj.t_s, tau, side="right") - 1, 0, len(traj) - 1))
        pose = self.pose
        if prefetched is not None and np.array_equal(prefetched[0], pose.as_array()):
            self.world.set_robot_pose(pose)
            img = prefetched[1].result()
        else:
            img = self.world.render(pose)
        frame = Frame(
            index=self.next_frame_index,
            timestamp_s=self.next_frame_index * self.dt_s,
            image=img,
            world_from_base=pose,
            world_from_camera=self.world.world_from_camera(pose),
            odometry=self.odometry,
            direction=Direction(int(traj.direction[i])),
        )
        self.next_frame_index += 1
        emit(self.hub, Kinds.SIM_FRAME, frame.timestamp_s, frame_index=frame.index, image=img,
             gt_world_from_camera=frame.world_from_camera, gt_pose=pose, odom_pose=frame.odometry)
        return frame

    def __repr__(self) -> str:
        return f"DiffDriveRobot(pose=({self.pose.x:.2f}, {self.pose.y:.2f}, {self.pose.yaw:.2f}), t={self.clock_s:.2f}s)"


class Drive:
    """An executing trajectory: iterate for :class:`Frame` objects; ``result`` once finished.

    Stopping early (``stop()``, or just abandoning the iterator) leaves the
    robot at the last frame's pose, so the next trajectory starts there.
    """

    def __init__(self, robot: DiffDriveRobot, traj: Trajectory, rng: np.random.Generator) -> None:
        self._robot = robot
        self._traj = traj
        self._rng = rng
        self._result: DriveResult | None = None
        self._n = 0
        self._gen = self._run()
        self.violations = check_feasibility(traj, robot.config)

    def __iter__(self) -> Iterator[Frame]:
        return self

    def __next__(self) -> Frame:
        if self._result is not None:
            raise StopIteration
        return next(self._gen)

    def stop(self) -> DriveResult:
        """End the drive now (the robot stays where the last frame was taken)."""
        if self._result is None:
            self._gen.close()
            self._finish(DriveStatus.STOPPED)
        return self._result  # type: ignore[return-value]

    @property
    def finished(self) -> bool:
        return self._result is not None

    @property
    def result(self) -> DriveResult:
        if self._result is None:
            raise SimulationError("the drive has not finished; iterate it to the end (or call stop()) first")
        return self._result

    def _finish(self, status: DriveStatus, violation=None, collision=None) -> None:
        r = self._robot
        self._result = DriveResult(status, self._n, r.pose, r.odometry, r.clock_s, violation, collision)
        if status in (DriveStatus.COLLISION, DriveStatus.LIMIT_VIOLATION):
            emit(r.hub, Kinds.TEXT, r.clock_s, text=f"robot: {self._result.message}", level="warn")

    def _run(self) -> Iterator[Frame]:
        r, traj, rng = self._robot, self._traj, self._rng
        if self.violations:
            self._finish(DriveStatus.LIMIT_VIOLATION, violation=self.violations[0])
            return
        dt = r.dt_s
        t_start = traj.t_s[0]
        clock0 = r.clock_s
        duration = traj.duration_s
        s_cum = traj.arc_length_m()
        tau_prev = t_start
        eps = 1e-9
        ahead = None  # the next frame's image, rendered while the caller processes this one
        while True:
            t_frame = r.next_frame_index * dt
            if t_frame > clock0 + duration + eps:
                break
            tau = t_start + max(0.0, t_frame - clock0)
            if tau > tau_prev:
                hit = r._advance(traj, s_cum, tau_prev, tau, rng)
                if hit is not None:
                    r.clock_s = clock0 + (hit.time_s - t_start)
                    self._finish(DriveStatus.COLLISION, collision=hit)
                    return
                tau_prev = tau
            r.clock_s = max(r.clock_s, t_frame)
            frame = r._frame(tau, traj, ahead)
            self._n += 1
            # where the robot will be at the next frame if nothing stops it: render it now
            t_next = r.next_frame_index * dt
            ahead = None
            if t_next <= clock0 + duration + eps:
                tau_next = t_start + max(0.0, t_next - clock0)
                p_next = traj.sample(tau_next).as_array() if tau_next > tau else r.pose.as_array()
                ahead = (p_next, r.world.render_async(Pose2D.from_array(p_next)))
            yield frame
        end = float(traj.t_s[-1])
        if end > tau_prev:
            hit = r._advance(traj, s_cum, tau_prev, end, rng)
            if hit is not None:
                r.clock_s = clock0 + (hit.time_s - t_start)
                self._finish(DriveStatus.COLLISION, collision=hit)
                return
        r.pose = traj.end
        r.clock_s = clock0 + duration
        self._finish(DriveStatus.COMPLETED)


# ------------------------------------------------------- trajectory helpers
def _trapezoid(distance: float, v_max: float, a_max: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Times and positions (0..distance) of a rest-to-rest trapezoidal profile sampled every ``dt``."""
    if distance <= 0 or v_max <= 0 or a_max <= 0:
        raise InvalidInputError("profile needs positive distance, speed and acceleration")
    t_acc = v_max / a_max
    if distance < v_max * t_acc:  # triangular
        t_acc = math.sqrt(distance / a_max)
        v_peak, t_cruise = a_max * t_acc, 0.0
    else:
        v_peak, t_cruise = v_max, distance / v_max - t_acc
    total = 2 * t_acc + t_cruise
    n = max(2, int(math.ceil(total / dt)) + 1)
    t = np.linspace(0.0, total, n)
    s = np.where(
        t < t_acc,
        0.5 * a_max * t**2,
        np.where(
            t < t_acc + t_cruise,
            0.5 * a_max * t_acc**2 + v_peak * (t - t_acc),
            distance - 0.5 * a_max * np.maximum(total - t, 0.0) ** 2,
        ),
    )
    s[-1] = distance
    return t, s


def _check_positive(**kw: float) -> None:
    for k, v in kw.items():
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise InvalidInputError(f"{k} must be a positive finite number, got {v!r}")


def arc(start: Pose2D, distance_m: float, dtheta_rad: float, speed_mps: float = 0.3,
        direction: Direction = Direction.FORWARD, accel_mps2: float = 0.5, sample_dt_s: float = 0.01) -> Trajectory:
    """A constant-curvature arc of path length ``distance_m`` turning the heading by ``dtheta_rad``.

    ``dtheta_rad`` > 0 turns left (counter-clockwise).  ``direction``
    BACKWARD drives in reverse.  Rest-to-rest trapezoidal speed profile.
    """
    _check_positive(distance_m=distance_m, speed_mps=speed_mps, accel_mps2=accel_mps2, sample_dt_s=sample_dt_s)
    eta = int(Direction(direction))
    t, s = _trapezoid(distance_m, speed_mps, accel_mps2, sample_dt_s)
    k = dtheta_rad / distance_m
    yaw = start.yaw + k * s
    if abs(k) < 1e-12:
        x = start.x + eta * s * math.cos(start.yaw)
        y = start.y + eta * s * math.sin(start.yaw)
    else:
        x = start.x + eta * (np.sin(yaw) - math.sin(start.yaw)) / k
        y = start.y - eta * (np.cos(yaw) - math.cos(start.yaw)) / k
    poses = np.stack([x, y, wrap_angle(yaw)], axis=1)
    return Trajectory(t, poses, np.full(len(t), eta, dtype=np.int8))


def straight(start: Pose2D, distance_m: float, speed_mps: float = 0.3,
             direction: Direction = Direction.FORWARD, accel_mps2: float = 0.5, sample_dt_s: float = 0.01) -> Trajectory:
    """A straight drive of ``distance_m`` forward (or backward with ``direction``), rest to rest."""
    return arc(start, distance_m, 0.0, speed_mps, direction, accel_mps2, sample_dt_s)


def turn_in_place(start: Pose2D, dtheta_rad: float, rate_radps: float = 0.5, accel_radps2: float = 1.0,
                  sample_dt_s: float = 0.01) -> Trajectory:
    """Rotate on the spot by ``dtheta_rad`` (> 0 left); x, y constant, direction +1."""
    _check_positive(rate_radps=rate_radps, accel_radps2=accel_radps2, sample_dt_s=sample_dt_s)
    if not math.isfinite(dtheta_rad) or dtheta_rad == 0:
        raise InvalidInputError("turn_in_place needs a finite non-zero dtheta_rad")
    t, s = _trapezoid(abs(dtheta_rad), rate_radps, accel_radps2, sample_dt_s)
    yaw = wrap_angle(start.yaw + math.copysign(1.0, dtheta_rad) * s)
    poses = np.stack([np.full_like(t, start.x), np.full_like(t, start.y), yaw], axis=1)
    return Trajectory(t, poses, np.ones(len(t), dtype=np.int8))


def init_manoeuvre(start: Pose2D, distance_m: float = 0.4, speed_mps: float = 0.15) -> Trajectory:
    """Monocular SLAM initialisation: a slow straight drive forward, then back to the start.

    The translation gives the parallax a monocular SLAM needs to triangulate
    its first map; reversing returns the robot where it was (the paper's
    authors reverse briefly).  A caller may repeat it until SLAM initialises.
    """
    if not (0.05 <= distance_m <= 2.0):
        raise InvalidInputError(f"init_manoeuvre distance_m={distance_m} should be within 0.05..2 m (0.3-0.5 typical)")
    fwd = straight(start, distance_m, speed_mps, Direction.FORWARD)
    back = straight(fwd.end, distance_m, speed_mps, Direction.BACKWARD)
    return fwd.then(back)


__all__ = [
    "CollisionInfo", "DiffDriveRobot", "DiscCollisionChecker", "Drive", "DriveResult", "DriveStatus", "Frame",
    "LimitViolation", "RobotConfig", "arc", "check_feasibility", "init_manoeuvre", "straight", "turn_in_place",
]
