"""The ``splam-filter`` command line.

    splam-filter demo [--out runs/demo] [--map NAME|FILE] [--task T] [--max-time S] [--seed S] [--workers N]
    splam-filter drive [--out DIR] [--map NAME|FILE] [--drive reference_loop|plain_wall_turn]
                       [--backends own,orbslam3] [--profile default|fast] [--runs N] [--no-rrd]
    splam-filter train --out DIR [--episodes N] [--random-episodes 10] [--episodes-per-epsilon 10]
                       [--max-steps 50] [--map training] [--profile fast|default] [--backend own|orbslam3]
                       [--seed 0] [--resume QTABLE.npz] [--workers 2] [--round-episodes 2]
                       [--exploit filtered_random|argmax] [--gamma 0.5] [--terminal terminal|absorbing]
                       [--no-progress] [--no-rrd]
    splam-filter eval [table1|table2|steps|demo] [--quick] [--map NAME|FILE[,..]] [--task T] [--planner bernstein|bernstein-dir|navstack]
                      [--scorer naive,n3d,svm,nbv,q] [--table QTABLE.npz] [--svm-model SVM.npz]
                      [--threshold [SCORER=]VALUE[,..]] [--slam own|orbslam3] [--variant plain|odom|reloc-odom]
                      [--runs N] [--seed S] [--camera fast|default] [--max-time S] [--no-safe raise|best_effort] [--metric-window M] [--metric-mode fit|compass] [--start-facing task|away_from_route] [--obstacle-layer] [--anchored-perception] [--scan-matching] [--out DIR] [--workers N]
                      [--ray ADDRESS] [--no-rrd] [--no-progress]
    splam-filter eval steps [--scorer naive,n3d,svm,nbv,q] [--runs 10] [--seed 2] [--max-steps 30]
                      [--max-minutes M] [--map training] [--slam own] [--out DIR] (steps till SLAM failure)
    splam-filter report DIR
    splam-filter view FILE.rrd
    splam-filter maps list
    splam-filter maps show NAME|FILE [--png OUT.png]
    splam-filter maps validate FILE

Errors go to stderr as one clear message with a non-zero exit, never a traceback
(``--debug`` shows it).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from splam_filter.core.errors import SplamError


def _cmd_maps_list(args) -> int:
    from splam_filter.sim.maps import list_maps, load_map

    for name in list_maps():
        spec = load_map(name)
        print(f"{name:10s} {spec.size_x_m:g} m x {spec.size_y_m:g} m  {spec.description}")
    return 0


def _cmd_maps_show(args) -> int:
    from splam_filter.sim.maps import describe_map, load_map
    from splam_filter.sim.topdown import draw_map_png

    spec = load_map(args.map)
    print(describe_map(spec))
    out = Path(args.png) if args.png else Path(f"{spec.name}.png")
    draw_map_png(spec, out)
    print(f"top-down picture written to {out}")
    return 0


def _cmd_maps_validate(args) -> int:
    from splam_filter.sim.maps import validate_map

    spec = validate_map(args.file)
    print(f"{args.file}: OK ({spec.name}: {len(spec.walls)} walls, {len(spec.boxes)} boxes, {len(spec.tasks)} tasks)")
    return 0


def _cmd_demo(args) -> int:
    """The navigation demo: ``eval demo`` (the training map driven backwards, naive and the shipped-table filter
    side by side, own SLAM)."""
    import json as _json
    import os

    # eval's own parser gives every eval flag its default (a hand-built namespace missed a new flag once)
    ns = build_parser().parse_args(["eval", "demo"])
    for k in ("map", "task", "seed", "max_time", "out", "workers", "no_progress"):
        setattr(ns, k, getattr(args, k))
    if args.map is None:
        print("demo: the training map, where the shipped table was learned (not an evaluation map: `splam-filter "
              "eval table1` runs those); the robot first turns to face away from its route and drives it backwards, "
              "the camera on what SLAM initialised on (--start-facing away_from_route, --planner bernstein-dir)",
              flush=True)
    rc = _cmd_eval(ns)
    recs = [_json.loads(x) for x in open(os.path.join(args.out, "runs.jsonl")) if x.strip()]
    print("\ndemo: what each run did (ground truth; the filter's vetoes and recoveries)")
    for r in recs:
        fail = f", first SLAM failure {r['failure_reason']} at {r['failure_time_s']:.1f} s" if r.get("failure_reason") else ""
        print(f"  {r['scorer']:6s} {r['outcome']:22s} {r.get('path_length_m') or 0:5.1f} m driven in "
              f"{r.get('sim_time_s') or 0:5.1f} s, {r.get('vetoes', 0)} vetoes, {r.get('recoveries', 0)} recoveries"
              f"{fail}; rerun log {r.get('rrd')}")
    return rc


def _cmd_view(args) -> int:
    from splam_filter.rerun_log import view

    view(args.path, wait=True)
    return 0


def _cmd_drive(args) -> int:
    from splam_filter.demo import DemoConfig, run_demo

    cfg = DemoConfig(
        map=args.map,
        drive=args.drive,
        rrd=not args.no_rrd,
        backends=tuple(b.strip() for b in args.backends.split(",") if b.strip()),
        profile=args.profile,
        out_dir=args.out,
        seed=args.seed,
        runs=args.runs,
    )
    run_demo(cfg)
    return 0


def _cmd_train(args) -> int:
    import functools
    import json
    import time

    from splam_filter.core.qtable import QTable
    from splam_filter.learning.env import StepEnv, StepEnvConfig
    from splam_filter.learning.train import ExploitPolicy, TerminalMode, TrainConfig, load_episode_log, train

    env_cfg = StepEnvConfig(map=args.map, camera_profile=args.profile, backend=args.backend,
                            max_steps_per_episode=args.max_steps)
    cfg = TrainConfig(random_episodes=args.random_episodes, episodes_per_epsilon=args.episodes_per_epsilon,
                      max_episodes=args.episodes, seed=args.seed, exploit=ExploitPolicy(args.exploit),
                      gamma=args.gamma, terminal=TerminalMode(args.terminal), round_episodes=args.round_episodes)
    out = Path(args.out)
    table = QTable.load(args.resume) if args.resume else None
    start, previous, wall_before = 0, [], 0.0
    if table is not None:
        start = int(table.metadata.get("episodes") or 0)
        log_path = Path(args.resume).with_name("train_log.json")
        if start and log_path.exists():
            previous = load_episode_log(log_path)[:start]
            try:  # the wall time of the invocations before this one: a run resumed across sessions sums them
                wall_before = float(json.loads(log_path.read_text()).get("wall_s_total") or 0.0)
            except (ValueError, TypeError, AttributeError):
                wall_before = 0.0
        if start % cfg.round_episodes:
            start = 0  # not saved at a round boundary by this trainer: start the schedule over from this table
    out.mkdir(parents=True, exist_ok=True)
    episodes: list[dict] = [dict(e.__dict__) for e in previous]
    t0 = time.perf_counter()
    n_total = len(cfg.schedule())
    workers = max(1, int(args.workers))
    print(f"train: {n_total} episodes on {env_cfg.map!r} with {env_cfg.backend} SLAM ({env_cfg.camera_profile} camera), "
          f"{workers} worker process(es), starting at episode {start}; writing {out}/qtable.npz and "
          f"{out}/train_log.json after every round of {cfg.round_episodes} episodes", flush=True)

    def log(status: str) -> None:
        (out / "train_log.json").write_text(json.dumps({
            "status": status, "config": cfg.to_dict(), "env_config": repr(env_cfg), "resumed_from": args.resume,
            "workers": workers, "wall_s": time.perf_counter() - t0,
            "wall_s_total": wall_before + time.perf_counter() - t0, "episodes": episodes}, indent=2, default=str))

    def on_round(recs, q) -> None:  # save as we go: a long run stopped early resumes exactly from here
        episodes.extend(dict(r.__dict__) for r in recs)
        q.save(out / "qtable.npz")
        log("running")
        if args.no_progress:
            for rec in recs:
                eps = "random" if rec.epsilon is None else f"eps={rec.epsilon:.1f}"
                print(f"episode {rec.index + 1:4d}/{n_total} {eps:>8}: {rec.steps:3d} steps, return {rec.return_:8.2f}, "
                      f"ended by {rec.termination or rec.truncation} ({rec.failure_reason}), {rec.wall_s:.0f} s", flush=True)

    hub = logger = None
    if not args.no_rrd:  # per-step and per-episode figures only: a long run's SLAM frames would make it huge
        from splam_filter.core.events import EventHub
        from splam_filter.rerun_log import RerunLogger

        hub = EventHub()
        # a resumed run logs its own episodes beside the earlier invocation's log, never over it
        rrd_path = out / ("train.rrd" if start == 0 else f"train_from_{start}.rrd")
        logger = RerunLogger(rrd_path).attach(hub, prefix="learning.")
    try:
        kw = dict(start_episode=start, previous=previous, on_round=on_round, progress=not args.no_progress)
        if workers == 1:
            with StepEnv(env_cfg, hub=hub) as env:
                if logger is not None:
                    logger.log_map(env.spec_map)
                result = train(env, cfg, table, **kw)
        else:
            if logger is not None:
                from splam_filter.sim.maps import load_map

                logger.log_map(load_map(env_cfg.map))
            result = train(env_factory=functools.partial(StepEnv, env_cfg), config=cfg, table=table, workers=workers,
                           hub=hub, **kw)
    finally:
        if logger is not None:
            logger.close()
    result.table.save(out / "qtable.npz")
    log("finished")
    print(f"wrote {out / 'qtable.npz'} ({result.table.provenance[:60]}...) and {out / 'train_log.json'}"
          + ("" if logger is None else f", {rrd_path}") + f" in {time.perf_counter() - t0:.0f} s")
    return 0


def _thresholds(text: str | None, scorers: tuple[str, ...] | None) -> dict[str, float] | None:
    """``--threshold``: ``SCORER=VALUE[,SCORER=VALUE]``, or one bare VALUE when exactly one filtering scorer runs."""
    from splam_filter.core.errors import ConfigError, UnknownNameError
    from splam_filter.experiments.spec import SCORERS

    if text is None:
        return None
    out: dict[str, float] = {}
    for part in (p.strip() for p in text.split(",") if p.strip()):
        name, _, value = part.rpartition("=")
        if not name:
            filtering = [s for s in (scorers or ()) if s != "naive"]
            if len(filtering) != 1:
                raise ConfigError(f"--threshold {part}: say which scorer it is for (e.g. --threshold q={part}); "
                                  f"this evaluation runs the scorers {', '.join(scorers or ('(named experiment)',))}")
            name = filtering[0]
        if name not in SCORERS:
            raise UnknownNameError("scorer", name, SCORERS)
        try:
            out[name] = float(value)
        except ValueError:
            raise ConfigError(f"--threshold {part}: {value!r} is not a number") from None
    return out


def _cmd_eval(args) -> int:
    import os
    import time

    from splam_filter.core.errors import ConfigError
    from splam_filter.experiments.named import compose, named_experiment, plan_experiment
    from splam_filter.experiments.report import write_report
    from splam_filter.experiments.runner import execution_backend, run_experiment

    backend = execution_backend(args.workers, args.ray)  # --ray: RayConfig validates the address before any run
    if args.ray:
        from splam_filter.experiments.ray_backend import import_ray

        import_ray()  # DependencyNotInstalled names pip install 'splam_filter[ray]' before any run
    name = "quick" if args.quick else args.experiment
    if args.quick and args.experiment not in (None, "quick"):
        raise ConfigError(f"--quick is its own experiment; drop {args.experiment!r} or --quick")
    if name == "steps":
        return _cmd_eval_steps(args)
    if getattr(args, "max_steps", None) is not None or getattr(args, "max_minutes", None) is not None:
        raise ConfigError("--max-steps and --max-minutes are flags of eval steps (the random-walk experiment); "
                          "navigation runs are bounded by --max-time (simulated seconds)")
    base = named_experiment(name) if name else None
    scorers = tuple(x.strip() for x in args.scorer.split(",") if x.strip()) if args.scorer else None
    tables = {}
    if args.table:
        tables["q"] = args.table
    if args.svm_model:
        tables["svm"] = args.svm_model
    base_scorers = scorers or (tuple(dict.fromkeys(s for g in base.groups for s in g.scorers)) if base else ("naive", "q"))
    cfg, explicit = compose(base, maps=args.map, tasks=args.task, planners=args.planner, scorers=args.scorer,
                            slams=args.slam, variants=args.variant, runs=args.runs, seed=args.seed,
                            camera=args.camera, max_time_s=args.max_time, tables=tables or None,
                            thresholds=_thresholds(args.threshold, base_scorers), rrd=False if args.no_rrd else None,
                            no_safe=args.no_safe, metric_window_m=args.metric_window,
                            start_facing=args.start_facing, obstacle_layer=True if args.obstacle_layer else None,
                            metric_mode=args.metric_mode,
                            anchored_perception=True if args.anchored_perception else None,
                            scan_matching=True if args.scan_matching else None)
    out = args.out or os.path.join("runs", "eval", cfg.name)
    plan = plan_experiment(cfg, out, explicit=explicit)  # every map file and task checked before any run
    uses_prior = any(s.scorer == "q" and s.table == "prior" for s in plan.specs)
    from splam_filter.core.shipped import PROFILE_NAMES

    shipped_names = sorted({PROFILE_NAMES.get(s.camera, "?") for s in plan.specs if s.scorer == "q" and s.table is None})
    uses_shipped = bool(shipped_names)
    print(f"eval {cfg.name}: {len(plan.specs)} runs ({cfg.runs} per row, seeds {cfg.seed}..{cfg.seed + cfg.runs - 1}), "
          f"{cfg.camera} camera, {cfg.max_time_s:g} s limit, {backend.describe()}; results in {out}"
          + ("; table: reward prior (a prior, not a learned Q table)" if uses_prior else "")
          + (f"; table: shipped {', '.join(shipped_names)} (learned; see docs/RESULTS.md for what it is worth)"
             if uses_shipped else ""),
          flush=True)
    for what, why in plan.not_run:
        print(f"  not run: {what}: {why}", flush=True)
    t0 = time.perf_counter()
    new = run_experiment(plan, out, backend=backend, progress=not args.no_progress)
    path, text = write_report(out)
    print(text)
    print(f"eval {cfg.name}: {len(new)} new runs in {time.perf_counter() - t0:.0f} s; report written to {path}"
          + ("; table: reward prior" if uses_prior else ""))
    return 0


def _cmd_eval_steps(args) -> int:
    """``eval steps``: the steps-till-failure experiment (:mod:`splam_filter.experiments.steps`)."""
    import math
    import os
    import time

    from splam_filter.core.errors import ConfigError
    from splam_filter.experiments.report import write_report
    from splam_filter.experiments.steps import StepsConfig, run_steps, steps_config

    for flag, value in (("--task", args.task), ("--planner", args.planner), ("--variant", args.variant),
                        ("--max-time", args.max_time), ("--no-safe", args.no_safe),
                        ("--metric-window", args.metric_window), ("--metric-mode", args.metric_mode),
                        ("--start-facing", args.start_facing),
                        ("--obstacle-layer", args.obstacle_layer or None),
                        ("--anchored-perception", args.anchored_perception or None),
                        ("--scan-matching", args.scan_matching or None)):
        if value is not None:
            raise ConfigError(f"{flag} is a navigation flag; eval steps is a filtered random walk (flags: --scorer, "
                              "--runs, --seed, --max-steps, --max-minutes, --map, --slam, --camera, --table, "
                              "--svm-model, --threshold, --out)")
    if args.workers not in (None, 0, 1):
        raise ConfigError(f"--workers {args.workers}: eval steps runs its episodes in one process (one environment, "
                          "reused); drop --workers")
    names = lambda v: None if v is None else tuple(x.strip() for x in v.split(",") if x.strip())  # noqa: E731
    maps, slams = names(args.map), names(args.slam)
    for flag, v in (("--map", maps), ("--slam", slams)):
        if v is not None and len(v) != 1:
            raise ConfigError(f"eval steps takes one {flag[2:]}, got {', '.join(v)}")
    scorers = names(args.scorer)
    tables = {}
    if args.table:
        tables["q"] = args.table
    if args.svm_model:
        tables["svm"] = args.svm_model
    ths = _thresholds(args.threshold, scorers or StepsConfig().scorers)
    cfg = steps_config(scorers, episodes=args.runs, seed=args.seed, max_steps=args.max_steps,
                       map=maps[0] if maps else None, slam=slams[0] if slams else None, camera=args.camera,
                       tables=tuple(sorted(tables.items())) or None,
                       thresholds=tuple(sorted(ths.items())) if ths else None)
    out = args.out or os.path.join("runs", "eval", "steps")
    print(f"eval steps: {cfg.episodes} episodes x {len(cfg.scorers)} scorers ({', '.join(cfg.scorers)}) in "
          f"{cfg.map}, {cfg.slam} SLAM, {cfg.camera} camera, cap {cfg.max_steps} steps, seed {cfg.seed}; results in "
          f"{out}", flush=True)
    t0 = time.perf_counter()
    new = run_steps(cfg, out, max_minutes=math.inf if args.max_minutes is None else args.max_minutes)
    path, text = write_report(out)
    print(text)
    print(f"eval steps: {len(new)} new episodes in {time.perf_counter() - t0:.0f} s; report written to {path}")
    return 0


def _cmd_report(args) -> int:
    from splam_filter.experiments.report import write_report

    path, text = write_report(args.dir)
    print(text)
    print(f"report written to {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from splam_filter.slam.registry import backend_names

    names = backend_names()  # the SLAM backend registry (built-ins and any registered before the parser is built)
    p = argparse.ArgumentParser(prog="splam-filter", description=__doc__.split("\n\n")[0])
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = p.add_subparsers(dest="command", required=True)

    g = sub.add_parser("demo", help="navigation demo: naive and filtered (shipped Q table) side by side on the "
                                    "training map with own SLAM, the route driven backwards; one JSON line and one "
                                    ".rrd per run, and a report")
    g.add_argument("--out", default="runs/demo", help="output folder (runs.jsonl, report.md, rrd/); resumes")
    g.add_argument("--map", default=None, help="a built-in map or a .toml map file (default training)")
    g.add_argument("--task", default=None, help="the map's task (default: default)")
    g.add_argument("--max-time", type=float, default=None, help="simulated seconds per run (default 120)")
    g.add_argument("--seed", type=int, default=None)
    g.add_argument("--workers", type=int, default=None, help="worker processes (default: one per core)")
    g.add_argument("--no-progress", action="store_true")
    g.set_defaults(func=_cmd_demo)

    v = sub.add_parser("view", help="open a .rrd rerun log in the rerun viewer (needs the rerun executable)")
    v.add_argument("path", help="the .rrd file")
    v.set_defaults(func=_cmd_view)

    d = sub.add_parser("drive", help="scripted drive through a map with the SLAM backends; writes results and a .rrd")
    d.add_argument("--map", default="training", help="built-in map name or path to a .toml map file")
    d.add_argument("--drive", default="reference_loop", help="scripted drive: reference_loop, plain_wall_turn")
    d.add_argument("--backends", default="own,orbslam3", help=f"comma-separated: {', '.join(names)}")
    d.add_argument("--no-rrd", action="store_true", help="do not write the rerun log")
    d.add_argument("--profile", default="default", choices=["default", "fast"], help="camera profile")
    d.add_argument("--out", default="runs/demo", help="output folder")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--runs", type=int, default=1, help="repetitions per backend")
    d.set_defaults(func=_cmd_drive)

    t = sub.add_parser("train", help="learn the Q table (paper's Algorithm 1) in a map with a SLAM backend")
    t.add_argument("--out", default="runs/train", help="output folder (qtable.npz, train_log.json)")
    t.add_argument("--episodes", type=int, default=None, help="stop after this many episodes (default: the whole schedule)")
    t.add_argument("--random-episodes", type=int, default=10, help="purely random episodes first")
    t.add_argument("--episodes-per-epsilon", type=int, default=10, help="episodes per exploitation level 0.1..0.9")
    t.add_argument("--max-steps", type=int, default=50, help="step cap per episode")
    t.add_argument("--map", default="training", help="built-in map name or path to a .toml map file")
    t.add_argument("--profile", default="fast", choices=["default", "fast"], help="camera profile")
    t.add_argument("--backend", default="own", choices=list(names), help="SLAM backend trained with")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--resume", default=None,
                   help="continue from this saved Q table (at the episode it records; its train_log.json alongside)")
    t.add_argument("--workers", type=int, default=2, help="worker processes collecting episodes (one per core)")
    t.add_argument("--round-episodes", type=int, default=2, help="episodes per round from one table snapshot")
    t.add_argument("--exploit", default="filtered_random", choices=["filtered_random", "argmax"],
                   help="exploiting step: random safe action (paper) or best-Q")
    t.add_argument("--gamma", type=float, default=0.5, help="discount factor")
    t.add_argument("--terminal", default="terminal", choices=["terminal", "absorbing"], help="failure bootstrap")
    t.add_argument("--no-progress", action="store_true", help="one line per episode instead of a progress bar")
    t.add_argument("--no-rrd", action="store_true", help="do not write train.rrd (rerun log of steps and episodes)")
    t.set_defaults(func=_cmd_train)

    e = sub.add_parser("eval", help="navigation experiments (the paper's tables): one JSON line per run in --out")
    e.add_argument("experiment", nargs="?", default=None, choices=["table1", "table2", "steps", "demo"],
                   help="a named experiment (flags override its fields)")
    e.add_argument("--quick", action="store_true",
                   help="map1, naive and q, own SLAM, fast camera, 15 s: the end-to-end check")
    e.add_argument("--map", default=None, help="built-in map names or .toml map files, comma-separated")
    e.add_argument("--task", default=None, help="task names of the maps, comma-separated (default: default)")
    e.add_argument("--planner", default=None, help="bernstein (known grid), bernstein-dir (the same, driving forward or backward as the SLAM "
                                                          "points in view decide) or navstack (online costmap), comma-separated")
    e.add_argument("--scorer", default=None, help="naive, n3d, svm, nbv, q (comma-separated); naive = no filter")
    e.add_argument("--table", default=None, help="Q table .npz for the q scorer, or 'prior' for the reward prior (default: the shipped, learned table)")
    e.add_argument("--svm-model", default=None, help="fitted SvmModel .npz for the svm scorer (default: the shipped one)")
    e.add_argument("--threshold", default=None, help="SCORER=VALUE[,...] (default: each scorer's calibrated one)")
    e.add_argument("--slam", default=None, help=f"SLAM backends, comma-separated: {', '.join(names)}")
    e.add_argument("--variant", default=None, help="plain, odom, reloc-odom (comma-separated)")
    e.add_argument("--runs", type=int, default=None, help="runs per row (seeds --seed, --seed + 1, ...); eval steps: "
                                                          "episodes per scorer (default 10)")
    e.add_argument("--seed", type=int, default=None, help="first seed (default 0)")
    e.add_argument("--camera", default=None, choices=["fast", "default"], help="camera profile (default fast)")
    e.add_argument("--max-time", type=float, default=None, help="simulated time limit per run, seconds")
    e.add_argument("--no-safe", default=None, choices=["raise", "best_effort"],
                   help="when no recovery candidate is safe: stop the run (raise) or run the best-scoring one "
                        "(best_effort); default: plain runs stop, odom variants go on")
    e.add_argument("--metric-window", type=float, default=None, metavar="M",
                   help="fit SLAM's metric frame over only the last M metres of odometry path (default: the last "
                        "600 frames, whatever the path)")
    e.add_argument("--metric-mode", default=None, choices=["fit", "compass"],
                   help="how SLAM is mapped into the odometry frame: fit (default: a Sim(3) fitted over the metric "
                        "window; SLAM's pose takes the wheels' heading drift) or compass (the wheels' distance, "
                        "SLAM's heading anchored by the map's first trusted fit: for ORB-SLAM3, whose heading "
                        "drifts less than the wheels')")
    e.add_argument("--start-facing", default=None, choices=["task", "away_from_route"],
                   help="before SLAM starts, keep the task's start heading (task, default) or turn in place to face "
                        "away from the route's first leg (away_from_route: with --planner bernstein-dir the robot "
                        "drives it backwards, the camera on what it initialised on)")
    e.add_argument("--obstacle-layer", action="store_true",
                   help="lay the robot's current range scan over the known grid at the believed pose before every "
                        "plan (planners on the known grid; the known grid is off by the belief's error, the scan "
                        "puts what it sees where it is relative to the robot)")
    e.add_argument("--anchored-perception", action="store_true",
                   help="when SLAM tracks but its metric frame is untrusted, give the filter the tracked points "
                        "placed at the believed camera pose instead of none (the cycle is scored, not passed "
                        "unscored; NavigatorConfig.anchored_perception)")
    e.add_argument("--scan-matching", action="store_true",
                   help="localise against the known map as well: before every plan the range scan is matched to the "
                        "known grid and an accepted match corrects the belief (needs --obstacle-layer; "
                        "NavigatorConfig.scan_matching)")
    e.add_argument("--max-steps", type=int, default=None, help="eval steps: step cap per episode (default 30)")
    e.add_argument("--max-minutes", type=float, default=None,
                   help="eval steps: stop after the episode running when this wall-clock budget is spent (resume later)")
    e.add_argument("--out", default=None, help="results folder (default runs/eval/<experiment>); resumes")
    e.add_argument("--workers", type=int, default=None, help="worker processes (default: one per core; 0: in-process)")
    e.add_argument("--ray", default=None, metavar="ADDRESS",
                   help="run each run as a Ray task of 1 CPU: 'local' (a private instance on this machine), 'auto' "
                        "(the cluster joined with `ray start`), HOST:PORT or ray://HOST:PORT; extra [ray], and the "
                        "same splam_filter installed on every node")
    e.add_argument("--no-rrd", action="store_true", help="write no rerun log per run")
    e.add_argument("--no-progress", action="store_true", help="no progress bar (one line per run only)")
    e.set_defaults(func=_cmd_eval)

    r = sub.add_parser("report", help="markdown table of an eval results folder (written to DIR/report.md)")
    r.add_argument("dir")
    r.set_defaults(func=_cmd_report)

    m = sub.add_parser("maps", help="list, show and validate map files")
    msub = m.add_subparsers(dest="maps_command", required=True)
    ml = msub.add_parser("list", help="list the built-in maps")
    ml.set_defaults(func=_cmd_maps_list)
    ms = msub.add_parser("show", help="describe a map and draw it top-down to a PNG")
    ms.add_argument("map", help="built-in map name or path to a .toml file")
    ms.add_argument("--png", default=None, help="output PNG (default: <name>.png)")
    ms.set_defaults(func=_cmd_maps_show)
    mv = msub.add_parser("validate", help="validate a map file")
    mv.add_argument("file")
    mv.set_defaults(func=_cmd_maps_validate)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except SplamError as e:
        if args.debug:
            raise
        print(f"splam-filter: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("splam-filter: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # a bug, not bad input: still one line, with the way to see more
        if args.debug:
            raise
        print(f"splam-filter: internal error: {type(e).__name__}: {e} (rerun with --debug for the traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
