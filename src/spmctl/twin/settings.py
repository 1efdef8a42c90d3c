"""Typed settings of the digital twin, the hardware presets and loading from TOML.

Every field is SI unless its name says otherwise (``*_ppm``, ``*_deg`` only where a person types
a tolerance). Presets (``preset(name)``):

* ``ideal``: no errors at all (exact mechanism, perfect IMU and clock, noiseless motion capture);
  only what is inherent remains: whole microsteps and the step generator's timer resolution.
* ``realistic``: good lab hardware: machined links (±0.05°), an LSM6DSO at datasheet-typical
  noise, a crystal clock (tens of ppm), a VICON-class motion capture (0.3 mm, rare dropouts).
* ``thesis``: the seed's device as its results describe it: 3D-printed / laser-cut tolerances
  (about ±0.5°), its LSM6DSO breakout on a 16 mm lever arm, and a clock running ~0.5 % off-rate
  and warming (the nRF52840's internal RC oscillator, docs/twin.md explains why).

Firmware behaviour (e.g. the faulty step generator) is not part of any preset: it is a switch in
``StepGeneratorSettings`` that the firmware variant sets.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from spmctl.config import check_choice, check_number
from spmctl.units import (
    MAX_STEP_RATE,
    MICROSTEPS,
    PULLEY_RATIO,
    STANDARD_GRAVITY,
    STEPS_PER_REV,
    step_angle,
)
from spmctl.errors import ConfigError

__all__ = [
    "StepperSettings",
    "StepGeneratorSettings",
    "MechanismSettings",
    "ImuSettings",
    "ClockSettings",
    "MocapSettings",
    "TwinSettings",
    "PRESETS",
    "hardware",
    "preset",
    "load_settings",
    "settings_from_dict",
    "settings_to_dict",
]

_DPS = math.pi / 180.0
_G = STANDARD_GRAVITY


@dataclass(frozen=True)
class StepperSettings:
    """Stepper motors and their drive train (the same for all three actuators).

    steps_per_rev: full steps per motor revolution (200, a 1.8° hybrid stepper).
    microsteps: microsteps per full step (4, hard-wired on the seed's drivers).
    pulley_ratio: motor turns per actuator turn (5.2, belt reduction).
    max_speed_steps_s: the firmware's speed limit in microsteps per (device) second (5000).
    max_accel_steps_s2: largest rotor acceleration (microsteps/s^2 at the motor) the available
        torque gives under load; beyond it the rotor lags the step train (default 2.5e6, about
        2e4 rad/s^2 at the shaft: ~0.2 N m pull-out torque on ~1e-5 kg m^2 rotor + reflected load).
    pullout_lag_microsteps: lag of the rotor behind the step train at which it pulls out of
        synchronism (one full step = 90° electrical = 4 microsteps).
    slip_microsteps: what the rotor loses per slipped electrical cycle (4 full steps = 16).
    """

    steps_per_rev: int = STEPS_PER_REV
    microsteps: int = MICROSTEPS
    pulley_ratio: float = PULLEY_RATIO
    max_speed_steps_s: float = MAX_STEP_RATE
    max_accel_steps_s2: float = 2.5e6
    pullout_lag_microsteps: float = 4.0
    slip_microsteps: int = 16

    @property
    def rad_per_step(self) -> float:
        """Actuator rotation (rad) per microstep: 2 pi / (200 * 4 * 5.2) ~ 1.51 mrad."""
        return step_angle(self.steps_per_rev, self.microsteps, self.pulley_ratio)


@dataclass(frozen=True)
class StepGeneratorSettings:
    """The firmware's timer-compare step generator (firmware behaviour, not a hardware preset).

    timer_hz: tick rate (Hz, device clock) of the compare timer; the half-period between step-pin
        toggles is rounded to whole ticks (the seed: 16 MHz / 2^4 = 1 MHz). 0 means exact rates.
    toggles_per_step: compare events per microstep (2: the pin toggles, the driver steps on the
        rising edge).
    faulty: reproduce the seed's setSpeed race (docs/twin.md): a compare value written at or
        behind the running counter fires only after a timer wrap, so the channel stays silent
        until the next speed update.
    race_window_s: device time between the firmware reading the counter and its compare write
        taking effect (s); the race hits when the counter passes the new compare value in it.
    timer_bits: width of the compare timer (32: a wrap takes 2^32 ticks = 71.6 min at 1 MHz).
    """

    timer_hz: float = 1.0e6
    toggles_per_step: int = 2
    faulty: bool = False
    race_window_s: float = 0.1e-6
    timer_bits: int = 32


@dataclass(frozen=True)
class MechanismSettings:
    """Nominal geometry and manufacturing tolerances (1-sigma, degrees, drawn per limb).

    alpha1_deg, alpha2_deg, beta_deg: nominal link angles (the seed's 50°, 75°, 100°).
    link_angle_sigma_deg: spread of each limb's alpha1, alpha2 and beta.
    joint_azimuth_sigma_deg: spread of each platform joint's placement around the platform
        (nominally 120° apart): the limb axis error.
    zero_offset_sigma_deg: spread of each actuator's angle at power-up (count 0) around the
        nominal actuator origin.
    """

    alpha1_deg: float = 50.0
    alpha2_deg: float = 75.0
    beta_deg: float = 100.0
    link_angle_sigma_deg: float = 0.0
    joint_azimuth_sigma_deg: float = 0.0
    zero_offset_sigma_deg: float = 0.0


@dataclass(frozen=True)
class ImuSettings:
    """An LSM6DSO-like 6-axis IMU on the platform (datasheet DS12140 typical values).

    odr_hz: output data rate (Hz) of both sensors (LSM6DSO: 12.5 ... 6664 Hz; 208 here).
    odr_error: relative error of the IMU's own oscillator (0.01 = its samples come 1 % fast).
    gyro_noise_density: white rate noise (rad/s/sqrt(Hz)); datasheet 3.8 mdps/sqrt(Hz) in
        high-performance mode.
    gyro_bias_sigma: turn-on bias (rad/s, 1-sigma per axis); datasheet zero-rate level ±1 dps.
    gyro_bias_walk: bias random walk (rad/s/sqrt(s)).
    gyro_scale_sigma: scale-factor error (fraction, 1-sigma); datasheet sensitivity ±1 %.
    gyro_misalignment_sigma: axis non-orthogonality (rad, 1-sigma per off-diagonal term).
    gyro_full_scale: range (rad/s); ±500 dps gives 17.5 mdps/LSB at 16 bit.
    accel_noise_density: white noise (m/s^2/sqrt(Hz)); datasheet 70 ug/sqrt(Hz) (HP mode).
    accel_bias_sigma: zero-g offset (m/s^2, 1-sigma); datasheet ±20 mg.
    accel_bias_walk: bias random walk (m/s^2/sqrt(s)).
    accel_scale_sigma, accel_misalignment_sigma: as for the gyro.
    accel_full_scale: range (m/s^2); ±4 g gives 0.122 mg/LSB at 16 bit.
    bits: ADC word length; 0 turns quantisation and clipping off.
    mount_error_sigma: rotation of the sensor on the platform (rad, 1-sigma per axis).
    lever_arm_m: position (m) of the sensor in the platform frame, from the centre of rotation
        (the centre is 1 cm above the platform, so z is negative).
    """

    odr_hz: float = 208.0
    odr_error: float = 0.0
    gyro_noise_density: float = 3.8e-3 * _DPS
    gyro_bias_sigma: float = 0.0
    gyro_bias_walk: float = 0.0
    gyro_scale_sigma: float = 0.0
    gyro_misalignment_sigma: float = 0.0
    gyro_full_scale: float = 500.0 * _DPS
    accel_noise_density: float = 70e-6 * _G
    accel_bias_sigma: float = 0.0
    accel_bias_walk: float = 0.0
    accel_scale_sigma: float = 0.0
    accel_misalignment_sigma: float = 0.0
    accel_full_scale: float = 4.0 * _G
    bits: int = 16
    mount_error_sigma: float = 0.0
    lever_arm_m: tuple[float, float, float] = (0.025, 0.010, -0.012)


@dataclass(frozen=True)
class ClockSettings:
    """The MCU's time base (the firmware's micros() and its step timer run on it).

    period_error_ppm: +N means every device second lasts (1 + N e-6) true seconds (the
        oscillator runs slow), so an MCU-timed trajectory is stretched by N ppm.
    tempco_ppm_per_K: change of the period error per kelvin of warming.
    warmup_delta_K: temperature rise of the board from power-up to steady state (K).
    warmup_tau_s: time constant of the warming (s), first order.
    """

    period_error_ppm: float = 0.0
    tempco_ppm_per_K: float = 0.0
    warmup_delta_K: float = 0.0
    warmup_tau_s: float = 300.0


_DEFAULT_MARKERS = (
    ("Center", 0.0, 0.0, -0.004),
    ("+Y", 0.0, 0.085, -0.004),
    ("+X", 0.070, 0.0, -0.004),
    ("Back", -0.045, -0.060, -0.004),
    ("Side", -0.080, 0.020, -0.004),
)


@dataclass(frozen=True)
class MocapSettings:
    """Optical motion capture (VICON-like) of markers on the platform.

    rate_hz: frame rate on the mocap's own clock (100 Hz).
    clock_error_ppm: +N means every mocap second lasts (1 + N e-6) true seconds.
    start_offset_s: mocap clock reading at true time 0 (s).
    marker_noise_m: per-coordinate white noise (m, 1-sigma).
    dropout_prob: probability per frame that a visible marker drops out.
    dropout_mean_frames: mean length of a dropout (frames), geometric.
    markers: (name, x, y, z) in the platform frame (m, from the centre of rotation); a
        non-symmetric pattern that includes "Center" and "+Y".
    lab_offset_m: position (m) of the centre of rotation in the lab (mocap) frame.
    lab_yaw_rad: rotation (rad) of the base frame about the lab's vertical axis.
    subject: the VICON subject name written before each marker name.
    """

    rate_hz: float = 100.0
    clock_error_ppm: float = 0.0
    start_offset_s: float = 0.0
    marker_noise_m: float = 0.0
    dropout_prob: float = 0.0
    dropout_mean_frames: float = 3.0
    markers: tuple[tuple[str, float, float, float], ...] = _DEFAULT_MARKERS
    lab_offset_m: tuple[float, float, float] = (0.512, -0.231, 0.845)
    lab_yaw_rad: float = 0.35
    subject: str = "SPM"


@dataclass(frozen=True)
class TwinSettings:
    """Everything the twin needs.

    physics_rate_hz: rate (Hz, true time) of the twin's truth record (true pose, true actuator
        angles, step counts); stepper motion between samples is computed exactly.
    gravity: magnitude (m/s^2) of gravity, along -z of the base frame.
    """

    name: str = "custom"
    physics_rate_hz: float = 1000.0
    gravity: float = STANDARD_GRAVITY
    stepper: StepperSettings = field(default_factory=StepperSettings)
    generator: StepGeneratorSettings = field(default_factory=StepGeneratorSettings)
    mechanism: MechanismSettings = field(default_factory=MechanismSettings)
    imu: ImuSettings = field(default_factory=ImuSettings)
    clock: ClockSettings = field(default_factory=ClockSettings)
    mocap: MocapSettings = field(default_factory=MocapSettings)

    def __post_init__(self):
        _validate(self)


def _num(path: str, value, unit: str = "", **bounds):
    """``check_number`` with the owner taken from a dotted path (``imu.odr_hz`` ->
    ``TwinSettings.imu.odr_hz``)."""
    owner, _, name = path.rpartition(".")
    return check_number("TwinSettings" + ("." + owner if owner else ""), name, value,
                        unit=unit, **bounds)


def _choice(path: str, value, choices):
    owner, _, name = path.rpartition(".")
    return check_choice("TwinSettings" + ("." + owner if owner else ""), name, value, choices)


def _vector3(path: str, value, unit: str) -> None:
    if not isinstance(value, (tuple, list)) or len(value) != 3:
        raise ConfigError(f"TwinSettings.{path} must hold 3 numbers ({unit}), got {value!r}")
    for j, x in enumerate(value):
        _num(f"{path}[{j}]", x, unit)


def _validate(s: TwinSettings) -> None:
    # upper bounds: a rate or a count far past any real device would fill the memory
    _num("physics_rate_hz", s.physics_rate_hz, "Hz", above=0, maxval=100_000.0)
    _num("gravity", s.gravity, "m/s^2", above=0)
    st = s.stepper
    for k in ("steps_per_rev", "microsteps", "pulley_ratio", "max_speed_steps_s",
              "max_accel_steps_s2", "pullout_lag_microsteps", "slip_microsteps"):
        _num(f"stepper.{k}", getattr(st, k), above=0)
    g = s.generator
    _num("generator.timer_hz", g.timer_hz, "Hz", minval=0)
    _num("generator.toggles_per_step", g.toggles_per_step, above=0)
    _num("generator.race_window_s", g.race_window_s, "s", minval=0,
         maxval=1.0 / g.timer_hz if g.timer_hz else None)
    _choice("generator.timer_bits", g.timer_bits, (16, 24, 32))
    m = s.mechanism
    for k in ("alpha1_deg", "alpha2_deg", "beta_deg"):
        _num(f"mechanism.{k}", getattr(m, k), "deg", above=0.0, below=180.0)
    for k in ("link_angle_sigma_deg", "joint_azimuth_sigma_deg", "zero_offset_sigma_deg"):
        _num(f"mechanism.{k}", getattr(m, k), "deg", minval=0)
    i = s.imu
    # the LSM6DSO's top rate is 6.66 kHz
    _num("imu.odr_hz", i.odr_hz, "Hz", above=0, maxval=10_000.0)
    _num("imu.odr_error", i.odr_error, above=-0.5, below=0.5)
    for k in ("gyro_noise_density", "gyro_bias_sigma", "gyro_bias_walk", "gyro_scale_sigma",
              "gyro_misalignment_sigma", "accel_noise_density", "accel_bias_sigma",
              "accel_bias_walk", "accel_scale_sigma", "accel_misalignment_sigma",
              "mount_error_sigma"):
        _num(f"imu.{k}", getattr(i, k), minval=0)
    _num("imu.gyro_full_scale", i.gyro_full_scale, "rad/s", above=0)
    _num("imu.accel_full_scale", i.accel_full_scale, "m/s^2", above=0)
    _choice("imu.bits", i.bits, (0, 8, 12, 16, 24))
    _vector3("imu.lever_arm_m", i.lever_arm_m, "m")
    c = s.clock
    _num("clock.period_error_ppm", c.period_error_ppm, "ppm", above=-1e5, below=1e5)
    _num("clock.warmup_tau_s", c.warmup_tau_s, "s", above=0)
    mo = s.mocap
    _num("mocap.rate_hz", mo.rate_hz, "Hz", above=0, maxval=10_000.0)
    _num("mocap.marker_noise_m", mo.marker_noise_m, "m", minval=0)
    _num("mocap.dropout_prob", mo.dropout_prob, minval=0.0, below=1.0)
    _num("mocap.dropout_mean_frames", mo.dropout_mean_frames, "frames", minval=1.0)
    if not 3 <= len(mo.markers) <= 64:
        raise ConfigError(f"TwinSettings.mocap.markers must hold 3 to 64 markers, got "
                          f"{len(mo.markers)}")
    names = [mk[0] for mk in mo.markers]
    for need in ("Center", "+Y"):
        if need not in names:
            raise ConfigError(f"TwinSettings.mocap.markers must include a marker named "
                              f"{need!r}")
    if len(set(names)) != len(names):
        raise ConfigError(f"TwinSettings.mocap.markers has duplicate names: {names}")
    _vector3("mocap.lab_offset_m", mo.lab_offset_m, "m")


# ---------------------------------------------------------------------- presets
def _ideal() -> TwinSettings:
    return TwinSettings(
        name="ideal",
        imu=ImuSettings(gyro_noise_density=0.0, accel_noise_density=0.0, bits=0),
    )


def _realistic() -> TwinSettings:
    return TwinSettings(
        name="realistic",
        mechanism=MechanismSettings(link_angle_sigma_deg=0.05, joint_azimuth_sigma_deg=0.05,
                                    zero_offset_sigma_deg=0.05),
        # good lab hardware: the LSM6DSO after a six-position calibration (residual zero-g
        # offset ~1 mg, scale 0.1 %, cross-axis 0.5 mrad) on a mount aligned against the mocap
        # (0.05°); the gyro keeps its turn-on bias, which the firmware estimates
        imu=ImuSettings(
            odr_error=0.002,
            gyro_bias_sigma=0.3 * _DPS, gyro_bias_walk=2e-5, gyro_scale_sigma=0.002,
            gyro_misalignment_sigma=5e-4,
            accel_bias_sigma=0.001 * _G, accel_bias_walk=2e-5, accel_scale_sigma=0.001,
            accel_misalignment_sigma=5e-4, mount_error_sigma=math.radians(0.05)),
        clock=ClockSettings(period_error_ppm=20.0, tempco_ppm_per_K=0.3, warmup_delta_K=10.0),
        # a VICON Vantage-class system: ~0.1 mm marker noise
        mocap=MocapSettings(clock_error_ppm=5.0, start_offset_s=12.3456, marker_noise_m=1e-4,
                            dropout_prob=0.002),
    )


def _thesis() -> TwinSettings:
    return TwinSettings(
        name="thesis",
        mechanism=MechanismSettings(link_angle_sigma_deg=0.5, joint_azimuth_sigma_deg=0.5,
                                    zero_offset_sigma_deg=0.5),
        imu=ImuSettings(
            odr_error=0.01,
            gyro_bias_sigma=1.0 * _DPS, gyro_bias_walk=5e-5, gyro_scale_sigma=0.01,
            gyro_misalignment_sigma=5e-3,
            accel_bias_sigma=0.02 * _G, accel_bias_walk=5e-4, accel_scale_sigma=0.01,
            accel_misalignment_sigma=5e-3, mount_error_sigma=math.radians(2.0),
            lever_arm_m=(0.0, 0.0, -0.016)),
        # HFINT RC oscillator: ~0.4 % slow at power-up, drifting further as the board warms.
        clock=ClockSettings(period_error_ppm=4000.0, tempco_ppm_per_K=100.0,
                            warmup_delta_K=15.0, warmup_tau_s=120.0),
        # the lab's mocap is good whatever the device: ~0.1 mm noise, more dropouts (the
        # 3D-printed mounts shadow markers)
        mocap=MocapSettings(clock_error_ppm=5.0, start_offset_s=3.21, marker_noise_m=1e-4,
                            dropout_prob=0.01),
    )


PRESETS = {"ideal": _ideal, "realistic": _realistic, "thesis": _thesis}
"""Preset name -> factory of ``TwinSettings``."""


def preset(name: str) -> TwinSettings:
    """A hardware preset by name: ``ideal``, ``realistic`` or ``thesis``."""
    key = str(name).lower()
    if key not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; choose one of {', '.join(PRESETS)}")
    return PRESETS[key]()


# ---------------------------------------------------------------------- dict / TOML
_SECTIONS = {"stepper": StepperSettings, "generator": StepGeneratorSettings,
             "mechanism": MechanismSettings, "imu": ImuSettings, "clock": ClockSettings,
             "mocap": MocapSettings}


def _coerce(path: str, current: Any, value: Any) -> Any:
    """Check ``value`` against the type of the field's current value and convert it."""
    if isinstance(current, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{path} must be true or false, got {value!r}")
        return value
    if isinstance(current, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{path} must be an integer, got {value!r}")
        return value
    if isinstance(current, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{path} must be a number, got {value!r}")
        return float(value)
    if isinstance(current, str):
        if not isinstance(value, str):
            raise ConfigError(f"{path} must be a string, got {value!r}")
        return value
    if isinstance(current, tuple):
        if path.endswith("markers"):
            if not isinstance(value, list):
                raise ConfigError(f"{path} must be a list of [name, x, y, z], got {value!r}")
            out = []
            for j, mk in enumerate(value):
                if (not isinstance(mk, list) or len(mk) != 4 or not isinstance(mk[0], str)
                        or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                   for x in mk[1:])):
                    raise ConfigError(f"{path}[{j}] must be [name, x_m, y_m, z_m], got {mk!r}")
                out.append((mk[0], float(mk[1]), float(mk[2]), float(mk[3])))
            return tuple(out)
        if (not isinstance(value, list) or len(value) != len(current)
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                           for x in value)):
            raise ConfigError(f"{path} must be a list of {len(current)} numbers, got {value!r}")
        return tuple(float(x) for x in value)
    raise ConfigError(f"{path}: unsupported setting type")  # pragma: no cover


def settings_from_dict(data: dict, base: TwinSettings | None = None) -> TwinSettings:
    """Settings from a nested dict (as TOML gives it), over ``base`` or over the preset named by
    the top-level key ``preset`` (default ``realistic``). Unknown keys raise ``ConfigError``
    naming the key."""
    if not isinstance(data, dict):
        raise ConfigError(f"settings must be a table, got {type(data).__name__}")
    data = dict(data)
    if "preset" in data:
        if base is not None:
            raise ConfigError("preset: give either a base or a preset key, not both")
        base = preset(data.pop("preset"))
    if base is None:
        base = preset("realistic")
    top = {}
    top_names = {f.name for f in fields(TwinSettings)} - set(_SECTIONS)
    for key, value in data.items():
        if key in _SECTIONS:
            if not isinstance(value, dict):
                raise ConfigError(f"[{key}] must be a table, got {value!r}")
            section = getattr(base, key)
            known = {f.name for f in fields(section)}
            changes = {}
            for k, v in value.items():
                if k not in known:
                    raise ConfigError(f"unknown setting '{key}.{k}'; known keys of [{key}]: "
                                      f"{', '.join(sorted(known))}")
                changes[k] = _coerce(f"{key}.{k}", getattr(section, k), v)
            top[key] = replace(section, **changes)
        elif key in top_names:
            top[key] = _coerce(key, getattr(base, key), value)
        else:
            raise ConfigError(f"unknown setting '{key}'; known top-level keys: preset, "
                              f"{', '.join(sorted(top_names | set(_SECTIONS)))}")
    return replace(base, **top)


def _read_toml(path: Path, what: str = "settings") -> dict:
    try:
        with path.open("rb") as fh:
            return tomllib.load(fh)
    except OSError as exc:
        raise ConfigError(f"cannot read {what} file {path}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not UTF-8 text: not a TOML file") from None


def load_settings(path: str | Path, base: TwinSettings | None = None,
                  what: str = "settings") -> TwinSettings:
    """Settings from a TOML file (see ``settings_from_dict``). ``what="hardware"`` reads a
    device description (``hardware``): named by its ``name`` key, else by the file's stem."""
    path = Path(path)
    data = _read_toml(path, what)
    try:
        settings = settings_from_dict(data, base)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    return settings if what == "settings" or "name" in data else replace(settings,
                                                                             name=path.stem)


def hardware(spec: str | Path) -> TwinSettings:
    """A hardware description: a preset name (``ideal``, ``realistic``, ``thesis``) or the path
    of a TOML file (``*.toml``, see ``settings_from_dict``: an optional ``preset`` key to start
    from, default ``realistic``, then any sections). The file's ``name`` key names the device;
    without it the file's stem does. Raises ``ConfigError`` naming the file or the preset."""
    text = str(spec)
    path = Path(text)
    if path.suffix.lower() != ".toml" and not path.is_file():
        return preset(text)
    return load_settings(path, what="hardware")


def settings_to_dict(s: TwinSettings) -> dict:
    """A plain dict of the settings (JSON-serialisable), for recordings."""
    return dataclasses.asdict(s)
