"""Fault files and fault injection into the twin's steppers."""

from __future__ import annotations

import numpy as np
import pytest

from spmctl.errors import ConfigError
from spmctl.twin import DigitalTwin
from spmctl.twin.faults import faults_from_dict, load_faults


def test_fault_file_draws_reproducible_and_in_range(tmp_path):
    path = tmp_path / "f.toml"
    path.write_text('[step_loss]\nper_session = 3\nmicrosteps = [16, 64]\nseed = 7\n'
                    'actuators = [1, 2]\nmargin_s = 2.0\n'
                    'at = [[4.5, 0, -20]]\n[knock]\nper_session = 1\ncycles = [2, 2]\n')
    spec = load_faults(path)
    a = spec.draw(20.0, "spmctl+cal/closed/YT", 0)
    assert a == spec.draw(20.0, "spmctl+cal/closed/YT", 0)
    assert a != spec.draw(20.0, "spmctl+cal/closed/YS", 0)
    assert [f.t_s for f in a] == sorted(f.t_s for f in a)
    losses = [f for f in a if f.kind == "loss"]
    knocks = [f for f in a if f.kind == "knock"]
    assert len(losses) == 4 and len(knocks) == 1
    given = [f for f in losses if f.t_s == 4.5]
    assert given and given[0].actuator == 0 and given[0].microsteps == -20
    for f in losses:
        if f is not given[0]:
            assert f.actuator in (1, 2) and 16 <= abs(f.microsteps) <= 64
            assert 2.0 <= f.t_s <= 18.0
    assert abs(knocks[0].microsteps) == 32  # two electrical cycles of 16


@pytest.mark.parametrize("text,match", [
    ("[step_loss]\nper_sesion = 1\n", "unknown key"),
    ("[step_loss]\nmicrosteps = [64, 16]\n", "low <= high"),
    ("[steploss]\n", "unknown table"),
    ("[step_loss]\nactuators = [3]\n", "actuators"),
    ("[step_loss]\nat = [[1.0, 0, 0]]\n", "at"),
    ("[step_loss\n", "not valid TOML"),
    ("[step_loss]\nat = 5\n", "at must be a list"),
    ("[step_loss]\nat = [[1.0, true, 5]]\n", "at"),
    ("[step_loss]\nat = [[1.0, 1, 1000000000000]]\n", "at"),
    ("[step_loss]\nmicrosteps = [1, 1000000000000]\n", "microsteps"),
    ("[knock]\ncycles = 1000000000\n", "cycles"),
])
def test_bad_fault_file_is_one_config_error(tmp_path, text, match):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match) as exc:
        load_faults(path)
    assert "\n" not in str(exc.value)


def test_missing_file():
    with pytest.raises(ConfigError, match="cannot read"):
        load_faults("/nonexistent/faults.toml")


@pytest.mark.parametrize("duration", [0.0, 0.02])
def test_injected_loss_moves_rotor_not_count(duration):
    """The rotor (and so the true actuator angle) moves by exactly the injected microsteps;
    the count the firmware reads does not; the recording lists the fault once."""
    twin = DigitalTwin("ideal", seed=3)
    twin.enable_motors()
    twin.set_speeds(np.array([200.0, -100.0, 50.0]))
    twin.advance(0.5)
    counts0 = twin.step_counts().copy()
    rotor0 = twin.steppers.rotor_now().copy()
    twin.inject_fault(twin.true_time_s() + 0.1, 1, -23, "loss", duration)
    twin.advance(0.5)
    d_counts = twin.step_counts() - counts0
    d_rotor = twin.steppers.rotor_now() - rotor0
    np.testing.assert_allclose(d_rotor - d_counts, [0.0, -23.0, 0.0], atol=0.5 + 1e-9)
    ev = [e for e in twin.recording().events if e.kind == "loss"]
    assert len(ev) == 1 and ev[0].motor == 1 and ev[0].microsteps == -23


def test_spec_defaults():
    spec = faults_from_dict({"step_loss": {"per_session": 1}})
    f = spec.draw(20.0, "x", 0)
    assert len(f) == 1 and f[0].kind == "loss" and f[0].duration_s == 0.02
