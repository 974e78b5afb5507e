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

The N3D range: the paper's 0-600 is for a 640x480 camera.  A table may use
another upper edge (``QTable(..., n3d_max=300.0)``: still 20 bins) to match
the N3D distribution of a smaller camera; the table's own binning is
:meth:`QTable.state_bin` / :meth:`QTable.indices` (the module functions and
the static :meth:`QTable.index` are the paper's 0-600).

A table is an artifact (:meth:`QTable.save` / :meth:`QTable.load`): one
``.npz`` holding arrays only (``values``, ``visits``, ``version``,
``metadata_json`` -- a JSON document as a unicode array; read with
``allow_pickle=False``).  The metadata (:data:`METADATA_FIELDS`) records the
bins, the N3D configuration and camera profile the table was trained with,
the reward weights, alpha, gamma, terminal handling, training policy, SLAM
backend, map, seed, schedule, visit-count shape, file version and the
calibrated threshold per SLAM backend.  Loading checks all of it.  Optional
(:data:`OPTIONAL_METADATA_FIELDS`): ``threshold_provenance`` -- per backend, where
its threshold comes from (transitions, steps, failures, rule, confusion) --, ``smoothing`` and
``variant_choice`` (a shipped table that is the monotone projection of the learned one says so, and why).

Visit counts (``QTable.visits``): how many Q updates each cell received
(None: unknown, e.g. the reward prior or a hand-made table -- every cell is
then taken at face value).  :func:`q_update` counts.  How a scorer treats a
cell that was never visited: :func:`fallback_values` and
:class:`~splam_filter.core.scorers.QTableScorer`.

Imports numpy only.
"""

from __future__ import annotations

import math
import json
from dataclasses import asdict, dataclass, is_dataclass
from enum import Enum
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from splam_filter.core.errors import ConfigError, QTableError
from splam_filter.core.types import Direction

N3D_BINS = 20
N3D_MAX = 600.0
DTHETA_BINS = 20
DTHETA_MAX_RAD = math.radians(30.0)
N_DIRECTIONS = 2
SHAPE = (N3D_BINS, N_DIRECTIONS, DTHETA_BINS)
FILE_VERSION = 2
LEGACY_FILE_VERSIONS = (1,)  # read (no visit counts, no metadata), never written

_N3D_BIN_WIDTH = N3D_MAX / N3D_BINS
_DTHETA_BIN_WIDTH_RAD = DTHETA_MAX_RAD / DTHETA_BINS


# The discretisation, in ONE place.  Every caller bins through these: the checked public functions below
# (the learner, offline Q-learning, calibration), QTable.indices / QTable.cells (arrays) and QTable.cell (one
# step, the filter's safe path).  Each bin is one expression, written once for arrays and once for a Python
# float -- the same IEEE operations in the same order, so bit-identical (tests check every edge); the scalar
# form exists because numpy on one element made QTableScorer's single-step call 7x slower (8 -> 56 us) and
# the filter's whole safe path 1.3x slower.
def _direction_cells(d: np.ndarray) -> np.ndarray:
    """(M,) direction index of +-1 entries: 0 forward, 1 backward."""
    return (d == -1).astype(np.intp)


def _n3d_cells(a, width: float):
    """N3D bin of finite values >= 0: ``floor(a / width)``, the last bin for ``a >= 20 * width``."""
    return np.minimum(np.floor(a / width), N3D_BINS - 1).astype(np.intp)


def _n3d_cell(a: float, width: float) -> int:
    """:func:`_n3d_cells` of one Python float."""
    return min(math.floor(a / width), N3D_BINS - 1)


def _dtheta_cells(a):
    """|dtheta| bin of finite values: ``floor(|a| / 1.5 deg + 1e-9)``, the last bin beyond 30 deg.

    The tiny epsilon puts exact bin edges computed in degrees (e.g. 1.5 deg) in the upper bin.
    """
    return np.minimum(np.floor(np.abs(a) / _DTHETA_BIN_WIDTH_RAD + 1e-9), DTHETA_BINS - 1).astype(np.intp)


def _dtheta_cell(a: float) -> int:
    """:func:`_dtheta_cells` of one Python float."""
    return min(math.floor(abs(a) / _DTHETA_BIN_WIDTH_RAD + 1e-9), DTHETA_BINS - 1)


def _n3d_width(n3d_max: float) -> float:
    return _N3D_BIN_WIDTH if n3d_max == N3D_MAX else float(n3d_max) / N3D_BINS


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
    return _direction_cells(d)


def n3d_bin(n3d, n3d_max: float = N3D_MAX) -> np.ndarray | int:
    """State bin of N3D: ``n3d_max / 20`` points per bin (paper: 30); ``>= n3d_max`` clips to bin 19, < 0 is an error."""
    a = np.asarray(n3d, dtype=float)
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise QTableError(f"N3D must be finite and >= 0, got {n3d!r}")
    b = _n3d_cells(a, _n3d_width(n3d_max))
    return int(b) if b.ndim == 0 else b


def dtheta_bin(dtheta_rad) -> np.ndarray | int:
    """Action bin of |heading change| (1.5 deg per bin; > 30 deg clips to bin 19; sign ignored)."""
    a = np.asarray(dtheta_rad, dtype=float)
    if not np.all(np.isfinite(a)):
        raise QTableError(f"heading change must be finite, got {dtheta_rad!r}")
    b = _dtheta_cells(a)
    return int(b) if b.ndim == 0 else b


def n3d_bin_centres(n3d_max: float = N3D_MAX) -> np.ndarray:
    return (np.arange(N3D_BINS) + 0.5) * (float(n3d_max) / N3D_BINS)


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


# ------------------------------------------------------------------- metadata
#: every field a saved table's metadata must have (values may be null where unknown: e.g. ``alpha`` of a prior)
METADATA_FIELDS = (
    "version", "bins", "n3d_config", "camera_profile", "reward", "alpha", "gamma", "terminal", "policy",
    "slam_backend", "map", "seed", "schedule", "episodes", "visits_shape", "thresholds", "provenance",
)


#: fields a table may have but need not (older files lack them): ``threshold_provenance`` maps a backend to where
#: its calibrated threshold comes from (merged per backend by :meth:`QTable.with_metadata`, as ``thresholds``);
#: ``smoothing``: the shape constraint applied after learning (:mod:`splam_filter.learning.smoothing`);
#: ``variant_choice``: which of the raw / smoothed tables was shipped and by what rule (``scripts/learning_report.py``)
OPTIONAL_METADATA_FIELDS = ("threshold_provenance", "smoothing", "variant_choice")


def _jsonable(x: Any) -> Any:
    """Dataclasses, enums, numpy scalars/arrays and tuples as plain JSON values."""
    if is_dataclass(x) and not isinstance(x, type):
        return {k: _jsonable(v) for k, v in asdict(x).items()}
    if isinstance(x, Enum):
        return _jsonable(x.value)
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    return x


def camera_profile_dict(camera: Any, name: str | None = None) -> dict[str, Any]:
    """The camera profile a table records: ``name`` and the intrinsics (image size, focal lengths, principal point)."""
    keys = ("width_px", "height_px", "fx", "fy", "cx", "cy")
    out: dict[str, Any] = {"name": name}
    for k in keys:
        v = getattr(camera, k, None)
        if v is None:
            raise ConfigError(f"camera_profile_dict needs a CameraModel-like object with {keys}, got {type(camera).__name__}")
        out[k] = float(v) if k not in ("width_px", "height_px") else int(v)
    return out


def default_metadata(n3d_max: float = N3D_MAX) -> dict[str, Any]:
    """Metadata of a table nobody described: the bins, the paper's reward, everything else unknown (null)."""
    return {
        "version": FILE_VERSION,
        "bins": {"shape": list(SHAPE), "n3d_max": float(n3d_max), "dtheta_max_deg": 30.0,
                 "layout": "values[n3d_bin, direction_index (0 forward, 1 backward), dtheta_bin]"},
        "n3d_config": None,  # a dict of core.features.N3DConfig's fields, or null (unknown: not checked)
        "camera_profile": None,  # camera_profile_dict(...), or null (unknown: not checked)
        "reward": _jsonable(PaperReward()),
        "alpha": None, "gamma": None, "terminal": None, "policy": None, "slam_backend": None, "map": None,
        "seed": None, "schedule": None, "episodes": 0, "visits_shape": None, "thresholds": {}, "provenance": None,
    }


# ------------------------------------------------------------------- table
class QTable:
    """A (20, 2, 20) table of Q values: ``values[n3d_bin, direction_index, dtheta_bin]``.

    ``provenance`` says where the values came from (``"learned: ..."``,
    ``"reward_prior (not learned)"``); it is saved with the table.  The arrays
    (:attr:`array`, :attr:`visits`) are read-only; :func:`q_update` returns a
    new table.  ``visits``: (20, 2, 20) non-negative integer update counts, or
    None (unknown).  ``metadata``: the artifact's description (module
    docstring, :data:`METADATA_FIELDS`); missing fields are filled from
    :func:`default_metadata`.  ``n3d_max``: upper edge of the N3D range
    (paper: 600); taken from ``metadata["bins"]["n3d_max"]`` when not given.
    """

    __slots__ = ("_values", "_visits", "_metadata", "provenance", "n3d_max")

    def __init__(self, values, *, provenance: str = "unspecified", visits=None,
                 metadata: Mapping[str, Any] | None = None, n3d_max: float | None = None) -> None:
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
        self._visits = None if visits is None else _check_visits(visits)
        meta = default_metadata()
        if metadata is not None:
            if not isinstance(metadata, Mapping):
                raise QTableError(f"Q table metadata must be a mapping, got {type(metadata).__name__}")
            meta.update(_jsonable(dict(metadata)))
        if n3d_max is None:
            n3d_max = (meta.get("bins") or {}).get("n3d_max", N3D_MAX)
        if not (isinstance(n3d_max, (int, float)) and math.isfinite(n3d_max) and n3d_max > 0):
            raise QTableError(f"n3d_max (upper edge of the N3D range) must be a finite number > 0, got {n3d_max!r}")
        self.n3d_max = float(n3d_max)
        meta["bins"] = {**(meta.get("bins") or {}), "shape": list(SHAPE), "n3d_max": self.n3d_max, "dtheta_max_deg": 30.0}
        meta["visits_shape"] = None if self._visits is None else list(SHAPE)
        meta["provenance"] = str(provenance)
        meta["version"] = FILE_VERSION
        self._metadata = meta
        self.provenance = str(provenance)

    @property
    def array(self) -> np.ndarray:
        """The read-only (20, 2, 20) array ``[n3d_bin, direction_index, dtheta_bin]``."""
        return self._values

    @property
    def visits(self) -> np.ndarray | None:
        """Read-only (20, 2, 20) int64 update counts per cell, or None (not recorded)."""
        return self._visits

    @property
    def metadata(self) -> dict[str, Any]:
        """A copy of the metadata (JSON values)."""
        return json.loads(json.dumps(self._metadata))

    def threshold(self, backend: str) -> float:
        """The calibrated threshold recorded for SLAM ``backend`` (``metadata["thresholds"]``)."""
        th = self._metadata.get("thresholds") or {}
        if backend not in th or th[backend] is None:
            raise QTableError(f"this Q table has no calibrated threshold for backend {backend!r} (has: {sorted(th)}); "
                              "choose one with splam_filter.learning.calibration.choose_threshold on labelled "
                              "transitions of that backend and record it with QTable.with_metadata(thresholds=...)")
        return float(th[backend])

    def with_metadata(self, **fields: Any) -> "QTable":
        """A copy with metadata fields replaced (``thresholds`` and ``threshold_provenance`` merge per backend)."""
        unknown = sorted(set(fields) - set(METADATA_FIELDS) - set(OPTIONAL_METADATA_FIELDS))
        if unknown:
            raise QTableError(f"unknown metadata fields {unknown}; known: {list(METADATA_FIELDS + OPTIONAL_METADATA_FIELDS)}")
        meta = dict(self._metadata)
        for merged in ("thresholds", "threshold_provenance"):
            if merged in fields:
                fields = {**fields, merged: {**(meta.get(merged) or {}), **dict(fields[merged] or {})}}
        meta.update(fields)
        prov = str(fields.get("provenance", self.provenance))
        return QTable(self._values, provenance=prov, visits=self._visits, metadata=meta, n3d_max=self.n3d_max)

    def replace(self, values=None, *, visits: Any = "keep", provenance: str | None = None) -> "QTable":
        """A copy with new values and/or visit counts (metadata kept)."""
        keep = isinstance(visits, str) and visits == "keep"
        if provenance is None and isinstance(values, np.ndarray) and values.shape == SHAPE and (
                keep or (isinstance(visits, np.ndarray) and visits.shape == SHAPE and visits.dtype == np.int64)):
            return self._derived(values, self._visits if keep else visits)
        return QTable(self._values if values is None else values, provenance=self.provenance if provenance is None else provenance,
                      visits=self._visits if keep else visits, metadata=self._metadata, n3d_max=self.n3d_max)

    def _derived(self, values: np.ndarray, visits: np.ndarray | None) -> "QTable":
        """The hot path of :func:`q_update`: same metadata (shared: it is never mutated in place), arrays
        checked for finiteness and sign only."""
        v = np.array(values, dtype=float)
        if not np.isfinite(v).all():
            return QTable(v, provenance=self.provenance, visits=visits, metadata=self._metadata, n3d_max=self.n3d_max)
        v.setflags(write=False)
        if visits is not None and visits is not self._visits:
            if (visits < 0).any():
                raise QTableError("visit counts must be >= 0")
            visits = visits.copy()
            visits.setflags(write=False)
        t = object.__new__(QTable)
        t._values, t._visits, t.provenance, t.n3d_max = v, visits, self.provenance, self.n3d_max
        meta = self._metadata
        if (meta["visits_shape"] is None) != (visits is None):
            meta = {**meta, "visits_shape": None if visits is None else list(SHAPE)}
        t._metadata = meta
        return t

    # -- indexing
    @staticmethod
    def index(n3d, direction, dtheta_rad):
        """(n3d_bin, direction_index, dtheta_bin) with the PAPER's N3D range (0-600), vectorised over arrays.
        A table with another range: :meth:`indices`."""
        return n3d_bin(n3d), direction_index(direction), dtheta_bin(dtheta_rad)

    def state_bin(self, n3d) -> np.ndarray | int:
        """N3D bin with this table's range (``n3d_max``)."""
        return n3d_bin(n3d, self.n3d_max)

    def indices(self, n3d, direction, dtheta_rad):
        """(n3d_bin, direction_index, dtheta_bin) with this table's N3D range, vectorised over arrays."""
        return n3d_bin(n3d, self.n3d_max), direction_index(direction), dtheta_bin(dtheta_rad)

    def cells(self, n3d: np.ndarray, direction: np.ndarray, dtheta_rad: np.ndarray):
        """(n3d_bin, direction_index, dtheta_bin) index arrays of arrays ALREADY CHECKED -- N3D finite and
        >= 0, directions +-1, heading changes finite -- as a :class:`~splam_filter.core.steps.StepBatch`
        guarantees (what :class:`~splam_filter.core.scorers.QTableScorer` calls; no checks, the arithmetic
        of :meth:`indices`)."""
        return _n3d_cells(n3d, _n3d_width(self.n3d_max)), _direction_cells(direction), _dtheta_cells(dtheta_rad)

    def cell(self, n3d: float, direction: int, dtheta_rad: float) -> tuple[int, int, int]:
        """:meth:`cells` of one step given as Python numbers (already checked likewise)."""
        return _n3d_cell(n3d, _n3d_width(self.n3d_max)), 1 if direction == -1 else 0, _dtheta_cell(dtheta_rad)

    def value(self, n3d: float, direction, dtheta_rad: float) -> float:
        i, j, k = self.indices(n3d, direction, dtheta_rad)
        return float(self._values[i, j, k])

    def values(self, n3d, direction, dtheta_rad) -> np.ndarray:
        """Vectorised :meth:`value`: arrays of equal length in, (M,) floats out."""
        i, j, k = self.indices(np.asarray(n3d), np.asarray(direction), np.asarray(dtheta_rad))
        return self._values[i, j, k]

    def best_value(self, n3d: float) -> float:
        """max over actions of Q(s, a) for the state of ``n3d``."""
        return float(self._values[self.state_bin(n3d)].max())

    # -- construction
    @classmethod
    def from_reward_prior(cls, reward: PaperReward | None = None, *, n3d_max: float = N3D_MAX) -> "QTable":
        """A PRIOR, not a learned table: each entry is the immediate reward of a
        non-failing step (``Phi = 0``) at the bin centre, under :class:`PaperReward`.

        With the paper's weights the prior lies in [-13, 0) and a threshold of -10
        accepts a step iff roughly ``N3D >= 6 * dtheta_deg``.  Use it for examples
        and tests until a trained table ships; it knows nothing of SLAM failures.
        """
        r = reward or PaperReward()
        n = n3d_bin_centres(n3d_max)[:, None, None]
        th = np.degrees(dtheta_bin_centres_rad())[None, None, :]
        v = np.broadcast_to(r.reward(n, th, 0.0), SHAPE)
        return cls(v, provenance="reward_prior (not learned): immediate PaperReward of a non-failing step",
                   metadata={"reward": _jsonable(r), "policy": "none (prior)"}, n3d_max=n3d_max)

    @classmethod
    def constant(cls, value: float, provenance: str = "constant", *, visits=None,
                 metadata: Mapping[str, Any] | None = None, n3d_max: float = N3D_MAX) -> "QTable":
        return cls(np.full(SHAPE, float(value)), provenance=provenance, visits=visits, metadata=metadata, n3d_max=n3d_max)

    # -- files
    def save(self, path) -> Path:
        """Write one ``.npz`` (arrays only): ``values``, ``visits`` (if recorded), ``version`` and ``metadata_json``."""
        p = Path(path)
        if p.suffix != ".npz":
            p = p.with_suffix(p.suffix + ".npz") if p.suffix else p.with_suffix(".npz")
        p.parent.mkdir(parents=True, exist_ok=True)
        arrays = {"values": self._values, "version": np.array(FILE_VERSION),
                  "metadata_json": np.array(json.dumps(self._metadata, sort_keys=True))}
        if self._visits is not None:
            arrays["visits"] = self._visits
        tmp = p.with_name(p.name + ".tmp.npz")  # write then rename: a reader never sees half a table
        np.savez(tmp, **arrays)
        tmp.replace(p)
        return p

    @classmethod
    def load(cls, path) -> "QTable":
        """Read a table written by :meth:`save`; every problem is a :class:`QTableError` naming it and the fix."""
        p = Path(path)
        fix = "write tables with QTable.save (or re-run the training that produced it)"
        try:
            with np.load(p, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except FileNotFoundError as e:
            raise QTableError(f"{p}: no such Q table file") from e
        except (OSError, ValueError, EOFError) as e:
            raise QTableError(f"{p}: not a readable .npz Q table ({e}); {fix}") from e
        if not isinstance(data, dict) or "values" not in data or "version" not in data:
            missing = sorted({"values", "version", "metadata_json"} - set(data))
            raise QTableError(f"{p}: not a Q table file: missing keys {missing}; {fix}")
        try:
            version = int(data["version"])
        except (TypeError, ValueError) as e:
            raise QTableError(f"{p}: 'version' is not an integer; {fix}") from e
        if version in LEGACY_FILE_VERSIONS:
            return cls._load_v1(p, data)
        if version != FILE_VERSION:
            raise QTableError(f"{p}: file version {version} is not supported (this library reads {FILE_VERSION} and "
                              f"{list(LEGACY_FILE_VERSIONS)}); {fix}")
        if "metadata_json" not in data:
            raise QTableError(f"{p}: missing keys ['metadata_json'] (the table's metadata); {fix}")
        try:
            meta = json.loads(str(data["metadata_json"]))
        except json.JSONDecodeError as e:
            raise QTableError(f"{p}: metadata_json is not valid JSON ({e}); {fix}") from e
        if not isinstance(meta, dict):
            raise QTableError(f"{p}: metadata_json must be a JSON object; {fix}")
        missing = [f for f in METADATA_FIELDS if f not in meta]
        if missing:
            raise QTableError(f"{p}: metadata is missing field(s) {missing}; add them (null where unknown) or re-save "
                              "the table with QTable.save, which writes every field")
        bins = meta["bins"]
        if not isinstance(bins, dict) or [int(b) for b in bins.get("shape", [])] != list(SHAPE):
            raise QTableError(f"{p}: metadata bins {bins!r} differ from this library's {SHAPE} "
                              "(n3d_bin, direction, dtheta_bin); the table was made for another discretisation")
        if not math.isclose(float(bins.get("dtheta_max_deg", 30.0)), 30.0):
            raise QTableError(f"{p}: metadata bins: |dtheta| range 0-{bins.get('dtheta_max_deg')} deg differs from 0-30 deg")
        values = np.asarray(data["values"])
        if values.shape != SHAPE:
            raise QTableError(f"{p}: values have shape {values.shape}, expected {SHAPE} (n3d_bin, direction, dtheta_bin); {fix}")
        visits = data.get("visits")
        if (visits is None) != (meta["visits_shape"] is None):
            raise QTableError(f"{p}: metadata visits_shape {meta['visits_shape']!r} but the file "
                              f"{'has no' if visits is None else 'has a'} 'visits' array; {fix}")
        try:
            t = cls(values, provenance=str(meta.get("provenance") or "unspecified"), visits=visits, metadata=meta,
                    n3d_max=float(bins.get("n3d_max", N3D_MAX)))
        except QTableError as e:
            raise QTableError(f"{p}: {e}") from e
        return t

    @classmethod
    def _load_v1(cls, p: Path, data: dict) -> "QTable":
        need = {"values", "version", "bins", "n3d_range", "dtheta_range_rad"}
        missing = sorted(need - data.keys())
        if missing:
            raise QTableError(f"{p}: missing keys {missing}; expected {sorted(need)} (write the file with QTable.save)")
        if tuple(int(b) for b in np.asarray(data["bins"]).reshape(-1)) != SHAPE:
            raise QTableError(f"{p}: bins {tuple(np.asarray(data['bins']).tolist())} differ from the paper's {SHAPE}")
        if not (np.allclose(data["n3d_range"], [0.0, N3D_MAX]) and np.allclose(data["dtheta_range_rad"], [0.0, DTHETA_MAX_RAD])):
            raise QTableError(f"{p}: ranges differ from N3D [0, {N3D_MAX}] and dtheta [0, 30 deg]")
        prov = str(data["provenance"]) if "provenance" in data else "unspecified"
        try:
            return cls(data["values"], provenance=prov)
        except QTableError as e:
            raise QTableError(f"{p}: {e}") from e

    def __repr__(self) -> str:
        v = self._values
        vis = "" if self._visits is None else f", visited={int((self._visits > 0).sum())}/{v.size}"
        return f"QTable(shape={SHAPE}, min={v.min():.3g}, max={v.max():.3g}{vis}, provenance={self.provenance!r})"

    def __eq__(self, other: object) -> bool:
        """Equal values and equal visit counts (metadata is description, not compared)."""
        if not isinstance(other, QTable) or not np.array_equal(self._values, other._values):
            return False
        a, b = self._visits, other._visits
        return (a is None and b is None) or (a is not None and b is not None and np.array_equal(a, b))

    __hash__ = None  # type: ignore[assignment]


def _check_visits(visits) -> np.ndarray:
    try:
        a = np.asarray(visits)
    except (TypeError, ValueError) as e:
        raise QTableError(f"visit counts must be an integer array of shape {SHAPE}: {e}") from e
    if a.shape != SHAPE:
        raise QTableError(f"visit counts must have shape {SHAPE} (like the values), got {a.shape}")
    if a.dtype.kind == "f":
        if not np.all(np.isfinite(a)) or np.any(a != np.round(a)):
            raise QTableError("visit counts must be whole numbers (no NaN, no fractions)")
    elif a.dtype.kind not in "iu":
        raise QTableError(f"visit counts must be integers, got dtype {a.dtype}")
    if np.any(a < 0):
        raise QTableError("visit counts must be >= 0")
    out = a.astype(np.int64, copy=True)
    out.setflags(write=False)
    return out


# ------------------------------------------------------------------- unvisited cells
class UnvisitedRule(Enum):
    """How a scorer values a cell with fewer than ``min_visits`` recorded updates (:func:`fallback_values`).

    * ``DOMINATED`` (default): the best value among the VISITED cells of the
      same direction that are at least as risky -- |dtheta| bin >= the cell's and
      N3D bin <= the cell's -- and ``unvisited_score`` (default -inf: vetoed) when
      there is none.  Why: Eq. 2 rewards overlap and penalises turning, and
      the paper (and our random walks) find failures rising with |dtheta| and
      falling with N3D, so a motion with fewer common points and more
      turning is no safer; its learned value is a lower bound, and the largest
      of these bounds is the least pessimistic value the data supports.  The
      cell is never scored above what was measured for a worse motion, and a
      cell with nothing measured below it is not trusted at all.
    * ``VETO``: ``unvisited_score`` (default -inf) for every unvisited cell.
    * ``PRIOR``: the reward prior of a non-failing step at the bin centre
      (:meth:`QTable.from_reward_prior`).  OPTIMISTIC: it assumes the step does
      not fail and ignores the discounted future, so it usually ranks an
      unvisited cell above learned safe ones; for comparison only.
    * ``RAW``: the stored value (the training's initial value, 0 by default:
      optimistic, passes any negative threshold).  The old behaviour.

    A table without visit counts (``visits is None``) is taken at face value
    whatever the rule.
    """

    DOMINATED = "dominated"
    VETO = "veto"
    PRIOR = "prior"
    RAW = "raw"


def fallback_values(table: QTable, rule: UnvisitedRule = UnvisitedRule.DOMINATED, *, min_visits: int = 1,
                    unvisited_score: float = -math.inf) -> np.ndarray:
    """(20, 2, 20) values with every cell visited fewer than ``min_visits`` times replaced per ``rule``
    (:class:`UnvisitedRule`).  May contain ``-inf`` (``unvisited_score``).  A new writable array."""
    if not isinstance(rule, UnvisitedRule):
        raise ConfigError(f"rule must be an UnvisitedRule, got {rule!r}")
    if isinstance(min_visits, bool) or not isinstance(min_visits, (int, np.integer)) or min_visits < 1:
        raise ConfigError(f"min_visits must be an integer >= 1, got {min_visits!r}")
    if math.isnan(unvisited_score) or unvisited_score == math.inf:
        raise ConfigError(f"unvisited_score must be a number < +inf (default -inf), got {unvisited_score!r}")
    v = table.array.astype(float, copy=True)
    if table.visits is None or rule is UnvisitedRule.RAW:
        return v
    seen = table.visits >= int(min_visits)
    if rule is UnvisitedRule.VETO:
        v[~seen] = unvisited_score
    elif rule is UnvisitedRule.PRIOR:
        v[~seen] = QTable.from_reward_prior(n3d_max=table.n3d_max).array[~seen]
    else:  # DOMINATED: max over i' <= i (fewer points) and k' >= k (more turning) of the visited values
        known = np.where(seen, v, -np.inf)
        m = np.maximum.accumulate(known, axis=0)
        m = np.maximum.accumulate(m[:, :, ::-1], axis=2)[:, :, ::-1]
        m[np.isneginf(m)] = unvisited_score
        v[~seen] = m[~seen]
    return v


# ------------------------------------------------------------------- the update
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
    terminal_value: float = 0.0,
) -> QTable:
    """One Q-learning step (paper Eq. 1), returning a new table (its visit count of the cell + 1).

    ``Q(s,a) <- Q(s,a) + alpha * (r + gamma * max_a' Q(s', a') - Q(s,a))``;
    when ``terminal`` (SLAM failed) the bootstrap is ``terminal_value``
    instead: 0 (the default) ends the return there, the paper's episode end;
    ``V_abs = c / (1 - gamma)`` is an absorbing failure state that keeps
    paying ``c`` per step, i.e. a failure penalty that accounts for the lost
    future (:class:`splam_filter.learning.train.TerminalMode`).
    ``s``/``s_next`` are N3D bin indices, ``a`` = (direction_index,
    dtheta_bin).  Use :meth:`QTable.indices` to get them from raw features.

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
    if not math.isfinite(terminal_value):
        raise QTableError(f"terminal_value must be finite, got {terminal_value}")
    j, k = a
    for name, v, hi in (("s", s, N3D_BINS), ("s_next", s_next, N3D_BINS), ("direction_index", j, N_DIRECTIONS), ("dtheta_bin", k, DTHETA_BINS)):
        if not (0 <= int(v) < hi):
            raise QTableError(f"{name} index {v} out of range [0, {hi})")
    v = table.array.copy()
    if terminal:
        target = r + gamma * float(terminal_value) if terminal_value else r
    else:
        bootstrap = float(v[int(s_next)].max()) if next_value is None else float(next_value)
        target = r + gamma * bootstrap
    v[int(s), int(j), int(k)] += alpha * (target - v[int(s), int(j), int(k)])
    visits = np.zeros(SHAPE, dtype=np.int64) if table.visits is None else table.visits.copy()
    visits[int(s), int(j), int(k)] += 1
    return table.replace(v, visits=visits)
