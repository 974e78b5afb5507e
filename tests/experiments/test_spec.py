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
                                dict(scorer="n3d", table="x.npz"), dict(table="/no/such/table.npz")])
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
