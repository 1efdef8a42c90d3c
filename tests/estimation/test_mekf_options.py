"""The MEKF's optional accelerometer settings of the third BROAD round (docs/estimation.md)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.estimation import Mekf, estimate

G = 9.80665
EZ = np.array([0.0, 0.0, 1.0])


def _spin(n=3000, dt=0.01, rate=3.0, lever=None):
    """A steady rotation about a tilted axis; exact gyro and specific force (with the
    centripetal term of an IMU at ``lever`` from the centre of rotation)."""
    t = np.arange(n) * dt
    axis = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])
    rot = Rotation.from_euler("ZYX", [0.0, 0.2, -0.1]) * Rotation.from_rotvec(
        np.outer(t, rate * axis))
    gyro = np.tile(rate * axis, (n, 1))
    accel = rot.inv().apply(G * EZ)
    if lever is not None:
        accel = accel + np.cross(gyro, np.cross(gyro, np.asarray(lever, dtype=float)))
    return t, rot, gyro, accel


def _tilt_error(rot, est):
    return np.arccos(np.clip(np.sum(rot.inv().apply(EZ) * est.inv().apply(EZ), 1), -1, 1))


def test_magnitude_weight_discounts_a_rotations_centripetal_acceleration():
    lever = (0.15, 0.0, 0.05)  # |r| = 0.158 m; at 3 rad/s the centripetal term is ~1.4 m/s^2
    t, _, gyro, accel = _spin(lever=lever)
    sig = {}
    for weight, arm in ((0.0, 0.0), (1.0, 0.0), (1.0, 0.17)):
        est = Mekf(record=True, accel_norm_weight=weight, accel_norm_arm_m=arm)
        est.run(t, gyro, accel)
        sig[weight, arm] = np.array([s.accel_sigma for s in est.history[1000:]])
    off = sig[0.0, 0.0]
    assert np.median(sig[1.0, 0.0]) > 1.5 * np.median(off)  # read as linear acceleration
    assert np.allclose(sig[1.0, 0.17], off, rtol=1e-6)  # discounted: |r| |omega|^2 covers it


def test_varying_cutoff_form_matches_the_biquad_and_grows_only_above_its_rate():
    t, rot, gyro, accel = _spin(n=6000)
    fixed = estimate(t, gyro, accel)
    # the state-variable form (taken whenever the rate term is on) at a ~fixed cut-off
    svf = estimate(t, gyro, accel, accel_prefilter_rate_hz=1e-12)
    assert np.max(np.abs(_tilt_error(rot, svf) - _tilt_error(rot, fixed))) < 1e-3
    # below accel_prefilter_rate_min the cut-off does not move; above it, it does
    below = estimate(t, gyro, accel, accel_prefilter_rate_hz=0.05, accel_prefilter_rate_min=4.0)
    above = estimate(t, gyro, accel, accel_prefilter_rate_hz=0.05, accel_prefilter_rate_min=1.0)
    assert np.allclose(below.as_matrix(), svf.as_matrix(), atol=1e-9)
    assert np.max(np.abs(above.as_matrix() - svf.as_matrix())) > 1e-6
