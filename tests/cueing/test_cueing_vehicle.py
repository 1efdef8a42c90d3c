"""Reading drive recordings in every documented form; bad files give one clear error."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from spmctl.cueing import manoeuvre, read_vehicle_csv
from spmctl.errors import CueingError
from spmctl.units import STANDARD_GRAVITY as GRAVITY


def _write(path, header, rows):
    path.write_text(header + "\n" + "\n".join(",".join(f"{x:.9g}" for x in r) for r in rows)
                    + "\n")
    return path


def _t(n=200, rate=100.0):
    return np.arange(n) / rate


def test_canonical_round_trip(tmp_path):
    veh = manoeuvre("lane-change").vehicle
    back = read_vehicle_csv(veh.write_csv(tmp_path / "drive.csv"))
    assert np.allclose(back.specific_force, veh.specific_force, atol=1e-6)
    assert np.allclose(back.omega_body, veh.omega_body, atol=1e-6)


def test_g_units_and_deg_per_s(tmp_path):
    t = _t()
    ax = -0.5 * np.ones_like(t)
    rows = np.column_stack([t, ax, 0 * t, np.ones_like(t), 0 * t, 0 * t, 10 + 0 * t])
    v = read_vehicle_csv(_write(tmp_path / "g.csv", "t,ax_g,ay_g,az_g,wx_dps,wy_dps,wz_dps",
                                rows))
    assert np.allclose(v.specific_force[:, 0], -0.5 * GRAVITY)
    assert np.allclose(v.omega_body[:, 2], math.radians(10.0))


def test_can_longitudinal_lateral_only(tmp_path):
    t = _t()
    rows = np.column_stack([t, -0.3 + 0 * t, 0.2 + 0 * t, 0.1 + 0 * t])
    v = read_vehicle_csv(_write(tmp_path / "can.csv", "Time,Long_G,Lat_G,Yaw_Rate", rows))
    assert np.allclose(v.specific_force, [-0.3 * GRAVITY, 0.2 * GRAVITY, GRAVITY])
    assert np.allclose(v.omega_body, [0.0, 0.0, 0.1])
    assert any("+g assumed" in n for n in v.notes)


def test_orientation_log_gives_gravity_and_rate(tmp_path):
    """Independent truth: a roll at a constant rate on a 10 % grade."""
    t = _t(300)
    pitch = -math.atan(0.1) * np.ones_like(t)
    roll = 0.2 * t
    yaw = 0.1 * t
    rows = np.column_stack([t, np.degrees(roll), np.degrees(pitch), np.degrees(yaw)])
    v = read_vehicle_csv(_write(tmp_path / "att.csv", "t,roll_deg,pitch_deg,yaw_deg", rows))
    rot = Rotation.from_euler("ZYX", np.column_stack([yaw, pitch, roll]))
    assert np.allclose(v.specific_force, rot.inv().apply([0, 0, GRAVITY]), atol=1e-9)
    # body rate of R = Rz(yaw) Ry(pitch) Rx(roll) with constant pitch: analytic
    expect = np.column_stack([0.2 - 0.1 * np.sin(pitch), 0.1 * np.cos(pitch) * np.sin(roll),
                              0.1 * np.cos(pitch) * np.cos(roll)])
    assert np.allclose(v.omega_body[2:-2], expect[2:-2], atol=1e-4)
    # the same from a quaternion log, with a gravity-free acceleration added
    q = rot.as_quat()
    lin = np.tile([1.0, 0.0, 0.0], (len(t), 1))
    rows = np.column_stack([t, q, lin])
    v2 = read_vehicle_csv(_write(tmp_path / "q.csv", "t,qx,qy,qz,qw,lin_ax,lin_ay,lin_az", rows))
    assert np.allclose(v2.specific_force, v.specific_force + lin, atol=1e-9)


@pytest.mark.parametrize("header,rows,fragment", [
    ("time_of_day,ax,ay,az", [[0, 0, 0, 9.8], [1, 0, 0, 9.8]], "no time column"),
    ("t,ax,ay", [[0, 0, 0], [0.01, 0, 0]], None),  # CAN-like: fine
    ("t,ax,ay,az", [[0, 0, 0, 9.8], [0, 0, 0, 9.8]], "does not increase"),
    ("t,ax,ay,az", [[0, 0, 0, 1.0], [0.01, 0, 0, 1.0], [0.02, 0, 0, 1.0]], "look like g"),
    ("t,ax_g,ay_g,az_g", [[0, 0, 0, 9.8], [0.01, 0, 0, 9.8]], "above 5 g"),
    ("t,wx,wy,wz", [[0, 0, 0, 57.0], [0.01, 0, 0, 57.0]], "deg/s"),
    ("t,ax,ay,az,wx", [[0, 0, 0, 9.8, 0], [0.01, 0, 0, 9.8, 0]], "missing wy, wz"),
    ("t,speed", [[0, 1], [0.01, 1]], "no motion columns"),
    ("t,lin_ax,lin_ay,lin_az", [[0, 0, 0, 0], [0.01, 0, 0, 0]], "needs the orientation"),
    # times in nanoseconds once reached the filters as an internal LinAlgError; one gap of
    # 10^7 s was resampled at the cue rate and never finished
    ("t,ax,ay,az", [[0, 0, 0, 9.8], [1e-11, 0, 0, 9.8], [2e-11, 0, 0, 9.8]], "unit mix-up"),
    ("t,ax,ay,az", [[0.01 * i, 0, 0, 9.8] for i in range(5)] + [[1e7, 0, 0, 9.8]], "gap of"),
])
def test_bad_files_one_line(tmp_path, header, rows, fragment):
    p = _write(tmp_path / "bad.csv", header, rows)
    if fragment is None:
        read_vehicle_csv(p)
        return
    with pytest.raises(CueingError) as exc:
        read_vehicle_csv(p)
    msg = str(exc.value)
    assert fragment in msg and "\n" not in msg


def test_unreadable_and_non_numeric(tmp_path):
    with pytest.raises(CueingError, match="no such file"):
        read_vehicle_csv(tmp_path / "absent.csv")
    p = tmp_path / "text.csv"
    p.write_text("t,ax,ay,az\n0,0,0,9.8\n0.01,zero,0,9.8\n")
    with pytest.raises(CueingError, match="column 'ax' has no number at line 3"):
        read_vehicle_csv(p)
    p.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(CueingError):
        read_vehicle_csv(p)
