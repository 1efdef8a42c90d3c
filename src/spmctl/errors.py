"""The one exception hierarchy of spmctl, built on the built-in exceptions."""

from __future__ import annotations

from pathlib import Path


class SpmError(Exception):
    """Base class of every error raised on purpose by spmctl."""


class GeometryError(SpmError, ValueError):
    """A set of link angles that cannot be built."""


class KinematicsError(SpmError, ValueError):
    """A kinematic problem without a solution (e.g. no forward pose for these actuator angles)."""


class UnreachableError(KinematicsError):
    """A platform orientation that the mechanism cannot reach.

    ``limb`` is the index (0, 1, 2) of the first limb that cannot close, or None.
    """

    def __init__(self, message: str, limb: int | None = None, index: int | None = None):
        super().__init__(message)
        self.limb = limb
        self.index = index


class ConfigError(SpmError, ValueError):
    """Bad settings: an unknown key, a wrong type, a value out of range."""


class Interrupted(KeyboardInterrupt):
    """A stop signal (SIGINT, SIGTERM, SIGHUP) turned into an exception, so that whatever runs
    can stop the device and keep its recording; ``signal_name`` names it. A KeyboardInterrupt
    (not an ``SpmError``): no ``except Exception`` swallows it."""

    def __init__(self, signal_name: str = "SIGINT"):
        super().__init__(signal_name)
        self.signal_name = signal_name


class TrajectoryError(SpmError, ValueError):
    """A trajectory that cannot be executed; ``index`` names the first offending sample."""

    def __init__(self, message: str, index: int | None = None):
        super().__init__(message)
        self.index = index


class PeripheralError(SpmError, RuntimeError):
    """Firmware drove an emulated peripheral (register, bus) in a way its datasheet forbids."""


class CueingError(SpmError, ValueError):
    """A vehicle recording that cannot be read, or a cue the device cannot make."""


class BroadFormatError(SpmError, ValueError):
    """A file that is not a BROAD trial (not a MATLAB file, keys or shapes missing)."""


class OutputError(SpmError, OSError):
    """An output path that cannot be written (``spmctl.files``)."""


class LinkLost(SpmError, ConnectionError):
    """The serial link went away (cable pulled, device reset, port closed)."""


class CalibrationError(SpmError, ValueError):
    """Input that cannot be calibrated from (missing files, too little data, no motion), or a
    calibration file that cannot be read."""


class RunFolderError(SpmError, ValueError):
    """A run folder (or reference) that cannot be read."""


class EstimatorDivergedError(SpmError, ArithmeticError):
    """The seed's EKF state quaternion was pulled through zero (norm 0 after a correction)."""


class BaselineMissingError(SpmError, ImportError):
    """A baseline estimator whose package is not installed."""


class SessionError(SpmError, RuntimeError):
    """The session could not go on (a timeout, a device error); the device was stopped."""


class AlignmentError(SpmError, ValueError):
    """The recording and the reference cannot be aligned (too little overlap, no motion)."""


class MocapFormatError(SpmError, ValueError):
    """A motion-capture file that cannot be read; ``line`` is the 1-based line number or None."""

    def __init__(self, message: str, path: str | Path | None = None, line: int | None = None):
        where = ""
        if path is not None:
            where = f"{path}"
            if line is not None:
                where += f", line {line}"
            where += ": "
        super().__init__(where + message)
        self.path = None if path is None else Path(path)
        self.line = line
