"""The built mechanism: equals CoaxialSPM without errors; closes its own loops with them."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from spmctl import CoaxialSPM
from spmctl.twin.mechanism import TrueMechanism


@pytest.fixture(scope="module")
def poses():
    rng = np.random.default_rng(5)
    return Rotation.from_euler("ZYX", rng.uniform([-3, -0.45, -0.45], [3, 0.45, 0.45], (300, 3)))


def test_unperturbed_matches_nominal(poses):
    spm = CoaxialSPM.device()
    tm = TrueMechanism.from_nominal(spm)
    theta = spm.ipk(poses)
    np.testing.assert_allclose(tm.ipk(poses), theta, atol=1e-12)
    back = tm.fpk(theta)
    assert np.max((back.inv() * poses).magnitude()) < 1e-9


def test_perturbed_round_trip_and_closure(poses):
    spm = CoaxialSPM.device()
    tm = TrueMechanism.perturbed(spm, np.random.default_rng(1), np.radians(0.5),
                                 np.radians(0.5), np.radians(0.5))
    assert not np.allclose(tm.alpha1, spm.alpha1)
    theta = tm.ipk(poses)
    rot = tm.fpk(theta)
    assert np.max((rot.inv() * poses).magnitude()) < 1e-8
    assert np.max(np.abs(tm.residual(rot, theta))) < 1e-9
    # the built device is not the nominal one: the same angles give another pose
    nominal = spm.fpk(theta)
    assert np.median((nominal.inv() * rot).magnitude()) > 1e-3


def test_single_pose_with_guess():
    spm = CoaxialSPM.device()
    tm = TrueMechanism.perturbed(spm, np.random.default_rng(2), 0.01, 0.01, 0.0)
    r = Rotation.from_euler("ZYX", [0.3, 0.2, -0.1])
    theta = tm.ipk(r)
    got = tm.fpk(theta, guess=Rotation.from_euler("ZYX", [0.29, 0.21, -0.1]))
    assert (got.inv() * r).magnitude() < 1e-9
