"""Which keyframe pairs :class:`splam_filter.slam.own.OwnSlam` triangulates new points from (the scale-drift fix)."""

import numpy as np
import pytest

from splam_filter.core.errors import ConfigError
from splam_filter.core.types import CameraModel
from splam_filter.slam.own import OwnSlam, OwnSlamConfig, _Keyframe

CAM = CameraModel.from_fovy(320, 240, 60.0)


def _kf(i, x_m):
    Tcw = np.eye(4)
    Tcw[0, 3] = -x_m  # camera centre at (x_m, 0, 0)
    return _Keyframe(i, 10 * i, Tcw, np.zeros((0, 2)), np.zeros((0, 32), np.uint8), np.zeros(0, np.int64))


def _slam_with_keyframes(centres_m, median_depth, **cfg):
    s = OwnSlam(CAM, OwnSlamConfig(**cfg))
    s._kfs = [_kf(i, x) for i, x in enumerate(centres_m)]
    s._median_depth = median_depth
    return s


def test_pairs_with_a_short_baseline_are_skipped_nearest_first():
    # new keyframe at x = 1.0; previous ones at 0.0, 0.5, 0.97 (baselines 1.0, 0.5, 0.03); median depth 2
    s = _slam_with_keyframes([0.0, 0.5, 0.97, 1.0], 2.0, triangulation_min_baseline_ratio=0.05)
    ids = [kf.id for kf in s._triangulation_partners(s._kfs[-1])]
    assert ids == [1, 0]  # 0.03 m < 0.05 * 2 m skipped; nearest first
    # the gate scales with the scene depth (SLAM units): a shallow scene accepts the short baseline
    s._median_depth = 0.5
    assert [kf.id for kf in s._triangulation_partners(s._kfs[-1])] == [2, 1, 0]


def test_gate_off_and_neighbour_count():
    s = _slam_with_keyframes([0.0, 0.5, 0.97, 1.0], 2.0, triangulation_min_baseline_ratio=0.0, triangulation_neighbors=2)
    assert [kf.id for kf in s._triangulation_partners(s._kfs[-1])] == [2, 1]


def test_default_gate_is_on():
    c = OwnSlamConfig()
    assert c.triangulation_min_baseline_ratio > 0
    assert c.min_point_parallax_deg < c.init_min_point_parallax_deg


@pytest.mark.parametrize("field, value", [("triangulation_min_baseline_ratio", -0.1),
                                          ("triangulation_min_baseline_ratio", float("nan")),
                                          ("init_min_point_parallax_deg", 0.0)])
def test_new_fields_are_validated(field, value):
    with pytest.raises(ConfigError, match=field):
        OwnSlamConfig(**{field: value})
