"""SO(3): the hat map, exp and log between rotation vectors and matrices, the left Jacobian.

exp(hat(v)) = I + a K + b K^2 with K = hat(v), a = sin|v|/|v|, b = (1 - cos|v|)/|v|^2
(Rodrigues); below |v|^2 = 1e-12 the series a = 1 - |v|^2/6, b = 1/2 - |v|^2/24 (error below
1e-24). Batch functions take (..., 3); the ``_scalar`` forms take plain floats for per-sample
loops (no array allocation beyond the result).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.rotations.quaternion import quat_xyzw_from_matrix

__all__ = ["check_rotvec", "hat", "matrix_from_rotvec", "matrix_from_rotvec_scalar",
           "rotvec_from_matrix", "rotvec_from_matrix_scalar", "left_jacobian", "left_jacobian_inv", "newton_update_scalar", "EXP_SERIES_TH2"]

EXP_SERIES_TH2 = 1e-12
"""|v|^2 (rad^2) under which the exponential's coefficients are taken from their series."""
_SMALL = EXP_SERIES_TH2


def check_rotvec(v) -> np.ndarray:
    """``v`` as a float array of rotation vectors (rad), shape (3,) or (N, 3), returned; raises
    ValueError naming the shape it got."""
    arr = np.asarray(v, dtype=float)
    if arr.shape[-1:] != (3,) or arr.ndim > 2:
        raise ValueError(f"rotation vectors must have shape (3,) or (N, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("rotation vectors contain NaN or infinite values")
    return arr


def hat(v) -> np.ndarray:
    """The cross-product matrices [v]x, (..., 3) -> (..., 3, 3), with [v]x u = v x u."""
    v = np.asarray(v, dtype=float)
    if v.ndim == 1:  # the per-sample path
        return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    k = np.zeros(v.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2] = -v[..., 2], v[..., 1]
    k[..., 1, 0], k[..., 1, 2] = v[..., 2], -v[..., 0]
    k[..., 2, 0], k[..., 2, 1] = -v[..., 1], v[..., 0]
    return k


def _exp_coefficients(th2):
    small = th2 < _SMALL
    th = np.sqrt(np.where(small, 1.0, th2))
    a = np.where(small, 1.0 - th2 / 6.0, np.sin(th) / th)
    b = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(th)) / (th * th))
    return a, b


def matrix_from_rotvec(v) -> np.ndarray:
    """exp(hat(v)): rotation matrices (..., 3, 3) of rotation vectors (..., 3) (rad)."""
    v = np.asarray(v, dtype=float)
    a, b = _exp_coefficients(np.einsum("...i,...i->...", v, v))
    k = hat(v) if v.ndim > 1 else hat(v[None])[0]
    return np.eye(3) + a[..., None, None] * k + b[..., None, None] * (k @ k)


def matrix_from_rotvec_scalar(x: float, y: float, z: float) -> tuple[float, ...]:
    """exp(hat((x, y, z))) as 9 floats, row-major: the scalar fast path of
    ``matrix_from_rotvec``."""
    xx, yy, zz = x * x, y * y, z * z  # each square once (the same products)
    th2 = xx + yy + zz
    if th2 < _SMALL:
        a, b = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        a, b = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    bx = b * x
    xy, xz, yz = bx * y, bx * z, b * y * z
    ax, ay, az = a * x, a * y, a * z
    return (1.0 - b * (yy + zz), xy - az, xz + ay,
            xy + az, 1.0 - b * (xx + zz), yz - ax,
            xz - ay, yz + ax, 1.0 - b * (xx + yy))


def rotvec_from_matrix(m) -> np.ndarray:
    """log: rotation vectors (N, 3) (rad, |v| <= pi) of rotation matrices (..., 3, 3)."""
    return Rotation.from_quat(quat_xyzw_from_matrix(m)).as_rotvec().reshape(-1, 3)


def rotvec_from_matrix_scalar(m) -> np.ndarray:
    """log of one rotation matrix (3, 3) whose angle is well below pi: its rotation vector (3,)
    (rad); the per-sample fast path of ``rotvec_from_matrix`` (~5 µs against ~40 µs)."""
    c = max(-1.0, min(1.0, 0.5 * (m[0, 0] + m[1, 1] + m[2, 2] - 1.0)))
    a = math.acos(c)
    v = 0.5 * np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
    return v if a < 1e-6 else v * (a / math.sin(a))


def left_jacobian(v) -> np.ndarray:
    """Left Jacobian of SO(3), (..., 3) -> (..., 3, 3): exp(hat(v + d)) ~ exp(hat(J_l(v) d))
    exp(hat(v)) for small d."""
    v = np.asarray(v, dtype=float)
    th2 = np.einsum("...i,...i->...", v, v)
    small = th2 < 1e-8
    th = np.sqrt(np.where(small, 1.0, th2))
    a = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(th)) / (th * th))
    b = np.where(small, 1.0 / 6.0 - th2 / 120.0, (th - np.sin(th)) / (th * th * th))
    k = hat(v) if v.ndim > 1 else hat(v[None])[0]
    return np.eye(3) + a[..., None, None] * k + b[..., None, None] * (k @ k)


def left_jacobian_inv(v) -> np.ndarray:
    """Inverse left Jacobian: log(exp(hat(d)) exp(hat(v))) ~ v + J_l^-1(v) d."""
    v = np.asarray(v, dtype=float)
    th2 = np.einsum("...i,...i->...", v, v)
    small = th2 < 1e-8
    th = np.sqrt(np.where(small, 1.0, th2))
    c = np.where(small, 1.0 / 12.0 + th2 / 720.0,
                 1.0 / (th * th) - (1.0 + np.cos(th)) / (2.0 * th * np.sin(th)))
    k = hat(v) if v.ndim > 1 else hat(v[None])[0]
    return np.eye(3) - 0.5 * k + c[..., None, None] * (k @ k)


def newton_update_scalar(j, r, det: float, m: list, max_step: float) -> tuple[list, float]:
    """One Newton step on SO(3) in plain floats: solve ``J delta = -r`` (3x3, rows ``j``,
    determinant ``det``) by Cramer's rule, cap ``|delta|`` at ``max_step`` (rad) and return
    ``exp(hat(delta)) R`` (9 floats, row-major, from ``m``) and ``|delta|^2``."""
    (j00, j01, j02), (j10, j11, j12), (j20, j21, j22) = j
    r0, r1, r2 = r
    dx = -((j11 * j22 - j12 * j21) * r0 + (j02 * j21 - j01 * j22) * r1
           + (j01 * j12 - j02 * j11) * r2) / det
    dy = -((j12 * j20 - j10 * j22) * r0 + (j00 * j22 - j02 * j20) * r1
           + (j02 * j10 - j00 * j12) * r2) / det
    dz = -((j10 * j21 - j11 * j20) * r0 + (j01 * j20 - j00 * j21) * r1
           + (j00 * j11 - j01 * j10) * r2) / det
    th2 = dx * dx + dy * dy + dz * dz
    if th2 > max_step * max_step:
        sc = max_step / math.sqrt(th2)
        dx, dy, dz, th2 = dx * sc, dy * sc, dz * sc, max_step * max_step
    e0, e1, e2, e3, e4, e5, e6, e7, e8 = matrix_from_rotvec_scalar(dx, dy, dz)
    m0, m1, m2, m3, m4, m5, m6, m7, m8 = m
    m = [e0 * m0 + e1 * m3 + e2 * m6, e0 * m1 + e1 * m4 + e2 * m7, e0 * m2 + e1 * m5 + e2 * m8,
         e3 * m0 + e4 * m3 + e5 * m6, e3 * m1 + e4 * m4 + e5 * m7, e3 * m2 + e4 * m5 + e5 * m8,
         e6 * m0 + e7 * m3 + e8 * m6, e6 * m1 + e7 * m4 + e8 * m7, e6 * m2 + e7 * m5 + e8 * m8]
    return m, th2
