"""The command line: one clear message and a non-zero exit for bad input, never a traceback."""

import json
import subprocess
import sys

import pytest

from splam_filter.cli import main


def _run(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "splam_filter.cli", *args], capture_output=True, text=True, cwd=cwd)


def test_maps_list_names_every_builtin(capsys):
    assert main(["maps", "list"]) == 0
    out = capsys.readouterr().out
    for name in ("training", "map1", "map2", "map3", "map5", "map6", "map7"):
        assert name in out


def test_maps_show_writes_png(tmp_path, capsys):
    png = tmp_path / "t.png"
    assert main(["maps", "show", "training", "--png", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "7" in capsys.readouterr().out


def test_maps_validate_bad_file_is_one_line_on_stderr(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[map]\nname = "x"\nsize = [5.0, 5.0]\nsize_z = 3\n')
    r = _run("maps", "validate", str(bad))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert str(bad) in r.stderr and "size_z" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_unknown_map_name_lists_the_known_ones():
    r = _run("maps", "show", "no_such_map")
    assert r.returncode == 2 and "Traceback" not in r.stderr and "training" in r.stderr


def test_demo_rejects_unknown_backend():
    r = _run("demo", "--backends", "ptam", "--no-rrd")
    assert r.returncode == 2 and "ptam" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.slow
def test_demo_short_drive_writes_results_and_rrd(tmp_path):
    from rerun.chunk import RrdReader

    out = tmp_path / "demo"
    r = _run("demo", "--drive", "plain_wall_turn", "--backends", "own", "--profile", "fast", "--out", str(out))
    assert r.returncode == 0, r.stderr
    res = json.loads((out / "results.json").read_text())
    run = res["runs"]["own"][0]
    assert run["n_frames"] > 200 and run["init_frame"] is not None
    assert res["config"]["drive"] == "plain_wall_turn"
    paths = {str(c.entity_path) for c in RrdReader(out / "demo.rrd").stream()}
    assert any("slam/own" in p for p in paths) and any("camera" in p for p in paths)


def test_train_rejects_bad_input_in_one_line(tmp_path):
    r = _run("train", "--episodes", "0", "--out", str(tmp_path / "t"))
    assert r.returncode == 2 and "max_episodes" in r.stderr and "Traceback" not in r.stderr
    r = _run("train", "--resume", str(tmp_path / "missing.npz"), "--out", str(tmp_path / "t"))
    assert r.returncode == 2 and "missing.npz" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.slow
def test_train_one_short_episode_writes_table_and_log(tmp_path):
    from splam_filter.core.qtable import QTable

    out = tmp_path / "train"
    r = _run("train", "--episodes", "1", "--max-steps", "1", "--out", str(out))
    assert r.returncode == 0, r.stderr
    log = json.loads((out / "train_log.json").read_text())
    assert log["status"] == "finished" and len(log["episodes"]) == 1
    ep = log["episodes"][0]
    assert ep["steps"] == 1 and ep["epsilon"] is None  # the schedule starts with random episodes
    table = QTable.load(out / "qtable.npz")
    assert "1 episodes" in table.provenance
    m = table.metadata  # the artifact records what it was trained with
    assert m["camera_profile"]["width_px"] == 320 and m["camera_profile"]["name"] == "fast"
    assert m["n3d_config"]["max_range_m"] == 10.0 and m["slam_backend"] == "own" and m["map"] == "training"
    assert m["episodes"] == 1 and m["policy"]["exploit"] == "filtered_random" and log["workers"] == 2
    from rerun.chunk import RrdReader

    paths = {str(c.entity_path).lstrip("/") for c in RrdReader(out / "train.rrd").stream()}
    assert "learning/step/reward" in paths and "learning/episode/steps" in paths and "world/map" in paths
    if ep["updates"]:  # a collision-free step was learned from: exactly one entry moved off the initial 0
        assert int((table.array != 0).sum()) == 1
