"""The true (as built) mechanism: a coaxial 3-RRR SPM with per-limb geometry errors.

``CoaxialSPM`` has one set of link angles for all limbs and platform joints exactly 120° apart.
A built device has neither, so the twin carries its own small generalisation (kinematics/spm.py
is left as the controllers' nominal model). Limb ``i`` has its own ``alpha1_i``, ``alpha2_i``,
``beta_i`` and platform-joint azimuth ``eta_i`` (nominally ``2 pi i / 3``); the actuators stay
coaxial (a tilted stack would only tilt the base frame). With the same conventions as
``CoaxialSPM``::

    w_i = (sin a1_i cos(e_i - theta_i), sin a1_i sin(e_i - theta_i), -cos a1_i),  e_i = 2 pi i/3
    v_i0 = (-sin eta_i sin b_i, cos eta_i sin b_i, cos b_i);  v_i = R v_i0;  w_i . v_i = cos a2_i

Actuator zero offsets are not geometry: they are where the actuators physically sit when the
firmware's count is 0 (``TrueMechanism.zero_offset``), applied by the twin.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.errors import KinematicsError, UnreachableError
from spmctl.kinematics.spm import CoaxialSPM

__all__ = ["TrueMechanism"]

_ETA = 2.0 * np.pi * np.arange(3) / 3.0
_U = np.array([0.0, 0.0, -1.0])
_TOL = 1e-13
_MAX_ITER = 20
_COARSE = 16  # a long batch is first solved on every 16th sample, for warm starts


def _wrap(a):
    return (np.asarray(a) + np.pi) % (2.0 * np.pi) - np.pi


def _expmap(delta: np.ndarray) -> np.ndarray:
    """Rotation matrices exp(hat(delta)) for rotation vectors (N, 3) -> (N, 3, 3)."""
    th2 = np.einsum("ni,ni->n", delta, delta)
    th = np.sqrt(th2)
    small = th2 < 1e-12
    safe = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    k = np.zeros((len(delta), 3, 3))
    k[:, 0, 1], k[:, 0, 2] = -delta[:, 2], delta[:, 1]
    k[:, 1, 0], k[:, 1, 2] = delta[:, 2], -delta[:, 0]
    k[:, 2, 0], k[:, 2, 1] = -delta[:, 1], delta[:, 0]
    return np.eye(3) + a[:, None, None] * k + b[:, None, None] * (k @ k)


class TrueMechanism:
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
        self.v_home = np.stack([-np.sin(self.eta) * np.sin(self.beta),
                                np.cos(self.eta) * np.sin(self.beta), np.cos(self.beta)], -1)
        # the nominal model with the mean link angles, for robust first guesses
        self.nominal = CoaxialSPM(float(np.mean(self.alpha1)), float(np.mean(self.alpha2)),
                                  float(np.mean(self.beta)))
        home = self.ipk(Rotation.identity())
        self._home_det_sign = float(np.sign(np.linalg.det(
            np.cross(self.intermediate_axes(home), self.v_home))))

    @classmethod
    def from_nominal(cls, spm: CoaxialSPM) -> "TrueMechanism":
        """An exact copy of a nominal model (no errors)."""
        return cls(spm.alpha1, spm.alpha2, spm.beta)

    @classmethod
    def perturbed(cls, spm: CoaxialSPM, rng: np.random.Generator, link_sigma: float,
                  azimuth_sigma: float, zero_sigma: float) -> "TrueMechanism":
        """A built copy of ``spm`` with normal errors (1-sigma, rad) drawn from ``rng``."""
        d = rng.standard_normal((5, 3))
        return cls(spm.alpha1 + link_sigma * d[0], spm.alpha2 + link_sigma * d[1],
                   spm.beta + link_sigma * d[2], _ETA + azimuth_sigma * d[3],
                   zero_sigma * d[4])

    def __repr__(self) -> str:
        deg = np.degrees
        return (f"TrueMechanism(alpha1={deg(self.alpha1).round(4).tolist()}°, "
                f"alpha2={deg(self.alpha2).round(4).tolist()}°, "
                f"beta={deg(self.beta).round(4).tolist()}°, eta={deg(self.eta).round(4).tolist()}°, "
                f"zero_offset={deg(self.zero_offset).round(4).tolist()}°)")

    # ------------------------------------------------------------------ kinematics
    def intermediate_axes(self, theta) -> np.ndarray:
        """Unit intermediate joint axes w_i (base frame) for actuator angles (..., 3) -> (..., 3, 3)."""
        phi = _ETA - np.asarray(theta, dtype=float)
        return np.stack([self._s1 * np.cos(phi), self._s1 * np.sin(phi),
                         np.broadcast_to(-self._c1, phi.shape)], axis=-1)

    def ipk(self, rot: Rotation, reference=None) -> np.ndarray:
        """Actuator angles (rad) of the working mode (the root ``CoaxialSPM.ipk`` uses) for one
        or several orientations; with ``reference`` the representative nearest to it."""
        m = rot.as_matrix()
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
        theta = _wrap(_ETA - phi)
        if reference is not None:
            ref = np.asarray(reference, dtype=float).reshape(theta.shape)
            theta = ref + _wrap(theta - ref)
        return theta[0] if single else theta

    def residual(self, rot: Rotation, theta) -> np.ndarray:
        """Loop-closure residuals w_i . v_i - cos alpha2_i, shape (N, 3) (dimensionless)."""
        m = rot.as_matrix().reshape(-1, 3, 3)
        v = np.einsum("nij,kj->nki", m, self.v_home)
        w = self.intermediate_axes(np.asarray(theta, dtype=float).reshape(-1, 3))
        return np.einsum("nki,nki->nk", w, v) - self._c2

    def _newton(self, theta: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        w = self.intermediate_axes(theta)
        m = m.copy()
        active = np.arange(len(m))
        for _ in range(_MAX_ITER):
            v = np.einsum("nij,kj->nki", m[active], self.v_home)
            r = np.einsum("nki,nki->nk", w[active], v) - self._c2
            keep = np.max(np.abs(r), axis=1) >= _TOL
            active, r, v = active[keep], r[keep], v[keep]
            if active.size == 0:
                break
            jac = np.cross(v, w[active])
            det = np.linalg.det(jac)
            ok = np.abs(det) > 1e-12
            active, r, jac = active[ok], r[ok], jac[ok]
            delta = -np.linalg.solve(jac, r[..., None])[..., 0]
            norm = np.linalg.norm(delta, axis=1)
            delta *= np.minimum(1.0, 0.3 / np.maximum(norm, 1e-300))[:, None]
            m[active] = _expmap(delta) @ m[active]
        v = np.einsum("nij,kj->nki", m, self.v_home)
        r = np.max(np.abs(np.einsum("nki,nki->nk", w, v) - self._c2), axis=1)
        b = np.einsum("nki,nki->nk", np.cross(_U, w), v)
        det_a = np.linalg.det(np.cross(w, v))
        ok = ((r < 1e-10) & (m[:, 2, 2] > 0.0) & np.all(b < 0.0, axis=1)
              & (np.sign(det_a) == self._home_det_sign))
        return m, ok

    def fpk(self, theta, guess: Rotation | None = None) -> Rotation:
        """Platform orientation(s) of the device's assembly mode for physical actuator angles
        ``theta`` (rad, (3,) or (N, 3), time-ordered for a batch).

        A batch is warm-started: from ``guess`` (a single Rotation near the first sample) when
        it is short, else from a coarse solve of every 16th sample through the nominal model.
        Raises ``KinematicsError`` when a pose does not converge to the assembly mode.
        """
        t = np.asarray(theta, dtype=float)
        single = t.ndim == 1
        t = t.reshape(-1, 3)
        n = len(t)
        if n == 0:
            return Rotation.from_quat(np.empty((0, 4)))
        if guess is not None and n <= 2 * _COARSE:
            m0 = np.broadcast_to(guess.as_matrix().reshape(-1, 3, 3)[-1], (n, 3, 3))
        else:
            idx = np.arange(0, n, _COARSE)
            coarse = self.nominal.fpk(t[idx]).as_matrix().reshape(-1, 3, 3)
            mc, okc = self._newton(t[idx], coarse)
            if not np.all(okc):
                raise KinematicsError("built mechanism: forward kinematics failed for actuator "
                                      f"angles {np.degrees(t[idx][~okc][0]).round(3).tolist()}°")
            m0 = mc[np.minimum(np.arange(n) // _COARSE, len(idx) - 1)]
        m, ok = self._newton(t, np.asarray(m0))
        if not np.all(ok):
            # fall back to a sequential continuation over the failed samples
            for j in np.flatnonzero(~ok):
                start = m[j - 1][None] if j > 0 else self.nominal.fpk(t[j]).as_matrix()[None]
                mj, okj = self._newton(t[j:j + 1], start)
                if not okj[0]:
                    raise KinematicsError(
                        "built mechanism: no pose in the device's assembly mode for actuator "
                        f"angles {np.degrees(t[j]).round(4).tolist()}°")
                m[j] = mj[0]
        rot = Rotation.from_matrix(m)
        return rot[0] if single else rot
