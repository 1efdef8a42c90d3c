"""External measurement of one session: a motion-capture file against the reference.

What ``spmctl run`` does with each session's VICON-style export, the same way as
``spmctl analyze`` does it with a real one: markers -> orientations (rigid fit, the lab's
vertical, yaw zero from the "Center" and "+Y" markers at home) -> time alignment -> errors.

The headline alignment fits the time *offset* only: the lab's mocap and host clocks agree to a
few ppm, so a device that plays the trajectory at the wrong rate shows as phase drift, as it
would to anyone watching. The offset-and-rate fit is reported beside it; its rate tells how
fast the device really played the trajectory (1.004 = 0.4 % fast).
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd
from scipy.spatial.transform import Rotation

from spmctl.analysis.align import align_time, compare
from spmctl.analysis.markers import orientation_from_markers
from spmctl.analysis.mocap import read_vicon_csv
from spmctl.trajectory import Trajectory

__all__ = ["external_errors"]


def external_errors(traj: Trajectory, mocap_path: Path, t0_hint_true: float | None = None,
                    reference_rotation: Rotation | None = None, rate_fit: bool = True):
    """(error schema, per-sample DataFrame, alignment facts) of a mocap file against ``traj``.

    ``t0_hint_true`` is not used for the result (a lab does not know it); it is only reported
    beside the fitted offset when given. ``reference_rotation``: ``traj.rotation`` where the
    caller has it already. ``rate_fit``: also fit offset and rate (its rate and the p95 at it
    go into the facts, and the offset fit starts from its offset); False: the offset fit alone,
    from the cross-correlation (the same optimum, to rounding; for a caller that keeps only
    the errors).
    """
    measured = orientation_from_markers(read_vicon_csv(mocap_path), vertical="lab")
    if reference_rotation is None:
        reference_rotation = traj.rotation
    # the fits' own RMS are left out: the comparisons below give the errors
    rate = align_time(traj, measured, fit_rate=True, rms=False) if rate_fit else None
    offset_fit = align_time(traj, measured, fit_rate=False, rms=False,
                            coarse_offset_s=None if rate is None else rate.offset_s)
    comp = compare(traj, measured, offset_fit, reference_rotation=reference_rotation)
    frame = comp.to_pandas()
    series = pd.DataFrame({
        "t": frame.t_ref, "ref_yaw": frame.yaw_ref, "ref_pitch": frame.pitch_ref,
        "ref_roll": frame.roll_ref, "yaw": frame.yaw_meas, "pitch": frame.pitch_meas,
        "roll": frame.roll_meas, "geodesic": frame.err_geodesic})
    info = {"offset_s": offset_fit.offset_s}
    if rate is not None:
        rate_comp = compare(traj, measured, rate, reference_rotation=reference_rotation)
        info.update(fitted_rate=rate.rate, fitted_rate_ppm=rate.rate_ppm,
                    geodesic_p95_with_rate_fit=rate_comp.summary["geodesic"]["p95"])
    return comp.summary, series, info
