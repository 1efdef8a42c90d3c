"""The hardware interface: what the firmware sees of the device and what the lab sees of it.

The device emulator runs its firmware logic against ``HardwareInterface``; the digital twin
(``spmctl.twin.DigitalTwin``) implements it, and a real-hardware backend would implement the same
methods. Units: speeds in microsteps per *device* second (the firmware's own clock), counts in
microsteps, gyro in rad/s and accelerometer in m/s^2 (specific force) in the sensor's body
frame, times in seconds with the clock named (``t_device`` = MCU clock, ``t_true`` = lab time).

Firmware side: ``enable_motors``, ``disable_motors``, ``set_speeds``, ``step_counts``,
``read_imu``, ``mcu_time_s``, ``mcu_micros``. Lab side: ``true_time_s``, ``true_pose``,
``true_actuator_angles``, ``read_mocap``. Time: ``advance`` (true seconds) and
``advance_to_device_time`` (until the MCU clock reads a time), and the batch form
``apply_speed_schedule`` (K speed updates at given device times), which is the same as K pairs
of ``advance_to_device_time`` + ``set_speeds`` and which the twin runs vectorised.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.twin.mocap import MocapFrames

__all__ = ["HardwareInterface", "ImuSamples"]


@dataclass(frozen=True)
class ImuSamples:
    """IMU samples in the order the sensor produced them.

    t_device: MCU clock (s) when each sample became available (N,); gyro: rad/s, sensor body
    frame (N, 3); accel: specific force m/s^2, sensor body frame (N, 3); t_true: lab time (s)
    of each sample (N,), for analysis only (firmware logic must not use it).
    """

    t_device: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    t_true: np.ndarray

    def __len__(self) -> int:
        return len(self.t_device)

    @staticmethod
    def empty() -> "ImuSamples":
        return ImuSamples(np.empty(0), np.empty((0, 3)), np.empty((0, 3)), np.empty(0))

    @staticmethod
    def concatenate(parts: list["ImuSamples"]) -> "ImuSamples":
        if not parts:
            return ImuSamples.empty()
        return ImuSamples(np.concatenate([p.t_device for p in parts]),
                          np.concatenate([p.gyro for p in parts]),
                          np.concatenate([p.accel for p in parts]),
                          np.concatenate([p.t_true for p in parts]))


class HardwareInterface(ABC):
    """The narrow interface between firmware logic and a device (twin or real)."""

    # ------------------------------------------------------------------ firmware side
    @abstractmethod
    def enable_motors(self) -> None:
        """Power the drivers; the step generator starts halted (speed 0)."""

    @abstractmethod
    def disable_motors(self) -> None:
        """Unpower the drivers; speed commands are ignored until enabled again."""

    @property
    @abstractmethod
    def motors_enabled(self) -> bool:
        """Whether the drivers are powered."""

    @abstractmethod
    def set_speeds(self, steps_per_s) -> None:
        """Set the three actuator speeds (microsteps per device second, signed, (3,)); they take
        effect at the step generator's next update, i.e. now, and hold until the next call."""

    @abstractmethod
    def step_counts(self) -> np.ndarray:
        """The firmware's step counters (int64 microsteps, (3,)): the steps it generated."""

    @abstractmethod
    def read_imu(self) -> ImuSamples:
        """Every IMU sample produced since the last call (a FIFO)."""

    @abstractmethod
    def mcu_time_s(self) -> float:
        """The MCU clock (device seconds since power-up)."""

    def mcu_micros(self) -> int:
        """The MCU's micros(): whole device microseconds, wrapping at 2^32 like Arduino's."""
        # the 1e-6 µs guard keeps a time reached exactly (up to rounding) on its own microsecond
        return int(np.floor(self.mcu_time_s() * 1e6 + 1e-6)) % (1 << 32)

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
