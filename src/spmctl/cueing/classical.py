"""Classical washout with tilt coordination (after Reid & Nahon) for a rotation-only platform,
and the pieces both cueing modes share.

The platform cannot translate, so the specific force has one channel: **tilt coordination**.
The horizontal specific force the object should feel, ``u = scale * f_vehicle[x, y]`` (object
frame), is low-passed (second order) and turned into the tilt whose gravity component gives it,
``sin(tilt) = |u| / g`` towards ``atan2(-u_y, -u_x)``; the tilt's rate is limited as the profile
says (a rider's 3°/s). The **rotational channel** high-passes the vehicle's roll, pitch and yaw
rates (first order, washout) and integrates them into small extra angles. Both end in
``finish``: the device's limits (``DeviceEnvelope``) and the check through the kinematics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import bilinear, lfilter, lfilter_zi
from scipy.spatial.transform import Rotation

from spmctl.cueing.envelope import DeviceEnvelope, EnvelopeCheck, actuator_path
from spmctl.cueing.profiles import CueingProfile
from spmctl.cueing.vehicle import VehicleMotion
from spmctl.errors import CueingError, KinematicsError
from spmctl.rotations import omega_from_ypr_rate, rotation_from_yaw_tilt, ypr_from_rotation
from spmctl.trajectory import Trajectory
from spmctl.units import STANDARD_GRAVITY as GRAVITY

__all__ = ["Cue", "target_force", "rotational_channel", "platform_rotation", "limit_tilt_rate",
           "classical", "finish", "LIMIT_KINDS"]

REST_RATE = 1e-5
"""Rates (rad/s) below this are written as 0 (a microstep is 1.5e-3 rad)."""
LIMIT_KINDS = ("tilt", "tilt_rate", "actuator_rate", "actuator_accel")
"""The limits whose activity a cue reports, in this order."""


@dataclass(frozen=True)
class Cue:
    """A finished cue: the platform trajectory (one sample per 20 ms tick) and which limit was
    active at each sample (``active`` (N, 4) bool, columns ``LIMIT_KINDS``)."""

    trajectory: Trajectory
    rotation: Rotation
    active: np.ndarray
    check: EnvelopeCheck
    mode: str
    profile: CueingProfile


def target_force(veh: VehicleMotion, prof: CueingProfile) -> np.ndarray:
    """The horizontal specific force (m/s², object frame) the object should feel, (N, 2)."""
    return prof.scale * veh.specific_force[:, :2]


def _first_order_hp(x: np.ndarray, omega: float, dt: float) -> np.ndarray:
    b, a = bilinear([1.0, 0.0], [1.0, omega], fs=1.0 / dt)
    return lfilter(b, a, x, axis=0)


def rotational_channel(veh: VehicleMotion, prof: CueingProfile, dt: float) -> np.ndarray:
    """Extra object-frame angles (roll, pitch, yaw) (N, 3) rad: the vehicle's body rates
    high-passed at ``hp_omega_rad_s``, times the profile's gains, integrated (trapezoid);
    yaw held within ``yaw_limit_deg``."""
    gains = np.array([prof.rotation_gain, prof.rotation_gain, prof.yaw_gain])
    if not np.any(gains):
        return np.zeros((len(veh), 3))
    rate = _first_order_hp(veh.omega_body, prof.hp_omega_rad_s, dt) * gains
    ang = np.vstack([np.zeros((1, 3)), np.cumsum(0.5 * (rate[1:] + rate[:-1]) * dt, axis=0)])
    lim = math.radians(prof.yaw_limit_deg)
    ang[:, 2] = np.clip(ang[:, 2], -lim, lim)
    return ang


def _tilt_of_force(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Object-frame tilt direction and angle (rad) whose gravity gives the horizontal specific
    force ``u`` (N, 2): ``R^T g e_z = g (-sin t cos a, -sin t sin a, cos t)``."""
    mag = np.linalg.norm(u, axis=1)
    tilt = np.arcsin(np.clip(mag / GRAVITY, 0.0, 1.0))
    az = np.where(mag > 0, np.arctan2(-u[:, 1], -u[:, 0]), 0.0)
    return az, tilt


def tilt_vector(u: np.ndarray) -> np.ndarray:
    """The tilt as a 2-D rotation vector (rad) in the object frame (its rate is the tilt rate)."""
    az, tilt = _tilt_of_force(u)
    return np.column_stack([-np.sin(az) * tilt, np.cos(az) * tilt])


def force_of_tilt_vector(v: np.ndarray) -> np.ndarray:
    """Inverse of ``tilt_vector``: the horizontal specific force (m/s²) of a tilt."""
    tilt = np.linalg.norm(v, axis=1)
    az = np.arctan2(-v[:, 0], v[:, 1])
    return -GRAVITY * np.sin(tilt)[:, None] * np.column_stack([np.cos(az), np.sin(az)])


def limit_tilt_rate(u: np.ndarray, rate: float | None, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Follow the force ``u`` (N, 2) with its tilt changing no faster than ``rate`` (rad/s;
    None: unchanged). Returns (u, limited (N,) bool)."""
    if rate is None:
        return u, np.zeros(len(u), bool)
    v = tilt_vector(u)
    out = np.empty_like(v)
    hit = np.zeros(len(v), bool)
    step = rate * dt
    cur = v[0].copy()
    for k in range(len(v)):
        d = v[k] - cur
        n = math.hypot(d[0], d[1])
        if n > step:
            d *= step / n
            hit[k] = True
        cur = cur + d
        out[k] = cur
    return force_of_tilt_vector(out), hit


def platform_rotation(u: np.ndarray, extra: np.ndarray, prof: CueingProfile) -> Rotation:
    """Platform orientations for the horizontal force ``u`` (N, 2) from tilt and the
    rotational channel's ``extra`` (roll, pitch, yaw) angles, with the object mounted at
    ``mount_yaw_deg``: ``R_p = Rz(yaw) tilt(a + mount, t) M Ry(pitch) Rx(roll) M^T``."""
    az, tilt = _tilt_of_force(u)
    mount = math.radians(prof.mount_yaw_deg)
    base = rotation_from_yaw_tilt(extra[:, 2], az + mount, tilt)
    if np.any(extra[:, :2]):
        m = Rotation.from_euler("z", mount)
        body = Rotation.from_euler("YX", extra[:, [1, 0]])
        base = base * m * body * m.inv()
    return base


def classical(veh: VehicleMotion, prof: CueingProfile, dt: float
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The classical filter on a recording sampled every ``dt``: returns (force ``u`` (N, 2),
    extra angles (N, 3), tilt-rate limited (N,) bool) before the device's limits."""
    f = target_force(veh, prof)
    w = prof.lp_omega_rad_s
    b, a = bilinear([w * w], [1.0, 2.0 * prof.lp_zeta * w, w * w], fs=1.0 / dt)
    zi = lfilter_zi(b, a)
    u = np.column_stack([lfilter(b, a, f[:, k], zi=zi * f[0, k])[0] for k in range(2)])
    # the specific force a tilt can give is at most g: saturate before the arcsine
    mag = np.linalg.norm(u, axis=1)
    cap = GRAVITY * 0.999
    u = np.where((mag > cap)[:, None], u * (cap / np.maximum(mag, 1e-12))[:, None], u)
    u, hit = limit_tilt_rate(u, prof.tilt_rate_limit, dt)
    return u, rotational_channel(veh, prof, dt), hit


def finish(name: str, t: np.ndarray, rot: Rotation, tilt_rate_hit: np.ndarray,
           env: DeviceEnvelope, mode: str, prof: CueingProfile,
           tilt_active: np.ndarray | None = None) -> Cue:
    """Bring the orientations within the device's limits and check the result through the
    kinematics: tilt cut to each direction's limit, actuators followed within their rate and
    rate-change limits, the pose recovered by forward kinematics; ``CueingError`` if the final
    check fails (it never should)."""
    dt = float(t[1] - t[0])
    rot, tilt_hit = env.clamp_tilt(rot)
    if tilt_active is not None:
        tilt_hit = tilt_hit | tilt_active
    spm = env.spm
    theta_des = actuator_path(spm, rot)
    theta, rate_hit, acc_hit = env.limit_actuators(theta_des, dt=dt)
    try:
        final = spm.fpk(theta, guess=rot)
    except KinematicsError as exc:  # pragma: no cover - the limits keep far from this
        raise CueingError(f"the cue's actuator path leaves the assembly mode: {exc}") from None
    ypr = ypr_from_rotation(final)
    ypr[:, 0] = np.unwrap(ypr[:, 0])
    rate = np.gradient(ypr, t, axis=0)
    # a filter's tail asks for a hundredth of a microstep per second: play it as rest, or an
    # open-loop player reverses its steppers on rounding noise
    rate[np.abs(rate) < REST_RATE] = 0.0
    traj = Trajectory(name, t, ypr, rate)
    check = env.require(traj.rotation, omega_from_ypr_rate(ypr, rate), dt)
    active = np.column_stack([tilt_hit, tilt_rate_hit, rate_hit, acc_hit])
    return Cue(traj, final, active, check, mode, prof)
