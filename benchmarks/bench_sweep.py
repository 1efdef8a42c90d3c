"""Sweep on Dask: throughput with 2 workers against 1, and the overhead per task.

The same small sweep (the `thesis` preset, `spmctl` firmware, YPRT shortened to `duration_s`,
external closed loop; `builds` builds) runs through ``spmctl.sweep.run_sweep`` on a fresh
``LocalCluster`` of 1, 2, 2 and then 1 worker processes (ABBA, so that a drift in the
machine's speed weighs on both counts alike), with the real results store. The clock
starts once the cluster is up and its workers have imported the session code (cluster start-up
is a once-per-sweep cost) and stops at the last row. Throughput is sessions per wall second
over both runs of a count; the overhead per task is the 1-worker wall time less the sum of the sessions' own times (as
the workers measured them), per task, as a share of the mean session time. Every run must give
the same table. The load average is in the note, and the machine's own parallelism (two
pure-Python loops at once against one, before and after): with other jobs on the machine the
2-worker figure is a lower bound.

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


def _spin(n: int) -> float:
    t0 = time.perf_counter()
    s = 0
    for i in range(n):
        s += i
    return time.perf_counter() - t0


def machine_parallelism(n: int = 20_000_000) -> float:
    """What two processes get done against one on this machine now (a pure-Python loop, 1
    then 2 at once): 2.0 on two free cores, less when other jobs share them."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    with ctx.Pool(1) as pool:
        one = pool.apply(_spin, (n,))
    with ctx.Pool(2) as pool:
        two = max(pool.map(_spin, [n, n]))
    return 2 * one / two


def run(quick: bool = False) -> list[dict]:
    import pandas as pd

    from spmctl.sweep import plan_sweep, spec_from_dict

    builds, duration = (6, 2.0) if quick else (16, 5.0)
    spec = spec_from_dict({"name": "bench", "seed": 11, "builds": builds, "preset": "thesis",
                           "trials": ["YPRT"], "modes": ["external-closed"],
                           "firmwares": ["spmctl"], "duration_s": duration})
    plan = plan_sweep(spec)
    load0 = os.getloadavg()[0]
    par0 = machine_parallelism()
    runs = {1: [], 2: []}
    each = []
    with tempfile.TemporaryDirectory() as tmp:
        # ABBA: 1, 2, 2, 1 workers, so that a drift of the machine's speed over the run
        # (another job starting or ending) weighs on both counts alike
        for i, workers in enumerate((1, 2, 2, 1)):
            runs[workers].append(_sweep(plan, Path(tmp) / f"run{i}", workers))
            each.append(f"{workers}w {runs[workers][-1][2] / runs[workers][-1][0]:.3f}/s")
    tables = [r[3] for rs in runs.values() for r in rs]
    for t in tables[1:]:
        pd.testing.assert_frame_equal(tables[0], t)

    def total(rs):
        return tuple(sum(r[k] for r in rs) for k in (0, 1, 2, 4))

    (w1, s1, n1, c1), (w2, s2, n2, c2) = total(runs[1]), total(runs[2])
    load1 = os.getloadavg()[0]
    par1 = machine_parallelism()
    rate1, rate2 = n1 / w1, n2 / w2
    session = s1 / n1
    overhead = (w1 - s1) / n1
    note = (f"{n1 // 2} sessions of {duration:g} s YPRT, twice per worker count (1, 2, 2, 1 "
            f"workers); mean session {session:.2f} s wall / "
            f"{c1 / n1:.2f} s CPU (1 worker), {s2 / n2:.2f} s wall / {c2 / n2:.2f} s CPU "
            f"(2 workers: wall above CPU means the cores were shared); runs in order: "
            f"{', '.join(each)}; load average {load0:.1f} -> {load1:.1f}")
    return [
        {"name": "sessions per second, 1 worker", "value": rate1, "unit": "1/s",
         "note": note, "section": "LocalCluster"},
        {"name": "sessions per second, 2 workers", "value": rate2, "unit": "1/s",
         "baseline": f"1 worker, {rate1:.3f}/s", "ratio": rate2 / rate1, "target": ">= 1.7x",
         "met": rate2 / rate1 >= 1.7, "section": "LocalCluster"},
        {"name": "machine parallelism, 2 processes / 1 (pure-Python loop)",
         "value": min(par0, par1), "unit": "x",
         "note": f"before the sweeps {par0:.2f}, after {par1:.2f}: below ~1.9 the cores were "
                 f"shared with other jobs and the 2-worker figure is not a verdict",
         "section": "LocalCluster"},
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
