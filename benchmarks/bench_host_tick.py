"""Host work per 20 ms tick for our firmware: estimation, kinematics, control and framing.

With our firmware the PC does, for every slot, what the seed's firmware did on the MCU. This
benchmark times *everything the hosted driver does* (``HostedDevice.service``: decoding the
board's frames and their FIFO words, timing the samples, recording ``mcu.csv``/``imu.csv``/
``link.bin``, the firmware logic's tick (one command from the FIFO, the estimator over that
tick's samples, forward kinematics or the calibrated model, the lost-step watch, the
controller), the step slot framed and written, clock queries) and takes out only what the
board does: the time inside the link's ``read`` and ``write`` (on the loopback link those run
the emulated board and the twin's physics). The host work between two planned slots, divided
by the slots planned, is one tick's figure; the ticks counted are those of the closed loop
(state 4). Session: YPRT closed loop on the ``thesis`` twin (seed 0) with a run folder
recorded, without and with a calibration. The calibration is the suite's own for that build
(``experiments.calibrate_twin``: the calibration sweep recorded and identified), made once
per benchmark run into a temporary folder (its JSON loaded as ``spmctl run`` loads it): with
the nominal model standing in, the lost-step watch would compare the gyro with the wrong
geometry and see phantom losses, which is not the path a calibrated session runs.

Each tick is timed twice, in two passes of the same (deterministic) session: by the wall clock
(``time.perf_counter``, the real-time figure the target is about) and by the thread's CPU clock
(``time.thread_time``: what the code costs, without the time the thread waited for a core; on a
shared machine the two differ). Two passes, because reading the CPU clock costs ~8 us here
(the wall clock ~0.2 us) and the instrumentation reads it ~20 times per tick. Target:
wall p99 <= 2 ms, so the loop keeps its slots ahead. Baseline in the same run: the same logic
ticked inside the emulated device (the retired CPython model of our firmware,
``make_emulator(..., board=False)``), per tick (its ``Firmware.tick`` only).

Run alone: ``.venv/bin/python benchmarks/bench_host_tick.py [--quick]``.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

TITLE = "Host: work per 20 ms tick for our firmware (estimation, control, framing)"


def _no_cpu_clock() -> float:
    return 0.0


class _Clocks:
    """Time accumulated inside some calls: wall clock, and (when ``cpu``) the thread's CPU
    clock, whose reading costs ~8 us on this virtual machine against ~0.2 us for the wall
    clock; read some 20 times per tick, it would add ~0.15 ms to the figure it measures, so
    the wall-clock pass does without it."""

    def __init__(self, cpu: bool):
        self.wall = 0.0
        self.cpu = 0.0
        self.clock = time.thread_time if cpu else _no_cpu_clock

    def add(self, w0: float, c0: float) -> None:
        self.wall += time.perf_counter() - w0
        self.cpu += self.clock() - c0


SEED = 0
"""The twin's build (and the calibration's)."""


def _calibration(folder: str, duration: float | None = None):
    """The suite's calibration of build ``SEED`` of the ``thesis`` twin, saved under
    ``folder`` and loaded back (the same file a calibrated session of ``spmctl run`` loads)."""
    from spmctl.calibration import Calibration
    from spmctl.experiments import calibrate_twin

    cal = calibrate_twin("thesis", SEED, os.path.join(folder, "session"), duration_s=duration)
    return Calibration.load(cal.save(os.path.join(folder, "calibration.json")))


def _hosted(calibration, duration: float, cpu: bool) -> np.ndarray:
    """Per closed-loop tick: the hosted driver's own work (s) by the wall clock, or with
    ``cpu`` by the thread's CPU clock, with ``calibration`` (a ``Calibration``) or without
    (None)."""
    from spmctl.device.emulator import LoopbackLink, make_emulator
    from spmctl.host.hosted import HostedDevice
    from spmctl.host.session import SessionSettings, run_session
    from spmctl.trajectory import trial

    emu = make_emulator("thesis", "spmctl", seed=SEED, calibration=calibration)
    device = _Clocks(cpu)  # time inside the link: the emulated board and the twin
    inside = _Clocks(cpu)  # time inside HostedDevice.service
    clock = device.clock
    mark = [0.0, 0.0]   # host time (wall, CPU) at the last tick recorded
    wall: list[float] = []
    cpu_times: list[float] = []

    class TimedLink(LoopbackLink):
        def read(self, timeout):
            w0, c0 = time.perf_counter(), clock()
            try:
                return super().read(timeout)
            finally:
                device.add(w0, c0)

        def write(self, data):
            w0, c0 = time.perf_counter(), clock()
            try:
                return super().write(data)
            finally:
                device.add(w0, c0)

    entry = [0.0, 0.0]  # clocks when the running service call began

    class Timed(HostedDevice):
        def service(self, timeout):
            entry[:] = [time.perf_counter(), clock()]
            try:
                return super().service(timeout)
            finally:
                inside.add(*entry)

        def _plan(self):
            before = self.planned_slot
            super()._plan()
            n = (self.planned_slot or 0) - (before or 0)
            if n < 1:
                return
            # host work so far: every service call, this one up to now, less the device's
            host_w = inside.wall + time.perf_counter() - entry[0] - device.wall
            host_c = inside.cpu + clock() - entry[1] - device.cpu
            if self.fw.state == 4:
                wall.append((host_w - mark[0]) / n)
                cpu_times.append((host_c - mark[1]) / n)
            mark[:] = [host_w, host_c]

    folder = _tmp()
    dev = Timed(TimedLink(emu), spm=emu.twin.nominal,
                lever_arm_m=emu.twin.settings.imu.lever_arm_m,
                calibration=calibration,
                record_dir=os.path.join(folder, "device"))
    run_session(dev, trial("YPRT", duration_s=duration), folder, SessionSettings())
    return np.array(cpu_times if cpu else wall)


def _device_model(duration: float) -> np.ndarray:
    from spmctl.device.emulator import LoopbackLink, make_emulator
    from spmctl.host.session import SessionSettings, run_session
    from spmctl.trajectory import trial

    emu = make_emulator("thesis", "spmctl", seed=SEED, board=False)
    fw = emu.firmware
    times: list[float] = []
    tick = fw.tick

    def timed():
        t0 = time.perf_counter()
        tick()
        if fw.state == 4:
            times.append(time.perf_counter() - t0)
    fw.tick = timed
    run_session(LoopbackLink(emu), trial("YPRT", duration_s=duration), _tmp(),
                SessionSettings())
    return np.array(times)


def _tmp():
    import tempfile

    return tempfile.mkdtemp(prefix="bench_host_tick_")


def run(quick: bool) -> list[dict]:
    duration = 6.0 if quick else 20.0
    cal = _calibration(_tmp())  # before the timed sessions (it records a session itself)
    load0 = os.getloadavg()[0]
    base = _device_model(duration)
    got = {calibrated: tuple(_hosted(cal if calibrated else None, duration, cpu)
                             for cpu in (False, True))
           for calibrated in (False, True)}
    load = f"load average {load0:.2f} -> {os.getloadavg()[0]:.2f}"
    rows = []
    b99 = float(np.percentile(base, 99)) * 1e3
    for calibrated, (w, c) in got.items():
        w, c = w * 1e3, c * 1e3
        p99, med = float(np.percentile(w, 99)), float(np.median(w))
        c99, cmed = float(np.percentile(c, 99)), float(np.median(c))
        what = "calibrated" if calibrated else "IMU estimate"
        rows.append({"name": f"p99 per tick, {what} (wall clock)", "value": round(p99, 3),
                     "unit": "ms", "target": "<= 2 ms", "met": p99 <= 2.0,
                     "baseline": f"same logic in the device model, p99 {b99:.3f} ms",
                     "ratio": round(b99 / p99, 2),
                     "note": f"median {med:.3f} ms over {len(w)} closed-loop ticks; {load}"})
        rows.append({"name": f"p99 per tick, {what} (CPU time)", "value": round(c99, 3),
                     "unit": "ms", "note": f"median {cmed:.3f} ms, max {c.max():.3f} ms"})
    return rows


if __name__ == "__main__":
    for row in run(quick="--quick" in sys.argv):
        print(row)
