"""Step scorers: the Q table (the paper's method) and its baselines (N3D, SVM, next-best-view, naive).

All implement :class:`~splam_filter.core.protocols.StepScorer`: they get the
candidate steps as one :class:`~splam_filter.core.steps.StepBatch` (feature
arrays ``n3d``, ``heading_change_rad``, ``direction``, ``end_poses``, the
``n3d_config`` they were predicted with) and the perception state, and return
one float per step, higher is safer.  So any of them can be given to
:class:`~splam_filter.core.filter.SlamSafetyFilter`, each with its own
threshold (:mod:`splam_filter.learning.calibration` chooses it).

* :class:`QTableScorer`: ``Q(bin(N3D), eta, bin(|dtheta|))``, with a rule for
  cells training never visited (:class:`~splam_filter.core.qtable.UnvisitedRule`)
  and a check that the table was trained with the same N3D configuration and
  camera as it is used with (the batch's ``n3d_config``, the perception's camera).
* :class:`N3DScorer`: N3D alone (the paper's baseline).
* :class:`SvmScorer`: an RBF support-vector machine on (eta, |dtheta|, N3D),
  evaluated here in numpy from its support vectors (fitted with scikit-learn
  in :mod:`splam_filter.learning.baselines`).
* :class:`NbvScorer`: a localisation-quality next-best-view score after
  Mostegel et al. 2014 (our reconstruction: see its docstring).
* :class:`NaiveScorer`: accepts everything.

Imports numpy only.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import asdict, dataclass
from enum import Enum
from pathlib import Path
import numpy as np

from splam_filter.core.errors import ConfigError, InvalidInputError, QTableError
from splam_filter.core.features import N3DConfig, _visibility, prepared_points, world_from_cameras
from splam_filter.core.qtable import DTHETA_MAX_RAD, QTable, UnvisitedRule, fallback_values
from splam_filter.core.steps import StepBatch
from splam_filter.core.types import CameraModel, PerceptionState


class OnMismatch(Enum):
    """What :class:`QTableScorer` does when the table was trained with another N3D configuration or camera."""

    RAISE = "raise"  # default: a QTableError naming both configurations
    WARN = "warn"  # a UserWarning (once per camera), then score anyway
    IGNORE = "ignore"


_CAMERA_KEYS = ("width_px", "height_px", "fx", "fy", "cx", "cy")


def _camera_mismatch(recorded: dict | None, camera: CameraModel) -> str | None:
    if not recorded:
        return None
    diff = []
    for k in _CAMERA_KEYS:
        if k in recorded and recorded[k] is not None:
            a, b = float(recorded[k]), float(getattr(camera, k))
            if not math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-6):
                diff.append(f"{k} {a:g} (table) vs {b:g}")
    return ", ".join(diff) or None


def _n3d_mismatch(recorded: dict | None, cfg: N3DConfig) -> str | None:
    if not recorded:
        return None
    mine = asdict(cfg)
    diff = [f"{k}={recorded[k]!r} (table) vs {mine.get(k, '<absent>')!r}" for k in sorted(recorded)
            if mine.get(k, object()) != recorded[k]]
    diff += [f"{k} absent from the table's N3D config" for k in sorted(set(mine) - set(recorded))]
    return ", ".join(diff) or None


class QTableScorer:
    """Scores a step with its Q value ``Q(bin(N3D), eta, bin(|dtheta|))``.

    ``beyond_range_score``: a heading change beyond the table's range (30 deg)
    has no learned value; such a step scores ``beyond_range_score`` (default
    ``-inf``: the worst score, below any threshold).  ``None`` clips it to the
    last bin instead.

    ``unvisited`` / ``min_visits`` / ``unvisited_score``: how a cell with fewer
    than ``min_visits`` recorded updates is valued
    (:class:`~splam_filter.core.qtable.UnvisitedRule`; default ``DOMINATED``:
    the best visited value of a motion at least as risky, else -inf).  An
    all-zero start table is optimistic, so without this rule a cell training
    never tried would score 0 and pass any threshold.  Tables without visit
    counts (the reward prior, hand-made arrays) are used as they are.  The
    values are resolved once, at construction (:attr:`effective`).

    The table's recorded N3D configuration (``metadata["n3d_config"]``) is compared with the
    ``n3d_config`` of every batch it scores -- the filter's ``FilterConfig.n3d``, which every filter
    batch carries -- once per configuration; the table's camera profile with the camera of each
    perception state, once per camera.  ``n3d``: also compare with this configuration at construction
    (fail before the first plan).  ``on_mismatch``: RAISE (default), WARN or IGNORE.  A table that
    records neither (unknown), or a batch that does not say (logged steps), is not checked.

    Why RAISE by default: a table's values are expected returns over the N3D distribution of its
    training, and its threshold was calibrated on that scale; another visibility test (range, margin,
    viewing-ray rule) or another camera shifts N3D systematically, so every veto would be decided on the
    wrong scale with nothing to show for it.  The error (a
    :class:`~splam_filter.core.errors.QTableError`, which the filter reports as a ScorerError) names both
    values and the fixes; WARN is there for deliberate experiments.
    """

    def __init__(self, table: QTable, *, beyond_range_score: float | None = -math.inf,
                 unvisited: UnvisitedRule = UnvisitedRule.DOMINATED, min_visits: int = 1,
                 unvisited_score: float = -math.inf, n3d: N3DConfig | None = None,
                 on_mismatch: OnMismatch = OnMismatch.RAISE) -> None:
        if not isinstance(table, QTable):
            raise ConfigError(f"QTableScorer needs a QTable, got {type(table).__name__}")
        if beyond_range_score is not None and math.isnan(beyond_range_score):
            raise ConfigError("beyond_range_score must not be NaN")
        if not isinstance(on_mismatch, OnMismatch):
            raise ConfigError(f"on_mismatch must be an OnMismatch, got {on_mismatch!r}")
        if n3d is not None and not isinstance(n3d, N3DConfig):
            raise ConfigError(f"n3d must be an N3DConfig (the filter's FilterConfig.n3d), got {type(n3d).__name__}")
        self.table = table
        self.beyond_range_score = beyond_range_score
        self.unvisited = unvisited
        self.min_visits = min_visits
        self.on_mismatch = on_mismatch
        eff = fallback_values(table, unvisited, min_visits=min_visits, unvisited_score=unvisited_score)
        eff.setflags(write=False)
        self.effective = eff  # (20, 2, 20) values actually scored
        meta = table.metadata
        self._camera_meta = meta.get("camera_profile")
        self._n3d_meta = meta.get("n3d_config")
        self._camera_ok: CameraModel | None = None
        self._n3d_ok: set[N3DConfig] = set()  # configurations checked (or warned about) already
        if n3d is not None:
            self._check_n3d(n3d)

    def _mismatch(self, what: str) -> None:
        msg = (f"{what}; its values and threshold do not transfer. Use the table with the configuration it was "
               f"trained with (FilterConfig(n3d=...) / the camera of its profile), retrain/recalibrate for this one, "
               f"or pass on_mismatch=OnMismatch.WARN to score anyway")
        if self.on_mismatch is OnMismatch.RAISE:
            raise QTableError(msg)
        if self.on_mismatch is OnMismatch.WARN:
            warnings.warn(msg, UserWarning, stacklevel=4)

    def _check_n3d(self, cfg: N3DConfig) -> None:
        if self._n3d_meta is None or cfg in self._n3d_ok:
            return
        why = _n3d_mismatch(self._n3d_meta, cfg)
        if why:
            self._mismatch(f"the Q table was trained with another N3D configuration than its steps were "
                           f"predicted with ({why})")
        self._n3d_ok.add(cfg)  # checked (or warned about) once per configuration

    def _check_camera(self, perception: PerceptionState | None) -> None:
        if self._camera_meta is None or perception is None or perception.camera is self._camera_ok:
            return
        why = _camera_mismatch(self._camera_meta, perception.camera)
        if why:
            self._mismatch(f"the Q table was trained with camera profile {self._camera_meta.get('name')!r} and is used "
                           f"with another camera ({why})")
        self._camera_ok = perception.camera  # checked (or warned about) once per camera object

    def score(self, steps: StepBatch, perception: PerceptionState | None) -> np.ndarray:
        if len(steps) == 0:
            return np.zeros(0)
        if steps.n3d_config is not None:
            self._check_n3d(steps.n3d_config)
        if self._camera_meta is not None:
            self._check_camera(perception)
        if len(steps) == 1:  # the filter's safe path: the same cell from Python numbers (QTable.cell)
            th1 = float(steps.heading_change_rad[0])
            if self.beyond_range_score is not None and abs(th1) > DTHETA_MAX_RAD + 1e-9:
                return np.array((float(self.beyond_range_score),))
            cell = self.table.cell(float(steps.n3d[0]), int(steps.direction[0]), th1)
            return np.array((float(self.effective[cell]),))
        th = steps.heading_change_rad
        q = self.effective[self.table.cells(steps.n3d, steps.direction, th)]  # a new array
        if self.beyond_range_score is not None:
            q[np.abs(th) > DTHETA_MAX_RAD + 1e-9] = self.beyond_range_score
        return q

    def __repr__(self) -> str:
        return f"QTableScorer({self.table.provenance!r}, unvisited={self.unvisited.value})"


class N3DScorer:
    """The paper's N3D baseline: score = predicted number of common map points.

    Use a threshold in points (e.g. ``FilterConfig(threshold=100)``).
    """

    def score(self, steps: StepBatch, perception: PerceptionState | None) -> np.ndarray:
        return steps.n3d.astype(float)

    def __repr__(self) -> str:
        return "N3DScorer()"


class NaiveScorer:
    """Accepts every step: scores ``+inf`` (safe at any threshold).  The "no filter" baseline;
    a filter with it changes nothing."""

    def score(self, steps: StepBatch, perception: PerceptionState | None) -> np.ndarray:
        return np.full(len(steps), np.inf)

    def __repr__(self) -> str:
        return "NaiveScorer()"


# ------------------------------------------------------------------- SVM
SVM_FILE_VERSION = 1


def svm_features(direction, heading_change_rad, n3d, n3d_cap: float) -> np.ndarray:
    """(M, 3) raw SVM features: eta (+1 / -1), |dtheta| in degrees, N3D capped at ``n3d_cap`` -- the Q table's inputs."""
    d = np.asarray(direction, dtype=float).reshape(-1)
    th = np.degrees(np.abs(np.asarray(heading_change_rad, dtype=float).reshape(-1)))
    n = np.minimum(np.asarray(n3d, dtype=float).reshape(-1), float(n3d_cap))
    if not (d.shape == th.shape == n.shape):
        raise InvalidInputError(f"svm_features: arrays of one length needed, got {d.shape}, {th.shape}, {n.shape}")
    return np.column_stack([d, th, n])


@dataclass(frozen=True, eq=False)
class SvmModel:
    """An RBF SVM's decision function, ``f(x) = sum_i c_i exp(-gamma |z(x) - sv_i|^2) + b`` with ``z`` the
    standardised features (``(x - mean) / scale``).  ``f > 0`` means FAILURE (class 1); the scorer negates it."""

    support_vectors: np.ndarray  # (S, 3), standardised
    dual_coef: np.ndarray  # (S,)
    intercept: float
    gamma: float
    mean: np.ndarray  # (3,)
    scale: np.ndarray  # (3,)
    n3d_cap: float = 600.0
    info: str = "{}"  # JSON: hyper-parameters, CV scores, training set size

    def __post_init__(self) -> None:
        sv = np.asarray(self.support_vectors, dtype=float)
        c = np.asarray(self.dual_coef, dtype=float).reshape(-1)
        mu, sc = np.asarray(self.mean, dtype=float).reshape(-1), np.asarray(self.scale, dtype=float).reshape(-1)
        if sv.ndim != 2 or sv.shape[1] != 3 or c.shape != (sv.shape[0],) or mu.shape != (3,) or sc.shape != (3,):
            raise InvalidInputError(f"SvmModel: support vectors (S, 3), dual coefficients (S,), mean and scale (3,) needed; "
                                    f"got {sv.shape}, {c.shape}, {mu.shape}, {sc.shape}")
        for name, a in (("support_vectors", sv), ("dual_coef", c), ("mean", mu), ("scale", sc)):
            if not np.all(np.isfinite(a)):
                raise InvalidInputError(f"SvmModel.{name} contains NaN or infinite values")
        if not (math.isfinite(self.intercept) and math.isfinite(self.gamma) and self.gamma > 0 and np.all(sc > 0)):
            raise InvalidInputError("SvmModel: intercept finite, gamma > 0 and scale > 0 needed")
        for name, a in (("support_vectors", sv), ("dual_coef", c), ("mean", mu), ("scale", sc)):
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        # |z - sv|^2 = |z|^2 - 2 z.sv + |sv|^2: precompute sv rows scaled to the raw features
        object.__setattr__(self, "_sv_sq", (sv * sv).sum(axis=1))

    def decision(self, X: np.ndarray) -> np.ndarray:
        """(M,) decision values of raw features (M, 3) (:func:`svm_features`); > 0: failure predicted."""
        Z = (np.asarray(X, dtype=float) - self.mean) / self.scale
        d2 = (Z * Z).sum(axis=1)[:, None] - 2.0 * (Z @ self.support_vectors.T) + self._sv_sq[None, :]
        return np.exp(-self.gamma * np.maximum(d2, 0.0)) @ self.dual_coef + self.intercept

    def save(self, path) -> Path:
        """One ``.npz`` of arrays only (no pickle)."""
        p = Path(path)
        if p.suffix != ".npz":
            p = p.with_suffix(".npz")
        p.parent.mkdir(parents=True, exist_ok=True)
        np.savez(p, kind=np.array("svm_rbf"), version=np.array(SVM_FILE_VERSION), support_vectors=self.support_vectors,
                 dual_coef=self.dual_coef, intercept=np.array(self.intercept), gamma=np.array(self.gamma),
                 mean=self.mean, scale=self.scale, n3d_cap=np.array(self.n3d_cap), info=np.array(self.info))
        return p

    @classmethod
    def load(cls, path) -> "SvmModel":
        p = Path(path)
        try:
            with np.load(p, allow_pickle=False) as z:
                d = {k: z[k] for k in z.files}
        except FileNotFoundError as e:
            raise InvalidInputError(f"{p}: no such SVM model file") from e
        except (OSError, ValueError, EOFError) as e:
            raise InvalidInputError(f"{p}: not a readable .npz SVM model ({e}); write it with SvmModel.save") from e
        need = ["kind", "version", "support_vectors", "dual_coef", "intercept", "gamma", "mean", "scale", "n3d_cap"]
        missing = [k for k in need if k not in d]
        if missing or str(d.get("kind")) != "svm_rbf":
            raise InvalidInputError(f"{p}: not an SVM model file (missing {missing}); write it with SvmModel.save")
        if int(d["version"]) != SVM_FILE_VERSION:
            raise InvalidInputError(f"{p}: SVM file version {int(d['version'])} is not supported ({SVM_FILE_VERSION})")
        return cls(d["support_vectors"], d["dual_coef"], float(d["intercept"]), float(d["gamma"]), d["mean"],
                   d["scale"], float(d["n3d_cap"]), str(d.get("info", "{}")))


class SvmScorer:
    """The paper's SVM baseline: an RBF SVM trained on the Q table's inputs (eta, |dtheta|, N3D), "the
    distance of samples from the decision boundary" as the score -- negated, so that higher is safer.

    Fit it with :func:`splam_filter.learning.baselines.fit_svm` (scikit-learn, cross-validated, balanced
    classes); scoring needs numpy only (:class:`SvmModel`).

    ``beyond_range_score``: as :class:`QTableScorer`, a step whose heading change lies beyond the action
    set's 30 deg -- where the SVM has no training data -- scores ``beyond_range_score`` (default ``-inf``,
    below any threshold); ``None`` evaluates the decision function there anyway.  Why: an RBF decision
    function far from every support vector decays to its intercept, and the intercept says nothing about
    the motion.  Measured with the shipped 640x480 model (intercept -1.33, threshold -0.99): an 84-93 deg
    U-turn towards a blank view (N3D 0), the step that failed most Table 1 naive runs, scored +0.8 to +1.3
    -- safe -- so the SVM filter let through exactly what the N3D, NBV and Q filters vetoed (Table 1 at
    848e20f: 3 vetoes in 30 SVM runs, 29 of them on the naive run's path).
    """

    def __init__(self, model: SvmModel, *, beyond_range_score: float | None = -math.inf) -> None:
        if not isinstance(model, SvmModel):
            raise ConfigError(f"SvmScorer needs an SvmModel, got {type(model).__name__}")
        if beyond_range_score is not None and (isinstance(beyond_range_score, bool)
                                               or not isinstance(beyond_range_score, (int, float))
                                               or math.isnan(beyond_range_score)):
            raise ConfigError(f"beyond_range_score must be a number (not NaN) or None, got {beyond_range_score!r}")
        self.model = model
        self.beyond_range_score = beyond_range_score

    def score(self, steps: StepBatch, perception: PerceptionState | None) -> np.ndarray:
        if len(steps) == 0:
            return np.zeros(0)
        s = -self.model.decision(svm_features(steps.direction, steps.heading_change_rad, steps.n3d,
                                              self.model.n3d_cap))
        if self.beyond_range_score is not None:
            s[np.abs(steps.heading_change_rad) > DTHETA_MAX_RAD + 1e-9] = float(self.beyond_range_score)
        return s

    @classmethod
    def load(cls, path) -> "SvmScorer":
        return cls(SvmModel.load(path))

    def __repr__(self) -> str:
        return f"SvmScorer({self.model.support_vectors.shape[0]} support vectors, gamma={self.model.gamma:.3g})"


# ------------------------------------------------------------------- next-best-view
@dataclass(frozen=True)
class NbvConfig:
    """Parameters of :class:`NbvScorer` (our reconstruction; not from Mostegel et al., whose formulas we do not have).

    ``triangulation_scale_rad``: the geometric quality ``1 - exp(-alpha / a0)`` reaches 63 % at
    ``alpha = a0`` (default 5 deg: small baselines triangulate badly, a few degrees suffice).
    ``viewing_angle_sigma_rad``: recognition falls as ``exp(-(alpha / s)^2 / 2)`` with the change of viewing
    angle (default 30 deg: exp(-2) = 0.14 at 60 deg, the angle beyond which ORB-SLAM stops matching a point).
    ``log_scale_sigma``: and as ``exp(-(ln(d1 / d0) / s)^2 / 2)`` with the scale change (default 0.5:
    0.61 for a distance ratio of 1.65, about half of ORB's 8-level, 1.2-factor pyramid).
    ``n3d``: the visibility test (the filter's :class:`~splam_filter.core.features.N3DConfig`).
    """

    triangulation_scale_rad: float = math.radians(5.0)
    viewing_angle_sigma_rad: float = math.radians(30.0)
    log_scale_sigma: float = 0.5
    n3d: N3DConfig = N3DConfig()

    def __post_init__(self) -> None:
        for name in ("triangulation_scale_rad", "viewing_angle_sigma_rad", "log_scale_sigma"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ConfigError(f"NbvConfig.{name} must be a finite number > 0, got {v!r}")
        if not isinstance(self.n3d, N3DConfig):
            raise ConfigError(f"NbvConfig.n3d must be an N3DConfig, got {type(self.n3d).__name__}")


class NbvScorer:
    """Localisation-quality next-best-view score, after Mostegel, Wendel and Bischof, "Active monocular
    localization: towards autonomous monocular exploration for multirotor MAVs" (ICRA 2014), as the paper
    summarises it: per map point a Geometric Point Quality that penalises low triangulation angles, times a
    Point Recognition Probability that falls with the viewing angle and the scale at which the point was
    first seen.

    Our reconstruction (their exact formulas are not available here), from the current perception only:
    for a candidate end camera centre ``c1``, the current camera centre ``c0`` and each map point ``p``
    predicted visible from the end pose (the N3D visibility test of :mod:`splam_filter.core.features`),

    * ``alpha`` = the angle at ``p`` between the viewing rays ``p - c0`` and ``p - c1``: the triangulation
      angle of the two views and, the current view standing in for the one the point was found in, the
      change of viewing angle;
    * ``q_geo = 1 - exp(-alpha / a0)``, ``p_angle = exp(-(alpha / s_a)^2 / 2)``,
      ``p_scale = exp(-(ln(|p - c1| / |p - c0|) / s_s)^2 / 2)`` (:class:`NbvConfig`);
    * score = ``sum_p q_geo * p_angle * p_scale`` (an expected number of well-conditioned, recognisable
      points; higher is safer).  The two factors are tabulated (``alpha`` to ~0.02 deg up to 90 deg, the
      distance ratio to 0.4 % up to 4, clipped beyond), so the 58 x 2000 evaluation is arithmetic and
      lookups only (:meth:`point_quality` gives the exact formula).

    It trades baseline against recognisability (a pure rotation scores 0: no triangulation) and needs the
    perception state; without one every step scores 0.  Candidate end poses: the batch's ``end_poses``.
    """

    #: lookup resolution: sin(alpha / 2) in [0, sin 45 deg] and the distance ratio in [0, 4] (clipped beyond)
    _N_ANGLE = 2048
    _N_RATIO = 1024
    _MAX_HALF_SIN = math.sin(math.radians(45.0))
    _MAX_RATIO = 4.0
    #: candidates per block of work (speed only: the result does not depend on it)
    chunk_candidates = 64

    def __init__(self, config: NbvConfig | None = None) -> None:
        self.config = config or NbvConfig()
        if not isinstance(self.config, NbvConfig):
            raise ConfigError(f"NbvScorer needs an NbvConfig, got {type(self.config).__name__}")
        c = self.config
        # the per-point quality is separable: (q_geo * p_angle)(alpha) * p_scale(ratio); tabulated (alpha to
        # ~0.02 deg, ratio to 0.4 %), so scoring needs no transcendental per point and view
        hs = (np.arange(self._N_ANGLE + 1) + 0.5) * (self._MAX_HALF_SIN / self._N_ANGLE)  # cell centres (floor lookup)
        alpha = 2.0 * np.arcsin(np.minimum(hs, 1.0))
        ang = -np.expm1(-alpha / c.triangulation_scale_rad) * np.exp(-0.5 * (alpha / c.viewing_angle_sigma_rad) ** 2)
        ratio = (np.arange(self._N_RATIO + 1) + 0.5) * (self._MAX_RATIO / self._N_RATIO)
        scale = np.exp(-0.5 * (np.log(ratio) / c.log_scale_sigma) ** 2)
        ang[0] = 0.0  # alpha below ~0.02 deg (float32 noise of cos near 1): no triangulation
        self._angle_lut = ang.astype(np.float32)
        self._ratio_lut = scale.astype(np.float32)

    def _buffers(self, m: int, n: int):
        """Work arrays (M, N) reused across calls (a scorer instance is not for concurrent threads)."""
        bufs = self.__dict__.setdefault("_bufs", {})
        buf = bufs.get((m, n))
        if buf is None:
            if len(bufs) > 8:
                bufs.clear()
            f = lambda: np.empty((m, n), dtype=np.float32)  # noqa: E731
            buf = bufs[(m, n)] = (f(), f(), f(), np.empty((m, n), dtype=np.intp), np.empty((m, n), dtype=np.intp))
        return buf

    def point_quality(self, alpha_rad, distance_ratio) -> np.ndarray:
        """The per-point quality ``q_geo * p_angle * p_scale`` by the formulas (exact; for tests and plots)."""
        c = self.config
        a = np.asarray(alpha_rad, dtype=float)
        r = np.asarray(distance_ratio, dtype=float)
        return (-np.expm1(-a / c.triangulation_scale_rad) * np.exp(-0.5 * (a / c.viewing_angle_sigma_rad) ** 2)
                * np.exp(-0.5 * (np.log(r) / c.log_scale_sigma) ** 2))

    def score(self, steps: StepBatch, perception: PerceptionState | None) -> np.ndarray:
        m = len(steps)
        if m == 0:
            return np.zeros(0)
        if perception is None or perception.points_world.shape[0] == 0:
            return np.zeros(m)
        ends = steps.end_poses
        if np.isnan(ends).any():
            raise InvalidInputError("NbvScorer needs each step's end pose (StepBatch.end_poses); this batch has none "
                                    "(steps read from a log?)")
        cam = perception.camera
        wfc = world_from_cameras(ends, cam)  # (M, 4, 4)
        pp = prepared_points(perception)  # points centred on the current camera, float32, cached per state
        vis = _visibility(pp, wfc, cam, self.config.n3d)  # (M, N): the features module's visibility test
        v0 = pp.P[:3].T  # (N, 3) p - c0 (float32)
        n0sq = np.maximum(pp.P[4], np.float32(1e-12))  # (N,) |p - c0|^2
        inv_n0 = np.float32(1.0) / np.sqrt(n0sq)
        delta = (pp.origin_m[None, :] - wfc[:, :3, 3]).astype(np.float32)  # (M, 3) c0 - c1
        out = np.empty(m)
        step = max(1, min(m, self.chunk_candidates))
        for c0 in range(0, m, step):  # a few candidates at a time: the work arrays stay in cache
            c1 = min(m, c0 + step)
            out[c0:c1] = self._rows(delta[c0:c1], v0, n0sq, inv_n0, vis[c0:c1])
        return out

    def _rows(self, delta, v0, n0sq, inv_n0, vis) -> np.ndarray:
        """The summed per-point quality of the candidates whose camera centres are ``c0 - delta``."""
        D, n1, q, ia, ib = self._buffers(delta.shape[0], v0.shape[0])
        np.matmul(delta, v0.T, out=D)  # (M, N) (c0 - c1) . (p - c0)
        # p - c1 = v0 + delta: |p - c1|^2 = n0^2 + 2 D + |delta|^2 and v0 . (p - c1) = n0^2 + D.  A point at a
        # camera centre (never visible) may give inf / NaN here: its index is clipped and its quality masked
        with np.errstate(divide="ignore", invalid="ignore"):
            np.multiply(D, np.float32(2.0), out=n1)
            n1 += n0sq
            n1 += (delta * delta).sum(axis=1)[:, None]
            np.sqrt(n1, out=n1)  # |p - c1|
            D += n0sq
            D *= inv_n0
            D /= n1  # cos(alpha)
            # the angle cell from sin(alpha / 2) = sqrt((1 - cos alpha) / 2); rounding below 0 gives NaN -> cell 0
            np.subtract(np.float32(1.0), D, out=D)
            np.sqrt(D, out=D)
            D *= np.float32(math.sqrt(0.5) * self._N_ANGLE / self._MAX_HALF_SIN)
            ia[...] = D
            n1 *= inv_n0 * np.float32(self._N_RATIO / self._MAX_RATIO)  # the distance ratio |p - c1| / |p - c0|
            ib[...] = n1
        self._angle_lut.take(ia, out=q, mode="clip")  # clip: beyond the table -> its last cell, NaN casts -> cell 0
        self._ratio_lut.take(ib, out=D, mode="clip")
        q *= D
        q *= vis
        return q.sum(axis=1).astype(np.float64)  # float32 sums of <= N terms in [0, 1]: ample

    def __repr__(self) -> str:
        c = self.config
        return (f"NbvScorer(a0={math.degrees(c.triangulation_scale_rad):g} deg, "
                f"s_angle={math.degrees(c.viewing_angle_sigma_rad):g} deg, s_scale={c.log_scale_sigma:g})")


__all__ = ["N3DScorer", "NaiveScorer", "NbvConfig", "NbvScorer", "OnMismatch", "QTableScorer", "SvmModel", "SvmScorer",
           "svm_features"]
