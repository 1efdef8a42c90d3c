"""``spmctl broad``: the estimators on the BROAD recordings (6-D, inclination RMSE)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import typer

from spmctl.cli.app import app
from spmctl.cli.common import fail

METHODS = ("mekf", "vqf", "imufusion", "seed-ekf")


@app.command("broad")
def broad(
    data: Path = typer.Option(None, "--data", help="folder with BROAD .mat trials "
                              "(default ../shared/data/broad)"),
    as_json: bool = typer.Option(False, "--json", help="print the results as JSON"),
    out: Path = typer.Option(None, "--out", help="write broad_inclination.png into this folder"),
) -> None:
    """Inclination RMSE (deg) over the motion phases of each BROAD trial, 6-D (no yaw)."""
    from spmctl.estimation.broad import (
        DEFAULT_DIR,
        BroadFormatError,
        check_frames,
        evaluate_trial,
        find_trials,
        load_trial,
    )
    from spmctl.files import OutputError, check_file_target

    folder = data or DEFAULT_DIR
    if not Path(folder).is_dir():
        raise typer.BadParameter(f"{folder} is not a folder", param_hint="--data")
    paths = find_trials(folder)
    if not paths:
        raise typer.BadParameter(f"no BROAD .mat trials in {folder}", param_hint="--data")
    figure = None
    if out is not None:
        try:
            figure = check_file_target(out / "broad_inclination.png")
        except OutputError as exc:
            raise typer.BadParameter(str(exc), param_hint="--out") from None
    trials, results, table = [], [], {}
    for p in paths:
        try:
            trial = load_trial(p)
        except BroadFormatError as exc:
            fail(str(exc))
        res = evaluate_trial(trial, METHODS)
        frames = check_frames(trial)
        trials.append(trial)
        results.append(res)
        table[trial.name] = {
            "frames": {k: (float(np.degrees(v)) if k != "windows" else v)
                       for k, v in frames.items()},
            **{m: {"inclination_rmse_deg": float(np.degrees(res[m]["inclination_rmse"])),
                   "inclination_p95_deg": float(np.degrees(res[m]["inclination_p95"])),
                   "seconds": res[m]["seconds"]} for m in METHODS},
        }
    if as_json:
        typer.echo(json.dumps(table, indent=2))
    else:
        from rich.console import Console
        from rich.table import Table

        t = Table(title="BROAD, 6-D: inclination RMSE over motion phases (deg)")
        t.add_column("trial")
        for m in METHODS:
            t.add_column(m, justify="right")
        for name, row in table.items():
            best = min(row[m]["inclination_rmse_deg"] for m in ("vqf", "imufusion"))
            cells = [f"{row[m]['inclination_rmse_deg']:.3f}" for m in METHODS]
            t.add_row(name, *cells)
            t.add_row("", f"best baseline {best:.3f}", "", "", "")
        Console().print(t)
        for name, row in table.items():
            f = row["frames"]
            typer.echo(f"{name}: gyro vs opt_quat over {f['windows']} 1-s windows: median "
                       f"discrepancy {f['median_discrepancy']:.3f} deg of "
                       f"{f['median_rotation']:.1f} deg, fitted misalignment "
                       f"{f['misalignment']:.3f} deg")
    if figure is not None:
        from spmctl.estimation.plots import broad_figure

        path = broad_figure(trials, results, figure)
        typer.echo(f"figure: {path}")
