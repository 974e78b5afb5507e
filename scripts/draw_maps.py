"""Regenerate docs/maps/<name>.png (top-down pictures) for every built-in map.

Usage: python scripts/draw_maps.py [--px-per-m 40] [--out docs/maps]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from splam_filter.sim.maps import list_maps, load_map
from splam_filter.sim.topdown import draw_map_png


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--px-per-m", type=float, default=40.0, help="pixels per metre (default 40)")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parents[1] / "docs" / "maps")
    args = ap.parse_args(argv)
    for name in list_maps():
        spec = load_map(name)
        # 20 m maps at 40 px/m would be 800 px wide already; keep pictures under ~1000 px
        scale = min(args.px_per_m, 800.0 / max(spec.size_x_m, spec.size_y_m))
        path = draw_map_png(spec, args.out / f"{name}.png", px_per_m=scale)
        print(f"{name}: {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
