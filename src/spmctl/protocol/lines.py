"""Cutting a byte stream into lines, at either end of the link (XON/XOFF taken out on the host).

A line ends at ``\\n``, at ``\\r\\n`` (one terminator) or at a lone ``\\r``; an overlong line is
discarded up to its terminator and reported once. docs/protocol.md, section 10.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Union

from spmctl.protocol.constants import MAX_LINE_BYTES, XOFF, XON

__all__ = ["LineSplitter", "RawLine", "OverlongLine", "FlowByte", "SplitEvent", "split_lines"]

_LF = 0x0A


@dataclass(frozen=True)
class RawLine:
    """A complete line from the stream, terminator removed (bytes, any content)."""

    data: bytes


@dataclass(frozen=True)
class OverlongLine:
    """A line longer than the splitter's limit: its bytes were discarded up to the terminator.

    n_bytes: the discarded line's length (bytes, flow-control bytes not counted); head: its
    first 16 bytes, for the error message.
    """

    n_bytes: int
    head: bytes


@dataclass(frozen=True)
class FlowByte:
    """An XON or XOFF byte taken out of the stream (only when the splitter strips them)."""

    byte: int

    @property
    def xoff(self) -> bool:
        """True for XOFF (pause), False for XON (resume)."""
        return self.byte == XOFF


SplitEvent = Union[RawLine, OverlongLine, FlowByte]

_SPECIAL_WITH_FLOW = re.compile(rb"[\n\r\x11\x13]")
_SPECIAL = re.compile(rb"[\n\r]")
_HEAD_BYTES = 16


class LineSplitter:
    """Cuts a byte stream, read in pieces of any size, into lines; usable at both ends.

    A line ends at ``\\n``, at ``\\r\\n`` (one terminator) or at a lone ``\\r``. A line whose
    content exceeds ``max_line_bytes`` is discarded up to its terminator and reported once as
    :class:`OverlongLine`; its tail is never delivered as a line of its own.

    strip_flow_control: when True (the host reading the device), XON and XOFF bytes are taken
    out wherever they occur, even inside a line or between ``\\r`` and ``\\n``, and reported as
    :class:`FlowByte` events in stream order. When False (the device reading the host) they
    stay in the line, which the parser then rejects as control bytes.
    """

    def __init__(self, *, strip_flow_control: bool, max_line_bytes: int = MAX_LINE_BYTES):
        if isinstance(max_line_bytes, bool) or not isinstance(max_line_bytes, int) \
                or max_line_bytes < 1:
            raise ValueError(f"max_line_bytes must be a positive integer, got {max_line_bytes!r}")
        self.strip_flow_control = bool(strip_flow_control)
        self.max_line_bytes = max_line_bytes
        self._pattern = _SPECIAL_WITH_FLOW if self.strip_flow_control else _SPECIAL
        self._buf = bytearray()
        self._overlong = False
        self._overlong_bytes = 0
        self._head = b""
        self._after_cr = False

    @property
    def pending(self) -> bytes:
        """Bytes of the unterminated line read so far (empty while discarding an overlong one)."""
        return bytes(self._buf)

    def flush(self) -> bytes:
        """Forget the unterminated line (e.g. when the link is lost) and return its bytes."""
        data = bytes(self._buf)
        self._buf.clear()
        self._overlong = False
        self._overlong_bytes = 0
        self._after_cr = False
        return data

    def _append(self, chunk: bytes) -> None:
        if not chunk:
            return
        self._after_cr = False
        if self._overlong:
            self._overlong_bytes += len(chunk)
        elif len(self._buf) + len(chunk) > self.max_line_bytes:
            self._overlong = True
            self._overlong_bytes = len(self._buf) + len(chunk)
            self._head = (bytes(self._buf) + chunk[:_HEAD_BYTES])[:_HEAD_BYTES]
            self._buf.clear()
        else:
            self._buf += chunk

    def _end_line(self, out: list) -> None:
        if self._overlong:
            out.append(OverlongLine(self._overlong_bytes, self._head))
            self._overlong = False
            self._overlong_bytes = 0
        else:
            out.append(RawLine(bytes(self._buf)))
            self._buf.clear()

    def feed(self, data: bytes | bytearray | memoryview) -> list[SplitEvent]:
        """Take the next piece of the stream; return the events it completes, in order."""
        data = bytes(data)
        if data.endswith(b"\n") and not (self._buf or self._overlong or self._after_cr) and \
                len(data) <= self.max_line_bytes + 1 and \
                self._pattern.search(data, 0, len(data) - 1) is None:
            # one whole line and nothing else (what a device prints per tick): the event the
            # loop below makes of it, without its steps
            return [RawLine(data[:-1])]
        out: list[SplitEvent] = []
        pos = 0
        for m in self._pattern.finditer(data):
            j = m.start()
            self._append(data[pos:j])
            pos = j + 1
            b = data[j]
            if b == XON or b == XOFF:
                out.append(FlowByte(b))
            elif b == _LF:
                if self._after_cr:
                    self._after_cr = False  # second half of \r\n
                else:
                    self._end_line(out)
            else:  # CR
                self._end_line(out)
                self._after_cr = True
        self._append(data[pos:])
        return out


def split_lines(data: bytes, *, strip_flow_control: bool,
                max_line_bytes: int = MAX_LINE_BYTES) -> tuple[list[SplitEvent], bytes]:
    """Split a whole buffer at once: the events and the unterminated rest."""
    splitter = LineSplitter(strip_flow_control=strip_flow_control, max_line_bytes=max_line_bytes)
    events = splitter.feed(data)
    return events, splitter.pending
