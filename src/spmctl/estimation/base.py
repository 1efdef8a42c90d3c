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
from spmctl.rotations import normalize_quat_scalar, quat_xyzw_from_matrix_scalar
from spmctl.rotations.fast import rotation_from_quat_scalar
from spmctl.units import STANDARD_GRAVITY

__all__ = ["Estimator", "build_settings", "check_batch", "check_time", "check_yaw", "floats3",
           "STANDARD_GRAVITY"]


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
    x, y, z = arr.tolist()
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"{name} is not finite: {arr.tolist()}")
    return arr


def floats3(value, name: str) -> list | tuple:
    """``_vec3(value, name).tolist()`` without the array where the input already is a float
    array (3,) or 3 plain floats (a per-sample loop: the array costs ~1 us a vector); the
    same checks, the same messages."""
    if type(value) is np.ndarray and value.shape == (3,) and value.dtype == np.float64:
        v = value.tolist()
    elif type(value) in (list, tuple) and len(value) == 3 and \
            type(value[0]) is float and type(value[1]) is float and type(value[2]) is float:
        v = value
    else:
        return _vec3(value, name).tolist()
    if not (math.isfinite(v[0]) and math.isfinite(v[1]) and math.isfinite(v[2])):
        raise ValueError(f"{name} is not finite: {list(v)}")
    return v


def check_time(t) -> float:
    """A sample's time (s) as a finite float; ValueError otherwise."""
    t = float(t)
    if not math.isfinite(t):
        raise ValueError(f"t must be finite, got {t!r}")
    return t


def check_yaw(yaw) -> float:
    """A sample's yaw (rad) as a float, NaN for None; ValueError for an infinite one."""
    yaw = math.nan if yaw is None else float(yaw)
    if math.isinf(yaw):
        raise ValueError("yaw is infinite (use None or NaN for 'no measurement')")
    return yaw


def _flat9(matrix) -> list | tuple:
    """An estimate's matrix as 9 floats, row-major: a method's own 9 floats as they are, an
    array (3, 3) flattened."""
    return matrix.ravel().tolist() if isinstance(matrix, np.ndarray) else matrix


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
        return self.rotation_of(self._checked(t, gyro, accel, yaw))

    @staticmethod
    def rotation_of(matrix) -> Rotation:
        """The ``Rotation`` that ``update`` returns for an estimate's matrix (3, 3) (or its 9
        floats, row-major)."""
        return rotation_from_quat_scalar(quat_xyzw_from_matrix_scalar(_flat9(matrix)))

    @staticmethod
    def quat_of(matrix) -> tuple[float, float, float, float]:
        """The quaternion (x, y, z, w) that ``rotation_of(matrix)`` holds, bit for bit,
        without building the ``Rotation`` (normalised once more, as it normalises)."""
        return normalize_quat_scalar(quat_xyzw_from_matrix_scalar(_flat9(matrix)))

    def advance(self, t: float, gyro, accel, yaw: float | None = None) -> np.ndarray:
        """``update`` without building a ``Rotation`` (a caller feeding several samples per
        control tick wants only the last): returns the estimate's matrix (3, 3), body ->
        base, which ``rotation_of`` turns into what ``update`` returns."""
        return np.array(self._checked(t, gyro, accel, yaw), dtype=float).reshape(3, 3)

    def feed(self, t: float, gyro, accel, yaw: float | None = None):
        """``advance`` without the array: the estimate's matrix as the filter holds it (9
        floats, row-major, or an array (3, 3); not to be changed by the caller), which
        ``rotation_of`` turns into what ``update`` returns."""
        return self._checked(t, gyro, accel, yaw)

    def _checked(self, t, gyro, accel, yaw):
        """Check one sample's inputs and process it: the estimate's matrix as ``_step`` gives
        it (an array (3, 3) or 9 floats, row-major; not to be changed by the caller)."""
        t = check_time(t)
        gyro = _vec3(gyro, "gyro")
        accel = _vec3(accel, "accel")
        return self._update_checked(t, gyro, accel, check_yaw(yaw))

    def run(self, t, gyro, accel, yaw=None, initial: Rotation | None = None) -> Rotation:
        """Reset (to ``initial`` if given), then update with every sample of a recording.

        Shapes: t (N,), gyro (N, 3), accel (N, 3), yaw (N,) or None. Returns N estimates.
        """
        t, gyro, accel, yaw = check_batch(t, gyro, accel, yaw)
        self.reset(initial)
        out = np.empty((t.size, 9))
        nan = math.nan
        for k in range(t.size):
            out[k] = _flat9(self._update_checked(float(t[k]), gyro[k], accel[k],
                                                 nan if yaw is None else float(yaw[k])))
        return Rotation.from_matrix(out.reshape(-1, 3, 3))

    @property
    def rotation(self) -> Rotation | None:
        """The latest estimate (body -> base), or None before the first sample."""
        return None if self._matrix is None else \
            Rotation.from_matrix(np.reshape(self._matrix, (3, 3)))

    # ----------------------------------------------------------------- internals
    def _update_checked(self, t: float, gyro: np.ndarray, accel: np.ndarray,
                        yaw: float) -> np.ndarray:
        if self._t_prev is None:
            m = self._first(t, gyro, accel, yaw)
        else:
            m = self._step(t, self._dt_after(t), gyro, accel, yaw)
        self._t_prev = t
        self._matrix = m
        return m

    def _dt_after(self, t: float) -> float:
        """The interval (s) from the previous sample to ``t``; ValueError unless positive."""
        dt = t - self._t_prev
        if not dt > 0.0:
            raise ValueError(f"timestamps must increase: t = {t!r} s after {self._t_prev!r} s")
        return dt

    @abstractmethod
    def _reset(self, rotation: Rotation | None) -> None: ...

    @abstractmethod
    def _first(self, t: float, gyro: np.ndarray, accel: np.ndarray, yaw: float) -> np.ndarray:
        """Initialise from the first sample; returns the rotation matrix (3, 3) (or its 9
        floats, row-major, which the estimator then leaves unchanged)."""

    @abstractmethod
    def _step(self, t: float, dt: float, gyro: np.ndarray, accel: np.ndarray,
              yaw: float) -> np.ndarray:
        """Process a sample dt (s) after the previous one; returns the rotation matrix (as
        ``_first``)."""
