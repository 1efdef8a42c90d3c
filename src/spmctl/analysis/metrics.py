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

from spmctl.rotations import ypr_error

__all__ = ["AXES", "stats", "error_series", "error_summary", "geodesic_series", "compose_rows"]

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


def compose_rows(p, q):
    """Quaternion products p q of (x, y, z, w) rows (4, N), before normalisation: the
    arithmetic of scipy's ``Rotation.__mul__``, in the same order (the same bits)."""
    p0, p1, p2, p3 = p
    q0, q1, q2, q3 = q
    return (p3 * q0 + q3 * p0 + (p1 * q2 - p2 * q1), p3 * q1 + q3 * p1 + (p2 * q0 - p0 * q2),
            p3 * q2 + q3 * p2 + (p0 * q1 - p1 * q0), p3 * q3 - p0 * q0 - p1 * q1 - p2 * q2)


def geodesic_series(rot_ref: Rotation, rot: Rotation) -> np.ndarray:
    """``rotations.geodesic_error(rot_ref, rot)``, ``(rot_ref.inv() * rot).magnitude()``, with
    scipy's composition, normalisation and magnitude written out on whole rows (the same
    bits; scipy's stacked product costs 15 times as much)."""
    r0, r1, r2, r3 = rot_ref.as_quat(canonical=False).reshape(-1, 4).T
    x, y, z, w = compose_rows((-r0, -r1, -r2, r3), rot.as_quat(canonical=False).reshape(-1, 4).T)
    n = np.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    return 2 * np.arctan2(np.sqrt(x * x + y * y + z * z), np.abs(w))


def error_series(rot_ref: Rotation, rot: Rotation) -> dict[str, np.ndarray]:
    """Per-sample errors (rad): geodesic (>= 0) and signed wrapped yaw, pitch, roll."""
    if len(rot_ref) != len(rot):
        raise ValueError(f"reference has {len(rot_ref)} samples, measurement {len(rot)}")
    e = ypr_error(rot_ref, rot)
    return {"geodesic": geodesic_series(rot_ref, rot), "yaw": e[:, 0], "pitch": e[:, 1],
            "roll": e[:, 2]}


def error_summary(rot_ref: Rotation, rot: Rotation) -> dict[str, dict[str, float]]:
    """The error schema for a reference and a measurement sampled at the same times."""
    return {axis: stats(series) for axis, series in error_series(rot_ref, rot).items()}
