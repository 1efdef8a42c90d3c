"""The device's command FIFO, counted in bytes, with the seed's XON/XOFF watermarks.

Each entry is one command line without its terminator; it occupies ``len(line) + 1`` bytes,
the ``+ 1`` being the ``\\n`` the seed stored with every command. The firmware takes one
command per control tick (:meth:`CommandFifo.pop`), so the FIFO is what turns a bursty serial
link into a steady 50 Hz stream.

Flow control (hysteresis, as in the seed): XOFF is due when the FIFO holds at least
``high_water_bytes`` and no XOFF is in force; XON is due when it falls below
``low_water_bytes`` while an XOFF is in force. :meth:`push`, :meth:`pop` and :meth:`clear`
return the flow byte (if any) that the change made due; the device writes it to the host at
once.

Overflow: a command that would take the FIFO past ``capacity_bytes`` is not stored. ``push``
returns ``accepted=False`` and the ``#E9`` error line the device must print, and the FIFO counts
it in :attr:`CommandFifo.dropped`; nothing is ever lost silently.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from spmctl.config import check_number
from spmctl.errors import ConfigError
from spmctl.protocol import (
    FIFO_CAPACITY_BYTES,
    FIFO_HIGH_WATER_BYTES,
    FIFO_LOW_WATER_BYTES,
    MAX_COMMAND_BYTES,
    XOFF,
    XON,
    ErrorCode,
    ErrorReply,
    fifo_overflow_error,
)

__all__ = ["FifoSettings", "PushResult", "PopResult", "CommandFifo"]

_XON = bytes([XON])
_XOFF = bytes([XOFF])


@dataclass(frozen=True)
class FifoSettings:
    """Sizes of the command FIFO (all in bytes; defaults are the seed's).

    high_water_bytes: XOFF is sent when the FIFO holds at least this much (seed: 512).
    low_water_bytes: XON is sent when it then falls below this (seed: 256).
    capacity_bytes: hard limit; must leave room for one largest command above the XOFF level,
        so that a host that stops at XOFF never loses a command.
    max_command_bytes: largest command, counting its terminator (seed: 128).
    """

    high_water_bytes: int = FIFO_HIGH_WATER_BYTES
    low_water_bytes: int = FIFO_LOW_WATER_BYTES
    capacity_bytes: int = FIFO_CAPACITY_BYTES
    max_command_bytes: int = MAX_COMMAND_BYTES

    def __post_init__(self):
        for name in ("high_water_bytes", "low_water_bytes", "capacity_bytes",
                     "max_command_bytes"):
            check_number("FifoSettings", name, getattr(self, name), unit="bytes", integer=True,
                         minval=2 if name == "max_command_bytes" else 1)
        if not self.low_water_bytes < self.high_water_bytes:
            raise ConfigError(
                f"FifoSettings.low_water_bytes ({self.low_water_bytes}) must be below "
                f"high_water_bytes ({self.high_water_bytes})")
        need = self.high_water_bytes - 1 + self.max_command_bytes
        if self.capacity_bytes < need:
            raise ConfigError(
                f"FifoSettings.capacity_bytes ({self.capacity_bytes}) must be at least "
                f"high_water_bytes - 1 + max_command_bytes = {need}")


@dataclass(frozen=True)
class PushResult:
    """Outcome of :meth:`CommandFifo.push`.

    accepted: the command is stored. flow: bytes to write to the host now (b"" or XOFF).
    error: the error line to print when the command was rejected (too long, FIFO full).
    """

    accepted: bool
    flow: bytes
    error: ErrorReply | None = None


@dataclass(frozen=True)
class PopResult:
    """Outcome of :meth:`CommandFifo.pop`: the next command line (None when the FIFO was empty,
    without terminator), the flow bytes to write now (b"" or XON) and the parsed command pushed
    with the line (None when it was pushed without one)."""

    line: bytes | None
    flow: bytes
    command: object = None


class CommandFifo:
    """Byte-counted FIFO of command lines with XON/XOFF hysteresis.

    >>> fifo = CommandFifo()
    >>> fifo.push(b"MY0P0R0").accepted
    True
    >>> fifo.size_bytes
    8
    """

    def __init__(self, settings: FifoSettings | None = None):
        self.settings = FifoSettings() if settings is None else settings
        if not isinstance(self.settings, FifoSettings):
            raise ConfigError(f"settings must be FifoSettings, got {type(settings).__name__}")
        self._queue: deque[tuple[bytes, object]] = deque()  # (line, its parsed command)
        self._size = 0
        self._halted = False
        self.peak_bytes = 0
        """Largest number of bytes ever held."""
        self.accepted = 0
        """Commands stored so far."""
        self.dropped = 0
        """Commands rejected because the FIFO was full."""
        self.rejected_too_long = 0
        """Commands rejected because they exceeded max_command_bytes."""
        self.xoff_sent = 0
        """XOFF bytes emitted so far."""
        self.xon_sent = 0
        """XON bytes emitted so far."""

    @property
    def size_bytes(self) -> int:
        """Bytes held, each command counted with its terminator."""
        return self._size

    @property
    def free_bytes(self) -> int:
        """Bytes that can still be stored before the hard limit."""
        return self.settings.capacity_bytes - self._size

    @property
    def halted(self) -> bool:
        """True while an XOFF is in force (sent, and no XON since)."""
        return self._halted

    def __len__(self) -> int:
        """Number of commands held."""
        return len(self._queue)

    def _flow(self) -> bytes:
        s = self.settings
        if not self._halted and self._size >= s.high_water_bytes:
            self._halted = True
            self.xoff_sent += 1
            return _XOFF
        if self._halted and self._size < s.low_water_bytes:
            self._halted = False
            self.xon_sent += 1
            return _XON
        return b""

    def push(self, line: bytes, command=None) -> PushResult:
        """Store one command line (bytes, without terminator), with ``command``, the caller's
        parse of that line, if any (kept with it, so that no one parses it again).

        Rejects, with an error line and without storing: a line longer than
        ``max_command_bytes - 1`` (``#E4``), a line that does not fit (``#E9``). Raises
        ``TypeError``/``ValueError`` only for a caller's mistake: not bytes, or a line that still
        holds a ``\\n`` or ``\\r`` (split lines with :class:`spmctl.protocol.LineSplitter`).
        """
        if not isinstance(line, (bytes, bytearray, memoryview)):
            raise TypeError(f"a command line must be bytes, got {type(line).__name__}")
        line = bytes(line)
        if b"\n" in line or b"\r" in line:
            raise ValueError(f"a command line must not contain a terminator: {line[:40]!r}")
        need = len(line) + 1
        if need > self.settings.max_command_bytes:
            self.rejected_too_long += 1
            error = ErrorReply._fit(
                ErrorCode.LINE_TOO_LONG,
                f"command of {need} bytes exceeds {self.settings.max_command_bytes}",
            )
            return PushResult(False, self._flow(), error)
        if need > self.free_bytes:
            self.dropped += 1
            error = fifo_overflow_error(line, self._size, self.settings.capacity_bytes)
            return PushResult(False, self._flow(), error)
        self._queue.append((line, command))
        self._size += need
        self.accepted += 1
        self.peak_bytes = max(self.peak_bytes, self._size)
        return PushResult(True, self._flow(), None)

    def pop(self) -> PopResult:
        """Take the oldest command (one per control tick) and the flow byte now due."""
        if not self._queue:
            return PopResult(None, self._flow())
        line, command = self._queue.popleft()
        self._size -= len(line) + 1
        return PopResult(line, self._flow(), command)

    def peek(self) -> bytes | None:
        """The oldest command without taking it (None when empty)."""
        return self._queue[0][0] if self._queue else None

    def peek_entry(self) -> tuple[bytes, object] | None:
        """The oldest command line and the parsed command pushed with it (or None), without
        taking them (None when empty)."""
        return self._queue[0] if self._queue else None

    def clear(self) -> tuple[int, bytes]:
        """Drop every command (e.g. when the device leaves a trajectory state).

        Returns the number of commands dropped and the flow bytes now due (XON if an XOFF was
        in force), so that the caller can report the discard.
        """
        n = len(self._queue)
        self._queue.clear()
        self._size = 0
        return n, self._flow()
