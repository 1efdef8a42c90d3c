"""Twin settings: presets, TOML loading, unknown keys and bad values rejected by name."""

import dataclasses

import pytest

from spmctl.errors import ConfigError
from spmctl.twin.settings import (PRESETS, TwinSettings, load_settings, preset,
                                  settings_from_dict)


@pytest.mark.parametrize("name", list(PRESETS))
def test_presets_build_and_are_frozen(name):
    s = preset(name)
    assert isinstance(s, TwinSettings) and s.name == name
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.physics_rate_hz = 10.0  # type: ignore[misc]


def test_ideal_has_no_errors():
    s = preset("ideal")
    assert s.clock.period_error_ppm == 0 and s.mechanism.link_angle_sigma_deg == 0
    assert s.imu.gyro_noise_density == 0 and s.imu.bits == 0 and s.mocap.marker_noise_m == 0
    assert not s.generator.faulty


def test_thesis_clock_is_far_off_rate_realistic_is_a_crystal():
    assert preset("thesis").clock.period_error_ppm >= 3000
    assert abs(preset("realistic").clock.period_error_ppm) <= 50


def test_toml_overrides_preset(tmp_path):
    p = tmp_path / "twin.toml"
    p.write_text('preset = "thesis"\nphysics_rate_hz = 500\n[imu]\nodr_hz = 104.0\n'
                 'lever_arm_m = [0.0, 0.01, -0.02]\n[generator]\nfaulty = true\n')
    s = load_settings(p)
    assert s.name == "thesis" and s.physics_rate_hz == 500.0
    assert s.imu.odr_hz == 104.0 and s.imu.lever_arm_m == (0.0, 0.01, -0.02)
    assert s.generator.faulty is True
    assert s.clock == preset("thesis").clock  # untouched sections keep the preset


def test_unknown_key_is_named(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[imu]\ngyro_noise_densty = 1e-4\n")
    with pytest.raises(ConfigError, match="imu.gyro_noise_densty"):
        load_settings(p)
    with pytest.raises(ConfigError, match="'wobble'"):
        settings_from_dict({"wobble": 1})
    with pytest.raises(ConfigError, match="clock.warp"):
        settings_from_dict({"clock": {"warp": 2}})


@pytest.mark.parametrize("data, where", [
    ({"imu": {"odr_hz": "fast"}}, "imu.odr_hz"),
    ({"imu": {"odr_hz": -5.0}}, "imu.odr_hz"),
    ({"generator": {"faulty": 1}}, "generator.faulty"),
    ({"stepper": {"microsteps": 2.5}}, "stepper.microsteps"),
    ({"mocap": {"markers": [["A", 0, 0, 0], ["B", 1, 0, 0], ["C", 0, 1, 0]]}}, "Center"),
    ({"preset": "nope"}, "nope"),
])
def test_bad_values_are_named(data, where):
    with pytest.raises(ConfigError, match=where):
        settings_from_dict(data)


def test_bad_toml_syntax(tmp_path):
    p = tmp_path / "x.toml"
    p.write_text("[imu\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_settings(p)


@pytest.mark.parametrize("data, message", [
    ({"mechanism": {"beta_deg": 180.0}},
     r"^TwinSettings\.mechanism\.beta_deg must be a finite number > 0 and < 180 \(deg\), "
     r"got 180\.0$"),
    ({"imu": {"odr_hz": 20000.0}},
     r"^TwinSettings\.imu\.odr_hz must be a finite number <= 10000 and > 0 \(Hz\), got 20000\.0$"),
    ({"imu": {"bits": 10}}, r"^TwinSettings\.imu\.bits must be one of 0, 8, 12, 16, 24, got 10$"),
    ({"clock": {"period_error_ppm": 2e5}},
     r"^TwinSettings\.clock\.period_error_ppm must be a finite number > -100000 and < 100000 "
     r"\(ppm\), got 200000\.0$"),
    ({"mocap": {"dropout_prob": 1.0}},
     r"^TwinSettings\.mocap\.dropout_prob must be a finite number >= 0 and < 1, got 1\.0$"),
    ({"imu": {"lever_arm_m": [0.0, float("nan"), 0.0]}},
     r"^TwinSettings\.imu\.lever_arm_m\[1\] must be a finite number \(m\), got nan$"),
])
def test_bad_values_have_one_message_shape(data, message):
    """Every numeric setting is checked by config.check_number: `Owner.field must be ..., got
    ...`, with its unit (issue 9: one uniform message)."""
    with pytest.raises(ConfigError, match=message):
        settings_from_dict(data)
