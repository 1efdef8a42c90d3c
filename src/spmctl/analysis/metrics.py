"""Tracking-error metrics and the one error schema that every command reports.

The schema (``error_summary``)::

    {"geodesic": {"max", "mean", "p5", "p95"}, "yaw": {...}, "pitch": {...}, "roll": {...}}

all in rad, statistics of |error|: the geodesic angle |log(R_ref^-1 R)| and the per-axis
yaw-pitch-roll differences wrapped to [-pi, pi) (the seed's tables used unwrapped per-axis
errors; wrapping only changes samples that cross ±pi).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.rotations import geodesic_error, ypr_error

__all__ = ["AXES", "stats", "error_series", "error_summary"]

AXES = ("geodesic", "yaw", "pitch", "roll")


def stats(abs_err) -> dict[str, float]:
    """max, mean, 5th and 95th percentile of |error| (rad) of a 1-D series."""
    e = np.abs(np.asarray(abs_err, dtype=float))
    if e.ndim != 1 or e.size == 0:
        raise ValueError(f"expected a non-empty 1-D error series, got shape {e.shape}")
    return {
        "max": float(np.max(e)),
        "mean": float(np.mean(e)),
        "p5": float(np.percentile(e, 5)),
        "p95": float(np.percentile(e, 95)),
    }


def error_series(rot_ref: Rotation, rot: Rotation) -> dict[str, np.ndarray]:
    """Per-sample errors (rad): geodesic (>= 0) and signed wrapped yaw, pitch, roll."""
    if len(rot_ref) != len(rot):
        raise ValueError(f"reference has {len(rot_ref)} samples, measurement {len(rot)}")
    e = ypr_error(rot_ref, rot)
    return {"geodesic": geodesic_error(rot_ref, rot), "yaw": e[:, 0], "pitch": e[:, 1],
            "roll": e[:, 2]}


def error_summary(rot_ref: Rotation, rot: Rotation) -> dict[str, dict[str, float]]:
    """The error schema for a reference and a measurement sampled at the same times."""
    return {axis: stats(series) for axis, series in error_series(rot_ref, rot).items()}
