"""The results store of a sweep folder: rows written as they arrive, resumable.

```
OUT/sweep.json          what the folder holds: the spec's fingerprint, the planned rows
OUT/spec.toml           a copy of the spec
OUT/results.csv         one row per (session, mode), appended and flushed as results arrive
OUT/calibrations.jsonl  one identified calibration per line (so a resume does not redo them)
OUT/timings.csv         per task: where it ran, wall and CPU seconds (not part of the table)
OUT/results.parquet     with ``parquet=True``: the same table in Parquet, in plan order,
                        rewritten whole (atomically) whenever the store closes: at the end,
                        on an interruption, and after a resume
```

``results.csv`` is the journal (a Parquet file cannot be appended to): every row is there the
moment its task completes, and a resume reads it; ``results.parquet`` is the table taken from it
each time the store closes, so it never holds a row the journal lacks, and a sweep killed
outright leaves the previous one (``--resume`` brings it up to date).

A row is written once: the store keeps the keys it holds and ignores a second copy (a task a
dead worker had finished and Dask ran again). An interrupted write leaves at most one partial
last line, which opening the store again removes.
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

import pandas as pd

from spmctl.errors import ConfigError
from spmctl.files import atomic_write
from spmctl.sweep.plan import Plan
from spmctl.sweep.tasks import ERROR_COLUMNS, FEATURES

__all__ = ["ResultStore", "columns", "read_results", "write_parquet", "has_parquet"]

_BASE = ("key", "point", "build", "seed", "firmware", "loop", "trial", "mode", "status",
         "outcome", "message")


def columns(plan: Plan) -> list[str]:
    """The table's columns: identity, the varied and drawn values, outcome, errors, features."""
    spec = plan.spec
    return [*_BASE, *spec.vary, *spec.draw, *ERROR_COLUMNS, *FEATURES]


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(value)
    return str(value)


def _trim_partial_line(path: Path) -> None:
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with path.open("r+b") as fh:
            fh.truncate(data.rfind(b"\n") + 1)


def _has_rows(path: Path) -> bool:
    """Whether a results file holds anything beyond its header."""
    if not path.exists():
        return False
    with path.open("rb") as fh:
        return len(fh.read(1 << 16).split(b"\n", 1)[-1].strip()) > 0


class ResultStore:
    """Rows of one sweep in ``folder``. ``resume=False`` refuses a folder that already holds
    results; ``resume=True`` refuses one that holds another sweep's."""

    def __init__(self, folder: str | Path, plan: Plan, spec_text: str = "",
                 resume: bool = False, parquet: bool = False):
        self.folder = Path(folder)
        # a resumed sweep keeps the Parquet copy it started with up to date, asked or not
        parquet = parquet or (resume and (self.folder / "results.parquet").exists())
        if parquet and not has_parquet():
            raise ConfigError("Parquet output needs pyarrow: pip install 'spmctl[sweep]'")
        self.plan = plan
        self.parquet = parquet
        self.columns = columns(plan)
        self.path = self.folder / "results.csv"
        self.cal_path = self.folder / "calibrations.jsonl"
        self.timing_path = self.folder / "timings.csv"
        meta_path = self.folder / "sweep.json"
        if self.folder.exists() and not self.folder.is_dir():
            raise ConfigError(f"{self.folder} exists and is not a folder")
        digest = plan.spec.digest()
        if meta_path.exists():
            try:
                meta = json.loads(meta_path.read_text())
            except (OSError, ValueError) as exc:
                raise ConfigError(f"{meta_path}: unreadable ({exc})") from None
            if not resume and (meta.get("digest") != digest or _has_rows(self.path)):
                raise ConfigError(f"{self.folder} already holds a sweep; use --resume to "
                                  f"finish it or choose another --out")
            if meta.get("digest") != digest:
                raise ConfigError(f"{self.folder} holds a different sweep (spec "
                                  f"{meta.get('digest')}, this one {digest}); choose another "
                                  f"--out")
        self.folder.mkdir(parents=True, exist_ok=True)
        if not meta_path.exists():
            tmp = meta_path.with_suffix(".tmp")
            tmp.write_text(json.dumps({"digest": digest, "name": plan.spec.name,
                                       "rows": len(plan.row_keys), "columns": self.columns},
                                      indent=2))
            tmp.replace(meta_path)
            if spec_text:
                (self.folder / "spec.toml").write_text(spec_text)
        self.done: set[str] = set()
        if self.path.exists():
            _trim_partial_line(self.path)
            with self.path.open(newline="") as fh:
                reader = csv.reader(fh)
                header = next(reader, None)
                if header is not None and header != self.columns:
                    raise ConfigError(f"{self.path}: columns differ from this sweep's")
                self.done = {r[0] for r in reader if r}
        self.calibrations: dict[str, dict] = {}
        if self.cal_path.exists():
            _trim_partial_line(self.cal_path)
            for line in self.cal_path.read_text().splitlines():
                if line.strip():
                    entry = json.loads(line)
                    self.calibrations[entry["key"]] = entry
        new = not self.path.exists() or self.path.stat().st_size == 0
        self._fh = self.path.open("a", newline="")
        self._writer = csv.writer(self._fh)
        if new:
            self._writer.writerow(self.columns)
            self._fh.flush()
        new_t = not self.timing_path.exists()
        self._tfh = self.timing_path.open("a", newline="")
        self._twriter = csv.writer(self._tfh)
        if new_t:
            self._twriter.writerow(["key", "worker", "elapsed_s", "cpu_s"])

    # ------------------------------------------------------------------ writing
    def add_rows(self, rows: list[dict]) -> int:
        """Append the rows not yet held; returns how many were new."""
        n = 0
        for row in rows:
            if row["key"] in self.done:
                continue
            self._writer.writerow([_cell(row.get(c)) for c in self.columns])
            self.done.add(row["key"])
            n += 1
        self._fh.flush()
        os.fsync(self._fh.fileno())
        return n

    def add_calibration(self, result: dict) -> None:
        if result["key"] in self.calibrations:
            return
        self.calibrations[result["key"]] = result
        with self.cal_path.open("a") as fh:
            fh.write(json.dumps({k: result.get(k) for k in ("key", "calibration", "message")})
                     + "\n")

    def add_timing(self, res: dict) -> None:
        """Where and how long a task ran (wall and CPU seconds on its worker)."""
        self._twriter.writerow([res["key"], res["worker"], f"{res['elapsed_s']:.4f}",
                                f"{res.get('cpu_s', float('nan')):.4f}"])
        self._tfh.flush()

    def pending_sessions(self):
        """The session tasks with a row still missing."""
        return [s for s in self.plan.sessions
                if not all(k in self.done for k in s.row_keys())]

    def close(self) -> None:
        """Close the journal; with ``parquet``, (re)write ``results.parquet`` from it."""
        if self._fh.closed:
            return
        self._fh.close()
        self._tfh.close()
        if self.parquet:
            write_parquet(self.folder, self.plan)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def table(self) -> pd.DataFrame:
        return read_results(self.folder, self.plan)


def read_results(folder: str | Path, plan: Plan | None = None,
                 parquet: bool = False) -> pd.DataFrame:
    """The table of a sweep folder, in plan order when ``plan`` is given (else by key), from
    its journal, or from ``results.parquet`` with ``parquet``."""
    if parquet:
        path = Path(folder) / "results.parquet"
        if not path.exists():
            raise ConfigError(f"{folder} holds no results.parquet")
        return pd.read_parquet(path, engine="pyarrow")
    path = Path(folder) / "results.csv"
    if not path.exists():
        raise ConfigError(f"{folder} holds no results.csv")
    exact = {} if int(pd.__version__.split(".")[0]) >= 3 else {"float_precision": "round_trip"}
    df = pd.read_csv(path, keep_default_na=False, **exact,
                     na_values={c: [""] for c in (*ERROR_COLUMNS, *FEATURES)})
    df = df.drop_duplicates("key")
    if plan is not None:
        order = {k: i for i, k in enumerate(plan.row_keys)}
        df = df.assign(_o=df.key.map(order)).sort_values("_o").drop(columns="_o")
    else:
        df = df.sort_values("key")
    return df.reset_index(drop=True)


def has_parquet() -> bool:
    """Whether pandas can write Parquet here (pyarrow, in the ``sweep`` extra)."""
    import importlib.util

    return importlib.util.find_spec("pyarrow") is not None


def write_parquet(folder: str | Path, plan: Plan | None = None) -> Path:
    """``folder/results.parquet`` from the journal (``results.csv``), whole or not at all."""
    path = Path(folder) / "results.parquet"
    table = read_results(folder, plan)
    with atomic_write(path, "wb") as fh:
        table.to_parquet(fh, index=False, engine="pyarrow")
    return path
