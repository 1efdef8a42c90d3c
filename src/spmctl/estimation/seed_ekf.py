"""The seed's EKF, kept faithfully so that its failure can be reproduced and explained.

What the seed's firmware did (FACTS.md, seed appendix 6.5), sample by sample:

* state x = quaternion (w, x, y, z) as a plain 4-vector, covariance P (4, 4);
* predict with the bias-corrected gyro through the quaternion state-transition model
  x <- (I + dt/2 Omega(omega)) x, P <- F P F^T + Q, with dt the *nominal* loop interval;
* measurement: yaw-pitch-roll (yaw from forward kinematics or 0, pitch and roll from the
  accelerometer by the seed's formulas, after its centripetal "correction") turned into a
  quaternion by half-angle products and used with H = I: x <- x + K (z - x);
* Q = 1e-4 I, R = I, P0 = I; x is renormalised after each correction (P is not).

Nothing here is sign-safe: z and x are compared as 4-vectors, so z = -x (the same attitude)
reads as the largest possible error. docs/estimation.md explains what that does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.errors import ConfigError, EstimatorDivergedError
from spmctl.estimation.base import STANDARD_GRAVITY, Estimator
from spmctl.rotations import matrix_from_quat_wxyz_scalar

__all__ = ["EstimatorDivergedError", "SeedEkfSettings", "SeedEkf", "seed_accel_pitch_roll", "seed_quat_wxyz_from_ypr"]


@dataclass(frozen=True)
class SeedEkfSettings:
    """Settings of the seed's EKF; the defaults are the seed's values.

    Attributes
    ----------
    dt_nominal: if set, the interval (s) used by every prediction instead of the timestamps
        (the seed used its nominal loop interval, 0.02 s); None = from timestamps.
    seed_centripetal: apply the seed's centripetal "correction" to the accelerometer's z axis:
        subtract |omega|^2 * lever * g_seed in units of g (it should divide by g).
    centripetal_lever_m: the seed's fixed lever arm (m) in that correction.
    seed_g: the constant (m/s^2) the seed multiplied by.
    process_noise: Q = process_noise * I (unitless, per prediction).
    measurement_noise: R = measurement_noise * I (unitless).
    initial_covariance: P0 = initial_covariance * I (unitless).
    gyro_bias: gyro bias (rad/s, body frame) subtracted from every gyro sample (the seed's
        homing measured it as the mean of 200 samples at rest).
    initial_quat_wxyz: the state the filter is reset to (w, x, y, z); the seed used (1, 0, 0, 0).
    """

    dt_nominal: float | None = None
    seed_centripetal: bool = True
    centripetal_lever_m: float = 0.016
    seed_g: float = 9.8067
    process_noise: float = 1e-4
    measurement_noise: float = 1.0
    initial_covariance: float = 1.0
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    initial_quat_wxyz: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

    def __post_init__(self):
        if self.dt_nominal is not None and not (self.dt_nominal > 0 and
                                                math.isfinite(self.dt_nominal)):
            raise ConfigError(f"dt_nominal must be a positive time (s) or None, got "
                              f"{self.dt_nominal!r}")
        for name in ("process_noise", "measurement_noise", "initial_covariance"):
            v = getattr(self, name)
            if not (v > 0 and math.isfinite(v)):
                raise ConfigError(f"{name} must be positive, got {v!r}")
        if not (self.centripetal_lever_m >= 0 and self.seed_g > 0):
            raise ConfigError("centripetal_lever_m must be >= 0 m and seed_g > 0 m/s^2")
        if np.shape(self.gyro_bias) != (3,) or not np.all(np.isfinite(self.gyro_bias)):
            raise ConfigError(f"gyro_bias must be 3 finite rates (rad/s), got {self.gyro_bias!r}")
        q = np.asarray(self.initial_quat_wxyz, dtype=float)
        if q.shape != (4,) or not np.isfinite(q).all() or np.linalg.norm(q) == 0:
            raise ConfigError(f"initial_quat_wxyz must be a non-zero 4-vector, got "
                              f"{self.initial_quat_wxyz!r}")


def seed_accel_pitch_roll(accel, gyro, settings: SeedEkfSettings = SeedEkfSettings()):
    """Pitch and roll (rad) from one accelerometer sample as the seed computed them.

    accel: body-frame specific force (m/s^2), gyro: bias-corrected body rate (rad/s). The
    seed worked in units of g and, when ``seed_centripetal``, subtracted
    |omega|^2 * lever * g_seed from the z axis. Then pitch = -atan2(a_x, a_z) and
    roll = atan2(a_y, sqrt(a_x^2 + a_z^2)); these invert f = R^T e_z exactly for
    R = Ry(pitch) Rx(roll), not for the ZYX order that the quaternion is built with.
    """
    a = np.asarray(accel, dtype=float) / STANDARD_GRAVITY
    ax, ay, az = float(a[0]), float(a[1]), float(a[2])
    if settings.seed_centripetal:
        w2 = float(np.dot(gyro, gyro))
        az -= w2 * settings.centripetal_lever_m * settings.seed_g
    pitch = -math.atan2(ax, az)
    roll = math.atan2(ay, math.sqrt(ax * ax + az * az))
    return pitch, roll


def seed_quat_wxyz_from_ypr(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of Rz(yaw) Ry(pitch) Rx(roll) by half-angle products.

    Continuous in each angle, so it changes sign (q -> -q) when yaw wraps at ±pi.
    """
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    return np.array([
        cy * cp * cr + sy * sp * sr,
        cy * cp * sr - sy * sp * cr,
        cy * sp * cr + sy * cp * sr,
        sy * cp * cr - cy * sp * sr,
    ])


class SeedEkf(Estimator):
    """The seed's EKF (see the module docstring). ``yaw`` None/NaN means the seed's
    ``include_yaw_fpk = false``: the yaw entry of the measurement is 0.

    Attributes after each update: ``state_wxyz`` (4,), ``covariance`` (4, 4),
    ``innovation`` (4,) = z - x before the correction, ``measurement_wxyz`` (4,).
    """

    method = "seed-ekf"
    settings_type = SeedEkfSettings

    def _reset(self, rotation: Rotation | None) -> None:
        s = self.settings
        if rotation is not None:
            if not isinstance(rotation, Rotation) or not rotation.single:
                raise ValueError("reset(rotation) needs a single Rotation")
            xyzw = rotation.as_quat()
            self.state_wxyz = np.array([xyzw[3], xyzw[0], xyzw[1], xyzw[2]])
        else:
            q = np.asarray(s.initial_quat_wxyz, dtype=float)
            self.state_wxyz = q / np.linalg.norm(q)
        self.covariance = s.initial_covariance * np.eye(4)
        self.innovation = np.zeros(4)
        self.measurement_wxyz = self.state_wxyz.copy()
        self._q = s.process_noise * np.eye(4)
        self._r = s.measurement_noise * np.eye(4)
        self._bias = np.asarray(s.gyro_bias, dtype=float)

    def _correct(self, gyro_c: np.ndarray, accel: np.ndarray, yaw: float) -> np.ndarray:
        pitch, roll = seed_accel_pitch_roll(accel, gyro_c, self.settings)
        z = seed_quat_wxyz_from_ypr(0.0 if math.isnan(yaw) else yaw, pitch, roll)
        p = self.covariance
        k = p @ np.linalg.inv(p + self._r)
        self.innovation = z - self.state_wxyz
        self.measurement_wxyz = z
        x = self.state_wxyz + k @ self.innovation
        self.covariance = (np.eye(4) - k) @ p
        n = float(np.linalg.norm(x))
        if not n > 1e-12:
            # the MCU divided by the norm unconditionally and went on with NaN
            raise EstimatorDivergedError(
                f"seed-ekf: the state quaternion has zero norm ({n:.3g}) after the correction: "
                f"the measurement {np.round(z, 6).tolist()} is the opposite sign of the state")
        self.state_wxyz = x / n
        return matrix_from_quat_wxyz_scalar(self.state_wxyz)

    def _first(self, t, gyro, accel, yaw):
        return self._correct(gyro - self._bias, accel, yaw)

    def _step(self, t, dt, gyro, accel, yaw):
        s = self.settings
        if s.dt_nominal is not None:
            dt = s.dt_nominal
        wx, wy, wz = gyro - self._bias
        omega = np.array([
            [0.0, -wx, -wy, -wz],
            [wx, 0.0, wz, -wy],
            [wy, -wz, 0.0, wx],
            [wz, wy, -wx, 0.0],
        ])
        f = np.eye(4) + 0.5 * dt * omega
        self.state_wxyz = f @ self.state_wxyz
        self.covariance = f @ self.covariance @ f.T + self._q
        return self._correct(gyro - self._bias, accel, yaw)
