"""Pairing a recorded session with its motion capture: the host run folder's telemetry and
clock queries (``spmctl.runfolder``) and the mocap file (``spmctl.analysis.mocap``:
VICON Nexus CSV or a CSV of time and orientation) become a ``SessionData`` for the fit."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from spmctl.analysis.markers import orientation_from_markers
from spmctl.analysis.mocap import is_vicon_csv, read_orientation_csv, read_vicon_csv
from spmctl.runfolder import check_run_folder, read_clock, read_telemetry
from spmctl.calibration.settings import CalibrationSettings
from spmctl.errors import CalibrationError, MocapFormatError

__all__ = ["SessionData", "read_session"]

_HOME_STATE = 1  # protocol.DeviceState.HOME


@dataclass(frozen=True)
class SessionData:
    """One recorded session, ready to pair.

    t_device: telemetry tick times (s, MCU clock) after homing (N,); t_host: the same ticks on
    the host clock (s) through ``host_from_device`` (N,); counts: step counts since homing
    (N, 3); measured: the motion capture's orientation (``analysis.mocap``);
    host_from_device: (offset s, rate) of ``t_host = offset + rate * t_device``; info: how the
    data were read (rows used, the clock source, the mocap file).
    """

    t_device: np.ndarray
    t_host: np.ndarray
    counts: np.ndarray
    measured: object
    host_from_device: tuple[float, float]
    info: dict = field(default_factory=dict)


def _fit_host_from_device(t_dev: np.ndarray, t_host: np.ndarray) -> tuple[float, float]:
    """Robust line t_host = a + b t_device (two passes, residuals beyond 5 MAD dropped)."""
    keep = np.ones(len(t_dev), dtype=bool)
    coef = None
    for _ in range(2):
        coef = np.polyfit(t_dev[keep], t_host[keep], 1)
        r = t_host - np.polyval(coef, t_dev)
        mad = float(np.median(np.abs(r[keep] - np.median(r[keep])))) * 1.4826
        keep = np.abs(r - np.median(r[keep])) <= max(5.0 * mad, 1e-4)
        if keep.sum() < 2:
            break
    return float(coef[1]), float(coef[0])


def read_session(run_dir: str | Path, mocap: str | Path,
                 settings: CalibrationSettings | None = None) -> SessionData:
    """Read a host run folder (telemetry.csv, clock.csv) and a motion-capture file (VICON
    Nexus CSV or a CSV of time and orientation). Raises ``CalibrationError`` (or the readers'
    ``RunFolderError`` / ``MocapFormatError``, all ``ValueError``) naming what is wrong."""
    s = settings or CalibrationSettings()
    run_dir, mocap = Path(run_dir), Path(mocap)
    if not run_dir.is_dir():
        raise CalibrationError(f"run folder {run_dir} is not a folder")
    if not (run_dir / "telemetry.csv").is_file():
        raise CalibrationError(f"{run_dir} has no telemetry.csv: not a host run folder")
    if not mocap.is_file():
        raise CalibrationError(f"motion-capture file {mocap} does not exist")
    check_run_folder(run_dir)
    tel = read_telemetry(run_dir)  # and the clock queries: all the fit reads of the folder
    if len(tel) == 0:
        raise CalibrationError(f"{run_dir / 'telemetry.csv'} holds no rows")
    home = np.flatnonzero(tel.state == _HOME_STATE)
    # counts restart at 0 when homing ends: use the ticks after the last HOME row (+1 tick)
    first = int(home[-1]) + 2 if home.size else 0
    info = {"run_dir": str(run_dir), "mocap": str(mocap), "telemetry_rows": len(tel),
            "homed_in_session": bool(home.size)}
    t_dev = tel.t_device[first:]
    t_h = tel.t_host[first:]
    counts = tel.counts[first:]
    if len(t_dev) < 2:
        raise CalibrationError(f"{run_dir / 'telemetry.csv'}: no telemetry after homing "
                               f"(homing ends at row {first})")
    bad = np.flatnonzero(np.diff(t_dev) <= 0)
    if bad.size:
        raise CalibrationError(f"{run_dir / 'telemetry.csv'}: t_device does not increase at "
                               f"data row {first + int(bad[0]) + 2} "
                               f"({t_dev[bad[0] + 1]:.6f} s)")
    if not (np.all(np.isfinite(t_dev)) and np.all(np.isfinite(t_h))):
        raise CalibrationError(f"{run_dir / 'telemetry.csv'}: non-finite times")
    # device time -> host time
    c = read_clock(run_dir)
    src = "telemetry t_host"
    if len(c.get("t_device", [])) >= 2:
        mid = 0.5 * (c["t_host_send"] + c["t_host_recv"])
        rtt = c["t_host_recv"] - c["t_host_send"]
        ok = np.isfinite(mid) & np.isfinite(c["t_device"]) & (rtt >= 0)
        if ok.sum() >= 2:
            lim = np.median(rtt[ok]) + max(3.0 * np.median(np.abs(rtt[ok] - np.median(rtt[ok]))),
                                           1e-3)
            ok &= rtt <= lim
        if ok.sum() >= 2 and np.ptp(c["t_device"][ok]) >= 1.0:
            offset, rate = _fit_host_from_device(c["t_device"][ok], mid[ok])
            src = f"clock.csv ({int(ok.sum())} round trips)"
    if src == "telemetry t_host":
        offset, rate = _fit_host_from_device(tel.t_device, tel.t_host)
    if not 0.9 < rate < 1.1:
        raise CalibrationError(f"device clock runs at {rate:.4f} host seconds per second: "
                               "the clock records are inconsistent")
    info["clock_source"] = src
    info["ticks_after_homing"] = len(t_dev)
    try:  # one read of the file on the usual path (is_vicon_csv reads and scans it too)
        markers = read_vicon_csv(mocap)
    except MocapFormatError:
        if is_vicon_csv(mocap):
            raise
        markers = None  # not a Nexus export: a CSV of time and orientation
    if markers is not None:
        measured = orientation_from_markers(markers, center=s.center_marker,
                                            plus_y=s.plus_y_marker, reference=s.mocap_layout,
                                            vertical=s.mocap_vertical)
        info["mocap_format"] = "vicon"
        info["mocap_frames"] = len(markers)
    else:
        measured = read_orientation_csv(mocap)
        info["mocap_format"] = "orientation"
    info["mocap_samples"] = len(measured)
    return SessionData(t_dev, offset + rate * t_dev, counts, measured, (offset, rate), info)
