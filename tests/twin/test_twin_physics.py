"""Physics checks of the twin: IMU, clock, steppers (issue 3's acceptance)."""

import dataclasses

import numpy as np
import pytest
from scipy.signal import welch
from scipy.spatial.transform import Rotation

from spmctl.trajectory import trial
from spmctl.twin import DigitalTwin, preset, run_open_loop
from spmctl.units import STANDARD_GRAVITY as GRAVITY

R = dataclasses.replace


def _with(settings, **sections):
    return R(settings, **{k: R(getattr(settings, k), **v) for k, v in sections.items()})


# ---------------------------------------------------------------------- IMU
def test_static_imu_reads_gravity_in_body_frame():
    pose = Rotation.from_euler("ZYX", [0.7, 0.25, -0.3])
    tw = DigitalTwin("ideal", seed=0, start=pose, record=False)
    tw.advance(0.5)
    s = tw.read_imu()
    assert len(s) > 90
    expected = pose.inv().apply([0.0, 0.0, GRAVITY])
    np.testing.assert_allclose(s.accel, np.broadcast_to(expected, s.accel.shape), atol=1e-9)
    np.testing.assert_allclose(s.gyro, 0.0, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(s.accel, axis=1), GRAVITY, rtol=1e-12)


def test_static_realistic_imu_within_its_tolerances():
    pose = Rotation.from_euler("ZYX", [0.0, 0.2, 0.1])
    tw = DigitalTwin("realistic", seed=4, start=pose, record=False)
    tw.advance(2.0)
    s = tw.read_imu()
    expected = tw.true_pose().inv().apply([0.0, 0.0, GRAVITY])
    # bias 0.01 g, scale 0.5 %, misalignment and mounting 0.3°, 1-sigma: 0.5 m/s^2 is > 4 sigma
    assert np.all(np.abs(s.accel.mean(axis=0) - expected) < 0.5)
    assert np.all(np.abs(s.gyro.mean(axis=0)) < np.radians(2.0))


def test_gyro_noise_matches_its_density():
    base = preset("ideal")
    density = np.radians(3.8e-3)
    s = _with(base, imu=dict(gyro_noise_density=density, accel_noise_density=70e-6 * GRAVITY,
                             bits=16, odr_hz=208.0))
    tw = DigitalTwin(s, seed=11, record=False)
    tw.advance(60.0)
    smp = tw.read_imu()
    fs = 1.0 / np.median(np.diff(smp.t_true))
    for k in range(3):
        f, pxx = welch(smp.gyro[:, k] - smp.gyro[:, k].mean(), fs=fs, nperseg=1024)
        band = (f > 1.0) & (f < 0.8 * fs / 2)
        asd = np.sqrt(np.mean(pxx[band]))  # one-sided amplitude spectral density
        assert asd == pytest.approx(density, rel=0.2)
    # and the Allan deviation at tau = 0.25 s (240 averages) is N / sqrt(2 tau) for white
    # rate noise of one-sided density N
    tau = 0.25
    n = int(round(fs * tau))
    m = len(smp.gyro) // n
    for k in range(3):
        means = smp.gyro[: m * n, k].reshape(m, n).mean(axis=1)
        adev = np.sqrt(0.5 * np.mean(np.diff(means) ** 2))
        assert adev == pytest.approx(density / np.sqrt(2.0 * tau), rel=0.2)


def test_accelerometer_centripetal_term():
    r = np.array([0.04, 0.03, -0.012])
    s = _with(preset("ideal"), imu=dict(lever_arm_m=tuple(r)))
    tw = DigitalTwin(s, seed=0, record=False)
    tw.enable_motors()
    speed = 2500.0  # microsteps/s on all three (a whole 200 µs timer half-period): a yaw spin
    tw.set_speeds([speed] * 3)
    tw.advance(0.2)
    tw.read_imu()
    tw.advance(0.5)
    smp = tw.read_imu()
    omega = np.array([0.0, 0.0, -speed * s.stepper.rad_per_step])  # +c on all turns by -c
    np.testing.assert_allclose(smp.gyro, np.broadcast_to(omega, smp.gyro.shape), rtol=1e-6,
                               atol=1e-9)
    expected = np.cross(omega, np.cross(omega, r)) + np.array([0.0, 0.0, GRAVITY])
    assert np.linalg.norm(np.cross(omega, np.cross(omega, r))) > 0.5  # a term worth testing
    np.testing.assert_allclose(smp.accel, np.broadcast_to(expected, smp.accel.shape), atol=1e-6)


# ---------------------------------------------------------------------- clock
def test_advance_to_device_time_on_an_off_rate_clock():
    tw = DigitalTwin("thesis", seed=0, record=False)
    tw.advance_to_device_time(2.0)
    assert tw.mcu_time_s() == pytest.approx(2.0, abs=1e-12)
    assert tw.mcu_micros() == 2_000_000
    e0 = preset("thesis").clock.period_error_ppm * 1e-6
    # a slow clock: more lab time than device time has passed (warming adds a little)
    assert tw.true_time_s() == pytest.approx(2.0 * (1 + e0), rel=2e-4)
    assert tw.true_time_s() > 2.0 * (1 + e0)
    tw.advance_to_device_time(1.0)  # the past: nothing happens
    assert tw.mcu_time_s() == pytest.approx(2.0, abs=1e-12)


def _last_yaw_down_crossing(t, yaw):
    i = np.flatnonzero((yaw[:-1] > 0) & (yaw[1:] <= 0))[-1]
    return t[i] + (t[i + 1] - t[i]) * yaw[i] / (yaw[i] - yaw[i + 1])


def test_ppm_clock_stretches_the_executed_trajectory():
    traj = trial("YT")
    times = {}
    for ppm in (0.0, 1000.0):
        s = _with(preset("ideal"), clock=dict(period_error_ppm=ppm))
        tw = DigitalTwin(s, seed=0)
        run_open_loop(tw, traj)
        tr = tw.recording().truth
        yaw = tr.rotation.as_euler("ZYX")[:, 0]
        times[ppm] = _last_yaw_down_crossing(tr.t_true, yaw)
    assert times[0.0] > 15.0
    stretch_ppm = (times[1000.0] / times[0.0] - 1.0) * 1e6
    assert stretch_ppm == pytest.approx(1000.0, rel=0.05)


def test_thesis_open_loop_drifts_out_of_phase():
    traj = trial("YT")
    lags = {}
    for name in ("realistic", "thesis"):
        tw = DigitalTwin(name, seed=1)
        run = run_open_loop(tw, traj)
        tr = tw.recording().truth
        yaw = tr.rotation.as_euler("ZYX")[:, 0]
        ref = traj.ypr[:, 0]
        # true and reference zero crossings (downward) in lab time
        def crossings(t, y):
            i = np.flatnonzero((y[:-1] > 0) & (y[1:] <= 0))
            return t[i] + (t[i + 1] - t[i]) * y[i] / (y[i] - y[i + 1])
        c_true = crossings(tr.t_true, yaw - np.mean(yaw))
        c_ref = crossings(traj.t, ref)
        n = min(len(c_true), len(c_ref))
        lags[name] = c_true[:n] - c_ref[:n]
        assert run.duration_true_s > 19.9
    growth = {k: v[-1] - v[0] for k, v in lags.items()}
    assert abs(growth["realistic"]) < 2e-3
    assert growth["thesis"] > 0.04  # ~0.4-0.5 % of the 16 s between first and last crossing


# ---------------------------------------------------------------------- steppers
def _jump(amax, speed, faulty=False):
    s = _with(preset("ideal"), stepper=dict(max_accel_steps_s2=amax),
              generator=dict(faulty=faulty))
    tw = DigitalTwin(s, seed=0, record=False)
    tw.enable_motors()
    tw.set_speeds([speed, 0.0, 0.0])
    tw.advance(0.05)
    return tw


def test_no_slip_below_the_torque_limit_slip_beyond():
    amax = 2.5e6
    limit = np.sqrt(2 * amax * 4.0)  # lag v^2 / 2a reaches the pull-out angle (1 full step)
    below = _jump(amax, 0.97 * limit)
    assert not below.steppers.events
    rotor, counts = below.steppers.rotor_now(), below.step_counts()
    assert np.all(np.abs(rotor - counts) <= 0.5)
    above = _jump(amax, 1.03 * limit)
    assert [e.kind for e in above.steppers.events] == ["slip"]
    lost = above.step_counts() - above.steppers.rotor_now()
    assert lost[0] == pytest.approx(16.0, abs=0.5)  # one electrical cycle, whole microsteps
    assert abs(lost[1]) < 1e-12 and abs(lost[2]) < 1e-12
    # true actuator angle leaves the count: 16 microsteps of actuator rotation
    step = preset("ideal").stepper.rad_per_step
    theta_from_counts = above._theta0 + step * above.step_counts()
    assert (theta_from_counts - above.true_actuator_angles())[0] == pytest.approx(16 * step,
                                                                                   abs=0.5 * step)


def test_disabled_motors_ignore_speeds_and_hold():
    tw = DigitalTwin("ideal", seed=0, record=False)
    tw.enable_motors()
    tw.set_speeds([4000.0, -4000.0, 1000.0])
    tw.advance(0.1)
    counts = tw.step_counts().copy()
    assert np.all(np.abs(counts - [400, -400, 100]) <= 1)
    tw.disable_motors()
    tw.set_speeds([4000.0, 4000.0, 4000.0])
    tw.advance(0.1)
    np.testing.assert_array_equal(tw.step_counts(), counts)
    assert not tw.steppers.events  # stopping an unpowered motor is not a loss of steps
    assert not tw.motors_enabled


def test_normal_trial_loses_no_steps_and_counts_follow_commands():
    traj = trial("YPRT")
    tw = DigitalTwin("realistic", seed=2)
    run_open_loop(tw, traj)
    rec = tw.recording()
    assert rec.events == ()
    assert np.all(np.abs(rec.truth.rotor - rec.truth.counts) <= 0.5 + 1e-9)
    # counts equal the integral of the produced rates over each tick (device time)
    up = rec.updates
    dt = np.diff(np.append(up.t_device, up.t_device[-1] + 0.02))
    expected = np.cumsum(up.produced * dt[:, None], axis=0)
    final = tw.step_counts()
    assert np.all(np.abs(final - expected[-1]) <= 1)


def test_faulty_generator_drops_steps():
    traj = trial("YPRT")
    fine = DigitalTwin("realistic", seed=3)
    run_open_loop(fine, traj)
    s = _with(preset("realistic"), generator=dict(faulty=True, race_window_s=0.3e-6))
    bad = DigitalTwin(s, seed=3)
    run_open_loop(bad, traj)
    stalls = [e for e in bad.steppers.events if e.kind == "stall"]
    assert len(stalls) > 0 and all(e.microsteps >= 0 for e in stalls)
    assert not fine.steppers.events
    # the firmware's counts fall short of the commanded motion (they count what was made)
    diff = np.abs(bad.step_counts() - fine.step_counts())
    assert diff.max() > 5
    # every stall lasts at most one control period (the next update resets the channel)
    assert max(e.duration_s for e in stalls) <= 0.02 + 1e-9


# ---------------------------------------------------------------------- properties
def test_ideal_gyro_integrates_to_the_true_attitude():
    """Each gyro sample is the mean body rate of its interval, so chaining them reproduces the
    true pose change (the IMU and the truth are one motion)."""
    tw = DigitalTwin("ideal", seed=3)
    run_open_loop(tw, trial("YPRT", duration_s=3.0))
    rec = tw.recording()
    dt = tw.imu.period_s
    r = rec.truth.rotation[0]
    for w in rec.imu.gyro:
        r = r * Rotation.from_rotvec(w * dt)
    # the truth at the last IMU sample time: solve it directly from the recorded actuators
    t_last = rec.imu.t_true[-1]
    i = int(np.argmin(np.abs(rec.truth.t_true - t_last)))
    assert abs(rec.truth.t_true[i] - t_last) < 5e-4
    # up to the motion between the two instants (rates stay below 3 rad/s); a wrong frame or
    # sign would be off by the whole ~1 rad swing
    gap = abs(rec.truth.t_true[i] - t_last)
    assert (rec.truth.rotation[i].inv() * r).magnitude() < 3.0 * gap + 1e-9


try:
    from hypothesis import given, settings
    from hypothesis import strategies as st
except ImportError:  # pragma: no cover
    given = None

if given is not None:
    @settings(max_examples=15, deadline=None)
    @given(st.lists(st.tuples(st.floats(-3000, 3000), st.floats(-3000, 3000),
                              st.floats(-3000, 3000)), min_size=1, max_size=12))
    def test_counts_are_the_integral_of_produced_rates(speeds):
        """Correct generator, jumps within the torque limit: the count is the integral of the
        rates the timer produces, and the rotor never leaves it by more than half a step."""
        s = _with(preset("ideal"), stepper=dict(max_accel_steps_s2=1e9))
        tw = DigitalTwin(s, seed=0, record=False)
        tw.enable_motors()
        sp = np.array(speeds)
        tw.apply_speed_schedule(np.arange(len(sp)) * 0.02, sp, len(sp) * 0.02)
        produced = tw.steppers.effective_rate(sp)
        expected = np.sum(produced * 0.02, axis=0)
        assert np.all(np.abs(tw.step_counts() - expected) <= 0.5 + 1e-6)
        assert np.all(np.abs(tw.steppers.rotor_now() - tw.step_counts()) <= 0.5 + 1e-9)
        assert not tw.steppers.events
