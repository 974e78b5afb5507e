"""Shape constraints for a learned Q table: the monotone projection.

Why.  A tabular Q table over (N3D bin, direction, |dtheta| bin) has 800 cells;
a few thousand logged random-walk steps visit most of them a handful of times,
so each cell's value is mostly noise, and a cell visited once by a lucky (or
unlucky) step can pass or fail a threshold on its own.  The physics says more
than the raw table does: with everything else fixed, MORE predicted common map
points cannot make a step more dangerous, and (within the paper's 0-30 deg) a
LARGER heading change cannot make it safer.  The authors' released tables obey
both (they are exactly affine in the bins).

What.  :func:`monotone_projection` returns the table closest to the learned one
in visit-weighted least squares, per direction, among the tables that are
non-decreasing along N3D and non-increasing along |dtheta| -- a 2-D isotonic
regression, solved with Dykstra's alternating projections over the two 1-D
isotonic problems (each one exact, by pool-adjacent-violators).  Weights are
the visit counts, so a cell visited 20 times moves little and an unvisited
cell (weight ``unvisited_weight``, tiny) takes the value its visited
neighbours force on it: unvisited cells are filled from data, never left at the
optimistic initial value.  It keeps the tabular form (the filter, the artifact
and the threshold rule are unchanged) and spends the table's freedom only where
the data contradict neither constraint.

It is a choice, not a given: :mod:`scripts/learning_report` scores the raw and
the projected table side by side on held-out episodes, and the shipped table
uses whichever the CALIBRATION part prefers (never the test part).

Imports numpy only.
"""

from __future__ import annotations

import numpy as np

from splam_filter.core.errors import ConfigError
from splam_filter.core.qtable import SHAPE, QTable


def isotonic_1d(y: np.ndarray, w: np.ndarray, *, increasing: bool = True) -> np.ndarray:
    """Weighted least-squares isotonic fit of ``y`` (pool-adjacent-violators); weights > 0."""
    y = np.asarray(y, dtype=float)
    w = np.asarray(w, dtype=float)
    if y.ndim != 1 or y.shape != w.shape:
        raise ConfigError(f"isotonic_1d needs 1-D y and w of one shape, got {y.shape} and {w.shape}")
    if np.any(~np.isfinite(y)) or np.any(~(w > 0)):
        raise ConfigError("isotonic_1d needs finite values and weights > 0")
    if not increasing:
        return -isotonic_1d(-y, w, increasing=True)
    vals: list[float] = []
    wts: list[float] = []
    lens: list[int] = []
    for yi, wi in zip(y, w):
        vals.append(float(yi))
        wts.append(float(wi))
        lens.append(1)
        while len(vals) > 1 and vals[-2] > vals[-1]:
            v2, w2, l2 = vals.pop(), wts.pop(), lens.pop()
            v1, w1, l1 = vals.pop(), wts.pop(), lens.pop()
            wsum = w1 + w2
            vals.append((v1 * w1 + v2 * w2) / wsum)
            wts.append(wsum)
            lens.append(l1 + l2)
    return np.repeat(np.array(vals), np.array(lens))


def _project_2d(y: np.ndarray, w: np.ndarray, iterations: int, tol: float) -> np.ndarray:
    """Dykstra over {non-decreasing along axis 0} and {non-increasing along axis 1} of a 2-D array."""
    x = y.copy()
    p = np.zeros_like(y)
    q = np.zeros_like(y)
    for _ in range(iterations):
        z = x + p
        a = np.stack([isotonic_1d(z[:, j], w[:, j], increasing=True) for j in range(z.shape[1])], axis=1)
        p = z - a
        z = a + q
        b = np.stack([isotonic_1d(z[i, :], w[i, :], increasing=False) for i in range(z.shape[0])], axis=0)
        q = z - b
        change = float(np.max(np.abs(b - x)))
        x = b
        if change < tol:
            break
    return x


def is_monotone(values: np.ndarray, *, atol: float = 1e-6) -> bool:
    """True when every direction's slice is non-decreasing along N3D and non-increasing along |dtheta|."""
    v = np.asarray(values, dtype=float)
    return bool(np.all(np.diff(v, axis=0) >= -atol) and np.all(np.diff(v, axis=2) <= atol))


def monotone_projection(table: QTable, *, unvisited_weight: float = 1e-3, iterations: int = 500,
                        tol: float = 1e-9) -> QTable:
    """The visit-weighted monotone projection of ``table`` (module docstring); needs visit counts.

    The result keeps ``table``'s visits and metadata and records ``smoothing`` in the metadata.  Dykstra's
    iterates are within ``tol`` of feasible when it stops; the last step is an exact projection onto the
    |dtheta| constraint, and a final pass of both 1-D fits removes what is left (checked by
    :func:`is_monotone` in the tests)."""
    if table.visits is None:
        raise ConfigError("monotone_projection weights cells by their visit counts; this table records none "
                          "(train it with splam_filter.learning, which records them)")
    if not (unvisited_weight > 0):
        raise ConfigError(f"unvisited_weight must be > 0 (a tiny weight lets constraints fill the cell), got {unvisited_weight!r}")
    v = table.array
    w = np.where(table.visits > 0, table.visits.astype(float), float(unvisited_weight))
    out = np.empty(SHAPE)
    for d in range(SHAPE[1]):
        x = _project_2d(v[:, d, :].astype(float), w[:, d, :], iterations, tol)
        # polish: Dykstra converges to the projection; clean the residual violations of its last iterate
        x = np.stack([isotonic_1d(x[:, j], w[:, d, j], increasing=True) for j in range(SHAPE[2])], axis=1)
        x = np.minimum.accumulate(x, axis=1)  # non-increasing along |dtheta|; keeps non-decreasing along N3D
        out[:, d, :] = x
    meta = {"smoothing": {"kind": "monotone_projection", "n3d": "non-decreasing", "dtheta": "non-increasing",
                          "weights": "visit counts", "unvisited_weight": unvisited_weight}}
    return QTable(out, provenance=table.provenance + " + monotone projection", visits=table.visits,
                  metadata={**table.metadata, **meta}, n3d_max=table.n3d_max)


__all__ = ["is_monotone", "isotonic_1d", "monotone_projection"]
