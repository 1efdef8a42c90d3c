"""Yaw-pitch-roll: ``ypr = (yaw, pitch, roll)`` in rad with R = Rz(yaw) Ry(pitch) Rx(roll)
(intrinsic ZYX), R mapping platform-frame vectors into the base frame; rates of yaw-pitch-roll
against the base-frame angular velocity ``omega``; the attitude a gravity direction gives.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.rotations.angles import wrap_angle

__all__ = [
    "check_ypr",
    "rotation_from_ypr",
    "ypr_from_rotation",
    "yaw_from_matrix",
    "omega_from_ypr_rate",
    "ypr_rate_from_omega",
    "ypr_error",
    "matrix_from_accel_yaw",
]


def check_ypr(ypr) -> np.ndarray:
    """``ypr`` as a float array, shape (3,) or (N, 3), returned; raises ValueError naming the
    shape it got, or non-finite values. (Also used for any (3,)/(N, 3) vector of rates.)"""
    arr = np.asarray(ypr, dtype=float)
    if arr.shape[-1:] != (3,) or arr.ndim > 2:
        raise ValueError(f"yaw-pitch-roll must have shape (3,) or (N, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("yaw-pitch-roll contains NaN or infinite values")
    return arr


def rotation_from_ypr(ypr) -> Rotation:
    """Rotation from yaw-pitch-roll (rad), shape (3,) or (N, 3)."""
    return Rotation.from_euler("ZYX", check_ypr(ypr))


def ypr_from_rotation(rot: Rotation) -> np.ndarray:
    """Yaw-pitch-roll (rad) of a rotation: yaw, roll in [-pi, pi), pitch in [-pi/2, pi/2]."""
    ypr = rot.as_euler("ZYX")
    ypr[..., 0] = wrap_angle(ypr[..., 0])
    ypr[..., 2] = wrap_angle(ypr[..., 2])
    return ypr


def _rate_matrix(ypr: np.ndarray) -> np.ndarray:
    """E(ypr) with omega = E @ ypr_rate, shape (..., 3, 3)."""
    y, p = ypr[..., 0], ypr[..., 1]
    cy, sy, cp, sp = np.cos(y), np.sin(y), np.cos(p), np.sin(p)
    zero, one = np.zeros_like(y), np.ones_like(y)
    # columns: yaw axis z, pitch axis Rz(y) e_y, roll axis Rz(y) Ry(p) e_x
    return np.stack(
        [
            np.stack([zero, -sy, cy * cp], axis=-1),
            np.stack([zero, cy, sy * cp], axis=-1),
            np.stack([one, zero, -sp], axis=-1),
        ],
        axis=-2,
    )


def omega_from_ypr_rate(ypr, ypr_rate) -> np.ndarray:
    """Base-frame angular velocity (rad/s) from yaw-pitch-roll (rad) and its rates (rad/s)."""
    ypr = check_ypr(ypr)
    rate = check_ypr(ypr_rate)
    return np.einsum("...ij,...j->...i", _rate_matrix(ypr), rate)


def ypr_rate_from_omega(ypr, omega) -> np.ndarray:
    """Yaw-pitch-roll rates (rad/s) from base-frame angular velocity; singular at pitch = ±pi/2."""
    ypr = check_ypr(ypr)
    omega = check_ypr(omega)
    cp = np.cos(ypr[..., 1])
    if np.any(np.abs(cp) < 1e-9):
        raise ValueError("yaw-pitch-roll rates are undefined at pitch = ±90°")
    return np.linalg.solve(_rate_matrix(ypr), omega[..., None])[..., 0]


def ypr_error(rot_ref: Rotation, rot: Rotation) -> np.ndarray:
    """Per-axis yaw-pitch-roll error (measured minus reference), each wrapped to [-pi, pi)."""
    return wrap_angle(ypr_from_rotation(rot) - ypr_from_rotation(rot_ref))


def yaw_from_matrix(m) -> float:
    """ZYX yaw (rad) of one rotation matrix (3, 3): atan2(R10, R00)."""
    return math.atan2(m[1, 0], m[0, 0])


def matrix_from_accel_yaw(accel, yaw: float = 0.0) -> np.ndarray:
    """Rotation matrix (3, 3) with the given ZYX yaw (rad) whose body-frame up vector is
    accel/|accel| (accel: specific force at rest, (3,), any unit).

    Roll = atan2(f_y, f_z), pitch = atan2(-f_x, sqrt(f_y^2 + f_z^2)), the exact inverse of
    f = R^T (0, 0, g) for R = Rz(yaw) Ry(pitch) Rx(roll).
    """
    fx, fy, fz = accel
    roll = math.atan2(fy, fz)
    pitch = math.atan2(-fx, math.hypot(fy, fz))
    return Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
