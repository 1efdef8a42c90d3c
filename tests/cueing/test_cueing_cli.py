"""``spmctl cue``: output in the trajectory format the players read, atomic, one-line errors."""

import json

import numpy as np
from typer.testing import CliRunner

import spmctl.cli.cue  # noqa: F401  (registers the commands: two make a command group)
import spmctl.cli.simulate  # noqa: F401
from spmctl.cli.app import app
from spmctl.cueing import manoeuvre
from spmctl.trajectory import from_csv

runner = CliRunner()


def test_cue_writes_a_playable_trajectory(tmp_path):
    drive = manoeuvre("hill-start").vehicle.write_csv(tmp_path / "drive.csv")
    out = tmp_path / "traj.csv"
    r = runner.invoke(app, ["cue", str(drive), "--out", str(out), "--json", "--mode", "mpc",
                            "--report", str(tmp_path / "rep")])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["device_check"]["ok"] and d["mode"] == "mpc"
    traj = from_csv(out)
    assert np.allclose(np.diff(traj.t), 0.02)
    assert (tmp_path / "rep" / "fidelity.png").stat().st_size > 0
    assert len(d["report_files"]) == 3
    # no temporary file left beside the output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["drive.csv", "rep", "traj.csv"]


def test_cue_profile_file_and_manoeuvre(tmp_path):
    cfg = tmp_path / "p.toml"
    cfg.write_text("tilt_rate_limit_deg_s = 2.0\nscale = 0.8\n")
    out = tmp_path / "t.csv"
    r = runner.invoke(app, ["cue", "--manoeuvre", "turn", "--profile", "rider",
                            "--profile-file", str(cfg), "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    d = json.loads(r.output)
    assert d["profile"]["tilt_rate_limit_deg_s"] == 2.0 and d["profile"]["scale"] == 0.8


def test_cue_bad_input_one_line_and_old_output_kept(tmp_path):
    out = tmp_path / "traj.csv"
    out.write_text("old\n")
    bad = tmp_path / "bad.csv"
    bad.write_text("t,ax,ay,az\n0,0,0,9.8\n0,0,0,9.8\n")
    cases = [
        [str(bad), "--out", str(out)],
        [str(tmp_path / "none.csv"), "--out", str(out)],
        ["--manoeuvre", "drift", "--out", str(out)],
        ["--manoeuvre", "turn", "--out", str(out), "--profile", "pilot"],
        ["--manoeuvre", "turn", "--out", str(out), "--mode", "fuzzy"],
        ["--manoeuvre", "turn", "--out", str(tmp_path / "no" / "dir.csv")],
        [str(out), "--out", str(out)],
    ]
    for args in cases:
        r = runner.invoke(app, ["cue", *args])
        assert r.exit_code == 2, args
        lines = [x for x in r.output.splitlines() if x.strip()]
        assert len(lines) == 1 and lines[0].startswith("Error:"), (args, r.output)
        assert out.read_text() == "old\n"


def test_cue_with_a_report_folder_it_cannot_write_writes_nothing(tmp_path):
    """``--report /proc/x`` once failed (exit 2) only after the trajectory was written: a
    failed command left its output behind. Both targets are checked before the work."""
    out = tmp_path / "traj.csv"
    r = runner.invoke(app, ["cue", "--manoeuvre", "lane-change", "--out", str(out),
                            "--report", "/proc/spmctl-x"])
    lines = [ln for ln in r.output.splitlines() if ln.strip()]
    assert r.exit_code == 2 and len(lines) == 1 and "--report" in lines[0], r.output
    assert list(tmp_path.iterdir()) == []
