"""Files that appear whole or not at all, and run folders that are never reused.

The one place where spmctl writes a finished file: ``atomic_write`` writes into a temporary
file beside the target, flushes it to the disk and renames it over the target, so a reader (or
a crash, a full disk, Ctrl-C) sees either the old file or the whole new one, never a part.
Every command that writes a file goes through it (``write_text``, ``write_bytes``,
``save_figure`` are shorthands).

``fresh_folder`` gives a recording its folder: the folder asked for when it does not exist or
is empty, otherwise the next free ``NAME-2``, ``NAME-3``, ...: an earlier recording is never
overwritten, truncated or mixed with a new one. Both raise ``OutputError`` (one line, naming
the path) for a path that cannot be written (under /proc, /dev/null, a file where a folder
should be, no permission).
"""

from __future__ import annotations

import contextlib
import itertools
import os
import tempfile
from pathlib import Path

from spmctl.errors import OutputError, SpmError

__all__ = ["OutputError", "atomic_write", "write_text", "write_bytes", "save_figure",
           "fresh_folder", "check_folder", "check_file_target", "format_csv_rows",
           "float_rows", "number_cells", "write_all"]


def _why(exc: OSError) -> str:
    return exc.strerror or str(exc)


def _probe(folder: Path, what: Path) -> None:
    """Raise ``OutputError`` unless a file can be created in ``folder`` (an existing folder)."""
    try:
        fd, probe = tempfile.mkstemp(prefix=".probe.", dir=folder)
    except OSError as exc:
        raise OutputError(f"cannot write {what}: {_why(exc)}") from None
    os.close(fd)
    os.unlink(probe)


def check_file_target(path: str | Path) -> Path:
    """Raise ``OutputError`` unless ``path`` can become a regular file: not a folder or a
    device, and its folder (or the nearest existing folder above, where the missing ones would
    be made) is a folder one can write into. Creates nothing. Returns ``path`` as a Path."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{path} is a folder, not a file name")
    if path.exists() and not path.is_file():
        raise OutputError(f"{path} exists and is not a regular file")
    above = path.parent
    while not above.exists() and above != above.parent:
        above = above.parent
    if not above.is_dir():
        raise OutputError(f"cannot write {path}: {above} is not a folder")
    _probe(above, path)
    return path


@contextlib.contextmanager
def atomic_write(path: str | Path, mode: str = "w", fsync: bool = True, **open_kwargs):
    """Open a temporary file beside ``path`` (``mode`` "w" or "wb"); when the block ends without
    an exception, flush it to the disk (``fsync``: also through the disk's cache, for a power
    cut; off where a real-time loop must not wait on the disk) and rename it to ``path``;
    otherwise remove it (the old ``path``, if any, is left as it was). A reader sees the old
    file or the whole new one either way."""
    if mode not in ("w", "wb"):
        raise ValueError(f"mode must be 'w' or 'wb', got {mode!r}")
    path = check_file_target(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {_why(exc)}") from None
    if mode == "w":
        open_kwargs.setdefault("encoding", "utf-8")
    try:
        with os.fdopen(fd, mode, **open_kwargs) as fh:
            yield fh
            fh.flush()
            if fsync:
                os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        if isinstance(exc, OSError) and not isinstance(exc, SpmError):
            raise OutputError(f"cannot write {path}: {_why(exc)}") from None
        raise


def write_text(path: str | Path, text: str, fsync: bool = True) -> Path:
    """Write ``text`` (UTF-8) to ``path``, whole or not at all."""
    with atomic_write(path, "w", fsync=fsync, newline="") as fh:
        fh.write(text)
    return Path(path)


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path``, whole or not at all."""
    with atomic_write(path, "wb") as fh:
        fh.write(data)
    return Path(path)


def save_figure(fig, path: str | Path, **savefig_kwargs) -> Path:
    """``fig.savefig`` into ``path``, whole or not at all; the format is the file's suffix."""
    path = Path(path)
    fmt = path.suffix.lstrip(".").lower()
    if fmt not in ("png", "pdf", "svg"):
        raise OutputError(f"{path}: a figure is written as .png, .pdf or .svg, not "
                          f"{path.suffix or 'a name without a suffix'!r}")
    with atomic_write(path, "wb") as fh:
        fig.savefig(fh, format=fmt, **savefig_kwargs)
    return path


def check_folder(folder: str | Path) -> Path:
    """``folder`` if it is an existing folder one can create files in; else ``OutputError``."""
    folder = Path(folder)
    if not folder.is_dir():
        raise OutputError(f"{folder} is not a folder")
    _probe(folder, folder)
    return folder


def fresh_folder(path: str | Path) -> Path:
    """Create and return an empty folder for a recording: ``path`` itself when it does not exist
    or is an empty folder, otherwise the first free ``path-2``, ``path-3``, ... (an existing
    recording is never written into). Raises ``OutputError`` when it cannot be created or
    written."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"{path} exists and is not a folder")
    candidates = itertools.chain([path], (path.with_name(f"{path.name}-{k}")
                                          for k in range(2, 10000)))
    for cand in candidates:
        if cand.is_dir() and not any(cand.iterdir()):
            folder = cand
            break
        if cand.exists() or cand.is_symlink():
            continue
        try:
            cand.mkdir(parents=True)
        except FileExistsError:  # made by someone else just now
            continue
        except OSError as exc:
            raise OutputError(f"cannot create folder {cand}: {_why(exc)}") from None
        folder = cand
        break
    else:
        raise OutputError(f"no free folder name after {path}-9999")
    _probe(folder, folder)  # a folder one may not write into fails here, not later
    return folder


def format_csv_rows(data, fmt: list[str]) -> str:
    """The rows of ``data`` (N, len(fmt)) as ``np.savetxt(fh, data, delimiter=",", fmt=fmt)``
    writes them, character for character, formatted in one ``%`` operation instead of one
    per row (savetxt's loop costs ~10 µs a row: a tenth of a second per recording file)."""
    import numpy as np

    data = np.asarray(data)
    if data.ndim != 2 or data.shape[1] != len(fmt):
        raise ValueError(f"data of shape {data.shape} for {len(fmt)} formats")
    return ((",".join(fmt) + "\n") * len(data)) % tuple(data.ravel().tolist())


FLOAT_BLOCK_ROWS = 20_000
"""Rows converted at a time by ``float_rows`` (and the Vicon reader's plain path): a Python
float per cell costs ~60 bytes, so a 50 MB table converted at once would take ~1.5 GB."""


def float_rows(rows: list[str], width: int):
    """(len(rows), width) float64 array of comma-separated rows, each cell read by ``float``
    (the row-by-row reading's value), converted FLOAT_BLOCK_ROWS rows at a time; None where a
    cell is not a number (an empty cell, a word) or a row is not ``width`` cells wide (also,
    to be read the slow way, where a cell holds anything but digits, ``.``, ``+``, ``-``,
    ``e``, ``E``: spaces, ``nan``)."""
    import numpy as np

    out = np.empty((len(rows), width))
    for at in range(0, len(rows), FLOAT_BLOCK_ROWS):
        part = rows[at:at + FLOAT_BLOCK_ROWS]
        block = number_cells(part, width)
        if block is None or np.isnan(block).any():  # (no cell holds "nan": an empty one)
            return None
        out[at:at + len(part)] = block
    return out


_NUMBER_BYTES = b"0123456789.,+-eE\n"


def _exact_converter(version: str) -> dict:
    """pandas' read_csv option for correctly rounded floats: before 3.1 the "round_trip"
    converter; 3.1 has only that one and deprecates the option."""
    try:
        newer = tuple(int(v) for v in version.split(".")[:2]) >= (3, 1)
    except ValueError:
        newer = False
    return {} if newer else {"float_precision": "round_trip"}


def number_cells(rows: list[str], width: int):
    """(len(rows), width) float64 array of comma-separated rows of decimal numbers, each cell
    the ``float`` of its text (the same bits), an empty cell NaN; None where a cell holds
    anything but digits, ``.``, ``+``, ``-``, ``e``, ``E``, is not a number, or a row is not
    ``width`` cells wide. Read by pandas' C parser: a third of the cost of ``float`` per cell,
    and its converter rounds correctly (``float_precision="round_trip"`` before pandas 3.1)."""
    import io

    import numpy as np
    import pandas as pd

    if not rows:
        return np.empty((0, width))
    text = "\n".join(rows)
    try:
        if text.encode("ascii").translate(None, _NUMBER_BYTES):
            return None  # a cell that is not a plain number
    except UnicodeEncodeError:
        return None
    # each row width cells: none longer than the first (pandas raises), the first width wide
    # (the shape below), and the commas of width-wide rows in all
    if text.count(",") != len(rows) * (width - 1):
        return None
    try:
        cells = pd.read_csv(io.StringIO(text), header=None, dtype=np.float64, engine="c",
                            skip_blank_lines=False, on_bad_lines="error",
                            **_exact_converter(pd.__version__)).to_numpy()
    except (ValueError, pd.errors.ParserError):
        return None
    return cells if cells.shape == (len(rows), width) else None


def write_all(fh, data: bytes) -> None:
    """All of ``data`` to ``fh``, buffered or not (a raw write may take only part of it)."""
    written = fh.write(data)
    while written < len(data):
        data = data[written:]
        written = fh.write(data)
