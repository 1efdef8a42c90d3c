"""Benchmark: realtime factor of the digital twin on a 20 s YPRT trial.

1 kHz physics (truth record), 50 Hz control, IMU at 208 Hz, mocap at 100 Hz. Two drivers:
the open-loop schedule as one chunk (``spmctl simulate``), and one chunk per control tick (what
a closed-loop device emulator does). Run: ``.venv/bin/python benchmarks/bench_twin.py``.
"""

from __future__ import annotations

import time


def _once(preset_name: str, per_tick: bool, seed: int) -> tuple[float, float, float]:
    from spmctl.trajectory import trial
    from spmctl.twin import DigitalTwin, HardwareInterface, open_loop_schedule, run_open_loop

    traj = trial("YPRT")
    wall0, cpu0 = time.perf_counter(), time.process_time()
    twin = DigitalTwin(preset_name, seed=seed)
    if per_tick:
        sched = open_loop_schedule(traj, twin.nominal, twin.settings.stepper)
        twin.enable_motors()
        HardwareInterface.apply_speed_schedule(twin, sched.t_device, sched.steps_per_s,
                                               sched.t_device[-1] + 0.02)
    else:
        run_open_loop(twin, traj)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    sim = twin.true_time_s()
    return sim, wall, cpu


def run(report=None, repeats: int = 5) -> dict:
    """Best-of-``repeats`` realtime factors (simulated s / wall s and / CPU s).

    ``report(name, value, unit)`` is called for each figure when given; returns them as a dict.
    """
    out = {}
    _once("realistic", False, 0)  # warm-up: imports, caches
    for per_tick in (False, True):
        label = "twin_rtf_per_tick" if per_tick else "twin_rtf_open_loop_chunk"
        best_wall = best_cpu = 0.0
        for i in range(repeats if not per_tick else max(1, repeats // 2)):
            sim, wall, cpu = _once("realistic", per_tick, i)
            best_wall = max(best_wall, sim / wall)
            best_cpu = max(best_cpu, sim / max(cpu, 1e-9))
        out[label] = best_wall
        out[label + "_cpu"] = best_cpu
    if report is not None:
        for k, v in out.items():
            report(k, v, "x realtime")
    return out


if __name__ == "__main__":
    import os
    import platform

    res = run()
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
          f"python {platform.python_version()}")
    for k, v in res.items():
        print(f"{k:32s} {v:8.1f} x realtime")
