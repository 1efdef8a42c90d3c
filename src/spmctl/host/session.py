"""One host session against a device: enable, home, go to the start pose, stream, stop safely.

The same code drives a real device over a serial port, the emulated device over its
pseudo-terminal, or the emulated device in-process on a virtual clock: it only sees a ``Link``.

Sequence (the seed's, FACTS.md): E -> H -> wait ``#F`` -> P + first pose -> wait ``#F`` ->
settle 1 s -> C or O -> stream ``M`` lines, pausing on XOFF and resuming on XON -> wait for the
device to use up its FIFO -> I -> D. Whatever happens (end, Ctrl-C, SIGTERM or SIGHUP under
``stop_on_signals``, a timeout, a device error line that stops motion, a lost link, a bug: an
exception is recorded as ``failed`` with its message) the host tries I then D and keeps its
recording.

Clock-rate correction (ours, opt-in): during homing the host asks the device clock (``Q``) a
few times a second and fits device seconds per host second. When the device clock runs fast by
a factor r, it would execute the trajectory r times too fast; the host then sends, for device
tick k, the reference at host time k·dt/r and the rates divided by r, so that the motion in true
time is the reference.
"""

from __future__ import annotations

import contextlib
import logging
import math
import signal
import threading
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from spmctl import protocol as P
from spmctl.config import check_choice, check_number
from spmctl.errors import Interrupted, SessionError
from spmctl.host.link import Link, LinkLost
from spmctl.host.recorder import Recorder
from spmctl.runfolder import write_reference
from spmctl.trajectory import Trajectory
from spmctl.units import TICK_S

_log = logging.getLogger("spmctl.host")

__all__ = ["SessionSettings", "SessionResult", "SessionError", "run_session", "Session",
           "fit_clock_rate", "stop_on_signals", "stop_requested", "STOP_SIGNALS"]


STOP_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP")
                     if hasattr(signal, n))
"""The signals that stop a session the safe way (I, D, outcome recorded)."""

_ARMED = threading.Event()  # a stop signal interrupts the session (cleared while stopping)
_ACTIVE = []  # one entry per stop_on_signals block in force


@contextlib.contextmanager
def stop_on_signals():
    """While the block runs, SIGINT, SIGTERM and SIGHUP raise ``Interrupted`` (once) in the
    main thread: a session inside stops the device (I, D) and records ``interrupted``; a
    signal while it is stopping is recorded but does not cut the stop short (the next one
    after the stop interrupts again, e.g. the rest of a suite). The previous handlers come
    back afterwards. Yields the list of signal names received."""
    received: list[str] = []

    def _handler(signum, frame):  # noqa: ARG001
        received.append(signal.Signals(signum).name)
        if _ARMED.is_set():
            _ARMED.clear()
            raise Interrupted(received[-1])

    if threading.current_thread() is not threading.main_thread():
        yield received
        return
    old = {s: signal.signal(s, _handler) for s in STOP_SIGNALS}
    _ACTIVE.append(received)
    _ARMED.set()
    try:
        yield received
    finally:
        _ACTIVE.pop()
        if not _ACTIVE:
            _ARMED.clear()
        for s, h in old.items():
            signal.signal(s, h)


def stop_requested() -> str | None:
    """The name of the first stop signal received in the innermost ``stop_on_signals`` block
    in force, or None: what a loop over sessions in this process checks between them, since
    the session a signal stopped returns (as ``interrupted``) instead of raising."""
    return _ACTIVE[-1][0] if _ACTIVE and _ACTIVE[-1] else None


@dataclass(frozen=True)
class SessionSettings:
    """How a session runs.

    mode: "closed" (C, closed-loop trajectory) or "open" (O, open-loop trajectory).
    home_timeout_s: longest wait for ``#F`` after H (s).
    move_timeout_s: longest wait for ``#F`` after the move to the start pose (s).
    settle_s: pause at the start pose before the trajectory starts (s); the seed waited 1 s.
    send_rate_hz: most lines sent per second while not paused; the seed sent at twice the
        50 Hz sample rate and let XON/XOFF pace it.
    telemetry_period_ticks: ask the device for a ``#S`` telemetry line every n ticks (our
        extension); None to not ask (a seed device ignores nothing: it answers ``S`` with an
        error, so leave it None there).
    clock_correction: estimate the device clock rate with ``Q`` and stretch the trajectory.
    clock_query_period_s: time between clock queries while homing (s).
    drain_margin_s: extra wait after the FIFO should be empty (s).
    """

    mode: str = "closed"
    home_timeout_s: float = 60.0
    move_timeout_s: float = 30.0
    settle_s: float = 1.0
    send_rate_hz: float = 100.0
    telemetry_period_ticks: int | None = 1
    clock_correction: bool = True
    clock_query_period_s: float = 0.25
    drain_margin_s: float = 0.3

    def __post_init__(self):
        check_choice("SessionSettings", "mode", self.mode, ("closed", "open"))
        for name in ("home_timeout_s", "move_timeout_s", "clock_query_period_s", "settle_s",
                     "drain_margin_s"):
            check_number("SessionSettings", name, getattr(self, name), unit="s",
                         **({"minval": 0} if name in ("settle_s", "drain_margin_s")
                            else {"above": 0}))
        check_number("SessionSettings", "send_rate_hz", self.send_rate_hz, unit="Hz", above=0)


@dataclass
class SessionResult:
    """What happened: ``outcome`` is "completed", "interrupted" (Ctrl-C or a stop signal),
    "timeout", "device-error", "link-lost" or "failed" (an exception; ``message`` holds it);
    counts and flow-control statistics; the fitted clock rate (device s per host s, None when
    not measured); the run folder (a new numbered one when the folder asked for held files)."""

    outcome: str
    run_dir: Path
    lines_sent: int = 0
    trajectory_lines: int = 0
    xoff_count: int = 0
    xon_count: int = 0
    max_fifo_bytes: int = 0
    errors: list[str] = field(default_factory=list)
    clock_rate: float | None = None
    message: str = ""
    t_stream_start: float | None = None
    lost_steps: list[dict] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"outcome": self.outcome, "run_dir": str(self.run_dir),
                "lines_sent": self.lines_sent, "trajectory_lines": self.trajectory_lines,
                "xoff_count": self.xoff_count, "xon_count": self.xon_count,
                "max_fifo_bytes": self.max_fifo_bytes, "errors": self.errors,
                "clock_rate": self.clock_rate, "message": self.message,
                "t_stream_start": self.t_stream_start, "lost_steps": self.lost_steps}


def fit_clock_rate(t_send, t_recv, t_device) -> float | None:
    """Device seconds per host second from clock-query round trips: least squares on the
    round-trip midpoints of the faster half of the replies; None with fewer than 3 replies or
    less than 1 s of span."""
    t_send, t_recv, t_device = (np.asarray(x, dtype=float) for x in (t_send, t_recv, t_device))
    if len(t_device) < 3:
        return None
    # replies that took longest to come back carry the most timing noise: keep the faster half
    rtt = t_recv - t_send
    keep = rtt <= np.median(rtt) + 1e-4
    t_send, t_recv, t_device = t_send[keep], t_recv[keep], t_device[keep]
    mid = 0.5 * (t_send + t_recv)
    if len(mid) < 3 or mid[-1] - mid[0] < 1.0:
        return None
    slope, _ = np.polyfit(mid - mid[0], t_device - t_device[0], 1)
    return float(slope)


class Session:
    """A host session on a link, recording into ``recorder``; see ``run_session``."""

    def __init__(self, link: Link, recorder: Recorder, settings: SessionSettings,
                 progress=None):
        self.link = link
        self.rec = recorder
        self.settings = settings
        self.progress = progress
        self.paused = False
        self.finished = 0  # count of #F seen
        self.stop_error: str | None = None
        self.splitter = P.LineSplitter(strip_flow_control=True, max_line_bytes=P.MAX_REPLY_BYTES)
        self.result = SessionResult("completed", recorder.folder)
        self._clock_sent: dict[int, float] = {}
        self._clock_rows: list[tuple[float, float, float]] = []
        self._telemetry_seen = 0
        self._last_fifo_bytes = -1
        self._next_tag = 1

    # ------------------------------------------------------------------ I/O
    def send(self, command: P.Command) -> None:
        data = P.encode_command(command)
        self.link.write(data)
        self.result.lines_sent += 1
        self.rec.line(self.link.now(), "tx", data.rstrip(b"\n"))

    def pump(self, timeout: float) -> None:
        """Read for up to ``timeout`` s and handle everything that arrived."""
        data = self.link.read(timeout)
        if not data:
            return
        now = self.link.now()
        for event in self.splitter.feed(data):
            if isinstance(event, P.FlowByte):
                self.paused = event.xoff
                if event.xoff:
                    self.result.xoff_count += 1
                else:
                    self.result.xon_count += 1
                self.rec.line(now, "xoff" if event.xoff else "xon", "")
                continue
            if isinstance(event, P.OverlongLine):
                self.rec.line(now, "note", f"overlong line from the device ({event.n_bytes} "
                              f"bytes, starting {event.head!r}) discarded")
                continue
            raw = event.data
            self.rec.line(now, "rx", raw)
            reply = P.parse_reply(raw)
            self._handle(now, reply)

    def _handle(self, now: float, reply) -> None:
        if isinstance(reply, P.Finished):
            self.finished += 1
        elif isinstance(reply, P.Telemetry):
            self.rec.telemetry(now, reply)
            self._telemetry_seen += 1
            self._last_fifo_bytes = reply.fifo_bytes
            self.result.max_fifo_bytes = max(self.result.max_fifo_bytes, reply.fifo_bytes)
        elif isinstance(reply, P.ClockReply):
            sent = self._clock_sent.pop(reply.tag, None)
            if sent is not None:
                self.rec.clock(sent, now, reply.tag, reply.t_device_us * 1e-6)
                self._clock_rows.append((sent, now, reply.t_device_us * 1e-6))
        elif isinstance(reply, P.LostSteps):
            self.rec.lost_steps(now, reply)
            self.result.lost_steps.append({"t_device_s": reply.t_device_us * 1e-6,
                                           "actuator": reply.actuator,
                                           "microsteps": reply.microsteps,
                                           "repaired": reply.repaired})
            _log.warning("device reports %d lost microsteps on actuator %d at t_device = "
                         "%.3f s: %s", reply.microsteps, reply.actuator,
                         reply.t_device_us * 1e-6,
                         "count offset corrected" if reply.repaired else
                         "NOT repaired (not observable); the pose from the counts is off")
        elif isinstance(reply, P.ErrorReply) or P.is_out_of_bounds(reply):
            text = P.format_reply(reply)
            self.result.errors.append(text)
            if P.is_out_of_bounds(reply) or reply.code in (
                    P.ErrorCode.FIFO_OVERFLOW, P.ErrorCode.INVALID_STATE,
                    P.ErrorCode.DRIVE_FAULT):
                self.stop_error = text

    def query_clock(self) -> None:
        tag = self._next_tag
        self._next_tag += 1
        self._clock_sent[tag] = self.link.now()
        self.send(P.ClockQuery(tag))

    def wait_finished(self, count: int, timeout: float, what: str, query_clock: bool) -> None:
        """Wait until ``count`` ``#F`` lines have been seen in total."""
        start = self.link.now()
        next_query = start
        while self.finished < count:
            if self.stop_error:
                raise SessionError(f"device error while {what}: {self.stop_error}")
            now = self.link.now()
            if now - start > timeout:
                raise TimeoutError(f"no #F from the device within {timeout:g} s while {what}")
            if query_clock and now >= next_query:
                self.query_clock()
                next_query = now + self.settings.clock_query_period_s
            self.pump(0.01)

    def wait(self, seconds: float, query_clock: bool = False) -> None:
        end = self.link.now() + seconds
        next_query = self.link.now()
        while end - self.link.now() > 1e-6:
            if query_clock and self.link.now() >= next_query:
                self.query_clock()
                next_query = self.link.now() + self.settings.clock_query_period_s
            self.pump(min(0.01, max(0.0, end - self.link.now())))
            if self.stop_error:
                raise SessionError(f"device error: {self.stop_error}")

    def _drain(self, limit_s: float) -> None:
        start = self.link.now()
        seen = self._telemetry_seen
        while self.link.now() - start < limit_s:
            self.pump(0.01)
            if self.stop_error:
                raise SessionError(f"device error: {self.stop_error}")
            if self._telemetry_seen > seen + 1 and self._last_fifo_bytes == 0:
                self.wait(self.settings.drain_margin_s)
                return

    # ------------------------------------------------------------------ the session
    def stream_lines(self, traj: Trajectory, rate: float) -> list[P.MoveTrajectory]:
        """The trajectory as device-tick lines; with clock rate r (device s per host s) the
        host-time sample of tick k is at k·dt/r and its rates are divided by r."""
        n = int(math.floor(traj.duration * rate / TICK_S + 1e-9)) + 1
        t_host = traj.t[0] + np.arange(n) * TICK_S / rate
        ypr, ypr_rate = traj.at(t_host)
        ypr_rate = ypr_rate / rate
        move = P.MoveTrajectory.of
        return [move(tuple(p), tuple(r)) for p, r in zip(ypr, ypr_rate)]

    def run(self, traj: Trajectory) -> SessionResult:
        s = self.settings
        res = self.result
        try:
            self.send(P.EnableMotors())
            if s.telemetry_period_ticks:
                self.send(P.TelemetryRequest(s.telemetry_period_ticks))
            self.wait(0.1)
            self.send(P.Home())
            self.wait_finished(1, s.home_timeout_s, "homing", query_clock=s.clock_correction)
            self.send(P.EnterPosition())
            self.send(P.MovePosition(tuple(traj.ypr[0])))
            self.wait_finished(2, s.move_timeout_s, "moving to the start pose",
                               query_clock=s.clock_correction)
            self.wait(s.settle_s, query_clock=s.clock_correction)
            rate = 1.0
            if s.clock_correction:
                self.wait(0.05)  # collect the last replies
                rows = np.array(self._clock_rows) if self._clock_rows else np.empty((0, 3))
                fitted = fit_clock_rate(rows[:, 0], rows[:, 1], rows[:, 2]) \
                    if len(rows) else None
                res.clock_rate = fitted
                if fitted is not None:
                    rate = fitted
                    self.rec.line(self.link.now(), "note",
                                  f"device clock rate {fitted:.6f} device s per host s")
            lines = self.stream_lines(traj, rate)
            res.trajectory_lines = len(lines)
            self.send(P.EnterClosedLoop() if s.mode == "closed" else P.EnterOpenLoop())
            res.t_stream_start = self.link.now()
            self.rec.write_meta(t_stream_start=res.t_stream_start, clock_rate=res.clock_rate,
                                trajectory_lines=len(lines))
            period = 1.0 / s.send_rate_hz
            next_send = self.link.now()
            for k, line in enumerate(lines):
                while self.paused or self.link.now() < next_send:
                    if self.stop_error:
                        raise SessionError(f"device error while streaming: {self.stop_error}")
                    self.pump(0.005 if not self.paused else 0.01)
                self.send(line)
                next_send = max(next_send + period, self.link.now() - period)
                if self.progress is not None:
                    self.progress(k + 1, len(lines))
                self.pump(0.0)
                if self.stop_error:
                    raise SessionError(f"device error while streaming: {self.stop_error}")
            # the device uses one line per tick: wait for what is still queued (until the
            # telemetry shows an empty FIFO, when there is telemetry)
            self._drain(TICK_S * 60 + s.drain_margin_s)
        except Interrupted as exc:
            res.outcome, res.message = "interrupted", f"stopped by {exc.signal_name}"
        except KeyboardInterrupt:
            res.outcome, res.message = "interrupted", "stopped by Ctrl-C"
        except TimeoutError as exc:
            res.outcome, res.message = "timeout", str(exc)
        except SessionError as exc:
            res.outcome, res.message = "device-error", str(exc)
        except LinkLost as exc:
            res.outcome, res.message = "link-lost", str(exc)
        except Exception as exc:  # noqa: BLE001 - recorded as failed, the device still stopped
            res.outcome, res.message = "failed", f"{type(exc).__name__}: {exc}"
            self._note("traceback: " + " | ".join(
                traceback.format_exception(exc)[-3:]).replace("\n", " "))
        finally:
            _ARMED.clear()  # a stop signal from now on must not cut the stop short
            try:
                self._stop()
            finally:
                if _ACTIVE:
                    _ARMED.set()
        return res

    def _note(self, text: str) -> None:
        with contextlib.suppress(Exception):  # the recording must survive anything
            self.rec.line(self.link.now(), "note", text)

    def _stop(self) -> None:
        res = self.result
        if res.outcome != "completed":
            self._note(f"{res.outcome}: {res.message}")
        for command in (P.EnterIdle(), P.DisableMotors()):
            try:
                self.send(command)
            except LinkLost as exc:
                if res.outcome == "completed":
                    res.outcome, res.message = "link-lost", str(exc)
                else:
                    res.message += f"; could not stop the device: {exc}"
                break
            except Exception as exc:  # noqa: BLE001 - sent, but not recorded: go on to D
                self._note(f"recording the stop failed: {exc}")
        with contextlib.suppress(Exception):
            self.pump(0.05)
        self.rec.write_meta(outcome=res.outcome, message=res.message,
                            result=res.to_dict())


def run_session(link: Link, traj: Trajectory, run_dir: str | Path,
                settings: SessionSettings | None = None, meta: dict | None = None,
                progress=None) -> SessionResult:
    """Run one session and record it into ``run_dir``; never raises for device trouble."""
    settings = settings or SessionSettings()
    with Recorder(run_dir, meta={**(meta or {}), "trial": traj.name, "mode": settings.mode,
                                 "settings": settings.__dict__}) as rec:
        write_reference(rec.folder, traj)  # the folder recorded into (a fresh one if needed)
        return Session(link, rec, settings, progress).run(traj)
