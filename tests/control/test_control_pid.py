"""PID: hand-computed sequences, limits, anti-windup, derivative averaging, dt handling."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spmctl.control import PID, TRAJECTORY_PID, PIDSettings
from spmctl.errors import ConfigError


def test_seed_defaults():
    s = TRAJECTORY_PID
    assert (s.kp, s.ki, s.kd) == (3.0, 25.0, 0.15)
    assert s.output_limit == 1.0 and s.integrator_limit == 0.3 and s.derivative_window == 3


def test_hand_computed_sequence_with_varying_dt():
    # kp 2, ki 10, kd 0.5, no limits, derivative over the last 3 differences.
    pid = PID(PIDSettings(kp=2.0, ki=10.0, kd=0.5, output_limit=math.inf,
                          integrator_limit=math.inf))
    errors = [0.1, 0.3, 0.2, 0.0, -0.1]
    dts = [0.02, 0.01, 0.02, 0.04, 0.02]
    # worked by hand:
    # k0: I = 10*0.1*0.02 = 0.02;           D = 0            u = 0.2 + 0.02 = 0.22
    # k1: I = 0.02 + 10*0.3*0.01 = 0.05;    d1 = 0.2/0.01 = 20,  D = 20
    #     u = 0.6 + 0.05 + 10 = 10.65
    # k2: I = 0.05 + 10*0.2*0.02 = 0.09;    d2 = -0.1/0.02 = -5, D = (20-5)/2 = 7.5
    #     u = 0.4 + 0.09 + 3.75 = 4.24
    # k3: I = 0.09 + 0 = 0.09;              d3 = -0.2/0.04 = -5, D = (20-5-5)/3 = 10/3
    #     u = 0 + 0.09 + 5/3 = 1.756666...
    # k4: I = 0.09 - 10*0.1*0.02 = 0.07;    d4 = -0.1/0.02 = -5, D = (-5-5-5)/3 = -5
    #     u = -0.2 + 0.07 - 2.5 = -2.63
    expected = [0.22, 10.65, 4.24, 0.09 + 5.0 / 3.0, -2.63]
    integrals = [0.02, 0.05, 0.09, 0.09, 0.07]
    for e, dt, u, i in zip(errors, dts, expected, integrals):
        assert pid.update(e, dt) == pytest.approx(u, abs=1e-12)
        assert pid.integral == pytest.approx(i, abs=1e-12)


def test_vector_loops_are_independent_and_match_scalar_loops():
    rng = np.random.default_rng(7)
    s = TRAJECTORY_PID
    vec = PID(s, size=3)
    scalars = [PID(s) for _ in range(3)]
    for _ in range(200):
        e = rng.normal(0.0, 0.05, 3)
        dt = rng.uniform(0.005, 0.03)
        out = vec.update(e, dt)
        ref = [p.update(float(x), dt) for p, x in zip(scalars, e)]
        np.testing.assert_allclose(out, ref, rtol=0, atol=1e-15)
    assert vec.integral.shape == (3,)


def test_output_limit():
    pid = PID(PIDSettings(kp=10.0, ki=0.0, kd=0.0, output_limit=1.0))
    assert pid.update(0.5, 0.02) == 1.0
    assert pid.saturated
    assert pid.update(-0.5, 0.02) == -1.0
    assert pid.update(0.05, 0.02) == pytest.approx(0.5)
    assert not pid.saturated


def test_integrator_limit_in_output_units():
    # pure integral: the term ki * sum(e dt) grows linearly and stops at the limit
    pid = PID(PIDSettings(kp=0.0, ki=25.0, kd=0.0, output_limit=1.0, integrator_limit=0.3))
    outs = [pid.update(0.1, 0.02) for _ in range(10)]
    # 25 * 0.1 * 0.02 = 0.05 per tick -> 0.05, 0.10, ..., capped at 0.3 from tick 6
    np.testing.assert_allclose(outs[:6], 0.05 * np.arange(1, 7), atol=1e-12)
    np.testing.assert_allclose(outs[6:], 0.3, atol=1e-12)


def test_anti_windup_freezes_integrator_while_saturated():
    s = PIDSettings(kp=3.0, ki=25.0, kd=0.0, output_limit=1.0, integrator_limit=10.0)
    pid = PID(s)
    # error 1 rad: kp*e = 3 > 1 saturates from the first tick; integrator must not move
    for _ in range(50):
        assert pid.update(1.0, 0.02) == 1.0
        assert pid.integral == 0.0
    # small error: not saturated, integrator accumulates at ki*e*dt per tick
    out = pid.update(0.01, 0.02)
    assert pid.integral == pytest.approx(25.0 * 0.01 * 0.02)
    assert out == pytest.approx(0.03 + 0.005)


def test_anti_windup_is_per_component():
    pid = PID(PIDSettings(kp=3.0, ki=25.0, kd=0.0, output_limit=1.0, integrator_limit=1.0),
              size=3)
    for _ in range(10):
        out = pid.update(np.array([1.0, 0.01, -2.0]), 0.02)
    # components 0 and 2 saturate and keep a zero integrator; component 1 integrates
    np.testing.assert_allclose(out, [1.0, 0.03 + 10 * 0.005, -1.0])
    np.testing.assert_allclose(pid.integral, [0.0, 10 * 25.0 * 0.01 * 0.02, 0.0])
    np.testing.assert_array_equal(pid.saturated, [True, False, True])


def test_derivative_is_averaged_over_three_samples():
    pid = PID(PIDSettings(kp=0.0, ki=0.0, kd=1.0, output_limit=math.inf))
    dt = 0.02
    outs = [pid.update(e, dt) for e in [0.0, 0.0, 0.0, 0.06, 0.06, 0.06, 0.06, 0.06]]
    # one step of 0.06 rad is a difference of 3 rad/s in one interval: spread over 3 ticks
    np.testing.assert_allclose(outs, [0, 0, 0, 1.0, 1.0, 1.0, 0.0, 0.0], atol=1e-12)


def test_derivative_of_a_ramp_is_its_slope():
    pid = PID(PIDSettings(kp=0.0, ki=0.0, kd=1.0, output_limit=math.inf))
    t = np.cumsum([0.0, 0.02, 0.013, 0.027, 0.02, 0.01])
    outs = [pid.update(0.7 * ti, dt) for ti, dt in zip(t, [0.02, *np.diff(t)])]
    np.testing.assert_allclose(outs[1:], 0.7, rtol=1e-12)
    assert outs[0] == 0.0  # no derivative kick on the first sample


def test_reset_forgets_everything():
    pid = PID(TRAJECTORY_PID)
    first = [pid.update(e, 0.02) for e in (0.01, 0.02, -0.01)]
    pid.reset()
    assert pid.integral == 0.0 and pid.derivative == 0.0
    again = [pid.update(e, 0.02) for e in (0.01, 0.02, -0.01)]
    assert again == first


@pytest.mark.parametrize("dt", [0.0, -0.02, float("nan"), float("inf"), None, "x"])
def test_bad_dt_rejected(dt):
    with pytest.raises(ValueError, match="dt"):
        PID().update(0.1, dt)


def test_bad_error_shape_rejected():
    with pytest.raises(ValueError, match="shape"):
        PID(size=3).update(0.1, 0.02)
    with pytest.raises(ValueError, match="finite"):
        PID().update(float("nan"), 0.02)


@pytest.mark.parametrize("kwargs", [{"kp": -1.0}, {"ki": float("nan")}, {"output_limit": 0.0},
                                    {"integrator_limit": -0.1}, {"derivative_window": 0},
                                    {"kd": True}])
def test_bad_settings_rejected(kwargs):
    with pytest.raises(ConfigError, match=next(iter(kwargs))):
        PIDSettings(**kwargs)


def test_unknown_setting_rejected():
    with pytest.raises(TypeError):
        PIDSettings(kpp=1.0)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-5, 5), st.floats(1e-3, 0.1)), min_size=1, max_size=40))
def test_limits_hold_for_any_sequence(seq):
    s = TRAJECTORY_PID
    pid = PID(s)
    for e, dt in seq:
        out = pid.update(e, dt)
        assert abs(out) <= s.output_limit + 1e-12
        assert abs(pid.integral) <= s.integrator_limit + 1e-12
