from pathlib import Path

import pytest

from splam_filter.core.errors import InvalidInputError
from splam_filter.slam.kitti import load_kitti_clip

CLIP = Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "kitti_seq1"


def test_loads_the_shared_clip():
    if not CLIP.is_dir():
        pytest.skip(f"KITTI clip not found at {CLIP}")
    clip = load_kitti_clip(CLIP)
    assert len(clip.images) == 51 == len(clip.gt_world_from_camera)
    assert clip.camera.fx == pytest.approx(707.0912) and clip.camera.cy == pytest.approx(183.1104)
    assert clip.images[0].shape == (clip.camera.height_px, clip.camera.width_px)


def test_rejects_a_folder_that_is_not_a_clip(tmp_path):
    with pytest.raises(InvalidInputError, match="not a KITTI clip"):
        load_kitti_clip(tmp_path)
