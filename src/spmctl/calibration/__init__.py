"""Kinematic calibration: the as-built geometry identified from a session recorded against
motion capture (``spmctl calibrate``, docs/calibration.md).

``model``: the ``Calibration`` (per-limb geometry, actuator zero offsets, mocap and marker
frames) and its JSON file; ``session``: pairing a run folder with its motion capture;
``settings``: ``CalibrationSettings``; ``fit``: ``calibrate``, ``evaluate``."""

from spmctl.calibration.fit import calibrate, calibrate_session, evaluate
from spmctl.calibration.model import STEP_RAD, Calibration, theta_from_counts
from spmctl.calibration.session import SessionData, read_session
from spmctl.calibration.settings import CalibrationSettings
from spmctl.errors import CalibrationError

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
