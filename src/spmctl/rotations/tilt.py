"""Yaw and tilt: an orientation as a turn about the base z axis after tilting the platform's
normal by ``tilt`` towards the direction ``azimuth`` (all rad); the tilt angle of a pose."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["rotation_from_yaw_tilt", "tilt_angle"]


def rotation_from_yaw_tilt(yaw, azimuth, tilt) -> Rotation:
    """Rotation(s) Rz(yaw) * tilt of the normal by ``tilt`` towards ``azimuth`` (all rad,
    broadcast together)."""
    yaw, azimuth, tilt = np.broadcast_arrays(*(np.asarray(x, dtype=float)
                                               for x in (yaw, azimuth, tilt)))
    axis = np.stack([-np.sin(azimuth), np.cos(azimuth), np.zeros_like(azimuth)], axis=-1)
    tilt_part = Rotation.from_rotvec(axis * tilt[..., None])
    return Rotation.from_rotvec(np.stack([np.zeros_like(yaw), np.zeros_like(yaw), yaw], -1)) \
        * tilt_part


def tilt_angle(rot: Rotation) -> np.ndarray:
    """Angle (rad) between the platform normal and the base z axis."""
    n = rot.apply(np.array([0.0, 0.0, 1.0]))
    return np.arccos(np.clip(n[..., 2], -1.0, 1.0))
