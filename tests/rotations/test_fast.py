"""``rotations.fast`` against scipy's own constructors: the ``Rotation`` built through its
pickling state holds the same bits as ``Rotation.from_quat``'s, falls back to it where the
trick is off or the input is bad, and the scalar conversions agree with scipy to rounding."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from spmctl.rotations import fast
from spmctl.rotations.fast import (
    quat_from_rotvec_scalar,
    quat_from_ypr_scalar,
    rotation_from_quat_scalar,
    rotvec_from_quat_scalar,
)

_comp = st.floats(-1.0, 1.0, allow_nan=False, allow_subnormal=False)
_quat = st.tuples(_comp, _comp, _comp, _comp).filter(lambda q: sum(x * x for x in q) > 1e-6)
_angle = st.floats(-math.pi, math.pi, allow_nan=False)


def test_the_state_trick_is_on_for_this_scipy():
    assert fast._FAST  # else every call pays scipy's constructor (correct, but slow)


# at gimbal lock scipy warns on both sides alike; the angles are still compared bit for bit
@pytest.mark.filterwarnings("ignore:Gimbal lock detected:UserWarning")
@settings(max_examples=300, deadline=None)
@given(_quat, _quat)
def test_rotation_from_quat_scalar_is_from_quat_bit_for_bit(p, q):
    got, want = rotation_from_quat_scalar(p), Rotation.from_quat(p)
    other = Rotation.from_quat(q)
    assert type(got) is Rotation and got.single
    assert np.array_equal(got.as_quat(canonical=False), want.as_quat(canonical=False))
    assert np.array_equal(got.as_matrix(), want.as_matrix())
    assert np.array_equal(got.as_rotvec(), want.as_rotvec())
    assert np.array_equal(got.as_euler("ZYX"), want.as_euler("ZYX"))
    assert np.array_equal((got * other).as_quat(), (want * other).as_quat())
    assert np.array_equal((other * got.inv()).as_quat(), (other * want.inv()).as_quat())
    # the state is a copy: changing the input later changes nothing
    assert np.array_equal(Rotation.concatenate([got, other]).as_quat()[0], want.as_quat())


def test_fallback_is_the_public_constructor(monkeypatch):
    monkeypatch.setattr(fast, "_FAST", False)
    q = (0.3, -0.2, 0.1, 0.9)
    assert np.array_equal(rotation_from_quat_scalar(q).as_quat(), Rotation.from_quat(q).as_quat())


def test_a_failed_self_check_turns_the_trick_off(monkeypatch):
    def broken(q):
        raise TypeError("no such state")
    monkeypatch.setattr(fast, "_from_state", broken)
    assert fast._state_works() is False
    monkeypatch.setattr(fast, "_from_state", lambda q: Rotation.from_quat((0.0, 0.0, 0.0, 1.0)))
    assert fast._state_works() is False  # a wrong rotation is caught too


@pytest.mark.parametrize("q", [(0.0, 0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 1.0)])
def test_bad_quaternions_raise_as_scipy_does(q):
    with pytest.raises(ValueError):
        Rotation.from_quat(q)
    with pytest.raises(ValueError):
        rotation_from_quat_scalar(q)


@settings(max_examples=300, deadline=None)
@given(_quat)
def test_rotvec_from_quat_matches_scipy(q):
    rot = Rotation.from_quat(q)
    got = rotvec_from_quat_scalar(tuple(rot.as_quat(canonical=False)))
    if rot.magnitude() < math.pi - 1e-9:
        assert np.allclose(got, rot.as_rotvec(), rtol=0.0, atol=1e-12)
    else:  # a half turn: +-pi about the axis, the same rotation (scipy picks by its own sign)
        assert (Rotation.from_rotvec(got).inv() * rot).magnitude() < 1e-12


@settings(max_examples=300, deadline=None)
@given(st.tuples(_angle, _angle, _angle), st.floats(1e-9, 1.0))
def test_quat_from_rotvec_matches_scipy(v, scale):
    v = tuple(scale * x for x in v)  # small angles too (the series branch)
    got = quat_from_rotvec_scalar(*v)
    want = Rotation.from_rotvec(v).as_quat(canonical=False)
    assert np.allclose(got, want, rtol=0.0, atol=1e-15)
    assert math.isclose(sum(x * x for x in got), 1.0, abs_tol=1e-15)


@settings(max_examples=300, deadline=None)
@given(_angle, st.floats(-1.5, 1.5), _angle)
def test_quat_from_ypr_matches_scipy_sign_included(yaw, pitch, roll):
    got = quat_from_ypr_scalar(yaw, pitch, roll)
    want = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_quat(canonical=False)
    assert np.allclose(got, want, rtol=0.0, atol=1e-15)


@settings(max_examples=300, deadline=None)
@given(_angle, st.floats(-1.5, 1.5), _angle, st.tuples(_angle, _angle, _angle))
def test_yaw_and_ypr_rates_match_the_array_functions(yaw, pitch, roll, rate):
    from spmctl.rotations import omega_from_ypr_rate, rotation_from_ypr, ypr_from_rotation
    from spmctl.rotations.fast import omega_from_ypr_rate_scalar, yaw_from_quat_scalar
    rot = rotation_from_ypr([yaw, pitch, roll])
    got, want = yaw_from_quat_scalar(tuple(rot.as_quat(canonical=False))), ypr_from_rotation(rot)[0]
    assert -math.pi <= got < math.pi
    assert abs((got - want + math.pi) % (2 * math.pi) - math.pi) < 1e-12
    assert np.allclose(omega_from_ypr_rate_scalar((yaw, pitch, roll), rate),
                       omega_from_ypr_rate([yaw, pitch, roll], rate), rtol=0.0, atol=1e-14)


@settings(max_examples=200, deadline=None)
@given(_quat, _quat)
def test_quat_of_reads_what_as_quat_gives(p, q):
    from spmctl.rotations import quat_of
    assert fast._held is fast._held_state  # the fast path is on for this scipy
    a, b = Rotation.from_quat(p), rotation_from_quat_scalar(q)
    for r in (a, b, a * b, b.inv(), Rotation.from_quat([p]), Rotation.from_quat([p, q])):
        # the same bits, the same nesting
        assert quat_of(r) == r.as_quat(canonical=False).tolist()


def test_quat_of_falls_back_to_as_quat(monkeypatch):
    from spmctl.rotations.fast import quat_of
    monkeypatch.setattr(fast, "_held", fast._held_slow)
    r = Rotation.from_rotvec((0.3, 0.2, -0.1))
    assert quat_of(r) == r.as_quat(canonical=False).tolist()
    monkeypatch.setattr(Rotation, "__getstate__", lambda self: (np.zeros((1, 4)), True))
    assert fast._held_works() is False  # a state that does not hold the quaternion is caught


def test_ypr_floats_is_check_ypr_of_one_on_plain_floats():
    from spmctl.rotations import check_ypr
    from spmctl.rotations.fast import ypr_floats
    for good in ((0.1, -0.2, 0.3), [1, 2, 3], np.array([0.5, 0.0, -0.5]),
                 (np.float32(0.25), 0.0, 1.0)):
        got = ypr_floats(good)
        assert type(got) is tuple and all(type(x) is float for x in got)
        assert got == tuple(check_ypr(good).tolist())
    for bad in ((0.0, math.nan, 0.0), [0.0, 0.0, math.inf], (1.0, 2.0), np.zeros((2, 3)),
                ("a", 0.0, 0.0)):
        with pytest.raises(ValueError):
            ypr_floats(bad)
