"""Full-pose fusion in the MEKF: innovations, gating, convergence to the measured pose."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.estimation import Mekf

G = 9.80665


def _still(rot: Rotation):
    return np.zeros(3), rot.inv().apply([0.0, 0.0, G])


def test_pose_pulls_yaw_and_innovation_is_the_rotation_vector():
    truth = Rotation.from_euler("ZYX", [0.4, 0.05, -0.03])
    est = Mekf(record=True)
    est.reset(Rotation.from_euler("ZYX", [0.3, 0.05, -0.03]))
    t = 0.0
    first = None
    for k in range(400):
        t += 0.005
        gyro, acc = _still(truth)
        est.update(t, gyro, acc)
        if k % 4 == 3:
            est.fuse_pose(truth)
            if first is None:
                first = est.last
    # the first innovation is log(R^T R_pose): 0.1 rad about the base z axis, in the body frame
    expected = (Rotation.from_euler("ZYX", [0.3, 0.05, -0.03]).inv() * truth).as_rotvec()
    np.testing.assert_allclose(first.pose_innovation, expected, atol=2e-3)
    assert first.pose_status == "accepted"
    assert (est.rotation.inv() * truth).magnitude() < 2e-3
    h = est.history_arrays()
    assert h["pose_innovation"].shape == (400, 3)
    assert np.isnan(h["pose_innovation"][0]).all() and not h["pose_rejected"].any()


def test_pose_gate_rejects_an_outlier_then_recovers():
    truth = Rotation.identity()
    est = Mekf(pose_chi2_gate=16.0, gate_recovery_s=0.5)
    est.reset(truth)
    t = 0.0
    for _ in range(50):
        t += 0.005
        est.update(t, *_still(truth))
        est.fuse_pose(truth)
    jumped = Rotation.from_rotvec([0.0, 0.0, 0.05])  # 50 mrad: far outside 5 mrad noise
    statuses = []
    for _ in range(200):
        t += 0.005
        est.update(t, *_still(truth))
        est.fuse_pose(jumped)
        statuses.append(est.last.pose_status)
    assert statuses[0] == "chi2-gate"
    assert "accepted" in statuses  # the recovery bypass lets the filter follow at last
    assert (statuses.index("accepted") + 1) * 0.005 >= 0.5 - 1e-9


def test_feed_and_feed_pose_are_advance_and_fuse_pose_without_the_results():
    """``feed``/``feed_pose`` (the firmware's per-sample calls) leave the filter exactly where
    ``advance``/``fuse_pose`` do (``feed`` gives the same matrix, as the filter holds it);
    ``log_fields`` is the innovations the arrays give."""
    a, b = Mekf(), Mekf()
    start = Rotation.from_euler("ZYX", [0.3, 0.05, -0.03])
    truth = Rotation.from_euler("ZYX", [0.32, 0.04, -0.02])
    a.reset(start)
    b.reset(start)
    t = 0.0
    for k in range(40):
        t += 0.005
        gyro, acc = _still(truth)
        np.testing.assert_array_equal(np.reshape(b.feed(t, gyro, acc), (3, 3)),
                                      a.advance(t, gyro, acc))
        if k % 5 == 4:
            got = a.fuse_pose(truth)
            assert b.feed_pose(truth) is None
            np.testing.assert_array_equal(a.rotation.as_quat(), b.rotation.as_quat())
            np.testing.assert_allclose(got.as_quat(), b.rotation.as_quat(), rtol=0, atol=1e-15)
        assert repr(tuple(a.last)[:10]) == repr(tuple(b.last)[:10])  # NaN-aware, bit for bit
        np.testing.assert_array_equal(a.covariance, b.covariance)
        fields = b.last.log_fields()
        assert all(type(x) in (float, str) for x in fields)
        last = b.last
        pose = last.pose_innovation if last.pose_status != "absent" else np.full(3, np.nan)
        np.testing.assert_array_equal(np.array(fields[:3]), last.accel_innovation)
        assert fields[3] == last.accel_status and fields[8] == last.pose_status
        np.testing.assert_array_equal(np.array(fields[4:7]), pose)
        assert fields[7] == last.pose_nis or (np.isnan(fields[7]) and np.isnan(last.pose_nis))
    np.testing.assert_array_equal(a.rotation.as_quat(), b.rotation.as_quat())
