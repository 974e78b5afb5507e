"""Bernstein-basis (Bezier) curve arithmetic in numpy.

A degree-``n`` curve is ``B(t) = sum_i Q_i b_{i,n}(t)`` for ``t`` in [0, 1],
with control points ``Q`` of shape (n+1, 2) and Bernstein polynomials
``b_{i,n}(t) = C(n, i) t^i (1-t)^(n-i)``.  Everything here is linear in ``Q``,
so the same matrices build both the numerical checks and the casadi NLP.
"""

from __future__ import annotations

from math import comb

import numpy as np


def basis_matrix(degree: int, t) -> np.ndarray:
    """(K, n+1): row k holds ``b_{i,n}(t_k)``, so ``basis_matrix(n, t) @ Q`` samples the curve."""
    t = np.asarray(t, dtype=float).reshape(-1, 1)
    i = np.arange(degree + 1).reshape(1, -1)
    c = np.array([comb(degree, k) for k in range(degree + 1)], dtype=float).reshape(1, -1)
    return c * t**i * (1.0 - t) ** (degree - i)


def difference_matrix(degree: int, order: int) -> np.ndarray:
    """(n+1-order, n+1): maps control points of B to those of ``d^order B / dt^order``.

    The derivative of a degree-n Bezier is a degree-(n-1) Bezier with control
    points ``n (Q_{i+1} - Q_i)``.
    """
    D = np.eye(degree + 1)
    m = degree
    for _ in range(order):
        step = np.zeros((m, m + 1))
        idx = np.arange(m)
        step[idx, idx] = -m
        step[idx, idx + 1] = m
        D = step @ D
        m -= 1
    return D


def derivative_basis(degree: int, order: int, t) -> np.ndarray:
    """(K, n+1): ``derivative_basis(n, r, t) @ Q`` samples the r-th derivative at ``t``."""
    if order == 0:
        return basis_matrix(degree, t)
    if order > degree:
        return np.zeros((np.size(t), degree + 1))
    return basis_matrix(degree - order, t) @ difference_matrix(degree, order)


def gram_matrix(degree: int) -> np.ndarray:
    """(n+1, n+1): ``int_0^1 b_i b_j dt = C(n,i) C(n,j) / (C(2n, i+j) (2n+1))``."""
    n = degree
    G = np.empty((n + 1, n + 1))
    for i in range(n + 1):
        for j in range(n + 1):
            G[i, j] = comb(n, i) * comb(n, j) / (comb(2 * n, i + j) * (2 * n + 1))
    return G


def energy_matrix(degree: int, order: int) -> np.ndarray:
    """(n+1, n+1) PSD ``H`` with ``int_0^1 |d^r B/dt^r|^2 dt = sum_dim Q[:, dim]^T H Q[:, dim]``."""
    if order > degree:
        return np.zeros((degree + 1, degree + 1))
    D = difference_matrix(degree, order)
    return D.T @ gram_matrix(degree - order) @ D


def curvature(d1: np.ndarray, d2: np.ndarray) -> np.ndarray:
    """Signed curvature (1/m) from (K, 2) first and second derivatives (any parametrisation)."""
    cross = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    speed = np.hypot(d1[:, 0], d1[:, 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        k = cross / speed**3
    return np.where(speed > 1e-12, k, np.inf)


def elevate(control_points: np.ndarray, degree: int) -> np.ndarray:
    """Control points of the same curve at a higher ``degree`` (exact degree elevation)."""
    Q = np.asarray(control_points, dtype=float)
    p = Q.shape[0] - 1
    if degree < p:
        raise ValueError(f"cannot elevate a degree-{p} curve to degree {degree}")
    while p < degree:
        i = (np.arange(1, p + 1) / (p + 1))[:, None]
        Q = np.vstack([Q[:1], i * Q[:-1] + (1 - i) * Q[1:], Q[-1:]])
        p += 1
    return Q
