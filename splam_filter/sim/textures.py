"""Deterministic procedural textures for the simulated world.

Every surface of a map gets its own texture image generated from its own
seed, sized from the surface's metric size, and stretched exactly once over
the surface (never tiled): feature-based SLAM must never see the same patch
twice, or it mismatches and relocalises in the wrong place.

Kinds (see :data:`splam_filter.sim.mapspec.TEXTURE_CLASSES`):

* ``rich``: dense, high-contrast, non-repetitive structure at many scales
  (two crossing patterns of narrow iso-bands of multi-scale noise, so every
  crossing is a corner, then ellipses, convex polygons, lines and rings with
  random colours, sizes log-uniform from 3 px to 80 px), lightly blurred so
  it does not alias when minified.  ORB finds hundreds of well-spread
  corners in it.
* ``sparse``: a uniform colour with scattered small features (about 60
  per megapixel, at least 6; radius 4-30 px).
* ``plain``: a uniform colour with very faint low-frequency shading
  (amplitude ~1.5 grey levels): practically featureless.
* ``image``: an image file (anything cv2 reads), resized to the requested size.

Numpy + cv2 only.  ``make_texture(kind, seed, w, h)`` is deterministic for
given arguments and takes a few milliseconds for a wall-sized texture.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np

from splam_filter.core.errors import InvalidInputError

#: texture kinds :func:`make_texture` understands
TEXTURE_KINDS = ("rich", "sparse", "plain", "image")

#: hard cap on either side of a generated texture (memory and GL limits)
MAX_TEXTURE_SIDE_PX = 8192


def make_texture(
    kind: str,
    seed: int,
    width_px: int,
    height_px: int,
    image_path: str | Path | None = None,
) -> np.ndarray:
    """A (height_px, width_px, 3) uint8 RGB texture.

    ``seed`` selects the pattern (different seeds give uncorrelated
    patterns); ``image_path`` is required for ``kind="image"`` only.
    """
    if kind not in TEXTURE_KINDS:
        raise InvalidInputError(f"unknown texture kind {kind!r}; use one of {TEXTURE_KINDS}")
    w, h = int(width_px), int(height_px)
    if not (1 <= w <= MAX_TEXTURE_SIDE_PX and 1 <= h <= MAX_TEXTURE_SIDE_PX):
        raise InvalidInputError(
            f"texture size {w}x{h} px is outside 1..{MAX_TEXTURE_SIDE_PX}; lower the pixels-per-metre density"
        )
    if kind == "image":
        if image_path is None:
            raise InvalidInputError("texture kind 'image' needs image_path; pass the image file to load")
        return _image(Path(image_path), w, h)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, _KIND_SALT[kind]]))
    if kind == "rich":
        return _rich(rng, w, h)
    if kind == "sparse":
        return _sparse(rng, w, h)
    return _plain(rng, w, h)


_KIND_SALT = {"rich": 11, "sparse": 23, "plain": 37}


# ---------------------------------------------------------------- helpers
def _smooth_field(rng: np.random.Generator, w: int, h: int, cell_px: float, channels: int, clip: bool = True) -> np.ndarray:
    """Low-frequency noise in [0, 1] (about, if not ``clip``): a random coarse grid, bicubically upsampled."""
    gw, gh = max(2, int(math.ceil(w / cell_px)) + 1), max(2, int(math.ceil(h / cell_px)) + 1)
    coarse = rng.random((gh, gw, channels), dtype=np.float32)
    up = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC).reshape(h, w, channels)
    return np.clip(up, 0.0, 1.0, out=up) if clip else up


def _random_colours(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 3) int colours, spread in hue with strong brightness contrast."""
    hsv = np.empty((n, 1, 3), dtype=np.uint8)
    hsv[:, 0, 0] = rng.integers(0, 180, n)
    hsv[:, 0, 1] = rng.integers(40, 256, n)
    # bimodal value: half dark, half bright -> high local contrast
    dark = rng.random(n) < 0.5
    hsv[:, 0, 2] = np.where(dark, rng.integers(10, 110, n), rng.integers(150, 256, n))
    rgb = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[:, 0, :]
    return rgb.astype(int)


def _log_uniform(rng: np.random.Generator, lo: float, hi: float, n: int) -> np.ndarray:
    return np.exp(rng.uniform(math.log(lo), math.log(max(hi, lo * 1.01)), n))


def _draw_shapes(img: np.ndarray, rng: np.random.Generator, n: int, r_min: float, r_max: float) -> None:
    """Draw n random shapes (ellipses, polygons, lines, rings) of log-uniform size in place."""
    h, w = img.shape[:2]
    if n <= 0:
        return
    # big shapes first so small ones stay visible on top of them
    radii = np.sort(_log_uniform(rng, r_min, r_max, n))[::-1]
    cx = rng.uniform(-0.05 * w, 1.05 * w, n)
    cy = rng.uniform(-0.05 * h, 1.05 * h, n)
    kinds = rng.integers(0, 4, n)
    colours = _random_colours(rng, n)
    angles = rng.uniform(0.0, 180.0, n)
    aspect = rng.uniform(0.25, 1.0, n)
    shift = 4  # cv2 sub-pixel bits
    s = float(1 << shift)
    for i in range(n):
        c = tuple(int(v) for v in colours[i])
        r = float(radii[i])
        centre = (int(cx[i] * s), int(cy[i] * s))
        k = kinds[i]
        if k == 0:  # filled ellipse
            axes = (max(1, int(r * s)), max(1, int(r * aspect[i] * s)))
            cv2.ellipse(img, centre, axes, float(angles[i]), 0.0, 360.0, c, -1, cv2.LINE_AA, shift)
        elif k == 1:  # filled polygon (3-6 corners, jittered around a circle): strong corners for ORB
            m = int(rng.integers(3, 7))
            a = np.sort(rng.uniform(0, 2 * math.pi, m))
            rr = r * rng.uniform(0.5, 1.0, m)
            pts = np.stack([cx[i] + rr * np.cos(a), cy[i] + rr * np.sin(a)], axis=1)
            cv2.fillPoly(img, [np.round(pts * s).astype(np.int32)], c, cv2.LINE_AA, shift)
        elif k == 2:  # thick line segment
            a = math.radians(angles[i]) * 2.0
            d = np.array([math.cos(a), math.sin(a)]) * r
            p0 = (int((cx[i] - d[0]) * s), int((cy[i] - d[1]) * s))
            p1 = (int((cx[i] + d[0]) * s), int((cy[i] + d[1]) * s))
            cv2.line(img, p0, p1, c, max(1, int(round(r * aspect[i] * 0.3))), cv2.LINE_AA, shift)
        else:  # ring
            th = max(1, int(round(r * 0.25 * aspect[i])))
            cv2.circle(img, centre, max(1, int(r * s)), c, th, cv2.LINE_AA, shift)


# ------------------------------------------------------------------ kinds
def _band_index(rng: np.random.Generator, w: int, h: int, bands: int) -> np.ndarray:
    """(h, w) uint8 band index of a multi-scale noise field cut into many narrow iso-bands.

    Bands of a smooth field are non-repeating, curvy regions with sharp
    borders; where two such band patterns cross, every crossing is a corner.
    """
    f = np.zeros((h, w), dtype=np.float32)
    for cell, amp in ((24.0, 0.3), (110.0, 1.0)):
        f += amp * _smooth_field(rng, w, h, cell_px=cell, channels=1, clip=False)[:, :, 0]
    lo, hi = float(f.min()), float(f.max())
    f -= lo
    f *= (bands - 1e-3) / max(hi - lo, 1e-6)
    return f.astype(np.uint8)


def _rich(rng: np.random.Generator, w: int, h: int) -> np.ndarray:
    palette = np.zeros((1, 256, 3), dtype=np.uint8)
    palette[0, :64] = _random_colours(rng, 64)
    a = _band_index(rng, w, h, bands=18)
    b = _band_index(rng, w, h, bands=18)
    lut_a = np.zeros(256, np.uint8)
    lut_b = np.zeros(256, np.uint8)
    lut_a[:64] = rng.integers(0, 8, 64) * 8
    lut_b[:64] = rng.integers(0, 8, 64)
    idx = cv2.add(cv2.LUT(a, lut_a), cv2.LUT(b, lut_b))  # 0..63: palette entry
    img = cv2.LUT(cv2.merge([idx, idx, idx]), palette)
    # a sprinkling of polygons, ellipses and lines for crisp corners at every scale
    n = int(np.clip(w * h / 4000.0, 10, 5000))
    _draw_shapes(img, rng, n, 3.0, max(4.0, min(min(w, h) / 8.0, 80.0)))
    img = cv2.GaussianBlur(img, (0, 0), 0.7)
    return np.ascontiguousarray(img)


def _background_colour(rng: np.random.Generator) -> np.ndarray:
    hsv = np.array([[[rng.integers(0, 180), rng.integers(10, 80), rng.integers(120, 220)]]], dtype=np.uint8)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0].astype(np.float32)


def _faint_shading(rng: np.random.Generator, w: int, h: int, amplitude: float) -> np.ndarray:
    field = _smooth_field(rng, w, h, cell_px=max(64.0, max(w, h) / 4.0), channels=1)
    return (field - 0.5) * 2.0 * amplitude


def _plain(rng: np.random.Generator, w: int, h: int) -> np.ndarray:
    colour = _background_colour(rng)
    img = colour[None, None, :] + _faint_shading(rng, w, h, 1.5)
    return np.ascontiguousarray(np.clip(np.round(img), 0, 255).astype(np.uint8))


def _sparse(rng: np.random.Generator, w: int, h: int) -> np.ndarray:
    colour = _background_colour(rng)
    img = np.clip(np.round(colour[None, None, :] + _faint_shading(rng, w, h, 1.5)), 0, 255).astype(np.uint8)
    n = int(max(6, round(60.0 * w * h / 1e6)))
    # feature size in pixels (2.5-20 cm at the world's ~100-160 px/m), independent of the surface size
    _draw_shapes(img, rng, n, 4.0, max(5.0, min(min(w, h) / 4.0, 30.0)))
    img = cv2.GaussianBlur(img, (0, 0), 0.7)
    return np.ascontiguousarray(img)


def _image(path: Path, w: int, h: int) -> np.ndarray:
    if not path.is_file():
        raise InvalidInputError(f"texture image {str(path)!r} does not exist; fix the path in the map file")
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise InvalidInputError(f"texture image {str(path)!r} could not be decoded; use a PNG or JPEG file")
    rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    interp = cv2.INTER_AREA if (w < rgb.shape[1] and h < rgb.shape[0]) else cv2.INTER_CUBIC
    return np.ascontiguousarray(cv2.resize(rgb, (w, h), interpolation=interp))
