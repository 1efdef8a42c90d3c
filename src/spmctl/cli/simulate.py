"""``spmctl simulate``: drive the digital twin open loop along a trial and record everything."""

from __future__ import annotations

import json
import time
from pathlib import Path

import typer

from spmctl.cli.app import app
from spmctl.cli.common import discard_folder, fail, fresh_run_folder, hardware_settings
from spmctl.errors import SpmError


@app.command("simulate")
def simulate(
    trial_name: str = typer.Option("YPRT", "--trial", help="Trial from the seed's catalogue."),
    trajectory: Path | None = typer.Option(None, "--trajectory",
                                           help="Custom trajectory CSV (t, yaw, pitch, roll in "
                                                "s, rad; rates optional; one sample per 20 ms "
                                                "tick, e.g. from spmctl cue) instead of "
                                                "--trial."),
    preset_name: str = typer.Option("realistic", "--preset",
                                    help="Hardware preset (ideal, realistic, thesis) or a "
                                         "hardware description file (.toml)."),
    out: Path = typer.Option(..., "--out", help="Folder for the recordings (created)."),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of every random draw."),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
    config: Path | None = typer.Option(None, "--config",
                                       help="TOML settings over the preset (unknown keys are "
                                            "errors)."),
    feedforward: str = typer.Option("midpoint", "--feedforward",
                                    help="Where J(R_ref) w_ref is evaluated in each tick: "
                                         "'midpoint' or 'sample' (the seed's firmware)."),
    start: str = typer.Option("home", "--start", help="'home' (level, as after homing) or "
                                                      "'power_up'."),
) -> None:
    """Open-loop velocity feedforward through the nominal Jacobian on the twin; writes
    truth.csv, steps.csv, imu.csv, mocap.csv (VICON-style), events.csv and summary.json."""
    import numpy as np

    from spmctl.analysis.metrics import error_summary
    from spmctl.files import write_text
    from spmctl.trajectory import TRIALS, from_csv, trial
    from spmctl.twin.driver import CONTROL_RATE_HZ, run_open_loop
    from spmctl.twin.recording import write_recording
    from spmctl.twin.twin import DigitalTwin

    if trajectory is None and trial_name.upper() not in TRIALS:
        raise typer.BadParameter(f"unknown trial {trial_name!r}; choose one of "
                                 f"{', '.join(TRIALS)}", param_hint="--trial")
    if feedforward not in ("midpoint", "sample"):
        raise typer.BadParameter(f"{feedforward!r} is not 'midpoint' or 'sample'",
                                 param_hint="--feedforward")
    if start not in ("home", "power_up"):
        raise typer.BadParameter(f"{start!r} is not 'home' or 'power_up'", param_hint="--start")
    settings = hardware_settings(preset_name, config)
    try:
        traj = from_csv(trajectory) if trajectory is not None else trial(trial_name)
    except SpmError as exc:
        raise typer.BadParameter(str(exc), param_hint="--trajectory") from None
    tick = 1.0 / CONTROL_RATE_HZ
    off = np.flatnonzero(np.abs(np.diff(traj.t) - tick) > 0.01 * tick)
    if trajectory is not None and off.size:  # played one sample per tick, not by its times
        i = int(off[0]) + 1
        raise typer.BadParameter(f"{trajectory}: samples must be {tick * 1e3:g} ms apart (one "
                                 f"per control tick); sample {i} is "
                                 f"{traj.t[i] - traj.t[i - 1]:.6g} s after the one before",
                                 param_hint="--trajectory")
    out = fresh_run_folder(out)
    try:
        wall0 = time.perf_counter()
        cpu0 = time.process_time()
        twin = DigitalTwin(settings, seed=seed, start=start)
        run = run_open_loop(twin, traj, feedforward=feedforward)
        wall = time.perf_counter() - wall0
        cpu = time.process_time() - cpu0
        rec = twin.recording()
        summary = {
            "trial": traj.name,
            "preset": settings.name,
            "seed": seed,
            "feedforward": feedforward,
            "error_rad": error_summary(run.reference_lab, run.true),
            "error_rad_device_time": error_summary(run.schedule.reference, run.true),
            "realtime_factor": twin.true_time_s() / wall,
            "realtime_factor_cpu": twin.true_time_s() / max(cpu, 1e-9),
            "simulated_s": twin.true_time_s(),
            "duration_true_s": run.duration_true_s,
            "wall_s": wall,
            "ticks": int(len(run.t_true)),
            "saturated_commands": int(run.schedule.saturated.sum()),
            "stalls": sum(e.kind == "stall" for e in rec.events),
            "slips": sum(e.kind == "slip" for e in rec.events),
            "lost_microsteps": [int(round(abs(x))) for x in twin.steppers.slip_total],
            "imu_samples": int(len(rec.imu)),
            "mocap_frames": int(len(rec.mocap.frame)),
        }
        files = write_recording(rec, out, settings, seed)
        write_text(out / "summary.json", json.dumps(summary, indent=2))
    except (SpmError, OSError) as exc:
        discard_folder(out)
        fail(str(exc))
    except BaseException:
        discard_folder(out)
        raise
    if as_json:
        typer.echo(json.dumps(summary))
        return
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"{traj.name} open loop on the '{summary['preset']}' twin (seed {seed}): "
                        "|reference - true| in rad, at the ticks' lab times")
    table.add_column("axis")
    for col in ("max", "mean", "p5", "p95"):
        table.add_column(col, justify="right")
    for axis, st in summary["error_rad"].items():
        table.add_row(axis, *(f"{st[c]:.4f}" for c in ("max", "mean", "p5", "p95")))
    con = Console()
    con.print(table)
    con.print(f"realtime factor {summary['realtime_factor']:.0f}x "
              f"({summary['simulated_s']:.2f} s simulated in {wall:.3f} s); "
              f"{summary['stalls']} stalls, {summary['slips']} slips, "
              f"{summary['saturated_commands']} saturated commands")
    con.print(f"recordings: {', '.join(f.name for f in files)}, summary.json in {out}")
