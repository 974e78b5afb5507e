"""Learning report: what the labelled random-walk transitions say, and how well each scorer predicts failures.

    python scripts/learning_report.py TRANSITIONS.jsonl [MORE.jsonl ...] [--table QTABLE.npz]
        [--out-json docs/results/learning_report.json] [--out-png docs/results/learning_report.png]
        [--gamma 0.5] [--alpha 0.1] [--passes 50] [--terminal terminal|absorbing] [--seed 0]
        [--fractions 0.6,0.2,0.2] [--min-safe-acceptance 0.8] [--n3d-max 600]

Input: the transitions JSONL of :mod:`splam_filter.learning.offline` (one line per executed step; exact
field names there).  Output (printed, and written as JSON + PNG):

* failure rate per |dtheta| bin, per N3D bin and per direction, with counts, and a heat map
  (N3D bin x |dtheta| bin) per direction -- over ALL transitions;
* a split BY EPISODE (never by row) into train / calibration / test parts (``--fractions``, seeded);
* scorers: ``q`` (offline Q-learning on the train part: the logged transitions replayed through the online
  update, :func:`~splam_filter.learning.offline.offline_q_learning`; unvisited cells by the default
  DOMINATED rule), ``q_table`` (``--table``, if given), ``n3d``, ``svm`` (fitted on the train part,
  cross-validated by episode), ``naive``; ``nbv`` needs the perception state (map points, camera pose),
  which the transitions file does not carry, and is listed as not evaluated;
* per scorer: the threshold chosen on the calibration part by the paper's rule
  (:mod:`splam_filter.learning.calibration`: fewest unsafe steps accepted subject to accepting at least
  ``--min-safe-acceptance`` of the safe ones, then fewest safe steps vetoed), and on the test part the ROC
  AUC, the ROC curve and the confusion matrix at that threshold (FP = unsafe judged safe, FN = safe vetoed);
  for the Q table also the mean Q of failing and of safe test steps (the ranking section 3 asks for);
* ``--sweep``: the Q table learned with other gamma / terminal settings on the same train part, evaluated
  the same way -- the evidence to settle them.

Nothing is hard-coded: every number comes from the input file(s).
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import math
import os
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any, Sequence

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from splam_filter.core.steps import StepBatch  # noqa: E402
from splam_filter.core.qtable import DTHETA_BINS, N3D_BINS, N3D_MAX, PaperReward, QTable, dtheta_bin, n3d_bin  # noqa: E402
from splam_filter.core.scorers import N3DScorer, NaiveScorer, QTableScorer  # noqa: E402
from splam_filter.learning.calibration import ThresholdRule, choose_threshold, confusion, roc_auc, roc_curve  # noqa: E402
from splam_filter.learning.offline import (  # noqa: E402
    StepRecord,
    offline_q_learning,
    read_transitions,
    split_episodes,
    step_batch,
)
from splam_filter.learning.train import TerminalMode  # noqa: E402

DEFAULT_JSON = ROOT / "docs" / "results" / "learning_report.json"
DEFAULT_PNG = ROOT / "docs" / "results" / "learning_report.png"


# ------------------------------------------------------------------ failure rates
def _rate(f: int, n: int) -> float | None:
    return None if n == 0 else f / n


#: bands of a step's index in its episode (inclusive; None: open) for the young-map check of failure_rates
EPISODE_STEP_BANDS = ((1, 1), (2, 3), (4, 7), (8, 15), (16, None))


def failure_rates(records: Sequence[StepRecord], n3d_max: float = N3D_MAX) -> dict[str, Any]:
    steps = [r for r in records if not r.collision]
    failed = np.array([r.failed for r in steps], dtype=bool)
    kb = np.array([dtheta_bin(r.heading_change_rad) for r in steps], dtype=int)
    ib = np.array([n3d_bin(r.n3d, n3d_max) for r in steps], dtype=int)
    dr = np.array([r.direction for r in steps], dtype=int)
    w_deg, w_n = 30.0 / DTHETA_BINS, n3d_max / N3D_BINS
    by_dtheta = [{"bin": k, "dtheta_deg": [k * w_deg, (k + 1) * w_deg], "steps": int((kb == k).sum()),
                  "failures": int(failed[kb == k].sum()), "rate": _rate(int(failed[kb == k].sum()), int((kb == k).sum()))}
                 for k in range(DTHETA_BINS)]
    by_n3d = [{"bin": i, "n3d": [i * w_n, (i + 1) * w_n] if i < N3D_BINS - 1 else [i * w_n, None],
               "steps": int((ib == i).sum()), "failures": int(failed[ib == i].sum()),
               "rate": _rate(int(failed[ib == i].sum()), int((ib == i).sum()))} for i in range(N3D_BINS)]
    by_dir = [{"direction": name, "steps": int((dr == d).sum()), "failures": int(failed[dr == d].sum()),
               "rate": _rate(int(failed[dr == d].sum()), int((dr == d).sum()))} for name, d in (("forward", 1), ("backward", -1))]
    # by the step's index in its episode (1 = the first step after SLAM initialised): is a young map riskier?
    si = np.array([r.step for r in steps], dtype=int)
    by_step = []
    for lo, hi in EPISODE_STEP_BANDS:
        m = (si >= lo) & (si <= hi if hi is not None else True)
        by_step.append({"steps_of_episode": [lo, hi], "steps": int(m.sum()), "failures": int(failed[m].sum()),
                        "rate": _rate(int(failed[m].sum()), int(m.sum()))})
    heat = {}
    for name, d in (("forward", 1), ("backward", -1)):
        n = np.zeros((N3D_BINS, DTHETA_BINS), int)
        f = np.zeros((N3D_BINS, DTHETA_BINS), int)
        m = dr == d
        np.add.at(n, (ib[m], kb[m]), 1)
        np.add.at(f, (ib[m], kb[m]), failed[m].astype(int))
        heat[name] = {"steps": n.tolist(), "failures": f.tolist()}
    return {"steps": len(steps), "failures": int(failed.sum()), "rate": _rate(int(failed.sum()), len(steps)),
            "collisions_excluded": len(records) - len(steps), "by_dtheta_bin": by_dtheta, "by_n3d_bin": by_n3d,
            "by_direction": by_dir, "by_episode_step": by_step, "heatmap_n3d_bin_x_dtheta_bin": heat}


# ------------------------------------------------------------------ scorers
def batch_of(records: Sequence[StepRecord]) -> StepBatch:
    return step_batch(records)


def evaluate(name: str, scorer, calib: Sequence[StepRecord], test: Sequence[StepRecord],
             rule: ThresholdRule) -> dict[str, Any]:
    yc = np.array([r.failed for r in calib], dtype=bool)
    yt = np.array([r.failed for r in test], dtype=bool)
    sc = np.asarray(scorer.score(batch_of(calib), None), dtype=float)
    st = np.asarray(scorer.score(batch_of(test), None), dtype=float)
    choice = choose_threshold(sc, yc, rule)
    out = {"repr": repr(scorer), "calibration": {**choice.to_dict(), "auc": _num(roc_auc(sc, yc))},
           "test": {"auc": _num(roc_auc(st, yt)), "confusion": confusion(st, yt, choice.threshold).to_dict(),
                    "roc": roc_curve(st, yt).to_dict()}}
    if name.startswith("q"):
        fin = np.isfinite(st)
        out["test"]["mean_score_failed"] = _num(float(st[yt & fin].mean())) if (yt & fin).any() else None
        out["test"]["mean_score_safe"] = _num(float(st[~yt & fin].mean())) if (~yt & fin).any() else None
        out["test"]["vetoed_as_unvisited"] = int((~fin).sum())
    return out


def _num(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def build_report(records: Sequence[StepRecord], *, table: QTable | None = None, gamma: float = 0.5,
                 alpha: float = 0.1, passes: int = 50, terminal: str = "terminal", seed: int = 0,
                 fractions: Sequence[float] = (0.6, 0.2, 0.2), min_safe_acceptance: float = 0.8,
                 n3d_max: float = N3D_MAX, inputs: Sequence[str] = (),
                 sweep: Sequence[tuple[float, str]] = (), keep: dict | None = None, cv_folds: int = 5,
                 n_boot: int = 1000, rewards: Sequence[tuple[float, float]] = ()) -> dict[str, Any]:
    if not records:
        raise SystemExit("learning_report: no transitions in the input")
    usable = [r for r in records if not r.collision]
    train_p, calib_p, test_p = split_episodes(records, fractions, seed=seed)
    calib = [r for r in calib_p if not r.collision]
    test = [r for r in test_p if not r.collision]
    rule = ThresholdRule(min_safe_acceptance=min_safe_acceptance)
    off = offline_q_learning(train_p, alpha=alpha, gamma=gamma, terminal=TerminalMode(terminal), passes=passes,
                             n3d_max=n3d_max)
    report: dict[str, Any] = {
        "date_utc": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "commit": _commit(), "machine": {"python": platform.python_version(), "platform": platform.platform(),
                                         "cpus": os.cpu_count()},
        "inputs": {"files": list(inputs), "steps": len(records), "episodes": len({r.episode_key for r in records}),
                   "failures": int(sum(r.failed for r in usable)),
                   "maps": sorted({r.map for r in records}), "backends": sorted({r.backend for r in records}),
                   "camera_profiles": sorted({r.camera_profile for r in records})},
        "failure_rates": failure_rates(records, n3d_max),
        "split": {"by": "episode (map, backend, seed, episode)", "fractions": list(fractions), "seed": seed,
                  **{name: {"episodes": len({r.episode_key for r in part}), "steps": len(part),
                            "failures": int(sum(r.failed for r in part))}
                     for name, part in (("train", train_p), ("calibration", calib_p), ("test", test_p))}},
        "threshold_rule": rule.describe(),
        "offline_q": {"alpha": alpha, "gamma": gamma, "terminal": terminal, "passes": passes, "updates": off.updates,
                      "skipped_per_pass": off.skipped, "visited_cells": int((off.table.visits > 0).sum()),
                      "n3d_max": n3d_max},
        "scorers": {}, "not_evaluated": {
            "nbv": "needs the perception state (map points and camera pose), which the transitions file does not carry"},
    }
    if keep is not None:  # the learned table and the calibration part, for --save-table
        keep.update(table=off.table, calibration=calib, rule=rule)
    from splam_filter.learning.smoothing import monotone_projection

    mono = monotone_projection(off.table)
    scorers: dict[str, Any] = {"q": QTableScorer(off.table), "q[monotone]": QTableScorer(mono),
                               "n3d": N3DScorer(), "naive": NaiveScorer()}
    if keep is not None:
        keep.update(monotone=mono)
    for g, term in sweep:  # the evidence for gamma and the terminal handling: each learned on the same train part
        t = offline_q_learning(train_p, alpha=alpha, gamma=g, terminal=TerminalMode(term), passes=passes,
                               n3d_max=n3d_max).table
        scorers[f"q[gamma={g:g},{term}]"] = QTableScorer(t)
        scorers[f"q[gamma={g:g},{term},monotone]"] = QTableScorer(monotone_projection(t))
    if table is not None:
        scorers["q_table"] = QTableScorer(table)
    try:
        from splam_filter.learning.baselines import fit_svm

        tr = [r for r in train_p if not r.collision]
        keys = sorted({r.episode_key for r in tr})  # stable ids: hash() of a str tuple changes per process
        groups = [keys.index(r.episode_key) for r in tr]
        try:
            fit = fit_svm([r.direction for r in tr], [r.heading_change_rad for r in tr], [r.n3d for r in tr],
                          [r.failed for r in tr], seed=seed, groups=groups, n_splits=10, n3d_cap=n3d_max)
        except Exception:  # noqa: BLE001 - too few episodes with failures to group: stratified rows instead
            fit = fit_svm([r.direction for r in tr], [r.heading_change_rad for r in tr], [r.n3d for r in tr],
                          [r.failed for r in tr], seed=seed, n_splits=10, n3d_cap=n3d_max)
        scorers["svm"] = fit.scorer
        report["svm_fit"] = json.loads(fit.scorer.model.info)
    except Exception as e:  # noqa: BLE001 - reported, not hidden
        report["not_evaluated"]["svm"] = f"{type(e).__name__}: {e}"
    if not calib or not test:
        raise SystemExit("learning_report: the calibration or test part is empty; give more episodes")
    for name, sc in scorers.items():
        report["scorers"][name] = evaluate(name, sc, calib, test, rule)
    if cv_folds:
        from splam_filter.learning.crossval import cross_validate

        cv = cross_validate(records, scorer_factories(alpha=alpha, gamma=gamma, passes=passes, terminal=terminal,
                                                      n3d_max=n3d_max, sweep=sweep, seed=seed, rewards=rewards),
                            k=cv_folds, seed=seed, n_boot=n_boot)
        report["cross_validation"] = cv.summary()
    return report


def scorer_factories(*, alpha: float, gamma: float, passes: int, terminal: str, n3d_max: float,
                     sweep: Sequence[tuple[float, str]] = (), seed: int = 0,
                     rewards: Sequence[tuple[float, float]] = ()) -> dict[str, Any]:
    """``name -> fit(train_records) -> scorer`` for the cross-validation (the same scorers as the split)."""
    from splam_filter.learning.baselines import fit_svm
    from splam_filter.learning.smoothing import monotone_projection

    def q(g: float, term: str, mono: bool, reward: PaperReward | None = None):
        def fit(train):
            t = offline_q_learning(train, alpha=alpha, gamma=g, terminal=TerminalMode(term), passes=passes,
                                   n3d_max=n3d_max, reward=reward).table
            return QTableScorer(monotone_projection(t) if mono else t)
        return fit

    def svm(train):
        tr = [r for r in train if not r.collision]
        keys = sorted({r.episode_key for r in tr})
        return fit_svm([r.direction for r in tr], [r.heading_change_rad for r in tr], [r.n3d for r in tr],
                       [r.failed for r in tr], seed=seed, groups=[keys.index(r.episode_key) for r in tr],
                       n_splits=5, n3d_cap=n3d_max).scorer

    out: dict[str, Any] = {"q": q(gamma, terminal, False), "q[monotone]": q(gamma, terminal, True),
                           "n3d": lambda train: N3DScorer(), "naive": lambda train: NaiveScorer(), "svm": svm}
    for g, term in sweep:
        out[f"q[gamma={g:g},{term}]"] = q(g, term, False)
    out["prior"] = lambda train: QTableScorer(QTable.from_reward_prior(n3d_max=n3d_max))
    for wt, wp in rewards:
        r = PaperReward(wtheta_per_deg=wt, wphi=wp)
        out[f"q[wtheta={wt:g},wphi={wp:g}]"] = q(gamma, terminal, False, r)
        out[f"q[wtheta={wt:g},wphi={wp:g},monotone]"] = q(gamma, terminal, True, r)
    return out


def _commit() -> str | None:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


# ------------------------------------------------------------------ printing and the picture
def print_report(rep: dict[str, Any]) -> None:
    i, fr = rep["inputs"], rep["failure_rates"]
    print(f"{i['steps']} steps in {i['episodes']} episodes, {fr['failures']} failures "
          f"({100 * (fr['rate'] or 0):.1f} % per step); maps {i['maps']}, backends {i['backends']}")

    def rows(title, items, label):
        print(f"\n{title}\n{'':14s} {'steps':>6s} {'fail':>5s} {'rate':>7s}")
        for it in items:
            r = "-" if it["rate"] is None else f"{100 * it['rate']:6.1f}%"
            print(f"{label(it):14s} {it['steps']:6d} {it['failures']:5d} {r:>7s}")

    rows("failure rate per |dtheta| bin", fr["by_dtheta_bin"], lambda it: "%4.1f-%4.1f deg" % tuple(it["dtheta_deg"]))
    def n3d_label(it) -> str:
        lo, hi = it["n3d"]
        return f"{lo:4.0f}-" + ("" if hi is None else f"{hi:.0f}")

    rows("failure rate per N3D bin", fr["by_n3d_bin"], n3d_label)
    rows("failure rate per direction", fr["by_direction"], lambda it: it["direction"])
    rows("failure rate per step of the episode (1: the first after initialisation)", fr["by_episode_step"],
         lambda it: f"steps {it['steps_of_episode'][0]}-{it['steps_of_episode'][1] or ''}")
    s = rep["split"]
    print(f"\nsplit by episode: train {s['train']['episodes']} ep / {s['train']['failures']} failures, calibration "
          f"{s['calibration']['episodes']} / {s['calibration']['failures']}, test {s['test']['episodes']} / "
          f"{s['test']['failures']}; threshold rule: {rep['threshold_rule']}")
    print(f"\n{'scorer':24s} {'threshold':>10s} {'AUC test':>9s} {'FP (unsafe acc.)':>17s} {'FN (safe vetoed)':>17s}")
    for name, r in rep["scorers"].items():
        c = r["test"]["confusion"]
        auc = "-" if r["test"]["auc"] is None else f"{r['test']['auc']:.3f}"
        fp = "-" if c["fp_rate"] is None else f"{c['fp_unsafe_accepted']}/{c['n_unsafe']} {100 * c['fp_rate']:.0f}%"
        fn = "-" if c["fn_rate"] is None else f"{c['fn_safe_vetoed']}/{c['n_safe']} {100 * c['fn_rate']:.0f}%"
        th = r["calibration"]["threshold"]
        print(f"{name:24s} {th if isinstance(th, str) else f'{th:10.3f}':>10} {auc:>9s} {fp:>17s} {fn:>17s}")
    for name, why in rep["not_evaluated"].items():
        print(f"{name:8s} not evaluated: {why}")
    cv = rep.get("cross_validation")
    if cv:
        print(f"\n{cv['k']}-fold cross-validation by episode: {cv['steps']} steps, {cv['failures']} failures, "
              f"{cv['episodes']} episodes; 95% interval from {cv['n_boot']} episode bootstrap resamples")
        print(f"{'scorer':24s} {'AUC (pooled)':>12s} {'95% CI':>15s} {'fold mean':>10s}")
        for name, r in cv["scorers"].items():
            ci = r["auc_ci95"] or [None, None]
            print(f"{name:24s} {r['auc'] if r['auc'] is not None else float('nan'):12.3f} "
                  f"  [{ci[0]:.3f}, {ci[1]:.3f}] {r['fold_auc_mean'] or float('nan'):10.3f}")
        for pair, r in cv["pairs"].items():
            if pair.endswith((" - n3d", " - svm")) or pair.startswith("n3d - "):
                print(f"  {pair:30s} diff {r['auc_diff']:+.3f}  95% CI [{r['ci95'][0]:+.3f}, {r['ci95'][1]:+.3f}]")
        for name, why in cv["errors"].items():
            print(f"  {name}: not cross-validated: {why}")


def draw_png(rep: dict[str, Any], path: Path) -> Path:
    from PIL import Image, ImageDraw, ImageFont

    font = ImageFont.load_default()
    cell, pad = 18, 40
    hm_w = DTHETA_BINS * cell
    W = 2 * (hm_w + pad) + 360 + pad
    H = N3D_BINS * cell + 2 * pad + 40
    img = Image.new("RGB", (W, H), "white")
    d = ImageDraw.Draw(img)
    heat = rep["failure_rates"]["heatmap_n3d_bin_x_dtheta_bin"]
    for p, name in enumerate(("forward", "backward")):
        x0 = pad + p * (hm_w + pad)
        d.text((x0, 8), f"failure rate, {name} (grey: no steps)", fill="black", font=font)
        n = np.array(heat[name]["steps"])
        f = np.array(heat[name]["failures"])
        for i in range(N3D_BINS):
            for k in range(DTHETA_BINS):
                y = pad + (N3D_BINS - 1 - i) * cell  # N3D grows upwards
                if n[i, k] == 0:
                    col = (220, 220, 220)
                else:
                    t = f[i, k] / n[i, k]
                    col = (255, int(255 * (1 - t)), int(255 * (1 - t)))
                d.rectangle([x0 + k * cell, y, x0 + (k + 1) * cell - 1, y + cell - 1], fill=col)
        d.text((x0, pad + N3D_BINS * cell + 4), "|dtheta| 0 -> 30 deg", fill="black", font=font)
        d.text((x0 - 36, pad), "N3D", fill="black", font=font)
    # ROC curves on the test part
    x0, y0, s = 2 * (hm_w + pad) + pad, pad, 320
    d.rectangle([x0, y0, x0 + s, y0 + s], outline="black")
    d.line([x0, y0 + s, x0 + s, y0], fill=(180, 180, 180))
    d.text((x0, 8), "ROC on test (x: unsafe accepted, y: safe accepted)", fill="black", font=font)
    colours = [(200, 0, 0), (0, 120, 0), (0, 0, 200), (200, 120, 0), (120, 0, 160), (0, 150, 150)]
    for j, (name, r) in enumerate(rep["scorers"].items()):
        roc = r["test"]["roc"]
        fx, ty = roc["fpr_unsafe_accepted"], roc["tpr_safe_accepted"]
        if any(v is None or (isinstance(v, float) and math.isnan(v)) for v in fx + ty):
            continue
        pts = [(x0 + a * s, y0 + s - b * s) for a, b in zip(fx, ty)]
        col = colours[j % len(colours)]
        if len(pts) > 1:
            d.line(pts, fill=col, width=2)
        auc = r["test"]["auc"]
        d.text((x0 + 8, y0 + s + 8 + 12 * j), f"{name}: AUC {'-' if auc is None else f'{auc:.3f}'}", fill=col, font=font)
    img = img.resize((W, max(H, y0 + s + 20 + 12 * len(rep["scorers"]))))
    path.parent.mkdir(parents=True, exist_ok=True)
    img.save(path)
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("transitions", nargs="+", help="transitions JSONL file(s)")
    ap.add_argument("--table", default=None, help="also evaluate this trained Q table")
    ap.add_argument("--out-json", default=str(DEFAULT_JSON))
    ap.add_argument("--out-png", default=str(DEFAULT_PNG))
    ap.add_argument("--gamma", type=float, default=0.5)
    ap.add_argument("--alpha", type=float, default=0.1)
    ap.add_argument("--passes", type=int, default=50, help="offline Q-learning passes over the train part")
    ap.add_argument("--terminal", default="terminal", choices=["terminal", "absorbing"])
    ap.add_argument("--seed", type=int, default=0, help="seed of the episode split and the SVM's CV")
    ap.add_argument("--fractions", default="0.6,0.2,0.2", help="train,calibration,test shares of the episodes")
    ap.add_argument("--min-safe-acceptance", type=float, default=0.8)
    ap.add_argument("--n3d-max", type=float, default=N3D_MAX, help="upper edge of the N3D bins")
    ap.add_argument("--sweep", default="", help="also learn and evaluate these gamma:terminal settings, e.g. "
                                                "'0.5:terminal,0.9:terminal,0.9:absorbing'")
    ap.add_argument("--rewards", default="", help="also cross-validate tables learned with these Eq. 2 weights "
                                                  "'wtheta_per_deg:wphi,...', e.g. '0:-10,-0.1:-100,0:-100'")
    ap.add_argument("--cv", type=int, default=5, help="episode-grouped cross-validation folds (0: off)")
    ap.add_argument("--n-boot", type=int, default=1000, help="episode bootstrap resamples of the CV AUCs")
    ap.add_argument("--save-table", default=None, metavar="QTABLE.npz",
                    help="save the offline-learned table (train part) -- raw or its monotone projection, whichever "
                         "ranks the calibration part better --, its threshold chosen on the calibration part "
                         "recorded in its metadata for the transitions' backend")
    args = ap.parse_args(argv)
    records = read_transitions(args.transitions)
    table = QTable.load(args.table) if args.table else None
    kept: dict = {}
    rep = build_report(records, table=table, gamma=args.gamma, alpha=args.alpha, passes=args.passes,
                       terminal=args.terminal, seed=args.seed,
                       fractions=[float(x) for x in args.fractions.split(",")],
                       min_safe_acceptance=args.min_safe_acceptance, n3d_max=args.n3d_max, inputs=args.transitions,
                       sweep=[(float(a), b) for a, b in (x.split(":") for x in args.sweep.split(",") if x)],
                       keep=kept, cv_folds=args.cv, n_boot=args.n_boot,
                       rewards=[(float(a), float(b)) for a, b in (x.split(":") for x in args.rewards.split(",") if x)])
    print_report(rep)
    if args.save_table:
        from splam_filter.learning.offline import calibrate_table

        from dataclasses import asdict

        from splam_filter.core.features import N3DConfig
        from splam_filter.core.qtable import camera_profile_dict
        from splam_filter.sim.world import CameraConfig

        backends = sorted({r.backend for r in records}) or [""]
        profiles = [x for x in rep["inputs"]["camera_profiles"] if x]
        if len(profiles) > 1 or (profiles and profiles[0] not in ("fast", "default")):
            raise SystemExit(f"learning_report --save-table: the transitions must come from one camera profile "
                             f"(fast or default) to record it in the table, got {profiles}")
        if profiles:  # a real collection (scripts/collect_transitions.py): its camera and N3DConfig() defaults
            cam = (CameraConfig.fast() if profiles[0] == "fast" else CameraConfig.default()).camera_model()
            described = {"camera_profile": camera_profile_dict(cam, profiles[0]), "n3d_config": asdict(N3DConfig())}
        else:  # transitions that name no camera (e.g. a fake env): recorded as unknown, so never checked
            described = {"camera_profile": None, "n3d_config": None}
            print("learning_report --save-table: the transitions name no camera profile; the table records "
                  "camera_profile and n3d_config as unknown (not checked when scoring)")
        # raw or monotone: whichever ranks the CALIBRATION part better (never the test part); ties go to the
        # monotone projection, the table with less freedom (splam_filter.learning.smoothing)
        auc_raw = rep["scorers"]["q"]["calibration"]["auc"]
        auc_mono = rep["scorers"]["q[monotone]"]["calibration"]["auc"]
        use_mono = auc_mono is not None and (auc_raw is None or auc_mono >= auc_raw)
        chosen = kept["monotone"] if use_mono else kept["table"]
        print(f"shipping the {'monotone projection' if use_mono else 'raw table'}: calibration AUC "
              f"raw {auc_raw}, monotone {auc_mono}")
        t = chosen.with_metadata(map=",".join(rep["inputs"]["maps"]), slam_backend=",".join(backends),
                                        variant_choice={"shipped": "monotone" if use_mono else "raw",
                                                        "rule": "higher ROC AUC on the calibration part; ties: "
                                                                "monotone",
                                                        "calibration_auc": {"raw": auc_raw, "monotone": auc_mono}},
                                        **described,
                                        policy="offline Q-learning replay of uniform random walks",
                                        seed=args.seed, schedule=f"offline: {args.passes} passes over the train part "
                                        f"({rep['split']['train']['episodes']} episodes)")
        for b in backends:
            t, _choice = calibrate_table(t, kept["calibration"], b, kept["rule"])
        print(f"saved {t.save(args.save_table)} (thresholds {t.metadata.get('thresholds')})")
    out = Path(args.out_json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rep, indent=1))
    png = draw_png(rep, Path(args.out_png))
    print(f"\nwrote {out} and {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
