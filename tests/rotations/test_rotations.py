"""The rotations package against scipy's Rotation and finite differences; scalar fast paths
against their batch forms; validators name the shape they got."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from spmctl import rotations as R

RNG = np.random.default_rng(7)
ROTVECS = np.concatenate([RNG.normal(size=(200, 3)), 1e-7 * RNG.normal(size=(20, 3)),
                          np.zeros((1, 3)), [[math.pi - 1e-9, 0.0, 0.0]]])
ROTS = Rotation.from_rotvec(ROTVECS)


def test_exp_matches_scipy_and_the_scalar_path_matches_the_batch():
    m = R.matrix_from_rotvec(ROTVECS)
    np.testing.assert_allclose(m, ROTS.as_matrix(), atol=1e-14)
    for v, mk in zip(ROTVECS, m):
        np.testing.assert_allclose(np.reshape(R.matrix_from_rotvec_scalar(*v), (3, 3)), mk,
                                   atol=1e-15)
    np.testing.assert_allclose(R.matrix_from_rotvec(ROTVECS[0]), m[0], atol=1e-15)


def test_log_inverts_exp():
    v = ROTVECS[np.linalg.norm(ROTVECS, axis=1) < math.pi - 1e-6]
    np.testing.assert_allclose(R.rotvec_from_matrix(R.matrix_from_rotvec(v)), v, atol=1e-12)


def test_quaternions_from_matrices_match_scipy_up_to_sign():
    m = ROTS.as_matrix()
    q = R.quat_xyzw_from_matrix(m)
    assert (ROTS.inv() * Rotation.from_quat(q)).magnitude().max() < 1e-12
    qs = np.array([R.quat_xyzw_from_matrix_scalar(mk.ravel().tolist()) for mk in m])
    np.testing.assert_allclose(np.abs(np.sum(qs * q, axis=1)), 1.0, atol=1e-14)
    np.testing.assert_allclose(R.matrix_from_quat_xyzw(q), m, atol=1e-14)


def test_hat_is_the_cross_product():
    a, b = RNG.normal(size=(2, 50, 3))
    np.testing.assert_allclose(np.einsum("nij,nj->ni", R.hat(a), b), np.cross(a, b), atol=1e-14)
    np.testing.assert_allclose(R.hat(a[0]) @ b[0], np.cross(a[0], b[0]), atol=1e-14)


@pytest.mark.parametrize("scale", [1e-6, 0.3, 2.5])
def test_left_jacobian_by_finite_differences(scale):
    v = scale * RNG.normal(size=3)
    h = 1e-6
    jl = R.left_jacobian(v)
    m0 = R.matrix_from_rotvec(v)
    for k in range(3):
        d = np.zeros(3)
        d[k] = h
        # exp(v + d) exp(v)^-1 = exp(J_l d)
        num = R.rotvec_from_matrix(R.matrix_from_rotvec(v + d) @ m0.T)[0] / h
        np.testing.assert_allclose(num, jl[:, k], atol=1e-6)
    np.testing.assert_allclose(R.left_jacobian_inv(v) @ jl, np.eye(3), atol=1e-9)


def test_nearest_rotation_recovers_a_perturbed_one():
    m = ROTS.as_matrix()[0]
    np.testing.assert_allclose(R.matrix_nearest(m + 1e-9 * RNG.normal(size=(3, 3))), m,
                               atol=1e-8)


def test_ypr_round_trip_and_rates_against_finite_differences():
    ypr = np.array([0.3, -0.2, 0.1])
    rate = np.array([0.5, -0.4, 0.2])
    rot = R.rotation_from_ypr(ypr)
    np.testing.assert_allclose(R.ypr_from_rotation(rot), ypr, atol=1e-14)
    h = 1e-6
    dr = R.rotation_from_ypr(ypr + h * rate) * rot.inv()  # base-frame increment
    np.testing.assert_allclose(R.omega_from_ypr_rate(ypr, rate), dr.as_rotvec() / h, atol=1e-6)
    np.testing.assert_allclose(R.ypr_rate_from_omega(ypr, R.omega_from_ypr_rate(ypr, rate)),
                               rate, atol=1e-12)
    assert R.yaw_from_matrix(rot.as_matrix()) == pytest.approx(0.3, abs=1e-14)


def test_attitude_from_gravity_reads_back_the_specific_force():
    rot = Rotation.from_euler("ZYX", [0.7, 0.2, -0.3])
    accel = rot.inv().apply([0.0, 0.0, 9.81])
    np.testing.assert_allclose(R.matrix_from_accel_yaw(accel, 0.7), rot.as_matrix(), atol=1e-12)


def test_yaw_tilt_and_wrapping():
    rot = R.rotation_from_yaw_tilt(0.4, 1.0, 0.2)
    assert R.tilt_angle(rot) == pytest.approx(0.2, abs=1e-12)
    a = np.linspace(-10, 10, 101)
    w = R.wrap_angle(a)
    assert np.all((w >= -math.pi) & (w < math.pi))
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)
    assert all(R.wrap_angle_scalar(x) == pytest.approx(y, abs=1e-15) for x, y in zip(a, w))


@pytest.mark.parametrize("check, bad, shape", [
    (R.check_ypr, np.zeros((2, 4)), "(2, 4)"),
    (R.check_rotvec, np.zeros(2), "(2,)"),
    (R.check_quat_xyzw, np.zeros((3, 3)), "(3, 3)"),
    (R.check_matrix, np.zeros((3, 4)), "(3, 4)"),
])
def test_validators_name_the_shape_they_got(check, bad, shape):
    with pytest.raises(ValueError, match=re_escape(shape)):
        check(bad)


def re_escape(text):
    import re
    return re.escape(text)


def test_validators_return_the_checked_array():
    np.testing.assert_array_equal(R.check_ypr([1, 2, 3]), [1.0, 2.0, 3.0])
    m = R.check_matrix(ROTS.as_matrix()[:3])
    assert m.shape == (3, 3, 3)
    with pytest.raises(ValueError, match="not a rotation"):
        R.check_matrix(2 * np.eye(3))
    with pytest.raises(ValueError, match="norm"):
        R.check_quat_xyzw([0, 0, 0, 2.0])


def test_scalar_first_quaternions_give_the_same_matrix():
    q = R.quat_xyzw_from_matrix(ROTS.as_matrix()[:20])
    for qk, mk in zip(q, ROTS.as_matrix()[:20]):
        wxyz = 3.0 * np.array([qk[3], qk[0], qk[1], qk[2]])  # not normalised on purpose
        np.testing.assert_allclose(R.matrix_from_quat_wxyz_scalar(wxyz), mk, atol=1e-14)


def test_the_scalar_newton_step_solves_and_rotates():
    j = RNG.normal(size=(3, 3))
    r = RNG.normal(size=3)
    m = ROTS.as_matrix()[5]
    delta = np.linalg.solve(j, -r)
    m_new, th2 = R.newton_update_scalar(j.tolist(), r.tolist(), float(np.linalg.det(j)),
                                        m.ravel().tolist(), max_step=10.0)
    np.testing.assert_allclose(np.reshape(m_new, (3, 3)), R.matrix_from_rotvec(delta) @ m,
                               atol=1e-12)
    assert th2 == pytest.approx(float(delta @ delta))
    _, capped = R.newton_update_scalar(j.tolist(), r.tolist(), float(np.linalg.det(j)),
                                       m.ravel().tolist(), max_step=1e-3)
    assert capped == pytest.approx(1e-6)
