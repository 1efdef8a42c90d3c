"""Digital twin: realtime factor of a 20 s YPRT trial.

1 kHz physics (truth record), 50 Hz control, IMU at 208 Hz, mocap at 100 Hz, `realistic`
preset, twin construction included. Two drivers: the open-loop schedule as one chunk (what
``spmctl simulate`` does) and one chunk per control tick (what a closed-loop device emulator
does). The figure is simulated lab seconds per wall second, best of the repeats; the CPU-time
figure is beside it in the note (the wall clock suffers when the machine is shared).
Run alone: ``.venv/bin/python benchmarks/bench_twin.py``.
"""

from __future__ import annotations

import time

TITLE = "Digital twin: realtime factor"


def _once(preset_name: str, per_tick: bool, seed: int) -> tuple[float, float, float]:
    from spmctl.trajectory import trial
    from spmctl.twin import DigitalTwin, LabView, open_loop_schedule, run_open_loop

    traj = trial("YPRT")
    wall0, cpu0 = time.perf_counter(), time.process_time()
    twin = DigitalTwin(preset_name, seed=seed)
    if per_tick:
        sched = open_loop_schedule(traj, twin.nominal, twin.settings.stepper)
        twin.enable_motors()
        LabView.apply_speed_schedule(twin, sched.t_device, sched.steps_per_s,
                                               sched.t_device[-1] + 0.02)
    else:
        run_open_loop(twin, traj)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    return twin.true_time_s(), wall, cpu


def run(quick: bool = False) -> list[dict]:
    """Rows for benchmarks/run.py: realtime factors of both drivers."""
    _once("realistic", False, 0)  # warm-up: imports, caches
    rows = []
    for per_tick in (False, True):
        repeats = (1 if quick else 2) if per_tick else (2 if quick else 5)
        best_wall = best_cpu = 0.0
        for i in range(repeats):
            sim, wall, cpu = _once("realistic", per_tick, i)
            best_wall = max(best_wall, sim / wall)
            best_cpu = max(best_cpu, sim / max(cpu, 1e-9))
        row = {
            "name": ("20 s YPRT, one chunk per control tick (closed-loop path)" if per_tick
                     else "20 s YPRT, open-loop schedule as one chunk (spmctl simulate)"),
            "value": best_wall,
            "unit": "x realtime",
            "note": f"CPU-time figure {best_cpu:.0f}x; best of {repeats}",
            "section": "twin",
        }
        if not per_tick:
            row["target"] = ">= 100x"
            row["met"] = bool(best_wall >= 100.0)
        rows.append(row)
    return rows


if __name__ == "__main__":
    import os
    import platform

    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs, "
          f"python {platform.python_version()}")
    for r in run():
        print(f"{r['name']:62s} {r['value']:8.1f} {r['unit']}  ({r['note']})")
