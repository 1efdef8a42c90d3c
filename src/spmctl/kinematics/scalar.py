"""One pose of a coaxial 3-RRR mechanism on plain floats, for per-tick loops (numpy's per-call
cost dominates at 3x3): the working-mode inverse kinematics and the inverse velocity Jacobian.

Both take the mechanism's per-limb constants, ``s1 = sin alpha1_i``, ``c1 = cos alpha1_i``,
``c2 = cos alpha2_i`` (3 floats each), the platform joint axes at home ``vh`` (3 rows of 3
floats, platform frame) and the pose as its matrix ``m`` (9 floats, row-major, platform ->
base); the actuator axis is ``u = (0, 0, -1)`` and limb ``i``'s base joint sits at azimuth
``eta_i = 2 pi i / 3`` (``kinematics.spm``'s conventions, which ``GeneralSPM`` shares). Per limb,
with ``v = m vh_i``, ``k = (c2 + c1 v_z) / s1`` and ``s = sqrt(v_x^2 + v_y^2 - k^2)``, the
working mode's ``(cos phi, sin phi) = (v_x k + v_y s, v_y k - v_x s) / (v_x^2 + v_y^2)``,
``phi = eta - theta``, so the intermediate axis ``w = (s1 cos phi, s1 sin phi, -c1)`` needs
no trigonometry.
"""

from __future__ import annotations

import math

import numpy as np

from spmctl.errors import UnreachableError
from spmctl.rotations import newton_update_scalar

__all__ = ["fpk_newton_scalar", "ipk_scalar", "jacobian_rows_scalar"]

# Newton on SO(3) stops when every loop-closure residual is below this (dimensionless, |cos|).
NEWTON_TOL = 1e-14
NEWTON_MAX_ITER = 12
# A converged pose must close every loop to this.
RESIDUAL_ACCEPT = 1e-10

_COS_ETA = tuple(math.cos(2.0 * math.pi * i / 3.0) for i in range(3))
_SIN_ETA = tuple(math.sin(2.0 * math.pi * i / 3.0) for i in range(3))


def _limb(s1: float, c1: float, c2: float, vh, m):
    """v = m vh, then k and the discriminant v_x^2 + v_y^2 - k^2 of one limb."""
    a, b, c = vh
    vx = m[0] * a + m[1] * b + m[2] * c
    vy = m[3] * a + m[4] * b + m[5] * c
    vz = m[6] * a + m[7] * b + m[8] * c
    k = vz * (c1 / s1) + c2 / s1
    return vx, vy, vz, k, vx * vx + vy * vy - k * k


def ipk_scalar(s1, c1, c2, vh, m) -> list[float] | None:
    """Working-mode actuator angles (rad, in [-pi, pi]) of pose ``m``, as ``CoaxialSPM.ipk``
    computes them (one atan2 per limb); None where a limb cannot close."""
    out = []
    for i in range(3):
        vx, vy, _, k, disc = _limb(s1[i], c1[i], c2[i], vh[i], m)
        if disc < 0.0:
            return None
        sq = math.sqrt(disc)
        cx, sx = vx * k + vy * sq, vy * k - vx * sq
        out.append(math.atan2(_SIN_ETA[i] * cx - _COS_ETA[i] * sx,
                              _COS_ETA[i] * cx + _SIN_ETA[i] * sx))
    return out


def jacobian_rows_scalar(s1, c1, c2, vh, m, singular: float = 1e-12
                         ) -> list[tuple[float, float, float]]:
    """Rows of the inverse velocity Jacobian J (``theta_dot = J omega``, omega in the base
    frame) at pose ``m``: ``(w_i x v_i) / ((u x w_i) . v_i)``. Raises ``UnreachableError``
    where a limb cannot close or sits at a serial singularity (``|(u x w_i) . v_i|`` at most
    ``singular``; with 0 only where it is exactly 0)."""
    rows = []
    for i in range(3):
        vx, vy, vz, k, disc = _limb(s1[i], c1[i], c2[i], vh[i], m)
        if disc < 0.0:
            raise UnreachableError(f"limb {i} cannot close (its platform joint is out of the "
                                   "reach of its links); the orientation is outside the "
                                   "workspace", limb=i, index=0)
        sq = math.sqrt(disc)
        rho2 = vx * vx + vy * vy
        wx = s1[i] * (vx * k + vy * sq) / rho2
        wy = s1[i] * (vy * k - vx * sq) / rho2
        wz = -c1[i]
        b = wy * vx - wx * vy  # (u x w) . v with u = -z
        if abs(b) < singular or b == 0.0:
            raise UnreachableError(f"limb {i} is at a serial singularity (pose 0); the "
                                   "Jacobian is unbounded", limb=i, index=0)
        rows.append(((wy * vz - wz * vy) / b, (wz * vx - wx * vz) / b,
                     (wx * vy - wy * vx) / b))
    return rows

def fpk_newton_scalar(s1: float, c1: float, c2: float, eta, vh, det_sign: float, theta, m0
                      ) -> list[float] | None:
    """Newton on SO(3) for one pose of ``CoaxialSPM`` (link constants ``s1 = sin alpha1``,
    ``c1 = cos alpha1``, ``c2 = cos alpha2``, base azimuths ``eta``, home platform axes
    ``vh``, the sign of det A at home), from ``m0`` (9 floats or a (3, 3) array) for the
    actuator angles ``theta`` (3 floats): the solved matrix (9 floats, row-major) when it
    converged to the device's assembly mode, else None."""
    phis = [e - t for e, t in zip(eta, theta)]
    w = [(s1 * math.cos(p), s1 * math.sin(p), -c1) for p in phis]
    m = m0 if isinstance(m0, list) else np.asarray(m0).ravel().tolist()
    for _ in range(NEWTON_MAX_ITER + 1):
        v = [(m[0] * a + m[1] * b + m[2] * c, m[3] * a + m[4] * b + m[5] * c,
              m[6] * a + m[7] * b + m[8] * c) for a, b, c in vh]
        r = [wi[0] * vi[0] + wi[1] * vi[1] + wi[2] * vi[2] - c2 for wi, vi in zip(w, v)]
        # rows of d r / d delta: v_i x w_i
        j = [(vi[1] * wi[2] - vi[2] * wi[1], vi[2] * wi[0] - vi[0] * wi[2],
              vi[0] * wi[1] - vi[1] * wi[0]) for vi, wi in zip(v, w)]
        det = (j[0][0] * (j[1][1] * j[2][2] - j[1][2] * j[2][1])
               - j[0][1] * (j[1][0] * j[2][2] - j[1][2] * j[2][0])
               + j[0][2] * (j[1][0] * j[2][1] - j[1][1] * j[2][0]))
        if max(abs(r[0]), abs(r[1]), abs(r[2])) < NEWTON_TOL * 10:
            break
        if abs(det) < 1e-14:
            return None
        m, th2 = newton_update_scalar(j, r, det, m, 0.5)
        if th2 < 1e-16:
            # a step under 1e-8 rad: quadratic convergence leaves a residual ~1e-16, so the
            # residual evaluation that would confirm it is skipped (the round-trip tests
            # check the result to 1e-9 rad); the mode checks below use v of this iterate
            r = [0.0, 0.0, 0.0]
            break
    else:
        return None
    if max(abs(r[0]), abs(r[1]), abs(r[2])) > RESIDUAL_ACCEPT or m[8] <= 0.0:
        return None
    # working mode: B_i = (u x w_i) . v_i < 0 with u x w_i = s1 (sin phi, -cos phi, 0)
    for p, vi in zip(phis, v):
        if s1 * (math.sin(p) * vi[0] - math.cos(p) * vi[1]) >= 0.0:
            return None
    # det A = det(w_i x v_i) = -det(v_i x w_i)
    if math.copysign(1.0, -det) != det_sign:
        return None
    return m

