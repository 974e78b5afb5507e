"""How many random start poses (and SLAM manoeuvres) a StepEnv reset needs, with the texture-facing start sampling
(the default) and with a uniform yaw, from the same seeds.  Writes docs/results/start_sampling.json.

    python scripts/start_sampling_check.py [--seeds 20] [--map training] [--backend own]

Per reset: ``start_samples`` (start poses tried until SLAM initialised), ``init_attempts`` (manoeuvres in all) and
the wall time of the reset.  The two arms draw from the same seeds, but different starts (the texture rule redraws).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("OMP_NUM_THREADS", "1")

from splam_filter.demo import machine_info  # noqa: E402
from splam_filter.learning.env import StepEnv, StepEnvConfig  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--map", default="training")
    ap.add_argument("--backend", default="own")
    ap.add_argument("--out", default=str(REPO / "docs" / "results" / "start_sampling.json"))
    args = ap.parse_args()
    res = {"command": " ".join(sys.argv), "machine": machine_info(), "map": args.map, "backend": args.backend,
           "arms": {}}
    for arm, kw in (("textured", {}), ("uniform", {"start_view_max_plain": None})):
        rows = []
        with StepEnv(StepEnvConfig(map=args.map, backend=args.backend, **kw)) as env:
            for seed in range(args.seeds):
                t0 = time.perf_counter()
                _, info = env.reset(seed=seed)
                rows.append({"seed": seed, "start_samples": info["start_samples"],
                             "init_attempts": info["init_attempts"], "wall_s": round(time.perf_counter() - t0, 2)})
                print(arm, rows[-1], flush=True)
        n = len(rows)
        res["arms"][arm] = {
            "resets": n, "start_samples": sum(r["start_samples"] for r in rows),
            "first_start_initialised": sum(r["start_samples"] == 1 for r in rows),
            "init_attempts": sum(r["init_attempts"] for r in rows),
            "wall_s": round(sum(r["wall_s"] for r in rows), 1), "rows": rows}
        a = res["arms"][arm]
        print(f"{arm}: {n} resets, {a['start_samples']} start poses ({a['first_start_initialised']} initialised at the "
              f"first), {a['init_attempts']} manoeuvres, {a['wall_s']} s", flush=True)
    Path(args.out).write_text(json.dumps(res, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
