"""The interactive serial console: type commands, see the device's replies decoded.

Lines are checked locally with the protocol's parser before they are sent, so a typo is reported
at once and never reaches the device; ``#F``, error lines and XON/XOFF are shown. A reader
thread prints what the device sends while the caller's ``read_line`` waits for the next line.
Everything sent and received can be recorded into a run folder (``Recorder``).
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from rich.console import Console

from spmctl import protocol as P
from spmctl.errors import LinkLost
from spmctl.host.link import Link
from spmctl.host.recorder import Recorder

__all__ = ["run_console"]


def _show(out: Console, raw: bytes) -> None:
    reply = P.parse_reply(raw)
    text = raw.decode("latin-1")
    if isinstance(reply, P.Finished):
        out.print(f"[green]{text}[/]  movement finished")
    elif isinstance(reply, P.ErrorReply):
        desc = P.ERROR_DESCRIPTIONS.get(reply.code, "")
        out.print(f"[red]{text}[/]  ({desc})")
    elif isinstance(reply, P.BadReply):
        out.print(f"[yellow]{text}[/]  (unreadable: {reply.reason})")
    else:
        out.print(text)


def _reader(link: Link, out: Console, rec: Recorder | None, stop: threading.Event,
            lost: threading.Event) -> None:
    splitter = P.LineSplitter(strip_flow_control=True, max_line_bytes=P.MAX_REPLY_BYTES)
    while not stop.is_set():
        try:
            data = link.read(0.05)
        except LinkLost as exc:
            out.print(f"[red]link lost: {exc}[/]")
            lost.set()
            return
        for ev in splitter.feed(data):
            now = link.now()
            if isinstance(ev, P.FlowByte):
                out.print("[cyan][XOFF][/]" if ev.xoff else "[cyan][XON][/]")
                if rec:
                    rec.line(now, "xoff" if ev.xoff else "xon", "")
            elif isinstance(ev, P.OverlongLine):
                out.print(f"[yellow]overlong line ({ev.n_bytes} bytes) discarded[/]")
            else:
                if rec:
                    rec.line(now, "rx", ev.data)
                _show(out, ev.data)


def run_console(link: Link, read_line: Callable[[], str], out: Console | None = None,
                rec: Recorder | None = None, banner: str = "") -> None:
    """Run the console on ``link`` until ``read_line`` raises EOFError, returns ``quit``/``exit``,
    the user presses Ctrl-C (or a stop signal arrives, ``session.stop_on_signals``: then I and D
    are sent and the outcome recorded), or the link is lost. Closes neither the link nor the
    recorder."""
    out = out or Console()
    stop = threading.Event()
    lost = threading.Event()
    thread = threading.Thread(target=_reader, args=(link, out, rec, stop, lost), daemon=True)
    thread.start()
    if banner:
        out.print(banner)
    try:
        while not lost.is_set():
            try:
                line = read_line()
            except EOFError:
                break
            line = line.strip()
            if line in ("quit", "exit"):
                break
            if not line:
                continue
            cmd = P.parse_command(line)
            if isinstance(cmd, P.ErrorReply):
                out.print(f"[red]not sent:[/] {P.format_reply(cmd)}")
                continue
            try:
                data = P.encode_command(cmd)
                link.write(data)
                if rec:
                    rec.line(link.now(), "tx", data.rstrip(b"\n"))
            except LinkLost as exc:
                out.print(f"[red]link lost: {exc}[/]")
                break
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM/SIGHUP under stop_on_signals
        _leave_stopped(link, rec, getattr(exc, "signal_name", "SIGINT"))
    finally:
        stop.set()
        thread.join(timeout=1.0)


def _leave_stopped(link: Link, rec: Recorder | None, name: str) -> None:
    """Stopped by a signal: send I and D (the device may be moving) and record why."""
    for cmd in (P.EnterIdle(), P.DisableMotors()):
        try:
            data = P.encode_command(cmd)
            link.write(data)
            if rec:
                rec.line(link.now(), "tx", data.rstrip(b"\n"))
        except (LinkLost, OSError):
            break
    if rec:
        rec.line(link.now(), "note", f"console stopped by {name}: sent I, D")
        rec.write_meta(outcome="interrupted", message=f"stopped by {name}")
