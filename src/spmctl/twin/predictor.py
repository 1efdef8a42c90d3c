"""The twin's pose predictor: Newton's starting poses from the latest solved pose.

The platform's rate over the last chunk, ``omega`` (base frame, rad/s), carries the anchor pose
A (solved at ``t_anchor``) forward by the Cayley map of ``(t - t_anchor) omega``:
cay(s w) A = A + ka (s W A + s W W A / 2), ka = s / (1 + s^2 |w|^2 / 4) (W = hat(omega)), an
exact rotation. It is only a start: the forward kinematics decides the pose. Matrices are 9
floats, row-major.
"""

from __future__ import annotations

import numpy as np

__all__ = ["cayley_starts", "omega_since", "predictor"]


def predictor(t_anchor: float, a, omega: tuple[float, float, float]) -> tuple:
    """The predictor of anchor ``a`` (9 floats) at ``t_anchor`` (s) under ``omega`` (rad/s):
    (t_anchor, A, W A, W W A, |w|^2 / 4), on floats."""
    ox, oy, oz = omega
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
    w1 = (oy * a6 - oz * a3, oy * a7 - oz * a4, oy * a8 - oz * a5,
          oz * a0 - ox * a6, oz * a1 - ox * a7, oz * a2 - ox * a8,
          ox * a3 - oy * a0, ox * a4 - oy * a1, ox * a5 - oy * a2)
    b0, b1, b2, b3, b4, b5, b6, b7, b8 = w1
    w2 = (oy * b6 - oz * b3, oy * b7 - oz * b4, oy * b8 - oz * b5,
          oz * b0 - ox * b6, oz * b1 - ox * b7, oz * b2 - ox * b8,
          ox * b3 - oy * b0, ox * b4 - oy * b1, ox * b5 - oy * b2)
    return t_anchor, a, w1, w2, 0.25 * (ox * ox + oy * oy + oz * oz)


def omega_since(m, a, span: float) -> tuple[float, float, float]:
    """The base-frame rate (rad/s) that turned ``a`` into ``m`` (9 floats each) in ``span`` s
    (> 0): the small-angle log of M A^T over ``span`` (only a predictor)."""
    a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
    m0, m1, m2, m3, m4, m5, m6, m7, m8 = m
    h = 0.5 / span
    return (h * ((m6 * a3 + m7 * a4 + m8 * a5) - (m3 * a6 + m4 * a7 + m5 * a8)),
            h * ((m0 * a6 + m1 * a7 + m2 * a8) - (m6 * a0 + m7 * a1 + m8 * a2)),
            h * ((m3 * a0 + m4 * a1 + m5 * a2) - (m0 * a3 + m1 * a4 + m2 * a5)))


def cayley_starts(sd: np.ndarray, q, a: np.ndarray, wa: np.ndarray,
                  wwa: np.ndarray) -> np.ndarray:
    """The predicted poses, all at once: ``sd`` (N,) s since each anchor, ``q`` |w|^2 / 4
    (scalar or (N,)), A, W A, W W A as (9,) or (N, 9) -> (N, 9); element by element the
    operations of the float predictor (the same bits)."""
    ka = sd / (1.0 + q * sd * sd)
    return a + ka[:, None] * wa + (0.5 * ka * sd)[:, None] * wwa
