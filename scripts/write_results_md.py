"""Render docs/RESULTS.md from the JSON that the scripts and benchmarks wrote.

    python scripts/slam_results.py            # -> docs/results/slam.json   (SLAM figures, ~15 min)
    python benchmarks/run_all.py              # -> benchmarks/results/*.json (speed figures)
    python scripts/write_results_md.py        # -> docs/RESULTS.md

No number in RESULTS.md is typed by hand: every figure is read from those files.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # the steps section imports splam_filter (the summary, the report)
    sys.path.insert(0, str(REPO))
BENCH = REPO / "benchmarks" / "results"
OUT = REPO / "docs" / "RESULTS.md"


def load(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def f(x, nd=2, pct=False):
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "–"
    return f"{100 * x:.{nd}f}%" if pct else f"{x:.{nd}f}"


def mmm(s, nd=2, pct=False):
    """median [min, max] from a summary dict."""
    if not s or s.get("median") is None or (isinstance(s.get("median"), float) and math.isnan(s["median"])):
        return "–"
    return f"{f(s['median'], nd, pct)} [{f(s['min'], nd, pct)}, {f(s['max'], nd, pct)}]"


def machine_line(m) -> str:
    if not m:
        return ""
    parts = [str(m.get(k)) for k in ("date_utc", "platform") if m.get(k)]
    if m.get("git_commit"):
        parts.append(f"commit {m['git_commit']}")
    cpus = m.get("cpus") or m.get("cpu_count")
    if cpus:
        parts.append(f"{cpus} CPUs")
    la = m.get("load_avg")
    if la:
        parts.append(f"load {la[0]:.1f}")
    le = m.get("load_avg_end")
    if le:
        parts[-1] = f"load {la[0]:.1f} at the start, {le[0]:.1f} at the end" if la else f"load {le[0]:.1f} at the end"
    return "; ".join(parts)


def slam_section(lines: list[str]) -> None:
    d = load(REPO / "docs" / "results" / "slam.json")
    lines.append("## SLAM on rendered drives (issue 2)\n")
    if d is None:
        lines.append("_Not yet produced: run `python scripts/slam_results.py`._\n")
        return
    cam = d.get("camera", [])
    lines.append(f"Produced by `{d.get('command', 'python scripts/slam_results.py')}` on {machine_line(d.get('machine'))}. "
                 f"Camera {cam[0]}x{cam[1]} at {cam[2]:g} Hz; {d.get('runs')} runs per backend; median [min, max].\n")
    ref = d["drives"].get("reference_loop")
    if ref:
        lines.append(f"### Reference loop on `training` ({ref['length_m']:.1f} m, {ref['duration_s']:.0f} s)\n")
        lines.append("Targets: both backends track >= 95% of frames after initialisation; ATE <= 2% of the path (own), <= 1% (ORB-SLAM3).\n")
        lines.append("| backend | tracked after init | ATE (m) | ATE (% of path) | tracking fps | x real time | first failure (per run) |")
        lines.append("|---|---|---|---|---|---|---|")
        for b, e in ref["backends"].items():
            s = e["summary"]
            fails = ", ".join(
                "none" if r.get("first_failure_reason") is None else f"{r['first_failure_reason']} at {r['first_failure_time_s']:.1f} s"
                for r in e["runs"])
            lines.append(f"| {b} | {mmm(s['tracked_fraction'], 1, True)} | {mmm(s['ate_rmse_m'], 3)} | "
                         f"{mmm(s['ate_percent_of_path'], 2)} | {mmm(s['track_fps'], 0)} | {mmm(s['realtime_factor'], 2)} | {fails} |")
        lines.append("\nATE is over the frames of the first map (a run that loses track and re-initialises is scored on its first map; "
                     "the tracked fraction counts every frame after initialisation).\n")
    pw = d["drives"].get("plain_wall_turn")
    if pw:
        ev = pw["events_s"]
        lines.append(f"### In-place turn in front of the plain wall (`training`, task `plain_wall_turn`)\n")
        lines.append(f"Initialisation, then a 180° in-place turn at 1 rad/s starting at t = {ev['turn_start']:.2f} s; the camera faces "
                     f"the plain wall at t = {ev['faces_plain_wall']:.2f} s. Target: both backends fail, flagged within 1 s.\n")
        lines.append("| backend | failure flagged (per run) | after facing the plain wall (s) | after the turn started (s) |")
        lines.append("|---|---|---|---|")
        for b, e in pw["backends"].items():
            runs = ", ".join("none" if r.get("first_failure_reason") is None else
                             f"{r['first_failure_reason']} at {r['first_failure_time_s']:.2f} s" for r in e["runs"])
            s = e["summary"]
            lines.append(f"| {b} | {runs} | {mmm(s.get('failure_after_facing_plain_wall_s'), 2)} | "
                         f"{mmm(s.get('failure_after_turn_start_s'), 2)} |")
        lines.append("")
    k = d.get("kitti")
    lines.append("### Real images: KITTI clip (`../shared/data/kitti_seq1`, 51 frames, 10 Hz)\n")
    if not k:
        lines.append("_Clip not available when the script ran._\n")
    else:
        lines.append("| backend | tracked | Sim(3) ATE (m) | ATE (% of path) |")
        lines.append("|---|---|---|---|")
        for b, r in k.items():
            lines.append(f"| {b} | {r['tracked']}/{r['frames']} | {f(r['ate_rmse_m'], 3)} | {f(r['ate_percent_of_path'], 2)} |")
        lines.append("")


def speed_section(lines: list[str]) -> None:
    lines.append("## Speed (benchmarks)\n")
    lines.append("Run `python benchmarks/run_all.py` (or one `python benchmarks/bench_<area>.py`). Ratios are measured side by side in one run.\n")
    r = load(BENCH / "render.json")
    if r:
        lines.append(f"**Rendering** (`bench_render.py`, training map): 640x480 RGB {f(r['default_640x480']['rgb_fps'], 0)} fps, "
                     f"320x240 {f(r['fast_320x240']['rgb_fps'], 0)} fps; 360-ray range scan {f(r.get('range_scan_360_us'), 0)} µs"
                     + (f"; at 320x240, rendered alternately: 4x MSAA (the default) {f(r['fast_320x240_msaa']['msaa4_rgb_fps'], 0)} "
                        f"fps, none {f(r['fast_320x240_msaa']['msaa0_rgb_fps'], 0)} fps "
                        f"(x{f(r['fast_320x240_msaa']['speedup_msaa0_over_msaa4'], 2)})" if r.get("fast_320x240_msaa") else "")
                     + f" ({machine_line(r.get('machine'))}).\n")
    o = load(BENCH / "own_slam.json")
    if o:
        lines.append(f"**Own SLAM tracking** (`bench_own_slam.py`, one thread; target >= 30 fps at 640x480) on "
                     f"{machine_line(o.get('meta', {}).get('machine_info'))}:\n")
        lines.append("| case | image | tracked | steady fps (median) | keyframe frame (ms) | mean SLAM ms/frame after init |")
        lines.append("|---|---|---|---|---|---|")
        for x in o.get("results", []):
            lines.append(f"| {x.get('name')} | {x.get('image')} | {f(x.get('tracked_fraction'), 2)} | "
                         f"{f(x.get('steady_fps_median'), 0)} | {f(x.get('keyframe_ms_median'), 0)} | "
                         f"{f(1000 / x['all_after_init_fps_mean'] if x.get('all_after_init_fps_mean') else None, 1)} |")
        for x in o.get("drives", []):
            lines.append(f"| {x.get('name')} (seed {x.get('seed')}) | {x.get('image')} | {f(x.get('tracked_fraction_after_init'), 2)} | "
                         f"{f(x.get('steady_fps_median'), 0)} | {f(x.get('keyframe_ms_median'), 0)} | "
                         f"{f(x.get('slam_ms_mean_after_init'), 1)} |")
        lines.append("")
    c = load(BENCH / "closed_loop.json")
    if c:
        lines.append(f"**Closed loop** (`bench_closed_loop.py`: render + drive + SLAM + failure judgement, first {c['seconds']:g} s of "
                     f"the reference loop; target own SLAM at 320x240 >= 2x real time; ORB-SLAM3 is paced to the camera rate) on "
                     f"{machine_line(c.get('machine'))}:\n")
        lines.append("| profile | backend | x real time | tracking fps | loop fps | tracked |")
        lines.append("|---|---|---|---|---|---|")
        for x in c["rows"]:
            lines.append(f"| {x['profile']} | {x['backend']} | {f(x['realtime_factor'], 2)} | {f(x['track_fps'], 0)} | "
                         f"{f(x['wall_fps'], 0)} | {f(x['tracked_fraction'], 1, True)} |")
        lines.append("")
    tr = load(BENCH / "train.json")
    if tr:
        runs = {x["workers"]: x for x in tr.get("runs", [])}
        ds = tr.get("default_schedule", {})
        lines.append(f"**Online training** (`bench_train.py`: Algorithm 1 in StepEnv, training map, own SLAM, fast camera; a "
                     f"SHORT schedule, {tr['schedule']['random_episodes']} random episodes then "
                     f"{tr['schedule']['episodes_per_epsilon']} per epsilon level up to {tr['schedule']['epsilon_max']}, "
                     f"episodes capped at {tr.get('episode_cap')} steps, resets included; target: the full schedule in <= "
                     f"{f(ds.get('target_minutes_on_2_cores'), 0)} min on 2 cores) on {machine_line(tr.get('machine'))}: "
                     + ", ".join(f"{w} worker{'s' if w > 1 else ''} {runs[w]['steps']} steps in {f(runs[w]['wall_s'], 0)} s "
                                 f"({f(runs[w]['steps_per_s'], 3)} steps/s, load {f(runs[w]['load_before'][0], 1)} before)"
                                 for w in sorted(runs))
                     + f"; 2 / 1 workers x{f(tr.get('ratio_2_over_1'), 2)}. The default schedule ({ds.get('episodes')} "
                     f"episodes) at the 2-worker rate: {f(ds.get('ESTIMATE_minutes_at_measured_2_worker_rate'), 0)} min -- "
                     "an ESTIMATE from this benchmark's episode length, not a measurement.\n")
    ob = load(BENCH / "orbslam3.json")
    if ob:
        lines.append("**ORB-SLAM3** (`bench_orbslam3.py`, child process):\n")
        lines.append("| data | paced | track fps | tracked |")
        lines.append("|---|---|---|---|")
        for x in ob.get("results", []):
            lines.append(f"| {x.get('data')} | {x.get('paced')} | {f(x.get('track_fps'), 1)} | {f(x.get('tracked_fraction'), 2)} |")
        lines.append("")


def planning_section(lines: list[str]) -> None:
    lines.append("## Planning and the filter (issue 3)\n")
    fl = load(BENCH / "filter.json")
    if fl:
        d = fl.get("decision_58", {}).get("decision_wall", {})
        lines.append(f"**Filter decision latency** (`bench_filter.py`, 58 candidates, 2000 points; target < 2 ms): "
                     f"median {f(d.get('median_us', math.nan) / 1000, 2)} ms, p95 {f(d.get('p95_us', math.nan) / 1000, 2)} ms "
                     f"({machine_line(fl.get('machine'))}).\n")
    fo = load(BENCH / "filter_overhead.json")
    if fo:
        lines.append(f"**Filtered vs bare planning time when the step is safe** (`bench_filter_overhead.py`, interleaved calls, "
                     f"2000-point perception state; target overhead < 5%) on {machine_line(fo.get('machine'))}:\n")
        lines.append("| planner | bare median (ms) | filtered median (ms) | overhead | filter's own time (ms) | own / bare |")
        lines.append("|---|---|---|---|---|---|")
        for x in fo.get("safe", []):
            b, fw = x["bare_wall"]["median_ms"], x["filtered_wall"]["median_ms"]
            own = x.get("filter_own_wall", {}).get("median_ms")
            lines.append(f"| {x['planner']} | {f(b, 2)} | {f(fw, 2)} | {f(fw / b - 1, 1, True)} | {f(own, 3)} | "
                         f"{f(own / b if own is not None else None, 1, True)} |")
        lines.append("")
    be = load(BENCH / "bernstein.json")
    if be:
        lines.append("**Bernstein solve** (`bench_bernstein.py`; target < 50 ms median):\n")
        lines.append("| request | cold median (ms) | warm median (ms) | first call (ms) |")
        lines.append("|---|---|---|---|")
        for name, x in be.get("requests", {}).items():
            lines.append(f"| {name} | {f(x.get('cold_median_ms'), 1)} | {f(x.get('warm_median_ms'), 1)} | {f(x.get('first_call_ms'), 0)} |")
        lines.append("")
    te = load(BENCH / "teb.json")
    if te:
        s = te["summary"]
        lines.append(f"**TEB cycle** (`bench_teb.py`, 20 poses; target < 30 ms): warm median {f(s['warm_call']['median_ms'], 1)} ms "
                     f"(p90 {f(s['warm_call']['p90_ms'], 1)}, max {f(s['warm_call']['max_ms'], 1)}), cold median "
                     f"{f(s['cold_call']['median_ms'], 1)} ms.\n")
    ru = load(BENCH / "ruckig.json")
    if ru:
        lines.append("**ruckig parametrisation of a 100-waypoint path** (`bench_ruckig.py`; target < 1 ms): " + ", ".join(
            f"{k} {f(v['median_ms'], 2)} ms" for k, v in ru.get("cases", {}).items()) + ".\n")
    rr = load(BENCH / "rrt.json")
    if rr:
        s = rr["summary"]
        lines.append(f"**Informed RRT* vs RRT*** (`bench_rrt.py`, same iteration budget, random start/goal pairs on map5-7): "
                     f"success {f(s['informed_rrtstar']['success_rate'], 0, True)} vs {f(s['rrtstar']['success_rate'], 0, True)}; "
                     f"mean cost {f(s['informed_rrtstar']['mean_cost_m'], 1)} m vs {f(s['rrtstar']['mean_cost_m'], 1)} m "
                     f"(ratio on pairs both solved: {f(s.get('cost_ratio_informed_over_plain'), 3)} over {s.get('pairs_both_solved')} pairs).\n")


def failure_rule_section(lines: list[str]) -> None:
    d = load(REPO / "docs" / "results" / "failure_rule.json")
    if not d:
        return
    lines += ["## The step failure rule on the scripted drives (issue 8, section 1)", "",
              "Produced by `scripts/failure_rule_check.py`. Every frame is judged under both rules at once (the verdict "
              "carries both sets of errors): the step rule (the default: lost / re-initialised, or the relative pose "
              "error accrued within the current step above the bounds below) and the absolute rule (Sim(3) fit of the "
              "whole trajectory, 0.3 m / 10 deg). Target: the step rule flags both backends on the plain-wall turn "
              "and neither anywhere on the reference loop. Step errors: largest over the tracked frames of the drive, "
              "99th percentile in brackets. Map corrections: the times the backend reported one (ORB-SLAM3's "
              "`map_changed`: loop closure, merge, global BA), and the step-error jumps such a report absorbed, with "
              "the frames each waited for it (`FailureConfig.correction_wait_frames`; '-': not recorded by that run).", ""]
    for prof, e in sorted(d.get("profiles", {}).items()):
        cfg = e.get("config", {})
        cam = e.get("camera") or ["?", "?", "?"]
        lines += [f"**Camera {cam[0]}x{cam[1]}** ({machine_line(e.get('machine'))}); bounds "
                  f"{cfg.get('max_step_translation_error_m')} m / {cfg.get('max_step_rotation_error_deg')} deg per step.", "",
                  "| drive | backend | seed | step rule: first failure | absolute rule: first failure | "
                  "step translation error (m) | step rotation error (deg) | map corrections (s); jumps absorbed "
                  "(frames waited) |", "|---|---|---|---|---|---|---|---|"]
        for dname, de in e.get("drives", {}).items():
            for b, runs in de.get("backends", {}).items():
                for r in runs:
                    def ff(x):
                        return "none" if not x else f"{x['reason']} at {x['time_s']:.2f} s"
                    t, rr = r["step_translation_error_m"], r["step_rotation_error_deg"]
                    if "map_corrections_s" in r:
                        corr = (", ".join(f"{x:.2f}" for x in r["map_corrections_s"]) or "none") + (
                            f"; {r.get('absorbed_jumps', 0)} ({', '.join(str(k) for k in r.get('absorbed_jump_lags_frames', []))})"
                            if r.get("absorbed_jumps") else "; 0")
                    else:
                        corr = "-"
                    lines.append(f"| {dname} | {b} | {r['seed']} | {ff(r['first_failure_step_rule'])} | "
                                 f"{ff(r['first_failure_absolute_rule'])} | {f(t['max'], 3)} ({f(t['p99'], 3)}) | "
                                 f"{f(rr['max'], 2)} ({f(rr['p99'], 2)}) | {corr} |")
        lines.append("")


def rotation_drift_section(lines: list[str]) -> None:
    """docs/results/*rotation_drift*.json (scripts/own_scale_check.py): SLAM's rotation drift on the training drives."""
    files = sorted((REPO / "docs" / "results").glob("*rotation_drift*.json"))
    if not files:
        return
    lines += ["### Rotation drift on the training drives", "",
              "Produced by `scripts/own_scale_check.py` (the command is in each file): the initialisation manoeuvre and "
              "a scripted drive in `training` (320x240), the angle between SLAM's camera rotation relative to its first "
              "tracked frame and the true one (deg; scale-free, no metric frame) after 1, 2, 3 and 5 m of camera path, at "
              "the end and at most; own SLAM's variants are OwnSlamConfig overrides run in the same invocation. One run "
              "per cell: single runs of a chaotic system, read them as such.", "",
              "The last column (files that have it): SLAM's turn over the true one in 1 s windows where the robot turned "
              "more than 5 deg, median over the first window of each turn (onset) / over the others.", "",
              "| file | backend | variant | drive | seed | tracked | ATE % of path | at 1 / 2 / 3 / 5 m | end | max | "
              "turn ratio onset / rest |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]
    for path in files:
        d = load(path) or {}
        backend = "orbslam3" if "--backend orbslam3" in d.get("command", "") else "own"
        for drive, by_variant in d.get("runs", {}).items():
            for variant, runs in by_variant.items():
                for r in runs:
                    rd = r.get("rotation_drift") or {}
                    at = " / ".join("-" if rd.get(f"at_{m}m") is None else f"{rd[f'at_{m}m']:.1f}" for m in (1, 2, 3, 5))
                    lines.append(f"| `{path.name}` | {backend} | {variant} | {drive} | {r['seed']} | "
                                 f"{100 * r['tracked_fraction']:.1f} % | {r['ate_percent_of_path']:.2f} | {at} | "
                                 f"{rd.get('end', float('nan')):.1f} | {rd.get('max', float('nan')):.1f} | "
                                 + (f"{rd['turn_ratio_onset_median']} / {rd['turn_ratio_rest_median']} |"
                                    if rd.get("turn_ratio_onset_median") is not None else "- |"))
    lines += ["Machines and dates: " + "; ".join(f"`{p.name}` {machine_line((load(p) or {}).get('machine'))}" for p in files), ""]
    oracles = sorted((REPO / "docs" / "results").glob("own_rotation_oracle*.json"))
    if not oracles:
        return
    lines += ["Own SLAM's matches against the TRUE map (`--oracle`): each map point placed where its first keyframe's "
              "pixel truly is (rendered depth), then a PnP of every tracked frame's inlier pixels against those points. "
              "Turning windows (1 s, true turn > 5 deg): the true turn, the oracle pose's and SLAM's, summed over all "
              "windows and over the first three (the loop's first turn onset), there also the turn of a PnP on SLAM's OWN points "
              "at least 2 s old (the map made before the turn).", "",
              "| file | drive | seed | frames | oracle rotation error median / p90 deg | all windows: true / oracle / SLAM deg "
              "| first three windows: true / oracle / SLAM / SLAM's old points deg |", "|---|---|---|---|---|---|---|"]
    for path in oracles:
        d = load(path) or {}
        for drive, by_variant in d.get("runs", {}).items():
            for variant, runs in by_variant.items():
                for r in runs:
                    o = r.get("oracle")
                    if not o or not o.get("rotation_error_deg"):
                        continue
                    w = o["turn_windows"]

                    def sums(ws, keys=("true_deg", "oracle_deg", "slam_deg")):
                        return " / ".join("-" if any(x.get(k) is None for x in ws) else f"{sum(x[k] for x in ws):.1f}"
                                          for k in keys)

                    e = o["rotation_error_deg"]
                    lines.append(f"| `{path.name}` | {drive} | {r['seed']} | {o['frames']} | {e['median']:.2f} / "
                                 f"{e['p90']:.2f} | {sums(w)} | "
                                 f"{sums(w[:3], ('true_deg', 'oracle_deg', 'slam_deg', 'slam_old_points_deg'))} |")
    lines += ["", "Machines and dates: " + "; ".join(f"`{p.name}` {machine_line((load(p) or {}).get('machine'))}"
                                                   for p in oracles), ""]


def learning_section(lines: list[str], name: str = "learning_report", table: str = "own_fast",
                     resolution: str = "320x240", title: str = "Labelled random walks and prediction quality") -> None:
    d = load(REPO / "docs" / "results" / f"{name}.json")
    if not d:
        return
    inp, fr = d["inputs"], d["failure_rates"]
    lines += [f"## {title} (issue 8, sections 1, 2, 5)", "",
              f"Produced by `scripts/collect_transitions.py` (random walks, uniform over the collision-free actions, "
              f"in `training` with own SLAM at {resolution}; the step failure rule labels) and `scripts/learning_report.py` "
              f"on {d.get('date_utc')}, commit {d.get('commit')}. **Partial data: {inp['steps']} steps in "
              f"{inp['episodes']} episodes, {inp['failures']} failures** ({f(fr['rate'], 1, pct=True)} per step); "
              "the collection is resumable and grows session by session: every figure below is for these counts "
              "only, nothing is extrapolated.", ""]

    def bands(rows, key, edges, unit):
        out = []
        for lo, hi in zip(edges[:-1], edges[1:]):
            sel = [r for r in rows if lo <= r[key][0] < hi]
            n = sum(r["steps"] for r in sel)
            k = sum(r["failures"] for r in sel)
            label = f"{lo:g}+ {unit}" if hi >= 1e8 else f"{lo:g}-{min(hi, 30) if unit == 'deg' else hi:g} {unit}"
            out.append(f"| {label} | {n} | {k} | {f(k / n, 1, pct=True) if n else '–'} |")
        return out

    lines += ["| heading change (abs) | steps | failures | rate |", "|---|---|---|---|"]
    lines += bands(fr["by_dtheta_bin"], "dtheta_deg", [0, 7.5, 15, 22.5, 30.01], "deg")
    lines += ["", "| predicted N3D | steps | failures | rate |", "|---|---|---|---|"]
    rows = [{**r, "n3d": [r["n3d"][0], r["n3d"][1] if r["n3d"][1] is not None else 1e9]} for r in fr["by_n3d_bin"]]
    lines += bands(rows, "n3d", [0, 60, 150, 300, 1e9], "points")
    lines += ["", "| direction | steps | failures | rate |", "|---|---|---|---|"]
    for r in fr["by_direction"]:
        lines.append(f"| {r['direction']} | {r['steps']} | {r['failures']} | {f(r['rate'], 1, pct=True)} |")
    if fr.get("by_episode_step"):  # a young map: steps soon after SLAM initialised
        lines += ["", "| step of the episode (1: the first after SLAM initialised) | steps | failures | rate |",
                  "|---|---|---|---|"]
        for r in fr["by_episode_step"]:
            lo, hi = r["steps_of_episode"]
            lines.append(f"| {lo}{'' if hi == lo else '-' + (str(hi) if hi is not None else '')} | {r['steps']} | "
                         f"{r['failures']} | {f(r['rate'], 1, pct=True)} |")
    sp = d["split"]
    lines += ["", f"Split by episode (seed {sp['seed']}): train {sp['train']['episodes']} episodes / "
              f"{sp['train']['failures']} failures, calibration {sp['calibration']['episodes']} / "
              f"{sp['calibration']['failures']}, test {sp['test']['episodes']} / {sp['test']['failures']}. "
              f"Threshold per scorer chosen on the calibration part: {d['threshold_rule']}. "
              f"`q`: {d['offline_q'].get('passes')} passes of offline Q-learning over the train part "
              f"(gamma {d['offline_q'].get('gamma')}, {d['offline_q'].get('terminal')}), "
              f"{d['offline_q'].get('visited_cells')} cells visited.", "",
              "| scorer | threshold | test ROC AUC | unsafe accepted (FP) | safe vetoed (FN) |", "|---|---|---|---|---|"]
    for name, sc in d["scorers"].items():
        c = sc["test"]["confusion"]
        lines.append(f"| {name} | {f(sc['calibration']['threshold'], 3)} | {f(sc['test']['auc'], 3)} | "
                     f"{c['fp_unsafe_accepted']}/{c['n_unsafe']} | {c['fn_safe_vetoed']}/{c['n_safe']} |")
    for name, why in d.get("not_evaluated", {}).items():
        lines.append(f"| {name} | – | – | – | not evaluated: {why} |")
    cv = d.get("cross_validation")
    if cv:
        lines += ["", f"**Cross-validated by episode** ({cv['k']} folds, seed {cv['seed']}: every episode held out once, "
                  f"each scorer fitted on the other folds; {cv['steps']} steps, {cv['failures']} failures, "
                  f"{cv['episodes']} episodes; 95% intervals from {cv['n_boot']} bootstrap resamples of the "
                  "episodes). `prior` is the reward prior (nothing learned); `q[wtheta=..,wphi=..]` are tables "
                  "learned with other Eq. 2 weights; `[monotone]` is the visit-weighted monotone projection "
                  "(`splam_filter/learning/smoothing.py`).", "",
                  "| scorer | pooled ROC AUC | 95% interval | mean of fold AUCs |", "|---|---|---|---|"]
        for name, r in cv["scorers"].items():
            ci = r.get("auc_ci95") or [None, None]
            lines.append(f"| {name} | {f(r['auc'], 3)} | [{f(ci[0], 3)}, {f(ci[1], 3)}] | {f(r['fold_auc_mean'], 3)} |")
        lines += ["", "| difference of AUCs (paired, same resamples) | difference | 95% interval |", "|---|---|---|"]
        for pair, r in cv["pairs"].items():
            a, b = pair.split(" - ")
            if "n3d" in (a, b) or "svm" in (a, b) and a.startswith("q"):
                lines.append(f"| {pair} | {r['auc_diff']:+.3f} | [{r['ci95'][0]:+.3f}, {r['ci95'][1]:+.3f}] |")
        from splam_filter.core.shipped import default_table

        vc = default_table(table).metadata.get("variant_choice") or {}
        name = "q[monotone]" if vc.get("shipped") == "monotone" else "q"
        q, qn = cv["scorers"].get(name), cv["pairs"].get(f"{name} - n3d")
        if vc:
            lines += ["", f"The shipped table is `{name}` ({vc.get('rule')}; calibration AUC raw "
                          f"{f((vc.get('calibration_auc') or {}).get('raw'), 3)}, monotone "
                          f"{f((vc.get('calibration_auc') or {}).get('monotone'), 3)})."]
        if q and qn and q.get("auc_ci95"):
            above = q["auc_ci95"][0] > 0.5
            worse, better = qn["ci95"][1] < 0, qn["ci95"][0] > 0
            lines += ["", f"Read from the intervals above: the shipped table (`{name}`, the paper's reward) "
                      + ("orders failing steps below safe ones (its AUC interval lies above 0.5)" if above else
                         "does NOT clearly order failing steps below safe ones (its AUC interval reaches 0.5)")
                      + "; against N3D alone it is "
                      + (f"worse (the paired interval of {name} - n3d lies below 0): on these labels the learned table "
                         "has not earned its extra freedom" if worse else
                         f"better (the paired interval of {name} - n3d lies above 0)" if better else
                         f"not distinguishable (the paired interval of {name} - n3d contains 0)") + "."]
    lines += ["", f"Heat maps per direction: `docs/results/{name}.png`.", ""]


def band_rows(fa: dict, fb: dict, lines: list[str]) -> None:
    """Failure-rate rows of two failure tables side by side (orbslam3_transfer / heldout_map_report JSON): per N3D
    band, |dtheta| band and direction."""
    for key, unit, label in (("by_n3d", "n3d", "N3D"), ("by_dtheta_deg", "dtheta_deg", "abs heading change (deg)"),
                             ("by_direction", "direction", "")):
        for a, b in zip(fa[key], fb[key]):
            if unit == "direction":
                name = a["direction"]
            else:
                lo, hi = a[unit]
                name = f"{label} {lo:g}–{hi:g}" if hi is not None else f"{label} >= {lo:g}"
            lines.append(f"| {name} | {a['steps']} | {a['failures']} | {f(a['rate'], 1, pct=True)} | {b['steps']} | "
                         f"{b['failures']} | {f(b['rate'], 1, pct=True)} |")


def orbslam3_transfer_section(lines: list[str]) -> None:
    d = load(REPO / "docs" / "results" / "orbslam3_transfer.json")
    if not d:
        return
    fo, fw = d["failure_rates"]["orbslam3"], d["failure_rates"]["own"]
    c, th = d.get("collection") or {}, d["threshold"]
    own_in = d["inputs"]["own"]
    dd = d["failure_rates"].get("orbslam3_minus_own") or {}
    lines += ["## The shipped table with ORB-SLAM3: the transfer claim, measured as far as the data go (issue 8, sections 4, 5)", "",
              f"Produced by `scripts/orbslam3_transfer.py` ({machine_line(d.get('machine'))}): the "
              "shipped table (learned with own SLAM only) scored on labelled ORB-SLAM3 random walks in `training` at "
              f"320x240 (`{d['inputs']['orbslam3']['file']}`, all held out), against own SLAM's held-out steps (the "
              f"calibration and test parts of `{own_in['held_out_parts']['file']}` and "
              f"`{(own_in.get('other_seed') or {}).get('file', '–')}`). ORB-SLAM3 is multi-threaded and not "
              f"deterministic, and paced to the camera rate: the collection ran at {f(c.get('steps_per_minute'), 1)} "
              f"steps per minute ({c.get('steps', '–')} steps in {c.get('episodes_finished', '–')} episodes; "
              f"ends {c.get('episode_ends', {})}). **ORB-SLAM3: {fo['steps']} steps, {fo['failures']} failures** "
              f"({f(fo['rate'], 1, pct=True)}, 95 % Wilson [{f(fo['rate_wilson95'][0], 1, pct=True)}, "
              f"{f(fo['rate_wilson95'][1], 1, pct=True)}]; reasons {fo['failure_reasons']}); own SLAM held out: "
              f"{fw['steps']} steps, {fw['failures']} failures ({f(fw['rate'], 1, pct=True)}, 95 % Wilson "
              f"[{f(fw['rate_wilson95'][0], 1, pct=True)}, {f(fw['rate_wilson95'][1], 1, pct=True)}]); ORB-SLAM3 minus own "
              f"{f(dd.get('difference'), 1, pct=True)} per step, 95 % episode bootstrap "
              f"[{f((dd.get('ci95') or [None, None])[0], 1, pct=True)}, {f((dd.get('ci95') or [None, None])[1], 1, pct=True)}].", "",
              "| | ORB-SLAM3 steps | failures | rate | own steps | failures | rate |", "|---|---|---|---|---|---|---|"]

    band_rows(fo, fw, lines)
    lines += ["", "ROC AUC (95 % episode-bootstrap interval); `q` the shipped table, `prior` the reward prior, `svm` "
              "fitted on the table's own-SLAM train part; nothing is fitted on these steps:", "",
              "| scorer | ORB-SLAM3 | own SLAM (held out) |", "|---|---|---|"]
    ao, aw = d["auc"]["orbslam3"].get("scorers", {}), d["auc"]["own"].get("scorers", {})
    if d["auc"]["orbslam3"].get("note"):
        lines[-2] = lines[-2].replace("| ORB-SLAM3 |", f"| ORB-SLAM3 ({d['auc']['orbslam3']['note']}) |")
    for n in (ao or aw):
        ci = lambda v: f"{f(v['auc'], 3)} [{f(v['auc_ci95'][0], 3)}, {f(v['auc_ci95'][1], 3)}]" if v.get("auc_ci95") else "–"
        lines.append(f"| {n} | {ci(ao[n]) if n in ao else 'no failures: undefined'} | {ci(aw[n]) if n in aw else '–'} |")
    oc = th["own_threshold_on_these"]
    lines += ["", f"Threshold rule: {th['rule']}. Own SLAM's threshold {f(th['own_threshold'], 3)} on the ORB-SLAM3 "
              f"steps: {oc['fp_unsafe_accepted']}/{oc['n_unsafe']} unsafe accepted, {oc['fn_safe_vetoed']}/{oc['n_safe']} "
              "safe vetoed."]
    if th.get("measured"):
        cc, bs = th["confusion"], th["bootstrap"]
        lines += ["", f"**Measured ORB-SLAM3 threshold: {f(th['threshold'], 3)}** (own: {f(th['own_threshold'], 3)}; "
                  f"difference {f(th['difference_from_own'], 3)}, {th['distinct_q_values_between_own_and_orbslam3']} "
                  f"distinct Q values of these steps between them): {cc['fp_unsafe_accepted']}/{cc['n_unsafe']} unsafe "
                  f"accepted (FP), {cc['fn_safe_vetoed']}/{cc['n_safe']} safe vetoed (FN), {cc['tp_safe_accepted']} safe "
                  f"accepted, {cc['tn_unsafe_vetoed']} unsafe vetoed. Episode bootstrap of the rule: median "
                  f"{f(bs['median'], 3)}, 95 % [{f(bs['ci95'][0], 3)}, {f(bs['ci95'][1], 3)}], equal to own's in "
                  f"{f(bs['share_equal_to_own'], 0, pct=True)} of {bs['n']} resamples. Recorded in the shipped table "
                  "(`thresholds[\"orbslam3\"]`, with `threshold_provenance`); eval and example 05 use it.", ""]
    else:
        lines += ["", f"**No ORB-SLAM3 threshold measured**: {th['reason']}. ORB-SLAM3 runs keep own SLAM's "
                  "threshold, recorded as transferred (not measured).", ""]
    lines += ["ROC curves own vs ORB-SLAM3: `docs/results/orbslam3_transfer.png`.", ""]


def heldout_map_section(lines: list[str]) -> None:
    for path in sorted((REPO / "docs" / "results").glob("heldout_*.json")):
        d = load(path)
        if not d:
            continue
        m = d["inputs"]["held_out_map"]["map"]
        fh, ft = d["failure_rates"]["held_out_map"], d["failure_rates"]["training"]
        c = d.get("collection") or {}
        be = d.get("backend", "own")
        bname = "Own-SLAM" if be == "own" else f"{be} (ORB-SLAM3)" if be == "orbslam3" else be
        lines += [f"## Prediction quality on a map the scorers never saw: `{m}`"
                  + ("" if be == "own" else f", {be}") + " (issue 8, section 5)", "",
                  f"Produced by `scripts/heldout_map_report.py` ({machine_line(d.get('machine'))}). {bname} random "
                  f"walks in `{m}` (`{d['inputs']['held_out_map']['file']}`, collected at "
                  f"{', '.join(str(x) for x in c.get('collected_at_commits', []))}; **{fh['steps']} steps, "
                  f"{fh['failures']} failures, {fh['episodes']} episodes** so far, a partial collection reported "
                  "with its counts) scored by the SHIPPED scorers and judged at their SHIPPED thresholds, all fitted "
                  "and calibrated in `training`; nothing is fitted or tuned on this map. Beside it, the "
                  f"`training` steps the artifacts did not learn from ({ft['steps']} steps, {ft['failures']} failures: "
                  + ("the calibration part, on which the thresholds were chosen, and the test part)." if be == "own" else
                     f"every {be} step of the training map; the q threshold is the one measured on them, the n3d and svm "
                     "thresholds own SLAM's, transferred)."),
                  "", f"| | `{m}` steps | failures | rate | `training` steps | failures | rate |",
                  "|---|---|---|---|---|---|---|"]
        band_rows(fh, ft, lines)
        lines += ["", "ROC AUC (95 % episode-bootstrap interval) and, at each scorer's shipped threshold, the share of "
                  "unsafe steps accepted (FP) and of safe steps vetoed (FN):", "",
                  f"| scorer | AUC `{m}` | FP `{m}` | FN `{m}` | AUC `training` | FP `training` | FN `training` |",
                  "|---|---|---|---|---|---|---|"]
        ah, at = d["auc"]["held_out_map"].get("scorers", {}), d["auc"]["training"].get("scorers", {})
        ch, ct = d["at_shipped_threshold"]["held_out_map"], d["at_shipped_threshold"]["training"]

        def ci(v):
            return f"{f(v['auc'], 3)} [{f(v['auc_ci95'][0], 2)}, {f(v['auc_ci95'][1], 2)}]" if v.get("auc_ci95") else "–"

        def fpfn(cc, n):
            return (f"{cc[n]['fp_unsafe_accepted']}/{cc[n]['n_unsafe']}", f"{cc[n]['fn_safe_vetoed']}/{cc[n]['n_safe']}") \
                if n in cc else ("–", "–")
        for n in ah:
            a1, a2 = fpfn(ch, n)
            b1, b2 = fpfn(ct, n)
            lines.append(f"| {n} | {ci(ah[n])} | {a1} | {a2} | {ci(at.get(n, {}))} | {b1} | {b2} |")
        pairs = d["auc"]["held_out_map"].get("pairs") or {}
        if pairs:
            lines += ["", "Paired AUC differences on `" + m + "` (episode bootstrap): " + "; ".join(
                f"{k} {f(v.get('auc_diff'), 3)} [{f((v.get('ci95') or [None, None])[0], 3)}, "
                f"{f((v.get('ci95') or [None, None])[1], 3)}]" for k, v in pairs.items()) + "."]
        nb = d.get("nbv")
        if nb:
            cc = nb["confusion"]
            lines += ["", f"NBV (replayed so far: {nb['episodes']} of {nb.get('episodes_held_out', '?')} episodes, shortest "
                      f"first, {nb['steps']} steps, {nb['failures']} failures; {nb['labels_agreeing_with_log']} replayed "
                      "labels agree with the log; the other scorers above use every episode): "
                      f"AUC {f(nb['auc'], 3)}; at its shipped threshold {cc['fp_unsafe_accepted']}/{cc['n_unsafe']} "
                      f"unsafe accepted, {cc['fn_safe_vetoed']}/{cc['n_safe']} safe vetoed."
                      + (" On the same replayed steps: " + ", ".join(f"{n} {f(v, 3)}" for n, v in nb["auc_on_these_steps"].items())
                         + " (AUC)." if nb.get("auc_on_these_steps") else "")]
        else:
            lines += ["", "NBV: not evaluated here (it needs the perception state: a replay of the episodes, "
                      "`--replay-nbv MINUTES` at the collection's commit)."]
        lines += ["", f"ROC curves: `{path.with_suffix('.png').relative_to(REPO)}`.", ""]


def n3d_section(lines: list[str]) -> None:
    d = load(REPO / "docs" / "results" / "n3d_report.json")
    if not d:
        return
    e, a, r, o = d["predicted_n3d_executed"], d["predicted_n3d_all_valid_actions"], d["viewing_ray_rule_60deg"], d["overlap"]
    lines += ["## The N3D prediction (issue 8, section 2)", "",
              f"Produced by `scripts/n3d_report.py` from the same random walks ({d['steps']} steps, {d['episodes']} "
              f"episodes, `{d['map']}`, camera profile `{d['profile']}`, {d['backend']} SLAM; "
              f"{machine_line(d.get('machine'))}).", "",
              f"* Predicted N3D of the executed actions: median {f(e['median'], 0)}, 10-90 % {f(e['p10'], 0)}-"
              f"{f(e['p90'], 0)}, {f(e['share_above_600'], 1, pct=True)} above the paper's 600-point cap "
              f"(all {a['n']} collision-free candidate actions: median {f(a['median'], 0)}, "
              f"{f(a['share_above_600'], 1, pct=True)} above 600). The paper's bins (0-600 in 20) fit this profile "
              "and are kept.",
              f"* The viewing-ray rule (60 deg, `N3DConfig.max_view_angle_deg`) changed {r['actions_changed']} of "
              f"{r['actions']} predictions: a 1 m step with at most 30 deg of turn moves the viewing ray of a point "
              "more than 60 deg only within about a metre of the camera, where this room has no mapped points. "
              "It stays available and off by default."]
    if o:
        lines += [f"* Predicted N3D against the overlap own SLAM achieved ({o['definition']}), {o['steps']} steps: "
                  f"Pearson {f(o['pearson'], 2)}, Spearman {f(o['spearman'], 2)}; the achieved overlap is a median "
                  f"{f(o['median_ratio_overlap_over_predicted'], 2)} of the prediction (median relative error "
                  f"{f(o['median_relative_error'], 2)}): the prediction counts map points that stay in view, own "
                  "SLAM re-tracks only some of them across a metre (it triangulates new points rather than fusing "
                  "them with old ones). The ranking, not the count, is what the filter uses."]
    lines.append("")


def start_sampling_section(lines: list[str]) -> None:
    """docs/results/start_sampling.json (scripts/start_sampling_check.py): the training env's resets."""
    d = load(REPO / "docs" / "results" / "start_sampling.json")
    if not d:
        return
    lines += ["## Where the training env starts its episodes (issue 8, section 3)", "",
              f"Produced by `scripts/start_sampling_check.py` ({machine_line(d.get('machine'))}): `StepEnv.reset` from "
              f"the same seeds in `{d['map']}` with {d['backend']} SLAM, the random start facing texture by the map file "
              "(the default: plain surfaces under half of the view, median distance at least 1 m, "
              "`StepEnvConfig.start_view_max_plain`) and with a uniform yaw (`start_view_max_plain=None`). A start "
              "where SLAM does not initialise in 3 manoeuvres is replaced by a new one.", "",
              "| start rule | resets | start poses tried | initialised at the first pose | manoeuvres | wall s |",
              "|---|---|---|---|---|---|"]
    for arm, a in d.get("arms", {}).items():
        lines.append(f"| {arm} | {a['resets']} | {a['start_samples']} | {a['first_start_initialised']} | "
                     f"{a['init_attempts']} | {a['wall_s']:.0f} |")
    lines.append("")


def online_training_section(lines: list[str]) -> None:
    """docs/results/train_online/ (splam-filter train, scripts/training_curve.py, scripts/online_table_report.py)."""
    base = REPO / "docs" / "results" / "train_online"
    c, h, log = load(base / "training_curve.json"), load(base / "heldout.json"), load(base / "train_log.json")
    if not c or not log:
        return
    cfg = log.get("config") or {}
    planned = int(cfg.get("random_episodes", 0)) + 9 * int(cfg.get("episodes_per_epsilon", 0))
    lines += ["## Online training: the paper's Algorithm 1 at its full schedule (issue 8, section 3)", "",
              f"`splam-filter train --workers {log.get('workers')} --seed {cfg.get('seed')}` in `training` with own "
              f"SLAM (fast camera; `docs/results/train_online/`, its README gives the machine and date): "
              f"**{c['episodes']} of {planned} episodes** ({log.get('status')}), {c['steps']} steps in "
              f"{f(c['run_wall_s'] / 60, 1)} min of wall time over all invocations "
              f"({f(c['steps_per_s'], 3)} steps/s with {log.get('workers')} workers; target: the full schedule in "
              "<= 30 min on 2 cores). Per exploitation level (random phase, then epsilon = the probability of a "
              "Q-filtered step): episodes, steps per episode, and how many ended by a SLAM failure (a capped episode "
              "counts its cap). Partial runs are shown with their counts, never extrapolated.", "",
              "| level | episodes | steps per episode: mean (sd) | SLAM failures | steps to failure (mean) | capped |",
              "|---|---|---|---|---|---|"]
    for r in c["levels"]:
        lines.append(f"| {r['level']} | {r['episodes']} | {r['steps_mean']:.1f} ({r['steps_std']:.1f}) | "
                     f"{r['slam_failures']} | {f(r['steps_to_failure_mean'], 1)} | {r['capped']} |")
    lines.append("")
    sc = load(base / "schedule_check.json")
    if sc:
        rp = sc["replayed_min"]
        lines += [f"Where the wall time goes (`scripts/train_schedule_check.py`, from the log, no new runs): "
                  f"{sc['fit']['s_per_step']:.2f} s per step and {sc['fit']['s_per_reset']:.1f} s per reset "
                  f"(resets {100 * sc['fit']['reset_share']:.0f} % of the episodes' time). The same episodes replayed "
                  f"on {sc['workers']} workers: rounds of {sc['round_episodes']} (as run) "
                  f"{rp['rounds'][str(sc['round_episodes'])]} min, rounds of 6 {rp['rounds']['6']} min, a lag-3 "
                  f"pipeline {rp['pipeline_lag']['3']} min, no idle worker at all {rp['floor_no_idle']} min: "
                  "scheduling alone cannot reach the 30-minute target; the per-step cost (closed loop at ~3x "
                  "real time per core) has to fall.", ""]
    if h:
        cov = h.get("coverage") or {}
        lines += [f"The table it learned beside the shipped (offline) one, on labelled steps neither learned from "
                  f"(`scripts/online_table_report.py`, {machine_line(h.get('machine'))}; table of "
                  f"{h['table'].get('episodes')} episodes, {cov.get('cells_updated')} of {cov.get('cells')} cells "
                  "updated): ROC AUC with 95 % episode-bootstrap intervals.", "",
                  "| held-out steps | steps | failures | " + " | ".join(h["auc"][next(iter(h["auc"]))]["scorers"])
                  + " |", "|---|---|---|" + "---|" * len(h["auc"][next(iter(h["auc"]))]["scorers"])]
        for k, a in h["auc"].items():
            if "scorers" not in a:
                continue
            lines.append(f"| {k} | {a['steps']} | {a['failures']} | " + " | ".join(
                f"{v['auc']:.3f} [{v['auc_ci95'][0]:.2f}, {v['auc_ci95'][1]:.2f}]" for v in a["scorers"].values()) + " |")
        lines += ["", "At the thresholds (online tables: chosen by the shipped rule on the `training` calibration "
                  "part; shipped and n3d: their shipped ones), unsafe steps accepted (FP) and safe steps vetoed (FN):", "",
                  "| held-out steps | " + " | ".join(f"{n} ({f(t, 3)})" for n, t in h["thresholds"].items()) + " |",
                  "|---|" + "---|" * len(h["thresholds"])]
        for k, byname in h.get("at_threshold", {}).items():
            cells = []
            for n in h["thresholds"]:
                m = byname.get(n) or {}
                cells.append(f"FP {m.get('fp_unsafe_accepted')}/{m.get('n_unsafe')}, "
                             f"FN {m.get('fn_safe_vetoed')}/{m.get('n_safe')}")
            lines.append(f"| {k} | " + " | ".join(cells) + " |")
        lines.append("")


def _steps_rows(summary: dict, lines: list[str]) -> None:
    lines += ["| scorer | threshold | episodes | steps per episode: mean (sd) [min, max] | SLAM failures | capped | "
              "collisions | distance driven (m) | distance per failure (m) | no-safe steps |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for name, s in summary.items():
        count = f"{s['episodes']}" + (f" of {s['planned']}" if s["planned"] > s["episodes"] else "")
        stats = "–" if s["steps_mean"] is None else (
            f"{s['steps_mean']:.1f} ({f(s['steps_std'], 1) if s['steps_std'] is not None else '–'}) "
            f"[{s['steps_min']}, {s['steps_max']}]")
        lines.append(f"| {name} | {f(s['threshold'], 3) if s['threshold'] is not None else '–'} | {count} | {stats} | "
                     f"{s['slam_failures']} | {s['capped']} | {s['collisions']} | {s['distance_m']:.1f} | "
                     f"{f(s['distance_per_failure_m'], 1) if s['distance_per_failure_m'] else '–'} | {s['no_safe_steps']} |")


def baselines_section(lines: list[str]) -> None:
    """The shipped SVM, N3D and NBV baselines (scripts/ship_baselines.py): what they were fitted / calibrated on."""
    from splam_filter.core.errors import BaselineArtifactError
    from splam_filter.core.shipped import default_n3d, default_nbv, default_svm

    try:
        svm, nbv, n3d = default_svm(), default_nbv(), default_n3d()
    except BaselineArtifactError:
        return
    sm, nm, dm = svm.metadata, nbv.metadata, n3d.metadata
    sc, nc, dc = sm["calibration"]["confusion"], nm["calibration"]["confusion"], dm["calibration"]["confusion"]
    r = nm["replay"]
    lines += ["## Shipped baselines: SVM, N3D and NBV (issue 8, section 5)", "",
              f"Produced by `scripts/ship_baselines.py` on `{sm['data']['file']}` with the shipped Q table's episode "
              f"split (seed {sm['split']['seed']}, fractions {sm['split']['fractions']}), own SLAM, "
              f"{sm['camera_profile']['name']} camera; threshold rule: {sm['threshold_rule']}.", "",
              f"* **SVM** ({machine_line(sm['machine'])}): fitted on the train part ({sm['fit']['n_train']} steps, "
              f"{sm['fit']['n_failed']} failures), C = {sm['fit']['C']:g}, gamma = {sm['fit']['gamma']:g} by "
              f"{sm['fit']['cv']} (AUC {f(sm['fit']['cv_auc'], 3)} +- {f(sm['fit']['cv_auc_std'], 3)}); threshold "
              f"{f(svm.threshold, 4)} on the calibration part ({sc['n_safe'] + sc['n_unsafe']} steps, {sc['n_unsafe']} "
              f"failures: {sc['fp_unsafe_accepted']} unsafe accepted, {sc['fn_safe_vetoed']} safe vetoed; AUC "
              f"{f(sm['calibration']['auc'], 3)}).",
              f"* **N3D** ({machine_line(dm['machine'])}): nothing fitted; threshold {f(n3d.threshold, 1)} points on the "
              f"calibration part ({dc['n_safe'] + dc['n_unsafe']} steps, {dc['n_unsafe']} failures: "
              f"{dc['fp_unsafe_accepted']} unsafe accepted, {dc['fn_safe_vetoed']} safe vetoed; AUC "
              f"{f(dm['calibration']['auc'], 3)}).",
              f"* **NBV** ({machine_line(nm['machine'])}): the calibration episodes driven again to give the score its "
              f"perception state ({r['episodes']} of {r['calibration_episodes']} episodes, {r['steps_replayed']} steps, "
              f"{r['order']}{'' if r['complete'] else '; the replay was cut by its time budget'}); the replay matched the "
              f"log on {r['steps_replayed'] - r['labels_differ']} of {r['steps_replayed']} labels and "
              f"{r['steps_replayed'] - r['n3d_differ']} of {r['steps_replayed']} N3D values. Threshold "
              f"{f(nbv.threshold, 2)} ({nc['n_safe'] + nc['n_unsafe']} steps, {nc['n_unsafe']} failures: "
              f"{nc['fp_unsafe_accepted']} unsafe accepted, {nc['fn_safe_vetoed']} safe vetoed; AUC "
              f"{f(nm['calibration']['auc'], 3)} on these steps)" + (
                  ": a calibration on few failures, to be completed by rerunning the script." if not r["complete"] else "."),
              ""]


def steps_section(lines: list[str]) -> None:
    """`splam-filter eval steps` into docs/results/steps_till_failure/ (config.json + runs.jsonl), and the
    previous run (an older table, no svm / nbv) kept in previous/."""
    from splam_filter.experiments.report import write_report
    from splam_filter.experiments.steps import summarise
    from splam_filter.experiments.store import read_runs

    d = REPO / "docs" / "results" / "steps_till_failure"
    cfg = load(d / "config.json")
    prev = d / "previous" / "episodes.jsonl"
    if not cfg and not prev.exists():
        return
    lines += ["## Steps till SLAM failure (issue 8, section 5; the paper's Fig. 5)", ""]
    if cfg:
        runs = read_runs(d)
        exp = cfg["experiment"]
        summ = summarise(runs, cfg.get("planned"), exp["scorers"])
        write_report(d)  # report.md and steps.png next to the results
        loads = [r["load_avg"][0] for r in runs if r.get("load_avg")]
        commits = sorted({str(r.get("git_commit")) for r in runs})
        n, planned = len(runs), cfg.get("n_runs")
        ran = (f"; episodes run at commit(s) {', '.join(commits)}, load {min(loads):.1f}-{max(loads):.1f} while they "
               "ran" if loads else "")
        lines.append(
            f"Produced by `splam-filter eval steps --out docs/results/steps_till_failure` "
            f"({machine_line(cfg.get('machine'))}{ran}): in `{exp['map']}` ({exp['slam']} SLAM, {exp['camera']} camera), "
            "each scorer filters a random walk (a random collision-free action among those it scores at or above its "
            "threshold; none: the best-scoring one, counted as a no-safe step) from the same seeded starts (seed "
            f"{exp['seed']}); an episode ends at a SLAM failure under the step rule, a collision or the "
            f"{exp['max_steps']}-step cap. Scorers and thresholds are `eval table1`'s: the shipped Q table, SVM and NBV "
            "calibration at their calibrated thresholds, N3D at its calibrated threshold. Collision-free is judged from "
            "the true pose (the arcs are executed from it; judged from the drifting odometry, the previous run drove "
            "into walls). "
            + (f"**Partial: {n} of {planned} episodes; the counts are per scorer** (the run resumes; nothing is "
               "extrapolated)." if planned and n < planned else f"{n} episodes."))
        lines += ["", "![steps till failure](results/steps_till_failure/steps.png)", ""]
        _steps_rows(summ, lines)
        lines.append("")
        from splam_filter.experiments.steps import paired_vs

        pv = paired_vs(runs, "naive", exp["scorers"])
        if pv:
            lines += ["Paired with the bare random walk on the same episodes (same seeded start; "
                      "`splam_filter.experiments.steps.paired_vs`): steps(scorer) - steps(naive), mean with a bootstrap "
                      "95 % interval (10,000 resamples, seed 0), and the exact sign test. Capped episodes count their "
                      "cap, so these are lower bounds where one is capped.", "",
                      "| scorer | episodes | mean difference [95 % CI] | further / same / less | sign test p |",
                      "|---|---|---|---|---|"]
            lines += [f"| {k} | {v['episodes']} | {v['mean_difference']:+.1f} [{v['ci95'][0]:+.1f}, {v['ci95'][1]:+.1f}] | "
                      f"{v['wins']} / {v['ties']} / {v['losses']} | {v['sign_test_p']:.3f} |" for k, v in pv.items()]
            lines.append("")
    if prev.exists():
        rows = [json.loads(x) for x in prev.read_text().splitlines() if x.strip()]
        meta = load(d / "previous" / "summary.json") or {}
        lines += [f"The previous run (`scripts/steps_till_failure.py` before `eval steps`; "
                  f"{machine_line(meta.get('machine'))}): an older offline table "
                  f"(`docs/results/steps_till_failure/qtable.npz`: {meta.get('table_provenance', '?')}), no SVM or "
                  "NBV, the N3D threshold of an earlier report, and collision-free judged from odometry (hence its "
                  "collisions).", ""]
        _steps_rows(summarise(rows), lines)
        lines.append("")


def fuzz_section(lines: list[str]) -> None:
    d = load(BENCH / "fuzz_stacks.json")
    if not d:
        return
    orders = ", ".join(f"`{k}` {v}" for k, v in sorted(d["orders"].items(), key=lambda kv: -kv[1]))
    outcomes = ", ".join(f"{k} {v}" for k, v in d["outcomes"].items())
    lines += ["## Filter stacks in every order: fuzzing (issue 7)", "",
              f"Produced by `scripts/fuzz_stacks.py --cases {d['cases']}` (seed {d['seed']}) on {d['date_utc']}; "
              f"{d['machine'].get('platform')}; commit {d['git']['commit'][:7]}; {d['machine'].get('cpus')} CPUs; "
              f"load {d['machine']['load_avg'][0]:.1f}. Random requests, Q tables, point clouds, starts and goals "
              "through filters stacked in every order, checking continuity at splices, limits, no NaN, the veto "
              "honoured (a vetoed plan's executed prefix is a scored-safe recovery arc) and the commitment carried "
              "consistently; a typed NoSafeActionError is an allowed outcome.", "",
              f"**{d['cases']} cases, {d['violations']} violations**, {d['wall_time_s']:.0f} s wall "
              f"({d['cases_per_s']:.0f} cases/s on a loaded machine). Cases per order: {orders}. Outcomes: {outcomes}. "
              "CI runs a 500-case slice (`tests/scripts/test_fuzz_stacks.py`).", ""]


#: the paper's Table 1 (goal-based, Bernstein curves, PTAM; successes of 10 runs per map)
PAPER_TABLE1 = {"map1": {"naive": 2, "q": 9}, "map2": {"naive": 0, "q": 8}, "map3": {"naive": 0, "q": 6}}


def _scorer_order(runs: list[dict]) -> list[str]:
    """The scorers of ``runs`` in the paper's column order (naive, n3d, svm, nbv, q), others last."""
    order = ["naive", "n3d", "svm", "nbv", "q"]
    return sorted({r["scorer"] for r in runs}, key=lambda x: order.index(x) if x in order else len(order))


def _table1_beside_paper(runs: list[dict], planned: dict, lines: list[str]) -> None:
    """Successes per map and scorer with the runs they come from, beside the paper's (RL = q, naive)."""
    from collections import defaultdict

    ok, n = defaultdict(int), defaultdict(int)
    for r in runs:
        if r.get("outcome") == "error":
            continue
        n[(r["map"], r["scorer"])] += 1
        ok[(r["map"], r["scorer"])] += bool(r.get("success"))
    scorers = _scorer_order(runs)
    per_row = max(planned.values()) if planned else None
    lines += ["| map | " + " | ".join(f"{sc} (ours)" for sc in scorers) + " | naive (paper) | RL (paper) |",
              "|---|" + "---|" * (len(scorers) + 2)]
    for m in sorted({r["map"] for r in runs}):
        cells = [f"{ok[(m, sc)]}/{n[(m, sc)]}" + (f" of {per_row}" if per_row and n[(m, sc)] < per_row else "")
                 for sc in scorers]
        p = PAPER_TABLE1.get(m, {})
        lines.append(f"| {m} | " + " | ".join(cells) + f" | {p.get('naive', '–')}/10 | {p.get('q', '–')}/10 |")
    lines.append("")


def table1_combined_section(lines: list[str], pattern: str = "table1_orbslam3_s*",
                            title: str = "Table 1 with ORB-SLAM3 (naive and q), the seed folders together",
                            what: str = "seeds") -> None:
    """Table 1's rows run in several folders (``docs/results/eval/<pattern>``: seed folders of one setting, or
    scorer folders of one setting), beside the paper's."""
    from splam_filter.experiments.store import read_runs

    folders = sorted((REPO / "docs" / "results" / "eval").glob(f"{pattern}/config.json"))
    if not folders:
        return
    settings = set()
    for f in folders:  # the folders must differ only in their seeds or scorers
        exp = dict((load(f) or {}).get("experiment", {}))
        exp.pop("seed", None), exp.pop("runs", None)
        exp["groups"] = [{k: v for k, v in g.items() if k != "scorers"} for g in exp.get("groups", [])]
        settings.add(json.dumps(exp, sort_keys=True))
    if len(settings) > 1:
        raise SystemExit(f"write_results_md: the folders {pattern} were run with different settings; "
                         "they cannot be one table")
    runs = [r for f in folders for r in read_runs(f.parent)]
    seeds = sorted({r["seed"] for r in runs})
    commits = sorted({str(r.get("git_commit")) for r in runs})
    scorers = _scorer_order(runs)
    lines += [f"### {title}", "",
              f"{', '.join('`' + str(f.parent.relative_to(REPO)) + '`' for f in folders)} (the {what} together): "
              f"seeds {seeds[0]}-{seeds[-1]} ({len(runs)} runs, commit(s) {', '.join(commits)}). Successes beside the "
              "paper's Table 1 (PTAM there; RL = the q scorer), out of the 10 runs per row the paper had; then SLAM "
              "alive (mean s), runs without any SLAM failure, path driven and recoveries per run.", ""]
    _table1_beside_paper(runs, {"row": 10}, lines)
    lines += ["| map | scorer | runs | SLAM alive s (mean) | runs without a SLAM failure | path m per run | "
              "recoveries per run |", "|---|---|---|---|---|---|---|"]
    for m in sorted({r["map"] for r in runs}):
        for sc in scorers:
            rs = [r for r in runs if r["map"] == m and r["scorer"] == sc and r.get("outcome") != "error"]
            if not rs:
                continue
            alive = [r["failure_time_s"] if r.get("failure_time_s") is not None else r["sim_time_s"] for r in rs]
            lines.append(f"| {m} | {sc} | {len(rs)} | {sum(alive) / len(alive):.0f} | "
                         f"{sum(1 for r in rs if not r.get('failure_reason'))} | "
                         f"{sum(r['path_length_m'] for r in rs) / len(rs):.1f} | "
                         f"{sum(r.get('recoveries') or 0 for r in rs) / len(rs):.1f} |")
    lines.append("")


#: one change measured on the same (map, seed) runs: (title, before folder, after folder, scorers, what changed)
PAIRED_CHANGES = (
    ("The SVM scores heading changes beyond 30 deg as -inf (0f11396)", "table1_640det_848e20f",
     "table1_640det_svm_0f11396", ("svm",),
     "`SvmScorer(beyond_range_score=-inf)`: before it, the RBF's intercept judged the 84-93 deg U-turn steps safe"),
    ("Anchored perception in cycles with an untrusted metric frame (7f0bdbe, `--anchored-perception`)",
     "table1_640det_848e20f", "table1_640det_anchored_7f0bdbe", ("n3d", "q"),
     "a cycle whose SLAM tracks but whose metric frame is untrusted is scored with the tracked points placed at the "
     "believed camera instead of passing unscored"),
    ("Scan matching against the known map (7ec871f, `--scan-matching`)", "table1_640det_848e20f",
     "table1_640det_scan_7ec871f", ("n3d", "q"),
     "before every plan the range scan is matched to the known grid and an accepted match corrects the belief (and "
     "the perception's points with it); SLAM is untouched"),
)


def _sign_p(wins: int, losses: int) -> float:
    """Exact two-sided sign test over the non-tied pairs."""
    import math

    n, k = wins + losses, min(wins, losses)
    return min(1.0, 2.0 * sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n) if n else 1.0


def paired_changes_section(lines: list[str]) -> None:
    """Each change of :data:`PAIRED_CHANGES` on the runs both folders have (same map, seed, scorer; every other
    setting equal): successes, SLAM alive, failures in unscored cycles, and sign tests over the differing pairs."""
    from splam_filter.experiments.store import read_runs

    done = False
    for title, before, after, scorers, what in PAIRED_CHANGES:
        db, da = REPO / "docs" / "results" / "eval" / before, REPO / "docs" / "results" / "eval" / after
        if not ((db / "config.json").exists() and (da / "config.json").exists()):
            continue
        rb = {(r["map"], r["scorer"], r["seed"]): r for r in read_runs(db) if r.get("outcome") != "error"}
        ra = {(r["map"], r["scorer"], r["seed"]): r for r in read_runs(da) if r.get("outcome") != "error"}
        keys = sorted(k for k in ra if k in rb and k[1] in scorers)
        if not keys:
            continue
        if not done:
            lines += ["### One change at a time, on the same runs", "",
                      "Each row pairs the runs two folders both have (same map, scorer and seed, every other setting "
                      "equal; a run is a function of its spec from 848e20f on), before and after one change. Counts "
                      "of the pairs finished so far, not rates. SLAM alive: sim time to the first SLAM failure (the "
                      "whole run without one); a run without a SLAM failure counts as alive longer than one with, two without as "
                      "the same. Sign tests (exact, two-sided) over the pairs that differ.", "",
                      "| change | scorer | pairs | successes before -> after (p) | reached by belief before -> after | "
                      "SLAM alive s, mean before -> after | "
                      "alive longer / same / shorter (p) | failures in an unscored cycle before -> after | "
                      "blind cycles before -> after |", "|---|---|---|---|---|---|---|---|---|"]
            done = True
        for sc in scorers:
            ks = [k for k in keys if k[1] == sc]
            if not ks:
                continue
            alive = lambda r: r["failure_time_s"] if r.get("failure_time_s") is not None else r["sim_time_s"]  # noqa: E731
            sb = sum(bool(rb[k].get("success")) for k in ks)
            sa = sum(bool(ra[k].get("success")) for k in ks)
            w = sum(bool(ra[k].get("success")) and not rb[k].get("success") for k in ks)
            lo = sum(bool(rb[k].get("success")) and not ra[k].get("success") for k in ks)
            def gain(k):  # > 0: SLAM alive longer after; a run without a SLAM failure outlives any with one
                fb, fa = rb[k].get("failure_time_s") is not None, ra[k].get("failure_time_s") is not None
                if not (fb or fa):
                    return 0.0
                if fb != fa:
                    return 1.0 if fb else -1.0
                return alive(ra[k]) - alive(rb[k])

            d = [gain(k) for k in ks]
            longer, shorter = sum(x > 0.5 for x in d), sum(x < -0.5 for x in d)
            ub = sum(rb[k].get("failure_decision") == "unscored" for k in ks)
            ua = sum(ra[k].get("failure_decision") == "unscored" for k in ks)
            bb = sum(sum((rb[k].get("blind_cycles") or {}).values()) for k in ks)
            ba = sum(sum((ra[k].get("blind_cycles") or {}).values()) for k in ks)
            hb = sum(rb[k].get("outcome") == "reached" for k in ks)
            ha = sum(ra[k].get("outcome") == "reached" for k in ks)
            mb = sum(alive(rb[k]) for k in ks) / len(ks)
            ma = sum(alive(ra[k]) for k in ks) / len(ks)
            lines.append(f"| {title} (`{before}` -> `{after}`) | {sc} | {len(ks)} | {sb} -> {sa} ({_sign_p(w, lo):.2f}) | "
                         f"{hb} -> {ha} | {mb:.0f} -> {ma:.0f} | {longer} / {len(ks) - longer - shorter} / {shorter} "
                         f"({_sign_p(longer, shorter):.2f}) | {ub} -> {ua} | {bb} -> {ba} |")
    if done:
        lines += [""] + [f"* {t}: {w}." for t, _, _, _, w in PAIRED_CHANGES] + [""]


def belief_at_goal_section(lines: list[str], pattern: str = "table1_640det_*") -> None:
    """Of the runs that ended reached (the belief in the goal disc), how many the truth puts in it, per map: the
    belief's error at the goal against SLAM failure as what costs successes."""
    from splam_filter.experiments.store import read_runs

    folders = sorted((REPO / "docs" / "results" / "eval").glob(f"{pattern}/config.json"))
    runs = [r for f in folders for r in read_runs(f.parent) if r.get("outcome") != "error"]
    if not runs:
        return
    lines += [f"### Reached by belief, missed by ground truth (`{pattern}`)", "",
              f"{', '.join('`' + f.parent.name + '`' for f in folders)} together ({len(runs)} runs): the runs whose "
              "robot stopped believing it was in the goal disc (`reached`), how many ground truth puts there too "
              "(successes, plain runs: no SLAM failure either), and the true final errors of the others.", "",
              "| map | runs | reached by belief | successes | true final error of the others, m |", "|---|---|---|---|---|"]
    for m in sorted({r["map"] for r in runs}):
        rs = [r for r in runs if r["map"] == m]
        reached = [r for r in rs if r.get("outcome") == "reached"]
        miss = sorted(r["final_error_m"] for r in reached if not r.get("success"))
        lines.append(f"| {m} | {len(rs)} | {len(reached)} | {sum(bool(r.get('success')) for r in reached)} | "
                     + (f"{miss[0]:.2f}-{miss[-1]:.2f} (median {miss[len(miss) // 2]:.2f})" if miss else "-") + " |")
    lines.append("")


def route_view_section(lines: list[str]) -> None:
    """docs/results/route_view.json (scripts/route_view.py): what a forward-looking camera faces along each route."""
    d = load(REPO / "docs" / "results" / "route_view.json")
    if not d:
        return
    lines += ["### What the camera faces along each route (the map files, no SLAM)", "",
              f"Produced by `scripts/route_view.py` ({machine_line(d.get('machine'))}): the global grid path of each "
              f"map's default task sampled every {d['routes'][0]['step_m']} m, the camera looking along the path's "
              f"tangent (a robot driving forward), its {d['hfov_deg']} deg horizontal field of view cast on the map's "
              "walls and boxes (`splam_filter.sim.view.faced_surfaces`). A stretch where plain surfaces fill most of the "
              "view is one where a forward motion leaves monocular SLAM nothing to track; the filter can veto it, but "
              "the planner offers the same route again. The last two columns: the same path driven backwards (the camera "
              "looking back along it), and the better of the two directions at each sample (with the number of "
              "direction changes of a rule that switches when the other view is plainer by 0.2 less).", "",
              "| map | route m | plain >= 50 % of the view: share of the route | longest stretch (m, from x, y, heading) | "
              "plain >= 80 %: share | longest (m) | backward: plain >= 50 % | better direction: plain >= 50 % (switches) |",
              "|---|---|---|---|---|---|---|---|"]
    for r in d["routes"]:
        h, e = r["plain_at_least_half"], r["plain_at_least_80pct"]
        at = h["longest_starts_at"]
        b, bd = r.get("backward"), r.get("better_direction")
        tail = (f" {100 * b['plain_at_least_half']['fraction_of_path']:.0f} % | "
                f"{100 * bd['plain_at_least_half']['fraction_of_path']:.0f} % ({bd['switches']}) |" if b and bd else " - | - |")
        lines.append((f"| {r['map']} | {r['path_length_m']:.1f} | {100 * h['fraction_of_path']:.0f} % | {h['longest_m']:.2f} "
                      f"({at[0]:.1f}, {at[1]:.1f}, {at[2]:.0f} deg) | {100 * e['fraction_of_path']:.0f} % | "
                      f"{e['longest_m']:.2f} |" if at else
                      f"| {r['map']} | {r['path_length_m']:.1f} | 0 % | - | 0 % | - |") + tail)
    lines.append("")


def metric_window_section(lines: list[str]) -> None:
    """docs/results/metric_window_study_*.json (scripts/metric_window_study.py): the metric frame's path window,
    paired navigation runs on the training map."""
    studies = sorted((REPO / "docs" / "results").glob("metric_window_study_*.json"))
    if not studies:
        return
    lines += ["### The metric frame's path window, on the training map (paired runs)", "",
              "Produced by `scripts/metric_window_study.py`: the same (task, seed) runs once per window "
              "(`MetricFrameTracker(window_path_m=)`, `eval --metric-window`; `none` = the last 600 frames whatever "
              "the path), q scorer, own SLAM, Bernstein planner, everything else equal. Chosen on the training map, "
              "not on the evaluation maps.", "",
              "| study file | commit | window | runs | successes | outcomes | SLAM alive s (mean) | decisions blind | vetoes |",
              "|---|---|---|---|---|---|---|---|---|"]
    for path in studies:
        d = load(path) or {}
        commit = (d.get("machine") or {}).get("git_commit", "?")
        for w, sm in sorted((d.get("summary") or {}).items()):
            outs = ", ".join(f"{k} {v}" for k, v in sorted(sm["outcomes"].items()))
            lines.append(f"| {path.name} | {commit} | {w} | {sm['runs']} | {sm['successes']} | {outs} | "
                         f"{sm['mean_alive_s']} | {sm['unscored']}/{sm['decisions']} | {sm['vetoes']} |")
    lines.append("")


def per_step_risk_section(lines: list[str]) -> None:
    """docs/results/per_step_risk.json (scripts/per_step_risk.py): the risk a filter leaves per step and per metre."""
    d = load(REPO / "docs" / "results" / "per_step_risk.json")
    if not d:
        return
    maps = list(d["route_length_m"])
    lines += ["### The risk a filter leaves: per accepted step, and per metre driven", "",
              f"Produced by `scripts/per_step_risk.py` ({machine_line(d.get('machine'))}) from files already in the "
              "repository. Random walks: the steps each shipped scorer accepts at its threshold, and how many of "
              "them still broke SLAM (Wilson 95 % interval); the last columns are a MODEL, not a measurement: the "
              "survival of a Table 1 route if every metre were such an accepted step, independently, "
              f"{d['model']}.", "",
              "| data | scorer | accepted steps | failed | rate [95 %] | " + " | ".join(
                  f"model: {m} route ({d['route_length_m'][m]:.1f} m) survives" for m in maps) + " |",
              "|---|---|---|---|---|" + "---|" * len(maps)]
    for r in d["random_walks"]:
        ci = r.get("wilson95") or [None, None]
        lines.append(f"| {r['data']} | {r['scorer']} | {r['accepted_steps']} | {r['accepted_failures']} | "
                     f"{100 * r['failure_rate_accepted']:.1f} % [{100 * ci[0]:.1f}, {100 * ci[1]:.1f}] | "
                     + " | ".join(f"{100 * r['implied_route_survival'][m]:.0f} %" for m in maps) + " |")
    for nav in d.get("navigation", []):
        lines += ["", f"Navigation, `{nav['folder']}`: each run stops at its first SLAM failure, so the distance "
                  "driven per failure is the mean distance to failure (path includes recoveries and initialisation).",
                  "", "| row | runs | successes | path per run m | SLAM failures | failures per metre | "
                  "cycles per run | recoveries per run | failing motion |", "|---|---|---|---|---|---|---|---|---|"]
        for r in nav["rows"]:
            fm = ", ".join(f"{k} {v}" for k, v in r["failing_motion"].items()) or "-"
            lines.append(f"| {r['row']} | {r['runs']} | {r['successes']} | {r['path_m_per_run']} | "
                         f"{r['slam_failures']} | {r['failures_per_metre']} | {r['cycles_per_run']} | "
                         f"{r['recoveries_per_run']} | {fm} |")
    lines.append("")


def trajectories_section(lines: list[str]) -> None:
    """docs/results/trajectories_*.png (scripts/draw_trajectories.py): one naive and one filtered run, true paths."""
    pics = sorted((REPO / "docs" / "results").glob("trajectories_*.png"))
    if not pics:
        return
    lines += ["### Trajectories over the map: one naive and one filtered run", ""]
    for png in pics:
        d = load(png.with_suffix(".json")) or {}
        runs = "; ".join(f"{r['scorer']}: {r['record']['outcome']} after {r['record']['path_length_m']:.1f} m "
                         f"({r['record']['message']})" for r in d.get("runs", []))
        lines += [f"Produced by `scripts/draw_trajectories.py` ({machine_line(d.get('machine'))}): "
                  f"{d.get('args', {}).get('map')} task {d.get('args', {}).get('task')}, seed {d.get('args', {}).get('seed')}, "
                  f"true paths, a cross where SLAM first failed. {runs}.", "",
                  f"![trajectories]({png.relative_to(REPO / 'docs').as_posix()})", ""]


def metric_residual_section(lines: list[str]) -> None:
    """docs/results/metric_residual_check*.json (scripts/metric_residual_check.py): whose fault the residual is."""
    files = sorted((REPO / "docs" / "results").glob("metric_residual_check*.json"))
    if not files:
        return
    lines += ["### The metric frame's residual: SLAM's or the odometry's?", "",
              "Produced by `scripts/metric_residual_check.py`: at every refit of the metric frame during eval runs, "
              "the same fit is repeated against the TRUE base poses of the same frames. Residual vs odometry is what "
              "the trust test sees (bound 0.1 m); residual vs truth is SLAM's own inconsistency. Healthy: vs truth "
              "<= 0.05 m; inconsistent: > 0.1 m.", "",
              "| file | commit | map | runs | fits | residual vs odometry p50 / p95 / p99 m | vs truth p50 / p95 / p99 m | "
              "largest difference m | healthy fits rejected at 0.1 m | inconsistent fits accepted at 0.1 / 0.15 m |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for path in files:
        d = load(path) or {}
        sm = d.get("summary") or {}
        if not sm.get("fits"):
            continue
        smp = [x for r in d["runs"] for x in r["samples"]]
        diff = max(abs(x["residual_odom_m"] - x["residual_truth_m"]) for x in smp)
        po, pt = sm["residual_odom_pct"], sm["residual_truth_pct"]
        bb = {b["bound_m"]: b for b in sm["by_bound"]}
        f = lambda v: "-" if v is None else f"{100 * v:.0f} %"  # noqa: E731
        lines.append(f"| {path.name} | {(d.get('machine') or {}).get('git_commit')} | {d['args']['map']} | "
                     f"{len(d['runs'])} | {sm['fits']} | {po['50']:.3f} / {po['95']:.3f} / {po['99']:.3f} | "
                     f"{pt['50']:.3f} / {pt['95']:.3f} / {pt['99']:.3f} | {diff:.3f} | {f(bb[0.1]['healthy_rejected'])} | "
                     f"{f(bb[0.1]['inconsistent_accepted'])} / {f(bb[0.15]['inconsistent_accepted'])} |")
    lines.append("")


def localisation_section(lines: list[str]) -> None:
    """docs/results/localisation_study*.json (scripts/localisation_study.py): the belief's error per fit strategy."""
    files = sorted((REPO / "docs" / "results").glob("localisation_study*.json"))
    if not files:
        return
    lines += ["### Where the robot believes it is: the metric frame's fit strategies replayed", "",
              "Produced by `scripts/localisation_study.py`: eval runs recorded frame by frame (SLAM, odometry and true "
              "poses of SLAM's first map), then each fit strategy of the metric frame replayed on the same frames "
              "(refit every 15 frames from what was known then): the believed camera position's error against the "
              "truth over the frames the fit was trusted (median / at the run's end, m) and the share trusted. "
              "frames600 is the session default, path3 the `--metric-window 3` the runs used; all / all_weighted fit "
              "every frame of the map (weighted: by the inverse of a generic odometry variance growing with the path); "
              "increments (files that have it) integrates SLAM's own displacements, rotation anchored by the first "
              "trusted fit, scale from the recent 3 m window: SLAM as visual odometry, the odometry giving the scale "
              "only; compass / compass_avg (files that have them) keep the odometry's distance and take SLAM's heading, "
              "anchored by the first trusted fit's rotation / by a yaw offset averaged over every frame (weighted by the "
              "odometry heading's expected variance); tracker_fit / tracker_compass (files that have them) are the "
              "deployed MetricFrameTracker itself fed the recorded pairs, in its fit and compass modes.", ""]
    for path in files:
        d = load(path) or {}
        names = tuple(n for n in ("frames600", "path3", "all", "all_weighted", "increments", "compass", "compass_avg",
                                  "tracker_fit", "tracker_compass")
                      if any(n in r for r in d.get("runs", [])))
        sp = d.get("spec") or {}
        what = (f"a replay of the frames saved in `{Path(d['frames']).name}`: the runs are in that folder's README"
                if d.get("frames") else
                f"{sp.get('map')} {sp.get('task')}, {sp.get('slam', 'own')} SLAM, {sp.get('planner')} / "
                f"{sp.get('scorer')}, start facing {sp.get('start_facing')}, metric window {sp.get('metric_window')} m")
        lines += [f"`{path.name}` ({machine_line(d.get('machine'))}; {what}):", "",
                  "| seed | outcome (success) | path m | odometry error median / end | "
                  + " | ".join(f"{n}: trusted, median / end" for n in names) + " |",
                  "|---|---|---|---|" + "---|" * len(names)]
        for r in d.get("runs", []):
            if "odometry_error_m" not in r:
                lines.append(f"| {r['seed']} | {r['outcome']} ({r['success']}) | - | too few frames |" + " - |" * len(names))
                continue
            o = r["odometry_error_m"]
            cells = []
            for n in names:
                e = r[n]["error_m"]
                cells.append(f"{100 * r[n]['trusted_share']:.0f} %, {e['median']:.2f} / {e['last']:.2f}" if e.get("n") else "never trusted")
            lines.append(f"| {r['seed']} | {r.get('outcome', '-')} ({r.get('success', '-')}) | {r['path_m']:.1f} | "
                         f"{o['median']:.2f} / "
                         f"{o['last']:.2f} | " + " | ".join(cells) + " |")
        lines.append("")


def navigation_section(lines: list[str]) -> None:
    """The navigation evaluations in docs/results/eval/*/ and docs/results/nav_probe/ (written by `splam-filter
    eval`), and the failure-rule study of docs/results/failure_rule_shadow/."""
    from splam_filter.experiments.report import render_report
    from splam_filter.experiments.store import read_runs

    folders = sorted(p.parent for p in (REPO / "docs" / "results" / "eval").glob("*/config.json"))
    probe = REPO / "docs" / "results" / "nav_probe"
    shadow = sorted((REPO / "docs" / "results" / "failure_rule_shadow").glob("*/summary.json"))
    if not folders and not (probe / "config.json").exists() and not shadow:
        return
    lines += ["## Navigation: the paper's Table 1 and Table 2 (issue 9)", "",
              "Each folder below was written by `splam-filter eval` (one JSON line per finished run, resumable) and is "
              "rendered here by `splam_filter.experiments.report.render_report`. A partial table shows its counts "
              "(`k/n of N`: k successes in the n runs finished so far, N planned); nothing is extrapolated.", ""]
    route_view_section(lines)
    table1_combined_section(lines)
    table1_combined_section(lines, "table1_640_*", "Table 1 at 640x480 with own SLAM (every scorer), the scorer "
                            "folders together", "scorer folders of one setting")
    paired_changes_section(lines)
    belief_at_goal_section(lines)
    per_step_risk_section(lines)
    trajectories_section(lines)
    metric_residual_section(lines)
    metric_window_section(lines)
    localisation_section(lines)
    for d in folders:
        cfg = load(d / "config.json") or {}
        runs = read_runs(d)
        exp = cfg.get("experiment", {})
        loads = [r.get("load_avg", [None])[0] for r in runs if r.get("load_avg")]
        commits = sorted({str(r.get("git_commit")) for r in runs})
        lines += [f"### `{d.relative_to(REPO)}` ({exp.get('name', '?')}: {len(runs)} of {cfg.get('n_runs', '?')} runs)",
                  "", f"{machine_line(cfg.get('machine'))}; runs at commit(s) {', '.join(commits) or '–'}"
                  + (f", load {min(loads):.1f}-{max(loads):.1f}" if loads else "") + ".", ""]
        if exp.get("name") == "table1" and runs:
            lines += ["Successes beside the paper's Table 1 (PTAM there; RL = the q scorer):", ""]
            _table1_beside_paper(runs, cfg.get("planned", {}), lines)
        if (d / "navigation.png").exists():  # written by `splam-filter report` (write_report)
            lines += [f"![successes and path driven per row]({(d / 'navigation.png').relative_to(REPO / 'docs').as_posix()})", ""]
        body = render_report(d).split("\n")
        lines += [("#" + x if x.startswith("# ") else x) for x in body[1:]]
        lines.append("")
    if (probe / "config.json").exists():
        cfg = load(probe / "config.json") or {}
        lines += ["### Navigation probe in `training` (docs/results/nav_probe)", "",
                  "Naive runs (no filter) on four `training` tasks with both backends, 60 s: what fails before any "
                  "filter is involved. " + machine_line(cfg.get("machine")) + ".", ""]
        body = render_report(probe).split("\n")
        lines += [x for x in body[1:] if not x.startswith("# ")]
        lines.append("")
    for sfile in shadow:
        d = sfile.parent
        rep = (d / "report.md").read_text().split("\n") if (d / "report.md").exists() else []
        lines += [f"### Failure rules on the same runs: {d.name} (docs/results/failure_rule_shadow/{d.name})", "",
                  "Produced by `scripts/failure_rule_shadow.py`: naive Table 1 runs judged by a rule that stops "
                  "only on lost tracking, while every candidate rule judges the same frames and steps; the first "
                  "failure each would have called. Used to decide `FailureConfig.scale_window_m` (kept off: no "
                  "first failure moved by more than 0.4 s).", ""]
        lines += [x for x in rep[1:] if not x.startswith("# ")]
        lines.append("")


def scale_section(lines: list[str]) -> None:
    """benchmarks/results/eval_scaling.json and table_wall_time.json: evaluation at scale (issue 9)."""
    sc = load(REPO / "benchmarks" / "results" / "eval_scaling.json")
    tw = load(REPO / "benchmarks" / "results" / "table_wall_time.json")
    if not sc and not tw:
        return
    lines += ["## Evaluation at scale: runs per hour and the tables' wall times (issue 9)", ""]
    if sc:
        rph, cores = sc.get("runs_per_hour") or {}, sc.get("cores_used") or {}
        lines.append(f"`benchmarks/bench_eval_scaling.py` ({machine_line(sc.get('machine'))}; {sc.get('runs')} short runs "
                     "per configuration, the same specs, records identical across backends: "
                     f"{sc.get('records_identical')}): " + ", ".join(
                         f"{k} {v:.0f} runs/h" + (f" ({cores[k]:.2f} cores busy)" if cores.get(k) is not None else "")
                         for k, v in rph.items() if v is not None)
                     + f"; 2 vs 1 workers x{sc['ratio_2_vs_1_workers']:.2f} against the target x{sc['target_ratio']}."
                     + (f" One worker already keeps {cores['1 worker']:.2f} cores busy (a run renders on its own thread "
                        f"and Mesa's llvmpipe rasterises on several), which bounds the ratio on 2 cores at "
                        f"x{sc['ratio_bound_on_2_cores']:.2f}: the pool is not what limits it."
                        if cores.get("1 worker") and sc.get("ratio_bound_on_2_cores") else ""))
        lines.append("")
    if tw:
        lines.append(f"`benchmarks/bench_table_wall_time.py` ({machine_line(tw.get('machine'))}), from the runs recorded in "
                     f"`docs/results/eval` on a quiet machine (load at most {tw.get('quiet_load')}):")
        lines.append("")
        for k, st in sorted((tw.get("kinds") or {}).items()):
            if st.get("quiet_runs"):
                lines.append(f"* {k}: {st['quiet_runs']} quiet runs of {st['runs']}, {st['mean_wall_s']:.0f} s wall and "
                             f"{st['mean_sim_s']:.0f} s simulated per run (x{st['sim_per_wall']:.2f} real time)")
        for t, e in (tw.get("estimates") or {}).items():
            h1, h2 = e.get("ESTIMATE_hours_1_worker"), e.get("ESTIMATE_hours_2_workers")
            parts = "; ".join(f"{k} {v['runs']} runs {v['ESTIMATE_hours_1_worker']:.1f} h" for k, v in e.get("parts", {}).items())
            lines.append(f"* {t} ({e['planned_runs']} runs): ESTIMATE "
                         + (f"{h1:.1f} h with 1 worker" if h1 is not None else "incomplete")
                         + (f", {h2:.1f} h with 2" if h2 is not None else "")
                         + (f" (no quiet runs of {', '.join(e['no_quiet_runs_of'])} yet; {parts})" if e.get("no_quiet_runs_of") else ""))
        lines.append("")


def main() -> int:
    lines = ["# Results", "",
             "Every figure below is read from JSON written by a script in this repository (`scripts/write_results_md.py` "
             "renders this page; do not edit it by hand). Machine and date are given per section.", ""]
    slam_section(lines)
    rotation_drift_section(lines)
    failure_rule_section(lines)
    learning_section(lines)
    learning_section(lines, "learning_report_default", "own_default", "640x480",
                     "Labelled random walks at 640x480 (the `default` camera; its own shipped table)")
    orbslam3_transfer_section(lines)
    heldout_map_section(lines)
    n3d_section(lines)
    start_sampling_section(lines)
    online_training_section(lines)
    baselines_section(lines)
    steps_section(lines)
    navigation_section(lines)
    scale_section(lines)
    fuzz_section(lines)
    speed_section(lines)
    planning_section(lines)
    OUT.write_text("\n".join(lines) + "\n")
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
