"""Similarity alignment of point sets and trajectories (numpy only).

* :class:`Sim3`: a similarity transform ``p -> scale * R @ p + t``.
* :func:`umeyama`: the closed-form least-squares Sim(3) (or SE(3)) between two
  point sets (Umeyama, PAMI 1991).
* :func:`umeyama_planar`: the same with the rotation constrained so that a known
  "up" direction of the source maps onto a known "up" direction of the target
  (only the rotation about that axis, the scale and the translation are
  estimated).  Used when the motion alone cannot fix the rotation, e.g. a
  straight drive.
* :func:`ate_rmse`: absolute trajectory error after alignment (as
  ``evo_ape --align --correct_scale`` computes it).
* :func:`rotation_average`: chordal L2 mean of rotations.
* :class:`RunningUmeyama`, :class:`RunningRotationAverage`: the same two
  estimates over a growing trajectory in O(1) per added pose (running moments),
  for judging every frame of a long drive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from splam_filter.core.errors import InvalidInputError


def _points(name: str, a, min_n: int = 1) -> np.ndarray:
    p = np.asarray(a, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InvalidInputError(f"{name} must have shape (N, 3), got {p.shape}")
    if p.shape[0] < min_n:
        raise InvalidInputError(f"{name} needs at least {min_n} points, got {p.shape[0]}")
    if not np.all(np.isfinite(p)):
        raise InvalidInputError(f"{name} contains NaN or infinite values")
    return p


def project_to_so3(M) -> np.ndarray:
    """The rotation matrix nearest (Frobenius) to a 3x3 matrix."""
    U, _, Vt = np.linalg.svd(np.asarray(M, dtype=float))
    D = np.eye(3)
    D[2, 2] = np.sign(np.linalg.det(U @ Vt)) or 1.0
    return U @ D @ Vt


def rotation_angle_rad(R) -> float:
    """The rotation angle of a 3x3 rotation matrix, [0, pi]."""
    c = (float(np.trace(np.asarray(R, dtype=float))) - 1.0) / 2.0
    return float(math.acos(min(1.0, max(-1.0, c))))


def rotation_average(rotations) -> np.ndarray:
    """Chordal L2 mean of (N, 3, 3) rotations (the SO(3) projection of their sum)."""
    Rs = np.asarray(rotations, dtype=float)
    if Rs.ndim != 3 or Rs.shape[1:] != (3, 3) or Rs.shape[0] == 0:
        raise InvalidInputError(f"rotation_average needs (N, 3, 3) rotations, got shape {Rs.shape}")
    return project_to_so3(Rs.sum(axis=0))


@dataclass(frozen=True, eq=False)
class Sim3:
    """A similarity transform ``p -> scale * R @ p + t`` (``dst_from_src``).

    ``scale`` > 0, ``R`` (3, 3) rotation, ``t`` (3,) translation (in the
    destination frame's units).
    """

    scale: float
    R: np.ndarray
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        R = np.array(self.R, dtype=float)
        t = np.array(self.t, dtype=float).reshape(-1)
        s = float(self.scale)
        if R.shape != (3, 3) or t.shape != (3,):
            raise InvalidInputError(f"Sim3 needs R (3, 3) and t (3,), got {R.shape} and {t.shape}")
        if not (math.isfinite(s) and s > 0):
            raise InvalidInputError(f"Sim3.scale must be a finite positive number, got {self.scale!r}")
        if not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
            raise InvalidInputError("Sim3 contains NaN or infinite values")
        if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise InvalidInputError("Sim3.R must be a proper rotation matrix (orthonormal, det +1)")
        R.setflags(write=False)
        t.setflags(write=False)
        object.__setattr__(self, "scale", s)
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", t)

    @classmethod
    def identity(cls) -> "Sim3":
        return cls(1.0, np.eye(3), np.zeros(3))

    @classmethod
    def from_matrix(cls, M) -> "Sim3":
        """From a 4x4 matrix whose upper-left block is ``scale * R``."""
        M = np.asarray(M, dtype=float)
        if M.shape != (4, 4):
            raise InvalidInputError(f"Sim3.from_matrix needs a 4x4 matrix, got {M.shape}")
        sR = M[:3, :3]
        s = float(np.cbrt(np.linalg.det(sR)))
        if not s > 0:
            raise InvalidInputError("Sim3.from_matrix: the 3x3 block has a non-positive determinant")
        return cls(s, project_to_so3(sR / s), M[:3, 3])

    def apply(self, points) -> np.ndarray:
        """Map (N, 3) (or (3,)) points from the source into the destination frame."""
        p = np.asarray(points, dtype=float)
        return self.scale * p @ self.R.T + self.t

    def matrix(self) -> np.ndarray:
        """The 4x4 homogeneous matrix (upper-left block ``scale * R``)."""
        M = np.eye(4)
        M[:3, :3] = self.scale * self.R
        M[:3, 3] = self.t
        return M

    def inverse(self) -> "Sim3":
        Rt = self.R.T
        return Sim3(1.0 / self.scale, Rt, -(Rt @ self.t) / self.scale)

    def __matmul__(self, other: "Sim3") -> "Sim3":
        """Composition: ``(a @ b).apply(p) == a.apply(b.apply(p))``."""
        if not isinstance(other, Sim3):
            return NotImplemented
        return Sim3(self.scale * other.scale, self.R @ other.R, self.scale * self.R @ other.t + self.t)

    def transform_pose(self, src_from_x) -> np.ndarray:
        """Map a rigid 4x4 pose ``src_from_x`` to ``dst_from_x`` (rotation stays orthonormal, translation scaled)."""
        T = np.asarray(src_from_x, dtype=float)
        out = np.eye(4)
        out[:3, :3] = self.R @ T[:3, :3]
        out[:3, 3] = self.scale * self.R @ T[:3, 3] + self.t
        return out

    def __repr__(self) -> str:
        ang = math.degrees(rotation_angle_rad(self.R))
        return f"Sim3(scale={self.scale:.4g}, rot={ang:.2f}deg, t={np.round(self.t, 4).tolist()})"


def umeyama(src, dst, with_scale: bool = True) -> Sim3:
    """Least-squares ``dst ~ scale * R @ src + t`` for (N, 3) corresponding points.

    ``with_scale=False`` fixes the scale at 1 (SE(3)).  Needs N >= 3
    non-collinear points for a unique rotation; degenerate (collinear) sets give
    *a* minimiser (the rotation about the line is arbitrary): check the spread
    yourself or use :func:`umeyama_planar`.
    """
    x = _points("umeyama src", src, 2)
    y = _points("umeyama dst", dst, 2)
    if x.shape != y.shape:
        raise InvalidInputError(f"umeyama needs src and dst of the same shape, got {x.shape} and {y.shape}")
    n = x.shape[0]
    mx, my = x.mean(axis=0), y.mean(axis=0)
    xc, yc = x - mx, y - my
    var_x = float((xc**2).sum()) / n
    cov = yc.T @ xc / n
    return _umeyama_from_moments(n, mx, my, var_x, cov, with_scale)


def _umeyama_from_moments(n: int, mx, my, var_x: float, cov, with_scale: bool) -> Sim3:
    if var_x <= 1e-300:
        raise InvalidInputError("umeyama: the source points all coincide; the alignment is undefined")
    U, d, Vt = np.linalg.svd(cov)
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1.0
    R = U @ S @ Vt
    s = float(np.trace(np.diag(d) @ S) / var_x) if with_scale else 1.0
    if with_scale and not s > 0:
        raise InvalidInputError("umeyama: the estimated scale is not positive (degenerate point sets)")
    t = my - s * R @ mx
    return Sim3(s, R, t)


class RunningUmeyama:
    """:func:`umeyama` over point pairs added one at a time, O(1) per pair.

    Keeps the first and second moments (relative to the first pair, so the sums
    stay well conditioned far from the origin); :meth:`solve` gives the same
    transform as ``umeyama(all_src, all_dst)`` up to rounding (~1e-12 relative).
    """

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.n = 0
        self._x0 = np.zeros(3)
        self._y0 = np.zeros(3)
        self._sx = np.zeros(3)
        self._sy = np.zeros(3)
        self._sxx = 0.0
        self._sxy = np.zeros((3, 3))  # sum of y x^T
        self._lo = np.full(3, np.inf)
        self._hi = np.full(3, -np.inf)

    def add(self, src_point, dst_point) -> None:
        x = np.asarray(src_point, dtype=float).reshape(3)
        y = np.asarray(dst_point, dtype=float).reshape(3)
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            raise InvalidInputError("RunningUmeyama.add needs finite 3-vectors (got NaN or inf)")
        if self.n == 0:
            self._x0, self._y0 = x.copy(), y.copy()
        xs, ys = x - self._x0, y - self._y0
        self.n += 1
        self._sx += xs
        self._sy += ys
        self._sxx += float(xs @ xs)
        self._sxy += np.outer(ys, xs)
        np.minimum(self._lo, x, out=self._lo)
        np.maximum(self._hi, x, out=self._hi)

    @property
    def src_extent(self) -> np.ndarray:
        """Per-axis range (max - min) of the source points (zeros when empty)."""
        return np.zeros(3) if self.n == 0 else self._hi - self._lo

    def solve(self, with_scale: bool = True) -> Sim3:
        if self.n < 2:
            raise InvalidInputError(f"RunningUmeyama.solve needs at least 2 point pairs, has {self.n}")
        n = self.n
        mxs, mys = self._sx / n, self._sy / n
        var_x = self._sxx / n - float(mxs @ mxs)
        cov = self._sxy / n - np.outer(mys, mxs)
        return _umeyama_from_moments(n, mxs + self._x0, mys + self._y0, var_x, cov, with_scale)


class RunningRotationAverage:
    """:func:`rotation_average` of rotations added one at a time (a running sum)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self.n = 0
        self._sum = np.zeros((3, 3))

    def add(self, R) -> None:
        self._sum += np.asarray(R, dtype=float).reshape(3, 3)
        self.n += 1

    def mean(self) -> np.ndarray:
        if self.n == 0:
            raise InvalidInputError("RunningRotationAverage.mean: no rotations added yet")
        return project_to_so3(self._sum)


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector ``a`` onto unit vector ``b``."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v = np.cross(a, b)
    c = float(a @ b)
    if c < -1.0 + 1e-12:  # opposite: rotate pi about any axis orthogonal to a
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def umeyama_planar(src, dst, up_src, up_dst=(0.0, 0.0, 1.0), with_scale: bool = True) -> Sim3:
    """Least-squares Sim(3) whose rotation maps ``up_src`` exactly onto ``up_dst``.

    Only the rotation about ``up_dst`` (one angle), the scale and the
    translation are estimated, so collinear points (a straight drive) still give
    a unique answer as long as they span some distance.  Exact minimiser of
    ``sum |dst - (s R src + t)|^2`` under the constraint.
    """
    x = _points("umeyama_planar src", src, 2)
    y = _points("umeyama_planar dst", dst, 2)
    if x.shape != y.shape:
        raise InvalidInputError(f"umeyama_planar needs src and dst of the same shape, got {x.shape} and {y.shape}")
    u_s = np.asarray(up_src, dtype=float).reshape(3)
    u_d = np.asarray(up_dst, dtype=float).reshape(3)
    if not (np.linalg.norm(u_s) > 1e-12 and np.linalg.norm(u_d) > 1e-12):
        raise InvalidInputError("umeyama_planar: up vectors must be non-zero")
    # Work in a destination-aligned basis where up_dst is +z.
    B = _rotation_between(u_d, np.array([0.0, 0.0, 1.0]))  # maps up_dst to z
    R0 = B @ _rotation_between(u_s, u_d)  # maps up_src to z
    xs = x @ R0.T
    yd = y @ B.T
    n = x.shape[0]
    xc = xs - xs.mean(axis=0)
    yc = yd - yd.mean(axis=0)
    var_x = float((xc**2).sum()) / n
    if var_x <= 1e-300:
        raise InvalidInputError("umeyama_planar: the source points all coincide; the alignment is undefined")
    # the angle about z maximising sum yc . Rz xc
    a = float((xc[:, 0] * yc[:, 0] + xc[:, 1] * yc[:, 1]).sum())
    b = float((xc[:, 0] * yc[:, 1] - xc[:, 1] * yc[:, 0]).sum())
    th = math.atan2(b, a)
    c, s_ = math.cos(th), math.sin(th)
    Rz = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
    if with_scale:
        s = float((yc * (xc @ Rz.T)).sum()) / n / var_x
        if not s > 0:
            raise InvalidInputError("umeyama_planar: the estimated scale is not positive (trajectories disagree)")
    else:
        s = 1.0
    R = B.T @ Rz @ R0
    t = y.mean(axis=0) - s * R @ x.mean(axis=0)
    return Sim3(s, project_to_so3(R), t)


@dataclass(frozen=True, eq=False)
class AteResult:
    """Absolute trajectory error: RMS position error [m] after alignment.

    ``aligned``: (N, 3) the estimate mapped into the ground-truth frame.
    ``sim3``: ``gt_from_est`` (identity when ``align="none"``).
    """

    rmse_m: float
    aligned: np.ndarray
    sim3: Sim3
    errors_m: np.ndarray

    @property
    def max_m(self) -> float:
        return float(self.errors_m.max()) if self.errors_m.size else 0.0


def ate_rmse(est, gt, align: str = "sim3") -> AteResult:
    """ATE of (N, 3) estimated positions against (N, 3) ground truth.

    ``align``: ``"sim3"`` (monocular: scale unobservable), ``"se3"`` or
    ``"none"``.
    """
    e = _points("ate_rmse est", est, 1)
    g = _points("ate_rmse gt", gt, 1)
    if e.shape != g.shape:
        raise InvalidInputError(f"ate_rmse needs est and gt of the same shape, got {e.shape} and {g.shape}")
    if align == "sim3":
        T = umeyama(e, g, with_scale=True)
    elif align == "se3":
        T = umeyama(e, g, with_scale=False)
    elif align == "none":
        T = Sim3.identity()
    else:
        raise InvalidInputError(f"ate_rmse: align must be 'sim3', 'se3' or 'none', got {align!r}")
    a = T.apply(e)
    err = np.linalg.norm(a - g, axis=1)
    return AteResult(float(np.sqrt(np.mean(err**2))), a, T, err)


def local_scales(est, gt, segment_m: float = 0.5) -> np.ndarray:
    """True-to-estimated scale of consecutive segments of a monocular trajectory.

    The (N, 3) ground-truth centres are cut into consecutive pieces at least ``segment_m`` of straight-line
    true displacement long; per piece, the ratio of the true displacement to the estimated one.  A steady
    monocular SLAM keeps the ratio roughly constant (its unknown scale); its spread is the scale drift.
    Pieces whose estimated displacement is zero are left out.  Empty when the trajectory is shorter.
    """
    e = _points("local_scales est", est, 1)
    g = _points("local_scales gt", gt, 1)
    if e.shape != g.shape:
        raise InvalidInputError(f"local_scales needs est and gt of the same shape, got {e.shape} and {g.shape}")
    if not (math.isfinite(segment_m) and segment_m > 0):
        raise InvalidInputError(f"local_scales: segment_m must be a finite number > 0, got {segment_m!r}")
    out, i = [], 0
    for j in range(1, len(g)):
        dg = float(np.linalg.norm(g[j] - g[i]))
        if dg >= segment_m:
            de = float(np.linalg.norm(e[j] - e[i]))
            if de > 0:
                out.append(dg / de)
            i = j
    return np.asarray(out, dtype=float)


def scale_drift(est, gt, segment_m: float = 0.5) -> float | None:
    """The spread of :func:`local_scales`: largest over smallest segment scale (1 = no drift); None with
    fewer than two segments."""
    s = local_scales(est, gt, segment_m)
    return float(s.max() / s.min()) if s.size >= 2 else None
