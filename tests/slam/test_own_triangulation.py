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


# ------------------------------------------------ forward motion: where the per-point gates select
from splam_filter.slam.own import _Frame  # noqa: E402
from splam_filter.slam.own_ba import parallax_deg, project, rotation_residual_deg, triangulate  # noqa: E402


def _wall_ahead(n=4000, depth=3.0, seed=0):
    """Points on a wall ``depth`` m straight ahead, uniformly over the image (camera 1 at the origin)."""
    rng = np.random.default_rng(seed)
    uv = np.c_[rng.uniform(0, CAM.width_px, n), rng.uniform(0, CAM.height_px, n)]
    return (np.c_[uv, np.ones(n)] @ np.linalg.inv(CAM.K).T) * depth, rng


def _forward(dz):
    T = np.eye(4)
    T[2, 3] = -dz  # camera_from_world of a camera dz m ahead of the origin
    return T


def test_forward_motion_the_expected_parallax_gate_selects_without_the_depth_bias():
    # 10 cm forward towards a wall 3 m ahead, 1 px noise: most rays are near the focus of expansion
    X, rng = _wall_ahead()
    T1, T2 = np.eye(4), _forward(0.1)
    uv1 = project(CAM.K, T1, X)[0] + rng.normal(0, 1.0, (len(X), 2))
    uv2 = project(CAM.K, T2, X)[0] + rng.normal(0, 1.0, (len(X), 2))
    Xt = triangulate(CAM.K, T1, T2, uv1, uv2)
    front = (Xt[:, 2] > 0) & (project(CAM.K, T2, Xt)[1] > 0)
    ratio = Xt[:, 2] / 3.0  # triangulated over true depth
    slam = OwnSlam(CAM)
    old = front & (parallax_deg(T1, T2, Xt) >= 0.5)  # the threshold on the point's own noisy parallax
    new = front & (slam._expected_parallax(T1, T2, uv1, float(np.median(np.linalg.norm(X, axis=1)))) >= 0.5)
    assert np.median(ratio[old]) < 0.92  # measured 0.90: the noise that shortened a point let it in
    assert abs(np.median(ratio[new]) - 1.0) < 0.03  # measured 0.98
    assert new.sum() > 0.7 * front.sum()  # and it keeps most points


def test_rotation_residual_is_zero_for_rotation_and_the_parallax_for_forward_motion():
    X, _ = _wall_ahead(500)
    R = np.eye(4)
    a = np.radians(3.0)
    R[:3, :3] = [[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]]
    uv1 = project(CAM.K, np.eye(4), X)[0]
    _, res = rotation_residual_deg(CAM.K, uv1, project(CAM.K, R, X)[0])
    assert np.max(res) < 1e-4  # degrees (arccos near 1)
    T2 = _forward(0.2)
    _, res = rotation_residual_deg(CAM.K, uv1, project(CAM.K, T2, X)[0])
    true = parallax_deg(np.eye(4), T2, X)
    assert abs(np.median(res) - np.median(true)) < 0.1 * np.median(true)


def _synthetic_frame(index, Tcw, X, desc, rng, noise_px=0.3):
    uv = project(CAM.K, Tcw, X)[0] + rng.normal(0, noise_px, (len(X), 2))
    return _Frame(index, uv, desc)


def _init_pair(slam, T2, seed=0):
    """Feed OwnSlam's initialisation two synthetic views of 600 points 2-6 m ahead (features, no images)."""
    rng = np.random.default_rng(seed)
    n = 600
    uv = np.c_[rng.uniform(10, CAM.width_px - 10, n), rng.uniform(10, CAM.height_px - 10, n)]
    X = (np.c_[uv, np.ones(n)] @ np.linalg.inv(CAM.K).T) * rng.uniform(2.0, 6.0, (n, 1))
    desc = rng.integers(0, 256, (n, 32), dtype=np.uint8)
    for i, T in enumerate((np.eye(4), T2)):
        slam._frame_index = i
        slam._process(_synthetic_frame(i, T, X, desc, rng))
    return slam


def test_init_rejects_a_pair_whose_pixels_show_no_parallax():
    # 1 cm forward: a fraction of a pixel of motion, noise 0.3 px; whatever the essential matrix, no map
    slam = _init_pair(OwnSlam(CAM), _forward(0.01))
    assert slam._state == "init"
    assert slam.last_stats.extra["init_observed_parallax_deg"] < OwnSlamConfig().init_min_observed_parallax_deg
    # with enough motion it initialises
    assert _init_pair(OwnSlam(CAM), _forward(0.6))._state == "track"


def test_init_rejects_a_decomposition_with_more_parallax_than_the_pixels(monkeypatch):
    # the guard against a wrong rotation passed off as parallax (seen on training: 2.4 deg triangulated from
    # pixels showing 0.07 deg): here the pixels are made to show 0.3x the parallax the decomposition finds
    import splam_filter.slam.own as own

    real = own.rotation_residual_deg
    monkeypatch.setattr(own, "rotation_residual_deg", lambda K, a, b: (real(K, a, b)[0], 0.3 * real(K, a, b)[1]))
    T2 = _forward(0.6)
    assert _init_pair(OwnSlam(CAM, OwnSlamConfig(init_max_parallax_ratio=float("inf"))), T2)._state == "track"
    slam = _init_pair(OwnSlam(CAM), T2)
    assert slam._state == "init"
    ex = slam.last_stats.extra
    assert ex["init_observed_parallax_deg"] > OwnSlamConfig().init_min_observed_parallax_deg  # not the other gate
    assert ex["init_parallax_deg"] > OwnSlamConfig().init_max_parallax_ratio * ex["init_observed_parallax_deg"]


@pytest.mark.parametrize("field, value", [("init_min_observed_parallax_deg", -0.1),
                                          ("init_max_parallax_ratio", 0.5),
                                          ("point_parallax_gate", "noisy")])
def test_init_and_gate_fields_are_validated(field, value):
    with pytest.raises(ConfigError, match=field):
        OwnSlamConfig(**{field: value})
