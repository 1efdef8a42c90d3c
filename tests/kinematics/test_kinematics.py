"""Kinematics of the coaxial SPM against independent truth.

Truth used here: the loop-closure constraints themselves (angles between joint axes), finite
differences, the analytic textbook geometry, round trips, and the yaw-decoupling symmetry.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from spmctl import CoaxialSPM, GeometryError, KinematicsError, UnreachableError
from spmctl.rotations import rotation_from_yaw_tilt as tilt_rotation

DEVICE = CoaxialSPM.device()
TEXTBOOK = CoaxialSPM.textbook()
GEOMETRIES = {"device": DEVICE, "textbook": TEXTBOOK}
U = np.array([0.0, 0.0, -1.0])


def pose(yaw, azimuth, tilt) -> Rotation:
    return tilt_rotation(np.array(yaw), np.array(azimuth), np.array(tilt))


poses_40 = st.tuples(
    st.floats(-math.pi, math.pi),
    st.floats(0.0, 2 * math.pi),
    st.floats(0.0, math.radians(40.0)),
).map(lambda x: pose(*x))


def random_poses(n, max_tilt_deg=40.0, seed=0):
    rng = np.random.default_rng(seed)
    return tilt_rotation(rng.uniform(-np.pi, np.pi, n), rng.uniform(0, 2 * np.pi, n),
                         np.radians(max_tilt_deg) * np.sqrt(rng.uniform(0, 1, n)))


def angle(a, b):
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


# --------------------------------------------------------------------- geometry
def test_named_geometries():
    assert DEVICE.link_angles == pytest.approx(tuple(np.radians([50, 75, 100])))
    assert TEXTBOOK.link_angles == pytest.approx(tuple(np.radians([45, 90, 90])))


@pytest.mark.parametrize("bad, name", [
    ((0.0, 75.0, 100.0), "alpha1"), ((50.0, 180.0, 100.0), "alpha2"),
    ((50.0, 75.0, -5.0), "beta"), ((float("nan"), 75.0, 100.0), "alpha1"),
    ((50.0, float("inf"), 100.0), "alpha2"), ((50.0, 170.0, 100.0), "alpha2"),
])
def test_bad_geometry_names_the_parameter(bad, name):
    with pytest.raises(GeometryError, match=name):
        CoaxialSPM.from_degrees(*bad)


def test_bad_geometry_type():
    with pytest.raises(GeometryError, match="beta"):
        CoaxialSPM(0.8, 1.3, "wide")  # type: ignore[arg-type]
    assert issubclass(GeometryError, ValueError)


def test_actuator_origin():
    assert TEXTBOOK.actuator_origin == pytest.approx(0.0, abs=1e-15)
    # FACTS.md: -11.25° on every actuator for the device geometry
    assert math.degrees(DEVICE.actuator_origin) == pytest.approx(-11.25, abs=0.01)
    np.testing.assert_allclose(DEVICE.ipk(Rotation.identity()), DEVICE.actuator_origin)


# --------------------------------------------------------------------- inverse position
@pytest.mark.parametrize("name", GEOMETRIES)
@settings(max_examples=150, deadline=None)
@given(rot=poses_40)
def test_ipk_closes_every_loop(name, rot):
    spm = GEOMETRIES[name]
    theta = spm.ipk(rot)
    assert np.all(np.isfinite(theta)) and np.all(np.abs(theta) <= math.pi)
    w = spm.intermediate_axes(theta)
    v = spm.platform_axes(rot)
    n = rot.apply([0.0, 0.0, 1.0])
    np.testing.assert_allclose(angle(U, w), spm.alpha1, atol=1e-12)
    np.testing.assert_allclose(angle(w, v), spm.alpha2, atol=1e-12)
    np.testing.assert_allclose(angle(np.broadcast_to(n, v.shape), v), spm.beta, atol=1e-12)


def test_ipk_well_conditioned_at_textbook_home():
    # Near the textbook home pose the textbook quadratic formula loses half the digits (its
    # error there is ~sqrt(eps) ~ 1e-8 rad); the actuator response to a tiny rotation must stay
    # linear to full absolute precision.
    for eps in (1e-6, 1e-9, 1e-12):
        for axis in np.eye(3):
            rot = Rotation.from_rotvec(eps * axis)
            expected = TEXTBOOK.jacobian(Rotation.identity()) @ (eps * axis)
            got = TEXTBOOK.ipk(rot)
            np.testing.assert_allclose(got, expected, rtol=0, atol=1e-14 + 1e-6 * eps)


def test_unreachable_raises_with_limb_and_never_nan():
    rot = pose(0.0, math.radians(30.0), math.radians(50.0))
    with pytest.raises(UnreachableError) as info:
        DEVICE.ipk(rot)
    assert info.value.limb == 1 and "limb 1" in str(info.value)
    assert isinstance(info.value, ValueError)
    with pytest.raises(UnreachableError):
        DEVICE.jacobian(rot)
    assert not DEVICE.is_reachable(rot)
    batch = Rotation.concatenate([Rotation.identity(), rot])
    with pytest.raises(UnreachableError, match="pose 1"):
        DEVICE.ipk(batch)
    np.testing.assert_array_equal(DEVICE.is_reachable(batch), [True, False])


def test_ipk_reference_follows_full_turns():
    rot = Rotation.from_euler("z", 3.0)
    near = DEVICE.ipk(rot) + 4 * math.pi
    np.testing.assert_allclose(DEVICE.ipk(rot, reference=near), near, atol=1e-12)


# --------------------------------------------------------------------- velocity
@pytest.mark.parametrize("name", GEOMETRIES)
def test_jacobian_matches_finite_differences(name):
    spm = GEOMETRIES[name]
    h = 1e-6
    for rot in random_poses(20, seed=3):
        jac = spm.jacobian(rot)
        fd = np.empty((3, 3))
        for k in range(3):
            d = np.zeros(3)
            d[k] = h
            # fixed-frame perturbation R <- exp(delta^) R
            plus = spm.ipk(Rotation.from_rotvec(d) * rot)
            minus = spm.ipk(Rotation.from_rotvec(-d) * rot)
            fd[:, k] = (plus - minus) / (2 * h)
        np.testing.assert_allclose(jac, fd, atol=1e-7)


def test_jacobian_inverse_and_condition():
    rot = random_poses(1, seed=5)[0]
    omega = np.array([0.3, -0.2, 0.5])
    rates = DEVICE.actuator_rates(rot, omega)
    np.testing.assert_allclose(DEVICE.angular_velocity(rot, rates), omega, atol=1e-12)
    cond = DEVICE.condition_number(rot)
    s = np.linalg.svd(DEVICE.jacobian(rot), compute_uv=False)
    assert cond == pytest.approx(s[0] / s[-1])
    # pure yaw is the same for every actuator: theta_dot = -omega_z on all three
    np.testing.assert_allclose(DEVICE.actuator_rates(Rotation.identity(), [0, 0, 1.0]),
                               [-1.0, -1.0, -1.0], atol=1e-12)


# --------------------------------------------------------------------- yaw decoupling
@settings(max_examples=60, deadline=None)
@given(rot=poses_40, c=st.floats(-math.pi, math.pi))
def test_yaw_decoupling(rot, c):
    theta = DEVICE.ipk(rot)
    turned = Rotation.from_euler("z", c) * rot
    shifted = DEVICE.yaw_shift(theta, c)
    diff = (DEVICE.ipk(turned) - shifted + math.pi) % (2 * math.pi) - math.pi
    np.testing.assert_allclose(diff, 0.0, atol=1e-10)
    assert (DEVICE.fpk(shifted).inv() * turned).magnitude() < 1e-9


# --------------------------------------------------------------------- forward position
@pytest.mark.parametrize("name", GEOMETRIES)
@settings(max_examples=150, deadline=None)
@given(rot=poses_40)
def test_fpk_round_trip_without_guess(name, rot):
    spm = GEOMETRIES[name]
    got = spm.fpk(spm.ipk(rot))
    assert (got.inv() * rot).magnitude() < 1e-9


@settings(max_examples=100, deadline=None)
@given(rot=poses_40, guess_err=st.tuples(*[st.floats(-0.05, 0.05)] * 3))
def test_fpk_round_trip_warm(rot, guess_err):
    guess = Rotation.from_rotvec(guess_err) * rot
    got = DEVICE.fpk(DEVICE.ipk(rot), guess=guess)
    assert (got.inv() * rot).magnitude() < 1e-9


@settings(max_examples=100, deadline=None)
@given(offsets=st.tuples(*[st.floats(-0.5, 0.5)] * 3), shift=st.floats(-10.0, 10.0))
def test_ipk_of_fpk_reproduces_actuators(offsets, shift):
    theta = DEVICE.actuator_origin + np.array(offsets) + shift
    try:
        rot = DEVICE.fpk(theta)
    except KinematicsError:
        # then no mode the device can be in exists: the exhaustive solve must agree
        all_modes = DEVICE.fpk_all(theta)
        for r in all_modes:
            assert not DEVICE.device_mode(r.as_matrix()[None], theta[None])[0]
        return
    back = DEVICE.ipk(rot)
    diff = (back - theta + math.pi) % (2 * math.pi) - math.pi
    np.testing.assert_allclose(diff, 0.0, atol=1e-10)
    assert rot.apply([0, 0, 1.0])[2] > 0  # platform up


def test_fpk_ignores_a_wrong_guess():
    rot = random_poses(1, seed=11)[0]
    theta = DEVICE.ipk(rot)
    upside_down = Rotation.from_euler("x", math.pi) * rot
    far = Rotation.from_euler("ZYX", [2.0, 0.7, -0.6])
    for guess in (upside_down, far):
        assert (DEVICE.fpk(theta, guess=guess).inv() * rot).magnitude() < 1e-9


def test_fpk_all_holds_every_mode_and_only_rotations():
    rots = random_poses(10, seed=7)
    for rot in rots:
        theta = DEVICE.ipk(rot)
        modes = DEVICE.fpk_all(theta)
        assert 1 <= len(modes) <= 8
        m = modes.as_matrix()
        np.testing.assert_allclose(np.linalg.det(m), 1.0, atol=1e-12)
        v = np.einsum("nij,kj->nki", m, DEVICE.v_home)
        w = DEVICE.intermediate_axes(theta)
        np.testing.assert_allclose(np.einsum("ki,nki->nk", w, v), math.cos(DEVICE.alpha2),
                                   atol=1e-12)
        dist = (modes.inv() * rot).magnitude()
        assert np.sum(dist < 1e-9) == 1
        # the others are genuinely different poses (other working or assembly modes)
        device = DEVICE.device_mode(m, np.broadcast_to(theta, (len(m), 3)))
        assert device.sum() == 1 and dist[device][0] < 1e-9


def test_fpk_batch_equals_single_and_raises_on_no_pose():
    rots = random_poses(25, seed=2)
    theta = DEVICE.ipk(rots)
    batch = DEVICE.fpk(theta)
    for k in range(len(theta)):
        assert (DEVICE.fpk(theta[k]).inv() * batch[k]).magnitude() < 1e-12
    np.testing.assert_allclose(DEVICE.ipk(rots), np.stack([DEVICE.ipk(r) for r in rots]))
    np.testing.assert_allclose(DEVICE.jacobian(rots), np.stack([DEVICE.jacobian(r) for r in rots]))
    crossed = np.array([DEVICE.actuator_origin, DEVICE.actuator_origin + 2.4,
                        DEVICE.actuator_origin - 2.4])
    with pytest.raises(KinematicsError, match="no platform pose"):
        DEVICE.fpk(crossed)
    with pytest.raises(KinematicsError, match="actuator set 1"):
        DEVICE.fpk(np.stack([theta[0], crossed]))
    with pytest.raises(ValueError, match="shape"):
        DEVICE.fpk(np.zeros(4))
    with pytest.raises(ValueError, match="NaN"):
        DEVICE.fpk([0.0, float("nan"), 0.0])


def test_fpk_beyond_40_degrees():
    rots = random_poses(400, max_tilt_deg=60.0, seed=9)
    rots = rots[DEVICE.is_reachable(rots)]
    got = DEVICE.fpk(DEVICE.ipk(rots))
    assert np.max((got.inv() * rots).magnitude()) < 1e-9


def test_ipk_if_reachable_is_is_reachable_and_ipk_in_one():
    rng = np.random.default_rng(12)
    rots = Rotation.from_euler("ZYX", np.column_stack([rng.uniform(-3, 3, 300),
                                                       rng.uniform(-1.2, 1.2, 300),
                                                       rng.uniform(-1.2, 1.2, 300)]))
    ref = np.array([0.3, -2.0, 2.5])
    n_out = 0
    for r in rots:
        got = DEVICE.ipk_if_reachable(r, reference=ref)
        if DEVICE.is_reachable(r):
            assert np.array_equal(got, DEVICE.ipk(r, reference=ref))
        else:
            assert got is None
            n_out += 1
    assert 0 < n_out < len(rots)  # both cases exercised
    inside = rots[DEVICE.is_reachable(rots)][:5]
    assert np.array_equal(DEVICE.ipk_if_reachable(inside), DEVICE.ipk(inside))
