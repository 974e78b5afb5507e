import math

import numpy as np
import pytest

from splam_filter.core import (
    CameraModel,
    Goal,
    InvalidInputError,
    InvalidTrajectoryError,
    NoPathError,
    OccupancyGrid,
    PerceptionState,
    PlanningRequest,
    PlanStatus,
    Pose2D,
    Trajectory,
    camera_mount,
    wrap_angle,
)


def _line(n=5, x0=0.0, direction=1):
    t = np.arange(n, dtype=float)
    poses = np.column_stack([x0 + np.arange(n) * 0.5 * direction, np.zeros(n), np.zeros(n)])
    return Trajectory(t, poses, np.full(n, direction))


def test_pose_rejects_nan():
    with pytest.raises(InvalidInputError):
        Pose2D(float("nan"), 0, 0)
    with pytest.raises(InvalidInputError):
        Goal(0, 0, tolerance_m=0)


@pytest.mark.parametrize(
    "t,poses,d,msg",
    [
        ([0.0], [[0, 0, 0]], [1], "at least 2"),
        ([0, 1], [[0, 0, 0]], [1, 1], "shape"),
        ([0, 0], [[0, 0, 0], [1, 0, 0]], [1, 1], "strictly increasing"),
        ([0, 1], [[0, 0, 0], [np.nan, 0, 0]], [1, 1], "NaN"),
        ([0, 1], [[0, 0, 0], [1, 0, 0]], [1, 0], "direction"),
    ],
)
def test_trajectory_validation(t, poses, d, msg):
    with pytest.raises(InvalidTrajectoryError, match=msg):
        Trajectory(t, poses, d)


def test_trajectory_is_read_only_and_measures():
    tr = _line()
    with pytest.raises(ValueError):
        tr.poses[0, 0] = 1.0
    assert tr.length_m == pytest.approx(2.0)
    assert tr.duration_s == pytest.approx(4.0)
    assert tr.sample(1.5).x == pytest.approx(0.75)
    assert tr.sample(99).x == pytest.approx(2.0)


def test_sample_interpolates_yaw_across_pi():
    tr = Trajectory([0, 1], [[0, 0, math.pi - 0.1], [0, 0, -math.pi + 0.1]], [1, 1])
    assert abs(abs(tr.sample(0.5).yaw) - math.pi) < 1e-9


def test_then_joins_and_refuses_gaps():
    a = _line()
    b = _line(x0=2.0, direction=-1)
    j = a.then(b)
    assert len(j) == len(a) + len(b) - 1
    assert np.all(np.diff(j.t_s) > 0)
    assert j.direction[len(a) - 1] == -1
    with pytest.raises(InvalidTrajectoryError, match="gap"):
        a.then(_line(x0=5.0))


def test_grid_lookup_and_out_of_bounds_is_occupied():
    occ = np.zeros((10, 20), bool)
    occ[5, 10] = True
    g = OccupancyGrid(occ, 0.1, (1.0, 2.0))
    assert g.extent_xy == pytest.approx((1.0, 3.0, 2.0, 3.0))
    assert g.is_occupied([1.0 + 1.05, 2.0 + 0.55])
    assert not g.is_occupied([1.05, 2.05])
    assert g.is_occupied([0.0, 0.0])


def test_camera_from_fovy_and_mount():
    cam = CameraModel.from_fovy(640, 480, 60.0)
    assert cam.fy == pytest.approx(240 / math.tan(math.radians(30)))
    M = camera_mount(0.1, 0.0, 0.3)
    # the optical axis (camera z) points along base x; image down (camera y) along -base z
    assert np.allclose(M[:3, 2], [1, 0, 0]) and np.allclose(M[:3, 1], [0, 0, -1])
    down = camera_mount(0, 0, 0.3, pitch_rad=0.2)
    assert down[2, 2] < 0


def test_perception_state_validates():
    cam = CameraModel.from_fovy(64, 48, 60)
    ps = PerceptionState(np.zeros((0, 3)), np.eye(4), cam)
    assert ps.points_world.shape == (0, 3)
    with pytest.raises(InvalidInputError):
        PerceptionState(np.array([[np.nan, 0, 0]]), np.eye(4), cam)
    with pytest.raises(InvalidInputError):
        PerceptionState(np.zeros((1, 3)), np.eye(3), cam)


def test_request_type_checks_and_error_status():
    with pytest.raises(InvalidInputError):
        PlanningRequest(start=(0, 0, 0), goal=Goal(1, 1))  # type: ignore[arg-type]
    assert NoPathError("x").status is PlanStatus.NO_PATH


def test_wrap_angle():
    assert wrap_angle(3 * math.pi) == pytest.approx(-math.pi)
    assert np.allclose(wrap_angle(np.array([0.1, -0.1])), [0.1, -0.1])


def test_core_imports_numpy_only():
    import subprocess
    import sys

    code = (
        "import sys, splam_filter.core, splam_filter.core.types, splam_filter.core.events;"
        "bad=[m for m in ('scipy','cv2','mujoco','casadi','ompl','rerun','ruckig') if m in sys.modules];"
        "print(','.join(bad))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "", f"splam_filter.core imported heavy modules: {out}"
