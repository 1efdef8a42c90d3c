"""Angles: wrapping, and the geodesic angle between two orientations."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["wrap_angle", "wrap_angle_scalar", "geodesic_error"]


def wrap_angle(angle):
    """Wrap angles (rad) to [-pi, pi)."""
    a = np.asarray(angle, dtype=float)
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def wrap_angle_scalar(angle: float) -> float:
    """The scalar fast path of ``wrap_angle`` for one float (rad) -> [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def geodesic_error(rot_ref: Rotation, rot: Rotation) -> np.ndarray:
    """Geodesic angle |log(R_ref^-1 R)| in rad, in [0, pi]; independent of quaternion sign."""
    return (rot_ref.inv() * rot).magnitude()
