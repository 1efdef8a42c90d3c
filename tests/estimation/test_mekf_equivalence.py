"""The MEKF's float arithmetic against a straightforward numpy form of the same equations.

``Reference`` below is the filter as it was written before its update was put on plain floats
(full 6x6 covariance, F P F^T, np.linalg.inv, K = P H^T S^-1, P - K H P, symmetrised each
step). Seeded random streams with every option on and off: R, b, P, innovations, NIS and
statuses must agree to ~1e-9 over a few hundred samples.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from spmctl.estimation import Mekf, MekfSettings
from spmctl.rotations import (
    hat,
    matrix_from_accel_yaw,
    matrix_from_rotvec_scalar,
    rotvec_from_matrix_scalar,
    wrap_angle_scalar,
)

G = 9.80665


def _exp(v):
    return np.array(matrix_from_rotvec_scalar(*map(float, v))).reshape(3, 3)


class Reference:
    """The MEKF's per-sample equations on numpy arrays (module docstring of ``mekf``)."""

    def __init__(self, s: MekfSettings):
        self.s = s
        self.r = None
        self.b = np.array(s.initial_bias, dtype=float)
        self.p = np.diag([s.initial_attitude_std ** 2] * 3 + [s.initial_bias_std ** 2] * 3)
        self.lever = np.array(s.lever_arm_m, dtype=float)
        self.rs, self.z1, self.z2, self.rate = np.eye(3), None, None, np.zeros(3)
        self.dyn = self.mag = 0.0
        self.t_still = self.t_pose = None
        self.steps = 0
        self.t = None

    def still(self, gyro, accel):
        s = self.s
        return (gyro @ gyro < s.rest_gyro_threshold ** 2 and
                abs(np.linalg.norm(accel) - s.gravity) < s.rest_accel_threshold)

    def inject(self, dx):
        self.r = self.r @ _exp(dx[:3])
        self.b = self.b + dx[3:]
        g = np.eye(6)
        g[:3, :3] -= hat(0.5 * dx[:3])
        self.p = g @ self.p @ g.T

    def kalman(self, h, noise, nu):
        """Update with H (m, 6), noise covariance (m, m), innovation nu; returns NIS, and a
        function that applies the update."""
        sm = h @ self.p @ h.T + noise
        s_inv = np.linalg.inv(sm)
        nis = float(nu @ s_inv @ nu)

        def apply():
            k = self.p @ h.T @ s_inv
            self.p = self.p - k @ h @ self.p
            self.inject(k @ nu)
        return nis, apply

    def prefilter(self, f, phi, dt, hz):
        self.rs = self.rs @ phi
        x = self.rs @ f
        if self.s.accel_prefilter_rate_hz:
            wc = 2.0 * math.pi * hz
            if self.z1 is None:
                self.z1, self.z2 = x, np.zeros(3)
            self.z2 = self.z2 + wc * wc * dt * (x - self.z1) - math.sqrt(2.0) * wc * dt * self.z2
            self.z1 = self.z1 + dt * self.z2
            return self.rs.T @ self.z1
        wc = math.tan(math.pi * min(hz * dt, 0.49))
        k1, k2 = math.sqrt(2.0) * wc, wc * wc
        a0 = 1.0 + k1 + k2
        b0, b1, b2, a1, a2 = k2 / a0, 2 * k2 / a0, k2 / a0, 2 * (k2 - 1) / a0, (1 - k1 + k2) / a0
        if self.z1 is None:
            self.z1, self.z2 = (1.0 - b0) * x, (b2 - a2) * x
        y = b0 * x + self.z1
        self.z1 = b1 * x - a1 * y + self.z2
        self.z2 = b2 * x - a2 * y
        return self.rs.T @ y

    def update(self, t, gyro, accel, yaw):
        s, g = self.s, self.s.gravity
        if self.r is None:
            u, _, vt = np.linalg.svd(matrix_from_accel_yaw(accel, 0.0 if math.isnan(yaw) else yaw))
            self.r = u @ vt
            self.gyro_prev, self.omega_prev = gyro, gyro - self.b
            self.t = self.t_acc = t
            self.t_still = t if self.still(gyro, accel) else None
            return {"status": ("initial", "initial"), "innov": np.zeros(3)}
        dt = t - self.t
        self.t = t
        interval = s.imu_samples == "interval"
        w = (gyro - self.b if interval else 0.5 * (gyro + self.gyro_prev) - self.b) * dt
        phi = _exp(w)
        self.r = self.r @ phi
        f = np.eye(6)
        f[:3, :3] = phi.T
        f[:3, 3:] = -dt * np.eye(3)
        w2 = (w @ w) / dt ** 2
        q = np.diag([(s.gyro_noise ** 2 + s.gyro_rate_noise ** 2 * w2) * dt] * 3 +
                    [s.gyro_bias_walk ** 2 * dt] * 3)
        self.p = f @ self.p @ f.T + q
        if self.still(gyro, accel):
            self.t_still = t if self.t_still is None else self.t_still
        else:
            self.t_still = None
        at_rest = self.t_still is not None and t - self.t_still >= s.rest_min_s
        if at_rest:
            h = np.hstack([np.zeros((3, 3)), np.eye(3)])
            self.kalman(h, s.gyro_noise ** 2 / dt * np.eye(3), gyro - self.b)[1]()
        omega = gyro - self.b
        fc = np.array(accel, dtype=float)
        if np.any(self.lever):
            alpha = (omega - self.omega_prev) / dt
            fc = fc - np.cross(omega, np.cross(omega, self.lever)) - np.cross(alpha, self.lever)
        if interval:
            fc = fc - np.cross(0.5 * w, fc)
        self.gyro_prev, self.omega_prev = gyro, omega
        lam = min(1.0, dt / s.accel_adaptive_tau_s)
        if s.accel_norm_weight:
            dm = max(0.0, abs(np.linalg.norm(fc) - g) - s.accel_norm_arm_m * w2)
            self.mag += lam * (dm * dm - self.mag)
        if s.accel_prefilter_hz > 0.0:
            cut = s.accel_prefilter_hz
            if s.accel_prefilter_rate_hz:
                self.rate = self.rate + lam * (w / dt - self.rate)
                over = np.linalg.norm(self.rate) - s.accel_prefilter_rate_min
                cut += s.accel_prefilter_rate_hz * over if over > 0.0 else 0.0
            fc = self.prefilter(fc, phi, dt, cut)
        up = self.r[2, :]
        innov = fc - g * up
        self.dyn += lam * (innov @ innov / 3.0 - self.dyn)
        var = s.accel_noise ** 2 + s.accel_adaptive * self.dyn + s.accel_norm_weight * self.mag
        out = {"innov": innov, "sigma": math.sqrt(var), "at_rest": at_rest, "nis": math.nan}
        if abs(np.linalg.norm(fc) - g) > s.accel_norm_gate:
            a_status = "norm-gate"
        else:
            h = np.hstack([g * hat(up), np.zeros((3, 3))])
            out["nis"], apply = self.kalman(h, var * np.eye(3), innov)
            if out["nis"] > s.accel_chi2_gate and t - self.t_acc <= s.gate_recovery_s:
                a_status = "chi2-gate"
            else:
                a_status = "accepted"
                apply()
                self.t_acc = t
        y_status, out["yaw_innov"], out["yaw_nis"] = "absent", math.nan, math.nan
        if not math.isnan(yaw):
            m = self.r
            den = m[0, 0] ** 2 + m[1, 0] ** 2
            if den < 1e-6:
                y_status = "singular"
            else:
                nu = wrap_angle_scalar(yaw - math.atan2(m[1, 0], m[0, 0]))
                jac = np.zeros((1, 6))
                jac[0, 1] = (m[1, 0] * m[0, 2] - m[0, 0] * m[1, 2]) / den
                jac[0, 2] = (m[0, 0] * m[1, 1] - m[1, 0] * m[0, 1]) / den
                nis, apply = self.kalman(jac, np.array([[s.yaw_noise ** 2]]), np.array([nu]))
                out["yaw_innov"], out["yaw_nis"] = nu, nis
                y_status = "chi2-gate" if nis > s.yaw_chi2_gate else "accepted"
                if y_status == "accepted":
                    apply()
        self.p = 0.5 * (self.p + self.p.T)
        self.steps += 1
        if self.steps % 64 == 0:
            self.r = self.r @ (1.5 * np.eye(3) - 0.5 * self.r.T @ self.r)
        out["status"] = (a_status, y_status)
        return out

    def fuse_pose(self, rot: Rotation):
        s = self.s
        nu = rotvec_from_matrix_scalar(self.r.T @ rot.as_matrix())
        h = np.hstack([np.eye(3), np.zeros((3, 3))])
        nis, apply = self.kalman(h, s.pose_noise ** 2 * np.eye(3), nu)
        if self.t_pose is None:
            self.t_pose = self.t
        if nis > s.pose_chi2_gate and self.t - self.t_pose <= s.gate_recovery_s:
            return nu, nis, "chi2-gate"
        apply()
        self.p = 0.5 * (self.p + self.p.T)
        self.t_pose = self.t
        return nu, nis, "accepted"


def _stream(seed: int, n: int):
    """A random smooth motion with dynamic acceleration, outliers, rests and yaw/pose samples."""
    rng = np.random.default_rng(seed)
    dt = 1.0 / 208.0 * (1.0 + 0.2 * rng.uniform(-1, 1, n))
    t = np.cumsum(dt)
    freq = rng.uniform(0.2, 1.5, 3)
    amp = rng.uniform(0.5, 3.0, 3)
    gyro = amp * np.sin(np.outer(t, freq) + rng.uniform(0, 6, 3))
    rest = (t > 0.3) & (t < 1.6)  # a rest long enough for the zero-rate update
    gyro[rest] = 0.002 * rng.standard_normal((rest.sum(), 3))
    rot = Rotation.from_rotvec(rng.uniform(-0.5, 0.5, 3))
    rots = []
    for k in range(n):
        rot = rot * Rotation.from_rotvec(gyro[k] * dt[k])
        rots.append(rot)
    rots = Rotation.concatenate(rots)
    accel = rots.inv().apply([0.0, 0.0, G])
    accel[~rest] += rng.normal(0.0, 1.0, ((~rest).sum(), 3))
    accel[(rng.uniform(size=n) < 0.03) & ~rest] += 8.0  # outliers for the gates
    gyro = gyro + np.array([0.01, -0.02, 0.005]) + 0.003 * rng.standard_normal((n, 3))
    yaw = np.where(rng.uniform(size=n) < 0.2, rots.as_euler("ZYX")[:, 0]
                   + 0.02 * rng.standard_normal(n), np.nan)
    yaw[rng.uniform(size=n) < 0.02] += 1.0  # yaw outliers
    pose = rng.uniform(size=n) < 0.15
    noisy = rots * Rotation.from_rotvec(0.01 * rng.standard_normal((n, 3)))
    return t, gyro, accel, yaw, pose, noisy


OPTIONS = [
    {},
    {"imu_samples": "instant", "accel_prefilter_hz": 0.0},
    {"lever_arm_m": (0.02, -0.01, 0.05), "accel_norm_weight": 1.0, "accel_norm_arm_m": 0.05,
     "accel_chi2_gate": 9.0, "yaw_chi2_gate": 4.0, "pose_chi2_gate": 10.0,
     "gate_recovery_s": 0.3},
    {"accel_prefilter_rate_hz": 0.5, "accel_prefilter_rate_min": 0.3, "accel_norm_gate": 2.0,
     "initial_bias": (0.01, 0.0, -0.01), "accel_adaptive": 0.0, "rest_min_s": 0.5},
    {"imu_samples": "instant", "lever_arm_m": (0.0, 0.0, 0.1), "accel_prefilter_rate_hz": 2.0,
     "gyro_rate_noise": 0.0, "rest_min_s": math.inf, "accel_chi2_gate": 7.0},
]


def _close(a, b, what, k, rtol=1e-9):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    scale = float(np.max(np.abs(b), initial=1e-300, where=~np.isnan(b)))
    assert np.allclose(a, b, rtol=rtol, atol=rtol * scale, equal_nan=True), \
        f"{what} differs at sample {k}: {a} vs {b}"


@pytest.mark.parametrize("seed", [1, 2])
@pytest.mark.parametrize("options", OPTIONS, ids=range(len(OPTIONS)))
def test_float_update_matches_the_numpy_reference(options, seed):
    settings = MekfSettings(**options)
    t, gyro, accel, yaw, pose, noisy = _stream(seed, 500)
    est, ref = Mekf(settings), Reference(settings)
    statuses = set()
    for k in range(t.size):
        y = None if math.isnan(yaw[k]) else float(yaw[k])
        m = est.advance(t[k], gyro[k], accel[k], y)
        out = ref.update(t[k], gyro[k], accel[k], yaw[k])
        st = est.last
        assert (st.accel_status, st.yaw_status) == out["status"], k
        statuses.update(out["status"])
        _close(st.accel_innovation, out["innov"], "accel innovation", k)
        if k:
            assert st.at_rest == out["at_rest"]
            _close(st.accel_sigma, out["sigma"], "accel sigma", k)
            _close(st.accel_nis, out["nis"], "accel NIS", k)
            _close(st.yaw_innovation, out["yaw_innov"], "yaw innovation", k)
            _close(st.yaw_nis, out["yaw_nis"], "yaw NIS", k)
        if pose[k]:
            est.fuse_pose(noisy[k])
            nu, nis, status = ref.fuse_pose(noisy[k])
            assert est.last.pose_status == status, k
            statuses.add("pose-" + status)
            _close(est.last.pose_innovation, nu, "pose innovation", k)
            _close(est.last.pose_nis, nis, "pose NIS", k)
            m = est.rotation.as_matrix()
        _close(m, ref.r, "R", k)
        _close(est.bias, ref.b, "bias", k)
        _close(est.last.bias, ref.b, "recorded bias", k)
        _close(est.covariance, ref.p, "P", k)
        _close(est.last.covariance, ref.p, "recorded P", k)
    assert "accepted" in statuses


def test_the_streams_reach_every_branch():
    """The option sets above make the filter take each of its branches somewhere."""
    seen = set()
    for options in OPTIONS:
        t, gyro, accel, yaw, pose, noisy = _stream(1, 500)
        est = Mekf(MekfSettings(**options), record=True)
        for k in range(t.size):
            est.advance(t[k], gyro[k], accel[k], None if math.isnan(yaw[k]) else yaw[k])
            if pose[k]:
                est.fuse_pose(noisy[k])
        for st in est.history:
            seen.update({st.accel_status, "yaw-" + st.yaw_status, "pose-" + st.pose_status})
            seen.add("rest" if st.at_rest else "moving")
    assert {"accepted", "norm-gate", "chi2-gate", "yaw-accepted", "yaw-chi2-gate",
            "pose-accepted", "pose-chi2-gate", "rest", "moving"} <= seen, seen


def test_steps_keep_their_arrays_apart():
    """Each read of a record's arrays is a new array; changing one changes nothing else."""
    est = Mekf()
    t, gyro, accel, *_ = _stream(3, 20)
    for k in range(t.size):
        est.advance(t[k], gyro[k], accel[k])
    st = est.last
    c = st.covariance
    c[:] = 0.0
    st.bias[:] = 0.0
    assert np.all(np.diag(st.covariance) > 0.0) and np.any(st.bias != 0.0)
    np.testing.assert_array_equal(st.covariance, est.covariance)
    np.testing.assert_array_equal(st.covariance, st.covariance.T)
    with pytest.raises(AttributeError):
        st.accel_status = "accepted"


def test_a_filter_and_its_records_survive_pickling():
    """A filter pickled mid-run (a worker process, a snapshot) goes on as the original."""
    import pickle

    t, gyro, accel, *_ = _stream(4, 200)
    est = Mekf(record=True)
    for k in range(100):
        est.advance(t[k], gyro[k], accel[k])
    twin = pickle.loads(pickle.dumps(est))
    assert repr(twin.last) == repr(est.last)
    np.testing.assert_array_equal(twin.last.covariance, est.last.covariance)
    for k in range(100, 200):
        a = est.advance(t[k], gyro[k], accel[k])
        b = twin.advance(t[k], gyro[k], accel[k])
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(est.covariance, twin.covariance)


def test_a_step_built_by_hand_reads_back():
    from spmctl.estimation import MekfStep

    cov = np.arange(36.0).reshape(6, 6)
    st = MekfStep(1.0, 0.01, np.array([0.1, 0.2, 0.3]), 2.0, 0.3, "accepted", math.nan,
                  math.nan, "absent", False, cov, [0.0, 1e-3, 0.0])
    np.testing.assert_array_equal(st.covariance, cov)
    np.testing.assert_array_equal(st.accel_innovation, [0.1, 0.2, 0.3])
    assert st.pose_status == "absent" and np.all(np.isnan(st.pose_innovation))
    assert not st.accel_rejected and st.bias[1] == 1e-3
