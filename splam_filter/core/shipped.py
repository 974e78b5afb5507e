"""The Q table that ships with the package, and its calibrated thresholds.

``splam_filter/data/qtables/own_fast.npz`` (+ its JSON metadata) is written by

    python scripts/learning_report.py docs/results/transitions/training_fast_own_s1.transitions.jsonl \\
        --save-table splam_filter/data/qtables/own_fast.npz

offline Q-learning (the paper's reward, Eq. 2, alpha 0.1, gamma 0.5, failure terminal, 50 passes) over the
TRAIN part of labelled random walks in the ``training`` map with own SLAM at 320x240 (the ``fast`` camera
profile); the threshold for own SLAM is chosen on the CALIBRATION part by the paper's rule (fewest unsafe steps
accepted while accepting >= 80 % of the safe ones, then fewest safe steps vetoed) and recorded in the metadata.
The table's metadata states everything else (bins, N3D configuration, camera profile, visits, seed, schedule).

What it is worth is measured, not assumed (docs/RESULTS.md, "Labelled random walks and prediction quality"):
on held-out episodes it orders failing steps below safe ones (ROC AUC well above 0.5), and the N3D threshold
alone ranks them better on the same data.  ``default_threshold(backend)`` raises for a backend the table has no
threshold for, naming what to do.

ORB-SLAM3 (the paper's transfer claim, measured): ``thresholds["orbslam3"]`` is chosen by the same rule on
labelled ORB-SLAM3 random walks (``docs/results/transitions/training_fast_orbslam3_s5.transitions.jsonl``) and
recorded by ``python scripts/orbslam3_transfer.py --record-table splam_filter/data/qtables/own_fast.npz``
(re-run it after re-saving the table); ``threshold_provenance(backend)`` says where a threshold comes from
(transitions, steps, failures, rule, confusion; for ORB-SLAM3 also the difference from own's).
Results: ``docs/results/orbslam3_transfer.json``.

Imports numpy only (through :mod:`splam_filter.core.qtable`).
"""

from __future__ import annotations

from pathlib import Path

from splam_filter.core.qtable import QTable

#: the shipped tables: name -> file in splam_filter/data/qtables
SHIPPED = {"own_fast": "own_fast.npz"}
DEFAULT_NAME = "own_fast"


def shipped_table_path(name: str = DEFAULT_NAME) -> Path:
    """The path of a shipped table (``SHIPPED``); a typed error lists the names."""
    from splam_filter.core.errors import ConfigError

    if name not in SHIPPED:
        raise ConfigError(f"no shipped Q table named {name!r}; shipped: {sorted(SHIPPED)}")
    return Path(__file__).resolve().parents[1] / "data" / "qtables" / SHIPPED[name]


def default_table(name: str = DEFAULT_NAME) -> QTable:
    """The shipped, learned Q table (module docstring)."""
    return QTable.load(shipped_table_path(name))


def default_threshold(backend: str = "own", table: QTable | None = None, *, transfer_from: str | None = None) -> float:
    """The calibrated threshold of the shipped table for SLAM ``backend``.

    No threshold recorded for ``backend``: a QTableError, or with ``transfer_from`` (e.g. ``"own"``) that
    backend's threshold and a UserWarning saying the transfer is assumed, not measured."""
    import warnings

    from splam_filter.core.errors import QTableError

    t = table or default_table()
    try:
        return t.threshold(backend)
    except QTableError:
        if transfer_from is None:
            raise
        warnings.warn(f"the Q table has no threshold calibrated for SLAM backend {backend!r}; using the one for "
                      f"{transfer_from!r} (the transfer is assumed, not measured)", UserWarning, stacklevel=2)
        return t.threshold(transfer_from)


def threshold_provenance(backend: str = "own", table: QTable | None = None) -> dict | None:
    """Where the table's threshold for ``backend`` comes from (``metadata["threshold_provenance"]``), or None."""
    t = table or default_table()
    return (t.metadata.get("threshold_provenance") or {}).get(backend)


__all__ = ["DEFAULT_NAME", "SHIPPED", "default_table", "default_threshold", "shipped_table_path", "threshold_provenance"]
