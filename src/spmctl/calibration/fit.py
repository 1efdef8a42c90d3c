"""The fit (``calibrate``): the model of ``calibration.model`` identified from one paired
session (``calibration.session``).

The fit (``calibrate``): telemetry ticks (counts at device times) are paired with the mocap
orientation interpolated at each tick's mocap time; device time maps to host time by a linear
fit of the clock queries, host time to mocap time by a polynomial whose coefficients are fitted
together with the geometry (the MCU clock's warming is not linear; the coarse start comes from
cross-correlating angular speed, which neither ``F`` nor ``G`` changes). Robust nonlinear least
squares (``scipy.optimize.least_squares``, soft-L1) on the rotation-vector residuals
``log(R_mocap^-1 . model)`` with an analytic Jacobian (implicit differentiation of the loop
closures), plus a weak Tikhonov prior towards the nominal geometry.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.ndimage import median_filter
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from spmctl.analysis.align import ncc_peak
from spmctl.calibration.model import _ETA, _N_GEOM, STEP_RAD, Calibration, theta_from_counts
from spmctl.calibration.session import SessionData, read_session
from spmctl.calibration.settings import CalibrationSettings
from spmctl.calibration.stacks import (
    const_left,
    const_right,
    rotvec_from_small_matrix,
    stack_cross,
    stack_inv,
    stack_mul,
    stack_mul_t,
)
from spmctl.errors import CalibrationError, KinematicsError, UnreachableError
from spmctl.kinematics.general import GeneralSPM
from spmctl.kinematics.spm import CoaxialSPM
from spmctl.rotations import (
    hat,
    left_jacobian,
    left_jacobian_inv,
    matrix_from_rotvec_scalar,
    matrix_nearest,
)

_FRAMES_FTOL = 1e-6  # least_squares' ftol for the frames-only fit (see calibrate)

__all__ = ["calibrate", "calibrate_session", "evaluate", "FitProblem", "MocapTrack",
           "initial_frames"]


class MocapTrack:
    """The measured orientation, interpolated on SO(3) (constant body rate between samples,
    i.e. Slerp), with the body rate and the gap length at each query."""

    def __init__(self, t: np.ndarray, rot: Rotation):
        self.t = np.asarray(t, dtype=float)
        self.m = rot.as_matrix().reshape(-1, 3, 3)
        self.h = np.diff(self.t)
        self.w = rotvec_from_small_matrix(stack_mul_t(self.m[:-1], self.m[1:])) / self.h[:, None]  # body rate per interval (rad/s)
        # m exp(hat(w dt)) = m + sin(r dt) m K + (1 - cos(r dt)) m K^2 with r = |w|, K = hat(w / r):
        # m K and m K^2 per interval here, so that a query (every step of the fit) multiplies
        # no matrices
        self._rate = np.linalg.norm(self.w, axis=1)
        k = hat(self.w / np.where(self._rate > 0.0, self._rate, 1.0)[:, None])
        self._m_k = self.m[:-1] @ k
        self._m_k2 = self._m_k @ k

    def __call__(self, tq: np.ndarray):
        j = np.clip(np.searchsorted(self.t, tq, side="right") - 1, 0, len(self.t) - 2)
        th = self._rate[j] * (np.asarray(tq, dtype=float) - self.t[j])
        vers = 2.0 * np.sin(0.5 * th) ** 2  # 1 - cos, without its cancellation
        m = (self.m[j] + np.sin(th)[:, None, None] * self._m_k[j]
             + vers[:, None, None] * self._m_k2[j])
        return m, self.w[j], self.h[j], j

    def covered(self, tq: np.ndarray, max_gap_s: float, margin_s: float = 0.0) -> np.ndarray:
        j = np.clip(np.searchsorted(self.t, tq, side="right") - 1, 0, len(self.t) - 2)
        inside = (tq >= self.t[0] + margin_s) & (tq <= self.t[-1] - margin_s)
        return inside & (self.h[j] <= max_gap_s + 1e-9)


def _speed(m: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Angular speed (rad/s) between consecutive orientations, at the midpoints."""
    return (0.5 * (t[1:] + t[:-1]),
            np.linalg.norm(rotvec_from_small_matrix(stack_mul_t(m[:-1], m[1:])), axis=1) / np.diff(t))


def _coarse_offset(t_host: np.ndarray, m_model: np.ndarray, track: MocapTrack) -> float:
    """Offset (s) with t_mocap ~ t_host + offset from the normalised cross-correlation of the
    angular speeds of the model (nominal FK of the counts) and of the motion capture: the
    angular speed is the same in any fixed frame and any body frame, so F and G do not
    matter here."""
    h = 0.01
    for what, span in (("telemetry", t_host[-1] - t_host[0]), ("motion capture",
                                                               track.t[-1] - track.t[0])):
        if not span / h < 5e6:  # 14 h: frame numbers or times that jump, not a session
            raise CalibrationError(f"the {what} spans {span:.6g} s: too long to align")
    tf, sf = _speed(m_model, t_host)
    gf = np.arange(tf[0], tf[-1], h)
    f = np.interp(gf, tf, sf)
    # mocap: the rotation over +-0.02 s of a uniform resampling (less noise than frame to frame)
    gm = np.arange(track.t[0] + 0.02, track.t[-1] - 0.02, h)
    if len(gm) < 10 or len(gf) < 10:
        raise CalibrationError("the recording or the telemetry is too short to align")
    ma, _, _, _ = track(gm - 0.02)
    mb, _, _, _ = track(gm + 0.02)
    sm = np.linalg.norm(rotvec_from_small_matrix(stack_mul_t(ma, mb)), axis=1) / 0.04
    # a running median over 0.11 s removes the spikes of single bad frames (and a tick's
    # quantisation) without moving the edges that fix the alignment
    sm, f = median_filter(sm, size=11, mode="nearest"), median_filter(f, size=11, mode="nearest")
    f = f - f.mean()
    energy = float(f @ f)
    if energy <= 1e-12 or np.ptp(sm) <= 1e-9:
        raise CalibrationError("no motion in the telemetry or the motion capture to align on")
    n = len(f)
    pad = n // 4
    m = np.concatenate([np.full(pad, sm[0]), sm, np.full(pad, sm[-1])])
    if len(m) < n:
        raise CalibrationError(f"the motion capture ({track.t[-1] - track.t[0]:.1f} s) is much "
                               f"shorter than the session ({t_host[-1] - t_host[0]:.1f} s)")
    lag = ncc_peak(m, f)
    return float(gm[0] + (lag - pad) * h - gf[0])


def initial_frames(m_mocap: np.ndarray, m_model: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """F, G minimising sum |log(M_k^T F P_k G)|^2 approximately (chordal, alternating)."""
    f, g = np.eye(3), np.eye(3)
    # both sums are linear in the other frame: sum_k M_k G^T P_k^T = C : G and
    # sum_k P_k^T F^T M_k = C : F with C[i, a, j, b] = sum_k M_k[i, a] P_k[j, b], formed once
    # (one (9, N) @ (N, 9) product), so that an iteration costs no pass over the samples
    n = len(m_mocap)
    c = (np.reshape(m_mocap, (n, 9)).T @ np.reshape(m_model, (n, 9))).reshape(3, 3, 3, 3)
    for _ in range(50):
        f_new = matrix_nearest(np.einsum("iajb,ba->ij", c, g))  # sum M G^T P^T
        g_new = matrix_nearest(np.einsum("bjai,ba->ij", c, f_new))  # sum P^T F^T M
        done = np.abs(f_new - f).max() < 1e-12 and np.abs(g_new - g).max() < 1e-12
        f, g = f_new, g_new
        if done:
            break
    return f, g


class FitProblem:
    """Residuals and the analytic Jacobian of the calibration fit.

    x = [d alpha1 (3), d alpha2 (3), d beta (3), d eta_1, d eta_2, zero (3), phi_F (3),
    gamma_G (3), time (degree + 1)] with F = exp(phi_F) F0, G = G0 exp(gamma_G) and
    t_mocap = T0 + x_t0 + (1 + x_t1) s + x_t2 s^2 + ..., s = t_host - t_c.
    """

    def __init__(self, theta_fw, t_host, track, base, f0, g0, t0, t_c, degree, sigma_p,
                 free: np.ndarray, start: np.ndarray | None = None):
        self.theta = theta_fw
        self.s = t_host - t_c
        self._s_pow = [self.s ** k for k in range(degree + 1)]
        self.track = track
        self.base = base  # (alpha1, alpha2, beta, eta) arrays (3,) each, rad: x = 0 here
        self.f0, self.g0 = f0, g0
        self.t0 = t0
        self.t_c = t_c
        self.degree = degree
        self.sigma_p = sigma_p  # (14,) rad
        self.sigma_d = 0.01
        self.free = free  # (n,) bool: parameters being fitted
        self.prior_on = bool(np.any(free[:_N_GEOM]))
        self.n = _N_GEOM + 6 + degree + 1
        self._cache = None
        self._fk = None  # (geometry's bytes, (mechanism, poses)): the last forward kinematics
        self._start = start  # (N, 3, 3) or None: the forward kinematics' starts (the last poses)

    def geometry(self, x):
        a1, a2, b, eta = self.base
        return (a1 + x[0:3], a2 + x[3:6], b + x[6:9],
                eta + np.concatenate([[0.0], x[9:11]]), x[11:14].copy())

    def frames(self, x):
        # exp on plain floats: numpy's batch form costs ~50 us for one vector
        ef = np.reshape(matrix_from_rotvec_scalar(*x[14:17].tolist()), (3, 3))
        eg = np.reshape(matrix_from_rotvec_scalar(*x[17:20].tolist()), (3, 3))
        return ef @ self.f0, self.g0 @ eg

    def times(self, x, s=None):
        s = self.s if s is None else s
        c = x[20:]
        t = self.t0 + c[0] + (1.0 + c[1]) * s
        for k in range(2, self.degree + 1):
            t = t + c[k] * s ** k
        return t

    def _evaluate(self, x):
        if self._cache is not None and np.array_equal(self._cache[0], x):
            return self._cache[1]
        key = x[:_N_GEOM].tobytes()
        if self._fk is not None and self._fk[0] == key:
            mech, rb = self._fk[1]  # the geometry is held (a frames and time pass)
        else:
            a1, a2, b, eta, z = self.geometry(x)
            try:
                mech = GeneralSPM(a1, a2, b, eta)
                # from the last geometry's poses (a step of the fit moves them little) or the
                # starts given: Newton then takes a few iterations, without fpk_matrices'
                # coarse solve through the nominal model
                rb = (mech.fpk_matrices(self.theta + z) if self._start is None
                      else mech.solve_from(self.theta + z, self._start))
            except (KinematicsError, UnreachableError) as exc:
                raise CalibrationError(f"the fit left the mechanism's workspace: {exc}") from None
            self._fk = (key, (mech, rb))
            self._start = rb
        f, g = self.frames(x)
        mk, wb, _, _ = self.track(self.times(x))
        fmk = const_left(f.T, mk)  # F^T M_k
        e = rotvec_from_small_matrix(stack_mul_t(fmk, const_right(rb, g)))  # log(M_k^T F P_k G)
        out = (mech, rb, f, g, mk, fmk, wb, e)
        self._cache = (x.copy(), out)
        return out

    def prior(self, x):
        """Prior rows: sigma_d (x - x_prior) / sigma_p for the geometry (x_prior = 0 is the
        nominal geometry when the fit starts from it)."""
        return self.sigma_d * x[:_N_GEOM] / self.sigma_p

    def residual(self, x):
        e = self._evaluate(x)[-1]
        return np.concatenate([e.ravel(), self.prior(x)]) if self.prior_on else e.ravel()

    def jacobian(self, x):
        mech, rb, f, _, _, fmk, wb, e = self._evaluate(x)
        n = len(e)
        jli = left_jacobian_inv(e)  # (N, 3, 3)
        a_left = stack_mul(jli, np.swapaxes(fmk, 1, 2))  # J_l^-1 M^T F
        # the prior rows below the residuals' (3N) rows, viewed as [sample, component, parameter]
        out = np.zeros((3 * n + (_N_GEOM if self.prior_on else 0), self.n))
        jac = out[:3 * n].reshape(n, 3, self.n)
        if self.prior_on:
            self._geometry_columns(x, mech, rb, a_left, jac)
        # J_l^-1 M^T J_l(phi_F) = (J_l^-1 M^T F) F^T J_l(phi_F)
        jac[:, :, 14:17] = const_right(a_left, f.T @ left_jacobian(x[14:17][None])[0])
        # J_l^-1(-e) = J_l^-1(e)^T
        jac[:, :, 17:20] = const_right(np.swapaxes(jli, 1, 2), left_jacobian(-x[17:20][None])[0])
        jt = -np.einsum("nij,nj->ni", jli, wb)
        for k in range(self.degree + 1):
            jac[:, :, 20 + k] = jt * self._s_pow[k][:, None]
        if self.prior_on:
            out[3 * n + np.arange(_N_GEOM), np.arange(_N_GEOM)] = self.sigma_d / self.sigma_p
        return out

    def _geometry_columns(self, x, mech, rb, a_left, jac):
        """The geometry's columns of ``jacobian``, into ``jac`` (N, 3, n): implicit
        differentiation of the loop closures r_i = w_i . v_i - cos alpha2_i = 0."""
        a1, a2, b, eta, z = self.geometry(x)
        phys = self.theta + z
        w = mech.intermediate_axes(phys)
        phi = _ETA - phys
        cos_phi, sin_phi = np.cos(phi), np.sin(phi)
        # R v0 for the home joint vectors and their derivatives in beta and eta, one product
        dv0_b = np.stack([-np.sin(eta) * np.cos(b), np.cos(eta) * np.cos(b), -np.sin(b)], -1)
        dv0_e = np.stack([-np.cos(eta) * np.sin(b), -np.sin(eta) * np.sin(b), np.zeros(3)], -1)
        v0 = np.concatenate([mech.v_home, dv0_b, dv0_e])  # (9, 3)
        rv = (rb.reshape(-1, 3) @ v0.T).reshape(len(rb), 3, 9)  # [sample, component, kind x limb]
        v = np.swapaxes(rv[:, :, 0:3], 1, 2)  # (N, limb, 3)
        kmat = -stack_mul(a_left, stack_inv(stack_cross(v, w)))  # de = K[:, :, i] * (d r_i / d p_i)
        s1, c1 = np.sin(a1), np.cos(a1)
        dw_a1 = np.stack([c1 * cos_phi, c1 * sin_phi, np.broadcast_to(s1, phi.shape)], -1)
        dw_z = np.stack([s1 * sin_phi, -s1 * cos_phi, np.zeros_like(phi)], -1)
        # d r_i / d p_i for p = alpha1, alpha2, beta, eta (limbs 1, 2), zero
        jac[:, :, 0:3] = kmat * np.einsum("nki,nki->nk", dw_a1, v)[:, None, :]
        jac[:, :, 3:6] = kmat * np.sin(a2)
        jac[:, :, 6:9] = kmat * np.einsum("nki,nik->nk", w, rv[:, :, 3:6])[:, None, :]
        jac[:, :, 9:11] = (kmat * np.einsum("nki,nik->nk", w, rv[:, :, 6:9])[:, None, :])[:, :, 1:]
        jac[:, :, 11:14] = kmat * np.einsum("nki,nki->nk", dw_z, v)[:, None, :]


@dataclass
class _Solution:
    x: np.ndarray
    cost: float
    iterations: int
    evaluations: int
    converged: bool
    message: str


def _solve(prob: "FitProblem", x0: np.ndarray, free: np.ndarray, lower: np.ndarray,
           upper: np.ndarray, loss: str, f_scale: float, x_scale: np.ndarray,
           max_iter: int = 100, ftol: float = 1e-8) -> _Solution:
    """``scipy.optimize.least_squares`` (trust-region reflective, box bounds, the analytic
    Jacobian, ``x_scale``, the robust ``loss`` at ``f_scale``) over the ``free`` entries of x.

    benchmarks/bench_calibration.py measured it against the reweighted Levenberg-Marquardt this
    fit used before (kept there as the baseline): faster with BLAS on one thread and at least as
    accurate, so there is no reason for a solver of our own.
    """
    x = np.clip(x0.astype(float), lower, upper)
    lo, hi = lower[free], upper[free]

    def full(xf):
        xx = x.copy()
        xx[free] = xf
        return xx

    x0f = np.clip(x[free], lo, hi)
    span = np.where(np.isfinite(hi - lo), hi - lo, 1.0)
    x0f = np.where(x0f <= lo, lo + 1e-9 * span, np.where(x0f >= hi, hi - 1e-9 * span, x0f))
    res = least_squares(lambda xf: prob.residual(full(xf)), x0f,
                        jac=lambda xf: prob.jacobian(full(xf))[:, free], bounds=(lo, hi),
                        method="trf", loss=loss, f_scale=f_scale, x_scale=x_scale[free],
                        max_nfev=4 * max_iter, ftol=ftol)
    return _Solution(full(res.x), float(res.cost), int(res.nfev), int(res.nfev),
                     bool(res.success), str(res.message))


def _robust_sigma(e: np.ndarray) -> float:
    """1.4826 MAD of the residual components (rad), a noise sigma robust to outliers."""
    flat = e.ravel()
    return float(1.4826 * np.median(np.abs(flat - np.median(flat))))


def _geo_stats(e: np.ndarray) -> dict:
    g = np.linalg.norm(e.reshape(-1, 3), axis=1)
    return {"rms": float(np.sqrt(np.mean(g * g))), "p95": float(np.percentile(g, 95)),
            "max": float(np.max(g)), "mean": float(np.mean(g))}


class _Fitter:
    """The paired data of one session and the fit's passes."""

    def __init__(self, session: SessionData, settings: CalibrationSettings, origin: float,
                 step_rad: float, guess_model):
        s = self.settings = settings
        meas = session.measured
        self.track = MocapTrack(meas.t_mocap, meas.rotation)
        t_h = np.asarray(session.t_host, dtype=float)
        theta = theta_from_counts(session.counts, origin, step_rad)
        if len(t_h) > s.max_pairs:
            idx = np.unique(np.linspace(0, len(t_h) - 1, s.max_pairs).round().astype(int))
            t_h, theta = t_h[idx], theta[idx]
        self.t_h, self.theta = t_h, theta
        # coarse time alignment and first frames on the starting model
        self.m_start = guess_model(theta)
        self.offset = _coarse_offset(t_h, self.m_start, self.track)
        self.t_c = float(np.mean(t_h))
        self.used = self.track.covered(t_h + self.offset, s.max_gap_s, margin_s=0.05)
        if self.used.sum() < s.min_pairs:
            raise CalibrationError(
                f"only {int(self.used.sum())} telemetry ticks fall inside the motion capture "
                f"at the coarse alignment (offset {self.offset:.3f} s); need {s.min_pairs}: "
                "does the recording hold this session?")
        self.nt = s.time_degree + 1
        self.n = _N_GEOM + 6 + self.nt
        bound = math.radians(s.bound_deg)
        self.lower = np.concatenate([np.full(_N_GEOM, -bound), np.full(6, -np.pi),
                                     np.full(self.nt, -np.inf)])
        self.upper = -self.lower
        self.lower[_N_GEOM + 7], self.upper[_N_GEOM + 7] = -0.05, 0.05  # rate within 5 %
        self.x_scale = np.concatenate([np.full(_N_GEOM + 6, 1e-3), [1e-3, 1e-4],
                                       [1e-6] * (self.nt - 2)])
        link, zero = math.radians(s.link_prior_deg), math.radians(s.zero_prior_deg)
        self.sigma_p = np.array([link] * 11 + [zero] * 3)

    def initial_frames(self) -> tuple[np.ndarray, np.ndarray]:
        mk, _, _, _ = self.track(self.t_h[self.used] + self.offset)
        return initial_frames(mk, self.m_start[self.used])

    def run(self, base, f0, g0, x0, free, start=None, ftol=1e-8):
        """Robust fit from x0 over the ``free`` parameters; the pairs, the rejected outliers
        and the loss scale are re-chosen at each solution (at most 6 passes). ``start``: platform
        poses near the mechanism's at every tick (N, 3, 3), the forward kinematics' first
        starts (None: solved from scratch); ``ftol``: ``least_squares``' relative tolerance on
        the cost."""
        s = self.settings
        x = x0.copy()
        used = self.used
        f_scale = s.f_scale_rad or 0.01
        sigma_d = 0.01
        res = prob = None
        rejected = np.zeros(len(used), dtype=bool)
        for _ in range(6):
            prob = FitProblem(self.theta[used], self.t_h[used], self.track, base, f0, g0,
                            self.t_c + self.offset, self.t_c, s.time_degree, self.sigma_p,
                            free, None if start is None else start[used])
            prob.sigma_d = sigma_d
            res = _solve(prob, np.clip(x, self.lower, self.upper), free, self.lower,
                         self.upper, s.loss, f_scale, self.x_scale, ftol=ftol)
            x = res.x
            e = prob._evaluate(x)[-1]
            sigma_d = max(_robust_sigma(e), s.sigma_floor_rad)
            new_scale = s.f_scale_rad or 3.0 * sigma_d
            used_new = self.track.covered(prob.times(x, self.t_h - self.t_c), s.max_gap_s,
                                          margin_s=0.02)
            # pairs beyond 6 sigma (per component) are rejected outright: the soft-L1 loss
            # bounds an outlier's pull but does not remove it, and a bad mocap frame spreads
            # over the ticks interpolated next to it
            bad = np.zeros(len(used), dtype=bool)
            bad[np.flatnonzero(used)] = np.linalg.norm(e, axis=1) > 6.0 * sigma_d
            rejected |= bad
            used_new &= ~rejected
            if np.array_equal(used_new, used) and abs(new_scale - f_scale) < 0.1 * f_scale:
                break
            used, f_scale = used_new, new_scale
        return _Run(x, res, prob, used, f_scale, prob._evaluate(x)[-1], int(rejected.sum()))

    def time_map(self, x, host_from_device) -> dict:
        coef = x[_N_GEOM + 6:]
        return {
            "model": "t_mocap = offset_s + rate * (t_host - t_center_s) + sum_k>=2 c_k "
                     "(t_host - t_center_s)^k; t_host = host_offset_s + host_rate * t_device",
            "t_center_s": self.t_c, "offset_s": float(self.t_c + self.offset + coef[0]),
            "rate": float(1.0 + coef[1]), "rate_ppm": float(coef[1] * 1e6),
            "higher_coefficients": [float(c) for c in coef[2:]],
            "coarse_offset_s": self.offset,
            "host_offset_s": host_from_device[0], "host_rate": host_from_device[1],
        }


@dataclass
class _Run:
    x: np.ndarray
    solution: _Solution
    problem: FitProblem
    used: np.ndarray
    f_scale: float
    residual: np.ndarray
    rejected: int = 0


def _nominal_base(nom: tuple[float, float, float]):
    return (np.full(3, nom[0]), np.full(3, nom[1]), np.full(3, nom[2]), _ETA.copy())


def calibrate(session: SessionData, nominal: CoaxialSPM | None = None,
              settings: CalibrationSettings | None = None,
              step_rad: float = STEP_RAD) -> Calibration:
    """Identify the geometry, F, G and the time map from one session (see the module doc).

    Returns a ``Calibration`` whose ``fit`` holds the residual figures (rad, geodesic angle of
    ``R_mocap^-1 . model`` per paired tick, keys rms, mean, p95, max): ``nominal_identity``
    (the firmware's model as it is: nominal geometry, F = G = I, on the fitted time map),
    ``nominal_frames`` (nominal geometry with F, G and the time map fitted: all that aligning
    frames alone can do) and ``calibrated``; the time map; pairs used; the robust residual
    sigma and the loss scale; the solver's figures; wall time.
    Raises ``CalibrationError`` for too little data or a failed alignment.
    """
    wall0 = time.perf_counter()
    s = settings or CalibrationSettings()
    spm = CoaxialSPM.device() if nominal is None else nominal
    nom = spm.link_angles
    origin = float(spm.actuator_origin)
    # the nominal model's poses through GeneralSPM's batch solve (half the cost of spm.fpk's)
    fitter = _Fitter(session, s, origin, step_rad, GeneralSPM.from_nominal(spm).fpk_matrices)
    f0, g0 = fitter.initial_frames()
    base = _nominal_base(nom)
    x0 = np.zeros(fitter.n)
    free = np.ones(fitter.n, dtype=bool)
    frames_only = free.copy()
    frames_only[:_N_GEOM] = False
    # frames and time alone (nominal geometry), then everything from there
    # the nominal model's poses start the forward kinematics of every pass
    # the frames alone cannot fit a built device (their residual is ~10x the calibrated one,
    # with kinks where the time map crosses mocap frames): from a 1e-6 relative decrease of the
    # cost their solver only crawls, ~30 % of the fit's evaluations, and the full fit from
    # there reaches the same solution (builds 1-11: within 1e-12 rad)
    fr = fitter.run(base, f0, g0, x0, frames_only, fitter.m_start, ftol=_FRAMES_FTOL)
    full = fitter.run(base, f0, g0, fr.x, free, fitter.m_start)
    x, prob, e = full.x, full.problem, full.residual
    # the firmware's model as it is: nominal geometry, F = G = I (on the calibrated time map)
    mk, _, _, _ = fitter.track(prob.times(x))
    e_id = rotvec_from_small_matrix(stack_mul_t(mk, fitter.m_start[full.used]))
    sigma = max(_robust_sigma(e), s.sigma_floor_rad)
    prob.sigma_d = sigma
    jac = prob.jacobian(x)
    # the Gauss-Newton covariance of the posterior: sigma^2 (J^T J)^-1 with the prior rows
    # scaled by the same sigma (residual correlation in time is not modelled: a lower bound)
    try:
        std = np.sqrt(np.clip(np.diag(np.linalg.inv(jac.T @ jac)), 0.0, None)) * sigma
    except np.linalg.LinAlgError:
        std = np.full(len(x), np.nan)
    a1, a2, b, eta, z = prob.geometry(x)
    f, g = prob.frames(x)
    sol = full.solution
    fit = {
        "pairs": int(full.used.sum()), "ticks": int(len(fitter.t_h)),
        "rejected_pairs": full.rejected,
        "residual_rad": {"nominal_identity": _geo_stats(e_id),
                         "nominal_frames": _geo_stats(fr.residual),
                         "calibrated": _geo_stats(e)},
        "robust_sigma_rad": sigma, "loss": s.loss, "f_scale_rad": float(full.f_scale),
        "prior_sigma_rad": {"link": float(fitter.sigma_p[0]), "zero": float(fitter.sigma_p[-1])},
        "solver": {"converged": sol.converged, "iterations": sol.iterations,
                   "evaluations": sol.evaluations, "message": sol.message},
        "time_map": fitter.time_map(x, session.host_from_device),
        "wall_s": time.perf_counter() - wall0,
    }
    std_d = {"alpha1": std[0:3].tolist(), "alpha2": std[3:6].tolist(),
             "beta": std[6:9].tolist(), "eta": [0.0] + std[9:11].tolist(),
             "zero_offset": std[11:14].tolist(), "mocap_from_base": std[14:17].tolist(),
             "platform_from_markers": std[17:20].tolist()}
    meta = {"kind": "calibrated",
            "settings": {k: getattr(s, k) for k in s.__dataclass_fields__}, **session.info}
    return Calibration(a1, a2, b, eta, z, Rotation.from_matrix(f), Rotation.from_matrix(g),
                       nom, origin, step_rad, std=std_d, fit=fit, meta=meta)


def evaluate(calibration: Calibration, session: SessionData,
             settings: CalibrationSettings | None = None) -> dict:
    """How well a calibration predicts another recorded session (held-out check): only the
    time map is fitted to the new session (geometry, zero offsets, F and G held). The same
    for the nominal model with F = G = I (the firmware as it is) and with F, G fitted.

    Returns ``{"calibrated": stats, "nominal_identity": stats, "nominal_frames": stats,
    "pairs": n, "time_map": {...}}`` with stats of the geodesic residual (rad).
    """
    s = settings or CalibrationSettings()
    cal = calibration
    nom_spm = CoaxialSPM(*cal.nominal)
    fitter = _Fitter(session, s, cal.actuator_origin, cal.step_rad,
                     lambda th: cal.model(th).as_matrix().reshape(-1, 3, 3))
    n = fitter.n
    time_only = np.zeros(n, dtype=bool)
    time_only[_N_GEOM + 6:] = True
    x0 = np.zeros(n)
    x0[11:14] = cal.zero_offset
    base = (cal.alpha1, cal.alpha2, cal.beta, cal.eta)
    run_cal = fitter.run(base, cal.mocap_from_base.as_matrix(),
                         cal.platform_from_markers.as_matrix(), x0, time_only)
    # the nominal model: identity frames on the calibrated time map, and frames fitted
    nom_base = _nominal_base(cal.nominal)
    mk, _, _, _ = fitter.track(run_cal.problem.times(run_cal.x))
    m_nom = nom_spm.fpk(fitter.theta[run_cal.used]).as_matrix().reshape(-1, 3, 3)
    e_id = rotvec_from_small_matrix(stack_mul_t(mk, m_nom))
    f0, g0 = initial_frames(mk, m_nom)
    frames_time = time_only.copy()
    frames_time[_N_GEOM:_N_GEOM + 6] = True
    x1 = run_cal.x.copy()
    x1[:_N_GEOM] = 0.0
    run_nom = fitter.run(nom_base, f0, g0, x1, frames_time)
    return {"calibrated": _geo_stats(run_cal.residual), "nominal_identity": _geo_stats(e_id),
            "nominal_frames": _geo_stats(run_nom.residual), "pairs": int(run_cal.used.sum()),
            "time_map": fitter.time_map(run_cal.x, session.host_from_device)}


def calibrate_session(run_dir: str | Path, mocap: str | Path,
                      nominal: CoaxialSPM | None = None,
                      settings: CalibrationSettings | None = None) -> Calibration:
    """``read_session`` then ``calibrate``: the whole of ``spmctl calibrate``."""
    s = settings or CalibrationSettings()
    return calibrate(read_session(run_dir, mocap, s), nominal, s)
