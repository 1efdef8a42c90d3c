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
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.config import check_choice, check_number
from spmctl.errors import ConfigError
from spmctl.estimation.base import STANDARD_GRAVITY, Estimator, check_time, check_yaw, floats3
from spmctl.estimation.mekf_math import (
    accel_terms,
    cov_initial,
    cov_matrix,
    inject,
    log_scalar,
    mat_mul,
    mat_tmul,
    orthonormalise,
    pose_terms,
    predict,
    quad_sym3,
    rest_terms,
    update1,
    update3,
)
from spmctl.estimation.mekf_step import _NAN3, MekfStep
from spmctl.rotations import (
    matrix_from_accel_yaw,
    matrix_from_quat_scalar,
    matrix_from_rotvec_scalar,
    quat_of,
    quat_xyzw_from_matrix_scalar,
    wrap_angle_scalar,
)
from spmctl.rotations.fast import rotation_from_quat_scalar

__all__ = ["MekfSettings", "MekfStep", "Mekf"]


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
    gyro_rate_tau_s: with it (s), that term takes the rate vector low-passed over this time:
        a scale-factor error grows with the net rotation, not with shaking; 0 = off.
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
        for name in ("accel_prefilter_hz", "gyro_rate_noise", "gyro_bias_walk", "accel_adaptive",
                     "gate_recovery_s", "accel_norm_weight", "accel_norm_arm_m",
                     "accel_prefilter_rate_hz", "accel_prefilter_rate_min", "gyro_rate_tau_s"):
            check_number("MekfSettings", name, getattr(self, name), minval=0)
        for name, unit in (("lever_arm_m", "m"), ("initial_bias", "rad/s")):
            vec = getattr(self, name)
            if isinstance(vec, (str, bytes)) or not hasattr(vec, "__len__") or len(vec) != 3:
                raise ConfigError(f"MekfSettings.{name} must hold 3 numbers ({unit}), "
                                  f"got {vec!r}")
            for i, x in enumerate(vec):
                check_number("MekfSettings", f"{name}[{i}]", float(x) if isinstance(
                    x, np.floating) else x, unit=unit)


class Mekf(Estimator):
    """Multiplicative EKF with gyro-bias states (see the module docstring).

    ``record=True`` keeps every ``MekfStep`` in ``history``; ``last`` is always the latest.
    Attributes: ``bias`` (3,) rad/s, ``covariance`` (6, 6), ``rejected_accel`` and
    ``rejected_yaw`` (counts since reset). The state is held as floats (``mekf_math``).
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
        return np.array(self._b)

    @property
    def covariance(self) -> np.ndarray:
        return cov_matrix(self._pc)

    def history_arrays(self) -> dict[str, np.ndarray]:
        """The recorded history as arrays (needs ``record=True``)."""
        h = self.history
        if not h:
            return {}
        return {
            "t": np.array([s.t for s in h]),
            "accel_innovation": np.array([s[2] for s in h]),
            "accel_nis": np.array([s.accel_nis for s in h]),
            "accel_rejected": np.array([s.accel_rejected for s in h]),
            "yaw_innovation": np.array([s.yaw_innovation for s in h]),
            "yaw_rejected": np.array([s.yaw_rejected for s in h]),
            "at_rest": np.array([s.at_rest for s in h]),
            "pose_innovation": np.array([s[12] for s in h]),
            "pose_nis": np.array([s.pose_nis for s in h]),
            "pose_rejected": np.array([s.pose_status == "chi2-gate" for s in h]),
            "covariance": np.array([s.covariance for s in h]),
            "bias": np.array([s[11] for s in h]),
        }

    def fuse_pose(self, rotation: Rotation) -> Rotation:
        """Fuse a full orientation measurement (body -> base, e.g. the kinematic pose from the
        step counts) at the time of the latest sample; returns the new estimate.

        Innovation log(R^T R_pose) (body frame, rad), H = [I 0], noise ``pose_noise``; gated
        by ``pose_chi2_gate`` (with the recovery bypass). The outcome is added to ``last``
        (and to the latest ``history`` entry).
        """
        self.feed_pose(rotation)
        return rotation_from_quat_scalar(quat_xyzw_from_matrix_scalar(self._r))

    def feed_pose(self, rotation: Rotation) -> None:
        """``fuse_pose`` for a caller that does not read the new estimate (no ``Rotation``
        built; ``rotation`` and ``last`` read it)."""
        if self._r is None:
            raise ValueError("fuse_pose needs a sample first (call update)")
        if isinstance(rotation, Rotation) and not rotation.single and len(rotation) == 1:
            rotation = rotation[0]
        if not isinstance(rotation, Rotation) or not rotation.single:
            raise ValueError("fuse_pose needs a single Rotation")
        self.feed_pose_quat(quat_of(rotation))

    def feed_pose_quat(self, q) -> None:
        """``feed_pose`` of the rotation that holds the unit quaternion ``q`` (x, y, z, w)."""
        if self._r is None:
            raise ValueError("fuse_pose needs a sample first (call update)")
        s = self.settings
        nu = log_scalar(mat_tmul(self._r, matrix_from_quat_scalar(q)))
        u, v, si = pose_terms(self._pc, self._pose_var)
        nis = quad_sym3(si, *nu)
        t = self._t_prev
        if self._t_pose is None:
            self._t_pose = t
        if nis > s.pose_chi2_gate and t - self._t_pose <= s.gate_recovery_s:
            status = "chi2-gate"
        else:
            status = "accepted"
            pc, dx = update3(self._pc, u, v, si, nu)
            self._r, self._b, self._pc = inject(self._r, self._b, pc, dx)
            self._t_pose = t
            self._matrix = self._r
        if self.last is not None:
            raw = list(self.last)
            raw[10:15] = self._pc, self._b, nu, nis, status
            step = self.last = tuple.__new__(MekfStep, raw)
            if self.record and self.history:
                self.history[-1] = step

    # ------------------------------------------------------------------ internals
    def _reset(self, rotation: Rotation | None) -> None:
        s = self.settings
        if rotation is not None and (not isinstance(rotation, Rotation) or not rotation.single):
            raise ValueError("reset(rotation) needs a single Rotation")
        self._init_rotation = None if rotation is None else rotation.as_matrix()
        self._r = None  # rotation matrix, 9 floats row-major
        self._b = tuple(float(x) for x in s.initial_bias)
        self._pc = cov_initial(s.initial_attitude_std ** 2, s.initial_bias_std ** 2)
        self._use_lever = any(float(x) != 0.0 for x in s.lever_arm_m)
        self._gyro_prev = None
        self._omega_prev = None
        self._t_accepted = None
        self._t_still = None
        self._t_pose = None
        self._dyn = 0.0
        self._mag = 0.0
        self._rs = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)  # pre-filter's strapdown frame
        self._z1 = None
        self._z2 = None
        self._biquad_dt = None
        self._biquad_hz = None
        self._rate = [0.0, 0.0, 0.0]  # low-passed omega (rad/s) of the adaptive cut-off
        self._wlp = [0.0, 0.0, 0.0]  # low-passed omega (rad/s) of the rate noise
        self._steps = 0
        self._gn2 = s.gyro_noise ** 2
        self._grn2 = s.gyro_rate_noise ** 2
        self._gbw2 = s.gyro_bias_walk ** 2
        self._an2 = s.accel_noise ** 2
        self._pose_var = s.pose_noise ** 2
        self._yaw_var = s.yaw_noise ** 2
        self._still_g2 = s.rest_gyro_threshold ** 2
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
        self._r = tuple((u @ vt).ravel().tolist())
        gx, gy, gz = gyro.tolist()
        b = self._b
        self._gyro_prev = (gx, gy, gz)
        self._omega_prev = (gx - b[0], gy - b[1], gz - b[2])
        self._t_accepted = t
        self._t_still = t if self._still(gx, gy, gz, *accel.tolist()) else None
        self._record(t, 0.0, (0.0, 0.0, 0.0), math.nan, math.nan, "initial", math.nan,
                     math.nan, "initial", False)
        return self._r

    def _still(self, gx: float, gy: float, gz: float, ax: float, ay: float, az: float) -> bool:
        s = self.settings
        return (gx * gx + gy * gy + gz * gz < self._still_g2 and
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

    def _prefilter(self, fx: float, fy: float, fz: float, phi, dt: float, hz: float) -> tuple:
        """Second-order Butterworth low-pass (cut-off hz) of f (body, m/s^2) in the strapdown
        frame."""
        rs = self._rs = mat_mul(self._rs, phi)
        r0, r1, r2, r3, r4, r5, r6, r7, r8 = rs  # mat_vec and mat_tvec written out (per sample)
        x0, x1, x2 = r0 * fx + r1 * fy + r2 * fz, r3 * fx + r4 * fy + r5 * fz, \
            r6 * fx + r7 * fy + r8 * fz
        if self.settings.accel_prefilter_rate_hz:
            # a varying cut-off: the state-variable form (output and rate), whose steady
            # state does not depend on the cut-off, so changing it leaves no transient
            wc = 2.0 * math.pi * hz
            if self._z1 is None:
                self._z1 = (x0, x1, x2)
                self._z2 = (0.0, 0.0, 0.0)
            (y0, y1, y2), (v0, v1, v2) = self._z1, self._z2
            k1, k2 = wc * wc * dt, math.sqrt(2.0) * wc * dt
            v0, v1, v2 = (v0 + k1 * (x0 - y0) - k2 * v0, v1 + k1 * (x1 - y1) - k2 * v1,
                          v2 + k1 * (x2 - y2) - k2 * v2)
            y0, y1, y2 = y0 + dt * v0, y1 + dt * v1, y2 + dt * v2
            self._z1, self._z2 = (y0, y1, y2), (v0, v1, v2)
            return (r0 * y0 + r3 * y1 + r6 * y2, r1 * y0 + r4 * y1 + r7 * y2,
                    r2 * y0 + r5 * y1 + r8 * y2)
        bdt = self._biquad_dt  # ``_biquad``'s cache test inline: a call less a sample
        if bdt is not None and abs(dt - bdt) <= 1e-9 * dt and hz == self._biquad_hz:
            b0, b1, b2, a1, a2 = self._coef
        else:
            b0, b1, b2, a1, a2 = self._biquad(dt, hz)
        if self._z1 is None:  # start in steady state on the first sample
            self._z1 = ((1.0 - b0) * x0, (1.0 - b0) * x1, (1.0 - b0) * x2)
            self._z2 = ((b2 - a2) * x0, (b2 - a2) * x1, (b2 - a2) * x2)
        (p0, p1, p2), (q0, q1, q2) = self._z1, self._z2
        y0, y1, y2 = b0 * x0 + p0, b0 * x1 + p1, b0 * x2 + p2
        self._z1 = (b1 * x0 - a1 * y0 + q0, b1 * x1 - a1 * y1 + q1, b1 * x2 - a1 * y2 + q2)
        self._z2 = (b2 * x0 - a2 * y0, b2 * x1 - a2 * y1, b2 * x2 - a2 * y2)
        return (r0 * y0 + r3 * y1 + r6 * y2, r1 * y0 + r4 * y1 + r7 * y2,
                r2 * y0 + r5 * y1 + r8 * y2)

    def _record(self, *args):
        step = tuple.__new__(MekfStep, (*args, self._pc, self._b, _NAN3, math.nan, "absent"))
        self.last = step
        if self.record:
            self.history.append(step)

    def feed(self, t: float, gyro, accel, yaw: float | None = None):
        """``Estimator.feed`` with the same checks and the same update, on plain floats (a
        filter fed sample by sample spent ~4 us a sample on the checks' arrays): ``gyro`` and
        ``accel`` may be float arrays (3,) or 3 plain floats each (e.g. rows of ``tolist``)."""
        t_prev = self._t_prev
        if t_prev is None:  # the first sample initialises: the general path
            return super().feed(t, gyro, accel, yaw)
        # rows of finite plain floats (a firmware's ``tolist``) pass the checks here, inline
        # (~2 us less a sample); anything else takes the general checks and their messages
        if type(t) is float and type(gyro) is list and type(accel) is list and \
                len(gyro) == 3 and len(accel) == 3 and (yaw is None or type(yaw) is float):
            gx, gy, gz = gyro
            ax, ay, az = accel
            # one test for all seven: a NaN or an infinity makes the sum one (so does an
            # overflow of finite values, which the general checks then accept)
            plain = float is type(gx) is type(gy) is type(gz) is type(ax) is type(ay) is \
                type(az) and math.isfinite(t + gx + gy + gz + ax + ay + az) and \
                (yaw is None or not math.isinf(yaw))
        else:
            plain = False
        if plain:
            yaw = math.nan if yaw is None else yaw
        else:
            t = check_time(t)
            gyro, accel = floats3(gyro, "gyro"), floats3(accel, "accel")
            yaw = check_yaw(yaw)
        dt = t - t_prev
        if not dt > 0.0:
            self._dt_after(t)  # raises, naming both times
        m = self._step_floats(t, dt, gyro, accel, yaw)
        self._t_prev = t
        self._matrix = m
        return m

    def _step(self, t, dt, gyro, accel, yaw):
        return self._step_floats(t, dt, gyro.tolist(), accel.tolist(), yaw)

    def _step_floats(self, t: float, dt: float, gyro, accel, yaw: float):
        """``_step`` of gyro and accel as 3 floats each."""
        s = self.settings
        g = self._g
        gx, gy, gz = gyro
        ax, ay, az = accel
        bx, by, bz = self._b
        # ---- predict: the rate over the interval that ends at this sample
        if self._interval:
            wx, wy, wz = (gx - bx) * dt, (gy - by) * dt, (gz - bz) * dt
        else:
            px, py, pz = self._gyro_prev
            wx, wy, wz = ((0.5 * (gx + px) - bx) * dt, (0.5 * (gy + py) - by) * dt,
                          (0.5 * (gz + pz) - bz) * dt)
        phi = matrix_from_rotvec_scalar(wx, wy, wz)
        r = mat_mul(self._r, phi)
        w2 = (wx * wx + wy * wy + wz * wz) / (dt * dt)
        w2q = w2
        if s.gyro_rate_tau_s:  # the rate noise from the net rotation (low-passed rate)
            lr, v = min(1.0, dt / s.gyro_rate_tau_s), self._wlp
            v[:] = [vi + lr * (wi / dt - vi) for vi, wi in zip(v, (wx, wy, wz))]
            w2q = v[0] * v[0] + v[1] * v[1] + v[2] * v[2]
        pc = predict(self._pc, phi, dt, (self._gn2 + self._grn2 * w2q) * dt, self._gbw2 * dt)
        b = self._b
        # ---- rest: the gyro measures the bias directly (zero-rate update); ``_still`` inline
        if gx * gx + gy * gy + gz * gz < self._still_g2 and \
                abs(math.sqrt(ax * ax + ay * ay + az * az) - g) < s.rest_accel_threshold:
            if self._t_still is None:
                self._t_still = t
        else:
            self._t_still = None
        at_rest = self._t_still is not None and t - self._t_still >= s.rest_min_s
        if at_rest:
            u, v, si = rest_terms(pc, self._gn2 / dt)
            pc, dx = update3(pc, u, v, si, (gx - bx, gy - by, gz - bz))
            r, b, pc = inject(r, b, pc, dx)
        ox, oy, oz = gx - b[0], gy - b[1], gz - b[2]
        # ---- accelerometer: gravity in the body frame at this sample's time
        if self._use_lever:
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
        if not self._interval:  # the previous sample, where the update reads it
            self._gyro_prev = (gx, gy, gz)
        if self._use_lever:
            self._omega_prev = (ox, oy, oz)
        lam = min(1.0, dt / s.accel_adaptive_tau_s)
        if s.accel_norm_weight:
            # linear acceleration shows in the raw magnitude before the pre-filter hides it
            dm = max(0.0, abs(math.sqrt(ax * ax + ay * ay + az * az) - g)
                     - s.accel_norm_arm_m * w2)
            self._mag += lam * (dm * dm - self._mag)
        if s.accel_prefilter_hz > 0.0:
            cut = s.accel_prefilter_hz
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
            ax, ay, az = self._prefilter(ax, ay, az, phi, dt, cut)
        h0, h1, h2 = r[6], r[7], r[8]  # R^T e_z: body up
        innov = (ax - g * h0, ay - g * h1, az - g * h2)
        i0, i1, i2 = innov
        # dynamic-acceleration power (m^2/s^4 per axis), low-passed over accel_adaptive_tau_s
        self._dyn += lam * ((i0 * i0 + i1 * i1 + i2 * i2) / 3.0 - self._dyn)
        var = self._an2 + s.accel_adaptive * self._dyn + s.accel_norm_weight * self._mag
        sigma = math.sqrt(var)
        a_nis = math.nan
        gate = s.accel_norm_gate  # an infinite gate passes every sample (NaN too): no norm
        if gate != math.inf and abs(math.sqrt(ax * ax + ay * ay + az * az) - g) > gate:
            a_status = "norm-gate"
        else:
            u, v, si = accel_terms(pc, g * h0, g * h1, g * h2, var)  # H = [g [h]x, 0]
            a_nis = quad_sym3(si, i0, i1, i2)
            recovering = t - self._t_accepted > s.gate_recovery_s
            if a_nis > s.accel_chi2_gate and not recovering:
                a_status = "chi2-gate"
            else:
                a_status = "accepted"
                pc, dx = update3(pc, u, v, si, innov)
                r, b, pc = inject(r, b, pc, dx)
                self._t_accepted = t
        if a_status != "accepted":
            self.rejected_accel += 1
        # ---- yaw
        y_innov, y_nis = math.nan, math.nan
        if yaw != yaw:  # NaN: no measurement
            y_status = "absent"
        else:
            m00, m01, m02, m10, m11, m12 = r[:6]
            den = m00 * m00 + m10 * m10
            if den < 1e-6:  # |pitch| within ~0.06 deg of 90 deg: yaw undefined
                y_status = "singular"
            else:
                y_innov = wrap_angle_scalar(yaw - math.atan2(m10, m00))
                # d(R[:, 0])/d(delta_theta) = -R [e_x]x, columns (0, -R[:, 2], R[:, 1])
                j1 = (m10 * m02 - m00 * m12) / den
                j2 = (m00 * m11 - m10 * m01) / den
                a11, a12, a22 = pc[3], pc[4], pc[5]
                pa = (pc[1] * j1 + pc[2] * j2, a11 * j1 + a12 * j2, a12 * j1 + a22 * j2)
                pb = (pc[9] * j1 + pc[12] * j2, pc[10] * j1 + pc[13] * j2,
                      pc[11] * j1 + pc[14] * j2)  # B^T jac
                s_val = j1 * pa[1] + j2 * pa[2] + self._yaw_var
                y_nis = y_innov * y_innov / s_val
                if y_nis > s.yaw_chi2_gate:
                    y_status = "chi2-gate"
                    self.rejected_yaw += 1
                else:
                    y_status = "accepted"
                    pc, dx = update1(pc, pa, pb, s_val, y_innov)
                    r, b, pc = inject(r, b, pc, dx)
        # keep R orthonormal against round-off (P is symmetric by construction)
        self._steps += 1
        if self._steps % 64 == 0:
            r = orthonormalise(r)
        self._r, self._b, self._pc = r, b, pc
        # ``_record`` inline (one call and its arguments less a sample)
        step = self.last = tuple.__new__(MekfStep, (
            t, dt, innov, a_nis, sigma, a_status, y_innov, y_nis, y_status, at_rest, pc, b,
            _NAN3, math.nan, "absent"))
        if self.record:
            self.history.append(step)
        return r
