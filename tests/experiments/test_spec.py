"""RunSpec: validated on construction; unknown names list the valid ones; the key ignores only the log path."""

import pytest

from splam_filter.core.errors import ConfigError, MapFileError, UnknownBackendError, UnknownNameError
from splam_filter.experiments.spec import PLANNERS, SCORERS, VARIANTS, RunSpec


def test_defaults_are_valid_and_the_key_is_canonical():
    a = RunSpec(map="map1")
    b = RunSpec(map="map1", rrd="/tmp/x.rrd", max_time_s=300)
    assert a.key() == b.key()  # rrd is where the log goes, not what is measured; 300 == 300.0
    assert a.key() != RunSpec(map="map1", seed=1).key()
    assert RunSpec.from_dict(a.to_dict()) == a


@pytest.mark.parametrize("field,value,valid", [("planner", "teb", PLANNERS), ("scorer", "ppo", SCORERS),
                                               ("variant", "ekf", VARIANTS), ("camera", "hd", ("fast", "default"))])
def test_unknown_names_list_the_valid_ones(field, value, valid):
    with pytest.raises(UnknownNameError) as e:
        RunSpec(map="map1", **{field: value})
    assert value in str(e.value) and all(v in str(e.value) for v in valid)


def test_unknown_slam_lists_the_registered_backends():
    with pytest.raises(UnknownBackendError) as e:
        RunSpec(map="map1", slam="ptam")
    assert "own" in str(e.value) and "orbslam3" in str(e.value)


def test_unknown_map_and_task_name_the_valid_ones():
    with pytest.raises(MapFileError, match="map1"):
        RunSpec(map="mapX")
    with pytest.raises(MapFileError, match="reverse"):
        RunSpec(map="map1", task="nowhere")


def test_a_broken_map_file_stops_with_the_maps_message(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[map]\nname = "x"\nsize = [5.0, -1.0]\n')
    with pytest.raises(MapFileError, match=r"map.size\[1\]"):
        RunSpec(map=str(bad))


@pytest.mark.parametrize("kw", [dict(seed=-1), dict(seed=1.5), dict(max_time_s=0), dict(threshold=float("nan")),
                                dict(scorer="n3d", table="x.npz"), dict(table="/no/such/table.npz"),
                                dict(start_jitter_m=-0.01), dict(start_jitter_m=1.0), dict(start_jitter_deg=float("inf")),
                                dict(start_jitter_deg=True)])
def test_bad_values_are_refused(kw):
    with pytest.raises(ConfigError):
        RunSpec(map="map1", **kw)


def test_an_experiment_runs_seed_by_seed_so_a_partial_table_fills_every_row_evenly():
    from splam_filter.experiments.named import named_experiment, plan_experiment, row_key

    specs = plan_experiment(named_experiment("table2"), "/tmp/x").specs
    rows = {row_key(s.to_dict()) for s in specs}
    assert len(rows) == 18
    assert [s.seed for s in specs] == sorted(s.seed for s in specs)
    first = specs[:len(rows)]  # the first 18 runs: every row's first seed
    assert {row_key(s.to_dict()) for s in first} == rows and {s.seed for s in first} == {0}


def test_the_start_placement_is_seeded_bounded_and_exact_without_jitter():
    import math

    from splam_filter.sim.maps import get_task, load_map

    task = get_task(load_map("map1"), "default")
    poses = [RunSpec(map="map1", seed=k).start_pose() for k in range(40)]
    assert poses[3] == RunSpec(map="map1", seed=3).start_pose()  # same seed, same placement
    assert len({(p.x, p.y, p.yaw) for p in poses}) == 40  # every seed its own
    for p in poses:  # clipped at two standard deviations (0.05 m, 3 deg)
        assert abs(p.x - task.start_x) <= 0.1 + 1e-12 and abs(p.y - task.start_y) <= 0.1 + 1e-12
        assert abs(math.degrees(p.yaw - task.start_yaw_rad)) <= 6.0 + 1e-9
    assert max(abs(p.x - task.start_x) for p in poses) > 0.01
    exact = RunSpec(map="map1", seed=5, start_jitter_m=0.0, start_jitter_deg=0.0).start_pose()
    assert (exact.x, exact.y, exact.yaw) == (task.start_x, task.start_y, task.start_yaw_rad)
    assert RunSpec(map="map1").key() != RunSpec(map="map1", start_jitter_m=0.0).key()


def test_a_record_from_before_placement_jitter_reads_back_as_placed_exactly():
    d = RunSpec(map="map1").to_dict()
    del d["start_jitter_m"], d["start_jitter_deg"]
    old = RunSpec.from_dict(d)
    assert (old.start_jitter_m, old.start_jitter_deg) == (0.0, 0.0)


def test_no_safe_overrides_the_variants_policy_and_stays_out_of_old_keys():
    """``RunSpec.no_safe`` (``--no-safe``): None keeps the variant's policy and the key of records written before
    the field existed; a value is part of the key and reaches the filter; an unknown one lists the valid ones."""
    import json

    from splam_filter.core.errors import UnknownNameError
    from splam_filter.core.filter import NoSafePolicy
    from splam_filter.experiments.named import ExperimentConfig, Group, compose
    from splam_filter.experiments.run import build_generator

    plain = RunSpec(map="map1", scorer="q")
    assert "no_safe" not in json.loads(plain.key())
    best = RunSpec(map="map1", scorer="q", no_safe="best_effort")
    assert json.loads(best.key())["no_safe"] == "best_effort" and best.key() != plain.key()
    assert build_generator(plain)[0].config.no_safe_policy is NoSafePolicy.RAISE
    assert build_generator(best)[0].config.no_safe_policy is NoSafePolicy.BEST_EFFORT
    assert build_generator(RunSpec(map="map1", scorer="q", variant="odom", no_safe="raise"))[0].config.no_safe_policy \
        is NoSafePolicy.RAISE
    with pytest.raises(UnknownNameError, match="best_effort"):
        RunSpec(map="map1", no_safe="go")
    cfg, _ = compose(None, maps="map1", no_safe="best_effort")
    assert cfg.to_dict()["no_safe"] == "best_effort"
    from splam_filter.experiments.named import plan_experiment

    assert {s.no_safe for s in plan_experiment(cfg, "/nonexistent-out").specs} == {"best_effort"}
    assert "no_safe" not in ExperimentConfig("x", (Group(("map1",)),)).to_dict()  # old config.json files resume


def test_metric_window_reaches_the_session_and_stays_out_of_old_keys():
    """``RunSpec.metric_window_m`` (``--metric-window``): None keeps the session default and old keys; a value is
    in the key and in the session's keywords (``run_one``'s explicit argument wins); a bad one is refused."""
    import json

    from splam_filter.core.errors import ConfigError
    from splam_filter.experiments.named import ExperimentConfig, Group, compose, plan_experiment
    from splam_filter.experiments.run import session_metric_window

    plain = RunSpec(map="map1", scorer="q")
    assert "metric_window_m" not in json.loads(plain.key()) and session_metric_window(plain) == {}
    w3 = RunSpec(map="map1", scorer="q", metric_window_m=3)
    assert json.loads(w3.key())["metric_window_m"] == 3.0 and w3.key() != plain.key()
    assert session_metric_window(w3) == {"metric_window_path_m": 3.0}
    assert session_metric_window(w3, None) == {"metric_window_path_m": None}
    for bad in (0.2, float("nan"), "3", True):
        with pytest.raises(ConfigError, match="metric_window_m"):
            RunSpec(map="map1", metric_window_m=bad)
    cfg, _ = compose(None, maps="map1", metric_window_m=3.0)
    assert cfg.to_dict()["metric_window_m"] == 3.0
    assert {s.metric_window_m for s in plan_experiment(cfg, "/nonexistent-out").specs} == {3.0}
    assert "metric_window_m" not in ExperimentConfig("x", (Group(("map1",)),)).to_dict()


def test_metric_mode_reaches_the_session_tracker_and_stays_out_of_old_keys():
    """``RunSpec.metric_mode`` (``--metric-mode``): None keeps the fit and old keys; "compass" is in the key, in the
    session's keywords and in the tracker a session built with them runs; an unknown mode lists the valid ones."""
    import json

    from splam_filter.core.errors import UnknownNameError
    from splam_filter.core.types import camera_mount
    from splam_filter.experiments.named import ExperimentConfig, Group, compose, plan_experiment
    from splam_filter.experiments.run import session_metric_window
    from splam_filter.slam.session import SlamSession

    plain = RunSpec(map="map1", scorer="q")
    assert "metric_mode" not in json.loads(plain.key())
    c = RunSpec(map="map1", scorer="q", metric_mode="compass", metric_window_m=3.0)
    assert json.loads(c.key())["metric_mode"] == "compass" and c.key() != plain.key()
    kw = session_metric_window(c)
    assert kw == {"metric_mode": "compass", "metric_window_path_m": 3.0}

    class FakeBackend:  # a fake: the session only needs track()
        def track(self, image, t):
            raise AssertionError("not fed")

    assert SlamSession(FakeBackend(), camera_mount(0.1, 0.0, 0.3), **kw).tracker.mode == "compass"
    with pytest.raises(UnknownNameError, match="fit, compass"):
        RunSpec(map="map1", metric_mode="gyro")
    cfg, _ = compose(None, maps="map1", metric_mode="compass")
    assert cfg.to_dict()["metric_mode"] == "compass"
    assert {s.metric_mode for s in plan_experiment(cfg, "/nonexistent-out").specs} == {"compass"}
    assert "metric_mode" not in ExperimentConfig("x", (Group(("map1",)),)).to_dict()


def test_start_facing_reaches_the_navigator_and_stays_out_of_old_keys():
    """``RunSpec.start_facing`` (``--start-facing``): None keeps old keys and the task's heading; away_from_route
    gives the navigator the FaceAwayFromRoute strategy and is in the key; an unknown name lists the valid ones."""
    import json

    from splam_filter.experiments.named import ExperimentConfig, Group, compose, plan_experiment
    from splam_filter.experiments.run import _navigator_config
    from splam_filter.planners.global_bernstein import FaceAwayFromRoute

    plain = RunSpec(map="map1", scorer="q")
    assert "start_facing" not in json.loads(plain.key()) and _navigator_config(plain).start_facing is None
    away = RunSpec(map="map1", scorer="q", start_facing="away_from_route")
    assert json.loads(away.key())["start_facing"] == "away_from_route" and away.key() != plain.key()
    assert isinstance(_navigator_config(away).start_facing, FaceAwayFromRoute)
    assert _navigator_config(RunSpec(map="map1", start_facing="task")).start_facing is None
    with pytest.raises(UnknownNameError, match="away_from_route"):
        RunSpec(map="map1", start_facing="backwards")
    cfg, _ = compose(None, maps="map1", start_facing="away_from_route")
    assert cfg.to_dict()["start_facing"] == "away_from_route"
    assert {s.start_facing for s in plan_experiment(cfg, "/nonexistent-out").specs} == {"away_from_route"}
    assert "start_facing" not in ExperimentConfig("x", (Group(("map1",)),)).to_dict()
    with pytest.raises(UnknownNameError):
        ExperimentConfig("x", (Group(("map1",)),), start_facing="north")


def test_obstacle_layer_reaches_the_navigator_and_stays_out_of_old_keys():
    """``RunSpec.obstacle_layer`` (``--obstacle-layer``): None / False keep old keys and give the navigator the known
    grid alone; True adds the range sensor and the layer and is in the key; the navstack (no known grid) refuses it."""
    import json

    from splam_filter.experiments.named import ExperimentConfig, Group, compose, plan_experiment
    from splam_filter.planners.costmap import ObstacleLayer
    from splam_filter.sim.maps import load_map
    from splam_filter.sim.navigator import map_knowledge
    from splam_filter.sim.world import CameraConfig, World

    plain = RunSpec(map="map1", scorer="q")
    assert "obstacle_layer" not in json.loads(plain.key())
    assert RunSpec(map="map1", scorer="q", obstacle_layer=False).key() == plain.key()
    on = RunSpec(map="map1", scorer="q", obstacle_layer=True)
    assert json.loads(on.key())["obstacle_layer"] is True and RunSpec.from_dict(on.to_dict()) == on
    with pytest.raises(ConfigError, match="navstack"):
        RunSpec(map="map5", planner="navstack", obstacle_layer=True)
    with pytest.raises(ConfigError, match="bool"):
        RunSpec(map="map1", obstacle_layer="yes")
    cfg, _ = compose(None, maps="map1", obstacle_layer=True)
    assert cfg.to_dict()["obstacle_layer"] is True
    assert {s.obstacle_layer for s in plan_experiment(cfg, "/nonexistent-out").specs} == {True}
    assert "obstacle_layer" not in ExperimentConfig("x", (Group(("map1",)),)).to_dict()
    spec = load_map("map1")
    with World.from_spec(spec, camera=CameraConfig(width_px=64, height_px=48)) as world:
        kw = map_knowledge(spec, world, known_map=True, obstacle_layer=True)
        assert set(kw) == {"grid", "range_sensor", "obstacle_layer"} and isinstance(kw["obstacle_layer"], ObstacleLayer)
        with pytest.raises(ConfigError, match="known map"):
            map_knowledge(spec, world, known_map=False, obstacle_layer=True)


def test_anchored_perception_reaches_the_navigator_and_stays_out_of_old_keys():
    """``RunSpec.anchored_perception`` (``--anchored-perception``): None / False keep old keys (folders resume);
    True is in the key and turns ``NavigatorConfig.anchored_perception`` on."""
    import json

    from splam_filter.experiments.named import ExperimentConfig, Group, compose, plan_experiment
    from splam_filter.experiments.run import _navigator_config

    plain = RunSpec(map="map1", scorer="q")
    assert "anchored_perception" not in json.loads(plain.key())
    assert RunSpec(map="map1", scorer="q", anchored_perception=False).key() == plain.key()
    on = RunSpec(map="map1", scorer="q", anchored_perception=True)
    assert json.loads(on.key())["anchored_perception"] is True and RunSpec.from_dict(on.to_dict()) == on
    assert _navigator_config(on).anchored_perception and not _navigator_config(plain).anchored_perception
    with pytest.raises(ConfigError, match="bool"):
        RunSpec(map="map1", anchored_perception="yes")
    cfg, _ = compose(None, maps="map1", anchored_perception=True)
    assert cfg.to_dict()["anchored_perception"] is True
    assert {s.anchored_perception for s in plan_experiment(cfg, "/nonexistent-out").specs} == {True}
    assert "anchored_perception" not in ExperimentConfig("x", (Group(("map1",)),)).to_dict()


def test_scan_matching_needs_the_obstacle_layer_reaches_the_navigator_and_stays_out_of_old_keys():
    """``RunSpec.scan_matching`` (``--scan-matching``): None / False keep old keys; True is in the key, turns
    ``NavigatorConfig.scan_matching`` on with the default ScanMatchConfig, and needs ``obstacle_layer`` (the range
    sensor and the known grid it matches to)."""
    import json

    from splam_filter.experiments.named import compose, plan_experiment
    from splam_filter.experiments.run import _navigator_config
    from splam_filter.planners.scan_match import ScanMatchConfig

    plain = RunSpec(map="map1", scorer="q", obstacle_layer=True)
    assert "scan_matching" not in json.loads(plain.key())
    assert RunSpec(map="map1", scorer="q", obstacle_layer=True, scan_matching=False).key() == plain.key()
    on = RunSpec(map="map1", scorer="q", obstacle_layer=True, scan_matching=True)
    assert json.loads(on.key())["scan_matching"] is True and RunSpec.from_dict(on.to_dict()) == on
    assert _navigator_config(on).scan_matching == ScanMatchConfig() and _navigator_config(plain).scan_matching is None
    with pytest.raises(ConfigError, match="--obstacle-layer"):
        RunSpec(map="map1", scan_matching=True)
    with pytest.raises(ConfigError, match="bool"):
        RunSpec(map="map1", obstacle_layer=True, scan_matching=1)
    cfg, _ = compose(None, maps="map1", obstacle_layer=True, scan_matching=True)
    assert cfg.to_dict()["scan_matching"] is True
    assert {s.scan_matching for s in plan_experiment(cfg, "/nonexistent-out").specs} == {True}
