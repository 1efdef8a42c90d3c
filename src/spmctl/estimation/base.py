"""The estimator interface shared by every method, its settings handling and input checks.

Frames (docs/estimation.md): an estimate is the rotation R that maps body-frame (IMU, i.e.
platform) vectors into the base frame, z up. ``gyro`` is the body-frame angular velocity
(rad/s); ``accel`` the body-frame specific force (m/s^2), which reads R^T (0, 0, +g) at rest;
``yaw`` the yaw angle (rad) of the ZYX yaw-pitch-roll convention, NaN or None when absent.
"""

from __future__ import annotations

import dataclasses
import math
from abc import ABC, abstractmethod
from typing import Any, ClassVar

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.errors import ConfigError

__all__ = ["Estimator", "build_settings", "check_batch", "skew", "expmap", "tilt_rotation",
           "yaw_of_matrix", "quat_xyzw_from_matrix", "logmap", "STANDARD_GRAVITY"]

STANDARD_GRAVITY = 9.80665
"""Standard gravity (m/s^2)."""


def build_settings(settings_type: type, settings: Any = None, **overrides) -> Any:
    """A frozen settings instance from an instance (or None) and keyword overrides.

    An unknown keyword is a ``ConfigError`` that names it and lists the known ones.
    """
    if settings is not None and not isinstance(settings, settings_type):
        raise ConfigError(f"settings must be a {settings_type.__name__}, got "
                          f"{type(settings).__name__}")
    known = {f.name for f in dataclasses.fields(settings_type)}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ConfigError(f"unknown setting(s) {unknown} for {settings_type.__name__}; "
                          f"known: {sorted(known)}")
    base = settings if settings is not None else settings_type()
    return dataclasses.replace(base, **overrides) if overrides else base


def _vec3(value, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} is not finite: {arr.tolist()}")
    return arr


def check_batch(t, gyro, accel, yaw=None):
    """Check batch inputs; returns float arrays t (N,), gyro (N, 3), accel (N, 3), yaw (N,)|None."""
    t = np.asarray(t, dtype=float)
    gyro = np.asarray(gyro, dtype=float)
    accel = np.asarray(accel, dtype=float)
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"t must be a non-empty 1-D array (s), got shape {t.shape}")
    n = t.size
    for name, arr in (("gyro", gyro), ("accel", accel)):
        if arr.shape != (n, 3):
            raise ValueError(f"{name} must have shape ({n}, 3), got {arr.shape}")
        bad = np.flatnonzero(~np.all(np.isfinite(arr), axis=1))
        if bad.size:
            raise ValueError(f"{name} is not finite at sample {bad[0]}")
    bad = np.flatnonzero(~np.isfinite(t))
    if bad.size:
        raise ValueError(f"t is not finite at sample {bad[0]}")
    bad = np.flatnonzero(np.diff(t) <= 0.0)
    if bad.size:
        raise ValueError(f"t must increase strictly: t[{bad[0] + 1}] = {t[bad[0] + 1]!r} s "
                         f"follows t[{bad[0]}] = {t[bad[0]]!r} s")
    if yaw is not None:
        yaw = np.asarray(yaw, dtype=float)
        if yaw.shape != (n,):
            raise ValueError(f"yaw must have shape ({n},), got {yaw.shape}")
        bad = np.flatnonzero(np.isinf(yaw))
        if bad.size:
            raise ValueError(f"yaw is infinite at sample {bad[0]} (use NaN for 'no measurement')")
    return t, gyro, accel, yaw


def skew(v: np.ndarray) -> np.ndarray:
    """The cross-product matrix [v]x (3, 3) with [v]x u = v x u."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def expmap(phi: np.ndarray) -> np.ndarray:
    """Rotation matrix exp([phi]x) (Rodrigues) of a rotation vector phi (rad), shape (3,)."""
    a2 = float(phi @ phi)
    k = skew(phi)
    if a2 < 1e-12:
        # second-order series; the error is O(|phi|^3) < 1e-18
        return np.eye(3) + k + 0.5 * (k @ k)
    a = math.sqrt(a2)
    return np.eye(3) + (math.sin(a) / a) * k + ((1.0 - math.cos(a)) / a2) * (k @ k)


def logmap(m: np.ndarray) -> np.ndarray:
    """Rotation vector (3,) (rad) of a rotation matrix whose angle is well below pi (the
    per-sample path: ~5 µs against ~40 µs for ``Rotation.from_matrix(m).as_rotvec()``)."""
    c = max(-1.0, min(1.0, 0.5 * (m[0, 0] + m[1, 1] + m[2, 2] - 1.0)))
    a = math.acos(c)
    v = 0.5 * np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
    return v if a < 1e-6 else v * (a / math.sin(a))


def quat_xyzw_from_matrix(m: np.ndarray) -> list[float]:
    """Unit quaternion (x, y, z, w) of a rotation matrix (3, 3), Shepperd's method.

    The per-sample path of ``Estimator.update``: ~1 µs against ~40 µs for
    ``Rotation.from_matrix``; which of q, -q comes out does not matter anywhere.
    """
    m00, m01, m02 = float(m[0, 0]), float(m[0, 1]), float(m[0, 2])
    m10, m11, m12 = float(m[1, 0]), float(m[1, 1]), float(m[1, 2])
    m20, m21, m22 = float(m[2, 0]), float(m[2, 1]), float(m[2, 2])
    tr = m00 + m11 + m22
    if tr >= m00 and tr >= m11 and tr >= m22:
        w = 0.5 * math.sqrt(max(1.0 + tr, 0.0))
        f = 0.25 / w
        return [(m21 - m12) * f, (m02 - m20) * f, (m10 - m01) * f, w]
    if m00 >= m11 and m00 >= m22:
        x = 0.5 * math.sqrt(max(1.0 + m00 - m11 - m22, 0.0))
        f = 0.25 / x
        return [x, (m01 + m10) * f, (m02 + m20) * f, (m21 - m12) * f]
    if m11 >= m22:
        y = 0.5 * math.sqrt(max(1.0 - m00 + m11 - m22, 0.0))
        f = 0.25 / y
        return [(m01 + m10) * f, y, (m12 + m21) * f, (m02 - m20) * f]
    z = 0.5 * math.sqrt(max(1.0 - m00 - m11 + m22, 0.0))
    f = 0.25 / z
    return [(m02 + m20) * f, (m12 + m21) * f, z, (m10 - m01) * f]


def yaw_of_matrix(m: np.ndarray) -> float:
    """ZYX yaw (rad) of a rotation matrix: atan2(R10, R00)."""
    return math.atan2(m[1, 0], m[0, 0])


def tilt_rotation(accel: np.ndarray, yaw: float = 0.0) -> np.ndarray:
    """Rotation matrix with the given ZYX yaw (rad) whose body-frame up vector is accel/|accel|.

    Roll = atan2(f_y, f_z), pitch = atan2(-f_x, sqrt(f_y^2 + f_z^2)), the exact inverse of
    f = R^T (0, 0, g) for R = Rz(yaw) Ry(pitch) Rx(roll).
    """
    fx, fy, fz = accel
    roll = math.atan2(fy, fz)
    pitch = math.atan2(-fx, math.hypot(fy, fz))
    return Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()


class Estimator(ABC):
    """An attitude estimator updated one sample at a time.

    ``update(t, gyro, accel, yaw=None)`` takes one sample: t (s), gyro (3,) rad/s body frame,
    accel (3,) m/s^2 body-frame specific force, yaw (rad) or None/NaN for no yaw measurement;
    it returns the estimate after the sample as a ``Rotation`` (body -> base). The interval
    to the previous sample is taken from the timestamps; the first sample after ``reset``
    initialises the filter. ``run`` applies ``update`` to a whole recording.
    """

    method: ClassVar[str]
    settings_type: ClassVar[type]

    def __init__(self, settings=None, **overrides):
        self.settings = build_settings(self.settings_type, settings, **overrides)
        self._t_prev: float | None = None
        self._matrix: np.ndarray | None = None
        self.reset()

    # ----------------------------------------------------------------- interface
    def reset(self, rotation: Rotation | None = None) -> None:
        """Forget all samples. ``rotation`` (optional) fixes the initial attitude instead of the
        first sample's accelerometer (and yaw)."""
        self._t_prev = None
        self._matrix = None
        self._reset(rotation)

    def update(self, t: float, gyro, accel, yaw: float | None = None) -> Rotation:
        """Process one sample and return the attitude estimate (body -> base)."""
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"t must be finite, got {t!r}")
        gyro = _vec3(gyro, "gyro")
        accel = _vec3(accel, "accel")
        if yaw is None:
            yaw = math.nan
        yaw = float(yaw)
        if math.isinf(yaw):
            raise ValueError("yaw is infinite (use None or NaN for 'no measurement')")
        return Rotation.from_quat(quat_xyzw_from_matrix(self._update_checked(t, gyro, accel,
                                                                              yaw)))

    def run(self, t, gyro, accel, yaw=None, initial: Rotation | None = None) -> Rotation:
        """Reset (to ``initial`` if given), then update with every sample of a recording.

        Shapes: t (N,), gyro (N, 3), accel (N, 3), yaw (N,) or None. Returns N estimates.
        """
        t, gyro, accel, yaw = check_batch(t, gyro, accel, yaw)
        self.reset(initial)
        out = np.empty((t.size, 3, 3))
        nan = math.nan
        for k in range(t.size):
            out[k] = self._update_checked(float(t[k]), gyro[k], accel[k],
                                          nan if yaw is None else float(yaw[k]))
        return Rotation.from_matrix(out)

    @property
    def rotation(self) -> Rotation | None:
        """The latest estimate (body -> base), or None before the first sample."""
        return None if self._matrix is None else Rotation.from_matrix(self._matrix)

    # ----------------------------------------------------------------- internals
    def _update_checked(self, t: float, gyro: np.ndarray, accel: np.ndarray,
                        yaw: float) -> np.ndarray:
        if self._t_prev is None:
            m = self._first(t, gyro, accel, yaw)
        else:
            dt = t - self._t_prev
            if not dt > 0.0:
                raise ValueError(f"timestamps must increase: t = {t!r} s after "
                                 f"{self._t_prev!r} s")
            m = self._step(t, dt, gyro, accel, yaw)
        self._t_prev = t
        self._matrix = m
        return m

    @abstractmethod
    def _reset(self, rotation: Rotation | None) -> None: ...

    @abstractmethod
    def _first(self, t: float, gyro: np.ndarray, accel: np.ndarray, yaw: float) -> np.ndarray:
        """Initialise from the first sample; returns the rotation matrix (3, 3)."""

    @abstractmethod
    def _step(self, t: float, dt: float, gyro: np.ndarray, accel: np.ndarray,
              yaw: float) -> np.ndarray:
        """Process a sample dt (s) after the previous one; returns the rotation matrix."""
