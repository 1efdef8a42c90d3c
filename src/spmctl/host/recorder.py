"""The run folder's writer: every line sent and received, with host timestamps, flushed as it
goes, in the format of ``spmctl.runfolder`` (its ``FILES``: serial.csv, telemetry.csv,
clock.csv, events.csv; and meta.json).

Every row is flushed to the operating system at once, so a crash or a pulled cable loses nothing
already received. A run folder is never reused: ``Recorder(folder)`` records into ``folder``
when it does not exist or holds no session recording (``RECORDING_FILES``; e.g. only a hosted
device's link log), otherwise into the next free ``folder-2``, ``folder-3``, ...
(``files.fresh_folder``; ``Recorder.folder`` says which), and it creates its files exclusively,
so an earlier recording is never truncated. ``meta.json`` is replaced whole at every update.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from spmctl.files import check_folder, fresh_folder, write_all, write_text
from spmctl.protocol import escape_text
from spmctl.runfolder import FILES, META, REFERENCE

__all__ = ["Recorder"]


_PLAIN_DIRECTIONS = frozenset(("tx", "rx", "note", "xon", "xoff"))
"""The directions ``Session`` writes: words that need no quotes in a csv field."""

_PLAIN_BYTES = re.compile(rb'[ !#-\[\]-~]*')
"""Printable ASCII but a backslash and a double quote: text that ``escape_text`` leaves as it
is and ``csv_field`` quotes only when it holds a comma."""

RECORDING_FILES = (*FILES, META, REFERENCE[0])
"""A folder holding any of these holds a session's recording: it is never written into."""


def _folder_for(folder: Path) -> Path:
    """``folder`` when it is a folder without a session's recording (e.g. one reserved with
    ``fresh_folder`` that a hosted device already writes its link log into), otherwise a
    fresh one (``fresh_folder``)."""
    if folder.is_dir() and not any((folder / n).exists() for n in RECORDING_FILES):
        return fresh_folder(folder) if not any(folder.iterdir()) else check_folder(folder)
    return fresh_folder(folder)


def csv_field(text: str) -> str:
    """One field as ``csv.writer`` writes it: quoted, its quotes doubled, when it holds a comma,
    a quote or a line break."""
    if "," in text or '"' in text or "\r" in text or "\n" in text:
        return '"' + text.replace('"', '""') + '"'
    return text


def csv_row(fields) -> str:
    """One row as ``csv.writer`` writes it (excel dialect: commas, a field quoted when it holds
    a comma, a quote or a line break, quotes doubled, None empty, "\\r\\n" at the end)."""
    out = [csv_field("" if v is None else v if type(v) is str else str(v)) for v in fields]
    if len(out) == 1 and not out[0]:
        out[0] = '""'  # a lone empty field is written quoted (else the row would read empty)
    return ",".join(out) + "\r\n"


class Recorder:
    """Writes a run folder; use as a context manager or call ``close``.

    ``folder`` is the folder asked for; ``self.folder`` the one recorded into (a new numbered
    one when ``folder`` already holds files). Raises ``files.OutputError`` when it cannot be
    created or written.
    """

    def __init__(self, folder: str | Path, meta: dict | None = None):
        self.requested = Path(folder)
        self.folder = _folder_for(self.requested)
        self._files = {}
        for name, columns in FILES.items():
            self._open(name.removesuffix(".csv"), list(columns))
        self.meta = dict(meta or {})
        self.write_meta()

    def _open(self, name: str, header: list[str]) -> None:
        # unbuffered: each row goes to the operating system in the one write that makes it
        fh = open(self.folder / f"{name}.csv", "xb", buffering=0)
        self._files[name] = fh
        self._row(name, header)

    def _row(self, name: str, row) -> None:
        self._write(name, csv_row(row).encode("utf-8"))

    def _write(self, name: str, data: bytes) -> None:
        write_all(self._files[name], data)

    def line(self, t_host: float, direction: str, text: str | bytes) -> None:
        if type(text) is bytes and direction in _PLAIN_DIRECTIONS and \
                _PLAIN_BYTES.fullmatch(text):
            # printable ASCII without a backslash or a quote (what the link carries): its own
            # escape, quoted only for its commas; the row below, without decoding
            field = b'"' + text + b'"' if b"," in text else text
            self._write("serial", b"%.6f,%s,%s\r\n" % (t_host, direction.encode(), field))
            return
        if isinstance(text, (bytes, bytearray)):
            text = bytes(text).decode("latin-1")
        text = escape_text(text)
        if direction in _PLAIN_DIRECTIONS:  # csv_row of the three fields, in one go: the
            # time and the direction need no quotes
            self._write("serial", f"{t_host:.6f},{direction},{csv_field(text)}\r\n".encode())
        else:
            self._row("serial", [f"{t_host:.6f}", direction, text])

    def telemetry(self, t_host: float, reply) -> None:
        w, x, y, z = reply.quat_wxyz
        n0, n1, n2 = reply.counts
        # csv_row's text of these numbers (str of each: nothing to quote; a float's str is its
        # repr, %r in bytes), in one format, as bytes
        self._write("telemetry", b"%.6f,%.6f,%d,%r,%r,%r,%r,%d,%d,%d,%d\r\n" % (
            t_host, reply.t_device_us * 1e-6, reply.state, w, x, y, z, n0, n1, n2,
            reply.fifo_bytes))

    def clock(self, t_send: float, t_recv: float, tag: int, t_device: float) -> None:
        self._row("clock", [f"{t_send:.6f}", f"{t_recv:.6f}", tag, f"{t_device:.6f}"])

    def lost_steps(self, t_host: float, reply) -> None:
        self._row("events", [f"{t_host:.6f}", f"{reply.t_device_us * 1e-6:.6f}", "lost_steps",
                             reply.actuator, reply.microsteps, int(reply.repaired)])

    def write_meta(self, **updates) -> None:
        self.meta.update(updates)
        # no fsync: this runs inside a live session, which must not wait on the disk
        write_text(self.folder / META, json.dumps(self.meta, indent=2, default=str),
                   fsync=False)

    def close(self) -> None:
        for fh in self._files.values():
            try:
                fh.close()
            except OSError:
                pass

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
