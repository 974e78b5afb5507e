"""The rerun logger: a run's events written to an .rrd and read back with rerun's own reader (entities, timelines,
rates, the stored blueprint), the learning layout, and the viewer launcher."""

import math
import os
import stat

import numpy as np
import pytest

from splam_filter.core import CameraModel, EventHub, Pose2D, TrackingState, Trajectory
from splam_filter.core.errors import ConfigError, InvalidInputError, NoSafeActionError, ViewerNotFoundError
from splam_filter.rerun_log import Paths, RerunConfig, RerunLogger, inspect_rrd, view

CAMERA = CameraModel.from_fovy(64, 48, 60)


def _decisions():
    """Two real filter decisions: the straight step is safe, a sharp turn is vetoed (recovery candidates)."""
    from splam_filter.core.filter import FilterConfig, SlamSafetyFilter
    from splam_filter.core.types import Goal, PlanningRequest
    from splam_filter.testing.fakes import FakeFunctionScorer, FakeStraightLineGenerator, fake_wall_perception

    f = SlamSafetyFilter(FakeStraightLineGenerator(),
                         FakeFunctionScorer(lambda s: 1.0 if s.heading_change_rad <= math.radians(10) + 1e-9 else -1.0),
                         FilterConfig(threshold=0.0))
    start = Pose2D(2.0, 2.0, 0.0)
    safe = f.plan(PlanningRequest(start, Goal(5.0, 2.0), perception=fake_wall_perception(start)))
    vetoed = f.plan(PlanningRequest(start, Goal(2.0, 0.5), perception=fake_wall_perception(start)))
    return safe.interventions[-1], vetoed.interventions[-1]


def _run(hub, n_frames=60, backend="own"):
    """A fake closed loop at 30 Hz: frames, SLAM (points 1 m in front of an identity camera), plans, decisions."""
    safe, vetoed = _decisions()
    for i in range(n_frames):
        t = i / 30
        hub.emit("sim.frame", t, frame_index=i, image=np.full((48, 64, 3), i % 255, np.uint8),
                 gt_world_from_camera=np.eye(4), gt_pose=Pose2D(0.01 * i, 0, 0), odom_pose=Pose2D(0.01 * i, 0.1, 0))
        state = TrackingState.LOST if i == 31 else TrackingState.OK
        pts = np.random.default_rng(i).uniform(-0.3, 0.3, (8, 3)) + [0.0, 0.0, 1.0]
        hub.emit("slam.frame", t, frame_index=i, backend=backend, tracking=state, world_from_camera=np.eye(4),
                 points_world=pts)
        if i in (10, 40):  # a planning cycle: the decision carries the planner's own clock (0 s)
            d = safe if i == 10 else vetoed
            hub.emit("filter.decision", 0.0, decision=d, generator=d.generator)
            hub.emit("plan.trajectory", t, generator="x", trajectory=Trajectory([0, 1], [[0, 0, 0], [1, 0, 0]], [1, 1]))
    return safe, vetoed


def test_a_run_is_read_back_with_every_expected_entity_and_the_blueprint(tmp_path):
    path = tmp_path / "run.rrd"
    hub = EventHub()
    with RerunLogger(path).attach(hub) as log:
        from splam_filter.sim.maps import load_map

        log.log_map(load_map("training"))
        log.log_camera(CAMERA)
        safe, vetoed = _run(hub)
    assert safe.verdict.value == "safe" and vetoed.vetoed and len(vetoed.candidates) > 0
    c = inspect_rrd(path)
    expected = [Paths.MAP, Paths.CAMERA, Paths.KEYPOINTS, Paths.ROBOT_GT, Paths.TRAJ_GT + "/0000",
                Paths.TRAJ_ODOM + "/0000", Paths.slam("own", "trajectory") + "/0000", Paths.slam("own", "points"),
                Paths.PLAN, Paths.STEP, Paths.STEPS + "/0000", Paths.STEPS + "/0001", Paths.CANDIDATES, Paths.CHOSEN,
                Paths.Q, Paths.Q_THRESHOLD, Paths.N3D, Paths.slam_metric("own", "state"), Paths.LOG_FILTER]
    missing = [p for p in expected if p not in c.entities]
    assert not missing, (missing, sorted(c.entities))
    assert {Paths.TIMELINE_SIM, Paths.TIMELINE_FRAME} <= c.timelines
    assert c.rows[Paths.CAMERA]["EncodedImage:blob"] >= 1
    assert c.rows[Paths.STEP]["LineStrips3D:labels"] == 2  # each checked step labelled (verdict, Q, N3D)
    assert c.rows[Paths.CHOSEN].get("LineStrips3D:strips", 0) == 1  # only the veto chose a recovery
    assert c.rows[Paths.CHOSEN].get("Clear:is_recursive", 0) == 1  # ... the safe step cleared it
    # the blueprint is stored in the file: the views the issue asks for, on the sim-time timeline
    assert c.n_blueprints == 1 and c.time_panel_timeline == Paths.TIMELINE_SIM
    kinds = {(k, o) for k, _n, o in c.views}
    assert {("3D", Paths.WORLD), ("2D", Paths.CAMERA), ("TimeSeries", "metrics/slam"),
            ("TimeSeries", "metrics/filter"), ("TextLog", "log")} <= kinds
    names = " ".join(n for _k, n, _o in c.views)
    assert "top-down" in names and "Q" in names and "N3D" in names and "SLAM state" in names


def test_planner_events_are_placed_on_the_sim_time_of_the_last_frame(tmp_path):
    from rerun.chunk import RrdReader

    path = tmp_path / "run.rrd"
    hub = EventHub()
    with RerunLogger(path).attach(hub):
        _run(hub)
    times = []
    for chunk in RrdReader(path).stream():
        if str(chunk.entity_path).lstrip("/") == Paths.Q:
            b = chunk.to_record_batch()
            times += [v.value / 1e9 if hasattr(v, "value") else v.total_seconds()
                      for v in b.column(Paths.TIMELINE_SIM)]
    assert times == pytest.approx([10 / 30, 40 / 30], abs=1e-6)  # not the planner's 0 s


def test_images_poses_and_points_are_rate_limited_and_state_changes_always_logged(tmp_path):
    path = tmp_path / "run.rrd"
    hub = EventHub()
    with RerunLogger(path, config=RerunConfig(image_max_hz=2.0, pose_max_hz=10.0, points_max_hz=5.0)).attach(hub) as log:
        log.log_camera(CAMERA)
        _run(hub, n_frames=60)  # 2 s at 30 Hz
    c = inspect_rrd(path)
    assert c.rows[Paths.CAMERA]["EncodedImage:blob"] == 4  # t = 0, 0.5, 1.0, 1.5 s
    assert c.rows[Paths.KEYPOINTS]["Points2D:positions"] == 4  # drawn on the logged images only
    assert c.rows[Paths.slam("own", "points")]["Points3D:positions"] == 10
    assert c.rows[Paths.ROBOT_GT]["Transform3D:translation"] == 20
    # 20 samples at 10 Hz, plus the LOST frame (31) and the OK frame after it (32)
    assert c.rows[Paths.slam_metric("own", "state")]["Scalars:scalars"] == 22
    # no limits: every frame
    path2 = tmp_path / "all.rrd"
    hub = EventHub()
    with RerunLogger(path2, config=RerunConfig(image_max_hz=None, pose_max_hz=None, points_max_hz=None)).attach(hub):
        _run(hub, n_frames=60)
    c2 = inspect_rrd(path2)
    assert c2.rows[Paths.CAMERA]["EncodedImage:blob"] == 60 and c2.rows[Paths.ROBOT_GT]["Transform3D:translation"] == 60
    # image_every still works (the demo's old knob) together with the rate
    path3 = tmp_path / "every.rrd"
    hub = EventHub()
    with RerunLogger(path3, config=RerunConfig(image_max_hz=None), image_every=7).attach(hub):
        _run(hub, n_frames=60)
    assert inspect_rrd(path3).rows[Paths.CAMERA]["EncodedImage:blob"] == 9  # frames 0, 7, ..., 56


def test_trajectories_are_sent_in_pieces_that_join(tmp_path):
    path = tmp_path / "run.rrd"
    hub = EventHub()
    with RerunLogger(path, config=RerunConfig(pose_max_hz=None, trajectory_piece=16)).attach(hub):
        _run(hub, n_frames=60)
    c = inspect_rrd(path)
    pieces = sorted(e for e in c.entities if e.startswith(Paths.TRAJ_GT + "/"))
    assert len(pieces) == 4  # 60 points, 16 per piece, each piece starting at the previous one's last point
    from rerun.chunk import RrdReader

    last = {}
    for chunk in RrdReader(path).stream():
        e = str(chunk.entity_path).lstrip("/")
        if e in pieces:
            last[e] = chunk.to_record_batch().column("LineStrips3D:strips").to_pylist()[-1][0]
    for a, b in zip(pieces, pieces[1:]):
        assert last[a][-1] == last[b][0]


def test_the_decision_with_no_safe_candidate_is_logged_too(tmp_path):
    from splam_filter.core.filter import FilterConfig, SlamSafetyFilter
    from splam_filter.core.types import Goal, PlanningRequest
    from splam_filter.testing.fakes import FakeConstantScorer, FakeStraightLineGenerator, fake_wall_perception

    path = tmp_path / "run.rrd"
    hub = EventHub()
    with RerunLogger(path).attach(hub):
        f = SlamSafetyFilter(FakeStraightLineGenerator(), FakeConstantScorer(-1.0), FilterConfig(threshold=0.0), hub=hub)
        start = Pose2D(2.0, 2.0, 0.0)
        with pytest.raises(NoSafeActionError):
            f.plan(PlanningRequest(start, Goal(5.0, 2.0), perception=fake_wall_perception(start)))
    c = inspect_rrd(path)
    assert Paths.CANDIDATES in c.entities and Paths.STEP in c.entities and Paths.LOG_FILTER in c.entities


def test_learning_events_only_with_a_prefix_and_the_learning_layout(tmp_path):
    path = tmp_path / "train.rrd"
    hub = EventHub()
    with RerunLogger(path).attach(hub, prefix="learning."):
        for ep in range(2):
            for k in range(3):
                hub.emit("slam.frame", k, frame_index=k, backend="own", tracking=TrackingState.OK,
                         world_from_camera=np.eye(4), points_world=np.zeros((1, 3)))
                hub.emit("learning.step", k, action=1, reward=-5.0, n3d=300.0, dtheta_rad=0.2, pose=Pose2D(k, 0, 0))
            hub.emit("learning.episode", 3.0, steps=3, return_=-15.0, termination="slam_failure", truncation=None,
                     reason="lost")
    c = inspect_rrd(path)
    for p in ("learning/step/reward", "learning/step/n3d", "learning/episode/steps", "learning/episode/return",
              "log/learning", "world/learning/odometry"):
        assert p in c.entities, (p, c.entities)
    assert not any(p.startswith("world/slam") for p in c.entities)  # filtered out by the prefix
    assert c.time_panel_timeline == Paths.TIMELINE_STEP
    assert ("TimeSeries", "learning/step") in {(k, o) for k, _n, o in c.views}


def test_no_blueprint_when_asked_and_config_is_validated(tmp_path):
    path = tmp_path / "bare.rrd"
    with RerunLogger(path, config=RerunConfig(blueprint=False)):
        pass
    assert inspect_rrd(path).n_blueprints == 0
    for bad in (dict(image_every=0), dict(image_max_hz=0.0), dict(jpeg_quality=101), dict(trajectory_piece=1),
                dict(pose_max_hz=-1.0)):
        with pytest.raises(ConfigError):
            RerunConfig(**bad)
    with pytest.raises(TypeError):
        RerunLogger(tmp_path / "x.rrd", config={"image_every": 2})  # type: ignore[arg-type]


def test_view_opens_the_viewer_or_says_how_to_install_it(tmp_path, monkeypatch):
    import splam_filter.rerun_log as rl

    rrd = tmp_path / "run.rrd"
    with RerunLogger(rrd):
        pass
    with pytest.raises(InvalidInputError):
        view(tmp_path / "missing.rrd")
    monkeypatch.setattr(rl, "find_viewer", lambda: None)
    with pytest.raises(ViewerNotFoundError, match="pip install 'rerun-sdk") as ei:
        view(rrd)
    assert isinstance(ei.value, ImportError)  # a DependencyNotInstalled
    # a stand-in viewer executable: view() runs it with the file
    fake = tmp_path / "rerun"
    out = tmp_path / "argv.txt"
    fake.write_text(f"#!/bin/sh\necho \"$1\" > {out}\n")
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setattr(rl, "find_viewer", lambda: str(fake))
    proc = view(rrd, wait=True)
    assert proc.returncode == 0 and out.read_text().strip() == str(rrd)
    # the real lookup finds the SDK's own executable in this environment (it ships with rerun-sdk)
    monkeypatch.undo()
    exe = rl.find_viewer()
    assert exe is None or os.access(exe, os.X_OK)
