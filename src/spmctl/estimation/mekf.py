"""Our estimator: a multiplicative (error-state) EKF with gyro-bias states.

Nominal state: the rotation matrix R (body -> base) and the gyro bias b (rad/s, body frame).
Error state (6,): delta_theta, a body-frame rotation vector with R_true = R exp([delta_theta]x),
and delta_b = b_true - b. Working on the matrix and a 3-D attitude error keeps the filter
free of any quaternion sign (and of the unit-norm constraint that a 4-D state carries).

Per sample, dt (s) from the timestamps:

1. predict: omega = gyro - b, the mean rate over the interval that ends at the sample (the
   default ``imu_samples="interval"``; ``"instant"``: (gyro_prev + gyro)/2 - b);
   R <- R exp(omega dt);
   F = [[exp(-omega dt), -dt I], [0, I]], Q = diag(gyro_noise^2 dt I, gyro_bias_walk^2 dt I);
2. accelerometer as gravity: f_c = f - omega x (omega x r) - alpha x r with the lever arm r
   (body frame, m) from the centre of rotation to the IMU and alpha the finite difference of
   omega; f_c is compared with g R^T e_z (innovation in m/s^2, H = [g [R^T e_z]x, 0]). The
   measurement is linear in f_c, not normalised: dynamic acceleration then averages out
   instead of biasing the tilt (normalising a specific force that swings through zero does
   not). Adaptive noise: the variance grows with the recent innovation power; the sample is
   rejected when | |f_c| - g | > accel_norm_gate, or when its normalised innovation squared
   exceeds accel_chi2_gate (the chi-square gate is bypassed after gate_recovery_s without an
   accepted sample, so a filter that is off cannot lock itself out);
3. yaw (optional, rad): innovation wrap(yaw_meas - yaw(R)) in [-pi, pi), with the analytic
   Jacobian of atan2(R10, R00); skipped near pitch = ±90° where yaw is undefined.

Each update leaves an ``MekfStep`` record (innovations, NIS, accept/reject reasons, covariance).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.config import check_choice, check_number
from spmctl.errors import ConfigError
from spmctl.estimation.base import STANDARD_GRAVITY, Estimator
from spmctl.rotations import (
    hat,
    matrix_from_accel_yaw,
    matrix_from_rotvec_scalar,
    quat_xyzw_from_matrix_scalar,
    rotvec_from_matrix_scalar,
    wrap_angle_scalar,
)

__all__ = ["MekfSettings", "MekfStep", "Mekf"]

_EX = np.array([1.0, 0.0, 0.0])
_EZ = np.array([0.0, 0.0, 1.0])
_SKEW_EX = hat(_EX)


@dataclass(frozen=True)
class MekfSettings:
    """Settings of the MEKF, with units. Defaults suit a MEMS IMU (BROAD, the LSM6DSO).

    Attributes
    ----------
    gyro_noise: gyro white noise density (rad/s/sqrt(Hz) = rad/sqrt(s)); it also covers
        unmodelled gyro errors (scale factor, misalignment).
    gyro_rate_noise: extra attitude noise density per unit rate (sqrt(s)): the attitude
        process noise is (gyro_noise^2 + (gyro_rate_noise |omega|)^2) dt, for gyro errors that
        grow with the rate (scale factor, misalignment, timing).
    gyro_rate_tau_s: time constant (s) of a low-pass of the rate vector omega that then drives
        that term: a scale-factor error accumulates with the net rotation, which an oscillating
        rate (hand-held shaking) lacks and a steady spin has; 0 = the instantaneous |omega|.
    gyro_bias_walk: bias random walk density (rad/s/sqrt(s)).
    accel_noise: accelerometer noise (m/s^2 per axis) without dynamic acceleration; it also
        covers calibration errors.
    accel_adaptive: weight (unitless) of the dynamic-acceleration power in the measurement
        variance: var = accel_noise^2 + accel_adaptive * D, with D the innovation power
        |f_c - g R^T e_z|^2 / 3 (m^2/s^4) low-passed over accel_adaptive_tau_s; 0 = fixed noise.
    accel_adaptive_tau_s: time constant (s) of that low-pass (and of the next one).
    accel_norm_weight: weight (unitless) of the raw specific force's magnitude error in the
        variance: var += accel_norm_weight * M, M = (|f_c| - g)^2 (m^2/s^4) low-passed over
        accel_adaptive_tau_s, taken *before* the pre-filter: linear acceleration shows in it
        even where the pre-filtered innovation is small; 0 = off.
    accel_norm_arm_m: radius (m) of the rotation that the magnitude error M discounts:
        M = max(0, | |f_c| - g | - accel_norm_arm_m |omega|^2)^2, so the centripetal
        acceleration of a hand-held rotation (|omega|^2 r) is not read as linear acceleration;
        0 = no discount.
    accel_prefilter_hz: cut-off (Hz) of a second-order Butterworth low-pass applied to the
        specific force in a gyro-integrated (strapdown) frame before the update; gravity is
        constant in that frame, dynamic acceleration is attenuated at 40 dB per decade (the
        idea of VQF's inclination correction). 0 = off.
    accel_prefilter_rate_hz: growth of that cut-off with the rotation rate (Hz per rad/s):
        the cut-off is accel_prefilter_hz + accel_prefilter_rate_hz |omega_lp| with omega_lp
        the rate vector low-passed over accel_adaptive_tau_s (vibration averages out), so that fast rotations (where the gyro's scale and
        misalignment errors grow) are corrected sooner; 0 = a fixed cut-off.
    accel_prefilter_rate_min: rate (rad/s) below which the cut-off does not grow: it grows
        with max(0, |omega| - accel_prefilter_rate_min).
    accel_leak_weight: weight (unitless) of the dynamic acceleration that leaks through the
        pre-filter, counted as correlated: var += w n_c L, with L the power of | |f_lp| - g_0 |
        (pre-filtered magnitude error: leak, not tilt; g_0 the magnitude read at rest) over n_c
        = 1/(2 B dt) samples, the samples per independent one (B = 1.11 cut-off, the filter's
        noise bandwidth); a correlated error entered as white samples needs n_c times the
        variance. 0 = off.
    accel_norm_gate: reject the accelerometer when | |f_c| - g | exceeds this (m/s^2);
        math.inf = off.
    accel_chi2_gate: reject when the innovation's NIS (3 dof) exceeds this; math.inf = off.
    gate_recovery_s: after this long (s) without an accepted accelerometer sample the
        chi-square gate is bypassed for the next sample that passes the norm gate.
    yaw_noise: yaw measurement noise (rad).
    yaw_chi2_gate: reject a yaw sample whose NIS (1 dof) exceeds this; math.inf = off.
    pose_noise: noise (rad per axis) of a full kinematic orientation (``fuse_pose``).
    pose_chi2_gate: reject a pose whose NIS (3 dof) exceeds this (math.inf = off); bypassed
        after gate_recovery_s without an accepted pose, as for the accelerometer.
    lever_arm_m: position (m) of the IMU relative to the centre of rotation, body frame;
        (0, 0, 0) turns the centripetal/tangential compensation off.
    gravity: magnitude of gravity (m/s^2).
    initial_attitude_std: standard deviation (rad) of the initial attitude error, per axis.
    initial_bias_std: standard deviation (rad/s) of the initial bias error, per axis.
    initial_bias: initial gyro bias (rad/s, body frame).
    rest_gyro_threshold, rest_accel_threshold, rest_min_s: rest detection: when for at least
        rest_min_s (s) every sample had |gyro| below rest_gyro_threshold (rad/s) and
        | |f| - g | below rest_accel_threshold (m/s^2), the gyro sample is used as a direct
        measurement of the bias (zero-rate update, noise gyro_noise/sqrt(dt)); rest_min_s = inf
        turns it off.
    imu_samples: what a sample means in time. "interval": gyro and accelerometer samples are
        means over the interval that ends at their timestamp (what a sensor's digital
        low-pass/decimation filter gives, and what the twin's IMU reports): the attitude is
        propagated with the sample's own rate and the accelerometer is referred from the
        interval's middle to its end. "instant": instantaneous samples: the rate between two
        samples is their mean (trapezoid) and the accelerometer belongs to the timestamp.
    """

    gyro_noise: float = 2e-3
    gyro_rate_noise: float = 1e-3
    gyro_rate_tau_s: float = 0.0
    gyro_bias_walk: float = 5e-5
    accel_noise: float = 0.3
    accel_adaptive: float = 1.0
    accel_adaptive_tau_s: float = 0.5
    accel_norm_weight: float = 0.0
    accel_norm_arm_m: float = 0.0
    accel_prefilter_hz: float = 0.1
    accel_prefilter_rate_hz: float = 0.0
    accel_prefilter_rate_min: float = 0.0
    accel_leak_weight: float = 0.0
    accel_norm_gate: float = math.inf
    accel_chi2_gate: float = math.inf
    gate_recovery_s: float = 2.0
    yaw_noise: float = 0.01
    yaw_chi2_gate: float = math.inf
    pose_noise: float = 0.005
    pose_chi2_gate: float = math.inf
    lever_arm_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gravity: float = STANDARD_GRAVITY
    initial_attitude_std: float = 0.1
    initial_bias_std: float = 0.02
    initial_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rest_gyro_threshold: float = 0.05
    rest_accel_threshold: float = 0.5
    rest_min_s: float = 1.0
    imu_samples: str = "interval"

    def __post_init__(self):
        check_choice("MekfSettings", "imu_samples", self.imu_samples, ("interval", "instant"))
        positive = ("gyro_noise", "accel_noise", "accel_adaptive_tau_s", "yaw_noise", "gravity", "initial_attitude_std",
                    "initial_bias_std", "accel_norm_gate", "accel_chi2_gate", "yaw_chi2_gate",
                    "pose_noise", "pose_chi2_gate")
        for name in positive:
            check_number("MekfSettings", name, getattr(self, name), above=0, finite=False)
        for name in ("rest_gyro_threshold", "rest_accel_threshold", "rest_min_s"):
            check_number("MekfSettings", name, getattr(self, name), minval=0, finite=False)
        for name in ("accel_prefilter_hz", "gyro_rate_noise", "gyro_rate_tau_s", "gyro_bias_walk", "accel_adaptive",
                     "gate_recovery_s", "accel_norm_weight", "accel_norm_arm_m",
                     "accel_prefilter_rate_hz", "accel_prefilter_rate_min", "accel_leak_weight"):
            check_number("MekfSettings", name, getattr(self, name), minval=0)
        for name, unit in (("lever_arm_m", "m"), ("initial_bias", "rad/s")):
            vec = getattr(self, name)
            if isinstance(vec, (str, bytes)) or not hasattr(vec, "__len__") or len(vec) != 3:
                raise ConfigError(f"MekfSettings.{name} must hold 3 numbers ({unit}), "
                                  f"got {vec!r}")
            for i, x in enumerate(vec):
                check_number("MekfSettings", f"{name}[{i}]", float(x) if isinstance(
                    x, np.floating) else x, unit=unit)


@dataclass(frozen=True)
class MekfStep:
    """What one MEKF update did.

    t: sample time (s); dt: interval used (s, 0 for the first sample).
    accel_innovation: f_c - g R^T e_z (3,), m/s^2; accel_nis: its normalised innovation
    squared; accel_sigma: noise used (m/s^2 per axis); accel_status: "accepted",
    "norm-gate", "chi2-gate" or "initial".
    yaw_innovation: wrapped innovation (rad, NaN without a measurement); yaw_nis;
    yaw_status: "accepted", "absent", "chi2-gate", "singular" or "initial".
    at_rest: whether the rest detector fired (and a zero-rate update was made).
    pose_innovation: log(R^T R_pose) (3,) rad, body frame, of a ``fuse_pose`` at this sample
        (NaN without); pose_nis; pose_status: "accepted", "chi2-gate" or "absent".
    covariance: error-state covariance after the update (6, 6): rad^2 and (rad/s)^2 blocks.
    bias: gyro-bias estimate after the update (rad/s, body frame).
    """

    t: float
    dt: float
    accel_innovation: np.ndarray
    accel_nis: float
    accel_sigma: float
    accel_status: str
    yaw_innovation: float
    yaw_nis: float
    yaw_status: str
    at_rest: bool
    covariance: np.ndarray = field(repr=False)
    bias: np.ndarray = field(repr=False)
    pose_innovation: np.ndarray = field(default_factory=lambda: np.full(3, math.nan))
    pose_nis: float = math.nan
    pose_status: str = "absent"

    @property
    def accel_rejected(self) -> bool:
        return self.accel_status in ("norm-gate", "chi2-gate")

    @property
    def yaw_rejected(self) -> bool:
        return self.yaw_status in ("chi2-gate", "singular")


class Mekf(Estimator):
    """Multiplicative EKF with gyro-bias states (see the module docstring).

    ``record=True`` keeps every ``MekfStep`` in ``history``; ``last`` is always the latest.
    Attributes: ``bias`` (3,) rad/s, ``covariance`` (6, 6), ``rejected_accel`` and
    ``rejected_yaw`` (counts since reset).
    """

    method = "mekf"
    settings_type = MekfSettings

    def __init__(self, settings=None, record: bool = False, **overrides):
        self.record = bool(record)
        super().__init__(settings, **overrides)
        s = self.settings
        self._interval = s.imu_samples == "interval"
        self._g = float(s.gravity)
        self._lever_f = tuple(float(x) for x in s.lever_arm_m)

    # --------------------------------------------------------------- state access
    @property
    def bias(self) -> np.ndarray:
        return self._b.copy()

    @property
    def covariance(self) -> np.ndarray:
        return self._p.copy()

    def history_arrays(self) -> dict[str, np.ndarray]:
        """The recorded history as arrays (needs ``record=True``)."""
        h = self.history
        if not h:
            return {}
        return {
            "t": np.array([s.t for s in h]),
            "accel_innovation": np.array([s.accel_innovation for s in h]),
            "accel_nis": np.array([s.accel_nis for s in h]),
            "accel_rejected": np.array([s.accel_rejected for s in h]),
            "yaw_innovation": np.array([s.yaw_innovation for s in h]),
            "yaw_rejected": np.array([s.yaw_rejected for s in h]),
            "at_rest": np.array([s.at_rest for s in h]),
            "pose_innovation": np.array([s.pose_innovation for s in h]),
            "pose_nis": np.array([s.pose_nis for s in h]),
            "pose_rejected": np.array([s.pose_status == "chi2-gate" for s in h]),
            "covariance": np.array([s.covariance for s in h]),
            "bias": np.array([s.bias for s in h]),
        }

    def fuse_pose(self, rotation: Rotation) -> Rotation:
        """Fuse a full orientation measurement (body -> base, e.g. the kinematic pose from the
        step counts) at the time of the latest sample; returns the new estimate.

        Innovation log(R^T R_pose) (body frame, rad), H = [I 0], noise ``pose_noise``; gated
        by ``pose_chi2_gate`` (with the recovery bypass). The outcome is added to ``last``
        (and to the latest ``history`` entry).
        """
        if self._r is None:
            raise ValueError("fuse_pose needs a sample first (call update)")
        if isinstance(rotation, Rotation) and not rotation.single and len(rotation) == 1:
            rotation = rotation[0]
        if not isinstance(rotation, Rotation) or not rotation.single:
            raise ValueError("fuse_pose needs a single Rotation")
        s = self.settings
        nu = rotvec_from_matrix_scalar(self._r.T @ rotation.as_matrix())
        p = self._p
        sm = p[:3, :3].copy()
        sm[np.diag_indices(3)] += s.pose_noise ** 2
        s_inv = np.linalg.inv(sm)
        nis = float(nu @ s_inv @ nu)
        t = self._t_prev
        if self._t_pose is None:
            self._t_pose = t
        if nis > s.pose_chi2_gate and t - self._t_pose <= s.gate_recovery_s:
            status = "chi2-gate"
        else:
            status = "accepted"
            k = p[:, :3] @ s_inv
            self._p = p - k @ p[:3, :]
            self._p = 0.5 * (self._p + self._p.T)
            self._inject(k @ nu)
            self._t_pose = t
            self._matrix = self._r
        if self.last is not None:
            step = replace(self.last, pose_innovation=nu, pose_nis=nis,
                                       pose_status=status, covariance=self._p.copy(),
                                       bias=self._b.copy())
            self.last = step
            if self.record and self.history:
                self.history[-1] = step
        return Rotation.from_quat(quat_xyzw_from_matrix_scalar(self._r.ravel().tolist()))

    # ------------------------------------------------------------------ internals
    def _reset(self, rotation: Rotation | None) -> None:
        s = self.settings
        if rotation is not None and (not isinstance(rotation, Rotation) or not rotation.single):
            raise ValueError("reset(rotation) needs a single Rotation")
        self._init_rotation = None if rotation is None else rotation.as_matrix()
        self._r = None
        self._b = np.asarray(s.initial_bias, dtype=float).copy()
        self._p = np.diag([s.initial_attitude_std ** 2] * 3 + [s.initial_bias_std ** 2] * 3)
        self._lever = np.asarray(s.lever_arm_m, dtype=float)
        self._use_lever = bool(np.any(self._lever != 0.0))
        self._gyro_prev = None
        self._omega_prev = None
        self._t_accepted = None
        self._t_still = None
        self._t_pose = None
        self._dyn = 0.0
        self._mag = 0.0
        self._leak, self._g0 = 0.0, float(s.gravity)  # leak power, magnitude at rest
        self._rs = np.eye(3)  # strapdown frame of the pre-filter
        self._z1 = None
        self._z2 = None
        self._biquad_dt = None
        self._biquad_hz = None
        self._rate = [0.0, 0.0, 0.0]  # low-passed omega (rad/s) of the adaptive cut-off
        self._wlp = [0.0, 0.0, 0.0]  # low-passed omega (rad/s) of the rate noise
        self._steps = 0
        self._f = np.eye(6)  # state transition, blocks rewritten each step
        self.rejected_accel = 0
        self.rejected_yaw = 0
        self.history: list[MekfStep] = []
        self.last: MekfStep | None = None

    def _first(self, t, gyro, accel, yaw):
        if self._init_rotation is not None:
            r = self._init_rotation.copy()
        else:
            r = matrix_from_accel_yaw(accel, 0.0 if math.isnan(yaw) else yaw)
        # re-orthonormalise whatever came in
        u, _, vt = np.linalg.svd(r)
        self._r = u @ vt
        self._gyro_prev = gyro.copy()
        self._omega_prev = gyro - self._b
        self._t_accepted = t
        self._t_still = t if self._still(gyro, accel) else None
        self._record(t, 0.0, np.zeros(3), math.nan, math.nan, "initial", math.nan, math.nan,
                     "initial", False)
        return self._r

    def _still(self, gyro: np.ndarray, accel: np.ndarray) -> bool:
        s = self.settings
        gx, gy, gz = gyro
        ax, ay, az = accel
        return (gx * gx + gy * gy + gz * gz < s.rest_gyro_threshold ** 2 and
                abs(math.sqrt(ax * ax + ay * ay + az * az) - s.gravity) < s.rest_accel_threshold)

    def _biquad(self, dt: float, hz: float) -> tuple[float, ...]:
        """Coefficients (b0, b1, b2, a1, a2) of the second-order Butterworth low-pass at dt."""
        if self._biquad_dt is not None and abs(dt - self._biquad_dt) <= 1e-9 * dt \
                and hz == self._biquad_hz:
            return self._coef
        wc = math.tan(math.pi * min(hz * dt, 0.49))
        k1, k2 = math.sqrt(2.0) * wc, wc * wc
        a0 = 1.0 + k1 + k2
        self._coef = (k2 / a0, 2.0 * k2 / a0, k2 / a0, 2.0 * (k2 - 1.0) / a0,
                      (1.0 - k1 + k2) / a0)
        self._biquad_dt = dt
        self._biquad_hz = hz
        return self._coef

    def _prefilter(self, f: np.ndarray, phi: np.ndarray, dt: float, hz: float) -> np.ndarray:
        """Second-order Butterworth low-pass (cut-off hz) of f (body, m/s^2) in the strapdown
        frame."""
        self._rs = self._rs @ phi
        x = self._rs @ f
        if self.settings.accel_prefilter_rate_hz:
            # a varying cut-off: the state-variable form (output and rate), whose steady
            # state does not depend on the cut-off, so changing it leaves no transient
            wc = 2.0 * math.pi * hz
            if self._z1 is None:
                self._z1 = x
                self._z2 = np.zeros(3)
            self._z2 = self._z2 + (wc * wc * dt) * (x - self._z1) - (math.sqrt(2.0) * wc * dt) \
                * self._z2
            self._z1 = self._z1 + dt * self._z2
            return self._rs.T @ self._z1
        b0, b1, b2, a1, a2 = self._biquad(dt, hz)
        if self._z1 is None:  # start in steady state on the first sample
            self._z1 = (1.0 - b0) * x
            self._z2 = (b2 - a2) * x
        y = b0 * x + self._z1
        self._z1 = b1 * x - a1 * y + self._z2
        self._z2 = b2 * x - a2 * y
        return self._rs.T @ y

    def _record(self, *args):
        step = MekfStep(*args, covariance=self._p.copy(), bias=self._b.copy())
        self.last = step
        if self.record:
            self.history.append(step)

    def _inject(self, dx: np.ndarray) -> None:
        """Move the nominal state by the error-state correction dx (6,) and reset P."""
        x, y, z = float(dx[0]), float(dx[1]), float(dx[2])
        self._r = self._r @ np.array(matrix_from_rotvec_scalar(x, y, z)).reshape(3, 3)
        self._b = self._b + dx[3:]
        # covariance reset for the moved linearisation point (first order):
        # G = blockdiag(I - [dtheta/2]x, I)
        a = np.array([[1.0, 0.5 * z, -0.5 * y], [-0.5 * z, 1.0, 0.5 * x],
                      [0.5 * y, -0.5 * x, 1.0]])
        p = self._p
        p[:3, :] = a @ p[:3, :]
        p[:, :3] = p[:, :3] @ a.T

    def _step(self, t, dt, gyro, accel, yaw):
        s = self.settings
        g = self._g
        b = self._b
        # ---- predict: the rate over the interval that ends at this sample
        if self._interval:
            omega_int = gyro - b
        else:
            omega_int = 0.5 * (gyro + self._gyro_prev) - b
        wx, wy, wz = float(omega_int[0]) * dt, float(omega_int[1]) * dt, float(omega_int[2]) * dt
        phi = np.array(matrix_from_rotvec_scalar(wx, wy, wz)).reshape(3, 3)
        self._r = self._r @ phi
        f = self._f
        f[:3, :3] = phi.T
        f[0, 3] = f[1, 4] = f[2, 5] = -dt
        p = f @ self._p @ f.T
        w2 = (wx * wx + wy * wy + wz * wz) / (dt * dt)
        w2q = w2
        if s.gyro_rate_tau_s:
            v, lr = self._wlp, min(1.0, dt / s.gyro_rate_tau_s)
            for i, wi in enumerate((wx, wy, wz)):
                v[i] += lr * (wi / dt - v[i])
            w2q = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
        qa = (s.gyro_noise ** 2 + s.gyro_rate_noise ** 2 * w2q) * dt
        qb = s.gyro_bias_walk ** 2 * dt
        p[0, 0] += qa
        p[1, 1] += qa
        p[2, 2] += qa
        p[3, 3] += qb
        p[4, 4] += qb
        p[5, 5] += qb
        self._p = p
        # ---- rest: the gyro measures the bias directly (zero-rate update)
        if self._still(gyro, accel):
            if self._t_still is None:
                self._t_still = t
        else:
            self._t_still = None
        at_rest = self._t_still is not None and t - self._t_still >= s.rest_min_s
        if at_rest:
            rn = s.gyro_noise ** 2 / dt
            pbb = p[3:, 3:]
            sm = pbb.copy()
            sm[0, 0] += rn
            sm[1, 1] += rn
            sm[2, 2] += rn
            k = p[:, 3:] @ np.linalg.inv(sm)  # (6, 3)
            dx = k @ (gyro - b)
            self._p = p - k @ p[3:, :]
            self._inject(dx)
        omega = gyro - self._b
        # ---- accelerometer: gravity in the body frame at this sample's time
        ax, ay, az = float(accel[0]), float(accel[1]), float(accel[2])
        if self._use_lever:
            ox, oy, oz = float(omega[0]), float(omega[1]), float(omega[2])
            op = self._omega_prev
            alx, aly, alz = ((ox - op[0]) / dt, (oy - op[1]) / dt, (oz - op[2]) / dt)
            rx, ry, rz = self._lever_f
            # c = omega x r; f_c = f - omega x c - alpha x r
            cx, cy, cz = oy * rz - oz * ry, oz * rx - ox * rz, ox * ry - oy * rx
            ax -= (oy * cz - oz * cy) + (aly * rz - alz * ry)
            ay -= (oz * cx - ox * cz) + (alz * rx - alx * rz)
            az -= (ox * cy - oy * cx) + (alx * ry - aly * rx)
        if self._interval:
            # an interval mean sees gravity at the interval's middle: turn it by half the
            # interval's rotation to this sample's attitude, v_end = exp(-[w dt/2]x) v_mid
            hx, hy, hz = 0.5 * wx, 0.5 * wy, 0.5 * wz
            ax, ay, az = (ax - (hy * az - hz * ay), ay - (hz * ax - hx * az),
                          az - (hx * ay - hy * ax))
        self._gyro_prev = gyro
        self._omega_prev = omega
        lam = min(1.0, dt / s.accel_adaptive_tau_s)
        if at_rest and s.accel_leak_weight:
            self._g0 += lam * (math.sqrt(ax * ax + ay * ay + az * az) - self._g0)
        if s.accel_norm_weight:
            # linear acceleration shows in the raw magnitude before the pre-filter hides it
            dm = max(0.0, abs(math.sqrt(ax * ax + ay * ay + az * az) - g)
                     - s.accel_norm_arm_m * w2)
            self._mag += lam * (dm * dm - self._mag)
        fc = np.array([ax, ay, az])
        cut = s.accel_prefilter_hz
        if cut > 0.0:
            if s.accel_prefilter_rate_hz:
                # the rate vector low-passed (vibration averages out), then its magnitude
                rv = self._rate
                rv[0] += lam * (wx / dt - rv[0])
                rv[1] += lam * (wy / dt - rv[1])
                rv[2] += lam * (wz / dt - rv[2])
                over = math.sqrt(rv[0] * rv[0] + rv[1] * rv[1] + rv[2] * rv[2]) \
                    - s.accel_prefilter_rate_min
                if over > 0.0:
                    cut += s.accel_prefilter_rate_hz * over
            fc = self._prefilter(fc, phi, dt, cut)
        r = self._r
        h0, h1, h2 = float(r[2, 0]), float(r[2, 1]), float(r[2, 2])  # R^T e_z: body up
        a_innov = fc - g * r[2, :]
        i0, i1, i2 = float(a_innov[0]), float(a_innov[1]), float(a_innov[2])
        # dynamic-acceleration power (m^2/s^4 per axis), low-passed over accel_adaptive_tau_s
        self._dyn += lam * ((i0 * i0 + i1 * i1 + i2 * i2) / 3.0 - self._dyn)
        var = s.accel_noise ** 2 + s.accel_adaptive * self._dyn + s.accel_norm_weight * self._mag
        fn = math.sqrt(fc[0] * fc[0] + fc[1] * fc[1] + fc[2] * fc[2])
        if s.accel_leak_weight:
            n_c = max(1.0, 1.0 / (2.2214 * cut * dt)) if cut > 0.0 else 1.0
            self._leak += ((fn - self._g0) ** 2 - self._leak) / n_c  # over the correlation time
            var += s.accel_leak_weight * n_c * self._leak
        sigma = math.sqrt(var)
        a_nis = math.nan
        if abs(fn - g) > s.accel_norm_gate:
            a_status = "norm-gate"
        else:
            # H = [g [h]x, 0]
            ha = np.array([[0.0, -g * h2, g * h1], [g * h2, 0.0, -g * h0],
                           [-g * h1, g * h0, 0.0]])
            p = self._p
            ph = p[:, :3] @ ha.T  # P H^T (6, 3)
            sm = ha @ ph[:3, :]
            sm[0, 0] += var
            sm[1, 1] += var
            sm[2, 2] += var
            s_inv = np.linalg.inv(sm)
            a_nis = float(a_innov @ s_inv @ a_innov)
            recovering = t - self._t_accepted > s.gate_recovery_s
            if a_nis > s.accel_chi2_gate and not recovering:
                a_status = "chi2-gate"
            else:
                a_status = "accepted"
                k = ph @ s_inv
                self._p = p - k @ ph.T
                self._inject(k @ a_innov)
                self._t_accepted = t
        if a_status != "accepted":
            self.rejected_accel += 1
        # ---- yaw
        y_innov, y_nis = math.nan, math.nan
        if yaw != yaw:  # NaN: no measurement
            y_status = "absent"
        else:
            m = self._r
            m00, m10 = float(m[0, 0]), float(m[1, 0])
            den = m00 * m00 + m10 * m10
            if den < 1e-6:  # |pitch| within ~0.06 deg of 90 deg: yaw undefined
                y_status = "singular"
            else:
                pred = math.atan2(m10, m00)
                y_innov = wrap_angle_scalar(yaw - pred)
                # d(R[:, 0])/d(delta_theta) = -R [e_x]x, columns (0, -R[:, 2], R[:, 1])
                jac = np.array([0.0,
                                (m10 * m[0, 2] - m00 * m[1, 2]) / den,
                                (m00 * m[1, 1] - m10 * m[0, 1]) / den])
                p = self._p
                pj = p[:, :3] @ jac  # (6,)
                s_val = float(jac @ pj[:3]) + s.yaw_noise ** 2
                y_nis = y_innov * y_innov / s_val
                if y_nis > s.yaw_chi2_gate:
                    y_status = "chi2-gate"
                    self.rejected_yaw += 1
                else:
                    y_status = "accepted"
                    k = pj / s_val
                    self._p = p - np.outer(k, pj)
                    self._inject(k * y_innov)
        # keep P symmetric and R orthonormal against round-off
        p = self._p
        self._p = 0.5 * (p + p.T)
        self._steps += 1
        if self._steps % 64 == 0:
            r = self._r
            self._r = r @ (1.5 * np.eye(3) - 0.5 * (r.T @ r))
        self._record(t, dt, a_innov, a_nis, sigma, a_status, y_innov, y_nis, y_status, at_rest)
        return self._r

