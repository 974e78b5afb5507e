"""The paper's "steps till SLAM failure" experiment (Fig. 5) -- now ``splam-filter eval steps``; this is a thin wrapper.

    python scripts/steps_till_failure.py [--episodes 10] [--max-steps 30] [--seed 2] [--scorers naive,n3d,svm,nbv,q]
        [--table QTABLE.npz] [--n3d-threshold T] [--backend own] [--out DIR] [--max-minutes M]

is ``splam-filter eval steps --runs 10 --max-steps 30 --seed 2 --scorer ... [--table ...] [--threshold n3d=T]
[--slam own] --out DIR [--max-minutes M]`` (:mod:`splam_filter.experiments.steps`: the shipped Q table, SVM and
NBV calibration and their calibrated thresholds by default; ``OUT/config.json`` + ``OUT/runs.jsonl``,
resumable; ``splam-filter report OUT`` renders the table and the bar chart).  The default ``--out`` is
``docs/results/steps_till_failure``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def translate(argv: list[str] | None = None) -> list[str]:
    """The ``splam-filter`` arguments of this script's arguments."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=None)
    ap.add_argument("--max-steps", type=int, default=None)
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--scorers", default=None)
    ap.add_argument("--table", default=None)
    ap.add_argument("--n3d-threshold", type=float, default=None)
    ap.add_argument("--backend", default=None)
    ap.add_argument("--out", default=str(REPO / "docs" / "results" / "steps_till_failure"))
    ap.add_argument("--max-minutes", type=float, default=None)
    a = ap.parse_args(argv)
    out = ["eval", "steps", "--out", a.out]
    for flag, v in (("--runs", a.episodes), ("--max-steps", a.max_steps), ("--seed", a.seed), ("--scorer", a.scorers),
                    ("--table", a.table), ("--slam", a.backend), ("--max-minutes", a.max_minutes)):
        if v is not None:
            out += [flag, str(v)]
    if a.n3d_threshold is not None:
        out += ["--threshold", f"n3d={a.n3d_threshold}"]
    return out


def main(argv: list[str] | None = None) -> int:
    from splam_filter.cli import main as cli_main

    return cli_main(translate(argv))


if __name__ == "__main__":
    sys.exit(main())
