"""Workspace analysis: how far the platform can tilt in every direction.

Every orientation splits into a turn about the base z axis (yaw) after a tilt of the platform
normal by ``tilt`` towards the direction ``azimuth`` (measured in the platform frame from +x):

    R = Rz(yaw) * Rot(axis = (-sin azimuth, cos azimuth, 0), angle = tilt)

Along each ray ``tilt = 0 -> 90°`` the first pose that fails a criterion bounds the workspace in
that direction:

* **geometric**: a limb cannot close, or the pose crosses the parallel singularity
  (det A changes sign), i.e. the device's assembly mode ends;
* **dexterity**: the Jacobian's condition number exceeds ``max_cond``;
* **separation** (the seed firmware's safety rule): two neighbouring actuator arms come closer
  than ``min_gap`` (the arms are 120° apart at home).

Reachability depends only on the platform normal seen from the platform, so yaw does not change
the limits; they are computed over several yaws anyway and the minimum taken, as a check.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.files import save_figure
from spmctl.kinematics.spm import CoaxialSPM
from spmctl.rotations import rotation_from_yaw_tilt

__all__ = ["WorkspaceResult", "analyse_workspace"]

_CRITERIA = ("geometric", "dexterity", "separation")


@dataclass(frozen=True)
class WorkspaceResult:
    """Tilt limits (rad) per tilt direction, minimum over the yaws sampled.

    ``azimuth`` (D,) rad; ``geometric``, ``dexterity``, ``separation`` (D,) rad: the largest tilt
    reachable along each direction under each criterion (dexterity and separation include the
    geometric limit). ``max_cond`` and ``min_gap`` (rad) are the thresholds used.
    """

    spm: CoaxialSPM
    azimuth: np.ndarray
    geometric: np.ndarray
    dexterity: np.ndarray
    separation: np.ndarray
    max_cond: float
    min_gap: float
    yaws: np.ndarray = field(repr=False)
    yaw_spread: float = 0.0
    """Largest difference (rad) between yaws of the geometric limit in any direction."""

    @property
    def min_tilt_limit(self) -> float:
        """The largest tilt (rad) reachable in every direction (and at every yaw)."""
        return float(np.min(self.geometric))

    @property
    def min_tilt_limit_dexterity(self) -> float:
        return float(np.min(self.dexterity))

    @property
    def min_tilt_limit_separation(self) -> float:
        return float(np.min(self.separation))

    def to_dict(self) -> dict:
        """Summary for ``--json`` (degrees, as a designer reads them)."""
        deg = math.degrees
        return {
            "geometry_deg": {"alpha1": deg(self.spm.alpha1), "alpha2": deg(self.spm.alpha2),
                             "beta": deg(self.spm.beta)},
            "actuator_origin_deg": deg(self.spm.actuator_origin),
            "min_tilt_limit_deg": deg(self.min_tilt_limit),
            "min_tilt_limit_dexterity_deg": deg(self.min_tilt_limit_dexterity),
            "min_tilt_limit_separation_deg": deg(self.min_tilt_limit_separation),
            "max_tilt_limit_deg": deg(float(np.max(self.geometric))),
            "worst_azimuth_deg": deg(float(self.azimuth[np.argmin(self.geometric)])),
            "max_cond": self.max_cond,
            "min_actuator_gap_deg": deg(self.min_gap),
            "directions": int(len(self.azimuth)),
            "yaws": int(len(self.yaws)),
            "yaw_spread_deg": deg(self.yaw_spread),
        }

    def to_pandas(self):
        import pandas as pd

        return pd.DataFrame({
            "azimuth_deg": np.degrees(self.azimuth),
            "geometric_deg": np.degrees(self.geometric),
            "dexterity_deg": np.degrees(self.dexterity),
            "separation_deg": np.degrees(self.separation),
        })

    def plot(self, path=None):
        """Polar plot of the three tilt limits (degrees) against tilt direction; a matplotlib
        ``Figure`` (no backend chosen), also written as PNG when ``path`` is given."""
        from matplotlib.figure import Figure

        az = np.append(self.azimuth, self.azimuth[0])
        fig = Figure(figsize=(6.5, 6.5))
        ax = fig.add_subplot(projection="polar")
        for data, label, style in ((self.geometric, "geometric", "-"),
                                   (self.dexterity, f"dexterity (cond ≤ {self.max_cond:g})",
                                    "--"),
                                   (self.separation,
                                    f"arm gap ≥ {math.degrees(self.min_gap):g}°", ":")):
            ax.plot(az, np.degrees(np.append(data, data[0])), style, label=label)
        ax.plot(az, np.full_like(az, 40.0), color="0.5", lw=0.8, label="40° requirement")
        ax.set_title(f"Reachable tilt (deg) by tilt direction\n{self.spm!r}", fontsize=10)
        ax.legend(loc="lower left", bbox_to_anchor=(-0.1, -0.15), fontsize=8)
        fig.tight_layout()
        if path is not None:
            save_figure(fig, path, dpi=120)
        return fig


def _failures(spm: CoaxialSPM, rot: Rotation, max_cond: float, min_gap: float) -> np.ndarray:
    """Per pose, which criteria fail: (N, 3) bool in the order of ``_CRITERIA``."""
    m = rot.as_matrix()
    theta, disc = spm._ipk_matrices(m, raise_unreachable=False)
    closes = np.all(disc >= 0.0, axis=1)
    v = np.einsum("nij,kj->nki", m, spm.v_home)
    w = spm.intermediate_axes(theta)
    a = np.cross(w, v)
    b = np.einsum("nki,nki->nk", np.cross(np.array([0.0, 0.0, -1.0]), w), v)
    same_side = np.sign(np.linalg.det(a)) == spm._home_det_sign
    geometric_fail = ~(closes & same_side & np.all(b < 0.0, axis=1))
    cond = np.full(len(m), np.inf)
    ok = ~geometric_fail
    if np.any(ok):
        jac = a[ok] / b[ok][..., None]
        cond[ok] = np.linalg.cond(jac)
    dext_fail = geometric_fail | ~(cond <= max_cond)
    # arm of actuator i sits at eta_i - theta_i; gap to the next arm going round
    gaps = (2.0 * np.pi / 3.0 + theta - np.roll(theta, -1, axis=1)) % (2.0 * np.pi)
    # arms that have not crossed leave three gaps that go once round; crossed arms do not
    crossed = np.abs(gaps.sum(axis=1) - 2.0 * np.pi) > 1e-6
    sep_fail = geometric_fail | crossed | np.any(gaps < min_gap, axis=1)
    return np.stack([geometric_fail, dext_fail, sep_fail], axis=1)


def analyse_workspace(spm: CoaxialSPM, directions: int = 360, yaws: int = 8,
                      max_cond: float = 10.0, min_gap_deg: float = 25.0,
                      max_tilt_deg: float = 90.0, coarse_step_deg: float = 0.5,
                      tol_deg: float = 1e-3) -> WorkspaceResult:
    """Tilt limits along ``directions`` azimuths, minimum over ``yaws`` yaw angles.

    Each ray is scanned at ``coarse_step_deg`` from home for the first failing pose, then the
    boundary is refined by bisection to ``tol_deg``. A limit equal to ``max_tilt_deg`` means the
    ray never failed.
    """
    for name, value, low in (("directions", directions, 1), ("yaws", yaws, 1)):
        if int(value) != value or value < low:
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    if not max_cond > 1.0:
        raise ValueError(f"max_cond must be > 1 (1 is an isotropic Jacobian), got {max_cond!r}")
    if not 0.0 <= min_gap_deg < 120.0:
        raise ValueError(f"min_gap_deg must lie in [0, 120), got {min_gap_deg!r}")
    az = np.arange(directions) * 2.0 * np.pi / directions
    yaw_values = np.arange(yaws) * 2.0 * np.pi / yaws
    max_tilt = math.radians(max_tilt_deg)
    coarse = np.arange(0.0, max_tilt + 1e-12, math.radians(coarse_step_deg))
    # rays: (yaw, azimuth) pairs
    yy, aa = np.meshgrid(yaw_values, az, indexing="ij")
    yy, aa = yy.ravel(), aa.ravel()
    n_rays = len(yy)
    # coarse scan: (rays, tilts)
    tt = np.broadcast_to(coarse, (n_rays, len(coarse)))
    fails = _failures(spm, rotation_from_yaw_tilt(np.repeat(yy, len(coarse)), np.repeat(aa, len(coarse)),
                                         tt.ravel()), max_cond, math.radians(min_gap_deg))
    fails = fails.reshape(n_rays, len(coarse), 3)
    limits = np.empty((n_rays, 3))
    for c in range(3):
        f = fails[:, :, c]
        any_fail = f.any(axis=1)
        first = np.where(any_fail, f.argmax(axis=1), len(coarse))
        lo = np.where(first > 0, coarse[np.maximum(first - 1, 0)], 0.0)
        hi = np.where(any_fail, coarse[np.minimum(first, len(coarse) - 1)], max_tilt)
        # bisection on the bracket [last good, first bad]
        refine = any_fail & (first > 0)
        steps = int(math.ceil(math.log2(math.radians(coarse_step_deg) / math.radians(tol_deg))))
        for _ in range(max(steps, 1)):
            if not np.any(refine):
                break
            mid = 0.5 * (lo + hi)
            fm = _failures(spm, rotation_from_yaw_tilt(yy[refine], aa[refine], mid[refine]), max_cond,
                           math.radians(min_gap_deg))[:, c]
            lo_r, hi_r = lo[refine], hi[refine]
            lo_r[~fm] = mid[refine][~fm]
            hi_r[fm] = mid[refine][fm]
            lo[refine], hi[refine] = lo_r, hi_r
        limits[:, c] = np.where(any_fail, lo, max_tilt)
    limits = limits.reshape(len(yaw_values), directions, 3)
    spread = float(np.max(np.ptp(limits[:, :, 0], axis=0)))
    per_dir = limits.min(axis=0)
    return WorkspaceResult(spm=spm, azimuth=az, geometric=per_dir[:, 0],
                           dexterity=per_dir[:, 1], separation=per_dir[:, 2], max_cond=max_cond,
                           min_gap=math.radians(min_gap_deg), yaws=yaw_values, yaw_spread=spread)
