"""The MEKF's per-sample arithmetic on plain floats (used by ``estimation.mekf``).

numpy costs about a microsecond per call on 3x3 and 6x6 arrays and the update made dozens;
here the state is tuples of floats and the block structure of the equations is written out:

* the error-state covariance P (6, 6) = [[A, B], [B^T, C]] (A: attitude, rad^2; C: bias,
  (rad/s)^2; B: the cross block) is held as 21 floats ("packed"): A's upper triangle
  (a00 a01 a02 a11 a12 a22), B row-major (9), C's upper triangle; P is symmetric by
  construction;
* a 3x3 matrix is 9 floats, row-major; a vector 3 floats.

Equations (the same as the numpy form they replace, see ``mekf``):

* predict, F = [[Phi^T, -dt I], [0, I]], P <- F P F^T + diag(qa I, qb I):
  B' = Phi^T B - dt C, A' = (Phi^T A - dt B^T) Phi - dt B' + qa I, C' = C + qb I;
* a 3-D measurement with P H^T = [[U], [V]] and Si = S^-1 (accelerometer: H = [[e]x, 0],
  e = g R^T e_z, U = A H_a^T, V = B^T H_a^T; pose: H = [I, 0], U = A, V = B^T; zero rate:
  H = [0, I], U = B, V = C): K = [[U Si], [V Si]], dx = K nu, A' = A - U Si U^T,
  B' = B - U Si V^T, C' = C - V Si V^T;
* a 1-D one on the attitude (yaw): P H^T = (pa, pb), P' = P - (pa, pb) (pa, pb)^T / s;
* the reset after injecting dtheta: A' = G A G^T, B' = G B, G = I - [dtheta / 2]x.
"""

from __future__ import annotations

import math

import numpy as np

from spmctl.rotations import matrix_from_rotvec_scalar

__all__ = ["accel_terms", "cov_initial", "cov_matrix", "inject", "inv_sym3", "log_scalar",
           "mat_mul", "mat_tmul", "mat_tvec", "mat_vec", "orthonormalise", "pose_terms",
           "predict", "quad_sym3", "rest_terms", "update1", "update3"]


def _packed_index() -> np.ndarray:
    sym = ((0, 1, 2), (1, 3, 4), (2, 4, 5))
    idx = []
    for i in range(6):
        for j in range(6):
            if i < 3 and j < 3:
                idx.append(sym[i][j])
            elif i < 3:
                idx.append(6 + 3 * i + j - 3)
            elif j < 3:
                idx.append(6 + 3 * j + i - 3)
            else:
                idx.append(15 + sym[i - 3][j - 3])
    return np.array(idx)


_INDEX = _packed_index()  # where each P[i, j] (row-major) sits in the packed 21 floats


def cov_initial(att_var: float, bias_var: float) -> tuple:
    """The packed diag(att_var I, bias_var I)."""
    return (att_var, 0.0, 0.0, att_var, 0.0, att_var) + (0.0,) * 9 + \
        (bias_var, 0.0, 0.0, bias_var, 0.0, bias_var)


def cov_matrix(pc) -> np.ndarray:
    """The (6, 6) array of a packed covariance."""
    return np.array(pc)[_INDEX].reshape(6, 6)


def mat_mul(m, n) -> tuple:
    """m @ n of two 3x3 matrices."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m
    n00, n01, n02, n10, n11, n12, n20, n21, n22 = n
    return (m00 * n00 + m01 * n10 + m02 * n20, m00 * n01 + m01 * n11 + m02 * n21,
            m00 * n02 + m01 * n12 + m02 * n22,
            m10 * n00 + m11 * n10 + m12 * n20, m10 * n01 + m11 * n11 + m12 * n21,
            m10 * n02 + m11 * n12 + m12 * n22,
            m20 * n00 + m21 * n10 + m22 * n20, m20 * n01 + m21 * n11 + m22 * n21,
            m20 * n02 + m21 * n12 + m22 * n22)


def mat_tmul(m, n) -> tuple:
    """m^T @ n of two 3x3 matrices."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m
    n00, n01, n02, n10, n11, n12, n20, n21, n22 = n
    return (m00 * n00 + m10 * n10 + m20 * n20, m00 * n01 + m10 * n11 + m20 * n21,
            m00 * n02 + m10 * n12 + m20 * n22,
            m01 * n00 + m11 * n10 + m21 * n20, m01 * n01 + m11 * n11 + m21 * n21,
            m01 * n02 + m11 * n12 + m21 * n22,
            m02 * n00 + m12 * n10 + m22 * n20, m02 * n01 + m12 * n11 + m22 * n21,
            m02 * n02 + m12 * n12 + m22 * n22)


def mat_vec(m, x: float, y: float, z: float) -> tuple:
    """m @ (x, y, z)."""
    return (m[0] * x + m[1] * y + m[2] * z, m[3] * x + m[4] * y + m[5] * z,
            m[6] * x + m[7] * y + m[8] * z)


def mat_tvec(m, x: float, y: float, z: float) -> tuple:
    """m^T @ (x, y, z)."""
    return (m[0] * x + m[3] * y + m[6] * z, m[1] * x + m[4] * y + m[7] * z,
            m[2] * x + m[5] * y + m[8] * z)


def orthonormalise(r) -> tuple:
    """One Newton step towards the nearest rotation: R (1.5 I - 0.5 R^T R)."""
    n = mat_tmul(r, r)
    return mat_mul(r, (1.5 - 0.5 * n[0], -0.5 * n[1], -0.5 * n[2],
                       -0.5 * n[3], 1.5 - 0.5 * n[4], -0.5 * n[5],
                       -0.5 * n[6], -0.5 * n[7], 1.5 - 0.5 * n[8]))


def log_scalar(m) -> tuple:
    """log of a rotation matrix (9 floats) whose angle is well below pi (rad), as
    ``rotations.rotvec_from_matrix_scalar``."""
    c = max(-1.0, min(1.0, 0.5 * (m[0] + m[4] + m[8] - 1.0)))
    a = math.acos(c)
    k = 0.5 if a < 1e-6 else 0.5 * (a / math.sin(a))
    return (k * (m[7] - m[5]), k * (m[2] - m[6]), k * (m[3] - m[1]))


def predict(pc, phi, dt: float, qa: float, qb: float) -> tuple:
    """F P F^T + diag(qa I, qb I), F = [[Phi^T, -dt I], [0, I]] (packed in, packed out)."""
    a00, a01, a02, a11, a12, a22, b00, b01, b02, b10, b11, b12, b20, b21, b22, \
        c00, c01, c02, c11, c12, c22 = pc
    p00, p01, p02, p10, p11, p12, p20, p21, p22 = phi
    # B' = Phi^T B - dt C
    n00 = p00 * b00 + p10 * b10 + p20 * b20 - dt * c00
    n01 = p00 * b01 + p10 * b11 + p20 * b21 - dt * c01
    n02 = p00 * b02 + p10 * b12 + p20 * b22 - dt * c02
    n10 = p01 * b00 + p11 * b10 + p21 * b20 - dt * c01
    n11 = p01 * b01 + p11 * b11 + p21 * b21 - dt * c11
    n12 = p01 * b02 + p11 * b12 + p21 * b22 - dt * c12
    n20 = p02 * b00 + p12 * b10 + p22 * b20 - dt * c02
    n21 = p02 * b01 + p12 * b11 + p22 * b21 - dt * c12
    n22 = p02 * b02 + p12 * b12 + p22 * b22 - dt * c22
    # M = Phi^T A - dt B^T
    m00 = p00 * a00 + p10 * a01 + p20 * a02 - dt * b00
    m01 = p00 * a01 + p10 * a11 + p20 * a12 - dt * b10
    m02 = p00 * a02 + p10 * a12 + p20 * a22 - dt * b20
    m10 = p01 * a00 + p11 * a01 + p21 * a02 - dt * b01
    m11 = p01 * a01 + p11 * a11 + p21 * a12 - dt * b11
    m12 = p01 * a02 + p11 * a12 + p21 * a22 - dt * b21
    m20 = p02 * a00 + p12 * a01 + p22 * a02 - dt * b02
    m21 = p02 * a01 + p12 * a11 + p22 * a12 - dt * b12
    m22 = p02 * a02 + p12 * a12 + p22 * a22 - dt * b22
    # A' = M Phi - dt B' + qa I, upper triangle
    return (m00 * p00 + m01 * p10 + m02 * p20 - dt * n00 + qa,
            m00 * p01 + m01 * p11 + m02 * p21 - dt * n01,
            m00 * p02 + m01 * p12 + m02 * p22 - dt * n02,
            m10 * p01 + m11 * p11 + m12 * p21 - dt * n11 + qa,
            m10 * p02 + m11 * p12 + m12 * p22 - dt * n12,
            m20 * p02 + m21 * p12 + m22 * p22 - dt * n22 + qa,
            n00, n01, n02, n10, n11, n12, n20, n21, n22,
            c00 + qb, c01, c02, c11 + qb, c12, c22 + qb)


def inv_sym3(s00: float, s01: float, s02: float, s11: float, s12: float,
             s22: float) -> tuple:
    """Upper triangle of the inverse of a symmetric positive-definite 3x3 (adjugate / det)."""
    c00 = s11 * s22 - s12 * s12
    c01 = s02 * s12 - s01 * s22
    c02 = s01 * s12 - s02 * s11
    d = 1.0 / (s00 * c00 + s01 * c01 + s02 * c02)
    return (c00 * d, c01 * d, c02 * d, (s00 * s22 - s02 * s02) * d,
            (s01 * s02 - s00 * s12) * d, (s00 * s11 - s01 * s01) * d)


def quad_sym3(si, x: float, y: float, z: float) -> float:
    """(x, y, z) Si (x, y, z)^T of a packed symmetric Si (6 floats)."""
    s00, s01, s02, s11, s12, s22 = si
    return (s00 * x * x + s11 * y * y + s22 * z * z
            + 2.0 * (s01 * x * y + s02 * x * z + s12 * y * z))


def update3(pc, u, v, si, nu) -> tuple:
    """The Kalman update of a 3-D measurement with P H^T = [[U], [V]] (3x3 each), S^-1 = Si
    (packed symmetric) and innovation nu: (packed P', dx (6 floats))."""
    a00, a01, a02, a11, a12, a22, b00, b01, b02, b10, b11, b12, b20, b21, b22, \
        c00, c01, c02, c11, c12, c22 = pc
    u00, u01, u02, u10, u11, u12, u20, u21, u22 = u
    v00, v01, v02, v10, v11, v12, v20, v21, v22 = v
    s00, s01, s02, s11, s12, s22 = si
    n0, n1, n2 = nu
    # gains K = U Si, L = V Si
    k00 = u00 * s00 + u01 * s01 + u02 * s02
    k01 = u00 * s01 + u01 * s11 + u02 * s12
    k02 = u00 * s02 + u01 * s12 + u02 * s22
    k10 = u10 * s00 + u11 * s01 + u12 * s02
    k11 = u10 * s01 + u11 * s11 + u12 * s12
    k12 = u10 * s02 + u11 * s12 + u12 * s22
    k20 = u20 * s00 + u21 * s01 + u22 * s02
    k21 = u20 * s01 + u21 * s11 + u22 * s12
    k22 = u20 * s02 + u21 * s12 + u22 * s22
    l00 = v00 * s00 + v01 * s01 + v02 * s02
    l01 = v00 * s01 + v01 * s11 + v02 * s12
    l02 = v00 * s02 + v01 * s12 + v02 * s22
    l10 = v10 * s00 + v11 * s01 + v12 * s02
    l11 = v10 * s01 + v11 * s11 + v12 * s12
    l12 = v10 * s02 + v11 * s12 + v12 * s22
    l20 = v20 * s00 + v21 * s01 + v22 * s02
    l21 = v20 * s01 + v21 * s11 + v22 * s12
    l22 = v20 * s02 + v21 * s12 + v22 * s22
    return ((a00 - (k00 * u00 + k01 * u01 + k02 * u02),
             a01 - (k00 * u10 + k01 * u11 + k02 * u12),
             a02 - (k00 * u20 + k01 * u21 + k02 * u22),
             a11 - (k10 * u10 + k11 * u11 + k12 * u12),
             a12 - (k10 * u20 + k11 * u21 + k12 * u22),
             a22 - (k20 * u20 + k21 * u21 + k22 * u22),
             b00 - (k00 * v00 + k01 * v01 + k02 * v02),
             b01 - (k00 * v10 + k01 * v11 + k02 * v12),
             b02 - (k00 * v20 + k01 * v21 + k02 * v22),
             b10 - (k10 * v00 + k11 * v01 + k12 * v02),
             b11 - (k10 * v10 + k11 * v11 + k12 * v12),
             b12 - (k10 * v20 + k11 * v21 + k12 * v22),
             b20 - (k20 * v00 + k21 * v01 + k22 * v02),
             b21 - (k20 * v10 + k21 * v11 + k22 * v12),
             b22 - (k20 * v20 + k21 * v21 + k22 * v22),
             c00 - (l00 * v00 + l01 * v01 + l02 * v02),
             c01 - (l00 * v10 + l01 * v11 + l02 * v12),
             c02 - (l00 * v20 + l01 * v21 + l02 * v22),
             c11 - (l10 * v10 + l11 * v11 + l12 * v12),
             c12 - (l10 * v20 + l11 * v21 + l12 * v22),
             c22 - (l20 * v20 + l21 * v21 + l22 * v22)),
            (k00 * n0 + k01 * n1 + k02 * n2, k10 * n0 + k11 * n1 + k12 * n2,
             k20 * n0 + k21 * n1 + k22 * n2, l00 * n0 + l01 * n1 + l02 * n2,
             l10 * n0 + l11 * n1 + l12 * n2, l20 * n0 + l21 * n1 + l22 * n2))


def update1(pc, pa, pb, s: float, nu: float) -> tuple:
    """The Kalman update of a scalar measurement with P H^T = (pa, pb) (3 + 3), innovation
    variance s and innovation nu: (packed P', dx (6 floats))."""
    a00, a01, a02, a11, a12, a22, b00, b01, b02, b10, b11, b12, b20, b21, b22, \
        c00, c01, c02, c11, c12, c22 = pc
    x0, x1, x2 = pa
    y0, y1, y2 = pb
    k0, k1, k2, k3, k4, k5 = x0 / s, x1 / s, x2 / s, y0 / s, y1 / s, y2 / s
    return ((a00 - k0 * x0, a01 - k0 * x1, a02 - k0 * x2, a11 - k1 * x1, a12 - k1 * x2,
             a22 - k2 * x2,
             b00 - k0 * y0, b01 - k0 * y1, b02 - k0 * y2, b10 - k1 * y0, b11 - k1 * y1,
             b12 - k1 * y2, b20 - k2 * y0, b21 - k2 * y1, b22 - k2 * y2,
             c00 - k3 * y0, c01 - k3 * y1, c02 - k3 * y2, c11 - k4 * y1, c12 - k4 * y2,
             c22 - k5 * y2),
            (k0 * nu, k1 * nu, k2 * nu, k3 * nu, k4 * nu, k5 * nu))


def rest_terms(pc, rn: float) -> tuple:
    """(U, V, Si) of the zero-rate update: H = [0, I], noise variance rn per axis."""
    c00, c01, c02, c11, c12, c22 = pc[15:]
    return (pc[6:15], (c00, c01, c02, c01, c11, c12, c02, c12, c22),
            inv_sym3(c00 + rn, c01, c02, c11 + rn, c12, c22 + rn))


def pose_terms(pc, var: float) -> tuple:
    """(U, V, Si) of a full attitude measurement: H = [I, 0], noise variance var per axis."""
    a00, a01, a02, a11, a12, a22, b00, b01, b02, b10, b11, b12, b20, b21, b22 = pc[:15]
    return ((a00, a01, a02, a01, a11, a12, a02, a12, a22),
            (b00, b10, b20, b01, b11, b21, b02, b12, b22),
            inv_sym3(a00 + var, a01, a02, a11 + var, a12, a22 + var))


def accel_terms(pc, e0: float, e1: float, e2: float, var: float) -> tuple:
    """(U, V, Si) of the accelerometer: H = [[e]x, 0] (e = g R^T e_z, m/s^2), noise variance
    var per axis. Rows of U = A H_a^T are e x (rows of A), rows of V = B^T H_a^T are
    e x (columns of B), and H_a U is e x (columns of U)."""
    a00, a01, a02, a11, a12, a22, b00, b01, b02, b10, b11, b12, b20, b21, b22, \
        _, _, _, _, _, _ = pc  # unpacked whole: cheaper than a slice
    u00, u01, u02 = e1 * a02 - e2 * a01, e2 * a00 - e0 * a02, e0 * a01 - e1 * a00
    u10, u11, u12 = e1 * a12 - e2 * a11, e2 * a01 - e0 * a12, e0 * a11 - e1 * a01
    u20, u21, u22 = e1 * a22 - e2 * a12, e2 * a02 - e0 * a22, e0 * a12 - e1 * a02
    v = (e1 * b20 - e2 * b10, e2 * b00 - e0 * b20, e0 * b10 - e1 * b00,
         e1 * b21 - e2 * b11, e2 * b01 - e0 * b21, e0 * b11 - e1 * b01,
         e1 * b22 - e2 * b12, e2 * b02 - e0 * b22, e0 * b12 - e1 * b02)
    si = inv_sym3(e1 * u20 - e2 * u10 + var, e1 * u21 - e2 * u11, e1 * u22 - e2 * u12,
                  e2 * u01 - e0 * u21 + var, e2 * u02 - e0 * u22, e0 * u12 - e1 * u02 + var)
    return (u00, u01, u02, u10, u11, u12, u20, u21, u22), v, si


def inject(r, b, pc, dx) -> tuple:
    """Move the nominal state (R, b) by the error-state correction dx (6 floats) and reset
    the covariance for the moved linearisation point (first order, G = I - [dtheta/2]x):
    (R', b', packed P')."""
    x, y, z, d0, d1, d2 = dx
    r = mat_mul(r, matrix_from_rotvec_scalar(x, y, z))
    b = (b[0] + d0, b[1] + d1, b[2] + d2)
    hx, hy, hz = 0.5 * x, 0.5 * y, 0.5 * z
    # all 21 unpacked and one tuple built: a slice and a concatenation cost more
    a00, a01, a02, a11, a12, a22, b00, b01, b02, b10, b11, b12, b20, b21, b22, \
        c00, c01, c02, c11, c12, c22 = pc
    # T = G A
    t00, t01, t02 = a00 + hz * a01 - hy * a02, a01 + hz * a11 - hy * a12, \
        a02 + hz * a12 - hy * a22
    t10, t11, t12 = a01 - hz * a00 + hx * a02, a11 - hz * a01 + hx * a12, \
        a12 - hz * a02 + hx * a22
    t20, t21, t22 = a02 + hy * a00 - hx * a01, a12 + hy * a01 - hx * a11, \
        a22 + hy * a02 - hx * a12
    # A' = T G^T (upper triangle), B' = G B
    return r, b, (t00 + hz * t01 - hy * t02, t01 - hz * t00 + hx * t02,
                  t02 + hy * t00 - hx * t01, t11 - hz * t10 + hx * t12,
                  t12 + hy * t10 - hx * t11, t22 + hy * t20 - hx * t21,
                  b00 + hz * b10 - hy * b20, b01 + hz * b11 - hy * b21,
                  b02 + hz * b12 - hy * b22, b10 - hz * b00 + hx * b20,
                  b11 - hz * b01 + hx * b21, b12 - hz * b02 + hx * b22,
                  b20 + hy * b00 - hx * b10, b21 + hy * b01 - hx * b11,
                  b22 + hy * b02 - hx * b12, c00, c01, c02, c11, c12, c22)
