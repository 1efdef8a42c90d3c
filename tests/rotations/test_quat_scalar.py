"""The plain-float composition and matrix helpers against scipy's Rotation, bit for bit."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from spmctl.rotations import (
    compose_quat_scalar,
    matrix_from_quat_scalar,
    normalize_quat_scalar,
    quat_of,
)

_comp = st.floats(-1.0, 1.0, allow_nan=False, allow_subnormal=False)
_quat = st.tuples(_comp, _comp, _comp, _comp).filter(lambda q: sum(x * x for x in q) > 1e-6)


def test_compose_and_matrix_match_scipy_on_random_rotations():
    rng = np.random.default_rng(11)
    for _ in range(3000):
        a = Rotation.from_quat(rng.normal(size=4))
        b = Rotation.from_quat(rng.normal(size=4))
        want = (a * b).as_quat(canonical=False)
        assert np.array_equal(np.array(compose_quat_scalar(quat_of(a), quat_of(b))), want)
        raw = compose_quat_scalar(quat_of(a), quat_of(b), normalize=False)
        assert np.array_equal(Rotation.from_quat(raw).as_quat(canonical=False), want)
        assert np.array_equal(np.reshape(matrix_from_quat_scalar(quat_of(a)), (3, 3)),
                              a.as_matrix())
        assert np.array_equal(np.array(quat_of(a.inv())), -np.array(quat_of(a)) * [1, 1, 1, -1])


@settings(max_examples=300, deadline=None)
@given(_quat, _quat)
def test_compose_matches_scipy_on_any_quaternions(p, q):
    a, b = Rotation.from_quat(p), Rotation.from_quat(q)
    assert np.array_equal(np.array(compose_quat_scalar(quat_of(a), quat_of(b))),
                          (a * b).as_quat(canonical=False))
    assert np.array_equal(np.array(normalize_quat_scalar(p)),
                          Rotation.from_quat(p).as_quat(canonical=False))


def test_composition_is_the_matrix_product():
    # independent of scipy: the quaternion product is the product of the rotation matrices
    rng = np.random.default_rng(4)
    for _ in range(200):
        a, b = Rotation.random(random_state=rng), Rotation.random(random_state=rng)
        m = np.reshape(matrix_from_quat_scalar(compose_quat_scalar(quat_of(a), quat_of(b))),
                       (3, 3))
        assert np.allclose(m, a.as_matrix() @ b.as_matrix(), atol=1e-14)


def test_scalar_quaternion_of_a_matrix_is_the_array_version_bit_for_bit():
    from spmctl.rotations import quat_xyzw_from_matrix, quat_xyzw_from_matrix_scalar
    rng = np.random.default_rng(9)
    mats = np.concatenate([Rotation.random(3000, random_state=rng).as_matrix(),
                           Rotation.from_rotvec(np.pi * np.eye(3)).as_matrix(),
                           np.eye(3)[None], np.diag([1.0, -1.0, -1.0])[None],
                           Rotation.from_rotvec([[0.0, 0.0, np.pi / 2]]).as_matrix()])
    vec = quat_xyzw_from_matrix(mats)
    for m, q in zip(mats, vec):
        assert np.array_equal(np.array(quat_xyzw_from_matrix_scalar(m.ravel().tolist())), q)
