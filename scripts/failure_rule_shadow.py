"""Which step rule should judge navigation?  Each run is judged by a lenient rule that stops it only when
tracking is lost, while shadow monitors judge the very same frames and steps with the candidate rules; a
run's record then says when each rule would have ended it, and why.

    python scripts/failure_rule_shadow.py [--slam orbslam3] [--maps map1,map2,map3] [--scorers naive]
        [--seeds 0,1] [--max-time 120] [--out docs/results/failure_rule_shadow]

Rules compared (all the step rule, 0.25 m / 20 deg per step): ``window_300f`` (today's default: the scale
of the step fitted on the 300 tracked frames before it), ``window_1m`` / ``window_2m`` (fitted only on the
most recent frames covering 1 m / 2 m of true path, ``FailureConfig.scale_window_m``), and ``absolute``
(the Sim(3) of the whole trajectory, 0.3 m / 10 deg).  With the lenient judge the robot keeps navigating on
the SLAM pose after a rule would have stopped it, so everything after a rule's first failure says nothing
about that rule; only first failures are compared.  The planning stack is the evaluation's
(``splam_filter.experiments.run.run_one``, Table 1: Bernstein through the grid path, ruckig).

Resumable: one JSON line per finished run in ``OUT/runs.jsonl`` (keyed by the run), a summary in
``OUT/summary.json`` and ``OUT/report.md``; the header (``OUT/config.json``) records the machine, commit and
rules, and a different config is refused.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import asdict
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")

from splam_filter.demo import machine_info  # noqa: E402
from splam_filter.experiments.run import run_one  # noqa: E402
from splam_filter.experiments.spec import RunSpec  # noqa: E402
from splam_filter.slam.failure import FailureConfig, FailureRule  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
#: stops a run only on lost tracking / a new map (the step errors never exceed these)
LENIENT = FailureConfig(max_step_translation_error_m=1e6, max_step_rotation_error_deg=1e6)
RULES = {
    "window_300f": FailureConfig(),
    "window_1m": FailureConfig(scale_window_m=1.0),
    "window_2m": FailureConfig(scale_window_m=2.0),
    "absolute": FailureConfig(rule=FailureRule.ABSOLUTE),
}


def _config(args) -> dict:
    return {"slam": args.slam, "maps": args.maps, "scorers": args.scorers, "max_time_s": args.max_time,
            "camera": args.camera, "lenient": asdict(LENIENT) | {"rule": LENIENT.rule.value},
            "rules": {k: asdict(v) | {"rule": v.rule.value} for k, v in RULES.items()}}


def summarise(records: list[dict]) -> dict:
    """Per rule: runs it would have ended, by reason, and the median time of its first failure; and per pair
    of a rule and the default, the runs where the default fired and this rule did not fire by then."""
    out: dict = {"runs": len(records), "rules": {}}
    for name in RULES:
        firsts = [r["shadow_failures"][name] for r in records]
        times = sorted(f["failure_time_s"] for f in firsts if f["failure_time_s"] is not None)
        reasons: dict[str, int] = {}
        for f in firsts:
            if f["failure_reason"] is not None:
                reasons[f["failure_reason"]] = reasons.get(f["failure_reason"], 0) + 1
        later = sum(1 for r, f in zip(records, firsts) if (d := r["shadow_failures"]["window_300f"]["failure_time_s"])
                    is not None and (f["failure_time_s"] is None or f["failure_time_s"] > d + 1e-9))
        out["rules"][name] = {"failed_runs": len(times), "by_reason": reasons,
                              "median_first_failure_s": times[len(times) // 2] if times else None,
                              "steps_flagged": sum(f["steps_flagged"] for f in firsts),
                              "steps": sum(f["steps"] for f in firsts),
                              "quiet_when_window_300f_fired": later}
    return out


def report_md(config: dict, summary: dict, records: list[dict]) -> str:
    m = config["machine"]
    lines = [f"# Failure rules judged side by side ({config['slam']}, lenient run judge)", "",
             f"{summary['runs']} runs, scorers {config['scorers']}, maps {config['maps']}, limit "
             f"{config['max_time_s']:.0f} s; started {m['date_utc']} on {m['cpus']} CPUs, commit {m['git_commit']}. "
             "Produced by `scripts/failure_rule_shadow.py`.", "",
             "| rule | runs it ends | by reason | median first failure (s) | steps flagged / steps | "
             "quiet where window_300f fired |", "|---|---|---|---|---|---|"]
    for name, s in summary["rules"].items():
        med = "-" if s["median_first_failure_s"] is None else f"{s['median_first_failure_s']:.1f}"
        lines.append(f"| {name} | {s['failed_runs']}/{summary['runs']} | {s['by_reason'] or '-'} | {med} | "
                     f"{s['steps_flagged']}/{s['steps']} | {s['quiet_when_window_300f_fired']} |")
    lines += ["", "Per run (first failure: time s, reason, step translation error m):", "",
              "| run | outcome | path m | ATE m | scale drift | " + " | ".join(RULES) + " |",
              "|---|---|---|---|---|" + "---|" * len(RULES)]
    for r in records:
        cells = []
        for name in RULES:
            f = r["shadow_failures"][name]
            if f["failure_time_s"] is None:
                cells.append("-")
            else:
                e = "" if f["step_translation_error_m"] is None else f", {f['step_translation_error_m']:.2f}"
                cells.append(f"{f['failure_time_s']:.1f} {f['failure_reason']}{e}")
        ate = "-" if r["ate_rmse_m"] is None else f"{r['ate_rmse_m']:.2f}"
        drift = "-" if r["scale_drift"] is None else f"{r['scale_drift']:.2f}"
        lines.append(f"| {r['map']} {r['scorer']} s{r['seed']} | {r['outcome']} | {r['path_length_m']:.1f} | {ate} | "
                     f"{drift} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--slam", default="orbslam3", choices=["own", "orbslam3"])
    ap.add_argument("--maps", default="map1,map2,map3")
    ap.add_argument("--scorers", default="naive")
    ap.add_argument("--seeds", default="0,1")
    ap.add_argument("--max-time", type=float, default=120.0)
    ap.add_argument("--camera", default="fast", choices=["fast", "default"])
    ap.add_argument("--out", default=str(REPO / "docs" / "results" / "failure_rule_shadow"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    config = _config(args)
    head = out / "config.json"
    if head.exists():
        old = json.loads(head.read_text())
        if {k: v for k, v in old.items() if k != "machine"} != config:
            print(f"{head} was written for another configuration; use another --out", file=sys.stderr)
            return 2
        config = old
    else:
        config["machine"] = machine_info()
        head.write_text(json.dumps(config, indent=2, sort_keys=True) + "\n")
    runs = out / "runs.jsonl"
    records = [json.loads(line) for line in runs.read_text().splitlines() if line.strip()] if runs.exists() else []
    done = {r["key"] for r in records}
    seeds = [int(s) for s in args.seeds.split(",")]
    for seed in seeds:  # seed by seed: a partial study has every map at nearly the same count
        for map_name in args.maps.split(","):
            for scorer in args.scorers.split(","):
                spec = RunSpec(map=map_name, scorer=scorer, slam=args.slam, seed=seed, camera=args.camera,
                               max_time_s=args.max_time)
                if spec.key() in done:
                    continue
                t0 = time.perf_counter()
                rec = run_one(spec, failure=LENIENT, shadows=RULES).to_dict()
                records.append(rec)
                with runs.open("a") as f:
                    f.write(json.dumps(rec) + "\n")
                firsts = {k: (v["failure_time_s"], v["failure_reason"]) for k, v in rec["shadow_failures"].items()}
                print(f"{spec.key()}: {rec['outcome']} {rec['path_length_m']:.1f} m in "
                      f"{time.perf_counter() - t0:.0f} s; {firsts}", flush=True)
    summary = summarise(records)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    (out / "report.md").write_text(report_md(config, summary, records))
    print((out / "report.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
