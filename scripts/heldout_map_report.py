"""Prediction quality on a map the scorers never saw: the shipped scorers on random walks in another map.

    python scripts/heldout_map_report.py [--log docs/results/transitions/map1_fast_own_s11.jsonl]
        [--own docs/results/transitions/training_fast_own_s7s8.transitions.jsonl]
        [--nbv-replay docs/results/transitions/map1_fast_own_s11.nbv_replay.jsonl]
        [--out-json docs/results/heldout_map1.json] [--out-png docs/results/heldout_map1.png] [--n-boot 1000]

The learning issue asks for each scorer's ROC AUC and its false-positive / false-negative rates at its
calibrated threshold "on held-out labelled transitions (other seeds, and a map other than ``training``)".
Everything shipped was fitted and calibrated on own-SLAM random walks in ``training``
(``docs/results/transitions/training_fast_own_s7s8.transitions.jsonl``); nothing here is fitted or tuned on
the held-out map: the scorers and their thresholds are the shipped ones, as a user gets them.

Inputs: the raw collection log of random walks in the held-out map (``scripts/collect_transitions.py --map M``;
its finished episodes are exported in memory), and for comparison the own-SLAM ``training`` transitions the
shipped artifacts did not train on (the calibration + test parts, as ``scripts/orbslam3_transfer.py`` uses
them).  ``--nbv-replay``: NBV scores of the held-out episodes (``scripts/ship_baselines.py``'s replay format,
written by ``--replay-nbv``), when present; a replay must run at the commit that collected the log (own SLAM's
episodes are reproducible from their reset seeds only with the same code).

Output (``--out-json``, + ROC curves as a PNG): counts and failure reasons; failure rate per N3D band, |dtheta|
band and direction on each map; per scorer (q = the shipped table, n3d, svm, prior = the reward prior, nbv when
replayed) the AUC with a 95 % episode-bootstrap interval, paired differences, and the confusion matrix at the
scorer's shipped threshold (fp_rate = unsafe steps accepted, fn_rate = safe steps vetoed).  Partial collections
are reported with their counts, never extrapolated.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import sys
import tempfile
from pathlib import Path
from typing import Any, Sequence

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for p in (ROOT, ROOT / "scripts"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

from orbslam3_transfer import _commit, _rel, _sha, auc_section, collection_speed, failure_table, own_held_out, usable  # noqa: E402

from splam_filter.core.qtable import QTable  # noqa: E402
from splam_filter.core.scorers import QTableScorer  # noqa: E402
from splam_filter.learning.calibration import confusion, roc_curve  # noqa: E402
from splam_filter.learning.offline import StepRecord, read_transitions, step_batch  # noqa: E402

TR = ROOT / "docs" / "results" / "transitions"
DEFAULT_LOG = TR / "map1_fast_own_s11.jsonl"
DEFAULT_OWN = TR / "training_fast_own_s7s8.transitions.jsonl"
DEFAULT_ORB = TR / "training_fast_orbslam3_s5.transitions.jsonl"


def export_log(log: Path) -> tuple[list[StepRecord], dict[str, Any]]:
    """The finished episodes of a raw collection log as transitions (in memory); a ``.transitions.jsonl`` file
    (already exported) is read as it is."""
    if Path(log).name.endswith(".transitions.jsonl"):
        recs = read_transitions(log)
        return recs, {"steps": len(recs), "already_exported": True}
    from collect_transitions import export

    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d) / "heldout.transitions.jsonl"
        counts = export(Path(log), tmp)
        recs = read_transitions(tmp) if counts["steps"] else []
    return recs, counts


def log_backend(log: Path) -> str:
    """The SLAM backend a collection log (its header) or a transitions file (its first step) was made with."""
    with open(log) as fh:
        for line in fh:
            row = json.loads(line)
            if row.get("backend") or row.get("slam"):
                return str(row.get("backend") or row.get("slam"))
            if row.get("kind") == "header":
                break
    return "own"


def shipped_scorers(backend: str = "own") -> tuple[dict[str, Any], dict[str, float], dict[str, str]]:
    """The shipped scorers, their thresholds for ``backend``, and what each one is.  The Q table carries a
    threshold measured per backend (own; ORB-SLAM3 by ``scripts/orbslam3_transfer.py``); the N3D and SVM
    baselines were calibrated with own SLAM only, so with another backend their own-SLAM thresholds are used,
    transferred (said in ``what``)."""
    from splam_filter.core.shipped import default_n3d, default_svm, default_table, default_threshold

    table = default_table()
    n3d, svm = default_n3d(), default_svm()
    scorers = {"q": QTableScorer(table), "n3d": n3d.scorer, "svm": svm.scorer,
               "prior": QTableScorer(QTable.from_reward_prior())}
    thresholds = {"q": default_threshold(backend, table), "n3d": n3d.threshold, "svm": svm.threshold}
    moved = "" if backend == "own" else " (own SLAM's threshold, transferred)"
    what = {"q": f"shipped Q table ({table.metadata.get('variant_choice', {}).get('shipped', 'table')}), "
                 f"threshold for {backend}",
            "n3d": n3d.describe() + moved, "svm": svm.describe() + moved,
            "prior": "the reward prior QTable.from_reward_prior() (no learning; AUC only)"}
    return scorers, thresholds, what


def confusions(records: Sequence[StepRecord], scorers: dict[str, Any], thresholds: dict[str, float]) -> dict:
    rs = usable(records)
    y = np.array([r.failed for r in rs], dtype=bool)
    out = {}
    for name, thr in thresholds.items():
        s = np.asarray(scorers[name].score(step_batch(rs), None), dtype=float)
        out[name] = confusion(s, y, thr).to_dict()
    return out


def nbv_section(replay: Path | None, records: Sequence[StepRecord]) -> dict[str, Any] | None:
    """AUC and confusion of the shipped NBV on replayed held-out episodes (the replay's own labels)."""
    if replay is None or not Path(replay).exists():
        return None
    from ship_baselines import _read_replay

    from splam_filter.core.shipped import default_nbv
    from splam_filter.learning.calibration import roc_auc

    allrows = _read_replay(Path(replay))
    done = {(r["seed"], r["episode"]) for r in allrows if r["kind"] == "episode"}  # a half-replayed one is left out
    rows = [r for r in allrows if r["kind"] == "step" and not r["collision"] and (r["seed"], r["episode"]) in done]
    y = np.array([bool(r["failed"]) for r in rows], dtype=bool)
    s = np.array([float(r["score"]) for r in rows], dtype=float)
    nbv = default_nbv()
    agree = sum(1 for r in rows if r.get("logged_failed") == r.get("failed"))
    # the other scorers on the SAME replayed steps (the replay covers the shortest episodes first: a subset)
    by_key = {(r.seed, r.episode, r.step): r for r in usable(records)}
    same = [by_key.get((r["seed"], r["episode"], r["step"])) for r in rows]
    same_auc = None
    if all(x is not None for x in same) and y.any() and (~y).any():
        scorers, _, _ = shipped_scorers()
        same_auc = {n: float(roc_auc(np.asarray(sc.score(step_batch(same), None), float), y)) for n, sc in scorers.items()}
        same_auc["nbv"] = float(roc_auc(s, y))
    return {"file": _rel(replay), "steps": len(rows), "failures": int(y.sum()), "auc_on_these_steps": same_auc,
            "episodes": len(done), "episodes_held_out": len({r.episode_key for r in usable(records)}),
            "labels_agreeing_with_log": agree,
            "auc": float(roc_auc(s, y)) if y.any() and (~y).any() else None,
            "threshold": nbv.threshold, "confusion": confusion(s, y, nbv.threshold).to_dict()}


def build(log: Path, own: Path, nbv_replay: Path | None, n_boot: int) -> dict[str, Any]:
    from splam_filter.demo import machine_info

    held, counts = export_log(log)
    backend = log_backend(log)
    if backend == "own":
        own_recs, own_src = own_held_out(own, None)
    else:  # the same backend's training-map steps; none of them was learned from (the table is own SLAM's)
        own_recs = read_transitions(own)
        own_src = {"file": _rel(own), "parts": "all (nothing was fitted on this backend's steps)",
                   "steps": len(usable(own_recs)), "failures": sum(r.failed for r in usable(own_recs))}
    scorers, thresholds, what = shipped_scorers(backend)
    map_name = held[0].map if held else None
    rep: dict[str, Any] = {
        "date_utc": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"), "commit": _commit(),
        "machine": machine_info(), "command": " ".join(["scripts/heldout_map_report.py", *sys.argv[1:]]),
        "question": "do the scorers fitted and calibrated in `training` predict SLAM failures on a map they never saw?",
        "backend": backend, "scorers": what, "thresholds": thresholds,
        "inputs": {"held_out_map": {"map": map_name, "file": _rel(log), "sha256_16": _sha(log), "exported": counts},
                   "training_held_out": own_src},
        "collection": collection_speed(log),
        "failure_rates": {"held_out_map": failure_table(held), "training": failure_table(own_recs)},
        "auc": {"held_out_map": auc_section(held, scorers, n_boot), "training": auc_section(own_recs, scorers, n_boot)},
        "at_shipped_threshold": {"held_out_map": confusions(held, scorers, thresholds),
                                 "training": confusions(own_recs, scorers, thresholds)},
        "nbv": nbv_section(nbv_replay, held),
        "partial": "counts are what was collected (see collection.episodes_finished); nothing is extrapolated",
    }
    rep["roc"] = {}
    for name, recs in (("held_out_map", held), ("training", own_recs)):
        rs = usable(recs)
        if any(r.failed for r in rs) and not all(r.failed for r in rs):
            y = [r.failed for r in rs]
            rep["roc"][name] = {n: roc_curve(np.asarray(s.score(step_batch(rs), None), float), y).to_dict()
                                for n, s in scorers.items()}
    return rep


def plot(rep: dict[str, Any], path: Path) -> Path:
    """ROC curves of every scorer, held-out map beside training's held-out parts (PIL: no plotting dependency)."""
    from PIL import Image, ImageDraw, ImageFont

    s, pad, top = 300, 50, 50
    W, H = 2 * (s + 2 * pad) + 40, s + top + 120
    img = Image.new("RGB", (W, H), "white")
    d = ImageDraw.Draw(img)
    font = ImageFont.load_default()
    d.text((10, 8), f"shipped scorers on a map they never saw (ROC; safe = positive) -- {rep['date_utc'][:10]}, "
                    f"commit {rep['commit']}", fill="black", font=font)
    colours = {"q": (30, 90, 200), "n3d": (230, 120, 30), "svm": (40, 150, 60), "prior": (150, 150, 150)}
    for k, key in enumerate(("held_out_map", "training")):
        x0, y0 = pad + k * (s + 2 * pad + 40), top
        d.rectangle([x0, y0, x0 + s, y0 + s], outline="black")
        d.line([x0, y0 + s, x0 + s, y0], fill=(210, 210, 210))
        fr = rep["failure_rates"][key]
        name = rep["inputs"]["held_out_map"]["map"] if key == "held_out_map" else "training (held-out parts)"
        d.text((x0, y0 - 14), f"{name}: {fr['steps']} steps, {fr['failures']} failures, {fr['episodes']} ep.",
               fill="black", font=font)
        d.text((x0 + 40, y0 + s + 6), "unsafe steps accepted (FPR)", fill="black", font=font)
        auc = rep["auc"][key].get("scorers", {})
        for j, (n, c) in enumerate(rep["roc"].get(key, {}).items()):
            pts = [(x0 + f * s, y0 + s - t * s) for f, t in zip(c["fpr_unsafe_accepted"], c["tpr_safe_accepted"])]
            d.line(pts, fill=colours.get(n, "black"), width=2)
            a = auc.get(n, {})
            ci = a.get("auc_ci95") or [float("nan")] * 2
            d.text((x0, y0 + s + 22 + 14 * j), f"{n}: AUC {a.get('auc', float('nan')):.3f} [{ci[0]:.2f}, {ci[1]:.2f}]",
                   fill=colours.get(n, "black"), font=font)
    path.parent.mkdir(parents=True, exist_ok=True)
    img.save(path)
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--log", default=str(DEFAULT_LOG))
    ap.add_argument("--own", default=None, help="the training-map steps to compare with (default: own SLAM's held-out "
                    "parts; for an ORB-SLAM3 log, the ORB-SLAM3 training-map collection)")
    ap.add_argument("--nbv-replay", default=None, help="default: next to --log, .nbv_replay.jsonl, if present")
    ap.add_argument("--out-json", default=None)
    ap.add_argument("--out-png", default=None)
    ap.add_argument("--n-boot", type=int, default=1000)
    ap.add_argument("--replay-nbv", type=float, default=0.0, metavar="MINUTES",
                    help="first replay (resumably) up to MINUTES of held-out episodes for NBV scores; run it at the "
                         "commit that collected --log")
    a = ap.parse_args(argv)
    log = Path(a.log)
    stem = log.name.replace(".transitions.jsonl", "").replace(".jsonl", "")
    nbv = Path(a.nbv_replay) if a.nbv_replay else log.with_name(stem + ".nbv_replay.jsonl")
    map_name = stem.split("_")[0]
    backend = log_backend(log)
    own = Path(a.own) if a.own else (DEFAULT_OWN if backend == "own" else DEFAULT_ORB)
    out_json = Path(a.out_json or ROOT / "docs" / "results" / (
        f"heldout_{map_name}.json" if backend == "own" else f"heldout_{map_name}_{backend}.json"))
    out_png = Path(a.out_png or out_json.with_suffix(".png"))
    if a.replay_nbv > 0:
        from ship_baselines import replay_nbv

        from splam_filter.learning.offline import episodes

        held, _ = export_log(log)
        replay_nbv(episodes(usable(held)), held, nbv, log, a.replay_nbv)
    rep = build(log, own, nbv if nbv.exists() else None, a.n_boot)
    out_json.write_text(json.dumps(rep, indent=1) + "\n")
    plot(rep, out_png)
    h = rep["failure_rates"]["held_out_map"]
    print(f"{rep['inputs']['held_out_map']['map']}: {h['steps']} steps, {h['failures']} failures, "
          f"{h['episodes']} episodes")
    for key in ("held_out_map", "training"):
        sc = rep["auc"][key].get("scorers", {})
        conf = rep["at_shipped_threshold"][key]
        line = ", ".join(f"{n} AUC {v['auc']:.3f}" + (f" (fp {conf[n]['fp_rate']:.2f} fn {conf[n]['fn_rate']:.2f})"
                                                      if n in conf and conf[n]['fp_rate'] is not None else "")
                         for n, v in sc.items() if v.get("auc") is not None)
        print(f"  {key}: {line}")
    print(f"wrote {_rel(out_json)} and {_rel(out_png)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
