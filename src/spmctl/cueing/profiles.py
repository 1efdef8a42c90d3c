"""Named cueing profiles: what the test object on the platform senses, and how to cue it.

``brake-controller`` (the default): a trailer brake controller senses deceleration and tilt with
its accelerometer and feels no rotation, so the tilt may change as fast as the device allows;
it is mounted with its forward axis along the platform's most tiltable direction.
``rider``: a person feels rotation above about 3°/s (the vestibular threshold), so the tilt that
stands in for sustained acceleration changes no faster, and the vehicle's own rotation is cued
through a high-pass (washout).

Every field can be changed (``CueingProfile.with_overrides`` / a TOML table in the CLI).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from spmctl.config import check_number
from spmctl.errors import ConfigError

__all__ = ["CueingProfile", "PROFILES", "profile", "load_profile"]


@dataclass(frozen=True)
class CueingProfile:
    """How to cue one kind of test object (angles in degrees where a person types them).

    name: label.
    scale: gain on the vehicle's horizontal specific force (1 = one to one).
    tilt_rate_limit_deg_s: largest rate (deg/s) of the tilt that stands in for sustained
        acceleration (None: only the device's limits).
    lp_omega_rad_s, lp_zeta: the classical filter's second-order low-pass on the specific force
        before tilt coordination (natural frequency rad/s, damping).
    rotation_gain: gain of the rotational channel (vehicle roll and pitch rates, high-passed).
    yaw_gain: gain of the vehicle's yaw rate, high-passed.
    hp_omega_rad_s: corner (rad/s) of the rotational channels' first-order high-pass (washout).
    yaw_limit_deg: largest platform yaw (deg) the cue may use.
    mount_yaw_deg: where the object's forward axis points on the platform (azimuth from the
        platform's +x, deg).
    lever_arm_m: the object's sensing point in the platform frame from the centre of rotation
        (m); 1 cm below it by default.
    input_cutoff_hz: the recording is low-passed at this frequency (no lag) before cueing.
    smooth_weight: the optimiser's weight on the second difference of the cue (no lag; sets
        a corner of about 1 / (2 pi dt smooth_weight^(1/4)) Hz).
    """

    name: str = "custom"
    scale: float = 1.0
    tilt_rate_limit_deg_s: float | None = None
    lp_omega_rad_s: float = 10.0
    lp_zeta: float = 1.0
    rotation_gain: float = 0.0
    yaw_gain: float = 0.0
    hp_omega_rad_s: float = 0.5
    yaw_limit_deg: float = 60.0
    mount_yaw_deg: float = 0.0
    lever_arm_m: tuple[float, float, float] = (0.0, 0.0, -0.01)
    input_cutoff_hz: float = 5.0
    smooth_weight: float = 6.0

    def __post_init__(self):
        owner = "CueingProfile" if self.name in ("", "custom") else f"CueingProfile[{self.name}]"

        def num(name, unit="", **bounds):
            check_number(owner, name, getattr(self, name), unit=unit, **bounds)

        num("scale", above=0.0, maxval=2.0)
        if self.tilt_rate_limit_deg_s is not None:
            num("tilt_rate_limit_deg_s", "deg/s", above=0.0, maxval=1000.0)
        num("lp_omega_rad_s", "rad/s", above=0.0, maxval=200.0)
        num("lp_zeta", above=0.0, maxval=10.0)
        num("rotation_gain", minval=0.0, maxval=2.0)
        num("yaw_gain", minval=0.0, maxval=2.0)
        num("hp_omega_rad_s", "rad/s", above=0.0, maxval=50.0)
        num("yaw_limit_deg", "deg", minval=0.0, maxval=170.0)
        num("mount_yaw_deg", "deg", minval=-360.0, maxval=360.0)
        num("input_cutoff_hz", "Hz", above=0.0, maxval=20.0)
        num("smooth_weight", minval=0.0, maxval=1e6)
        arm = self.lever_arm_m
        if not isinstance(arm, (tuple, list)) or len(arm) != 3:
            raise ConfigError(f"{owner}.lever_arm_m must be 3 numbers (m), got {arm!r}")
        for i, x in enumerate(arm):
            check_number(owner, f"lever_arm_m[{i}]", x, unit="m", above=-1.0, below=1.0)
        object.__setattr__(self, "lever_arm_m", tuple(float(x) for x in arm))

    @property
    def tilt_rate_limit(self) -> float | None:
        """The tilt-rate limit in rad/s (None: the device's)."""
        d = self.tilt_rate_limit_deg_s
        return None if d is None else math.radians(d)

    def with_overrides(self, **changes) -> "CueingProfile":
        """A copy with fields changed; unknown names are a ``ConfigError``."""
        known = {f.name for f in dataclasses.fields(self)}
        bad = sorted(set(changes) - known)
        if bad:
            raise ConfigError(f"unknown profile setting(s) {', '.join(bad)}; known: "
                              f"{', '.join(sorted(known))}")
        if "lever_arm_m" in changes and isinstance(changes["lever_arm_m"], list):
            changes["lever_arm_m"] = tuple(changes["lever_arm_m"])
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


BEST_MOUNT_YAW_DEG = -47.0
"""The platform azimuth (deg) along which the device tilts furthest under the arm-gap rule
(about 59.8° at 313°, against 43.5° along +x; docs/cueing.md): a brake controller's forward axis goes there,
so that braking, its main cue, gets the most tilt."""

PROFILES = {
    "brake-controller": CueingProfile(name="brake-controller", tilt_rate_limit_deg_s=None,
                                      lp_omega_rad_s=10.0, lp_zeta=1.0, rotation_gain=0.0,
                                      yaw_gain=0.0, mount_yaw_deg=BEST_MOUNT_YAW_DEG),
    "rider": CueingProfile(name="rider", tilt_rate_limit_deg_s=3.0, lp_omega_rad_s=5.0,
                           lp_zeta=1.0, rotation_gain=1.0, yaw_gain=1.0, hp_omega_rad_s=0.5,
                           mount_yaw_deg=BEST_MOUNT_YAW_DEG),
}
"""The named profiles."""


def profile(name: str) -> CueingProfile:
    """A named profile (``PROFILES``)."""
    if name not in PROFILES:
        raise ConfigError(f"unknown profile {name!r}; choose one of {', '.join(PROFILES)}")
    return PROFILES[name]


def load_profile(path: str | Path, base: CueingProfile) -> CueingProfile:
    """``base`` with the settings of a TOML file (top-level keys, the field names)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ConfigError(f"cannot read profile file {path}: {exc.strerror}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    return base.with_overrides(**data)
