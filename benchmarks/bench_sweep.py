"""Sweep on Dask: throughput with 2 workers against 1, and the overhead per task.

The same small sweep (the `thesis` preset, `spmctl` firmware, YPRT shortened to `duration_s`,
external closed loop; `builds` builds) runs through ``spmctl.sweep.run_sweep`` on a fresh
``LocalCluster`` of 1 and then of 2 worker processes, with the real results store. The clock
starts once the cluster is up and its workers have imported the session code (cluster start-up
is a once-per-sweep cost) and stops at the last row. Throughput is sessions per wall second;
the overhead per task is the 1-worker wall time less the sum of the sessions' own times (as
the workers measured them), per task, as a share of the mean session time. Both runs must give
the same table. The load average is in the note: with other jobs on the machine the 2-worker
figure is a lower bound.

Run alone: ``.venv/bin/python benchmarks/bench_sweep.py [--quick]``.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from pathlib import Path

TITLE = "Sweep on Dask: throughput and overhead per task"


def _sweep(plan, folder: Path, workers: int):
    import pandas as pd

    from spmctl.sweep import ResultStore, read_results, run_sweep

    marks = {}

    def started(*_):
        marks["t0"] = time.perf_counter()

    def progress(done, res):
        marks["t1"] = time.perf_counter()

    with ResultStore(folder, plan) as store:
        run_sweep(store, workers=workers, on_start=started, progress=progress)
    timings = pd.read_csv(folder / "timings.csv")
    return (marks["t1"] - marks["t0"], float(timings.elapsed_s.sum()), len(timings),
            read_results(folder, plan), float(timings.cpu_s.sum()))


def run(quick: bool = False) -> list[dict]:
    import pandas as pd

    from spmctl.sweep import plan_sweep, spec_from_dict

    builds, duration = (6, 2.0) if quick else (16, 5.0)
    spec = spec_from_dict({"name": "bench", "seed": 11, "builds": builds, "preset": "thesis",
                           "trials": ["YPRT"], "modes": ["external-closed"],
                           "firmwares": ["spmctl"], "duration_s": duration})
    plan = plan_sweep(spec)
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        w1, s1, n1, t1, c1 = _sweep(plan, Path(tmp) / "w1", 1)
        w2, s2, n2, t2, c2 = _sweep(plan, Path(tmp) / "w2", 2)
    pd.testing.assert_frame_equal(t1, t2)
    load1 = os.getloadavg()[0]
    rate1, rate2 = n1 / w1, n2 / w2
    session = s1 / n1
    overhead = (w1 - s1) / n1
    note = (f"{n1} sessions of {duration:g} s YPRT; mean session {session:.2f} s wall / "
            f"{c1 / n1:.2f} s CPU (1 worker), {s2 / n2:.2f} s wall / {c2 / n2:.2f} s CPU "
            f"(2 workers: wall above CPU means the cores were shared); load average "
            f"{load0:.1f} -> {load1:.1f}")
    return [
        {"name": "sessions per second, 1 worker", "value": rate1, "unit": "1/s",
         "note": note, "section": "LocalCluster"},
        {"name": "sessions per second, 2 workers", "value": rate2, "unit": "1/s",
         "baseline": f"1 worker, {rate1:.3f}/s", "ratio": rate2 / rate1, "target": ">= 1.7x",
         "met": rate2 / rate1 >= 1.7, "section": "LocalCluster"},
        {"name": "overhead per task (1 worker)", "value": 100 * overhead / session, "unit": "%",
         "baseline": f"session {session:.2f} s", "target": "< 5 %",
         "met": overhead / session < 0.05,
         "note": f"{1e3 * overhead:.0f} ms per task", "section": "LocalCluster"},
    ]


if __name__ == "__main__":
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    for row in run(quick="--quick" in sys.argv):
        print(row)
