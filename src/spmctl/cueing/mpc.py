"""Optimisation-based cueing: the whole recording's tilt chosen at once, within the limits.

A recording is known in advance, so the cue can use preview (an infinite-horizon MPC): choose the
horizontal specific force ``u_k`` (object frame, from tilt) at every tick to minimise

    sum_k |u_k - r_k|²  +  smooth_weight * sum_k |u_k+1 - 2 u_k + u_k-1|²

where ``r`` is the target force less what the rotational channel's tilt already gives, subject
to the device's workspace (``|u_k| <= g sin(tilt limit along u_k's direction)``) and the tilt
rate (``|u_k+1 - u_k| <= g cos(tilt_k) * rate * dt``, rate the profile's limit or what the
actuators allow). The second-difference term smooths without lag. The quadratic programme is
solved by ADMM (Boyd et al. 2011, sec. 5): the linear step is one sparse banded factorisation
(scipy's SuperLU) reused every iteration, the two projections are per-sample and closed-form.
The result then goes through the same device limits and kinematic check as the classical cue.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

from spmctl.cueing.classical import rotational_channel, target_force
from spmctl.cueing.envelope import DeviceEnvelope
from spmctl.cueing.profiles import CueingProfile
from spmctl.cueing.vehicle import VehicleMotion
from spmctl.units import STANDARD_GRAVITY as GRAVITY

__all__ = ["optimal"]

RHO = 2.0
"""ADMM penalty on the workspace copy (dimensionless: the cost's weight on force error is 1)."""
RHO_RATE = 500.0
"""ADMM penalty on the rate copy (the per-tick change is ~1/50 of the force: a larger penalty
balances the two residuals)."""
MAX_ITER = 600
TOL = 1e-4
"""Stop when the primal residual (m/s², max over samples) is below this."""


def _rate_radius(u: np.ndarray, env: DeviceEnvelope, mount: float, rate: float | None,
                 dt: float) -> np.ndarray:
    """Largest |u_k+1 - u_k| (m/s²) per tick near the iterate ``u``: the tilt rate a step may
    use is the profile's limit or, for the device, the actuator rate limit over the largest
    |J e| of that step's rotation axis ``e``; a tilt rate w moves u by about g cos(tilt) w."""
    from spmctl.rotations import rotation_from_yaw_tilt

    mag = np.linalg.norm(u, axis=1)
    tilt = np.arcsin(np.clip(mag / GRAVITY, 0.0, 0.999))
    az = np.arctan2(-u[:, 1], -u[:, 0]) + mount
    cos_mid = np.cos(np.maximum(tilt[1:], tilt[:-1]))
    rot = rotation_from_yaw_tilt(np.zeros(len(u)), az, tilt)
    jac = env.spm.jacobian(rot).reshape(-1, 3, 3)
    step = (rot[1:] * rot[:-1].inv()).as_rotvec()
    norm = np.linalg.norm(step, axis=1)
    # where the cue stands still, assume the worst horizontal axis
    worst = np.abs(jac[:-1, :, :2]).sum(axis=2).max(axis=1)
    along = np.abs(np.einsum("nij,nj->ni", jac[:-1], step / np.maximum(norm, 1e-12)[:, None]))
    gain = np.where(norm > 1e-6, along.max(axis=1), worst)
    w = 0.9 * env.rate_limit / np.maximum(gain, 1e-9)
    if rate is not None:
        w = np.minimum(w, rate)
    return GRAVITY * cos_mid * w * dt


def _project_workspace(u: np.ndarray, env: DeviceEnvelope, mount: float) -> np.ndarray:
    mag = np.linalg.norm(u, axis=1)
    az = np.arctan2(-u[:, 1], -u[:, 0]) + mount
    cap = GRAVITY * np.sin(np.maximum(env.tilt_limit(az), 0.0))
    scale = np.where(mag > cap, cap / np.maximum(mag, 1e-12), 1.0)
    return u * scale[:, None]


def _project_disc(d: np.ndarray, radius: np.ndarray) -> np.ndarray:
    mag = np.linalg.norm(d, axis=1)
    scale = np.where(mag > radius, radius / np.maximum(mag, 1e-12), 1.0)
    return d * scale[:, None]


def optimal(veh: VehicleMotion, prof: CueingProfile, env: DeviceEnvelope, dt: float
            ) -> tuple[np.ndarray, np.ndarray, dict, np.ndarray]:
    """The optimal cue on a recording sampled every ``dt``: (force ``u`` (N, 2), extra angles
    (N, 3), solver info, (N, 2) bool: the workspace and the tilt-rate constraint active) before
    the device's limits are enforced."""
    extra = rotational_channel(veh, prof, dt)
    # the rotational channel's small tilt already gives part of the force
    r = target_force(veh, prof) - GRAVITY * np.column_stack([-extra[:, 1], extra[:, 0]])
    n = len(r)
    mount = math.radians(prof.mount_yaw_deg)
    rate = prof.tilt_rate_limit
    d1 = sp.diags([-np.ones(n - 1), np.ones(n - 1)], [0, 1], shape=(n - 1, n), format="csc")
    d2 = sp.diags([np.ones(n - 2), -2 * np.ones(n - 2), np.ones(n - 2)], [0, 1, 2],
                  shape=(n - 2, n), format="csc") if n > 2 else sp.csc_matrix((0, n))
    eye = sp.identity(n, format="csc")
    lhs = (eye * (1.0 + RHO) + prof.smooth_weight * (d2.T @ d2)
           + RHO_RATE * (d1.T @ d1)).tocsc()
    solve = splu(lhs).solve
    z1 = _project_workspace(r, env, mount)
    u = z1.copy()
    z2 = np.asarray(d1 @ u)
    y1 = np.zeros_like(u)
    y2 = np.zeros_like(z2)
    it, res = 0, float("inf")
    for it in range(1, MAX_ITER + 1):
        u = solve(r + RHO * (z1 - y1) + RHO_RATE * np.asarray(d1.T @ (z2 - y2)))
        du = np.asarray(d1 @ u)
        if it == 1 or it % 25 == 0:
            radius = _rate_radius(z1, env, mount, rate, dt)
        z1_new = _project_workspace(u + y1, env, mount)
        z2_new = _project_disc(du + y2, radius)
        y1 += u - z1_new
        y2 += du - z2_new
        res = max(float(np.max(np.abs(u - z1_new))), float(np.max(np.abs(du - z2_new)))
                  if len(du) else 0.0)
        z1, z2 = z1_new, z2_new
        if res < TOL:
            break
    info = {"iterations": it, "primal_residual_m_s2": res}
    az = np.arctan2(-z1[:, 1], -z1[:, 0]) + mount
    cap = GRAVITY * np.sin(np.maximum(env.tilt_limit(az), 0.0))
    at_tilt = np.linalg.norm(z1, axis=1) >= cap - 1e-3
    at_rate = np.zeros(n, bool)
    at_rate[1:] = np.linalg.norm(np.diff(z1, axis=0), axis=1) >= 0.99 * radius
    return z1, extra, info, np.column_stack([at_tilt, at_rate])
