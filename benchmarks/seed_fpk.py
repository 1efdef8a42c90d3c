"""The seed thesis's forward kinematics, re-implemented as the benchmark baseline.

This is our own reconstruction of the method described in the seed's appendix 6.6 and in
``../shared/seed/FACTS.md`` ("Checked numerically"); it keeps the seed's method and its
defects on purpose, so that ``bench_kinematics.py`` can measure them beside ``CoaxialSPM.fpk``.
Never use it to drive anything.

The method
----------
* Unknowns: the three platform joint axes ``v_0, v_1, v_2`` in the base frame, stacked as one
  9-vector ``x = (v_0, v_1, v_2)`` (dimensionless).
* Nine equations (all dimensionless): ``w_i . v_i = cos alpha2`` (3 loop closures, ``w_i`` from
  the actuator angles), ``v_i . v_j = v_i0 . v_j0`` (3, the fixed home value; the seed uses the
  same value for all three pairs, which holds for the symmetric platform) and ``|v_i|^2 = 1``
  (3).
* ``scipy.optimize.fsolve`` with its defaults (finite-difference Jacobian, ``xtol=1.49e-8``) from
  the 512 starting guesses whose nine components are each -1 or +1, in the seed's order: start
  ``k`` (0 ... 511) is the 9-bit binary expansion of ``k``, most significant bit first, ``1`` ->
  +1 and ``0`` -> -1 (so start 0 is all -1 and start 511 all +1). fsolve's "not making good
  progress" warnings are not exceptions, so, as in the seed, an unconverged result still goes on
  to the acceptance check.
* Each result is turned straight into a matrix ``R = [v_0 v_1 v_2] [v_00 v_10 v_20]^-1`` (columns),
  which maps every home axis onto the solved one. Because the nine equations only fix dot
  products, a solved triad may be a mirror image (``det R = -1``) or the platform-down assembly
  mode; nothing in the seed's method rejects them. (The seed itself went through a yaw-pitch-roll
  unwinding first; FACTS.md's reconstruction, which we follow, turns the triad straight into a
  matrix.)
* Acceptance: the first start whose matrix passes the seed's inverse-kinematics check is
  returned. The check recomputes the actuator angles from ``R`` in closed form and compares them
  with the inputs with numpy's ``isclose(check, theta, rtol=1e-2)`` (``|d| <= 1e-8 + 0.01 |theta|``,
  rad) on actuators 0, 2 and 2 again: actuator 1 is never compared (the seed's defect).

The closed-form check (``SeedFPK.ipk_matrix``) is an equivalent of the seed's closed-form
inverse kinematics, written on a raw 3x3 matrix because a mirror-image ``R`` is not a
``scipy`` ``Rotation`` and so cannot be given to ``CoaxialSPM.ipk``: per limb it takes the same
working-mode root as ``CoaxialSPM.ipk`` (``phi = psi - atan2(sqrt(rho^2 - k^2), k)``; the seed's
"first root of the quadratic", which it chose because it matches the device), and then the
seed's ``verify_position`` test (the angles ``w_i``-``v_i`` = alpha2 and ``v_i``-``n`` = beta with
numpy ``isclose`` defaults, ``n = R e_z``), returning NaN for all three angles where a limb
cannot close or the test fails, as the seed did. For a proper rotation it equals
``CoaxialSPM.ipk`` (``tests/test_seed_baseline.py`` checks this).

Variants
--------
``SeedFPK(model)`` is the seed as it was; ``SeedFPK(model, filtered=True)`` ("seed-filtered")
additionally rejects mirror images (``det R <= 0``) and platform-down poses (``R[2, 2] <= 0``,
the platform normal's z component) before the check.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy import optimize

from spmctl import CoaxialSPM

__all__ = ["N_STARTS", "SeedResult", "SeedFPK", "start_guess", "seed_check_passes"]

N_STARTS = 512
_ETA = 2.0 * np.pi * np.arange(3) / 3.0
_U = np.array([0.0, 0.0, -1.0])


def start_guess(k: int) -> np.ndarray:
    """The seed's k-th starting guess (9,): bits of k, most significant first, 1 -> +1, 0 -> -1."""
    if not 0 <= k < N_STARTS:
        raise ValueError(f"start index must lie in 0 ... {N_STARTS - 1}, got {k!r}")
    return np.array([1.0 if bit == "1" else -1.0 for bit in format(k, "09b")])


def seed_check_passes(theta_check, theta) -> bool:
    """The seed's acceptance test on actuator angles (rad, (3,) each): 0, 2 and 2 again.

    ``numpy.isclose(check[k], theta[k], rtol=1e-2)`` for k = 0, 2, 2; actuator 1 is ignored.
    NaN in a compared entry fails.
    """
    c = np.asarray(theta_check, dtype=float)
    t = np.asarray(theta, dtype=float)
    return bool(np.isclose(c[0], t[0], rtol=1e-2) and np.isclose(c[2], t[2], rtol=1e-2)
                and np.isclose(c[2], t[2], rtol=1e-2))


@dataclass(frozen=True)
class SeedResult:
    """Outcome of one seed solve.

    matrix: the accepted (3, 3) matrix (platform -> base; may be improper or platform-down for
        the unfiltered variant), or None when no start was accepted.
    start: index of the accepted start (0 ... 511), -1 when none.
    n_calls: how many fsolve calls were made.
    """

    matrix: np.ndarray | None
    start: int
    n_calls: int


class SeedFPK:
    """The seed's forward kinematics for a ``CoaxialSPM`` geometry (see the module docstring).

    Parameters
    ----------
    model:
        The geometry (only ``alpha1``, ``alpha2``, ``beta`` and ``v_home`` are used). The home
        triad must not be coplanar (``beta != 90°``), since ``R`` is built from its inverse.
    filtered:
        False: the seed as it was. True: also reject ``det R <= 0`` and ``R[2, 2] <= 0``.
    """

    def __init__(self, model: CoaxialSPM, filtered: bool = False):
        if not isinstance(model, CoaxialSPM):
            raise TypeError(f"model must be a CoaxialSPM, got {type(model).__name__}")
        self.model = model
        self.filtered = bool(filtered)
        self._s1, self._c1 = math.sin(model.alpha1), math.cos(model.alpha1)
        self._c2 = math.cos(model.alpha2)
        vh = np.asarray(model.v_home, dtype=float)  # (limb, xyz)
        home_cols = vh.T
        if abs(np.linalg.det(home_cols)) < 1e-9:
            raise ValueError(
                f"beta = {math.degrees(model.beta):.6g}° makes the home joint axes coplanar; the "
                "seed's triad-to-matrix step needs beta != 90°")
        self._home_cols_inv = np.linalg.inv(home_cols)
        # the seed's single pair value, cos of the angle between v_00 and v_10
        self._cos_pair = float(vh[0] @ vh[1])

    # ----------------------------------------------------------------- the equations
    def intermediate_axes(self, theta) -> np.ndarray:
        """w_i (3, 3), rows = limbs, for actuator angles theta (3,) rad (same as the model's)."""
        return self.model.intermediate_axes(np.asarray(theta, dtype=float))

    def residual(self, x, w: np.ndarray) -> np.ndarray:
        """The nine residuals (9,) for x = (v_0, v_1, v_2) (9,) and w (3, 3), dimensionless.

        Order: three loop closures, the pairs (0,1), (1,2), (2,0), the three unit norms.
        """
        v0x, v0y, v0z, v1x, v1y, v1z, v2x, v2y, v2z = x
        c2, cp = self._c2, self._cos_pair
        r = np.empty(9)
        r[0] = w[0, 0] * v0x + w[0, 1] * v0y + w[0, 2] * v0z - c2
        r[1] = w[1, 0] * v1x + w[1, 1] * v1y + w[1, 2] * v1z - c2
        r[2] = w[2, 0] * v2x + w[2, 1] * v2y + w[2, 2] * v2z - c2
        r[3] = v0x * v1x + v0y * v1y + v0z * v1z - cp
        r[4] = v1x * v2x + v1y * v2y + v1z * v2z - cp
        r[5] = v2x * v0x + v2y * v0y + v2z * v0z - cp
        r[6] = v0x * v0x + v0y * v0y + v0z * v0z - 1.0
        r[7] = v1x * v1x + v1y * v1y + v1z * v1z - 1.0
        r[8] = v2x * v2x + v2y * v2y + v2z * v2z - 1.0
        return r

    def matrix_from_triad(self, x) -> np.ndarray:
        """R (3, 3) with R v_i0 = v_i for x = (v_0, v_1, v_2) (9,); improper for a mirror triad."""
        cols = np.asarray(x, dtype=float).reshape(3, 3).T
        return cols @ self._home_cols_inv

    # ----------------------------------------------------------------- the check
    def ipk_matrix(self, m: np.ndarray) -> np.ndarray:
        """Closed-form actuator angles (3,) rad, wrapped to [-pi, pi), of a raw matrix (3, 3).

        The working-mode root of ``CoaxialSPM.ipk``, followed by the seed's position test; all
        NaN when a limb cannot close or the test fails (see the module docstring).
        """
        m = np.asarray(m, dtype=float)
        v = m @ self.model.v_home.T  # columns = v_i
        vx, vy, vz = v[0], v[1], v[2]
        k = (self._c2 + self._c1 * vz) / self._s1
        disc = vx * vx + vy * vy - k * k
        nan = np.full(3, np.nan)
        if np.any(disc < 0.0):
            return nan
        phi = np.arctan2(vy, vx) - np.arctan2(np.sqrt(disc), k)
        theta = (_ETA - phi + np.pi) % (2.0 * np.pi) - np.pi
        # the seed's verify_position: the joint angles must come out as built
        w = self.model.intermediate_axes(theta)  # rows
        n = m[:, 2]
        for i in range(3):
            vi = v[:, i]
            if not (np.isclose(_angle(_U, w[i]), self.model.alpha1)
                    and np.isclose(_angle(w[i], vi), self.model.alpha2)
                    and np.isclose(_angle(vi, n), self.model.beta)):
                return nan
        return theta

    def _candidate_ok(self, m: np.ndarray, theta: np.ndarray) -> bool:
        if self.filtered and (np.linalg.det(m) <= 0.0 or m[2, 2] <= 0.0):
            return False
        return seed_check_passes(self.ipk_matrix(m), theta)

    # ----------------------------------------------------------------- the solve
    def solve(self, theta) -> SeedResult:
        """Run the seed's search for actuator angles theta (3,) rad; see ``SeedResult``."""
        t = np.asarray(theta, dtype=float)
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise ValueError(f"theta must be 3 finite actuator angles (rad), got {theta!r}")
        w = self.intermediate_axes(t)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            for k in range(N_STARTS):
                try:
                    x = optimize.fsolve(self.residual, start_guess(k), args=(w,))
                except RuntimeError:
                    continue
                m = self.matrix_from_triad(x)
                if self._candidate_ok(m, t):
                    return SeedResult(m, k, k + 1)
        return SeedResult(None, -1, N_STARTS)

    def all_solutions(self, theta) -> list[tuple[int, np.ndarray]]:
        """Every start's fsolve result as (start, matrix), no acceptance (for tests, slow)."""
        t = np.asarray(theta, dtype=float)
        w = self.intermediate_axes(t)
        out = []
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            for k in range(N_STARTS):
                x = optimize.fsolve(self.residual, start_guess(k), args=(w,))
                out.append((k, self.matrix_from_triad(x)))
        return out


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    """Angle (rad) between two vectors of any length."""
    c = float(a @ b) / (float(np.linalg.norm(a)) * float(np.linalg.norm(b)))
    return math.acos(max(-1.0, min(1.0, c)))
