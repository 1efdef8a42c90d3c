"""The emulated device on a pseudo-terminal, in real time.

``serve_pty`` opens a pseudo-terminal, reports the path of its serial end (e.g. ``/dev/pts/7``)
and then runs the emulator against the wall clock: bytes a client writes reach the firmware
when they arrive, the firmware ticks every 20 ms of its own (MCU) clock, and what it prints is
written back. Any serial client can talk to it: ``spmctl stream``/``console``, pyserial's
miniterm, screen, or the seed's own host script.

Output the client does not read is kept up to ``max_backlog`` bytes, then the oldest is dropped
(a USB CDC device does the same when no one has the port open).
"""

from __future__ import annotations

import os
import select
import time
import tty

from spmctl.device.emulator import Emulator

__all__ = ["PtyDevice", "serve_pty"]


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

    def write(self, data: bytes) -> bytes:
        """Write what the pty takes now; return the rest."""
        try:
            n = os.write(self.master, data)
        except (BlockingIOError, InterruptedError):
            return data
        except OSError:
            return b""  # nobody listening: the bytes are gone, as on a real port
        return data[n:]

    def close(self) -> None:
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


def serve_pty(emulator: Emulator, pty: PtyDevice, duration_s: float | None = None,
              max_backlog: int = 65536, should_stop=lambda: False) -> None:
    """Run ``emulator`` in real time behind ``pty`` until ``duration_s`` or ``should_stop()``."""
    t0 = time.monotonic()
    base = emulator.true_time
    backlog = b""
    tick = 0.005
    while not should_stop():
        now = time.monotonic() - t0
        if duration_s is not None and now >= duration_s:
            break
        r, _, _ = select.select([pty.master], [], [], tick)
        # bring the device up to now first, so that what just arrived meets the right clock
        now = time.monotonic() - t0
        lag = base + now - emulator.true_time
        if lag > 0:
            emulator.run_for(lag)
        if r:
            data = pty.read()
            if data:
                emulator.receive(data)
        backlog += emulator.take_output()
        if backlog:
            backlog = pty.write(backlog)
            if len(backlog) > max_backlog:
                backlog = backlog[-max_backlog:]
