"""The twin's lab view: what the lab sees of the device beyond what its firmware sees.

``LabView`` extends the firmware-side ``spmctl.hardware.HardwareInterface`` with what no real
board offers: the true pose and actuator angles, lab time, motion capture, and letting time pass
(``advance`` in true seconds, ``advance_to_device_time`` until the MCU clock reads a time, and
the batch ``apply_speed_schedule``: K speed updates at given device times, the same as K pairs
of ``advance_to_device_time`` + ``set_speeds``, which the twin runs vectorised). The emulator and
the experiments drive the twin through it; the firmware never sees it.
"""

from __future__ import annotations

from abc import abstractmethod

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.hardware import HardwareInterface
from spmctl.twin.mocap import MocapFrames

__all__ = ["LabView"]


class LabView(HardwareInterface):
    """A device in the lab: the firmware's interface plus truth, mocap and time."""

    # ------------------------------------------------------------------ time
    @abstractmethod
    def advance(self, dt_true_s: float) -> None:
        """Let ``dt_true_s`` seconds of lab time pass."""

    @abstractmethod
    def advance_to_device_time(self, t_device_s: float) -> None:
        """Let time pass until the MCU clock reads ``t_device_s`` (s); no-op if it already has."""

    def apply_speed_schedule(self, t_device, steps_per_s, until_device_s: float) -> None:
        """Run K speed updates: at MCU time ``t_device[k]`` (s, increasing, not in the past)
        set ``steps_per_s[k]`` ((K, 3) microsteps per device second), then run on until the
        MCU clock reads ``until_device_s``. The default does it one update at a time."""
        t = np.asarray(t_device, dtype=float)
        s = np.asarray(steps_per_s, dtype=float)
        for k in range(len(t)):
            self.advance_to_device_time(float(t[k]))
            self.set_speeds(s[k])
        self.advance_to_device_time(float(until_device_s))

    # ------------------------------------------------------------------ lab side
    @abstractmethod
    def true_time_s(self) -> float:
        """Lab time (s) since power-up."""

    @abstractmethod
    def true_pose(self) -> Rotation:
        """The platform's true orientation (platform -> base) now."""

    @abstractmethod
    def true_actuator_angles(self) -> np.ndarray:
        """The actuators' true angles (rad, (3,)) in the nominal model's convention."""

    @abstractmethod
    def read_mocap(self) -> MocapFrames:
        """Every motion-capture frame taken since the last call."""

    def inject_fault(self, t_true_s: float, motor: int, microsteps: int, kind: str = "loss",
                     duration_s: float = 0.0) -> None:
        """Lab side: from lab time ``t_true_s`` over ``duration_s`` the rotor of ``motor`` moves
        by ``microsteps`` (rotor minus count) without its count changing (``spmctl.twin.faults``).
        A device that cannot be faulted on purpose says so."""
        raise NotImplementedError(f"{type(self).__name__} cannot inject faults")
