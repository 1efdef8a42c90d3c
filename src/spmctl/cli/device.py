"""``spmctl device`` (the emulated device on a pseudo-terminal), ``spmctl stream`` (one host
session against any port) and ``spmctl console`` (an interactive serial terminal)."""

from __future__ import annotations

import json
import signal
import sys
import threading
from datetime import datetime
from pathlib import Path

import typer
from rich.console import Console

from spmctl.cli.app import app
from spmctl.cli.common import fail, fresh_run_folder, hardware_settings
from spmctl.errors import LinkLost, SpmError
from spmctl.protocol import MAX_TELEMETRY_PERIOD_TICKS

_err = Console(stderr=True)


def _firmware(name: str):
    from spmctl.device.variants import VARIANTS

    if name not in VARIANTS:
        raise typer.BadParameter(f"unknown firmware {name!r}; choose one of "
                                 f"{', '.join(VARIANTS)}", param_hint="--firmware")
    return name


@app.command("device")
def device_cmd(
    preset_name: str = typer.Option("realistic", "--preset",
                                    help="Hardware preset of the twin (ideal, realistic, "
                                         "thesis) or a hardware description file (.toml)."),
    firmware: str = typer.Option("spmctl", "--firmware", help="Firmware variant: spmctl or seed."),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of every random draw of the twin."),
    config: Path | None = typer.Option(None, "--config", help="TOML settings over the preset."),
    duration: float | None = typer.Option(None, "--duration", min=0.1,
                                          help="Stop after this many seconds (default: until "
                                               "Ctrl-C or SIGTERM)."),
    out: Path | None = typer.Option(None, "--out",
                                    help="On exit, write the twin's recordings (truth, IMU, "
                                         "VICON-style mocap CSV) into this folder."),
) -> None:
    """Start the emulated device on a pseudo-terminal; the first output line is its path.

    SIGINT, SIGTERM and SIGHUP stop it; with --out, the twin's recordings are then written
    (each file whole) into a new folder, checked before the device starts."""
    from spmctl.device.emulator import make_emulator
    from spmctl.device.pty import PtyDevice, serve_pty

    settings = hardware_settings(preset_name, config)
    _firmware(firmware)
    folder = fresh_run_folder(out) if out is not None else None
    emu = make_emulator(settings, firmware, seed=seed, record=out is not None)
    pty = PtyDevice()
    print(pty.path, flush=True)
    _err.print(f"emulated device ({firmware} firmware on the {settings.name} twin, seed {seed}) "
               f"on {pty.path}; Ctrl-C to stop")
    stop = threading.Event()

    def _on_signal(signum, frame):  # noqa: ARG001
        stop.set()

    old = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM,
                                                      signal.SIGHUP)}
    try:
        def _stall(lag: float) -> None:  # at once: a killed device leaves it said
            _err.print(f"the emulated device fell behind real time by up to {lag * 1e3:.0f} ms "
                       "(this machine is busy)", soft_wrap=True)
            sys.stderr.flush()

        serve_pty(emu, pty, duration_s=duration, should_stop=stop.is_set, on_stall=_stall)
    finally:
        pty.close()
        if folder is not None:
            from spmctl.twin.recording import write_recording

            emu.finish()
            try:
                files = write_recording(emu.twin.recording(), folder, emu.twin.settings, seed)
            except (SpmError, OSError) as exc:
                fail(f"could not write the recordings into {folder}: {exc}")
            _err.print(f"recordings written to {folder} ({len(files)} files)")
        for s, h in old.items():
            signal.signal(s, h)


@app.command("stream")
def stream_cmd(
    port: str = typer.Option(..., "--port", help="Serial device path (/dev/ttyACM0, /dev/pts/7) "
                                                 "or any pyserial URL."),
    trial_name: str = typer.Option("YPRT", "--trial", help="Trial from the seed's catalogue."),
    trajectory: Path | None = typer.Option(None, "--trajectory",
                                           help="Custom trajectory CSV (t, yaw, pitch, roll in "
                                                "s, rad; rates optional) instead of --trial."),
    mode: str = typer.Option("closed", "--mode", help="closed or open."),
    baud: int = typer.Option(115200, "--baud", min=1, help="Baud rate."),
    out: Path | None = typer.Option(None, "--out", help="Run folder (default runs/<time>)."),
    clock_correction: bool = typer.Option(True, "--clock-correction/--no-clock-correction",
                                          help="Estimate the device clock rate (Q queries) and "
                                               "stretch the trajectory to match."),
    telemetry: int = typer.Option(1, "--telemetry", min=0, max=MAX_TELEMETRY_PERIOD_TICKS,
                                  help="Telemetry every N ticks (0: do not ask; a seed device "
                                       "does not know the command)."),
    home_timeout: float = typer.Option(60.0, "--home-timeout", min=0.1, help="s to wait for #F."),
    calibration: Path | None = typer.Option(None, "--calibration",
                                            help="Calibration JSON (spmctl calibrate) for our "
                                                 "firmware's host-side control."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON."),
) -> None:
    """One session: enable, home, go to the start pose, stream at 50 Hz with XON/XOFF, stop.

    The firmware is identified first: the seed's (text protocol, control on the device) or
    ours (frames; estimation and control run here and send step slots ahead). The run folder
    is made before anything is sent; one that holds a recording is never written into (the
    next free RUN-2, RUN-3, ... is used). SIGINT, SIGTERM and SIGHUP stop the device (I, D)
    and record the outcome. Exit code 0: completed; 1: the session did not complete
    (interrupted, timeout, device error, lost link, failed); 2: bad input.
    """
    from rich.progress import Progress

    from spmctl.host.link import open_link
    from spmctl.host.session import SessionSettings, run_session, stop_on_signals
    from spmctl.trajectory import TRIALS, check_trajectory, from_csv, trial
    from spmctl.kinematics.spm import CoaxialSPM
    from spmctl.control import DEVICE_LIMITS

    if mode not in ("closed", "open"):
        raise typer.BadParameter(f"{mode!r} is not 'closed' or 'open'", param_hint="--mode")
    try:
        if trajectory is not None:
            traj = from_csv(trajectory)
        elif trial_name.upper() in TRIALS:
            traj = trial(trial_name)
        else:
            raise typer.BadParameter(f"unknown trial {trial_name!r}; choose one of "
                                     f"{', '.join(TRIALS)}", param_hint="--trial")
        check_trajectory(traj, CoaxialSPM.device(), max_actuator_rate=DEVICE_LIMITS.max_rate)
    except SpmError as exc:
        raise typer.BadParameter(str(exc), param_hint="--trajectory/--trial") from None
    from spmctl.cli.board import hosted_options

    hosted = hosted_options(calibration)  # read before anything opens, whatever the device
    try:
        link = open_link(port, baud)
    except LinkLost as exc:
        fail(str(exc))
    try:  # the run folder before anything is sent (nothing moves without a recording)
        run_dir = fresh_run_folder(out or Path("runs") / datetime.now().strftime("%Y%m%d-%H%M%S"))
    except typer.BadParameter:
        link.close()
        raise
    from spmctl.host.hosted import REALTIME_LEAD_SLOTS, HostedDevice, probe_board

    ident = probe_board(link)
    if ident is not None:  # our firmware: estimation and control run here, on the host
        link = HostedDevice(link, record_dir=run_dir, lead_slots=REALTIME_LEAD_SLOTS, **hosted)
        _err.print(f"spmfw {ident.get('version')} on {port}: control runs on this computer")
    elif calibration is not None:
        _err.print(f"note: --calibration {calibration} is not used: the device on {port} does "
                   "not run our firmware (its control runs on the device)")
    settings = SessionSettings(mode=mode, clock_correction=clock_correction,
                               telemetry_period_ticks=telemetry or None,
                               home_timeout_s=home_timeout)
    with Progress(console=_err, transient=True) as progress:
        task = progress.add_task(f"streaming {traj.name} ({mode} loop)", total=len(traj))

        def _progress(k, n):
            progress.update(task, completed=k, total=n)

        with stop_on_signals():
            res = run_session(link, traj, run_dir, settings,
                              meta={"port": port, "baud": baud}, progress=_progress)
    link.close()
    if as_json:
        print(json.dumps(res.to_dict(), indent=2))
    else:
        colour = "green" if res.outcome == "completed" else "red"
        _err.print(f"[{colour}]{res.outcome}[/] {res.message} — {res.lines_sent} lines sent, "
                   f"XOFF {res.xoff_count}×, FIFO peak {res.max_fifo_bytes} B, "
                   f"clock rate {res.clock_rate}; recording in {res.run_dir}")
    if res.outcome != "completed":
        raise typer.Exit(1)


@app.command("console")
def console_cmd(
    port: str = typer.Option(..., "--port", help="Serial device path or pyserial URL."),
    baud: int = typer.Option(115200, "--baud", min=1, help="Baud rate."),
    log: Path | None = typer.Option(None, "--log", help="Record the session into this folder."),
) -> None:
    """Interactive terminal: type commands (history with the arrow keys), see replies decoded.

    Lines are checked locally with the protocol's parser before they are sent, so a typo is
    reported at once and never reaches the device; ``#F``, error lines and XON/XOFF are shown.
    Ctrl-D or ``quit`` leaves.
    """
    from spmctl.host.console import run_console
    from spmctl.host.link import open_link
    from spmctl.host.recorder import Recorder

    try:
        import readline  # noqa: F401  (arrow-key history for input())

        hist = Path.home() / ".spmctl_history"
        try:
            readline.read_history_file(hist)
        except OSError:
            pass
    except ImportError:  # pragma: no cover - not on every platform
        readline, hist = None, None
    from spmctl.files import OutputError
    from spmctl.host.session import stop_on_signals

    try:
        link = open_link(port, baud)
    except LinkLost as exc:
        fail(str(exc))
    from spmctl.host.hosted import probe_board

    if probe_board(link) is not None:
        from spmctl.cli.board import framed_console

        raw = None
        if log:
            try:
                raw = open(fresh_run_folder(log, "--log") / "link.bin", "xb")
            except typer.BadParameter:
                link.close()
                raise
        try:
            framed_console(link, Console(), raw)
        finally:
            link.close()
            if raw:
                raw.close()
        return
    try:
        rec = Recorder(log, meta={"port": port, "console": True}) if log else None
    except OutputError as exc:
        link.close()
        raise typer.BadParameter(str(exc), param_hint="--log") from None
    try:
        with stop_on_signals():
            run_console(link, input, Console(), rec,
                        banner=f"connected to {port}; type commands (E, H, P, MY100P0R0, ...), "
                               f"'quit' to leave")
    finally:
        link.close()
        if rec:
            rec.close()
        if readline is not None and hist is not None:
            try:
                readline.write_history_file(hist)
            except OSError:
                pass
