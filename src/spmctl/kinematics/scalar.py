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

from spmctl.errors import UnreachableError
from spmctl.rotations.so3 import EXP_SERIES_TH2

__all__ = ["fpk_newton_scalar", "ipk_scalar", "jacobian_rows_scalar"]

# Newton on SO(3) stops when every loop-closure residual is below this (dimensionless, |cos|).
NEWTON_TOL = 1e-14
NEWTON_MAX_ITER = 12
# A converged pose must close every loop to this.
RESIDUAL_ACCEPT = 1e-10
# ``early``: |d|^2 of a last step; the residual after it is at most 2e-14, under the tolerance
_EARLY = 4e-14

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
    m0, m1, m2, m3, m4, m5, _, _, _ = m
    out = []
    for i in range(3):
        # ``_limb`` inlined (a call costs more than its arithmetic); v_z is not needed here
        a, b, c = vh[i]
        vx, vy = m0 * a + m1 * b + m2 * c, m3 * a + m4 * b + m5 * c
        sa = s1[i]
        k = (m[6] * a + m[7] * b + m[8] * c) * (c1[i] / sa) + c2[i] / sa
        disc = vx * vx + vy * vy - k * k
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


def fpk_newton_scalar(s1, c1, c2, eta, vh, det_sign: float, theta, m,
                      max_iter: int = NEWTON_MAX_ITER, max_step: float = 0.5,
                      early: bool = True) -> list[float] | None:
    """Newton on SO(3) for one pose of a coaxial mechanism: per-limb constants ``s1``, ``c1``,
    ``c2`` (3 floats each, as above), base azimuths ``eta``, home platform axes ``vh``, the
    sign of det A at home, from ``m`` (9 floats, row-major) for the actuator angles ``theta``
    (3 floats); at most ``max_iter`` steps of at most ``max_step`` rad. Returns the solved
    matrix (9 floats) when it converged to the device's assembly mode (platform up, the
    working mode, det A on the home side), else None. ``early``: stop after a step under
    2e-7 rad (the residual after a step d is at most |d|^2 / 2, as |w_i| = |v_i| = 1: below
    the tolerance, so the residual evaluation that would confirm it, and return the same
    matrix, is skipped; the mode checks use v and det of the iterate before the step)."""
    (s10, s11, s12), (c10, c11, c12), (k0, k1, k2) = s1, c1, c2
    p0, p1, p2 = eta[0] - theta[0], eta[1] - theta[1], eta[2] - theta[2]
    w0x, w0y, w0z = s10 * math.cos(p0), s10 * math.sin(p0), -c10
    w1x, w1y, w1z = s11 * math.cos(p1), s11 * math.sin(p1), -c11
    w2x, w2y, w2z = s12 * math.cos(p2), s12 * math.sin(p2), -c12
    (a0, b0, e0), (a1, b1, e1), (a2, b2, e2) = vh
    tol, cap2 = NEWTON_TOL * 10, max_step * max_step
    m0, m1, m2, m3, m4, m5, m6, m7, m8 = m
    for _ in range(max_iter + 1):  # unrolled over the limbs: Python's per-op cost dominates
        v0x, v0y, v0z = (m0 * a0 + m1 * b0 + m2 * e0, m3 * a0 + m4 * b0 + m5 * e0,
                         m6 * a0 + m7 * b0 + m8 * e0)
        v1x, v1y, v1z = (m0 * a1 + m1 * b1 + m2 * e1, m3 * a1 + m4 * b1 + m5 * e1,
                         m6 * a1 + m7 * b1 + m8 * e1)
        v2x, v2y, v2z = (m0 * a2 + m1 * b2 + m2 * e2, m3 * a2 + m4 * b2 + m5 * e2,
                         m6 * a2 + m7 * b2 + m8 * e2)
        r0 = w0x * v0x + w0y * v0y + w0z * v0z - k0
        r1 = w1x * v1x + w1y * v1y + w1z * v1z - k1
        r2 = w2x * v2x + w2y * v2y + w2z * v2z - k2
        # rows of d r / d delta: v_i x w_i, and the cofactors of the first (det J by them)
        j00, j01, j02 = v0y * w0z - v0z * w0y, v0z * w0x - v0x * w0z, v0x * w0y - v0y * w0x
        j10, j11, j12 = v1y * w1z - v1z * w1y, v1z * w1x - v1x * w1z, v1x * w1y - v1y * w1x
        j20, j21, j22 = v2y * w2z - v2z * w2y, v2z * w2x - v2x * w2z, v2x * w2y - v2y * w2x
        g0, g1, g2 = j11 * j22 - j12 * j21, j12 * j20 - j10 * j22, j10 * j21 - j11 * j20
        det = j00 * g0 + j01 * g1 + j02 * g2
        # chained comparisons, not max(abs()): builtin calls cost more than the tests
        if -tol < r0 < tol and -tol < r1 < tol and -tol < r2 < tol:
            break
        if -1e-14 < det < 1e-14:
            return None
        # the step inline (``rotations.newton_update_scalar``'s operations; a call per step and
        # its tuples cost more than its arithmetic): delta = -J^-1 r by the adjugate, at most
        # ``max_step``, then m <- exp(hat(delta)) m (``matrix_from_rotvec_scalar``'s exp)
        h0, h1, h2 = j02 * j21 - j01 * j22, j00 * j22 - j02 * j20, j01 * j20 - j00 * j21
        l0, l1, l2 = j01 * j12 - j02 * j11, j02 * j10 - j00 * j12, j00 * j11 - j01 * j10
        dx = -(g0 * r0 + h0 * r1 + l0 * r2) / det
        dy = -(g1 * r0 + h1 * r1 + l1 * r2) / det
        dz = -(g2 * r0 + h2 * r1 + l2 * r2) / det
        xx, yy, zz = dx * dx, dy * dy, dz * dz
        th2 = t2 = xx + yy + zz  # |delta|^2, and the exponential's
        if th2 > cap2:
            sc = max_step / math.sqrt(th2)
            dx, dy, dz, th2 = dx * sc, dy * sc, dz * sc, cap2
            xx, yy, zz = dx * dx, dy * dy, dz * dz
            t2 = xx + yy + zz
        if t2 < EXP_SERIES_TH2:
            a, b = 1.0 - t2 / 6.0, 0.5 - t2 / 24.0
        else:
            th = math.sqrt(t2)
            a, b = math.sin(th) / th, (1.0 - math.cos(th)) / t2
        bx, ax, ay, az = b * dx, a * dx, a * dy, a * dz
        xy, xz, yz = bx * dy, bx * dz, b * dy * dz
        f0, f1, f2, f3 = 1.0 - b * (yy + zz), xy - az, xz + ay, xy + az
        f4, f5, f6, f7, f8 = 1.0 - b * (xx + zz), yz - ax, xz - ay, yz + ax, 1.0 - b * (xx + yy)
        m0, m1, m2, m3, m4, m5, m6, m7, m8 = (
            f0 * m0 + f1 * m3 + f2 * m6, f0 * m1 + f1 * m4 + f2 * m7, f0 * m2 + f1 * m5 + f2 * m8,
            f3 * m0 + f4 * m3 + f5 * m6, f3 * m1 + f4 * m4 + f5 * m7, f3 * m2 + f4 * m5 + f5 * m8,
            f6 * m0 + f7 * m3 + f8 * m6, f6 * m1 + f7 * m4 + f8 * m7, f6 * m2 + f7 * m5 + f8 * m8)
        if early and th2 < _EARLY:
            r0 = r1 = r2 = 0.0
            break
    else:
        return None
    acc = RESIDUAL_ACCEPT
    if not (-acc <= r0 <= acc and -acc <= r1 <= acc and -acc <= r2 <= acc) or m8 <= 0.0:
        return None
    # working mode: B_i = (u x w_i) . v_i = w_y v_x - w_x v_y < 0
    if w0y * v0x - w0x * v0y >= 0.0 or w1y * v1x - w1x * v1y >= 0.0 or \
            w2y * v2x - w2x * v2y >= 0.0:
        return None
    # det A = det(w_i x v_i) = -det(v_i x w_i)
    if math.copysign(1.0, -det) != det_sign:
        return None
    return [m0, m1, m2, m3, m4, m5, m6, m7, m8]
