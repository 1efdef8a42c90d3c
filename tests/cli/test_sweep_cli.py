"""``spmctl sweep`` end to end from the command line (one tiny session, in this process)."""

import json
import subprocess
import sys

import pandas as pd

SPEC = """
name = "cli"
seed = 2
builds = 1
preset = "realistic"
trials = ["YT"]
modes = ["standalone", "external-closed"]
firmwares = ["spmctl"]
duration_s = 0.5
"""


def _sweep(*args):
    return subprocess.run([sys.executable, "-m", "spmctl", "sweep", *args],
                          capture_output=True, text=True, timeout=300)


def test_sweep_cli_json_report_and_refused_rerun(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text(SPEC)
    out = tmp_path / "out"
    res = _sweep(str(spec), "--workers", "0", "--out", str(out), "--json", "--parquet")
    assert res.returncode == 0, res.stderr
    summary = json.loads(res.stdout)
    assert {(y["firmware"], y["mode"]) for y in summary["yield"]} == {
        ("spmctl", "standalone"), ("spmctl", "external-closed")}
    assert (out / "report" / "yield_curves.png").stat().st_size > 0
    lines = (out / "results.csv").read_text().splitlines()
    assert len(lines) == 1 + 2
    parquet = pd.read_parquet(out / "results.parquet")
    assert list(parquet.key) == [line.split(",")[0] for line in lines[1:]]
    # the same folder again without --resume: refused in one line, nothing lost
    again = _sweep(str(spec), "--workers", "0", "--out", str(out))
    assert again.returncode == 2 and "--resume" in again.stderr
    assert len(again.stderr.strip().splitlines()) == 1
    assert (out / "results.csv").read_text().splitlines() == lines
