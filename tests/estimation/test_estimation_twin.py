"""The MEKF on the digital twin (open-loop YPRT), with the yaw the device firmware makes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Slerp

from spmctl.estimation import estimate
from spmctl.kinematics.spm import CoaxialSPM
from spmctl.rotations import ypr_from_rotation
from spmctl.trajectory import trial
from spmctl.twin import DigitalTwin, run_open_loop


def _twin_run(preset: str, seed: int):
    """IMU samples, firmware-style FK yaw (last sample of each tick) and the true attitude."""
    tw = DigitalTwin(preset, seed=seed)
    tw.advance(2.0)  # at rest at home first, as after the firmware's homing
    run = run_open_loop(tw, trial("YPRT"))
    rec = tw.recording()
    imu, truth, upd = rec.imu, rec.truth, rec.updates
    spm = CoaxialSPM.device()
    step = tw.settings.stepper.rad_per_step
    last = np.searchsorted(imu.t_device, upd.t_device, side="right") - 1
    idx, theta = [], []
    for j in range(1, len(upd.t_device)):
        k = last[j]
        if k < 0 or k == last[j - 1]:
            continue
        # counts at the tick, carried back to the sample with the step rates in force
        counts = upd.counts[j] - upd.commanded[j - 1] * (upd.t_device[j] - imu.t_device[k])
        idx.append(k)
        theta.append(spm.actuator_origin + step * counts)
    yaw = np.full(len(imu), np.nan)
    yaw[idx] = ypr_from_rotation(spm.fpk(np.array(theta)))[:, 0]
    r_true = Slerp(truth.t_true, truth.rotation)(np.clip(imu.t_true, truth.t_true[0],
                                                         truth.t_true[-1]))
    t0 = upd.t_true[len(upd.t_true) - len(run.schedule.t_device)]
    after = imu.t_true >= t0 + 3.0
    settings = dict(lever_arm_m=tuple(tw.settings.imu.lever_arm_m),
                    initial_bias=tuple(imu.gyro[:200].mean(axis=0)))  # the homing's bias
    return imu, yaw, r_true, after, settings


@pytest.mark.slow
@pytest.mark.parametrize("preset, seed, limit", [("ideal", 1, 5e-4), ("realistic", 1, 5e-3),
                                                 ("realistic", 2, 5e-3)])
def test_mekf_on_twin_yprt_with_fk_yaw(preset, seed, limit):
    imu, yaw, r_true, after, settings = _twin_run(preset, seed)
    assert np.isfinite(yaw).sum() > 900  # one yaw per tick over 20 s
    est = estimate(imu.t_device, imu.gyro, imu.accel, yaw, method="mekf", **settings)
    err = (r_true.inv() * est).magnitude()[after]
    assert np.percentile(err, 95) <= limit
    # the seed's EKF, given the same samples once per tick as its firmware did, does not
    tick = np.isfinite(yaw)
    seed = estimate(imu.t_device[tick], imu.gyro[tick], imu.accel[tick], yaw[tick],
                    method="seed-ekf", dt_nominal=0.02, gyro_bias=settings["initial_bias"])
    err_seed = (r_true[tick].inv() * seed).magnitude()[after[tick]]
    assert np.percentile(err_seed, 95) > 5 * np.percentile(err, 95)
