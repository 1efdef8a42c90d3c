"""The emulated device: firmware logic running on the digital twin, on a virtual or real clock.

``Emulator`` owns a twin (the hardware) and a ``Firmware`` and runs the firmware's 50 Hz loop at
whole multiples of 20 ms on the twin's *MCU clock*, so an off-rate clock dilates everything the
firmware does, exactly as on the real device. Time moves only when the caller says:

* ``run_for(dt_true)``: let ``dt_true`` seconds of lab time pass (virtual clock: a minute of
  device time takes well under a second of wall time when nothing waits on it);
* ``LoopbackLink``: the host's view of an in-process emulator; a host read with a timeout runs
  the emulator for that long, so the host's code path is that of a real serial session.
* ``spmctl.device.pty`` runs an emulator against the wall clock behind a pseudo-terminal.
"""

from __future__ import annotations

import dataclasses
import math

from spmctl.calibration import Calibration
from spmctl.device.firmware import Firmware
from spmctl.device.variants import FirmwareVariant, variant as get_variant
from spmctl.errors import LinkLost
from spmctl.twin import DigitalTwin, LabView, TwinSettings, preset
from spmctl.units import TICK_S

__all__ = ["Emulator", "LoopbackLink", "make_emulator"]

_EPS_S = 1e-9
"""Time differences below this (s) count as none."""


class Emulator:
    """Firmware + twin, advanced in lab time.

    The twin is computed tick by tick: between ticks nothing the firmware does changes the
    motors, so the lab ("host") clock may run ahead of the twin by up to one tick without any
    physics being skipped. Host bytes are handed to the firmware when they arrive; a clock read
    between ticks (the ``Q`` query) is interpolated on the MCU clock's rate.
    """

    def __init__(self, twin: LabView, firmware: Firmware, faults=()):
        self.twin = twin
        self.firmware = firmware
        self.faults = list(faults)
        """``spmctl.twin.faults.Fault`` items, injected relative to the trajectory start."""
        self.arm_when = lambda: getattr(self.firmware, "state", None) in (3, 4)
        """When the faults are armed (default: the firmware is in its open or closed loop; a
        host-side driver says it instead)."""
        self.trajectory_start: float | None = None
        """Lab time (s) of the first open- or closed-loop tick (when the faults were armed)."""
        firmware.clock = self.device_time_now
        self._next_tick = math.floor(twin.mcu_time_s() / TICK_S) * TICK_S + TICK_S
        self._rate = 1.0  # device s per lab s, learned from the twin as it runs
        self._host_time = twin.true_time_s()

    @property
    def true_time(self) -> float:
        """Lab time (s): the host's clock on a virtual-clock link."""
        return self._host_time

    def device_time_now(self) -> float:
        """The MCU clock at the current lab time (interpolated between ticks)."""
        return self.twin.mcu_time_s() + self._rate * (self._host_time - self.twin.true_time_s())

    def receive(self, data: bytes) -> None:
        self.firmware.receive(data)

    def take_output(self) -> bytes:
        return self.firmware.take_output()

    def _next_tick_true(self) -> float:
        twin = self.twin
        return twin.true_time_s() + (self._next_tick - twin.mcu_time_s()) / self._rate

    def run_for(self, dt_true: float) -> None:
        """Let ``dt_true`` s of lab time pass, ticking the firmware on its own clock."""
        if not dt_true >= 0:
            raise ValueError(f"cannot run for {dt_true} s")
        target = self._host_time + dt_true
        twin = self.twin
        while self._next_tick_true() <= target + _EPS_S:
            t_true, t_dev = twin.true_time_s(), twin.mcu_time_s()
            twin.advance_to_device_time(self._next_tick)
            dt_t, dt_d = twin.true_time_s() - t_true, twin.mcu_time_s() - t_dev
            if dt_t > 1e-6:
                self._rate = dt_d / dt_t
            self._host_time = max(self._host_time, twin.true_time_s())
            self.firmware.tick()
            if self.trajectory_start is None and self.arm_when():
                self._arm_faults()
            self._next_tick += TICK_S
        self._host_time = max(self._host_time, target)

    def run_until_output(self, timeout: float, step_s: float) -> bytes:
        """Run in steps of ``step_s`` s of lab time (``run_for``) until the device has printed
        something or ``timeout`` s have passed; return what it printed. A step in which no
        tick falls only moves the lab clock, to the time ``run_for`` would move it to."""
        take = self.firmware.take_output
        out = take()
        if out:
            return out
        end = self._host_time + max(0.0, timeout)
        next_tick = None  # the next tick's lab time: fixed until a tick runs
        # min(step_s, end - now) without the call (a host polls ~5000 times a session, most
        # of them with nothing due)
        while not out and self._host_time < end - _EPS_S:
            dt = end - self._host_time
            if not dt < step_s:
                dt = step_s
            target = self._host_time + dt
            if next_tick is None:
                next_tick = self._next_tick_true()
            if next_tick <= target + _EPS_S:
                self.run_for(dt)
                next_tick = None
                out = take()
            else:  # nothing runs before the next tick, nothing can be printed
                self._host_time = target
        return out

    def _arm_faults(self) -> None:
        t0 = self.twin.true_time_s()
        self.trajectory_start = t0
        for f in self.faults:
            self.twin.inject_fault(t0 + f.t_s, f.actuator, f.microsteps, f.kind, f.duration_s)

    def run_ticks(self, n: int) -> None:
        """Run exactly ``n`` firmware ticks."""
        for _ in range(n):
            self.run_for(max(0.0, self._next_tick_true() - self._host_time))

    def finish(self) -> None:
        """Bring the twin up to the lab time (e.g. before reading its recording)."""
        if self._host_time > self.twin.true_time_s():
            self.twin.advance(self._host_time - self.twin.true_time_s())


def make_emulator(preset_name: str | TwinSettings = "realistic",
                  firmware: str | FirmwareVariant = "spmctl", seed: int = 0,
                  record: bool = True, start: str = "power_up",
                  calibration=None, board: bool = True, faults=(),
                  truth: bool = True) -> Emulator:
    """An emulated device: a twin of the hardware preset running a firmware variant.

    The firmware variant decides the step generator's behaviour (the seed's faulty one or not);
    everything else about the hardware comes from the preset. ``calibration`` (a
    ``Calibration`` or the path of its JSON file) is loaded into the firmware. ``faults``
    (``spmctl.twin.faults.Fault``) are injected at their times after the trajectory starts.
    ``record``, ``truth``: what the twin records (``DigitalTwin``; ``truth=False`` keeps only
    what is measured, not the truth record and the speed updates).

    ``spmctl`` is the board firmware (framed link, ``spmctl.device.board_runtime``) unless
    ``board=False``: then the device runs our firmware logic itself behind the text protocol
    (the emulator-only model that the host-side driver, ``spmctl.host.hosted``, now runs on
    the PC; kept for the state-machine tests).
    """
    settings = preset(preset_name) if isinstance(preset_name, str) else preset_name
    fw = get_variant(firmware) if isinstance(firmware, str) else firmware
    settings = dataclasses.replace(
        settings, generator=dataclasses.replace(settings.generator,
                                                faulty=fw.steps.faulty))
    if fw.estimator == "mekf" and fw.lever_arm_body_m is None:
        # our firmware is built knowing where its IMU sits (the design's lever arm); the
        # mounting *error* of the real part stays unknown to it
        fw = dataclasses.replace(fw, lever_arm_body_m=tuple(settings.imu.lever_arm_m))
    twin = DigitalTwin(settings, seed=seed, start=start, record=record, truth=truth)
    if fw.name == "spmctl" and board:
        # our firmware: the board's MicroPython source runs here; its control logic runs on
        # the host (``spmctl.host.hosted``), which therefore takes the calibration
        from spmctl.device.board_runtime import BoardDevice

        return Emulator(twin, BoardDevice(twin), faults)
    if calibration is not None and not isinstance(calibration, Calibration):
        calibration = Calibration.load(calibration)
    return Emulator(twin, Firmware(twin, fw, spm=twin.nominal, calibration=calibration),
                    faults)


class LoopbackLink:
    """The host's link to an in-process emulator on a virtual clock (lab time = host time).

    ``write`` delivers bytes to the device at once (115200 baud moves a 40-byte line in 3.5 ms,
    well inside one control tick); ``read(timeout)`` runs the emulator until it has printed
    something or ``timeout`` s have passed. ``cut()`` simulates a pulled cable.
    """

    def __init__(self, emulator: Emulator, step_s: float = 0.005):
        self.emulator = emulator
        self.step_s = step_s
        self._open = True
        self.bytes_to_device = 0
        self.bytes_from_device = 0

    def _check(self):
        if not self._open:
            raise LinkLost("loopback link to the emulated device is cut")

    def write(self, data: bytes) -> None:
        self._check()
        self.bytes_to_device += len(data)
        self.emulator.receive(bytes(data))

    def read(self, timeout: float) -> bytes:
        if not self._open:
            self._check()
        out = self.emulator.run_until_output(timeout, self.step_s)
        self.bytes_from_device += len(out)
        return out

    def now(self) -> float:
        return self.emulator._host_time  # true_time without the property (read very often)

    def sleep(self, seconds: float) -> None:
        self.emulator.run_for(max(0.0, seconds))

    def cut(self) -> None:
        self._open = False

    def close(self) -> None:
        self._open = False
