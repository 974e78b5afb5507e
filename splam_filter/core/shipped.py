"""The Q table that ships with the package, and its calibrated thresholds.

``splam_filter/data/qtables/own_fast.npz`` (+ its JSON metadata) is written by

    python scripts/learning_report.py docs/results/transitions/training_fast_own_s7s8.transitions.jsonl \\
        --save-table splam_filter/data/qtables/own_fast.npz

offline Q-learning (the paper's reward, Eq. 2, alpha 0.1, gamma 0.5, failure terminal, 50 passes) over the
TRAIN part of labelled random walks in the ``training`` map with own SLAM at 320x240 (the ``fast`` camera
profile); the threshold for own SLAM is chosen on the CALIBRATION part by the paper's rule (fewest unsafe steps
accepted while accepting >= 80 % of the safe ones, then fewest safe steps vetoed) and recorded in the metadata.
The table's metadata states everything else (bins, N3D configuration, camera profile, visits, seed, schedule).

The 640x480 camera (the ``default`` profile, the paper's resolution) has its own artifacts, learned the same
way from 640x480 random walks (N3D counts points, so a table and its thresholds hold at one resolution; the
scorer refuses another camera): ``own_default.npz``, ``n3d_own_default.json`` and ``svm_own_default.npz``, from

    python scripts/learning_report.py docs/results/transitions/training_default_own_s21s22.transitions.jsonl \
        --save-table splam_filter/data/qtables/own_default.npz --out-json docs/results/learning_report_default.json \
        --out-png docs/results/learning_report_default.png
    python scripts/ship_baselines.py docs/results/transitions/training_default_own_s21s22.transitions.jsonl \
        --only n3d --n3d splam_filter/data/baselines/n3d_own_default.json   (and --only svm --svm ..._default.npz)

(no NBV threshold for it yet: that needs the calibration episodes driven again).  ``name_for_camera(profile)``
names a profile's artifacts (``PROFILE_NAMES``), ``is_shipped(name, kind)`` says which are installed; ``eval``
picks them by ``--camera``.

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

The two baselines ship beside it, fitted and calibrated on the same transitions and the same split by

    python scripts/ship_baselines.py docs/results/transitions/training_fast_own_s7s8.transitions.jsonl

* ``splam_filter/data/baselines/svm_own_fast.npz``: the SVM (:class:`~splam_filter.core.scorers.SvmModel`, arrays
  only) fitted on the TRAIN part, C and gamma by cross-validation grouped by episode; its ``info`` JSON holds the
  metadata (:data:`BASELINE_FIELDS`) and the threshold chosen on the CALIBRATION part by the same FP-first rule;
* ``splam_filter/data/baselines/n3d_own_fast.json``: the N3D point threshold (the ``n3d`` baseline,
  :class:`~splam_filter.core.scorers.N3DScorer`) chosen on the CALIBRATION part by the same rule;
* ``splam_filter/data/baselines/nbv_own_fast.json``: the :class:`~splam_filter.core.scorers.NbvConfig` and the NBV
  threshold chosen by that rule on the calibration episodes, driven again to score them (the transitions carry
  no map points; :mod:`splam_filter.learning.replay`), with the replay's agreement with the log.

``default_svm()`` / ``default_nbv()`` return a :class:`ShippedBaseline` (scorer, threshold, metadata, path); a
missing file, a file of another kind, or metadata without a required field is a :class:`BaselineArtifactError`
naming the file and the script that writes it.

Imports numpy only (through :mod:`splam_filter.core.qtable` and :mod:`splam_filter.core.scorers`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from splam_filter.core.qtable import QTable

#: the shipped tables: name -> file in splam_filter/data/qtables
SHIPPED = {"own_fast": "own_fast.npz", "own_default": "own_default.npz"}
DEFAULT_NAME = "own_fast"
#: the artifacts (table and baselines) learned with each camera profile: N3D counts points, so a table and its
#: thresholds hold for the resolution they were learned at only (the scorers refuse another camera)
PROFILE_NAMES = {"fast": "own_fast", "default": "own_default"}


def name_for_camera(profile: str) -> str:
    """The name of the shipped artifacts learned with camera ``profile`` (``PROFILE_NAMES``); a ConfigError names
    the profiles that have them."""
    from splam_filter.core.errors import ConfigError

    if profile not in PROFILE_NAMES:
        raise ConfigError(f"nothing ships for camera profile {profile!r}; shipped for: {sorted(PROFILE_NAMES)}")
    return PROFILE_NAMES[profile]


def shipped_artifact_path(kind: str, name: str = DEFAULT_NAME) -> Path:
    """The file of the shipped artifact ``kind`` (``"q"`` the table, or ``"svm"`` / ``"nbv"`` / ``"n3d"``) of
    ``name``; a typed error names what ships."""
    return shipped_table_path(name) if kind == "q" else shipped_baseline_path(kind, name)


def is_shipped(name: str, kind: str = "q") -> bool:
    """Whether the artifact ``kind`` of ``name`` (:func:`shipped_artifact_path`) is in the installed package (a
    profile may ship a table before all its baselines)."""
    listed = name in SHIPPED if kind == "q" else kind in SHIPPED_BASELINES.get(name, {})
    return listed and shipped_artifact_path(kind, name).is_file()


def shipped_table_path(name: str = DEFAULT_NAME) -> Path:
    """The path of a shipped table (``SHIPPED``); a typed error lists the names."""
    from splam_filter.core.errors import ConfigError

    if name not in SHIPPED:
        raise ConfigError(f"no shipped Q table named {name!r}; shipped: {sorted(SHIPPED)}")
    return Path(__file__).resolve().parents[1] / "data" / "qtables" / SHIPPED[name]


def default_table(name: str = DEFAULT_NAME) -> QTable:
    """The shipped, learned Q table (module docstring); ``name_for_camera(profile)`` names the one for a camera."""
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


# ------------------------------------------------------------------ the baselines
#: the shipped baselines: profile name -> {scorer: file in splam_filter/data/baselines} (every scorer, both profiles)
SHIPPED_BASELINES = {"own_fast": {"svm": "svm_own_fast.npz", "nbv": "nbv_own_fast.json", "n3d": "n3d_own_fast.json"},
                     "own_default": {"svm": "svm_own_default.npz", "nbv": "nbv_own_default.json",
                                     "n3d": "n3d_own_default.json"}}
#: what a shipped baseline's metadata must state (written by scripts/ship_baselines.py)
BASELINE_FIELDS = ("data", "split", "slam_backend", "map", "camera_profile", "n3d_config", "threshold_rule",
                   "threshold", "machine")
_FIX = "rewrite it with scripts/ship_baselines.py"


@dataclass(frozen=True, eq=False)
class ShippedBaseline:
    """A shipped baseline: its ``scorer``, its ``threshold`` (calibrated for ``metadata["slam_backend"]``), the
    ``metadata`` it records, and the ``path`` it was loaded from."""

    scorer: Any
    threshold: float
    metadata: dict
    path: Path

    @property
    def backend(self) -> str:
        return str(self.metadata["slam_backend"])

    def describe(self) -> str:
        sp = self.metadata["split"]
        return (f"shipped {self.path.name} ({self.metadata['kind']}, threshold {self.threshold:.4g} on the "
                f"{sp['used']} part of {self.metadata['data']['file']}, {self.backend} SLAM, "
                f"{self.metadata['camera_profile']['name']} camera)")


def shipped_baseline_path(kind: str, name: str = DEFAULT_NAME) -> Path:
    """The file of a shipped baseline, ``kind`` ``"svm"``, ``"nbv"`` or ``"n3d"``; a typed error lists the names."""
    from splam_filter.core.errors import ConfigError

    if kind not in ("svm", "nbv", "n3d"):
        raise ConfigError(f"no shipped baseline of kind {kind!r}; kinds: svm, nbv, n3d")
    if name not in SHIPPED_BASELINES:
        raise ConfigError(f"no shipped baselines named {name!r}; shipped: {sorted(SHIPPED_BASELINES)}")
    if kind not in SHIPPED_BASELINES[name]:
        raise ConfigError(f"no {kind} baseline ships for {name!r}; it has: {sorted(SHIPPED_BASELINES[name])}")
    return Path(__file__).resolve().parents[1] / "data" / "baselines" / SHIPPED_BASELINES[name][kind]


def _check_metadata(meta: Any, path: Path, kind: str) -> dict:
    import math

    from splam_filter.core.errors import BaselineArtifactError

    if not isinstance(meta, dict):
        raise BaselineArtifactError(f"{path}: its metadata is not a JSON object; {_FIX}")
    if meta.get("kind") != kind:
        raise BaselineArtifactError(f"{path}: metadata kind {meta.get('kind')!r}, expected {kind!r} (another artifact?); "
                                    f"{_FIX}")
    missing = [k for k in BASELINE_FIELDS if k not in meta]
    if missing:
        raise BaselineArtifactError(f"{path}: the {kind} metadata lacks {missing} (what data, which split, which camera "
                                    f"and N3D rule, which threshold rule); {_FIX}")
    th = meta["threshold"]
    if isinstance(th, bool) or not isinstance(th, (int, float)) or not math.isfinite(th):
        raise BaselineArtifactError(f"{path}: the {kind} threshold must be a finite number, got {th!r}; {_FIX}")
    return meta


def load_svm_baseline(path: str | Path) -> ShippedBaseline:
    """An SvmModel file written by scripts/ship_baselines.py (its ``info`` carries the metadata), checked."""
    import json

    from splam_filter.core.errors import BaselineArtifactError, InvalidInputError
    from splam_filter.core.scorers import SvmModel, SvmScorer

    p = Path(path)
    if not p.is_file():
        raise BaselineArtifactError(f"{p}: no such SVM model file; {_FIX}")
    try:
        model = SvmModel.load(p)
    except InvalidInputError as e:
        raise BaselineArtifactError(f"{e}; {_FIX}") from e
    try:
        meta = json.loads(model.info)
    except json.JSONDecodeError as e:
        raise BaselineArtifactError(f"{p}: its info is not JSON ({e}); {_FIX}") from e
    meta = _check_metadata(meta, p, "svm")
    return ShippedBaseline(SvmScorer(model), float(meta["threshold"]), meta, p)


def _read_json_baseline(path: str | Path, kind: str, what: str) -> tuple[Path, dict]:
    """(path, checked metadata) of a JSON baseline file of ``kind`` (``what`` names it in errors)."""
    import json

    from splam_filter.core.errors import BaselineArtifactError

    p = Path(path)
    if not p.is_file():
        raise BaselineArtifactError(f"{p}: no such {what} file; {_FIX}")
    try:
        meta = json.loads(p.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise BaselineArtifactError(f"{p}: not a JSON {what} ({e}); {_FIX}") from e
    return p, _check_metadata(meta, p, kind)


def load_nbv_baseline(path: str | Path) -> ShippedBaseline:
    """An NBV calibration JSON written by scripts/ship_baselines.py (config + threshold + metadata), checked."""
    from dataclasses import fields

    from splam_filter.core.errors import BaselineArtifactError, ConfigError
    from splam_filter.core.features import N3DConfig
    from splam_filter.core.scorers import NbvConfig, NbvScorer

    p, meta = _read_json_baseline(path, "nbv", "NBV calibration")
    if meta.get("version") != 1 or not isinstance(meta.get("nbv_config"), dict):
        raise BaselineArtifactError(f"{p}: NBV calibration version {meta.get('version')!r} or its nbv_config is not "
                                    f"supported (version 1 with an nbv_config object); {_FIX}")
    c = dict(meta["nbv_config"])
    try:
        n3d = N3DConfig(**c.pop("n3d", {}))
        unknown = set(c) - {f.name for f in fields(NbvConfig)}
        if unknown:
            raise ConfigError(f"unknown NbvConfig fields {sorted(unknown)}")
        cfg = NbvConfig(**c, n3d=n3d)
    except (TypeError, ConfigError) as e:
        raise BaselineArtifactError(f"{p}: its nbv_config is not a valid NbvConfig ({e}); {_FIX}") from e
    return ShippedBaseline(NbvScorer(cfg), float(meta["threshold"]), meta, p)


def load_n3d_baseline(path: str | Path) -> ShippedBaseline:
    """An N3D threshold JSON written by scripts/ship_baselines.py (threshold + metadata), checked."""
    from splam_filter.core.errors import BaselineArtifactError
    from splam_filter.core.scorers import N3DScorer

    p, meta = _read_json_baseline(path, "n3d", "N3D threshold")
    if meta.get("version") != 1:
        raise BaselineArtifactError(f"{p}: N3D threshold file version {meta.get('version')!r} is not supported "
                                    f"(version 1); {_FIX}")
    return ShippedBaseline(N3DScorer(), float(meta["threshold"]), meta, p)


def default_n3d(name: str = DEFAULT_NAME) -> ShippedBaseline:
    """The shipped N3D baseline: :class:`~splam_filter.core.scorers.N3DScorer` and its calibrated point threshold."""
    return load_n3d_baseline(shipped_baseline_path("n3d", name))


def default_svm(name: str = DEFAULT_NAME) -> ShippedBaseline:
    """The shipped SVM baseline (module docstring)."""
    return load_svm_baseline(shipped_baseline_path("svm", name))


def default_nbv(name: str = DEFAULT_NAME) -> ShippedBaseline:
    """The shipped NBV baseline: its NbvConfig and calibrated threshold (module docstring)."""
    return load_nbv_baseline(shipped_baseline_path("nbv", name))


__all__ = ["BASELINE_FIELDS", "DEFAULT_NAME", "PROFILE_NAMES", "SHIPPED", "SHIPPED_BASELINES", "ShippedBaseline",
           "default_n3d", "default_nbv", "default_svm", "default_table", "default_threshold", "is_shipped",
           "load_n3d_baseline", "load_nbv_baseline", "load_svm_baseline", "name_for_camera", "shipped_artifact_path",
           "shipped_baseline_path", "shipped_table_path", "threshold_provenance"]
