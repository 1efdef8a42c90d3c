"""The trial catalogue, custom CSV trajectories and the feasibility checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import butter, filtfilt

from spmctl import CoaxialSPM, TrajectoryError
from spmctl.control import DEVICE_LIMITS
from spmctl.rotations import omega_from_ypr_rate
from spmctl.trajectory import TRIALS, Trajectory, check_trajectory, from_csv, trial

DEVICE = CoaxialSPM.device()


def test_catalogue_has_the_seeds_trials():
    assert set(TRIALS) == {"YT", "YPT", "PRT", "YPRT", "YS", "YPS", "PRS", "YPRS", "YRT", "YRS"}
    for name in TRIALS:
        tr = trial(name)
        assert len(tr) == 1001 and tr.t[0] == 0.0 and tr.t[-1] == pytest.approx(20.0)
        np.testing.assert_allclose(np.diff(tr.t), 0.02)


def test_triangle_ramps_at_the_amplitude_per_second():
    tr = trial("YPRT")
    # away from the corners the smoothed triangle still ramps at (45, 30, 30) °/s
    mid = (tr.t > 0.2) & (tr.t < 0.8)
    np.testing.assert_allclose(np.degrees(tr.ypr_rate[mid]),
                               np.broadcast_to([45.0, 30.0, 30.0], (mid.sum(), 3)), rtol=1e-3)
    # the corners are rounded by the 10 Hz zero-phase filter: peaks just under the amplitude
    assert 44.0 < np.degrees(tr.ypr[:, 0].max()) < 45.0
    # period 4 s: the same pose one period later
    np.testing.assert_allclose(tr.ypr[100], tr.ypr[300], atol=1e-6)


def test_sines_cosines_and_signs_follow_the_definitions():
    t = np.arange(1001) * 0.02
    b, a = butter(1, 10.0 / 25.0)
    expect = filtfilt(b, a, np.radians(30.0) * np.cos(2 * np.pi * t / 4.0))
    np.testing.assert_allclose(trial("YPS").ypr[:, 1], expect, atol=1e-12)
    np.testing.assert_allclose(trial("YPS").ypr[:, 2], 0.0)
    np.testing.assert_allclose(trial("PRS").ypr[:, 0], 0.0)
    assert trial("YRT").ypr[50, 2] < 0 < trial("YPT").ypr[50, 1]  # roll swings to -30° first
    # rates are the numerical gradient of the smoothed position
    tr = trial("YS")
    np.testing.assert_allclose(tr.ypr_rate, np.gradient(tr.ypr, tr.t, axis=0))


def test_omega_is_the_base_frame_angular_velocity():
    tr = trial("YPRS")
    k = 333
    h = 1e-6
    r1 = tr.rotation[k]
    ypr2 = tr.ypr[k] + h * tr.ypr_rate[k]
    from spmctl.rotations import rotation_from_ypr

    fd = (rotation_from_ypr(ypr2) * r1.inv()).as_rotvec() / h
    np.testing.assert_allclose(tr.omega[k], fd, atol=1e-5)
    np.testing.assert_allclose(tr.omega, omega_from_ypr_rate(tr.ypr, tr.ypr_rate))


def test_every_trial_is_feasible_for_the_device():
    for name in TRIALS:
        check_trajectory(trial(name), DEVICE, max_actuator_rate=DEVICE_LIMITS.max_rate)


def test_check_names_the_first_offending_sample():
    tr = trial("PRT")
    big = Trajectory("big", tr.t, tr.ypr * 1.5, tr.ypr_rate * 1.5)
    with pytest.raises(TrajectoryError, match="leaves the workspace at sample") as info:
        check_trajectory(big, DEVICE)
    i = info.value.index
    assert DEVICE.is_reachable(big.rotation[i - 1]) and not DEVICE.is_reachable(big.rotation[i])
    with pytest.raises(TrajectoryError, match="asks actuator"):
        check_trajectory(tr, DEVICE, max_actuator_rate=0.5)
    with pytest.raises(TrajectoryError, match="dexterous"):
        check_trajectory(tr, DEVICE, max_cond=2.0)


def test_bad_trajectories_are_rejected():
    with pytest.raises(TrajectoryError, match="unknown trial"):
        trial("XYZ")
    t = np.array([0.0, 0.1, 0.1])
    with pytest.raises(TrajectoryError, match="does not increase at sample 2"):
        Trajectory("x", t, np.zeros((3, 3)), np.zeros((3, 3)))
    with pytest.raises(TrajectoryError, match="not finite at sample 1"):
        Trajectory("x", np.arange(3.0), np.array([[0, 0, 0], [math.nan, 0, 0], [0, 0, 0]]),
                   np.zeros((3, 3)))


def test_csv_with_and_without_rates(tmp_path):
    tr = trial("YPS")
    full = tmp_path / "full.csv"
    np.savetxt(full, np.column_stack([tr.t, tr.ypr, tr.ypr_rate]), delimiter=",",
               header="t,yaw,pitch,roll,yaw_rate,pitch_rate,roll_rate", comments="")
    back = from_csv(full)
    np.testing.assert_allclose(back.ypr, tr.ypr)
    np.testing.assert_allclose(back.ypr_rate, tr.ypr_rate)
    pos = tmp_path / "pos.csv"
    np.savetxt(pos, np.column_stack([tr.t, tr.ypr]), delimiter=",", header="t,yaw,pitch,roll",
               comments="")
    derived = from_csv(pos)
    np.testing.assert_allclose(derived.ypr_rate, tr.ypr_rate, atol=1e-12)


def test_bad_csv_files_name_the_problem(tmp_path):
    p = tmp_path / "bad.csv"
    p.write_text("t,yaw,pitch\n0,0,0\n")
    with pytest.raises(TrajectoryError, match="missing column"):
        from_csv(p)
    p.write_text("t,yaw,pitch,roll\n0,0,0,0\n0.1,zero,0,0\n")
    with pytest.raises(TrajectoryError, match="line 3"):
        from_csv(p)
    with pytest.raises(TrajectoryError, match="cannot read"):
        from_csv(tmp_path / "missing.csv")


def test_calibration_sweep_is_feasible_and_not_a_trial():
    from spmctl.trajectory import calibration_sweep

    tr = calibration_sweep()
    assert tr.name not in TRIALS
    check_trajectory(tr, DEVICE, max_actuator_rate=DEVICE_LIMITS.max_rate)
    # its rates are the analytic derivative of its positions
    np.testing.assert_allclose(np.gradient(tr.ypr, tr.t, axis=0)[5:-5], tr.ypr_rate[5:-5],
                               atol=2e-3)


def test_csv_with_a_byte_order_mark_and_crlf_reads(tmp_path):
    """A spreadsheet's UTF-8 export: the BOM is not part of the first column's name (issue 12:
    it was refused as "missing column t")."""
    from spmctl.trajectory import from_csv

    p = tmp_path / "bom.csv"
    p.write_bytes(b"\xef\xbb\xbft,yaw,pitch,roll\r\n0,0,0,0\r\n0.02,0.001,0,0\r\n0.04,0.002,0,0\r\n")
    traj = from_csv(p)
    assert len(traj) == 3 and traj.ypr[2, 0] == 0.002


def test_csv_that_is_not_text_is_one_clear_error(tmp_path):
    from spmctl.errors import TrajectoryError
    from spmctl.trajectory import from_csv

    p = tmp_path / "latin1.csv"
    p.write_bytes(b"t,yaw,pitch,roll\n0,\xe9,0,0\n")
    with pytest.raises(TrajectoryError, match="UTF-8"):
        from_csv(p)


@pytest.mark.parametrize("cell", ["inf", "-inf", "nan"])
def test_csv_with_a_non_finite_value_is_one_error_without_warnings(tmp_path, cell):
    """An ``inf`` position once reached np.unwrap first: a RuntimeWarning on stderr before the
    error, so the user saw three lines instead of one."""
    import warnings

    p = tmp_path / "inf.csv"
    p.write_text(f"t,yaw,pitch,roll\n0,0,0,0\n0.02,0,{cell},0\n0.04,0,0,0\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(TrajectoryError, match="line 3") as exc:
            from_csv(p)
    assert str(p) in str(exc.value)
