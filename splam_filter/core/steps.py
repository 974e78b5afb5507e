"""Cutting the next step out of a trajectory, its features, and the batch every scorer receives.

The paper parametrises "the immediate subsequent part of the trajectory" as a
state-action pair: direction eta, heading change dtheta and N3D, the number of
map points seen from both the current and the next pose (N3D prediction:
:mod:`splam_filter.core.features`).  Here:

* :func:`cut_step` cuts the first ~1 m of arc length of a trajectory, or up to
  its first change of driving direction, whichever comes first, interpolating
  exactly at the cut, and measures the step on the way (:class:`StepCut`);
  :func:`next_step` is its trajectory.  One algorithm in two regimes: a scalar
  scan over the first samples, switching to array operations once the step
  turns out densely sampled (> ~32 samples).  Both regimes are kept because
  each alone is slower where the other is used, measured on the filter's SAFE
  path: arrays only 1.4x slower at 5 cm sampling, scalars only 2.3x slower at
  2 mm sampling.
* Heading change: the paper uses |dtheta| between the start and end pose.  A
  planner's step may turn and turn back within 1 m (an S-bend, or an in-place
  rotation followed by a return), which the end-minus-start value hides.
  Both are recorded; the filter scores the *maximum deviation from the start
  heading within the step* by default (conservative; equal to the paper's
  value on the monotone-heading arcs the paper uses) -- see
  :class:`HeadingMode` and ``FilterConfig.heading_mode``.
* :func:`feature_table` measures several steps at once (one N3D product).

The step types, and why each exists:

* :class:`~splam_filter.core.protocols.Step` (in ``protocols``): ONE candidate as
  a simple scorer sees it (trajectory, eta, |dtheta|, N3D); iterating a
  :class:`StepBatch` yields these.
* :class:`StepBatch`: THE input of every
  :class:`~splam_filter.core.protocols.StepScorer` -- M candidates as arrays
  (direction, heading changes, N3D, lengths, durations, end poses), the
  :class:`~splam_filter.core.features.N3DConfig` the N3D column was predicted
  with, and each step's trajectory built on first access.
* :class:`StepFeatures`: the frozen record of one measured step kept in a
  :class:`~splam_filter.core.filter.FilterDecision` (no trajectory, no arrays).
* :class:`StepCut`: where the next step of a trajectory ends (indices and the
  interpolated end), the result of the scan; builds the step's
  :class:`~splam_filter.core.types.Trajectory` only if something reads it.

Imports numpy only.
"""

from __future__ import annotations

import collections.abc
import math
from dataclasses import dataclass
from enum import Enum
from typing import Callable, Sequence

import numpy as np

from splam_filter.core.errors import InvalidInputError
from splam_filter.core.features import N3DConfig, PreparedPoints, n3d_of_end_poses
from splam_filter.core.protocols import Step
from splam_filter.core.types import CameraModel, Direction, Pose2D, Trajectory


class HeadingMode(Enum):
    """Which heading change a step is scored with."""

    MAX_DEVIATION = "max_deviation"  # max |yaw_i - yaw_start| within the step (default, conservative)
    END = "end"  # |yaw_end - yaw_start|, the paper's literal feature


@dataclass(frozen=True)
class StepFeatures:
    """Everything measured about one step, as a frozen record (``FilterDecision.step``, each candidate's
    ``features``; :meth:`StepBatch.record`).  Scorers get the :class:`StepBatch` instead.

    ``heading_change_rad``: the value scored (per the heading mode);
    ``end_heading_change_rad``: |wrap(yaw_end - yaw_start)|;
    ``max_heading_deviation_rad``: max |wrap(yaw_i - yaw_start)| within the step.
    """

    direction: Direction
    heading_change_rad: float
    end_heading_change_rad: float
    max_heading_deviation_rad: float
    n3d: int
    length_m: float
    duration_s: float
    end_pose: Pose2D


def _frozen(*arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    """The arrays, made read-only."""
    for a in arrays:
        a.setflags(write=False)
    return arrays


_SCAN_CHUNK = 32  # rows converted to Python floats at a time while scanning for the cut


def _wrap(a: float) -> float:
    """``wrap_angle`` for one Python float (the same arithmetic, bit for bit)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class StepCut:
    """The next step of a trajectory and its geometric features, found by one scan (:func:`cut_step`).

    :func:`cut_step` reads the trajectory only up to the cut.  ``trajectory()``
    builds the step (:func:`next_step`'s result) on first use; ``batch()``
    gives it as a one-step :class:`StepBatch` (N3D included) without building
    it.  Fields: ``j_end`` (last source sample in the step), ``frac`` (None if
    the step ends on that sample, else the fraction of the next segment),
    ``end`` (x, y, yaw of the last pose), ``t_end_s``, ``length_m``,
    ``end_heading_change_rad``, ``max_heading_deviation_rad``, ``direction`` (+1 / -1).
    """

    __slots__ = ("source", "j_end", "frac", "end", "t_end_s", "length_m", "end_heading_change_rad",
                 "max_heading_deviation_rad", "direction", "_trajectory")

    def __init__(self, source: Trajectory, j_end: int, frac: float | None, end: tuple[float, float, float],
                 t_end_s: float, length_m: float, end_dev: float, max_dev: float, direction: int) -> None:
        self.source, self.j_end, self.frac, self.end, self.t_end_s = source, j_end, frac, end, t_end_s
        self.length_m, self.end_heading_change_rad, self.max_heading_deviation_rad = length_m, end_dev, max_dev
        self.direction = direction
        self._trajectory: Trajectory | None = None

    def trajectory(self) -> Trajectory:
        """The step as a :class:`Trajectory` (the source itself if the step is all of it)."""
        if self._trajectory is None:
            self._trajectory = self._build()
        return self._trajectory

    def _build(self) -> Trajectory:
        tr, j = self.source, self.j_end
        P, d, t = tr.poses, tr.direction, tr.t_s
        if self.frac is None:
            if j == P.shape[0] - 1:
                return tr
            dirs = np.concatenate((d[:j], d[j - 1 : j]))  # the last entry repeats the previous one
            return Trajectory._trusted(t[: j + 1], P[: j + 1], *_frozen(dirs))  # slices of read-only arrays
        return Trajectory._trusted(*_frozen(np.concatenate((t[: j + 1], (self.t_end_s,))),
                                            np.concatenate((P[: j + 1], (self.end,))),
                                            np.concatenate((d[: j + 1], d[j : j + 1]))))

    def batch(self, points_world: np.ndarray | None, camera: CameraModel | None, config: N3DConfig | None = None,
              heading_mode: HeadingMode = HeadingMode.MAX_DEVIATION, *, world_from_camera_now: np.ndarray | None = None,
              prepared: PreparedPoints | None = None) -> "StepBatch":
        """The step as a one-step :class:`StepBatch` (as :func:`feature_table` of :meth:`trajectory` gives it);
        its trajectory is built only if a scorer reads it."""
        ex, ey, eyaw = self.end
        # one buffer, one view per field: max_dev, end_dev, length, duration, end pose
        buf = np.array((self.max_heading_deviation_rad, self.end_heading_change_rad, self.length_m,
                        self.t_end_s - float(self.source.t_s[0]), ex, ey, eyaw))
        buf.setflags(write=False)  # its views below are read-only too
        max_a, end_a, len_a, dur_a, ends = buf[0:1], buf[1:2], buf[2:3], buf[3:4], buf[4:7].reshape(1, 3)
        n3d = n3d_of_end_poses(ends, points_world, camera, config, world_from_camera_now=world_from_camera_now,
                               prepared=prepared)
        direction = np.array((self.direction,), dtype=np.int8)
        n3d.setflags(write=False)
        direction.setflags(write=False)
        scored = max_a if heading_mode is HeadingMode.MAX_DEVIATION else end_a
        return StepBatch._trusted(direction, scored, end_a, max_a, n3d, len_a, dur_a, ends, lambda i: self.trajectory(),
                                  _used_config(points_world, camera, config), heading_mode)

def cut_step(traj: Trajectory, step_length_m: float = 1.0) -> StepCut:
    """Find the step :func:`next_step` returns, and its features, in one scalar scan (see :class:`StepCut`).

    Only the samples up to the cut are read (in chunks): the cost does not
    grow with the trajectory's length.
    """
    if not (isinstance(step_length_m, (int, float)) and math.isfinite(step_length_m) and step_length_m > 0):
        raise InvalidInputError(f"step_length_m must be a finite number > 0, got {step_length_m!r}")
    L = float(step_length_m)
    P, d = traj.poses, traj.direction
    n = P.shape[0]
    rows = P[:_SCAN_CHUNK].tolist()
    dl = d[:_SCAN_CHUNK].tolist()
    have = len(rows)
    d0 = dl[0]
    x0, y0, th0 = rows[0]
    yaw_start = th0
    s0 = dev = max_dev = 0.0  # arc length (always < L here) and heading deviation at sample i
    i = 0
    hypot, pi, two_pi = math.hypot, math.pi, 2.0 * math.pi
    while True:
        # d[i] is the motion i -> i+1: a change of direction ends the step at sample i
        if i == n - 1 or dl[i] != d0:
            return StepCut(traj, i, None, (x0, y0, th0), float(traj.t_s[i]), s0, dev, max_dev, d0)
        if i + 1 >= have or (i == 8 and 4.0 * s0 < L):  # densely sampled (> ~32 samples per step): arrays
            return _cut_dense(traj, L, i, s0, dev, max_dev, d0)
        x1, y1, th1 = rows[i + 1]
        s1 = s0 + hypot(x1 - x0, y1 - y0)
        if s1 >= L:
            break
        dev = abs((th1 - yaw_start + pi) % two_pi - pi)
        if dev > max_dev:
            max_dev = dev
        s0, x0, y0, th0, i = s1, x1, y1, th1, i + 1
    if s1 == L:  # the step ends on sample i + 1
        dev = abs(_wrap(th1 - yaw_start))
        return StepCut(traj, i + 1, None, (x1, y1, th1), float(traj.t_s[i + 1]), s1, dev, max(dev, max_dev), d0)
    frac = (L - s0) / (s1 - s0)
    cx, cy = x0 + frac * (x1 - x0), y0 + frac * (y1 - y0)
    cyaw = _wrap(th0 + frac * _wrap(th1 - th0))
    t0, t1 = traj.t_s[i : i + 2].tolist()
    t_cut = t0 + frac * (t1 - t0)
    if t_cut <= t0:  # a cut a rounding error past sample i: keep the time strictly increasing
        t_cut = math.nextafter(t0, math.inf)
    dev = abs(_wrap(cyaw - yaw_start))
    return StepCut(traj, i, frac, (cx, cy, cyaw), t_cut, s0 + math.hypot(cx - x0, cy - y0), dev, max(dev, max_dev), d0)


def _cut_dense(traj: Trajectory, L: float, i: int, s0: float, dev: float, max_dev: float, d0: int) -> StepCut:
    """:func:`cut_step` from sample ``i`` on (arc length ``s0`` < L there) with array operations, in growing windows."""
    P, d = traj.poses, traj.direction
    n = P.shape[0]
    yaw_start = float(P[0, 2])
    k = min(n, i + 4 * _SCAN_CHUNK)
    while True:
        Q = P[i:k]
        s = np.empty(k - i)
        s[0] = s0
        s[1:] = np.hypot(Q[1:, 0] - Q[:-1, 0], Q[1:, 1] - Q[:-1, 1])
        np.cumsum(s, out=s)  # s[q]: arc length at sample i + q, accumulated like the scalar scan
        change = np.flatnonzero(d[i : k - 1] != d0)
        c = int(change[0]) if change.size else -1
        if c >= 0 and s[c] <= L:  # the direction changes before the step length is reached
            j_end, frac = i + c, None
            break
        j = int(np.searchsorted(s, L, side="left"))
        if j < s.size:
            j_end, frac = (i + j, None) if s[j] == L else (i + j - 1, float((L - s[j - 1]) / (s[j] - s[j - 1])))
            break
        if k == n:  # shorter than the step: all of it
            j_end, frac = n - 1, None
            break
        k = min(n, i + 4 * (k - i))
    yaws = P[i : j_end + 1, 2]
    if yaws.size:
        devs = np.abs((yaws - yaw_start + np.pi) % (2.0 * np.pi) - np.pi)
        max_dev = max(max_dev, float(devs.max()))
        dev = float(devs[-1])
    if frac is None:
        x, y, yaw = P[j_end].tolist()
        return StepCut(traj, j_end, None, (x, y, yaw), float(traj.t_s[j_end]), float(s[j_end - i]), dev, max_dev, d0)
    (x0, y0, th0), (x1, y1, th1) = P[j_end : j_end + 2].tolist()
    cx, cy = x0 + frac * (x1 - x0), y0 + frac * (y1 - y0)
    cyaw = _wrap(th0 + frac * _wrap(th1 - th0))
    t0, t1 = traj.t_s[j_end : j_end + 2].tolist()
    t_cut = t0 + frac * (t1 - t0)
    if t_cut <= t0:
        t_cut = math.nextafter(t0, math.inf)
    dev = abs(_wrap(cyaw - yaw_start))
    return StepCut(traj, j_end, frac, (cx, cy, cyaw), t_cut, float(s[j_end - i]) + math.hypot(cx - x0, cy - y0), dev,
                   max(dev, max_dev), d0)


def next_step(traj: Trajectory, step_length_m: float = 1.0) -> Trajectory:
    """The step about to be executed: the start of ``traj`` up to ``step_length_m``
    of arc length or the first change of driving direction, whichever is first.

    The cut is interpolated exactly (position linearly, yaw along the shortest
    angle, time linearly).  A trajectory shorter than ``step_length_m`` is
    returned whole.  In-place rotations have no arc length, so a rotation at the
    start is always part of the step (and shows in its heading change).
    Only the samples up to the cut are read (:func:`cut_step`).
    """
    return cut_step(traj, step_length_m).trajectory()


def heading_changes(step: Trajectory) -> tuple[float, float]:
    """(|wrap(yaw_end - yaw_start)|, max_i |wrap(yaw_i - yaw_start)|) in radians (:func:`feature_table`'s).

    Deviations are wrapped, so each lies in [0, pi]: a full turn in place shows
    as a maximum deviation of pi (and an end change of 0).
    """
    b = feature_table([step], None, None)
    return float(b.end_heading_change_rad[0]), float(b.max_heading_deviation_rad[0])


def _used_config(points_world, camera, config: N3DConfig | None) -> N3DConfig | None:
    """The N3D configuration a batch's N3D column was predicted with (None: no perception, N3D is 0)."""
    if points_world is None or camera is None:
        return None
    return config or N3DConfig()


_ARRAYS = ("direction", "heading_change_rad", "end_heading_change_rad", "max_heading_deviation_rad", "n3d", "length_m",
           "duration_s", "end_poses")

TrajectorySource = Sequence["Trajectory | None"] | Callable[[int], "Trajectory | None"] | None


class StepBatch(collections.abc.Sequence):
    """M candidate steps: what every :class:`~splam_filter.core.protocols.StepScorer` receives.

    Read-only arrays, (M,) unless noted -- read them directly for speed (the built-in scorers do):

    * ``direction``: int8, +1 forward / -1 backward (eta);
    * ``heading_change_rad``: the scored |dtheta| (per ``heading_mode``); ``end_heading_change_rad``:
      |wrap(yaw_end - yaw_start)|; ``max_heading_deviation_rad``: max |wrap(yaw_i - yaw_start)|;
    * ``n3d``: int64 >= 0, map points of the current frame predicted visible from the end pose;
    * ``length_m``, ``duration_s``; ``end_poses``: (M, 3) float64 world x, y, yaw.
    * NaN where a value is not known (steps read from a log carry no end poses or lengths).

    ``n3d_config``: the :class:`~splam_filter.core.features.N3DConfig` the ``n3d`` column was predicted
    with (None: unknown -- logged steps -- or no perception); a scorer that depends on it (the Q table
    records the configuration it was trained with) checks it.  ``heading_mode``: which heading change
    ``heading_change_rad`` is (None: unknown).

    ``trajectory(i)``: step ``i``'s world-frame :class:`~splam_filter.core.types.Trajectory`, built on first
    access (None when the batch has none); ``trajectories``: all of them.  A StepBatch is also a
    ``Sequence[Step]``: ``batch[i]`` / iteration give :class:`~splam_filter.core.protocols.Step` objects, so a
    simple scorer can be written per step (``[f(s) for s in steps]``).

    The constructor validates (shapes, finiteness, +-1 directions, whole N3D >= 0) and copies;
    :meth:`of_steps` builds a batch from Steps.  This package's own step measurement uses the
    documented trusted constructor :meth:`_trusted` (arrays valid by construction).
    """

    __slots__ = _ARRAYS + ("n3d_config", "heading_mode", "_source", "_trajectories", "_steps")

    def __init__(self, direction, heading_change_rad, n3d, *, end_poses=None, length_m=None, duration_s=None,
                 end_heading_change_rad=None, max_heading_deviation_rad=None, trajectories: TrajectorySource = None,
                 n3d_config: N3DConfig | None = None, heading_mode: HeadingMode | None = None) -> None:
        d = np.array(direction).reshape(-1)
        m = d.shape[0]
        if d.size and not np.all((d == 1) | (d == -1)):
            raise InvalidInputError("StepBatch.direction entries must be +1 (forward) or -1 (backward)")

        def col(name: str, v, nan_ok: bool) -> np.ndarray:
            if v is None:
                return np.full(m, np.nan)
            a = np.array(v, dtype=float).reshape(-1)
            if a.shape != (m,):
                raise InvalidInputError(f"StepBatch.{name} must have shape ({m},) like direction, got {a.shape}")
            if not (np.all(np.isfinite(a)) if not nan_ok else not np.any(np.isinf(a))):
                raise InvalidInputError(f"StepBatch.{name} contains {'NaN or ' if not nan_ok else ''}infinite values")
            return a

        th = col("heading_change_rad", heading_change_rad, False)
        n = np.array(n3d).reshape(-1)
        if n.shape != (m,):
            raise InvalidInputError(f"StepBatch.n3d must have shape ({m},) like direction, got {n.shape}")
        nf = n.astype(float)
        if n.size and not (np.all(np.isfinite(nf)) and np.all(nf >= 0) and np.all(nf == np.round(nf))):
            raise InvalidInputError("StepBatch.n3d must be whole numbers >= 0 (a count of map points)")
        if end_poses is None:
            ends = np.full((m, 3), np.nan)
        else:
            ends = np.array(end_poses, dtype=float).reshape(-1, 3) if np.size(end_poses) else np.zeros((0, 3))
            if ends.shape != (m, 3) or np.any(np.isinf(ends)):
                raise InvalidInputError(f"StepBatch.end_poses must be ({m}, 3) finite (or NaN: unknown), got {ends.shape}")
        if n3d_config is not None and not isinstance(n3d_config, N3DConfig):
            raise InvalidInputError(f"StepBatch.n3d_config must be an N3DConfig or None, got {type(n3d_config).__name__}")
        if heading_mode is not None and not isinstance(heading_mode, HeadingMode):
            raise InvalidInputError(f"StepBatch.heading_mode must be a HeadingMode or None, got {heading_mode!r}")
        if trajectories is not None and not callable(trajectories) and len(trajectories) != m:
            raise InvalidInputError(f"StepBatch: one trajectory per step needed ({m}), got {len(trajectories)}")
        arrays = _frozen(d.astype(np.int8), th, col("end_heading_change_rad", end_heading_change_rad, True),
                         col("max_heading_deviation_rad", max_heading_deviation_rad, True), nf.astype(np.int64),
                         col("length_m", length_m, True), col("duration_s", duration_s, True), ends)
        self._init(*arrays, trajectories, n3d_config, heading_mode)

    def _init(self, direction, heading, end_dev, max_dev, n3d, length, duration, ends, trajectories, n3d_config,
              heading_mode) -> None:
        self.direction, self.heading_change_rad, self.end_heading_change_rad = direction, heading, end_dev
        self.max_heading_deviation_rad, self.n3d, self.length_m, self.duration_s = max_dev, n3d, length, duration
        self.end_poses, self.n3d_config, self.heading_mode = ends, n3d_config, heading_mode
        self._source = trajectories
        self._trajectories: list | None = None
        self._steps: list | None = None

    @classmethod
    def _trusted(cls, direction: np.ndarray, heading_change_rad: np.ndarray, end_heading_change_rad: np.ndarray,
                 max_heading_deviation_rad: np.ndarray, n3d: np.ndarray, length_m: np.ndarray, duration_s: np.ndarray,
                 end_poses: np.ndarray, trajectories: TrajectorySource, n3d_config: N3DConfig | None,
                 heading_mode: HeadingMode | None) -> "StepBatch":
        """INTERNAL trusted constructor: no validation, no copies, no flags touched.

        For this package's step measurement (:func:`feature_table`, :meth:`StepCut.batch`), whose arrays are
        valid by construction -- direction int8 +-1, n3d int64 >= 0, the rest float64, shapes (M,) / (M, 3) --
        and already read-only (the caller freezes them).
        """
        b = cls.__new__(cls)
        b._init(direction, heading_change_rad, end_heading_change_rad, max_heading_deviation_rad, n3d, length_m,
                duration_s, end_poses, trajectories, n3d_config, heading_mode)
        return b

    @classmethod
    def of_steps(cls, steps: Sequence[Step], *, n3d_config: N3DConfig | None = None) -> "StepBatch":
        """A batch of :class:`~splam_filter.core.protocols.Step` objects (end poses from their trajectories)."""
        steps = list(steps)
        ends = [s.trajectory.poses[-1] if s.trajectory is not None else (np.nan,) * 3 for s in steps]
        return cls([int(s.direction) for s in steps], [s.heading_change_rad for s in steps], [s.n3d for s in steps],
                   end_poses=np.array(ends, dtype=float).reshape(-1, 3), trajectories=[s.trajectory for s in steps],
                   n3d_config=n3d_config)

    # ---------------------------------------------------------------- access
    def __len__(self) -> int:
        return int(self.direction.shape[0])

    def trajectory(self, i: int) -> Trajectory | None:
        """Step ``i``'s trajectory, built on first access (None if the batch carries none)."""
        src = self._source
        if src is None:
            return None
        if not callable(src):
            return src[i]
        if self._trajectories is None:
            self._trajectories = [None] * len(self)
        n = len(self)
        j = i + n if i < 0 else i
        if not 0 <= j < n:
            raise IndexError(f"step index {i} out of range ({n} steps)")
        tr = self._trajectories[j]
        if tr is None:
            tr = self._trajectories[j] = src(j)
        return tr

    @property
    def trajectories(self) -> tuple["Trajectory | None", ...]:
        """Every step's trajectory (all built)."""
        return tuple(self.trajectory(i) for i in range(len(self)))

    def _step(self, i: int) -> Step:
        return Step(self.trajectory(i), Direction.FORWARD if self.direction[i] == 1 else Direction.BACKWARD,  # type: ignore[arg-type]
                    float(self.heading_change_rad[i]), int(self.n3d[i]))

    def __getitem__(self, i):
        n = len(self)
        if isinstance(i, slice):
            return [self[j] for j in range(*i.indices(n))]
        j = int(i) + n if i < 0 else int(i)
        if not 0 <= j < n:
            raise IndexError(f"step index {i} out of range ({n} steps)")
        if self._steps is None:
            self._steps = [None] * n
        s = self._steps[j]
        if s is None:
            s = self._steps[j] = self._step(j)
        return s

    def __iter__(self):
        return (self[i] for i in range(len(self)))

    def record(self, i: int) -> StepFeatures:
        """Step ``i`` as a frozen :class:`StepFeatures` record (what a FilterDecision keeps)."""
        x, y, yaw = self.end_poses[i].tolist()
        return StepFeatures(
            direction=Direction.FORWARD if self.direction[i] == 1 else Direction.BACKWARD,
            heading_change_rad=float(self.heading_change_rad[i]),
            end_heading_change_rad=float(self.end_heading_change_rad[i]),
            max_heading_deviation_rad=float(self.max_heading_deviation_rad[i]),
            n3d=int(self.n3d[i]),
            length_m=float(self.length_m[i]),
            duration_s=float(self.duration_s[i]),
            end_pose=Pose2D(x, y, yaw),
        )

    def records(self) -> list[StepFeatures]:
        return [self.record(i) for i in range(len(self))]

    def __repr__(self) -> str:
        return f"StepBatch(n={len(self)}, n3d_config={self.n3d_config!r})"


def feature_table(steps: Sequence[Trajectory], points_world: np.ndarray | None, camera: CameraModel | None,
                  config: N3DConfig | None = None, heading_mode: HeadingMode = HeadingMode.MAX_DEVIATION,
                  *, world_from_camera_now: np.ndarray | None = None,
                  prepared: PreparedPoints | None = None) -> StepBatch:
    """The :class:`StepBatch` of several step trajectories, vectorised over all of them (one N3D product).

    Without points or camera (no perception) N3D is 0.  ``prepared``: the
    points already in :class:`~splam_filter.core.features.PreparedPoints` form (must match ``points_world``).
    """
    m = len(steps)
    used = _used_config(points_world, camera, config)
    if m == 0:
        z = np.zeros(0)
        return StepBatch._trusted(*_frozen(np.zeros(0, np.int8), z, z, z, np.zeros(0, np.int64), z, z, np.zeros((0, 3))),
                                  steps, used, heading_mode)
    P = np.concatenate([s.poses for s in steps])
    lens = np.fromiter((len(s) for s in steps), dtype=np.intp, count=m)
    last = np.cumsum(lens) - 1
    starts = last - lens + 1
    seg = np.empty(P.shape[0])
    np.hypot(P[1:, 0] - P[:-1, 0], P[1:, 1] - P[:-1, 1], out=seg[:-1])
    seg[last] = 0.0  # no segment across step boundaries
    length = np.add.reduceat(seg, starts)
    yaw0 = np.repeat(P[starts, 2], lens)
    dev = np.abs((P[:, 2] - yaw0 + np.pi) % (2.0 * np.pi) - np.pi)
    max_dev = np.maximum.reduceat(dev, starts)
    end_dev = dev[last]
    ends = P[last]
    n3d = n3d_of_end_poses(ends, points_world, camera, config, world_from_camera_now=world_from_camera_now,
                           prepared=prepared)
    direction = np.fromiter((s.direction[0] for s in steps), dtype=np.int8, count=m)
    duration = np.fromiter((s.t_s[-1] - s.t_s[0] for s in steps), dtype=float, count=m)
    scored = max_dev if heading_mode is HeadingMode.MAX_DEVIATION else end_dev
    return StepBatch._trusted(*_frozen(direction, scored, end_dev, max_dev, n3d, length, duration, ends), steps, used,
                              heading_mode)


def step_features(steps: Sequence[Trajectory], points_world: np.ndarray | None, camera: CameraModel | None,
                  config: N3DConfig | None = None, heading_mode: HeadingMode = HeadingMode.MAX_DEVIATION,
                  *, world_from_camera_now: np.ndarray | None = None) -> list[StepFeatures]:
    """:func:`feature_table` as a list of :class:`StepFeatures`."""
    return feature_table(steps, points_world, camera, config, heading_mode,
                         world_from_camera_now=world_from_camera_now).records()


__all__ = ["HeadingMode", "StepBatch", "StepCut", "StepFeatures", "cut_step", "feature_table", "heading_changes",
           "next_step", "step_features"]
