"""The seed's EKF instability reproduced on the digital twin: a yaw through ±180°.

The platform (ideal twin, so the IMU itself is perfect) turns at 0.5 rad/s from 150° to 210° of
yaw, slightly tilted. The yaw measurement from the actuators (forward kinematics) wraps at
±180°, the seed's measured quaternion changes sign there, and its EKF (H = I on 4-vectors,
once per 20 ms tick, as its firmware ran it) is dragged through zero; our MEKF, fed the very
same samples, does not notice the wrap.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Slerp

from spmctl.estimation import estimate
from spmctl.estimation.seed_ekf import seed_quat_wxyz_from_ypr
from spmctl.rotations import geodesic_error, wrap_angle, ypr_from_rotation
from spmctl.trajectory import Trajectory
from spmctl.twin import DigitalTwin, run_open_loop


def _yaw_through_pi() -> Trajectory:
    t = np.arange(0, 26.0 + 1e-9, 0.02)  # the error e-folds in ~2 s: hold long enough
    ramp = np.clip(t - 2.0, 0.0, 2.1)  # 2 s still, 2.1 s at 0.5 rad/s, then still
    yaw = np.radians(150.0) + 0.5 * ramp
    ypr = np.column_stack([yaw, np.full_like(t, 0.1), np.full_like(t, -0.05)])
    rate = np.column_stack([np.where((t > 2.0) & (t < 4.1), 0.5, 0.0), 0 * t, 0 * t])
    return Trajectory("yaw-through-pi", t, ypr, rate)


@pytest.mark.slow
def test_seed_ekf_is_dragged_through_zero_at_the_yaw_wrap_on_the_twin():
    tw = DigitalTwin("ideal", seed=0)
    run_open_loop(tw, _yaw_through_pi())
    rec = tw.recording()
    imu, truth, upd = rec.imu, rec.truth, rec.updates
    r_true = Slerp(truth.t_true, truth.rotation)(np.clip(imu.t_true, truth.t_true[0],
                                                         truth.t_true[-1]))
    yaw = wrap_angle(ypr_from_rotation(r_true)[:, 0])  # what FK of the counts gives
    # the seed: once per tick, the latest sample, dt = 20 ms
    last = np.unique(np.searchsorted(imu.t_device, upd.t_device, side="right") - 1)
    last = last[last >= 0]
    k0 = last[0]
    start = tuple(seed_quat_wxyz_from_ypr(*ypr_from_rotation(r_true[k0])))
    seed = estimate(imu.t_device[last], imu.gyro[last], imu.accel[last], yaw[last],
                    method="seed-ekf", dt_nominal=0.02, seed_centripetal=False,
                    initial_quat_wxyz=start)
    e_seed = geodesic_error(r_true[last], seed)
    ours = estimate(imu.t_device, imu.gyro, imu.accel, yaw, method="mekf",
                    lever_arm_m=tuple(tw.settings.imu.lever_arm_m))
    e_ours = geodesic_error(r_true, ours)
    wrapped = np.flatnonzero(np.abs(np.diff(yaw[last])) > 6.0)
    assert len(wrapped) == 1  # the measured yaw does wrap, once
    k = wrapped[0]
    assert np.max(e_seed[:k]) < 0.05  # the seed's filter is fine before the wrap
    assert np.max(e_seed[k:]) > 1.0  # then its state is pulled through q = 0
    # ours, on the same samples: still converging from its start (the approach turn), and no
    # trace of the wrap: its error after the wrap stays below what it was before it
    t_wrap = imu.t_device[last[k]]
    before = (imu.t_device > t_wrap - 2.0) & (imu.t_device <= t_wrap)
    after = imu.t_device > t_wrap
    # (the level is the start-up convergence: 3-6 mrad here, depending on the noise settings;
    # the wrap's signature is the second line)
    assert np.max(e_ours[after]) < 1e-2
    assert np.max(e_ours[after]) <= np.max(e_ours[before])
