"""The run folder's writer: every line sent and received, with host timestamps, flushed as it
goes, in the format of ``spmctl.runfolder`` (its ``FILES``: serial.csv, telemetry.csv,
clock.csv, events.csv; and meta.json).

Every row is flushed to the operating system at once, so a crash or a pulled cable loses nothing
already received.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

from spmctl.protocol import escape_text
from spmctl.runfolder import FILES, META

__all__ = ["Recorder"]


class Recorder:
    """Writes a run folder; use as a context manager or call ``close``."""

    def __init__(self, folder: str | Path, meta: dict | None = None):
        self.folder = Path(folder)
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OSError(f"cannot create run folder {self.folder}: {exc.strerror}") from None
        self._files = {}
        self._writers = {}
        for name, columns in FILES.items():
            self._open(name.removesuffix(".csv"), list(columns))
        self.meta = dict(meta or {})
        self.write_meta()

    def _open(self, name: str, header: list[str]) -> None:
        fh = open(self.folder / f"{name}.csv", "w", newline="", buffering=1)
        self._files[name] = fh
        self._writers[name] = csv.writer(fh)
        self._writers[name].writerow(header)
        fh.flush()

    def _row(self, name: str, row) -> None:
        self._writers[name].writerow(row)
        self._files[name].flush()

    def line(self, t_host: float, direction: str, text: str | bytes) -> None:
        if isinstance(text, (bytes, bytearray)):
            text = bytes(text).decode("latin-1")
        self._row("serial", [f"{t_host:.6f}", direction, escape_text(text)])

    def telemetry(self, t_host: float, reply) -> None:
        w, x, y, z = reply.quat_wxyz
        self._row("telemetry", [f"{t_host:.6f}", f"{reply.t_device_us * 1e-6:.6f}",
                                int(reply.state), w, x, y, z, *reply.counts, reply.fifo_bytes])

    def clock(self, t_send: float, t_recv: float, tag: int, t_device: float) -> None:
        self._row("clock", [f"{t_send:.6f}", f"{t_recv:.6f}", tag, f"{t_device:.6f}"])

    def lost_steps(self, t_host: float, reply) -> None:
        self._row("events", [f"{t_host:.6f}", f"{reply.t_device_us * 1e-6:.6f}", "lost_steps",
                             reply.actuator, reply.microsteps, int(reply.repaired)])

    def write_meta(self, **updates) -> None:
        self.meta.update(updates)
        tmp = self.folder / f"{META}.tmp"
        tmp.write_text(json.dumps(self.meta, indent=2, default=str))
        tmp.replace(self.folder / META)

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
