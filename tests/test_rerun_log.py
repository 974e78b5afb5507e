import numpy as np

from splam_filter.core import CameraModel, EventHub, Pose2D, TrackingState, Trajectory
from splam_filter.rerun_log import Paths, RerunLogger


def test_logger_writes_entities_from_events(tmp_path):
    from rerun.chunk import RrdReader

    path = tmp_path / "run.rrd"
    hub = EventHub()
    with RerunLogger(path).attach(hub) as log:
        log.log_camera(CameraModel.from_fovy(64, 48, 60))
        for i in range(3):
            hub.emit("sim.frame", i / 30, frame_index=i, image=np.zeros((48, 64, 3), np.uint8),
                     gt_world_from_camera=np.eye(4), gt_pose=Pose2D(i, 0, 0), odom_pose=Pose2D(i, 0.1, 0))
            hub.emit("slam.frame", i / 30, frame_index=i, backend="own", tracking=TrackingState.OK,
                     world_from_camera=np.eye(4), points_world=np.random.default_rng(i).random((5, 3)))
        hub.emit("plan.trajectory", 0.1, generator="x", trajectory=Trajectory([0, 1], [[0, 0, 0], [1, 0, 0]], [1, 1]))
    paths = {str(c.entity_path) for c in RrdReader(path).stream()}
    for p in (Paths.CAMERA, Paths.TRAJ_GT, Paths.TRAJ_ODOM, Paths.PLAN, Paths.slam("own", "points")):
        assert "/" + p in paths or p in paths, (p, paths)


def test_learning_events_only_with_a_prefix(tmp_path):
    from rerun.chunk import RrdReader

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
    paths = {str(c.entity_path).lstrip("/") for c in RrdReader(path).stream()}
    for p in ("learning/step/reward", "learning/step/n3d", "learning/episode/steps", "learning/episode/return",
              "log/learning", "world/learning/odometry"):
        assert p in paths, (p, paths)
    assert not any(p.startswith("world/slam") for p in paths)  # filtered out by the prefix
