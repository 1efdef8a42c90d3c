"""The one exception hierarchy of spmctl, built on the built-in exceptions."""

from __future__ import annotations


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


class LinkLost(SpmError, ConnectionError):
    """The serial link went away (cable pulled, device reset, port closed)."""
