"""The emulated device on a pseudo-terminal, in real time.

``serve_pty`` opens a pseudo-terminal, reports the path of its serial end (e.g. ``/dev/pts/7``)
and then runs the emulator against the wall clock: bytes a client writes reach the firmware
when they arrive, the firmware ticks every 20 ms of its own (MCU) clock, and what it prints is
written back. Any serial client can talk to it: ``spmctl stream``/``console``, pyserial's
miniterm, screen, or the seed's own host script.

Nothing the device prints is ever dropped or cut: output waits until the client reads it.
While more than ``max_backlog`` bytes wait, the device stops taking input (back-pressure: the
client's writes block once the terminal's buffer is full, as on a USB CDC port whose host does
not read), so a client that floods the device gets every reply, whole and in order, at the pace
it reads them. Only the periodic telemetry a device sends on its own keeps queueing meanwhile.
"""

from __future__ import annotations

import os
import select
import time
import tty

from spmctl.device.emulator import Emulator

__all__ = ["PtyDevice", "serve_pty", "STALL_S"]

STALL_S = 0.02
"""A lag behind the wall clock beyond this (one slot) is a stall of this process."""


class PtyDevice:
    """A pseudo-terminal pair whose serial end a client opens; the server keeps both ends."""

    def __init__(self):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)
        os.set_blocking(self.master, False)

    def read(self) -> bytes:
        try:
            return os.read(self.master, 65536)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:  # EIO: no client has the port open right now
            return b""

    def write(self, data) -> int:
        """Write what the pty takes now; return the number of bytes written (0 when its buffer
        is full)."""
        try:
            return os.write(self.master, data)
        except OSError:  # full (EAGAIN), interrupted, or no client right now: try again later
            return 0

    def close(self) -> None:
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


def serve_pty(emulator: Emulator, pty: PtyDevice, duration_s: float | None = None,
              max_backlog: int = 65536, should_stop=lambda: False, on_stall=None) -> dict:
    """Run ``emulator`` in real time behind ``pty`` until ``duration_s`` or ``should_stop()``.

    Output is kept until the client reads it; while more than ``max_backlog`` bytes wait, no
    input is taken (back-pressure, see the module docstring). Returns ``{"max_lag_s": ...}``:
    how far the emulated device fell behind the wall clock at worst (this process descheduled
    on a loaded machine; it then catches up, taking what arrived meanwhile spread over the
    catch-up); ``on_stall(lag_s)`` is called each time that worst lag grows past one slot."""
    t0 = time.monotonic()
    base = emulator.true_time
    stats = {"max_lag_s": 0.0}
    backlog = bytearray()
    tick = 0.005
    while not should_stop():
        now = time.monotonic() - t0
        if duration_s is not None and now >= duration_s:
            break
        taking = len(backlog) <= max_backlog
        # not waiting on "writable": a pty reports room it then refuses, and a loop spinning on
        # that would starve the client; unread output is simply retried every turn
        r, _, _ = select.select([pty.master] if taking else [], [], [], tick)
        now = time.monotonic() - t0
        lag = base + now - emulator.true_time
        if lag > max(STALL_S, stats["max_lag_s"]):
            stats["max_lag_s"] = lag
            if on_stall is not None:
                on_stall(lag)
        data = pty.read() if r else b""
        if data and lag > STALL_S:
            # this process was descheduled (a real MCU never is): the bytes came during the
            # stall, at times unknown; the firmware takes them spread evenly over the slots it
            # catches up on (the host sends about one frame a slot), not all at its end
            n = int(lag // STALL_S) + 1
            step = -(-len(data) // n)
            for k in range(n):
                if data[k * step:(k + 1) * step]:
                    emulator.receive(data[k * step:(k + 1) * step])
                emulator.run_for(lag / n)
            data = b""
        elif lag > 0:
            # bring the device up to now first, so that what just arrived meets the right
            # clock (a clock query's reply is stamped within microseconds of its arrival)
            emulator.run_for(lag)
        if data:
            emulator.receive(data)
        backlog += emulator.take_output()
        if backlog:  # at once (an XOFF must not wait for the next turn); 0 bytes when full
            del backlog[:pty.write(backlog)]
    return stats
