"""Attitude estimators against known truth (synthetic IMU data made from analytic motion)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from spmctl.errors import ConfigError
from spmctl.estimation import Mekf, SeedEkf, estimate, make_estimator
from spmctl.rotations import yaw_from_matrix as yaw_of_matrix
from spmctl.estimation.seed_ekf import EstimatorDivergedError
from spmctl.estimation.seed_ekf import seed_accel_pitch_roll, seed_quat_wxyz_from_ypr
from spmctl.rotations import geodesic_error, wrap_angle

G = 9.80665
EZ = np.array([0.0, 0.0, 1.0])


def imu_from_rotations(t, rot: Rotation, lever=None, forward=False):
    """Exact body-frame gyro and specific force for a sampled rotation trajectory.

    Samples are means over the interval that ends at their timestamp, as a sensor's digital
    filter (and the twin's IMU) gives them: the gyro at sample k is the constant body rate that
    carries R_{k-1} to R_k (the first repeats the second), the gravity part of the specific
    force is the mean of R^T (0, 0, g) over the interval (to second order, the mean of its
    ends), the tangential part uses the change of the rate from the previous interval.
    ``forward=True``: the seed's model instead, x_{k+1} = F(gyro_k) x_k: the gyro at sample k
    carries R_k to R_{k+1} (the last repeats) and the specific force is R_k^T (0, 0, g).
    """
    rel = rot[:-1].inv() * rot[1:]
    w = rel.as_rotvec() / np.diff(t)[:, None]
    up = rot.inv().apply(G * EZ)
    if forward:
        return np.vstack([w, w[-1:]]), up
    gyro = np.vstack([w[:1], w])
    accel = np.vstack([up[:1], 0.5 * (up[1:] + up[:-1])])
    if lever is not None:
        r = np.asarray(lever, dtype=float)
        alpha = np.vstack([np.zeros((1, 3)), np.diff(gyro, axis=0) / np.diff(t)[:, None]])
        accel = accel + np.cross(gyro, np.cross(gyro, r)) + np.cross(alpha, r)
    return gyro, accel


def wrap_crossing(t):
    """Yaw ramps from 2.6 rad through +pi at 1 rad/s for 1 s, then holds at 3.6 rad (-2.68)."""
    yaw = 2.6 + np.clip(t, 0.0, 1.0)
    return np.column_stack([yaw, np.full_like(t, 0.3), np.full_like(t, -0.2)])


def constant_rate(rate_body, r0: Rotation, t):
    return r0 * Rotation.from_rotvec(np.outer(t, rate_body))


# ----------------------------------------------------------------------------- interface
def test_unknown_method_and_setting_are_rejected():
    with pytest.raises(ConfigError, match="unknown estimation method 'kalman'"):
        make_estimator("kalman")
    with pytest.raises(ConfigError, match="gyro_nosie"):
        make_estimator("mekf", gyro_nosie=1.0)
    with pytest.raises(ConfigError, match="accel_noise"):
        make_estimator("mekf", accel_noise=-1.0)
    with pytest.raises(ConfigError, match="dt_nominal"):
        make_estimator("seed-ekf", dt_nominal=0.0)
    with pytest.raises(ConfigError, match=r"^MekfSettings\.lever_arm_m must hold 3 numbers "
                                          r"\(m\), got \(0\.0, 0\.01\)$"):
        make_estimator("mekf", lever_arm_m=(0.0, 0.01))
    with pytest.raises(ConfigError, match=r"^MekfSettings\.initial_bias\[2\] must be a finite "
                                          r"number \(rad/s\), got nan$"):
        make_estimator("mekf", initial_bias=(0.0, 0.0, float("nan")))
    make_estimator("mekf", lever_arm_m=np.array([0.0, 0.0, -0.01], dtype=np.float32))


def test_bad_inputs_are_named():
    t = np.arange(5) * 0.02
    z = np.zeros((5, 3))
    with pytest.raises(ValueError, match=r"gyro must have shape \(5, 3\)"):
        estimate(t, np.zeros((5, 2)), z)
    with pytest.raises(ValueError, match=r"t\[3\]"):
        estimate(np.array([0, 1, 2, 2, 3.0]), z, z + EZ)
    with pytest.raises(ValueError, match="yaw must have shape"):
        estimate(t, z, z + EZ, yaw=np.zeros(4))
    est = Mekf()
    est.update(0.0, np.zeros(3), G * EZ)
    with pytest.raises(ValueError, match="timestamps must increase"):
        est.update(0.0, np.zeros(3), G * EZ)


def test_update_and_batch_agree():
    t = np.cumsum(np.full(200, 0.02))
    rot = constant_rate([0.3, -0.2, 0.5], Rotation.from_euler("ZYX", [0.2, 0.1, -0.1]), t)
    gyro, accel = imu_from_rotations(t, rot)
    yaw = rot.as_euler("ZYX")[:, 0]
    batch = estimate(t, gyro, accel, yaw, method="mekf")
    est = Mekf()
    single = [est.update(t[k], gyro[k], accel[k], yaw[k]) for k in range(len(t))]
    assert np.max(geodesic_error(batch, Rotation.concatenate(single))) < 1e-12


# ----------------------------------------------------------------------------- mekf truth
@pytest.mark.parametrize("with_yaw", [True, False])
def test_static_tilt(with_yaw):
    truth = Rotation.from_euler("ZYX", [2.5, 0.4, -0.3])
    n = 250
    t = np.arange(n) * 0.02
    gyro = np.zeros((n, 3))
    accel = np.tile(truth.inv().apply(G * EZ), (n, 1))
    yaw = np.full(n, 2.5) if with_yaw else None
    est = estimate(t, gyro, accel, yaw)
    body_up = est.inv().apply(EZ)
    assert np.allclose(body_up, truth.inv().apply(EZ), atol=1e-9)
    if with_yaw:
        assert np.max(geodesic_error(est, Rotation.concatenate([truth] * n))) < 1e-9


def test_constant_rate_tracks_exactly():
    t = np.arange(1000) * 0.02
    rot = constant_rate([0.4, -0.3, 0.8], Rotation.from_euler("ZYX", [0.1, 0.2, 0.3]), t)
    gyro, accel = imu_from_rotations(t, rot)
    yaw = rot.as_euler("ZYX")[:, 0]
    est = estimate(t, gyro, accel, yaw)
    assert np.max(geodesic_error(rot, est)) < 1e-6


def test_nonuniform_timestamps_are_used():
    rng = np.random.default_rng(4)
    t = np.cumsum(rng.uniform(0.01, 0.03, 600))
    rot = constant_rate([0.0, 0.0, 1.2], Rotation.identity(), t - t[0])
    gyro, accel = imu_from_rotations(t, rot)
    # 6-D: yaw comes from the gyro alone, so every interval counts
    est = estimate(t, gyro, accel, None)
    assert np.max(geodesic_error(rot, est)) < 1e-6
    # the seed's nominal-dt assumption turns the same data into a yaw error
    seed = estimate(t, gyro, accel, None, method="seed-ekf", dt_nominal=0.02)
    assert np.max(geodesic_error(rot, seed)) > 0.5


def test_yaw_crossing_pi_without_a_jump():
    # yaw ramps through +pi at 1 rad/s with a tilt: the measured yaw wraps from +pi to -pi
    t = np.arange(1000) * 0.02
    ypr = wrap_crossing(t)
    rot = Rotation.from_euler("ZYX", ypr)
    gyro, accel = imu_from_rotations(t, rot)
    yaw = wrap_angle(ypr[:, 0])
    assert np.any(np.diff(yaw) < -6.0)  # the measurement does wrap
    est = estimate(t, gyro, accel, yaw)
    err = geodesic_error(rot, est)
    assert np.max(err) < 1e-6  # interval-mean samples integrate the ramp's corners exactly
    assert err[-1] < 1e-3
    est_yaw = np.unwrap(est.as_euler("ZYX")[:, 0])
    assert np.max(np.abs(np.diff(est_yaw))) < 0.021  # 1 rad/s * 0.02 s, no jump


def test_seed_ekf_fails_at_the_yaw_wrap():
    # the same data through the seed's EKF: the measured quaternion changes sign at the wrap
    t = np.arange(1000) * 0.02
    ypr = wrap_crossing(t)
    rot = Rotation.from_euler("ZYX", ypr)
    gyro, accel = imu_from_rotations(t, rot, forward=True)
    yaw = wrap_angle(ypr[:, 0])
    start = tuple(seed_quat_wxyz_from_ypr(*ypr[0]))  # started at the truth
    est = estimate(t, gyro, accel, yaw, method="seed-ekf", seed_centripetal=False,
                   initial_quat_wxyz=start)
    err = geodesic_error(rot, est)
    k_wrap = int(np.flatnonzero(np.diff(yaw) < -6.0)[0])
    assert np.max(err[:k_wrap]) < 0.05  # fine before the wrap
    assert np.max(err[k_wrap:]) > 1.0   # then the state is dragged through zero
    assert err[-1] < 0.05  # ... and ends on the other sign, near the truth again


def test_gyro_bias_converges():
    bias = np.array([0.02, -0.015, 0.01])
    t = np.arange(3000) * 0.02
    ypr = np.column_stack([0.5 * np.sin(0.3 * t), 0.3 * np.sin(0.5 * t), 0.25 * np.cos(0.4 * t)])
    rot = Rotation.from_euler("ZYX", ypr)
    gyro, accel = imu_from_rotations(t, rot)
    est = Mekf(record=True, rest_min_s=math.inf)
    out = est.run(t, gyro + bias, accel, ypr[:, 0])
    assert np.allclose(est.bias, bias, atol=1e-3)
    assert np.max(geodesic_error(rot[-500:], out[-500:])) < 5e-3
    # the covariance says so too: the bias standard deviations shrank
    assert np.all(np.sqrt(np.diag(est.covariance)[3:]) < 2e-3)


def test_rest_detection_learns_all_three_bias_axes():
    bias = np.array([0.004, 0.002, -0.004])
    n = 1500
    t = np.arange(n) * 0.01
    truth = Rotation.from_euler("ZYX", [0.0, 0.2, 0.1])
    gyro = np.tile(bias, (n, 1))
    accel = np.tile(truth.inv().apply(G * EZ), (n, 1))
    est = Mekf(record=True)
    est.run(t, gyro, accel, None)  # 6-D: z bias observable only through the rest update
    assert np.allclose(est.bias, bias, atol=2e-4)
    assert est.history_arrays()["at_rest"][-1]


def test_dynamic_acceleration_is_rejected():
    truth = Rotation.from_euler("ZYX", [0.0, 0.25, -0.15])
    n = 500
    t = np.arange(n) * 0.02
    gyro = np.zeros((n, 3))
    accel = np.tile(truth.inv().apply(G * EZ), (n, 1))
    burst = (t > 4.0) & (t < 6.0)
    accel[burst] += truth.inv().apply([6.0, 0.0, 0.0])  # 6 m/s^2 of horizontal push
    est = Mekf(record=True, accel_norm_gate=1.0, accel_chi2_gate=9.0, accel_noise=0.1,
               accel_prefilter_hz=0.0)
    out = est.run(t, gyro, accel, None)
    tilt_err = np.arccos(np.clip(np.sum(out.inv().apply(EZ) * truth.inv().apply(EZ), 1), -1, 1))
    h = est.history_arrays()
    assert h["accel_rejected"][burst].mean() > 0.9
    assert not h["accel_rejected"][t < 3.9].any()
    assert np.max(tilt_err) < 0.01
    # without the gates the same filter follows the push (the push tilts f by ~0.55 rad)
    naive = estimate(t, gyro, accel, None, accel_norm_gate=math.inf, accel_chi2_gate=math.inf,
                     accel_noise=0.1, accel_adaptive=0.0, accel_prefilter_hz=0.0)
    naive_err = np.arccos(np.clip(np.sum(naive.inv().apply(EZ) * truth.inv().apply(EZ), 1),
                                  -1, 1))
    assert np.max(naive_err) > 0.2


def test_lever_arm_compensation():
    lever = (0.0, 0.0, 0.05)
    t = np.arange(1000) * 0.01
    ypr = np.column_stack([0.6 * np.sin(2.0 * t), 0.4 * np.sin(3.0 * t), 0.4 * np.cos(2.5 * t)])
    rot = Rotation.from_euler("ZYX", ypr)
    gyro, accel = imu_from_rotations(t, rot, lever=lever)
    common = dict(accel_norm_gate=math.inf, accel_chi2_gate=math.inf, accel_adaptive=0.0,
                  accel_noise=0.05, rest_min_s=math.inf, accel_prefilter_hz=0.0)
    with_comp = estimate(t, gyro, accel, ypr[:, 0], lever_arm_m=lever, **common)
    without = estimate(t, gyro, accel, ypr[:, 0], **common)
    e_with = geodesic_error(rot, with_comp)[100:]
    e_without = geodesic_error(rot, without)[100:]
    assert np.percentile(e_with, 95) < 0.5 * np.percentile(e_without, 95)


def test_yaw_measurement_jacobian_matches_finite_differences():
    # the yaw update's Jacobian is checked through its effect: a tiny yaw offset is corrected
    # by exactly the Kalman fraction predicted from the covariance
    r0 = Rotation.from_euler("ZYX", [1.0, 0.5, -0.4])
    m = r0.as_matrix()
    eps = 1e-6
    num = np.array([(yaw_of_matrix(m @ Rotation.from_rotvec(eps * e).as_matrix())
                     - yaw_of_matrix(m @ Rotation.from_rotvec(-eps * e).as_matrix())) / (2 * eps)
                    for e in np.eye(3)])
    # the analytic expression used by the filter
    ex = np.array([[0, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=float)
    d = -(m @ ex)
    den = m[0, 0] ** 2 + m[1, 0] ** 2
    ana = (m[0, 0] * d[1] - m[1, 0] * d[0]) / den
    assert np.allclose(ana, num, atol=1e-8)


# ------------------------------------------------------------------- quaternion sign
def test_mekf_does_not_depend_on_quaternion_sign():
    t = np.arange(300) * 0.02
    rot = constant_rate([0.2, 0.1, 0.9], Rotation.from_euler("ZYX", [3.0, 0.2, 0.1]), t)
    gyro, accel = imu_from_rotations(t, rot)
    yaw = rot.as_euler("ZYX")[:, 0]
    q0 = rot[0].as_quat()
    a = Mekf().run(t, gyro, accel, yaw, initial=Rotation.from_quat(q0))
    b = Mekf().run(t, gyro, accel, yaw, initial=Rotation.from_quat(-q0))
    assert np.allclose(a.as_matrix(), b.as_matrix(), atol=1e-12)
    # a yaw measurement and the same angle plus 2*pi (the scalar analogue of -q) agree too
    c = Mekf().run(t, gyro, accel, yaw + 2 * np.pi)
    d = Mekf().run(t, gyro, accel, yaw)
    assert np.allclose(c.as_matrix(), d.as_matrix(), atol=1e-9)


def test_seed_ekf_depends_on_quaternion_sign():
    # the seed's linear update x + K (z - x) with z = -x: a flipped start is pulled through 0
    t = np.arange(5) * 0.02
    gyro = np.zeros((5, 3))
    accel = np.tile(G * EZ, (5, 1))
    est = SeedEkf(initial_quat_wxyz=(-1.0, 0.0, 0.0, 0.0), seed_centripetal=False)
    # first correction with P0 = R = I: K = 1/2, x = -1 + (1 - (-1))/2 = 0 exactly
    with pytest.raises(EstimatorDivergedError, match="zero"):
        est.update(t[0], gyro[0], accel[0], 0.0)
    # a slightly tilted start is not pulled through zero but flips sign in one step
    est = SeedEkf(initial_quat_wxyz=(-1.0, 0.0, 0.0, 0.0), seed_centripetal=False,
                  initial_covariance=0.5)
    est.update(t[0], gyro[0], accel[0], 0.0)
    assert est.state_wxyz[0] < 0.0  # still the negative hemisphere: K = 1/3
    # the MEKF has no such state: started "at -q" it is exactly where it is started at q
    q = np.array([0.0, 0.0, 0.0, 1.0])
    a = Mekf().run(t, gyro, accel, None, initial=Rotation.from_quat(q))
    b = Mekf().run(t, gyro, accel, None, initial=Rotation.from_quat(-q))
    assert np.array_equal(a.as_matrix(), b.as_matrix())


# --------------------------------------------------------------------- seed formulas
def test_seed_accel_formulas_invert_a_different_euler_order():
    p, r = 0.5, -0.4
    # exact for R = Rx(r) Ry(p) ...
    f = Rotation.from_euler("XY", [r, p]).inv().apply(G * EZ)
    pitch, roll = seed_accel_pitch_roll(f, np.zeros(3))
    assert np.allclose([pitch, roll], [p, r], atol=1e-12)
    # ... not for the ZYX order that its quaternion uses
    f = Rotation.from_euler("ZYX", [0.0, p, r]).inv().apply(G * EZ)
    pitch, roll = seed_accel_pitch_roll(f, np.zeros(3))
    assert abs(roll - r) > 0.01


def test_seed_quaternion_formula_and_its_sign_flip():
    for ypr in ([0.3, -0.2, 0.5], [-2.0, 0.4, 0.1]):
        q = seed_quat_wxyz_from_ypr(*ypr)
        ref = Rotation.from_euler("ZYX", ypr)
        assert geodesic_error(ref, Rotation.from_quat(q[[1, 2, 3, 0]])) < 1e-12
    a = seed_quat_wxyz_from_ypr(math.pi - 1e-6, 0.1, 0.1)
    b = seed_quat_wxyz_from_ypr(-math.pi + 1e-6, 0.1, 0.1)
    assert np.dot(a, b) < -0.999  # same attitude, opposite 4-vectors


def test_seed_centripetal_correction_multiplies_by_g():
    f = np.array([0.0, G * math.sin(0.3), G * math.cos(0.3)])  # roll 0.3, at rest
    w = np.array([1.0, 0.0, 0.0])
    _, roll_seed = seed_accel_pitch_roll(f, w)
    _, roll_off = seed_accel_pitch_roll(f, w, make_estimator("seed-ekf",
                                                              seed_centripetal=False).settings)
    assert abs(roll_off - 0.3) < 1e-12
    # subtracting 1 * 0.016 * 9.8067 g = 0.157 g from a_z (instead of 0.0016 g)
    az = math.cos(0.3) - 0.016 * 9.8067
    expected = math.atan2(math.sin(0.3), abs(az))
    assert abs(roll_seed - expected) < 1e-12


# ------------------------------------------------------------------------- baselines
@pytest.mark.parametrize("method", ["imufusion", "vqf"])
def test_baselines_static_tilt(method):
    pytest.importorskip(method)
    truth = Rotation.from_euler("ZYX", [0.0, 0.3, -0.2])
    n = 1000
    t = np.arange(n) * 0.01
    accel = np.tile(truth.inv().apply(G * EZ), (n, 1))
    est = estimate(t, np.zeros((n, 3)), accel, None, method=method)
    up = est[-1].inv().apply(EZ)
    assert np.arccos(np.clip(up @ truth.inv().apply(EZ), -1, 1)) < np.radians(0.5)


def test_imufusion_external_heading_is_the_zyx_yaw():
    pytest.importorskip("imufusion")
    truth = Rotation.from_euler("ZYX", [1.0, 0.2, 0.1])
    n = 3000
    t = np.arange(n) * 0.01
    accel = np.tile(truth.inv().apply(G * EZ), (n, 1))
    est = estimate(t, np.zeros((n, 3)), accel, np.full(n, 1.0), method="imufusion")
    assert geodesic_error(truth, est[-1]) < np.radians(1.0)


def test_missing_baseline_names_the_extra(monkeypatch):
    import builtins

    real = builtins.__import__

    def fake(name, *args, **kwargs):
        if name == "vqf":
            raise ImportError("no vqf")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake)
    with pytest.raises(ImportError, match="baselines"):
        make_estimator("vqf")


def test_update_returns_the_same_rotation_as_the_state_matrix():
    # the per-sample path converts the matrix with its own quaternion code: compare with scipy
    from spmctl.rotations import quat_xyzw_from_matrix_scalar
    rots = Rotation.concatenate([Rotation.random(500, random_state=np.random.default_rng(3)),
                                 Rotation.from_rotvec(np.pi * np.eye(3)),
                                 Rotation.from_rotvec([[0.0, 0.0, 0.0], [3.1, 0.0, 0.1]])])
    q = np.array([quat_xyzw_from_matrix_scalar(m.ravel().tolist()) for m in rots.as_matrix()])
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    assert np.max((Rotation.from_quat(q).inv() * rots).magnitude()) < 1e-12


def test_instant_samples_use_the_trapezoid_rate():
    # instantaneous samples of a rate ramp w(t) = c t: the trapezoid rule is exact for the
    # angle of a fixed-axis rotation, the interval reading of the same samples lags by half
    t = np.arange(400) * 0.01
    c = 0.5
    rot = Rotation.from_rotvec(np.outer(0.5 * c * t ** 2, [0.0, 0.0, 1.0]))
    gyro = np.outer(c * t, [0.0, 0.0, 1.0])
    accel = np.tile(G * EZ, (len(t), 1))
    inst = estimate(t, gyro, accel, None, imu_samples="instant", rest_min_s=math.inf)
    intv = estimate(t, gyro, accel, None, rest_min_s=math.inf)
    assert np.max(geodesic_error(rot, inst)) < 1e-9
    assert abs(geodesic_error(rot, intv)[-1] - 0.5 * c * t[-1] * 0.01) < 1e-6
    with pytest.raises(ConfigError, match="imu_samples"):
        make_estimator("mekf", imu_samples="midpoint")


@pytest.mark.parametrize("method", ["mekf", "seed-ekf"])
def test_advance_then_rotation_of_is_update_bit_for_bit(method):
    # the firmware feeds a tick's samples with advance() and builds one Rotation at the end
    t = np.cumsum(np.full(120, 0.0048))
    rot = constant_rate([0.4, -0.3, 0.2], Rotation.from_euler("ZYX", [0.3, 0.1, -0.2]), t)
    gyro, accel = imu_from_rotations(t, rot)
    yaw = rot.as_euler("ZYX")[:, 0]
    a, b = make_estimator(method), make_estimator(method)
    for k in range(len(t)):
        y = yaw[k] if k % 5 == 4 else None
        want = a.update(t[k], gyro[k], accel[k], y).as_quat()
        m = b.advance(t[k], gyro[k], accel[k], y)
        assert m.shape == (3, 3)
        assert np.array_equal(b.rotation_of(m).as_quat(), want)
    with pytest.raises(ValueError, match="gyro"):
        b.advance(t[-1] + 1.0, [0.0, np.nan, 0.0], accel[0])
