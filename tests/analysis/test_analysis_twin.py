"""Analysis on files the twin writes: a VICON CSV with a known offset, clock-rate error and
marker dropouts, analysed against the reference (issue 6: offset within 1 ms, rate within
100 ppm). The truth comes from the twin's own clocks, not from the analysis."""

import dataclasses
import json

import numpy as np
import pytest
from scipy.spatial.transform import Slerp
from typer.testing import CliRunner

from spmctl.analysis.align import AlignmentError, align_seed, align_time, compare
from spmctl.analysis.markers import orientation_from_markers
from spmctl.analysis.mocap import read_vicon_csv
from spmctl.trajectory import trial
from spmctl.twin import DigitalTwin, preset, run_open_loop, write_vicon_csv

MOCAP_PPM = 300.0
START_OFFSET_S = 7.3
LEAD_S = 2.345  # the platform waits at home this long after the mocap starts


def _record(tmp_path, preset_name="realistic", ppm=MOCAP_PPM, seed=3, trial_name="YPRT",
            dropout=0.02):
    s = preset(preset_name)
    s = dataclasses.replace(s, mocap=dataclasses.replace(
        s.mocap, clock_error_ppm=ppm, start_offset_s=START_OFFSET_S, dropout_prob=dropout))
    twin = DigitalTwin(s, seed=seed)
    twin.advance(LEAD_S)
    traj = trial(trial_name)
    run_open_loop(twin, traj)
    twin.advance(1.0)
    rec = twin.recording()
    m = rec.mocap
    # number the frames from the mocap clock's zero, as a cropped Nexus trial keeps them
    rate = s.mocap.rate_hz
    frames = dataclasses.replace(m, frame=np.round(m.t_mocap * rate).astype(np.int64) + 1)
    path = write_vicon_csv(tmp_path / f"{trial_name}_{preset_name}.csv", frames)
    # truth: file time of each reference tick, through the twin's true time
    t_true_ticks = rec.updates.t_true[-len(traj):]
    t_file = np.interp(t_true_ticks, m.t_true, (frames.frame - 1) / rate)
    rate_true, offset_true = np.polyfit(traj.t, t_file, 1)
    return {"path": path, "traj": traj, "rec": rec, "frames": frames,
            "offset": offset_true, "rate": rate_true, "settings": s}


@pytest.fixture(scope="module")
def realistic(tmp_path_factory):
    return _record(tmp_path_factory.mktemp("mocap"))


def test_file_holds_the_dropouts_and_the_offset(realistic):
    mk = read_vicon_csv(realistic["path"])
    assert mk.subject == "SPM" and "Center" in mk.names and "+Y" in mk.names
    assert mk.t_mocap[0] == pytest.approx(START_OFFSET_S, abs=0.011)
    assert 0.02 < np.mean(~mk.visible) < 0.2  # dropouts of mean length 3 frames
    assert np.any((~mk.visible).sum(axis=1) >= 2)


def test_orientation_from_the_file_matches_the_true_pose(realistic):
    mk = read_vicon_csv(realistic["path"])
    meas = orientation_from_markers(mk)
    rec, frames = realistic["rec"], realistic["frames"]
    t_true = np.interp(meas.frame, frames.frame, frames.t_true)
    ok = t_true <= rec.truth.t_true[-1]
    truth = Slerp(rec.truth.t_true, rec.truth.rotation)(t_true[ok])
    # the twin's home pose is the yaw zero; the difference is marker noise (0.3 mm)
    err = (truth.inv() * meas.rotation[ok]).magnitude()
    assert np.percentile(err, 95) < 0.012
    assert np.linalg.norm((truth.inv() * meas.rotation[ok]).as_rotvec().mean(axis=0)) < 1.5e-3


def test_offset_within_1ms_and_rate_within_100ppm(realistic):
    meas = orientation_from_markers(read_vicon_csv(realistic["path"]))
    al = align_time(realistic["traj"], meas)
    # the true rate folds in the mocap's 300 ppm and the MCU's ~20 ppm
    assert (realistic["rate"] - 1) * 1e6 == pytest.approx(-280, abs=10)
    assert abs(al.offset_s - realistic["offset"]) < 1e-3
    assert abs(al.rate - realistic["rate"]) < 100e-6
    assert al.offset_std_s < 1e-3 and al.rate_std < 50e-6
    c = compare(realistic["traj"], meas, al)
    assert len(c.t_ref) == len(realistic["traj"])
    assert c.summary["geodesic"]["p95"] < 0.012  # marker noise, not the clocks


def test_seed_alignment_is_worse_when_the_rate_is_off(tmp_path):
    rec = _record(tmp_path, ppm=3000.0, seed=4)
    meas = orientation_from_markers(read_vicon_csv(rec["path"]))
    ours = compare(rec["traj"], meas, align_time(rec["traj"], meas))
    sa = align_seed(rec["traj"], meas)
    seed = compare(rec["traj"], meas, sa)
    assert sa.rate == 1.0
    assert abs(ours.alignment.rate - rec["rate"]) < 100e-6
    # 3000 ppm over 20 s is 60 ms of slip, ~0.05 rad at 45 deg/s at the ends
    assert seed.summary["geodesic"]["p95"] > 3 * ours.summary["geodesic"]["p95"]
    assert seed.summary["geodesic"]["mean"] > 2 * ours.summary["geodesic"]["mean"]
    off_only = align_time(rec["traj"], meas, fit_rate=False)
    assert off_only.rate == pytest.approx(1.0, abs=1e-9)
    assert compare(rec["traj"], meas, off_only).summary["geodesic"]["p95"] > \
        2 * ours.summary["geodesic"]["p95"]


def test_a_recording_of_another_trial_fails_cleanly(realistic):
    meas = orientation_from_markers(read_vicon_csv(realistic["path"]))
    long_ref = trial("YPRT", duration_s=80.0)
    with pytest.raises(AlignmentError):
        align_time(long_ref, meas)


def test_cli_analyze_writes_report_and_json(realistic, tmp_path):
    from spmctl.cli.app import app
    out = tmp_path / "an"
    res = CliRunner().invoke(app, ["analyze", "--reference", "YPRT", "--mocap",
                                   str(realistic["path"]), "--out", str(out), "--json",
                                   "--seed-alignment"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert set(summary["error_rad"]) == {"geodesic", "yaw", "pitch", "roll"}
    assert set(summary["error_rad"]["yaw"]) == {"max", "mean", "p5", "p95"}
    assert abs(summary["alignment"]["offset_s"] - realistic["offset"]) < 1e-3
    assert "seed_alignment" in summary
    for name in ("report.md", "error_table.csv", "error_table.md", "percentile_table.csv",
                 "error_distributions.png", "tracking_YPRT.png", "error_YPRT.png",
                 "summary.json"):
        assert (out / name).exists(), name
    assert "Tables 1-3" in (out / "report.md").read_text()


@pytest.mark.parametrize("args,needle", [
    (["--reference", "NOPE"], "neither a run folder"),
    (["--reference", "YPRT", "--layout", "middle"], "--layout"),
])
def test_cli_bad_input_exits_2_without_traceback(realistic, tmp_path, args, needle):
    from spmctl.cli.app import app
    res = CliRunner().invoke(app, ["analyze", "--mocap", str(realistic["path"]), "--out",
                                   str(tmp_path / "o"), *args])
    assert res.exit_code == 2
    assert needle in res.output
    assert "Traceback" not in res.output


def test_cli_bad_csv_names_the_line(tmp_path):
    from spmctl.cli.app import app
    bad = tmp_path / "bad.csv"
    bad.write_text("Trajectories\n100\n,,SPM:Center,,,SPM:+Y,,,SPM:+X,,\n"
                   "Frame,Sub Frame,X,Y,Z,X,Y,Z,X,Y,Z\n,,mm,mm,mm,mm,mm,mm,mm,mm,mm\n"
                   "1,0,1,2,3,4,5,6,7,8,9\n2,0,1,2,oops,4,5,6,7,8,9\n")
    res = CliRunner().invoke(app, ["analyze", "--reference", "YPRT", "--mocap", str(bad),
                                   "--out", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert "line 7" in res.output and "oops" in res.output
    assert "Traceback" not in res.output
