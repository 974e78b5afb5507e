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


def test_drive_rejects_unknown_backend():
    r = _run("drive", "--backends", "ptam", "--no-rrd")
    assert r.returncode == 2 and "ptam" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.slow
def test_drive_short_scripted_drive_writes_results_and_rrd(tmp_path):
    from rerun.chunk import RrdReader

    out = tmp_path / "demo"
    r = _run("drive", "--drive", "plain_wall_turn", "--backends", "own", "--profile", "fast", "--out", str(out))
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
    r = _run("train", "--episodes", "1", "--max-steps", "1", "--round-episodes", "1", "--out", str(out))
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
    # resumed (a second invocation, as across sessions): the episode log goes on and the wall times add up
    r = _run("train", "--episodes", "2", "--max-steps", "1", "--round-episodes", "1", "--no-rrd",
             "--resume", str(out / "qtable.npz"), "--out", str(out))
    assert r.returncode == 0, r.stderr
    log2 = json.loads((out / "train_log.json").read_text())
    assert len(log2["episodes"]) == 2 and log2["episodes"][0] == ep
    assert log2["wall_s_total"] > log["wall_s_total"] + log2["wall_s"] - 1e-6 > log2["wall_s"]


# ------------------------------------------------------------------ eval / report
@pytest.mark.parametrize("args,names", [
    (["--map", "map1", "--planner", "teb"], ["bernstein", "navstack"]),
    (["--map", "map1", "--scorer", "naive,ppo"], ["naive", "n3d", "svm", "nbv", "q"]),
    (["--map", "map1", "--slam", "ptam"], ["own", "orbslam3"]),
    (["--map", "map1", "--variant", "ekf"], ["plain", "odom", "reloc-odom"]),
    (["--map", "no_such_map"], ["map1", "map7", "training"]),
    (["--map", "map1", "--task", "nowhere"], ["default", "reverse"]),
])
def test_eval_unknown_names_list_the_valid_ones(tmp_path, capsys, args, names):
    assert main(["eval", *args, "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert all(n in err for n in names), err
    assert not (tmp_path / "o").exists()  # stopped before any run


def test_eval_bad_map_file_stops_before_any_run_with_the_maps_message(tmp_path):
    bad = tmp_path / "mine.toml"
    bad.write_text('[map]\nname = "mine"\nsize = [6.0, 5.0]\n\n[tasks.default]\nstart = [1.0, 1.0, 0.0]\ngoal = [9.0, 1.0]\n')
    r = _run("eval", "--map", str(bad), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert str(bad) in r.stderr and "tasks.default.goal" in r.stderr and "outside the world" in r.stderr
    assert not (tmp_path / "o").exists()


def test_eval_not_built_options_say_so(tmp_path, capsys, monkeypatch):
    from splam_filter.core import shipped

    # every scorer ships for both camera profiles; a profile without one (here: NBV at 640x480 taken away) is refused
    monkeypatch.setitem(shipped.SHIPPED_BASELINES, "own_default",
                        {k: v for k, v in shipped.SHIPPED_BASELINES["own_default"].items() if k != "nbv"})
    for args, text in ((["--quick", "--ray", "no-address"], "is not a Ray address"),
                       (["--quick", "--scorer", "nbv", "--camera", "default"], "--threshold nbv="),
                       (["--quick", "--scorer", "nbv", "--camera", "default"], "shipped for: fast"),
                       (["--quick", "--max-steps", "3"], "flags of eval steps"),
                       (["--map", "map5", "--planner", "navstack", "--obstacle-layer"], "drop --obstacle-layer"),
                       (["steps", "--obstacle-layer"], "--obstacle-layer is a navigation flag"),
                       (["steps", "--metric-mode", "compass"], "--metric-mode is a navigation flag")):
        assert main(["eval", *args, "--out", str(tmp_path / "o")]) == 2
        assert text in capsys.readouterr().err


def test_named_experiments_run_every_scorer_with_the_shipped_artifacts():
    from splam_filter.experiments.named import named_experiment, plan_experiment

    p1 = plan_experiment(named_experiment("table1"), "/tmp/x")
    assert len(p1.specs) == 3 * 10 * (5 + 2)  # all five scorers with own SLAM (shipped svm, nbv); naive, q with ORB-SLAM3
    assert p1.not_run == () and {s.scorer for s in p1.specs} == {"naive", "n3d", "svm", "nbv", "q"}
    p2 = plan_experiment(named_experiment("table2"), "/tmp/x")
    assert len(p2.specs) == 3 * 15 * 2 * 3 and {s.planner for s in p2.specs} == {"navstack"}
    assert {s.slam for s in p2.specs} == {"orbslam3"} and p2.not_run == ()
    assert {s.variant for s in p2.specs} == {"plain", "odom", "reloc-odom"}
    demo = plan_experiment(named_experiment("demo"), "/tmp/x")  # the README's first command
    assert sorted(s.scorer for s in demo.specs) == ["naive", "q"] and {s.map for s in demo.specs} == {"training"}
    assert {(s.planner, s.start_facing, s.metric_window_m) for s in demo.specs} == {("bernstein-dir", "away_from_route", 3.0)}
    assert {s.slam for s in demo.specs} == {"own"} and {s.table for s in demo.specs} == {None}  # the shipped table


def test_report_of_fake_runs_counts_successes_per_row(tmp_path, capsys):
    from splam_filter.experiments.named import ExperimentConfig, Group, plan_experiment
    from splam_filter.experiments.runner import run_experiment
    from splam_filter.testing.fake_runs import fake_run_record

    cfg = ExperimentConfig("t", (Group(("map1",), scorers=("naive", "q")),), runs=3, rrd=False)
    plan = plan_experiment(cfg, tmp_path)
    run_experiment(plan, tmp_path, workers=0, run_fn=fake_run_record, progress=False)
    assert main(["report", str(tmp_path)]) == 0
    text = (tmp_path / "report.md").read_text()
    assert text in capsys.readouterr().out
    rows = [x for x in text.splitlines() if x.startswith("| map1:default")]
    assert len(rows) == 2 and all("| 2/3 |" in x for x in rows)  # seeds 0 and 2 of the fake reach the goal
    # path (all) = mean of 10, 11, 12 m; SLAM alive (all) = sim time 30 and 32 s of the successes, the failure
    # time 1 s of seed 1: mean 21 s
    header = [c.strip() for c in next(x for x in text.splitlines() if x.startswith("| map:task")).split("|")]
    cells = [c.strip() for c in rows[0].split("|")]
    assert cells[header.index("path m (all)")] == "11.0" and cells[header.index("SLAM alive s (all)")] == "21"
    assert "reward prior" in text  # the fake records say so


def test_a_user_written_map_file_goes_through_eval(tmp_path, capsys):
    from splam_filter.experiments.named import compose, plan_experiment
    from splam_filter.experiments.runner import run_experiment
    from splam_filter.testing.fake_runs import fake_run_record

    mine = tmp_path / "my_lab.toml"
    mine.write_text('[map]\nname = "my_lab"\nsize = [6.0, 5.0]\n\n[[walls]]\nsegment = [3.0, 0.0, 3.0, 3.0]\n\n'
                    '[tasks.default]\nstart = [1.0, 1.0, 0.0]\ngoal = [5.0, 1.0]\n')
    for planner in ("bernstein", "navstack"):
        cfg, explicit = compose(None, maps=str(mine), planners=planner, scorers="naive,n3d,q")
        plan = plan_experiment(cfg, tmp_path / planner)
        assert [s.map for s in plan.specs] == [str(mine)] * 3
        run_experiment(plan, tmp_path / planner, workers=0, run_fn=fake_run_record, progress=False)
    assert main(["report", str(tmp_path / "navstack")]) == 0
    assert "| my_lab.toml:default | navstack | own | plain | n3d | 1/1 |" in capsys.readouterr().out


def test_report_of_an_empty_folder_is_an_error(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    assert "no evaluation results" in capsys.readouterr().err


@pytest.mark.slow
def test_eval_quick_end_to_end(tmp_path):
    """The CI check: real MuJoCo, own SLAM, Ruckig<GlobalBernstein> with and without the Q filter."""
    out = tmp_path / "quick"
    r = _run("eval", "--quick", "--out", str(out), "--no-progress")
    assert r.returncode == 0, r.stderr[-3000:]
    lines = (out / "runs.jsonl").read_text().splitlines()
    recs = {json.loads(x)["scorer"]: json.loads(x) for x in lines}
    assert len(lines) == 2 and set(recs) == {"naive", "q"}
    for sc, rec in recs.items():
        assert rec["outcome"] in ("reached", "slam_failed", "slam_not_initialized", "collision", "planning_failed",
                                  "time_limit"), rec["message"]
        assert rec["map"] == "map1" and rec["planner"] == "bernstein" and rec["slam"] == "own"
        assert rec["sim_time_s"] > 0 and rec["path_length_m"] > 0 and rec["cycles"] >= 1
        assert rec["rrd"] and (out / "rrd" / rec["rrd"].split("/")[-1]).stat().st_size > 0
        # a SLAM failure records where it happened (true pose) and what the camera faced there; none: neither
        assert (rec["failure_reason"] is None) == (rec["failure_pose"] is None) == (rec["failure_view"] is None)
        assert (rec["failure_reason"] is None) == (rec["failure_decision"] is None) == (rec["failure_errors"] is None)
        if rec["failure_decision"] is not None and sc == "naive":
            assert rec["failure_decision"] in ("no_filter", "initialisation")
        if rec["failure_view"] is not None:
            assert len(rec["failure_pose"]) == 3 and "median_distance_m" in rec["failure_view"]
        # where the robot believed it was at the end: in the goal disc exactly when it reports reached
        assert rec["final_belief_error_m"] >= 0 and (rec["outcome"] == "reached") <= (rec["final_belief_to_goal_m"] <= 0.3)
    from rerun.chunk import RrdReader

    paths = {str(c.entity_path) for c in RrdReader(recs["q"]["rrd"]).stream()}
    assert any("slam/own" in p for p in paths) and any("plan" in p for p in paths)
    assert recs["q"]["generator"].startswith("SlamSafetyFilter<Ruckig<GlobalBernstein")
    assert recs["naive"]["generator"].startswith("Ruckig<GlobalBernstein") and recs["naive"]["vetoes"] == 0
    assert recs["q"]["table"].startswith("shipped own_fast") and "table: shipped own_fast" in r.stdout
    report = (out / "report.md").read_text()
    assert report in r.stdout
    assert sum(1 for x in report.splitlines() if x.startswith("| map1:default | bernstein | own | plain")) == 2
    # resuming runs nothing
    again = _run("eval", "--quick", "--out", str(out), "--no-progress")
    assert again.returncode == 0 and "0 new runs" in again.stdout
    assert len((out / "runs.jsonl").read_text().splitlines()) == 2


def test_threshold_flag_names_its_scorer():
    from splam_filter.cli import _thresholds
    from splam_filter.core.errors import ConfigError, UnknownNameError

    assert _thresholds("q=-7,n3d=100", ("naive", "q", "n3d")) == {"q": -7.0, "n3d": 100.0}
    assert _thresholds("-7", ("naive", "q")) == {"q": -7.0}  # one filtering scorer: a bare value is its
    with pytest.raises(ConfigError, match="say which scorer"):
        _thresholds("-7", ("naive", "q", "n3d"))
    with pytest.raises(UnknownNameError, match="naive, n3d, svm, nbv, q"):
        _thresholds("ppo=1", ("q",))
    with pytest.raises(ConfigError, match="not a number"):
        _thresholds("q=low", ("q",))


def test_view_names_a_missing_file(tmp_path):
    r = _run("view", str(tmp_path / "nope.rrd"))
    assert r.returncode == 2 and "nope.rrd" in r.stderr and "Traceback" not in r.stderr


@pytest.mark.slow
def test_demo_command_runs_end_to_end(tmp_path):
    """The README's first command, cut short (1 simulated second per run, in-process): both runs recorded, the
    summary printed.  (It once died on a flag only `eval` defines, before any run.)"""
    out = tmp_path / "demo"
    r = _run("demo", "--out", str(out), "--max-time", "1", "--workers", "0", "--no-progress")
    assert r.returncode == 0, r.stderr[-2000:]
    recs = [json.loads(x) for x in (out / "runs.jsonl").read_text().splitlines() if x.strip()]
    assert sorted(x["scorer"] for x in recs) == ["naive", "q"] and (out / "report.md").exists()
    assert "demo: what each run did" in r.stdout
