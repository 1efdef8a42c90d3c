"""Stacks of 3x3 matrices (N, 3, 3) for the calibration fit, where N is a session's ~1000 ticks:
numpy's matmul loops over the matrices one by one (~0.5 us each) and ``rotvec_from_matrix``
goes through the quaternion and scipy's ``as_rotvec``, so these write the products as three
broadcast products, or as one BLAS product where one factor is the same for every sample, and
the log of small rotations from the axial vector and the trace."""

from __future__ import annotations

import numpy as np

from spmctl.rotations import rotvec_from_matrix

__all__ = ["const_left", "const_right", "rotvec_from_small_matrix", "stack_cross", "stack_inv",
           "stack_mul", "stack_mul_t"]


def stack_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a_k b_k for stacks (N, 3, 3)."""
    return (a[:, :, 0, None] * b[:, None, 0, :] + a[:, :, 1, None] * b[:, None, 1, :]
            + a[:, :, 2, None] * b[:, None, 2, :])


def stack_mul_t(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a_k^T b_k for stacks (N, 3, 3)."""
    return (a[:, 0, :, None] * b[:, 0, None, :] + a[:, 1, :, None] * b[:, 1, None, :]
            + a[:, 2, :, None] * b[:, 2, None, :])


def const_left(c: np.ndarray, b: np.ndarray) -> np.ndarray:
    """c b_k for one matrix c (3, 3) and a stack b (N, 3, 3), as one (3, 3) @ (3, 3N) product."""
    n = len(b)
    return (c @ b.transpose(1, 0, 2).reshape(3, 3 * n)).reshape(3, n, 3).transpose(1, 0, 2)


def const_right(b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """b_k c for a stack b (N, 3, 3) and one matrix c (3, 3), as one (3N, 3) @ (3, 3) product."""
    return (b.reshape(-1, 3) @ c).reshape(-1, 3, 3)


def stack_cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` of vectors (..., 3): its products and differences, in its order (the same
    bits), without its set-up (axis moves, dtype casts: half its cost on a fit's stacks)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], -1)


def stack_inv(j: np.ndarray) -> np.ndarray:
    """Inverses of a stack (N, 3, 3) from the adjugate (the rows' cross products over the
    determinant): numpy's inv runs one LAPACK solve per matrix."""
    adj = np.swapaxes(stack_cross(j[:, [1, 2, 0]], j[:, [2, 0, 1]]), 1, 2)
    return adj / np.einsum("ni,ni->n", j[:, 0], adj[:, :, 0])[:, None, None]


def rotvec_from_small_matrix(m: np.ndarray) -> np.ndarray:
    """``rotvec_from_matrix`` (N, 3, 3) -> (N, 3) of the fit's rotations (residuals, motion
    between samples), which are small: from the axial vector (sin t u) and the trace (cos t), a
    fifth of the cost of the quaternion and scipy's ``as_rotvec``; rotations beyond pi/2 (where
    the axial vector loses the axis) go through ``rotvec_from_matrix``."""
    ax = 0.5 * np.stack([m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0],
                         m[:, 1, 0] - m[:, 0, 1]], -1)
    c = 0.5 * (m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2] - 1.0)
    s2 = np.einsum("ni,ni->n", ax, ax)
    small = s2 < 1e-12
    s = np.sqrt(np.where(small, 1.0, s2))
    # t / sin t, with its series 1 + s^2 / 6 below |s| = 1e-6 (error below 1e-24)
    scale = np.where(small, 1.0 + s2 / 6.0, np.arctan2(s, c) / s)
    out = ax * scale[:, None]
    big = c <= 0.0
    if big.any():
        out[big] = rotvec_from_matrix(m[big])
    return out
