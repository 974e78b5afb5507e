"""Top-down pictures of maps (pillow): walls coloured by texture class, boxes, tasks, metre ticks."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from splam_filter.core.errors import InvalidInputError
from splam_filter.core.robot import ROBOT_RADIUS_M
from splam_filter.sim.mapspec import MapSpec, Texture

#: fill colours (RGB) per texture class
TEXTURE_COLOURS = {
    "rich": (46, 160, 67),
    "sparse": (240, 140, 30),
    "plain": (140, 140, 140),
    "image": (50, 110, 220),
}
_BOX_ALPHA = 0.55  # boxes are drawn as a lighter tint of their texture colour
_TASK_COLOURS = [(200, 30, 30), (120, 40, 180), (0, 130, 150), (170, 90, 0), (40, 40, 160), (150, 0, 90), (60, 110, 30)]
_BG = (255, 255, 255)
_FLOOR = (248, 246, 240)


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # very old pillow without scalable default font
        return ImageFont.load_default()


def _tint(rgb: tuple[int, int, int], a: float) -> tuple[int, int, int]:
    return tuple(int(round(255 - a * (255 - c))) for c in rgb)  # type: ignore[return-value]


def _colour(t: Texture) -> tuple[int, int, int]:
    return TEXTURE_COLOURS.get(t.kind, TEXTURE_COLOURS["image"])


@dataclass(frozen=True)
class PathOverlay:
    """A trajectory drawn over a map: ``xy`` (N, 2) metres, its legend ``label``, an RGB ``colour``, and an optional
    ``mark`` (x, y) drawn as a cross (e.g. where SLAM failed)."""

    label: str
    xy: Any
    colour: tuple[int, int, int] = (200, 30, 30)
    mark: tuple[float, float] | None = None


def draw_map_png(spec: MapSpec, path: str | os.PathLike, px_per_m: float = 40,
                 paths: Sequence[PathOverlay] = (), title: str | None = None) -> Path:
    """Draw ``spec`` top-down into a PNG at ``path`` (folders are created); returns the path.

    North (+y) is up.  Walls are filled rectangles coloured by texture class,
    boxes lighter tints, each task's start an arrow along its yaw (with the
    robot disc) and its goal a circle of the goal tolerance; ticks every metre
    (labelled every 1 m, or 2 m on maps over 12 m).  ``paths``: trajectories drawn
    on top, listed in the legend; ``title`` replaces the map's description line.
    """
    from PIL import Image, ImageDraw

    if not (isinstance(px_per_m, (int, float)) and math.isfinite(px_per_m) and 5 <= px_per_m <= 400):
        raise InvalidInputError(f"px_per_m must be a number in [5, 400], got {px_per_m!r}")
    s = float(px_per_m)
    margin_l, margin_b, margin_t = 48, 40, 56
    legend_w = 230
    W = int(math.ceil(spec.size_x_m * s)) + margin_l + 20 + legend_w
    H = int(math.ceil(spec.size_y_m * s)) + margin_t + margin_b
    img = Image.new("RGB", (W, H), _BG)
    dr = ImageDraw.Draw(img)
    f_small, f_mid, f_big = _font(12), _font(14), _font(18)

    def px(x: float, y: float) -> tuple[float, float]:
        return (margin_l + x * s, margin_t + (spec.size_y_m - y) * s)

    # world rectangle and metre grid
    dr.rectangle([px(0, spec.size_y_m), px(spec.size_x_m, 0)], fill=_FLOOR, outline=(0, 0, 0))
    label_every = 1 if max(spec.size_x_m, spec.size_y_m) <= 12 else 2
    for i in range(int(math.floor(spec.size_x_m)) + 1):
        x0, y0 = px(i, 0)
        dr.line([px(i, 0), px(i, spec.size_y_m)], fill=(228, 228, 228))
        dr.line([(x0, y0), (x0, y0 + 5)], fill=(0, 0, 0))
        if i % label_every == 0:
            dr.text((x0, y0 + 7), str(i), fill=(0, 0, 0), font=f_small, anchor="ma")
    for j in range(int(math.floor(spec.size_y_m)) + 1):
        x0, y0 = px(0, j)
        dr.line([px(0, j), px(spec.size_x_m, j)], fill=(228, 228, 228))
        dr.line([(x0 - 5, y0), (x0, y0)], fill=(0, 0, 0))
        if j % label_every == 0:
            dr.text((x0 - 8, y0), str(j), fill=(0, 0, 0), font=f_small, anchor="rm")
    dr.text((margin_l + spec.size_x_m * s / 2, H - 14), "x [m]", fill=(0, 0, 0), font=f_small, anchor="mm")
    dr.text((12, margin_t + spec.size_y_m * s / 2), "y", fill=(0, 0, 0), font=f_small, anchor="mm")

    def rect(cx: float, cy: float, hx: float, hy: float, yaw: float) -> list[tuple[float, float]]:
        c, sn = math.cos(yaw), math.sin(yaw)
        return [px(cx + c * u * hx - sn * v * hy, cy + sn * u * hx + c * v * hy) for u, v in ((1, 1), (-1, 1), (-1, -1), (1, -1))]

    for b in spec.boxes:
        dr.polygon(rect(*b.footprint()), fill=_tint(_colour(b.texture), _BOX_ALPHA), outline=_colour(b.texture))
    for w in spec.walls:
        dr.polygon(rect(*w.footprint()), fill=_colour(w.texture), outline=(30, 30, 30))
    for li in spec.lights:
        x, y = px(li.x, li.y)
        dr.text((x, y), "*", fill=(200, 170, 0), font=f_mid, anchor="mm")

    # tasks
    r_robot = float(spec.metadata.get("robot_radius_m", ROBOT_RADIUS_M))
    for k, t in enumerate(spec.tasks):
        col = _TASK_COLOURS[k % len(_TASK_COLOURS)]
        gx, gy = px(t.goal_x, t.goal_y)
        rt = t.goal_tolerance_m * s
        dr.ellipse([gx - rt, gy - rt, gx + rt, gy + rt], outline=col, width=2)
        dr.line([(gx - 3, gy), (gx + 3, gy)], fill=col)
        dr.line([(gx, gy - 3), (gx, gy + 3)], fill=col)
        sx, sy = px(t.start_x, t.start_y)
        rr = r_robot * s
        dr.ellipse([sx - rr, sy - rr, sx + rr, sy + rr], outline=col, width=1)
        L = max(0.6, 2.5 * r_robot)
        ex, ey = px(t.start_x + L * math.cos(t.start_yaw_rad), t.start_y + L * math.sin(t.start_yaw_rad))
        dr.line([(sx, sy), (ex, ey)], fill=col, width=3)
        a = math.atan2(ey - sy, ex - sx)
        head = 9
        for da in (2.6, -2.6):
            dr.line([(ex, ey), (ex + head * math.cos(a + da), ey + head * math.sin(a + da))], fill=col, width=3)
        dr.text((sx + rr + 2, sy + rr + 2), f"S:{t.name}", fill=col, font=f_small, anchor="la")
        dr.text((gx + rt + 2, gy - rt - 2), f"G:{t.name}", fill=col, font=f_small, anchor="ld")

    for ov in paths:
        xy = np.asarray(ov.xy, dtype=float).reshape(-1, 2)
        if not np.all(np.isfinite(xy)):
            raise InvalidInputError(f"path {ov.label!r}: the points must be finite")
        if len(xy) >= 2:
            dr.line([px(float(x), float(y)) for x, y in xy], fill=ov.colour, width=2)
        if ov.mark is not None:
            mx, my = px(*ov.mark)
            for d in ((-6, -6, 6, 6), (-6, 6, 6, -6)):
                dr.line([(mx + d[0], my + d[1]), (mx + d[2], my + d[3])], fill=ov.colour, width=3)

    # title and legend
    dr.text((margin_l, 10), f"{spec.name}  ({spec.size_x_m:g} m x {spec.size_y_m:g} m)", fill=(0, 0, 0), font=f_big)
    if title or spec.description:
        dr.text((margin_l, 32), (title or spec.description)[:110], fill=(60, 60, 60), font=f_small)
    lx = margin_l + spec.size_x_m * s + 20
    ly = margin_t
    dr.text((lx, ly), "walls (texture)", fill=(0, 0, 0), font=f_mid)
    ly += 22
    for kind, col in TEXTURE_COLOURS.items():
        dr.rectangle([lx, ly, lx + 26, ly + 10], fill=col, outline=(30, 30, 30))
        dr.text((lx + 34, ly + 5), kind, fill=(0, 0, 0), font=f_small, anchor="lm")
        ly += 18
    dr.rectangle([lx, ly, lx + 26, ly + 10], fill=_tint(TEXTURE_COLOURS["rich"], _BOX_ALPHA), outline=TEXTURE_COLOURS["rich"])
    dr.text((lx + 34, ly + 5), "box (tint = texture)", fill=(0, 0, 0), font=f_small, anchor="lm")
    ly += 18
    dr.text((lx + 13, ly + 5), "*", fill=(200, 170, 0), font=f_mid, anchor="mm")
    dr.text((lx + 34, ly + 5), "light", fill=(0, 0, 0), font=f_small, anchor="lm")
    ly += 26
    dr.text((lx, ly), "tasks: S arrow = start yaw,", fill=(0, 0, 0), font=f_small)
    ly += 15
    dr.text((lx, ly), f"disc = robot r {r_robot:g} m; G circle = tol.", fill=(0, 0, 0), font=f_small)
    ly += 20
    for k, t in enumerate(spec.tasks):
        col = _TASK_COLOURS[k % len(_TASK_COLOURS)]
        dr.text((lx, ly), f"{t.name}", fill=col, font=f_small)
        ly += 15
    if paths:
        ly += 10
        dr.text((lx, ly), "trajectories (x: SLAM failed)", fill=(0, 0, 0), font=f_mid)
        ly += 20
        for ov in paths:
            dr.line([(lx, ly + 5), (lx + 26, ly + 5)], fill=ov.colour, width=3)
            dr.text((lx + 34, ly + 5), ov.label[:30], fill=(0, 0, 0), font=f_small, anchor="lm")
            ly += 18
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    img.save(out)
    return out
