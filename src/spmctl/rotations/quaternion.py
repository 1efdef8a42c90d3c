"""Unit quaternions in scipy's (x, y, z, w) order: checks, from rotation matrices.

scipy's ``Rotation.from_matrix`` re-orthonormalises and costs ~50 µs for one matrix; the
matrices of the kinematic solvers and filters are orthonormal to rounding already, so
Shepperd's method is the cheap, exact path. Which of q, -q comes out does not matter anywhere.

The ``*_scalar`` composition and matrix helpers repeat, on plain floats, the arithmetic of
scipy's own ``Rotation.__mul__`` and ``as_matrix`` operation for operation (each ``Rotation``
object costs 10-30 µs): a per-tick chain of compositions gives the same bits as the
``Rotation`` chain it replaces, with one ``Rotation`` built at its end
(tests/rotations check the equality bit for bit).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["check_quat_xyzw", "quat_xyzw_from_matrix", "quat_xyzw_from_matrix_scalar",
           "rotation_from_matrix", "compose_quat_scalar", "normalize_quat_scalar",
           "matrix_from_quat_scalar"]


def check_quat_xyzw(q, tol: float = 1e-6) -> np.ndarray:
    """``q`` as a float array of unit quaternions (x, y, z, w), shape (4,) or (N, 4), returned.

    Raises ValueError naming the shape it got, or the first quaternion whose norm is not 1
    within ``tol``.
    """
    arr = np.asarray(q, dtype=float)
    if arr.shape[-1:] != (4,) or arr.ndim > 2:
        raise ValueError(f"quaternions must have shape (4,) or (N, 4), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("quaternions contain NaN or infinite values")
    norm = np.linalg.norm(arr.reshape(-1, 4), axis=1)
    bad = np.flatnonzero(np.abs(norm - 1.0) > tol)
    if bad.size:
        raise ValueError(f"quaternion {int(bad[0])} has norm {norm[bad[0]]:.6g}, not 1")
    return arr


def quat_xyzw_from_matrix(m) -> np.ndarray:
    """Quaternions (x, y, z, w) of proper rotation matrices (..., 3, 3), Shepperd's method."""
    m = np.asarray(m)
    m00, m01, m02 = m[..., 0, 0], m[..., 0, 1], m[..., 0, 2]
    m10, m11, m12 = m[..., 1, 0], m[..., 1, 1], m[..., 1, 2]
    m20, m21, m22 = m[..., 2, 0], m[..., 2, 1], m[..., 2, 2]
    tr = m00 + m11 + m22
    k = np.argmax(np.stack([m00, m11, m22, tr], axis=-1), axis=-1)
    d21, d02, d10 = m21 - m12, m02 - m20, m10 - m01
    s01, s02, s12 = m01 + m10, m02 + m20, m12 + m21
    # the four candidates, one per largest component (x, y, z, w), picked by k
    cand = np.stack([1.0 + 2 * m00 - tr, s01, s02, d21,
                     s01, 1.0 + 2 * m11 - tr, s12, d02,
                     s02, s12, 1.0 + 2 * m22 - tr, d10,
                     d21, d02, d10, 1.0 + tr], axis=-1).reshape(m.shape[:-2] + (4, 4))
    q = np.take_along_axis(cand, k[..., None, None], axis=-2)[..., 0, :]
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_xyzw_from_matrix_scalar(m) -> list[float]:
    """The scalar fast path of ``quat_xyzw_from_matrix`` for one matrix given as 9 floats
    (row-major; a flat list or tuple): ~1 µs, for per-sample loops. The same bits as the
    array version (the same candidate on ties, the same arithmetic)."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m
    tr = m00 + m11 + m22
    big = max(m00, m11, m22, tr)
    if big == m00:  # on ties the first largest, as numpy's argmax
        x, y, z, w = 1.0 + 2 * m00 - tr, m01 + m10, m02 + m20, m21 - m12
    elif big == m11:
        x, y, z, w = m01 + m10, 1.0 + 2 * m11 - tr, m12 + m21, m02 - m20
    elif big == m22:
        x, y, z, w = m02 + m20, m12 + m21, 1.0 + 2 * m22 - tr, m10 - m01
    else:
        x, y, z, w = m21 - m12, m02 - m20, m10 - m01, 1.0 + tr
    n = math.sqrt(x * x + y * y + z * z + w * w)
    return [x / n, y / n, z / n, w / n]


def rotation_from_matrix(m) -> Rotation:
    """A scipy ``Rotation`` of orthonormal matrices (..., 3, 3), without re-orthonormalising."""
    return Rotation.from_quat(quat_xyzw_from_matrix(m))


def normalize_quat_scalar(q) -> tuple[float, float, float, float]:
    """``q / |q|`` as ``Rotation.from_quat`` normalises a quaternion (4 floats)."""
    x, y, z, w = q
    n = math.sqrt(x * x + y * y + z * z + w * w)
    return (x / n, y / n, z / n, w / n)


def compose_quat_scalar(p, q, normalize: bool = True) -> tuple[float, float, float, float]:
    """The quaternion of ``Rotation.from_quat(p) * Rotation.from_quat(q)`` for two unit
    quaternions (x, y, z, w) as a ``Rotation`` holds them, bit for bit; ``normalize=False``
    gives the product before scipy's normalisation (hand that to ``Rotation.from_quat`` to
    get the composition itself)."""
    p0, p1, p2, p3 = p
    q0, q1, q2, q3 = q
    x = p3 * q0 + q3 * p0 + (p1 * q2 - p2 * q1)
    y = p3 * q1 + q3 * p1 + (p2 * q0 - p0 * q2)
    z = p3 * q2 + q3 * p2 + (p0 * q1 - p1 * q0)
    w = p3 * q3 - p0 * q0 - p1 * q1 - p2 * q2
    if not normalize:
        return (x, y, z, w)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    return (x / n, y / n, z / n, w / n)


def matrix_from_quat_scalar(q) -> list[float]:
    """``Rotation.as_matrix`` of a unit quaternion (x, y, z, w), 9 floats row-major, bit for
    bit."""
    x, y, z, w = q
    x2, y2, z2, w2 = x * x, y * y, z * z, w * w
    xy, zw, xz, yw, yz, xw = x * y, z * w, x * z, y * w, y * z, x * w
    return [x2 - y2 - z2 + w2, 2 * (xy - zw), 2 * (xz + yw),
            2 * (xy + zw), -x2 + y2 - z2 + w2, 2 * (yz - xw),
            2 * (xz - yw), 2 * (yz + xw), -x2 - y2 + z2 + w2]
