"""Tests of the Bernstein-basis arithmetic."""

import numpy as np

from splam_filter.bernstein import basis


def test_basis_partition_of_unity_and_endpoints():
    t = np.linspace(0, 1, 11)
    B = basis.basis_matrix(7, t)
    np.testing.assert_allclose(B.sum(axis=1), 1.0)
    assert B[0, 0] == 1.0 and B[-1, -1] == 1.0


def test_derivatives_match_finite_differences():
    rng = np.random.default_rng(0)
    Q = rng.normal(size=(8, 2))
    t = np.linspace(0.1, 0.9, 9)
    h = 1e-6
    P = lambda tt: basis.basis_matrix(7, tt) @ Q  # noqa: E731
    fd1 = (P(t + h) - P(t - h)) / (2 * h)
    np.testing.assert_allclose(basis.derivative_basis(7, 1, t) @ Q, fd1, rtol=1e-5, atol=1e-6)
    d1 = lambda tt: basis.derivative_basis(7, 1, tt) @ Q  # noqa: E731
    fd2 = (d1(t + h) - d1(t - h)) / (2 * h)
    np.testing.assert_allclose(basis.derivative_basis(7, 2, t) @ Q, fd2, rtol=1e-5, atol=1e-4)


def test_energy_matrix_matches_quadrature():
    rng = np.random.default_rng(1)
    Q = rng.normal(size=(8, 2))
    t = np.linspace(0, 1, 20001)
    for order in (1, 2, 3):
        d = basis.derivative_basis(7, order, t) @ Q
        integrand = np.sum(d**2, axis=1)
        quad = np.sum((integrand[1:] + integrand[:-1]) / 2 * np.diff(t))
        H = basis.energy_matrix(7, order)
        exact = float(np.sum(Q * (H @ Q)))
        assert abs(exact - quad) <= 1e-5 * max(1.0, abs(quad))


def test_elevation_keeps_the_curve():
    rng = np.random.default_rng(2)
    C = rng.normal(size=(4, 2))
    Q = basis.elevate(C, 7)
    t = np.linspace(0, 1, 50)
    np.testing.assert_allclose(basis.basis_matrix(3, t) @ C, basis.basis_matrix(7, t) @ Q, atol=1e-12)


def test_curvature_of_a_circle_arc():
    # a quarter circle of radius 2 as the (exact) rational-free check: sample curvature from derivatives
    th = np.linspace(0, np.pi / 2, 10)
    d1 = np.column_stack([-2 * np.sin(th), 2 * np.cos(th)])
    d2 = np.column_stack([-2 * np.cos(th), -2 * np.sin(th)])
    np.testing.assert_allclose(basis.curvature(d1, d2), 0.5)
