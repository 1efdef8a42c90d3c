"""Orientation helpers over ``scipy.spatial.transform.Rotation``.

Conventions (docs/conventions.md): an orientation maps platform-frame vectors into the base
frame; yaw-pitch-roll ``ypr = (yaw, pitch, roll)`` in rad with R = Rz(yaw) Ry(pitch) Rx(roll);
angular velocity ``omega`` is expressed in the base frame.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = [
    "rotation_from_ypr",
    "ypr_from_rotation",
    "omega_from_ypr_rate",
    "ypr_rate_from_omega",
    "wrap_angle",
    "geodesic_error",
    "ypr_error",
    "tilt_angle",
]


def wrap_angle(angle):
    """Wrap angles (rad) to [-pi, pi)."""
    a = np.asarray(angle, dtype=float)
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def _check_ypr(ypr) -> np.ndarray:
    arr = np.asarray(ypr, dtype=float)
    if arr.shape[-1:] != (3,) or arr.ndim > 2:
        raise ValueError(f"yaw-pitch-roll must have shape (3,) or (N, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("yaw-pitch-roll contains NaN or infinite values")
    return arr


def rotation_from_ypr(ypr) -> Rotation:
    """Rotation from yaw-pitch-roll (rad), shape (3,) or (N, 3)."""
    return Rotation.from_euler("ZYX", _check_ypr(ypr))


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
    ypr = _check_ypr(ypr)
    rate = _check_ypr(ypr_rate)
    return np.einsum("...ij,...j->...i", _rate_matrix(ypr), rate)


def ypr_rate_from_omega(ypr, omega) -> np.ndarray:
    """Yaw-pitch-roll rates (rad/s) from base-frame angular velocity; singular at pitch = ±pi/2."""
    ypr = _check_ypr(ypr)
    omega = _check_ypr(omega)
    cp = np.cos(ypr[..., 1])
    if np.any(np.abs(cp) < 1e-9):
        raise ValueError("yaw-pitch-roll rates are undefined at pitch = ±90°")
    return np.linalg.solve(_rate_matrix(ypr), omega[..., None])[..., 0]


def geodesic_error(rot_ref: Rotation, rot: Rotation) -> np.ndarray:
    """Geodesic angle |log(R_ref^-1 R)| in rad, in [0, pi]; independent of quaternion sign."""
    return (rot_ref.inv() * rot).magnitude()


def ypr_error(rot_ref: Rotation, rot: Rotation) -> np.ndarray:
    """Per-axis yaw-pitch-roll error (measured minus reference), each wrapped to [-pi, pi)."""
    return wrap_angle(ypr_from_rotation(rot) - ypr_from_rotation(rot_ref))


def tilt_angle(rot: Rotation) -> np.ndarray:
    """Angle (rad) between the platform normal and the base z axis."""
    n = rot.apply(np.array([0.0, 0.0, 1.0]))
    return np.arccos(np.clip(n[..., 2], -1.0, 1.0))
