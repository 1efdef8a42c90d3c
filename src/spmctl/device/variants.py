"""Firmware variants: the seed's behaviour and ours, on the same hardware.

A variant is firmware behaviour only; the hardware (its IMU, its clock, its build errors) is a
twin preset. Each behaviour is a named policy object (``spmctl.device.policies``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from spmctl.control import TRAJECTORY_PID, PIDSettings
from spmctl.device.policies import POLICIES, policy
from spmctl.errors import ConfigError

__all__ = ["FirmwareVariant", "VARIANTS", "variant", "CONTROL_SETTINGS", "with_control"]


@dataclass(frozen=True)
class FirmwareVariant:
    """Firmware behaviour: an estimator and one named policy of each kind
    (``spmctl.device.policies``: what the seed did and what we do instead).

    estimator: "seed-ekf" (H = I on a quaternion built from the accelerometer and the yaw) or
        "mekf" (our error-state filter with gyro bias, gating, scalar wrapped yaw update).
    estimator_settings: overrides of the estimator's settings dataclass.
    estimator_dt, yaw_source, stop, targets, feedforward, step_generator, step_watch: policy
        names (see ``policies``); the resolved objects are the attributes ``feed``, ``yaw``,
        ``stopping``, ``target_check``, ``reference``, ``steps``, ``watch``.
    lever_arm_body_m: IMU position from the centre of rotation, platform frame (m), for the
        accelerometer's centripetal/tangential compensation (ours); the seed used a fixed
        16 mm and multiplied by g where it should divide (inside its estimator settings).
    seed_text: print the seed's own line at the workspace boundary, "Platform Out of Bounds!
        Ensure that position commands have less than a 40 degree slope." (the seed), or the
        ``#E8`` error line with its code (ours).
    step_watch: "none" (the seed trusted its counts) or "gyro" (ours: with a calibration, the
        counts watched with the gyro, ``spmctl.estimation.loststeps``; a loss is reported with
        a ``#W`` line and repaired in the count offset where observable).
    """

    name: str
    estimator: str
    estimator_dt: str
    yaw_source: str
    step_generator: str
    stop: str
    targets: str
    feedforward: str
    estimator_settings: dict = field(default_factory=dict)
    lever_arm_body_m: tuple[float, float, float] | None = None
    seed_text: bool = False
    step_watch: str = "none"
    pid: PIDSettings = TRAJECTORY_PID
    feed: object = field(init=False, repr=False, compare=False)
    yaw: object = field(init=False, repr=False, compare=False)
    stopping: object = field(init=False, repr=False, compare=False)
    target_check: object = field(init=False, repr=False, compare=False)
    reference: object = field(init=False, repr=False, compare=False)
    steps: object = field(init=False, repr=False, compare=False)
    watch: object = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if self.estimator not in ("seed-ekf", "mekf"):
            raise ConfigError(f"estimator must be one of seed-ekf, mekf, got {self.estimator!r}")
        if not isinstance(self.pid, PIDSettings):
            raise ConfigError(f"pid must be a PIDSettings, got {self.pid!r}")
        for attr, kind in (("feed", "estimator_dt"), ("yaw", "yaw_source"), ("stopping", "stop"),
                           ("target_check", "targets"), ("reference", "feedforward"),
                           ("steps", "step_generator"), ("watch", "step_watch")):
            object.__setattr__(self, attr, policy(kind, getattr(self, kind)))


VARIANTS: dict[str, FirmwareVariant] = {
    "seed": FirmwareVariant(
        name="seed", estimator="seed-ekf", estimator_dt="nominal", yaw_source="table",
        step_generator="seed-isr", stop="queued", targets="none", feedforward="held-rate",
        seed_text=True,
        step_watch="none",
    ),
    "spmctl": FirmwareVariant(
        name="spmctl", estimator="mekf", estimator_dt="measured", yaw_source="fpk",
        step_generator="timer", stop="immediate", targets="workspace", feedforward="lookahead",
        step_watch="gyro",
    ),
}
"""The two firmware variants, chosen with ``--firmware``."""


def variant(name: str) -> FirmwareVariant:
    try:
        return VARIANTS[name]
    except KeyError:
        raise ConfigError(f"unknown firmware {name!r}; choose one of {', '.join(VARIANTS)}") \
            from None


CONTROL_SETTINGS = ("kp", "ki", "kd", "output_limit", "integrator_limit", "feedforward")
"""What ``with_control`` changes: the closed loop's PID (``kp`` 1/s, ``ki`` 1/s², ``kd``,
``output_limit`` and ``integrator_limit`` rad/s; checked by ``PIDSettings``) and the
``feedforward`` policy (``held-rate``, ``lookahead``, or ``none``: the PID alone)."""


def with_control(v: FirmwareVariant, control: dict | None) -> FirmwareVariant:
    """``v`` with its controller's settings overridden by name (``CONTROL_SETTINGS``); every
    value is checked where it is read, and a bad name or value is one ``ConfigError`` line."""
    if not control:
        return v
    if not isinstance(control, dict):
        raise ConfigError(f"control settings must be a table, got {control!r}")
    unknown = sorted(set(control) - set(CONTROL_SETTINGS))
    if unknown:
        raise ConfigError(f"unknown control setting(s) {unknown}; choose from "
                          f"{', '.join(CONTROL_SETTINGS)}")
    gains = {k: x for k, x in control.items() if k != "feedforward"}
    feedforward = control.get("feedforward", v.feedforward)
    if not isinstance(feedforward, str) or feedforward not in POLICIES["feedforward"]:
        raise ConfigError(f"control.feedforward must be one of "
                          f"{', '.join(POLICIES['feedforward'])}, got {feedforward!r}")
    return dataclasses.replace(v, pid=dataclasses.replace(v.pid, **gains),
                               feedforward=feedforward)
