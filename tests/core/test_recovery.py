import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from splam_filter.core.errors import ConfigError, InvalidInputError
from splam_filter.core.recovery import (
    RecoveryConfig,
    grid_validity,
    recovery_candidates,
    recovery_set,
)
from splam_filter.core.types import Direction, OccupancyGrid, Pose2D, Trajectory, wrap_angle


def test_default_count_and_deviations():
    cfg = RecoveryConfig()
    d = np.degrees(cfg.deviations_rad())
    np.testing.assert_allclose(d, np.arange(-30, 31, 2), atol=1e-9)
    assert cfg.n_candidates == 62
    assert RecoveryConfig(max_deviation_rad=math.radians(28)).n_candidates == 58
    assert len(recovery_candidates(Pose2D(0, 0, 0))) == 62
    assert RecoveryConfig(directions=(Direction.FORWARD,)).n_candidates == 31


@settings(max_examples=40, deadline=None, derandomize=True)
@given(st.floats(-5, 5), st.floats(-5, 5), st.floats(-math.pi, math.pi - 1e-6))
def test_arcs_are_one_metre_within_30_deg_and_circular(x, y, yaw):
    start = Pose2D(x, y, yaw)
    rs = recovery_set(start, t0_s=2.0)
    for c in rs.candidates:
        tr = c.trajectory
        assert isinstance(tr, Trajectory)
        np.testing.assert_allclose(tr.poses[0], start.as_array(), atol=1e-12)
        assert tr.length_m == pytest.approx(1.0, abs=1e-3)  # chords of a 1 m arc
        dyaw = wrap_angle(tr.poses[:, 2] - yaw)
        assert np.max(np.abs(dyaw)) <= math.radians(30) + 1e-9
        assert float(dyaw[-1]) == pytest.approx(c.deviation_rad, abs=1e-9)
        assert np.all(np.diff(np.abs(dyaw)) >= -1e-12)  # monotone heading
        assert set(tr.direction.tolist()) == {int(c.direction)}
        # rest-to-rest trapezoid: 0.6 s at 0.5 m/s^2 up to 0.3 m/s, cruise 0.82 m, 0.6 s down
        assert tr.t_s[0] == 2.0 and tr.duration_s == pytest.approx(1.2 + 0.82 / 0.3)
        # moving along the heading: forward arcs move ahead, backward arcs behind
        d = tr.poses[-1, :2] - tr.poses[0, :2]
        along = d[0] * math.cos(yaw) + d[1] * math.sin(yaw)
        assert np.sign(along) == int(c.direction)
        # the motion is tangent to the heading (car-like): velocity direction = +-heading
        v = np.diff(tr.poses[:, :2], axis=0)
        mid_yaw = tr.poses[:-1, 2] + 0.5 * wrap_angle(np.diff(tr.poses[:, 2]))
        cross = v[:, 0] * np.sin(mid_yaw) - v[:, 1] * np.cos(mid_yaw)
        assert np.max(np.abs(cross)) < 1e-9


def test_left_is_positive_deviation():
    rs = recovery_set(Pose2D(0, 0, 0))
    c = next(c for c in rs.candidates if c.direction is Direction.FORWARD and c.deviation_rad > 0.5)
    assert c.trajectory.poses[-1, 1] > 0.2  # turning left moves to +y


def test_grid_collisions_and_curvature_limits_drop_candidates():
    occ = np.zeros((80, 80), dtype=bool)
    occ[:, 50:] = True  # a wall at x >= 0.5 m (grid from -2 m, 5 cm cells)
    g = OccupancyGrid(occ, 0.05, (-2.0, -2.0))
    rs = recovery_set(Pose2D(0.0, 0.0, 0.0), RecoveryConfig(robot_radius_m=0.2, min_clearance_m=0.05), grid=g)
    assert all(c.direction is Direction.BACKWARD for c in rs.candidates)
    assert len(rs.candidates) == 31 and len(rs.rejected) == 31
    assert {r.reason for r in rs.rejected} == {"collision"}
    cfg = RecoveryConfig(max_curvature_per_m=math.radians(10.0))  # only |dev| <= 10 deg
    rs = recovery_set(Pose2D(0, 0, 0), cfg)
    assert all(abs(c.deviation_rad) <= math.radians(10) + 1e-9 for c in rs.candidates)
    assert len(rs.candidates) == 2 * 11 and {r.reason for r in rs.rejected} == {"curvature"}


def test_validity_callable_is_batched_and_checked():
    calls = []

    def no_left(poses):
        calls.append(len(poses))
        return poses[:, 1] < 0.1

    rs = recovery_set(Pose2D(0, 0, 0), validity=no_left)
    assert len(calls) == 2  # one batch per direction
    assert all(c.trajectory.poses[:, 1].max() < 0.1 for c in rs.candidates)
    with pytest.raises(InvalidInputError, match="one bool per pose"):
        recovery_set(Pose2D(0, 0, 0), validity=lambda p: np.ones(3, dtype=bool))


def test_grid_validity_footprint():
    occ = np.zeros((40, 40), dtype=bool)
    occ[20, 20] = True  # cell centre (0.025, 0.025) with origin (-1, -1)
    g = OccupancyGrid(occ, 0.05, (-1.0, -1.0))
    v = grid_validity(g, 0.2)
    res = v(np.array([[0.0, 0.0, 0.0], [0.26, 0.0, 0.0], [0.0, 0.2, 0.0], [5.0, 5.0, 0.0]]))
    assert res.tolist() == [False, True, False, False]  # off-grid counts as occupied


def test_config_validation():
    for bad in (dict(length_m=0), dict(deviation_step_rad=-1), dict(max_deviation_rad=2.0), dict(directions=()),
                dict(speed_mps=float("nan")), dict(directions=(Direction.FORWARD, Direction.FORWARD))):
        with pytest.raises(ConfigError):
            RecoveryConfig(**bad)


def test_candidate_trajectories_equal_validated_ones_and_are_read_only():
    for c in recovery_set(Pose2D(0.3, -0.2, 1.0), t0_s=1.0).candidates:
        tr = c.trajectory
        v = Trajectory(tr.t_s, tr.poses, tr.direction)  # the validating constructor accepts the same arrays
        for a, b in ((tr.t_s, v.t_s), (tr.poses, v.poses), (tr.direction, v.direction)):
            assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b)
            assert not a.flags.writeable and a.flags.c_contiguous


def test_timing_profiles_respect_speed_and_acceleration():
    from splam_filter.core.recovery import arc_times

    s = np.linspace(0.0, 1.0, 2001)
    t = arc_times(s, 1.0, 0.3, 0.5)
    assert t[0] == 0.0 and np.all(np.diff(t) > 0)
    v = np.diff(s) / np.diff(t)
    assert v.max() <= 0.3 + 1e-9 and v[0] < 0.05 and v[-1] < 0.05  # from rest, to rest
    acc = np.diff(v) / (0.5 * (np.diff(t)[:-1] + np.diff(t)[1:]))
    assert np.abs(acc).max() <= 0.5 * 1.02
    # a short arc: a triangle peaking below the cruise speed
    ts = arc_times(np.linspace(0, 0.1, 201), 0.1, 0.3, 0.5)
    assert ts[-1] == pytest.approx(2 * np.sqrt(0.1 / 0.5))
    np.testing.assert_allclose(arc_times(s, 1.0, 0.3, None), s / 0.3)
    tr = recovery_set(Pose2D(0, 0, 0), RecoveryConfig(accel_mps2=None)).candidates[0].trajectory
    assert tr.duration_s == pytest.approx(1.0 / 0.3)
    with pytest.raises(ConfigError):
        RecoveryConfig(accel_mps2=0.0)


def _random_grids(rng):
    """Seeded grids of several resolutions, densities and origins (walls, speckle, a fully occupied row)."""
    grids = []
    for res in (0.05, 0.1, 0.037):
        occ = rng.random((int(rng.integers(20, 60)), int(rng.integers(20, 60)))) < rng.choice([0.01, 0.05, 0.2])
        occ[int(rng.integers(0, occ.shape[0])), :] = True
        grids.append(OccupancyGrid(occ, res, (float(rng.uniform(-3, 3)), float(rng.uniform(-3, 3)))))
    return grids


def test_grid_validity_equals_the_sampled_footprint_check():
    from splam_filter.core.recovery import _sampled_validity

    rng = np.random.default_rng(7)
    for g in _random_grids(rng):
        x0, x1, y0, y1 = g.extent_xy
        for r in (0.0, 0.01, 0.1, 0.25, 0.37):
            P = np.column_stack([rng.uniform(x0 - 0.5, x1 + 0.5, 4000), rng.uniform(y0 - 0.5, y1 + 0.5, 4000),
                                 rng.uniform(-3, 3, 4000)])
            # also poses exactly on cell corners and edges (float rounding at boundaries)
            corners = np.column_stack([x0 + g.resolution_m * rng.integers(-3, 60, 500),
                                       y0 + g.resolution_m * rng.integers(-3, 60, 500), np.zeros(500)])
            P = np.vstack([P, corners])
            fast, ref = grid_validity(g, r)(P), _sampled_validity(g, r)(P)
            assert fast.dtype == bool and np.array_equal(fast, ref), (g.shape, r, int((fast != ref).sum()))


def test_recovery_set_on_a_grid_matches_the_sampled_check():
    from splam_filter.core.recovery import _sampled_validity

    rng = np.random.default_rng(3)
    cfg = RecoveryConfig()
    for g in _random_grids(rng):
        x0, x1, y0, y1 = g.extent_xy
        ref_valid = _sampled_validity(g, cfg.robot_radius_m + cfg.min_clearance_m)
        for _ in range(15):
            start = Pose2D(float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1)), float(rng.uniform(-math.pi, math.pi)))
            a = recovery_set(start, cfg, grid=g)
            b = recovery_set(start, cfg, validity=ref_valid)
            key = lambda rs: ([(c.direction, c.deviation_rad) for c in rs.candidates],
                              [(r.direction, r.deviation_rad, r.reason) for r in rs.rejected])
            assert key(a) == key(b)


def test_grid_mask_is_built_once_per_grid_and_dropped_with_it():
    import gc
    import weakref

    from splam_filter.core import recovery as rec

    occ = np.zeros((40, 40), dtype=bool)
    occ[10:12, :] = True
    g = OccupancyGrid(occ, 0.05, (0.0, 0.0))
    r = RecoveryConfig().robot_radius_m + RecoveryConfig().min_clearance_m  # the footprint the arcs are checked with
    recovery_set(Pose2D(1.0, 1.5, 0.0), grid=g)
    m = rec._MASKS[g][r]
    recovery_set(Pose2D(1.0, 1.2, 0.3), grid=g)
    grid_validity(g, r)
    assert rec._MASKS[g][r] is m and len(rec._MASKS[g]) == 1
    grid_validity(g, 0.1)
    assert len(rec._MASKS[g]) == 2  # one per radius
    ref = weakref.ref(g)
    del g, m
    gc.collect()
    assert ref() is None  # the cache holds no strong reference to the grid: its entry went with it


def test_grid_subclass_with_its_own_occupancy_uses_the_sampled_check():
    class FakeAllBlockedGrid(OccupancyGrid):
        def is_occupied(self, xy):
            return np.ones(np.asarray(xy).shape[:-1], dtype=bool)

    g = FakeAllBlockedGrid(np.zeros((40, 40), dtype=bool), 0.05, (-1.0, -1.0))
    assert not grid_validity(g, 0.2)(np.zeros((3, 3))).any()
    assert len(recovery_set(Pose2D(0, 0, 0), grid=g).candidates) == 0
