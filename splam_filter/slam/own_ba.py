"""Geometry and windowed bundle adjustment for :mod:`splam_filter.slam.own`.

Poses are ``camera_from_slam`` (``Tcw``) 4x4 matrices.  Bundle adjustment is
Levenberg-Marquardt with analytic Jacobians, a Huber loss (IRLS weights) and
the Schur complement on the points (the reduced camera system is tiny for a
window of a few keyframes).  Poses are updated by a left perturbation
``R <- exp(w) R``, ``t <- t + dt``.  (``scipy.optimize.least_squares`` with
the Huber loss was tried first: its trust-region steps were all rejected on
well-posed synthetic problems, and each iteration was slower.)
"""

from __future__ import annotations

import numpy as np


def so3_exp(w: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (Rodrigues)."""
    th = float(np.linalg.norm(w))
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if th < 1e-10:
        return np.eye(3) + K
    return np.eye(3) + np.sin(th) / th * K + (1.0 - np.cos(th)) / (th * th) * K @ K


def project(K: np.ndarray, Tcw: np.ndarray, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (N, 2) and depths (N,) of (N, 3) SLAM-frame points seen from ``Tcw``."""
    Xc = X @ Tcw[:3, :3].T + Tcw[:3, 3]
    z = Xc[:, 2]
    zs = np.where(np.abs(z) < 1e-9, 1e-9, z)
    uv = np.empty((len(X), 2))
    uv[:, 0] = K[0, 0] * Xc[:, 0] / zs + K[0, 2]
    uv[:, 1] = K[1, 1] * Xc[:, 1] / zs + K[1, 2]
    return uv, z


def triangulate(K: np.ndarray, Tcw1: np.ndarray, Tcw2: np.ndarray, uv1: np.ndarray, uv2: np.ndarray) -> np.ndarray:
    """Linear (DLT) triangulation of pixel pairs, (N, 3) SLAM-frame points."""
    import cv2

    P1 = K @ Tcw1[:3, :]
    P2 = K @ Tcw2[:3, :]
    Xh = cv2.triangulatePoints(P1, P2, uv1.T.astype(np.float64), uv2.T.astype(np.float64))
    w = Xh[3]
    w = np.where(np.abs(w) < 1e-12, 1e-12, w)
    return (Xh[:3] / w).T


def parallax_deg(Tcw1: np.ndarray, Tcw2: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Angle at each point between the rays to the two camera centres, degrees."""
    c1 = -Tcw1[:3, :3].T @ Tcw1[:3, 3]
    c2 = -Tcw2[:3, :3].T @ Tcw2[:3, 3]
    a = X - c1
    b = X - c2
    cos = (a * b).sum(1) / np.maximum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-12)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def rotation_residual_deg(K: np.ndarray, uv1: np.ndarray, uv2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The parallax no camera rotation can explain: ``(R, residual)``.

    ``R`` (3x3) is the rotation that best maps the bearing vectors of ``uv1`` onto those of ``uv2``
    (least squares, Kabsch); ``residual`` (N,) is each pair's angle, degrees, between its second bearing and
    the rotated first.  It uses only the pixels: unlike the parallax of the triangulated points it does not
    depend on a fitted translation or on the points' (noisy) depths, and near-zero motion gives near-zero
    residuals however the essential matrix came out.
    """
    Kinv = np.linalg.inv(K)
    b1 = np.c_[uv1, np.ones(len(uv1))] @ Kinv.T
    b2 = np.c_[uv2, np.ones(len(uv2))] @ Kinv.T
    b1 /= np.linalg.norm(b1, axis=1, keepdims=True)
    b2 /= np.linalg.norm(b2, axis=1, keepdims=True)
    if len(b1) == 0:
        return np.eye(3), np.zeros(0)
    U, _, Vt = np.linalg.svd(b2.T @ b1)
    R = U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0]) @ Vt
    cos = (b2 * (b1 @ R.T)).sum(1)
    return R, np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def _huber_weights(e: np.ndarray, delta: float) -> np.ndarray:
    return np.where(e <= delta, 1.0, delta / np.maximum(e, 1e-12))


def _huber_cost(e: np.ndarray, delta: float) -> float:
    return float(np.where(e <= delta, 0.5 * e * e, delta * (e - 0.5 * delta)).sum())


def _so3_exp_batch(w: np.ndarray) -> np.ndarray:
    """:func:`so3_exp` of (n, 3) rotation vectors at once, (n, 3, 3)."""
    th = np.sqrt((w * w).sum(axis=1))
    Kx = np.zeros((len(w), 3, 3))
    Kx[:, 0, 1], Kx[:, 0, 2], Kx[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
    Kx[:, 1, 0], Kx[:, 2, 0], Kx[:, 2, 1] = w[:, 2], -w[:, 1], w[:, 0]
    small = th < 1e-10
    ths = np.where(small, 1.0, th)
    s1 = np.where(small, 1.0, np.sin(ths) / ths)
    s2 = np.where(small, 0.0, (1.0 - np.cos(ths)) / (ths * ths))
    return np.eye(3) + s1[:, None, None] * Kx + s2[:, None, None] * (Kx @ Kx)


def _sym3_inv(a00, a01, a02, a11, a12, a22) -> np.ndarray:
    """Closed-form inverses (M, 3, 3) of symmetric 3x3 matrices given by their six entries (M,) each."""
    c00 = a11 * a22 - a12 * a12
    c01 = a02 * a12 - a01 * a22
    c02 = a01 * a12 - a02 * a11
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    idet = 1.0 / (a00 * c00 + a01 * c01 + a02 * c02)
    out = np.empty((len(a00), 3, 3))
    out[:, 0, 0] = c00 * idet
    out[:, 1, 1] = c11 * idet
    out[:, 2, 2] = c22 * idet
    out[:, 0, 1] = out[:, 1, 0] = c01 * idet
    out[:, 0, 2] = out[:, 2, 0] = c02 * idet
    out[:, 1, 2] = out[:, 2, 1] = c12 * idet
    return out


def bundle_adjust(
    K: np.ndarray,
    poses: list[np.ndarray],
    fixed: np.ndarray,
    points: np.ndarray,
    obs_pose: np.ndarray,
    obs_point: np.ndarray,
    obs_uv: np.ndarray,
    huber_px: float,
    max_iterations: int,
) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """Windowed BA by Levenberg-Marquardt with a Schur complement and Huber IRLS weights.

    Returns (poses, points, per-observation reprojection error in px).
    ``poses``: list of Tcw; ``fixed``: (P,) bool; ``points``: (M, 3);
    observation ``i``: pose ``obs_pose[i]`` saw point ``obs_point[i]`` at ``obs_uv[i]``.
    The reduced camera system is at most 6x(free poses) square, so an
    iteration costs a few milliseconds for thousands of observations.

    Layout: per-observation quantities are stored component-major, ``(k, n)``,
    so every elementwise step runs on contiguous rows; the observations are
    reordered once (those of the free poses first, each pose's contiguous).
    Point blocks are summed per point with one flat ``bincount``; the camera
    blocks are one BLAS product per free pose; the point-camera coupling ``W``
    is written straight into a dense (M, 3, F, 6) array when no point is seen
    twice by one free pose (else accumulated with a bincount); the reduced
    camera system is ``blockdiag(Hcc) - W^T Hpp^-1 W``, one matrix product.
    """
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    P, M = len(poses), len(points)
    R = np.array([T[:3, :3] for T in poses], dtype=float).reshape(P, 3, 3)
    t = np.array([T[:3, 3] for T in poses], dtype=float).reshape(P, 3)
    X = np.array(points, dtype=float).reshape(M, 3)
    is_fixed = np.asarray(fixed, bool)
    fr = np.flatnonzero(~is_fixed)
    free_idx = -np.ones(P, dtype=np.int64)
    free_idx[fr] = np.arange(fr.size)
    F = fr.size
    n_obs = len(obs_pose)
    if n_obs == 0:
        return [T.copy() for T in poses], X, np.zeros(0)

    # ---- fixed for the whole call: observation order, index sets, scatter indices
    obs_pose = np.asarray(obs_pose, dtype=np.int64)
    order = np.lexsort((obs_pose, is_fixed[obs_pose]))  # free poses first, grouped by pose
    op = obs_pose[order]
    opt = np.asarray(obs_point, dtype=np.int64)[order]
    u_obs = np.asarray(obs_uv, dtype=float)[order].T.copy()  # (2, n)
    nf = int(np.count_nonzero(~is_fixed[op]))  # observations of free poses: the first nf
    change = np.flatnonzero(np.diff(op[:nf])) + 1
    free_groups = [(int(free_idx[op[s]]), int(s), int(e))
                   for s, e in zip(np.r_[0, change], np.r_[change, nf]) if e > s]
    # flat bincount index of the 9 per-point sums (6 entries of Hpp, 3 of bp), laid out (9, M)
    p_idx = (np.arange(9)[:, None] * M + opt[None, :]).ravel()
    fi = free_idx[op[:nf]]
    pt_f = opt[:nf]
    # flat index of each free observation's W block entry (i, j) in W laid out (M, 3, F, 6); (3, 6, nf)
    w_idx = (((pt_f[None, None, :] * 3 + np.arange(3)[:, None, None]) * F + fi[None, None, :]) * 6
             + np.arange(6)[None, :, None]).ravel()
    cells_unique = nf == 0 or int(np.bincount(pt_f * F + fi, minlength=M * F).max()) <= 1
    sym_i = np.array([0, 0, 0, 1, 1, 2])
    sym_j = np.array([0, 1, 2, 1, 2, 2])

    def residuals(R, t, X):
        Rg = np.take(np.ascontiguousarray(R.reshape(P, 9).T), op, axis=1)  # (9, n): row 3i+j is R[i, j]
        Xg = np.take(np.ascontiguousarray(X.T), opt, axis=1)
        RX = Rg[0::3] * Xg[0] + Rg[1::3] * Xg[1] + Rg[2::3] * Xg[2]  # (3, n)
        Xc = RX + np.take(np.ascontiguousarray(t.T), op, axis=1)
        z = np.maximum(Xc[2], 1e-6)
        r = np.empty((2, n_obs))
        r[0] = fx * Xc[0] / z + cx - u_obs[0]
        r[1] = fy * Xc[1] / z + cy - u_obs[1]
        e = np.sqrt(r[0] * r[0] + r[1] * r[1])
        return r, e, RX, Xc, z, Rg

    state = residuals(R, t, X)
    r, e, RX, Xc, z, Rg = state
    cost = _huber_cost(e, huber_px)
    lam = 1e-3
    eye6 = np.eye(6)

    for _ in range(max_iterations):
        w = _huber_weights(e, huber_px)
        iz = 1.0 / z
        a = fx * iz
        b = fy * iz
        c = -fx * Xc[0] * iz * iz
        d = -fy * Xc[1] * iz * iz
        # d(uv)/dX = Jx R with Jx = [[a, 0, c], [0, b, d]]: rows 0-2 for u, 3-5 for v
        Jp = np.empty((6, n_obs))
        np.multiply(a, Rg[0:3], out=Jp[0:3])
        Jp[0:3] += c * Rg[6:9]
        np.multiply(b, Rg[3:6], out=Jp[3:6])
        Jp[3:6] += d * Rg[6:9]
        wr = w * r
        Jp_w = Jp * w
        V = np.empty((9, n_obs))
        V[0:6] = Jp_w[sym_i] * Jp[sym_j] + Jp_w[3 + sym_i] * Jp[3 + sym_j]
        V[6:9] = Jp[0:3] * wr[0] + Jp[3:6] * wr[1]
        Hb = np.bincount(p_idx, weights=V.reshape(-1), minlength=9 * M).reshape(9, M)
        h01, h02, h12 = Hb[1], Hb[2], Hb[4]
        hd = Hb[[0, 3, 5]]  # diagonal of Hpp, (3, M)
        bp = Hb[6:9].T  # (M, 3)
        Hcc = np.zeros((F, 6, 6))
        bc = np.zeros((F, 6))
        W = np.zeros((M, 3, F, 6))
        if nf:
            # d(uv)/d(w, t) of the free observations, rows 0-5 for u, 6-11 for v; d/dw = Jx (-[RX]x)
            RXf, af, bf, cf, df = RX[:, :nf], a[:nf], b[:nf], c[:nf], d[:nf]
            Jc = np.empty((12, nf))
            Jc[0] = RXf[1] * cf
            Jc[1] = RXf[2] * af - RXf[0] * cf
            Jc[2] = -RXf[1] * af
            Jc[3] = af
            Jc[4] = 0.0
            Jc[5] = cf
            Jc[6] = RXf[1] * df - RXf[2] * bf
            Jc[7] = -RXf[0] * df
            Jc[8] = RXf[0] * bf
            Jc[9] = 0.0
            Jc[10] = bf
            Jc[11] = df
            Jc_w = Jc * w[:nf]
            for f, s, e_ in free_groups:
                G = Jc_w[:, s:e_] @ Jc[:, s:e_].T
                Hcc[f] = G[:6, :6] + G[6:, 6:]
                bc[f] = Jc[:6, s:e_] @ wr[0, s:e_] + Jc[6:, s:e_] @ wr[1, s:e_]
            # W_obs^T = w Jp^T Jc, (3, 6) per free observation, laid out (3, 6, nf)
            Wv = Jp_w[0:3, None, :nf] * Jc[None, 0:6] + Jp_w[3:6, None, :nf] * Jc[None, 6:12]
            if cells_unique:
                W.reshape(-1)[w_idx] = Wv.reshape(-1)
            else:
                W = np.bincount(w_idx, weights=Wv.reshape(-1), minlength=W.size).reshape(M, 3, F, 6)
        W3 = W.reshape(M, 3, 6 * F)
        W2 = W.reshape(3 * M, 6 * F)
        accepted = False
        for _try in range(4):
            dh = hd + lam * hd + 1e-9
            Hpp_inv = _sym3_inv(dh[0], h01, h02, dh[1], h12, dh[2])
            dc = np.zeros((F, 6))
            if F:
                S = -(W2.T @ (Hpp_inv @ W3).reshape(3 * M, 6 * F))
                S4 = S.reshape(F, 6, F, 6)
                for f in range(F):
                    S4[f, :, f, :] += Hcc[f] + (lam * np.diagonal(Hcc[f]))[:, None] * eye6
                Hinv_bp = (Hpp_inv @ bp[:, :, None])[:, :, 0]
                g = bc.reshape(-1) - W2.T @ Hinv_bp.reshape(-1)
                try:
                    dc = np.linalg.solve(S, -g).reshape(F, 6)
                except np.linalg.LinAlgError:
                    lam *= 10.0
                    continue
            rhs = -bp
            if F:
                rhs = rhs - (W2 @ dc.reshape(-1)).reshape(M, 3)
            dX = (Hpp_inv @ rhs[:, :, None])[:, :, 0]
            R2, t2 = R.copy(), t.copy()
            if F:
                R2[fr] = _so3_exp_batch(dc[:, :3]) @ R[fr]
                t2[fr] = t[fr] + dc[:, 3:]
            X2 = X + dX
            state2 = residuals(R2, t2, X2)
            cost2 = _huber_cost(state2[1], huber_px)
            if cost2 < cost:
                R, t, X, cost = R2, t2, X2, cost2
                r, e, RX, Xc, z, Rg = state2
                lam = max(lam / 10.0, 1e-7)
                accepted = True
                break
            lam *= 10.0
        if not accepted:
            break
    out = []
    for i in range(P):
        T = np.eye(4)
        T[:3, :3] = R[i]
        T[:3, 3] = t[i]
        out.append(T)
    err = np.empty(n_obs)
    err[order] = e
    return out, X, err
