"""Kinematic calibration: the as-built geometry identified from a session recorded against
motion capture (``spmctl calibrate``, docs/calibration.md)."""

from spmctl.calibration.fit import (
    STEP_RAD,
    Calibration,
    CalibrationError,
    CalibrationSettings,
    SessionData,
    calibrate,
    calibrate_session,
    evaluate,
    read_session,
    theta_from_counts,
)

__all__ = [
    "STEP_RAD",
    "Calibration",
    "CalibrationError",
    "CalibrationSettings",
    "SessionData",
    "calibrate",
    "calibrate_session",
    "evaluate",
    "read_session",
    "theta_from_counts",
]
