"""The benchmark baseline (benchmarks/seed_fpk.py) is a faithful copy of the seed's method.

Checked against independent truth: the nine constraints written out by hand, the seed's start
order, the seed's acceptance rule (actuators 0, 2, 2; never 1) and the known defect that the
unfiltered method returns mirror-image or upside-down poses.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))

from bench_kinematics import random_reachable_poses  # noqa: E402
from seed_fpk import N_STARTS, SeedFPK, seed_check_passes, start_guess  # noqa: E402
from spmctl import CoaxialSPM  # noqa: E402

MODEL = CoaxialSPM.device()


@pytest.fixture(scope="module")
def poses():
    rot = random_reachable_poses(MODEL, 12, np.random.default_rng(7))
    return rot, MODEL.ipk(rot)


@pytest.fixture(scope="module")
def solved(poses):
    rot, theta = poses
    plain, filt = SeedFPK(MODEL), SeedFPK(MODEL, filtered=True)
    return ([plain.solve(t) for t in theta], [filt.solve(t) for t in theta])


def _constraints(model, theta, m):
    """The nine constraints written out directly from the geometry: (closures, pairs, norms)."""
    v = [m @ model.v_home[i] for i in range(3)]
    a1, a2, b = model.link_angles
    eta = [0.0, 2 * math.pi / 3, 4 * math.pi / 3]
    w = [np.array([math.sin(a1) * math.cos(e - t), math.sin(a1) * math.sin(e - t), -math.cos(a1)])
         for e, t in zip(eta, theta)]
    # home pair value from the home axes' definition: cos = sin^2 b cos(120°) + cos^2 b
    pair = math.sin(b) ** 2 * math.cos(2 * math.pi / 3) + math.cos(b) ** 2
    closures = [w[i] @ v[i] - math.cos(a2) for i in range(3)]
    pairs = [v[0] @ v[1] - pair, v[1] @ v[2] - pair, v[2] @ v[0] - pair]
    norms = [v[i] @ v[i] - 1.0 for i in range(3)]
    return np.array(closures), np.array(pairs), np.array(norms)


def test_start_order_is_the_seeds_binary_count():
    assert np.array_equal(start_guess(0), -np.ones(9))
    assert np.array_equal(start_guess(N_STARTS - 1), np.ones(9))
    assert np.array_equal(start_guess(1), np.r_[-np.ones(8), 1.0])  # least significant = last
    assert np.array_equal(start_guess(256), np.r_[1.0, -np.ones(8)])  # most significant = first
    assert len({tuple(start_guess(k)) for k in range(N_STARTS)}) == 512
    with pytest.raises(ValueError, match="start index"):
        start_guess(512)


def test_residual_has_the_nine_equations():
    seed = SeedFPK(MODEL)
    a1, a2, b = MODEL.link_angles
    pair = math.sin(b) ** 2 * -0.5 + math.cos(b) ** 2
    w = MODEL.intermediate_axes(np.zeros(3))
    # at x = 0 every product vanishes, leaving minus the constants
    r0 = seed.residual(np.zeros(9), w)
    assert np.allclose(r0, [-math.cos(a2)] * 3 + [-pair] * 3 + [-1.0] * 3, atol=1e-15)
    # at a true pose the residual vanishes
    rot = Rotation.from_euler("ZYX", [0.4, 0.2, -0.3])
    x = MODEL.platform_axes(rot).ravel()
    w = MODEL.intermediate_axes(MODEL.ipk(rot))
    assert np.max(np.abs(seed.residual(x, w))) < 1e-13
    # a reflected triad keeps the pair and norm equations: the method cannot tell it apart
    xm = (MODEL.platform_axes(rot) * [1.0, 1.0, -1.0]).ravel()
    assert np.max(np.abs(seed.residual(xm, w)[3:])) < 1e-13
    assert np.linalg.det(seed.matrix_from_triad(xm)) == pytest.approx(-1.0, abs=1e-12)


def test_acceptance_compares_actuators_0_2_2_never_1():
    theta = np.array([1.0, -2.0, 0.5])
    assert seed_check_passes(theta, theta)
    assert seed_check_passes(theta + [0.0, 1.5, 0.0], theta)  # actuator 1 is never compared
    assert seed_check_passes([1.0, np.nan, 0.5], theta)
    assert not seed_check_passes(theta + [0.05, 0.0, 0.0], theta)
    assert not seed_check_passes(theta + [0.0, 0.0, 0.05], theta)
    assert not seed_check_passes([np.nan, -2.0, 0.5], theta)
    # numpy isclose with rtol = 1e-2 of the input angle
    assert seed_check_passes([1.0099, -2.0, 0.5], theta)
    assert not seed_check_passes([1.0101, -2.0, 0.5], theta)


def test_solve_accepts_a_wrong_actuator_1(poses, monkeypatch):
    rot, theta = poses
    seed = SeedFPK(MODEL)
    t = theta[0]
    # every candidate "checks" to the right actuators 0 and 2 but a far-off actuator 1
    monkeypatch.setattr(seed, "ipk_matrix", lambda m: t + np.array([0.0, 2.0, 0.0]))
    res = seed.solve(t)
    assert res.start == 0 and res.n_calls == 1
    monkeypatch.setattr(seed, "ipk_matrix", lambda m: t + np.array([0.0, 0.0, 2.0]))
    assert seed.solve(t).matrix is None


def test_closed_form_check_matches_the_model_and_rejects_invalid(poses):
    rot, theta = poses
    seed = SeedFPK(MODEL)
    for j in range(len(rot)):
        assert np.allclose(seed.ipk_matrix(rot[j].as_matrix()), theta[j], atol=1e-12)
    m = rot[0].as_matrix()
    assert np.all(np.isnan(seed.ipk_matrix(1.1 * m)))  # not a rotation: the seed's test fails
    far = Rotation.from_rotvec([math.radians(80.0), 0.0, 0.0])  # beyond the workspace
    assert not MODEL.is_reachable(far)
    assert np.all(np.isnan(seed.ipk_matrix(far.as_matrix())))


def test_accepted_solutions_solve_the_nine_constraints(poses, solved):
    rot, theta = poses
    for results in solved:
        for t, res in zip(theta, results):
            assert res.matrix is not None
            closures, pairs, norms = _constraints(MODEL, t, res.matrix)
            assert np.max(np.abs(np.r_[closures, pairs, norms])) < 1e-7


def test_unfiltered_returns_mirror_or_upside_down_filtered_does_not(poses, solved):
    rot, theta = poses
    plain, filt = solved
    bad = [np.linalg.det(r.matrix) <= 0.0 or r.matrix[2, 2] <= 0.0 for r in plain]
    assert any(bad), "the seed's method should sometimes return a mirror or upside-down pose"
    for j, res in enumerate(filt):
        assert np.linalg.det(res.matrix) > 0.0 and res.matrix[2, 2] > 0.0
        err = (rot[j].inv() * Rotation.from_matrix(res.matrix)).magnitude()
        assert err < 1e-6
    # the filter only ever delays acceptance to a later start
    assert all(f.start >= p.start for p, f in zip(plain, filt))


def test_rejects_coplanar_home_axes_and_bad_input():
    with pytest.raises(ValueError, match="beta"):
        SeedFPK(CoaxialSPM.textbook())
    with pytest.raises(ValueError, match="theta"):
        SeedFPK(MODEL).solve([0.0, 1.0])
    with pytest.raises(TypeError):
        SeedFPK("device")
