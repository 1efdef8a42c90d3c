"""The physical facts of the device, each defined once (SI units).

The control tick, standard gravity and the drive train (stepper, microstepping, belt) of the
seed's device. Settings dataclasses take their defaults from here; nothing else spells these
numbers.
"""

from __future__ import annotations

import math

__all__ = ["TICK_S", "STANDARD_GRAVITY", "STEPS_PER_REV", "MICROSTEPS", "PULLEY_RATIO",
           "MAX_STEP_RATE", "STEP_RAD", "step_angle"]

TICK_S = 0.02
"""The firmware's control period (s of device time): the 50 Hz loop, one command per tick."""

STANDARD_GRAVITY = 9.80665
"""Standard gravity (m/s^2)."""

STEPS_PER_REV = 200
"""Full steps per motor revolution (a 1.8° hybrid stepper)."""
MICROSTEPS = 4
"""Microsteps per full step (hard-wired on the seed's drivers)."""
PULLEY_RATIO = 5.2
"""Motor turns per actuator turn (belt reduction)."""
MAX_STEP_RATE = 5000.0
"""The firmware's fastest step rate (microsteps per device second)."""


def step_angle(steps_per_rev: int = STEPS_PER_REV, microsteps: int = MICROSTEPS,
               pulley_ratio: float = PULLEY_RATIO) -> float:
    """Actuator rotation (rad) of one microstep: 2 pi / (steps_per_rev microsteps pulley_ratio)."""
    return 2.0 * math.pi / (steps_per_rev * microsteps * pulley_ratio)


STEP_RAD = step_angle()
"""One actuator microstep of the seed's drive (rad), ~1.51 mrad."""
