"""The firmware-side hardware interface: what a real board offers its firmware, and no more.

Motors (enable, disable, set speeds), the step counters, the IMU's FIFO of samples and the MCU's
own clock. The firmware logic (``spmctl.device``) runs against ``HardwareInterface`` only; the
digital twin implements it (and adds the lab's view in ``spmctl.twin.lab.LabView``: truth,
motion capture, letting time pass), and a real-hardware backend implements the same methods.

Units: speeds in microsteps per *device* second (the firmware's own clock), counts in
microsteps, gyro in rad/s and accelerometer in m/s^2 (specific force) in the sensor's body
frame, times in seconds with the clock named (``t_device`` = MCU clock, ``t_true`` = lab time).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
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
    """The narrow interface between firmware logic and a board (the twin's or a real one)."""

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
