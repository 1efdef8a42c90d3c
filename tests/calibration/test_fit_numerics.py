"""The calibration fit's fast numerics (spmctl.calibration.stacks, the mocap track, the warm
forward kinematics) against independent references: scipy's Rotation and Slerp, numpy's matmul
and inv, and the forward kinematics solved from scratch."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from spmctl.calibration.fit import MocapTrack
from spmctl.calibration.stacks import (
    const_left,
    const_right,
    rotvec_from_small_matrix,
    stack_inv,
    stack_mul,
    stack_mul_t,
)
from spmctl.kinematics.general import GeneralSPM
from spmctl.kinematics.spm import CoaxialSPM


def test_log_matches_scipy_at_every_angle():
    rng = np.random.default_rng(1)
    axes = rng.standard_normal((400, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    # tiny (the series), small (the residuals), up to and beyond pi/2 (the fallback), near pi
    angles = np.concatenate([[0.0, 1e-12, 1e-9], np.geomspace(1e-7, 1.0, 200),
                             np.linspace(1.0, 3.14159, 197)])
    v = axes * angles[:, None]
    m = Rotation.from_rotvec(v).as_matrix()
    out = rotvec_from_small_matrix(m)
    assert np.abs(out - Rotation.from_matrix(m).as_rotvec()).max() < 1e-12
    assert np.abs(out - v).max() < 1e-12


def test_products_and_inverse_match_numpy():
    rng = np.random.default_rng(2)
    a, b = rng.standard_normal((2, 50, 3, 3))
    c = rng.standard_normal((3, 3))
    assert np.allclose(stack_mul(a, b), a @ b, rtol=0, atol=1e-14)
    assert np.allclose(stack_mul_t(a, b), np.swapaxes(a, 1, 2) @ b, rtol=0, atol=1e-14)
    assert np.allclose(stack_mul(a, np.swapaxes(b, 1, 2)), a @ np.swapaxes(b, 1, 2), rtol=0,
                       atol=1e-14)
    assert np.allclose(const_left(c, a), c @ a, rtol=0, atol=1e-14)
    assert np.allclose(const_right(a, c), a @ c, rtol=0, atol=1e-14)
    assert np.allclose(stack_inv(a) @ a, np.eye(3), rtol=0, atol=1e-9)
    assert np.allclose(stack_inv(a), np.linalg.inv(a), rtol=1e-9, atol=1e-12)


def test_mocap_track_is_slerp():
    rng = np.random.default_rng(3)
    t = np.cumsum(rng.uniform(0.005, 0.02, 300))
    rot = Rotation.from_rotvec(np.cumsum(rng.standard_normal((300, 3)) * 0.05, axis=0))
    rot = Rotation.concatenate([rot[:100], rot[100:101], rot[100:]])  # a held pose: no motion
    t = np.concatenate([t[:101], [t[100] + 0.01], t[101:] + 0.01])
    track = MocapTrack(t, rot)
    tq = rng.uniform(t[0], t[-1], 1000)
    m, w, h, j = track(tq)
    truth = Slerp(t, rot)(tq)
    assert (Rotation.from_matrix(m).inv() * truth).magnitude().max() < 1e-12
    assert np.allclose(h, np.diff(t)[j]) and np.all((t[j] <= tq) & (tq <= t[j + 1]))
    # the body rate: the relative rotation over the interval, per second
    rel = (rot[j].inv() * rot[j + 1]).as_rotvec() / h[:, None]
    assert np.allclose(w, rel, rtol=0, atol=1e-9)


def test_forward_kinematics_warm_started_from_another_geometry():
    # the fit solves each new geometry from the last one's poses: the poses must be those
    # solved from scratch
    nom = CoaxialSPM.device()
    rng = np.random.default_rng(4)
    a = GeneralSPM.perturbed(nom, rng, np.radians(0.5), np.radians(0.5), 0.0)
    b = GeneralSPM.perturbed(nom, rng, np.radians(0.5), np.radians(0.5), 0.0)
    s = np.linspace(0.0, 1.0, 500)[:, None]
    theta = nom.actuator_origin + 0.4 * np.sin(2 * np.pi * s * np.array([1.0, 2.0, 3.0]))
    warm = b.solve_from(theta, a.fpk_matrices(theta))
    cold = b.fpk_matrices(theta)
    assert np.abs(warm - cold).max() < 1e-10
    assert np.abs(b.residual(Rotation.from_matrix(warm), theta)).max() < 1e-10
