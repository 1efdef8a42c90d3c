"""Motion-capture import and platform orientation from markers.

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

``orientation_from_markers`` turns marker positions into the platform orientation: a
least-squares rigid fit (Kabsch, det fixed to +1) of every frame's visible markers to a
reference layout, then the base frame from the reference frame: its vertical is the normal of
the markers' plane (or the lab's +Z), its +y axis is the direction from the "Center" marker to
the "+Y" marker, levelled. The platform is taken to be at home (level, yaw 0) in the reference
frame, as it is before a session starts; the lab's own rotation about the vertical drops out.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.errors import MocapFormatError

__all__ = [
    "MocapFormatError",
    "MarkerTrajectories",
    "MeasuredOrientation",
    "read_vicon_csv",
    "read_orientation_csv",
    "read_mocap",
    "is_vicon_csv",
    "kabsch",
    "orientation_from_markers",
    "SECTION_NAMES",
]

SECTION_NAMES = ("Trajectories", "Devices", "Joints", "Segments", "Model Outputs", "Events")
"""Section titles of a Nexus CSV export (a line holding only the title starts a section)."""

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
    axes in lab coordinates (None for an orientation file); source: where it came from.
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


def _rows(text: str) -> list[list[str]]:
    # one csv row per physical line: a Nexus export never quotes a newline
    return [next(csv.reader([ln]), []) for ln in re.split(r"\r\n|\r|\n", text)]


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
    rows = _rows(_read_text(path))
    start = None
    found = []
    for i, row in enumerate(rows):
        title = _section_title(row)
        if title is not None:
            found.append(title)
            if title == "Trajectories" and start is None:
                start = i
    if start is None:
        if not rows or all(_blank(r) for r in rows):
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
    frames: list[int] = []
    values: list[list[float]] = []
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
        values.append(vals)
        i += 1
    if not frames:
        raise MocapFormatError("the Trajectories section holds no data rows", path, i + 1)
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
    pos = np.asarray(values, dtype=float).reshape(len(frames), len(columns), 3)[:, keep]
    pos = pos * scale[keep][None, :, None]
    frame_arr = np.asarray(frames, dtype=np.int64)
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
    rows = _rows(_read_text(path))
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
    data, lines, dropped = [], [], []
    for r in range(idx + 1, len(rows)):
        row = rows[r]
        if _blank(row) or row[0].lstrip().startswith("#"):
            continue
        cells = [row[c].strip() if c < len(row) else "" for c in need]
        if not all(cells):
            dropped.append(r + 1)
            continue
        data.append([_number(v, path, r + 1, header[c] or f"column {c + 1}")
                     for v, c in zip(cells, need)])
        lines.append(r + 1)
    if len(data) < 2:
        raise MocapFormatError(f"needs at least 2 complete rows, found {len(data)}", path)
    arr = np.asarray(data)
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
    return any(_section_title(r) == "Trajectories" for r in _rows(_read_text(path)))


def read_mocap(path: str | Path, subject: str | None = None, **marker_options
               ) -> MeasuredOrientation:
    """Orientation from either kind of file: a Nexus export (detected by its "Trajectories"
    section) goes through ``orientation_from_markers(**marker_options)``, anything else through
    ``read_orientation_csv``."""
    path = Path(path)
    if is_vicon_csv(path):
        return orientation_from_markers(read_vicon_csv(path, subject), **marker_options)
    if marker_options:
        raise ValueError(f"{path} is not a Nexus marker export; marker options "
                         f"{sorted(marker_options)} do not apply")
    return read_orientation_csv(path)


# ------------------------------------------------------------------------ the rigid fit
def kabsch(layout, points, weights=None) -> tuple[Rotation, np.ndarray, np.ndarray]:
    """Least-squares rigid fit ``points ~ R (layout - c_layout) + c_points`` per frame.

    layout: (M, 3) or (N, M, 3) reference positions; points: (N, M, 3) (NaN allowed where the
    weight is 0); weights: (N, M) >= 0, default 1 where ``points`` is finite. The centroids
    are the weighted ones of each frame's own markers; the SVD's reflection is removed
    (det R = +1). Returns the rotations (N), the translations ``t`` with
    ``points ~ R layout + t`` (N, 3) and the weighted RMS residual (N,) (units of the input).
    A frame with total weight 0 gets the identity and a NaN residual.
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim == 2:
        pts = pts[None]
    if pts.ndim != 3 or pts.shape[-1] != 3:
        raise ValueError(f"points must have shape (N, M, 3), got {np.shape(points)}")
    lay = np.broadcast_to(np.asarray(layout, dtype=float), pts.shape)
    finite = np.all(np.isfinite(pts), axis=-1) & np.all(np.isfinite(lay), axis=-1)
    w = finite.astype(float) if weights is None else np.where(finite, weights, 0.0)
    if w.shape != pts.shape[:2]:
        raise ValueError(f"weights must have shape {pts.shape[:2]}, got {w.shape}")
    p = np.where(finite[..., None], pts, 0.0)
    q = np.where(finite[..., None], lay, 0.0)
    wsum = w.sum(axis=1)
    safe = np.where(wsum > 0, wsum, 1.0)[:, None]
    cp = np.einsum("nm,nmi->ni", w, p) / safe
    cq = np.einsum("nm,nmi->ni", w, q) / safe
    dp = p - cp[:, None]
    dq = q - cq[:, None]
    h = np.einsum("nm,nmi,nmj->nij", w, dq, dp)  # sum w (q - cq)(p - cp)^T
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.einsum("nji,nkj->nik", vt, u)))  # det(V U^T)
    d = np.where(d == 0, 1.0, d)
    fix = np.ones((len(h), 3))
    fix[:, 2] = d
    r = np.einsum("nji,nj,nkj->nik", vt, fix, u)  # V diag(1, 1, d) U^T
    r[wsum == 0] = np.eye(3)
    rot = Rotation.from_matrix(r)
    trans = cp - np.einsum("nij,nj->ni", r, cq)
    res = np.einsum("nij,nmj->nmi", r, dq) - dp
    rms = np.sqrt(np.einsum("nm,nmi,nmi->n", w, res, res) / safe[:, 0])
    rms[wsum == 0] = np.nan
    return rot, trans, rms


def _spread(layout: np.ndarray, vis: np.ndarray) -> np.ndarray:
    """Per frame, the RMS distance (m) of the visible layout markers from their best line."""
    w = vis.astype(float)
    n = np.maximum(w.sum(axis=1), 1.0)
    c = np.einsum("nm,mi->ni", w, layout) / n[:, None]
    d = layout[None] - c[:, None]
    cov = np.einsum("nm,nmi,nmj->nij", w, d, d) / n[:, None, None]
    ev = np.linalg.eigvalsh(cov)  # ascending
    return np.sqrt(np.maximum(ev[:, 1], 0.0))


def orientation_from_markers(markers: MarkerTrajectories, center: str = "Center",
                             plus_y: str = "+Y", reference: str = "median",
                             vertical: str = "markers", min_markers: int = 3,
                             min_spread_m: float = 0.005, max_residual_m: float = 0.005,
                             reference_frame: int | None = None,
                             static_window_s: float = 1.0,
                             still_rad: float = 0.03) -> MeasuredOrientation:
    """Platform orientation (platform -> base) of every frame with enough markers.

    Parameters
    ----------
    markers: marker positions (m, lab frame).
    center, plus_y: marker names; the direction from ``center`` to ``plus_y`` in the
        reference frame, levelled, is the base frame's +y axis (yaw zero).
    reference: "first" uses the first frame that sees every marker (or ``reference_frame``,
        a frame number) as the layout; "median" then refines the layout: every frame that
        sees every marker is fitted to it and mapped back, and the per-coordinate median of
        those is the layout (less noise; the reference frame's pose stays the zero).
    vertical: "markers" takes the base z axis as the normal of the plane through the layout
        markers (for markers on a flat platform at home: level), pointing to lab +Z;
        "lab" takes the lab's +Z (VICON's floor calibration) instead.
    min_markers: fewest visible markers for a fit (>= 3).
    min_spread_m: a frame whose visible markers lie within this RMS distance (m) of one line
        is dropped (the rotation about that line is undefined).
    max_residual_m: a frame whose RMS fit residual (m) exceeds this is dropped (a swapped or
        ghost marker).
    static_window_s: the zero pose is the mean pose of the frames from the reference frame
        on, up to this long (s), for as long as they stay within ``still_rad`` (rad) of it
        (the platform waits at home); 0 uses the reference frame alone.

    The rotation of frame ``t`` relative to the reference frame, seen in the lab, is ``Q_t``;
    with ``L`` the base axes in lab coordinates, the orientation is ``L^T Q_t L``.
    """
    if reference not in ("first", "median"):
        raise ValueError(f"reference must be 'first' or 'median', got {reference!r}")
    if vertical not in ("markers", "lab"):
        raise ValueError(f"vertical must be 'markers' or 'lab', got {vertical!r}")
    if not static_window_s >= 0:
        raise ValueError(f"static_window_s must be >= 0 (s), got {static_window_s!r}")
    if min_markers < 3:
        raise ValueError(f"min_markers must be >= 3 for a rigid fit, got {min_markers}")
    src = markers.source or None
    if len(markers.names) < 3:
        raise MocapFormatError(f"a rigid fit needs at least 3 markers, the subject has "
                               f"{len(markers.names)}: {', '.join(markers.names)}", src)
    ic, iy = markers.index(center), markers.index(plus_y)
    pos = markers.position
    vis = markers.visible
    full = np.flatnonzero(vis.all(axis=1))
    if reference_frame is None:
        if not full.size:
            raise MocapFormatError(f"no frame sees all {len(markers.names)} markers, so there "
                                   "is no reference layout; pass reference_frame", src)
        r = int(full[0])
    else:
        hits = np.flatnonzero(markers.frame == reference_frame)
        if not hits.size:
            raise ValueError(f"reference_frame {reference_frame} is not in the file "
                             f"(frames {markers.frame[0]}..{markers.frame[-1]})")
        r = int(hits[0])
        if not vis[r].all():
            missing = [n for n, v in zip(markers.names, vis[r]) if not v]
            raise MocapFormatError(f"reference frame {reference_frame} misses markers "
                                   f"{', '.join(missing)}", src)
    layout = pos[r].copy()
    if reference == "median" and full.size > 1:
        rot, trans, _ = kabsch(layout, pos[full])
        # R^T (p - t): each frame's markers carried back onto the reference pose
        back = np.einsum("nji,nmj->nmi", rot.as_matrix(), pos[full] - trans[:, None])
        layout = np.median(back, axis=0)
    if static_window_s > 0:
        # the zero pose: the mean pose over the still frames that follow the reference frame
        # (one frame's noise, ~2 mrad at 0.3 mm, would otherwise bias every sample)
        win = np.flatnonzero((markers.t_mocap >= markers.t_mocap[r])
                             & (markers.t_mocap <= markers.t_mocap[r] + static_window_s)
                             & (vis.sum(axis=1) >= min_markers))
        rot_w, trans_w, _ = kabsch(layout, pos[win])
        moved = rot_w.magnitude() > still_rad
        stop = int(np.argmax(moved)) if moved.any() else len(win)
        if moved.any():  # leave out the frames just before it moved: the start of a motion
            rate = 1.0 / max(float(np.median(np.diff(markers.t_mocap))), 1e-9)
            stop = max(stop - int(math.ceil(0.05 * rate)), 0)
        if stop > 1:
            mean_rot = rot_w[:stop].mean()
            layout = mean_rot.apply(layout) + trans_w[:stop].mean(axis=0)
    # base frame axes in lab coordinates
    if vertical == "markers":
        cen = layout - layout.mean(axis=0)
        _, sv, vt = np.linalg.svd(cen)
        if sv[1] < min_spread_m * math.sqrt(len(layout)):
            raise MocapFormatError("the layout markers are collinear; cannot find the "
                                   "platform's plane", src)
        z = vt[2] * (1.0 if vt[2][2] >= 0 else -1.0)
    else:
        z = np.array([0.0, 0.0, 1.0])
    d = layout[iy] - layout[ic]
    y = d - np.dot(d, z) * z
    if np.linalg.norm(y) < 1e-3 * max(np.linalg.norm(d), 1e-12) or np.linalg.norm(d) == 0:
        raise MocapFormatError(f"markers {center!r} and {plus_y!r} are vertical of one "
                               "another in the reference frame: no yaw direction", src)
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    lab_from_base = np.column_stack([x, y, z])
    # fit every frame
    n_vis = vis.sum(axis=1)
    rot, _, rms = kabsch(layout, pos)
    spread = _spread(layout, vis)
    ok = (n_vis >= min_markers) & (spread >= min_spread_m)
    ok &= np.where(np.isfinite(rms), rms, np.inf) <= max_residual_m
    if ok.sum() < 2:
        raise MocapFormatError(f"only {int(ok.sum())} frames have {min_markers} or more "
                               "usable markers", src)
    q = rot[np.flatnonzero(ok)].as_matrix()
    l_mat = lab_from_base
    r_base = np.einsum("ji,njk,kl->nil", l_mat, q, l_mat)
    return MeasuredOrientation(
        markers.t_mocap[ok], Rotation.from_matrix(r_base), markers.frame[ok],
        n_markers=n_vis[ok], rms_residual_m=rms[ok], dropped=markers.frame[~ok],
        reference_frame=int(markers.frame[r]), lab_from_base=Rotation.from_matrix(l_mat),
        source=markers.source)
