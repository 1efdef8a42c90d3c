"""Motion-capture import: marker exports and orientation files.

Two inputs are read:

* a VICON Nexus CSV export (``read_vicon_csv``): the "Trajectories" section, its frame rate,
  ``Subject:Marker`` names, ``Frame, Sub Frame, X, Y, Z, ...`` and a units row (mm or m);
  an empty cell means the marker was not seen. Other sections ("Devices", "Joints",
  "Segments", "Model Outputs") are skipped, a UTF-8 byte-order mark, CR-LF line ends and
  trailing commas are accepted. Frame ``f`` is at mocap time ``(f - 1) / rate`` (s), so a
  cropped trial keeps the time of its first frame.
* a generic CSV of time and orientation (``read_orientation_csv``): a header naming the
  columns, time in s (``t``, ``time``, ``t_mocap``, ``time_s``) or ms (``t_ms``, ``time_ms``),
  and either a quaternion (``w, x, y, z`` or ``qw, qx, qy, qz`` or ``quat_w ...``, in any
  column order: the names, not the order, say which is the scalar) or ``yaw, pitch, roll``
  (rad; ``yaw_deg``, ``yaw (deg)``, ``yaw [deg]`` for degrees; ``yaw_rad`` also accepted).
  The orientation is taken as platform -> base as it stands (YPR = ZYX, the project's
  convention); ``zero="first"`` re-zeroes it on its first sample.

Marker positions become orientations in ``analysis.markers`` (``orientation_from_markers``).
"""

from __future__ import annotations

import array
import csv
import math
import re
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from spmctl.errors import MocapFormatError
from spmctl.files import FLOAT_BLOCK_ROWS, number_cells

__all__ = [
    "MocapFormatError",
    "MarkerTrajectories",
    "MeasuredOrientation",
    "read_vicon_csv",
    "read_orientation_csv",
    "is_vicon_csv",
    "SECTION_NAMES",
]

SECTION_NAMES = ("Trajectories", "Devices", "Joints", "Segments", "Model Outputs", "Events")
"""Section titles of a Nexus CSV export (a line holding only the title starts a section)."""

MAX_FRAME = 10**12
"""Largest frame number read (three centuries at 100 Hz)."""

_UNITS_TO_M = {"mm": 1e-3, "m": 1.0, "cm": 1e-2}


@dataclass(frozen=True)
class MarkerTrajectories:
    """Marker positions from a motion-capture export.

    frame: frame numbers (N,) int64, strictly increasing; t_mocap: mocap time (s) of each
    frame, ``(frame - 1) / rate_hz`` (N,); rate_hz: frame rate (Hz) as the file states it;
    subject: the subject prefix ("" when the names have none); names: marker names without
    the prefix (M,); position: lab-frame positions (m), shape (N, M, 3), NaN where a marker was
    not seen; source: where it was read from.
    """

    frame: np.ndarray
    t_mocap: np.ndarray
    rate_hz: float
    subject: str
    names: tuple[str, ...]
    position: np.ndarray
    source: str = ""

    def __len__(self) -> int:
        return len(self.frame)

    @property
    def visible(self) -> np.ndarray:
        """(N, M) bool: the marker was seen in the frame."""
        return np.all(np.isfinite(self.position), axis=-1)

    def index(self, name: str) -> int:
        """Column of marker ``name``; raises ``MocapFormatError`` listing the names."""
        try:
            return self.names.index(name)
        except ValueError:
            raise MocapFormatError(f"no marker named {name!r}; the file has "
                                   f"{', '.join(self.names)}", self.source or None) from None


@dataclass(frozen=True)
class MeasuredOrientation:
    """Platform orientation measured by motion capture.

    t_mocap: times (s, mocap clock), strictly increasing (N,); rotation: platform -> base
    (stacked, N); frame: frame (or data row) number of each sample (N,); n_markers: markers
    used per frame (N,) or None; rms_residual_m: RMS marker residual of the rigid fit (m) (N,)
    or None; dropped: frame numbers that were left out (too few markers, collinear markers, a
    residual over the limit, an empty row); reference_frame: the frame that defined the
    layout and the base frame (None for an orientation file); lab_from_base: the base frame's
    axes in lab coordinates (None for an orientation file); source: where it came from;
    vertical: where the base frame's vertical came from ("lab" or "markers"; None for an
    orientation file); layout_off_plane_m: RMS distance (m) of the layout markers from their
    best plane (None for an orientation file).
    """

    t_mocap: np.ndarray
    rotation: Rotation
    frame: np.ndarray
    n_markers: np.ndarray | None = None
    rms_residual_m: np.ndarray | None = None
    dropped: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.int64))
    reference_frame: int | None = None
    lab_from_base: Rotation | None = None
    source: str = ""
    vertical: str | None = None
    layout_off_plane_m: float | None = None

    def __post_init__(self):
        t = np.asarray(self.t_mocap, dtype=float)
        if t.ndim != 1 or len(t) < 2:
            raise MocapFormatError(f"need at least 2 orientation samples, got {t.size}",
                                   self.source or None)
        if len(self.rotation) != len(t) or self.rotation.single:
            raise ValueError(f"rotation holds {len(self.rotation)} samples, t_mocap {len(t)}")
        if np.any(np.diff(t) <= 0):
            i = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
            raise MocapFormatError(f"time does not increase at sample {i} "
                                   f"(t = {t[i]:.6g} s)", self.source or None)
        object.__setattr__(self, "t_mocap", t)

    def __len__(self) -> int:
        return len(self.t_mocap)

    @cached_property
    def slerp(self) -> Slerp:
        """The Slerp of the samples over ``t_mocap``, built once (the alignment's passes and
        the comparisons all sample it)."""
        return Slerp(self.t_mocap, self.rotation)

    @property
    def ypr(self) -> np.ndarray:
        """Yaw-pitch-roll (rad) (N, 3), yaw unwrapped over time."""
        from spmctl.rotations import ypr_from_rotation

        ypr = ypr_from_rotation(self.rotation)
        ypr[:, 0] = np.unwrap(ypr[:, 0])
        ypr[:, 2] = np.unwrap(ypr[:, 2])
        return ypr


# ---------------------------------------------------------------------------- file reading
def _read_text(path: Path) -> str:
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise MocapFormatError(f"cannot read: {exc.strerror}", path) from None
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        return raw.decode("latin-1")  # Nexus on Windows may write the ANSI code page


_TITLE_RE = re.compile(r"^[ \t]*(" + "|".join(re.escape(n) for n in SECTION_NAMES)
                       + r")[ \t]*(?:,[ \t]*)*$", re.IGNORECASE | re.MULTILINE)


class _Rows:
    """The lines of a text as csv rows (one row per physical line: a Nexus export never quotes
    a newline), parsed only when asked for, so a large file is never held as lists of cells.
    Indexing is fast going forward (the readers' pattern) and restarts from the top going
    back."""

    def __init__(self, text: str, path: Path):
        self.text = text.replace("\r\n", "\n").replace("\r", "\n") if "\r" in text else text
        self.path = path
        self.n = self.text.count("\n") + 1
        self._i = self._pos = 0

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, i: int) -> list[str]:
        if not 0 <= i < self.n:
            raise IndexError(i)
        if i < self._i:
            self._i = self._pos = 0
        while self._i < i:
            self._pos = self.text.index("\n", self._pos) + 1
            self._i += 1
        end = self.text.find("\n", self._pos)
        line = self.text[self._pos:end if end >= 0 else len(self.text)]
        try:
            return next(csv.reader([line]), [])
        except csv.Error as exc:  # e.g. a field over the csv module's limit (128 KiB)
            raise MocapFormatError(f"not a CSV line: {exc}", self.path, i + 1) from None

    def offset(self, i: int) -> int:
        """Where line ``i`` starts in ``text``."""
        self[i]
        return self._pos

    def titles(self) -> list[tuple[int, str]]:
        """(0-based line, section name) of every section title line, found without parsing:
        each place a name occurs (a search for the word, where a pattern tried at every line
        start would cost more than the rest of the reading) checked as a title line."""
        names = {n.lower(): n for n in SECTION_NAMES}
        lower = self.text.lower()
        if len(lower) != len(self.text):  # a character whose lower case is longer
            return [(self.text.count("\n", 0, m.start()), names[m.group(1).lower()])
                    for m in _TITLE_RE.finditer(self.text)]
        starts = set()
        for name in names:
            at = lower.find(name)
            while at >= 0:
                starts.add(lower.rfind("\n", 0, at) + 1)
                at = lower.find(name, at + len(name))
        found = []
        for start in sorted(starts):
            m = _TITLE_RE.match(self.text, start)
            if m is not None:
                found.append((self.text.count("\n", 0, start), names[m.group(1).lower()]))
        return found

    def blank(self) -> bool:
        return not self.text.strip(" \t\n,")


def _rows(path: Path) -> _Rows:
    return _Rows(_read_text(path), path)


def _blank(row: list[str]) -> bool:
    return all(not c.strip() for c in row)


def _section_title(row: list[str]) -> str | None:
    cells = [c.strip() for c in row]
    if cells and cells[0] and all(not c for c in cells[1:]):
        for name in SECTION_NAMES:
            if cells[0].lower() == name.lower():
                return name
    return None


def _number(cell: str, path: Path, line: int, what: str) -> float:
    try:
        value = float(cell)
    except ValueError:
        raise MocapFormatError(f"{what} {cell.strip()!r} is not a number", path, line) from None
    if not math.isfinite(value):
        raise MocapFormatError(f"{what} {cell.strip()!r} is not finite", path, line)
    return value


def read_vicon_csv(path: str | Path, subject: str | None = None) -> MarkerTrajectories:
    """Marker trajectories from a VICON Nexus CSV export (the "Trajectories" section).

    ``subject`` picks one subject when the file holds several (``Subject:Marker`` names);
    with None the file must hold one. Positions are returned in m, lab frame. Raises
    ``MocapFormatError`` naming the file and line of the first problem.
    """
    path = Path(path)
    rows = _rows(path)
    titles = rows.titles()
    found = [t for _, t in titles]
    start = next((i for i, t in titles if t == "Trajectories"), None)
    if start is None:
        if rows.blank():
            raise MocapFormatError("empty file", path)
        extra = f" (sections found: {', '.join(found)})" if found else ""
        raise MocapFormatError("no 'Trajectories' section: not a VICON Nexus CSV export" + extra,
                               path)

    def next_row(i: int) -> int:
        i += 1
        while i < len(rows) and _blank(rows[i]):
            i += 1
        if i >= len(rows):
            raise MocapFormatError("the Trajectories section ends before its data", path, i)
        return i

    # frame rate
    i = next_row(start)
    rate = _number(rows[i][0], path, i + 1, "frame rate")
    if rate <= 0:
        raise MocapFormatError(f"frame rate {rate} must be positive", path, i + 1)
    # marker names: one every three columns from column 3
    i = next_row(i)
    names_row = rows[i]
    names_line = i + 1
    columns: list[tuple[str, str, int]] = []  # (subject, marker, first column)
    for c, cell in enumerate(names_row):
        cell = cell.strip()
        if not cell:
            continue
        if c < 2 or (c - 2) % 3:
            raise MocapFormatError(f"marker name {cell!r} in column {c + 1} is not at a "
                                   "Frame, Sub Frame, X, Y, Z position (columns 3, 6, 9, ...)",
                                   path, names_line)
        subj, sep, marker = cell.partition(":")
        if not sep:
            subj, marker = "", cell
        columns.append((subj.strip(), marker.strip(), c))
    if not columns:
        raise MocapFormatError("no marker names in the row after the frame rate", path,
                               names_line)
    # column header
    i = next_row(i)
    head = [c.strip().lower() for c in rows[i]]
    head_line = i + 1
    if len(head) < 2 or head[0] != "frame" or head[1].replace(" ", "") != "subframe":
        raise MocapFormatError(f"expected 'Frame,Sub Frame,X,Y,Z,...', got "
                               f"{','.join(rows[i][:5])!r}", path, head_line)
    for _, marker, c in columns:
        got = [h.lstrip("t") for h in head[c:c + 3]]
        if got != ["x", "y", "z"]:
            raise MocapFormatError(f"marker {marker!r} has column headers {head[c:c + 3]}, "
                                   "expected X, Y, Z", path, head_line)
    n_cols = max(c for _, _, c in columns) + 3
    # units row (optional: a data row may follow directly)
    i = next_row(i)
    scale = np.full(len(columns), 1e-3)
    first = rows[i][0].strip() if rows[i] else ""
    if not re.fullmatch(r"[+-]?\d+(\.0*)?", first):
        units_line = i + 1
        for k, (_, marker, c) in enumerate(columns):
            units = {u.strip().lower() for u in rows[i][c:c + 3]}
            if len(units) != 1 or next(iter(units)) not in _UNITS_TO_M:
                raise MocapFormatError(f"marker {marker!r} has units {rows[i][c:c + 3]}; "
                                       f"expected one of {', '.join(_UNITS_TO_M)}", path,
                                       units_line)
            scale[k] = _UNITS_TO_M[next(iter(units))]
        i += 1
    # data until a blank line, the next section or the end
    fast = _data_block(rows, i, [t for t, _ in titles], n_cols, [c for _, _, c in columns])
    if fast is not None:
        return _markers(path, columns, names_line, subject, rate, scale, *fast)
    frames: list[int] = []
    values = array.array("d")  # compact: a large export is not held as lists of floats
    nan = float("nan")
    while i < len(rows):
        row = rows[i]
        line = i + 1
        if _blank(row) or _section_title(row) is not None:
            break
        if any(c.strip() for c in row[n_cols:]):
            raise MocapFormatError(f"row has {len(row)} cells, more than the {n_cols} columns "
                                   "the header names", path, line)
        frame = _number(row[0], path, line, "frame number")
        if frame != int(frame):
            raise MocapFormatError(f"frame number {row[0].strip()!r} is not a whole number",
                                   path, line)
        if not 0 <= frame <= MAX_FRAME:
            raise MocapFormatError(f"frame number {row[0].strip()!r} is outside 0..{MAX_FRAME}",
                                   path, line)
        cells = row[:n_cols] + [""] * max(0, n_cols - len(row))
        vals = []
        for _, marker, c in columns:
            xyz = [cells[c + j].strip() for j in range(3)]
            if all(xyz):
                vals += [_number(v, path, line, f"{marker} coordinate") for v in xyz]
            else:  # a marker not seen (a partly empty triple is also treated as unseen)
                vals += [nan, nan, nan]
        if frames and int(frame) <= frames[-1]:
            raise MocapFormatError(f"frame {int(frame)} does not follow frame {frames[-1]}",
                                   path, line)
        frames.append(int(frame))
        values.extend(vals)
        i += 1
    if not frames:
        raise MocapFormatError("the Trajectories section holds no data rows", path, i + 1)
    return _markers(path, columns, names_line, subject, rate, scale,
                    np.asarray(frames, dtype=np.int64),
                    np.frombuffer(values, dtype=float).reshape(len(frames), len(columns), 3))


def _number_block(lines: list[str], width: int) -> np.ndarray | None:
    """Rows of ``width`` comma-separated cells as floats (NaN for an empty cell); None where a
    cell is not a plain number or the first cell of a row is empty."""
    block = number_cells(lines, width)
    return None if block is None or np.isnan(block[:, 0]).any() else block


_BLANK_LINE = re.compile(r"\n[ \t,]*(?=\n|\Z)")
"""A line of nothing but blanks and commas, found from the line end before it (a pattern
that starts with a literal is searched for fast)."""


def _data_block(rows: _Rows, start: int, title_lines: list[int], n_cols: int,
                first_columns: list[int]) -> tuple[np.ndarray, np.ndarray] | None:
    """The data rows from line ``start`` (to a blank line, the next section or the end) read
    in whole arrays: (frame numbers (N,) int64, positions in file units (N, markers, 3), NaN
    where a triple has an empty cell), exactly what the row-by-row reading gives (the same
    ``float`` of each cell). None where the block is not the plain case (every row the same
    number of cells, no more than ``n_cols`` of them filled, nothing but numbers, whole
    increasing frame numbers in range, finite values): the row-by-row reading then reads it
    and names any fault."""
    end = min([len(rows.text)] + [rows.offset(t) for t in title_lines if t > start])
    text = rows.text[rows.offset(start):end]
    blank = _BLANK_LINE.search("\n" + text)  # a blank row ends the section
    lines = (text if blank is None else text[:max(blank.start() - 1, 0)]).split("\n")
    if blank is not None and blank.start() == 0:
        lines = []
    if not lines:
        return None
    # every row as wide as the first (number_cells checks it) and n_cols wide at least
    width = lines[0].count(",") + 1
    if width < n_cols:
        return None
    # converted a bounded number of rows at a time (files.FLOAT_BLOCK_ROWS), each block's
    # frames checked before the next
    parts, last = [], -math.inf
    for at in range(0, len(lines), FLOAT_BLOCK_ROWS):
        block = _number_block(lines[at:at + FLOAT_BLOCK_ROWS], width)
        if block is None or not block[0, 0] > last or np.any(np.diff(block[:, 0]) <= 0):
            return None  # not plain, or frames not increasing: the row-by-row reading says why
        last = block[-1, 0]
        parts.append(block)
    if not parts:
        return None
    cells = np.concatenate(parts) if len(parts) > 1 else parts[0]
    empty = np.isnan(cells)
    if width > n_cols and not empty[:, n_cols:].all():
        return None
    frame = cells[:, 0]
    pick = [c + j for c in first_columns for j in range(3)]
    vals, unseen = cells[:, pick], empty[:, pick]
    if not (np.all(np.isfinite(frame)) and np.all(np.isfinite(vals) | unseen)):
        return None
    if np.any(frame != np.floor(frame)) or np.any((frame < 0) | (frame > MAX_FRAME)):
        return None
    frames = frame.astype(np.int64)
    if np.any(np.diff(frames) <= 0):
        return None
    pos = vals.reshape(len(lines), len(first_columns), 3)
    pos[unseen.reshape(pos.shape).any(axis=-1)] = np.nan  # a partly empty triple: unseen
    return frames, pos


def _markers(path: Path, columns, names_line: int, subject, rate: float, scale: np.ndarray,
             frame_arr: np.ndarray, pos: np.ndarray) -> MarkerTrajectories:
    """The subject's markers of the positions read (N, all markers, 3), in m."""
    subjects = list(dict.fromkeys(s for s, _, _ in columns))
    if subject is None:
        if len(subjects) > 1:
            raise MocapFormatError(f"the file holds several subjects ({', '.join(subjects)}); "
                                   "choose one", path, names_line)
        subject = subjects[0]
    elif subject not in subjects:
        raise MocapFormatError(f"no subject {subject!r}; the file has "
                               f"{', '.join(repr(s) for s in subjects)}", path, names_line)
    keep = [k for k, (s, _, _) in enumerate(columns) if s == subject]
    names = tuple(columns[k][1] for k in keep)
    if len(set(names)) != len(names):
        raise MocapFormatError(f"duplicate marker names in subject {subject!r}: {names}", path,
                               names_line)
    pos = pos[:, keep] * scale[keep][None, :, None]
    return MarkerTrajectories(frame_arr, (frame_arr - 1) / rate, float(rate), subject, names,
                              pos, str(path))


_TIME_COLUMNS = {"t": 1.0, "time": 1.0, "t_mocap": 1.0, "time_s": 1.0, "t_s": 1.0,
                 "timestamp": 1.0, "t_ms": 1e-3, "time_ms": 1e-3}
_QUAT_RE = re.compile(r"^(?:q|quat|quaternion)?[_ ]?([wxyz])$")
_YPR_RE = re.compile(r"^(yaw|pitch|roll)\s*(?:[_ ]|\(|\[)?\s*"
                     r"(deg|degrees?|rad|radians?)?\s*[\)\]]?$")


def read_orientation_csv(path: str | Path, zero: str = "none") -> MeasuredOrientation:
    """Time and orientation from a generic CSV with a header (see the module docstring).

    ``zero="first"`` returns ``R_0^-1 R(t)``: the orientation relative to the first sample
    (for an export in the lab frame whose axes coincide with the platform's); ``"none"``
    returns the file's orientation as platform -> base. Rows with an empty cell are dropped
    (listed in ``dropped`` by their line number); a non-number raises with the line.
    """
    if zero not in ("none", "first"):
        raise ValueError(f"zero must be 'none' or 'first', got {zero!r}")
    path = Path(path)
    rows = _rows(path)
    idx = 0
    while idx < len(rows) and (_blank(rows[idx]) or rows[idx][0].lstrip().startswith("#")):
        idx += 1
    if idx >= len(rows):
        raise MocapFormatError("empty file", path)
    header = [c.strip().lower() for c in rows[idx]]
    head_line = idx + 1
    t_col = t_scale = None
    quat: dict[str, int] = {}
    ypr: dict[str, tuple[int, float]] = {}
    for c, name in enumerate(header):
        if not name:
            continue
        if name in _TIME_COLUMNS and t_col is None:
            t_col, t_scale = c, _TIME_COLUMNS[name]
            continue
        m = _QUAT_RE.match(name)
        if m:
            quat[m.group(1)] = c
            continue
        m = _YPR_RE.match(name)
        if m:
            unit = (m.group(2) or "rad")
            ypr[m.group(1)] = (c, math.pi / 180.0 if unit.startswith("deg") else 1.0)
    if t_col is None:
        raise MocapFormatError(f"no time column (one of {', '.join(_TIME_COLUMNS)}) in the "
                               f"header {rows[idx]}", path, head_line)
    if len(quat) == 4:
        kind, cols = "quat", [quat[k] for k in "xyzw"]
    elif len(ypr) == 3:
        kind, cols = "ypr", [ypr[k][0] for k in ("yaw", "pitch", "roll")]
        unit_scale = np.array([ypr[k][1] for k in ("yaw", "pitch", "roll")])
    else:
        raise MocapFormatError("the header names neither a quaternion (w, x, y, z) nor "
                               f"yaw, pitch, roll: {rows[idx]}", path, head_line)
    need = [t_col] + cols
    data, lines, dropped = array.array("d"), [], []
    for r in range(idx + 1, len(rows)):
        row = rows[r]
        if _blank(row) or row[0].lstrip().startswith("#"):
            continue
        cells = [row[c].strip() if c < len(row) else "" for c in need]
        if not all(cells):
            dropped.append(r + 1)
            continue
        data.extend([_number(v, path, r + 1, header[c] or f"column {c + 1}")
                     for v, c in zip(cells, need)])
        lines.append(r + 1)
    if len(lines) < 2:
        raise MocapFormatError(f"needs at least 2 complete rows, found {len(lines)}", path)
    arr = np.frombuffer(data, dtype=float).reshape(len(lines), len(need))
    t = arr[:, 0] * t_scale
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        raise MocapFormatError(f"time does not increase ({t[bad[0] + 1]:.6g} s after "
                               f"{t[bad[0]]:.6g} s)", path, lines[bad[0] + 1])
    if kind == "quat":
        q = arr[:, 1:5]
        norm = np.linalg.norm(q, axis=1)
        small = np.flatnonzero(norm < 1e-6)
        if small.size:
            raise MocapFormatError("quaternion of zero length", path, lines[small[0]])
        rot = Rotation.from_quat(q / norm[:, None])
    else:
        rot = Rotation.from_euler("ZYX", arr[:, 1:4] * unit_scale)
    if zero == "first":
        rot = rot[0].inv() * rot
    return MeasuredOrientation(t, rot, np.asarray(lines, dtype=np.int64),
                               dropped=np.asarray(dropped, dtype=np.int64), source=str(path))


def is_vicon_csv(path: str | Path) -> bool:
    """True when the file holds a Nexus "Trajectories" section (a line with only that word)."""
    path = Path(path)
    return any(t == "Trajectories" for _, t in _rows(path).titles())
