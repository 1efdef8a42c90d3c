"""Firmware variants: the seed's behaviour and ours, on the same hardware.

A variant is firmware behaviour only; the hardware (its IMU, its clock, its build errors) is a
twin preset. Each field says what the seed did and what we do instead.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from spmctl.errors import ConfigError

__all__ = ["FirmwareVariant", "VARIANTS", "variant"]


@dataclass(frozen=True)
class FirmwareVariant:
    """Firmware behaviour.

    estimator: "seed-ekf" (H = I on a quaternion built from the accelerometer and the yaw) or
        "mekf" (our error-state filter with gyro bias, gating, scalar wrapped yaw update).
    estimator_settings: overrides of the estimator's settings dataclass.
    estimator_dt: "nominal" (the seed: dt = 20 ms per update, one update per tick, latest IMU
        sample only) or "measured" (ours: every IMU sample, dt from the device timestamps).
    yaw_source: "table" (the seed: bilinear yaw lookup table, 2° cells) or "fpk" (ours: exact
        forward kinematics warm-started from the previous pose).
    faulty_step_generator: the seed's interrupt-driven step generator that drops steps when a
        new speed is set at the wrong moment (switches the twin's fault model on).
    immediate_stop: I and D act on reception and clear the FIFO (ours) instead of waiting
        their turn behind queued motion commands (the seed).
    check_targets: reject an unreachable or arm-colliding M target before any motion (ours);
        the seed only noticed once the platform got there.
    hold_on_underflow: with no trajectory line this tick, keep the last reference *and its
        rate* (the seed's static variables: the platform keeps moving) or hold the last pose
        with zero rate (ours).
    lookahead_feedforward: feed forward the rate that carries this tick's reference pose to the
        next line's (the next line is already in the FIFO), with the Jacobian at mid-tick
        (ours); the seed held J(R_k)·omega_k for the whole tick, a left Riemann sum that cuts
        the corners of every triangle wave.
    lever_arm_body_m: IMU position from the centre of rotation, platform frame (m), for the
        accelerometer's centripetal/tangential compensation (ours); the seed used a fixed
        16 mm and multiplied by g where it should divide (inside its estimator settings).
    seed_text: print the seed's own line at the workspace boundary, "Platform Out of Bounds!
        Ensure that position commands have less than a 40 degree slope." (the seed), or the
        ``#E8`` error line with its code (ours).
    """

    name: str
    estimator: str
    estimator_dt: str
    yaw_source: str
    faulty_step_generator: bool
    immediate_stop: bool
    check_targets: bool
    hold_on_underflow: bool
    lookahead_feedforward: bool = False
    estimator_settings: dict = field(default_factory=dict)
    lever_arm_body_m: tuple[float, float, float] | None = None
    seed_text: bool = False

    def __post_init__(self):
        if self.estimator not in ("seed-ekf", "mekf"):
            raise ConfigError(f"unknown estimator {self.estimator!r} (seed-ekf or mekf)")
        if self.estimator_dt not in ("nominal", "measured"):
            raise ConfigError(f"estimator_dt must be 'nominal' or 'measured', got "
                              f"{self.estimator_dt!r}")
        if self.yaw_source not in ("table", "fpk"):
            raise ConfigError(f"yaw_source must be 'table' or 'fpk', got {self.yaw_source!r}")


VARIANTS: dict[str, FirmwareVariant] = {
    "seed": FirmwareVariant(
        name="seed", estimator="seed-ekf", estimator_dt="nominal", yaw_source="table",
        faulty_step_generator=True, immediate_stop=False, check_targets=False,
        hold_on_underflow=True, seed_text=True,
    ),
    "spmctl": FirmwareVariant(
        name="spmctl", estimator="mekf", estimator_dt="measured", yaw_source="fpk",
        faulty_step_generator=False, immediate_stop=True, check_targets=True,
        hold_on_underflow=False, lookahead_feedforward=True,
    ),
}
"""The two firmware variants, chosen with ``--firmware``."""


def variant(name: str) -> FirmwareVariant:
    try:
        return VARIANTS[name]
    except KeyError:
        raise ConfigError(f"unknown firmware {name!r}; choose one of {', '.join(VARIANTS)}") \
            from None
