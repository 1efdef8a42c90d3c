"""The controllers of the device: homing setpoint, open-loop feedforward, closed-loop PID.

Every controller turns orientations (``Rotation``, platform -> base) and base-frame angular
velocities (rad/s) into actuator rates (rad/s, shape (3,)) through the inverse velocity
Jacobian of the nominal model, ``theta_dot = J(R) omega`` (``CoaxialSPM.jacobian``), and scales
the whole rate vector down when one actuator would exceed its limit (``saturate_rates``), so
the platform still turns about the commanded axis.

Orientation error, in the base frame::

    e = rotvec(R_ref · R_meas⁻¹)        # R_ref = exp(ê) R_meas;  |e| in [0, π]

so that turning the platform at ω = k e (k > 0) moves it toward the reference along the
geodesic. scipy's ``as_rotvec`` picks the quaternion with w >= 0, so the error does not depend
on the sign of either quaternion.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.config import check_number
from spmctl.control.limits import DEVICE_LIMITS, ActuatorLimits, saturate_floats
from spmctl.control.pid import PID, TRAJECTORY_PID, PIDSettings, check_dt
from spmctl.errors import ConfigError
from spmctl.rotations import compose_quat_scalar
from spmctl.rotations.fast import quat_of, rotvec_from_quat_scalar

__all__ = [
    "ControlStep",
    "orientation_error",
    "SetpointSettings",
    "SetpointController",
    "OpenLoopController",
    "ClosedLoopController",
    "MagnitudePIDController",
]


def _check_rotation(rot, name: str) -> Rotation:
    if not isinstance(rot, Rotation):
        raise TypeError(f"{name} must be a scipy Rotation, got {type(rot).__name__}")
    if not rot.single:
        raise ValueError(f"{name} must be a single rotation, got a stack of {len(rot)}")
    return rot


def _check_vector(v, name: str) -> list[float]:
    """A finite 3-vector as 3 plain floats (numpy's reductions cost ~15 us each here)."""
    arr = np.asarray(v, dtype=float)
    if arr.shape != (3,):
        raise ValueError(f"{name} must have shape (3,), got {arr.shape}")
    x, y, z = vec = arr.tolist()
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        raise ValueError(f"{name} must be finite, got {vec}")
    return vec


def _error_floats(rot_ref: Rotation, rot_meas: Rotation) -> tuple[float, float, float]:
    """``orientation_error`` as 3 plain floats (the quaternions' product: no Rotation built)."""
    q_ref = quat_of(_check_rotation(rot_ref, "rot_ref"))
    x, y, z, w = quat_of(_check_rotation(rot_meas, "rot_meas"))
    return rotvec_from_quat_scalar(compose_quat_scalar(q_ref, (-x, -y, -z, w)))


def orientation_error(rot_ref: Rotation, rot_meas: Rotation) -> np.ndarray:
    """Rotation-vector error rotvec(R_ref · R_meas⁻¹) (rad, base frame, shape (3,))."""
    return np.array(_error_floats(rot_ref, rot_meas))


@dataclass(frozen=True)
class ControlStep:
    """What one controller update did (all base-frame vectors, shape (3,)).

    error: orientation error rotvec(R_ref·R_meas⁻¹) (rad); zeros for the open loop.
    omega: commanded platform angular velocity, base frame (rad/s), before saturation.
    rates_demand: J(R)·omega (rad/s), before saturation.
    rates: the actuator rates returned (rad/s), after saturation.
    scale: the factor applied to ``rates_demand`` (1 when no actuator hit its limit).
    """

    error: np.ndarray
    omega: np.ndarray
    rates_demand: np.ndarray
    rates: np.ndarray
    scale: float


class _Base:
    def __init__(self, spm, limits: ActuatorLimits = DEVICE_LIMITS):
        if not hasattr(spm, "jacobian"):
            raise TypeError(f"spm must be a CoaxialSPM, got {type(spm).__name__}")
        if not isinstance(limits, ActuatorLimits):
            raise TypeError(f"limits must be ActuatorLimits, got {type(limits).__name__}")
        self.spm = spm
        self.limits = limits
        self._step: tuple | None = None  # the latest update's ControlStep fields

    @property
    def last(self) -> ControlStep | None:
        """The latest ``ControlStep`` (None before the first update), built when read (a
        control loop that never reads it spares the frozen dataclass, ~2 us a tick)."""
        if self._step is None:
            return None
        error, omega, demand, rates, scale = self._step
        return ControlStep(np.array(error, dtype=float), omega, demand, np.array(rates), scale)

    def _finish(self, rot_jac: Rotation, omega: np.ndarray, error) -> np.ndarray:
        """Rates J(rot_jac) omega, saturated; ``error`` (3 floats or (3,)) kept for ``last``."""
        # np.dot: the BLAS product of ``@`` (its rounding kept) without matmul's ufunc dispatch
        demand = np.dot(self.spm.jacobian(rot_jac), omega)
        rates, scale = saturate_floats(*demand.tolist(), self.limits.max_rate)
        self._step = (error, omega, demand, rates, scale)
        return np.array(rates)


# ---------------------------------------------------------------------- homing / POSITION
@dataclass(frozen=True)
class SetpointSettings:
    """The homing / POSITION-mode controller (defaults: the seed's firmware).

    kp: gain from the error angle to the turn rate (1/s). Default 1.
    min_rate: slowest turn rate while not arrived (rad/s). Default 0.075.
    max_rate: fastest turn rate (rad/s). Default 0.5.
    tolerance: arrival threshold on the error angle (rad). Default 0.2° (≈ 3.49 mrad).
    """

    kp: float = 1.0
    min_rate: float = 0.075
    max_rate: float = 0.5
    tolerance: float = math.radians(0.2)

    def __post_init__(self):
        for name, unit in (("kp", "1/s"), ("min_rate", "rad/s"), ("max_rate", "rad/s"),
                           ("tolerance", "rad")):
            check_number("SetpointSettings", name, getattr(self, name), unit=unit, above=0)
        if self.min_rate > self.max_rate:
            raise ConfigError(f"setpoint min_rate {self.min_rate} rad/s exceeds max_rate "
                              f"{self.max_rate} rad/s")


class SetpointController:
    """Saturated proportional control of the axis-angle error, for homing and POSITION mode.

    With ``e = rotvec(R_ref·R_meas⁻¹)``, angle ``|e|`` and axis ``n = e/|e|``::

        |e| <  tolerance:  arrived, ω = 0
        otherwise:         ω = clip(kp·|e|, min_rate, max_rate) · n

    and actuator rates ``J(R_meas) ω``, saturated to the actuator limit. Stateless apart from
    the ``arrived`` flag of the last update.
    """

    def __init__(self, spm, settings: SetpointSettings = SetpointSettings(),
                 limits: ActuatorLimits = DEVICE_LIMITS):
        if not isinstance(settings, SetpointSettings):
            raise TypeError(f"settings must be SetpointSettings, got {type(settings).__name__}")
        self._base = _Base(spm, limits)
        self.settings = settings
        self.arrived = False
        """Whether the error angle was below the tolerance on the last update."""

    @property
    def last(self) -> ControlStep | None:
        """The latest ``ControlStep``."""
        return self._base.last

    def reset(self) -> None:
        self.arrived = False
        self._base._step = None

    def update(self, rot_ref: Rotation, rot_meas: Rotation) -> np.ndarray:
        """Actuator rates (rad/s, (3,)) that turn ``rot_meas`` toward ``rot_ref``."""
        e = orientation_error(rot_ref, rot_meas)
        angle = float(np.linalg.norm(e))
        s = self.settings
        self.arrived = angle < s.tolerance
        if self.arrived:
            omega = np.zeros(3)
        else:
            omega = min(max(s.kp * angle, s.min_rate), s.max_rate) * (e / angle)
        return self._base._finish(rot_meas, omega, e)


# ---------------------------------------------------------------------- trajectory control
class OpenLoopController(_Base):
    """Velocity feedforward: actuator rates = J(R_ref)·ω_ref, saturated.

    ``rot_meas`` and ``dt`` are accepted so that every trajectory controller has the same
    ``update`` signature; the open loop does not use them.
    """

    def reset(self) -> None:
        self._step = None

    def update(self, rot_ref: Rotation, omega_ref, rot_meas: Rotation | None = None,
               dt: float | None = None) -> np.ndarray:
        """Actuator rates (rad/s, (3,)) for the reference pose and base-frame rate (rad/s)."""
        _check_rotation(rot_ref, "rot_ref")
        omega = _check_vector(omega_ref, "omega_ref")
        return self._finish(rot_ref, np.array(omega), (0.0, 0.0, 0.0))


class _PIDBase(_Base):
    """A feedback controller: a PID on the orientation error (``_pid_size`` components)."""

    _pid_size: int | None = 3

    def __init__(self, spm, pid: PIDSettings = TRAJECTORY_PID,
                 limits: ActuatorLimits = DEVICE_LIMITS):
        super().__init__(spm, limits)
        self.pid = PID(pid, size=self._pid_size)

    def reset(self) -> None:
        """Reset the PID loop(s)."""
        self.pid.reset()
        self._step = None

    @staticmethod
    def _inputs(rot_ref, omega_ref, rot_meas, dt):
        """(omega_ref, error) as 3 floats each and dt (s), checked."""
        if rot_meas is None or dt is None:
            raise ValueError("the closed loop needs the measured orientation and dt")
        return (_check_vector(omega_ref, "omega_ref"), _error_floats(rot_ref, rot_meas),
                check_dt(dt))


class ClosedLoopController(_PIDBase):
    """Feedforward plus one PID per rotation-vector component of the orientation error.

    ``e = rotvec(R_ref·R_meas⁻¹)`` (base frame), ``ω = ω_ref + PID(e)`` with three independent
    loops (the seed's gains by default), actuator rates ``J(R_meas)·ω``, saturated. Each
    component's integrator can settle at whatever signed value cancels a constant error in
    that direction, which is what removes a constant kinematic error.
    """

    _pid_size = 3

    def update(self, rot_ref: Rotation, omega_ref, rot_meas: Rotation,
               dt: float) -> np.ndarray:
        """Actuator rates (rad/s, (3,)) for one tick of ``dt`` seconds."""
        omega_ref, e, dt = self._inputs(rot_ref, omega_ref, rot_meas, dt)
        # on plain floats: the sums numpy's would give, one array for the Jacobian's product
        u = self.pid.update_floats(list(e), dt)
        omega = np.array([w + c for w, c in zip(omega_ref, u)])
        return self._finish(rot_meas, omega, e)


class MagnitudePIDController(_PIDBase):
    """The seed's rejected form: one PID on the axis-angle MAGNITUDE, applied along the axis.

    ``θ = |e|`` (always >= 0), ``u = PID(θ)``, ``ω = ω_ref + u·e/|e|`` (no correction when
    ``θ = 0``), rates ``J(R_meas)·ω``, saturated. Kept to show why it fails: the integrator
    only ever sees positive errors, so it can only grow (until its limit) and never settles at
    the value that cancels a constant error; the platform chatters about the reference
    instead of converging (docs/control.md).
    """

    _pid_size = None

    def update(self, rot_ref: Rotation, omega_ref, rot_meas: Rotation,
               dt: float) -> np.ndarray:
        """Actuator rates (rad/s, (3,)) for one tick of ``dt`` seconds."""
        omega_ref, e, dt = self._inputs(rot_ref, omega_ref, rot_meas, dt)
        omega_ref, e = np.array(omega_ref), np.array(e)
        angle = float(np.linalg.norm(e))
        u = self.pid.update(angle, dt)
        omega = omega_ref + (u * e / angle if angle > 0.0 else np.zeros(3))
        return self._finish(rot_meas, omega, e)
