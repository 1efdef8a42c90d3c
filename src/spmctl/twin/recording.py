"""Writing a twin's recording to a folder (I/O only; the numbers come from ``Recording``).

Files (CSV with a header line; SI units named in each column):

* ``truth.csv``: the truth at the physics rate: ``t_true_s, t_device_s, qx, qy, qz, qw``
  (platform -> base), ``yaw_rad, pitch_rad, roll_rad``, true actuator angles ``theta{i}_rad``,
  firmware ``count{i}`` and rotor positions ``rotor{i}_usteps``.
* ``steps.csv``: every speed update (control tick): ``t_device_s, t_true_s``, commanded and
  produced rates ``cmd{i}_usteps_s, out{i}_usteps_s``, ``count{i}``, and the true pose's YPR.
* ``imu.csv``: ``t_device_s, t_true_s, gyro_{x,y,z}_rad_s, accel_{x,y,z}_m_s2`` (sensor frame).
* ``mocap.csv``: the VICON Nexus-style "Trajectories" export (mm).
* ``events.csv``: stalls of the faulty generator and slips (``kind, t_device_s, motor,
  microsteps, duration_s``).
* ``settings.json``: the settings and the seed.

``write_recording(..., files=...)`` writes only some of them (``TWIN_FILES`` names them all):
the sweep keeps what its analysis reads back (``mocap.csv``) and the small ones, not the
truth, steps and IMU tables that nobody reads before its temporary folder goes. The truth and
steps tables need a twin that kept its truth (``DigitalTwin(truth=True)``, ``needs_truth``).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from spmctl.files import atomic_write, format_csv_rows, write_text
from spmctl.rotations import ypr_from_rotation
from spmctl.twin.mocap import write_vicon_csv
from spmctl.twin.settings import TwinSettings, settings_to_dict
from spmctl.twin.twin import Recording

__all__ = ["TRUTH_FILES", "TWIN_FILES", "check_files", "needs_truth", "write_recording"]

TWIN_FILES = ("truth.csv", "steps.csv", "imu.csv", "mocap.csv", "events.csv",
              "settings.json")
"""The files of a twin's recording, in the order ``write_recording`` writes them."""

TRUTH_FILES = ("truth.csv", "steps.csv")
"""The files written from the truth record and the speed updates (``Recording.truth``,
``.updates``): a twin built with ``truth=False`` has neither."""


def _save(path: Path, header: list[str], cols: list[np.ndarray], fmt: list[str]) -> None:
    data = np.column_stack(cols) if cols and len(cols[0]) else np.empty((0, len(header)))
    with atomic_write(path, "w", newline="") as fh:  # what np.savetxt writes, faster
        fh.write(",".join(header) + "\n" + format_csv_rows(data, fmt))


def check_files(files: tuple[str, ...] | None) -> set[str]:
    """The set of ``files`` (default all of ``TWIN_FILES``); ValueError naming any other."""
    want = set(TWIN_FILES if files is None else files)
    if want - set(TWIN_FILES):
        raise ValueError(f"unknown recording file(s) {sorted(want - set(TWIN_FILES))}; "
                         f"choose from {', '.join(TWIN_FILES)}")
    return want


def needs_truth(files: tuple[str, ...] | None) -> bool:
    """Whether writing ``files`` (default all of ``TWIN_FILES``) needs the truth record."""
    return bool(check_files(files) & set(TRUTH_FILES))


def write_recording(rec: Recording, out_dir: str | Path, settings: TwinSettings,
                    seed: int, files: tuple[str, ...] | None = None) -> list[Path]:
    """Write ``rec`` into ``out_dir`` (created if needed); returns the files written.
    ``files``: which of ``TWIN_FILES`` to write (default all)."""
    want = check_files(files)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [_write(name, rec, out, settings, seed) for name in TWIN_FILES if name in want]


def _write(name: str, rec: Recording, out: Path, settings: TwinSettings, seed: int) -> Path:
    """Write one file of the recording into ``out``; returns its path."""
    p = out / name
    if name == "truth.csv":
        _truth(p, rec)
    elif name == "steps.csv":
        _steps(p, rec)
    elif name == "imu.csv":
        im = rec.imu
        _save(p, ["t_device_s", "t_true_s", "gyro_x_rad_s", "gyro_y_rad_s", "gyro_z_rad_s",
                  "accel_x_m_s2", "accel_y_m_s2", "accel_z_m_s2"],
              [im.t_device, im.t_true, *im.gyro.T, *im.accel.T],
              ["%.6f", "%.6f"] + ["%.8f"] * 6)
    elif name == "mocap.csv":
        write_vicon_csv(p, rec.mocap, settings.mocap.subject)
    elif name == "events.csv":
        with atomic_write(p, "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["kind", "t_device_s", "motor", "microsteps", "duration_s"])
            for e in rec.events:
                w.writerow([e.kind, f"{e.t_device:.6f}", e.motor, f"{e.microsteps:g}",
                            f"{e.duration_s:.6f}"])
    else:
        write_text(p, json.dumps({"seed": seed, "settings": settings_to_dict(settings)},
                                 indent=2))
    return p


def _truth(p: Path, rec: Recording) -> None:
    tr = rec.truth
    q = tr.rotation.as_quat().reshape(-1, 4)
    ypr = ypr_from_rotation(tr.rotation).reshape(-1, 3)
    _save(p, ["t_true_s", "t_device_s", "qx", "qy", "qz", "qw", "yaw_rad", "pitch_rad",
              "roll_rad"] + [f"theta{i}_rad" for i in range(3)] + [f"count{i}" for i in range(3)]
          + [f"rotor{i}_usteps" for i in range(3)],
          [tr.t_true, tr.t_device, *q.T, *ypr.T, *tr.theta.T, *tr.counts.T, *tr.rotor.T],
          ["%.6f", "%.6f"] + ["%.12f"] * 4 + ["%.9f"] * 6 + ["%d"] * 3 + ["%.4f"] * 3)


def _steps(p: Path, rec: Recording) -> None:
    up = rec.updates
    yu = ypr_from_rotation(up.rotation).reshape(-1, 3) if len(up.t_device) else np.empty((0, 3))
    _save(p, ["t_device_s", "t_true_s"] + [f"cmd{i}_usteps_s" for i in range(3)]
          + [f"out{i}_usteps_s" for i in range(3)] + [f"count{i}" for i in range(3)]
          + ["yaw_rad", "pitch_rad", "roll_rad"],
          [up.t_device, up.t_true, *up.commanded.T, *up.produced.T, *up.counts.T, *yu.T],
          ["%.6f", "%.6f"] + ["%.4f"] * 6 + ["%d"] * 3 + ["%.9f"] * 3)
