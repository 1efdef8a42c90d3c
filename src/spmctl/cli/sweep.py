"""``spmctl sweep``: a Monte Carlo study over built devices on a Dask cluster."""

from __future__ import annotations

import json
import time
from pathlib import Path

import typer
from rich.console import Console

from spmctl.cli.app import app
from spmctl.cli.common import fail, output_file
from spmctl.config import check_workers
from spmctl.errors import ConfigError, SpmError

_err = Console(stderr=True)


@app.command("sweep")
def sweep_cmd(
    spec_path: Path = typer.Argument(..., metavar="SPEC.toml",
                                     help="What varies, over what, how many builds, which "
                                          "trials, modes and firmwares, and the seed."),
    scheduler: str = typer.Option(None, "--scheduler",
                                  help="Run on this Dask cluster (tcp://HOST:8786) instead of "
                                       "a LocalCluster of this machine."),
    workers: int = typer.Option(None, "--workers", min=0,
                                help="LocalCluster worker processes (default: one per core; "
                                     "0 runs in this process without Dask)."),
    out: Path = typer.Option(None, "--out", help="Sweep folder (default runs/sweep/NAME)."),
    resume: bool = typer.Option(False, "--resume",
                                help="Finish the sweep already in --out (same spec)."),
    parquet: bool = typer.Option(False, "--parquet",
                                 help="Also keep the table as OUT/results.parquet (rewritten "
                                      "from the CSV journal at the end, on an interruption and "
                                      "on --resume; needs pyarrow)."),
    as_json: bool = typer.Option(False, "--json", help="Print the report's summary as JSON."),
) -> None:
    """Run every session a sweep spec plans (one twin session per task, each with its own
    seed), write the rows as they arrive (OUT/results.csv), then the report (yield curves,
    sensitivity with confidence intervals, figures) into OUT/report."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from spmctl.host.session import stop_on_signals
    from spmctl.sweep import ResultStore, load_spec, plan_sweep, run_sweep, write_sweep_report

    try:
        check_workers("--workers", workers)
        spec = load_spec(spec_path)
        plan = plan_sweep(spec)
        out = out or Path("runs/sweep") / spec.name
        output_file(out / "results.csv")  # a folder one can write, before any session
        if scheduler is not None and "://" not in scheduler:
            raise ConfigError(f"--scheduler: expected tcp://HOST:PORT, got {scheduler!r}")
        store = ResultStore(out, plan, spec_path.read_text(encoding="utf-8"), resume=resume,
                            parquet=parquet)
    except SpmError as exc:
        fail(str(exc))
    total = len(plan.row_keys)
    t0 = time.perf_counter()
    with store, Progress(TextColumn("{task.description}"), BarColumn(),
                         TextColumn("{task.completed}/{task.total} rows"),
                         TimeElapsedColumn(), console=_err, transient=as_json,
                         refresh_per_second=1) as bar:  # a session takes seconds
        task = bar.add_task("sessions", total=total, completed=len(store.done))

        def started(address, dashboard, n, client, note):
            where = "in this process" if client is None else f"scheduler {address}, {n} workers"
            board = "" if client is None else (
                f"; dashboard {dashboard or 'none'}" + (f" ({note})" if note else ""))
            bar.console.print(f"{spec.name}: {total} rows ({len(store.done)} done) on "
                              f"{where}{board}", markup=False, highlight=False, soft_wrap=True)

        def progress(done, res):
            r = res["rows"][0]
            bar.update(task, completed=done, description=f"b{r['build']:<4} {r['firmware']} "
                                                         f"{r['trial']} {r['status']}")

        with stop_on_signals():  # SIGTERM/SIGHUP too (they killed it without a word)
            try:
                result = run_sweep(store, scheduler=scheduler, workers=workers,
                                   progress=progress, on_start=started)
            except SpmError as exc:
                fail(str(exc))
            except KeyboardInterrupt as exc:
                fail(f"stopped by {getattr(exc, 'signal_name', 'SIGINT')}; the "
                     f"{len(store.done)} rows done so far are in {out / 'results.csv'} "
                     f"(--resume finishes the sweep)", code=1)
        table = store.table()
    wall = time.perf_counter() - t0
    header = (f"{result.written} rows written in {wall:.0f} s on {result.scheduler} "
              f"({result.workers} workers); {result.resumed} were already there; "
              f"{result.failed} sessions failed.")
    summary = write_sweep_report(table, spec, out, header)
    if as_json:
        print(json.dumps(summary, indent=2))
    else:
        _err.print(f"{header} Report: {summary['report']}", markup=False, highlight=False, soft_wrap=True)
