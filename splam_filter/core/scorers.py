"""Step scorers: the Q table (the paper's method) and the N3D baseline.

Both implement :class:`~splam_filter.core.protocols.StepScorer`: they get the
candidate :class:`~splam_filter.core.protocols.Step` objects (with features
already computed by the filter) and the perception state, and return one
float per step, higher is safer.  Later baselines (SVM, next-best-view) may use
the perception state or the step trajectories directly.

Imports numpy only.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from splam_filter.core.errors import ConfigError
from splam_filter.core.features import StepBatch
from splam_filter.core.protocols import Step
from splam_filter.core.qtable import DTHETA_BINS, DTHETA_MAX_RAD, N3D_BINS, N3D_MAX, QTable
from splam_filter.core.types import PerceptionState


def step_arrays(steps: Sequence[Step]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(n3d, direction, heading_change_rad) arrays of a sequence of steps (no copies for a StepBatch)."""
    if isinstance(steps, StepBatch):
        f = steps.features
        return f.n3d, f.direction, f.heading_change_rad
    m = len(steps)
    return (np.fromiter((s.n3d for s in steps), dtype=float, count=m),
            np.fromiter((int(s.direction) for s in steps), dtype=np.int64, count=m),
            np.fromiter((s.heading_change_rad for s in steps), dtype=float, count=m))


class QTableScorer:
    """Scores a step with its Q value ``Q(bin(N3D), eta, bin(|dtheta|))``.

    A heading change beyond the table's range (30 deg) has no learned value;
    such a step scores ``beyond_range_score`` (default ``-inf``: the worst
    score, below any threshold).  Pass ``beyond_range_score=None`` to clip it
    to the last bin instead.
    """

    def __init__(self, table: QTable, *, beyond_range_score: float | None = -math.inf) -> None:
        if not isinstance(table, QTable):
            raise ConfigError(f"QTableScorer needs a QTable, got {type(table).__name__}")
        if beyond_range_score is not None and math.isnan(beyond_range_score):
            raise ConfigError("beyond_range_score must not be NaN")
        self.table = table
        self.beyond_range_score = beyond_range_score

    def score(self, steps: Sequence[Step], perception: PerceptionState | None) -> np.ndarray:
        if len(steps) == 0:
            return np.zeros(0)
        if isinstance(steps, StepBatch):  # features computed by the filter: finite, n3d >= 0, d in {+1, -1}
            f = steps.features
            if len(f) == 1:  # the filter's safe path: the same lookup on Python scalars
                th1 = float(f.heading_change_rad[0])
                if self.beyond_range_score is not None and abs(th1) > DTHETA_MAX_RAD + 1e-9:
                    return np.array((float(self.beyond_range_score),))
                i1 = min(int(f.n3d[0]) // int(N3D_MAX / N3D_BINS), N3D_BINS - 1)
                k1 = min(int(th1 * (DTHETA_BINS / DTHETA_MAX_RAD) + 1e-9), DTHETA_BINS - 1)
                return np.array((float(self.table.array[i1, 1 if f.direction[0] == -1 else 0, k1]),))
            th = f.heading_change_rad
            i = np.minimum(f.n3d // int(N3D_MAX / N3D_BINS), N3D_BINS - 1)
            k = np.minimum((th * (DTHETA_BINS / DTHETA_MAX_RAD) + 1e-9).astype(np.intp), DTHETA_BINS - 1)
            q = self.table.array[i, (f.direction == -1).view(np.int8), k]
        else:
            n3d, d, th = step_arrays(steps)
            q = np.array(self.table.values(n3d, d, th), dtype=float)
        if self.beyond_range_score is not None:
            q[np.abs(th) > DTHETA_MAX_RAD + 1e-9] = self.beyond_range_score
        return q

    def __repr__(self) -> str:
        return f"QTableScorer({self.table.provenance!r})"


class N3DScorer:
    """The paper's N3D baseline: score = predicted number of common map points.

    Use a threshold in points (e.g. ``FilterConfig(threshold=100)``).
    """

    def score(self, steps: Sequence[Step], perception: PerceptionState | None) -> np.ndarray:
        return step_arrays(steps)[0].astype(float)

    def __repr__(self) -> str:
        return "N3DScorer()"


__all__ = ["N3DScorer", "QTableScorer", "step_arrays"]
