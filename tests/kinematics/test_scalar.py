"""The plain-float paths of one pose (``kinematics.scalar``, as ``CoaxialSPM`` uses them for a
single ``Rotation``) against the array paths of stacked poses, on any pose hypothesis finds:
the same reachability, actuator angles, Jacobian and forward pose to rounding."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from spmctl import CoaxialSPM, KinematicsError, UnreachableError
from spmctl.kinematics.scalar import ipk_scalar, jacobian_rows_scalar
from spmctl.rotations import matrix_from_quat_scalar, quat_of, wrap_angle

GEOMETRIES = [CoaxialSPM.device(), CoaxialSPM.textbook()]
_comp = st.floats(-1.0, 1.0, allow_nan=False, allow_subnormal=False)
# any orientation (most of SO(3) is outside the workspace: both outcomes are drawn)
_rot = st.tuples(_comp, _comp, _comp, _comp).filter(
    lambda q: sum(x * x for x in q) > 1e-3).map(Rotation.from_quat)
_geometry = st.sampled_from(GEOMETRIES)


def _stack(rot: Rotation) -> Rotation:
    """The same pose as a stack of two (the array path), the pose itself first."""
    return Rotation.from_quat(np.stack([rot.as_quat(canonical=False)] * 2))


def _reachable(spm: CoaxialSPM, rot: Rotation) -> bool:
    """Reachable with margin: no discriminant within rounding of 0 (where the two paths may
    rightly disagree), no serial singularity within 1e-9 of it."""
    m, _ = spm._matrices(rot)
    theta, disc = spm._ipk_matrices(m, raise_unreachable=False)
    if not np.all(disc > 1e-9):
        return False
    v = np.einsum("nij,kj->nki", m, spm.v_home)
    b = np.einsum("nki,nki->nk", np.cross([0.0, 0.0, -1.0], spm.intermediate_axes(theta)), v)
    return bool(np.all(np.abs(b) > 1e-9))


@settings(max_examples=400, deadline=None)
@given(_geometry, _rot)
@example(CoaxialSPM.from_degrees(45, 90, 90), Rotation.from_quat((0.0, -0.3125, 0.625, -0.3125)))
def test_single_pose_ipk_and_jacobian_match_the_array_path(spm, rot):
    got = spm.ipk_if_reachable(rot)
    m, _ = spm._matrices(_stack(rot))
    batch, disc = spm._ipk_matrices(m, raise_unreachable=False)  # the array path
    if np.all(disc > 1e-12):
        assert got is not None
        # the same angles on the circle: at the branch cut (an atan2 of a signed zero) one path
        # may give -pi where the other gives +pi, the same actuator angle
        assert np.allclose(wrap_angle(got - batch[0]), 0.0, rtol=0.0, atol=1e-12)
        assert np.allclose(wrap_angle(spm.ipk(rot) - batch[0]), 0.0, rtol=0.0, atol=1e-12)
        assert np.array_equal(spm.ipk(rot), got)
    elif np.any(disc < -1e-12):
        assert got is None and not np.all(spm.is_reachable(_stack(rot)))
        assert ipk_scalar(*spm._scalar, matrix_from_quat_scalar(quat_of(rot))) is None
        with pytest.raises(UnreachableError) as err:
            spm.ipk(rot)
        assert err.value.limb == int(np.flatnonzero(disc[0] < 0.0)[0])
        with pytest.raises(UnreachableError):
            jacobian_rows_scalar(*spm._scalar, matrix_from_quat_scalar(quat_of(rot)))
    if _reachable(spm, rot):
        j, jb = spm.jacobian(rot), spm.jacobian(_stack(rot))[0]
        assert np.allclose(j, jb, rtol=1e-11, atol=1e-11 * max(1.0, float(np.abs(jb).max())))


@settings(max_examples=300, deadline=None)
@given(_geometry, st.floats(-math.pi, math.pi), st.floats(0.0, 2 * math.pi),
       st.floats(0.0, math.radians(45.0)), st.floats(-0.02, 0.02))
def test_single_pose_fpk_matches_the_array_path(spm, yaw, azimuth, tilt, nudge):
    from spmctl.rotations import rotation_from_yaw_tilt
    rot = rotation_from_yaw_tilt(np.array(yaw), np.array(azimuth), np.array(tilt))
    if not _reachable(spm, rot):
        return
    theta = spm.ipk(rot)
    guess = rot * Rotation.from_rotvec([nudge, -nudge, 0.5 * nudge])  # a warm start nearby
    try:
        batch = spm.fpk(np.stack([theta, theta]), guess=Rotation.concatenate([guess, guess]))
    except KinematicsError:
        with pytest.raises(KinematicsError):
            spm.fpk(theta, guess=guess)
        return
    for got in (spm.fpk(theta, guess=guess), spm.fpk(theta)):
        assert got.single
        assert (got.inv() * batch[0]).magnitude() < 1e-9
        assert np.all(np.abs(wrap_angle(spm.ipk(got) - theta)) < 1e-9)  # +-pi: one angle


def test_jacobian_rows_are_the_jacobian():
    spm = GEOMETRIES[0]
    rng = np.random.default_rng(5)
    rots = Rotation.from_rotvec(rng.normal(scale=0.3, size=(200, 3)))
    rots = rots[spm.is_reachable(rots)]
    for r in rots:
        assert np.allclose(np.array(spm.jacobian_rows(quat_of(r))), spm.jacobian(_stack(r))[0],
                           rtol=1e-12, atol=1e-12)


@settings(max_examples=300, deadline=None)
@given(_geometry, st.floats(-math.pi, math.pi), st.floats(0.0, 2 * math.pi),
       st.floats(0.0, math.radians(45.0)), st.floats(-0.05, 0.05))
def test_the_early_stop_returns_the_bits_of_the_full_iteration(spm, yaw, azimuth, tilt, nudge):
    """A step small enough that the residual after it is surely under the tolerance is the
    last: the same matrix as the iteration that checks that residual."""
    from spmctl.kinematics.scalar import fpk_newton_scalar
    from spmctl.rotations import rotation_from_yaw_tilt
    rot = rotation_from_yaw_tilt(np.array(yaw), np.array(azimuth), np.array(tilt))
    if not _reachable(spm, rot):
        return
    theta = spm.ipk(rot).tolist()
    m0 = matrix_from_quat_scalar(quat_of(rot * Rotation.from_rotvec([nudge, -nudge, nudge])))
    s1, c1, c2, vh = spm._scalar
    args = (s1, c1, c2, spm._eta_list, vh, spm._home_det_sign, theta, m0)
    assert fpk_newton_scalar(*args, early=True) == fpk_newton_scalar(*args, early=False)
