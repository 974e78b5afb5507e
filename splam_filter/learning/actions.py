"""The discrete action set of Q-learning: the paper's 1 m steps.

"By step, we mean a trajectory to a distance of 1 m from the current position
in both forward and backward directions with 0-30 deg deviations on either
side (left/right), similar to the recovery action generation" (Prasad et al.
2018, Sec. V-A).  Here an action is a circular arc of ``step_length_m`` whose
heading changes by ``dtheta`` in ``[-30, +30] deg`` in steps of
``heading_step_rad`` (1.5 deg = the width of one |dtheta| bin of the Q table,
so every bin is reachable: 41 heading changes), driven forward or backward:
82 actions by default.  The arcs are :func:`~splam_filter.core.recovery.arc_poses`
timed with :func:`~splam_filter.core.recovery.arc_times` (the recovery arcs'
geometry and speed profile, so the learned values transfer to recoveries).

Action index layout: ``a = direction_index * n_headings + heading_index``,
``direction_index`` 0 = forward, 1 = backward (the Q table's convention),
``heading_index`` ascending from ``-max_heading_change`` to ``+max``.

Imports numpy only (``splam_filter.core``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np

from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.core.qtable import DTHETA_MAX_RAD, QTable
from splam_filter.core.recovery import RecoveryConfig, arc_poses, arc_times, grid_validity
from splam_filter.core.types import Direction, OccupancyGrid, Pose2D, Trajectory


@dataclass(frozen=True)
class ActionSet:
    """The actions of the training environment.  Defaults:

    * ``step_length_m = 1.0`` (paper), ``max_heading_change_rad = 30 deg`` (paper),
      ``heading_step_rad = 1.5 deg`` (ours: one Q-table |dtheta| bin, so all 20 bins are reachable);
    * ``directions``: forward and backward (paper);
    * ``recovery``: the :class:`~splam_filter.core.recovery.RecoveryConfig` whose timing and footprint the
      arcs use -- ``speed_mps``, ``accel_mps2``, ``sample_spacing_m``, ``robot_radius_m``, ``min_clearance_m``
      are read from it (defaults 0.3 m/s, 0.5 m/s^2, 0.05 m, the robot's 0.18 m + 0.05 m), so an action is
      driven like a recovery arc; pass the filter's ``FilterConfig.recovery`` to keep them identical.
    """

    step_length_m: float = 1.0
    max_heading_change_rad: float = math.radians(30.0)
    heading_step_rad: float = math.radians(1.5)
    directions: tuple[Direction, ...] = (Direction.FORWARD, Direction.BACKWARD)
    recovery: RecoveryConfig = field(default_factory=RecoveryConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.recovery, RecoveryConfig):
            raise ConfigError(f"ActionSet.recovery must be a RecoveryConfig, got {type(self.recovery).__name__}")
        for name in ("step_length_m", "heading_step_rad"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"ActionSet.{name} must be a finite number > 0, got {v!r}")
        for name in ("max_heading_change_rad",):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigError(f"ActionSet.{name} must be a finite number >= 0, got {v!r}")
        if self.max_heading_change_rad > DTHETA_MAX_RAD + 1e-12:
            raise ConfigError(
                f"ActionSet.max_heading_change_rad ({math.degrees(self.max_heading_change_rad):.1f} deg) exceeds the "
                "Q table's 30 deg range; the paper never learns larger heading changes"
            )
        if self.sample_spacing_m > self.step_length_m:
            raise ConfigError("ActionSet.sample_spacing_m must not exceed step_length_m")
        try:
            dirs = tuple(Direction(int(d)) for d in self.directions)
        except (TypeError, ValueError) as e:
            raise ConfigError(f"ActionSet.directions must be Directions (+1 / -1): {e}") from e
        if not dirs or len(set(dirs)) != len(dirs):
            raise ConfigError("ActionSet.directions must be a non-empty tuple of distinct Directions")
        object.__setattr__(self, "directions", dirs)

    # ------------------------------------------------- read from the RecoveryConfig
    @property
    def speed_mps(self) -> float:
        return self.recovery.speed_mps

    @property
    def accel_mps2(self) -> float | None:
        return self.recovery.accel_mps2

    @property
    def sample_spacing_m(self) -> float:
        return self.recovery.sample_spacing_m

    @property
    def robot_radius_m(self) -> float:
        return self.recovery.robot_radius_m

    @property
    def min_clearance_m(self) -> float:
        return self.recovery.min_clearance_m

    # ------------------------------------------------------------ the table
    @cached_property
    def heading_changes_rad(self) -> np.ndarray:
        """(H,) signed heading changes, ascending, symmetric about 0 (left > 0)."""
        out = replace(self.recovery, length_m=self.step_length_m, max_deviation_rad=self.max_heading_change_rad,
                      deviation_step_rad=self.heading_step_rad).deviations_rad()  # the recovery arcs' rule
        out.setflags(write=False)
        return out

    @property
    def n_headings(self) -> int:
        return int(self.heading_changes_rad.size)

    @property
    def n_actions(self) -> int:
        return self.n_headings * len(self.directions)

    def _check(self, action) -> int:
        if isinstance(action, (bool, np.bool_)) or not isinstance(action, (int, np.integer)):
            raise InvalidInputError(f"an action is an integer index in [0, {self.n_actions}), got {action!r}")
        a = int(action)
        if not 0 <= a < self.n_actions:
            raise InvalidInputError(f"action {a} out of range [0, {self.n_actions})")
        return a

    def decode(self, action: int) -> tuple[Direction, float]:
        """(direction, signed heading change in rad) of ``action``."""
        a = self._check(action)
        return self.directions[a // self.n_headings], float(self.heading_changes_rad[a % self.n_headings])

    @cached_property
    def signs(self) -> np.ndarray:
        """(A,) int8 direction of every action (+1 forward, -1 backward)."""
        out = np.repeat(np.array([int(d) for d in self.directions], dtype=np.int8), self.n_headings)
        out.setflags(write=False)
        return out

    @cached_property
    def dthetas_rad(self) -> np.ndarray:
        """(A,) signed heading change of every action."""
        out = np.tile(self.heading_changes_rad, len(self.directions))
        out.setflags(write=False)
        return out

    @cached_property
    def table_indices(self) -> tuple[np.ndarray, np.ndarray]:
        """((A,) direction_index, (A,) dtheta_bin) of every action in the Q table."""
        _, j, k = QTable.index(np.zeros(self.n_actions), self.signs, self.dthetas_rad)
        j, k = np.asarray(j, dtype=np.intp), np.asarray(k, dtype=np.intp)
        j.setflags(write=False)
        k.setflags(write=False)
        return j, k

    def table_index(self, action: int) -> tuple[int, int]:
        """(direction_index, dtheta_bin) of ``action`` in the Q table (:meth:`QTable.index`)."""
        direction, dtheta = self.decode(action)
        _, j, k = QTable.index(0.0, direction, dtheta)
        return int(j), int(k)

    def q_values(self, table: QTable, n3d) -> np.ndarray:
        """(A,) ``Q(bin(n3d[a]), a)`` for every action, given the (A,) predicted N3D of each."""
        n = np.asarray(n3d, dtype=float).reshape(-1)
        if n.shape != (self.n_actions,):
            raise InvalidInputError(f"n3d must have one value per action, shape ({self.n_actions},), got {n.shape}")
        s, _, _ = table.indices(n, self.signs, self.dthetas_rad)
        j, k = self.table_indices
        return table.array[s, j, k]

    # ------------------------------------------------------------ geometry
    @property
    def n_samples(self) -> int:
        """Samples per arc (``sample_spacing_m`` apart, both ends included)."""
        return max(2, int(math.ceil(self.step_length_m / self.sample_spacing_m - 1e-9)) + 1)

    @cached_property
    def times_s(self) -> np.ndarray:
        """(K,) sample times of every arc from rest to rest, starting at 0."""
        t = arc_times(np.linspace(0.0, self.step_length_m, self.n_samples), self.step_length_m, self.speed_mps,
                      self.accel_mps2)
        t.setflags(write=False)
        return t

    def all_poses(self, start: Pose2D) -> np.ndarray:
        """(A, K, 3) world poses of every action's arc from ``start``."""
        if not isinstance(start, Pose2D):
            raise InvalidInputError(f"start must be a Pose2D, got {type(start).__name__}")
        return np.concatenate([arc_poses(start, self.heading_changes_rad, int(d), self.step_length_m, self.n_samples)
                               for d in self.directions])

    def end_poses(self, start: Pose2D) -> np.ndarray:
        """(A, 3) end pose of every action from ``start``."""
        return self.all_poses(start)[:, -1, :]

    def trajectory(self, start: Pose2D, action: int, t0_s: float = 0.0) -> Trajectory:
        """The timed arc of ``action`` from ``start`` (times from ``t0_s``)."""
        direction, dtheta = self.decode(action)
        P = arc_poses(start, np.array([dtheta]), int(direction), self.step_length_m, self.n_samples)[0]
        return Trajectory(t0_s + self.times_s, P, np.full(self.n_samples, int(direction), dtype=np.int8))

    def valid_mask(self, start: Pose2D, grid: OccupancyGrid) -> np.ndarray:
        """(A,) bool: actions whose arc keeps the footprint disc (``robot_radius_m + min_clearance_m``) free on ``grid``.

        The start sample is not checked (the robot is already there; backing away from a close obstacle
        must stay possible), as for recovery arcs.
        """
        if not isinstance(grid, OccupancyGrid):
            raise InvalidInputError(f"grid must be an OccupancyGrid, got {type(grid).__name__}")
        P = self.all_poses(start)[:, 1:, :]
        ok = grid_validity(grid, self.robot_radius_m + self.min_clearance_m)(P.reshape(-1, 3))
        return np.asarray(ok, dtype=bool).reshape(P.shape[0], P.shape[1]).all(axis=1)

    def __repr__(self) -> str:
        return (f"ActionSet({self.n_actions} actions: {len(self.directions)} directions x {self.n_headings} heading "
                f"changes of {math.degrees(self.heading_step_rad):g} deg up to "
                f"{math.degrees(self.max_heading_change_rad):g} deg, {self.step_length_m:g} m)")


__all__ = ["ActionSet"]
