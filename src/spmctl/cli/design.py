"""Design tools: ``spmctl workspace`` and ``spmctl fpk-table``."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from spmctl.cli.app import app
from spmctl.errors import GeometryError
from spmctl.files import OutputError, check_file_target, write_text

_console = Console()
_err = Console(stderr=True)


def _geometry(alpha1_deg: float, alpha2_deg: float, beta_deg: float):
    from spmctl.kinematics.spm import CoaxialSPM

    try:
        return CoaxialSPM.from_degrees(alpha1_deg, alpha2_deg, beta_deg)
    except GeometryError as exc:
        raise typer.BadParameter(str(exc)) from None


def _check_out(path: Path, *suffixes: str) -> None:
    """A file the command can write (checked before any work): not a folder, its folder
    writable, with one of ``suffixes`` when given."""
    if suffixes and path.suffix.lower() not in suffixes:
        raise typer.BadParameter(f"{path}: the file name must end in {', '.join(suffixes)}",
                                 param_hint="--out")
    try:
        check_file_target(path)
    except OutputError as exc:
        raise typer.BadParameter(str(exc), param_hint="--out") from None


Alpha1 = typer.Option(50.0, "--alpha1-deg", help="Proximal link angle alpha1 (deg).")
Alpha2 = typer.Option(75.0, "--alpha2-deg", help="Distal link angle alpha2 (deg).")
Beta = typer.Option(100.0, "--beta-deg", help="Platform joint angle beta (deg).")


@app.command("workspace")
def workspace_cmd(
    alpha1_deg: float = Alpha1,
    alpha2_deg: float = Alpha2,
    beta_deg: float = Beta,
    max_cond: float = typer.Option(10.0, "--max-cond", min=1.0001,
                                   help="Dexterity limit: largest Jacobian condition number."),
    min_gap_deg: float = typer.Option(25.0, "--min-gap-deg", min=0.0, max=119.0,
                                      help="Closest neighbouring actuator arms may come (deg), "
                                           "the seed firmware's safety rule."),
    directions: int = typer.Option(360, "--directions", min=4, max=7200,
                                   help="Number of tilt directions."),
    yaws: int = typer.Option(8, "--yaws", min=1, max=360, help="Number of yaw angles sampled."),
    out: Path = typer.Option(Path("workspace.png"), "--out",
                             help="Polar plot to write (.png, .pdf or .svg)."),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary only."),
) -> None:
    """Reachable tilt in every tilt direction: geometric, dexterity and arm-gap limits."""
    from spmctl.kinematics.workspace import analyse_workspace

    spm = _geometry(alpha1_deg, alpha2_deg, beta_deg)
    if not math.isfinite(max_cond):  # inf would print "Infinity": --json is then not JSON
        raise typer.BadParameter(f"{max_cond} is not a finite number", param_hint="--max-cond")
    _check_out(out, ".png", ".pdf", ".svg")
    result = analyse_workspace(spm, directions=directions, yaws=yaws, max_cond=max_cond,
                               min_gap_deg=min_gap_deg)
    try:
        result.plot(out)
    except OutputError as exc:
        raise typer.BadParameter(str(exc), param_hint="--out") from None
    summary = result.to_dict()
    summary["plot"] = str(out)
    if as_json:
        print(json.dumps(summary, indent=2))
        return
    table = Table(title=f"Tilt limit by direction, {spm!r}")
    for col in ("azimuth (deg)", "geometric (deg)", f"cond ≤ {max_cond:g} (deg)",
                f"arm gap ≥ {min_gap_deg:g}° (deg)"):
        table.add_column(col, justify="right")
    step = max(1, directions // 24)
    for k in range(0, directions, step):
        table.add_row(f"{math.degrees(result.azimuth[k]):.1f}",
                      f"{math.degrees(result.geometric[k]):.2f}",
                      f"{math.degrees(result.dexterity[k]):.2f}",
                      f"{math.degrees(result.separation[k]):.2f}")
    _console.print(table)
    _console.print(
        f"Largest tilt reachable in every direction: geometric "
        f"[bold]{summary['min_tilt_limit_deg']:.2f}°[/], dexterity-limited "
        f"[bold]{summary['min_tilt_limit_dexterity_deg']:.2f}°[/], with the arm-gap rule "
        f"[bold]{summary['min_tilt_limit_separation_deg']:.2f}°[/]. Plot: {out}")


@app.command("fpk-table")
def fpk_table_cmd(
    alpha1_deg: float = Alpha1,
    alpha2_deg: float = Alpha2,
    beta_deg: float = Beta,
    step_deg: float = typer.Option(2.0, "--step-deg", min=0.25, max=90.0,
                                   help="Grid spacing (deg); must divide 360 (0.25 to 90)."),
    out: Path = typer.Option(Path("fpk_table"), "--out",
                             help="Output stem: writes STEM.npz and STEM.h."),
    name: str = typer.Option("spm_yaw_table", "--name", help="C identifier of the array."),
    samples: int = typer.Option(20000, "--samples", min=100,
                                help="Random poses for the interpolation-error report."),
    as_json: bool = typer.Option(False, "--json", help="Print a JSON summary only."),
) -> None:
    """The microcontroller's yaw lookup table over actuators 1, 2 (actuator 0 at its origin)."""
    from spmctl.kinematics.lookup import build_yaw_table

    from spmctl.kinematics.lookup import check_c_identifier

    spm = _geometry(alpha1_deg, alpha2_deg, beta_deg)
    try:
        check_c_identifier(name)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--name") from None
    npz, header = out.with_name(out.name + ".npz"), out.with_name(out.name + ".h")
    if out.suffix.lower() in (".npz", ".h"):
        npz, header = out.with_suffix(".npz"), out.with_suffix(".h")
    for path in (npz, header):
        _check_out(path)
    t0 = time.perf_counter()
    try:
        table = build_yaw_table(spm, step_deg)
    except ValueError as exc:
        raise typer.BadParameter(str(exc), param_hint="--step-deg") from None
    build_s = time.perf_counter() - t0
    err = table.error_against_fpk(spm, samples=samples)
    text = table.c_header(name)
    try:  # both files only once everything is known, each whole
        table.save_npz(npz)
        write_text(header, text)
    except OutputError as exc:
        raise typer.BadParameter(str(exc), param_hint="--out") from None
    summary = {"cells": table.n * table.n, "n": table.n, "step_deg": math.degrees(table.step),
               "origin_deg": math.degrees(table.origin),
               "valid_fraction": table.valid_fraction, "build_seconds": build_s,
               "interpolation_error": err, "npz": str(npz), "header": str(header)}
    if as_json:
        print(json.dumps(summary, indent=2))
        return
    _console.print(
        f"{table.n}×{table.n} cells at {math.degrees(table.step):g}°, "
        f"{100 * table.valid_fraction:.1f}% with a pose, built in {build_s:.2f} s → {npz}, "
        f"{header}")
    if err["max_rad"] is None:
        _console.print(f"No pose of {err['samples']} (tilt ≤ 40°) falls in a cell with four "
                       "poses: the grid is too coarse to interpolate")
        return
    _console.print(
        f"Interpolation error against exact fpk over {err['samples']} poses (tilt ≤ 40°): "
        f"max {err['max_rad']:.2e} rad, p95 {err['p95_rad']:.2e} rad, "
        f"{100 * err['missing_fraction']:.2f}% in cells without a pose")
