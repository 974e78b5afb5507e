"""The paper's tabular Q function over (N3D, direction, heading change).

Discretisation (Prasad et al. 2018, Table 1):

* state ``N3D`` (map points of the current frame predicted visible after the
  step) in [0, 600] -> 20 bins of 30 points; values above 600 fall in the last
  bin (the paper: "anything more would anyway not contribute to SLAM failure").
* action = direction eta (forward, backward) x heading change |dtheta| in
  [0, 30] deg -> 20 bins of 1.5 deg.  Larger heading changes are clipped to the
  last bin *by the table*; the paper never learns them ("angles larger than this
  would be detrimental for SLAM"), so :class:`~splam_filter.core.scorers.QTableScorer`
  scores them ``-inf`` (the worst score: vetoed at any threshold); the filter
  can also veto them whatever the scorer
  (``FilterConfig.max_step_heading_change_rad``).  Recovery arcs never exceed 30 deg.

Array layout: ``values[n3d_bin, direction_index, dtheta_bin]`` with
``direction_index`` 0 = forward, 1 = backward.

Imports numpy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from splam_filter.core.errors import ConfigError, QTableError
from splam_filter.core.types import Direction

N3D_BINS = 20
N3D_MAX = 600.0
DTHETA_BINS = 20
DTHETA_MAX_RAD = math.radians(30.0)
N_DIRECTIONS = 2
SHAPE = (N3D_BINS, N_DIRECTIONS, DTHETA_BINS)
FILE_VERSION = 1

_N3D_BIN_WIDTH = N3D_MAX / N3D_BINS
_DTHETA_BIN_WIDTH_RAD = DTHETA_MAX_RAD / DTHETA_BINS


def direction_index(direction) -> np.ndarray | int:
    """0 for forward (+1), 1 for backward (-1); vectorised over arrays."""
    if isinstance(direction, (int, np.integer, Direction)):
        d = int(direction)
        if d not in (1, -1):
            raise QTableError(f"direction must be +1 (forward) or -1 (backward), got {d}")
        return 0 if d == 1 else 1
    d = np.asarray(direction).astype(int)
    if not np.all((d == 1) | (d == -1)):
        raise QTableError("direction entries must be +1 (forward) or -1 (backward)")
    return (d == -1).astype(np.intp)


def n3d_bin(n3d) -> np.ndarray | int:
    """State bin of N3D (30 points per bin; > 600 clips to bin 19, < 0 is an error)."""
    a = np.asarray(n3d, dtype=float)
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise QTableError(f"N3D must be finite and >= 0, got {n3d!r}")
    b = np.clip(np.floor(a / _N3D_BIN_WIDTH), 0, N3D_BINS - 1).astype(np.intp)
    return int(b) if b.ndim == 0 else b


def dtheta_bin(dtheta_rad) -> np.ndarray | int:
    """Action bin of |heading change| (1.5 deg per bin; > 30 deg clips to bin 19; sign ignored)."""
    a = np.abs(np.asarray(dtheta_rad, dtype=float))
    if not np.all(np.isfinite(a)):
        raise QTableError(f"heading change must be finite, got {dtheta_rad!r}")
    # a tiny epsilon so that exact bin edges computed in degrees (e.g. 1.5 deg) land in the upper bin
    b = np.clip(np.floor(a / _DTHETA_BIN_WIDTH_RAD + 1e-9), 0, DTHETA_BINS - 1).astype(np.intp)
    return int(b) if b.ndim == 0 else b


def n3d_bin_centres() -> np.ndarray:
    return (np.arange(N3D_BINS) + 0.5) * _N3D_BIN_WIDTH


def dtheta_bin_centres_rad() -> np.ndarray:
    return (np.arange(DTHETA_BINS) + 0.5) * _DTHETA_BIN_WIDTH_RAD


# ------------------------------------------------------------------- reward
@dataclass(frozen=True)
class PaperReward:
    """The paper's reward, Eq. 2: ``R = w3d*N3D + wtheta*dtheta_deg + wphi*Phi + w0``.

    Defaults are the paper's: ``w3d = 0.0167`` (600 points -> +10),
    ``wtheta = -0.1`` per degree (30 deg -> -3), ``wphi = -10`` (SLAM failed),
    ``w0 = -10`` (keeps every reward negative).  ``N3D`` is capped at 600 as in
    the paper's state space; the heading change is taken in degrees (the paper
    speaks in degrees) and its absolute value is used.
    """

    w3d: float = 0.0167
    wtheta_per_deg: float = -0.1
    wphi: float = -10.0
    w0: float = -10.0
    n3d_cap: float = N3D_MAX

    def __post_init__(self) -> None:
        for name in ("w3d", "wtheta_per_deg", "wphi", "w0", "n3d_cap"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f"PaperReward.{name} must be a finite number, got {v!r}")
        if self.n3d_cap <= 0:
            raise ConfigError("PaperReward.n3d_cap must be > 0")

    def reward(self, n3d, dtheta_deg, failed) -> np.ndarray | float:
        """Immediate reward; vectorised over numpy arrays."""
        n = np.minimum(np.asarray(n3d, dtype=float), self.n3d_cap)
        r = self.w3d * n + self.wtheta_per_deg * np.abs(np.asarray(dtheta_deg, dtype=float))
        r = r + self.wphi * np.asarray(failed, dtype=float) + self.w0
        return float(r) if np.ndim(r) == 0 else r


# ------------------------------------------------------------------- table
class QTable:
    """A (20, 2, 20) table of Q values: ``values[n3d_bin, direction_index, dtheta_bin]``.

    ``provenance`` says where the values came from (``"learned: ..."``,
    ``"reward_prior (not learned)"``); it is saved with the table.  The array
    (:attr:`array`) is read-only; :func:`q_update` returns a new table.
    """

    __slots__ = ("_values", "provenance")

    def __init__(self, values, *, provenance: str = "unspecified") -> None:
        try:
            v = np.array(values, dtype=float)
        except (TypeError, ValueError) as e:
            raise QTableError(f"Q table values must be numeric with shape {SHAPE} (n3d_bin, direction, dtheta_bin): {e}") from e
        if v.shape != SHAPE:
            raise QTableError(
                f"Q table must have shape {SHAPE} (n3d_bin, direction, dtheta_bin), got {v.shape}"
            )
        if not np.all(np.isfinite(v)):
            bad = np.argwhere(~np.isfinite(v))[0]
            raise QTableError(f"Q table contains NaN or infinite values (first at index {tuple(int(i) for i in bad)}); "
                              "fix the training run or reinitialise the entry")
        v.setflags(write=False)
        self._values = v
        self.provenance = str(provenance)

    @property
    def array(self) -> np.ndarray:
        """The read-only (20, 2, 20) array ``[n3d_bin, direction_index, dtheta_bin]``."""
        return self._values

    # -- indexing
    @staticmethod
    def index(n3d, direction, dtheta_rad):
        """(n3d_bin, direction_index, dtheta_bin), vectorised over arrays."""
        return n3d_bin(n3d), direction_index(direction), dtheta_bin(dtheta_rad)

    def value(self, n3d: float, direction, dtheta_rad: float) -> float:
        i, j, k = self.index(n3d, direction, dtheta_rad)
        return float(self._values[i, j, k])

    def values(self, n3d, direction, dtheta_rad) -> np.ndarray:
        """Vectorised :meth:`value`: arrays of equal length in, (M,) floats out."""
        i, j, k = self.index(np.asarray(n3d), np.asarray(direction), np.asarray(dtheta_rad))
        return self._values[i, j, k]

    def best_value(self, n3d: float) -> float:
        """max over actions of Q(s, a) for the state of ``n3d``."""
        return float(self._values[n3d_bin(n3d)].max())

    # -- construction
    @classmethod
    def from_reward_prior(cls, reward: PaperReward | None = None) -> "QTable":
        """A PRIOR, not a learned table: each entry is the immediate reward of a
        non-failing step (``Phi = 0``) at the bin centre, under :class:`PaperReward`.

        With the paper's weights the prior lies in [-13, 0) and a threshold of -10
        accepts a step iff roughly ``N3D >= 6 * dtheta_deg``.  Use it for examples
        and tests until a trained table ships; it knows nothing of SLAM failures.
        """
        r = reward or PaperReward()
        n = n3d_bin_centres()[:, None, None]
        th = np.degrees(dtheta_bin_centres_rad())[None, None, :]
        v = np.broadcast_to(r.reward(n, th, 0.0), SHAPE)
        return cls(v, provenance="reward_prior (not learned): immediate PaperReward of a non-failing step")

    @classmethod
    def constant(cls, value: float, provenance: str = "constant") -> "QTable":
        return cls(np.full(SHAPE, float(value)), provenance=provenance)

    # -- files
    def save(self, path) -> Path:
        """Write a ``.npz`` with the values and the discretisation metadata."""
        p = Path(path)
        if p.suffix != ".npz":
            p = p.with_suffix(p.suffix + ".npz") if p.suffix else p.with_suffix(".npz")
        np.savez(
            p,
            values=self._values,
            version=np.array(FILE_VERSION),
            bins=np.array(SHAPE),
            n3d_range=np.array([0.0, N3D_MAX]),
            dtheta_range_rad=np.array([0.0, DTHETA_MAX_RAD]),
            provenance=np.array(self.provenance),
        )
        return p

    @classmethod
    def load(cls, path) -> "QTable":
        p = Path(path)
        try:
            with np.load(p, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except FileNotFoundError as e:
            raise QTableError(f"{p}: no such Q table file") from e
        except (OSError, ValueError) as e:
            raise QTableError(f"{p}: not a readable .npz Q table ({e}); save tables with QTable.save") from e
        need = {"values", "version", "bins", "n3d_range", "dtheta_range_rad"}
        missing = sorted(need - data.keys())
        if missing:
            raise QTableError(f"{p}: missing keys {missing}; expected {sorted(need)} (write the file with QTable.save)")
        if int(data["version"]) != FILE_VERSION:
            raise QTableError(f"{p}: file version {int(data['version'])} is not supported (expected {FILE_VERSION})")
        if tuple(int(b) for b in np.asarray(data["bins"]).reshape(-1)) != SHAPE:
            raise QTableError(f"{p}: bins {tuple(np.asarray(data['bins']).tolist())} differ from the paper's {SHAPE}")
        if not (np.allclose(data["n3d_range"], [0.0, N3D_MAX]) and np.allclose(data["dtheta_range_rad"], [0.0, DTHETA_MAX_RAD])):
            raise QTableError(f"{p}: ranges differ from N3D [0, {N3D_MAX}] and dtheta [0, 30 deg]")
        prov = str(data["provenance"]) if "provenance" in data else "unspecified"
        return cls(data["values"], provenance=prov)

    def __repr__(self) -> str:
        v = self._values
        return f"QTable(shape={SHAPE}, min={v.min():.3g}, max={v.max():.3g}, provenance={self.provenance!r})"

    def __eq__(self, other: object) -> bool:
        return isinstance(other, QTable) and np.array_equal(self._values, other._values)

    __hash__ = None  # type: ignore[assignment]


def q_update(
    table: QTable,
    s: int,
    a: tuple[int, int],
    r: float,
    s_next: int,
    alpha: float,
    gamma: float,
    terminal: bool,
    *,
    next_value: float | None = None,
) -> QTable:
    """One Q-learning step (paper Eq. 1), returning a new table.

    ``Q(s,a) <- Q(s,a) + alpha * (r + gamma * max_a' Q(s', a') - Q(s,a))``;
    the bootstrap term is dropped when ``terminal`` (SLAM failed: the episode
    ends).  ``s``/``s_next`` are N3D bin indices, ``a`` = (direction_index,
    dtheta_bin).  Use :func:`QTable.index` to get them from raw features.

    ``next_value``: the bootstrap ``max_a' Q(s', a')`` computed by the caller,
    used instead of the maximum over row ``s_next``.  N3D is the overlap
    between the current and the NEXT pose, so each next action has its own
    state bin: the exact bootstrap is ``max_a' Q(bin(N3D'(a')), a')`` over the
    actions available there (:meth:`splam_filter.learning.actions.ActionSet.q_values`).
    """
    if not (0.0 < alpha <= 1.0):
        raise ConfigError(f"alpha must be in (0, 1], got {alpha}")
    if not (0.0 <= gamma <= 1.0):
        raise ConfigError(f"gamma must be in [0, 1], got {gamma}")
    if not math.isfinite(r):
        raise QTableError(f"reward must be finite, got {r}")
    if next_value is not None and not math.isfinite(next_value):
        raise QTableError(f"next_value must be finite, got {next_value}")
    j, k = a
    for name, v, hi in (("s", s, N3D_BINS), ("s_next", s_next, N3D_BINS), ("direction_index", j, N_DIRECTIONS), ("dtheta_bin", k, DTHETA_BINS)):
        if not (0 <= int(v) < hi):
            raise QTableError(f"{name} index {v} out of range [0, {hi})")
    v = table.array.copy()
    bootstrap = float(v[int(s_next)].max()) if next_value is None else float(next_value)
    target = r if terminal else r + gamma * bootstrap
    v[int(s), int(j), int(k)] += alpha * (target - v[int(s), int(j), int(k)])
    return QTable(v, provenance=table.provenance)
