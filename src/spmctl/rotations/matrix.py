"""Rotation matrices: checks, from unit quaternions, the nearest rotation to any 3x3 matrix.

A rotation matrix R maps platform-frame vectors into the base frame (docs/conventions.md).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["check_matrix", "matrix_from_quat_xyzw", "matrix_from_quat_wxyz_scalar", "matrix_nearest"]


def check_matrix(m, tol: float = 1e-6) -> np.ndarray:
    """``m`` as a float array of rotation matrices, shape (3, 3) or (N, 3, 3), returned.

    Raises ValueError naming the shape it got, or the first matrix that is not orthonormal with
    determinant +1 within ``tol``.
    """
    arr = np.asarray(m, dtype=float)
    if arr.shape[-2:] != (3, 3) or arr.ndim > 3:
        raise ValueError(f"rotation matrices must have shape (3, 3) or (N, 3, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("rotation matrices contain NaN or infinite values")
    err = np.abs(np.swapaxes(arr, -1, -2) @ arr - np.eye(3)).reshape(-1, 9).max(axis=1)
    det = np.linalg.det(arr.reshape(-1, 3, 3))
    bad = np.flatnonzero((err > tol) | (np.abs(det - 1.0) > tol))
    if bad.size:
        raise ValueError(f"matrix {int(bad[0])} is not a rotation (|R^T R - I| = "
                         f"{err[bad[0]]:.2g}, det = {det[bad[0]]:.6g})")
    return arr


def matrix_from_quat_xyzw(q) -> np.ndarray:
    """Rotation matrices (N, 3, 3) of unit quaternions (N, 4) in (x, y, z, w) order."""
    q = np.asarray(q, dtype=float)
    x, y, z, w = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    m = np.empty((len(q), 3, 3))
    m[:, 0, 0] = 1 - 2 * (y * y + z * z)
    m[:, 0, 1] = 2 * (x * y - z * w)
    m[:, 0, 2] = 2 * (x * z + y * w)
    m[:, 1, 0] = 2 * (x * y + z * w)
    m[:, 1, 1] = 1 - 2 * (x * x + z * z)
    m[:, 1, 2] = 2 * (y * z - x * w)
    m[:, 2, 0] = 2 * (x * z - y * w)
    m[:, 2, 1] = 2 * (y * z + x * w)
    m[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return m


def matrix_from_quat_wxyz_scalar(q) -> np.ndarray:
    """Rotation matrix (3, 3) of one quaternion in (w, x, y, z) order (scalar first, as the
    seed's filter and the vqf/imufusion libraries keep it), normalised first: the per-sample
    path."""
    w, x, y, z = (float(c) for c in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def matrix_nearest(m) -> np.ndarray:
    """The rotation matrix nearest (Frobenius) to a 3x3 matrix, by SVD."""
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    return u @ np.diag([1.0, 1.0, d]) @ vt
