"""The twin's float paths for a control tick agree with its array paths."""

import copy

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.twin import preset
from spmctl.twin.imu import ImuModel


def test_imu_sample_floats_matches_true_signals_and_measure():
    s = preset("realistic")
    base = ImuModel(s.imu, s.gravity, np.random.default_rng(5))
    rots = Rotation.from_rotvec(np.cumsum(np.random.default_rng(1).normal(0, 0.01, (6, 3)), 0))
    m = rots.as_matrix()
    dt = base.period_s
    for n in (1, 3, 5):
        a, b = copy.deepcopy(base), copy.deepcopy(base)
        omega, force = a.true_signals(m[:n], m[1:n + 1], np.array([0.1, -0.2, 0.05]), dt)
        gyro, accel = a.measure(omega, force)
        om_f, gy_f, ac_f = b.sample_floats(m[0].ravel().tolist(), m[1:n + 1].reshape(-1, 9)
                                           .tolist(), [0.1, -0.2, 0.05], dt)
        np.testing.assert_allclose(np.array(om_f), omega, rtol=0, atol=1e-12)
        # quantised to the LSB: the same words (the float sums differ from BLAS's by an ulp)
        np.testing.assert_array_equal(np.array(gy_f), gyro)
        np.testing.assert_array_equal(np.array(ac_f), accel)
        np.testing.assert_allclose(b._walk, a._walk, rtol=0, atol=0)
        assert a._rng.random() == b._rng.random()  # the same draws
