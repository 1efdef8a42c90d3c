"""Actuator rate limits and the direction-preserving saturation of actuator rates."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from spmctl.config import check_number
from spmctl.units import MAX_STEP_RATE, MICROSTEPS, PULLEY_RATIO, STEPS_PER_REV, step_angle

__all__ = ["ActuatorLimits", "saturate_rates", "saturate_floats", "DEVICE_LIMITS"]


@dataclass(frozen=True)
class ActuatorLimits:
    """The stepper drive of one actuator and its speed limit (defaults: the seed's device).

    steps_per_rev: full steps per motor revolution. Default 200.
    microsteps: microsteps per full step. Default 4 (hard-wired on the device).
    pulley_ratio: motor revolutions per actuator revolution. Default 5.2.
    max_step_rate: the fastest step rate the firmware sets (microsteps/s). Default 5000.
    """

    steps_per_rev: int = STEPS_PER_REV
    microsteps: int = MICROSTEPS
    pulley_ratio: float = PULLEY_RATIO
    max_step_rate: float = MAX_STEP_RATE

    def __post_init__(self):
        for name in ("steps_per_rev", "microsteps"):
            check_number("ActuatorLimits", name, getattr(self, name), integer=True, minval=1)
        check_number("ActuatorLimits", "pulley_ratio", self.pulley_ratio, above=0)
        check_number("ActuatorLimits", "max_step_rate", self.max_step_rate,
                     unit="microsteps/s", above=0)

    @property
    def step_angle(self) -> float:
        """Actuator angle of one microstep (rad): 2π / (steps_per_rev·microsteps·pulley_ratio)."""
        return step_angle(self.steps_per_rev, self.microsteps, self.pulley_ratio)

    @cached_property  # read every control tick; the fields it comes from are frozen
    def max_rate(self) -> float:
        """Fastest actuator rate (rad/s): max_step_rate · step_angle (≈ 7.55 rad/s by default)."""
        return self.max_step_rate * self.step_angle


DEVICE_LIMITS = ActuatorLimits()
"""The seed's drive: 200 steps/rev, 4× microstepping, pulley 5.2, 5000 steps/s."""


def saturate_rates(rates, max_rate: float) -> tuple[np.ndarray, float]:
    """Scale a vector of actuator rates (rad/s, shape (3,)) so that none exceeds ``max_rate``.

    The whole vector is scaled by one factor, so the direction of motion (the platform's
    angular-velocity direction, since ω = J⁻¹ θ̇ is linear) is unchanged; clipping each
    actuator on its own would turn the platform about another axis. Returns
    ``(saturated_rates, scale)`` with ``0 < scale <= 1`` (1 when nothing was limited).
    """
    r = np.asarray(rates, dtype=float)
    if r.shape != (3,):
        raise ValueError(f"actuator rates must have shape (3,), got {r.shape}")
    out, scale = saturate_floats(*r.tolist(), max_rate)
    return np.array(out), scale


def saturate_floats(x: float, y: float, z: float, max_rate: float) -> tuple[list[float], float]:
    """``saturate_rates`` of three plain floats (rad/s): ([x, y, z] scaled, scale), the same
    products as numpy's (numpy's reductions cost ~15 us each here)."""
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"actuator rates must be finite, got {[x, y, z]}")
    if not (isinstance(max_rate, (int, float)) and max_rate > 0.0):
        raise ValueError(f"max_rate must be a number > 0 rad/s, got {max_rate!r}")
    peak = max(abs(x), abs(y), abs(z))
    if peak <= max_rate:
        return [x, y, z], 1.0
    scale = max_rate / peak
    return [x * scale, y * scale, z * scale], scale
