"""``spmctl flash`` (copy the board firmware with mpremote and check it with ``identify``) and
the framed side of ``spmctl console`` / ``spmctl stream`` (our firmware speaks frames)."""

from __future__ import annotations

import shlex
import subprocess
import sys
import threading
from pathlib import Path

import typer
from rich.console import Console

from spmctl.cli.app import app
from spmctl.errors import SpmError

_err = Console(stderr=True)


def mpremote_flash_command(port: str, files: list[Path]) -> list[str]:
    """One mpremote invocation: copy every file to the board's root, then reset it."""
    cmd = [sys.executable, "-m", "mpremote", "connect", port]
    for f in files:
        cmd += ["fs", "cp", str(f), f":{f.name}", "+"]
    return cmd + ["reset"]


@app.command("flash")
def flash_cmd(
    port: str | None = typer.Option(None, "--port", help="The board's serial port "
                                                         "(/dev/ttyACM0)."),
    dry_run: bool = typer.Option(False, "--dry-run", help="Print the files it would copy, one "
                                                          "path per line, and stop."),
    check: bool = typer.Option(True, "--check/--no-check", help="After the copy, reset the "
                                                              "board and check `identify`."),
    baud: int = typer.Option(115200, "--baud", min=1, help="Baud rate for the check."),
) -> None:
    """Copy the MicroPython firmware (package data) to the board with mpremote and check it."""
    from spmctl.device.board_runtime import board_files

    files = board_files()
    missing = [f for f in files if not f.exists()]
    if missing:
        _err.print(f"[red]firmware files missing from the installation: {missing[0]}[/]")
        raise typer.Exit(2)
    if dry_run:
        for f in files:
            print(f)
        return
    if port is None:
        raise typer.BadParameter("give the board's port (or --dry-run)", param_hint="--port")
    cmd = mpremote_flash_command(port, files)
    _err.print(f"copying {len(files)} files to {port} with mpremote")
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired) as exc:
        _err.print(f"[red]mpremote failed: {exc}[/]")
        raise typer.Exit(1) from None
    if proc.returncode != 0:
        last = (proc.stderr or proc.stdout).strip().splitlines()[-1:] or ["no output"]
        _err.print(f"[red]mpremote failed ({proc.returncode}): {last[0]}[/] "
                   f"(command: {shlex.join(cmd[:4])} ...)")
        raise typer.Exit(1)
    if not check:
        return
    from spmctl.host.link import LinkLost, open_link
    from spmctl.host.mcu import McuLink

    try:
        link = open_link(port, baud)
        try:
            ident = McuLink(link).identify(timeout=3.0)
        finally:
            link.close()
    except (LinkLost, ValueError) as exc:
        _err.print(f"[red]copied, but the board does not answer identify: {exc}[/]")
        raise typer.Exit(1) from None
    _err.print(f"[green]spmfw {ident.get('version')}[/] answers on {port}: "
               f"{ident.get('steps_per_rev')} steps/rev x {ident.get('microsteps')} "
               f"microsteps, slot {ident.get('slot_us')} us, IMU {ident.get('imu')} at "
               f"{ident.get('imu_odr_hz')} Hz")


def hosted_options(calibration: Path | None) -> dict:
    """What the host-side control of our firmware needs to know about the build: the nominal
    geometry, the IMU's designed position, and the calibration if one was made."""
    from spmctl.calibration import Calibration
    from spmctl.kinematics.spm import CoaxialSPM
    from spmctl.twin.settings import ImuSettings

    cal = None
    if calibration is not None:
        try:
            cal = Calibration.load(calibration)
        except (SpmError, OSError, ValueError) as exc:
            raise typer.BadParameter(str(exc), param_hint="--calibration") from None
    return {"spm": CoaxialSPM.device(), "lever_arm_m": ImuSettings().lever_arm_m,
            "calibration": cal}


# ------------------------------------------------------------------------ framed console
_HELP = ("commands: identify | clock | enable | disable | estop | ping | "
         "slot <slot> <n0> <n1> <n2> | resend <slot> | quit")


def framed_payload(line: str) -> bytes:
    """A typed console command -> a firmware message; SpmError for one that is not."""
    from spmctl.host import frames as F

    words = line.split()
    name, args = words[0].lower(), words[1:]
    simple = {"enable": F.msg_enable, "disable": F.msg_disable, "estop": F.msg_estop,
              "ping": F.msg_ping}
    try:
        if name in simple and not args:
            return simple[name]()
        if name == "identify" and len(args) <= 1:
            return F.msg_identify(int(args[0]) if args else 0)
        if name == "clock" and len(args) <= 1:
            return F.msg_clock(int(args[0]) if args else 1)
        if name == "resend" and len(args) == 1:
            s = int(args[0])
            if s < 0 or s >= 1 << 32:
                raise ValueError("slot in 0 ... 2^32")
            return F.msg_resend(s)
        if name == "slot" and len(args) == 4:
            s, *n = (int(a) for a in args)
            limit = F.fw_constants()["MAX_STEPS_PER_SLOT"]
            if s < 0 or s >= 1 << 30 or any(abs(x) > limit for x in n):
                raise ValueError(f"slot in 0 ... 2^30, steps within +-{limit}")
            return F.msg_slot(s, n)
    except ValueError as exc:
        raise SpmError(f"bad numbers in {line!r}: {exc}") from None
    raise SpmError(f"not a firmware command: {line!r} ({_HELP})")


def framed_console(link, out: Console, raw_log=None) -> None:
    """Interactive terminal for our firmware: typed commands become frames, every frame that
    arrives is decoded (reports are shown when something in them changes)."""
    from spmctl.host import frames as F
    from spmctl.host.link import LinkLost
    from spmctl.host.mcu import McuLink

    mcu = McuLink(link, silence_s=1e9)
    mcu.raw_log = raw_log
    stop, lost = threading.Event(), threading.Event()
    lock = threading.Lock()
    last = {}

    def _reader() -> None:
        while not stop.is_set():
            try:
                with lock:
                    msgs = mcu.poll(0.02)
            except LinkLost as exc:
                out.print(f"[red]link lost: {exc}[/]")
                lost.set()
                return
            for m in msgs:
                if isinstance(m, F.Report):
                    key = (m.flags & ~0x02, m.fault, m.counts)
                    if last.get("report") == key:
                        continue
                    last["report"] = key
                if isinstance(m, F.Ack):
                    continue
                colour = "red" if isinstance(m, (F.Refused, F.FwError)) or \
                    getattr(m, "fault", 0) else "white"
                out.print(f"[{colour}]{F.describe(mcu.base & 15, m)}[/]")
                if isinstance(m, F.Identity):
                    out.print(m.chunk.decode("ascii", "replace"))
            if mcu.decoder.bad_frames != last.get("bad", 0):
                last["bad"] = mcu.decoder.bad_frames
                out.print(f"[yellow]{last['bad']} bad frame(s) dropped so far[/]")

    thread = threading.Thread(target=_reader, daemon=True)
    thread.start()
    out.print(f"spmfw firmware: framed link. {_HELP}")

    def _send(payload: bytes) -> bool:
        try:
            with lock:
                mcu.send(payload)
            return True
        except LinkLost as exc:
            out.print(f"[red]link lost: {exc}[/]")
            return False
    try:
        for line in _typed_lines(lost):
            try:
                payload = framed_payload(line)
            except SpmError as exc:
                out.print(f"[red]not sent:[/] {exc}")
            else:
                if not _send(payload):
                    break
    except KeyboardInterrupt:
        pass
    finally:
        stop.set()
        thread.join(timeout=1.0)


def _typed_lines(lost: threading.Event):
    """The non-blank lines typed, until EOF, ``quit`` or a lost link."""
    while not lost.is_set():
        try:
            line = input().strip()
        except EOFError:
            return
        if line in ("quit", "exit"):
            return
        if line:
            yield line
