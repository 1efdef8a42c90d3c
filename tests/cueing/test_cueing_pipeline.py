"""Cueing on every standard manoeuvre: the device's limits checked independently through the
kinematics, the MPC against the classical filter, the felt motion against analytic cases."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from spmctl.control import DEVICE_LIMITS
from spmctl.cueing import MANOEUVRES, DeviceEnvelope, cue, felt_motion, manoeuvre, profile
from spmctl.cueing.profiles import BEST_MOUNT_YAW_DEG
from spmctl.kinematics.spm import CoaxialSPM
from spmctl.kinematics.workspace import analyse_workspace
from spmctl.rotations import rotation_from_yaw_tilt
from spmctl.trajectory import check_trajectory
from spmctl.twin.settings import StepperSettings
from spmctl.units import STANDARD_GRAVITY as GRAVITY

SPM = CoaxialSPM.device()
_RESULTS: dict = {}


def _cue(name, prof, mode):
    key = (name, prof, mode)
    if key not in _RESULTS:
        _RESULTS[key] = cue(manoeuvre(name).vehicle, prof, mode)
    return _RESULTS[key]


def _workspace():
    if "ws" not in _RESULTS:
        _RESULTS["ws"] = analyse_workspace(SPM, directions=720, yaws=1)
    return _RESULTS["ws"]


def _independent_check(traj):
    """The limits recomputed here from the kinematics, not from the envelope's own check."""
    rot = traj.rotation
    assert np.all(SPM.is_reachable(rot))
    check_trajectory(traj, SPM, max_actuator_rate=DEVICE_LIMITS.max_rate, max_cond=10.0)
    theta = np.unwrap(SPM.ipk(rot), axis=0)
    # arm gaps by the convention's formula (docs/conventions.md): never below the 25° rule
    gaps = np.degrees((2 * np.pi / 3 + theta - np.roll(theta, -1, axis=1)) % (2 * np.pi))
    assert np.allclose(gaps.sum(axis=1), 360.0)
    assert gaps.min() >= 25.0
    # the actuator chords per 20 ms tick, and their change (stepper pull-out)
    chord = np.diff(theta, axis=0) / 0.02
    assert np.abs(chord).max() <= DEVICE_LIMITS.max_rate
    st = StepperSettings()
    dv = math.sqrt(2 * st.max_accel_steps_s2 * st.pullout_lag_microsteps) * st.rad_per_step
    assert np.abs(np.diff(chord, axis=0)).max() <= dv
    # the analysis' own workspace, sampled afresh: each pose within its direction's limit
    ws = _workspace()
    n = rot.inv().apply([0.0, 0.0, 1.0])
    tilt = np.degrees(np.arccos(np.clip(n[:, 2], -1, 1)))
    az = np.degrees(np.arctan2(-n[:, 1], -n[:, 0])) % 360.0
    lim = np.degrees(np.interp(az, np.degrees(ws.azimuth), ws.separation, period=360.0))
    assert np.all(tilt <= lim + 0.3)


@pytest.mark.parametrize("mode", ["classical", "mpc"])
@pytest.mark.parametrize("prof", ["brake-controller", "rider"])
@pytest.mark.parametrize("name", list(MANOEUVRES))
def test_every_manoeuvre_stays_within_the_device(name, prof, mode):
    res = _cue(name, prof, mode)
    _independent_check(res.trajectory)
    assert res.cue.check.ok
    assert len(res.trajectory) == len(res.vehicle)


@pytest.mark.parametrize("name,prof", [("braking-0.5g", "brake-controller"),
                                       ("braking-0.8g", "brake-controller"),
                                       ("lane-change", "brake-controller"),
                                       ("braking-0.5g", "rider"), ("braking-0.8g", "rider")])
def test_mpc_beats_classical(name, prof):
    c = _cue(name, prof, "classical").fidelity.force_rmse
    m = _cue(name, prof, "mpc").fidelity.force_rmse
    assert m <= 0.8 * c, (m / GRAVITY, c / GRAVITY)


def test_rider_tilt_rate_never_above_threshold():
    for mode in ("classical", "mpc"):
        res = _cue("braking-0.5g", "rider", mode)
        f = res.fidelity
        # braking has no vehicle roll; the pitch rate the rider feels beyond the vehicle's
        # is the tilt's, at most 3°/s (plus the rotational channel's high-passed dive rate)
        false_rate = np.degrees(np.abs(f.w_felt[:, :2] - f.w_vehicle[:, :2])).max()
        assert false_rate < 3.0 + 2.5
        assert f.metrics()["limit_active_share"]["tilt_rate"] > 0.3


def test_brake_controller_reaches_steady_braking():
    man = manoeuvre("braking-0.5g-hold7s")
    for mode in ("classical", "mpc"):
        f = _cue("braking-0.5g-hold7s", "brake-controller", mode).fidelity
        assert f.window_error(man.events["onset"] + 3.0, man.events["hold_end"]) < 0.01 * GRAVITY


def test_best_mount_is_the_most_tiltable_direction():
    ws = analyse_workspace(SPM, directions=360, yaws=2)
    lim = np.degrees(np.minimum(ws.separation, ws.dexterity))
    az = int(round(BEST_MOUNT_YAW_DEG)) % 360
    assert lim[az] > 59.0 and lim.max() < 61.5
    # along the platform's own +x the rule allows far less
    assert lim[0] < 44.0


def test_envelope_tilt_limit_is_inside_the_workspace():
    env = DeviceEnvelope()
    az = np.linspace(0, 2 * np.pi, 997)
    rot = rotation_from_yaw_tilt(np.zeros_like(az), az, env.tilt_limit(az))
    chk = env.check(rot, np.zeros((len(az), 3)))
    assert np.all(chk.reachable) and chk.min_gap.min() >= math.radians(25.0)
    # 2° beyond the limit along the worst directions the arm-gap rule fails
    worst = az[np.argsort(env.tilt_limit(az))[:5]]
    far = rotation_from_yaw_tilt(np.zeros(5), worst, env.tilt_limit(worst) + math.radians(2.0))
    assert not env.check(far, np.zeros((5, 3))).ok


def test_felt_motion_analytic():
    t = np.arange(200) * 0.02
    # a constant tilt: gravity alone
    rot = Rotation.from_euler("Y", np.full((200, 1), 0.4))
    f, w = felt_motion(t, rot, (0.0, 0.0, -0.01), 0.0)
    assert np.allclose(f, [-GRAVITY * math.sin(0.4), 0.0, GRAVITY * math.cos(0.4)], atol=1e-9)
    assert np.allclose(w, 0.0, atol=1e-12)
    # a constant roll rate about x with the lever arm on z: centripetal term -w² r
    rate = 2.0
    rot = Rotation.from_euler("X", (rate * t)[:, None])
    f, w = felt_motion(t, rot, (0.0, 0.0, -0.05), 0.0)
    g_body = rot.inv().apply([0.0, 0.0, GRAVITY])
    assert np.allclose(w[1:-1], [rate, 0, 0], atol=1e-9)
    assert np.allclose((f - g_body)[2:-2], [0.0, 0.0, rate ** 2 * 0.05], atol=1e-6)
    # a mount yaw turns the felt force into the object's axes
    rot = Rotation.from_euler("Y", np.full((200, 1), 0.3))
    f90, _ = felt_motion(t, rot, (0.0, 0.0, 0.0), 90.0)
    assert np.allclose(f90[:, 1], GRAVITY * math.sin(0.3), atol=1e-9)


def test_fidelity_result_objects(tmp_path):
    res = _cue("lane-change", "brake-controller", "mpc")
    df = res.to_pandas()
    assert {"t", "f_felt_y", "f_vehicle_y", "platform_pitch_rad", "limit_tilt"} <= set(df)
    m = res.fidelity.metrics()
    assert m["force_y_corr"] > 0.95
    fig = res.plot()
    assert len(fig.axes) == 6
    files = res.write_report(tmp_path / "rep")
    assert all(p.exists() and p.stat().st_size > 0 for p in files)
    d = res.to_dict()
    assert d["device_check"]["ok"] and d["mode"] == "mpc"


def test_profiles_configurable():
    from spmctl.errors import ConfigError

    p = profile("rider").with_overrides(tilt_rate_limit_deg_s=5.0)
    assert p.tilt_rate_limit == pytest.approx(math.radians(5.0))
    with pytest.raises(ConfigError):
        profile("rider").with_overrides(tilt_rate=3)
    with pytest.raises(ConfigError):
        profile("rider").with_overrides(scale=-1.0)
    with pytest.raises(ConfigError):
        profile("nobody")


@pytest.mark.parametrize("changes, message", [
    ({"scale": -1.0}, r"^CueingProfile\[rider\]\.scale must be a finite number <= 2 and > 0, "
                      r"got -1\.0$"),
    ({"tilt_rate_limit_deg_s": float("inf")},
     r"^CueingProfile\[rider\]\.tilt_rate_limit_deg_s must be a finite number .* \(deg/s\), "
     r"got inf$"),
    ({"lever_arm_m": (0.0, 0.0, 1.5)},
     r"^CueingProfile\[rider\]\.lever_arm_m\[2\] must be a finite number > -1 and < 1 \(m\), "
     r"got 1\.5$"),
])
def test_profile_settings_have_one_message_shape(changes, message):
    """Profile values are checked by config.check_number like every other setting."""
    from spmctl.errors import ConfigError

    with pytest.raises(ConfigError, match=message):
        profile("rider").with_overrides(**changes)


def test_envelope_settings_have_one_message_shape():
    from spmctl.errors import ConfigError

    with pytest.raises(ConfigError, match=r"^DeviceEnvelope\.max_cond must be a finite number "
                                          r"> 1, got 0\.5$"):
        DeviceEnvelope(max_cond=0.5)
