"""Unit quaternions in scipy's (x, y, z, w) order: checks, from rotation matrices.

scipy's ``Rotation.from_matrix`` re-orthonormalises and costs ~50 µs for one matrix; the
matrices of the kinematic solvers and filters are orthonormal to rounding already, so
Shepperd's method is the cheap, exact path. Which of q, -q comes out does not matter anywhere.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["check_quat_xyzw", "quat_xyzw_from_matrix", "quat_xyzw_from_matrix_scalar",
           "rotation_from_matrix"]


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
    (row-major; a flat list or tuple): ~1 µs, for per-sample loops."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m
    tr = m00 + m11 + m22
    big = max(m00, m11, m22, tr)
    if big == tr:
        q = [m21 - m12, m02 - m20, m10 - m01, 1.0 + tr]
    elif big == m00:
        q = [1.0 + 2 * m00 - tr, m01 + m10, m02 + m20, m21 - m12]
    elif big == m11:
        q = [m01 + m10, 1.0 + 2 * m11 - tr, m12 + m21, m02 - m20]
    else:
        q = [m02 + m20, m12 + m21, 1.0 + 2 * m22 - tr, m10 - m01]
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return [x / n for x in q]


def rotation_from_matrix(m) -> Rotation:
    """A scipy ``Rotation`` of orthonormal matrices (..., 3, 3), without re-orthonormalising."""
    return Rotation.from_quat(quat_xyzw_from_matrix(m))
