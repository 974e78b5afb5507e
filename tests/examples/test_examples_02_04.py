"""Smoke tests: examples 02-04 run with a tiny budget, return 0 and show what they are about."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

from splam_filter.core.filter import Verdict

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def load(stem: str):
    spec = importlib.util.spec_from_file_location(f"example_{stem[:2]}", EXAMPLES / f"{stem}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look the module up
    spec.loader.exec_module(mod)
    return mod


def test_example_02_one_safe_step_and_one_vetoed_step_with_recovery(capsys, tmp_path):
    ex = load("02_bernstein_with_filter")
    rrd = tmp_path / "02.rrd"
    assert ex.main(["--rrd", str(rrd)]) == 0
    text = capsys.readouterr().out
    assert "SlamSafetyFilter<Ruckig<Bernstein(degree=7)>>" in text
    assert "LEARNED" in text and "SYNTHETIC" in text
    assert "verdict   : safe" in text and "verdict   : vetoed_recovered" in text and "commit    : the recovery arc" in text
    assert rrd.is_file() and rrd.stat().st_size > 1000

    out = ex.run(ex.Args())
    safe, vetoed = out["decisions"]
    p_safe, p_vetoed = out["plans"]
    args = ex.Args()
    assert safe.verdict is Verdict.SAFE and safe.step_score >= safe.threshold
    assert vetoed.verdict is Verdict.VETOED_RECOVERED and vetoed.step_score < vetoed.threshold
    assert vetoed.chosen is not None and vetoed.chosen.safe and vetoed.chosen.score >= vetoed.threshold
    # the recovery arc is the start of the executed plan, the replan follows from the splice time on
    tr = p_vetoed.trajectory
    rec = vetoed.recovery
    np.testing.assert_allclose(tr.poses[: len(rec)], rec.poses, atol=1e-9)
    assert p_vetoed.commit is not None and p_vetoed.commit.end_index == len(rec) - 1
    np.testing.assert_allclose(p_vetoed.prefix_to_execute(1.0).poses, rec.poses, atol=1e-12)
    assert tr.t_s[0] < tr.t_s[p_vetoed.commit.end_index] < tr.t_s[-1]
    for plan, (gx, gy) in ((p_safe, (args.safe_goal_x, args.safe_goal_y)), (p_vetoed, (args.turn_goal_x, args.turn_goal_y))):
        np.testing.assert_allclose(plan.trajectory.poses[0, :2], [3.5, 8.675], atol=1e-9)
        np.testing.assert_allclose(plan.trajectory.poses[-1, :2], [gx, gy], atol=1e-6)
    assert out["n_points"] > 100  # the rich east wall is in view


def test_example_02_perception_has_no_points_on_plain_walls():
    ex = load("02_bernstein_with_filter")
    from splam_filter.core.types import Pose2D
    from splam_filter.sim.maps import load_map

    spec = load_map("training")
    cam = ex.CameraModel.from_fovy(640, 480, 45.0, ex.camera_mount(0.1, 0.0, 0.3))
    facing_plain = ex.synthetic_perception(spec, Pose2D(3.5, 7.0, np.pi / 2), cam, np.random.default_rng(0), 2000)
    pts = facing_plain.points_world
    assert not np.any(pts[:, 1] > 9.9)  # nothing on the plain wall it faces
    facing_rich = ex.synthetic_perception(spec, Pose2D(3.5, 5.0, 0.0), cam, np.random.default_rng(0), 2000)
    assert len(facing_rich.points_world) > 300 and np.all(facing_rich.points_world[:, 0] > 3.5)


def test_example_03_nav_stack_on_an_online_costmap(capsys):
    ex = load("03_nav_stack_with_filter")
    out = ex.run(ex.Args(quick=True))
    text = capsys.readouterr().out
    assert "SlamSafetyFilter<NavStack<InformedRRT*, TEB>>" in text and "200 iterations" in text
    assert "verdict    : " in text and "LEARNED" in text and "SYNTHETIC" in text
    d, plan, grid = out["decision"], out["plan"], out["grid"]
    assert d.verdict in (Verdict.SAFE, Verdict.VETOED_RECOVERED)
    assert grid.unknown is not None and grid.unknown.mean() > 0.5  # built from a few scans: most of the map unseen
    assert grid.occupied.sum() > 100
    np.testing.assert_allclose(plan.trajectory.poses[0, :2], [2.0, 1.5], atol=1e-6)
    assert np.hypot(*(plan.trajectory.poses[-1, :2] - [8.0, 6.0])) < 0.3


def test_example_03_main_returns_zero_and_parses_quick(monkeypatch):
    ex = load("03_nav_stack_with_filter")
    seen = []
    monkeypatch.setattr(ex, "run", lambda args: seen.append(args))
    assert ex.main(["--quick", "--seed", "4"]) == 0
    assert seen == [ex.Args(quick=True, seed=4)]


def test_example_04_ruckig_keeps_the_limits_and_stops_at_cusps(capsys):
    ex = load("04_ruckig_over_ompl_path")
    assert ex.main(["--quick"]) == 0
    text = capsys.readouterr().out
    assert "InformedRRT* (bare)" in text and "duration (s)" in text and "|j| max" in text
    out = ex.run(ex.Args(quick=True))
    cfg, ruck, const = out["config"], out["rows"]["ruckig"], out["rows"]["constant speed"]
    assert ruck["v max forward (m/s)"] <= cfg.v_max_forward_mps * (1 + 1e-6)
    assert ruck["v max backward (m/s)"] <= cfg.v_max_backward_mps * (1 + 1e-6)
    assert ruck["|a| max (m/s^2)"] <= cfg.a_max_mps2 * 1.02
    assert ruck["|j| max (m/s^3)"] <= cfg.j_max_mps3 * 1.03
    assert ruck["speed at cusps (m/s)"] < 0.01 and ruck["speed at start, end (m/s)"] < 0.01
    assert const["speed at cusps (m/s)"] > 0.1  # what the constant-speed timing gets wrong
    tr, path = out["trajectory"], out["plan"].info["path_poses"]
    np.testing.assert_allclose(tr.poses[[0, -1]], path[[0, -1]], atol=1e-9)
    assert np.all(np.diff(tr.t_s) > 0) and tr.duration_s > out["plan"].trajectory.duration_s
