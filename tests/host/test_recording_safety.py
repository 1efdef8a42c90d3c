"""Recordings are never lost (issue 12): a run folder is never reused, a stop signal (SIGINT,
SIGTERM, SIGHUP) or an exception mid-session still sends I and D and records the outcome, and
an earlier recording keeps every byte it had.

Truth: what the emulated device received and did (its state, its motors) and the files read
back from disk, byte for byte.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import signal

import pytest

from spmctl import protocol as P
from spmctl.device.emulator import LoopbackLink, make_emulator
from spmctl.files import OutputError
from spmctl.host.recorder import Recorder
from spmctl.host.session import Session, SessionSettings, run_session, stop_on_signals
from spmctl.trajectory import trial

SHORT = trial("YPRT", duration_s=1.5)
IDLE = 0
SETTINGS = SessionSettings(home_timeout_s=20.0, move_timeout_s=20.0, clock_correction=False,
                           settle_s=0.1)


def _serial(folder) -> list[dict]:
    with open(folder / "serial.csv", newline="") as fh:
        return list(csv.DictReader(fh))


def _meta(folder) -> dict:
    return json.loads((folder / "meta.json").read_text())


def _digest(folder) -> dict:
    """Every file under ``folder`` and the hash of its bytes."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def _session(folder, progress=None, firmware="spmctl", traj=SHORT, settings=SETTINGS):
    emu = make_emulator("realistic", firmware, seed=2, record=False, board=False)
    res = run_session(LoopbackLink(emu), traj, folder, settings, progress=progress)
    return emu, res


def _assert_stopped(emu, res):
    rows = _serial(res.run_dir)
    assert [r["text"] for r in rows if r["dir"] == "tx"][-2:] == ["I", "D"]
    assert emu.firmware.state == IDLE and not emu.twin.motors_enabled
    meta = _meta(res.run_dir)
    assert meta["outcome"] == res.outcome and meta["message"] == res.message
    return rows


@pytest.fixture(scope="module")
def earlier_run(tmp_path_factory):
    """A completed session's run folder and the hashes of its files."""
    folder = tmp_path_factory.mktemp("runs") / "run"
    _, res = _session(folder)
    assert res.outcome == "completed" and res.run_dir == folder
    return folder, _digest(folder)


def test_a_second_session_into_a_run_folder_gets_a_new_numbered_one(earlier_run):
    folder, before = earlier_run
    emu, res = _session(folder, progress=lambda k, n: (_ for _ in ()).throw(
        RuntimeError("boom")) if k == 20 else None)
    assert res.run_dir == folder.with_name("run-2")
    assert _digest(folder) == before  # not a byte of the earlier session changed
    assert res.outcome == "failed"
    _, res3 = _session(folder)
    assert res3.run_dir == folder.with_name("run-3") and _digest(folder) == before


def test_an_exception_records_failed_with_its_message_and_stops_the_device(tmp_path):
    def progress(k, n):
        if k == 30:
            raise ZeroDivisionError("a bug in a progress callback")

    emu, res = _session(tmp_path / "r", progress=progress)
    assert res.outcome == "failed"
    assert res.message == "ZeroDivisionError: a bug in a progress callback"
    rows = _assert_stopped(emu, res)
    notes = [r["text"] for r in rows if r["dir"] == "note"]
    assert any("traceback" in n and "ZeroDivisionError" in n for n in notes)


@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM", "SIGHUP"])
def test_a_stop_signal_sends_I_and_D_and_records_the_outcome(tmp_path, signame):
    sig = getattr(signal, signame)
    previous = signal.getsignal(sig)

    def progress(k, n):
        if k == 40:
            os.kill(os.getpid(), sig)

    with stop_on_signals() as received:
        emu, res = _session(tmp_path / "r", progress=progress)
    assert received == [signame]
    assert res.outcome == "interrupted" and res.message == f"stopped by {signame}"
    rows = _assert_stopped(emu, res)
    sent = [r["text"] for r in rows if r["dir"] == "tx" and r["text"].startswith("MY")]
    assert 30 < len(sent) < len(SHORT)
    assert signal.getsignal(sig) is previous  # the handlers come back


def test_a_signal_while_stopping_does_not_cut_the_stop_short(tmp_path):
    """A second SIGTERM (say, a supervisor that insists) arrives while I and D go out."""
    emu = make_emulator("realistic", "spmctl", seed=2, record=False, board=False)
    link = LoopbackLink(emu)
    original = link.write

    def write(data):
        if data == b"I\n":
            os.kill(os.getpid(), signal.SIGTERM)
        original(data)

    link.write = write

    def progress(k, n):
        if k == 40:
            os.kill(os.getpid(), signal.SIGTERM)

    with stop_on_signals() as received:
        res = run_session(link, SHORT, tmp_path / "r", SETTINGS, progress=progress)
    assert received == ["SIGTERM", "SIGTERM"]
    assert res.outcome == "interrupted"
    _assert_stopped(emu, res)


class _Replies:
    """A link that returns canned device output once (a stand-in for the device's side)."""

    def __init__(self, data: bytes):
        self.data = data

    def read(self, timeout):
        data, self.data = self.data, b""
        return data

    def write(self, data):
        pass

    def now(self):
        return 0.0


@pytest.mark.parametrize("line", [P.SEED_OUT_OF_BOUNDS_TEXT,
                                  "#E8 " + P.OUT_OF_BOUNDS_MESSAGE])
def test_either_firmwares_out_of_bounds_line_stops_the_session(tmp_path, line):
    """The seed prints its own words (no code), ours #E8: the host stops on both."""
    assert P.is_out_of_bounds(P.parse_reply(line.encode()))
    with Recorder(tmp_path / "r") as rec:
        session = Session(_Replies(line.encode() + b"\n"), rec, SETTINGS)
        session.pump(0.01)
    assert session.stop_error == line and session.result.errors == [line]
    assert not P.is_out_of_bounds(P.parse_reply(b"Platform Out of Bounds!"))


def test_recorder_refuses_a_path_it_cannot_write(tmp_path):
    (tmp_path / "file").write_text("x")
    for bad in (tmp_path / "file", tmp_path / "file" / "run", "/proc/spmctl-run"):
        with pytest.raises(OutputError):
            Recorder(bad)
    assert (tmp_path / "file").read_text() == "x"
