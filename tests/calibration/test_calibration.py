"""Kinematic calibration (spmctl.calibration, ``spmctl calibrate``).

Truth is independent of the fit: a GeneralSPM that generated the data exactly (synthetic), the
nominal CoaxialSPM (the identity calibration), finite differences, and on the twin the true
pose of the built mechanism (twin/truth.csv of a different session than the one calibrated).
"""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.transform import Rotation, Slerp

from spmctl.analysis.mocap import MeasuredOrientation
from spmctl.calibration import (
    STEP_RAD,
    Calibration,
    CalibrationError,
    CalibrationSettings,
    SessionData,
    calibrate,
    evaluate,
    read_session,
)
from spmctl.calibration.fit import initial_frames, FitProblem
from spmctl.kinematics.general import GeneralSPM
from spmctl.kinematics.spm import CoaxialSPM
from spmctl.trajectory import trial

NOM = CoaxialSPM.device()


def _built(seed=3):
    rng = np.random.default_rng(seed)
    return GeneralSPM.perturbed(NOM, rng, np.radians(0.5), np.radians(0.5), 0.0)


def _truth_cal(mech):
    z = np.radians([0.8, -1.2, 0.5])
    f = Rotation.from_rotvec([0.01, -0.02, 0.3])
    g = Rotation.from_rotvec([-0.03, 0.02, -0.1])
    return Calibration.from_mechanism(mech, NOM, z, f, g)


def _firmware_angles(mech, truth, rot):
    ref = np.full((len(rot), 3), NOM.actuator_origin)
    return mech.ipk(rot, reference=ref) - truth.zero_offset


def _synthetic_session(truth, mech, outlier_fraction=0.0, seed=0):
    """Telemetry of trial YPRS on the device clock; the mocap sees F fpk(theta + z) G exactly
    at each tick's mocap time (the host clock 0.4 % off the device's, the mocap's 20 ppm off
    the host's, a 3 s offset)."""
    th = _firmware_angles(mech, truth, trial("YPRS").rotation)
    counts = np.round((th - NOM.actuator_origin) / STEP_RAD).astype(np.int64)
    t_dev = np.arange(len(counts)) * 0.02
    host = (0.1, 1.004)
    t_host = host[0] + host[1] * t_dev
    t_m = 3.0 + (1.0 + 20e-6) * t_host
    rot = truth.model_counts(counts)
    if outlier_fraction:
        rng = np.random.default_rng(seed)
        bad = rng.random(len(rot)) < outlier_fraction
        kick = Rotation.from_rotvec(rng.standard_normal((int(bad.sum()), 3)) * 0.2)
        q = rot.as_quat()
        q[bad] = (rot[bad] * kick).as_quat()
        rot = Rotation.from_quat(q)
    meas = MeasuredOrientation(t_m, rot, np.arange(len(t_m)) + 1)
    return SessionData(t_dev, t_host, counts, meas, host)


# ------------------------------------------------------------------ the model
def test_nominal_calibration_is_the_coaxial_model():
    cal = Calibration.from_nominal(NOM)
    rot = Rotation.from_euler("ZYX", [[0.3, 0.2, -0.1], [-2.0, -0.3, 0.25], [0, 0, 0]])
    th = NOM.ipk(rot)
    assert np.max((cal.model(th).inv() * rot).magnitude()) < 1e-9
    assert np.allclose(cal.theta_from_counts([0, 0, 0]), NOM.actuator_origin)
    assert np.isclose(STEP_RAD, 2 * np.pi / 4160)


def test_fast_single_solve_matches_the_batch_solver():
    mech = _built()
    cal = _truth_cal(mech)
    rng = np.random.default_rng(1)
    ypr = np.column_stack([rng.uniform(-np.pi, np.pi, 30), rng.uniform(-0.5, 0.5, 30),
                           rng.uniform(-0.5, 0.5, 30)])
    rot = Rotation.from_euler("ZYX", ypr)
    th = cal.ipk(rot)
    batch = cal.model(th)  # the reference implementation (GeneralSPM.fpk)
    for k in range(len(th)):
        near = batch[k] * Rotation.from_rotvec(rng.standard_normal(3) * 0.02)
        one = cal.model(th[k], guess=near)
        assert (one.inv() * batch[k]).magnitude() < 1e-9
        # a far guess falls back to the global solve and still finds the device's mode
        far = cal.model(th[k], guess=Rotation.from_rotvec([0.0, 2.5, 0.0]))
        assert (far.inv() * batch[k]).magnitude() < 1e-9
    assert (rot.inv() * batch).magnitude().max() < 1e-9


def test_ipk_inverts_the_model():
    cal = _truth_cal(_built())
    rot = Rotation.from_euler("ZYX", [[0.1, 0.3, -0.2], [2.5, -0.2, 0.1]])
    th = cal.ipk(rot)
    assert th.shape == (2, 3)
    assert (cal.model(th).inv() * rot).magnitude().max() < 1e-9
    single = cal.ipk(rot[0])
    assert single.shape == (3,) and np.allclose(single, th[0])


def test_jacobian_matches_finite_differences():
    cal = _truth_cal(_built())
    rot = Rotation.from_euler("ZYX", [0.4, 0.25, -0.15])
    jac = cal.jacobian(rot)
    h = 1e-6
    for k in range(3):
        d = np.zeros(3)
        d[k] = h
        plus = cal.ipk(Rotation.from_rotvec(d) * rot)  # fixed-frame (mocap frame) turn
        minus = cal.ipk(Rotation.from_rotvec(-d) * rot)
        assert np.allclose((plus - minus) / (2 * h), jac[:, k], atol=1e-6)


def test_fit_jacobian_matches_finite_differences():
    mech = _built()
    truth = _truth_cal(mech)
    sess = _synthetic_session(truth, mech)
    from spmctl.calibration.fit import MocapTrack

    track = MocapTrack(sess.measured.t_mocap, sess.measured.rotation)
    idx = np.arange(100, 400, 7)
    theta = truth.theta_from_counts(sess.counts[idx])
    base = (np.full(3, NOM.alpha1), np.full(3, NOM.alpha2), np.full(3, NOM.beta),
            2 * np.pi * np.arange(3) / 3)
    free = np.ones(14 + 6 + 3, dtype=bool)
    prob = FitProblem(theta, sess.t_host[idx], track, base, np.eye(3), np.eye(3), 3.0, 10.0, 2,
                    np.full(14, 0.03), free)
    rng = np.random.default_rng(4)
    x = rng.standard_normal(prob.n) * 0.01
    x[-3:] = [3.0 + 10.0 * 1.00002 - 3.0 - 10.0, 2e-5, 0.0]
    jac = prob.jacobian(x)
    steps = np.where(np.arange(prob.n) >= 20, 1e-7, 1e-6)
    for k in range(prob.n):
        d = np.zeros(prob.n)
        d[k] = steps[k]
        fd = (prob.residual(x + d) - prob.residual(x - d)) / (2 * steps[k])
        # the mocap is piecewise geodesic: a sample whose time crosses a frame moves its
        # derivative by a kink, so compare the time columns on the bulk of the rows
        tol = 2e-5 * max(1.0, np.abs(fd).max())
        close = np.abs(fd - jac[:, k]) <= tol
        assert close.mean() > (0.97 if k >= 20 else 0.999), k


def test_save_and_load_round_trip(tmp_path):
    cal = _truth_cal(_built())
    path = cal.save(tmp_path / "cal.json")
    back = Calibration.load(path)
    for name in ("alpha1", "alpha2", "beta", "eta", "zero_offset"):
        assert np.array_equal(getattr(back, name), getattr(cal, name))
    th = cal.ipk(Rotation.from_euler("ZYX", [[0.2, 0.1, 0.0], [1.0, -0.2, 0.3]]))
    assert (back.model(th).inv() * cal.model(th)).magnitude().max() < 1e-12
    d = json.loads(path.read_text())
    assert d["format"] == "spmctl-calibration" and "rad" in d["units"]


def test_bad_calibration_files_raise_clearly(tmp_path):
    p = tmp_path / "c.json"
    p.write_text("{not json")
    with pytest.raises(CalibrationError, match="not JSON"):
        Calibration.load(p)
    p.write_bytes(b"{\"format\": \"\xff\xfe\"}")  # not UTF-8: once a bare codec error
    with pytest.raises(CalibrationError, match="c.json: not JSON"):
        Calibration.load(p)
    p.write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(CalibrationError, match="not a spmctl-calibration file"):
        Calibration.load(p)
    d = _truth_cal(_built()).to_dict()
    del d["beta_rad"]
    p.write_text(json.dumps(d))
    with pytest.raises(CalibrationError, match="missing key 'beta_rad'"):
        Calibration.load(p)
    d = _truth_cal(_built()).to_dict()
    d["alpha1_rad"] = [0.8, 0.9]
    p.write_text(json.dumps(d))
    with pytest.raises(CalibrationError, match="alpha1"):
        Calibration.load(p)
    with pytest.raises(CalibrationError, match="cannot read"):
        Calibration.load(tmp_path / "missing.json")


# ------------------------------------------------------------------ the fit, synthetic
def test_fit_recovers_the_pose_map_of_exact_data():
    mech = _built()
    truth = _truth_cal(mech)
    cal = calibrate(_synthetic_session(truth, mech), NOM)
    # held out: another trial's poses, not in the fit
    th = _firmware_angles(mech, truth, trial("YPRT").rotation)
    err = (truth.model(th).inv() * cal.model(th)).magnitude()
    nominal = (truth.model(th).inv() * Calibration.from_nominal(NOM).model(th)).magnitude()
    assert nominal.max() > 0.05  # the build errors matter
    assert err.max() < 1e-6
    assert cal.fit["residual_rad"]["calibrated"]["max"] < 1e-6
    # the time map: t_mocap = 3 + (1 + 20 ppm) t_host
    tm = cal.fit["time_map"]
    assert abs(tm["rate_ppm"] - 20.0) < 0.01
    assert abs(tm["offset_s"] - (3.0 + 1.00002 * tm["t_center_s"])) < 1e-7
    # the link angles the data determine; the zero offsets up to their common part (a gauge
    # with the yaw of F)
    assert np.max(np.abs(cal.alpha1 - mech.alpha1)) < 1e-6
    assert np.ptp(cal.zero_offset - truth.zero_offset) < 1e-6
    assert all(np.all(np.isfinite(v)) for v in cal.std.values())


def _noisy_session(truth, mech, sigma, outlier_fraction=0.0, seed=7):
    """As ``_synthetic_session``, but the mocap runs at 100 Hz on its own phase (poses from
    the unquantised angles between ticks), with white noise of ``sigma`` (rad) and a fraction
    of frames turned by ~0.35 rad."""
    traj = trial("YPRS")
    sess = _synthetic_session(truth, mech)
    rng = np.random.default_rng(seed)
    t_m = np.arange(3.1037, 3.0 + 1.00002 * sess.t_host[-1], 0.01)
    t_dev = ((t_m - 3.0) / 1.00002 - 0.1) / 1.004
    keep = (t_dev >= 0) & (t_dev <= traj.t[-1])
    t_m, t_dev = t_m[keep], t_dev[keep]
    rot = truth.model(_firmware_angles(mech, truth, Slerp(traj.t, traj.rotation)(t_dev)))
    rot = rot * Rotation.from_rotvec(rng.standard_normal((len(rot), 3)) * sigma)
    bad = rng.random(len(rot)) < outlier_fraction
    if bad.any():
        q = rot.as_quat()
        q[bad] = (rot[bad] * Rotation.from_rotvec(rng.standard_normal((int(bad.sum()), 3))
                                                   * 0.2)).as_quat()
        rot = Rotation.from_quat(q)
    meas = MeasuredOrientation(t_m, rot, np.arange(len(t_m)) + 1)
    return SessionData(sess.t_device, sess.t_host, sess.counts, meas, sess.host_from_device)


def test_robust_loss_ignores_outlier_frames():
    mech = _built()
    truth = _truth_cal(mech)
    th = _firmware_angles(mech, truth, trial("YPRS").rotation)

    def error(sess, loss):
        cal = calibrate(sess, NOM, CalibrationSettings(loss=loss))
        return np.percentile((truth.model(th).inv() * cal.model(th)).magnitude(), 95)

    clean = error(_noisy_session(truth, mech, 1e-3), "soft_l1")
    dirty = _noisy_session(truth, mech, 1e-3, outlier_fraction=0.03)
    robust, plain = error(dirty, "soft_l1"), error(dirty, "linear")
    # measured: clean 0.0004, robust 0.0048 (67 pairs rejected), plain 0.0118 rad
    assert clean < 1e-3  # on the poses of the session: below the mocap's own noise
    assert robust < 0.6 * plain
    assert robust < 0.01


def test_read_session_rejects_bad_input(tmp_path):
    with pytest.raises(CalibrationError, match="is not a folder"):
        read_session(tmp_path / "nope", tmp_path / "m.csv")
    run = tmp_path / "run"
    run.mkdir()
    with pytest.raises(CalibrationError, match="no telemetry.csv"):
        read_session(run, tmp_path / "m.csv")
    (run / "reference.csv").write_text("t,yaw,pitch,roll,yaw_rate,pitch_rate,roll_rate\n"
                                       "0,0,0,0,0,0,0\n0.02,0,0,0,0,0,0\n")
    head = "t_host,t_device,state,qw,qx,qy,qz,n0,n1,n2,fifo\n"
    (run / "telemetry.csv").write_text(head)
    mocap = tmp_path / "m.csv"
    with pytest.raises(CalibrationError, match="does not exist"):
        read_session(run, mocap)
    mocap.write_text("t,qw,qx,qy,qz\n0,1,0,0,0\n0.01,1,0,0,0\n0.02,1,0,0,0\n")
    with pytest.raises(CalibrationError, match="holds no rows"):
        read_session(run, mocap)
    rows = "".join(f"{0.02 * k:.3f},{0.02 * k:.3f},1,1,0,0,0,0,0,0,0\n" for k in range(5))
    (run / "telemetry.csv").write_text(head + rows)
    with pytest.raises(CalibrationError, match="no telemetry after homing"):
        read_session(run, mocap)
    rows = "".join(f"{0.02 * k:.3f},{0.02 * (k % 3):.3f},0,1,0,0,0,{k},0,0,0\n"
                   for k in range(6))
    (run / "telemetry.csv").write_text(head + rows)
    with pytest.raises(CalibrationError, match="t_device does not increase at data row 4"):
        read_session(run, mocap)
    # a session and a recording without motion cannot be aligned
    rows = "".join(f"{0.02 * k:.3f},{0.02 * k:.3f},0,1,0,0,0,{k},{k},{k},0\n"
                   for k in range(300))
    (run / "telemetry.csv").write_text(head + rows)
    mocap.write_text("t,qw,qx,qy,qz\n" + "".join(f"{0.01 * k:.2f},1,0,0,0\n"
                                                  for k in range(600)))
    with pytest.raises(CalibrationError, match="no motion"):
        calibrate(read_session(run, mocap))


def test_settings_are_checked():
    with pytest.raises(ValueError, match="time_degree"):
        CalibrationSettings(time_degree=5)
    with pytest.raises(ValueError, match="mocap_vertical"):
        CalibrationSettings(mocap_vertical="up")
    with pytest.raises(ValueError, match="link_prior_deg"):
        CalibrationSettings(link_prior_deg=0.0)


# ------------------------------------------------------------------ the twin
@pytest.fixture(scope="module")
def twin_sessions(tmp_path_factory):
    """Two open-loop sessions of our firmware on the thesis hardware (one build: seed 0)."""
    from spmctl.experiments import SessionJob

    root = tmp_path_factory.mktemp("calibration")
    out = {}
    for name in ("YPRS", "YPRT"):
        folder = root / name
        res = SessionJob("thesis", "spmctl", "open", name, 0, folder).run()
        assert res.outcome == "completed", res.message
        out[name] = folder
    return out


def _truth(folder):
    tr = pd.read_csv(folder / "twin" / "truth.csv")
    return tr, Rotation.from_quat(tr[["qx", "qy", "qz", "qw"]].to_numpy())


def _analysis_frames(folder):
    """F*, G* with R_mocap = F* R_true G*: the mocap's analysis frame against the twin's base
    and platform frames, from the mocap orientation and the truth of the calibration session
    (frame times through the twin's own mocap clock). Independent of the calibration."""
    from spmctl.twin.twin import DigitalTwin

    meas = read_session(folder, folder / "twin" / "mocap.csv").measured
    tw = DigitalTwin("thesis", seed=0)
    rate = tw.settings.mocap.rate_hz
    k_first = int(np.ceil(tw.mocap_clock.clock_from_true(0.0) * rate))
    t_true = tw.mocap_clock.true_from_clock((meas.frame - 1 + k_first) / rate)
    tr, rot = _truth(folder)
    ok = (t_true > tr.t_true_s.iloc[0]) & (t_true < tr.t_true_s.iloc[-1])
    true = Slerp(tr.t_true_s.to_numpy(), rot)(t_true[ok])
    f, g = initial_frames(meas.rotation[ok].as_matrix(), true.as_matrix())
    return Rotation.from_matrix(f), Rotation.from_matrix(g)


def _pose_errors(cal, folder, f, g):
    """Geodesic error (rad) of ``cal``'s pose from the session's telemetry counts against the
    true pose at each tick (device time), both in the mocap's analysis frame."""
    from spmctl.runfolder import read_run_folder

    tel = read_run_folder(folder).telemetry
    first = int(np.flatnonzero(tel.state == 1)[-1]) + 2
    tr, rot = _truth(folder)
    true = Slerp(tr.t_device_s.to_numpy(), rot)(tel.t_device[first:])
    return (cal.model_counts(tel.counts[first:]).inv() * (f * true * g)).magnitude()


def test_twin_calibration_reaches_the_accuracy_the_nominal_model_cannot(twin_sessions):
    cal_dir, other = twin_sessions["YPRS"], twin_sessions["YPRT"]
    cal = calibrate(read_session(cal_dir, cal_dir / "twin" / "mocap.csv"))
    f, g = _analysis_frames(cal_dir)
    err_cal = _pose_errors(cal, other, f, g)
    err_nom = _pose_errors(Calibration.from_nominal(), other, f, g)
    p95_cal, p95_nom = np.percentile(err_cal, 95), np.percentile(err_nom, 95)
    # measured: calibrated ~0.002 rad (count quantisation alone gives ~0.001), nominal ~0.085
    assert p95_cal < 0.004
    assert p95_nom > 0.04 and p95_nom > 10 * p95_cal
    res = cal.fit["residual_rad"]
    assert res["calibrated"]["rms"] < 0.5 * res["nominal_frames"]["rms"]
    assert res["nominal_frames"]["rms"] < res["nominal_identity"]["rms"]
    # the held-out check against the other session's mocap tells the same without truth
    check = evaluate(cal, read_session(other, other / "twin" / "mocap.csv"))
    assert check["calibrated"]["rms"] < 0.5 * check["nominal_frames"]["rms"]
    assert check["nominal_frames"]["rms"] < check["nominal_identity"]["rms"]


def test_cli_calibrate(twin_sessions, tmp_path):
    from typer.testing import CliRunner

    from spmctl.cli.app import app
    run = twin_sessions["YPRS"]
    out = tmp_path / "cal.json"
    runner = CliRunner()
    res = runner.invoke(app, ["calibrate", "--run", str(run), "--mocap",
                              str(run / "twin" / "mocap.csv"), "--out", str(out), "--json",
                              "--max-pairs", "400"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.output)
    assert summary["pairs"] > 300
    r = summary["residual_rad"]
    assert r["calibrated"]["rms"] < r["nominal_identity"]["rms"]
    cal = Calibration.load(out)
    assert cal.fit["pairs"] == summary["pairs"]
    # bad input: exit code 2 and a message that names the problem
    res = runner.invoke(app, ["calibrate", "--run", str(run), "--mocap",
                              str(tmp_path / "none.csv"), "--out", str(out)])
    assert res.exit_code == 2 and "does not exist" in res.output
    res = runner.invoke(app, ["calibrate", "--run", str(tmp_path), "--mocap",
                              str(run / "twin" / "mocap.csv"), "--out", str(out)])
    assert res.exit_code == 2 and "no telemetry.csv" in res.output
    res = runner.invoke(app, ["calibrate", "--run", str(run), "--mocap",
                              str(run / "twin" / "mocap.csv"), "--time-degree", "7"])
    assert res.exit_code == 2


def _random_poses(rng, n: int) -> Rotation:
    """``n`` poses of any yaw and pitch and roll within 0.4 rad."""
    return Rotation.from_euler("ZYX", np.column_stack([rng.uniform(-3, 3, n),
                                                       rng.uniform(-0.4, 0.4, n),
                                                       rng.uniform(-0.4, 0.4, n)]))


def test_single_pose_paths_agree_with_the_stacked_rotation_path():
    # model/jacobian of one pose compose F, G on plain floats; the stacked path uses Rotation
    cal = _truth_cal(_built())
    rng = np.random.default_rng(7)
    rot = _random_poses(rng, 40)
    th = cal.ipk(rot)
    jac = cal.jacobian(rot)
    for k in range(len(rot)):
        assert np.allclose(cal.jacobian(rot[k]), jac[k], rtol=0, atol=1e-12)
        near = rot[k] * Rotation.from_rotvec(rng.standard_normal(3) * 0.01)
        one = cal.model(th[k], guess=near)
        assert one.single and (one.inv() * rot[k]).magnitude() < 1e-10
        assert np.allclose(cal.ipk(one), th[k], atol=1e-10)


def test_quaternion_paths_give_the_rotation_paths_bits():
    # model_quat and jacobian_rows (a per-tick watch's) hold what model and jacobian give
    from spmctl.rotations.fast import quat_of

    cal = _truth_cal(_built())
    rng = np.random.default_rng(8)
    rot = _random_poses(rng, 30)
    th = cal.ipk(rot)
    for k in range(len(rot)):
        near = rot[k] * Rotation.from_rotvec(rng.standard_normal(3) * 0.01)
        assert cal.model_quat(th[k], quat_of(near)) == quat_of(cal.model(th[k], guess=near))
        assert cal.model_quat(th[k]) == quat_of(cal.model(th[k]))
        assert np.array_equal(np.array(cal.jacobian_rows(quat_of(rot[k]))),
                              cal.jacobian(rot[k]))
