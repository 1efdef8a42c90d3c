"""Baselines behind the estimator interface: x-io Fusion (``imufusion``) and ``vqf``.

Both packages belong to the ``baselines`` extra and are imported only when an estimator is
built; without them the error names the extra.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from spmctl.config import check_number
from spmctl.errors import BaselineMissingError, ConfigError
from spmctl.estimation.base import STANDARD_GRAVITY, Estimator
from spmctl.rotations import matrix_from_accel_yaw, matrix_from_quat_wxyz_scalar

__all__ = ["ImuFusionSettings", "ImuFusion", "VqfSettings", "Vqf", "BaselineMissingError"]


def _import(name: str):
    try:
        return __import__(name)
    except ImportError as exc:
        raise BaselineMissingError(
            f"the '{name}' estimator needs the package '{name}': install the baselines extra, "
            f"e.g. pip install 'spmctl[baselines]'") from exc


@dataclass(frozen=True)
class ImuFusionSettings:
    """Settings of x-io Fusion's AHRS (imufusion), its documented defaults where it has them.

    gain: complementary-filter gain (unitless). acceleration_rejection: threshold (deg) of the
    accelerometer's disagreement above which it is ignored; 0 = off. rejection_timeout: how long
    (s) the accelerometer may be ignored before the filter recovers. gyroscope_range: the
    gyro's full scale (deg/s), 0 = no overrange handling.
    """

    gain: float = 0.5
    acceleration_rejection: float = 10.0
    rejection_timeout: float = 5.0
    gyroscope_range: float = 0.0

    def __post_init__(self):
        for name in ("gain", "acceleration_rejection", "rejection_timeout", "gyroscope_range"):
            check_number("ImuFusionSettings", name, getattr(self, name), minval=0)


class ImuFusion(Estimator):
    """x-io Fusion AHRS in the ENU convention. With a yaw it uses Fusion's external-heading
    update (heading = yaw in Fusion's ENU sense), otherwise its 6-D update."""

    method = "imufusion"
    settings_type = ImuFusionSettings

    def _reset(self, rotation):
        imufusion = _import("imufusion")
        s = self.settings
        self._ahrs = imufusion.Ahrs()
        self._ahrs.set_settings(imufusion.AhrsSettings(
            convention=imufusion.CONVENTION_ENU, gain=s.gain,
            gyroscope_range=s.gyroscope_range,
            acceleration_rejection=s.acceleration_rejection, magnetic_rejection=0.0,
            rejection_timeout=s.rejection_timeout))
        self._init = rotation

    def _feed(self, dt, gyro, accel, yaw):
        self._ahrs.set_sample_period(dt)
        g = np.degrees(gyro)
        a = accel / STANDARD_GRAVITY
        if math.isnan(yaw):
            self._ahrs.update_no_magnetometer(g, a)
        else:
            self._ahrs.update_external_heading(g, a, math.degrees(yaw))
        return matrix_from_quat_wxyz_scalar(self._ahrs.get_quaternion())

    def _first(self, t, gyro, accel, yaw):
        if self._init is not None:
            xyzw = self._init.as_quat()
            self._ahrs.set_quaternion(np.array([xyzw[3], xyzw[0], xyzw[1], xyzw[2]]))
            self._ahrs.skip_startup()
            return self._init.as_matrix()
        # Fusion needs an interval; the first sample is integrated over a zero-rate step
        return self._feed(1e-3, np.zeros(3), accel, yaw)

    def _step(self, t, dt, gyro, accel, yaw):
        return self._feed(dt, gyro, accel, yaw)


@dataclass(frozen=True)
class VqfSettings:
    """Settings of VQF (6-D). tau_acc: accelerometer time constant (s); motion_bias and
    rest_bias: the two gyro-bias estimators on/off. The VQF defaults."""

    tau_acc: float = 3.0
    motion_bias: bool = True
    rest_bias: bool = True

    def __post_init__(self):
        check_number("VqfSettings", "tau_acc", self.tau_acc, unit="s", above=0)


class Vqf(Estimator):
    """VQF, 6-D (a given yaw is ignored: VQF has no external-heading input).

    VQF runs at a fixed sample time; it is set from the first interval, and each gyro sample
    is scaled by dt/Ts so that the integrated rotation follows the real timestamps.
    """

    method = "vqf"
    settings_type = VqfSettings

    def _reset(self, rotation):
        _import("vqf")
        if rotation is not None:
            raise ConfigError("the vqf estimator cannot start from a given rotation")
        self._vqf = None
        self._ts = None
        self._pending = None

    def _first(self, t, gyro, accel, yaw):
        # VQF's sample time comes from the first interval: hold the sample until then
        self._pending = (gyro, accel)
        r = np.eye(3)
        # tilt-only initial guess for the first sample
        return matrix_from_accel_yaw(accel) if np.linalg.norm(accel) > 0 else r

    def _step(self, t, dt, gyro, accel, yaw):
        if self._vqf is None:
            from vqf import VQF
            s = self.settings
            self._ts = dt
            self._vqf = VQF(dt, tauAcc=s.tau_acc, motionBiasEstEnabled=s.motion_bias,
                            restBiasEstEnabled=s.rest_bias)
            g0, a0 = self._pending
            self._vqf.update(np.ascontiguousarray(g0 * 0.0), np.ascontiguousarray(a0))
        scale = dt / self._ts
        self._vqf.update(np.ascontiguousarray(gyro * scale), np.ascontiguousarray(accel))
        return matrix_from_quat_wxyz_scalar(self._vqf.getQuat6D())
