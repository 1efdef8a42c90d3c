"""``spmctl calibrate``: identify the as-built geometry from a recorded session against motion
capture (docs/calibration.md)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import typer

from spmctl.cli.app import app
from spmctl.cli.common import fail, output_file


@app.command("calibrate")
def calibrate(
    run: Path = typer.Option(..., "--run", help="Host run folder of the session (telemetry.csv, "
                                                "clock.csv)."),
    mocap: Path = typer.Option(..., "--mocap", help="Motion capture of the same session: VICON "
                                                    "Nexus CSV or a CSV of time and "
                                                    "orientation."),
    out: Path | None = typer.Option(None, "--out", help="Calibration file to write (JSON; "
                                                        "default RUN/calibration.json)."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
    check_run: Path | None = typer.Option(None, "--check-run",
                                          help="Another session's run folder to check the "
                                               "calibration on (held out)."),
    check_mocap: Path | None = typer.Option(None, "--check-mocap",
                                            help="Its motion capture (with --check-run)."),
    alpha1_deg: float = typer.Option(50.0, "--alpha1-deg", help="Nominal alpha1 (deg)."),
    alpha2_deg: float = typer.Option(75.0, "--alpha2-deg", help="Nominal alpha2 (deg)."),
    beta_deg: float = typer.Option(100.0, "--beta-deg", help="Nominal beta (deg)."),
    time_degree: int = typer.Option(2, "--time-degree",
                                    help="Degree of the host -> mocap time polynomial (1-3)."),
    max_pairs: int = typer.Option(1500, "--max-pairs", help="Most telemetry ticks used."),
    link_prior_deg: float = typer.Option(2.0, "--link-prior-deg",
                                         help="1-sigma prior on link angles around nominal "
                                              "(deg)."),
    zero_prior_deg: float = typer.Option(2.0, "--zero-prior-deg",
                                         help="1-sigma prior on actuator zero offsets (deg)."),
    vertical: str = typer.Option("lab", "--vertical",
                                 help="Mocap base vertical: 'lab' (+Z) or 'markers' (plane)."),
    layout: str = typer.Option("median", "--layout",
                               help="Reference marker layout: 'median' or 'first'."),
    center_marker: str = typer.Option("Center", "--center-marker", help="Yaw-zero marker."),
    y_marker: str = typer.Option("+Y", "--y-marker", help="Marker on the platform's +y axis."),
) -> None:
    """Fit per-limb link angles, joint azimuths, actuator zero offsets, the mocap and marker
    frames and the time map to one session; print the geometry against nominal and the
    residual (rad) of the nominal and the calibrated model; write the calibration file."""
    from spmctl.errors import SpmError
    from spmctl.calibration import (
        CalibrationSettings,
        calibrate as fit,
        evaluate,
        read_session,
    )
    from spmctl.kinematics.spm import CoaxialSPM

    if (check_run is None) != (check_mocap is None):
        raise typer.BadParameter("give --check-run and --check-mocap together",
                                 param_hint="--check-run/--check-mocap")
    out = out if out is not None else run / "calibration.json"
    if out.exists() and out.is_dir():
        raise typer.BadParameter(f"{out} is a folder", param_hint="--out")
    inputs = [p for p in (mocap, check_mocap) if p is not None]
    recorded = out.is_file() and (any(out.resolve() == p.resolve() for p in inputs) or (
        out.parent.resolve() in {d.resolve() for d in (run, check_run) if d is not None}
        and (out.suffix.lower() != ".json" or out.name == "meta.json")))
    if recorded:  # a session's recording is never written over
        raise typer.BadParameter(f"{out} would overwrite a recording; name another file",
                                 param_hint="--out")
    if out is not None and run.is_dir():
        output_file(out)  # before the fit, not after it
    try:
        settings = CalibrationSettings(max_pairs=max_pairs, time_degree=time_degree,
                                       link_prior_deg=link_prior_deg,
                                       zero_prior_deg=zero_prior_deg, mocap_vertical=vertical,
                                       mocap_layout=layout, center_marker=center_marker,
                                       plus_y_marker=y_marker)
        nominal = CoaxialSPM.from_degrees(alpha1_deg, alpha2_deg, beta_deg)
    except (SpmError, ValueError) as exc:
        raise typer.BadParameter(str(exc)) from None
    try:
        cal = fit(read_session(run, mocap, settings), nominal, settings)
        cal.save(out)
        check = None
        if check_run is not None:
            check = evaluate(cal, read_session(check_run, check_mocap, settings), settings)
    except (SpmError, ValueError, OSError) as exc:
        fail(str(exc))
    summary = {
        "run": str(run), "mocap": str(mocap), "out": str(out),
        "pairs": cal.fit["pairs"], "residual_rad": cal.fit["residual_rad"],
        "robust_sigma_rad": cal.fit["robust_sigma_rad"],
        "time_map": cal.fit["time_map"], "wall_s": cal.fit["wall_s"],
        "parameters": cal.parameter_table(),
    }
    if check is not None:
        summary["check"] = {"run": str(check_run), "mocap": str(check_mocap), **check}
    if as_json:
        typer.echo(json.dumps(summary))
        return
    from rich.console import Console
    from rich.table import Table

    con = Console()
    table = Table(title="identified geometry (deg)")
    for col in ("parameter", "nominal", "identified", "delta", "1-sigma"):
        table.add_column(col, justify="right" if col != "parameter" else "left")
    for row in summary["parameters"]:
        std = row["std_rad"]
        table.add_row(row["name"], f"{math.degrees(row['nominal_rad']):.4f}",
                      f"{math.degrees(row['value_rad']):.4f}",
                      f"{math.degrees(row['delta_rad']):+.4f}",
                      "-" if std is None else f"{math.degrees(std):.4f}")
    con.print(table)
    res = Table(title=f"residual |log(R_mocap^-1 model)| (rad), {cal.fit['pairs']} ticks")
    for col in ("model", "rms", "p95", "max"):
        res.add_column(col, justify="right" if col != "model" else "left")
    labels = {"nominal_identity": "nominal (as the firmware has it)",
              "nominal_frames": "nominal, frames fitted", "calibrated": "calibrated"}
    for key, label in labels.items():
        st = cal.fit["residual_rad"][key]
        res.add_row(label, f"{st['rms']:.5f}", f"{st['p95']:.5f}", f"{st['max']:.5f}")
    if check is not None:
        for key, label in labels.items():
            st = check[key]
            res.add_row(f"check: {label}", f"{st['rms']:.5f}", f"{st['p95']:.5f}",
                        f"{st['max']:.5f}")
    con.print(res)
    tm = cal.fit["time_map"]
    con.print(f"time map: mocap rate {tm['rate']:.8f} per host s ({tm['rate_ppm']:+.1f} ppm); "
              f"residual sigma {cal.fit['robust_sigma_rad']:.5f} rad; "
              f"{cal.fit['wall_s']:.2f} s")
    con.print(f"calibration: {out}")
