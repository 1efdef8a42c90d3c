"""``spmctl stream`` and ``spmctl device`` under signals (issue 12): SIGTERM to stream sends I
and D and records the outcome; an earlier run folder keeps every byte; SIGHUP to device still
writes its recordings. Real time, over a real pseudo-terminal: the few slow tests here."""

from __future__ import annotations

import csv
import hashlib
import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
from typer.testing import CliRunner

from spmctl.cli import app
from spmctl.device.emulator import make_emulator
from spmctl.device.pty import PtyDevice, serve_pty
from spmctl.trajectory import trial

IDLE = 0


def _digest(folder):
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def test_sigterm_to_stream_stops_the_device_and_keeps_every_recording(tmp_path):
    emu = make_emulator("realistic", "spmctl", seed=5, record=False, board=False)
    pty = PtyDevice()
    stop = threading.Event()
    server = threading.Thread(target=serve_pty, args=(emu, pty),
                              kwargs={"should_stop": stop.is_set}, daemon=True)
    server.start()
    traj = trial("YPRT", duration_s=4.0)
    csv_path = tmp_path / "short.csv"
    np.savetxt(csv_path, np.column_stack([traj.t, traj.ypr]), delimiter=",",
               header="t,yaw,pitch,roll", comments="")
    earlier = tmp_path / "run"
    earlier.mkdir()
    (earlier / "serial.csv").write_text("t_host,dir,text\n0.0,tx,E\n")
    (earlier / "meta.json").write_text('{"outcome": "completed"}')
    before = _digest(earlier)
    new = tmp_path / "run-2"
    sent = {}

    def _terminate_mid_stream():
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                rows = list(csv.reader((new / "serial.csv").open()))
            except OSError:
                rows = []
            samples = [r for r in rows if len(r) == 3 and r[1] == "tx" and "y" in r[2]]
            if len(samples) >= 20:
                sent["before_signal"] = len(samples)
                os.kill(os.getpid(), signal.SIGTERM)
                return
            time.sleep(0.02)

    killer = threading.Thread(target=_terminate_mid_stream, daemon=True)
    killer.start()
    try:
        res = CliRunner().invoke(app, ["stream", "--port", pty.path, "--trajectory",
                                       str(csv_path), "--out", str(earlier), "--json",
                                       "--no-clock-correction"])
    finally:
        killer.join(5)
        # let the device act on I and D: its thread may lag on a loaded machine (0.2 s was
        # too short at load average 9); the state is asserted below all the same
        settle = time.monotonic() + 10.0
        while time.monotonic() < settle and (emu.firmware.state != IDLE
                                             or emu.twin.motors_enabled):
            time.sleep(0.02)
        stop.set()
        server.join(5)
        pty.close()
    assert res.exit_code == 1, res.output
    result = json.loads(res.stdout[res.stdout.index("{"):])
    assert result["outcome"] == "interrupted" and result["message"] == "stopped by SIGTERM"
    assert result["run_dir"] == str(new)
    assert _digest(earlier) == before  # the earlier recording: not a byte changed
    rows = list(csv.DictReader((new / "serial.csv").open()))
    tx = [r["text"] for r in rows if r["dir"] == "tx"]
    assert tx[-2:] == ["I", "D"] and sent["before_signal"] <= len(tx)
    meta = json.loads((new / "meta.json").read_text())
    assert meta["outcome"] == "interrupted" and meta["message"] == "stopped by SIGTERM"
    assert emu.firmware.state == IDLE and not emu.twin.motors_enabled


def test_sighup_to_device_still_writes_its_recordings(tmp_path):
    out = tmp_path / "rec"
    proc = subprocess.Popen([sys.executable, "-m", "spmctl", "device", "--preset", "ideal",
                             "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/"), proc.stderr.read()
        time.sleep(0.5)
        proc.send_signal(signal.SIGHUP)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    names = {p.name for p in out.iterdir()}
    assert {"truth.csv", "imu.csv", "mocap.csv", "settings.json"} <= names
    assert not [n for n in names if n.endswith(".part")]
    assert (out / "truth.csv").read_text().count("\n") > 100
