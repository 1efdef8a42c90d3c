"""How a calibration pairs a session with its motion capture and fits (``CalibrationSettings``),
each value checked where it is read."""

from __future__ import annotations

from dataclasses import dataclass

from spmctl.config import check_choice, check_number

__all__ = ["CalibrationSettings"]


@dataclass(frozen=True)
class CalibrationSettings:
    """How ``calibrate`` pairs and fits.

    max_pairs: most telemetry ticks used (evenly subsampled in time beyond it).
    min_pairs: fewest paired ticks for a fit (a 20 s session gives ~1200).
    max_gap_s: ticks whose mocap time falls in a gap between orientation samples longer than
        this (s) are left out (dropouts, frames with too few markers).
    time_degree: degree of the host time -> mocap time polynomial (1: offset and rate; 2 also
        takes the MCU clock's warming drift that a linear clock fit leaves).
    link_prior_deg: 1-sigma of the prior on each link angle and azimuth around nominal (deg):
        weak (4x the 0.5 deg build tolerance of the worst preset), so the data decide wherever
        they carry information; it only settles combinations the session does not excite.
    zero_prior_deg: 1-sigma of the prior on each actuator zero offset (deg); it fixes the
        common part, which trades exactly with the yaw of F.
    loss: ``least_squares`` loss ("soft_l1" against mocap outliers, "linear" for plain LSQ).
    f_scale_rad: residual (rad) beyond which the loss discounts; None: 3x the robust residual
        sigma of the previous pass (0.01 rad in the first pass).
    sigma_floor_rad: lower bound of the residual sigma (rad) that scales the prior rows.
    bound_deg: box bound on every geometric parameter's distance from nominal (deg).
    mocap_vertical, mocap_layout, center_marker, plus_y_marker: how marker exports become
        orientations (``analysis.markers.orientation_from_markers``: ``vertical``,
        ``reference``, ``center``, ``plus_y``); they define the frame F maps into, so the
        analysis that judges the calibrated firmware must use the same ones.
    """

    max_pairs: int = 1500
    min_pairs: int = 100
    max_gap_s: float = 0.05
    time_degree: int = 2
    link_prior_deg: float = 2.0
    zero_prior_deg: float = 2.0
    loss: str = "soft_l1"
    f_scale_rad: float | None = None
    sigma_floor_rad: float = 1e-5
    bound_deg: float = 10.0
    mocap_vertical: str = "lab"
    mocap_layout: str = "median"
    center_marker: str = "Center"
    plus_y_marker: str = "+Y"

    def __post_init__(self):
        own = "CalibrationSettings"
        check_number(own, "max_pairs", self.max_pairs, integer=True, minval=10)
        check_number(own, "min_pairs", self.min_pairs, integer=True, minval=10,
                     maxval=self.max_pairs)
        check_number(own, "max_gap_s", self.max_gap_s, unit="s", above=0)
        check_choice(own, "time_degree", self.time_degree, (1, 2, 3))
        for name in ("link_prior_deg", "zero_prior_deg", "bound_deg"):
            check_number(own, name, getattr(self, name), unit="deg", above=0)
        check_number(own, "sigma_floor_rad", self.sigma_floor_rad, unit="rad", above=0)
        check_number(own, "f_scale_rad", self.f_scale_rad, unit="rad", above=0, none_ok=True)
        check_choice(own, "loss", self.loss, ("linear", "soft_l1", "huber", "cauchy"))
        check_choice(own, "mocap_vertical", self.mocap_vertical, ("lab", "markers"))
        check_choice(own, "mocap_layout", self.mocap_layout, ("median", "first"))
