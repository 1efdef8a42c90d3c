"""Synthetic standard manoeuvres: what a car's body-fixed IMU would record.

Each manoeuvre is built from the path (speed ``v(t)``, path curvature ``kappa(t)``, road grade
``gamma(t)``) and a simple body response (pitch under longitudinal and roll under lateral
acceleration, first-order lag), then turned into what a body-fixed accelerometer and gyroscope
read: ``f = R^T (a_world + g e_z)`` with ``R = Rz(heading) Ry(-grade) Ry(dive) Rx(body roll)``
and the body rate from R. Every ramp is a half-cosine (finite jerk), so the signals are what a
real car could do. ``MANOEUVRES`` names them for the CLI and the tests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.signal import lfilter
from scipy.spatial.transform import Rotation

from spmctl.cueing.vehicle import VehicleMotion, vehicle_from_orientation
from spmctl.errors import CueingError
from spmctl.units import STANDARD_GRAVITY as GRAVITY

__all__ = ["Manoeuvre", "braking", "double_lane_change", "constant_radius_turn", "hill_start",
           "MANOEUVRES", "manoeuvre"]

RATE_HZ = 100.0
"""Sample rate (Hz) of the synthetic recordings (a typical logger's)."""
DIVE_DEG_PER_G = 1.5
"""Body pitch (deg, nose down) per g of deceleration."""
ROLL_DEG_PER_G = 4.0
"""Body roll (deg, towards the outside of the turn) per g of lateral acceleration."""
BODY_TAU_S = 0.15
"""Time constant (s) of the body's pitch and roll response."""


@dataclass(frozen=True)
class Manoeuvre:
    """A synthetic recording and the times (s) of its events (e.g. ``onset``, ``hold_end``)."""

    vehicle: VehicleMotion
    events: dict = field(default_factory=dict)


def _ramp(x: np.ndarray) -> np.ndarray:
    """0 before 0, half-cosine to 1 at 1, then 1."""
    c = np.clip(x, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(math.pi * c)


def _lag(x: np.ndarray, dt: float, tau: float) -> np.ndarray:
    a = math.exp(-dt / tau)
    return lfilter([1.0 - a], [1.0, -a], x, zi=[a * x[0]])[0]


def _build(name: str, t: np.ndarray, accel: np.ndarray, v: np.ndarray, kappa: np.ndarray,
           grade: np.ndarray) -> VehicleMotion:
    """Body-frame specific force and rate from the longitudinal acceleration ``accel`` (m/s²),
    speed ``v`` (m/s), path curvature ``kappa`` (1/m, + left) and grade (rad, + uphill)."""
    dt = float(t[1] - t[0])
    lat = v * v * kappa
    heading = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] * kappa[1:] + v[:-1] * kappa[:-1])
                                               * dt)])
    dive = _lag(-math.radians(DIVE_DEG_PER_G) * accel / GRAVITY, dt, BODY_TAU_S)
    roll = _lag(math.radians(ROLL_DEG_PER_G) * lat / GRAVITY, dt, BODY_TAU_S)
    road = Rotation.from_euler("ZY", np.column_stack([heading, -grade]))
    body = road * Rotation.from_euler("YX", np.column_stack([dive, roll]))
    # the path's acceleration in the road frame (along, left), in the world
    a_world = road.apply(np.column_stack([accel, lat, np.zeros_like(t)]))
    lin_body = body.inv().apply(a_world)
    return vehicle_from_orientation(name, t, body, lin_body, form="synthetic")


def _grid(duration: float) -> np.ndarray:
    n = int(round(duration * RATE_HZ)) + 1
    return np.arange(n) / RATE_HZ


def _positive(name: str, value: float) -> float:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise CueingError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def braking(decel_g: float = 0.5, speed_kmh: float | None = 100.0, hold_s: float | None = None,
            ramp_s: float = 0.4, lead_s: float = 2.0, tail_s: float = 3.0) -> Manoeuvre:
    """Straight braking at ``decel_g`` (g) to a stop on a level road.

    The deceleration rises over ``ramp_s`` (half-cosine), is held, and falls over ``ramp_s``
    as the car stops. Either the initial speed (``speed_kmh``) or the time at full deceleration
    (``hold_s``; the speed follows) is given. Events: ``onset`` (the ramp starts), ``hold_end``
    (full deceleration ends), ``stop``.
    """
    d = _positive("decel_g", decel_g) * GRAVITY
    ramp_s = _positive("ramp_s", ramp_s)
    if hold_s is not None:
        v0 = d * (_positive("hold_s", hold_s) + ramp_s)
    else:
        v0 = _positive("speed_kmh", speed_kmh) / 3.6
    span = v0 / d  # (t2 - t1): each ramp loses half of d * ramp_s
    if span < ramp_s:
        raise CueingError(f"braking from {v0 * 3.6:.0f} km/h at {decel_g} g is over before the "
                          f"{ramp_s} s ramp ends")
    t1 = lead_s
    t2 = t1 + span
    t = _grid(t2 + ramp_s + tail_s)
    accel = -d * (_ramp((t - t1) / ramp_s) - _ramp((t - t2) / ramp_s))
    v = np.maximum(v0 + np.concatenate([[0.0], np.cumsum(0.5 * (accel[1:] + accel[:-1]))
                                        / RATE_HZ]), 0.0)
    zero = np.zeros_like(t)
    label = f"braking {decel_g:g} g from {v0 * 3.6:.0f} km/h"
    veh = _build(label, t, accel, v, zero, zero)
    return Manoeuvre(veh, {"onset": t1, "hold_start": t1 + ramp_s, "hold_end": t2,
                           "stop": t2 + ramp_s})


def double_lane_change(speed_kmh: float = 50.0, offset_m: float = 3.5,
                       lead_s: float = 2.0, tail_s: float = 3.0) -> Manoeuvre:
    """ISO 3888-1 double lane change at constant speed: entry 15 m, change over 30 m to the
    side lane ``offset_m`` to the left, 25 m in it, back over 25 m, exit 15 m. The path's
    transitions are half-cosines in lateral offset; curvature from the path's derivatives.
    Events: ``change_start``, ``side_lane``, ``back_start``, ``exit``."""
    v = _positive("speed_kmh", speed_kmh) / 3.6
    a = _positive("offset_m", offset_m)
    x_events = np.cumsum([0.0, 15.0, 30.0, 25.0, 25.0])  # 0, 15, 45, 70, 95 m
    length = 110.0
    t = _grid(lead_s + length / v + tail_s)
    x = np.clip((t - lead_s) * v, 0.0, None)
    y1, y1p, y1pp = _cos_step(x, x_events[1], 30.0, a)
    y2, y2p, y2pp = _cos_step(x, x_events[3], 25.0, -a)
    yp, ypp = y1p + y2p, y1pp + y2pp
    kappa = ypp / (1.0 + yp * yp) ** 1.5
    zero = np.zeros_like(t)
    veh = _build(f"ISO 3888-1 double lane change at {speed_kmh:g} km/h", t, zero,
                 np.full_like(t, v), kappa, zero)
    ev = {"change_start": lead_s + 15.0 / v, "side_lane": lead_s + 45.0 / v,
          "back_start": lead_s + 70.0 / v, "exit": lead_s + 95.0 / v}
    return Manoeuvre(veh, ev)


def _cos_step(x: np.ndarray, x0: float, length: float, amp: float):
    """Half-cosine step of ``amp`` over ``[x0, x0 + length]`` and its first two derivatives."""
    u = np.clip((x - x0) / length, 0.0, 1.0)
    inside = (x > x0) & (x < x0 + length)
    k = math.pi / length
    y = 0.5 * amp * (1.0 - np.cos(math.pi * u))
    yp = np.where(inside, 0.5 * amp * k * np.sin(math.pi * u), 0.0)
    ypp = np.where(inside, 0.5 * amp * k * k * np.cos(math.pi * u), 0.0)
    return y, yp, ypp


def constant_radius_turn(radius_m: float = 40.0, speed_kmh: float = 50.0,
                         entry_s: float = 3.0, hold_s: float = 8.0, lead_s: float = 2.0,
                         tail_s: float = 3.0) -> Manoeuvre:
    """A left turn of constant ``radius_m`` at constant speed: curvature rises over ``entry_s``
    (a clothoid-like half-cosine), is held ``hold_s``, and falls over ``entry_s``. Events:
    ``entry``, ``steady``, ``exit_start``."""
    r = _positive("radius_m", radius_m)
    v = _positive("speed_kmh", speed_kmh) / 3.6
    entry_s = _positive("entry_s", entry_s)
    t = _grid(lead_s + 2 * entry_s + hold_s + tail_s)
    t_exit = lead_s + entry_s + hold_s
    kappa = (_ramp((t - lead_s) / entry_s) - _ramp((t - t_exit) / entry_s)) / r
    zero = np.zeros_like(t)
    veh = _build(f"constant-radius turn R {r:g} m at {speed_kmh:g} km/h", t, zero,
                 np.full_like(t, v), kappa, zero)
    return Manoeuvre(veh, {"entry": lead_s, "steady": lead_s + entry_s, "exit_start": t_exit})


def hill_start(grade_percent: float = 15.0, accel_g: float = 0.2, stand_s: float = 3.0,
               ramp_s: float = 0.6, drive_s: float = 5.0, tail_s: float = 2.0) -> Manoeuvre:
    """Standing on an uphill grade of ``grade_percent`` (rise per run, %), then pulling away
    at ``accel_g`` for ``drive_s`` and rolling on at constant speed. Events: ``pull_away``,
    ``cruise``."""
    gamma = math.atan(_positive("grade_percent", grade_percent) / 100.0)
    acc = _positive("accel_g", accel_g) * GRAVITY
    t = _grid(stand_s + drive_s + tail_s)
    t_end = stand_s + drive_s
    accel = acc * (_ramp((t - stand_s) / ramp_s) - _ramp((t - t_end) / ramp_s))
    v = np.concatenate([[0.0], np.cumsum(0.5 * (accel[1:] + accel[:-1])) / RATE_HZ])
    zero = np.zeros_like(t)
    veh = _build(f"hill start on {grade_percent:g} % at {accel_g:g} g", t, accel, v, zero,
                 np.full_like(t, gamma))
    return Manoeuvre(veh, {"pull_away": stand_s, "cruise": t_end + ramp_s})


MANOEUVRES = {
    "braking-0.5g": lambda: braking(0.5),
    "braking-0.8g": lambda: braking(0.8),
    "braking-0.5g-hold7s": lambda: braking(0.5, hold_s=7.0),
    "lane-change": double_lane_change,
    "turn": constant_radius_turn,
    "hill-start": hill_start,
}
"""The standard manoeuvres by name, with their default parameters."""


def manoeuvre(name: str) -> Manoeuvre:
    """A standard manoeuvre by name (``MANOEUVRES``)."""
    if name not in MANOEUVRES:
        raise CueingError(f"unknown manoeuvre {name!r}; choose one of {', '.join(MANOEUVRES)}")
    return MANOEUVRES[name]()
