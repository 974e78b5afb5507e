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


def _accum(idx: np.ndarray, vals: np.ndarray, n: int) -> np.ndarray:
    """Sum rows of ``vals`` (m, ...) into ``n`` bins by ``idx`` (m,) (a fast ``np.add.at``)."""
    flat = vals.reshape(len(idx), -1)
    out = np.empty((n, flat.shape[1]))
    for j in range(flat.shape[1]):
        out[:, j] = np.bincount(idx, weights=flat[:, j], minlength=n)
    return out.reshape((n,) + vals.shape[1:])


def _outer2(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Batched ``A^T B`` for (n, 2, i) and (n, 2, j) -> (n, i, j)."""
    return A[:, 0, :, None] * B[:, 0, None, :] + A[:, 1, :, None] * B[:, 1, None, :]


def _huber_weights(e: np.ndarray, delta: float) -> np.ndarray:
    return np.where(e <= delta, 1.0, delta / np.maximum(e, 1e-12))


def _huber_cost(e: np.ndarray, delta: float) -> float:
    return float(np.where(e <= delta, 0.5 * e * e, delta * (e - 0.5 * delta)).sum())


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
    """
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    P, M = len(poses), len(points)
    R = np.array([T[:3, :3] for T in poses])
    t = np.array([T[:3, 3] for T in poses])
    X = np.array(points, dtype=float)
    free_idx = -np.ones(P, dtype=np.int64)
    fr = np.flatnonzero(~np.asarray(fixed, bool))
    free_idx[fr] = np.arange(fr.size)
    F = fr.size
    n_obs = len(obs_pose)

    by_pose = [np.flatnonzero(obs_pose == k) for k in range(P)]

    def rotate(R, X):
        RX = np.empty((n_obs, 3))
        for k, m in enumerate(by_pose):
            if m.size:
                RX[m] = X[obs_point[m]] @ R[k].T
        return RX

    def residuals(R, t, X):
        RX = rotate(R, X)
        Xc = RX + t[obs_pose]
        z = np.maximum(Xc[:, 2], 1e-6)
        r = np.empty((n_obs, 2))
        r[:, 0] = fx * Xc[:, 0] / z + cx - obs_uv[:, 0]
        r[:, 1] = fy * Xc[:, 1] / z + cy - obs_uv[:, 1]
        return r, RX, Xc, z

    if n_obs == 0:
        return [T.copy() for T in poses], X, np.zeros(0)
    r, RX, Xc, z = residuals(R, t, X)
    cost = _huber_cost(np.linalg.norm(r, axis=1), huber_px)
    lam = 1e-3
    of = np.flatnonzero(free_idx[obs_pose] >= 0)  # observations by free poses
    cell_of = obs_point[of] * F + free_idx[obs_pose[of]]  # (point, free pose) cell of each

    for _ in range(max_iterations):
        e = np.linalg.norm(r, axis=1)
        w = _huber_weights(e, huber_px)
        iz = 1.0 / z
        du = np.stack([fx * iz, np.zeros(n_obs), -fx * Xc[:, 0] * iz * iz], axis=1)
        dv = np.stack([np.zeros(n_obs), fy * iz, -fy * Xc[:, 1] * iz * iz], axis=1)
        Jx = np.stack([du, dv], axis=1)  # (n, 2, 3) d(uv)/dXc
        Jp = np.empty_like(Jx)  # d/dX = Jx R
        for k, m in enumerate(by_pose):
            if m.size:
                Jp[m] = Jx[m] @ R[k]
        Jw = np.stack([np.cross(RX, du), np.cross(RX, dv)], axis=1)  # d/dw  (du^T (-[RX]x))
        Jc = np.concatenate([Jw, Jx], axis=2)  # (n, 2, 6)
        wr = w[:, None] * r
        Jp_w = w[:, None, None] * Jp
        Hpp = _accum(obs_point, _outer2(Jp_w, Jp), M)
        bp = _accum(obs_point, (Jp * wr[:, :, None]).sum(axis=1), M)
        fi = free_idx[obs_pose]
        if of.size:
            Jc_w = w[of, None, None] * Jc[of]
            Hcc = _accum(fi[of], _outer2(Jc_w, Jc[of]), F)
            bc = _accum(fi[of], (Jc[of] * wr[of, :, None]).sum(axis=1), F)
        else:
            Hcc, bc = np.zeros((F, 6, 6)), np.zeros((F, 6))
        # dense point-camera coupling W (M, 6F, 3): the reduced camera system is one matrix product
        W = np.zeros((M * F, 6, 3))
        if of.size:
            W += _accum(cell_of, _outer2(w[of, None, None] * Jc[of], Jp[of]), M * F)
        W = W.reshape(M, F, 6, 3).reshape(M, 6 * F, 3)
        Wt = W.transpose(1, 0, 2).reshape(6 * F, 3 * M)
        accepted = False
        for _try in range(4):
            Hpp_d = Hpp + (lam * np.diagonal(Hpp, axis1=1, axis2=2))[:, :, None] * np.eye(3) + 1e-9 * np.eye(3)
            Hpp_inv = np.linalg.inv(Hpp_d)
            dc = np.zeros((F, 6))
            if F:
                Hcc_d = Hcc + (lam * np.diagonal(Hcc, axis1=1, axis2=2))[:, :, None] * np.eye(6)
                S = np.zeros((F, 6, F, 6))
                for k in range(F):
                    S[k, :, k, :] = Hcc_d[k]
                Y = W @ Hpp_inv  # (M, 6F, 3)
                Yt = Y.transpose(1, 0, 2).reshape(6 * F, 3 * M)
                S = S.reshape(6 * F, 6 * F) - Yt @ Wt.T
                g = bc.reshape(-1) - Yt @ bp.reshape(-1)
                try:
                    dc = np.linalg.solve(S, -g).reshape(F, 6)
                except np.linalg.LinAlgError:
                    lam *= 10.0
                    continue
            rhs = -bp
            if F:
                rhs = rhs - (W.transpose(0, 2, 1) @ dc.reshape(-1))
            dX = (Hpp_inv @ rhs[:, :, None])[:, :, 0]
            R2, t2 = R.copy(), t.copy()
            for k, i in enumerate(fr):
                R2[i] = so3_exp(dc[k, :3]) @ R[i]
                t2[i] = t[i] + dc[k, 3:]
            X2 = X + dX
            r2, RX2, Xc2, z2 = residuals(R2, t2, X2)
            cost2 = _huber_cost(np.linalg.norm(r2, axis=1), huber_px)
            if cost2 < cost:
                R, t, X, r, RX, Xc, z, cost = R2, t2, X2, r2, RX2, Xc2, z2, cost2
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
    return out, X, np.linalg.norm(r, axis=1)
