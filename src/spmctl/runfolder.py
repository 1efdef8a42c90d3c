"""The host run folder's format: one schema, the reference's writer, the one reader.

Files (``FILES``: name -> columns):

* ``serial.csv``: ``t_host,dir,text``, one row per line or flow-control byte; ``dir`` is ``tx``
  (host to device), ``rx`` (device to host), ``xon``/``xoff`` or ``note`` (a host event);
  text escaped to printable ASCII;
* ``telemetry.csv``: ``t_host`` s, ``t_device`` s on the MCU clock, state, quaternion w, x, y, z
  (the device's own estimate), step counts, FIFO bytes, for every ``#S`` line;
* ``clock.csv``: ``t_host_send,t_host_recv,tag,t_device`` (s) for every ``#Q`` reply;
* ``events.csv``: ``t_host,t_device`` (s), ``kind``, ``actuator``, ``microsteps``,
  ``repaired`` (0/1) for every device event (``#W``: kind ``lost_steps``);
* ``reference.csv``: the trajectory as streamed, ``t,yaw,pitch,roll,yaw_rate,pitch_rate,
  roll_rate`` (s, rad, rad/s, on the trajectory's own time base);
* ``meta.json``: what the session was (port, trial, mode, start time, outcome, the host's
  clock-rate estimate).

``spmctl.host.recorder.Recorder`` writes the CSV files and the meta row by row with these
headers (``write_reference`` writes the reference); ``read_run_folder`` reads them all back.
Only ``reference.csv`` is required by the reader.

The twin's sessions (``spmctl.experiments``) add the device's own view under ``device/``
(``DEVICE_FILES``): ``lost_steps.json``, every loss the lost-step watch concluded
(``spmctl.estimation.loststeps.LostStepEvent.to_dict``), and, with a calibration,
``estimation.csv``, the fused filter's innovations per IMU sample (``ESTIMATION``: device
time s; accelerometer innovation m/s^2 and its status; pose innovation rad, NaN except on a
tick's last sample, its NIS and status).
"""

from __future__ import annotations

import csv
import io
import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.errors import RunFolderError, TrajectoryError
from spmctl.files import atomic_write, float_rows
from spmctl.trajectory import TRIALS, Trajectory, from_csv, trial

__all__ = ["FILES", "META", "REFERENCE", "ESTIMATION", "LOST_STEPS", "DEVICE_FILES", "RunFolderError", "TelemetryTable", "RunFolder",
           "check_run_folder", "read_run_folder", "read_telemetry", "read_clock", "read_serial",
           "load_reference", "write_reference", "write_estimation"]

FILES: dict[str, tuple[str, ...]] = {
    "serial.csv": ("t_host", "dir", "text"),
    "telemetry.csv": ("t_host", "t_device", "state", "qw", "qx", "qy", "qz", "n0", "n1", "n2",
                      "fifo"),
    "clock.csv": ("t_host_send", "t_host_recv", "tag", "t_device"),
    "events.csv": ("t_host", "t_device", "kind", "actuator", "microsteps", "repaired"),
}
"""The CSV files the recorder writes row by row, with their columns."""
REFERENCE = ("reference.csv", ("t", "yaw", "pitch", "roll", "yaw_rate", "pitch_rate",
                               "roll_rate"))
"""The reference trajectory's file and columns."""
META = "meta.json"
ESTIMATION = ("device/estimation.csv", ("t_device", "accel_innov_x", "accel_innov_y",
                                        "accel_innov_z", "accel_status", "pose_innov_x",
                                        "pose_innov_y", "pose_innov_z", "pose_nis",
                                        "pose_status"))
"""The device's fused-filter innovations (twin sessions with a calibration)."""
LOST_STEPS = "device/lost_steps.json"
"""The device's own lost-step detections (twin sessions)."""
DEVICE_FILES = (ESTIMATION[0], LOST_STEPS)


@dataclass(frozen=True)
class TelemetryTable:
    """The device's ``#S`` lines: t_host (N,) s; t_device (N,) s, MCU clock; state (N,) int;
    rotation (N) the device's estimate, platform -> base; counts (N, 3) step counts; fifo (N,)
    bytes queued."""

    t_host: np.ndarray
    t_device: np.ndarray
    state: np.ndarray
    rotation: Rotation | None
    counts: np.ndarray
    fifo: np.ndarray

    def __len__(self) -> int:
        return len(self.t_host)


@dataclass(frozen=True)
class RunFolder:
    """A host run folder: path, meta (dict), reference (Trajectory), telemetry, clock (dict of
    arrays ``t_host_send``, ``t_host_recv``, ``tag``, ``t_device``, s), serial (the lines)."""

    path: Path
    meta: dict
    reference: Trajectory
    telemetry: TelemetryTable
    clock: dict = field(default_factory=dict)
    serial: dict = field(default_factory=dict)
    """``t_host`` (N,) s, ``dir`` and ``text`` (lists of N strings)."""


def _plain_table(text: str, columns: list[str]) -> dict[str, np.ndarray] | None:
    """``_read_table`` of a plain file in whole arrays (the same ``float`` of each cell): no
    quotes, one line end, every row as wide as the others and a number in every cell. None for
    anything else (the row-by-row reading then reads it and names any fault)."""
    if '"' in text:
        return None
    text = text.replace("\r\n", "\n")
    if "\r" in text:
        return None
    lines = text.split("\n")
    if lines and not lines[-1]:
        lines.pop()
    if not lines:
        return None
    head = [h.strip() for h in lines[0].split(",")]
    if any(c not in head for c in columns):
        return None
    rows = lines[1:]
    widths = {row.count(",") for row in rows}
    if len(widths) > 1 or (widths and next(iter(widths)) + 1 < len(head)):
        return None
    data = float_rows(rows, next(iter(widths)) + 1) if rows else np.empty((0, len(head)))
    if data is None:  # a blank row, an empty cell, a word
        return None
    return {c: data[:, head.index(c)].copy() for c in columns}


def _read_table(path: Path, columns: list[str]) -> dict[str, np.ndarray]:
    out: dict[str, list[float]] = {c: [] for c in columns}
    if not path.exists():
        return {c: np.empty(0) for c in columns}
    try:
        with path.open(newline="", encoding="utf-8-sig") as fh:
            text = fh.read()
    except OSError as exc:
        raise RunFolderError(f"cannot read {path}: {exc.strerror}") from None
    plain = _plain_table(text, columns)
    if plain is not None:
        return plain
    rows = list(csv.reader(io.StringIO(text, newline="")))
    if not rows:
        return {c: np.empty(0) for c in columns}
    head = [h.strip() for h in rows[0]]
    missing = [c for c in columns if c not in head]
    if missing:
        raise RunFolderError(f"{path}, line 1: missing column(s) {', '.join(missing)}")
    idx = [head.index(c) for c in columns]
    for n, row in enumerate(rows[1:], start=2):
        if not any(cell.strip() for cell in row):
            continue
        try:
            vals = [float(row[i]) for i in idx]
        except (ValueError, IndexError):
            raise RunFolderError(f"{path}, line {n}: not a row of numbers: {row!r}") from None
        for c, v in zip(columns, vals):
            out[c].append(v)
    return {c: np.asarray(v, dtype=float) for c, v in out.items()}


def check_run_folder(path: str | Path) -> Path:
    """``path`` as a Path if it is a host run folder (a folder with ``reference.csv``); else
    ``RunFolderError``. Reads nothing."""
    path = Path(path)
    if not path.is_dir():
        raise RunFolderError(f"{path} is not a folder")
    if not (path / REFERENCE[0]).exists():
        raise RunFolderError(f"{path} has no reference.csv: not a host run folder")
    return path


def read_telemetry(path: str | Path) -> TelemetryTable:
    """The ``telemetry.csv`` of the run folder ``path`` (empty if it has none)."""
    path = Path(path)
    tel = _read_table(path / "telemetry.csv", list(FILES["telemetry.csv"]))
    rot = None
    if len(tel["t_host"]):
        q = np.column_stack([tel["qx"], tel["qy"], tel["qz"], tel["qw"]])
        norm = np.linalg.norm(q, axis=1)
        bad = np.flatnonzero(norm < 1e-6)
        if bad.size:
            raise RunFolderError(f"{path / 'telemetry.csv'}: zero quaternion in data row "
                                 f"{bad[0] + 1}")
        rot = Rotation.from_quat(q / norm[:, None])
    return TelemetryTable(
        tel["t_host"], tel["t_device"], tel["state"].astype(np.int64), rot,
        np.column_stack([tel["n0"], tel["n1"], tel["n2"]]).astype(np.int64),
        tel["fifo"].astype(np.int64))


def read_clock(path: str | Path) -> dict[str, np.ndarray]:
    """The ``clock.csv`` of the run folder ``path``: its columns as arrays (empty if none)."""
    return _read_table(Path(path) / "clock.csv", list(FILES["clock.csv"]))


def read_serial(path: str | Path) -> dict:
    """The ``serial.csv`` of the run folder ``path``: ``t_host`` (N,) s, ``dir`` and ``text``
    (lists of N strings)."""
    return _read_serial(Path(path) / "serial.csv")


def read_run_folder(path: str | Path) -> RunFolder:
    """Read a run folder; raises ``RunFolderError`` naming the file (and line) at fault. (An
    analysis that needs only some of its files reads them alone: ``read_telemetry``,
    ``read_clock``, ``read_serial``.)"""
    path = check_run_folder(path)
    meta: dict = {}
    meta_path = path / META
    if meta_path.exists():
        try:
            meta = json.loads(meta_path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as exc:
            raise RunFolderError(f"{meta_path}: not readable JSON ({exc})") from None
        if not isinstance(meta, dict):
            raise RunFolderError(f"{meta_path}: expected a JSON object")
    try:
        ref = from_csv(path / REFERENCE[0])
    except TrajectoryError as exc:
        raise RunFolderError(str(exc)) from None
    name = str(meta.get("trial") or path.name)
    ref = Trajectory(name, ref.t, ref.ypr, ref.ypr_rate)
    return RunFolder(path, meta, ref, read_telemetry(path), read_clock(path), read_serial(path))


def _read_serial(path: Path) -> dict:
    if not path.exists():
        return {"t_host": np.empty(0), "dir": [], "text": []}
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise RunFolderError(f"cannot read {path}: {exc.strerror}") from None
    if rows and [h.strip() for h in rows[0]] != list(FILES["serial.csv"]):
        raise RunFolderError(f"{path}, line 1: expected the columns "
                             f"{', '.join(FILES['serial.csv'])}")
    body = [(n, row) for n, row in enumerate(rows[1:], start=2) if row]
    try:  # every row at once; on a fault, the row that holds it is named below
        t_host = np.array([float(row[0]) for _, row in body], dtype=float)
    except ValueError:
        for n, row in body:
            try:
                float(row[0])
            except ValueError:
                raise RunFolderError(f"{path}, line {n}: not a serial row: {row!r}") from None
        raise
    return {"t_host": t_host, "dir": [row[1] if len(row) > 1 else "" for _, row in body],
            "text": [row[2] if len(row) > 2 else "" for _, row in body]}


def write_reference(folder: str | Path, traj: Trajectory) -> Path:
    """Write the trajectory as streamed into the run folder's ``reference.csv``, whole or not
    at all (``files.atomic_write``)."""
    path = Path(folder) / REFERENCE[0]
    with atomic_write(path, "w", newline="") as fh:
        np.savetxt(fh, np.column_stack([traj.t, traj.ypr, traj.ypr_rate]), delimiter=",",
                   header=",".join(REFERENCE[1]), comments="", fmt="%.9g")
    return path


def write_estimation(folder: str | Path, log: list[tuple]) -> Path:
    """Write the fused filter's log (rows of ``ESTIMATION``'s columns: floats, NaN where a
    value is absent, and status words) into the run folder's ``device/estimation.csv``, whole
    or not at all: the text ``pandas.DataFrame(log).to_csv(index=False)`` writes (a float
    column's cells as ``repr`` writes them, which is what numpy's ``astype(str)`` in pandas
    gives, NaN empty), without the frame (less than half its cost). Rows of any other kind
    (an int, a word that needs quotes) go through pandas itself."""
    path = Path(folder) / ESTIMATION[0]
    columns = list(ESTIMATION[1])
    text = _estimation_cells(log, len(columns))
    with atomic_write(path, "w", newline="") as fh:
        if text is None:
            import pandas as pd

            pd.DataFrame(log, columns=columns).to_csv(fh, index=False)
        else:
            fh.write(os.linesep.join(map(",".join, [columns, *zip(*text)])) + os.linesep)
    return path


def _estimation_cells(log: list[tuple], width: int) -> list[list[str]] | None:
    """The cells of ``write_estimation``'s rows column by column, or None where pandas must
    write them."""
    if not log or {len(row) for row in log} != {width}:
        return None
    text = []
    for col in zip(*log):
        try:  # float.__repr__ refuses anything but a float (an int, a word): pandas then
            cells = [c if c != "nan" else "" for c in map(float.__repr__, col)]
        except TypeError:
            if not all(type(v) is str and not _NEEDS_QUOTES.search(v) for v in col):
                return None
            cells = list(col)
        text.append(cells)
    return text


_NEEDS_QUOTES = re.compile('[,"\r\n]')


def load_reference(spec: str | Path) -> Trajectory:
    """The reference named by ``spec``: a host run folder (its ``reference.csv``), a trajectory
    CSV (``t, yaw, pitch, roll`` ...), or a trial name from the catalogue (``YPRT``). An
    existing path wins over a trial name."""
    p = Path(spec)
    if p.is_dir():
        return read_run_folder(p).reference
    if p.is_file():
        try:
            return from_csv(p)
        except TrajectoryError as exc:
            raise RunFolderError(str(exc)) from None
    if str(spec).upper() in TRIALS:
        return trial(str(spec))
    raise RunFolderError(f"reference {str(spec)!r} is neither a run folder, a trajectory CSV "
                         f"nor a trial ({', '.join(TRIALS)})")
