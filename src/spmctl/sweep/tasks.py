"""What a worker runs: one calibration or one session through the suite's own session code
(``spmctl.experiments.run_twin_session``: the firmware ``spmctl run`` runs), turned into rows.

A task never raises: an exception becomes a row with ``status = "failed"`` and its message, so
the sweep goes on. Recordings go to a temporary folder on the worker and are removed; the rows
are what a sweep keeps. Of the twin's recording only ``TWIN_FILES`` are written: the motion
capture the errors are read back from, the events and the settings (the truth, steps and IMU
tables, megabytes a session that nobody reads before the folder goes, are left out), and as no
file or error of a sweep reads the twin's truth, its twin keeps none (``DigitalTwin(truth=False)``:
the truth and update poses are never solved). Likewise a calibrated firmware's estimation log
(``device/estimation.csv``, the innovations of the filter it runs beside its calibrated model)
is not kept, and that filter, which serves the log alone, does not run.
"""

from __future__ import annotations

import json
import math
import socket
import tempfile
import time
from pathlib import Path

import numpy as np

from spmctl.analysis.metrics import AXES
from spmctl.experiments import calibrate_twin, run_twin_session
from spmctl.sweep.plan import CalibrationTask, SessionTask
from spmctl.twin import DigitalTwin

__all__ = ["ERROR_COLUMNS", "FEATURES", "TWIN_FILES", "run_calibration_task",
           "run_session_task", "build_features"]

TWIN_FILES = ("mocap.csv", "events.csv", "settings.json")
"""The twin's files a sweep's session writes (``twin.recording.TWIN_FILES``)."""

_STATS = ("max", "mean", "p5", "p95")
ERROR_COLUMNS = tuple(f"{axis}_{s}" for axis in AXES for s in _STATS)
"""The error schema, flattened: geodesic_max ... roll_p95 (rad)."""

FEATURES = ("link_angle_rms_deg", "joint_azimuth_rms_deg", "zero_offset_rms_deg",
            "imu_mount_deg", "gyro_bias_dps", "accel_bias_mg", "clock_ppm")
"""What one build realised of each tolerance (the sensitivity analysis regresses on them)."""


def _worker() -> str:
    """The Dask worker running this task, or this host when run in-process."""
    try:
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return socket.gethostname()


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2 * np.pi) - np.pi


def build_features(hardware, seed: int) -> dict:
    """The realised errors of the build ``seed`` of ``hardware``: RMS over the limbs of the
    link-angle, joint-azimuth and zero-offset errors (deg), the IMU mount error (deg), the
    gyro (deg/s) and accelerometer (mg) bias magnitudes, the MCU clock's period error (ppm)."""
    # the build's draws do not depend on the start: "power_up" spares the home pose's solves
    twin = DigitalTwin(hardware, seed=seed, record=False, start="power_up")
    m, nom = twin.mechanism, twin.nominal
    links = np.concatenate([m.alpha1 - nom.alpha1, m.alpha2 - nom.alpha2, m.beta - nom.beta])
    eta0 = 2 * np.pi * np.arange(3) / 3
    err = twin.imu.errors
    g = hardware.gravity
    return {
        "link_angle_rms_deg": math.degrees(float(np.sqrt(np.mean(links ** 2)))),
        "joint_azimuth_rms_deg": math.degrees(float(np.sqrt(np.mean(_wrap(m.eta - eta0) ** 2)))),
        "zero_offset_rms_deg": math.degrees(float(np.sqrt(np.mean(m.zero_offset ** 2)))),
        "imu_mount_deg": math.degrees(float(err.mount.magnitude())),
        "gyro_bias_dps": math.degrees(float(np.linalg.norm(err.gyro_bias))),
        "accel_bias_mg": 1e3 * float(np.linalg.norm(err.accel_bias)) / g,
        "clock_ppm": float(hardware.clock.period_error_ppm),
    }


def _base_row(task: SessionTask, mode: str) -> dict:
    row = {"key": f"{task.key}/{mode}", "point": task.point, "build": task.build,
           "seed": task.seed, "firmware": task.firmware, "loop": task.loop,
           "trial": task.trial, "mode": mode}
    row.update({k: v for k, v in task.values})
    return row


def _failed_rows(task: SessionTask, message: str) -> list[dict]:
    rows = []
    for mode in task.modes:
        row = _base_row(task, mode)
        row.update(status="failed", outcome="error", message=message)
        row.update({c: math.nan for c in ERROR_COLUMNS})
        rows.append(row)
    return rows


def _message(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return f"{type(exc).__name__}: {text}"[:300]


def _host_outcome(folder: Path) -> str:
    """What the host recorded of a session that then raised ("device-error: ...; "), if
    anything: the reason a session ended early is worth more than what failed after it."""
    try:
        meta = json.loads((folder / "meta.json").read_text())
    except (OSError, ValueError):
        return ""
    outcome = meta.get("outcome")
    if not outcome or outcome == "completed":
        return ""
    return f"session {outcome}: {' '.join(str(meta.get('message', '')).split())}; "


def run_calibration_task(task: CalibrationTask) -> dict:
    """Calibrate one build. Returns ``{"key", "calibration" (its dict, or None), "message",
    "elapsed_s", "cpu_s", "worker"}``."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = {"key": task.key, "calibration": None, "message": "", "worker": _worker()}
    try:
        with tempfile.TemporaryDirectory(prefix="spmctl-cal-") as tmp:
            cal = calibrate_twin(task.hardware, task.seed, Path(tmp) / "session",
                                 duration_s=task.duration_s, twin_files=TWIN_FILES)
            out["calibration"] = cal.to_dict()
    except Exception as exc:  # a task records its failure; the sweep goes on
        out["message"] = _message(exc)
    out["elapsed_s"] = time.perf_counter() - t0
    out["cpu_s"] = time.process_time() - c0
    return out


def run_session_task(task: SessionTask, calibration: dict | None = None) -> dict:
    """Run one session (with the calibration result its firmware needs) and return
    ``{"key", "rows", "elapsed_s", "cpu_s", "worker"}``; one row per mode."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = {"key": task.key, "worker": _worker()}
    try:
        rows = _session_rows(task, calibration)
    except Exception as exc:  # a task records its failure; the sweep goes on
        rows = _message(exc)
    out["rows"] = _failed_rows(task, rows) if isinstance(rows, str) else rows
    out["elapsed_s"] = time.perf_counter() - t0
    out["cpu_s"] = time.process_time() - c0
    return out


def _session_rows(task: SessionTask, calibration: dict | None) -> list[dict] | str:
    """The session's rows, or the message of why it has none."""
    if task.calibration is not None and (calibration is None
                                         or calibration.get("calibration") is None):
        why = (calibration or {}).get("message") or "no calibration"
        return f"calibration failed: {why}"
    with tempfile.TemporaryDirectory(prefix="spmctl-sweep-") as tmp:
        cal = None
        if task.calibration is not None:
            # the suite hands its firmware a calibration file: so does the sweep
            cal = str(Path(tmp) / "calibration.json")
            Path(cal).write_text(json.dumps(calibration["calibration"]))
        try:
            res = run_twin_session(task.hardware, task.firmware, task.loop, task.trial,
                                   task.seed, Path(tmp) / "session", calibration=cal,
                                   duration_s=task.duration_s, control=dict(task.control),
                                   twin_files=TWIN_FILES, modes=task.modes, rate_fit=False,
                                   estimation_log=False)  # device/estimation.csv: read by none
        except Exception as exc:  # recorded with what the host saw of the session
            return _host_outcome(Path(tmp) / "session") + _message(exc)
    features = build_features(task.hardware, task.seed)
    rows = []
    for mode in task.modes:
        row = _base_row(task, mode)
        summary = res.errors.get(mode)
        ok = res.outcome == "completed" and summary is not None
        message = res.message or ("" if summary is not None else
                                  res.notes.get("error", f"no {mode} errors"))
        row.update(status="ok" if ok else "failed", outcome=res.outcome,
                   message=" ".join(str(message).split())[:300])
        for axis in AXES:
            for s in _STATS:
                row[f"{axis}_{s}"] = (float(summary[axis][s]) if summary is not None
                                      else math.nan)
        row.update(features)
        rows.append(row)
    return rows
