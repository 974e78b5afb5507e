"""Procedural textures: deterministic, unique per seed, and graded in ORB corner density."""

import cv2
import numpy as np
import pytest

from splam_filter.core.errors import InvalidInputError
from splam_filter.sim.textures import make_texture


def _orb_count(img: np.ndarray) -> int:
    return len(cv2.ORB_create(nfeatures=5000).detect(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY), None))


@pytest.mark.parametrize("kind", ["rich", "sparse", "plain"])
def test_deterministic_shape_and_dtype(kind):
    a = make_texture(kind, 7, 300, 120)
    b = make_texture(kind, 7, 300, 120)
    assert a.shape == (120, 300, 3) and a.dtype == np.uint8
    assert np.array_equal(a, b)


def test_different_seeds_give_uncorrelated_patterns():
    a = make_texture("rich", 1, 400, 200).astype(float).ravel()
    b = make_texture("rich", 2, 400, 200).astype(float).ravel()
    assert abs(np.corrcoef(a, b)[0, 1]) < 0.1


def test_rich_texture_does_not_repeat_within_itself():
    # the left and right halves of one texture must not be copies (no tiling)
    t = make_texture("rich", 5, 600, 200).astype(float)
    left, right = t[:, :300].ravel(), t[:, 300:].ravel()
    assert abs(np.corrcoef(left, right)[0, 1]) < 0.1


def test_orb_density_rich_much_greater_than_sparse_greater_than_plain():
    rich, sparse, plain = (_orb_count(make_texture(k, 3, 640, 320)) for k in ("rich", "sparse", "plain"))
    assert rich > 3 * sparse, (rich, sparse)
    assert sparse > 5 * max(plain, 1), (sparse, plain)
    assert plain <= 5


def test_rich_keypoints_are_well_spread():
    img = make_texture("rich", 11, 640, 320)
    kps = cv2.ORB_create(nfeatures=2000).detect(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY), None)
    xy = np.array([k.pt for k in kps])
    occupied = np.histogram2d(xy[:, 0], xy[:, 1], bins=(8, 4), range=((0, 640), (0, 320)))[0] > 0
    assert occupied.mean() >= 0.9


def test_image_kind_loads_and_resizes(tmp_path):
    src = np.zeros((50, 80, 3), np.uint8)
    src[:, :40] = (255, 0, 0)  # red on the left (RGB)
    path = tmp_path / "t.png"
    cv2.imwrite(str(path), cv2.cvtColor(src, cv2.COLOR_RGB2BGR))
    img = make_texture("image", 0, 160, 100, image_path=path)
    assert img.shape == (100, 160, 3)
    assert img[50, 10, 0] > 200 and img[50, 10, 2] < 50 and img[50, 150, 0] < 50


def test_bad_inputs_raise_typed_errors(tmp_path):
    with pytest.raises(InvalidInputError):
        make_texture("marble", 0, 10, 10)
    with pytest.raises(InvalidInputError):
        make_texture("rich", 0, 0, 10)
    with pytest.raises(InvalidInputError):
        make_texture("image", 0, 10, 10)
    with pytest.raises(InvalidInputError):
        make_texture("image", 0, 10, 10, image_path=tmp_path / "missing.png")
