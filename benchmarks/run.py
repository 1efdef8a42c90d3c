"""Run every benchmark module and write docs/benchmarks.md.

Usage::

    python benchmarks/run.py [--quick] [--out docs/benchmarks.md] [--only NAME ...]

The runner pins numpy/BLAS to one thread (OMP_NUM_THREADS, OPENBLAS_NUM_THREADS,
MKL_NUM_THREADS = 1) before anything imports numpy, so every figure is a one-core figure. It
notes the machine (CPU model, cores, Python and numpy versions, load average, date) at the top
of the report. Results are ratios against baselines measured in the same run (or against quoted
reference figures, which a row says).

Convention for bench modules
----------------------------
Every ``benchmarks/bench_<name>.py`` is picked up (``--only <name>`` runs a subset). A module:

* exposes ``run(quick: bool) -> list[dict]``; ``quick=True`` must finish in well under a minute
  and may use fewer repeats or smaller sizes (the report says it was a quick run);
* may define ``TITLE`` (str, the section heading; default: the first line of its docstring);
  the rest of its docstring is copied under the heading as the method description;
* imports the project as ``spmctl`` and its sibling helpers by bare name (``benchmarks/`` is
  on ``sys.path``); draws every random number from a ``numpy.random.Generator`` with a fixed
  seed; measures its baselines in the same run;
* returns rows, one dict each, with these keys:

  ========== ======== ==================================================================
  key        required meaning
  ========== ======== ==================================================================
  name       yes      what was measured, e.g. ``"batch fpk cold"``
  value      yes      the number (float)
  unit       yes      its unit, e.g. ``"µs"``, ``"poses/s"``, ``"%"``, ``"rad"``
  baseline   no       what it is compared against, with that value, e.g. ``"seed, 4 ms"``
  ratio      no       how many times better than the baseline (> 1 = better), float
  target     no       the goal, as text, e.g. ``">= 50x"``
  met        no       whether the target is met (bool); any False makes the exit status 1
  note       no       anything else worth a line (counts, caveats)
  section    no       rows with the same section form one table, under that caption
  ========== ======== ==================================================================

A module that raises is reported as failed (with the error) and the exit status is 1; the
other modules still run.
"""

from __future__ import annotations

import os
import sys

# Must happen before numpy is imported anywhere: one thread for every BLAS/OpenMP backend.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import datetime as _dt  # noqa: E402
import importlib.util  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402
from pathlib import Path  # noqa: E402

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
REQUIRED_KEYS = ("name", "value", "unit")


def discover(only: list[str] | None = None) -> list[Path]:
    """The bench modules ``benchmarks/bench_*.py``, sorted; ``only`` names pick a subset."""
    found = sorted(HERE.glob("bench_*.py"))
    if only:
        names = {p.stem.removeprefix("bench_"): p for p in found}
        unknown = [n for n in only if n not in names]
        if unknown:
            raise SystemExit(f"unknown bench module(s) {unknown}; available: {sorted(names)}")
        found = [names[n] for n in only]
    return found


def _load(path: Path):
    spec = importlib.util.spec_from_file_location(path.stem, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[path.stem] = module
    spec.loader.exec_module(module)
    return module


def _check_rows(rows, module_name: str) -> list[dict]:
    if not isinstance(rows, list):
        raise TypeError(f"{module_name}.run() must return a list of dicts, got "
                        f"{type(rows).__name__}")
    for i, row in enumerate(rows):
        if not isinstance(row, dict):
            raise TypeError(f"{module_name}: row {i} is a {type(row).__name__}, not a dict")
        missing = [k for k in REQUIRED_KEYS if k not in row]
        if missing:
            raise ValueError(f"{module_name}: row {i} ({row.get('name')!r}) lacks {missing}")
    return rows


def machine_info() -> dict[str, str]:
    """CPU model, cores, Python, numpy and scipy versions, load, date (strings)."""
    import numpy
    import scipy

    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        cpu = platform.processor() or "unknown"
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    try:
        load = ", ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        load = "unknown"
    return {
        "CPU": cpu,
        "cores": f"{os.cpu_count()} logical ({usable} usable by this process)",
        "threads": "numpy/BLAS pinned to 1 (OMP/OPENBLAS/MKL_NUM_THREADS=1)",
        "Python": platform.python_version(),
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
        "OS": f"{platform.system()} {platform.release()}",
        "load average at start (1, 5, 15 min)": load,
        "date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
    }


def _fmt(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "yes" if value else "**no**"
    if isinstance(value, (int, float)):
        v = float(value)
        if not math.isfinite(v):
            return str(v)
        a = abs(v)
        if a >= 1e5:
            return f"{v:,.0f}"
        if a >= 100:
            return f"{v:.0f}"
        if a >= 1:
            return f"{v:.3g}" if a < 10 else f"{v:.1f}"
        if a == 0:
            return "0"
        return f"{v:.3g}"
    return str(value).replace("|", "\\|")


def _ratio(value) -> str:
    if value is None:
        return ""
    v = float(value)
    return f"{v:,.0f}×" if v >= 100 else f"{v:.2f}×" if v < 10 else f"{v:.1f}×"


def render(results: list[tuple[str, str, str, list[dict] | None, str | None, float]],
           info: dict[str, str], quick: bool, command: str) -> str:
    """The Markdown report: machine, then one section per module, one table per row section."""
    out = ["# Benchmarks", "",
           f"Generated by `{command}`"
           + (" (**quick run**: fewer repeats; rerun without `--quick` for the record)."
              if quick else "."),
           "Do not edit by hand: rerun the command. Ratios are how many times better than the "
           "baseline (> 1 is better); times are wall-clock medians over repeats.", "",
           "## Machine", ""]
    out += [f"- {k}: {v}" for k, v in info.items()]
    out += ["", "The machine may be shared with other jobs while this runs: timings are medians "
            "over repeats, and single runs can be noisy.", ""]
    for module, title, description, rows, error, wall in results:
        out += [f"## {title}", "", f"Module `benchmarks/{module}.py`, {wall:.1f} s.", ""]
        if description:
            out += [description, ""]
        if error is not None:
            out += ["**Failed:**", "", "```", error.rstrip(), "```", ""]
            continue
        sections: dict[str, list[dict]] = {}
        for row in rows:
            sections.setdefault(row.get("section") or "", []).append(row)
        for caption, srows in sections.items():
            if caption:
                out += [f"{caption}.", ""]
            out += ["| measure | value | unit | baseline | ratio | target | met | note |",
                    "|---|---:|---|---|---:|---|---|---|"]
            for r in srows:
                out.append("| " + " | ".join([
                    _fmt(r["name"]), _fmt(r["value"]), _fmt(r["unit"]),
                    _fmt(r.get("baseline")), _ratio(r.get("ratio")), _fmt(r.get("target")),
                    _fmt(r.get("met")), _fmt(r.get("note"))]) + " |")
            out.append("")
    return "\n".join(out).rstrip() + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer repeats, for a smoke run")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "benchmarks.md",
                        help="where to write the Markdown report (default docs/benchmarks.md)")
    parser.add_argument("--only", nargs="+", metavar="NAME",
                        help="run only these modules (bench_NAME.py)")
    args = parser.parse_args(argv)

    if str(HERE) not in sys.path:
        sys.path.insert(0, str(HERE))
    info = machine_info()
    results = []
    status = 0
    for path in discover(args.only):
        module = path.stem
        print(f"running {module} ...", flush=True)
        t0 = time.perf_counter()
        rows, error, title, description = None, None, module, ""
        try:
            mod = _load(path)
            doc = (mod.__doc__ or module).strip().splitlines()
            title = getattr(mod, "TITLE", None) or doc[0]
            description = "\n".join(doc[1:]).strip()
            rows = _check_rows(mod.run(args.quick), module)
            if any(r.get("met") is False for r in rows):
                status = 1
        except Exception:  # report the failure and go on with the other modules
            error = traceback.format_exc()
            status = 1
        wall = time.perf_counter() - t0
        results.append((module, title, description, rows, error, wall))
        print(f"  {module}: {'FAILED' if error else f'{len(rows)} rows'} in {wall:.1f} s",
              flush=True)
        for r in rows or []:
            print(f"    {r['name']}: {_fmt(r['value'])} {r['unit']}"
                  + (f"  ({_ratio(r['ratio'])} vs {r.get('baseline')})"
                     if r.get("ratio") is not None else "")
                  + ("" if r.get("met") is None else f"  target {r.get('target')}: "
                     f"{'met' if r['met'] else 'NOT met'}"), flush=True)
        if error:
            print(error, file=sys.stderr)

    cmd = "python benchmarks/run.py" + (" --quick" if args.quick else "")
    if args.only:
        cmd += " --only " + " ".join(args.only)
    out = args.out if args.out.is_absolute() else Path.cwd() / args.out
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(render(results, info, args.quick, cmd), encoding="utf-8")
    print(f"wrote {out}")
    return status


if __name__ == "__main__":
    sys.exit(main())
