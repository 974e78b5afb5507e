"""The table the paper's Algorithm 1 learned online (``splam-filter train``) beside the shipped, offline-learned one,
on labelled steps neither learned from.

    python scripts/online_table_report.py --table docs/results/train_online/qtable.npz \
        [--out-json docs/results/train_online/heldout.json] [--n-boot 1000]

Held-out sets (none is in the online table's training, whose episodes are ``StepEnv`` episodes seeded from the
training seed; the collections use seeds 5, 7, 8 and 11):

* ``training``, own SLAM: the calibration + test parts of ``training_fast_own_s7s8`` (the shipped table's own
  held-out parts; its threshold was chosen on the calibration part);
* ``map1``, own SLAM: every finished episode of ``map1_fast_own_s11.jsonl`` (a map no table saw);
* ``training``, ORB-SLAM3: ``training_fast_orbslam3_s5`` (the shipped table never saw ORB-SLAM3).

Scorers: ``online`` (the table as trained), ``online[monotone]`` (its visit-weighted monotone projection,
:mod:`splam_filter.learning.smoothing`), ``shipped`` (the default table), ``n3d`` (the N3D threshold), ``prior``
(the reward prior, nothing learned).  Per set: ROC AUC with a 95 % episode-bootstrap interval and the paired
differences; the online tables' thresholds chosen by the shipped rule on the ``training`` calibration part, with
their confusion on the test part and on ``map1``; the table's coverage (cells updated).  Partial data are
reported with their counts; nothing is extrapolated.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
for p in (ROOT, ROOT / "scripts"):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))

from heldout_map_report import export_log  # noqa: E402
from orbslam3_transfer import SPLIT_FRACTIONS, SPLIT_SEED, _commit, _rel, _sha, auc_section, usable  # noqa: E402

from splam_filter.core.qtable import QTable  # noqa: E402
from splam_filter.core.scorers import QTableScorer  # noqa: E402
from splam_filter.learning.calibration import ThresholdRule, choose_threshold, confusion  # noqa: E402
from splam_filter.learning.offline import read_transitions, split_episodes, step_batch  # noqa: E402
from splam_filter.learning.smoothing import monotone_projection  # noqa: E402

TR = ROOT / "docs" / "results" / "transitions"
OWN = TR / "training_fast_own_s7s8.transitions.jsonl"
MAP1 = TR / "map1_fast_own_s11.jsonl"
ORB = TR / "training_fast_orbslam3_s5.transitions.jsonl"


def scorers_for(table: QTable) -> tuple[dict[str, Any], dict[str, str]]:
    from splam_filter.core.shipped import default_n3d, default_table

    shipped = default_table()
    n3d = default_n3d()
    sc = {"online": QTableScorer(table), "online[monotone]": QTableScorer(monotone_projection(table)),
          "shipped": QTableScorer(shipped), "n3d": n3d.scorer, "prior": QTableScorer(QTable.from_reward_prior())}
    what = {"online": f"the table under test ({table.provenance[:120]})",
            "online[monotone]": "its visit-weighted monotone projection",
            "shipped": "splam_filter.core.shipped.default_table()", "n3d": n3d.describe(),
            "prior": "QTable.from_reward_prior() (nothing learned)"}
    return sc, what


def coverage(table: QTable) -> dict[str, Any]:
    v = table.visits
    if v is None:
        return {"visits": None}
    v = np.asarray(v)
    return {"cells": int(v.size), "cells_updated": int((v > 0).sum()), "updates": int(v.sum()),
            "per_direction_updated": [int((v[:, d, :] > 0).sum()) for d in range(v.shape[1])],
            "median_updates_of_updated_cells": float(np.median(v[v > 0])) if (v > 0).any() else 0.0}


def build(table_path: Path, n_boot: int) -> dict[str, Any]:
    from splam_filter.demo import machine_info

    table = QTable.load(table_path)
    sc, what = scorers_for(table)
    own = read_transitions(OWN)
    _train, calib, test = split_episodes(own, SPLIT_FRACTIONS, seed=SPLIT_SEED)
    sets: dict[str, list] = {"training_own_heldout": list(calib) + list(test)}
    inputs: dict[str, Any] = {"training_own_heldout": {"file": _rel(OWN), "sha256_16": _sha(OWN),
                                                       "parts": "calibration + test (seed 0, 0.6/0.2/0.2)"}}
    if MAP1.exists():
        sets["map1_own"], counts = export_log(MAP1)
        inputs["map1_own"] = {"file": _rel(MAP1), "sha256_16": _sha(MAP1), "exported": counts}
    if ORB.exists():
        sets["training_orbslam3"] = read_transitions(ORB)
        inputs["training_orbslam3"] = {"file": _rel(ORB), "sha256_16": _sha(ORB)}
    rule = ThresholdRule()
    cal = usable(calib)
    y_cal = np.array([r.failed for r in cal], dtype=bool)
    thresholds = {}
    for name in ("online", "online[monotone]"):
        s = np.asarray(sc[name].score(step_batch(cal), None), dtype=float)
        thresholds[name] = float(choose_threshold(s, y_cal, rule).threshold)
    from splam_filter.core.shipped import default_n3d, default_threshold

    thresholds["shipped"] = float(default_threshold("own"))
    thresholds["n3d"] = float(default_n3d().threshold)
    at_threshold: dict[str, Any] = {}
    for key, recs in (("training_own_test", list(test)), ("map1_own", sets.get("map1_own", []))):
        rs = usable(recs)
        if not rs:
            continue
        y = np.array([r.failed for r in rs], dtype=bool)
        at_threshold[key] = {n: confusion(np.asarray(sc[n].score(step_batch(rs), None), float), y, t).to_dict()
                             for n, t in thresholds.items()}
    meta = table.metadata
    return {
        "date_utc": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"), "commit": _commit(),
        "machine": machine_info(), "command": " ".join(["scripts/online_table_report.py", *sys.argv[1:]]),
        "table": {"file": _rel(table_path), "sha256_16": _sha(table_path), "provenance": table.provenance,
                  "episodes": meta.get("episodes"), "policy": meta.get("policy"), "schedule": meta.get("schedule"),
                  "seed": meta.get("seed"), "git_commit": meta.get("git_commit")},
        "coverage": coverage(table), "scorers": what, "inputs": inputs,
        "thresholds": thresholds, "threshold_rule": rule.describe() + " (online tables: on the training calibration part)",
        "auc": {k: auc_section(v, sc, n_boot) for k, v in sets.items()},
        "at_threshold": at_threshold,
        "partial": "counts are what was collected and trained; nothing is extrapolated",
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--table", required=True)
    ap.add_argument("--out-json", default=None, help="default: heldout.json beside the table")
    ap.add_argument("--n-boot", type=int, default=1000)
    args = ap.parse_args(argv)
    table_path = Path(args.table)
    rep = build(table_path, args.n_boot)
    out = Path(args.out_json) if args.out_json else table_path.with_name("heldout.json")
    out.write_text(json.dumps(rep, indent=2, default=str))
    for k, a in rep["auc"].items():
        if "scorers" in a:
            print(f"{k}: {a['steps']} steps, {a['failures']} failures: " + ", ".join(
                f"{n} {v['auc']:.3f} [{v['auc_ci95'][0]:.2f}, {v['auc_ci95'][1]:.2f}]" for n, v in a["scorers"].items()))
    print(f"coverage {rep['coverage']}; thresholds {rep['thresholds']}; wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
