"""A real vehicle-mounted IMU recording (tests/cueing/data/README.md: source and licence),
cued in both modes and both profiles: the output never leaves the device's limits."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from spmctl.cueing import cue, read_vehicle_csv
from spmctl.kinematics.spm import CoaxialSPM
from spmctl.trajectory import check_trajectory
from spmctl.control import DEVICE_LIMITS

DATA = Path(__file__).parent / "data" / "sencyber-2021-03-24-16-32-44-Collision.csv"


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    raw = pd.read_csv(DATA)
    t = np.arange(len(raw)) / 20.0  # 20 Hz, per the upstream notes
    # upstream axes: x right, y forward, z up -> ours: x forward, y left, z up
    out = pd.DataFrame({"t": t, "ax_g": raw["y"], "ay_g": -raw["x"], "az_g": raw["z"],
                        "wx_dps": raw["gy"], "wy_dps": -raw["gx"], "wz_dps": raw["gz"]})
    path = tmp_path_factory.mktemp("real") / "drive.csv"
    out.to_csv(path, index=False)
    return read_vehicle_csv(path)


def test_real_log_reads_as_a_vehicle_at_rest_first(drive):
    first = drive.specific_force[:10] / 9.80665
    assert np.allclose(first[:, 2], 1.0, atol=0.05)
    assert np.abs(drive.specific_force[:, :2]).max() > 2.0 * 9.80665  # the impact is there


@pytest.mark.parametrize("mode", ["classical", "mpc"])
@pytest.mark.parametrize("prof", ["brake-controller", "rider"])
def test_real_log_stays_within_the_device(drive, prof, mode):
    res = cue(drive, prof, mode)
    spm = CoaxialSPM.device()
    traj = res.trajectory
    check_trajectory(traj, spm, max_actuator_rate=DEVICE_LIMITS.max_rate, max_cond=10.0)
    theta = np.unwrap(spm.ipk(traj.rotation), axis=0)
    gaps = np.degrees((2 * np.pi / 3 + theta - np.roll(theta, -1, axis=1)) % (2 * np.pi))
    assert gaps.min() >= 25.0 and np.allclose(gaps.sum(axis=1), 360.0)
    assert np.abs(np.diff(theta, axis=0) / 0.02).max() <= DEVICE_LIMITS.max_rate
    assert res.cue.check.ok
