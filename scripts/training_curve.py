"""The paper's training figure: mean steps until SLAM failure per exploitation level, from a training log.

    python scripts/training_curve.py runs/train/train_log.json [--out-json docs/results/training_curve.json]
        [--out-png docs/results/training_curve.png]

Reads the per-episode records ``splam-filter train`` (or ``TrainResult.save``) writes.  Per level (the
random phase, then epsilon = 0.1 ... 0.9): episodes, mean and standard deviation of the steps per
episode, how many ended by SLAM failure and the mean steps of those ("steps till SLAM failure"); a capped
episode counts with its cap (it survived at least that long).  Also wall time and steps per second.
Nothing is hard-coded: every number comes from the log.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def curve(log: dict[str, Any]) -> dict[str, Any]:
    eps = log.get("episodes") or []
    if not eps:
        raise SystemExit("training_curve: the log has no episodes")
    levels: dict[str, list[dict]] = {}
    for e in eps:
        key = "random" if e.get("epsilon") is None else f"{float(e['epsilon']):.1f}"
        levels.setdefault(key, []).append(e)
    rows = []
    for key, es in levels.items():
        steps = np.array([e["steps"] for e in es], dtype=float)
        failed = [e["steps"] for e in es if e.get("termination") == "slam_failure"]
        rows.append({"level": key, "episodes": len(es), "steps_mean": float(steps.mean()),
                     "steps_std": float(steps.std()), "slam_failures": len(failed),
                     "steps_to_failure_mean": float(np.mean(failed)) if failed else None,
                     "capped": sum(1 for e in es if e.get("truncation") == "max_steps")})
    wall = float(sum(e.get("wall_s", 0.0) for e in eps))
    total_steps = int(sum(e["steps"] for e in eps))
    return {"episodes": len(eps), "steps": total_steps, "episode_wall_s_sum": wall,
            "run_wall_s": log.get("wall_s_total") or log.get("wall_s"), "workers": log.get("workers"),
            "steps_per_s": (total_steps / (log.get("wall_s_total") or log["wall_s"])
                            if (log.get("wall_s_total") or log.get("wall_s")) else None), "levels": rows}


def draw_png(c: dict[str, Any], path: Path) -> Path:
    from PIL import Image, ImageDraw, ImageFont

    font = ImageFont.load_default()
    rows = c["levels"]
    W, H, pad = 80 + 50 * len(rows), 300, 40
    img = Image.new("RGB", (W, H), "white")
    d = ImageDraw.Draw(img)
    top = max(r["steps_mean"] + r["steps_std"] for r in rows) or 1.0
    y = lambda v: H - pad - (H - 2 * pad) * v / top  # noqa: E731
    d.text((8, 8), f"mean steps per episode (+- std) per exploitation level; max {top:.1f}", fill="black", font=font)
    d.line([(pad, H - pad), (W - 10, H - pad)], fill="black")
    for i, r in enumerate(rows):
        x = pad + 20 + 50 * i
        d.rectangle([x - 12, y(r["steps_mean"]), x + 12, H - pad], fill=(70, 110, 200))
        d.line([(x, y(r["steps_mean"] - r["steps_std"])), (x, y(r["steps_mean"] + r["steps_std"]))], fill="black")
        d.text((x - 14, H - pad + 6), r["level"][:6], fill="black", font=font)
    path.parent.mkdir(parents=True, exist_ok=True)
    img.save(path)
    return path


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", help="train_log.json")
    ap.add_argument("--out-json", default=str(ROOT / "docs" / "results" / "training_curve.json"))
    ap.add_argument("--out-png", default=str(ROOT / "docs" / "results" / "training_curve.png"))
    args = ap.parse_args(argv)
    c = curve(json.loads(Path(args.log).read_text()))
    print(f"{c['episodes']} episodes, {c['steps']} steps" +
          (f", {c['steps_per_s']:.2f} steps/s over {c['run_wall_s']:.0f} s" if c["steps_per_s"] else ""))
    print(f"{'level':>7s} {'episodes':>8s} {'steps':>12s} {'failures':>8s} {'to failure':>10s}")
    for r in c["levels"]:
        tf = "-" if r["steps_to_failure_mean"] is None else f"{r['steps_to_failure_mean']:.1f}"
        print(f"{r['level']:>7s} {r['episodes']:8d} {r['steps_mean']:6.1f} +-{r['steps_std']:4.1f} "
              f"{r['slam_failures']:8d} {tf:>10s}")
    out = Path(args.out_json)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(c, indent=1))
    print(f"wrote {out} and {draw_png(c, Path(args.out_png))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
