"""Tests of the ruckig time parametrisation wrapper."""

import math

import numpy as np
import pytest
import ruckig

from splam_filter.core.errors import (
    ConfigError,
    InnerGeneratorError,
    InvalidInputError,
    NoPathError,
    SolverFailedError,
)
from splam_filter.core.protocols import TrajectoryGenerator
from splam_filter.core.types import Goal, Plan, PlanningRequest, Pose2D, Trajectory
from splam_filter.planners.ruckig_param import RuckigConfig, RuckigTimeParametrizer

DENSE = RuckigConfig(sample_dt_s=0.01)


def _line(n=100, length=5.0):
    return np.column_stack([np.linspace(0, length, n), np.zeros(n), np.zeros(n)])


def _derivs(t, s):
    v = np.gradient(s, t)
    a = np.gradient(v, t)
    j = np.gradient(a, t)
    return v, a, j


def _assert_limits(t, s, v_max, cfg, tol=0.02):
    v, a, j = _derivs(t, s)
    assert v.max() <= v_max * (1 + 1e-6) + 1e-9
    assert v.min() >= -1e-9
    assert np.abs(a).max() <= cfg.a_max_mps2 * (1 + tol)
    assert np.abs(j).max() <= cfg.j_max_mps3 * (1 + tol) + 1e-6


def test_limits_endpoints_and_monotone_time_on_a_straight_path():
    r = RuckigTimeParametrizer(config=DENSE)
    P = _line()
    tr, s = r.parametrize_profile(P, np.ones(100, int))
    assert isinstance(tr, Trajectory)
    assert np.all(np.diff(tr.t_s) > 0)
    np.testing.assert_allclose(tr.poses[0], P[0])
    np.testing.assert_allclose(tr.poses[-1], P[-1])
    np.testing.assert_allclose(s, tr.arc_length_m(), atol=1e-9)
    _assert_limits(tr.t_s, s, DENSE.v_max_forward_mps, DENSE)
    v, _, _ = _derivs(tr.t_s, s)
    assert v.max() == pytest.approx(DENSE.v_max_forward_mps, rel=1e-3)  # it does reach cruise speed
    # rest at both ends
    assert (s[1] - s[0]) / (tr.t_s[1] - tr.t_s[0]) < 1e-3
    assert (s[-1] - s[-2]) / (tr.t_s[-1] - tr.t_s[-2]) < 1e-3
    # no faster than the minimum-time bound
    assert tr.duration_s >= 5.0 / DENSE.v_max_forward_mps


def test_directions_inferred_when_not_given():
    r = RuckigTimeParametrizer()
    P = _line()[::-1].copy()
    P[:, 2] = 0.0  # facing +x while moving to -x: backward
    tr = r.parametrize(P)
    assert np.all(tr.direction == -1)


def test_cusp_stops_with_zero_speed_and_switches_direction():
    cfg = DENSE
    r = RuckigTimeParametrizer(config=cfg)
    fwd = _line(50, 2.0)
    back = fwd[-2::-1].copy()  # same heading, driving back
    P = np.vstack([fwd, back])
    d = np.r_[np.ones(49), -np.ones(50)].astype(int)
    tr, s = r.parametrize_profile(P, d)
    i_c = int(np.argmax(tr.poses[:, 0]))
    assert tr.poses[i_c, 0] == pytest.approx(2.0)
    assert np.all(tr.direction[:i_c] == 1) and np.all(tr.direction[i_c:-1] == -1)
    dt = np.diff(tr.t_s)
    speed = np.diff(s) / dt
    assert speed[i_c - 1] < 1e-3 and speed[i_c] < 1e-3  # at rest at the cusp
    # backward part respects the backward limit
    v, _, _ = _derivs(tr.t_s[i_c:], s[i_c:])
    assert v.max() <= cfg.v_max_backward_mps * (1 + 1e-6)
    assert v.max() == pytest.approx(cfg.v_max_backward_mps, rel=1e-3)
    _assert_limits(tr.t_s[: i_c + 1], s[: i_c + 1], cfg.v_max_forward_mps, cfg)
    np.testing.assert_allclose(tr.poses[-1], P[-1])


def _arc_path():
    """1 m straight, a quarter circle of radius 0.5 m, 1 m straight; yaw along the tangent."""
    a = np.column_stack([np.linspace(0, 1, 50), np.zeros(50), np.zeros(50)])
    th = np.linspace(0, math.pi / 2, 60)[1:]
    arc = np.column_stack([1 + 0.5 * np.sin(th), 0.5 - 0.5 * np.cos(th), th])
    b = np.column_stack([np.full(49, 1.5), 0.5 + np.linspace(0, 1, 50)[1:], np.full(49, math.pi / 2)])
    return np.vstack([a, arc, b])


@pytest.mark.parametrize("mode", ["pieces", "global"])
def test_curvature_cap_bounds_lateral_acceleration(mode):
    cfg = RuckigConfig(sample_dt_s=0.01, lateral_accel_max_mps2=0.08, curvature_mode=mode)
    r = RuckigTimeParametrizer(config=cfg)
    P = _arc_path()
    tr, s = r.parametrize_profile(P, np.ones(len(P), int))
    v, _, _ = _derivs(tr.t_s, s)
    on_arc = (tr.poses[:, 0] > 1.0 + 1e-6) & (tr.poses[:, 1] < 0.5 - 1e-6)
    assert on_arc.sum() > 10
    assert np.max(v[on_arc] ** 2 / 0.5) <= 0.08 * (1 + 1e-3)
    _assert_limits(tr.t_s, s, cfg.v_max_forward_mps, cfg)
    np.testing.assert_allclose(tr.poses[-1], P[-1])


def test_pieces_mode_is_faster_than_global_and_uncapped_is_fastest():
    P = _arc_path()
    d = np.ones(len(P), int)
    dur = {}
    for mode in ("pieces", "global"):
        cfg = RuckigConfig(lateral_accel_max_mps2=0.02, curvature_mode=mode)
        dur[mode] = RuckigTimeParametrizer(config=cfg).parametrize(P, d).duration_s
    free = RuckigTimeParametrizer(config=RuckigConfig(yaw_accel_max_radps2=None)).parametrize(P, d).duration_s
    assert free < dur["pieces"] < dur["global"]


def test_the_default_yaw_acceleration_cap_keeps_a_curvature_jump_within_the_robots_limit():
    """Line -> 0.5 m arc: the curvature jumps from 0 to 2 /m.  Uncapped, the yaw rate jumps there by v * 2 within
    one sample and the robot refuses the plan; with the default cap (2.5 rad/s^2) it is feasible."""
    from splam_filter.sim.robot import RobotConfig, check_feasibility

    P = _arc_path()
    d = np.ones(len(P), int)
    free = RuckigTimeParametrizer(config=RuckigConfig(yaw_accel_max_radps2=None)).parametrize(P, d)
    assert any(v.quantity == "angular_accel" for v in check_feasibility(free, RobotConfig()))
    capped = RuckigTimeParametrizer().parametrize(P, d)
    assert check_feasibility(capped, RobotConfig()) == ()
    assert capped.duration_s > free.duration_s
    with pytest.raises(ConfigError, match="yaw_accel_max_radps2"):
        RuckigConfig(yaw_accel_max_radps2=0.0)


def test_yaw_rate_cap():
    cfg = RuckigConfig(sample_dt_s=0.01, yaw_rate_max_radps=0.2)
    r = RuckigTimeParametrizer(config=cfg)
    tr, s = r.parametrize_profile(_arc_path())
    v, _, _ = _derivs(tr.t_s, s)
    on_arc = (tr.poses[:, 0] > 1.0 + 1e-6) & (tr.poses[:, 1] < 0.5 - 1e-6)
    assert np.max(v[on_arc] / 0.5) <= 0.2 * (1 + 1e-3)


def test_in_place_rotation_is_timed_with_rotation_limits():
    cfg = RuckigConfig(sample_dt_s=0.01)
    r = RuckigTimeParametrizer(config=cfg)
    P = np.array([[0, 0, 0], [1, 0, 0], [1, 0, math.pi / 2], [1, 1, math.pi / 2]], dtype=float)
    tr, s = r.parametrize_profile(P, np.ones(4, int))
    rot = np.nonzero(np.all(np.isclose(tr.poses[:, :2], [1, 0]), axis=1))[0]
    yaw = np.unwrap(tr.poses[rot, 2])
    rate = np.diff(yaw) / np.diff(tr.t_s[rot])
    assert yaw[-1] - yaw[0] == pytest.approx(math.pi / 2)
    assert rate.max() <= cfg.rotate_yaw_rate_radps * (1 + 1e-6)
    np.testing.assert_allclose(tr.poses[-1], P[-1])


class FakeInner:
    """A fixed-answer generator (test fake)."""

    def __init__(self, exc=None):
        self.exc = exc
        self.calls = 0

    def plan(self, request):
        self.calls += 1
        if self.exc is not None:
            raise self.exc
        P = _line(20, 2.0) + [request.start.x, request.start.y, 0.0]
        tr = Trajectory(np.arange(20) * 0.01, P, np.ones(20, int))
        return Plan(tr, "FakeInner", info={"inner_key": 1})

    def __repr__(self):
        return "FakeInner"


def test_wraps_an_inner_generator():
    inner = FakeInner()
    r = RuckigTimeParametrizer(inner, DENSE)
    assert isinstance(r, TrajectoryGenerator)
    assert repr(r) == "Ruckig<FakeInner>" and r.inner is inner
    plan = r.plan(PlanningRequest(Pose2D(1.0, 2.0, 0.0), Goal(3.0, 2.0)))
    assert plan.generator == "Ruckig<FakeInner>"
    assert plan.interventions == () and plan.commit is None and plan.info["inner_key"] == 1 and plan.info["retimed_by"] == "Ruckig<FakeInner>"
    tr = plan.trajectory
    np.testing.assert_allclose(tr.poses[0], [1.0, 2.0, 0.0])
    np.testing.assert_allclose(tr.poses[-1], [3.0, 2.0, 0.0])
    assert tr.duration_s > 2.0 / DENSE.v_max_forward_mps
    assert np.all(np.diff(tr.t_s) > 0)


def test_inner_errors():
    req = PlanningRequest(Pose2D(0.0, 0.0, 0.0), Goal(3.0, 0.0))
    with pytest.raises(NoPathError):
        RuckigTimeParametrizer(FakeInner(NoPathError("nope"))).plan(req)
    with pytest.raises(InnerGeneratorError, match="ZeroDivisionError"):
        RuckigTimeParametrizer(FakeInner(ZeroDivisionError("bug"))).plan(req)
    with pytest.raises(InnerGeneratorError, match="no inner generator"):
        RuckigTimeParametrizer().plan(req)
    with pytest.raises(TypeError):
        RuckigTimeParametrizer(object())  # type: ignore[arg-type]


def test_repr_of_the_stack_with_bernstein():
    from splam_filter.bernstein import BernsteinPlanner

    r = RuckigTimeParametrizer(BernsteinPlanner())
    assert repr(r) == "Ruckig<Bernstein(degree=7)>"
    assert repr(RuckigTimeParametrizer()) == "Ruckig"
    plan = r.plan(PlanningRequest(Pose2D(0.0, 0.0, 0.0), Goal(2.0, 1.0)))
    assert plan.generator == "Ruckig<Bernstein(degree=7)>"
    np.testing.assert_allclose(plan.trajectory.poses[-1, :2], [2.0, 1.0], atol=1e-6)


class FakeFailingOtg:
    """Stands in for ruckig.Ruckig and reports an error result (test fake)."""

    def calculate(self, inp, traj):
        return ruckig.Result.ErrorInvalidInput


def test_ruckig_error_becomes_solver_failed():
    r = RuckigTimeParametrizer()
    r._otg = FakeFailingOtg()
    with pytest.raises(SolverFailedError, match="ruckig returned"):
        r.parametrize(_line())
    # a genuine ruckig exception (an infeasible piece) is mapped too
    r2 = RuckigTimeParametrizer()
    with pytest.raises(SolverFailedError, match="ruckig failed"):
        r2._calc(0.001, 0.3, 0.0, 0.3, 0.5, 1.0)


def test_bad_inputs():
    r = RuckigTimeParametrizer()
    with pytest.raises(InvalidInputError):
        r.parametrize(np.zeros((1, 3)))
    with pytest.raises(InvalidInputError):
        r.parametrize(np.zeros((5, 3)))  # no motion
    with pytest.raises(InvalidInputError):
        r.parametrize(_line(), np.zeros(100, int))


def test_random_paths_respect_limits():
    """Seeded fuzz: random polylines with random cusps keep the limits, endpoints and rest at cusps."""
    rng = np.random.default_rng(0)
    cfg = RuckigConfig(sample_dt_s=0.01, lateral_accel_max_mps2=0.1)
    r = RuckigTimeParametrizer(config=cfg)
    for _ in range(20):
        n = int(rng.integers(5, 40))
        steps = rng.uniform(0.02, 0.3, size=n - 1)
        yaw = np.cumsum(rng.normal(0, 0.2, size=n))
        d = np.where(rng.random(n) < 0.9, 1, -1)
        d = np.repeat(d[:: max(1, n // 3)], max(1, n // 3))[:n]
        d = np.concatenate([d, np.full(n - d.size, d[-1])])
        xy = np.zeros((n, 2))
        for i in range(1, n):
            xy[i] = xy[i - 1] + d[i - 1] * steps[i - 1] * np.array([math.cos(yaw[i - 1]), math.sin(yaw[i - 1])])
        P = np.column_stack([xy, yaw])
        tr, s = r.parametrize_profile(P, d)
        np.testing.assert_allclose(tr.poses[[0, -1]], P[[0, -1]], atol=1e-9)
        v, a, _ = _derivs(tr.t_s, s)
        assert v.max() <= cfg.v_max_forward_mps * (1 + 1e-6)
        assert np.abs(a).max() <= cfg.a_max_mps2 * 1.05
        assert np.all(np.diff(tr.t_s) > 0)


@pytest.mark.parametrize(
    "kwargs",
    [dict(v_max_forward_mps=0.0), dict(a_max_mps2=-1.0), dict(j_max_mps3=float("inf")), dict(sample_dt_s=0.0),
     dict(lateral_accel_max_mps2=0.0), dict(curvature_mode="fast"), dict(cap_ratio=1.0)],
)
def test_config_is_validated(kwargs):
    with pytest.raises(ConfigError):
        RuckigConfig(**kwargs)
