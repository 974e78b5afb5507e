"""Build the project's DBoW2 ORB vocabulary (ships as splam_filter/data/vocab/splam_orbvoc.txt.gz).

    python scripts/build_vocabulary.py                      # renders if the MuJoCo world is available
    python scripts/build_vocabulary.py --source warps       # perspective-warped textures only
    python scripts/build_vocabulary.py --frames 300 --k 10 --L 6 --seed 0 --out my_voc.txt.gz

Training frames come from the project's own procedural textures with seeds
no built-in map uses (map seeds 7001.. for renders, texture seeds from 7000 *
65536 for warps): the vocabulary is never tuned on an evaluation map's
surfaces.  Never build it from KITTI (licence, and evaluation data).
Writes the gzip file and a ``.sha256`` of the decompressed text next to it
(the checksum the loader verifies), and prints build time, size and counts.
"""

from __future__ import annotations

import argparse
import gzip
import hashlib
import json
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np

from splam_filter.slam.vocabulary import (
    SHIPPED_VOCABULARY_GZ,
    OrbFeatureConfig,
    VocabularyBuildConfig,
    build_tree,
    extract_orb_descriptors,
    read_text,
    write_text,
)

#: map seeds for the training rooms (built-in maps use 1001 and 2001-2003)
TRAINING_MAP_SEEDS = (7001, 7002, 7003, 7004)
WIDTH_PX, HEIGHT_PX, FOVY_DEG = 640, 480, 60.0


# ------------------------------------------------------------------ warps
def warped_texture_frames(n_frames: int, seed: int, width_px: int = WIDTH_PX, height_px: int = HEIGHT_PX) -> list[np.ndarray]:
    """Views of textured planes through a pinhole camera (homographies), no simulator needed.

    Each frame shows a wall texture from a random distance (0.8-5 m), yaw
    (+-55 deg) and height, over a floor texture; kinds are mostly ``rich``
    with some ``sparse``.
    """
    import cv2

    from splam_filter.sim.textures import make_texture

    rng = np.random.default_rng(seed)
    f = 0.5 * height_px / math.tan(math.radians(FOVY_DEG) / 2)
    K = np.array([[f, 0, width_px / 2], [0, f, height_px / 2], [0, 0, 1.0]])
    ppm = 200.0  # texture pixels per metre
    frames = []
    base_seed = 7000 * 65536
    for i in range(n_frames):
        kind = "rich" if rng.random() < 0.8 else "sparse"
        wall_w_m, wall_h_m = float(rng.uniform(3, 8)), 2.5
        wall = make_texture(kind, base_seed + 2 * i, int(wall_w_m * ppm / 2), int(wall_h_m * ppm / 2))
        floor = make_texture("sparse" if rng.random() < 0.5 else "rich", base_seed + 2 * i + 1, 800, 800)
        # camera looking at the wall plane z = d (wall coords: u right, v down, metres)
        d = float(rng.uniform(0.8, 5.0))
        yaw = math.radians(float(rng.uniform(-55, 55)))
        cam_h = float(rng.uniform(0.2, 1.2))
        u0 = float(rng.uniform(0.3, 0.7)) * wall_w_m
        c, s = math.cos(yaw), math.sin(yaw)
        R = np.array([[c, 0, -s], [0, 1, 0], [s, 0, c]])  # camera from wall axes
        # wall point (u, v) in metres -> wall frame (u - u0, v - (wall_h - cam_h), d)
        S = np.array([[wall_w_m / wall.shape[1], 0, -u0], [0, wall_h_m / wall.shape[0], -(wall_h_m - cam_h)], [0, 0, 1.0]])
        H = K @ np.column_stack([R[:, 0], R[:, 1], R @ np.array([0, 0, d])]) @ S
        bg = cv2.resize(floor, (width_px, height_px), interpolation=cv2.INTER_AREA)
        img = cv2.warpPerspective(wall, H, (width_px, height_px), flags=cv2.INTER_AREA, borderMode=cv2.BORDER_TRANSPARENT, dst=bg.copy())
        img = cv2.GaussianBlur(img, (3, 3), 0.6)
        frames.append(img)
    return frames


# ---------------------------------------------------------------- renders
def _training_spec(map_seed: int, rng: np.random.Generator):
    """A 7-10 m room with rich/sparse walls, a few boxes and lights (seeded, not a built-in map)."""
    from splam_filter.sim.maps import texture_seed
    from splam_filter.sim.mapspec import Box, Light, MapSpec, Texture, Wall

    sx, sy = float(rng.uniform(7, 10)), float(rng.uniform(6, 9))
    corners = [(0, 0), (sx, 0), (sx, sy), (0, sy)]
    walls = []
    idx = 2
    for (x0, y0), (x1, y1) in zip(corners, corners[1:] + corners[:1]):
        # split each side in two surfaces so textures stay at a sane resolution
        xm, ym = (x0 + x1) / 2, (y0 + y1) / 2
        for a, b in (((x0, y0), (xm, ym)), ((xm, ym), (x1, y1))):
            kind = "rich" if rng.random() < 0.75 else "sparse"
            walls.append(Wall(a[0], a[1], b[0], b[1], 0.15, 2.5, Texture(kind, seed=texture_seed(map_seed, idx))))
            idx += 1
    boxes = []
    for j in range(int(rng.integers(2, 5))):
        kind = "rich" if rng.random() < 0.6 else "sparse"
        boxes.append(
            Box(
                float(rng.uniform(1.5, sx - 1.5)),
                float(rng.uniform(1.5, sy - 1.5)),
                float(rng.uniform(0.4, 1.2)),
                float(rng.uniform(0.4, 1.2)),
                float(rng.uniform(0.5, 1.5)),
                float(rng.uniform(0, math.pi)),
                Texture(kind, seed=texture_seed(map_seed, 32768 + j)),
            )
        )
    lights = (Light(sx / 3, sy / 2, 2.4), Light(2 * sx / 3, sy / 2, 2.4))
    return MapSpec(
        name=f"vocab_training_{map_seed}",
        size_x_m=sx,
        size_y_m=sy,
        walls=tuple(walls),
        boxes=tuple(boxes),
        lights=lights,
        tasks=(),
        floor=Texture("sparse", seed=texture_seed(map_seed, 0)),
        seed=map_seed,
    ), boxes


def rendered_frames(n_frames: int, seed: int) -> list[np.ndarray]:
    """Frames rendered by the MuJoCo world from random free poses in seeded training rooms."""
    from splam_filter.core.types import Pose2D
    from splam_filter.sim.world import CameraConfig, World

    rng = np.random.default_rng(seed)
    per_map = int(math.ceil(n_frames / len(TRAINING_MAP_SEEDS)))
    frames: list[np.ndarray] = []
    for j, ms in enumerate(TRAINING_MAP_SEEDS):
        spec, boxes = _training_spec(ms, rng)
        # the robot's camera (45 deg fovy, 0.3 m high) and a wider, higher, slightly pitched one
        camera = CameraConfig() if j % 2 == 0 else CameraConfig(fovy_deg=60.0, mount_height_m=0.6, pitch_rad=0.15)
        world = World.from_spec(spec, camera=camera)
        got = 0
        while got < per_map and len(frames) < n_frames:
            x, y = float(rng.uniform(0.5, spec.size_x_m - 0.5)), float(rng.uniform(0.5, spec.size_y_m - 0.5))
            if any(abs(x - b.x) < 0.5 * max(b.size_x_m, b.size_y_m) + 0.4 and abs(y - b.y) < 0.5 * max(b.size_x_m, b.size_y_m) + 0.4 for b in boxes):
                continue
            frames.append(np.asarray(world.render(Pose2D(x, y, float(rng.uniform(-math.pi, math.pi))))))
            got += 1
        close = getattr(world, "close", None)
        if callable(close):
            close()
    return frames


def training_frames(n_frames: int, seed: int, source: str = "auto") -> tuple[list[np.ndarray], str]:
    """(frames, source used).  ``source``: ``renders``, ``warps`` or ``auto`` (renders when available)."""
    if source in ("auto", "renders"):
        try:
            return rendered_frames(n_frames, seed), "renders"
        except ImportError:
            if source == "renders":
                raise
    return warped_texture_frames(n_frames, seed), "warps"


def _checksum_path(gz: Path) -> Path:
    """``name.txt.gz`` -> ``name.sha256`` (the file the loader reads)."""
    stem = gz.name[: -len(".txt.gz")] if gz.name.endswith(".txt.gz") else gz.stem
    return gz.with_name(stem + ".sha256")


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--k", type=int, default=10)
    ap.add_argument("--L", type=int, default=6)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-descriptors", type=int, default=60_000)
    ap.add_argument("--source", choices=("auto", "renders", "warps"), default="auto")
    ap.add_argument("--out", type=Path, default=SHIPPED_VOCABULARY_GZ)
    a = ap.parse_args(argv)
    config = VocabularyBuildConfig(k=a.k, L=a.L, seed=a.seed, max_descriptors=a.max_descriptors)
    t0 = time.perf_counter()
    frames, source = training_frames(a.frames, a.seed, a.source)
    t1 = time.perf_counter()
    sets = [extract_orb_descriptors(im, OrbFeatureConfig()) for im in frames]
    t2 = time.perf_counter()
    tree = build_tree(sets, config)
    t3 = time.perf_counter()
    out = a.out
    out.parent.mkdir(parents=True, exist_ok=True)
    plain = out.with_suffix("") if out.suffix == ".gz" else out
    write_text(tree, plain)
    read_text(plain)  # the full format check
    text = plain.read_bytes()
    sha = hashlib.sha256(text).hexdigest()
    if out.suffix == ".gz":
        with gzip.GzipFile(out, "wb", compresslevel=9, mtime=0) as g:
            g.write(text)
        plain.unlink()
        _checksum_path(out).write_text(sha + "\n")
    depths = tree.depths()[tree.is_leaf]
    stats = {
        "source": source,
        "frames": len(frames),
        "descriptors": int(sum(len(s) for s in sets)),
        "k": a.k,
        "L": a.L,
        "seed": a.seed,
        "nodes": tree.n_nodes,
        "words": tree.n_words,
        "leaf_depths": {int(d): int(c) for d, c in zip(*np.unique(depths, return_counts=True))},
        "text_bytes": len(text),
        "file_bytes": out.stat().st_size,
        "sha256": sha,
        "time_frames_s": round(t1 - t0, 2),
        "time_features_s": round(t2 - t1, 2),
        "time_clustering_s": round(t3 - t2, 2),
        "time_total_s": round(time.perf_counter() - t0, 2),
    }
    print(json.dumps(stats, indent=1))
    return stats


if __name__ == "__main__":
    sys.exit(0 if main() else 1)
