"""An LSM6DSO-like IMU on the platform: what it measures and how it errs.

Each output sample ``k`` at true time ``t_k`` (the IMU's own ODR clock) reports the mean over
its sample interval ``[t_{k-1}, t_k]``, as the sensor's digital filter would:

* gyro (rad/s, sensor frame): the mean body rate ``log(R_{k-1}^T R_k) / dt``;
* accelerometer (m/s^2, sensor frame): the specific force at the sensor's position ``r``
  (platform frame, from the centre of rotation): ``R^T (0, 0, g) + alpha x r + w x (w x r)``,
  with ``w`` the mean body rate and ``alpha`` its change per sample interval.

Then, per sensor: ``y = Q( S M C^T x + b + b_rw(t) + n )`` with ``C`` the mounting rotation
(sensor -> platform), ``M`` a misalignment matrix (unit diagonal, small off-diagonal terms),
``S`` the scale factors, ``b`` a turn-on bias, ``b_rw`` a bias random walk, ``n`` white noise
of standard deviation ``density * sqrt(ODR / 2)`` (noise density is one-sided, bandwidth
ODR/2), and ``Q`` rounding to the LSB of a ``bits``-bit word over the full scale, with clipping.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.twin.settings import ImuSettings

__all__ = ["ImuModel", "ImuErrors"]


@dataclass(frozen=True)
class ImuErrors:
    """One drawn IMU (the errors of this particular part and its mounting).

    mount: rotation sensor frame -> platform frame; gyro_matrix, accel_matrix: S M (3, 3);
    gyro_bias (rad/s), accel_bias (m/s^2): turn-on biases (3,).
    """

    mount: Rotation
    gyro_matrix: np.ndarray
    accel_matrix: np.ndarray
    gyro_bias: np.ndarray
    accel_bias: np.ndarray


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (N, 3) with (N, 3) or (3,) (np.cross is slow on small arrays)."""
    b = np.broadcast_to(b, a.shape)
    out = np.empty(a.shape)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def _error_matrix(rng: np.random.Generator, scale_sigma: float, mis_sigma: float) -> np.ndarray:
    d = rng.standard_normal(9)
    m = np.eye(3) + mis_sigma * (d[:9].reshape(3, 3) * (1.0 - np.eye(3)))
    return np.diag(1.0 + scale_sigma * d[[0, 4, 8]]) @ m


class ImuModel:
    """Turns true platform motion into IMU samples; holds the bias walk state between chunks."""

    def __init__(self, settings: ImuSettings, gravity: float, rng: np.random.Generator):
        s = settings
        self.settings = s
        self.gravity = float(gravity)
        self._rng = rng
        c = rng.standard_normal(3) * s.mount_error_sigma
        self.errors = ImuErrors(
            mount=Rotation.from_rotvec(c),
            gyro_matrix=_error_matrix(rng, s.gyro_scale_sigma, s.gyro_misalignment_sigma),
            accel_matrix=_error_matrix(rng, s.accel_scale_sigma, s.accel_misalignment_sigma),
            gyro_bias=rng.standard_normal(3) * s.gyro_bias_sigma,
            accel_bias=rng.standard_normal(3) * s.accel_bias_sigma,
        )
        self.lever_arm = np.asarray(s.lever_arm_m, dtype=float)
        self._walk_g = np.zeros(3)
        self._walk_a = np.zeros(3)
        self._c_t = self.errors.mount.inv().as_matrix()  # platform -> sensor
        self._mg = self.errors.gyro_matrix @ self._c_t
        self._ma = self.errors.accel_matrix @ self._c_t
        self.period_s = 1.0 / (s.odr_hz * (1.0 + s.odr_error))
        """True seconds between samples."""

    @staticmethod
    def _quantise(x: np.ndarray, full_scale: float, bits: int) -> np.ndarray:
        if bits == 0:
            return x
        lsb = full_scale / 2 ** (bits - 1)
        q = np.clip(np.round(x / lsb), -(2 ** (bits - 1)), 2 ** (bits - 1) - 1)
        return q * lsb

    def true_signals(self, m_prev: np.ndarray, m: np.ndarray, omega_prev: np.ndarray,
                     dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Error-free gyro and accelerometer signals (platform frame) for N samples.

        m_prev, m: rotation matrices (N, 3, 3) (platform -> base) at the start and end of each
        sample interval; omega_prev: mean body rate (rad/s) of the interval before the first
        (3,); dt: interval (s). Returns (omega_body (N, 3) rad/s, specific force (N, 3) m/s^2).
        """
        rel = np.swapaxes(m_prev, 1, 2) @ m  # body-frame increment R_prev^T R
        vee = 0.5 * np.stack([rel[:, 2, 1] - rel[:, 1, 2], rel[:, 0, 2] - rel[:, 2, 0],
                              rel[:, 1, 0] - rel[:, 0, 1]], axis=-1)
        cos = np.clip(0.5 * (rel[:, 0, 0] + rel[:, 1, 1] + rel[:, 2, 2] - 1.0), -1.0, 1.0)
        sin = np.linalg.norm(vee, axis=1)
        ang = np.arctan2(sin, cos)
        factor = np.where(sin > 1e-12, ang / np.maximum(sin, 1e-300), 1.0)
        omega = vee * factor[:, None] / dt
        alpha = np.diff(np.vstack([omega_prev[None], omega]), axis=0) / dt
        r = self.lever_arm
        # R^T (0, 0, g) is g times the third row of R; the interval's mean is taken
        g_body = 0.5 * self.gravity * (m[:, 2, :] + m_prev[:, 2, :])
        f = g_body + _cross(alpha, r) + _cross(omega, _cross(omega, r))
        return omega, f

    def measure(self, omega_body: np.ndarray, force_body: np.ndarray) -> tuple[np.ndarray,
                                                                                np.ndarray]:
        """Sensor outputs (gyro rad/s, accel m/s^2, sensor frame) for true signals (N, 3)."""
        s = self.settings
        n = len(omega_body)
        fs = s.odr_hz * (1.0 + s.odr_error)
        noise = self._rng.standard_normal((n, 12))
        sq = np.sqrt(fs / 2.0)
        walk_g = self._walk_g + np.cumsum(noise[:, 6:9], axis=0) * s.gyro_bias_walk * np.sqrt(
            1.0 / fs)
        walk_a = self._walk_a + np.cumsum(noise[:, 9:12], axis=0) * s.accel_bias_walk * np.sqrt(
            1.0 / fs)
        if n:
            self._walk_g, self._walk_a = walk_g[-1].copy(), walk_a[-1].copy()
        gyro = (omega_body @ self._mg.T + self.errors.gyro_bias + walk_g
                + noise[:, 0:3] * s.gyro_noise_density * sq)
        accel = (force_body @ self._ma.T + self.errors.accel_bias + walk_a
                 + noise[:, 3:6] * s.accel_noise_density * sq)
        return (self._quantise(gyro, s.gyro_full_scale, s.bits),
                self._quantise(accel, s.accel_full_scale, s.bits))
