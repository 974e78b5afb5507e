"""Scorer latency: each StepScorer on the 58 recovery candidates of one vetoed decision with 2000 map points,
and the filter's whole vetoed decision with each scorer.

    python benchmarks/bench_scorers.py [--repeats 500] [--quick]

"score" is one ``scorer.score(batch, perception)`` call on the filter's :class:`StepBatch` of the 58
candidates (features and N3D already computed, as in the filter); "decision" is the filter's own time
(``FilterDecision.elapsed_s``) for a vetoed step with that scorer.  Target: score < 2 ms median.  The SVM
is a synthetic model with 300 support vectors (a fit on a few hundred transitions keeps 100-300); the Q
table has visit counts (fallback resolved at construction).  Wall and process-CPU times; on a shared
2-core machine the wall time includes waiting for the CPU.  Writes benchmarks/results/scorers.json
(commit, date, machine).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import os
import platform
import subprocess
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from splam_filter.core.features import predict_n3d, prepared_points, world_from_cameras  # noqa: E402
from splam_filter.core.steps import feature_table  # noqa: E402
from splam_filter.core.filter import FilterConfig, SlamSafetyFilter, Verdict  # noqa: E402
from splam_filter.core.qtable import SHAPE, QTable  # noqa: E402
from splam_filter.core.recovery import RecoveryConfig, recovery_set  # noqa: E402
from splam_filter.core.scorers import N3DScorer, NaiveScorer, NbvScorer, QTableScorer, SvmModel, SvmScorer  # noqa: E402
from splam_filter.core.types import Goal, PlanningRequest, Pose2D  # noqa: E402
from splam_filter.testing.fakes import FakeStraightLineGenerator, fake_wall_perception  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "scorers.json"


def stats_us(xs) -> dict:
    a = np.asarray(xs) * 1e6
    return {"median_us": float(np.median(a)), "p95_us": float(np.percentile(a, 95)), "min_us": float(a.min()), "n": int(a.size)}


def scorers() -> dict:
    rng = np.random.default_rng(0)
    vis = rng.integers(0, 3, SHAPE)
    table = QTable(QTable.from_reward_prior().array - rng.uniform(0, 3, SHAPE), visits=vis, provenance="benchmark")
    mean, scale = np.array([0.0, 15.0, 300.0]), np.array([1.0, 9.0, 170.0])
    svm = SvmModel(rng.normal(size=(300, 3)), rng.normal(size=300), 0.1, 0.5, mean, scale)
    return {"q_prior": (QTableScorer(QTable.from_reward_prior()), -10.0), "q_visits": (QTableScorer(table), -12.0),
            "n3d": (N3DScorer(), 100.0), "svm": (SvmScorer(svm), 0.0), "nbv": (NbvScorer(), 5.0),
            "naive": (NaiveScorer(), 0.0)}


def run(repeats: int) -> dict:
    per = fake_wall_perception(n_points=2000)
    rc = RecoveryConfig(max_deviation_rad=math.radians(28))
    cands = recovery_set(Pose2D(0.0, 0.0, 0.0), rc).candidates
    trajs = [c.trajectory for c in cands]
    ft = feature_table(trajs, per.points_world, per.camera, world_from_camera_now=per.world_from_camera,
                       prepared=prepared_points(per))
    batch = ft
    out = {"n_candidates": len(trajs), "n_points": int(per.points_world.shape[0]), "scorers": {}}
    # a load reference: the same N3D prediction bench_filter.py times (58 x 2000), measured in this run
    W = world_from_cameras(ft.end_poses, per.camera)
    ref = []
    for _ in range(repeats):
        w = time.perf_counter()
        predict_n3d(per.points_world, W, per.camera)
        ref.append(time.perf_counter() - w)
    out["reference_predict_n3d_58x2000"] = stats_us(ref)
    req = PlanningRequest(Pose2D(0.0, 0.0, 0.0), Goal(3.0, 2.0), perception=per)  # turns 34 deg in place
    for name, (sc, th) in scorers().items():
        for _ in range(10):
            sc.score(batch, per)
        wall, cpu = [], []
        for _ in range(repeats):
            w, c = time.perf_counter(), time.process_time()
            sc.score(batch, per)
            cpu.append(time.process_time() - c)
            wall.append(time.perf_counter() - w)
        # the 34 deg step exceeds the 30 deg step limit: vetoed whatever the scorer, so every scorer's decision
        # includes scoring the 58 candidates
        f = SlamSafetyFilter(FakeStraightLineGenerator(), sc, FilterConfig(recovery=rc, threshold=th,
                                                                         max_step_heading_change_rad=math.radians(30)))
        dec = []
        verdict = None
        for _ in range(max(20, repeats // 5)):
            try:
                d = f.plan(req).interventions[-1]
            except Exception as e:  # noqa: BLE001 - a scorer that vetoes every candidate: NoSafeActionError
                d = e.decision  # type: ignore[attr-defined]
            dec.append(d.elapsed_s)
            verdict = d.verdict
        assert verdict is not Verdict.SAFE, (name, verdict)
        out["scorers"][name] = {"score_wall": stats_us(wall), "score_cpu": stats_us(cpu),
                                "decision_wall": stats_us(dec), "verdict": verdict.value if verdict else None,
                                "threshold": th, "repr": repr(sc)}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=500)
    ap.add_argument("--quick", action="store_true", help="tiny budget (smoke test), no result file")
    args = ap.parse_args()
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                                check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = None
    res = {"commit": commit, "date_utc": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
           "machine": {"python": platform.python_version(), "numpy": np.__version__, "platform": platform.platform(),
                       "processor": platform.processor(), "cpus": os.cpu_count(),
                       "load_avg_before": os.getloadavg() if hasattr(os, "getloadavg") else None}}
    res.update(run(20 if args.quick else args.repeats))
    res["machine"]["load_avg_after"] = os.getloadavg() if hasattr(os, "getloadavg") else None
    # on a shared machine, scale by the reference measured here against the one in filter.json (if any)
    ref_file = ROOT / "benchmarks" / "results" / "filter.json"
    if ref_file.exists():
        try:
            base = json.loads(ref_file.read_text())["components"]["predict_n3d_58x2000"]["median_us"]
            factor = res["reference_predict_n3d_58x2000"]["median_us"] / base
            res["load_factor_vs_filter_json"] = factor
            res["load_normalised_score_median_us"] = {k: v["score_wall"]["median_us"] / factor
                                                      for k, v in res["scorers"].items()}
        except (KeyError, ValueError, ZeroDivisionError):
            pass
    print(f"{res['n_candidates']} candidates, {res['n_points']} points (commit {commit}, load {res['machine']['load_avg_before']})")
    print(f"{'scorer':10s} {'score median':>13s} {'p95':>9s} {'cpu median':>11s} {'decision median':>16s}")
    for k, v in res["scorers"].items():
        print(f"{k:10s} {v['score_wall']['median_us']:11.0f}us {v['score_wall']['p95_us']:7.0f}us "
              f"{v['score_cpu']['median_us']:9.0f}us {v['decision_wall']['median_us']:14.0f}us  ({v['verdict']})")
    if "load_factor_vs_filter_json" in res:
        f = res["load_factor_vs_filter_json"]
        print(f"reference predict_n3d 58x2000: {res['reference_predict_n3d_58x2000']['median_us']:.0f}us here, "
              f"{f:.1f}x filter.json's; load-normalised score medians: "
              + ", ".join(f"{k} {v:.0f}us" for k, v in res["load_normalised_score_median_us"].items()))
    if not args.quick:
        RESULTS.parent.mkdir(parents=True, exist_ok=True)
        RESULTS.write_text(json.dumps(res, indent=2))
        print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
