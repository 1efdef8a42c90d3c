"""spmctl: run, simulate and evaluate coaxial 3-RRR spherical parallel manipulators.

The public API is re-exported here; nothing is computed at import time.
"""

from spmctl.errors import (
    ConfigError,
    GeometryError,
    KinematicsError,
    SpmError,
    TrajectoryError,
    UnreachableError,
)
from spmctl.kinematics.spm import CoaxialSPM

__all__ = [
    "CoaxialSPM",
    "ConfigError",
    "GeometryError",
    "KinematicsError",
    "SpmError",
    "TrajectoryError",
    "UnreachableError",
]
__version__ = "0.1.0"
