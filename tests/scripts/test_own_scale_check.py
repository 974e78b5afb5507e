"""scripts/own_scale_check.py: the rotation drift measure (scale-free, against the true camera rotations)."""

import math

import numpy as np


def _camera_rotation(yaw: float) -> np.ndarray:
    """A level camera (z forward, y down) turned by ``yaw`` about the vertical."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def test_rotation_drift_measures_an_over_rotating_slam(load_script):
    mod = load_script("own_scale_check")
    n = 300
    # 1 m straight (frames 0-99), then a 90 deg turn over frames 100-249 while driving on, then straight
    true_yaw = np.concatenate([np.zeros(100), np.linspace(0, math.pi / 2, 150), np.full(50, math.pi / 2)])
    slam_yaw = 1.1 * true_yaw  # SLAM turns 10 % too far
    pos = np.column_stack([np.linspace(0.0, 3.0, n), np.zeros(n), np.zeros(n)])
    frame_shift = _camera_rotation(0.3)  # SLAM's frame is its first camera's: any fixed rotation
    pairs = [(frame_shift @ _camera_rotation(s), _camera_rotation(t)) for s, t in zip(slam_yaw, true_yaw)]
    rd = mod.rotation_drift(pairs, pos)
    assert rd["at_1m"] < 0.01 and abs(rd["end"] - 9.0) < 0.05 and abs(rd["max"] - 9.0) < 0.05
    assert rd["at_5m"] is None and abs(rd["path_m"] - 3.0) < 1e-6
    p, t, e, a = rd["series"][-1]
    assert abs(t - 90.0) < 1.0 and abs(e - 9.0) < 0.1
    assert rd["turn_windows"] and all(abs(w["slam_deg"] / w["true_deg"] - 1.1) < 1e-3 for w in rd["turn_windows"])
    assert rd["turn_windows"][0]["onset"] and not rd["turn_windows"][1]["onset"]
    assert abs(rd["turn_ratio_onset_median"] - 1.1) < 1e-3
    # an exact SLAM: no drift
    exact = mod.rotation_drift([(frame_shift @ _camera_rotation(t), _camera_rotation(t)) for t in true_yaw], pos)
    assert exact["max"] < 1e-4
