"""``spmctl console`` over pyserial's loop:// port (every byte written comes straight back)."""

from __future__ import annotations

import pandas as pd
from typer.testing import CliRunner

from spmctl.cli.app import app



def test_console_checks_lines_before_sending_and_records(tmp_path):
    runner = CliRunner()
    res = runner.invoke(app, ["console", "--port", "loop://", "--log", str(tmp_path / "log")],
                        input="E\nMY100P0\nZ1\nMY100P-50R20\nquit\n")
    assert res.exit_code == 0, res.output
    # malformed lines are refused locally, with the device's own error text
    assert res.output.count("not sent") == 2
    assert "#E2" in res.output and "#E1" in res.output
    ser = pd.read_csv(tmp_path / "log" / "serial.csv", keep_default_na=False)
    sent = ser.loc[ser.dir == "tx", "text"].tolist()
    assert sent == ["E", "MY100P-50R20"]


def test_console_reports_a_port_that_cannot_open(tmp_path):
    runner = CliRunner()
    res = runner.invoke(app, ["console", "--port", str(tmp_path / "no-such-tty")])
    assert res.exit_code == 2
    assert "cannot open serial port" in res.output
