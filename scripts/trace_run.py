"""Trace one navigation run: every filter decision with the robot's true pose, the step, its score and the recovery.

    python scripts/trace_run.py --map map3 --scorer q --seed 0 [--task default] [--slam own] [--planner bernstein]
        [--variant plain] [--max-time 300] [--near-unsafe aligned_margin|best_score] [--max-vetoes-at-pose N] [--start-facing away_from_route]
        [--metric-window M] [--obstacle-layer] [--scan-matching] [--camera default] [--jsonl OUT.jsonl]

The run is exactly ``splam-filter eval``'s (:func:`splam_filter.experiments.run.run_one` on a
:class:`~splam_filter.experiments.spec.RunSpec`); this script only listens to its event hub
(``run_one(listeners=...)``) and prints, per planning cycle whose plan a filter scored:

* the true pose when the plan was made, the verdict, the planned step (direction, heading change, predicted N3D,
  score) and, after a veto, the chosen recovery arc, how many candidates were safe, the choice rule, the unsafe
  candidates (direction, deviation in deg) and the best-aligned safe candidate (and whether it bordered an unsafe
  one);
* where the plan started (the robot's belief) and how far that was from the true pose;
* SLAM / navigator messages, and the run's record at the end.

It is how the Table 1 limit cycle of the paper's best-score recovery choice was found
(``splam_filter.core.filter.NearUnsafeChoice``).  ``--near-unsafe`` runs the same spec with the other choice rule.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from splam_filter.core.events import Kinds  # noqa: E402


class Tracer:
    """An event listener: keeps the last true pose, prints (and keeps) one row per filter decision."""

    def __init__(self, out=sys.stdout) -> None:
        self.pose = None
        self.rows: list[dict] = []
        self.out = out
        self._await_plan = False

    def __call__(self, e) -> None:
        if e.kind == Kinds.SIM_FRAME:
            self.pose = e.payload.get("gt_pose")
        elif e.kind == Kinds.FILTER_DECISION:
            self._decision(e)
        elif e.kind == Kinds.PLAN and self.pose is not None and self._await_plan:  # starts at the belief
            self._await_plan = False  # once per decision (a vetoing filter publishes its spliced plan too)
            b, p = e.payload["trajectory"].poses[0], self.pose
            off = math.hypot(b[0] - p.x, b[1] - p.y)
            if self.rows:
                self.rows[-1]["belief"] = [float(b[0]), float(b[1]), math.degrees(float(b[2]))]
            print(f"      belief ({b[0]:5.2f},{b[1]:5.2f},{math.degrees(b[2]):4.0f}): {off:.2f} m from the true pose",
                  file=self.out, flush=True)
        elif e.kind == Kinds.TEXT:
            print(f"t={e.time_s:7.2f} {e.payload.get('text')}", file=self.out, flush=True)

    def _decision(self, e) -> None:
        d = e.payload["decision"]
        s = d.summary()
        p = self.pose
        row = {"true_pose": None if p is None else [p.x, p.y, math.degrees(p.yaw)], **s}
        C = d.candidates
        if d.vetoed and len(C):
            safe = np.flatnonzero(C.safe)
            al = int(safe[np.argmin(C.alignment_cost[safe])]) if safe.size else None
            row["unsafe"] = [[int(C.direction[i]), round(math.degrees(C.deviation_rad[i]))]
                             for i in range(len(C)) if not C.safe[i]]
            row["aligned"] = None if al is None else {
                "direction": int(C.direction[al]), "deviation_deg": round(math.degrees(C.deviation_rad[al])),
                "near_unsafe": bool(C.near_unsafe[al]), "score": float(C.score[al])}
        self.rows.append(row)
        self._await_plan = True
        pose = "(?)" if p is None else f"({p.x:5.2f},{p.y:5.2f},{math.degrees(p.yaw):4.0f})"
        st, ch = s["step"], s["chosen"]
        line = f"true {pose} {s['verdict']:16s}"
        if st is not None:
            line += (f" step {st['direction']:+d} dth {st['heading_change_deg']:5.1f} n3d {st['n3d']:4.0f} "
                     f"score {s['step_score']:.2f}")
        if ch is not None:
            line += (f" -> arc {ch['direction']:+d} {ch['deviation_deg']:+5.1f} deg score {ch['score']:.2f} "
                     f"n3d {ch['features']['n3d']:.0f}; safe {s['n_safe']}/{s['n_candidates']}, "
                     f"rejected {s['n_rejected']}, rule {s['choice_rule']}")
        print(line, file=self.out, flush=True)
        if "unsafe" in row:
            print(f"      unsafe {row['unsafe']}; best aligned {row['aligned']}", file=self.out, flush=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--map", required=True)
    ap.add_argument("--task", default="default")
    ap.add_argument("--scorer", default="q")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--slam", default="own")
    ap.add_argument("--planner", default="bernstein")
    ap.add_argument("--variant", default="plain")
    ap.add_argument("--max-time", type=float, default=300.0)
    ap.add_argument("--near-unsafe", default=None, choices=["aligned_margin", "best_score"],
                    help="the filter's NearUnsafeChoice (default: FilterConfig's)")
    ap.add_argument("--start-facing", default=None, choices=["task", "away_from_route"],
                    help="RunSpec.start_facing (eval --start-facing)")
    ap.add_argument("--metric-window", type=float, default=None, metavar="M",
                    help="RunSpec.metric_window_m (eval --metric-window)")
    ap.add_argument("--obstacle-layer", action="store_true", help="RunSpec.obstacle_layer (eval --obstacle-layer)")
    ap.add_argument("--scan-matching", action="store_true", help="RunSpec.scan_matching (eval --scan-matching)")
    ap.add_argument("--max-vetoes-at-pose", type=int, default=None, metavar="N",
                    help="run the filter with FilterConfig.max_vetoes_at_pose=N (its way out of a limit cycle)")
    ap.add_argument("--camera", default=None, help="RunSpec.camera (eval --camera; default: the spec's)")
    ap.add_argument("--jsonl", default=None, help="also write the decision rows and the record here")
    args = ap.parse_args(argv)

    from dataclasses import asdict

    from splam_filter.experiments import run as run_mod
    from splam_filter.experiments.spec import RunSpec

    spec = RunSpec(map=args.map, task=args.task, planner=args.planner, scorer=args.scorer, slam=args.slam,
                   variant=args.variant, seed=args.seed, max_time_s=args.max_time, start_facing=args.start_facing,
                   metric_window_m=args.metric_window, obstacle_layer=True if args.obstacle_layer else None,
                   scan_matching=True if args.scan_matching else None,
                   **({} if args.camera is None else {"camera": args.camera}))
    if args.near_unsafe is not None or args.max_vetoes_at_pose is not None:  # the same stack, its filter changed
        from dataclasses import replace

        from splam_filter.core.filter import NearUnsafeChoice, SlamSafetyFilter

        change = {}
        if args.near_unsafe is not None:  # the other recovery-choice rule
            change["near_unsafe_choice"] = NearUnsafeChoice(args.near_unsafe)
        if args.max_vetoes_at_pose is not None:
            change["max_vetoes_at_pose"] = args.max_vetoes_at_pose
        base = run_mod.build_generator

        def build(spec, hub=None):
            gen, thr, table = base(spec, hub)
            if isinstance(gen, SlamSafetyFilter):
                gen = SlamSafetyFilter(gen.inner, gen.scorer, replace(gen.config, **change), hub,
                                       validity=gen.validity)
            return gen, thr, table

        run_mod.build_generator = build  # run_one looks it up in its module at call time
    tracer = Tracer()
    rec = run_mod.run_one(spec, listeners=[tracer])
    summary = {k: v for k, v in asdict(rec).items() if k in (
        "outcome", "success", "failure_reason", "failure_time_s", "path_length_m", "sim_time_s", "cycles",
        "recoveries", "vetoes", "final_error_m", "wall_time_s", "generator", "threshold", "table")}
    print(json.dumps(summary))
    if args.jsonl:
        with open(args.jsonl, "w") as f:
            f.write(json.dumps({"kind": "spec", **asdict(spec), "near_unsafe": args.near_unsafe,
                                "max_vetoes_at_pose": args.max_vetoes_at_pose}) + "\n")
            for r in tracer.rows:
                f.write(json.dumps({"kind": "decision", **r}, default=float) + "\n")
            f.write(json.dumps({"kind": "record", **asdict(rec)}, default=str) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
