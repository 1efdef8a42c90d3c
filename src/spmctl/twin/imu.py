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

import math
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


_VEE_P = np.array([7, 2, 3])  # rel[2, 1], rel[0, 2], rel[1, 0] of a flattened 3x3
_VEE_M = np.array([5, 6, 1])  # rel[1, 2], rel[2, 0], rel[0, 1]


def _error_matrix(rng: np.random.Generator, scale_sigma: float, mis_sigma: float) -> np.ndarray:
    d = rng.standard_normal(9)
    m = np.eye(3) + mis_sigma * (d[:9].reshape(3, 3) * (1.0 - np.eye(3)))
    return np.diag(1.0 + scale_sigma * d[[0, 4, 8]]) @ m


class NormalDraws:
    """The standard normals of ``rng`` in the order it draws them, drawn ``block`` at a time: a
    control tick takes a dozen or two, and one generator call costs more than the draws.
    ``floats(n)`` gives the next ``n``: the same values as ``rng.standard_normal(n)`` would
    give there (the generator fills an array element by element, so the grouping of the calls
    does not change the values). Whoever draws from ``rng`` must draw through here."""

    def __init__(self, rng: np.random.Generator, block: int = 1536):
        self.rng = rng
        self.block = block
        self._buf: list[float] = []
        self._pos = 0

    def floats(self, n: int) -> list[float]:
        pos, end = self._pos, self._pos + n
        if end > len(self._buf):
            self._buf = self._buf[pos:] + self.rng.standard_normal(max(self.block, n)).tolist()
            pos, end = 0, n
        self._pos = end
        return self._buf[pos:end]

    def array(self, n: int) -> np.ndarray:
        """``floats(n)`` as an array (n,); many at once are drawn as an array, not as floats."""
        if n <= self.block:
            return np.array(self.floats(n), dtype=float)
        head, self._buf, self._pos = self._buf[self._pos:], [], 0
        return np.concatenate((head, self.rng.standard_normal(n - len(head))))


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
        rx, ry, rz = self.lever_arm
        self._skew_r = np.array([[0.0, -rz, ry], [rz, 0.0, -rx], [-ry, rx, 0.0]])
        self._walk = [0.0] * 6  # bias random walks, gyro then accelerometer (6 floats)
        self._normals = NormalDraws(rng)  # the noise, after the part's errors above
        self._c_t = self.errors.mount.inv().as_matrix()  # platform -> sensor
        # per-part constants of ``measure`` on (N, 6) rows (gyro | accel)
        self._m6 = np.zeros((6, 6))
        self._m6[:3, :3] = (self.errors.gyro_matrix @ self._c_t).T
        self._m6[3:, 3:] = (self.errors.accel_matrix @ self._c_t).T
        self._bias6 = np.concatenate((self.errors.gyro_bias, self.errors.accel_bias))
        fs = s.odr_hz * (1.0 + s.odr_error)
        self._walk_step = np.repeat([s.gyro_bias_walk, s.accel_bias_walk], 3) * np.sqrt(1.0 / fs)
        self._noise6 = np.repeat([s.gyro_noise_density, s.accel_noise_density], 3) * np.sqrt(
            fs / 2.0)
        self._lsb6 = np.repeat([s.gyro_full_scale, s.accel_full_scale], 3) / 2.0 ** (s.bits - 1)
        self.period_s = 1.0 / fs
        """True seconds between samples."""
        # the same constants as floats, for the few samples of a control tick
        self._r3 = self.lever_arm.tolist()
        self._m6_cols = tuple(x for j in range(3) for x in self._m6[:3, j].tolist()) + tuple(
            x for j in range(3, 6) for x in self._m6[3:, j].tolist())  # 18 floats, column by column
        self._bias6_f = self._bias6.tolist()
        self._walk_step_f = self._walk_step.tolist()
        self._noise6_f = self._noise6.tolist()
        self._lsb6_f = self._lsb6.tolist()

    def sample_floats(self, m_prev: list[float], m: list[list[float]], omega_prev: list[float],
                      dt: float) -> tuple[list[list[float]], np.ndarray, np.ndarray]:
        """``true_signals`` then ``measure`` for a few samples on plain floats (a control
        tick's): m_prev the matrix (9 floats, row-major) before the first sample, m one per
        sample, omega_prev (3 floats). Returns (omega_body: 3 floats a sample, gyro (N, 3),
        accel (N, 3)); the same formulas and random draws (products summed in order, as
        floats), the rounding as ``measure`` does it."""
        g, (rx, ry, rz) = self.gravity, self._r3
        hg = 0.5 * g
        n = len(m)
        noise = iter(self._normals.floats(12 * n))  # 12 a sample
        # the constants and each sample's draws as locals (no subscripts in the loop)
        c00, c01, c02, c10, c11, c12, c20, c21, c22, c30, c31, c32, c40, c41, c42, c50, c51, \
            c52 = self._m6_cols
        e0, e1, e2, e3, e4, e5 = self._bias6_f
        s0, s1, s2, s3, s4, s5 = self._walk_step_f
        d0, d1, d2, d3, d4, d5 = self._noise6_f
        v0, v1, v2, v3, v4, v5 = self._walk
        u0 = u1 = u2 = u3 = u4 = u5 = 0.0  # the walks' cumulative sums
        omegas, ys = [], []
        # quantisation: the divisors (1: none) and the bound under which no word clips
        bits = self.settings.bits
        top = 2.0 ** (bits - 1)
        l0, l1, l2, l3, l4, l5 = self._lsb6_f if bits else (1.0,) * 6
        hi, clip = top - 2.0 if bits else math.inf, False
        wx0, wy0, wz0 = omega_prev
        p = m_prev
        for b, (n0, n1, n2, n3, n4, n5, n6, n7, n8, n9, n10, n11) in zip(m, zip(*[noise] * 12)):
            # true signals, then the sensor, sample by sample
            a0, a1, a2, a3, a4, a5, a6, a7, a8 = p
            b0, b1, b2, b3, b4, b5, b6, b7, b8 = b
            # rel = a^T b
            r00 = a0 * b0 + a3 * b3 + a6 * b6
            r11 = a1 * b1 + a4 * b4 + a7 * b7
            r22 = a2 * b2 + a5 * b5 + a8 * b8
            r01 = a0 * b1 + a3 * b4 + a6 * b7
            r02 = a0 * b2 + a3 * b5 + a6 * b8
            r10 = a1 * b0 + a4 * b3 + a7 * b6
            r12 = a1 * b2 + a4 * b5 + a7 * b8
            r20 = a2 * b0 + a5 * b3 + a8 * b6
            r21 = a2 * b1 + a5 * b4 + a8 * b7
            vx, vy, vz = 0.5 * (r21 - r12), 0.5 * (r02 - r20), 0.5 * (r10 - r01)
            cos = 0.5 * (r00 + r11 + r22 - 1.0)
            sin = math.sqrt(vx * vx + vy * vy + vz * vz)
            # the clip and the floor of ``true_signals`` as comparisons (no builtin calls): the
            # same values, NaN included; ``max(sin, 1e-300)`` is ``sin`` where it is used
            if cos > 1.0:
                cos = 1.0
            elif cos < -1.0:
                cos = -1.0
            ang = math.atan2(sin, cos)
            factor = ang / sin if sin > 1e-12 else 1.0
            fd = factor / dt
            wx, wy, wz = vx * fd, vy * fd, vz * fd
            ax, ay, az = (wx - wx0) / dt, (wy - wy0) / dt, (wz - wz0) / dt
            # g_body + alpha x r + w (w . r) - r |w|^2
            wr = wx * rx + wy * ry + wz * rz
            w2 = wx * wx + wy * wy + wz * wz
            fx = hg * (b6 + a6) + (ay * rz - az * ry) + wx * wr - w2 * rx
            fy = hg * (b7 + a7) + (az * rx - ax * rz) + wy * wr - w2 * ry
            fz = hg * (b8 + a8) + (ax * ry - ay * rx) + wz * wr - w2 * rz
            omegas.append([wx, wy, wz])
            wx0, wy0, wz0 = wx, wy, wz
            p = b
            u0, u1, u2 = u0 + n6, u1 + n7, u2 + n8
            u3, u4, u5 = u3 + n9, u4 + n10, u5 + n11
            # the outputs in LSB (y / lsb, as ``measure`` divides), and whether any may clip
            y0 = (wx * c00 + wy * c01 + wz * c02 + e0 + (v0 + u0 * s0) + n0 * d0) / l0
            y1 = (wx * c10 + wy * c11 + wz * c12 + e1 + (v1 + u1 * s1) + n1 * d1) / l1
            y2 = (wx * c20 + wy * c21 + wz * c22 + e2 + (v2 + u2 * s2) + n2 * d2) / l2
            y3 = (fx * c30 + fy * c31 + fz * c32 + e3 + (v3 + u3 * s3) + n3 * d3) / l3
            y4 = (fx * c40 + fy * c41 + fz * c42 + e4 + (v4 + u4 * s4) + n4 * d4) / l4
            y5 = (fx * c50 + fy * c51 + fz * c52 + e5 + (v5 + u5 * s5) + n5 * d5) / l5
            if not (-hi < y0 < hi and -hi < y1 < hi and -hi < y2 < hi and -hi < y3 < hi
                    and -hi < y4 < hi and -hi < y5 < hi):
                clip = True
            ys.append((y0, y1, y2, y3, y4, y5))
        if n:
            self._walk = [v0 + u0 * s0, v1 + u1 * s1, v2 + u2 * s2, v3 + u3 * s3,
                          v4 + u4 * s4, v5 + u5 * s5]
        y = np.array(ys, dtype=float).reshape(-1, 6)  # a dtype given: no type discovery
        if bits:  # as ``measure`` (rint: what ``np.round`` calls for 0 decimals, without its wrapper)
            np.rint(y, out=y)
            if clip:  # words within top - 2 of zero are left as they are by the clip
                np.minimum(np.maximum(y, -top, out=y), top - 1.0, out=y)
            y *= self._lsb6
        return omegas, y[:, 0:3], y[:, 3:6]

    def true_signals(self, m_prev: np.ndarray, m: np.ndarray, omega_prev: np.ndarray,
                     dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Error-free gyro and accelerometer signals (platform frame) for N samples.

        m_prev, m: rotation matrices (N, 3, 3) (platform -> base) at the start and end of each
        sample interval; omega_prev: mean body rate (rad/s) of the interval before the first
        (3,); dt: interval (s). Returns (omega_body (N, 3) rad/s, specific force (N, 3) m/s^2).
        """
        rel = (np.swapaxes(m_prev, 1, 2) @ m).reshape(-1, 9)  # body increment R_prev^T R
        vee = 0.5 * (rel[:, _VEE_P] - rel[:, _VEE_M])
        cos = 0.5 * (rel[:, 0] + rel[:, 4] + rel[:, 8] - 1.0)
        sin = np.sqrt((vee * vee).sum(axis=1))
        ang = np.arctan2(sin, np.minimum(np.maximum(cos, -1.0), 1.0))
        factor = np.where(sin > 1e-12, ang / np.maximum(sin, 1e-300), 1.0)
        omega = vee * (factor / dt)[:, None]
        alpha = np.diff(np.concatenate((omega_prev[None], omega)), axis=0) / dt
        r = self.lever_arm
        # R^T (0, 0, g) is g times the third row of R; the interval's mean is taken;
        # alpha x r = alpha [r]x, w x (w x r) = w (w . r) - r |w|^2
        g_body = (0.5 * self.gravity) * (m[:, 2, :] + m_prev[:, 2, :])
        f = (g_body + alpha @ self._skew_r + omega * (omega @ r)[:, None]
             - (omega * omega).sum(axis=1)[:, None] * r)
        return omega, f

    def measure(self, omega_body: np.ndarray, force_body: np.ndarray) -> tuple[np.ndarray,
                                                                                np.ndarray]:
        """Sensor outputs (gyro rad/s, accel m/s^2, sensor frame) for true signals (N, 3)."""
        # gyro and accelerometer side by side, (N, 6): one product, one walk, one rounding
        noise = self._normals.array(12 * len(omega_body)).reshape(-1, 12)
        walk = np.array(self._walk) + np.cumsum(noise[:, 6:12], axis=0) * self._walk_step
        if len(walk):
            self._walk = walk[-1].tolist()
        y = (np.concatenate((omega_body, force_body), axis=1) @ self._m6 + self._bias6 + walk
             + noise[:, 0:6] * self._noise6)
        bits = self.settings.bits
        if bits:
            top = 2.0 ** (bits - 1)
            y = np.minimum(np.maximum(np.round(y / self._lsb6), -top), top - 1.0) * self._lsb6
        return y[:, 0:3], y[:, 3:6]
