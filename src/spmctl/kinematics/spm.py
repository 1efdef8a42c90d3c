"""The coaxial 3-RRR spherical parallel manipulator.

Geometry (docs/conventions.md has the figure in words):

* All three base joints turn about one axis, ``u = (0, 0, -1)``: the actuators are a coaxial stack
  under the platform. Limb ``i`` (0, 1, 2) sits at ``eta_i = 2 pi i / 3``.
* Intermediate joint axis of limb ``i`` for actuator angle ``theta_i`` (rad)::

      w_i = (sin a1 cos(eta_i - theta_i), sin a1 sin(eta_i - theta_i), -cos a1)

  so a positive actuator angle turns the limb clockwise seen from above, and adding ``c`` to
  all three actuator angles turns the platform by ``-c`` about z (the yaw decoupling).
* Platform joint axis of limb ``i`` at home (platform frame = base frame)::

      v_i0 = (-sin eta_i sin b, cos eta_i sin b, cos b);   v_i = R v_i0

* Loop closure of limb ``i``: ``w_i . v_i = cos a2``.

Each limb closes for two actuator angles. The device uses the one for which
``B_i = (u x w_i) . v_i < 0`` (the root that gives actuator angle 0 at home for the textbook
geometry); for the device geometry (50°, 75°, 100°) that puts the home pose at
-11.25° on every actuator (``actuator_origin``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.errors import GeometryError, KinematicsError, UnreachableError
from spmctl.kinematics.global_fpk import global_solutions
from spmctl.kinematics.scalar import (
    NEWTON_MAX_ITER,
    NEWTON_TOL,
    RESIDUAL_ACCEPT,
    fpk_newton_scalar,
    ipk_scalar,
    jacobian_rows_scalar,
)
from spmctl.rotations import (
    matrix_from_quat_scalar,
    matrix_from_rotvec,
    quat_xyzw_from_matrix_scalar,
    rotation_from_matrix,
    wrap_angle,
)
from spmctl.rotations.fast import held_quat_scalar, quat_of, rotation_from_quat_scalar

__all__ = ["CoaxialSPM"]

_U = np.array([0.0, 0.0, -1.0])
ETA = 2.0 * np.pi * np.arange(3) / 3.0

# Newton on SO(3): tolerance, iterations, acceptance (kinematics.scalar's, shared)
_NEWTON_TOL, _NEWTON_MAX_ITER, _RESIDUAL_ACCEPT = NEWTON_TOL, NEWTON_MAX_ITER, RESIDUAL_ACCEPT


@dataclass(frozen=True)
class _Solve:
    """Result of a batch Newton solve: matrices (N,3,3), converged (N,), max residual (N,)."""

    matrix: np.ndarray
    converged: np.ndarray
    residual: np.ndarray


class CoaxialSPM:
    """Kinematic model of a coaxial 3-RRR SPM with link angles ``alpha1``, ``alpha2``, ``beta``.

    Parameters
    ----------
    alpha1:
        Angle (rad) between the actuator axis and each intermediate joint axis (proximal link).
    alpha2:
        Angle (rad) between intermediate and platform joint axes (distal link).
    beta:
        Angle (rad) between the platform normal and each platform joint axis.
    """

    def __init__(self, alpha1: float, alpha2: float, beta: float):
        for name, value in (("alpha1", alpha1), ("alpha2", alpha2), ("beta", beta)):
            if not isinstance(value, (int, float, np.floating, np.integer)):
                raise GeometryError(f"{name} must be a number of radians, got {value!r}")
            if not math.isfinite(value):
                raise GeometryError(f"{name} must be finite, got {value!r}")
            if not 0.0 < value < math.pi:
                raise GeometryError(
                    f"{name} = {math.degrees(value):.6g}° cannot be built: link angles must lie "
                    "strictly between 0° and 180°")
        self.alpha1 = float(alpha1)
        self.alpha2 = float(alpha2)
        self.beta = float(beta)
        self._s1, self._c1 = math.sin(alpha1), math.cos(alpha1)
        self._c2 = math.cos(alpha2)
        self.v_home = np.stack(
            [-np.sin(ETA) * math.sin(beta), np.cos(ETA) * math.sin(beta),
             np.full(3, math.cos(beta))], axis=-1)  # (limb, xyz), platform frame
        # flattened R (row-major, index 3 i + j) -> v components (index 3 i + limb)
        self._v_map = np.zeros((9, 9))
        for i in range(3):
            for j in range(3):
                self._v_map[3 * i + j, 3 * i:3 * i + 3] = self.v_home[:, j]
        self._v_map_t = np.ascontiguousarray(self._v_map.T)
        self._cos_eta_c, self._sin_eta_c = np.cos(ETA)[:, None], np.sin(ETA)[:, None]
        # the same constants as plain floats, for one pose (``kinematics.scalar``)
        self._eta_list = ETA.tolist()
        self._v_home_list = [tuple(row) for row in self.v_home.tolist()]
        self._scalar = ((self._s1,) * 3, (self._c1,) * 3, (self._c2,) * 3, self._v_home_list)
        # Can the platform be assembled at home at all?  Limb i closes iff rho^2 >= k^2.
        k_home = (self._c2 + self._c1 * math.cos(beta)) / self._s1
        if k_home**2 > math.sin(beta) ** 2 * (1.0 - 1e-9):
            raise GeometryError(
                f"geometry alpha1={math.degrees(alpha1):.6g}°, alpha2={math.degrees(alpha2):.6g}°, "
                f"beta={math.degrees(beta):.6g}° cannot be built: the limbs cannot close at the "
                "home pose (|cos alpha2 + cos alpha1 cos beta| must be < sin alpha1 sin beta); "
                "change alpha2")
        home = self.ipk(Rotation.identity())
        self.actuator_origin = float(home[0])
        """Actuator angle (rad) of every limb at the home pose (the same for all three)."""
        self._home_det_sign = float(np.sign(np.linalg.det(self.a_matrix(
            np.eye(3)[None], home[None])[0])))
        if self._home_det_sign == 0.0:
            raise GeometryError("geometry is singular at the home pose (det A = 0); change beta")
        s1, c1, c2, vh = self._scalar  # ``fpk_newton_scalar``'s geometry, in its order
        self._newton_consts = (s1, c1, c2, self._eta_list, vh, self._home_det_sign)
        # Basis for the global solve: home triad [v0, v1, v0 x v1] and its inverse.
        h = np.stack([self.v_home[0], self.v_home[1],
                      np.cross(self.v_home[0], self.v_home[1])], axis=-1)
        self._home_basis_inv = np.linalg.inv(h)
        self._cos_v01 = float(self.v_home[0] @ self.v_home[1])

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_degrees(cls, alpha1: float, alpha2: float, beta: float) -> "CoaxialSPM":
        """Build from link angles in degrees."""
        for name, value in (("alpha1", alpha1), ("alpha2", alpha2), ("beta", beta)):
            if not isinstance(value, (int, float, np.floating, np.integer)):
                raise GeometryError(f"{name} must be a number of degrees, got {value!r}")
        return cls(math.radians(alpha1), math.radians(alpha2), math.radians(beta))

    @classmethod
    def device(cls) -> "CoaxialSPM":
        """The thesis's device as built: alpha1 = 50°, alpha2 = 75°, beta = 100°."""
        return cls.from_degrees(50.0, 75.0, 100.0)

    @classmethod
    def textbook(cls) -> "CoaxialSPM":
        """The textbook geometry: alpha1 = 45°, alpha2 = 90°, beta = 90°."""
        return cls.from_degrees(45.0, 90.0, 90.0)

    def __repr__(self) -> str:
        return (f"CoaxialSPM.from_degrees({math.degrees(self.alpha1):.6g}, "
                f"{math.degrees(self.alpha2):.6g}, {math.degrees(self.beta):.6g})")

    @property
    def link_angles(self) -> tuple[float, float, float]:
        """(alpha1, alpha2, beta) in rad."""
        return (self.alpha1, self.alpha2, self.beta)

    # ------------------------------------------------------------------ joint axes
    def intermediate_axes(self, theta) -> np.ndarray:
        """Unit intermediate joint axes w_i (base frame) for actuator angles (..., 3) -> (..., 3, 3)."""
        phi = ETA - np.asarray(theta, dtype=float)
        return np.stack([self._s1 * np.cos(phi), self._s1 * np.sin(phi),
                         np.full(phi.shape, -self._c1)], axis=-1)

    def platform_axes(self, rot: Rotation) -> np.ndarray:
        """Unit platform joint axes v_i (base frame) of orientation(s) -> (3, 3) or (N, 3, 3)."""
        m = rot.as_matrix()
        return np.einsum("...ij,kj->...ki", m, self.v_home)

    # ------------------------------------------------------------------ inverse kinematics
    @staticmethod
    def _matrices(rot: Rotation) -> tuple[np.ndarray, bool]:
        if not isinstance(rot, Rotation):
            raise TypeError(f"expected a scipy Rotation, got {type(rot).__name__}")
        m = rot.as_matrix()
        single = m.ndim == 2
        return (m[None] if single else m), single

    def _ipk_matrices(self, m: np.ndarray, raise_unreachable: bool = True):
        """Actuator angles (N, 3) and discriminants (N, 3) for rotation matrices (N, 3, 3)."""
        # all nine components of v_i = R v_i0 in one product, laid out (component, pose) so that
        # the element-wise work below runs on contiguous rows: rows x0 x1 x2 y0 .. z2
        v = self._v_map_t @ m.reshape(len(m), 9).T
        vx, vy, vz = v[0:3], v[3:6], v[6:9]
        k = vz * (self._c1 / self._s1)
        k += self._c2 / self._s1
        disc = vx * vx
        disc += vy * vy
        disc -= k * k
        if raise_unreachable and np.any(disc < 0.0):
            limb, n = (int(x) for x in np.argwhere(disc < 0.0)[np.argmin(
                np.argwhere(disc < 0.0)[:, 1])])
            where = f"pose {n}: " if m.shape[0] > 1 else ""
            raise UnreachableError(
                f"{where}limb {limb} cannot close (its platform joint is out of the reach of "
                "its links); the orientation is outside the workspace", limb=limb, index=n)
        # rho cos(phi - psi) = k  ->  phi = psi - chi with cos chi = k / rho, sin chi = s / rho.
        # (cos phi, sin phi) ~ (vx k + vy s, vy k - vx s); theta = eta - phi in one atan2, so the
        # result keeps full precision everywhere (no acos of a ratio near +-1, no cancellation).
        sq = np.sqrt(np.maximum(disc, 0.0))
        cx = vx * k
        cx += vy * sq
        sx = vy * k
        sx -= vx * sq
        y = self._sin_eta_c * cx
        y -= self._cos_eta_c * sx
        x = self._cos_eta_c * cx
        x += self._sin_eta_c * sx
        theta = np.arctan2(y, x).T
        disc = disc.T
        return theta, disc

    def ipk(self, rot: Rotation, reference=None) -> np.ndarray:
        """Actuator angles (rad) of the device's working mode for orientation(s) ``rot``.

        Returns shape (3,) for a single rotation, (N, 3) for a stacked one, in [-pi, pi], or, with ``reference`` (same shape), the representative nearest to it (to
        follow an actuator through full turns). Raises ``UnreachableError`` naming the limb.
        """
        if isinstance(rot, Rotation) and rot.single:  # one pose: on plain floats
            theta = self._ipk_single(rot, reference)
            if theta is not None:
                return theta
            # a limb cannot close: the array path below names it
        m, single = self._matrices(rot)
        theta, _ = self._ipk_matrices(m)
        if reference is not None:
            ref = np.asarray(reference, dtype=float).reshape(theta.shape)
            theta = ref + wrap_angle(theta - ref)
        return theta[0] if single else theta

    def _ipk_single(self, rot: Rotation, reference) -> np.ndarray | None:
        """``ipk`` of one pose on plain floats (``scalar.ipk_scalar``, the same formulas to
        rounding); None where a limb cannot close."""
        theta = ipk_scalar(*self._scalar, matrix_from_quat_scalar(quat_of(rot)))
        if theta is None:
            return None
        if reference is None:
            return np.array(theta)
        if type(reference) is np.ndarray and reference.shape == (3,):
            r0, r1, r2 = reference.tolist()
        else:
            r0, r1, r2 = np.asarray(reference, dtype=float).reshape(3).tolist()
        t0, t1, t2 = theta
        # ``ref + wrap_angle(theta - ref)`` on floats (float % is numpy's remainder, bit for
        # bit), ``wrap_angle_scalar`` written out
        pi, tau = math.pi, 2.0 * math.pi
        return np.array((r0 + ((t0 - r0 + pi) % tau - pi), r1 + ((t1 - r1 + pi) % tau - pi),
                         r2 + ((t2 - r2 + pi) % tau - pi)))

    def ipk_if_reachable(self, rot: Rotation, reference=None) -> np.ndarray | None:
        """``is_reachable`` and ``ipk`` in one solve: None where a limb cannot close."""
        if isinstance(rot, Rotation) and rot.single:  # one pose: on plain floats
            return self._ipk_single(rot, reference)
        m, single = self._matrices(rot)
        theta, disc = self._ipk_matrices(m, raise_unreachable=False)
        if not single or not np.all(disc >= 0.0):
            return None if single else self.ipk(rot, reference)
        ref = None if reference is None else np.asarray(reference, dtype=float)
        return theta[0] if ref is None else (ref + wrap_angle(theta - ref))[0]

    def is_reachable(self, rot: Rotation) -> np.ndarray | bool:
        """Whether every limb closes for each orientation (bool or (N,) bool)."""
        m, single = self._matrices(rot)
        _, disc = self._ipk_matrices(m, raise_unreachable=False)
        ok = np.all(disc >= 0.0, axis=-1)
        return bool(ok[0]) if single else ok

    # ------------------------------------------------------------------ velocity kinematics
    def a_matrix(self, m: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """Rows w_i x v_i (N, 3, 3) of poses ``m`` (N, 3, 3) at actuator angles ``theta``:
        their determinant's sign tells the assembly mode's side."""
        v = np.einsum("nij,kj->nki", m, self.v_home)
        return np.cross(self.intermediate_axes(theta), v)

    def _jacobian_matrices(self, m: np.ndarray, theta: np.ndarray) -> np.ndarray:
        v = np.einsum("nij,kj->nki", m, self.v_home)
        w = self.intermediate_axes(theta)
        a = np.cross(w, v)
        b = np.einsum("nki,nki->nk", np.cross(_U, w), v)
        if np.any(np.abs(b) < 1e-12):
            n, limb = (int(x) for x in np.argwhere(np.abs(b) < 1e-12)[0])
            raise UnreachableError(
                f"limb {limb} is at a serial singularity (pose {n}); the Jacobian is unbounded",
                limb=limb, index=n)
        return a / b[..., None]

    def jacobian(self, rot: Rotation) -> np.ndarray:
        """Inverse velocity Jacobian J with theta_dot = J @ omega (omega in the base frame).

        Shape (3, 3) for one rotation, (N, 3, 3) for a stacked one. J = B^-1 A with rows of A
        ``w_i x v_i`` and B = diag((u x w_i) . v_i).
        """
        if isinstance(rot, Rotation) and rot.single:  # one pose: on plain floats
            return np.array(self.jacobian_rows(quat_of(rot)))
        m, single = self._matrices(rot)
        theta, _ = self._ipk_matrices(m)
        j = self._jacobian_matrices(m, theta)
        return j[0] if single else j

    def jacobian_rows(self, quat) -> list[tuple[float, float, float]]:
        """``jacobian`` of one pose given as its quaternion (x, y, z, w), as 3 rows of floats."""
        return jacobian_rows_scalar(*self._scalar, matrix_from_quat_scalar(quat))

    def condition_number(self, rot: Rotation) -> np.ndarray | float:
        """Dexterity measure: 2-norm condition number of J (1 is isotropic, inf is singular)."""
        j = self.jacobian(rot)
        c = np.linalg.cond(j)
        return float(c) if np.ndim(c) == 0 else c

    def actuator_rates(self, rot: Rotation, omega) -> np.ndarray:
        """Actuator rates (rad/s) for base-frame angular velocities (rad/s) at orientation(s)."""
        j = self.jacobian(rot)
        return np.einsum("...ij,...j->...i", j, np.asarray(omega, dtype=float))

    def angular_velocity(self, rot: Rotation, theta_dot) -> np.ndarray:
        """Base-frame angular velocity (rad/s) produced by actuator rates (rad/s): J^-1 theta_dot."""
        j = self.jacobian(rot)
        return np.linalg.solve(j, np.asarray(theta_dot, dtype=float)[..., None])[..., 0]

    # ------------------------------------------------------------------ yaw decoupling
    @staticmethod
    def yaw_shift(theta, dyaw) -> np.ndarray:
        """Actuator angles that turn the platform by a further ``dyaw`` (rad) about base z.

        ``ipk(Rz(dyaw) * R) == ipk(R) - dyaw`` and ``fpk(theta - dyaw) == Rz(dyaw) * fpk(theta)``.
        """
        return np.asarray(theta, dtype=float) - np.asarray(dyaw, dtype=float)[..., None]

    # ------------------------------------------------------------------ forward kinematics
    def _check_theta(self, theta) -> tuple[np.ndarray, bool]:
        if isinstance(theta, np.ndarray) and theta.shape == (3,) and theta.dtype == float:
            if not all(map(math.isfinite, theta.tolist())):
                raise ValueError("actuator angles contain NaN or infinite values")
            return theta[None], True
        t = np.asarray(theta, dtype=float)
        if t.shape[-1:] != (3,) or t.ndim not in (1, 2):
            raise ValueError(f"actuator angles must have shape (3,) or (N, 3), got {t.shape}")
        if not np.all(np.isfinite(t)):
            raise ValueError("actuator angles contain NaN or infinite values")
        return (t[None] if t.ndim == 1 else t), t.ndim == 1

    def _residual(self, m: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        v = np.einsum("nij,kj->nki", m, self.v_home)
        return np.einsum("nki,nki->nk", w, v) - self._c2, v

    def _newton(self, theta: np.ndarray, m0: np.ndarray) -> _Solve:
        """Newton on SO(3), R <- exp(delta^) R, for all poses at once (theta (N,3), m0 (N,3,3))."""
        w = self.intermediate_axes(theta)
        m = m0.copy()
        converged = np.zeros(len(m), dtype=bool)
        active = np.arange(len(m))
        res_max = np.full(len(m), np.inf)
        for _ in range(_NEWTON_MAX_ITER):
            r, v = self._residual(m[active], w[active])
            rmax = np.max(np.abs(r), axis=1)
            res_max[active] = rmax
            done = rmax < _NEWTON_TOL
            converged[active[done]] = True
            keep = ~done & (rmax < 10.0)  # a residual that large has diverged
            active, r, v = active[keep], r[keep], v[keep]
            if active.size == 0:
                break
            jac = np.cross(v, w[active])  # d r_i / d delta = v_i x w_i
            try:
                delta = -np.linalg.solve(jac, r[..., None])[..., 0]
            except np.linalg.LinAlgError:
                # singular somewhere: solve one by one and drop the singular poses
                delta = np.zeros_like(r)
                good = np.ones(len(active), dtype=bool)
                for j in range(len(active)):
                    try:
                        delta[j] = -np.linalg.solve(jac[j], r[j])
                    except np.linalg.LinAlgError:
                        good[j] = False
                active, delta = active[good], delta[good]
            # limit the step so a far start cannot jump across the workspace
            norm = np.linalg.norm(delta, axis=1)
            delta *= np.minimum(1.0, 0.5 / np.maximum(norm, 1e-300))[:, None]
            m[active] = matrix_from_rotvec(delta) @ m[active]
        # a last residual after the final step
        r, _ = self._residual(m, w)
        res_max = np.max(np.abs(r), axis=1)
        converged |= res_max < _RESIDUAL_ACCEPT
        return _Solve(m, converged & (res_max < _RESIDUAL_ACCEPT), res_max)

    def _newton_single(self, theta, m0) -> list[float] | None:
        """``scalar.fpk_newton_scalar`` of this geometry: theta 3 floats, m0 9 floats (or
        (3, 3)) -> the solved matrix (9 floats) in the device's assembly mode, or None."""
        if isinstance(m0, np.ndarray):
            m0 = m0.ravel().tolist()
        return fpk_newton_scalar(*self._newton_consts, theta, m0)

    def device_mode(self, m: np.ndarray, theta: np.ndarray) -> np.ndarray:
        """Which solved poses are the device's assembly mode: (N,) bool.

        Platform up, every limb in the working mode of ``ipk`` (B_i < 0, so ``ipk`` gives back
        ``theta``), and on the home side of the parallel singularity (sign det A as at home).
        """
        v = np.einsum("nij,kj->nki", m, self.v_home)
        w = self.intermediate_axes(theta)
        b = np.einsum("nki,nki->nk", np.cross(_U, w), v)
        det_a = np.linalg.det(np.cross(w, v))
        up = m[:, 2, 2] > 0.0
        return up & np.all(b < 0.0, axis=1) & (np.sign(det_a) == self._home_det_sign)

    def _yaw_guess(self, theta: np.ndarray) -> np.ndarray:
        """Start for a solve without a guess: the home pose turned by the mean actuator offset."""
        c = -np.angle(np.mean(np.exp(1j * (theta - self.actuator_origin)), axis=1))
        cz, sz = np.cos(c), np.sin(c)
        m = np.zeros((len(theta), 3, 3))
        m[:, 0, 0], m[:, 0, 1], m[:, 1, 0], m[:, 1, 1], m[:, 2, 2] = cz, -sz, sz, cz, 1.0
        return m

    def fpk(self, theta, guess: Rotation | None = None) -> Rotation:
        """Platform orientation of the device's assembly mode for actuator angles (rad).

        ``theta`` of shape (3,) gives a single ``Rotation``, (N, 3) a stacked one. With ``guess``
        (the previous pose, single or stacked) a local Newton solve is run from it; without one,
        from the yaw-decoupled home pose. Any pose that does not converge to the device's
        assembly mode (platform up, the working mode whose ``ipk`` reproduces ``theta``) is
        solved again globally. Raises ``KinematicsError`` when no such pose exists.
        """
        t, single = self._check_theta(theta)
        if guess is not None:
            if not isinstance(guess, Rotation):
                raise TypeError(f"guess must be a scipy Rotation, got {type(guess).__name__}")
            if single and guess.single:  # the hot path of a control loop: one warm solve
                m1 = self._newton_single(t[0].tolist(), matrix_from_quat_scalar(quat_of(guess)))
                if m1 is not None:
                    return rotation_from_quat_scalar(quat_xyzw_from_matrix_scalar(m1))
            m0 = guess.as_matrix()
            if m0.ndim == 3 and m0.shape[0] != len(t):
                raise ValueError(f"guess holds {m0.shape[0]} rotations for {len(t)} actuator "
                                 "sets")
            m0 = np.broadcast_to(m0[None] if m0.ndim == 2 else m0, (len(t), 3, 3))
        else:
            m0 = self._yaw_guess(t)
            if single:
                m1 = self._newton_single(t[0].tolist(), m0[0])
                if m1 is not None:
                    return rotation_from_quat_scalar(quat_xyzw_from_matrix_scalar(m1))
        return self._fpk_batch(t, np.array(m0), single)

    def fpk_quat(self, theta, guess) -> list[float]:
        """``quat_of(fpk(theta, guess))`` of one pose on plain floats, for a control loop
        (no ``Rotation`` built or read on the warm path, ~25 µs less): ``theta`` shape (3,),
        ``guess`` the previous pose's quaternion (x, y, z, w) as a ``Rotation`` holds it. The
        same Newton, global fallback and errors as ``fpk``."""
        if type(theta) is np.ndarray and theta.shape == (3,) and theta.dtype == float:
            t3 = theta.tolist()  # the warm path: no (1, 3) view, one conversion
            if math.isfinite(t3[0]) and math.isfinite(t3[1]) and math.isfinite(t3[2]):
                m1 = fpk_newton_scalar(*self._newton_consts, t3, matrix_from_quat_scalar(guess))
                if m1 is not None:  # the quaternion rotation_from_quat_scalar would hold
                    return held_quat_scalar(quat_xyzw_from_matrix_scalar(m1))
        t, single = self._check_theta(theta)
        if not single:
            raise ValueError("fpk_quat takes one set of actuator angles, shape (3,)")
        m0 = matrix_from_quat_scalar(guess)
        m1 = self._newton_single(t[0].tolist(), m0)
        if m1 is not None:  # the quaternion rotation_from_quat_scalar would hold
            return held_quat_scalar(quat_xyzw_from_matrix_scalar(m1))
        return quat_of(self._fpk_batch(t, np.array(m0).reshape(1, 3, 3), True))

    def _fpk_batch(self, t: np.ndarray, m0: np.ndarray, single: bool) -> Rotation:
        """``fpk`` from the start matrices ``m0`` (N, 3, 3) by the batch Newton and the global
        solve; ``KinematicsError`` naming the first set without a pose."""
        m, ok = self._solve_batch(t, m0)
        if not np.all(ok):
            n = int(np.flatnonzero(~ok)[0])
            where = f"actuator set {n}: " if not single else ""
            raise KinematicsError(
                f"{where}no platform pose in the device's assembly mode exists for actuator "
                f"angles {np.round(np.degrees(t[n]), 4).tolist()}°")
        return rotation_from_matrix(m[0] if single else m)

    def _solve_batch(self, t: np.ndarray, m0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Newton from ``m0``, the global solve for whatever did not reach the device's mode:
        matrices (N, 3, 3) (identity where none exists) and found (N,) bool."""
        sol = self._newton(t, m0)
        ok = sol.converged & self.device_mode(sol.matrix, t)
        m = sol.matrix
        if not np.all(ok):
            bad = np.flatnonzero(~ok)
            m_bad, found = self._global_device(t[bad])
            m[bad] = np.where(found[:, None, None], m_bad, np.eye(3))
            ok[bad] = found
        return m, ok

    def fpk_all(self, theta) -> Rotation:
        """Every real assembly mode (proper rotations) for one set of actuator angles (3,).

        Returns a stacked ``Rotation``, possibly empty; the device's own mode is among them when
        it exists. Mirror-image triads (improper, det -1) are not rotations and never appear.
        """
        t, single = self._check_theta(theta)
        if not single:
            raise ValueError("fpk_all takes one set of actuator angles, shape (3,)")
        poses = self._global_all(t)[0]
        return rotation_from_matrix(poses.reshape(-1, 3, 3))

    def fpk_mask(self, theta) -> tuple[Rotation | None, np.ndarray]:
        """Batch ``fpk`` that flags instead of raising: (poses or None, ok (N,) bool).

        Poses where ``ok`` is False hold the identity.
        """
        t, _ = self._check_theta(theta)
        m, ok = self._solve_batch(t, self._yaw_guess(t))
        return rotation_from_matrix(m), ok

    # ------------------------------------------------------------------ global solve
    def _global_device(self, theta: np.ndarray, chunk: int = 256):
        """Device-mode pose (N,3,3) and found flag (N,) from the global solve."""
        out = np.tile(np.eye(3), (len(theta), 1, 1))
        found = np.zeros(len(theta), dtype=bool)
        for start in range(0, len(theta), chunk):
            sl = slice(start, start + chunk)
            for j, poses in enumerate(self._global_all(theta[sl]), start=start):
                if len(poses) == 0:
                    continue
                mode = self.device_mode(poses, np.broadcast_to(theta[j], (len(poses), 3)))
                if np.any(mode):
                    cand = poses[mode]
                    # several device-mode poses would be ambiguous: take the least tilted
                    out[j] = cand[np.argmax(cand[:, 2, 2])]
                    found[j] = True
        return out, found

    def _global_all(self, theta: np.ndarray) -> list[np.ndarray]:
        """All proper-rotation solutions for each actuator set (N,3) -> list of (k,3,3)
        (``global_fpk.global_solutions``)."""
        return global_solutions(self, theta)
