"""The closed-loop step: drive a trajectory frame by frame, feed perception, judge, stop on failure.

:func:`execute` is the one body of "the robot drives this; every camera frame goes to the
perception source (sensor data only) and then to the judge (with ground truth); the first
failure verdict stops the drive".  The trajectory may be expressed in the robot's believed
frame (``planned_from``: the believed pose it starts at): the robot then executes the same
relative motion from where it truly is (a path-following controller with perfect tracking, so
localisation error shows up as real position error).

:func:`initialise` runs the monocular initialisation manoeuvre (a short translation forward
and back, :func:`~splam_filter.sim.robot.init_manoeuvre`) until the source is initialised,
retried, with one perception for all attempts (the navigator) or a fresh one per attempt
from a factory (the training environment: a fresh backend each time).  With a
:class:`TextureSearch` it first looks around (in-place turns, camera images only, never fed to
the source) and runs each manoeuvre facing the most textured heading whose forward drive is free
in the known grid -- what a user does when a robot starts facing a plain wall.

Randomness (the odometry noise of the drive) comes from the ``rng`` passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum
from typing import Callable

import numpy as np

from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.core.types import OccupancyGrid, Pose2D, TrackingState, Trajectory, wrap_angle
from splam_filter.loop.perception import Perception
from splam_filter.sim.robot import DiffDriveRobot, DriveResult, DriveStatus, init_manoeuvre, turn_in_place
from splam_filter.slam.failure import FailureVerdict

_TRACKED = (TrackingState.OK, TrackingState.RELOCALIZED)


class StepStatus(Enum):
    """How an executed step ended."""

    COMPLETED = "completed"  # driven to its end (a failure verdict may have been recorded if not stopping on it)
    FAILED = "failed"  # the judge said perception failed and the drive stopped at that frame
    COLLISION = "collision"  # the robot touched an obstacle and stopped at its last free pose
    LIMIT_VIOLATION = "limit_violation"  # the trajectory breaks the robot's limits: not executed at all


@dataclass(frozen=True, eq=False)
class StepOutcome:
    """The outcome of one executed step.

    ``frames``: camera frames fed.  ``failure``: the step's first failed verdict (None: none), also when the
    drive went on; ``verdict``: the last frame's verdict (None without a judge or without frames).
    ``message``: why it ended (the failure, collision or limit, else ``"completed"``).  ``drive``: the
    robot's :class:`~splam_filter.sim.robot.DriveResult`.  ``true_xy``: (frames, 2) true base positions at
    the frames.  ``tracked``: the source reported OK/RELOCALIZED on at least one frame of the step.
    ``failure_pose``: the true base pose at the frame of ``failure`` (None without one) -- where the robot was
    and which way it faced when SLAM failed (the evaluation reports what it faced).
    """

    status: StepStatus
    frames: int
    failure: FailureVerdict | None
    verdict: FailureVerdict | None
    message: str
    drive: DriveResult
    true_xy: np.ndarray
    tracked: bool
    failure_pose: Pose2D | None = None

    @property
    def failed(self) -> bool:
        return self.failure is not None

    @property
    def collision(self) -> str | None:
        """The collision message (obstacle, time, where the robot stopped), None without a collision."""
        return self.drive.message if self.status is StepStatus.COLLISION else None


def relative_motion(trajectory: Trajectory, planned_from: Pose2D, true_pose: Pose2D) -> Trajectory:
    """``trajectory`` (planned in a believed frame, starting at ``planned_from``) moved rigidly so that
    ``planned_from`` lands on ``true_pose``: the same relative motion, executed from where the robot truly is."""
    dyaw = float(wrap_angle(true_pose.yaw - planned_from.yaw))
    c, s = math.cos(dyaw), math.sin(dyaw)
    p = trajectory.poses
    d = p[:, :2] - (planned_from.x, planned_from.y)
    xy = np.column_stack([c * d[:, 0] - s * d[:, 1] + true_pose.x, s * d[:, 0] + c * d[:, 1] + true_pose.y])
    return Trajectory(trajectory.t_s, np.column_stack([xy, wrap_angle(p[:, 2] + dyaw)]), trajectory.direction)


def execute(robot: DiffDriveRobot, trajectory: Trajectory, rng: np.random.Generator, perception: Perception, *,
            planned_from: Pose2D | None = None, stop_on_failure: bool = True) -> StepOutcome:
    """Drive ``trajectory`` with ``robot``, feeding every frame to ``perception`` (source, then judge).

    ``planned_from``: the (believed) pose the trajectory was planned from; the robot executes the motion
    relative to its true pose (:func:`relative_motion`).  None: the trajectory already starts at the robot's
    true pose.  ``stop_on_failure``: stop the drive at the first failed verdict (status FAILED); otherwise
    drive on and only record it.  The judge's ``begin_step()`` (if it has one) is called first, its ``end_step()``
    (if it has one) after the last frame: a verdict the judge still held (a pose jump waiting for the backend's
    map-correction flag, :class:`~splam_filter.slam.failure.FailureMonitor`) fails the step there.
    """
    if not isinstance(perception, Perception):
        raise InvalidInputError(f"execute needs a Perception (source + judge), got {type(perception).__name__}")
    if planned_from is not None:
        trajectory = relative_motion(trajectory, planned_from, robot.pose)
    source, judge = perception.source, perception.judge
    if judge is not None and hasattr(judge, "begin_step"):  # optional in the Judge protocol (a user's judge may lack it)
        judge.begin_step()
    drive = robot.drive(trajectory, rng)
    xy: list[tuple[float, float]] = []
    failure: FailureVerdict | None = None
    failure_pose: Pose2D | None = None
    verdict: FailureVerdict | None = None
    tracked = False
    stopped = False
    for fr in drive:
        source.feed(fr.sensors())  # sensor data only: no ground truth into perception
        tracked = tracked or source.tracking_state in _TRACKED
        xy.append((fr.world_from_base.x, fr.world_from_base.y))
        if judge is None:
            continue
        verdict = judge.judge(fr)
        if verdict.failed and failure is None:
            failure, failure_pose = verdict, fr.world_from_base
            if stop_on_failure:
                drive.stop()
                stopped = True
                break
    if not stopped and judge is not None and hasattr(judge, "end_step"):  # optional, like begin_step
        late = judge.end_step()  # a verdict that was still waiting (a jump without its map correction yet)
        if late is not None and late.failed and failure is None:
            failure, failure_pose, verdict = late, robot.pose, late
            stopped = stop_on_failure
    res = drive.result
    if stopped:
        status = StepStatus.FAILED
        message = f"SLAM failure: {failure.reason.name} at t={failure.timestamp_s:.2f}s"  # type: ignore[union-attr]
    else:
        status = {DriveStatus.COMPLETED: StepStatus.COMPLETED, DriveStatus.COLLISION: StepStatus.COLLISION,
                  DriveStatus.LIMIT_VIOLATION: StepStatus.LIMIT_VIOLATION}[res.status]
        message = res.message
    true_xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    return StepOutcome(status, len(xy), failure, verdict, message, res, true_xy, tracked, failure_pose)


class InitRule(Enum):
    """When the initialisation manoeuvres have done their job.

    * ``TRACKED_ONCE``: the source reported a tracked frame in some manoeuvre so far (one perception for all
      attempts; the navigator's rule: later failures are the navigation's to judge).
    * ``READY``: a manoeuvre completed without a failure verdict and the source offers a perception state
      at its end (the training environment's rule: the first observation needs one).
    """

    TRACKED_ONCE = "tracked_once"
    READY = "ready"


class InitStatus(Enum):
    INITIALIZED = "initialized"
    NOT_INITIALIZED = "not_initialized"  # every attempt ran, none met the rule
    COLLISION = "collision"  # a manoeuvre hit an obstacle (the robot stopped there)


@dataclass(frozen=True, eq=False)
class InitOutcome:
    """``attempts``: manoeuvres run; ``perception``: the one of the last attempt (the initialised one when
    ``status`` is INITIALIZED); ``steps``: every manoeuvre's :class:`StepOutcome`, in order;
    ``look_around``: what the :class:`TextureSearch` saw and which heading each attempt used (None without one)."""

    status: InitStatus
    attempts: int
    perception: Perception | None
    steps: tuple[StepOutcome, ...]
    message: str
    look_around: LookAround | None = None
    settle_manoeuvres: int = 0  # manoeuvres repeated after initialising until the source offered a perception

    @property
    def initialized(self) -> bool:
        return self.status is InitStatus.INITIALIZED


@dataclass(frozen=True)
class TextureSearch:
    """Look around before initialising: turn in place, count image keypoints per heading, face the best.

    A monocular SLAM cannot initialise facing a plain wall (no features, no parallax).  A user would turn the
    robot toward texture first; this does it with the robot's own sensors: ``headings`` in-place turns of
    ``2 pi / headings`` each (a full turn, at ``rate_radps``), one camera image at the end of each turn, FAST
    corners (OpenCV, ``fast_threshold``) counted in a ``cells`` x ``cells`` grid over the image with at most
    ``cap_per_cell`` per cell (features spread over the image count, a single busy corner does not).  Attempt
    ``k`` of :func:`initialise` then turns to the ``k``-th best heading (ties: the one closest to the start
    heading) whose initialisation drive is free in the known occupancy grid (when one is given; with
    ``clearance_m`` of margin beyond the robot radius) and runs the manoeuvre there.  The look-around frames
    are not fed to the perception source (SLAM starts with the manoeuvre) nor judged.

    ``when``: ``"after_failure"`` (default): the first manoeuvre runs at the start heading as without a search,
    and the robot looks around only if it did not initialise (a start that works is left exactly as it was)
    -- or at once when the grid (a known :class:`~splam_filter.core.types.OccupancyGrid`, or the one a
    function returns: a costmap after one scan) shows that the drive at the start heading would collide;
    ``"first"``: look around before the first
    manoeuvre.
    Uses camera images and wheel odometry only (no ground truth, no knowledge of the map's textures).

    Defaults: after a failure, 8 headings (45 deg apart), 0.5 rad/s (the robot's slow turn), FAST threshold 20, 4x4 cells
    capped at 40 -- our choices; the paper starts each run by hand and says nothing about it.
    """

    headings: int = 8
    rate_radps: float = 0.5
    fast_threshold: int = 20
    cells: int = 4
    cap_per_cell: int = 40
    clearance_m: float = 0.05
    when: str = "after_failure"

    def __post_init__(self) -> None:
        if self.when not in ("after_failure", "first"):
            raise ConfigError(f"TextureSearch.when must be 'after_failure' or 'first', got {self.when!r}")
        if isinstance(self.headings, bool) or not isinstance(self.headings, int) or not 2 <= self.headings <= 36:
            raise ConfigError(f"TextureSearch.headings must be an integer within 2..36, got {self.headings!r}")
        if not (isinstance(self.rate_radps, (int, float)) and math.isfinite(self.rate_radps) and self.rate_radps > 0):
            raise ConfigError(f"TextureSearch.rate_radps must be a number > 0, got {self.rate_radps!r}")
        for name in ("fast_threshold", "cells", "cap_per_cell"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"TextureSearch.{name} must be an integer >= 1, got {v!r}")
        if not (isinstance(self.clearance_m, (int, float)) and math.isfinite(self.clearance_m) and self.clearance_m >= 0):
            raise ConfigError(f"TextureSearch.clearance_m must be a number >= 0, got {self.clearance_m!r}")


def texture_score(image: np.ndarray, search: TextureSearch | None = None) -> int:
    """How much trackable texture an RGB (H, W, 3) uint8 image shows: FAST corners summed over a
    ``cells`` x ``cells`` grid, each cell capped at ``cap_per_cell`` (:class:`TextureSearch`)."""
    import cv2

    s = search or TextureSearch()
    img = np.asarray(image)
    gray = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY) if img.ndim == 3 else img
    kps = cv2.FastFeatureDetector_create(threshold=s.fast_threshold).detect(gray)
    if not kps:
        return 0
    h, w = gray.shape[:2]
    xy = np.array([k.pt for k in kps], dtype=float)
    cx = np.minimum((xy[:, 0] * s.cells / w).astype(int), s.cells - 1)
    cy = np.minimum((xy[:, 1] * s.cells / h).astype(int), s.cells - 1)
    counts = np.bincount(cy * s.cells + cx, minlength=s.cells * s.cells)
    return int(np.minimum(counts, s.cap_per_cell).sum())


@dataclass(frozen=True, eq=False)
class LookAround:
    """What a :class:`TextureSearch` saw: ``offsets_rad`` (headings relative to the start heading, the first is
    0), ``scores`` (texture per heading), ``free`` (the manoeuvre there is free in the grid; all True without
    one), ``order`` (heading indices in the order the attempts use them), ``frames`` (frames driven)."""

    offsets_rad: tuple[float, ...]
    scores: tuple[int, ...]
    free: tuple[bool, ...]
    order: tuple[int, ...]
    frames: int = 0
    chosen: list[int] = field(default_factory=list)  # the heading index each attempt used, in order

    def summary(self) -> dict:
        return {"offsets_deg": [round(math.degrees(o), 1) for o in self.offsets_rad], "scores": list(self.scores),
                "free": list(self.free), "order": list(self.order), "chosen": list(self.chosen), "frames": self.frames}


def manoeuvre_free(grid: OccupancyGrid, pose: Pose2D, distance_m: float, radius_m: float) -> bool:
    """True when a disc of ``radius_m`` driven straight ``distance_m`` ahead of ``pose`` touches no obstacle cell of
    ``grid`` (occupied and not unknown; outside the grid counts as blocked)."""
    occ = np.asarray(grid.occupied, dtype=bool)
    if grid.unknown is not None:
        occ = occ & ~np.asarray(grid.unknown, dtype=bool)
    a = np.array([pose.x, pose.y])
    b = a + distance_m * np.array([math.cos(pose.yaw), math.sin(pose.yaw)])
    if not (grid.in_bounds(a[None])[0] and grid.in_bounds(b[None])[0]):
        return False
    res = grid.resolution_m
    reach = radius_m + 0.5 * res
    lo, hi = np.minimum(a, b) - reach, np.maximum(a, b) + reach
    h, w = occ.shape
    c0, c1 = max(0, int((lo[0] - grid.origin_xy[0]) // res)), min(w - 1, int((hi[0] - grid.origin_xy[0]) // res))
    r0, r1 = max(0, int((lo[1] - grid.origin_xy[1]) // res)), min(h - 1, int((hi[1] - grid.origin_xy[1]) // res))
    rr, cc = np.nonzero(occ[r0:r1 + 1, c0:c1 + 1])
    if rr.size == 0:
        return True
    p = np.column_stack([grid.origin_xy[0] + (cc + c0 + 0.5) * res, grid.origin_xy[1] + (rr + r0 + 0.5) * res])
    d = b - a
    t = np.clip(((p - a) @ d) / max(float(d @ d), 1e-12), 0.0, 1.0)
    dist = np.linalg.norm(p - (a + t[:, None] * d), axis=1)
    return bool(dist.min() > reach)


def _turn(robot: DiffDriveRobot, dtheta_rad: float, rate_radps: float, rng: np.random.Generator):
    """Turn in place by ``dtheta_rad`` from the true pose; returns (last frame or None, frames, DriveResult)."""
    last, n = None, 0
    if abs(dtheta_rad) < 1e-6:
        return None, 0, None
    drive = robot.drive(turn_in_place(robot.pose, dtheta_rad, rate_radps=rate_radps), rng)
    for fr in drive:
        last, n = fr, n + 1
    return last, n, drive.result


def turn_to(robot: DiffDriveRobot, yaw_rad: float, rng: np.random.Generator, *, rate_radps: float = 0.5) -> int:
    """Turn in place to heading ``yaw_rad`` (rad) as the robot believes it (its wheel odometry), the shorter way
    round, at ``rate_radps``; returns the frames driven (0: already facing it).  Nothing is fed to a perception
    source or judged: a turn before SLAM starts (``NavigatorConfig.start_facing``)."""
    if not (isinstance(yaw_rad, (int, float)) and math.isfinite(yaw_rad)):
        raise InvalidInputError(f"turn_to: yaw_rad must be a finite number, got {yaw_rad!r}")
    if not (isinstance(rate_radps, (int, float)) and math.isfinite(rate_radps) and rate_radps > 0):
        raise ConfigError(f"turn_to: rate_radps must be a number > 0, got {rate_radps!r}")
    d = math.atan2(math.sin(yaw_rad - robot.odometry.yaw), math.cos(yaw_rad - robot.odometry.yaw))
    _fr, n, _res = _turn(robot, d, rate_radps, rng)
    return n


def look_around(robot: DiffDriveRobot, rng: np.random.Generator, search: TextureSearch, *, distance_m: float,
                grid: OccupancyGrid | None = None) -> LookAround:
    """Turn a full circle in ``search.headings`` steps, score each heading's image, end at the start heading.

    Returns the headings ranked for the initialisation attempts (:class:`TextureSearch`).  The robot ends where
    it started (in odometry: the same relative turns back)."""
    n = search.headings
    step = 2.0 * math.pi / n
    frames = 0
    # heading 0 is the start heading: its image is taken before turning (a short zero-length look: one render)
    scores = [texture_score(robot.world.render(robot.pose), search)]
    for _ in range(1, n):
        fr, k, _res = _turn(robot, step, search.rate_radps, rng)
        frames += k
        scores.append(texture_score(fr.image, search) if fr is not None else 0)
    _fr, k, _res = _turn(robot, step, search.rate_radps, rng)  # the last step closes the circle
    frames += k
    offsets = tuple(float(wrap_angle(i * step)) for i in range(n))
    start = robot.pose
    radius = robot.config.radius_m + search.clearance_m
    free = tuple(True if grid is None else
                 manoeuvre_free(grid, Pose2D(start.x, start.y, float(wrap_angle(start.yaw + o))), distance_m, radius)
                 for o in offsets)
    order = tuple(sorted(range(n), key=lambda i: (not free[i], -scores[i], abs(offsets[i]))))
    return LookAround(offsets, tuple(scores), free, order, frames)


def initialise(robot: DiffDriveRobot, rng: np.random.Generator, perception: Perception | Callable[[], Perception], *,
               attempts: int = 3, distance_m: float = 0.4, rule: InitRule = InitRule.TRACKED_ONCE,
               start: Pose2D | None = None, stop_on_failure: bool = True,
               texture_search: TextureSearch | None = None,
               grid: OccupancyGrid | Callable[[], OccupancyGrid | None] | None = None,
               settle: int = 0) -> InitOutcome:
    """Run up to ``attempts`` initialisation manoeuvres of ``distance_m`` until ``rule`` holds.

    ``perception``: one :class:`Perception` for every attempt, or a factory called before each attempt for a
    fresh one (nothing here closes what a factory opened: the factory owns that).  ``start``: reset the robot
    there before every attempt (None: each manoeuvre starts where the robot is).  A collision ends the
    initialisation at once (status COLLISION).  ``stop_on_failure``: as in :func:`execute`.
    ``texture_search``: look around (before the first attempt, or after a first attempt at the start heading
    failed: ``TextureSearch.when``) and run the following attempts facing the best free headings in turn
    (:class:`TextureSearch`; cycling when there are more attempts than free headings); ``grid``: the known
    occupancy grid (or a costmap's) for the headings' collision check, or a function returning it (e.g. one range
    scan into a costmap), called before the first manoeuvre -- a first drive that would collide makes the robot
    look around at once, as with a known grid (the navigation stack drove its first manoeuvre into a box at the
    training map's ``walk_ne`` start) -- and again when the robot looks around; None: no check (the drive itself
    still stops at a collision).  Without a texture search each manoeuvre starts at the robot's heading.

    ``settle``: once initialised (either rule), while the source offers no perception state -- SLAM tracks, but
    its metric frame needs more tracked motion than one manoeuvre gave (``MetricFrameConfig.min_path_m``, 0.5 m:
    a 0.4 m manoeuvre that initialised half way leaves ~0.4 m) -- repeat the manoeuvre where the robot is, at the
    same heading and with the same perception, up to ``settle`` times (``InitOutcome.settle_manoeuvres``; a
    manoeuvre that would collide in ``grid`` is not run).  Why: the navigator's first plan was otherwise made
    blind, so no filter could score it (the training map's ``default`` task lost SLAM in that first step, 7-13 s,
    for every scorer).  Still none after them: initialised all the same (the rule holds).  A settle manoeuvre
    with a failure verdict ends the settling (initialised; the failure is in its step, for the caller to judge).
    """
    if isinstance(settle, bool) or not isinstance(settle, int) or settle < 0:
        raise ConfigError(f"initialise: settle must be an integer >= 0, got {settle!r}")
    if isinstance(attempts, bool) or not isinstance(attempts, int) or attempts < 1:
        raise ConfigError(f"initialise: attempts must be an integer >= 1, got {attempts!r}")
    if not isinstance(rule, InitRule):
        raise ConfigError(f"initialise: rule must be an InitRule, got {rule!r}")
    factory = None if isinstance(perception, Perception) else perception
    if factory is not None and not callable(factory):
        raise InvalidInputError(f"initialise needs a Perception or a factory of them, got {type(perception).__name__}")
    current = perception if factory is None else None
    if texture_search is not None and not isinstance(texture_search, TextureSearch):
        raise ConfigError(f"initialise: texture_search must be a TextureSearch or None, got {texture_search!r}")
    steps: list[StepOutcome] = []
    tracked = False
    seen: LookAround | None = None
    usable: list[int] = []
    used = 0
    heading_now = 0.0  # the commanded heading relative to where the look-around started
    for k in range(attempts):
        if start is not None:
            robot.reset(start)
            heading_now = 0.0
        known = None
        if k == 0 and texture_search is not None and grid is not None:
            known = grid() if callable(grid) else grid  # a costmap's: one scan before the first drive
        blocked = (k == 0 and isinstance(known, OccupancyGrid)
                   and not manoeuvre_free(known, robot.pose, distance_m, robot.config.radius_m + texture_search.clearance_m))
        if texture_search is not None and seen is None and (texture_search.when == "first" or k > 0 or blocked):
            if known is None:
                known = grid() if callable(grid) else grid
            seen = look_around(robot, rng, texture_search, distance_m=distance_m, grid=known)
            usable = [i for i in seen.order if seen.free[i]] or list(seen.order)
            if k > 0 and len(usable) > 1 and usable[0] == 0:  # the start heading was tried already: the others first
                usable = usable[1:] + usable[:1]
        if seen is not None:
            i = usable[used % len(usable)]
            used += 1
            seen.chosen.append(i)
            _turn(robot, float(wrap_angle(seen.offsets_rad[i] - heading_now)), texture_search.rate_radps, rng)  # type: ignore[union-attr]
            heading_now = seen.offsets_rad[i]
        if factory is not None:
            current = factory()
            if not isinstance(current, Perception):
                raise InvalidInputError(f"the perception factory returned {type(current).__name__}, not a Perception")
            tracked = False  # a fresh source starts from nothing
        out = execute(robot, init_manoeuvre(robot.pose, distance_m), rng, current, stop_on_failure=stop_on_failure)  # type: ignore[arg-type]
        steps.append(out)
        if out.status is StepStatus.COLLISION:
            return InitOutcome(InitStatus.COLLISION, k + 1, current, tuple(steps), out.message, seen)
        tracked = tracked or out.tracked
        if rule is InitRule.TRACKED_ONCE:
            ok = tracked
        else:
            ok = (out.status is StepStatus.COMPLETED and out.failure is None
                  and current.source.perception() is not None)  # type: ignore[union-attr]
        if ok:
            n_settle, message = 0, "initialised"
            known = None
            while n_settle < settle and current.source.perception() is None:  # type: ignore[union-attr]
                if known is None:
                    known = grid() if callable(grid) else grid
                if isinstance(known, OccupancyGrid) and not manoeuvre_free(known, robot.pose, distance_m,
                                                                          robot.config.radius_m):
                    message = "initialised; no free settle manoeuvre"
                    break
                out = execute(robot, init_manoeuvre(robot.pose, distance_m), rng, current,  # type: ignore[arg-type]
                              stop_on_failure=stop_on_failure)
                steps.append(out)
                n_settle += 1
                if out.status is StepStatus.COLLISION:
                    return InitOutcome(InitStatus.COLLISION, k + 1, current, tuple(steps), out.message, seen, n_settle)
                if out.failure is not None:  # the run's first failure: the caller judges it (the navigator stops)
                    message = f"initialised; SLAM failed in settle manoeuvre {n_settle}: {out.message}"
                    break
            return InitOutcome(InitStatus.INITIALIZED, k + 1, current, tuple(steps), message, seen, n_settle)
    return InitOutcome(InitStatus.NOT_INITIALIZED, attempts, current, tuple(steps),
                       f"SLAM did not initialise in {attempts} manoeuvres", seen)


__all__ = ["InitOutcome", "InitRule", "InitStatus", "LookAround", "StepOutcome", "StepStatus", "TextureSearch",
           "execute", "initialise", "look_around", "manoeuvre_free", "relative_motion", "texture_score"]
