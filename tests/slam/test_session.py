"""SlamSession (a perception source: track, metric frame, event) and SlamJudge (the failure judgement), on a scripted fake."""

import math

import numpy as np
import pytest

from splam_filter.core.errors import InvalidInputError
from splam_filter.core.events import EventHub, Kinds
from splam_filter.core.protocols import SlamOutput
from splam_filter.core.types import CameraModel, Pose2D, TrackingState, camera_mount
from splam_filter.core.protocols import PerceptionSource, SensorFrame
from splam_filter.slam.session import SlamJudge, SlamSession

MOUNT = camera_mount(0.0, 0.0, 0.3)
CAM = CameraModel.from_fovy(320, 240, math.radians(45.0))


class FakeFrame:
    def __init__(self, i, pose):
        self.index, self.timestamp_s, self.image = i, i / 30.0, np.zeros((240, 320, 3), np.uint8)
        self.odometry = pose
        self.world_from_camera = pose.world_from_base() @ MOUNT


class FakeScriptedSlam:
    """Reports the true camera pose at half scale (a similarity of the truth) with two map points, then LOST."""

    def __init__(self, frames, lost_from):
        self.frames, self.lost_from, self.i = frames, lost_from, 0

    def track(self, image, t):
        fr = self.frames[self.i]
        self.i += 1
        if self.i > self.lost_from:
            return SlamOutput(t, TrackingState.LOST, None, np.zeros((0, 3)), 2, 0)
        T = fr.world_from_camera.copy()
        T[:3, 3] *= 0.5
        pts = np.array([[2.0, 0.0, 0.3], [2.0, 0.5, 0.6]]) * 0.5
        return SlamOutput(t, TrackingState.OK, T, pts, 2, 0)


def test_session_judges_fits_the_metric_frame_and_emits_world_poses():
    frames = [FakeFrame(i, Pose2D(0.02 * i, 0.001 * i * i, 0.01 * i)) for i in range(60)]
    hub = EventHub()
    got = []
    hub.subscribe(got.append, Kinds.SLAM_FRAME)
    s = SlamSession(FakeScriptedSlam(frames, lost_from=50), MOUNT, CAM, hub=hub, backend_name="fake")
    judge = SlamJudge(s)
    assert isinstance(s, PerceptionSource) and s.tracking_state is TrackingState.NOT_INITIALIZED
    for fr in frames[:50]:
        s.feed(SensorFrame(fr.index, fr.timestamp_s, fr.image, fr.odometry))  # sensor data only
        assert not judge.judge(fr).failed
    assert s.initialized and s.tracking and s.metric is not None and s.metric.world_from_slam.scale == pytest.approx(2.0)
    p = s.perception()
    assert np.allclose(p.points_world, [[2.0, 0.0, 0.3], [2.0, 0.5, 0.6]], atol=1e-6)
    assert np.allclose(p.world_from_camera, frames[49].world_from_camera, atol=1e-6)
    assert s.tracking_state is TrackingState.OK
    est = s.pose_estimate()  # the base pose through the metric frame: the true one (the fake is a similarity of it)
    assert est is not None and np.allclose(est.as_array(), frames[49].odometry.as_array(), atol=1e-6)
    out = s.feed(frames[50])
    v = judge.judge(frames[50])
    assert out.tracking is TrackingState.LOST and s.tracking_state is TrackingState.LOST
    assert v.failed and v.reason.name == "LOST" and judge.first_failure is v and s.perception() is None
    assert s.pose_estimate() is None
    assert len(got) == 51 and got[-1].payload["world_from_camera"] is None and got[-1].payload["backend"] == "fake"
    assert s.backend_time_s >= 0 and s.n_frames == 51


def test_session_needs_a_backend_and_a_camera_for_perception():
    with pytest.raises(InvalidInputError):
        SlamSession(object(), MOUNT)
    s = SlamSession(FakeScriptedSlam([], 0), MOUNT)
    with pytest.raises(InvalidInputError, match="CameraModel"):
        s.perception()
    with pytest.raises(InvalidInputError, match="feed the frame"):
        SlamJudge(s).judge(object())  # nothing fed yet
    with pytest.raises(InvalidInputError, match="SlamSession"):
        SlamJudge(object())


class FakeCollapsingSlam(FakeScriptedSlam):
    """Tracks every frame, but from ``collapse_from`` on reports positions at a quarter of the scale before:
    SLAM's scale collapsing while it still says OK."""

    def __init__(self, frames, collapse_from):
        super().__init__(frames, lost_from=len(frames) + 1)
        self.collapse_from = collapse_from

    def track(self, image, t):
        out = super().track(image, t)
        if self.i > self.collapse_from:
            T = out.slam_from_camera.copy()
            T[:3, 3] *= 0.25
            out = SlamOutput(t, out.tracking, T, out.points_slam, 2, 0)
        return out


def test_perception_and_pose_estimate_agree_when_the_metric_frame_goes_bad():
    frames = [FakeFrame(i, Pose2D(0.03 * i, 0.0, 0.0)) for i in range(120)]
    s = SlamSession(FakeCollapsingSlam(frames, collapse_from=60), MOUNT, CAM, backend_name="fake")
    seen = []
    for fr in frames:
        s.feed(SensorFrame(fr.index, fr.timestamp_s, fr.image, fr.odometry))
        m = s.metric
        seen.append((s.tracking, m is not None and m.trustworthy, s.perception() is not None, s.pose_estimate() is not None))
    assert all(t for t, *_ in seen)  # the backend tracked every frame
    assert all(p == e == u for _, u, p, e in seen)  # perception exactly when pose_estimate, exactly when trustworthy
    assert seen[59][1] and not seen[-1][1]  # trusted before the collapse, not after it
    assert not s.usable() and s.perception() is None and s.pose_estimate() is None


def test_unusable_reason_says_why_no_perception_is_served():
    frames = [FakeFrame(i, Pose2D(0.03 * i, 0.0, 0.0)) for i in range(120)]
    s = SlamSession(FakeCollapsingSlam(frames, collapse_from=60), MOUNT, CAM, backend_name="fake")
    reasons = []
    for fr in frames:
        s.feed(SensorFrame(fr.index, fr.timestamp_s, fr.image, fr.odometry))
        reasons.append(s.unusable_reason())
        assert (reasons[-1] is None) == s.usable()
    assert reasons[0] == "no_metric_frame" and reasons[59] is None and reasons[-1] == "metric_frame_untrusted"
    lost = SlamSession(FakeScriptedSlam(frames, lost_from=5), MOUNT, CAM, backend_name="fake")
    for fr in frames[:6]:
        lost.feed(SensorFrame(fr.index, fr.timestamp_s, fr.image, fr.odometry))
    assert lost.unusable_reason() == "not_tracking"


def test_anchored_perception_places_the_tracked_points_at_the_believed_camera():
    frames = [FakeFrame(i, Pose2D(0.03 * i, 0.0, 0.0)) for i in range(120)]
    s = SlamSession(FakeCollapsingSlam(frames, collapse_from=60), MOUNT, CAM, backend_name="fake")
    for fr in frames[:60]:
        s.feed(SensorFrame(fr.index, fr.timestamp_s, fr.image, fr.odometry))
    p = s.perception()  # trusted: at the true pose, the anchored perception is the fitted one
    a = s.anchored_perception(frames[59].odometry)
    assert np.allclose(a.points_world, p.points_world, atol=1e-6)
    assert np.allclose(a.world_from_camera, p.world_from_camera, atol=1e-6)
    moved = Pose2D(1.0, 0.5, 0.3)  # anywhere else: the same points relative to the camera, the camera there
    b = s.anchored_perception(moved)
    assert np.allclose(b.world_from_camera, moved.world_from_base() @ MOUNT, atol=1e-9)

    def rel(q):
        T = np.linalg.inv(q.world_from_camera)
        return q.points_world @ T[:3, :3].T + T[:3, 3]

    assert np.allclose(rel(b), rel(p), atol=1e-6)
    for fr in frames[60:]:  # the scale collapses: no perception, but the anchored one at the fit's scale
        s.feed(SensorFrame(fr.index, fr.timestamp_s, fr.image, fr.odometry))
    assert s.perception() is None and s.unusable_reason() == "metric_frame_untrusted"
    c = s.anchored_perception(frames[-1].odometry)
    m = s.metric
    assert c.alignment_residual_m == pytest.approx(m.rms_residual_m) and c.alignment_residual_m > 0
    out = s.last
    d_slam = np.linalg.norm(out.points_slam - out.slam_from_camera[:3, 3], axis=1)
    assert np.allclose(np.linalg.norm(rel(c), axis=1), m.world_from_slam.scale * d_slam, atol=1e-6)
    with pytest.raises(InvalidInputError, match="Pose2D"):
        s.anchored_perception((0.0, 0.0, 0.0))
    lost = SlamSession(FakeScriptedSlam(frames, lost_from=30), MOUNT, CAM, backend_name="fake")
    for fr in frames[:31]:
        lost.feed(SensorFrame(fr.index, fr.timestamp_s, fr.image, fr.odometry))
    assert lost.anchored_perception(frames[30].odometry) is None  # not tracking: nothing to place
