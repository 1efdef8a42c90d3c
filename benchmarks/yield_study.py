"""The yield study of the seed's device, timed: ``spmctl sweep examples/thesis_yield.toml``
(200 builds, YPRT, external closed loop, our firmware with and without calibration) on a
LocalCluster of this machine's cores, then its figures copied to ``docs/figures/sweep/``.

Usage::

    .venv/bin/python benchmarks/yield_study.py [--spec SPEC.toml] [--builds N] [--workers N]
                                               [--out DIR] [--figures DIR]

Prints the wall time of the whole command (start-up, cluster, every session, the report;
target: under 10 minutes for 200 builds on this 2-core machine), the CPU seconds per build and
per kind of session (from the sweep's ``timings.csv``), the machine's load average before and
after, its speed before and after (``machine_speed``: CPU seconds of a fixed pure-Python loop,
~1 s on a quiet, fast moment of this machine; the sessions' CPU scales with it), and the report's yield and sensitivity tables. Without ``--builds`` the spec runs as
``examples/thesis_yield.toml`` has it, byte for byte, and its figures replace those in
``docs/figures/sweep/``; ``--builds N`` runs a smaller study from the same spec (the first N
builds: the same devices) and copies figures only where ``--figures`` says.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
YIELD_SPEC = ROOT / "examples" / "thesis_yield.toml"


def machine_speed() -> float:
    """CPU seconds of 10^7 additions in a Python loop: this virtual machine's speed drifts by
    +-20 % within an hour, and a sweep's wall time with it."""
    t0 = time.process_time()
    total = 0
    for i in range(10_000_000):
        total += i
    return time.process_time() - t0


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--spec", type=Path, default=YIELD_SPEC,
                    help="the study (default examples/thesis_yield.toml, the acceptance study; "
                         "examples/geometry.toml gives the geometry figure)")
    ap.add_argument("--builds", type=int, default=None)
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--out", type=Path, default=None,
                    help="sweep folder (default runs/sweep/<the spec's name>)")
    ap.add_argument("--figures", type=Path, default=None,
                    help="copy the report's figures here (default: docs/figures/sweep for "
                         "the full yield study, docs/figures/sweep/<name> for another spec's; "
                         "nowhere for --builds)")
    args = ap.parse_args()
    spec_path = args.spec.resolve()
    text = spec_path.read_text()
    name = tomllib.loads(text).get("name", spec_path.stem)
    args.out = args.out or ROOT / "runs" / "sweep" / name
    if args.figures is None and args.builds is None:
        args.figures = ROOT / "docs" / "figures" / "sweep"
        if spec_path != YIELD_SPEC:
            args.figures = args.figures / name
    if args.builds is not None:
        builds = tomllib.loads(text)["builds"]
        text = text.replace(f"builds = {builds}", f"builds = {args.builds}")
    tmp = Path(tempfile.mkdtemp())
    (tmp / "spec.toml").write_text(text)
    if args.out.exists():
        shutil.rmtree(args.out)
    cmd = [sys.executable, "-m", "spmctl", "sweep", str(tmp / "spec.toml"), "--out",
           str(args.out)]
    if args.workers is not None:
        cmd += ["--workers", str(args.workers)]
    speed0 = machine_speed()
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    rc = subprocess.call(cmd, cwd=ROOT)
    wall = time.perf_counter() - t0
    load1 = os.getloadavg()
    speed1 = machine_speed()
    print(f"wall {wall:.0f} s ({wall / 60:.1f} min), exit {rc}; load average "
          f"{load0[0]:.1f}/{load0[1]:.1f} -> {load1[0]:.1f}/{load1[1]:.1f} (1/5 min); "
          f"machine speed {speed0:.2f} -> {speed1:.2f} s per 10^7 additions")
    report = args.out / "report"
    timings = args.out / "timings.csv"
    if timings.exists():
        import pandas as pd

        t = pd.read_csv(timings)
        builds = args.builds or tomllib.loads(text)["builds"]
        kind = t.key.str.extract(r"-(CAL|spmctl\+cal|spmctl|seed)(?:-|$)")[0]
        per = t.groupby(kind).cpu_s.agg(["count", "mean"])
        print(f"{len(t)} tasks; CPU {t.cpu_s.sum():.0f} s in all, {t.cpu_s.sum() / builds:.1f} s "
              f"per build; per task: " + ", ".join(f"{k} {r['mean']:.1f} s (x{r['count']})"
                                                   for k, r in per.iterrows()))
    if rc == 0:
        if args.figures is not None:
            args.figures.mkdir(parents=True, exist_ok=True)
            for png in report.glob("*.png"):
                shutil.copy(png, args.figures / png.name)
        print((report / "summary.md").read_text())
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
