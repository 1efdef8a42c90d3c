"""How long must the calibration sweep be? For builds (seeds) of the ``thesis`` twin and sweep
lengths: the calibration session recorded and fitted as the suite does it
(``experiments.calibrate_twin`` with ``duration_s``), then a calibrated closed-loop YPRT session;
prints per (build, length) the CPU seconds of the calibration session with its fit and the
external closed-loop p95 after calibration, then the mean per length. The yield study's
``calibration_duration_s`` is chosen from this (docs/sweep.md).

Usage::

    .venv/bin/python benchmarks/calibration_length.py [--seeds 0,1,2,3,4,5] [--lengths 30,10]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # as the sweep's Dask workers run (one BLAS thread)


def main() -> int:
    from spmctl.experiments import calibrate_twin, run_twin_session

    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", default="0,1,2,3,4,5")
    ap.add_argument("--lengths", default="30,10", help="calibration sweep lengths (s)")
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    lengths = [float(x) for x in args.lengths.split(",")]
    tmp = Path(tempfile.mkdtemp(prefix="spmctl-callen-"))
    got: dict[float, list[tuple[float, float]]] = {L: [] for L in lengths}
    for seed in seeds:
        for L in lengths:
            d = tmp / f"s{seed}_L{L:g}"
            c0 = time.process_time()
            cal = calibrate_twin("thesis", seed, d / "cal", duration_s=L)
            cpu = time.process_time() - c0
            path = cal.save(d / "cal.json")
            out = run_twin_session("thesis", "spmctl+cal", "closed", "YPRT", seed, d / "yprt",
                                   calibration=path)
            p95 = float(out.errors["external-closed"]["geodesic"]["p95"])
            got[L].append((cpu, p95))
            print(json.dumps({"seed": seed, "sweep_s": L, "calibration_cpu_s": round(cpu, 2),
                              "p95_rad": round(p95, 5)}), flush=True)
    print(f"load average {os.getloadavg()[0]:.2f}")
    print("| sweep (s) | builds | calibration CPU s (mean) | p95 after (mean, rad) | worst p95 |")
    print("|---:|---:|---:|---:|---:|")
    for L, rows in got.items():
        cpu = sum(r[0] for r in rows) / len(rows)
        p95 = [r[1] for r in rows]
        print(f"| {L:g} | {len(rows)} | {cpu:.2f} | {sum(p95) / len(p95):.5f} | {max(p95):.5f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
