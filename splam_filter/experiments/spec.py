"""What one navigation run is: :class:`RunSpec`, validated on construction, and the names it may use.

A run is fully described by its spec (and the code's commit): the same spec gives the same record, except
for wall time.  :meth:`RunSpec.key` identifies a finished run in a results folder (every field except
``rrd``, which says where the log goes, not what is measured).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

from splam_filter.core.errors import ConfigError, UnknownNameError

#: trajectory generators: ``bernstein`` = Ruckig<GlobalBernstein> on the known grid (Table 1);
#: ``navstack`` = NavStack<InformedRRT*, TEB> on the online costmap from the range sensor (Table 2)
PLANNERS = ("bernstein", "bernstein-dir", "navstack")
#: step scorers: ``naive`` = no filter (the bare planner); the others wrap it in a SlamSafetyFilter
SCORERS = ("naive", "n3d", "svm", "nbv", "q")
#: localisation variants (see :mod:`splam_filter.experiments`)
VARIANTS = ("plain", "odom", "reloc-odom")
#: what a filter does when no recovery candidate is safe (RunSpec.no_safe; splam_filter.core.filter.NoSafePolicy)
NO_SAFE_POLICIES = ("raise", "best_effort")
START_FACINGS = ("task", "away_from_route")  # RunSpec.start_facing
CAMERA_PROFILES = ("fast", "default")
#: a run's outcomes: the navigator's, plus ``error`` (the run raised or its worker process died)
OUTCOMES = ("reached", "slam_failed", "slam_not_initialized", "collision", "planning_failed", "time_limit", "error")


def check_run_overrides(no_safe, metric_window_m, owner: str, start_facing=None, obstacle_layer=None,
                        metric_mode=None, anchored_perception=None, scan_matching=None) -> None:
    """The per-run overrides shared by :class:`RunSpec` and an experiment's config: ``no_safe`` None or one of
    :data:`NO_SAFE_POLICIES`; ``metric_window_m`` None or a finite number of metres at least the metric frame's
    ``min_path_m`` (what ``MetricFrameTracker(window_path_m=)`` accepts); ``start_facing`` None or one of
    :data:`START_FACINGS`; ``obstacle_layer``, ``anchored_perception`` and ``scan_matching`` None or a bool; ``metric_mode`` None or one
    of :data:`~splam_filter.slam.metric_frame.TRACKER_MODES`."""
    from splam_filter.slam.metric_frame import TRACKER_MODES, MetricFrameConfig

    if metric_mode is not None and metric_mode not in TRACKER_MODES:
        raise UnknownNameError("metric mode", metric_mode, TRACKER_MODES)

    for name, v in (("obstacle_layer", obstacle_layer), ("anchored_perception", anchored_perception),
                    ("scan_matching", scan_matching)):
        if v is not None and not isinstance(v, bool):
            raise ConfigError(f"{owner}{name} must be None (off) or a bool, got {v!r}")
    if start_facing is not None and start_facing not in START_FACINGS:
        raise UnknownNameError("start facing", start_facing, START_FACINGS)
    if no_safe is not None and no_safe not in NO_SAFE_POLICIES:
        raise UnknownNameError("no-safe policy", no_safe, NO_SAFE_POLICIES)
    lo = MetricFrameConfig().min_path_m
    v = metric_window_m
    if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < lo):
        raise ConfigError(f"{owner}metric_window_m must be None (the session default) or metres of odometry path "
                          f">= {lo:g}, got {v!r}")


@dataclass(frozen=True)
class RunSpec:
    """One run.  ``map``: a built-in name or a map file path; ``task``: one of the map's tasks.

    ``table``: the scorer's learned artifact (a Q table ``.npz`` for ``q``, an SvmModel ``.npz`` for ``svm``);
    None: ``q`` scores with the shipped, learned table (:mod:`splam_filter.core.shipped`); ``"prior"``: with
    the reward prior.  ``threshold``: None = the
    scorer's calibrated default (:func:`splam_filter.experiments.run.default_threshold`).  ``slam``: a
    registered SLAM backend (:mod:`splam_filter.slam.registry`).  ``camera``: ``fast`` (320x240) or
    ``default`` (640x480).  ``max_time_s``: the run's simulated time limit.  ``rrd``: where to write the
    run's rerun log (None: none).

    ``start_jitter_m`` / ``start_jitter_deg``: the robot is placed at the task's start as a person places it,
    off by a seeded normal offset of this standard deviation in each of x and y and in heading (clipped at two
    standard deviations; :meth:`start_pose`).  Without it the simulation is deterministic except for the SLAM's
    own random choices, and runs with different seeds were near copies of one run (own SLAM: the same failure to
    the frame on map1 for every seed).  0 places the robot exactly.  Records written before the field existed
    read back with 0 (they were placed exactly).

    ``no_safe``: what a filtered run does when its step is vetoed and no recovery candidate is safe --
    ``"raise"`` (stop: the run ends ``planning_failed``) or ``"best_effort"`` (run the best-scoring candidate);
    None: the variant's default (plain runs raise, odom variants go on).  Left out of :meth:`key` when None, so
    the records written before the field existed keep their keys.

    ``start_facing``: ``"away_from_route"`` turns the robot in place before SLAM starts to face away from the
    route's first leg (:class:`~splam_filter.planners.global_bernstein.FaceAwayFromRoute`; with ``bernstein-dir``
    the robot then drives it backwards, the camera on what it initialised on); ``"task"`` or None: the task's
    start heading.  Left out of :meth:`key` when None.
    ``obstacle_layer``: True lays the robot's current planar range scan over the known grid at the believed pose
    before every plan (:class:`~splam_filter.planners.costmap.ObstacleLayer`; planners on the known grid only --
    the navigation stack builds its costmap from the same scans).  Left out of :meth:`key` when None or False.
    ``metric_window_m``: fit SLAM's metric frame over only the last this many metres of odometry path
    (:class:`~splam_filter.slam.metric_frame.MetricFrameTracker` ``window_path_m``; None: the session default,
    :data:`~splam_filter.slam.session.METRIC_WINDOW_PATH_M`).  Left out of :meth:`key` when None, as ``no_safe``.
    ``metric_mode``: how the metric frame maps SLAM into the odometry frame, ``"fit"`` (None: the window fit) or
    ``"compass"`` (SLAM's heading steering the wheel odometry's distance; for a SLAM whose heading drifts less than
    the wheels', ORB-SLAM3; :class:`~splam_filter.slam.metric_frame.MetricFrameTracker`).  Left out of :meth:`key`
    when None.
    ``anchored_perception``: True plans a cycle whose SLAM tracks but whose metric frame is untrusted with the
    tracked points placed at the believed camera (``NavigatorConfig.anchored_perception``), so the filter scores it
    instead of passing it unscored.  Left out of :meth:`key` when None or False.
    ``scan_matching``: True localises against the known map as well: every cycle's range scan matched to the known
    grid corrects the belief (``NavigatorConfig.scan_matching`` with the default
    :class:`~splam_filter.planners.scan_match.ScanMatchConfig`); needs the known grid and its range sensor, i.e. a
    planner on the known grid with ``obstacle_layer``.  Left out of :meth:`key` when None or False.
    """

    map: str
    task: str = "default"
    planner: str = "bernstein"
    scorer: str = "q"
    table: str | None = None
    threshold: float | None = None
    slam: str = "own"
    variant: str = "plain"
    seed: int = 0
    camera: str = "fast"
    max_time_s: float = 300.0
    rrd: str | None = None
    start_jitter_m: float = 0.05
    start_jitter_deg: float = 3.0
    no_safe: str | None = None
    metric_window_m: float | None = None
    start_facing: str | None = None
    obstacle_layer: bool | None = None
    metric_mode: str | None = None
    anchored_perception: bool | None = None
    scan_matching: bool | None = None

    def __post_init__(self) -> None:
        from splam_filter.sim.maps import get_task, load_map
        from splam_filter.slam.registry import check_backend

        check_run_overrides(self.no_safe, self.metric_window_m, "RunSpec.", self.start_facing, self.obstacle_layer,
                            self.metric_mode, self.anchored_perception, self.scan_matching)
        if self.scan_matching and not self.obstacle_layer:
            raise ConfigError("RunSpec.scan_matching matches the range scan of the obstacle layer to the known grid: "
                              "add --obstacle-layer (a planner on the known grid), or drop --scan-matching")
        if self.obstacle_layer and self.planner == "navstack":
            raise ConfigError("RunSpec.obstacle_layer lays a scan over the known grid; the navstack planner knows no "
                              "grid (its online costmap is built from the same scans): drop --obstacle-layer")
        for name, valid in (("planner", PLANNERS), ("scorer", SCORERS), ("variant", VARIANTS),
                            ("camera", CAMERA_PROFILES)):
            if getattr(self, name) not in valid:
                raise UnknownNameError(name if name != "camera" else "camera profile", getattr(self, name), valid)
        check_backend(self.slam)  # UnknownBackendError lists the registered backends
        if not isinstance(self.map, str) or not self.map:
            raise ConfigError(f"RunSpec.map must be a built-in map name or a map file path, got {self.map!r}")
        get_task(load_map(self.map), self.task)  # MapFileError: the map's own messages / the map's tasks
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"RunSpec.seed must be an integer >= 0, got {self.seed!r}")
        if isinstance(self.max_time_s, bool) or not isinstance(self.max_time_s, (int, float)) or \
                not (math.isfinite(self.max_time_s) and self.max_time_s > 0):
            raise ConfigError(f"RunSpec.max_time_s must be a number > 0, got {self.max_time_s!r}")
        for name, hi in (("start_jitter_m", 0.5), ("start_jitter_deg", 30.0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and 0 <= v <= hi):
                raise ConfigError(f"RunSpec.{name} must be a number in [0, {hi:g}], got {v!r}")
        if self.threshold is not None and (isinstance(self.threshold, bool) or
                                           not isinstance(self.threshold, (int, float)) or not math.isfinite(self.threshold)):
            raise ConfigError(f"RunSpec.threshold must be None (the scorer's default) or a finite number, got {self.threshold!r}")
        if self.table is not None:
            if self.scorer not in ("q", "svm"):
                raise ConfigError(f"RunSpec.table is the learned artifact of the q or svm scorer; scorer {self.scorer!r} "
                                  "takes none")
            if not (self.scorer == "q" and self.table == "prior") and not Path(self.table).is_file():
                raise ConfigError(f"RunSpec.table: no such file {self.table!r}")

    # ------------------------------------------------------------ identity
    def key(self) -> str:
        """The run's identity in a results folder: canonical JSON of every field but ``rrd``."""
        d = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "rrd"}
        for name in ("no_safe", "metric_window_m", "start_facing", "obstacle_layer", "metric_mode",  # absent unless
                     "anchored_perception", "scan_matching"):
            if d[name] is None or d[name] is False:                                   # set: older folders keep keys
                del d[name]
        if d.get("metric_window_m") is not None:
            d["metric_window_m"] = float(d["metric_window_m"])
        if d["threshold"] is not None:
            d["threshold"] = float(d["threshold"])
        d["max_time_s"] = float(d["max_time_s"])
        for name in ("start_jitter_m", "start_jitter_deg"):
            d[name] = float(d[name])
        return json.dumps(d, sort_keys=True)

    def start_pose(self):
        """The run's start: the task's start moved by the seeded placement offset (class docstring)."""
        import numpy as np

        from splam_filter.core.types import Pose2D
        from splam_filter.sim.maps import get_task, load_map

        task = get_task(load_map(self.map), self.task)
        rng = np.random.default_rng((self.seed, 0x5742))  # its own stream: the navigator's rng is untouched
        dx, dy, dth = np.clip(rng.standard_normal(3), -2.0, 2.0)
        return Pose2D(task.start_x + dx * self.start_jitter_m, task.start_y + dy * self.start_jitter_m,
                      task.start_yaw_rad + math.radians(dth * self.start_jitter_deg))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "RunSpec":
        names = {f.name for f in fields(cls)}
        kw = {k: v for k, v in d.items() if k in names}
        for name in ("start_jitter_m", "start_jitter_deg"):
            kw.setdefault(name, 0.0)  # written before placement jitter existed: placed exactly
        return cls(**kw)

    def label(self) -> str:
        """A short human label: ``map1:default bernstein/q own plain seed 3``."""
        return (f"{os.path.basename(self.map)}:{self.task} {self.planner}/{self.scorer} {self.slam} {self.variant} "
                f"seed {self.seed}")


__all__ = ["CAMERA_PROFILES", "NO_SAFE_POLICIES", "START_FACINGS", "check_run_overrides", "OUTCOMES", "PLANNERS", "RunSpec", "SCORERS", "VARIANTS"]
