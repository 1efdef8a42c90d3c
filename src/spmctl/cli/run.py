"""``spmctl run``: the seed's experiments on the built-in twin, both firmwares, one report."""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import typer
from rich.console import Console

from spmctl.cli.app import app
from spmctl.cli.common import fail, fresh_run_folder, hardware_settings
from spmctl.errors import SpmError

_err = Console(stderr=True)


def _split(text: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in text.split(",") if x.strip())


@app.command("run")
def run_cmd(
    trials: str = typer.Option("YT,YPT,PRT,YPRT,YS,YPS,PRS,YPRS", "--trials",
                               help="Comma-separated trials from the catalogue."),
    modes: str = typer.Option("standalone,external-open,external-closed", "--modes",
                              help="Comma-separated test modes."),
    preset_name: str = typer.Option("thesis", "--preset",
                                    help="Hardware preset of the twin (ideal, realistic, "
                                         "thesis) or a hardware description file (.toml)."),
    firmwares: str = typer.Option("seed,spmctl,spmctl+cal", "--firmware",
                                  help="Comma-separated firmware variants; spmctl+cal is ours "
                                       "with the calibration a first session identifies "
                                       "against motion capture."),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of the built device and its noise."),
    out: Path = typer.Option(Path("runs/suite"), "--out",
                             help="Run folder (one that holds a run is never written into: "
                                  "the next free OUT-2, OUT-3, ... is used)."),
    workers: int = typer.Option(0, "--workers", min=0, help="Processes (0: one per core)."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
    faults: Path = typer.Option(None, "--faults", help="TOML file of faults to inject into "
                                "every trajectory session ([step_loss], [knock]; "
                                "docs/twin.md)."),
) -> None:
    """Run the seed's trials in its three test modes on the twin for both firmwares, through
    the same host -> protocol -> device path as a real session (virtual clock), and write a
    report (Markdown, CSV, PNG) into the run folder."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from spmctl.analysis.suite_report import suite_json, write_suite_report
    from spmctl.experiments import SuiteSettings, plan, run_suite
    from spmctl.host.session import stop_on_signals
    from spmctl.twin.faults import load_faults

    hw = hardware_settings(preset_name)
    try:
        spec = None if faults is None else load_faults(faults)
        settings = SuiteSettings(trials=tuple(t.upper() for t in _split(trials)),
                                 modes=_split(modes), preset=hw, firmwares=_split(firmwares),
                                 seed=seed, workers=workers, out=out, faults=spec)
    except SpmError as exc:
        raise typer.BadParameter(str(exc)) from None
    settings = dataclasses.replace(settings, out=fresh_run_folder(out))
    out = settings.out
    n = len(plan(settings))
    t0 = time.perf_counter()
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed}/"
                  "{task.total}"), TimeElapsedColumn(), console=_err, transient=as_json) as bar:
        task = bar.add_task("sessions", total=n)

        def _progress(done, total, res):
            bar.update(task, completed=done,
                       description=f"{res.firmware} {res.loop:6s} {res.trial:5s} {res.outcome}")

        with stop_on_signals():
            try:
                results = run_suite(settings, progress=_progress)
            except KeyboardInterrupt as exc:
                fail(f"stopped by {getattr(exc, 'signal_name', 'SIGINT')}; the sessions run so "
                     f"far are in {out}", code=1)
    wall = time.perf_counter() - t0
    text = (f"Hardware `{hw.name}`, seed {settings.seed}; {n} sessions in {wall:.0f} s.")
    try:
        report = write_suite_report(results, settings.modes, out, text)
    except (SpmError, OSError) as exc:
        fail(f"could not write the report into {out}: {exc}")
    if as_json:
        print(json.dumps(suite_json(results, settings.modes), indent=2))
    else:
        _err.print(f"{n} sessions in {wall:.1f} s; report: {report}")
