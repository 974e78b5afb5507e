"""scripts/localisation_study.py: the offline replay of metric-frame fit strategies on recorded frames."""

import math

import numpy as np

from splam_filter.core.alignment import Sim3
from splam_filter.core.types import Pose2D, camera_mount


def _frames(n=900, drift_rad_per_m=0.03):
    """A robot driving a 0.01 m/frame circle arc; SLAM = an exact Sim(3) of the truth (scale 0.3); odometry's heading
    drifts by ``drift_rad_per_m`` so its position error grows with the path."""
    bfc = camera_mount(0.1, 0.0, 0.3)
    rot = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]).T
    slam_from_world = Sim3(0.3, rot, np.array([0.5, -0.2, 1.0]))
    frames, odo = [], np.zeros(3)
    for i in range(n):
        s = 0.01 * i
        truth = Pose2D(2.0 * math.sin(s / 2.0), 2.0 * (1 - math.cos(s / 2.0)), s / 2.0)
        if i:
            odo = odo + np.array([0.01 * math.cos(odo[2]), 0.01 * math.sin(odo[2]), 0.005 + 0.01 * drift_rad_per_m])
        Tg = truth.world_from_base() @ bfc
        S = slam_from_world.transform_pose(Tg)
        frames.append({"slam": S, "odom": Pose2D(*odo).world_from_base(), "truth": truth.world_from_base()})
    return frames, bfc


def test_replay_measures_each_strategy_against_the_truth(load_script):
    mod = load_script("localisation_study")
    frames, bfc = _frames()
    out = mod.replay(frames, bfc)
    assert out["frames"] == 900 and abs(out["path_m"] - 8.99) < 0.02
    odo = out["odometry_error_m"]
    assert odo["last"] > 0.3  # the drifting odometry ends well off the truth
    for name in ("frames600", "path3", "all", "all_weighted"):
        assert out[name]["error_m"]["n"] > 0 and 0 < out[name]["trusted_share"] <= 1
    # a recent window follows the drifting odometry; weighting the early, accurate odometry anchors the fit
    assert out["all_weighted"]["error_m"]["last"] < 0.5 * out["path3"]["error_m"]["last"]
    assert out["path3"]["error_m"]["last"] > 0.5 * odo["last"]


def test_increments_take_only_the_scale_from_the_drifting_odometry(load_script):
    """``increments``: SLAM's own displacements, rotated by the first trusted fit and scaled by the recent window:
    with SLAM an exact Sim(3) of the truth and the odometry's heading drifting, it ends far closer than the window
    fit that follows the odometry (and trusted from the anchor on)."""
    mod = load_script("localisation_study")
    frames, bfc = _frames()
    out = mod.replay(frames, bfc)
    inc = out["increments"]
    assert inc["trusted_share"] > 0.9 and inc["error_m"]["n"] > 800
    assert inc["error_m"]["last"] < 0.3 * out["path3"]["error_m"]["last"]
    # without drift the odometry is the truth and every strategy is near it
    exact = mod.replay(_frames(drift_rad_per_m=0.0)[0], bfc)
    assert exact["increments"]["error_m"]["max"] < 0.1


def test_compass_keeps_the_odometry_distance_and_takes_slams_heading(load_script):
    """``compass``: with SLAM an exact Sim(3) of the truth and the odometry's heading drifting (15 deg after 9 m), the
    heading is SLAM's (error < 1 deg) and the position ends far closer than the odometry.  ``compass_avg`` averages
    the offset over every frame, weighted by the odometry MODEL's variance (0.01 rad/m): a drift three times the model
    biases it (a few degrees), still well inside the odometry's error."""
    mod = load_script("localisation_study")
    frames, bfc = _frames()
    out = mod.replay(frames, bfc)
    odo = out["odometry_error_m"]["last"]
    c, a = out["compass"], out["compass_avg"]
    assert c["trusted_share"] > 0.9 and a["trusted_share"] > 0.9
    assert c["odometry_heading_error_deg"]["last"] > 10.0
    assert c["slam_heading_error_deg"]["max"] < 1.0 and c["error_m"]["last"] < 0.1 * odo
    assert 1.0 < a["slam_heading_error_deg"]["max"] < 0.5 * c["odometry_heading_error_deg"]["last"]
    assert a["error_m"]["last"] < 0.5 * odo
    # without odometry drift both are exact
    exact = mod.replay(_frames(drift_rad_per_m=0.0)[0], bfc)
    assert exact["compass_avg"]["error_m"]["max"] < 0.05 and exact["compass"]["error_m"]["max"] < 0.1


def test_the_deployed_tracker_replays_as_the_strategies_it_implements(load_script, tmp_path):
    """``tracker_compass`` is the tracker's compass mode on the same frames: as the ``compass`` replay, far closer
    than ``tracker_fit``, which follows the drifting odometry as ``path3`` does; ``--replay`` reruns it all from
    frames saved as ``--frames-dir`` writes them."""
    mod = load_script("localisation_study")
    frames, bfc = _frames()
    out = mod.replay(frames, bfc)
    fit, comp = out["tracker_fit"], out["tracker_compass"]
    assert fit["trusted_share"] == comp["trusted_share"] > 0.9
    assert comp["error_m"]["last"] < 0.2 * fit["error_m"]["last"]
    assert abs(fit["error_m"]["last"] - out["path3"]["error_m"]["last"]) < 0.05
    np.savez_compressed(tmp_path / "frames_seed4.npz", base_from_camera=bfc,
                        **{k: np.asarray([f[k] for f in frames]) for k in ("slam", "odom", "truth")})
    assert mod.main(["--replay", str(tmp_path), "--seeds", "4", "--out", str(tmp_path / "r.json")]) == 0
    import json

    again = json.loads((tmp_path / "r.json").read_text())["runs"][0]
    assert again["seed"] == 4 and again["tracker_compass"] == comp
