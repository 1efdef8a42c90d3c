"""Controllers: saturation, setpoint homing, feedforward, closed loops on a known plant."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from spmctl import CoaxialSPM
from spmctl.control import (
    DEVICE_LIMITS,
    ActuatorLimits,
    ClosedLoopController,
    KinematicPlant,
    MagnitudePIDController,
    OpenLoopController,
    PIDSettings,
    SetpointController,
    SetpointSettings,
    orientation_error,
    saturate_rates,
    track,
)
from spmctl.errors import ConfigError

NOM = CoaxialSPM.device()
# the mechanism "as really built" in the kinematic-error tests: every link angle 1° off
TRUE = CoaxialSPM.from_degrees(51.0, 74.0, 101.0)
OFFSET = np.radians([0.5, -0.4, 0.3])  # actuator zero errors (rad)
DT = 0.02


def _rot(ypr):
    return Rotation.from_euler("ZYX", ypr)


# ---------------------------------------------------------------------- limits, saturation
def test_device_rate_limit_from_the_drive():
    # 5000 microsteps/s, 200 steps/rev * 4 microsteps * pulley 5.2 per actuator turn
    assert DEVICE_LIMITS.step_angle == pytest.approx(2 * math.pi / 4160)
    assert DEVICE_LIMITS.max_rate == pytest.approx(5000 * 2 * math.pi / 4160)
    assert DEVICE_LIMITS.max_rate == pytest.approx(7.5520, abs=1e-4)


def test_bad_limits_rejected():
    with pytest.raises(ConfigError, match="pulley_ratio"):
        ActuatorLimits(pulley_ratio=0.0)
    with pytest.raises(ConfigError, match="microsteps"):
        ActuatorLimits(microsteps=2.5)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-100, 100), min_size=3, max_size=3), st.floats(0.1, 20))
def test_saturation_preserves_direction(rates, limit):
    r = np.array(rates)
    out, scale = saturate_rates(r, limit)
    assert np.max(np.abs(out)) <= limit * (1 + 1e-12)
    assert 0 < scale <= 1
    np.testing.assert_allclose(out, scale * r, rtol=0, atol=1e-12)
    if np.max(np.abs(r)) <= limit:
        np.testing.assert_array_equal(out, r)
    else:
        assert np.max(np.abs(out)) == pytest.approx(limit)


def test_controller_saturation_keeps_the_platform_axis():
    """A demand beyond the actuator limit is scaled down; the platform still turns about the
    commanded axis (checked through the inverse Jacobian, J^-1 theta_dot)."""
    rot = _rot([0.4, 0.2, -0.15])
    omega = np.array([2.0, -3.0, 9.0])  # rad/s, far beyond what the actuators can do
    ctl = OpenLoopController(NOM)
    rates = ctl.update(rot, omega)
    assert np.max(np.abs(rates)) == pytest.approx(DEVICE_LIMITS.max_rate)
    w = NOM.angular_velocity(rot, rates)
    np.testing.assert_allclose(w / np.linalg.norm(w), omega / np.linalg.norm(omega), atol=1e-12)
    assert ctl.last.scale == pytest.approx(np.linalg.norm(w) / np.linalg.norm(omega))


# ---------------------------------------------------------------------- error, sign
def test_orientation_error_definition_and_sign_independence():
    meas = _rot([0.3, -0.2, 0.1])
    delta = np.array([0.05, -0.02, 0.03])
    ref = Rotation.from_rotvec(delta) * meas  # R_ref = exp(e^) R_meas
    np.testing.assert_allclose(orientation_error(ref, meas), delta, atol=1e-12)
    flipped_ref = Rotation.from_quat(-ref.as_quat())
    flipped_meas = Rotation.from_quat(-meas.as_quat())
    np.testing.assert_allclose(orientation_error(flipped_ref, flipped_meas), delta, atol=1e-12)
    np.testing.assert_allclose(orientation_error(ref, flipped_meas), delta, atol=1e-12)
    a = ClosedLoopController(NOM).update(ref, np.zeros(3), meas, DT)
    b = ClosedLoopController(NOM).update(flipped_ref, np.zeros(3), flipped_meas, DT)
    np.testing.assert_allclose(a, b, atol=1e-12)


# ---------------------------------------------------------------------- setpoint / homing
def _scalar_arrival_ticks(angle, s=SetpointSettings(), dt=DT):
    """Ticks to arrive when the error angle falls by clip(kp a, min, max) dt per tick."""
    n = 0
    while angle >= s.tolerance:
        angle -= min(max(s.kp * angle, s.min_rate), s.max_rate) * dt
        angle = abs(angle)
        n += 1
    return n


def test_setpoint_rate_law():
    ctl = SetpointController(NOM)
    meas = _rot([0.1, 0.05, 0.0])
    for angle, speed in [(0.8, 0.5), (0.3, 0.3), (0.01, 0.075)]:
        axis = np.array([1.0, -2.0, 0.5]) / np.linalg.norm([1.0, -2.0, 0.5])
        ref = Rotation.from_rotvec(angle * axis) * meas
        rates = ctl.update(ref, meas)
        assert not ctl.arrived
        np.testing.assert_allclose(ctl.last.omega, speed * axis, atol=1e-12)
        np.testing.assert_allclose(rates, NOM.jacobian(meas) @ (speed * axis), atol=1e-12)
    ref = Rotation.from_rotvec(math.radians(0.19) * axis) * meas
    np.testing.assert_array_equal(ctl.update(ref, meas), np.zeros(3))
    assert ctl.arrived


def test_setpoint_converges_along_the_geodesic():
    ref = _rot([0.0, 0.15, -0.1])
    axis = np.array([0.3, 1.0, -0.6]) / np.linalg.norm([0.3, 1.0, -0.6])
    start = Rotation.from_rotvec(-0.7 * axis) * ref  # 40° away
    plant = KinematicPlant(NOM, NOM.ipk(start))
    ctl = SetpointController(NOM)
    ticks = 0
    while True:
        rates = ctl.update(ref, plant.pose)
        if ctl.arrived:
            break
        # the error keeps its axis: the platform moves along the geodesic to the target
        e = ctl.last.error
        # (to first order in the step; the actuators integrate, not the exponential map)
        assert math.acos(min(1.0, e @ axis / np.linalg.norm(e))) < 0.01
        plant.step(rates, DT)
        ticks += 1
        assert ticks < 1000, "setpoint controller did not arrive"
    assert (ref.inv() * plant.pose).magnitude() < math.radians(0.2)
    # the time to arrive matches the scalar rate law (0.5 rad/s, then kp a, then 0.075 rad/s)
    expected = _scalar_arrival_ticks(0.7)
    assert abs(ticks - expected) <= 3, (ticks, expected)


def test_setpoint_homes_a_mechanism_with_kinematic_errors():
    """Closed on the measured pose, homing arrives even when the model is wrong."""
    ref = Rotation.identity()
    start = _rot([0.5, -0.2, 0.25])
    plant = KinematicPlant(TRUE, NOM.ipk(start), actuator_offset=OFFSET)
    ctl = SetpointController(NOM)
    for _ in range(1000):
        rates = ctl.update(ref, plant.pose)
        if ctl.arrived:
            break
        plant.step(rates, DT)
    assert ctl.arrived
    assert (ref.inv() * plant.pose).magnitude() < math.radians(0.2)


def test_bad_setpoint_settings_rejected():
    with pytest.raises(ConfigError, match="min_rate"):
        SetpointSettings(min_rate=1.0, max_rate=0.5)
    with pytest.raises(ConfigError, match="tolerance"):
        SetpointSettings(tolerance=0.0)


# ---------------------------------------------------------------------- feedforward
def test_feedforward_matches_finite_differences_of_ipk():
    rng = np.random.default_rng(3)
    ctl = OpenLoopController(NOM)
    h = 1e-6
    for _ in range(20):
        rot = _rot(rng.uniform([-np.pi, -0.4, -0.4], [np.pi, 0.4, 0.4]))
        omega = rng.normal(0.0, 0.5, 3)
        fd = (NOM.ipk(Rotation.from_rotvec(h * omega) * rot)
              - NOM.ipk(Rotation.from_rotvec(-h * omega) * rot)) / (2 * h)
        np.testing.assert_allclose(ctl.update(rot, omega), fd, atol=1e-6)


def test_open_loop_yaw_ramp_is_exact_on_the_nominal_plant():
    """Pure yaw needs equal actuator rates (the yaw decoupling), so the open loop is exact."""
    t = np.arange(0.0, 4.0 + 1e-9, DT)
    w = math.radians(45.0)
    r0 = _rot([0.0, 0.2, 0.1])
    rot_ref = Rotation.from_rotvec(np.outer(w * t, [0, 0, 1])) * r0
    res = track(OpenLoopController(NOM), KinematicPlant(NOM, NOM.ipk(r0)), t, rot_ref,
                np.tile([0.0, 0.0, w], (len(t), 1)))
    np.testing.assert_allclose(res.rates, -w, atol=1e-9)
    assert res.geodesic.max() < 1e-9


# ---------------------------------------------------------------------- closed loop
def _yaw_ramp(duration=12.0, w=math.radians(45.0), tilt=(0.25, -0.17)):
    t = np.arange(0.0, duration + 1e-9, DT)
    r0 = _rot([0.0, *tilt])
    rot_ref = Rotation.from_rotvec(np.outer(w * t, [0, 0, 1])) * r0
    return t, rot_ref, np.tile([0.0, 0.0, w], (len(t), 1)), r0


def test_vector_pid_removes_a_constant_kinematic_error_magnitude_form_cannot():
    """A constant yaw ramp on a mechanism whose link angles, actuator zeros and transmission
    ratio all differ from the model. The transmission error s makes the platform turn at s
    times the commanded yaw rate: a constant velocity error.

    Known truth (type-1 loop on a ramp): P-only settles at e = (1 - s) w / (s kp); a vector
    PID's integrator settles at I_z = (1 - s) w / s and the error goes to 0; the magnitude
    form's integrator sees |e| >= 0 only, so it winds to its limit and the error chatters.
    """
    s = 0.97
    w = math.radians(45.0)
    t, rot_ref, omega_ref, r0 = _yaw_ramp(w=w)
    late = t > t[-1] - 2.0

    def run(ctl):
        plant = KinematicPlant(TRUE, NOM.ipk(r0), actuator_offset=OFFSET, rate_scale=s)
        return track(ctl, plant, t, rot_ref, omega_ref)

    p_only = run(ClosedLoopController(NOM, PIDSettings(ki=0.0, integrator_limit=0.0)))
    np.testing.assert_allclose(p_only.geodesic[late], (1 - s) * w / (s * 3.0), rtol=1e-6)

    vec = ClosedLoopController(NOM)
    res_vec = run(vec)
    assert res_vec.geodesic[0] > 0.02  # the kinematic error is there to begin with
    assert res_vec.geodesic[late].max() < 1e-6
    np.testing.assert_allclose(vec.pid.integral, [0.0, 0.0, (1 - s) * w / s], atol=1e-6)

    mag = MagnitudePIDController(NOM)
    res_mag = run(mag)
    assert mag.pid.integral == pytest.approx(mag.pid.settings.integrator_limit)
    assert res_mag.geodesic[late].min() > 1e-3  # it never gets there
    assert res_mag.geodesic[late].mean() > 1000 * res_vec.geodesic[late].mean()


def test_vector_pid_integrator_beats_p_only_on_a_tilt_ramp_with_geometry_errors():
    """Link-angle and actuator-zero errors alone (exact transmission) on a 10°/s pitch ramp:
    the velocity map is wrong by a nearly constant amount, which the integrator cancels."""
    t = np.arange(0.0, 4.0 + 1e-9, DT)
    w = math.radians(10.0)
    pitch = -math.radians(20.0) + w * t
    rot_ref = Rotation.from_euler("ZYX", np.stack([0 * t, pitch, 0 * t], axis=1))
    omega_ref = np.tile([0.0, w, 0.0], (len(t), 1))  # yaw = roll = 0: omega = pitch rate e_y

    def run(ctl):
        plant = KinematicPlant(TRUE, NOM.ipk(rot_ref[0]), actuator_offset=OFFSET)
        return track(ctl, plant, t, rot_ref, omega_ref).geodesic

    p_only = run(ClosedLoopController(NOM, PIDSettings(ki=0.0, integrator_limit=0.0)))
    vec = run(ClosedLoopController(NOM))
    opened = run(OpenLoopController(NOM))
    late = t > 3.0
    assert opened[late].min() > 0.01  # open loop keeps the initial kinematic error, and more
    assert p_only[late].min() > 1e-3  # P-only lags by a steady amount
    assert vec[late].max() < 0.1 * p_only[late].min()


def test_closed_loop_converges_from_an_offset_to_a_fixed_pose():
    ref = _rot([0.3, 0.2, -0.1])
    t = np.arange(0.0, 8.0 + 1e-9, DT)
    start = Rotation.from_rotvec([0.2, -0.15, 0.1]) * ref
    plant = KinematicPlant(TRUE, NOM.ipk(start), actuator_offset=OFFSET)
    res = track(ClosedLoopController(NOM), plant, t, Rotation.concatenate([ref] * len(t)),
                np.zeros((len(t), 3)))
    assert res.geodesic[0] > 0.25
    assert res.geodesic[-1] < 1e-5


def test_closed_loop_converges_from_an_offset_onto_a_trial():
    from spmctl.trajectory import trial

    tr = trial("YPRT", duration_s=8.0)
    start = Rotation.from_rotvec([0.2, -0.15, 0.1]) * tr.rotation[0]
    plant = KinematicPlant(NOM, NOM.ipk(start))
    res = track(ClosedLoopController(NOM), plant, tr.t, tr.rotation, tr.omega)
    assert res.geodesic[0] > 0.25
    # from 0.27 rad to the loop's own tracking error on the triangle corners (~0.02 rad)
    assert res.geodesic[tr.t > 3.0].max() < 0.03


def test_closed_loop_needs_measurement_and_dt():
    ctl = ClosedLoopController(NOM)
    with pytest.raises(ValueError, match="measured"):
        ctl.update(Rotation.identity(), np.zeros(3), None, DT)
    with pytest.raises(ValueError, match="dt"):
        ctl.update(Rotation.identity(), np.zeros(3), Rotation.identity(), 0.0)
    with pytest.raises(ValueError, match="omega_ref"):
        ctl.update(Rotation.identity(), np.zeros(2), Rotation.identity(), DT)
    with pytest.raises(ValueError, match="single"):
        ctl.update(Rotation.identity(2), np.zeros(3), Rotation.identity(), DT)
