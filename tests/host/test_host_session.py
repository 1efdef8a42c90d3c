"""The host session against the emulated device on the virtual clock (issue 5): stopping on a
pulled link, on Ctrl-C, on a timeout and on a device error, flow control at and beyond the
seed's 2x send rate, the recording, and the clock-rate fit.

The truth here is what the device really received and did (the firmware is instrumented in the
test to count the trajectory samples it executed, the twin says whether motors are on and what
its clock read), and the run folder read back from disk.
"""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from spmctl import protocol as P
from spmctl.device.emulator import LoopbackLink, make_emulator
from spmctl.host.session import SessionSettings, fit_clock_rate, run_session
from spmctl.trajectory import Trajectory, trial

SHORT = trial("YPRT", duration_s=6.0)
"""The YPRT waves, 6 s (301 samples): a session in about 2 s of wall time."""
IDLE, OPEN_LOOP = 0, 3


# ---------------------------------------------------------------------- helpers
def read_serial(run_dir) -> list[dict]:
    with open(run_dir / "serial.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def read_telemetry(run_dir) -> list[dict]:
    with open(run_dir / "telemetry.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def read_meta(run_dir) -> dict:
    return json.loads((run_dir / "meta.json").read_text())


def tx(rows) -> list[str]:
    return [r["text"] for r in rows if r["dir"] == "tx"]


def trajectory_tx(rows) -> list[str]:
    """The trajectory samples sent: M lines with six fields."""
    return [t for t in tx(rows) if t.startswith("M") and "y" in t]


def instrument(emu) -> dict:
    """Count what the firmware executes (its own view, not the host's)."""
    seen = {"moves": 0, "commands": []}
    original = emu.firmware.execute

    def execute(cmd):
        if isinstance(cmd, P.MoveTrajectory):
            seen["moves"] += 1
        seen["commands"].append(type(cmd).__name__)
        original(cmd)

    emu.firmware.execute = execute
    return seen


def device(firmware="spmctl", preset="realistic", seed=4):
    emu = make_emulator(preset, firmware, seed=seed, board=False)
    return emu, LoopbackLink(emu), instrument(emu)


def settings(**kw) -> SessionSettings:
    base = dict(home_timeout_s=20.0, move_timeout_s=20.0)
    base.update(kw)
    return SessionSettings(**base)


def assert_stopped_safely(rows, emu):
    """I then D are the last two commands sent, and the device is idle with motors off."""
    assert tx(rows)[-2:] == ["I", "D"]
    assert emu.firmware.state == IDLE
    assert not emu.twin.motors_enabled


# ---------------------------------------------------------------------- pulled link
def test_link_cut_mid_stream_stops_and_keeps_the_recording(tmp_path):
    emu, link, seen = device()
    at_cut = {}

    def progress(k, n):
        if k == n // 2:
            at_cut["k"] = k
            at_cut["rows_on_disk"] = len(read_serial(tmp_path))
            link.cut()

    res = run_session(link, SHORT, tmp_path, settings(), progress=progress)
    assert res.outcome == "link-lost"
    assert "cut" in res.message and "could not stop the device" in res.message
    rows = read_serial(tmp_path)
    # everything up to the cut is on disk: the rows written before the cut were already there
    # while the session ran (flushed as it went), and nothing was sent after the cut
    assert at_cut["rows_on_disk"] >= 10
    assert len(trajectory_tx(rows)) == at_cut["k"] == res.trajectory_lines // 2
    assert rows[-1]["dir"] == "note" and rows[-1]["text"].startswith("link-lost:")
    assert tx(rows)[-1].startswith("M")  # no I/D could go out
    assert any(r["dir"] == "rx" and r["text"] == "#F" for r in rows)
    assert len(read_telemetry(tmp_path)) > 100
    meta = read_meta(tmp_path)
    assert meta["outcome"] == "link-lost" and meta["trajectory_lines"] == res.trajectory_lines
    assert meta["result"]["lines_sent"] == res.lines_sent
    # the device got exactly what was sent before the cut, and used it all
    emu.run_for(2.0)
    assert seen["moves"] == at_cut["k"]


@pytest.mark.parametrize("firmware", ["spmctl", "seed"])
def test_device_after_a_pulled_link(tmp_path, firmware):
    """Open loop: after the host is gone the spmctl firmware holds the last reference pose
    (no feedforward); the seed's keeps its last rate and drives on (the documented difference
    of the ``held-rate`` feedforward policy). The cut comes mid-ramp, where the reference rate is high."""
    emu, link, _ = device(firmware)
    cut_at = 50 + int(np.argmax(np.abs(SHORT.ypr_rate[50:150, 0])))

    def progress(k, n):
        if k == cut_at:
            link.cut()

    res = run_session(link, SHORT, tmp_path, settings(telemetry_period_ticks=None, mode="open",
                                                      clock_correction=False),
                      progress=progress)
    assert res.outcome == "link-lost"
    at_cut = emu.twin.true_actuator_angles().copy()
    emu.run_for(1.0)  # spmctl: the queued samples are used up
    a = emu.twin.true_actuator_angles().copy()
    emu.run_for(2.0)
    out = emu.take_output()
    if firmware == "spmctl":
        np.testing.assert_array_equal(emu.twin.true_actuator_angles(), a)
        assert b"#E" not in out and emu.firmware.state == OPEN_LOOP
    else:
        # it ran on at the last rate until the platform left the workspace
        assert np.max(np.abs(emu.twin.true_actuator_angles() - at_cut)) > 0.3
        assert out == P.SEED_OUT_OF_BOUNDS_TEXT.encode() + b"\n"  # the seed's words
        assert emu.firmware.state == IDLE and not emu.twin.motors_enabled


# ---------------------------------------------------------------------- Ctrl-C
def test_ctrl_c_stops_with_I_and_D(tmp_path):
    emu, link, seen = device()

    def progress(k, n):
        if k == 100:
            raise KeyboardInterrupt

    res = run_session(link, SHORT, tmp_path, settings(), progress=progress)
    assert res.outcome == "interrupted" and "Ctrl-C" in res.message
    rows = read_serial(tmp_path)
    notes = [i for i, r in enumerate(rows) if r["dir"] == "note"
             and r["text"].startswith("interrupted")]
    assert len(notes) == 1
    after = [r["text"] for r in rows[notes[0]:] if r["dir"] == "tx"]
    assert after == ["I", "D"]
    assert len(trajectory_tx(rows)) == 100
    assert_stopped_safely(rows, emu)
    # spmctl: I acts at once, the queued samples are thrown away, nothing moves any more
    assert seen["moves"] <= 100
    a = emu.twin.true_actuator_angles().copy()
    emu.run_for(1.0)
    np.testing.assert_array_equal(emu.twin.true_actuator_angles(), a)
    assert read_meta(tmp_path)["outcome"] == "interrupted"


# ---------------------------------------------------------------------- timeout, device error
def test_home_timeout(tmp_path):
    emu, link, _ = device()
    res = run_session(link, SHORT, tmp_path, settings(home_timeout_s=1.0))
    assert res.outcome == "timeout" and "#F" in res.message
    rows = read_serial(tmp_path)
    assert_stopped_safely(rows, emu)
    assert not trajectory_tx(rows)
    assert read_meta(tmp_path)["outcome"] == "timeout"


def _into_the_wall() -> Trajectory:
    """Pitch ramps from 0 to 50° in 3 s: outside the workspace (arms cross) after ~2.5 s."""
    t = np.arange(0, 4.0 + 1e-9, 0.02)
    pitch = np.radians(50.0) * np.clip(t / 3.0, 0, 1)
    ypr = np.column_stack([np.zeros_like(t), pitch, np.zeros_like(t)])
    return Trajectory("wall", t, ypr, np.gradient(ypr, t, axis=0))


def test_device_error_stops_the_session(tmp_path):
    emu, link, _ = device()
    res = run_session(link, _into_the_wall(), tmp_path, settings())
    assert res.outcome == "device-error"
    assert "#E8" in res.message and P.OUT_OF_BOUNDS_MESSAGE in res.message
    rows = read_serial(tmp_path)
    assert any(r["dir"] == "rx" and r["text"].startswith("#E8 ") for r in rows)
    assert_stopped_safely(rows, emu)
    assert read_meta(tmp_path)["outcome"] == "device-error"


def test_settings_are_checked():
    with pytest.raises(ValueError, match="mode"):
        SessionSettings(mode="sideways")
    with pytest.raises(ValueError, match="send_rate_hz"):
        SessionSettings(send_rate_hz=0)
    with pytest.raises(ValueError, match="settle_s"):
        SessionSettings(settle_s=-1)


# ---------------------------------------------------------------------- flow control
@pytest.mark.parametrize("rate_hz", [100.0, 1000.0])
def test_flow_control_never_overflows(tmp_path, rate_hz):
    """The seed sent at 2x the sample rate (100 Hz) and let XON/XOFF pace it; even at 20x the
    host keeps the FIFO under its limit with the seed's watermarks and nothing is lost."""
    emu, link, seen = device()
    res = run_session(link, SHORT, tmp_path, settings(send_rate_hz=rate_hz))
    assert res.outcome == "completed", res.message
    assert res.xoff_count > 0 and res.xon_count == res.xoff_count
    assert emu.firmware.fifo.dropped == 0
    rows = read_serial(tmp_path)
    assert not [r for r in rows if r["dir"] == "rx" and r["text"].startswith("#E")]
    assert len(trajectory_tx(rows)) == res.trajectory_lines == seen["moves"]
    fifo = [int(r["fifo"]) for r in read_telemetry(tmp_path)]
    # on a link with no latency the host stops at the first XOFF: at most one line above 512
    assert max(fifo) <= P.FIFO_HIGH_WATER_BYTES + 32 <= P.FIFO_CAPACITY_BYTES
    # XOFF ... XON brackets in which the host sent nothing
    paused = False
    for r in rows:
        if r["dir"] in ("xoff", "xon"):
            assert paused == (r["dir"] == "xon")
            paused = r["dir"] == "xoff"
        elif r["dir"] == "tx":
            assert not paused, r


def test_a_host_that_ignores_xoff_overflows():
    """The control for the test above: writing at 2x without honouring XOFF fills the FIFO
    (1024 B) in about a second, and the device drops and reports what does not fit."""
    emu = make_emulator("realistic", "spmctl", seed=4, board=False)
    emu.receive(b"E\nH\n")
    for _ in range(100):
        emu.run_for(0.1)
        if b"#F" in emu.take_output():
            break
    emu.receive(b"C\n")
    emu.run_for(0.1)
    lines = [P.encode_command(m) for m in
             [P.MoveTrajectory(tuple(p), tuple(r)) for p, r in zip(SHORT.ypr, SHORT.ypr_rate)]]
    out = b""
    for i, line in enumerate(lines[:200]):
        emu.receive(line)
        emu.run_for(0.01)  # 100 Hz
        out += emu.take_output()
    assert b"\x13" in out
    assert emu.firmware.fifo.dropped > 0
    assert out.count(b"#E9 ") == emu.firmware.fifo.dropped


def test_recording_is_on_disk_while_the_session_runs(tmp_path):
    emu, link, _ = device()
    seen_on_disk = []

    def progress(k, n):
        if k in (1, 50, 150):
            seen_on_disk.append((k, len(trajectory_tx(read_serial(tmp_path)))))
        if k == 150:
            raise KeyboardInterrupt

    run_session(link, SHORT, tmp_path, settings(), progress=progress)
    assert seen_on_disk == [(1, 1), (50, 50), (150, 150)]


# ---------------------------------------------------------------------- clock rate
def test_fit_clock_rate_synthetic():
    rng = np.random.default_rng(3)
    t_send = np.sort(rng.uniform(0, 10, 40))
    rtt = rng.uniform(0.001, 0.004, 40)
    rtt[::5] += 0.05  # a few slow round trips
    t_recv = t_send + rtt
    rate = 1.004
    t_device = 7.0 + rate * (t_send + 0.0012)  # the device answered early in each trip
    fitted = fit_clock_rate(t_send, t_recv, t_device)
    assert abs(fitted - rate) < 2e-4
    assert fit_clock_rate(t_send[:2], t_recv[:2], t_device[:2]) is None
    assert fit_clock_rate(t_send[:5] * 0.01, t_recv[:5] * 0.01, t_device[:5]) is None


def test_session_measures_the_device_clock_rate(tmp_path):
    """On the thesis preset (MCU clock ~0.4 % off) the host's fitted rate matches the twin's
    clock model (device s per lab s over the homing phase)."""
    emu, link, _ = device(preset="thesis")
    traj = trial("YPRT", duration_s=2.0)
    res = run_session(link, traj, tmp_path, settings())
    assert res.outcome == "completed", res.message
    clock = np.loadtxt(tmp_path / "clock.csv", delimiter=",", skiprows=1)
    t_lab = 0.5 * (clock[:, 0] + clock[:, 1])
    truth = np.asarray(emu.twin.clock.device_from_true(t_lab))
    true_rate = (truth[-1] - truth[0]) / (t_lab[-1] - t_lab[0])
    assert abs(true_rate - 1.0) > 2e-3
    assert abs(res.clock_rate - true_rate) < 2e-4
    # the samples were stretched to match: one per device tick of the reference's host time
    assert abs(res.trajectory_lines - (math.floor(traj.duration * res.clock_rate / 0.02) + 1)) \
        == 0
