"""One navigation run: :func:`run_one` builds the world, robot, SLAM backend and generator stack of a
:class:`~splam_filter.experiments.spec.RunSpec`, runs the :class:`~splam_filter.sim.navigator.Navigator`
and returns a JSON-able :class:`RunRecord`.

The stacks (outermost first):

* ``bernstein``: ``SlamSafetyFilter<Ruckig<GlobalBernstein<GridPath, Bernstein>>>`` on the known grid of
  the map (:mod:`splam_filter.planners.global_bernstein`);
* ``bernstein-dir``: ``SlamSafetyFilter<SlamDirection<Ruckig<GlobalBernstein<...>>>>``: the same planner, driving
  forward or backward as the SLAM map in view decides (:mod:`splam_filter.core.direction`); with scorer ``naive``
  the direction choice alone, no filter;
* ``navstack``: ``SlamSafetyFilter<NavStack<InformedRRT*, TEB>>`` on the online costmap built from the
  range sensor (as ``examples/05_closed_loop_navigation.py``);
* scorer ``naive``: no filter at all (the bare planner);
* variant ``reloc-odom``: ``Relocalise<...>`` outermost (:mod:`splam_filter.planners.relocalise`).

Scorers and their default thresholds (:func:`default_threshold`): ``q`` scores with the shipped, learned
table of the run's camera profile (:mod:`splam_filter.core.shipped`: ``own_fast`` at 320x240, ``own_default`` at
640x480; records say ``table: shipped own_fast ...``) unless ``RunSpec.table``
names a Q table file (or ``prior``: the reward prior, threshold -10, the paper's), with the table's calibrated
threshold for the run's SLAM backend.  ORB-SLAM3 gets the shipped table's threshold MEASURED on ORB-SLAM3
transitions (``scripts/orbslam3_transfer.py``; the record says ``threshold measured for orbslam3 (N steps, F
failures)``); a backend the table has no threshold for gets the own-SLAM one and the record says ``threshold
transferred from own (not measured)``.  The shipped table was
learned with the fast camera profile and refuses another camera, so ``q`` without a table needs
``camera="fast"`` (checked before any run).  ``n3d`` with the shipped point threshold
(:func:`splam_filter.core.shipped.default_n3d`: chosen on the calibration part by the same rule).  ``svm`` scores with the
shipped SVM (:func:`splam_filter.core.shipped.default_svm`: fitted on the train part of the same transitions,
its threshold chosen on the calibration part by the same rule) unless ``RunSpec.table`` names an SvmModel file
(its recorded threshold, or 0 -- the decision boundary -- when it records none); ``nbv`` with the shipped NBV
calibration (:func:`splam_filter.core.shipped.default_nbv`: NbvConfig + threshold chosen on the replayed
calibration episodes).  Both shipped baselines were calibrated with own SLAM and the fast camera: another
camera needs an explicit model / threshold (checked before any run); another SLAM backend gets the own-SLAM
threshold and the record says it is transferred.  ``RunSpec.threshold`` overrides every default.
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from splam_filter.core.errors import ScorerUnavailableError
from splam_filter.experiments.spec import RunSpec

#: the paper's Q threshold (PTAM, its learned table); used with the reward prior
Q_THRESHOLD = -10.0
#: the SVM decision boundary (score = -decision value: >= 0 means "predicted not to fail")
SVM_THRESHOLD = 0.0
#: what every record says of a run scored by the reward prior (``RunSpec.table == "prior"``)
PRIOR_TABLE = "reward prior"
#: the ``RunSpec.table`` value that asks for the reward prior
PRIOR = "prior"


@dataclass(frozen=True)
class RunRecord:
    """The JSON line of one finished run (see :mod:`splam_filter.experiments` for the outcome definitions).

    ``success``: the variant's success definition.  ``failure_reason`` / ``failure_time_s``: the first SLAM
    failure verdict (step rule) and its sim time, whatever the outcome (an ``odom`` run may reach its goal
    through one).  ``ate_rmse_m``: Sim(3)-aligned ATE of the SLAM camera centres over the tracked frames of
    the first map (None: fewer than 3).  ``scale_drift``: over the same frames, the largest over the smallest
    true-to-SLAM scale of consecutive 0.5 m pieces (:func:`~splam_filter.core.alignment.scale_drift`; 1 = none,
    None: under 1 m tracked) -- tells a failure from collapsing scale apart from lost tracking.  ``table``: ``reward prior`` or the table file's provenance.
    ``shadow_failures``: only for a run given ``shadows`` (:func:`run_one`): per named failure rule, what it would
    have judged on the same frames (its first failure's time, reason and step errors, and how many steps it
    flagged) while the run itself was judged by its own rule.  ``stuck_passes``: how often the filter let an
    unsafe step through because it had vetoed it from the same place ``FilterConfig.max_vetoes_at_pose`` times
    already (its way out of a limit cycle).  ``load_avg``: the machine's 1/5/15-minute load
    when the run ended (ORB-SLAM3 is paced to the camera rate: a starved machine can change its tracking).
    """

    key: str
    map: str
    task: str
    planner: str
    scorer: str
    slam: str
    variant: str
    seed: int
    camera: str
    threshold: float | None
    table: str | None
    outcome: str
    success: bool
    message: str
    failure_reason: str | None
    failure_time_s: float | None
    path_length_m: float | None
    sim_time_s: float | None
    cycles: int | None
    recoveries: int | None
    vetoes: int | None
    ate_rmse_m: float | None
    ate_frames: int | None
    final_error_m: float | None
    wall_time_s: float
    rrd: str | None
    generator: str | None
    git_commit: str | None
    relocalisations: int | None = None
    scale_drift: float | None = None
    shadow_failures: dict[str, Any] | None = None
    stuck_passes: int | None = None  # steps the filter let through after vetoing them too often from one place
    load_avg: list[float] | None = None
    start_pose: list[float] | None = None  # x, y (m), yaw (deg) where the robot was placed (RunSpec.start_pose)
    start_adjustments: int | None = None  # cycles planned from a free cell next to a believed start in collision
    fusion: dict[str, int] | None = None  # odom variants: the EKF's frame counts (slam.fusion.OdometryEkf.stats)
    failure_pose: list[float] | None = None  # x, y (m), yaw (deg): the TRUE pose at the first SLAM failure verdict
    failure_view: dict[str, Any] | None = None  # what the camera faced there (sim.view.faced_surfaces: fractions)
    costmap_clears: int | None = None  # planning failures answered by clearing the online costmap (navstack)
    verdicts: dict[str, int] | None = None  # filter decisions per verdict (``unscored``: no usable SLAM perception)
    direction_switches: int | None = None  # bernstein-dir: driving-direction changes of SlamDirection
    # how the motion that broke SLAM was judged (the first failure): the outermost filter's verdict of that cycle
    # (``safe``, ``unscored``, ``vetoed_recovered``: the recovery arc, ``passed_stuck``, ...), ``no_filter``,
    # ``initialisation`` (before the first plan); None without a SLAM failure
    failure_decision: str | None = None
    # planning cycles without a usable SLAM perception, by why (not_tracking / no_metric_frame /
    # metric_frame_untrusted: NavResult.blind_cycles)
    blind_cycles: dict[str, int] | None = None
    # planning cycles given an anchored perception instead (RunSpec.anchored_perception; NavResult.anchored_cycles)
    anchored_cycles: int | None = None
    # at the run's end: the believed pose's distance to the goal and to the true pose (m; ``final_error_m`` is the
    # true pose's distance to the goal): a goal reached by belief but missed by ground truth is the belief's error
    final_belief_to_goal_m: float | None = None
    final_belief_error_m: float | None = None
    blas_threads: int | None = None  # the BLAS thread count the run was computed with (RUN_BLAS_THREADS)
    start_turn_deg: float | None = None  # RunSpec.start_facing: the in-place turn before SLAM started
    # the first failure verdict's errors (step rule: step_translation_error_m, step_rotation_error_deg; absolute
    # rule: position_error_m, angle_error_deg; None where not computed): how far over its bound a failure was
    failure_errors: dict[str, float | None] | None = None
    # RunSpec.scan_matching: the cycles' scan matches by status and the accepted corrections' sizes
    # (NavResult.scan_matches); None without scan matching
    scan_matches: dict[str, Any] | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def default_threshold(spec: RunSpec, table=None) -> float | None:
    """The threshold a run uses: ``spec.threshold``, else the scorer's calibrated default (module docstring);
    None for ``naive`` (no filter).  :class:`ScorerUnavailableError` for ``nbv`` without one."""
    if spec.scorer == "naive":
        return None
    if spec.threshold is not None:
        return float(spec.threshold)
    if spec.scorer in ("svm", "nbv", "n3d"):
        return _baseline(spec)[1]
    return _q_threshold(spec, table)[0]


def _baseline(spec: RunSpec):
    """(scorer, threshold, description) of an ``svm`` / ``nbv`` run: the shipped baseline or the given SvmModel
    file, at ``spec.threshold`` or the artifact's calibrated threshold (module docstring)."""
    from splam_filter.core import shipped
    from splam_filter.core.errors import BaselineArtifactError
    from splam_filter.core.scorers import SvmScorer

    if (why := unavailable_reason(spec)) is not None:
        raise ScorerUnavailableError(why)
    if spec.scorer == "svm" and spec.table is not None:
        try:
            b = shipped.load_svm_baseline(spec.table)
            scorer, th, desc, backend = b.scorer, b.threshold, f"svm model {os.path.basename(spec.table)}", b.backend
        except BaselineArtifactError:  # a plain SvmModel.save file: no metadata, the decision boundary
            scorer, th, backend = SvmScorer.load(spec.table), SVM_THRESHOLD, None
            desc = f"svm model {os.path.basename(spec.table)} (no calibrated threshold recorded: decision boundary)"
    else:
        b = {"svm": shipped.default_svm, "nbv": shipped.default_nbv,
             "n3d": shipped.default_n3d}[spec.scorer](shipped.name_for_camera(spec.camera))
        scorer, th, desc, backend = b.scorer, b.threshold, b.describe(), b.backend
    if spec.threshold is not None:
        return scorer, float(spec.threshold), desc
    if backend is not None and backend != spec.slam:
        desc += f"; threshold transferred from {backend} (not measured)"
    return scorer, float(th), desc


def _q_threshold(spec: RunSpec, table) -> tuple[float, str]:
    """(threshold, note) of a q run: the table's calibrated one for the backend (another backend than own: where
    it was measured, in the note), else own SLAM's (transferred, said in the note), else the paper's -10 (the
    reward prior, or a table that records none)."""
    if table is None and spec.table != PRIOR:
        from splam_filter.core.shipped import default_table, name_for_camera

        table = default_table(name_for_camera(spec.camera))
    if table is not None:
        ths = table.metadata.get("thresholds") or {}
        if ths.get(spec.slam) is not None:
            prov = (table.metadata.get("threshold_provenance") or {}).get(spec.slam)
            if spec.slam == "own" or not prov:
                return float(ths[spec.slam]), ""
            return float(ths[spec.slam]), (f"threshold measured for {spec.slam} ({prov.get('steps')} steps, "
                                           f"{prov.get('failures')} failures)")
        if ths.get("own") is not None:
            return float(ths["own"]), "threshold transferred from own (not measured)"
    return Q_THRESHOLD, ""



#: per scorer: what a camera profile must ship for it, why that depends on the resolution, and what to give instead
_SHIPPED_NEEDS = {
    "svm": ("SVM was fitted", "N3D depends on the resolution", "give a model fitted for this one (eval --svm-model FILE)"),
    "q": ("Q table was learned", "a table refuses another camera", "give a table learned for this one (eval --table FILE)"),
    "n3d": ("N3D threshold was calibrated", "N3D counts points, which depends on the resolution",
            "give one (eval --threshold n3d=VALUE)"),
    "nbv": ("NBV threshold was calibrated", "the score counts points, which depends on the resolution",
            "give one (eval --threshold nbv=VALUE)"),
}


def unavailable_reason(spec: RunSpec) -> str | None:
    """Why ``spec`` cannot run with what is built and given (None: it can); checked before any run."""
    from splam_filter.core.shipped import PROFILE_NAMES, is_shipped

    if spec.scorer not in _SHIPPED_NEEDS:
        return None
    given = spec.table is not None if spec.scorer in ("svm", "q") else spec.threshold is not None
    name = PROFILE_NAMES.get(spec.camera)
    if given or (name and is_shipped(name, spec.scorer)):
        return None
    what, why, fix = _SHIPPED_NEEDS[spec.scorer]
    have = sorted(p for p, n in PROFILE_NAMES.items() if is_shipped(n, spec.scorer))
    return (f"no shipped {what} with the {spec.camera} camera profile ({why}; shipped for: {', '.join(have) or 'none'}):"
            f" run with one of those (eval --camera ...), or {fix}")


def build_scorer(spec: RunSpec, camera=None):
    """(scorer, threshold, table description) of ``spec``; ``(None, None, None)`` for ``naive``."""
    from splam_filter.core.scorers import N3DScorer, QTableScorer

    if spec.scorer == "naive":
        return None, None, None
    if spec.scorer == "q":
        from splam_filter.core.qtable import QTable

        if spec.table == PRIOR:
            return QTableScorer(QTable.from_reward_prior()), default_threshold(spec), PRIOR_TABLE
        if spec.table is None:
            from splam_filter.core.shipped import default_table, name_for_camera

            name = name_for_camera(spec.camera)
            table, desc = default_table(name), f"shipped {name} (learned)"
        else:
            table = QTable.load(spec.table)
            desc = table.provenance
        th, note = _q_threshold(spec, table)
        if spec.threshold is not None:
            th, note = float(spec.threshold), ""
        return QTableScorer(table), th, desc + (f"; {note}" if note else "")
    return _baseline(spec)


def build_generator(spec: RunSpec, hub=None):
    """The generator stack of ``spec`` (module docstring) and its threshold / table description."""
    from splam_filter.core.filter import FilterConfig, NoSafePolicy, SlamSafetyFilter

    if spec.planner in ("bernstein", "bernstein-dir"):
        from splam_filter.planners.global_bernstein import GlobalBernstein
        from splam_filter.planners.ruckig_param import RuckigTimeParametrizer

        inner = RuckigTimeParametrizer(GlobalBernstein())
        if spec.planner == "bernstein-dir":
            from splam_filter.core.direction import DirectionConfig, SlamAwareDirection

            inner = SlamAwareDirection(inner, DirectionConfig(n3d=FilterConfig().n3d), hub=hub)
    else:
        from splam_filter.planners.informed_rrt import InformedRRTConfig, InformedRRTPlanner
        from splam_filter.planners.nav_stack import NavStack
        from splam_filter.teb import TebConfig, TebOptimizer

        inner = NavStack(InformedRRTPlanner(InformedRRTConfig(max_iterations=600)), TebOptimizer(TebConfig()))
    scorer, threshold, table = build_scorer(spec)
    if scorer is None:
        return inner, None, None
    # odom variants keep going through SLAM failures, so a step with no safe recovery does not stop the robot:
    # it runs the highest-scoring candidate (VETOED_NO_SAFE); plain runs stop there, as the paper's robot would
    no_safe = NoSafePolicy.BEST_EFFORT if spec.variant in ("odom", "reloc-odom") else NoSafePolicy.RAISE
    if spec.no_safe is not None:  # RunSpec.no_safe overrides the variant's default
        no_safe = NoSafePolicy(spec.no_safe)
    return (SlamSafetyFilter(inner, scorer, FilterConfig(threshold=threshold, no_safe_policy=no_safe), hub=hub),
            threshold, table)


class _TrajectoryJudge:
    """A :class:`~splam_filter.loop.Judge` that passes every frame to the run's SLAM judge and keeps the
    estimated and true camera centres of the tracked frames of SLAM's first map (for the ATE).  ``shadows``:
    named :class:`~splam_filter.slam.failure.FailureConfig` s judged on the same frames and steps by their own
    monitors, which never end the run (:meth:`shadow_report`)."""

    def __init__(self, inner, session, shadows=None) -> None:
        from splam_filter.slam.failure import FailureMonitor

        self.inner = inner
        self.session = session
        self.map_id = None
        self.est: list[np.ndarray] = []
        self.gt: list[np.ndarray] = []
        self.shadows = {name: FailureMonitor(cfg) for name, cfg in (shadows or {}).items()}
        self._flagged: dict[str, set[int]] = {name: set() for name in self.shadows}

    def judge(self, frame):
        from splam_filter.slam.session import TRACKED

        verdict = self.inner.judge(frame)
        out = self.session.last
        for name, monitor in self.shadows.items():
            v = monitor.update(out, frame.world_from_camera)
            if v.failed:
                self._flagged[name].add(v.step_index)
        if out is not None and out.tracking in TRACKED:
            if self.map_id is None:
                self.map_id = out.map_id
            if out.map_id == self.map_id:
                self.est.append(np.asarray(out.slam_from_camera, dtype=float)[:3, 3].copy())
                self.gt.append(np.asarray(frame.world_from_camera, dtype=float)[:3, 3].copy())
        return verdict

    def begin_step(self) -> None:
        self.inner.begin_step()
        for monitor in self.shadows.values():
            monitor.begin_step()

    def end_step(self):
        for name, monitor in self.shadows.items():
            v = monitor.end_step()
            if v is not None and v.failed:
                self._flagged[name].add(v.step_index)
        return self.inner.end_step() if hasattr(self.inner, "end_step") else None

    def shadow_report(self) -> dict[str, Any] | None:
        """Per shadow rule: its first failure (sim time, reason, step errors) or None, and the steps it flagged."""
        if not self.shadows:
            return None
        report: dict[str, Any] = {}
        for name, monitor in self.shadows.items():
            f = monitor.first_failure
            report[name] = {
                "failure_time_s": None if f is None else float(f.timestamp_s),
                "failure_reason": None if f is None else f.reason.value,
                "step_translation_error_m": None if f is None or np.isnan(f.step_translation_error_m)
                else float(f.step_translation_error_m),
                "step_rotation_error_deg": None if f is None or np.isnan(f.step_rotation_error_deg)
                else float(f.step_rotation_error_deg),
                "steps_flagged": len(self._flagged[name]), "steps": int(monitor.step_index)}
        return report

    def ate(self) -> tuple[float | None, int]:
        from splam_filter.core.alignment import ate_rmse

        if len(self.est) < 3:
            return None, len(self.est)
        return float(ate_rmse(np.array(self.est), np.array(self.gt), align="sim3").rmse_m), len(self.est)

    def scale_drift(self) -> float | None:
        from splam_filter.core.alignment import scale_drift

        return scale_drift(np.array(self.est), np.array(self.gt), 0.5) if len(self.est) >= 2 else None


#: the planners' soft wall-clock budget per request in an evaluation (s).  The navigator's 2 s default let the
#: Bernstein planner give up under load (training:walk_sw, load 17: a solve succeeded, its refinement hit
#: max_iter, the budget was spent, PLANNING_FAILED), so outcomes depended on the machine.  Simulated time does
#: not advance while the robot plans, so a generous budget only costs wall time; each IPOPT solve stays bounded
#: by its iteration limit and the number of initial guesses, which keeps runs deterministic.
EVAL_PLAN_BUDGET_S = 30.0


def _navigator_config(spec: RunSpec):
    from splam_filter.sim.navigator import NavigatorConfig

    odom = spec.variant in ("odom", "reloc-odom")  # SLAM fused with wheel odometry (slam.fusion.OdometryEkf)
    facing = None
    if spec.start_facing == "away_from_route":
        from splam_filter.planners.global_bernstein import FaceAwayFromRoute

        facing = FaceAwayFromRoute()
    return NavigatorConfig(max_time_s=float(spec.max_time_s), max_cycles=10_000, localization="slam",
                           stop_on_slam_failure=not odom, plan_time_budget_s=EVAL_PLAN_BUDGET_S,
                           start_facing=facing, anchored_perception=bool(spec.anchored_perception),
                           scan_matching=_scan_matching(spec))


def _scan_matching(spec: RunSpec):
    if not spec.scan_matching:
        return None
    from splam_filter.planners.scan_match import ScanMatchConfig

    return ScanMatchConfig()


#: BLAS threads every run is computed with.  OpenBLAS sums in an order that depends on its thread count, and a
#: closed-loop run is chaotic (a last-digit difference in a bundle adjustment moves a keyframe, a plan, a step): the
#: same spec at 848e20f drove 17.26 m with one BLAS thread and 16.81 m with two (map2, q, seed 0; both reached, 0.31 m
#: off).  The eval's worker processes inherit ``OMP_NUM_THREADS=1``, but a run made in-process, by a script or by a
#: Ray task need not: :func:`run_one` pins it itself (threadpoolctl), so a run is a function of its spec wherever it runs.
RUN_BLAS_THREADS = 1


def run_one(spec: RunSpec, *, failure=None, shadows=None, listeners=(), metric_window_path_m="default") -> RunRecord:
    """Run ``spec`` once (module docstring).  Raises on a broken setup; the eval runner records that as ``error``.
    BLAS runs on :data:`RUN_BLAS_THREADS` thread(s) for the run (``RunRecord.blas_threads``).

    ``failure``: a :class:`~splam_filter.slam.failure.FailureConfig` that judges the run instead of the
    navigator's default (the rule studies of ``scripts/failure_rule_shadow.py``; ``eval`` never passes one).
    ``shadows``: ``{name: FailureConfig}`` judged on the same frames without ending the run; what each would
    have judged is in ``RunRecord.shadow_failures``.
    ``listeners``: callables subscribed to the run's :class:`~splam_filter.core.events.EventHub` (every event of
    the world, SLAM, filter and navigator; ``scripts/trace_run.py`` prints each filter decision this way).
    ``metric_window_path_m``: the SLAM session's metric-frame path window
    (:data:`~splam_filter.slam.session.METRIC_WINDOW_PATH_M` by default; ``scripts/metric_window_study.py``)."""
    from threadpoolctl import threadpool_info, threadpool_limits

    with threadpool_limits(limits=RUN_BLAS_THREADS, user_api="blas"):
        blas = sorted({int(p["num_threads"]) for p in threadpool_info() if p.get("user_api") == "blas"})
        rec = _run_one(spec, failure=failure, shadows=shadows, listeners=listeners,
                       metric_window_path_m=metric_window_path_m)
    return replace(rec, blas_threads=blas[0] if len(blas) == 1 else None)


def _run_one(spec: RunSpec, *, failure, shadows, listeners, metric_window_path_m) -> RunRecord:
    os.environ.setdefault("MUJOCO_GL", "egl")
    from collections import Counter

    from splam_filter.core.events import EventHub
    from splam_filter.core.filter import Verdict
    from splam_filter.core.types import Goal
    from splam_filter.demo import _git_commit
    from splam_filter.loop import Perception, slam_perception
    from splam_filter.sim.maps import get_task, load_map
    from splam_filter.sim.navigator import Navigator, map_knowledge
    from splam_filter.sim.robot import DiffDriveRobot
    from splam_filter.sim.world import CameraConfig, World
    from splam_filter.slam.registry import make_backend

    t_wall = time.perf_counter()
    if (why := unavailable_reason(spec)) is not None:
        raise ScorerUnavailableError(why)
    nav_cfg = _navigator_config(spec)
    if failure is not None:
        from splam_filter.core.errors import ConfigError
        from splam_filter.slam.failure import FailureConfig

        if not isinstance(failure, FailureConfig):
            raise ConfigError(f"run_one: failure must be a FailureConfig, got {type(failure).__name__}")
        nav_cfg = replace(nav_cfg, failure=failure)
    map_spec = load_map(spec.map)
    task = get_task(map_spec, spec.task)
    camera = CameraConfig.fast() if spec.camera == "fast" else CameraConfig.default()
    hub = EventHub() if spec.rrd or listeners else None
    for listener in listeners:
        if not callable(listener):
            raise TypeError(f"run_one: a listener must be callable(event), got {type(listener).__name__}")
        hub.subscribe(listener)
    logger = None
    with World.from_spec(map_spec, camera=camera) as world:
        if spec.rrd:
            from splam_filter.rerun_log import RerunLogger

            os.makedirs(os.path.dirname(os.path.abspath(spec.rrd)), exist_ok=True)
            logger = RerunLogger(spec.rrd, recording_id=spec.key()).attach(hub)  # RerunConfig: images at 2 Hz
            logger.log_map(map_spec)
            logger.log_camera(world.camera_model())
        gen, threshold, table = build_generator(spec, hub)
        start = spec.start_pose()
        robot = DiffDriveRobot(world, start=start, hub=hub)
        cam_model = world.camera_model()
        backend = make_backend(spec.slam, cam_model, seed=spec.seed, hub=hub)
        try:
            pkw = session_metric_window(spec, metric_window_path_m)
            base = slam_perception(backend, world, failure=nav_cfg.failure, hub=hub, backend_name=spec.slam, **pkw)
            judge = _TrajectoryJudge(base.judge, base.source, shadows)
            kw: dict[str, Any] = map_knowledge(map_spec, world, known_map=spec.planner != "navstack",
                                               obstacle_layer=bool(spec.obstacle_layer))
            source = base.source
            if spec.variant in ("odom", "reloc-odom"):
                from splam_filter.slam.fusion import OdometryEkf

                source = OdometryEkf(base.source)
            if spec.variant == "reloc-odom":
                from splam_filter.planners.relocalise import RelocalisationShim

                gen = RelocalisationShim(gen, hub=hub)
            nav = Navigator(robot, gen, Perception(source, judge), nav_cfg, hub=hub, backend_name=spec.slam, **kw)
            res = nav.run(start,
                          Goal(task.goal_x, task.goal_y, task.goal_tolerance_m), np.random.default_rng(spec.seed))
        finally:
            backend.close()
            if logger is not None:
                logger.close()
    verdicts = Counter(d.verdict for d in res.decisions)
    ate, n_ate = judge.ate()
    fp, view = res.failure_pose, None
    if fp is not None:
        from splam_filter.sim.view import faced_surfaces

        view = faced_surfaces(map_spec, fp, 2.0 * math.atan(0.5 * cam_model.width_px / cam_model.fx)).to_dict()
    outcome = res.outcome.value
    # success by ground truth: the navigator ends REACHED only when the believed pose is in the goal disc
    success = outcome == "reached" and res.final_error_to_goal_m <= task.goal_tolerance_m + 1e-9
    fail = res.failure
    return RunRecord(
        key=spec.key(), map=spec.map, task=spec.task, planner=spec.planner, scorer=spec.scorer, slam=spec.slam,
        variant=spec.variant, seed=spec.seed, camera=spec.camera, threshold=threshold, table=table,
        outcome=outcome, success=bool(success),
        message=res.message if outcome != "reached" or success else
        f"{res.message}; but {res.final_error_to_goal_m:.2f} m from the goal by ground truth",
        failure_reason=None if fail is None else fail.reason.value,
        failure_time_s=None if fail is None else float(fail.timestamp_s),
        path_length_m=float(res.distance_m), sim_time_s=float(res.sim_time_s), cycles=int(res.cycles),
        recoveries=int(verdicts.get(Verdict.VETOED_RECOVERED, 0) + verdicts.get(Verdict.VETOED_NO_SAFE, 0)),
        vetoes=int(res.n_vetoes), ate_rmse_m=ate, ate_frames=n_ate,
        final_error_m=float(res.final_error_to_goal_m), wall_time_s=time.perf_counter() - t_wall,
        rrd=spec.rrd, generator=repr(gen), git_commit=_git_commit(),
        relocalisations=gen.attempts if spec.variant == "reloc-odom" else None, scale_drift=judge.scale_drift(),
        shadow_failures=judge.shadow_report(), stuck_passes=int(verdicts.get(Verdict.PASSED_STUCK, 0)),
        load_avg=[round(x, 2) for x in os.getloadavg()],
        start_pose=[round(start.x, 4), round(start.y, 4), round(math.degrees(start.yaw), 3)],
        start_adjustments=len(res.start_adjustments), costmap_clears=len(res.costmap_clears),
        fusion=source.stats() if hasattr(source, "stats") else None,
        failure_pose=None if fp is None else [round(fp.x, 4), round(fp.y, 4), round(math.degrees(fp.yaw), 3)],
        failure_view=view, verdicts={v.value: int(n) for v, n in sorted(verdicts.items(), key=lambda kv: kv[0].value)},
        direction_switches=_direction_switches(gen), failure_decision=_failure_decision(res),
        blind_cycles=dict(res.blind_cycles), start_turn_deg=res.start_turn_deg, failure_errors=_failure_errors(fail),
        anchored_cycles=int(res.anchored_cycles) if spec.anchored_perception else None,
        scan_matches=res.scan_matches, **_final_belief(res, task))


def _final_belief(res, task) -> dict[str, float | None]:
    """``RunRecord.final_belief_to_goal_m`` / ``final_belief_error_m`` from ``NavResult.final_belief``."""
    b, p = res.final_belief, res.final_pose
    if b is None:
        return {"final_belief_to_goal_m": None, "final_belief_error_m": None}
    return {"final_belief_to_goal_m": round(math.hypot(b.x - task.goal_x, b.y - task.goal_y), 4),
            "final_belief_error_m": round(math.hypot(b.x - p.x, b.y - p.y), 4)}


def _failure_errors(fail) -> dict[str, float | None] | None:
    """``RunRecord.failure_errors`` from the first :class:`~splam_filter.slam.failure.FailureVerdict` (None: none)."""
    if fail is None:
        return None
    out: dict[str, float | None] = {}
    for name in ("step_translation_error_m", "step_rotation_error_deg", "position_error_m", "angle_error_deg"):
        v = getattr(fail, name, None)
        out[name] = round(float(v), 4) if v is not None and math.isfinite(float(v)) else None
    return out


def _failure_decision(res) -> str | None:
    """``RunRecord.failure_decision`` from a :class:`~splam_filter.sim.navigator.NavResult`."""
    if res.failure is None:
        return None
    if res.failure_in_init or res.failure_decisions is None:
        return "initialisation"
    return res.failure_decisions[-1] if res.failure_decisions else "no_filter"


def session_metric_window(spec: RunSpec, override: Any = "default") -> dict[str, Any]:
    """The SLAM session's metric-frame keyword for ``spec``: ``run_one``'s ``metric_window_path_m`` when given,
    else ``RunSpec.metric_window_m`` when set, else nothing (the session default); with ``RunSpec.metric_mode``
    set, also the session's ``metric_mode``."""
    kw: dict[str, Any] = {} if spec.metric_mode is None else {"metric_mode": spec.metric_mode}
    if override != "default":
        return {**kw, "metric_window_path_m": override}
    if spec.metric_window_m is not None:
        return {**kw, "metric_window_path_m": float(spec.metric_window_m)}
    return kw


def _direction_switches(gen) -> int | None:
    from splam_filter.core.direction import SlamAwareDirection
    from splam_filter.core.wrapper import GeneratorWrapper

    layers = gen.layers() if isinstance(gen, GeneratorWrapper) else (gen,)
    found = [g.switches for g in layers if isinstance(g, SlamAwareDirection)]
    return int(sum(found)) if found else None


def error_record(spec: RunSpec, message: str, wall_time_s: float = 0.0) -> RunRecord:
    """The record of a run that raised (or whose worker process died): outcome ``error``, the message kept."""
    from splam_filter.demo import _git_commit

    return RunRecord(key=spec.key(), map=spec.map, task=spec.task, planner=spec.planner, scorer=spec.scorer,
                     slam=spec.slam, variant=spec.variant, seed=spec.seed, camera=spec.camera,
                     threshold=spec.threshold, table=spec.table, outcome="error", success=False, message=message,
                     failure_reason=None, failure_time_s=None, path_length_m=None, sim_time_s=None, cycles=None,
                     recoveries=None, vetoes=None, ate_rmse_m=None, ate_frames=None, final_error_m=None,
                     wall_time_s=float(wall_time_s), rrd=spec.rrd, generator=None, git_commit=_git_commit())


__all__ = ["PRIOR_TABLE", "Q_THRESHOLD", "RunRecord", "SVM_THRESHOLD", "build_generator",
           "build_scorer", "default_threshold", "error_record", "run_one", "unavailable_reason"]
