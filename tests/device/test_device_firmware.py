"""The firmware state machine on the digital twin (issue 5).

Every check compares what the firmware prints or does with an independent truth: the twin's
true pose and true actuator angles (which the firmware never sees), the spec's command table
(docs/protocol.md, re-stated here), the closed-form inverse kinematics, physics at rest (gravity,
zero rate) and the twin's own clock model.
"""

from __future__ import annotations

import copy
import math
import re

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from spmctl.device.emulator import make_emulator
from spmctl.kinematics.spm import CoaxialSPM
from spmctl.errors import KinematicsError
from spmctl.rotations import (
    geodesic_error,
    rotation_from_ypr,
    tilt_angle,
    wrap_angle,
    ypr_from_rotation,
)

STEP_RAD = 2.0 * math.pi / (200 * 4 * 5.2)
"""One actuator step (rad), from the device's facts (200 steps, 4x microstepping, ratio 5.2)."""
SEED_MESSAGE = b"#E8 position commands must have less than a 40 degree slope\n"
SEED_TEXT = (b"Platform Out of Bounds! Ensure that position commands have less than a 40 degree "
             b"slope.\n")  # the seed firmware's own line, exactly (issue 12)
IDLE, HOME, POSITION, OPEN_LOOP, CLOSED_LOOP, TEST = range(6)

# the spec's command table, re-stated: the states where each command is valid
TEST_ONLY = [b"0", b"1", b"2", b")", b"!", b"@", b"A", b"G", b"K", b"F", b"f3,4"]
POSITION_ONLY = [b"MY100P0R0"]
TRAJECTORY_ONLY = [b"MY100P0R0y0p0r0"]


# ---------------------------------------------------------------------- helpers
def lines(out: bytes) -> list[bytes]:
    """Reply lines of a device output, XON/XOFF taken out."""
    out = out.replace(b"\x11", b"").replace(b"\x13", b"")
    return [x for x in out.split(b"\n") if x]


def run_until(emu, token: bytes, limit_s: float, step_s: float = 0.02):
    """Run until ``token`` appears in the output; (elapsed lab s or None, all output)."""
    out = b""
    t = 0.0
    while t < limit_s:
        emu.run_for(step_s)
        t += step_s
        out += emu.take_output()
        if token in out:
            return t, out
    return None, out


def send(emu, data: bytes, run_s: float = 0.1) -> bytes:
    emu.receive(data)
    emu.run_for(run_s)
    return emu.take_output()


def raw_arm_gaps(theta) -> np.ndarray:
    """Angular gaps (rad) between neighbouring arms, no modulo: arm i sits at eta_i - theta_i,
    so the gap from arm i to arm i+1 is 120° + theta_i - theta_{i+1}. Valid for continuous
    actuator angles (ipk with a reference), where a negative gap means crossed arms."""
    theta = np.asarray(theta, dtype=float)
    return 2.0 * math.pi / 3.0 + theta - np.roll(theta, -1)


def homed(preset="realistic", firmware="spmctl", seed=3):
    emu = make_emulator(preset, firmware, seed=seed, board=False)
    emu.receive(b"E\nH\n")
    t, out = run_until(emu, b"#F", 15.0, 0.1)
    assert t is not None, f"homing gave no #F: {out!r}"
    return emu


@pytest.fixture(scope="module")
def homed_spmctl():
    return homed("realistic", "spmctl")


@pytest.fixture(scope="module")
def homed_seed():
    return homed("realistic", "seed")


@pytest.fixture
def dev(homed_spmctl):
    """A fresh copy of a homed spmctl device (IDLE, motors on)."""
    return copy.deepcopy(homed_spmctl)


def at_position(emu, ypr_mrad=(200, 100, -50)):
    cmd = b"MY%dP%dR%d\n" % ypr_mrad
    emu.receive(b"P\n" + cmd)
    t, out = run_until(emu, b"#F", 10.0)
    assert t is not None, out
    return emu


# ---------------------------------------------------------------------- homing
@pytest.mark.parametrize("preset,firmware", [("ideal", "spmctl"), ("realistic", "spmctl"),
                                             ("realistic", "seed")])
def test_home_gives_one_F_level_and_idle(preset, firmware):
    emu = make_emulator(preset, firmware, seed=5, board=False)
    emu.receive(b"E\nS1\nH\n")
    t_f, out = run_until(emu, b"#F", 10.0)
    assert t_f is not None, out
    # the procedure: settle 0.5 s, 200 gyro samples at 208 Hz (~0.96 s), 50 filter updates
    # (1 s): #F cannot come sooner than ~2.4 s; "within a few seconds" on a level start
    assert 2.3 <= t_f <= 5.0
    out += send(emu, b"", 2.0)
    assert lines(out).count(b"#F") == 1
    assert emu.firmware.state == IDLE
    # the platform is really level (the twin's truth, not the estimate)
    assert math.degrees(float(tilt_angle(emu.twin.true_pose()))) < 0.5
    # the actuator counts were reset at #F: telemetry right after it reads 0 steps
    got = lines(out)
    after = [x for x in got[got.index(b"#F") + 1:] if x.startswith(b"#S")]
    assert after and int(after[0].split(b",")[1]) == IDLE
    assert after[0].split(b",")[6:9] == [b"0", b"0", b"0"]


def test_home_from_a_tilted_start_drives_level():
    emu = make_emulator("ideal", "spmctl", seed=1, start="power_up", board=False)
    emu.receive(b"E\nH\n")
    assert run_until(emu, b"#F", 10.0)[0] is not None
    emu.receive(b"P\nMY0P300R200\n")
    assert run_until(emu, b"#F", 10.0)[0] is not None
    assert math.degrees(float(tilt_angle(emu.twin.true_pose()))) > 15
    emu.receive(b"H\n")
    t, out = run_until(emu, b"#F", 10.0)
    assert t is not None and lines(out).count(b"#F") == 1
    assert math.degrees(float(tilt_angle(emu.twin.true_pose()))) < 0.5


# ---------------------------------------------------------------------- POSITION
@pytest.mark.parametrize("ypr_mrad", [(300, 200, -100), (-400, -150, 250), (2000, 0, 0)])
def test_position_move_reports_F_on_arrival(dev, ypr_mrad):
    target = rotation_from_ypr(np.array(ypr_mrad) / 1000.0)
    start = dev.twin.true_pose()
    dev.receive(b"P\nMY%dP%dR%d\n" % ypr_mrad)
    t, out = run_until(dev, b"#F", 15.0)
    assert t is not None, out
    assert lines(out) == [b"#F"]
    # arrived when it says so: within 0.5° of the target (estimation and build errors)
    err = float(geodesic_error(target, dev.twin.true_pose()))
    assert err < math.radians(0.5), math.degrees(err)
    # and it really travelled (the #F is not printed before arrival)
    assert float(geodesic_error(target, start)) > math.radians(10)
    # holds there, no second #F
    assert b"#F" not in send(dev, b"", 1.0)
    assert float(geodesic_error(target, dev.twin.true_pose())) < math.radians(0.5)


def test_position_F_not_before_arrival(dev):
    target = rotation_from_ypr([0.0, 0.35, 0.0])
    dev.receive(b"P\nMY0P350R0\n")
    errs = []
    out = b""
    for _ in range(500):
        dev.run_for(0.02)
        out += dev.take_output()
        errs.append(float(geodesic_error(target, dev.twin.true_pose())))
        if b"#F" in out:
            break
    assert b"#F" in out
    # the error decreased to below 0.2° (+ estimation error) only at the end
    assert errs[0] > math.radians(15)
    assert errs[-1] < math.radians(0.5)
    assert all(e > math.radians(1.0) for e in errs[:-20])


# ---------------------------------------------------------------------- invalid in state
def _enter(emu, state):
    if state == POSITION:
        at_position(emu)
    elif state == CLOSED_LOOP:
        send(emu, b"C\n")
    elif state == OPEN_LOOP:
        send(emu, b"O\n")
    elif state == TEST:
        send(emu, b"T\n")
    assert emu.firmware.state == state


INVALID = {
    IDLE: TEST_ONLY + POSITION_ONLY + TRAJECTORY_ONLY,
    POSITION: TEST_ONLY + TRAJECTORY_ONLY,
    CLOSED_LOOP: TEST_ONLY + POSITION_ONLY,
    OPEN_LOOP: TEST_ONLY + POSITION_ONLY,
    TEST: POSITION_ONLY + TRAJECTORY_ONLY,
}


@pytest.mark.parametrize("state", list(INVALID), ids=lambda s: ["IDLE", "HOME", "POSITION",
                                                                "OPEN", "CLOSED", "TEST"][s])
def test_invalid_in_state_gives_one_E7_and_no_motion(dev, state):
    _enter(dev, state)
    for cmd in INVALID[state]:
        before = dev.twin.true_actuator_angles().copy()
        out = send(dev, cmd + b"\n", 0.1)
        got = lines(out)
        assert len(got) == 1 and got[0].startswith(b"#E7 "), (cmd, out)
        assert dev.firmware.state == state
        np.testing.assert_array_equal(dev.twin.true_actuator_angles(), before, err_msg=cmd)


def test_invalid_in_home_state_does_not_disturb_homing(homed_spmctl):
    emu = copy.deepcopy(homed_spmctl)
    emu.receive(b"H\n")
    emu.run_for(0.1)
    assert emu.firmware.state == HOME
    out = send(emu, b"0\nMY1P2R3\nA\n", 0.2)
    assert [x[:3] for x in lines(out)] == [b"#E7"] * 3
    t, out = run_until(emu, b"#F", 10.0)
    assert t is not None and emu.firmware.state == IDLE


def test_valid_commands_are_accepted_silently(dev):
    """The other side of the E7 test: commands valid in a state print nothing and change it."""
    for cmd, state in [(b"P", POSITION), (b"C", CLOSED_LOOP), (b"O", OPEN_LOOP), (b"T", TEST),
                       (b"I", IDLE)]:
        assert send(dev, cmd + b"\n") == b""
        assert dev.firmware.state == state


# ---------------------------------------------------------------------- workspace safety
def _outside(spm: CoaxialSPM, ypr) -> bool:
    """Independent oracle: unreachable, or two arms closer than 25° (crossed arms included)."""
    rot = rotation_from_ypr(ypr)
    if not spm.is_reachable(rot):
        return True
    theta = spm.ipk(rot, reference=np.full(3, spm.actuator_origin))
    return bool(np.min(raw_arm_gaps(theta)) < math.radians(25.0))


@pytest.mark.parametrize("ypr_deg", [(0, 50, 0), (0, 0, 50), (30, -50, 20), (0, 60, 0),
                                     (0, -50, 0), (0, 35, 0), (90, 20, -30), (0, 0, -50)])
def test_workspace_rule_matches_kinematics(dev, ypr_deg):
    """spmctl checks an M target before moving: outside -> #E8, motors off, IDLE, no motion;
    inside -> it goes there (a 50° slope is inside in some directions: the rule is the
    kinematics and the 25° arm gap, not the slope)."""
    ypr = np.radians(ypr_deg)
    outside = _outside(CoaxialSPM.device(), ypr)
    at_position(dev, (0, 0, 0))
    before = dev.twin.true_actuator_angles().copy()
    cmd = b"MY%dP%dR%d\n" % tuple(int(round(v * 1000)) for v in ypr)
    dev.receive(cmd)
    t, out = run_until(dev, b"#", 12.0)
    if outside:
        assert out == SEED_MESSAGE
        assert dev.firmware.state == IDLE
        assert not dev.twin.motors_enabled
        np.testing.assert_array_equal(dev.twin.true_actuator_angles(), before)
        # motors stay off: nothing moves later either
        send(dev, b"", 0.5)
        np.testing.assert_array_equal(dev.twin.true_actuator_angles(), before)
    else:
        assert out == b"#F\n"
        assert float(geodesic_error(rotation_from_ypr(ypr), dev.twin.true_pose())) < 0.01


def test_fifty_degree_pitch_crosses_arms():
    """The case the firmware got wrong: at 50° pitch the pose is reachable but arm 1 passes
    arm 2 (gap -4°); a modulo-2π gap read that as 356° and let the move through."""
    spm = CoaxialSPM.device()
    rot = rotation_from_ypr(np.radians([0, 50, 0]))
    assert spm.is_reachable(rot)
    gaps = raw_arm_gaps(spm.ipk(rot, reference=np.full(3, spm.actuator_origin)))
    assert gaps.min() < 0
    np.testing.assert_allclose(gaps.sum(), 2 * math.pi)


def test_trajectory_sample_outside_workspace_stops(dev):
    send(dev, b"C\n")
    before = dev.twin.true_actuator_angles().copy()
    out = send(dev, b"MY0P0R873y0p0r0\n", 0.2)
    assert out == SEED_MESSAGE
    assert dev.firmware.state == IDLE and not dev.twin.motors_enabled
    np.testing.assert_array_equal(dev.twin.true_actuator_angles(), before)


def test_seed_firmware_notices_out_of_bounds_on_the_way(homed_seed):
    """The seed checks no target: it drives towards 50° pitch and stops with the seed's message
    when the table has no solution or the arms get within 25°."""
    emu = copy.deepcopy(homed_seed)
    emu.receive(b"P\nMY0P873R0\n")
    t, out = run_until(emu, b"Platform Out of Bounds", 10.0)
    assert t is not None and out.endswith(SEED_TEXT) and lines(out) == [SEED_TEXT[:-1]]
    assert emu.firmware.state == IDLE and not emu.twin.motors_enabled
    tilt = math.degrees(float(tilt_angle(emu.twin.true_pose())))
    assert 30 < tilt < 50
    theta = emu.twin.true_actuator_angles()
    before = theta.copy()
    send(emu, b"", 0.5)
    np.testing.assert_array_equal(emu.twin.true_actuator_angles(), before)


# ---------------------------------------------------------------------- stopping
@pytest.mark.parametrize("firmware", ["spmctl", "seed"])
def test_D_stops_motion(firmware, homed_spmctl, homed_seed):
    emu = copy.deepcopy(homed_spmctl if firmware == "spmctl" else homed_seed)
    emu.receive(b"P\nMY-1500P0R0\n")
    emu.run_for(0.5)
    a = emu.twin.true_actuator_angles().copy()
    emu.run_for(0.2)
    assert np.max(np.abs(emu.twin.true_actuator_angles() - a)) > 0.02  # it is moving
    emu.receive(b"D\n")
    emu.run_for(0.05)
    stopped = emu.twin.true_actuator_angles().copy()
    emu.run_for(1.0)
    np.testing.assert_array_equal(emu.twin.true_actuator_angles(), stopped)
    assert not emu.twin.motors_enabled
    assert b"#F" not in emu.take_output()


def test_I_stops_a_trajectory(dev):
    send(dev, b"C\n")
    dev.receive(b"".join(b"MY%dP0R0y500p0r0\n" % (10 * k) for k in range(10)))
    dev.run_for(0.1)
    dev.receive(b"I\n")
    dev.run_for(0.05)
    assert dev.firmware.state == IDLE
    a = dev.twin.true_actuator_angles().copy()
    dev.run_for(0.5)
    np.testing.assert_array_equal(dev.twin.true_actuator_angles(), a)
    # spmctl: I acts at once and throws the queued samples away
    assert dev.firmware.fifo.size_bytes == 0


# ---------------------------------------------------------------------- TEST mode
@pytest.mark.parametrize("cmd,motor", [(b"0", 0), (b"1", 1), (b"2", 2), (b")", 0), (b"!", 1),
                                       (b"@", 2)])
def test_motor_test_moves_only_that_motor(dev, cmd, motor):
    send(dev, b"T\n")
    before = dev.twin.true_actuator_angles().copy()
    assert send(dev, cmd + b"\n", 1.5) == b""
    delta = dev.twin.true_actuator_angles() - before
    others = [k for k in range(3) if k != motor]
    np.testing.assert_array_equal(delta[others], 0.0)
    # 200 steps/s for 0.5 s (one tick either way): ~100 steps, positive direction
    assert 95 * STEP_RAD <= delta[motor] <= 106 * STEP_RAD, delta[motor] / STEP_RAD
    # and it stops by itself
    a = dev.twin.true_actuator_angles().copy()
    dev.run_for(0.5)
    np.testing.assert_array_equal(dev.twin.true_actuator_angles(), a)


def test_motor_test_without_power_does_not_move(dev):
    send(dev, b"D\nT\n")
    before = dev.twin.true_actuator_angles().copy()
    send(dev, b"0\n1\n2\n", 1.5)
    np.testing.assert_array_equal(dev.twin.true_actuator_angles(), before)


def _ints(line: bytes, prefix: bytes) -> list[int]:
    assert line.startswith(prefix), line
    body = line[len(prefix):]
    assert re.fullmatch(rb"-?\d+(,-?\d+)*", body), line
    return [int(x) for x in body.split(b",")]


def test_readings_at_rest(dev):
    """A, G, K at rest, level: gravity along body z, zero rate, estimate = true pose."""
    send(dev, b"T\n", 0.5)
    acc = np.array(_ints(lines(send(dev, b"A\n"))[0], b"#A")) / 1000.0  # mm/s^2 -> m/s^2
    assert abs(np.linalg.norm(acc) - 9.80665) < 0.1
    assert acc[2] > 9.7 and np.hypot(acc[0], acc[1]) < 0.15
    gyro = np.array(_ints(lines(send(dev, b"G\n"))[0], b"#G")) / 1e6  # urad/s -> rad/s
    assert np.linalg.norm(gyro) < 0.01
    q = np.array(_ints(lines(send(dev, b"K\n"))[0], b"#K")) / 1e6  # w, x, y, z
    assert abs(np.linalg.norm(q) - 1) < 1e-5
    est = Rotation.from_quat([q[1], q[2], q[3], q[0]])
    assert float(geodesic_error(dev.twin.true_pose(), est)) < math.radians(0.5)


def test_readings_follow_a_tilt(dev):
    at_position(dev, (0, 300, 0))
    send(dev, b"T\n", 0.5)
    acc = np.array(_ints(lines(send(dev, b"A\n"))[0], b"#A")) / 1000.0
    # gravity seen from the platform: R^T (0, 0, g) (the specific force at rest)
    expected = dev.twin.true_pose().inv().apply([0.0, 0.0, 9.80665])
    assert np.linalg.norm(acc - expected) < 0.15


def _table_yaw(i: int, j: int, table) -> float | None:
    """Independent value of yaw-table cell (i, j): forward kinematics at its actuator angles."""
    spm = CoaxialSPM(*table.geometry)
    theta = np.array([table.origin, table.start + i * table.step, table.start + j * table.step])
    try:
        pose = spm.fpk(theta)
    except KinematicsError:  # no pose for this cell
        return None
    return float(ypr_from_rotation(pose)[0])


def test_table_prints(homed_seed):
    emu = copy.deepcopy(homed_seed)
    send(emu, b"T\n")
    table = emu.firmware.table
    # F: the cell of the actuator angles now (level, yaw ~0: the home cell's yaw is small)
    got = lines(send(emu, b"F\n"))
    assert len(got) == 1
    i, j, yaw = got[0][2:].split(b",")
    assert yaw != b"N" and abs(int(yaw)) < 60  # mrad, within a few 2° cells of yaw 0
    # f i,j: the cell's value matches forward kinematics at the cell's corner angles
    checked = 0
    for i, j in [(int(i), int(j)), (90, 90), (10, 170), (0, 0), (45, 135)]:
        out = lines(send(emu, b"f%d,%d\n" % (i, j)))
        assert len(out) == 1 and out[0].startswith(b"#L%d,%d," % (i, j)), out
        value = out[0].split(b",")[2]
        ref = _table_yaw(i, j, table)
        if value != b"N" and ref is not None:
            assert abs(wrap_angle(int(value) / 1000.0 - ref)) < 2e-3, (i, j)
            checked += 1
    assert checked >= 1
    # beyond the 180 x 180 table: #E3, one line
    out = lines(send(emu, b"f180,0\n"))
    assert len(out) == 1 and out[0].startswith(b"#E3 ")


# ---------------------------------------------------------------------- telemetry and clock
TELEMETRY = re.compile(rb"#S(\d+),(\d),(-?\d+),(-?\d+),(-?\d+),(-?\d+),(-?\d+),(-?\d+),(-?\d+),"
                       rb"(\d+)")


def test_telemetry_lines_parse_and_match_truth(dev):
    at_position(dev, (150, -100, 80))
    theta_home = dev.twin.true_actuator_angles() - (
        dev.twin.step_counts() - dev.firmware.count_offset) * STEP_RAD
    out = send(dev, b"S1\n", 1.0)
    tele = [TELEMETRY.fullmatch(x) for x in lines(out)]
    assert tele and all(m is not None for m in tele)
    vals = np.array([[int(g) for g in m.groups()] for m in tele])
    assert 48 <= len(vals) <= 51  # 50 per second of device time
    assert np.all(vals[:, 1] == POSITION)
    np.testing.assert_allclose(np.diff(vals[:, 0]), 20000, atol=1)  # one per 20 ms tick
    q = vals[:, 2:6] / 1e6
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=3e-6)
    est = Rotation.from_quat(q[-1, [1, 2, 3, 0]])
    assert float(geodesic_error(dev.twin.true_pose(), est)) < math.radians(0.5)
    # counts since homing = true actuator travel since homing, in steps
    travel = (dev.twin.true_actuator_angles() - theta_home) / STEP_RAD
    np.testing.assert_allclose(vals[-1, 6:9], travel, atol=1.0)
    assert np.all(vals[:, 9] == 0)  # nothing queued
    # S0 stops them, S gives one, S5 one every 5 ticks
    send(dev, b"S0\n", 0.05)
    assert not send(dev, b"", 0.5)
    assert len(lines(send(dev, b"S\n", 0.5))) == 1
    n = len(lines(send(dev, b"S5\n", 1.0)))
    assert 9 <= n <= 11


@pytest.mark.parametrize("preset", ["realistic", "thesis"])
def test_clock_query_monotonic_and_tracks_mcu_clock(preset):
    emu = make_emulator(preset, "spmctl", seed=2, board=False)
    rng = np.random.default_rng(7)
    lab, dev_t = [], []
    for tag in range(1, 80):
        emu.run_for(float(rng.uniform(0.0, 0.2)))  # lands between ticks too
        out = lines(send(emu, b"Q%d\n" % tag, 0.0))
        assert len(out) == 1
        m = re.fullmatch(rb"#Q(\d+),(\d+)", out[0])
        assert m and int(m.group(1)) == tag
        lab.append(emu.true_time)
        dev_t.append(int(m.group(2)) * 1e-6)
    dev_t = np.array(dev_t)
    assert np.all(np.diff(dev_t) >= 0)
    # the twin's clock model says what the MCU read at that lab time
    truth = np.asarray(emu.twin.clock.device_from_true(np.array(lab)))
    np.testing.assert_allclose(dev_t, truth, atol=5e-6)
    rate = np.polyfit(lab, dev_t, 1)[0]
    if preset == "thesis":
        assert abs(rate - 1.0) > 1e-3  # the seed's dilation is visible to the host


def test_clock_query_answered_at_once_behind_a_full_fifo(dev):
    send(dev, b"C\n")
    dev.receive(b"".join(b"MY0P0R0y0p0r0\n" for _ in range(30)))
    out = dev.take_output()
    dev.receive(b"Q9\n")
    out = lines(dev.take_output())  # before any tick
    assert [x.split(b",")[0] for x in out] == [b"#Q9"]


def test_calibrated_firmware_without_its_estimation_log_acts_the_same():
    """The fused filter beside the calibrated model serves its log alone: turned off
    (``log_estimation``, as a sweep does) the device prints, steps and moves the same."""
    from spmctl.calibration import Calibration

    twin = make_emulator("realistic", "spmctl", seed=3, board=False).twin
    cal = Calibration.from_mechanism(twin.mechanism, twin.nominal)
    emu = make_emulator("realistic", "spmctl", seed=3, board=False, calibration=cal)
    emu.receive(b"E\nH\n")
    assert run_until(emu, b"#F", 15.0, 0.1)[0] is not None
    quiet = copy.deepcopy(emu)
    quiet.firmware.log_estimation = False
    logged = len(emu.firmware.estimation_log)
    outs = []
    for dev in (emu, quiet):
        out = send(dev, b"S1\nC\n")  # a telemetry line (pose, counts) every tick
        for k in range(40):  # a slow yaw-pitch sweep, one line a tick
            y, p = 200 * math.sin(0.05 * k), 100 * math.sin(0.03 * k)
            out += send(dev, b"MY%dP%dR0y%dp%dr0\n" % (y, p, 10 * math.cos(0.05 * k),
                                                      3 * math.cos(0.03 * k)), 0.02)
        outs.append((out, dev.twin.true_actuator_angles().tolist(),
                     dev.firmware.estimate.as_quat().tolist(), dev.firmware.state))
    assert outs[0] == outs[1] and outs[0][3] == CLOSED_LOOP and outs[0][0].count(b"#S") > 40
    assert len(emu.firmware.estimation_log) > logged + 100
    assert len(quiet.firmware.estimation_log) == logged
