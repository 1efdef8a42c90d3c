"""The twin as a whole: determinism, chunking, recordings, the open-loop acceptance, the CLI."""

import csv
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from spmctl.analysis.metrics import error_summary
from spmctl.trajectory import trial
from spmctl.twin import DigitalTwin, LabView, open_loop_schedule, preset, run_open_loop
from spmctl.twin.recording import write_recording


def _run(name="realistic", seed=0, duration=20.0, trial_name="YPRT"):
    tw = DigitalTwin(name, seed=seed)
    run = run_open_loop(tw, trial(trial_name, duration_s=duration))
    return tw, run


def test_same_seed_same_run_other_seed_other_run():
    a, _ = _run(seed=7, duration=3.0)
    b, _ = _run(seed=7, duration=3.0)
    c, _ = _run(seed=8, duration=3.0)
    ra, rb, rc = a.recording(), b.recording(), c.recording()
    np.testing.assert_array_equal(ra.imu.gyro, rb.imu.gyro)
    n = min(len(ra.imu.gyro), len(rc.imu.gyro))
    np.testing.assert_array_equal(ra.truth.rotation.as_quat(), rb.truth.rotation.as_quat())
    np.testing.assert_array_equal(np.nan_to_num(ra.mocap.position),
                                  np.nan_to_num(rb.mocap.position))
    assert not np.allclose(ra.imu.gyro[:n], rc.imu.gyro[:n])
    assert not np.allclose(a.mechanism.alpha1, c.mechanism.alpha1)


@pytest.mark.parametrize("faulty", [False, True])
def test_tick_by_tick_equals_one_chunk(faulty):
    """The vectorised chunk (K = all ticks) against the plain loop of K = 1 chunks."""
    import dataclasses
    s = preset("thesis")
    s = dataclasses.replace(s, generator=dataclasses.replace(s.generator, faulty=faulty,
                                                             race_window_s=0.5e-6))
    traj = trial("YPRT", duration_s=3.0)
    a, b = DigitalTwin(s, seed=5), DigitalTwin(s, seed=5)
    sched = open_loop_schedule(traj, a.nominal, s.stepper)
    for tw in (a, b):
        tw.enable_motors()
    end = sched.t_device[-1] + 0.02
    a.apply_speed_schedule(sched.t_device, sched.steps_per_s, end)
    LabView.apply_speed_schedule(b, sched.t_device, sched.steps_per_s, end)
    ra, rb = a.recording(), b.recording()
    assert len(ra.truth.t_true) == len(rb.truth.t_true)
    assert np.max((ra.truth.rotation.inv() * rb.truth.rotation).magnitude()) < 1e-9
    np.testing.assert_array_equal(ra.truth.counts, rb.truth.counts)
    np.testing.assert_allclose(ra.imu.gyro, rb.imu.gyro, atol=1e-7)
    np.testing.assert_allclose(ra.imu.accel, rb.imu.accel, atol=1e-6)
    np.testing.assert_allclose(np.nan_to_num(ra.mocap.position),
                               np.nan_to_num(rb.mocap.position), atol=1e-9)
    assert [(e.kind, e.motor) for e in ra.events] == [(e.kind, e.motor) for e in rb.events]
    if faulty:
        assert any(e.kind == "stall" for e in ra.events)


def test_ideal_open_loop_at_the_step_floor():
    tw, run = _run("ideal", seed=0)
    err = error_summary(run.reference_lab, run.true)
    step = preset("ideal").stepper.rad_per_step
    for axis in ("geodesic", "yaw", "pitch", "roll"):
        assert err[axis]["p95"] < 2 * step, axis
        assert err[axis]["max"] < 5 * step, axis


def test_open_loop_first_moves_to_the_first_reference_pose():
    """YPS starts at pitch 30° (a cosine): the driver approaches it first, as the seed's session
    does with its position command, so the trajectory starts on the reference."""
    tw, run = _run("ideal", seed=0, trial_name="YPS")
    err = error_summary(run.reference_lab, run.true)
    step = preset("ideal").stepper.rad_per_step
    assert err["geodesic"]["max"] < 2 * step
    assert tw.true_time_s() > run.duration_true_s + 1.0  # the approach and the 1 s dwell


def test_power_up_start_is_off_home_for_a_built_device():
    home = DigitalTwin("thesis", seed=3, start="home", record=False)
    power = DigitalTwin("thesis", seed=3, start="power_up", record=False)
    tilt = lambda r: np.arccos(np.clip(r.apply([0.0, 0.0, 1.0])[2], -1, 1))  # noqa: E731
    assert tilt(home.true_pose()) < 1e-9
    assert tilt(power.true_pose()) > 1e-3  # tolerances tilt the platform at count 0
    np.testing.assert_array_equal(home.step_counts(), [0, 0, 0])


def test_seed_feedforward_is_a_left_riemann_sum():
    """The seed's form (rate at the tick's own sample, held for the tick) is a left Riemann
    sum of the rate: its error is (dt / 2) (rate(t) - rate(0)), i.e. dt * 45°/s on the ramps
    that run against the first one, and 0 on the others."""
    tw = DigitalTwin("ideal", seed=0)
    run = run_open_loop(tw, trial("YT"), feedforward="sample")
    yaw_err = error_summary(run.reference_lab, run.true)["yaw"]
    assert yaw_err["p95"] == pytest.approx(np.radians(45.0) * 0.02, rel=0.1)
    assert yaw_err["p5"] < 1e-3


def test_recordings_and_vicon_csv(tmp_path):
    tw, run = _run("realistic", seed=1, duration=4.0)
    rec = tw.recording()
    write_recording(rec, tmp_path, tw.settings, 1)
    for name in ("truth.csv", "steps.csv", "imu.csv", "mocap.csv", "events.csv",
                 "settings.json"):
        assert (tmp_path / name).is_file()
    rows = list(csv.reader((tmp_path / "mocap.csv").open()))
    assert rows[0] == ["Trajectories"] and rows[1] == ["100"]
    names = [c for c in rows[2] if c]
    assert "SPM:Center" in names and "SPM:+Y" in names
    assert rows[3][:5] == ["Frame", "Sub Frame", "X", "Y", "Z"] and rows[4][2] == "mm"
    data = rows[5:]
    assert len(data) == len(rec.mocap.frame) > 350
    # the markers in the file move rigidly with the true pose (a rigid fit recovers it)
    markers = np.array([m[1:] for m in tw.settings.mocap.markers]) * 1000.0
    lab = tw.mocap.lab.as_matrix()
    errs = []
    for i, row in enumerate(data):
        vals = np.array([float(x) if x else np.nan for x in row[2:]]).reshape(-1, 3)
        ok = ~np.isnan(vals[:, 0])
        if ok.sum() < 3:
            continue
        p = (vals[ok] - tw.settings.mocap.lab_offset_m * np.array(1000.0)) @ lab  # base, mm
        q = markers[ok]
        h = (q - q.mean(0)).T @ (p - p.mean(0))
        u, _, vt = np.linalg.svd(h)
        d = np.sign(np.linalg.det(vt.T @ u.T))
        rfit = vt.T @ np.diag([1, 1, d]) @ u.T
        errs.append((Rotation.from_matrix(rfit).inv()
                     * _pose_at(rec, rec.mocap.t_true[i])).magnitude())
    assert np.median(errs) < 0.01  # 0.3 mm noise on a ~10 cm marker spread


def _pose_at(rec, t):
    i = int(np.argmin(np.abs(rec.truth.t_true - t)))  # truth is at 1 kHz: within 0.5 ms
    return rec.truth.rotation[i]


def test_mocap_dropouts_leave_empty_cells():
    import dataclasses
    s = preset("realistic")
    s = dataclasses.replace(s, mocap=dataclasses.replace(s.mocap, dropout_prob=0.05))
    tw = DigitalTwin(s, seed=2, record=False)
    tw.advance(5.0)
    fr = tw.read_mocap()
    frac = np.mean(np.isnan(fr.position[..., 0]))
    # stationary fraction of a renewal with start prob p and mean length L: ~ pL / (1 + pL)
    assert 0.05 < frac < 0.25
    assert np.all(np.isnan(fr.position).any(axis=2) == np.isnan(fr.position).all(axis=2))


# ---------------------------------------------------------------------- CLI
@pytest.fixture()
def cli():
    from spmctl.cli.app import app
    return app


def _invoke(app, args):
    return CliRunner().invoke(app, args, env={"COLUMNS": "240", "NO_COLOR": "1"})


def test_cli_json_schema(cli, tmp_path):
    res = _invoke(cli, ["simulate", "--trial", "YT", "--preset", "ideal", "--out",
                                   str(tmp_path / "o"), "--seed", "3", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert set(out["error_rad"]) == {"geodesic", "yaw", "pitch", "roll"}
    for st in out["error_rad"].values():
        assert set(st) == {"max", "mean", "p5", "p95"}
    assert out["realtime_factor"] > 0
    assert (tmp_path / "o" / "mocap.csv").is_file()


@pytest.mark.parametrize("args, text", [
    (["--trial", "NOPE"], "--trial"),
    (["--preset", "perfect"], "--preset"),
    (["--seed", "-1"], "--seed"),
    (["--feedforward", "euler"], "--feedforward"),
])
def test_cli_bad_options(cli, tmp_path, args, text):
    res = _invoke(cli, ["simulate", "--out", str(tmp_path / "o")] + args)
    assert res.exit_code == 2
    assert text in res.output
    assert "Traceback" not in res.output


def test_cli_bad_config(cli, tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[clock]\nperiod_eror_ppm = 3\n")
    res = _invoke(cli, ["simulate", "--out", str(tmp_path / "o"), "--config", str(cfg)])
    assert res.exit_code == 2 and "clock.period_eror_ppm" in res.output
