"""Host work per 20 ms tick for our firmware: estimation, kinematics, control and framing.

With our firmware the PC does, for every slot, what the seed's firmware did on the MCU:
``HostedDevice._on_report`` (decode the slot report and its FIFO words, time the samples) and
``HostedDevice._plan`` for one slot (the firmware logic's tick: one command from the FIFO, the
estimator over that tick's samples, forward kinematics or the calibrated model, the controller,
then the step slot framed and written). Both are timed with ``time.perf_counter`` in a YPRT
closed-loop session on the ``thesis`` twin (the emulated board behind a loopback link; the
twin's own physics is not counted), without and with a calibration (the nominal model standing
in: the same code path). Target: p99 <= 2 ms, so the loop keeps its slots ahead. Baseline in
the same run: the same logic ticked inside the emulated device (the retired CPython model of
our firmware, ``make_emulator(..., board=False)``), per tick.
"""

from __future__ import annotations

import time

import numpy as np

TITLE = "Host: work per 20 ms tick for our firmware (estimation, control, framing)"


def _hosted(calibrated: bool, duration: float) -> np.ndarray:
    from spmctl.device.emulator import LoopbackLink, make_emulator
    from spmctl.host.hosted import HostedDevice
    from spmctl.host.session import SessionSettings, run_session
    from spmctl.calibration import Calibration
    from spmctl.trajectory import trial

    emu = make_emulator("thesis", "spmctl", seed=0)
    times: list[float] = []

    class Timed(HostedDevice):
        def _on_report(self, r):
            t0 = time.perf_counter()
            super()._on_report(r)
            self._pending_t = time.perf_counter() - t0

        def _plan(self):
            before = self.planned_slot
            t0 = time.perf_counter()
            super()._plan()
            dt = time.perf_counter() - t0 + getattr(self, "_pending_t", 0.0)
            self._pending_t = 0.0
            n = (self.planned_slot or 0) - (before or 0)
            if n >= 1 and self.fw.state == 4:
                times.append(dt / n)

    dev = Timed(LoopbackLink(emu), spm=emu.twin.nominal,
                lever_arm_m=emu.twin.settings.imu.lever_arm_m,
                calibration=Calibration.from_nominal() if calibrated else None)
    run_session(dev, trial("YPRT", duration_s=duration), _tmp(), SessionSettings())
    return np.array(times)


def _device_model(duration: float) -> np.ndarray:
    from spmctl.device.emulator import LoopbackLink, make_emulator
    from spmctl.host.session import SessionSettings, run_session
    from spmctl.trajectory import trial

    emu = make_emulator("thesis", "spmctl", seed=0, board=False)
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
    base = _device_model(duration)
    rows = []
    for cal in (False, True):
        t = _hosted(cal, duration) * 1e3
        p99, med = float(np.percentile(t, 99)), float(np.median(t))
        b99 = float(np.percentile(base, 99)) * 1e3
        rows.append({"name": f"p99 per tick, {'calibrated' if cal else 'IMU estimate'}",
                     "value": round(p99, 3), "unit": "ms", "target": "<= 2 ms",
                     "met": p99 <= 2.0, "baseline": f"same logic in the device model, p99 "
                     f"{b99:.3f} ms", "ratio": round(b99 / p99, 2),
                     "note": f"median {med:.3f} ms over {len(t)} closed-loop ticks"})
    return rows


if __name__ == "__main__":
    for row in run(quick=True):
        print(row)
