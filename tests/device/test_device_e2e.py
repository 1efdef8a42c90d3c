"""End to end (issue 5): a whole YPRT closed-loop session against the emulated device, over a
real pseudo-terminal with pyserial (``spmctl device`` in a subprocess, real time) and over the
in-process loopback link (virtual clock); and the pulled cable (the device process killed
mid-stream).

The run folder is read back from disk and checked against the trajectory itself and the
protocol's rules: every sample sent once, in order, with the trajectory's values; XOFF seen and
honoured (nothing sent between an XOFF and its XON); the FIFO never above its limit (telemetry);
no error from the device; the stream drained before I and D.
"""

from __future__ import annotations

import csv
import json
import math
import re
import subprocess
import sys
import time

import numpy as np
import pytest

from spmctl import protocol as P
from spmctl.device.emulator import LoopbackLink, make_emulator
from spmctl.host.link import SerialLink
from spmctl.host.session import SessionSettings, run_session
from spmctl.trajectory import trial

IDLE, CLOSED_LOOP = 0, 4
SETTINGS = SessionSettings(mode="closed", home_timeout_s=20.0, move_timeout_s=20.0)
_M6 = re.compile(r"MY(-?\d+)P(-?\d+)R(-?\d+)y(-?\d+)p(-?\d+)r(-?\d+)")


def _rows(run_dir, name):
    with open(run_dir / f"{name}.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def check_completed_run(res, run_dir, traj):
    """Everything a completed session's run folder must show."""
    assert res.outcome == "completed", res.message
    assert res.errors == []
    rows = _rows(run_dir, "serial")
    tx = [r["text"] for r in rows if r["dir"] == "tx"]
    rx = [r["text"] for r in rows if r["dir"] == "rx"]
    # the seed's sequence: E ... H ... P, M<start pose> ... C, samples ..., I, D
    assert tx[0] == "E" and "H" in tx and tx[-2:] == ["I", "D"]
    i_p = tx.index("P")
    start = re.fullmatch(r"MY(-?\d+)P(-?\d+)R(-?\d+)", tx[i_p + 1])
    np.testing.assert_allclose([int(v) for v in start.groups()], traj.ypr[0] * 1000, atol=0.5)
    assert tx.index("C") > i_p
    assert rx.count("#F") == 2  # homed, at the start pose
    # nothing lost, nothing garbled: one line per device tick of the reference, in order
    samples = [t for t in tx if t.startswith("M") and "y" in t]
    assert len(samples) == res.trajectory_lines
    rate = res.clock_rate or 1.0
    assert res.trajectory_lines == math.floor(traj.duration * rate / 0.02 + 1e-9) + 1
    sent = np.array([[int(v) for v in _M6.fullmatch(t).groups()] for t in samples]) / 1000.0
    ypr, ypr_rate = traj.at(traj.t[0] + np.arange(len(samples)) * 0.02 / rate)
    np.testing.assert_allclose(sent[:, :3], ypr, atol=0.6e-3)
    np.testing.assert_allclose(sent[:, 3:], ypr_rate / rate, atol=0.6e-3)
    # no device error, no overflow (#E9)
    assert not [t for t in rx if t.startswith("#E")]
    # flow control exercised and honoured: XOFF/XON alternate and bracket silence
    flow = [r["dir"] for r in rows if r["dir"] in ("xon", "xoff")]
    assert res.xoff_count > 0 and flow.count("xoff") == res.xoff_count
    assert flow == ["xoff", "xon"] * res.xoff_count
    paused = False
    for r in rows:
        if r["dir"] in ("xon", "xoff"):
            paused = r["dir"] == "xoff"
        elif r["dir"] == "tx":
            assert not paused, r
    # the FIFO, as the device reported it every tick
    tele = _rows(run_dir, "telemetry")
    fifo = np.array([int(r["fifo"]) for r in tele])
    state = np.array([int(r["state"]) for r in tele])
    assert fifo.max() == res.max_fifo_bytes <= P.FIFO_CAPACITY_BYTES
    assert fifo.max() >= P.FIFO_LOW_WATER_BYTES  # it was really used
    # the stream ran in closed loop for its whole length and drained before I
    n_closed = int(np.sum(state == CLOSED_LOOP))
    assert n_closed >= res.trajectory_lines
    assert fifo[state == CLOSED_LOOP][-1] == 0
    assert state[-1] in (CLOSED_LOOP, IDLE)
    # the estimate in telemetry is a unit quaternion that followed the reference's yaw span
    q = np.array([[float(r[k]) for k in ("qw", "qx", "qy", "qz")] for r in tele])
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-5)
    meta = json.loads((run_dir / "meta.json").read_text())
    assert meta["outcome"] == "completed" and meta["trajectory_lines"] == res.trajectory_lines
    return rows


# ---------------------------------------------------------------------- virtual clock
def test_yprt_closed_loop_over_loopback(tmp_path):
    traj = trial("YPRT")
    emu = make_emulator("realistic", "spmctl", seed=1, board=False)
    executed = []
    original = emu.firmware.execute

    def execute(cmd):
        if isinstance(cmd, P.MoveTrajectory):
            executed.append(cmd)
        original(cmd)

    emu.firmware.execute = execute
    res = run_session(LoopbackLink(emu), traj, tmp_path, SETTINGS)
    check_completed_run(res, tmp_path, traj)
    # the device executed every sample, none was dropped or cut short by the final I
    assert len(executed) == res.trajectory_lines and emu.firmware.fifo.dropped == 0
    assert not emu.twin.motors_enabled and emu.firmware.state == IDLE
    # and it tracked: the true pose over the stream vs the reference, p95 of the error
    emu.finish()
    truth = emu.twin.recording().truth
    t0 = res.t_stream_start
    sel = (truth.t_true > t0 + 1.0) & (truth.t_true < t0 + traj.duration - 0.5)
    ref = traj.rotation[np.clip(np.round((truth.t_true[sel] - t0) / 0.02).astype(int) - 1,
                                0, len(traj) - 1)]
    err = (ref.inv() * truth.rotation[sel]).magnitude()
    assert np.percentile(err, 95) < 0.05


# ---------------------------------------------------------------------- real pseudo-terminal
def _start_device(duration_s: float):
    proc = subprocess.Popen(
        [sys.executable, "-m", "spmctl", "device", "--preset", "realistic", "--duration",
         str(duration_s)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    path = proc.stdout.readline().strip()
    if not path.startswith("/dev/"):
        proc.kill()
        raise AssertionError(f"spmctl device printed {path!r}; stderr: "
                             f"{proc.stderr.read()[-2000:]}")
    return proc, path


def _stop(proc):
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _open(path):
    """The serial link to ``spmctl device``; our firmware is the board's, so the session talks
    to it through the host-side driver, as ``spmctl stream`` does."""
    from spmctl.host.hosted import REALTIME_LEAD_SLOTS, HostedDevice, probe_board
    from spmctl.twin import preset

    link = SerialLink(path)
    assert probe_board(link) is not None
    return HostedDevice(link, lever_arm_m=preset("realistic").imu.lever_arm_m,
                        lead_slots=REALTIME_LEAD_SLOTS)


def _skip_if_starved(res, link, proc):
    """The documented load allowance of the real-time tests: on a machine so busy that the
    host went longer without sending a slot, or the emulated device fell further behind real
    time, than three quarters of the host's lead (150 ms of the 200 ms the board's queue holds),
    a stop by the board's safety rules (dry queue, host silence, late slot) is the designed
    response, not a failure of the code under test; the test is skipped, saying by how much.
    Any other outcome, or such a stop without such a stall, fails as before."""
    from spmctl.host.hosted import REALTIME_LEAD_SLOTS

    stats = link.stats()
    if res.outcome != "device-error" or not {"dry", "silence", "late"} & set(stats["faults"]):
        return
    err = proc.stderr.read() if proc.stderr else ""
    lags = [float(m) / 1e3 for m in re.findall(r"fell behind real time by up to (\d+) ms", err)]
    stall = max([stats["max_send_gap_s"], *lags])
    budget = 0.75 * REALTIME_LEAD_SLOTS * 0.02
    if stall > budget:
        pytest.skip(f"machine too busy for real time: a {stall * 1e3:.0f} ms stall (host "
                    f"{stats['max_send_gap_s'] * 1e3:.0f} ms without sending a slot, device "
                    f"{max(lags, default=0) * 1e3:.0f} ms behind; allowance "
                    f"{budget * 1e3:.0f} ms) let the board stop by {stats['faults']}")


@pytest.mark.slow
def test_yprt_closed_loop_over_a_real_pty(tmp_path):
    traj = trial("YPRT")
    proc, path = _start_device(120.0)
    try:
        link = _open(path)
        t0 = time.monotonic()
        res = run_session(link, traj, tmp_path, SETTINGS, meta={"port": path})
        wall = time.monotonic() - t0
        link.close()
    finally:
        _stop(proc)
    _skip_if_starved(res, link, proc)
    check_completed_run(res, tmp_path, traj)
    assert link.stats()["refused"] == []
    # real time: the session took the trajectory's length and more, not a virtual instant
    assert wall > traj.duration
    # the clock fit saw a clock close to the host's (the realistic twin: ~20 ppm)
    assert abs(res.clock_rate - 1.0) < 1e-3


@pytest.mark.slow
def test_killing_the_device_mid_stream(tmp_path):
    traj = trial("YPRT", duration_s=8.0)
    proc, path = _start_device(120.0)
    last = {"k": 0}

    def progress(k, n):
        last["k"] = k
        if k == n // 2:
            proc.kill()
            proc.wait()

    try:
        link = _open(path)
        res = run_session(link, traj, tmp_path, SETTINGS, progress=progress)
        link.close()
    finally:
        _stop(proc)
    _skip_if_starved(res, link, proc)
    assert res.outcome == "link-lost", (res.message, link.stats())
    assert "lost" in res.message and path in res.message
    rows = _rows(tmp_path, "serial")
    samples = [r for r in rows if r["dir"] == "tx" and r["text"].startswith("M")
               and "y" in r["text"]]
    # everything sent before the kill is recorded, nothing after it
    assert len(samples) == last["k"] >= res.trajectory_lines // 2
    assert rows[-1]["dir"] == "note" and rows[-1]["text"].startswith("link-lost:")
    assert sum(1 for r in rows if r["dir"] == "rx" and r["text"] == "#F") == 2
    assert len(_rows(tmp_path, "telemetry")) > 100
    meta = json.loads((tmp_path / "meta.json").read_text())
    assert meta["outcome"] == "link-lost" and meta["result"]["message"] == res.message
