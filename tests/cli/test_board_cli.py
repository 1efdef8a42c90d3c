"""``spmctl flash`` (dry run, bad port) and the framed console against the emulated board."""

from __future__ import annotations

import builtins
import io
import time

from rich.console import Console
from typer.testing import CliRunner

from spmctl.cli import app
from spmctl.cli.board import framed_console, framed_payload, mpremote_flash_command
from spmctl.device.board_runtime import board_files
from spmctl.device.emulator import LoopbackLink, make_emulator
from spmctl.errors import SpmError
from spmctl.host import frames as F

runner = CliRunner()


def test_flash_dry_run_prints_every_file_one_per_line():
    res = runner.invoke(app, ["flash", "--dry-run"])
    assert res.exit_code == 0
    lines = res.stdout.strip().splitlines()
    assert lines == [str(p) for p in board_files()]
    assert all(p.exists() for p in board_files())
    assert {p.name for p in board_files()} >= {"main.py", "boot.py", "spm_fw.py"}


def test_flash_needs_a_port_and_reports_a_bad_one_in_one_line():
    res = runner.invoke(app, ["flash"])
    assert res.exit_code == 2 and "Traceback" not in res.output
    res = runner.invoke(app, ["flash", "--port", "/dev/nonexistent-spm", "--no-check"])
    assert res.exit_code == 1 and "Traceback" not in res.output
    assert "mpremote failed" in res.output


def test_flash_command_copies_every_file_then_resets():
    cmd = mpremote_flash_command("/dev/ttyACM0", board_files())
    assert cmd[-1] == "reset" and cmd.count("cp") == len(board_files())
    assert cmd[3:5] == ["connect", "/dev/ttyACM0"]


def test_framed_payloads_and_refusals():
    assert framed_payload("enable") == F.msg_enable()
    assert framed_payload("slot 12 1 -2 3") == F.msg_slot(12, (1, -2, 3))
    for bad in ("slot 1 2 3", "slot 1 2 3 500", "jump", "enable now", "clock x"):
        try:
            framed_payload(bad)
        except SpmError:
            continue
        raise AssertionError(bad)


def test_framed_console_decodes_the_boards_frames(monkeypatch):
    emu = make_emulator("ideal", "spmctl", seed=0)
    link = LoopbackLink(emu)
    lines = iter(["identify", "clock 7", "enable", "slot 99999 1 2 3", "teleport", "quit"])

    def fake_input(prompt=""):
        time.sleep(0.08)  # let the reader thread show the replies
        return next(lines)
    monkeypatch.setattr(builtins, "input", fake_input)
    buf = io.StringIO()
    framed_console(link, Console(file=buf, width=200))
    text = buf.getvalue()
    assert '"firmware":"spmfw"' in text
    assert "clock tag 7" in text
    assert "not sent" in text and "teleport" in text
    assert "slot " in text and "enabled" in text
