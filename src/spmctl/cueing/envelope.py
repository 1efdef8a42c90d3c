"""The device's true limits, as a motion cue must respect them, and the check through the
kinematics that no output leaves them.

* **Workspace**: the largest tilt along each tilt direction under the arm-gap rule (two
  neighbouring arms never closer than ``min_gap_deg``, the firmware's safety rule) and the
  dexterity limit ``max_cond``, from ``kinematics.workspace.analyse_workspace``, less a margin.
* **Actuator rate**: ``|J(R) omega| <= rate_share * max_rate`` per actuator (the firmware's
  step-rate limit; the rest is left to the closed loop's corrections).
* **Actuator acceleration**: the change of actuator rate from one 20 ms tick to the next,
  ``<= accel_share * sqrt(2 a L) * step``: a speed step ``dv`` makes a stepper with torque-limited
  acceleration ``a`` (microsteps/s²) lag ``dv² / 2a`` behind its step train, and it pulls out
  of step at a lag of ``L`` microsteps (``twin.settings.StepperSettings``).

``check`` evaluates the final trajectory with the exact inverse kinematics, the Jacobian and the
arm gaps of the actuator angles; ``enforce`` makes any orientation sequence respect the limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.control.limits import DEVICE_LIMITS
from spmctl.config import check_number
from spmctl.errors import CueingError
from spmctl.kinematics.spm import CoaxialSPM
from spmctl.kinematics.workspace import analyse_workspace
from spmctl.rotations import rotation_from_yaw_tilt
from spmctl.twin.settings import StepperSettings
from spmctl.units import TICK_S

__all__ = ["DeviceEnvelope", "EnvelopeCheck", "tilt_of", "arm_gaps", "actuator_path"]

"""The firmware's control tick (s): one speed change per tick."""


def arm_gaps(theta: np.ndarray) -> np.ndarray:
    """Gap (rad) from each actuator arm to the next going round: (120° + θ_i − θ_i+1) mod 360°
    (docs/conventions.md), shape (N, 3)."""
    return (2.0 * math.pi / 3.0 + theta - np.roll(theta, -1, axis=-1)) % (2.0 * math.pi)


def tilt_of(rot: Rotation) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split ``R = Rz(yaw) * tilt(azimuth, tilt)`` (kinematics.workspace): (yaw, azimuth, tilt)
    in rad, each (N,). The vertical seen from the platform is
    ``R^T e_z = (-sin tilt cos az, -sin tilt sin az, cos tilt)``."""
    n = rot.inv().apply(np.array([0.0, 0.0, 1.0]))
    n = np.atleast_2d(n)
    tilt = np.arccos(np.clip(n[:, 2], -1.0, 1.0))
    az = np.arctan2(-n[:, 1], -n[:, 0])
    az = np.where(tilt > 1e-12, az, 0.0)
    rest = rot * rotation_from_yaw_tilt(np.zeros_like(az), az, tilt).inv()
    yaw = rest.as_rotvec().reshape(-1, 3)[:, 2]
    return yaw, az, tilt


def actuator_path(spm: CoaxialSPM, rot: Rotation) -> np.ndarray:
    """Actuator angles (rad) along a sequence of orientations, (N, 3), continuous in time (no
    jumps of 2 pi) and starting nearest the actuator origin."""
    theta = np.atleast_2d(spm.ipk(rot))
    origin = spm.actuator_origin
    theta[0] = origin + (theta[0] - origin + math.pi) % (2.0 * math.pi) - math.pi
    return np.unwrap(theta, axis=0)


@lru_cache(maxsize=8)
def _tilt_table(alpha1: float, alpha2: float, beta: float, max_cond: float, min_gap_deg: float,
                directions: int) -> tuple[np.ndarray, np.ndarray]:
    ws = analyse_workspace(CoaxialSPM(alpha1, alpha2, beta), directions=directions, yaws=2,
                           max_cond=max_cond, min_gap_deg=min_gap_deg)
    lim = np.minimum(ws.separation, ws.dexterity)
    return ws.azimuth, lim


@dataclass(frozen=True)
class EnvelopeCheck:
    """Result of ``DeviceEnvelope.check`` on a sampled trajectory (all (N,) per sample).

    reachable: every limb closes in the device's assembly mode; min_gap: the smallest arm gap
    (rad); cond: Jacobian condition number; rate: largest |actuator rate| (rad/s);
    rate_change: largest change of actuator rate per tick (rad/s); ok: all within limits.
    """

    reachable: np.ndarray
    min_gap: np.ndarray
    cond: np.ndarray
    rate: np.ndarray
    rate_change: np.ndarray
    limits: dict
    ok: bool
    first_violation: str | None = None

    def to_dict(self) -> dict:
        return {
            "ok": bool(self.ok),
            "first_violation": self.first_violation,
            "min_arm_gap_deg": float(np.degrees(np.min(self.min_gap))),
            "max_cond": float(np.max(self.cond)),
            "max_actuator_rate_rad_s": float(np.max(self.rate)),
            "max_actuator_rate_change_rad_s_per_tick": float(np.max(self.rate_change)),
            "limits": self.limits,
        }


@dataclass(frozen=True)
class DeviceEnvelope:
    """The limits a cue must keep (defaults: the seed's device and firmware rule).

    spm: the nominal geometry; min_gap_deg: the arm-gap rule (deg); max_cond: dexterity limit;
    tilt_margin_deg: kept inside the per-direction tilt limit; rate_share, accel_share:
    fractions of the actuator rate and rate-change limits a cue may use; stepper: the drive
    train whose step-rate limit and pull-out give those limits.
    """

    spm: CoaxialSPM = field(default_factory=CoaxialSPM.device)
    min_gap_deg: float = 25.0
    max_cond: float = 10.0
    tilt_margin_deg: float = 1.0
    rate_share: float = 0.5
    accel_share: float = 0.5
    stepper: StepperSettings = field(default_factory=StepperSettings)
    directions: int = 360

    def __post_init__(self):
        for name, unit, lo, hi in (("min_gap_deg", "deg", 0.0, 120.0),
                                   ("tilt_margin_deg", "deg", 0.0, 20.0),
                                   ("rate_share", "", 1e-6, 1.0), ("accel_share", "", 1e-6, 1.0)):
            check_number("DeviceEnvelope", name, getattr(self, name), unit=unit, minval=lo,
                         maxval=hi)
        check_number("DeviceEnvelope", "max_cond", self.max_cond, above=1.0)
        check_number("DeviceEnvelope", "directions", self.directions, integer=True, minval=8)

    # ------------------------------------------------------------------ limits
    @property
    def max_rate(self) -> float:
        """The firmware's actuator rate limit (rad/s)."""
        return DEVICE_LIMITS.max_rate

    @property
    def rate_limit(self) -> float:
        """Actuator rate a cue may use (rad/s)."""
        return self.rate_share * self.max_rate

    @property
    def rate_change_limit(self) -> float:
        """Change of actuator rate a cue may ask from one tick to the next (rad/s)."""
        s = self.stepper
        dv_steps = math.sqrt(2.0 * s.max_accel_steps_s2 * s.pullout_lag_microsteps)
        return self.accel_share * dv_steps * s.rad_per_step

    def tilt_table(self) -> tuple[np.ndarray, np.ndarray]:
        """(azimuth, largest tilt) (rad) per tilt direction, before the margin."""
        s = self.spm
        return _tilt_table(s.alpha1, s.alpha2, s.beta, float(self.max_cond),
                           float(self.min_gap_deg), int(self.directions))

    def tilt_limit(self, azimuth) -> np.ndarray:
        """Largest tilt (rad) a cue may use along ``azimuth`` (rad): the per-direction limit
        (linear between the tabulated directions, never above either neighbour) less the
        margin."""
        az, lim = self.tilt_table()
        step = az[1] - az[0]
        a = np.mod(np.asarray(azimuth, dtype=float), 2.0 * math.pi)
        i = np.floor(a / step).astype(int) % len(az)
        j = (i + 1) % len(az)
        # the limit between two table rays is not linear; take the smaller neighbour
        return np.minimum(lim[i], lim[j]) - math.radians(self.tilt_margin_deg)

    def limits_dict(self) -> dict:
        az, lim = self.tilt_table()
        return {"min_arm_gap_deg": self.min_gap_deg, "max_cond": self.max_cond,
                "tilt_margin_deg": self.tilt_margin_deg,
                "tilt_limit_min_deg": float(np.degrees(lim.min())),
                "tilt_limit_max_deg": float(np.degrees(lim.max())),
                "actuator_rate_limit_rad_s": self.rate_limit,
                "actuator_rate_change_limit_rad_s_per_tick": self.rate_change_limit}

    # ------------------------------------------------------------------ enforcement
    def clamp_tilt(self, rot: Rotation) -> tuple[Rotation, np.ndarray]:
        """Each orientation with its tilt cut to the direction's limit (yaw and tilt direction
        kept); returns (rotations, clamped (N,) bool)."""
        yaw, az, tilt = tilt_of(rot)
        lim = self.tilt_limit(az)
        over = tilt > lim
        if not np.any(over):
            return rot, over
        return rotation_from_yaw_tilt(yaw, az, np.minimum(tilt, lim)), over

    def limit_actuators(self, theta_des: np.ndarray, theta0: np.ndarray | None = None,
                        dt: float = TICK_S) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Follow the actuator angles ``theta_des`` (N, 3) tick by tick within the rate and
        rate-change limits, starting at rest at ``theta0`` (default the first sample).

        Each tick's change of rate is scaled as a whole (the largest share of it that keeps
        every actuator within its rate and rate-change limits), so the limits hold exactly and
        a demand within them is followed exactly. Returns (theta (N, 3), rate_limited (N,)
        bool, accel_limited (N,) bool)."""
        th = np.asarray(theta_des, dtype=float)
        out = np.empty_like(th)
        rate_hit = np.zeros(len(th), bool)
        acc_hit = np.zeros(len(th), bool)
        vmax, dvmax = self.rate_limit, self.rate_change_limit
        cur = (th[0] if theta0 is None else np.asarray(theta0, float)).tolist()
        vel = [0.0, 0.0, 0.0]
        for k in range(len(th)):
            dv = [(th[k, i] - cur[i]) / dt - vel[i] for i in range(3)]
            # the largest share s of the change dv with |dv s| <= dvmax and |vel + dv s| <= vmax
            peak = max(abs(dv[0]), abs(dv[1]), abs(dv[2]))
            s = 1.0
            if peak > dvmax:
                s = dvmax / peak
                acc_hit[k] = True
            for i in range(3):
                if dv[i] * s + vel[i] > vmax:
                    s, rate_hit[k] = (vmax - vel[i]) / dv[i], True
                elif dv[i] * s + vel[i] < -vmax:
                    s, rate_hit[k] = (-vmax - vel[i]) / dv[i], True
            s = max(s, 0.0)
            vel = [vel[i] + dv[i] * s for i in range(3)]
            cur = [cur[i] + vel[i] * dt for i in range(3)]
            out[k] = cur
        return out, rate_hit, acc_hit

    # ------------------------------------------------------------------ the check
    def check(self, rot: Rotation, omega: np.ndarray, dt: float = TICK_S) -> EnvelopeCheck:
        """Check a trajectory sampled every ``dt`` (one sample per tick) through the
        kinematics: ``rot`` (N) orientations, ``omega`` (N, 3) base-frame rates (rad/s) as the
        trajectory file gives them. Tolerances: none beyond float rounding (1e-9)."""
        spm = self.spm
        n = len(rot)
        reach = np.asarray(spm.is_reachable(rot), dtype=bool).reshape(n)
        gap = np.zeros(n)
        cond = np.full(n, np.inf)
        rate = np.full(n, np.inf)
        change = np.zeros(n)
        if np.all(reach):
            theta = actuator_path(spm, rot)
            gaps = arm_gaps(theta)
            crossed = np.abs(gaps.sum(axis=1) - 2.0 * math.pi) > 1e-6
            gap = np.where(crossed, 0.0, gaps.min(axis=1))
            jac = spm.jacobian(rot).reshape(n, 3, 3)
            cond = np.linalg.cond(jac)
            rates = np.einsum("nij,nj->ni", jac, omega)
            rate = np.abs(rates).max(axis=1)
            # the rate each tick runs at is the chord of the actuator angles
            chord = np.diff(theta, axis=0) / dt
            change[1:] = np.abs(np.diff(np.vstack([np.zeros((1, 3)), chord]), axis=0)).max(1)
            rate = np.maximum(rate, np.concatenate([[0.0], np.abs(chord).max(axis=1)]))
        eps = 1e-9
        tests = [
            ("unreachable pose", ~reach),
            ("arm gap below the rule", gap < math.radians(self.min_gap_deg) - eps),
            ("condition number above the limit", cond > self.max_cond + eps),
            ("actuator rate above the limit", rate > self.max_rate + eps),
            ("actuator rate change above the limit", change > self.rate_change_limit / max(
                self.accel_share, 1e-9) + eps),
        ]
        first = None
        for label, bad in tests:
            if np.any(bad):
                i = int(np.argmax(bad))
                first = f"{label} at sample {i}"
                break
        return EnvelopeCheck(reach, gap, cond, rate, change, self.limits_dict(), first is None,
                             first)

    def require(self, rot: Rotation, omega: np.ndarray, dt: float = TICK_S) -> EnvelopeCheck:
        """``check``, raising ``CueingError`` on the first violation."""
        res = self.check(rot, omega, dt)
        if not res.ok:
            raise CueingError(f"the cue leaves the device's limits: {res.first_violation}")
        return res
