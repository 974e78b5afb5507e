"""The paper's transfer claim, measured: the shipped Q table (learned with own SLAM only) on ORB-SLAM3 transitions.

    python scripts/orbslam3_transfer.py [--orb docs/results/transitions/training_fast_orbslam3_s5.transitions.jsonl]
        [--own docs/results/transitions/training_fast_own_s7s8.transitions.jsonl]
        [--own-log OTHER_OWN_COLLECTION.jsonl]
        [--out-json docs/results/orbslam3_transfer.json] [--out-png docs/results/orbslam3_transfer.png]
        [--record-table splam_filter/data/qtables/own_fast.npz] [--min-failures 10] [--n-boot 1000]

Inputs, all committed: the ORB-SLAM3 random walks in ``training`` at the ``fast`` profile (320x240), exported by
``scripts/collect_transitions.py --export``; for comparison the own-SLAM transitions the shipped table did NOT
train on -- the calibration and test parts of the ``--own`` file (the same episode split, seed 0, 0.6/0.2/0.2, as
``scripts/learning_report.py --save-table``) plus the finished episodes of ``--own-log`` (another collection seed,
exported in memory by ``collect_transitions.export``).  Every ORB-SLAM3 transition is held out for the table.

Output (``--out-json``, + a PNG of the ROC curves own vs ORB-SLAM3):

* counts (steps, failures, episodes, failure reasons) and the collection's speed (steps per minute of wall time:
  ORB-SLAM3 runs paced to the camera rate in a child process);
* failure rate per N3D band, per |dtheta| band and per direction, for ORB-SLAM3 and for own SLAM;
* ROC AUC with a 95 % episode-bootstrap interval (``learning.crossval``: the scorers are FIXED, nothing is fitted
  on the evaluation data, so the pooled out-of-fold scores are the scorers' scores) of ``q`` (the shipped table),
  ``n3d``, ``prior`` (the reward prior) and ``svm`` (fitted on the shipped table's own-SLAM train part, as
  ``learning_report`` fits it) on each data set, with paired differences; ``nbv`` needs the perception state,
  which transitions do not carry (not evaluated);
* the threshold of the shipped table for ORB-SLAM3 chosen on ALL the ORB-SLAM3 transitions by the paper's
  FP-first rule (:class:`~splam_filter.learning.calibration.ThresholdRule`, the default one own's was chosen
  by), its confusion matrix, the confusion of own's threshold on the same transitions, and an episode-bootstrap
  of the chosen threshold (how stable it is).  With fewer than ``--min-failures`` failures no threshold is
  chosen: the counts are reported and the transfer stays assumed.

``--record-table``: write the chosen threshold into that table's metadata (``thresholds["orbslam3"]``) with its
provenance (``threshold_provenance["orbslam3"]``: transitions file, steps, failures, rule, confusion, own's
threshold and the difference); refused when too few failures.  Idempotent: re-run it after the table is re-saved.
"""

from __future__ import annotations

import argparse
import datetime as dt
import hashlib
import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any, Sequence

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from splam_filter.core.qtable import QTable  # noqa: E402
from splam_filter.core.scorers import N3DScorer, QTableScorer  # noqa: E402
from splam_filter.learning.calibration import ThresholdRule, choose_threshold, confusion, roc_auc, roc_curve  # noqa: E402
from splam_filter.learning.crossval import cross_validate  # noqa: E402
from splam_filter.learning.offline import StepRecord, episodes, read_transitions, split_episodes, step_batch  # noqa: E402

TR = ROOT / "docs" / "results" / "transitions"
DEFAULT_ORB = TR / "training_fast_orbslam3_s5.transitions.jsonl"
DEFAULT_ORB_LOG = TR / "training_fast_orbslam3_s5.jsonl"
DEFAULT_OWN = TR / "training_fast_own_s7s8.transitions.jsonl"
DEFAULT_OWN_LOG = ""  # another own-SLAM collection with the same SLAM: none yet (s1 and s3 predate the init fix)
DEFAULT_JSON = ROOT / "docs" / "results" / "orbslam3_transfer.json"
DEFAULT_PNG = ROOT / "docs" / "results" / "orbslam3_transfer.png"
BACKEND = "orbslam3"
#: the shipped table's train/calibration/test split (scripts/learning_report.py defaults)
SPLIT_FRACTIONS, SPLIT_SEED = (0.6, 0.2, 0.2), 0
#: coarse bands (failures are rare: 20 bins each would leave most empty); upper edges exclusive, last open
N3D_BANDS = (0, 50, 150, 300, math.inf)
DTHETA_BANDS_DEG = (0.0, 7.5, 15.0, 22.5, math.inf)


def _rel(p: Path) -> str:
    try:
        return str(Path(p).resolve().relative_to(ROOT))
    except ValueError:
        return str(p)


def _sha(p: Path) -> str:
    return hashlib.sha256(Path(p).read_bytes()).hexdigest()[:16]


def _num(x) -> float | None:
    return None if x is None or not math.isfinite(float(x)) else round(float(x), 4)


def _commit() -> str | None:
    try:
        c = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                           check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                               capture_output=True, text=True, check=True).stdout.strip()
        return c + ("+dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return None


# ------------------------------------------------------------------ data
def usable(records: Sequence[StepRecord]) -> list[StepRecord]:
    """Steps that carry a label (a collision is not a SLAM outcome)."""
    return [r for r in records if not r.collision]


def own_held_out(own: Path, own_log: Path | None) -> tuple[list[StepRecord], dict[str, Any]]:
    """Own-SLAM transitions the shipped table did not learn from: the calibration + test parts of ``own``
    (learning_report's split) and every finished episode of the raw collection log ``own_log``."""
    recs = read_transitions(own)
    _train, calib, test = split_episodes(recs, SPLIT_FRACTIONS, seed=SPLIT_SEED)
    out = list(calib) + list(test)
    src: dict[str, Any] = {"file": _rel(own), "parts": "calibration + test (split by episode, seed 0, 0.6/0.2/0.2)",
                           "steps": len(usable(out)), "failures": sum(r.failed for r in usable(out))}
    extra: dict[str, Any] | None = None
    if own_log is not None and Path(own_log).exists():
        sys.path.insert(0, str(ROOT / "scripts"))
        from collect_transitions import export

        with tempfile.TemporaryDirectory() as d:
            tmp = Path(d) / "own_extra.transitions.jsonl"
            counts = export(Path(own_log), tmp)
            more = read_transitions(tmp) if counts["steps"] else []
        out += more
        extra = {"file": _rel(own_log), "exported_in_memory": counts, "steps": len(usable(more)),
                 "failures": sum(r.failed for r in usable(more))}
    return out, {"held_out_parts": src, "other_seed": extra}


def collection_speed(log: Path) -> dict[str, Any] | None:
    """Steps per minute of the raw collection log (finished episodes; wall time including resets)."""
    if not Path(log).exists():
        return None
    rows = [json.loads(x) for x in Path(log).read_text().splitlines() if x.strip()]
    eps = [r for r in rows if r.get("kind") == "episode"]
    done = {r["episode"] for r in eps}
    steps = [r for r in rows if r.get("kind") == "step" and r["episode"] in done]
    wall_ep = sum(float(r.get("wall_s", 0.0)) for r in eps)
    wall_step = sum(float(r["wall_s"]) for r in steps)
    frames = sum(int(r["frames"]) for r in steps)
    ends: dict[str, int] = {}
    for r in eps:
        ends[r["end"]] = ends.get(r["end"], 0) + 1
    headers = [r for r in rows if r.get("kind") == "header"]
    return {"file": _rel(log), "episodes_finished": len(eps), "episode_ends": ends, "steps": len(steps),
            "wall_minutes_in_episodes": round(wall_ep / 60.0, 2),
            "steps_per_minute": _num(len(steps) / (wall_ep / 60.0)) if wall_ep else None,
            "seconds_per_step_executing": _num(wall_step / len(steps)) if steps else None,
            "frames_per_wall_second_executing": _num(frames / wall_step) if wall_step else None,
            "deterministic": headers[0].get("deterministic") if headers else None,
            "determinism": headers[0].get("determinism") if headers else None,
            "collected_at_commits": sorted({h["machine"].get("git_commit") for h in headers if "machine" in h}),
            "load_avg_at_start": [h["machine"].get("load_avg") for h in headers if "machine" in h]}


# ------------------------------------------------------------------ failure rates
def _band_rows(values: np.ndarray, failed: np.ndarray, edges: Sequence[float], unit: str) -> list[dict[str, Any]]:
    rows = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        m = (values >= lo) & (values < hi)
        n, f = int(m.sum()), int(failed[m].sum())
        rows.append({unit: [lo, None if math.isinf(hi) else hi], "steps": n, "failures": f,
                     "rate": _num(f / n) if n else None})
    return rows


def wilson(f: int, n: int, z: float = 1.96) -> list[float | None]:
    """95 % Wilson score interval of a failure rate (steps treated as independent: a lower bound on the width)."""
    if n == 0:
        return [None, None]
    p, d = f / n, 1 + z * z / n
    c, h = (p + z * z / (2 * n)) / d, z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return [_num(max(0.0, c - h)), _num(min(1.0, c + h))]


def failure_table(records: Sequence[StepRecord]) -> dict[str, Any]:
    """Failure rate per N3D band, |dtheta| band and direction (collisions excluded), and the failure reasons."""
    rs = usable(records)
    y = np.array([r.failed for r in rs], dtype=bool)
    n3d = np.array([r.n3d for r in rs], dtype=float)
    dth = np.degrees(np.array([r.heading_change_rad for r in rs], dtype=float))
    dr = np.array([r.direction for r in rs], dtype=int)
    reasons: dict[str, int] = {}
    for r in rs:
        if r.failed:
            reasons[r.reason] = reasons.get(r.reason, 0) + 1
    return {"steps": len(rs), "failures": int(y.sum()), "rate": _num(y.mean()) if len(rs) else None,
            "rate_wilson95": wilson(int(y.sum()), len(rs)),
            "episodes": len(episodes(rs)), "collisions_excluded": len(records) - len(rs), "failure_reasons": reasons,
            "n3d_median": _num(float(np.median(n3d))) if len(rs) else None,
            "by_n3d": _band_rows(n3d, y, N3D_BANDS, "n3d"),
            "by_dtheta_deg": _band_rows(dth, y, DTHETA_BANDS_DEG, "dtheta_deg"),
            "by_direction": [{"direction": name, "steps": int((dr == d).sum()), "failures": int(y[dr == d].sum()),
                              "rate": _num(y[dr == d].mean()) if (dr == d).any() else None}
                             for name, d in (("forward", 1), ("backward", -1))]}


def rate_difference(a: Sequence[StepRecord], b: Sequence[StepRecord], n_boot: int, seed: int = 11) -> dict[str, Any]:
    """Per-step failure rate of ``a`` minus that of ``b``, with a 95 % interval resampling each one's EPISODES
    (steps of one walk are not independent)."""
    def per_episode(recs):
        eps = episodes(usable(recs))
        return np.array([[sum(r.failed for r in v), len(v)] for v in eps.values()], dtype=float)

    ea, eb = per_episode(a), per_episode(b)
    if not len(ea) or not len(eb):
        return {"difference": None, "ci95": None}
    rng = np.random.default_rng(seed)
    d = []
    for _ in range(n_boot):
        sa = ea[rng.integers(0, len(ea), len(ea))].sum(0)
        sb = eb[rng.integers(0, len(eb), len(eb))].sum(0)
        d.append(sa[0] / sa[1] - sb[0] / sb[1])
    ra, rb = ea.sum(0), eb.sum(0)
    return {"difference": _num(ra[0] / ra[1] - rb[0] / rb[1]), "ci95": [_num(np.percentile(d, 2.5)), _num(np.percentile(d, 97.5))],
            "n_boot": n_boot, "resampled": "episodes of each data set"}


# ------------------------------------------------------------------ scorers
class _Fixed:
    """A cross-validation factory that fits nothing: the same scorer for every fold."""

    def __init__(self, scorer) -> None:
        self.scorer = scorer

    def __call__(self, _train):
        return self.scorer


def fit_own_svm(own_train: Sequence[StepRecord]):
    """The SVM baseline fitted on the shipped table's own-SLAM train part (as learning_report fits it)."""
    from splam_filter.learning.baselines import fit_svm

    tr = usable(own_train)
    keys = sorted({r.episode_key for r in tr})
    return fit_svm([r.direction for r in tr], [r.heading_change_rad for r in tr], [r.n3d for r in tr],
                   [r.failed for r in tr], seed=SPLIT_SEED, groups=[keys.index(r.episode_key) for r in tr],
                   n_splits=5).scorer


def auc_section(records: Sequence[StepRecord], scorers: dict[str, Any], n_boot: int,
                min_failures: int = 10) -> dict[str, Any]:
    """Per scorer the AUC and its 95 % episode-bootstrap interval; paired differences (learning.crossval).
    With fewer than ``min_failures`` failures the numbers are reported but marked as not meaningful (with one
    failure the AUC is the rank of one step and every resample that holds it repeats it)."""
    rs = usable(records)
    if not any(r.failed for r in rs) or all(r.failed for r in rs):
        return {"steps": len(rs), "failures": sum(r.failed for r in rs), "error": "needs both classes"}
    cv = cross_validate(rs, {n: _Fixed(s) for n, s in scorers.items()}, k=2, seed=0, n_boot=n_boot)
    s = cv.summary()
    return {"steps": s["steps"], "failures": s["failures"], "episodes": s["episodes"], "n_boot": n_boot,
            "meaningful": s["failures"] >= min_failures,
            "note": None if s["failures"] >= min_failures else
            f"{s['failures']} failures < {min_failures}: AUC and interval are not meaningful",
            "scorers": {n: {"auc": v["auc"], "auc_ci95": v["auc_ci95"]} for n, v in s["scorers"].items()},
            "pairs": s["pairs"], "errors": s["errors"]}


def threshold_section(table: QTable, records: Sequence[StepRecord], rule: ThresholdRule, own_threshold: float,
                      min_failures: int, n_boot: int) -> dict[str, Any]:
    rs = usable(records)
    y = np.array([r.failed for r in rs], dtype=bool)
    scores = np.asarray(QTableScorer(table).score(step_batch(rs), None), dtype=float)
    out: dict[str, Any] = {"rule": rule.describe(), "steps": len(rs), "failures": int(y.sum()),
                           "min_failures": min_failures, "own_threshold": own_threshold,
                           "own_threshold_on_these": confusion(scores, y, own_threshold).to_dict()}
    if int(y.sum()) < min_failures:
        out.update(threshold=None, measured=False,
                   reason=f"{int(y.sum())} failures < {min_failures}: too few for a meaningful threshold; the own-SLAM "
                          "threshold stays transferred (assumed, not measured)")
        return out
    ch = choose_threshold(scores, y, rule)
    # how stable: the same rule on episode-bootstrap resamples
    rng = np.random.default_rng(7919)
    keys = sorted({r.episode_key for r in rs})
    eps = np.array([keys.index(r.episode_key) for r in rs])
    ids = np.unique(eps)
    rows = {e: np.flatnonzero(eps == e) for e in ids}
    boot = []
    for _ in range(n_boot):
        idx = np.concatenate([rows[e] for e in rng.choice(ids, size=ids.size, replace=True)])
        if y[idx].any() and (~y[idx]).any():
            boot.append(choose_threshold(scores[idx], y[idx], rule).threshold)
    b = np.array([t for t in boot if math.isfinite(t)])
    diff = ch.threshold - own_threshold
    distinct = np.unique(scores[np.isfinite(scores)])
    between = int(((distinct > min(ch.threshold, own_threshold)) & (distinct < max(ch.threshold, own_threshold))).sum())
    out.update(threshold=ch.threshold, measured=True, feasible=ch.feasible, confusion=ch.confusion.to_dict(),
               difference_from_own=_num(diff),
               distinct_q_values_between_own_and_orbslam3=between,
               same_decisions_as_own_on_these=bool(ch.confusion.to_dict() == out["own_threshold_on_these"]),
               bootstrap={"n": int(b.size), "median": _num(np.median(b)) if b.size else None,
                          "ci95": [_num(np.percentile(b, 2.5)), _num(np.percentile(b, 97.5))] if b.size else None,
                          "share_equal_to_own": _num(float(np.mean(np.isclose(b, own_threshold)))) if b.size else None})
    return out


def verify_own_threshold(table: QTable, own: Path, rule: ThresholdRule) -> dict[str, Any]:
    """Re-derive own's recorded threshold (the calibration part of ``own``) to state its provenance truthfully."""
    _train, calib, _test = split_episodes(read_transitions(own), SPLIT_FRACTIONS, seed=SPLIT_SEED)
    rs = usable(calib)
    ch = choose_threshold(QTableScorer(table).score(step_batch(rs), None), [r.failed for r in rs], rule)
    rec = table.threshold("own")
    return {"recorded": rec, "rederived": ch.threshold, "matches": bool(math.isclose(rec, ch.threshold, abs_tol=1e-9)),
            "transitions": _rel(own), "part": "calibration (split by episode, seed 0, 0.6/0.2/0.2)",
            "steps": len(rs), "failures": sum(r.failed for r in rs), "rule": rule.describe(),
            "confusion": ch.confusion.to_dict()}


#: a step translation error this large in one step is the signature of a pose jump (on the harmless reference
#: loop ORB-SLAM3 at 320x240 was flagged once with 2.26 m: docs/results/failure_rule.json), not of a motion's error
JUMP_M = 1.0


def label_check(log: Path | None, records: Sequence[StepRecord], table: QTable, rule: ThresholdRule,
                min_failures: int) -> dict[str, Any] | None:
    """Do the labels mean "this motion broke SLAM"?  The failures by reason and by step of the episode, the
    translation-error failures with a jump-sized error (``JUMP_M``), and -- as a sensitivity check -- the AUCs
    and the chosen threshold when every failure that is not LOST / re-initialised is dropped."""
    if log is None or not Path(log).exists():
        return None
    rows = [json.loads(x) for x in Path(log).read_text().splitlines() if x.strip()]
    done = {r["episode"] for r in rows if r.get("kind") == "episode"}
    fails = [r for r in rows if r.get("kind") == "step" and r["episode"] in done and r["failed"]]
    jumps = [{"episode": r["episode"], "step": r["step"], "step_translation_error_m": round(r["step_translation_error_m"], 3),
              "step_rotation_error_deg": round(r["step_rotation_error_deg"], 2), "n3d": r["n3d"]}
             for r in fails if r["reason"] == "step_translation_error" and r["step_translation_error_m"] > JUMP_M]
    by_step: dict[str, int] = {}
    for r in fails:
        k = "1" if r["step"] == 1 else ("2-5" if r["step"] <= 5 else ">5")
        by_step[k] = by_step.get(k, 0) + 1
    out: dict[str, Any] = {
        "n_failures": len(fails), "by_step_of_episode": by_step, "jump_m": JUMP_M,
        "translation_error_failures_above_jump_m": jumps,
        "failures": [{"episode": r["episode"], "step": r["step"], "reason": r["reason"], "n3d": r["n3d"],
                      "dtheta_deg": round(math.degrees(abs(r["dtheta_rad"])), 1), "direction": r["direction"],
                      "step_translation_error_m": _num(r["step_translation_error_m"]),
                      "step_rotation_error_deg": _num(r["step_rotation_error_deg"]), "frames": r["frames"]}
                     for r in fails]}
    lost = [r for r in usable(records) if not r.failed or r.reason in ("lost", "not_initialized")]
    y = np.array([r.failed for r in lost], dtype=bool)
    sens: dict[str, Any] = {"labels": "LOST (tracking lost or re-initialised) only; steps that failed by a step pose error dropped",
                            "steps": len(lost), "failures": int(y.sum())}
    if y.any() and (~y).any():
        q = np.asarray(QTableScorer(table).score(step_batch(lost), None), dtype=float)
        sens["auc_q"] = _num(roc_auc(q, y))
        sens["auc_n3d"] = _num(roc_auc(np.asarray(N3DScorer().score(step_batch(lost), None), float), y))
        if int(y.sum()) >= min_failures:
            ch = choose_threshold(q, y, rule)
            sens["threshold"], sens["confusion"] = ch.threshold, ch.confusion.to_dict()
    out["sensitivity_lost_only"] = sens
    return out


# ------------------------------------------------------------------ report
def build(orb: Path, own: Path, own_log: Path | None, orb_log: Path | None, table: QTable, *, n_boot: int = 1000,
          min_failures: int = 10, with_svm: bool = True) -> dict[str, Any]:
    from splam_filter.demo import machine_info

    rule = ThresholdRule()
    orb_recs = read_transitions(orb)
    own_recs, own_src = own_held_out(own, own_log)
    own_threshold = table.threshold("own")
    scorers: dict[str, Any] = {"q": QTableScorer(table), "n3d": N3DScorer(),
                               "prior": QTableScorer(QTable.from_reward_prior())}
    not_eval = {"nbv": "needs the perception state (map points, camera pose), which a transitions file does not carry"}
    if with_svm:
        try:
            train = split_episodes(read_transitions(own), SPLIT_FRACTIONS, seed=SPLIT_SEED)[0]
            scorers["svm"] = fit_own_svm(train)
        except Exception as e:  # noqa: BLE001 - reported, not hidden
            not_eval["svm"] = f"{type(e).__name__}: {e}"
    rep: dict[str, Any] = {
        "date_utc": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"), "commit": _commit(),
        "machine": machine_info(), "command": " ".join(["scripts/orbslam3_transfer.py", *sys.argv[1:]]),
        "question": "does the Q table learned with own SLAM predict ORB-SLAM3 failures, and at which threshold?",
        "table": {"name": "own_fast (shipped)", "provenance": table.provenance, "slam_backend": table.metadata["slam_backend"],
                  "camera_profile": (table.metadata.get("camera_profile") or {}).get("name")},
        "inputs": {"orbslam3": {"file": _rel(orb), "sha256_16": _sha(orb), "held_out": "all (the table never saw ORB-SLAM3)"},
                   "own": own_src},
        "collection": collection_speed(orb_log) if orb_log else None,
        "failure_rates": {"orbslam3": failure_table(orb_recs), "own": failure_table(own_recs),
                          "orbslam3_minus_own": rate_difference(orb_recs, own_recs, n_boot)},
        "auc": {"orbslam3": auc_section(orb_recs, scorers, n_boot, min_failures),
                "own": auc_section(own_recs, scorers, n_boot, min_failures)},
        "not_evaluated": not_eval,
        "threshold": threshold_section(table, orb_recs, rule, own_threshold, min_failures, n_boot),
        "own_threshold_provenance": verify_own_threshold(table, own, rule),
        "label_check": label_check(orb_log, orb_recs, table, rule, min_failures),
    }
    rep["roc"] = {}
    for name, recs in (("orbslam3", orb_recs), ("own", own_recs)):
        rs = usable(recs)
        if any(r.failed for r in rs) and not all(r.failed for r in rs):
            y = [r.failed for r in rs]
            rep["roc"][name] = {n: roc_curve(np.asarray(s.score(step_batch(rs), None), float), y).to_dict()
                                for n, s in scorers.items() if n in ("q", "n3d")}
    return rep


def provenance_entry(rep: dict[str, Any]) -> dict[str, Any]:
    th = rep["threshold"]
    return {"transitions": rep["inputs"]["orbslam3"]["file"], "sha256_16": rep["inputs"]["orbslam3"]["sha256_16"],
            "map": "training", "camera_profile": "fast", "steps": th["steps"], "failures": th["failures"],
            "episodes": rep["failure_rates"]["orbslam3"]["episodes"], "rule": th["rule"],
            "confusion": th["confusion"], "feasible": th["feasible"], "own_threshold": th["own_threshold"],
            "difference_from_own": th["difference_from_own"],
            "same_decisions_as_own_on_these": th["same_decisions_as_own_on_these"],
            "auc_q": rep["auc"]["orbslam3"]["scorers"]["q"], "bootstrap": th["bootstrap"],
            "script": "scripts/orbslam3_transfer.py --record-table", "report": "docs/results/orbslam3_transfer.json",
            "date_utc": rep["date_utc"], "commit": rep["commit"]}


def record(table_path: Path, rep: dict[str, Any]) -> QTable:
    """Write thresholds["orbslam3"] and its provenance (and own's, re-derived) into the table file."""
    th = rep["threshold"]
    if not th.get("measured"):
        raise SystemExit(f"not recording a threshold: {th.get('reason')}")
    t = QTable.load(table_path)
    prov = {BACKEND: provenance_entry(rep)}
    own = rep["own_threshold_provenance"]
    if own["matches"]:
        prov["own"] = {k: own[k] for k in ("transitions", "part", "steps", "failures", "rule", "confusion")}
        prov["own"]["script"] = "scripts/learning_report.py --save-table (re-derived by scripts/orbslam3_transfer.py)"
    t = t.with_metadata(thresholds={BACKEND: float(th["threshold"])}, threshold_provenance=prov)
    t.save(table_path)
    return t


# ------------------------------------------------------------------ picture
def draw_png(rep: dict[str, Any], path: Path) -> Path:
    from PIL import Image, ImageDraw, ImageFont

    W, H, s, x0, y0 = 560, 420, 340, 60, 40
    img = Image.new("RGB", (W, H), "white")
    d = ImageDraw.Draw(img)
    font = ImageFont.load_default()
    d.text((10, 10), "ROC of the shipped table (q) and N3D: own SLAM vs ORB-SLAM3 (held-out steps)", fill="black", font=font)
    d.rectangle([x0, y0, x0 + s, y0 + s], outline="black")
    d.line([x0, y0 + s, x0 + s, y0], fill=(200, 200, 200))
    d.text((x0 + s // 2 - 80, y0 + s + 8), "unsafe steps accepted (FPR)", fill="black", font=font)
    d.text((4, y0 - 14), "safe accepted (TPR)", fill="black", font=font)
    colours = {("own", "q"): (30, 90, 200), ("own", "n3d"): (140, 170, 230),
               ("orbslam3", "q"): (200, 40, 30), ("orbslam3", "n3d"): (240, 150, 130)}
    j = 0
    for data in ("own", "orbslam3"):
        for n in ("q", "n3d"):
            roc = (rep.get("roc") or {}).get(data, {}).get(n)
            if not roc:
                continue
            pts = [(x0 + f * s, y0 + s - t * s) for f, t in zip(roc["fpr_unsafe_accepted"], roc["tpr_safe_accepted"])]
            d.line(pts, fill=colours[(data, n)], width=2 if n == "q" else 1)
            a = rep["auc"][data]["scorers"][n]
            ci = a["auc_ci95"] or [None, None]
            fr = rep["failure_rates"][data]
            d.text((x0 + s + 10, y0 + 10 + 28 * j), f"{data} {n}: AUC {a['auc']:.3f}", fill=colours[(data, n)], font=font)
            d.text((x0 + s + 10, y0 + 22 + 28 * j), f"  [{ci[0]:.2f}, {ci[1]:.2f}] {fr['failures']}/{fr['steps']}",
                   fill=colours[(data, n)], font=font)
            j += 1
    th = rep["threshold"]
    d.text((x0 + s + 10, y0 + 10 + 28 * j + 10), "q threshold:", fill="black", font=font)
    d.text((x0 + s + 10, y0 + 22 + 28 * j + 10), f"  own {th['own_threshold']:.3f}", fill="black", font=font)
    d.text((x0 + s + 10, y0 + 34 + 28 * j + 10),
           f"  orbslam3 {th['threshold']:.3f}" if th.get("measured") else "  orbslam3: not measured", fill="black", font=font)
    path.parent.mkdir(parents=True, exist_ok=True)
    img.save(path)
    return path


def print_summary(rep: dict[str, Any]) -> None:
    c = rep["collection"]
    if c:
        print(f"collection: {c['steps']} steps in {c['episodes_finished']} episodes, {c['steps_per_minute']} steps/min, "
              f"ends {c['episode_ends']}")
    print(f"failure rate ORB-SLAM3 - own: {rep['failure_rates']['orbslam3_minus_own']}")
    for data in ("orbslam3", "own"):
        fr = rep["failure_rates"][data]
        print(f"\n{data}: {fr['failures']}/{fr['steps']} steps failed ({fr['rate']}), {fr['episodes']} episodes, "
              f"reasons {fr['failure_reasons']}, N3D median {fr['n3d_median']}")
        for key, unit in (("by_n3d", "n3d"), ("by_dtheta_deg", "dtheta_deg")):
            print("  " + key + ": " + ", ".join(f"{b[unit]}: {b['failures']}/{b['steps']}" for b in fr[key]))
        print("  by_direction: " + ", ".join(f"{b['direction']}: {b['failures']}/{b['steps']}" for b in fr["by_direction"]))
        a = rep["auc"][data]
        if a.get("note"):
            print(f"  ({a['note']})")
        for n, v in a.get("scorers", {}).items():
            print(f"  AUC {n:6s} {v['auc']}  95% CI {v['auc_ci95']}")
    lc = rep.get("label_check")
    if lc:
        print(f"\nlabel check: {lc['n_failures']} failures, by step of episode {lc['by_step_of_episode']}, "
              f"{len(lc['translation_error_failures_above_jump_m'])} translation-error failures above {lc['jump_m']} m; "
              f"lost-only sensitivity {lc['sensitivity_lost_only']}")
    th = rep["threshold"]
    print(f"\nthreshold rule: {th['rule']}")
    print(f"own threshold {th['own_threshold']} on ORB-SLAM3 steps: {th['own_threshold_on_these']}")
    if th.get("measured"):
        print(f"ORB-SLAM3 threshold {th['threshold']} (difference {th['difference_from_own']}): {th['confusion']}; "
              f"bootstrap {th['bootstrap']}")
    else:
        print(th["reason"])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--orb", default=str(DEFAULT_ORB))
    ap.add_argument("--orb-log", default=str(DEFAULT_ORB_LOG), help="the raw collection log (speed, determinism)")
    ap.add_argument("--own", default=str(DEFAULT_OWN))
    ap.add_argument("--own-log", default=str(DEFAULT_OWN_LOG), help="another own-SLAM collection ('' for none)")
    ap.add_argument("--table", default=None, help="the table to evaluate (default: the shipped one)")
    ap.add_argument("--out-json", default=str(DEFAULT_JSON))
    ap.add_argument("--out-png", default=str(DEFAULT_PNG))
    ap.add_argument("--record-table", default=None, metavar="QTABLE.npz",
                    help="record the measured ORB-SLAM3 threshold and its provenance in this table file")
    ap.add_argument("--min-failures", type=int, default=10)
    ap.add_argument("--n-boot", type=int, default=1000)
    ap.add_argument("--no-svm", action="store_true")
    args = ap.parse_args(argv)
    from splam_filter.core.shipped import default_table

    table = QTable.load(args.table) if args.table else default_table()
    rep = build(Path(args.orb), Path(args.own), Path(args.own_log) if args.own_log else None,
                Path(args.orb_log) if args.orb_log else None, table, n_boot=args.n_boot,
                min_failures=args.min_failures, with_svm=not args.no_svm)
    print_summary(rep)
    if args.record_table:
        t = record(Path(args.record_table), rep)
        rep["recorded_in"] = {"table": _rel(Path(args.record_table)), "thresholds": t.metadata["thresholds"]}
        print(f"recorded in {args.record_table}: thresholds {t.metadata['thresholds']}")
    out = Path(args.out_json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(rep, indent=1))
    png = draw_png(rep, Path(args.out_png))
    print(f"wrote {out} and {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
