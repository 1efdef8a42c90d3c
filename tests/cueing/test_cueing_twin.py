"""The full path on the twin through the public commands: drive -> spmctl cue ->
spmctl simulate --trajectory -> what the test object's accelerometer (the twin's IMU, moved to
the object's place 1 cm below the centre of rotation) felt."""

import json
import math

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from spmctl.cli.app import app
from spmctl.cueing import manoeuvre, profile
from spmctl.units import STANDARD_GRAVITY as GRAVITY

runner = CliRunner()


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["classical", "mpc"])
def test_sustained_braking_on_the_twin(tmp_path, mode):
    """0.5 g held 7 s, brake-controller profile: from 3 s after onset to the end of the hold,
    the sensed longitudinal specific force on the twin is within 0.05 g of the vehicle's."""
    man = manoeuvre("braking-0.5g-hold7s")
    veh_csv = man.vehicle.write_csv(tmp_path / "drive.csv")
    traj = tmp_path / "traj.csv"
    r = runner.invoke(app, ["cue", str(veh_csv), "--out", str(traj), "--mode", mode, "--json"])
    assert r.exit_code == 0, r.output
    cfg = tmp_path / "object.toml"
    cfg.write_text("[imu]\nlever_arm_m = [0.0, 0.0, -0.01]\n")
    sim = tmp_path / "sim"
    r = runner.invoke(app, ["simulate", "--trajectory", str(traj), "--preset", "realistic",
                            "--config", str(cfg), "--out", str(sim), "--json"])
    assert r.exit_code == 0, r.output
    summary = json.loads((sim / "summary.json").read_text())
    assert summary["stalls"] == 0 and summary["slips"] == 0
    imu = pd.read_csv(sim / "imu.csv")
    t0 = summary["simulated_s"] - summary["duration_true_s"]  # lab time of the first tick
    t = imu["t_true_s"].to_numpy() - t0
    acc = imu[["accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2"]].to_numpy()
    mount = math.radians(profile("brake-controller").mount_yaw_deg)
    c, s = math.cos(mount), math.sin(mount)
    fx_obj = c * acc[:, 0] + s * acc[:, 1]  # platform frame -> the object's forward axis
    veh = man.vehicle
    sel = (t >= man.events["onset"] + 3.0) & (t <= man.events["hold_end"])
    assert sel.sum() > 800  # ~4 s of 208 Hz samples
    fx_veh = np.interp(t[sel], veh.t - veh.t[0], veh.specific_force[:, 0])
    err = np.abs(fx_obj[sel] - fx_veh) / GRAVITY
    print(f"twin {mode}: max |error| {err.max():.4f} g at t={t[sel][np.argmax(err)]:.3f}, mean {err.mean():.4f}, p99 {np.percentile(err, 99):.4f}, median felt {np.median(fx_obj[sel]) / GRAVITY:.4f} g")
    assert err.max() < 0.05, err.max()
    # and it is a real braking cue, not a coincidence: ~0.5 g felt
    assert abs(np.median(fx_obj[sel]) / GRAVITY + 0.5) < 0.05
