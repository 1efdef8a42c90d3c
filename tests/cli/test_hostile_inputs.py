"""Every command against a catalogue of bad inputs (issue 12): one line of error, exit code 2,
no traceback, nothing left behind.

The inputs are what a new user, a broken export or a typo gives: files that are not UTF-8,
empty, of the wrong kind, VICON frame numbers that jump by 10^9 or reach 10^30, orientation
times in nanoseconds, output paths under /proc or /dev/null or onto a folder, options out of
range. Each case runs in-process (typer's CliRunner) in an empty working folder; the files
under the test's folder are compared before and after, byte for byte.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from spmctl.cli import app
from spmctl.rotations import rotation_from_ypr
from spmctl.trajectory import trial
from spmctl.twin.mocap import MocapFrames, MocapModel, write_vicon_csv
from spmctl.twin.settings import MocapSettings

NOT_UTF8 = b"t,yaw,pitch,roll\n\xff\xfe\x00\x81 not text \xc3\x28\n"


def _vicon(path, jump=0, n=400):
    """A small valid VICON file of the platform moving; from the middle on, the frame numbers
    jump by ``jump`` (the issue's file: 10^9, which once built a 24 GB grid)."""
    traj = trial("YPRT")
    model = MocapModel(MocapSettings(), np.random.default_rng(0))
    frame = 1 + np.arange(n, dtype=np.int64) + np.where(np.arange(n) >= n // 2, jump, 0)
    t = np.arange(n) / 100.0
    ypr, _ = traj.at(np.clip(t - 1.0, 0, None))
    write_vicon_csv(path, MocapFrames(frame, t, t, model.names,
                                      model.observe(rotation_from_ypr(ypr))))
    return path


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("hostile")
    f = {}
    f["not_utf8"] = d / "not_utf8.csv"
    f["not_utf8"].write_bytes(NOT_UTF8)
    f["not_utf8_toml"] = d / "device.toml"
    f["not_utf8_toml"].write_bytes(b"[mocap]\nsubject = \"\xff\xfe\"\n")
    f["bad_toml"] = d / "bad.toml"
    f["bad_toml"].write_text("[mechanism\nlink = ")
    f["unknown_key_toml"] = d / "unknown.toml"
    f["unknown_key_toml"].write_text("[mechanism]\nwobble = 3\n")
    f["empty"] = d / "empty.csv"
    f["empty"].write_bytes(b"")
    f["junk_mat_dir"] = d / "broad"
    f["junk_mat_dir"].mkdir()
    (f["junk_mat_dir"] / "01_trial.mat").write_bytes(b"MATLAB 5.0 MAT-file" + bytes(range(256)) * 8)
    f["vicon_jump"] = _vicon(d / "jump.csv", jump=10**9)
    f["vicon_1e30"] = d / "frame1e30.csv"
    text = _vicon(d / "ok.csv").read_text().splitlines()
    text[6] = "1e30" + text[6][text[6].index(","):]
    f["vicon_1e30"].write_text("\n".join(text) + "\n")
    t = np.arange(0, 25, 0.01)
    ypr, _ = trial("YPRT").at(np.clip(t - 1, 0, None))
    f["ns_times"] = d / "ns.csv"
    np.savetxt(f["ns_times"], np.column_stack([t * 1e-9, ypr]), delimiter=",",
               header="t,yaw,pitch,roll", comments="")
    f["us_times"] = d / "us.csv"  # times in microseconds: simulate plays one sample per tick
    np.savetxt(f["us_times"], np.column_stack([t * 1e6, ypr]), delimiter=",",
               header="t,yaw,pitch,roll", comments="")
    f["run_dir"] = d / "not_a_run"
    f["run_dir"].mkdir()
    f["a_folder"] = d / "a_folder"
    f["a_folder"].mkdir()
    (f["a_folder"] / "telemetry.csv").write_text("t_host_s\n")  # a run folder's recording
    f["sweep_spec"] = Path(__file__).resolve().parents[2] / "examples" / "geometry.toml"
    f["vehicle_text"] = d / "vehicle.csv"
    f["vehicle_text"].write_text("time,speed\nabc,def\n")
    return f


def _snapshot(root):
    return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir"
            for p in sorted(root.rglob("*"))}


# (command line with {name} placeholders for the files above, what the error must mention)
CASES = [
    # analyze
    ("analyze --reference YPRT --mocap {not_utf8}", "not_utf8.csv"),
    ("analyze --reference YPRT --mocap {empty}", "empty"),
    ("analyze --reference YPRT --mocap {a_folder}", "not a file"),
    ("analyze --reference YPRT --mocap {vicon_jump}", "frames"),
    ("analyze --reference YPRT --mocap {vicon_1e30}", "frame number"),
    ("analyze --reference YPRT --mocap {ns_times}", "wrong unit"),
    ("analyze --reference {not_utf8} --mocap {vicon_jump}", "UTF-8"),
    ("analyze --reference NOPE --mocap {vicon_jump}", "NOPE"),
    ("analyze --reference YPRT --mocap {vicon_jump} --out /proc/spmctl-x", "/proc"),
    ("analyze --reference YPRT --mocap {vicon_jump} --out /dev/null", "/dev/null"),
    ("analyze --reference YPRT --mocap {vicon_jump} --vertical plane", "--vertical"),
    ("analyze --reference YPRT --mocap {vicon_jump} --max-gap -1", "--max-gap"),
    # calibrate
    ("calibrate --run {run_dir} --mocap {vicon_jump}", "telemetry"),
    ("calibrate --run {a_folder}/nope --mocap {vicon_jump}", "nope"),
    ("calibrate --run {run_dir} --mocap {vicon_jump} --out /proc/x.json", "/proc"),
    ("calibrate --run {run_dir} --mocap {vicon_jump} --vertical plane", "vertical"),
    # the calibration file was written over whatever --out named, the recordings included
    ("calibrate --run {run_dir} --mocap {vicon_jump} --out {vicon_jump}", "overwrite"),
    ("calibrate --run {a_folder} --mocap {vicon_jump} --out {a_folder}/telemetry.csv",
     "overwrite"),
    # cue
    ("cue {not_utf8} --out {a_folder}/trajectory.csv", "not_utf8"),
    ("cue {vehicle_text} --out {a_folder}/trajectory.csv", "vehicle"),
    ("cue --manoeuvre lane-change --out /proc/x.csv", "/proc"),
    ("cue --manoeuvre lane-change --out {a_folder}", "folder"),
    ("cue --manoeuvre nope --out {a_folder}/t.csv", "nope"),
    ("cue --manoeuvre lane-change --profile-file {not_utf8_toml} --out {a_folder}/t.csv",
     "device.toml"),
    # workspace, fpk-table
    ("workspace --out {a_folder}", "must end in"),
    ("workspace --out plot.txt", "must end in"),
    ("workspace --out /proc/w.png", "/proc"),
    ("workspace --directions 2", "--directions"),
    ("workspace --max-cond inf --json", "--max-cond"),  # once "Infinity": --json was not JSON
    ("workspace --alpha1-deg 170 --out w.png", "alpha"),
    ("fpk-table --step-deg 0.1", "--step-deg"),
    ("fpk-table --step-deg 7", "divide"),
    ("fpk-table --name for", "keyword"),
    ("fpk-table --name 'two words'", "identifier"),
    ("fpk-table --out /dev/null/table", "/dev/null"),
    ("fpk-table --out /proc/table", "/proc"),
    # device, stream, console
    ("device --out /proc/rec --duration 0.1", "/proc"),
    ("device --out /dev/null --duration 0.1", "/dev/null"),
    ("device --preset nope", "nope"),
    ("device --preset {not_utf8_toml}", "UTF-8"),
    ("device --preset {bad_toml}", "TOML"),
    ("device --config {unknown_key_toml}", "wobble"),
    ("device --firmware nope", "nope"),
    ("stream --port /dev/spmctl-no-such-port --trial YPRT", "spmctl-no-such-port"),
    ("stream --port loop:// --telemetry 70000", "--telemetry"),
    ("stream --port loop:// --trajectory {not_utf8}", "UTF-8"),
    ("stream --port loop:// --trajectory {empty}", "empty"),
    ("stream --port loop:// --out /proc/run", "/proc"),
    ("stream --port loop:// --out /dev/null", "/dev/null"),
    ("stream --port loop:// --mode sideways", "--mode"),
    ("stream --port loop:// --trial NOPE", "NOPE"),
    # a bad calibration file was read only once a board said it runs our firmware: with any
    # other device the session ran (and left its recording) as if none was given
    ("stream --port loop:// --home-timeout 1 --calibration {not_utf8}", "--calibration"),
    ("stream --port loop:// --home-timeout 1 --calibration {a_folder}", "--calibration"),
    ("console --port /dev/spmctl-no-such-port", "spmctl-no-such-port"),
    ("console --port loop:// --log /proc/log", "/proc"),
    ("console --port loop:// --log /dev/null", "/dev/null"),
    # broad
    ("broad --data {junk_mat_dir}", "not a BROAD trial"),
    ("broad --data {a_folder}/nope", "nope"),
    ("broad --data {junk_mat_dir} --out /proc/b", "/proc"),
    # run, simulate
    ("run --trials NOPE", "NOPE"),
    ("run --preset nope", "nope"),
    ("run --preset {not_utf8_toml}", "UTF-8"),
    ("run --preset {unknown_key_toml}", "wobble"),
    ("run --out /proc/suite", "/proc"),
    ("run --out /dev/null", "/dev/null"),
    ("run --modes sideways", "sideways"),
    ("run --workers 100000", "workers"),
    ("simulate --out /proc/sim", "/proc"),
    ("simulate --out /dev/null", "/dev/null"),
    ("simulate --out sim --preset {bad_toml}", "TOML"),
    ("simulate --out sim --config {not_utf8}", "UTF-8"),
    ("simulate --out sim --trajectory {not_utf8}", "UTF-8"),
    ("simulate --out sim --trial NOPE", "NOPE"),
    ("simulate --out sim --trajectory {us_times}", "20 ms"),
    # flash
    ("flash", "--port"),
    ("flash --baud 0", "--baud"),
    # sweep
    ("sweep {not_utf8_toml}", "UTF-8"),
    ("sweep {bad_toml}", "TOML"),
    ("sweep {a_folder}/nope.toml", "nope.toml"),
    ("sweep {sweep_spec} --out /proc/sweep", "/proc"),
    ("sweep {sweep_spec} --out /dev/null", "/dev/null"),
    ("sweep {sweep_spec} --scheduler nowhere", "--scheduler"),
    # 500 LocalCluster (or pool) processes on 2 cores: ~75 GB before the first session
    ("sweep {sweep_spec} --workers 100000", "workers"),
    ("nope", "nope"),
]


def test_every_command_is_in_the_catalogue():
    commands = {c.name or c.callback.__name__ for c in app.registered_commands}
    covered = {case.split()[0] for case, _ in CASES}
    assert commands <= covered, f"commands without hostile cases: {commands - covered}"


@pytest.mark.parametrize("line,needle", CASES, ids=[c for c, _ in CASES])
def test_bad_input_gives_one_line_and_exit_2(files, tmp_path, monkeypatch, line, needle):
    import shlex

    work = tmp_path / "cwd"
    work.mkdir()
    monkeypatch.chdir(work)
    args = [a.format(**{k: str(v) for k, v in files.items()}) for a in shlex.split(line)]
    root = files["empty"].parent
    before = _snapshot(root), _snapshot(tmp_path)
    res = CliRunner().invoke(app, args)
    out = res.output
    lines = [ln for ln in out.splitlines() if ln.strip()]
    assert res.exit_code == 2, out
    assert "Traceback" not in out and not isinstance(res.exception, MemoryError)
    assert len(lines) == 1 and lines[0].startswith("Error: "), out
    assert needle.lower() in lines[0].lower(), out
    assert (_snapshot(root), _snapshot(tmp_path)) == before  # nothing written, nothing left


def test_a_coarse_yaw_table_writes_both_files_whole_and_says_why_no_error(tmp_path):
    """``fpk-table --step-deg 90`` once wrote its files and then raised: now it reports that
    no pose falls in a full cell, after both files are written whole."""
    res = CliRunner().invoke(app, ["fpk-table", "--step-deg", "90", "--samples", "500",
                                   "--out", str(tmp_path / "t"), "--json"])
    assert res.exit_code == 0, res.output
    import json

    summary = json.loads(res.stdout)
    assert summary["interpolation_error"]["max_rad"] is None and summary["n"] == 4
    assert (tmp_path / "t.h").read_text().rstrip().endswith("#endif /* SPM_YAW_TABLE_H */")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.h", "t.npz"]


def test_calibrate_on_a_real_run_refuses_frame_numbers_that_jump(files, tmp_path):
    """The issue's 24 GB case took calibrate's path too: a real run folder, the jumping file."""
    from spmctl.device.emulator import LoopbackLink, make_emulator
    from spmctl.host.session import SessionSettings, run_session

    emu = make_emulator("ideal", "spmctl", seed=0, record=False, board=False)
    res = run_session(LoopbackLink(emu), trial("YPRT", duration_s=1.5), tmp_path / "run",
                      SessionSettings(clock_correction=False, settle_s=0.1))
    assert res.outcome == "completed"
    before = _snapshot(tmp_path)
    out = CliRunner().invoke(app, ["calibrate", "--run", str(tmp_path / "run"), "--mocap",
                                   str(files["vicon_jump"])])
    assert out.exit_code == 2, out.output
    lines = [ln for ln in out.output.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("Error: ") and "Traceback" not in out.output
    assert _snapshot(tmp_path) == before
