"""``splam-filter eval steps``: the paper's steps-till-SLAM-failure experiment (its Fig. 5).

"Comparison of average steps to SLAM failure using SVM, Localization Quality based Next-best-view (NBV) and
RL.  The results are averaged over 10 episodes each" (Prasad et al. 2018).  Here, for every scorer and every
episode index ``i`` (:class:`StepsConfig`): the episodic :class:`~splam_filter.learning.env.StepEnv` in
``map`` (default ``training``) with ``slam`` (default own SLAM, deterministic given a seed) is reset with a
seed derived from ``(seed, i)`` only -- every scorer starts episode ``i`` from the same pose with the same
SLAM seed -- and the scorer filters a random walk
(:func:`~splam_filter.learning.evaluation.filtered_random_walk`: a uniformly random action among the
collision-free ones it scores at or above its threshold; none: the best-scoring collision-free one, counted
as a no-safe step).  An episode ends at a SLAM failure under the step rule, a collision, ``max_steps`` steps
(capped), or when no arc is collision free.

Collision-free is judged from the TRUE pose (``StepEnvConfig(validity_pose="true")``): the arcs are executed
from the true pose, and with the agent's odometry belief the mask let the robot into walls once the odometry
had drifted more than the 5 cm clearance (2 of 10 episodes per scorer in the previous run, and 4 of 1,066
steps of the uniform collection).  The mask is the simulator's; the scorers see SLAM and odometry only.

Scorers and thresholds are those of ``eval table1`` (:func:`splam_filter.experiments.run.build_scorer`): the
shipped Q table, SVM and NBV calibration with their calibrated thresholds, N3D at its calibrated threshold,
naive = every action accepted; ``tables`` / ``thresholds`` override them.

Results: ``OUT/config.json`` (the resolved config, the artifacts' sha256, the machine) and ``OUT/runs.jsonl``,
one line per finished (scorer, episode), fsynced (:class:`~splam_filter.experiments.store.ResultsStore`:
resumable, another configuration refused).  ``max_minutes`` stops cleanly after the episode running then.
:func:`summarise` gives, per scorer, the counts and statistics; ``splam-filter report OUT`` renders them
(:func:`render_steps_report`, a table and a bar chart PNG with error bars).  A partial run is shown with its
counts, never extrapolated.
"""

from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from splam_filter.core.errors import ConfigError, UnknownNameError
from splam_filter.experiments.spec import CAMERA_PROFILES, SCORERS

#: the experiment name in config.json (report dispatches on it)
KIND = "steps"
PNG_FILE = "steps.png"


@dataclass(frozen=True)
class StepsConfig:
    """A resolved steps-till-failure experiment (module docstring).  Defaults: the paper's 10 episodes per scorer,
    all five scorers, ``training``, own SLAM, the fast camera (the shipped artifacts' profile), a 30-step cap,
    seed 2 (kept apart from the transitions' collection seed 1 and training seed 0)."""

    scorers: tuple[str, ...] = ("naive", "n3d", "svm", "nbv", "q")
    episodes: int = 10
    seed: int = 2
    max_steps: int = 30
    map: str = "training"
    slam: str = "own"
    camera: str = "fast"
    tables: tuple[tuple[str, str], ...] = ()
    thresholds: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        from splam_filter.sim.maps import load_map
        from splam_filter.slam.registry import check_backend

        if not self.scorers or len(set(self.scorers)) != len(self.scorers):
            raise ConfigError(f"StepsConfig.scorers must be distinct scorer names, got {self.scorers!r}")
        for s in self.scorers:
            if s not in SCORERS:
                raise UnknownNameError("scorer", s, SCORERS)
        for name in ("episodes", "max_steps"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"StepsConfig.{name} must be an integer >= 1, got {v!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"StepsConfig.seed must be an integer >= 0, got {self.seed!r}")
        if self.camera not in CAMERA_PROFILES:
            raise UnknownNameError("camera profile", self.camera, CAMERA_PROFILES)
        check_backend(self.slam)
        load_map(self.map)  # MapFileError with the map's messages, before any episode
        for s, _ in self.tables + self.thresholds:
            if s not in SCORERS:
                raise UnknownNameError("scorer", s, SCORERS)

    def to_dict(self) -> dict[str, Any]:
        return {"name": KIND, **asdict(self)}

    def run_spec(self, scorer: str):
        """The navigation :class:`~splam_filter.experiments.spec.RunSpec` whose scorer this experiment uses (so
        ``eval steps`` and ``eval table1`` build scorers and thresholds in one place)."""
        from splam_filter.experiments.spec import RunSpec

        # map and task do not change a scorer: the built-in training map's default task stands in for any map
        return RunSpec(map="training", scorer=scorer, table=dict(self.tables).get(scorer),
                       threshold=dict(self.thresholds).get(scorer), slam=self.slam, camera=self.camera)

    def key(self, scorer: str, episode: int) -> str:
        """A finished episode's identity in ``runs.jsonl``."""
        return json.dumps({"scorer": scorer, "episode": int(episode)}, sort_keys=True)


def steps_config(scorers: Sequence[str] | None = None, **over: Any) -> StepsConfig:
    """The named experiment ``steps`` with the given :class:`StepsConfig` fields replaced (None: keep the default);
    how the command-line flags compose with it."""
    kw = {k: v for k, v in over.items() if v is not None}
    if scorers is not None:
        kw["scorers"] = tuple(scorers)
    return StepsConfig(**kw)


def check_available(cfg: StepsConfig) -> None:
    """Every scorer of ``cfg`` can be built (ScorerUnavailableError naming the fix otherwise), before any episode."""
    from splam_filter.core.errors import ScorerUnavailableError
    from splam_filter.experiments.run import unavailable_reason

    for s in cfg.scorers:
        why = unavailable_reason(cfg.run_spec(s))
        if why is not None:
            raise ScorerUnavailableError(f"eval steps --scorer {s}: {why}")


def experiment_config(cfg: StepsConfig) -> dict[str, Any]:
    """What ``config.json`` holds: the config, the artifacts' sha256 (given files and the shipped ones used), the
    planned counts and the machine."""
    import hashlib
    from datetime import datetime, timezone

    from splam_filter.demo import machine_info
    from splam_filter.experiments.runner import shipped_digests

    digests = {s: hashlib.sha256(Path(p).read_bytes()).hexdigest()[:16] for s, p in cfg.tables if p != "prior"}
    specs = [cfg.run_spec(s) for s in cfg.scorers]
    digests.update(shipped_digests(specs))
    return {"experiment": cfg.to_dict(), "artifacts_sha256": digests,
            "planned": {s: cfg.episodes for s in cfg.scorers}, "n_runs": cfg.episodes * len(cfg.scorers),
            "machine": machine_info(), "started_utc": datetime.now(timezone.utc).isoformat(timespec="seconds")}


def _env(cfg: StepsConfig):
    from splam_filter.learning.env import StepEnv, StepEnvConfig

    return StepEnv(StepEnvConfig(map=cfg.map, camera_profile=cfg.camera, backend=cfg.slam,
                                 max_steps_per_episode=cfg.max_steps, validity_pose="true"))


def run_steps(cfg: StepsConfig, out_dir: str | os.PathLike, *, max_minutes: float = math.inf,
              env_factory: Callable[[StepsConfig], Any] = _env, printer=print) -> list[dict[str, Any]]:
    """Run every (episode, scorer) of ``cfg`` not yet in ``out_dir`` (module docstring), episode by episode
    (all scorers of episode 0 first, so a partial run compares scorers on the same episodes); returns the new
    records.  ``env_factory``: builds the environment (tests pass a fake)."""
    from splam_filter.demo import _git_commit, machine_info
    from splam_filter.experiments.run import build_scorer
    from splam_filter.experiments.store import ResultsStore
    from splam_filter.learning.evaluation import filtered_random_walk

    if not (isinstance(max_minutes, (int, float)) and max_minutes > 0):
        raise ConfigError(f"max_minutes must be a number > 0, got {max_minutes!r}")
    check_available(cfg)
    store = ResultsStore(out_dir, experiment_config(cfg))
    done = store.done_keys()
    todo = [(i, s) for i in range(cfg.episodes) for s in cfg.scorers if cfg.key(s, i) not in done]
    if not todo:
        return []
    built = {s: build_scorer(cfg.run_spec(s)) for s in cfg.scorers}
    commit = _git_commit()
    t0 = time.perf_counter()
    new: list[dict[str, Any]] = []
    env = env_factory(cfg)
    try:
        for n, (i, s) in enumerate(todo, 1):
            if new and (time.perf_counter() - t0) / 60.0 > max_minutes:
                printer(f"eval steps: the {max_minutes:g}-minute budget is spent after {len(new)} episodes; "
                        "run the same command to resume")
                break
            scorer, threshold, desc = built[s]
            if scorer is None:  # naive: every action is accepted
                from splam_filter.core.scorers import NaiveScorer

                scorer, threshold = NaiveScorer(), 0.0
            te = time.perf_counter()
            e = filtered_random_walk(env, scorer, float(threshold), episodes=1, seed=cfg.seed, start_episode=i).episodes[0]
            u = getattr(env, "unwrapped", env)
            robot = getattr(u, "robot", None)
            odo_err = None
            if robot is not None:  # evidence of the odometry drift (ground truth: reported, never used to act)
                odo_err = float(math.hypot(robot.pose.x - robot.odometry.x, robot.pose.y - robot.odometry.y))
            rec = {"key": cfg.key(s, i), "experiment": KIND, "scorer": s, "episode": i, "seed": cfg.seed,
                   "env_seed": e.env_seed, "threshold": float(threshold), "table": desc, "steps": e.steps,
                   "termination": e.termination, "truncation": e.truncation, "failure_reason": e.failure_reason,
                   "outcome": e.termination or e.truncation or "ended", "distance_m": e.distance_m,
                   "no_safe_steps": e.no_safe_steps, "odometry_error_m": odo_err,
                   "wall_time_s": round(time.perf_counter() - te, 1), "git_commit": commit,
                   "load_avg": machine_info()["load_avg"]}
            store.append(rec)
            new.append(rec)
            printer(f"[{n}/{len(todo)}] steps {s} episode {i}: {e.steps} steps, {rec['outcome']}"
                    + (f" ({e.failure_reason})" if e.failure_reason else "")
                    + f", {e.distance_m:.1f} m, {e.no_safe_steps} no-safe steps, {rec['wall_time_s']:.0f} s wall")
    finally:
        close = getattr(env, "close", None)
        if callable(close):
            close()
    return new


# ------------------------------------------------------------------ summary and report
def _stats(xs: Sequence[float]) -> dict[str, float | None]:
    import numpy as np

    a = np.asarray(xs, dtype=float)
    if a.size == 0:
        return {"mean": None, "std": None, "sem": None, "min": None, "max": None}
    return {"mean": float(a.mean()), "std": float(a.std(ddof=1)) if a.size > 1 else None,
            "sem": float(a.std(ddof=1) / math.sqrt(a.size)) if a.size > 1 else None,
            "min": float(a.min()), "max": float(a.max())}


def summarise(records: Sequence[dict[str, Any]], planned: dict[str, int] | None = None,
              scorers: Sequence[str] | None = None) -> dict[str, dict[str, Any]]:
    """Per scorer (in ``scorers`` order, else sorted): episodes finished (of ``planned``), the mean, sample
    standard deviation (ddof 1), standard error, min and max of the steps, how the episodes ended (SLAM
    failures, capped, collisions, no valid action), distance driven and distance per SLAM failure (None
    without a failure), no-safe steps, and the episode indices.  Steps of a capped episode count as driven:
    the mean is a lower bound when some are capped (said by ``capped``)."""
    names = list(scorers) if scorers is not None else sorted({r["scorer"] for r in records})
    out: dict[str, dict[str, Any]] = {}
    for name in names:
        rs = sorted((r for r in records if r["scorer"] == name), key=lambda r: r["episode"])
        fails = sum(r.get("termination") == "slam_failure" for r in rs)
        dist = float(sum(r.get("distance_m") or 0.0 for r in rs))
        st = _stats([r["steps"] for r in rs])
        out[name] = {
            "episodes": len(rs), "planned": (planned or {}).get(name, len(rs)),
            "threshold": rs[0].get("threshold") if rs else None, "table": rs[0].get("table") if rs else None,
            "steps_mean": st["mean"], "steps_std": st["std"], "steps_sem": st["sem"],
            "steps_min": None if st["min"] is None else int(st["min"]),
            "steps_max": None if st["max"] is None else int(st["max"]),
            "slam_failures": int(fails), "capped": int(sum(r.get("truncation") == "max_steps" for r in rs)),
            "collisions": int(sum(r.get("termination") == "collision" for r in rs)),
            "no_valid_action": int(sum(r.get("truncation") == "no_valid_action" for r in rs)),
            "failure_reasons": {k: int(sum(r.get("failure_reason") == k for r in rs))
                                for k in sorted({r.get("failure_reason") for r in rs if r.get("failure_reason")})},
            "distance_m": dist, "distance_per_failure_m": dist / fails if fails else None,
            "no_safe_steps": int(sum(r.get("no_safe_steps") or 0 for r in rs)),
            "episode_indices": [int(r["episode"]) for r in rs],
        }
    return out


def paired_vs(records: Sequence[dict[str, Any]], base: str = "naive", scorers: Sequence[str] | None = None, *,
              resamples: int = 10000, seed: int = 0) -> dict[str, dict[str, Any]]:
    """Each scorer against ``base`` on the episodes both ran (the same seeded start: episode i's reset seed
    depends on (seed, i) only): per episode ``d = steps(scorer) - steps(base)``; its mean with a seeded bootstrap
    95 % interval (``resamples`` resamples of the episodes), wins / ties / losses, and the exact two-sided sign
    test p value over the non-tied episodes.  A capped episode counts its cap, so a difference involving one is a
    bound, not a value (``capped_pairs`` says how many)."""
    import numpy as np

    by = {(r["scorer"], int(r["episode"])): r for r in records}
    names = [n for n in (scorers if scorers is not None else sorted({r["scorer"] for r in records})) if n != base]
    out: dict[str, dict[str, Any]] = {}
    for name in names:
        eps = sorted(e for (n, e) in by if n == name and (base, e) in by)
        if not eps:
            continue
        d = np.array([by[(name, e)]["steps"] - by[(base, e)]["steps"] for e in eps], dtype=float)
        rng = np.random.default_rng(seed)
        boot = d[rng.integers(0, len(d), size=(resamples, len(d)))].mean(axis=1)
        wins, losses = int((d > 0).sum()), int((d < 0).sum())
        n = wins + losses
        k = min(wins, losses)
        p = min(1.0, 2.0 * sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n) if n else 1.0
        capped = sum(by[(name, e)].get("truncation") == "max_steps" or by[(base, e)].get("truncation") == "max_steps"
                     for e in eps)
        out[name] = {"episodes": len(eps), "mean_difference": float(d.mean()),
                     "ci95": [float(np.percentile(boot, 2.5)), float(np.percentile(boot, 97.5))],
                     "wins": wins, "ties": int((d == 0).sum()), "losses": losses, "sign_test_p": float(p),
                     "capped_pairs": int(capped)}
    return out


def _fmt(x, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def render_steps_report(out_dir: str | os.PathLike, cfg: dict[str, Any], runs: list[dict[str, Any]]) -> str:
    """The markdown report of a steps results folder, and ``OUT/steps.png`` (module docstring)."""
    exp = cfg.get("experiment", {})
    summ = summarise(runs, cfg.get("planned"), exp.get("scorers"))
    m = cfg.get("machine") or {}
    lines = [f"# Steps till SLAM failure ({len(runs)} episodes in {Path(out_dir).name}/)", "",  # not the absolute path: the report is committed
             f"Map `{exp.get('map')}`, {exp.get('slam')} SLAM, {exp.get('camera')} camera, seed {exp.get('seed')}, "
             f"cap {exp.get('max_steps')} steps; each scorer filters a random walk from the same seeded starts.",
             f"Started {cfg.get('started_utc', '?')} on {m.get('cpus', '?')} CPUs (load "
             f"{'/'.join(f'{x:.1f}' for x in m.get('load_avg') or [])}), commit {m.get('git_commit')}; episodes run "
             f"at commit(s) {', '.join(sorted({str(r.get('git_commit')) for r in runs})) or '-'}; artifacts sha256 "
             + ", ".join(f"{k} {v}" for k, v in sorted((cfg.get('artifacts_sha256') or {}).items())), "",
             "| scorer | threshold | episodes | steps mean | std | min | max | SLAM failures | capped | collisions | "
             "m driven | m per failure | no-safe steps |", "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, s in summ.items():
        count = f"{s['episodes']}" + (f" of {s['planned']} planned" if s["planned"] > s["episodes"] else "")
        th = s["threshold"]
        lines.append(f"| {name} | {_fmt(th, '.4g')} | {count} | {_fmt(s['steps_mean'], '.1f')} | "
                     f"{_fmt(s['steps_std'], '.1f')} | {_fmt(s['steps_min'], 'd')} | {_fmt(s['steps_max'], 'd')} | "
                     f"{s['slam_failures']} | {s['capped']} | {s['collisions']} | {s['distance_m']:.1f} | "
                     f"{_fmt(s['distance_per_failure_m'], '.1f')} | {s['no_safe_steps']} |")
    pv = paired_vs(runs, "naive", exp.get("scorers"))
    if pv:
        lines += ["", "Paired with the bare random walk (`naive`) on the same episodes (same seeded start): steps(scorer) "
                  "- steps(naive) per episode; mean with a bootstrap 95 % interval (10,000 resamples, seed 0), "
                  "episodes where the scorer went further / the same / less far, and the exact sign test:", "",
                  "| scorer | episodes | mean difference [95 % CI] | further / same / less | sign test p | pairs with a capped episode |",
                  "|---|---|---|---|---|---|"]
        for name, v in pv.items():
            lines.append(f"| {name} | {v['episodes']} | {v['mean_difference']:+.1f} [{v['ci95'][0]:+.1f}, "
                         f"{v['ci95'][1]:+.1f}] | {v['wins']} / {v['ties']} / {v['losses']} | {v['sign_test_p']:.3f} | "
                         f"{v['capped_pairs']} |")
    lines += ["", "Scorers: " + "; ".join(f"{n}: {s['table']}" for n, s in summ.items() if s.get("table")),
              "", "std: sample standard deviation over episodes; a capped episode counts its cap (the mean is then a "
              "lower bound).  m per failure: distance driven (odometry chord per step) over all episodes / SLAM "
              "failures.  Partial results are shown with their counts, never extrapolated.", ""]
    png = draw_steps_png(summ, Path(out_dir) / PNG_FILE, title=f"steps till SLAM failure: mean, bar = sample sd "
                                                               f"({exp.get('map')}, {exp.get('slam')} SLAM, cap "
                                                               f"{exp.get('max_steps')})")
    lines.insert(2, f"![steps till failure]({png.name})")
    lines.insert(3, "")
    return "\n".join(lines)


def draw_steps_png(summary: dict[str, dict[str, Any]], path: Path, *, title: str = "") -> Path:
    """A bar per scorer: mean steps till failure, error bar = sample standard deviation, the count under it."""
    from PIL import Image, ImageDraw, ImageFont

    font = ImageFont.load_default()
    names = list(summary)
    W, H, pad, top, bottom = 120 + 90 * max(1, len(names)), 360, 50, 40, 60
    img = Image.new("RGB", (W, H), "white")
    d = ImageDraw.Draw(img)
    d.text((10, 10), title, fill="black", font=font)
    vals = [(s["steps_mean"] or 0.0) + (s["steps_std"] or 0.0) for s in summary.values()]
    vmax = max([1.0, *vals, *[float(s["steps_max"] or 0) for s in summary.values()]])
    y0, y1 = H - bottom, top
    sy = (y0 - y1) / vmax
    d.line([pad, y0, W - 10, y0], fill="black")
    d.line([pad, y0, pad, y1], fill="black")
    for k in range(0, int(vmax) + 1, max(1, int(vmax) // 6 or 1)):
        y = y0 - k * sy
        d.line([pad - 4, y, pad, y], fill="black")
        d.text((pad - 30, y - 6), f"{k}", fill="black", font=font)
    colours = [(120, 120, 120), (0, 120, 200), (200, 120, 0), (120, 0, 160), (200, 0, 0)]
    for j, (name, s) in enumerate(summary.items()):
        x = pad + 30 + 90 * j
        mean = s["steps_mean"]
        if mean is not None:
            d.rectangle([x, y0 - mean * sy, x + 50, y0], fill=colours[j % len(colours)])
            if s["steps_std"] is not None:
                lo, hi = max(0.0, mean - s["steps_std"]), mean + s["steps_std"]
                cx = x + 25
                d.line([cx, y0 - lo * sy, cx, y0 - hi * sy], fill="black", width=2)
                d.line([cx - 8, y0 - hi * sy, cx + 8, y0 - hi * sy], fill="black", width=2)
                d.line([cx - 8, y0 - lo * sy, cx + 8, y0 - lo * sy], fill="black", width=2)
            d.text((x, y0 - mean * sy - 14), f"{mean:.1f}", fill="black", font=font)
        d.text((x, y0 + 6), name, fill="black", font=font)
        d.text((x, y0 + 20), f"n={s['episodes']}", fill="black", font=font)
        d.text((x, y0 + 34), f"fail {s['slam_failures']}", fill="black", font=font)
    path.parent.mkdir(parents=True, exist_ok=True)
    img.save(path)
    return path


__all__ = ["KIND", "PNG_FILE", "StepsConfig", "check_available", "draw_steps_png", "experiment_config",
           "paired_vs", "render_steps_report", "run_steps", "steps_config", "summarise"]
