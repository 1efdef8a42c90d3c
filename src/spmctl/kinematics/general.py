"""A coaxial 3-RRR SPM with per-limb geometry: the as-built (true) mechanism of the twin, and
the calibrated model a firmware can load (``spmctl calibrate``).

``CoaxialSPM`` has one set of link angles for all limbs and platform joints exactly 120° apart.
A built device has neither, so the twin carries its own small generalisation (kinematics/spm.py
is left as the controllers' nominal model). Limb ``i`` has its own ``alpha1_i``, ``alpha2_i``,
``beta_i`` and platform-joint azimuth ``eta_i`` (nominally ``2 pi i / 3``); the actuators stay
coaxial (a tilted stack would only tilt the base frame). With the same conventions as
``CoaxialSPM``::

    w_i = (sin a1_i cos(e_i - theta_i), sin a1_i sin(e_i - theta_i), -cos a1_i),  e_i = 2 pi i/3
    v_i0 = (-sin eta_i sin b_i, cos eta_i sin b_i, cos b_i);  v_i = R v_i0;  w_i . v_i = cos a2_i

Actuator zero offsets are not geometry: they are where the actuators physically sit when the
firmware's count is 0 (``GeneralSPM.zero_offset``), applied by the twin.
"""

from __future__ import annotations

import math
from functools import cached_property

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.errors import KinematicsError, UnreachableError
from spmctl.kinematics.spm import CoaxialSPM
from spmctl.rotations import matrix_from_quat_xyzw, quat_xyzw_from_matrix, wrap_angle

__all__ = ["GeneralSPM", "TrueMechanism"]

_ETA = 2.0 * np.pi * np.arange(3) / 3.0
_U = np.array([0.0, 0.0, -1.0])
_TOL = 1e-11  # |residual| at which Newton stops (quadratic: the pose is then good to ~1e-11 rad)
_MAX_ITER = 20
# ``newton_floats`` stops after a step of |d|^2 below this: the residual after it is at most
# |d|^2 / 2 (|w_i| = |v_i| = 1, the Cayley step is exact to first order), 2e-12 < _TOL, so
# the residual evaluation that would confirm it (and return the same matrix) is skipped
_EARLY = 4e-12
_COARSE = 16  # a long batch is first solved on every 16th sample, for warm starts
_BLOCK = 1024  # Newton on at most this many poses at once: its rows (18 x 1024 floats) stay in cache
# gathers for cross products on rows 3 a + i (component a of vector i), see ``_newton``
_A1 = [3 * ((a + 1) % 3) + i for a in range(3) for i in range(3)]
_A2 = [3 * ((a + 2) % 3) + i for a in range(3) for i in range(3)]
_CROSS_A = np.array(_A1 + _A2)  # v[a+1, i], v[a+2, i]
_CROSS_B = np.array(_A2 + _A1)  # w[a+2, i], w[a+1, i]
_I1 = [3 * ((a + 1) % 3) + (i + 1) % 3 for a in range(3) for i in range(3)]
_I2 = [3 * ((a + 2) % 3) + (i + 2) % 3 for a in range(3) for i in range(3)]
_I3 = [3 * ((a + 2) % 3) + (i + 1) % 3 for a in range(3) for i in range(3)]
_I4 = [3 * ((a + 1) % 3) + (i + 2) % 3 for a in range(3) for i in range(3)]
_ADJ_A = np.array(_I1 + _I3)  # j[a+1, i+1], j[a+2, i+1]
_ADJ_B = np.array(_I2 + _I4)  # j[a+2, i+2], j[a+1, i+2]
_ROT_D = np.array([(a + 1) % 3 for a in range(3) for _ in range(3)]
                  + [(a + 2) % 3 for a in range(3) for _ in range(3)])  # d[a+1], d[a+2]
_ROT_X = np.array([3 * ((a + 2) % 3) + c for a in range(3) for c in range(3)]
                  + [3 * ((a + 1) % 3) + c for a in range(3) for c in range(3)])  # x[a+2], x[a+1]


class GeneralSPM:
    """Per-limb SPM geometry (rad): ``alpha1``, ``alpha2``, ``beta``, ``eta`` each shape (3,),
    plus the actuators' zero offsets ``zero_offset`` (3,) (rad, physical angle minus nominal
    angle at count 0)."""

    def __init__(self, alpha1, alpha2, beta, eta=None, zero_offset=None):
        self.alpha1 = np.broadcast_to(np.asarray(alpha1, dtype=float), (3,)).copy()
        self.alpha2 = np.broadcast_to(np.asarray(alpha2, dtype=float), (3,)).copy()
        self.beta = np.broadcast_to(np.asarray(beta, dtype=float), (3,)).copy()
        self.eta = _ETA.copy() if eta is None else np.asarray(eta, dtype=float).reshape(3)
        self.zero_offset = (np.zeros(3) if zero_offset is None
                            else np.asarray(zero_offset, dtype=float).reshape(3))
        for name in ("alpha1", "alpha2", "beta", "eta", "zero_offset"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)}")
        self._s1, self._c1 = np.sin(self.alpha1), np.cos(self.alpha1)
        self._c2 = np.cos(self.alpha2)
        # ``_newton``'s columns of them (computed once)
        self._s1_col, self._c2_col = self._s1[:, None], self._c2[:, None]
        self._neg_c1_col = -self._c1[:, None]
        self.v_home = np.stack([-np.sin(self.eta) * np.sin(self.beta),
                                np.cos(self.eta) * np.sin(self.beta), np.cos(self.beta)], -1)
        # ``newton_floats``'s constants
        self._floats = tuple(self._s1.tolist() + self._c1.tolist() + self._c2.tolist()
                             + self.v_home.ravel().tolist() + _ETA.tolist())  # 21 floats, flat
        home = self.ipk(Rotation.identity())
        self._home_det_sign = float(np.sign(np.linalg.det(
            np.cross(self.intermediate_axes(home), self.v_home))))

    @cached_property
    def nominal(self) -> CoaxialSPM:
        """The nominal model with the mean link angles, for robust first guesses (built when
        first needed: a calibration fit builds a GeneralSPM per step and seldom needs it)."""
        return CoaxialSPM(float(np.mean(self.alpha1)), float(np.mean(self.alpha2)),
                          float(np.mean(self.beta)))

    @classmethod
    def from_nominal(cls, spm: CoaxialSPM) -> "GeneralSPM":
        """An exact copy of a nominal model (no errors)."""
        return cls(spm.alpha1, spm.alpha2, spm.beta)

    @classmethod
    def perturbed(cls, spm: CoaxialSPM, rng: np.random.Generator, link_sigma: float,
                  azimuth_sigma: float, zero_sigma: float) -> "GeneralSPM":
        """A built copy of ``spm`` with normal errors (1-sigma, rad) drawn from ``rng``."""
        d = rng.standard_normal((5, 3))
        return cls(spm.alpha1 + link_sigma * d[0], spm.alpha2 + link_sigma * d[1],
                   spm.beta + link_sigma * d[2], _ETA + azimuth_sigma * d[3],
                   zero_sigma * d[4])

    def __repr__(self) -> str:
        deg = np.degrees
        return (f"GeneralSPM(alpha1={deg(self.alpha1).round(4).tolist()}°, "
                f"alpha2={deg(self.alpha2).round(4).tolist()}°, "
                f"beta={deg(self.beta).round(4).tolist()}°, "
                f"eta={deg(self.eta).round(4).tolist()}°, "
                f"zero_offset={deg(self.zero_offset).round(4).tolist()}°)")

    # ------------------------------------------------------------------ kinematics
    def intermediate_axes(self, theta) -> np.ndarray:
        """Unit intermediate joint axes w_i (base frame), angles (..., 3) -> (..., 3, 3)."""
        phi = _ETA - np.asarray(theta, dtype=float)
        return np.stack([self._s1 * np.cos(phi), self._s1 * np.sin(phi),
                         np.broadcast_to(-self._c1, phi.shape)], axis=-1)

    def ipk(self, rot: Rotation, reference=None) -> np.ndarray:
        """Actuator angles (rad) of the working mode (the root ``CoaxialSPM.ipk`` uses) for one
        or several orientations; with ``reference`` the representative nearest to it."""
        return self.ipk_matrix(rot.as_matrix(), reference)

    def ipk_matrix(self, m: np.ndarray, reference=None) -> np.ndarray:
        """``ipk`` of rotation matrices (3, 3) or (N, 3, 3) (platform -> base)."""
        single = m.ndim == 2
        m = m[None] if single else m
        v = np.einsum("nij,kj->nki", m, self.v_home)
        k = (self._c2 + self._c1 * v[..., 2]) / self._s1
        disc = v[..., 0] ** 2 + v[..., 1] ** 2 - k * k
        if np.any(disc < 0):
            n, limb = (int(x) for x in np.argwhere(disc < 0)[0])
            raise UnreachableError(f"pose {n}: limb {limb} of the built mechanism cannot close",
                                   limb=limb, index=n)
        phi = np.arctan2(v[..., 1], v[..., 0]) - np.arctan2(np.sqrt(disc), k)
        theta = wrap_angle(_ETA - phi)
        if reference is not None:
            ref = np.asarray(reference, dtype=float).reshape(theta.shape)
            theta = ref + wrap_angle(theta - ref)
        return theta[0] if single else theta

    def residual(self, rot: Rotation, theta) -> np.ndarray:
        """Loop-closure residuals w_i . v_i - cos alpha2_i, shape (N, 3) (dimensionless)."""
        m = rot.as_matrix().reshape(-1, 3, 3)
        v = np.einsum("nij,kj->nki", m, self.v_home)
        w = self.intermediate_axes(np.asarray(theta, dtype=float).reshape(-1, 3))
        return np.einsum("nki,nki->nk", w, v) - self._c2

    def _newton(self, theta: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Newton on SO(3), R <- cay(delta) R, for N poses at once: (N,3) angles, (N,3,3)
        starts -> (solved matrices (N,3,3), ok flags: converged to the device's assembly mode).

        Written on rows of shape (N,) stacked 9 at a time (index 3 a + i: component a of limb
        i), with the cross products as one gather, one product and one difference: for the
        batch sizes of a control tick (a few dozen poses) every numpy call costs about the same,
        so the count of calls is the cost. The retraction is the Cayley map, an exact rotation
        that agrees with exp to second order: Newton converges as quadratically to the same
        root (the pose is decided by the loop-closure tolerance, not by the step's map).
        """
        n = len(theta)
        if n > _BLOCK:  # long batches in blocks whose rows stay in cache
            parts = [self._newton(theta[i:i + _BLOCK], m[i:i + _BLOCK])
                     for i in range(0, n, _BLOCK)]
            return (np.concatenate([p[0] for p in parts]),
                    np.concatenate([p[1] for p in parts]))
        phi = _ETA[:, None] - np.asarray(theta, dtype=float).T  # (3 limbs, N)
        w = np.empty((3, 3, n))  # [a, i, n]: component a of w_i
        s1 = self._s1_col
        w[0] = s1 * np.cos(phi)
        w[1] = s1 * np.sin(phi)
        w[2] = self._neg_c1_col
        w9 = w.reshape(9, n)
        # j_i = v_i x w_i: j[a, i] = v[a+1, i] w[a+2, i] - v[a+2, i] w[a+1, i]
        w_pair = w9[_CROSS_B]
        mm = np.asarray(m, dtype=float).transpose(1, 2, 0).reshape(9, n)  # [a, j] rows
        vh = self.v_home
        c2 = self._c2_col
        for it in range(_MAX_ITER + 1):
            # v[a, i] = sum_j m[a, j] vh[i, j]
            v = (vh @ mm.reshape(3, 3, n)).reshape(9, n)
            r = (w9 * v).reshape(3, 3, n).sum(axis=0) - c2  # (3 limbs, N)
            jp = v[_CROSS_A] * w_pair
            j = jp[:9] - jp[9:]  # [a, i]
            # adjugate rows: adj[a, i] = (j_{i+1} x j_{i+2})[a]
            cp = j[_ADJ_A] * j[_ADJ_B]
            adj = cp[:9] - cp[9:]
            det = (j[0::3] * adj[0::3]).sum(axis=0)  # j_0 . (j_1 x j_2)
            r_abs = np.abs(r)
            if it == _MAX_ITER or r_abs.max() < _TOL:
                break
            rj = (adj.reshape(3, 3, n) * r).sum(axis=1)
            d = rj / -det  # (3, N)
            th2 = (d * d).sum(axis=0)
            if not th2.max() <= 0.09:  # at most 0.3 rad per step (and a singular J: see det)
                if np.abs(det).min() < 1e-300:
                    d = rj / -np.where(np.abs(det) < 1e-300, 1e-300, det)
                    th2 = (d * d).sum(axis=0)
                d = d * np.minimum(1.0, 0.3 / np.sqrt(np.maximum(th2, 1e-300)))
                th2 = (d * d).sum(axis=0)
            # cay(d) x = x + ka d x x + ka/2 d x (d x x), ka = 1 / (1 + |d|^2 / 4), columns x of m
            dg = d[_ROT_D]
            xp = dg * mm[_ROT_X]
            a1 = xp[:9] - xp[9:]
            xp = dg * a1[_ROT_X]
            a2 = xp[:9] - xp[9:]
            ka = 1.0 / (1.0 + 0.25 * th2)
            mm = mm + ka * (a1 + (0.5 * a2))
        # working mode: B_i = (u x w_i) . v_i < 0 with u = -z: u x w = (w_y, -w_x, 0)
        b_i = w[1] * v[0:3] - w[0] * v[3:6]
        ok = ((r_abs.max(axis=0) < 1e-9) & (mm[8] > 0.0) & np.all(b_i < 0.0, axis=0)
              & (np.sign(-det) == self._home_det_sign))
        return mm.reshape(3, 3, n).transpose(2, 0, 1), ok

    def fpk(self, theta, guess: Rotation | None = None) -> Rotation:
        """Platform orientation(s) of the device's assembly mode for physical actuator angles
        ``theta`` (rad, (3,) or (N, 3), time-ordered for a batch).

        A batch is warm-started: from ``guess`` (a single Rotation near the first sample) when
        it is short, else from a coarse solve of every 16th sample through the nominal model
        (fast when the batch is time-ordered); samples that do not converge are solved again
        from the nominal model's pose.
        Raises ``KinematicsError`` when a pose does not converge to the assembly mode.
        """
        t = np.asarray(theta, dtype=float)
        single = t.ndim == 1
        if t.reshape(-1, 3).shape[0] == 0:
            return Rotation.from_quat(np.empty((0, 4)))
        g = None if guess is None else guess.as_matrix().reshape(-1, 3, 3)[-1]
        rot = Rotation.from_quat(quat_xyzw_from_matrix(self.fpk_matrices(t.reshape(-1, 3), g)))
        return rot[0] if single else rot

    def fpk_matrices(self, t: np.ndarray, guess: np.ndarray | None = None) -> np.ndarray:
        """``fpk`` on arrays: actuator angles (N, 3) rad, optional guess: one matrix (3, 3) for
        all or one per sample (N, 3, 3) -> rotation matrices (N, 3, 3)."""
        n = len(t)
        if guess is not None and n <= 2 * _COARSE:
            m0 = np.broadcast_to(guess, (n, 3, 3))
        else:
            idx = np.arange(0, n, _COARSE)
            coarse = self.nominal.fpk(t[idx]).as_matrix().reshape(-1, 3, 3)
            mc, okc = self._newton(t[idx], coarse)
            if not okc.all():
                raise KinematicsError("built mechanism: forward kinematics failed for actuator "
                                      f"angles {np.degrees(t[idx][~okc][0]).round(3).tolist()}°")
            # guesses: the coarse solutions interpolated (normalised quaternion lerp)
            q = quat_xyzw_from_matrix(mc)
            flip = np.concatenate([[1.0], np.sign(np.einsum("ni,ni->n", q[1:], q[:-1]))])
            q = q * np.cumprod(np.where(flip == 0, 1.0, flip))[:, None]
            pos = np.arange(n) / _COARSE
            lo = np.minimum(pos.astype(int), len(idx) - 1)
            hi = np.minimum(lo + 1, len(idx) - 1)
            fr = (pos - lo)[:, None]
            qi = (1.0 - fr) * q[lo] + fr * q[hi]
            m0 = matrix_from_quat_xyzw(qi / np.linalg.norm(qi, axis=1, keepdims=True))
        return self.solve_from(t, np.asarray(m0))

    def solve_from(self, t: np.ndarray, m0: np.ndarray) -> np.ndarray:
        """``fpk_matrices`` from one start per sample: angles (N, 3), starts (N, 3, 3) (any N:
        Newton runs on blocks) -> rotation matrices (N, 3, 3); samples that do not converge are
        solved again as ``fpk_matrices`` does."""
        m, ok = self._newton(t, m0)
        if not ok.all():
            # not time-ordered, or a far guess: start again from the nominal model's poses
            bad = np.flatnonzero(~ok)
            mb, okb = self._newton(t[bad], self.nominal.fpk(t[bad]).as_matrix().reshape(-1, 3, 3))
            m[bad[okb]] = mb[okb]
            for j in bad[~okb]:  # last resort: continuation from the previous sample
                start = m[j - 1][None] if j > 0 else self.nominal.fpk(t[j]).as_matrix()[None]
                mj, okj = self._newton(t[j:j + 1], start)
                if not okj[0]:
                    raise KinematicsError(
                        "built mechanism: no pose in the device's assembly mode for actuator "
                        f"angles {np.degrees(t[j]).round(4).tolist()}°")
                m[j] = mj[0]
        return m

    def newton_floats(self, theta: list[float], m: list[float]) -> tuple[float, ...] | None:
        """``_newton`` for one pose on plain floats (a control tick solves a few): angles (3
        floats), start (9 floats, row-major) -> the solved matrix (9 floats), or None where it
        does not converge (within 20 steps of at most 0.3 rad) to the device's assembly mode.
        The same iteration as ``_newton`` (Cayley steps, stop below the same residual), in
        another order of the sums: the pose agrees to the tolerance (~1e-12 rad). A step under
        ``_EARLY`` is the last (the check that would follow it passes); the mode checks then use
        v and det of the iterate before it (1e-6 rad away)."""
        s0, s1, s2, c0, c1, c2, k0, k1, k2, a0, b0, e0, a1, b1, e1, a2, b2, e2, et0, et1, et2 = \
            self._floats  # one unpacking of a flat tuple
        t0, t1, t2 = theta
        p0, p1, p2 = et0 - t0, et1 - t1, et2 - t2
        ux, uy, uz = s0 * math.cos(p0), s0 * math.sin(p0), -c0  # w_0
        vx, vy, vz = s1 * math.cos(p1), s1 * math.sin(p1), -c1  # w_1
        wx, wy, wz = s2 * math.cos(p2), s2 * math.sin(p2), -c2  # w_2
        m0, m1, m2, m3, m4, m5, m6, m7, m8 = m
        tol, early = _TOL, _EARLY  # locals; the tests below are chained comparisons, not abs()
        for it in range(_MAX_ITER + 1):
            # v_i = m vh_i, then the residuals w_i . v_i - cos alpha2_i
            px, py, pz = m0 * a0 + m1 * b0 + m2 * e0, m3 * a0 + m4 * b0 + m5 * e0, \
                m6 * a0 + m7 * b0 + m8 * e0
            qx, qy, qz = m0 * a1 + m1 * b1 + m2 * e1, m3 * a1 + m4 * b1 + m5 * e1, \
                m6 * a1 + m7 * b1 + m8 * e1
            rx, ry, rz = m0 * a2 + m1 * b2 + m2 * e2, m3 * a2 + m4 * b2 + m5 * e2, \
                m6 * a2 + m7 * b2 + m8 * e2
            f0 = ux * px + uy * py + uz * pz - k0
            f1 = vx * qx + vy * qy + vz * qz - k1
            f2 = wx * rx + wy * ry + wz * rz - k2
            # rows j_i = v_i x w_i of d r / d delta, and det
            j00, j01, j02 = py * uz - pz * uy, pz * ux - px * uz, px * uy - py * ux
            j10, j11, j12 = qy * vz - qz * vy, qz * vx - qx * vz, qx * vy - qy * vx
            j20, j21, j22 = ry * wz - rz * wy, rz * wx - rx * wz, rx * wy - ry * wx
            g0, g1, g2 = j11 * j22 - j12 * j21, j12 * j20 - j10 * j22, j10 * j21 - j11 * j20
            det = j00 * g0 + j01 * g1 + j02 * g2
            if -tol < f0 < tol and -tol < f1 < tol and -tol < f2 < tol:
                break
            if it == _MAX_ITER or not (det > 1e-300 or det < -1e-300):
                return None
            # delta = -J^-1 r (adjugate columns j_1 x j_2, j_2 x j_0, j_0 x j_1)
            h0, h1, h2 = j21 * j02 - j22 * j01, j22 * j00 - j20 * j02, j20 * j01 - j21 * j00
            l0, l1, l2 = j01 * j12 - j02 * j11, j02 * j10 - j00 * j12, j00 * j11 - j01 * j10
            nd = -det
            dx = (g0 * f0 + h0 * f1 + l0 * f2) / nd
            dy = (g1 * f0 + h1 * f1 + l1 * f2) / nd
            dz = (g2 * f0 + h2 * f1 + l2 * f2) / nd
            th2 = dx * dx + dy * dy + dz * dz
            if not th2 <= 0.09:
                return None
            # cay(d) x = x + ka (d x x + d x (d x x) / 2) on the columns x of m
            ka = 1.0 / (1.0 + 0.25 * th2)
            cx, cy, cz = dy * m6 - dz * m3, dz * m0 - dx * m6, dx * m3 - dy * m0
            m0 += ka * (cx + 0.5 * (dy * cz - dz * cy))
            m3 += ka * (cy + 0.5 * (dz * cx - dx * cz))
            m6 += ka * (cz + 0.5 * (dx * cy - dy * cx))
            cx, cy, cz = dy * m7 - dz * m4, dz * m1 - dx * m7, dx * m4 - dy * m1
            m1 += ka * (cx + 0.5 * (dy * cz - dz * cy))
            m4 += ka * (cy + 0.5 * (dz * cx - dx * cz))
            m7 += ka * (cz + 0.5 * (dx * cy - dy * cx))
            cx, cy, cz = dy * m8 - dz * m5, dz * m2 - dx * m8, dx * m5 - dy * m2
            m2 += ka * (cx + 0.5 * (dy * cz - dz * cy))
            m5 += ka * (cy + 0.5 * (dz * cx - dx * cz))
            m8 += ka * (cz + 0.5 * (dx * cy - dy * cx))
            if th2 < early:  # converged: the residual check it would pass is skipped
                break
        # the device's mode: platform up, B_i = w_y v_x - w_x v_y < 0, det A on the home side
        if not (m8 > 0.0 and uy * px - ux * py < 0.0 and vy * qx - vx * qy < 0.0
                and wy * rx - wx * ry < 0.0 and math.copysign(1.0, -det) == self._home_det_sign
                and det != 0.0):
            return None
        return (m0, m1, m2, m3, m4, m5, m6, m7, m8)


TrueMechanism = GeneralSPM
"""The twin's name for the model: the built mechanism (truth)."""
