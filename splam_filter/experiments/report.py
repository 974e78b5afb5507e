"""``splam-filter report DIR``: a markdown table of a results folder's runs.

One row per map:task x planner x SLAM x variant x scorer: successes over finished runs ("3/10"; when fewer
runs finished than the experiment planned, "3/10 of 15 planned" -- a partial table is never extrapolated),
the outcomes, mean path length and simulated time of the successful runs, recoveries per run, the mean
ATE of the successful runs and of all runs, and the mean final distance to the goal (drift and progress are
shown beside the count, not counted as failures).  A ``steps`` folder (``eval steps``) is rendered by
:func:`splam_filter.experiments.steps.render_steps_report` (steps till failure per scorer, and a bar chart PNG).  The table the runs were scored with (``reward prior`` until a learned one
ships) is stated above the table.
"""

from __future__ import annotations

import json
import math
import os
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

from splam_filter.core.errors import ConfigError
from splam_filter.experiments.named import row_key
from splam_filter.experiments.store import CONFIG_FILE, RUNS_FILE, read_runs

REPORT_FILE = "report.md"


def _mean(xs: list[float]) -> float | None:
    v = [float(x) for x in xs if x is not None and math.isfinite(float(x))]
    return sum(v) / len(v) if v else None


def _fmt(x: float | None, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def render_report(out_dir: str | os.PathLike) -> str:
    """The markdown report of ``out_dir`` (module docstring)."""
    d = Path(out_dir)
    if not (d / RUNS_FILE).exists() and not (d / CONFIG_FILE).exists():
        raise ConfigError(f"{d} holds no evaluation results ({RUNS_FILE} / {CONFIG_FILE} missing); "
                          "run splam-filter eval --out DIR first")
    cfg = json.loads((d / CONFIG_FILE).read_text()) if (d / CONFIG_FILE).exists() else {}
    runs = read_runs(d)
    if cfg.get("experiment", {}).get("name") == "steps":  # the steps-till-failure experiment: its own table + PNG
        from splam_filter.experiments.steps import render_steps_report

        return render_steps_report(d, cfg, runs)
    planned = cfg.get("planned", {})
    rows: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in runs:
        rows[row_key(r)].append(r)
    for k in planned:
        rows.setdefault(k, [])
    tables = sorted({str(r.get("table")) for r in runs if r.get("scorer") == "q"})
    lines = [f"# Evaluation `{cfg.get('experiment', {}).get('name', d.name)}` ({len(runs)} runs in {d})", ""]
    if tables:
        lines.append("Q scorer table: " + ", ".join("reward prior" if t == "reward prior" else t for t in tables)
                     + (" (a prior, not a learned table)" if "reward prior" in tables else ""))
    m = cfg.get("machine") or {}
    if m:
        lines.append(f"Started {cfg.get('started_utc', '?')} on {m.get('cpus', '?')} CPUs, commit {m.get('git_commit')}")
    lines += ["", "| map:task | planner | SLAM | variant | scorer | success | outcomes | path m (succ.) | "
              "time s (succ.) | recoveries/run | path m (all) | SLAM alive s (all) | ATE m (succ.) | ATE m (all) | "
              "final error m (all) | first SLAM failure | scale drift (all) | first failure facing plain | decisions blind | "
              "failing motion judged |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for k in sorted(rows):
        rs = rows[k]
        parts = k.split(" ")
        mt, planner, slam, variant, scorer = parts[0], parts[1], parts[2], parts[3], parts[4]
        n, ok = len(rs), [r for r in rs if r.get("success")]
        count = f"{len(ok)}/{n}"
        if planned.get(k, n) > n:
            count += f" of {planned[k]} planned"
        outs = Counter(r.get("outcome") for r in rs)
        outcomes = ", ".join(f"{o} {c}" for o, c in sorted(outs.items())) or "-"
        rec = _mean([r.get("recoveries") for r in rs if r.get("outcome") != "error"])
        lines.append(f"| {mt} | {planner} | {slam} | {variant} | {scorer} | {count} | {outcomes} | "
                     f"{_fmt(_mean([r.get('path_length_m') for r in ok]), '.1f')} | "
                     f"{_fmt(_mean([r.get('sim_time_s') for r in ok]), '.0f')} | {_fmt(rec, '.1f')} | "
                     f"{_fmt(_mean([r.get('path_length_m') for r in rs]), '.1f')} | "
                     f"{_fmt(_mean([_alive_s(r) for r in rs]), '.0f')} | "
                     f"{_fmt(_mean([r.get('ate_rmse_m') for r in ok]), '.3f')} | "
                     f"{_fmt(_mean([r.get('ate_rmse_m') for r in rs]), '.3f')} | "
                     f"{_fmt(_mean([r.get('final_error_m') for r in rs]), '.2f')} | "
                     f"{_reasons(rs)} | {_fmt(_mean([r.get('scale_drift') for r in rs]), '.2f')} | {_facing_plain(rs)} | "
                     f"{_blind(rs)} | {_failure_decisions(rs)} |")
    not_run = cfg.get("not_run") or []
    if not_run:
        lines += ["", "Not run (not available yet):"]
        lines += [f"* {what}: {why}" for what, why in not_run]
    errors = [r for r in runs if r.get("outcome") == "error"]
    if errors:
        lines += ["", "Errors:"]
        lines += [f"* {row_key(r)} seed {r.get('seed')}: {r.get('message')}" for r in errors]
    lines += ["", "Success: the goal reached within its tolerance by ground truth, no collision, within the time "
              "limit; for plain runs also no SLAM failure under the step rule (the run stops at the first one).  "
              "odom and reloc-odom runs localise by SLAM fused with wheel odometry (an EKF) and keep going through SLAM failures (reloc-odom: at most 2 drives back to a well-tracked pose).  "
              "SLAM alive: sim time until the first SLAM failure verdict (the whole run without one), with the path "
              "driven beside it -- how long a filter kept SLAM working, whether or not the robot got anywhere (the final "
              "error says that).  "
              "First SLAM failure: the reasons of the runs' first failure verdicts (step rule).  Scale drift: the largest "
              "over the smallest true-to-SLAM scale of consecutive 0.5 m pieces of the first map (1 = none): a failure "
              "with a large drift is the SLAM's scale collapsing, not lost tracking.  First failure facing plain: of the "
              "runs whose first failure recorded what the camera faced (`failure_view`, from the map file: "
              "`splam_filter.sim.view.faced_surfaces`), how many faced plain surfaces over at least half of the "
              "horizontal field of view ('-': no run recorded it; records before it was added have none).  Decisions "
              "blind: of the filter's decisions in the row (`RunRecord.verdicts`), those made without a usable SLAM "
              "perception (`unscored`: SLAM not tracking, or its metric frame not trustworthy), so the step passed "
              "unscored, and in brackets the planning cycles without one by why (`RunRecord.blind_cycles`: untrusted "
              "-- the SLAM-to-odometry Sim(3) fits badly, SLAM's scale drifting; not tracking; unfitted -- no fit of "
              "the current map yet), and in square brackets the cycles given an anchored perception instead "
              "(`--anchored-perception`: the tracked points placed at the believed camera, `RunRecord.anchored_cycles`) "
              "('-': no filter, or records from before verdicts were recorded).  Failing motion judged: for the runs "
              "whose SLAM failed, how the motion it failed in was judged by the (outermost) filter (`RunRecord."
              "failure_decision`: `safe` -- scored and passed, `unscored` -- passed blind, `vetoed_recovered` -- "
              "in the recovery arc, `passed_stuck`, `no_filter`, `initialisation` -- before the first plan; '-': no "
              "failure, or records from before it was recorded).", ""]
    return "\n".join(lines)


def _alive_s(r: dict[str, Any]) -> float | None:
    """Sim time until the run's first SLAM failure verdict, or its whole sim time without one (None: an error)."""
    if r.get("outcome") == "error":
        return None
    t = r.get("failure_time_s")
    return t if t is not None else r.get("sim_time_s")


def _reasons(rs: list[dict[str, Any]]) -> str:
    """The first SLAM failure verdicts of a row's runs, counted by reason (``lost 3, step_translation_error 1``)."""
    c = Counter(r.get("failure_reason") for r in rs if r.get("failure_reason"))
    return ", ".join(f"{k} {v}" for k, v in sorted(c.items())) or "-"


def _blind(rs: list[dict[str, Any]]) -> str:
    """``k/n``: of the row's n filter decisions, k were ``unscored`` (no usable perception); '-' without any."""
    vs = [r["verdicts"] for r in rs if r.get("verdicts")]
    n = sum(sum(v.values()) for v in vs)
    if not n:
        return "-"
    text = f"{sum(v.get('unscored', 0) for v in vs)}/{n}"
    why = Counter()
    for r in rs:
        if r.get("verdicts"):
            why.update(r.get("blind_cycles") or {})
    if why:  # the planning cycles without a perception, by why (RunRecord.blind_cycles)
        short = {"metric_frame_untrusted": "untrusted", "not_tracking": "not tracking", "no_metric_frame": "unfitted"}
        text += " (" + ", ".join(f"{short.get(k, k)} {c}" for k, c in sorted(why.items())) + ")"
    anchored = sum(r.get("anchored_cycles") or 0 for r in rs if r.get("verdicts"))
    if anchored:  # cycles scored with an anchored perception instead (RunRecord.anchored_cycles)
        text += f" [anchored {anchored}]"
    return text


def _failure_decisions(rs: list[dict[str, Any]]) -> str:
    """The row's failed runs counted by how their failing motion was judged (``safe 3, unscored 2``); '-' if none."""
    c = Counter(r.get("failure_decision") for r in rs if r.get("failure_decision"))
    return ", ".join(f"{k} {v}" for k, v in sorted(c.items())) or "-"


def _facing_plain(rs: list[dict[str, Any]], at_least: float = 0.5) -> str:
    """``k/n``: of the n runs whose first failure has a ``failure_view``, k faced plain surfaces over >= half the view."""
    views = [r["failure_view"] for r in rs if r.get("failure_view")]
    if not views:
        return "-"
    return f"{sum(v.get('plain', 0.0) >= at_least for v in views)}/{len(views)}"


def write_report(out_dir: str | os.PathLike) -> tuple[Path, str]:
    """``OUT/report.md`` (:func:`render_report`) and, for a navigation folder with runs, ``OUT/navigation.png``
    (:func:`draw_navigation_png`), linked from the report."""
    text = render_report(out_dir)
    d = Path(out_dir)
    cfg = json.loads((d / CONFIG_FILE).read_text()) if (d / CONFIG_FILE).exists() else {}
    runs = read_runs(d)
    if runs and cfg.get("experiment", {}).get("name") != "steps":
        png = draw_navigation_png(runs, d / NAV_PNG)
        head, sep, rest = text.partition("\n\n")
        text = f"{head}{sep}![successes and path driven per row]({png.name})\n\n{rest}"
    p = d / REPORT_FILE
    p.write_text(text)
    return p, text


NAV_PNG = "navigation.png"


def draw_navigation_png(runs: list[dict[str, Any]], path: str | os.PathLike) -> Path:
    """Bars per map and row: successes out of the row's runs (upper panel) and the mean path driven per run, m
    (lower panel; a run stops at its first SLAM failure, so on plain rows this is the distance to failure).
    A row's label is its scorer, plus planner / SLAM / variant where the folder holds more than one."""
    from PIL import Image, ImageDraw, ImageFont

    rows: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in runs:
        if r.get("outcome") != "error":
            rows[row_key(r)].append(r)
    parts = {k: k.split(" ") for k in rows}
    vary = [i for i in (1, 2, 3) if len({p[i] for p in parts.values()}) > 1]
    maps = sorted({p[0] for p in parts.values()})
    label = {k: "/".join([parts[k][4]] + [parts[k][i] for i in vary]) for k in rows}
    font = ImageFont.load_default()
    colours = [(120, 120, 120), (0, 120, 200), (200, 120, 0), (120, 0, 160), (0, 150, 90), (200, 0, 0)]
    names = sorted({label[k] for k in rows})
    bw, gap = 34, 30
    W = 70 + sum(len([k for k in rows if parts[k][0] == m]) * bw + gap for m in maps) + 20
    W = max(W, 420)
    H, panel = 532, 180
    img = Image.new("RGB", (W, H), "white")
    d = ImageDraw.Draw(img)
    d.text((10, 8), "successes (of the row's runs) and mean path driven per run", fill="black", font=font)
    vmax = max([1.0, *[_mean([r.get("path_length_m") for r in rs]) or 0.0 for rs in rows.values()]])
    tops = (52, 52 + panel + 70)
    for t, (title, ymax) in zip(tops, (("successes / runs", 1.0), ("path m per run", vmax))):
        y0 = t + panel
        d.text((10, t - 14), title, fill="black", font=font)
        d.line([60, y0, W - 10, y0], fill="black")
        d.line([60, t, 60, y0], fill="black")
        for frac in (0.0, 0.5, 1.0):
            y = y0 - frac * panel
            d.line([56, y, 60, y], fill="black")
            d.text((8, y - 6), f"{frac * ymax:.3g}", fill="black", font=font)
    x = 70
    for m in maps:
        ks = sorted([k for k in rows if parts[k][0] == m], key=lambda k: label[k])
        for k in ks:
            rs, col = rows[k], colours[names.index(label[k]) % len(colours)]
            succ = sum(bool(r.get("success")) for r in rs) / len(rs)
            path_m = _mean([r.get("path_length_m") for r in rs]) or 0.0
            for t, v, ymax, text in ((tops[0], succ, 1.0, f"{sum(bool(r.get('success')) for r in rs)}/{len(rs)}"),
                                     (tops[1], path_m, vmax, f"{path_m:.1f}")):
                y0 = t + panel
                d.rectangle([x, y0 - v / ymax * panel, x + bw - 6, y0], fill=col)
                d.text((x, y0 - v / ymax * panel - 12), text, fill="black", font=font)
            d.text((x, tops[1] + panel + 4), label[k][:6], fill="black", font=font)
            x += bw
        d.text((x - bw * len(ks), tops[0] + panel + 8), m, fill="black", font=font)
        x += gap
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    img.save(out)
    return out


__all__ = ["NAV_PNG", "REPORT_FILE", "draw_navigation_png", "render_report", "write_report"]
