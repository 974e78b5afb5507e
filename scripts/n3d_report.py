"""How good is the N3D prediction, and what does it look like at the training profile?  (Issue 8, section 2.)

    python scripts/n3d_report.py docs/results/transitions/training_fast_own_s1.jsonl \
        [--out docs/results/n3d_report.json]

Reads a collection log of ``scripts/collect_transitions.py`` (the rich log, not the exported transitions) and
reports, over its executed steps:

* the distribution of the predicted N3D of the executed action (and of all 82 actions at each state): median,
  10th / 90th percentiles, the share above the paper's 600-point cap -- to choose the bins for the profile;
* the viewing-ray rule (``N3DConfig.max_view_angle_deg = 60``): on how many steps and actions it changes the
  prediction, and by how much;
* the prediction against the overlap SLAM actually achieved: the map points tracked in the step's last frame that
  were tracked in its first frame (own SLAM's point ids; steps that lost track or changed map have no overlap) --
  Pearson and Spearman correlation, the median ratio overlap / predicted, and the median relative error.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def _ranks(x: np.ndarray) -> np.ndarray:
    order = np.argsort(x, kind="mergesort")
    r = np.empty(len(x))
    r[order] = np.arange(len(x))
    # average ranks of ties
    _, inv, counts = np.unique(x, return_inverse=True, return_counts=True)
    sums = np.bincount(inv, weights=r)
    return (sums / counts)[inv]


def pct(x, q) -> float | None:
    return float(np.percentile(x, q)) if len(x) else None


def report(path: Path) -> dict:
    rows = [json.loads(x) for x in path.read_text().splitlines() if x.strip()]
    done = {r["episode"] for r in rows if r.get("kind") == "episode"}
    steps = [r for r in rows if r.get("kind") == "step" and r["episode"] in done]
    header = next(r for r in rows if r.get("kind") == "header")
    n3d = np.array([r["n3d"] for r in steps], float)
    ray = np.array([r["n3d_ray60"] for r in steps], float)
    all_n3d = np.concatenate([np.array(r["n3d_all"], float)[np.array([c == "1" for c in r["valid"]])] for r in steps])
    all_ray = np.concatenate([np.array(r["n3d_ray60_all"], float)[np.array([c == "1" for c in r["valid"]])]
                              for r in steps])
    ov = [(r["n3d"], r["overlap"]) for r in steps if r.get("overlap") is not None and r["n3d"] > 0]
    p = np.array([a for a, _ in ov], float)
    o = np.array([b for _, b in ov], float)
    out = {
        "input": str(path), "map": header["map"], "profile": header["profile"], "backend": header["backend"],
        "machine": header.get("machine"), "steps": len(steps), "episodes": len(done),
        "predicted_n3d_executed": {"median": pct(n3d, 50), "p10": pct(n3d, 10), "p90": pct(n3d, 90),
                                   "share_above_600": float(np.mean(n3d > 600)) if len(n3d) else None},
        "predicted_n3d_all_valid_actions": {"n": int(all_n3d.size), "median": pct(all_n3d, 50),
                                            "p10": pct(all_n3d, 10), "p90": pct(all_n3d, 90),
                                            "share_above_600": float(np.mean(all_n3d > 600)) if all_n3d.size else None},
        "viewing_ray_rule_60deg": {
            "steps_changed": int(np.sum(ray != n3d)), "actions_changed": int(np.sum(all_ray != all_n3d)),
            "actions": int(all_n3d.size), "max_points_removed": float(np.max(all_n3d - all_ray)) if all_n3d.size else None,
        },
        "overlap": None,
    }
    if len(p) >= 3:
        out["overlap"] = {
            "steps": int(len(p)), "pearson": float(np.corrcoef(p, o)[0, 1]),
            "spearman": float(np.corrcoef(_ranks(p), _ranks(o))[0, 1]),
            "median_overlap": float(np.median(o)), "median_ratio_overlap_over_predicted": float(np.median(o / p)),
            "median_relative_error": float(np.median(np.abs(o - p) / p)),
            "definition": "map points tracked in the step's last frame that were tracked in its first frame (own SLAM ids)",
        }
    # the border rule (logs from 2026-12-25 on): the same comparison with the ORB detection border left out
    ob = [(r["n3d_border31"], r["overlap"]) for r in steps
          if r.get("n3d_border31") is not None and r.get("overlap") is not None and r["n3d_border31"] > 0]
    if len(ob) >= 3:
        pb = np.array([a for a, _ in ob], float)
        obv = np.array([b for _, b in ob], float)
        out["overlap_border31"] = {
            "steps": int(len(pb)), "pearson": float(np.corrcoef(pb, obv)[0, 1]),
            "spearman": float(np.corrcoef(_ranks(pb), _ranks(obv))[0, 1]),
            "median_ratio_overlap_over_predicted": float(np.median(obv / pb)),
            "median_relative_error": float(np.median(np.abs(obv - pb) / pb)),
            "definition": "as overlap, predicted with N3DConfig(margin_px=31): OpenCV ORB's edgeThreshold",
        }
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("log")
    ap.add_argument("--out", default=str(REPO / "docs" / "results" / "n3d_report.json"))
    args = ap.parse_args()
    rep = report(Path(args.log))
    Path(args.out).write_text(json.dumps(rep, indent=1))
    print(json.dumps({k: v for k, v in rep.items() if k != "machine"}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
