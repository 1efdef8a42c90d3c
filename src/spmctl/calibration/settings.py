"""How a calibration pairs a session with its motion capture and fits (``CalibrationSettings``),
each value checked where it is read."""

from __future__ import annotations

from dataclasses import dataclass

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
        orientations (``analysis.mocap.orientation_from_markers``: ``vertical``,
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
        if not isinstance(self.max_pairs, int) or self.max_pairs < 10:
            raise ValueError(f"max_pairs must be an integer >= 10, got {self.max_pairs!r}")
        if not isinstance(self.min_pairs, int) or not 10 <= self.min_pairs <= self.max_pairs:
            raise ValueError(f"min_pairs must be an integer in [10, max_pairs], got "
                             f"{self.min_pairs!r}")
        if not self.max_gap_s > 0:
            raise ValueError(f"max_gap_s must be positive (s), got {self.max_gap_s!r}")
        if self.time_degree not in (1, 2, 3):
            raise ValueError(f"time_degree must be 1, 2 or 3, got {self.time_degree!r}")
        for name in ("link_prior_deg", "zero_prior_deg", "sigma_floor_rad", "bound_deg"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}")
        if self.f_scale_rad is not None and not self.f_scale_rad > 0:
            raise ValueError(f"f_scale_rad must be positive (rad) or None, got "
                             f"{self.f_scale_rad!r}")
        if self.loss not in ("linear", "soft_l1", "huber", "cauchy"):
            raise ValueError(f"unknown loss {self.loss!r}")
        if self.mocap_vertical not in ("lab", "markers"):
            raise ValueError(f"mocap_vertical must be 'lab' or 'markers', got "
                             f"{self.mocap_vertical!r}")
        if self.mocap_layout not in ("median", "first"):
            raise ValueError(f"mocap_layout must be 'median' or 'first', got "
                             f"{self.mocap_layout!r}")
