"""The named experiments (the paper's tables on our maps) and how command-line flags compose with them.

An :class:`ExperimentConfig` is a list of :class:`Group` s (each a product of maps x tasks x planners x
SLAM backends x variants x scorers) run ``runs`` times with seeds ``seed .. seed + runs - 1``.  Flags
override a named experiment field by field (``--scorer naive,q`` replaces the scorers of every group;
duplicated runs collapse, since a run is its :class:`RunSpec` key).

* ``table1``: maps map1-3, task ``default``, planner ``bernstein``; scorers naive, svm, n3d, nbv, q with own
  SLAM, and naive, q with ORB-SLAM3; 10 runs (Table 1 of the paper).
* ``table2``: maps map5-7, planner ``navstack``, ORB-SLAM3; naive and q, each plain / odom / reloc-odom;
  15 runs (Table 2).
* ``steps``: the steps-till-failure experiment, a filtered random walk rather than navigation runs: its own
  config and runner in :mod:`splam_filter.experiments.steps` (``named_experiment("steps")`` says so).
* ``quick`` (``--quick``): map1, naive and q, own SLAM, fast camera, 45 s of simulated time (own SLAM initialises
  there after the look-around, ~30 s), 1 run each:
  the end-to-end check CI runs (a few minutes on 2 cores).

Every scorer has a shipped default (the Q table, the SVM, the NBV calibration; :mod:`splam_filter.core.shipped`).
Runs a named experiment lists that cannot run with what is given (e.g. a shipped artifact with another camera
profile) are left out with a note (:attr:`ExperimentPlan.not_run`, written to ``config.json`` and the
report); asking for them explicitly with a flag is an error instead.
"""

from __future__ import annotations

import itertools
import os
from dataclasses import asdict, dataclass, field, replace
from typing import Any

from splam_filter.core.errors import ConfigError, ScorerUnavailableError, UnknownNameError
from splam_filter.experiments.run import unavailable_reason
from splam_filter.experiments.spec import CAMERA_PROFILES, PLANNERS, SCORERS, VARIANTS, RunSpec, check_run_overrides

EXPERIMENTS = ("table1", "table2", "steps", "quick", "demo")


@dataclass(frozen=True)
class Group:
    """One product of runs: every map x task x planner x slam x variant x scorer."""

    maps: tuple[str, ...]
    tasks: tuple[str, ...] = ("default",)
    planners: tuple[str, ...] = ("bernstein",)
    slams: tuple[str, ...] = ("own",)
    variants: tuple[str, ...] = ("plain",)
    scorers: tuple[str, ...] = ("naive", "q")


@dataclass(frozen=True)
class ExperimentConfig:
    """A resolved experiment: its groups, runs and seeds, and the settings shared by every run.

    ``tables``: scorer -> artifact file (``q``: a Q table, ``svm``: an SvmModel); ``thresholds``: scorer ->
    threshold (absent: the scorer's calibrated default).  ``rrd``: write one ``.rrd`` per run under
    ``OUT/rrd/``.  ``no_safe``: every run's ``RunSpec.no_safe`` (None: the variant's default); ``metric_window_m``: every
    run's ``RunSpec.metric_window_m``; ``start_facing``: every run's ``RunSpec.start_facing``; ``obstacle_layer``: every
    run's ``RunSpec.obstacle_layer``; ``metric_mode``: every run's ``RunSpec.metric_mode``; ``anchored_perception``: every
    run's ``RunSpec.anchored_perception``; ``scan_matching``: every run's ``RunSpec.scan_matching``.
    """

    name: str
    groups: tuple[Group, ...]
    runs: int = 1
    seed: int = 0
    camera: str = "fast"
    max_time_s: float = 300.0
    tables: tuple[tuple[str, str], ...] = ()
    thresholds: tuple[tuple[str, float], ...] = ()
    rrd: bool = True
    no_safe: str | None = None
    metric_window_m: float | None = None
    start_facing: str | None = None
    obstacle_layer: bool | None = None
    metric_mode: str | None = None
    anchored_perception: bool | None = None
    scan_matching: bool | None = None

    def __post_init__(self) -> None:
        if isinstance(self.runs, bool) or not isinstance(self.runs, int) or self.runs < 1:
            raise ConfigError(f"runs must be an integer >= 1, got {self.runs!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"seed must be an integer >= 0, got {self.seed!r}")
        if self.camera not in CAMERA_PROFILES:
            raise UnknownNameError("camera profile", self.camera, CAMERA_PROFILES)
        check_run_overrides(self.no_safe, self.metric_window_m, "", self.start_facing, self.obstacle_layer,
                            self.metric_mode, self.anchored_perception, self.scan_matching)
        for s, _ in self.tables + self.thresholds:
            if s not in SCORERS:
                raise UnknownNameError("scorer", s, SCORERS)
        for s, _ in self.tables:
            if s not in ("q", "svm"):
                raise ConfigError(f"only the q (Q table) and svm (SVM model) scorers take a file, not {s!r}")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        for name in ("no_safe", "metric_window_m", "start_facing", "obstacle_layer", "metric_mode",  # absent unless
                     "anchored_perception", "scan_matching"):                             # set: older folders resume
            if d[name] is None or d[name] is False:
                del d[name]
        return d


@dataclass(frozen=True)
class ExperimentPlan:
    """The runs of an experiment: ``specs`` to run and ``not_run`` (label, reason) of those left out."""

    config: ExperimentConfig
    specs: tuple[RunSpec, ...]
    not_run: tuple[tuple[str, str], ...] = field(default=())

    def planned_counts(self) -> dict[str, int]:
        """Runs planned per report row (map, task, planner, slam, variant, scorer) -- for "9/15" counts."""
        out: dict[str, int] = {}
        for s in self.specs:
            k = row_key(s.to_dict())
            out[k] = out.get(k, 0) + 1
        return out


def row_key(d: dict[str, Any]) -> str:
    """The report row of a spec or record: map:task planner slam variant scorer."""
    return f"{os.path.basename(str(d['map']))}:{d['task']} {d['planner']} {d['slam']} {d['variant']} {d['scorer']}"


def named_experiment(name: str) -> ExperimentConfig:
    """The experiment ``name`` (module docstring) with its defaults."""
    if name == "table1":
        maps = ("map1", "map2", "map3")
        return ExperimentConfig("table1", (
            Group(maps, planners=("bernstein",), slams=("own",), scorers=("naive", "svm", "n3d", "nbv", "q")),
            Group(maps, planners=("bernstein",), slams=("orbslam3",), scorers=("naive", "q"))), runs=10)
    if name == "table2":
        return ExperimentConfig("table2", (
            Group(("map5", "map6", "map7"), planners=("navstack",), slams=("orbslam3",),
                  variants=("plain", "odom", "reloc-odom"), scorers=("naive", "q")),), runs=15)
    if name == "quick":
        return ExperimentConfig("quick", (Group(("map1",), scorers=("naive", "q")),), runs=1, max_time_s=45.0)
    if name == "demo":  # `splam-filter demo`, the README's first command: naive and filtered side by side
        # on the training map (where the table was learned: not an evaluation map), driving the route backwards
        # (start facing away from it, SlamDirection), where the filter measurably gets the robot to the goal
        # (docs/results/eval/training_dir_away_w3_1085afc); the Table 1 maps are `eval table1`
        return ExperimentConfig("demo", (Group(("training",), planners=("bernstein-dir",), scorers=("naive", "q")),),
                                runs=1, max_time_s=120.0, start_facing="away_from_route", metric_window_m=3.0)
    if name == "steps":
        raise ConfigError("steps is the steps-till-failure experiment (filtered random walks, not navigation runs): "
                          "build it with splam_filter.experiments.steps.StepsConfig / run_steps, or run "
                          "splam-filter eval steps")
    raise UnknownNameError("experiment", name, EXPERIMENTS)


def _names(value, valid, what: str) -> tuple[str, ...]:
    out = tuple(v.strip() for v in (value.split(",") if isinstance(value, str) else value) if v.strip())
    if not out:
        raise ConfigError(f"--{what} needs at least one name; valid: {', '.join(valid)}")
    if valid is not None:
        for v in out:
            if v not in valid:
                raise UnknownNameError(what, v, valid)
    return out


def compose(base: ExperimentConfig | None, *, maps=None, tasks=None, planners=None, scorers=None, slams=None,
            variants=None, runs=None, seed=None, camera=None, max_time_s=None, tables=None, thresholds=None,
            rrd=None, no_safe=None, metric_window_m=None, start_facing=None,
            obstacle_layer=None, metric_mode=None, anchored_perception=None,
            scan_matching=None) -> tuple[ExperimentConfig, set[str]]:
    """``base`` with the given fields replaced (every group); without a base, one group from the flags
    (defaults: task default, planner bernstein, own SLAM, plain, scorers naive and q).  Returns the config
    and the set of fields given explicitly (an explicitly requested run that cannot run is an error)."""
    from splam_filter.slam.registry import backend_names

    explicit = {k for k, v in dict(maps=maps, tasks=tasks, planners=planners, scorers=scorers, slams=slams,
                                   variants=variants).items() if v is not None}
    if base is None:
        if maps is None:
            raise ConfigError("eval needs an experiment (table1, table2, steps, --quick) or at least --map")
        base = ExperimentConfig("custom", (Group(("map1",)),))
    over = {}
    if maps is not None:
        over["maps"] = _names(maps, None, "map")
    if tasks is not None:
        over["tasks"] = _names(tasks, None, "task")
    if planners is not None:
        over["planners"] = _names(planners, PLANNERS, "planner")
    if scorers is not None:
        over["scorers"] = _names(scorers, SCORERS, "scorer")
    if slams is not None:
        over["slams"] = _names(slams, backend_names(), "slam")
    if variants is not None:
        over["variants"] = _names(variants, VARIANTS, "variant")
    groups = tuple(dict.fromkeys(replace(g, **over) for g in base.groups))
    kw: dict[str, Any] = {"groups": groups}
    for k, v in dict(runs=runs, seed=seed, camera=camera, max_time_s=max_time_s, rrd=rrd, no_safe=no_safe,
                 metric_window_m=metric_window_m, start_facing=start_facing, obstacle_layer=obstacle_layer,
                 metric_mode=metric_mode, anchored_perception=anchored_perception,
                 scan_matching=scan_matching).items():
        if v is not None:
            kw[k] = v
    if tables is not None:
        kw["tables"] = tuple(sorted(dict(base.tables, **dict(tables)).items()))
    if thresholds is not None:
        kw["thresholds"] = tuple(sorted(dict(base.thresholds, **dict(thresholds)).items()))
    return replace(base, **kw), explicit


def plan_experiment(cfg: ExperimentConfig, out_dir: str | os.PathLike, *, explicit: set[str] = frozenset()) -> ExperimentPlan:
    """Every RunSpec of ``cfg`` (validated: a bad map file or task stops here, before any run).  A run that
    cannot run yet is left out with its reason, unless the field that asked for it was given explicitly
    (then :class:`ScorerUnavailableError`)."""
    tables, thresholds = dict(cfg.tables), dict(cfg.thresholds)
    specs: list[RunSpec] = []
    not_run: dict[str, str] = {}
    for g in cfg.groups:
        for m, t, p, sl, v, sc in itertools.product(g.maps, g.tasks, g.planners, g.slams, g.variants, g.scorers):
            for i in range(cfg.runs):
                seed = cfg.seed + i
                base = RunSpec(map=m, task=t, planner=p, scorer=sc, table=tables.get(sc), threshold=thresholds.get(sc),
                               slam=sl, variant=v, seed=seed, camera=cfg.camera, max_time_s=float(cfg.max_time_s),
                               no_safe=cfg.no_safe, metric_window_m=cfg.metric_window_m,
                               start_facing=cfg.start_facing, obstacle_layer=cfg.obstacle_layer,
                               metric_mode=cfg.metric_mode, anchored_perception=cfg.anchored_perception,
                               scan_matching=cfg.scan_matching)
                why = unavailable_reason(base)
                if why is not None:
                    if "scorers" in explicit:
                        raise ScorerUnavailableError(why)
                    not_run.setdefault(sc, why)
                    continue
                rrd = None
                if cfg.rrd:
                    name = f"{os.path.splitext(os.path.basename(m))[0]}_{t}_{p}_{sl}_{v}_{sc}_s{seed}.rrd"
                    rrd = os.path.join(os.fspath(out_dir), "rrd", name)
                specs.append(replace(base, rrd=rrd))
    uniq = list({s.key(): s for s in specs}.values())
    # seed by seed (every row's first seed, then every row's second, ...): an evaluation filled across sessions
    # has every row at nearly the same count (e.g. 3/10 each) rather than one row full and the rest empty
    uniq.sort(key=lambda s: s.seed)
    return ExperimentPlan(cfg, tuple(uniq), tuple(sorted(not_run.items())))


__all__ = ["EXPERIMENTS", "ExperimentConfig", "ExperimentPlan", "Group", "compose", "named_experiment",
           "plan_experiment", "row_key"]
