"""``spmctl cue``: a vehicle recording turned into a trajectory the platform can make."""

from __future__ import annotations

import json
from pathlib import Path

import typer

from spmctl.cli.app import app
from spmctl.cli.common import output_file, output_folder
from spmctl.errors import SpmError
from spmctl.units import STANDARD_GRAVITY


@app.command("cue")
def cue_cmd(
    vehicle: Path | None = typer.Argument(None, help="Drive recording (CSV; forms in "
                                                     "docs/cueing.md)."),
    out: Path = typer.Option(..., "--out", help="Trajectory CSV to write (t, yaw, pitch, roll "
                                                "and rates), as spmctl stream/simulate play."),
    profile_name: str = typer.Option("brake-controller", "--profile",
                                     help="Test object: brake-controller or rider."),
    mode: str = typer.Option("classical", "--mode", help="classical (washout with tilt "
                                                         "coordination) or mpc."),
    profile_file: Path | None = typer.Option(None, "--profile-file",
                                             help="TOML with profile settings over --profile "
                                                  "(unknown keys are errors)."),
    manoeuvre_name: str | None = typer.Option(None, "--manoeuvre",
                                              help="A synthetic manoeuvre instead of a file: "
                                                   "braking-0.5g, braking-0.8g, "
                                                   "braking-0.5g-hold7s, lane-change, turn, "
                                                   "hill-start."),
    report: Path | None = typer.Option(None, "--report", help="Folder for the fidelity figure, "
                                                              "table and JSON (both modes)."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    """Cue a drive recording: classical washout with tilt coordination or an optimisation
    (MPC), within the workspace (arm-gap rule, per-direction tilt limit) and the actuators'
    rate and acceleration limits, checked through the kinematics. Writes the trajectory
    atomically; reports how well the test object's sensed motion matches the vehicle's."""
    from spmctl.cueing import MODES, cue, load_profile, manoeuvre, profile, read_vehicle_csv
    from spmctl.cueing import write_trajectory_csv

    def fail(msg: str):
        typer.echo(f"Error: {msg}", err=True)
        raise typer.Exit(code=2)

    if mode not in MODES:
        fail(f"--mode {mode!r} is not one of {', '.join(MODES)}")
    if (vehicle is None) == (manoeuvre_name is None):
        fail("give a recording file or --manoeuvre (one of them)")
    if vehicle is not None and out.resolve() == vehicle.resolve():
        fail("--out would overwrite the recording")
    if out.exists() and out.is_dir():
        fail(f"--out {out} is a folder; give a file name")
    if report is not None and report.exists() and not report.is_dir():
        fail(f"--report {report} exists and is not a folder")
    output_file(out)
    if report is not None:  # checked before the work: a failed report leaves no trajectory
        with output_folder(report, "--report"):
            pass
    try:
        prof = profile(profile_name)
        if profile_file is not None:
            prof = load_profile(profile_file, prof)
        veh = read_vehicle_csv(vehicle) if vehicle is not None else \
            manoeuvre(manoeuvre_name).vehicle
        res = cue(veh, prof, mode)
        write_trajectory_csv(res.trajectory, out)
        files = []
        if report is not None:
            other = cue(veh, prof, next(m for m in MODES if m != mode))
            files = res.write_report(report, others=(other.fidelity,))
    except SpmError as exc:
        fail(str(exc))
    summary = res.to_dict()
    summary["out"] = str(out)
    summary["report_files"] = [str(f) for f in files]
    if as_json:
        typer.echo(json.dumps(summary))
        return
    from rich.console import Console
    from rich.table import Table

    m = summary["fidelity"]
    g = STANDARD_GRAVITY
    table = Table(title=f"{veh.name}: {mode} cue, profile {prof.name} "
                        f"({len(res.trajectory)} ticks, {res.trajectory.duration:.1f} s)")
    for col in ("axis", "force RMSE (g)", "force corr", "rate RMSE (deg/s)", "rate corr"):
        table.add_column(col, justify="right")
    for ax in "xyz":
        fc, rc = m[f"force_{ax}_corr"], m[f"rate_{ax}_corr"]
        table.add_row(ax, f"{m[f'force_{ax}_rmse_m_s2'] / g:.4f}",
                      "—" if fc is None else f"{fc:.3f}",
                      f"{m[f'rate_{ax}_rmse_rad_s'] * 57.29578:.2f}",
                      "—" if rc is None else f"{rc:.3f}")
    con = Console()
    con.print(table)
    share = ", ".join(f"{k} {v:.0%}" for k, v in m["limit_active_share"].items())
    chk = summary["device_check"]
    con.print(f"horizontal specific-force RMSE {m['force_rmse_g']:.4f} g; limits active: "
              f"{share}; max tilt {summary['max_tilt_deg']:.1f}°, min arm gap "
              f"{chk['min_arm_gap_deg']:.1f}°, max actuator rate "
              f"{chk['max_actuator_rate_rad_s']:.2f} rad/s; {res.realtime_factor:.0f}× real time")
    for note in veh.notes:
        con.print(f"note: {note}")
    con.print(f"trajectory: {out}" + (f"; report: {report}" if report else ""))
