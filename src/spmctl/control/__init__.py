"""Control layer: PID, the homing setpoint controller, open-loop feedforward, closed-loop PID.

Every controller returns actuator rates (rad/s) through the nominal model's inverse velocity
Jacobian and scales them down as one vector to the actuator limit. docs/control.md has the
equations and the measured comparison of the vector PID with the axis-angle magnitude form.
"""

from spmctl.control.controllers import (
    ClosedLoopController,
    ControlStep,
    MagnitudePIDController,
    OpenLoopController,
    SetpointController,
    SetpointSettings,
    orientation_error,
)
from spmctl.control.limits import DEVICE_LIMITS, ActuatorLimits, saturate_rates
from spmctl.control.pid import PID, TRAJECTORY_PID, PIDSettings
from spmctl.control.plant import KinematicPlant, TrackingResult, track

__all__ = [
    "ActuatorLimits",
    "ClosedLoopController",
    "ControlStep",
    "DEVICE_LIMITS",
    "KinematicPlant",
    "MagnitudePIDController",
    "OpenLoopController",
    "PID",
    "PIDSettings",
    "SetpointController",
    "SetpointSettings",
    "TRAJECTORY_PID",
    "TrackingResult",
    "orientation_error",
    "saturate_rates",
    "track",
]
