"""Run every benchmark in this folder, one after the other (run on a quiet machine).

    python benchmarks/run_all.py [--skip closed_loop,rrt]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--skip", default="", help="comma-separated areas to skip (e.g. rrt,closed_loop)")
    args = ap.parse_args()
    skip = {s for s in args.skip.split(",") if s}
    failed = []
    for script in sorted(HERE.glob("bench_*.py")):
        area = script.stem[len("bench_"):]
        if area in skip:
            continue
        t0 = time.perf_counter()
        print(f"== {script.name}", flush=True)
        r = subprocess.run([sys.executable, str(script)])
        print(f"== {script.name}: exit {r.returncode} in {time.perf_counter() - t0:.0f} s", flush=True)
        if r.returncode:
            failed.append(script.name)
    if failed:
        print("failed: " + ", ".join(failed), file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
