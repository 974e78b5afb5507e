"""Reader for a KITTI odometry clip (left grey images, poses, calibration).

Used to check the SLAM backends on real images.  KITTI is CC BY-NC-SA 3.0:
the project never ships its frames; point this at a local copy.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from splam_filter.core.errors import InvalidInputError
from splam_filter.core.types import CameraModel


@dataclass(frozen=True, eq=False)
class KittiClip:
    """``images``: list of (H, W) uint8; ``timestamps_s`` (N,); ``gt_world_from_camera`` (N, 4, 4); ``camera``."""

    images: list
    timestamps_s: np.ndarray
    gt_world_from_camera: np.ndarray
    camera: CameraModel
    rate_hz: float = 10.0


def load_kitti_clip(folder: str | Path, rate_hz: float = 10.0) -> KittiClip:
    """Load ``image_l/*.png``, ``poses.txt`` (3x4 camera-to-world rows) and ``calib.txt`` (P0)."""
    import cv2

    folder = Path(folder)
    files = sorted((folder / "image_l").glob("*.png"))
    if not files or not (folder / "poses.txt").is_file() or not (folder / "calib.txt").is_file():
        raise InvalidInputError(f"{folder} is not a KITTI clip: needs image_l/*.png, poses.txt and calib.txt")
    poses = np.loadtxt(folder / "poses.txt").reshape(-1, 3, 4)
    if len(poses) != len(files):
        raise InvalidInputError(f"{folder}: {len(files)} images but {len(poses)} poses")
    T = np.tile(np.eye(4), (len(poses), 1, 1))
    T[:, :3, :] = poses
    P0 = None
    rows = [ln.split() for ln in (folder / "calib.txt").read_text().splitlines() if ln.strip()]
    for row in rows:  # "P0: 12 numbers" (KITTI odometry) or bare rows of 12 numbers, P0 first
        if row[0] == "P0:":
            P0 = row[1:13]
            break
    if P0 is None and rows and len(rows[0]) == 12 and not rows[0][0].endswith(":"):
        P0 = rows[0]
    try:
        P0 = np.array([float(v) for v in P0]).reshape(3, 4) if P0 is not None else None
    except ValueError:
        P0 = None
    if P0 is None:
        raise InvalidInputError(f"{folder}/calib.txt: no P0 projection matrix (a 'P0:' line or a first row of 12 numbers)")
    images = [cv2.imread(str(f), cv2.IMREAD_GRAYSCALE) for f in files]
    h, w = images[0].shape
    cam = CameraModel(w, h, float(P0[0, 0]), float(P0[1, 1]), float(P0[0, 2]), float(P0[1, 2]))
    return KittiClip(images, np.arange(len(files)) / rate_hz, T, cam, rate_hz)
