"""Calibration fit: scipy.optimize.least_squares against a hand-written Levenberg-Marquardt.

The same problem (``spmctl.calibration.fit``: residuals, analytic Jacobian, box bounds, x_scale,
soft-L1 loss with the scale re-chosen per pass) solved by the fit's solver
(``scipy.optimize.least_squares``, ``trf`` with the exact trust-region solver), by ``trf`` with
``tr_solver="lsmr"``, and by the reweighted Levenberg-Marquardt that the fit used before
(``levenberg_marquardt`` below, the baseline; it keeps the prior rows quadratic), each swapped
in for ``fit._solve``. Data: a
built device (link angles 0.5° off nominal, seed 3) traced through trial YPRS, the mocap at
100 Hz with 1 mrad noise and 3 % outlier frames (the test suite's noisy session). Reported per
solver: wall time of ``calibrate`` (median of the repeats) and the 95th-percentile pose error
of the identified model against the true one on the session's poses (rad). Ratios are the baseline's time over each solver's (> 1: faster than the old solver).
Run alone: ``.venv/bin/python benchmarks/bench_calibration.py``.
"""

from __future__ import annotations

import time

import numpy as np

import spmctl.calibration.fit as fit

TITLE = "Calibration: scipy least_squares vs a hand-written Levenberg-Marquardt"


def _session():
    from scipy.spatial.transform import Rotation, Slerp

    from spmctl.analysis.mocap import MeasuredOrientation
    from spmctl.calibration import STEP_RAD, Calibration, SessionData
    from spmctl.kinematics.general import GeneralSPM
    from spmctl.kinematics.spm import CoaxialSPM
    from spmctl.trajectory import trial

    nom = CoaxialSPM.device()
    mech = GeneralSPM.perturbed(nom, np.random.default_rng(3), np.radians(0.5),
                                np.radians(0.5), 0.0)
    truth = Calibration.from_mechanism(mech, nom, np.radians([0.8, -1.2, 0.5]),
                                       Rotation.from_rotvec([0.01, -0.02, 0.3]),
                                       Rotation.from_rotvec([-0.03, 0.02, -0.1]))
    traj = trial("YPRS")

    def firmware_angles(rot):
        ref = np.full((len(rot), 3), nom.actuator_origin)
        return mech.ipk(rot, reference=ref) - truth.zero_offset

    th = firmware_angles(traj.rotation)
    counts = np.round((th - nom.actuator_origin) / STEP_RAD).astype(np.int64)
    t_dev = np.arange(len(counts)) * 0.02
    host = (0.1, 1.004)
    t_host = host[0] + host[1] * t_dev
    rng = np.random.default_rng(7)
    t_m = np.arange(3.1037, 3.0 + 1.00002 * t_host[-1], 0.01)
    t_d = ((t_m - 3.0) / 1.00002 - 0.1) / 1.004
    keep = (t_d >= 0) & (t_d <= traj.t[-1])
    t_m, t_d = t_m[keep], t_d[keep]
    rot = truth.model(firmware_angles(Slerp(traj.t, traj.rotation)(t_d)))
    rot = rot * Rotation.from_rotvec(rng.standard_normal((len(rot), 3)) * 1e-3)
    bad = rng.random(len(rot)) < 0.03
    q = rot.as_quat()
    q[bad] = (rot[bad] * Rotation.from_rotvec(rng.standard_normal((int(bad.sum()), 3))
                                               * 0.2)).as_quat()
    meas = MeasuredOrientation(t_m, Rotation.from_quat(q), np.arange(len(t_m)) + 1)
    return SessionData(t_dev, t_host, counts, meas, host), truth, th, nom


_LOSSES = ("linear", "soft_l1", "huber", "cauchy")


def _loss_weights(r: np.ndarray, loss: str, f_scale: float) -> tuple[np.ndarray, float]:
    """IRLS weights rho'(r^2 / f^2) and the robust cost sum f^2 rho(r^2 / f^2) / 2 (the
    losses of ``scipy.optimize.least_squares``)."""
    z = (r / f_scale) ** 2
    if loss == "linear":
        return np.ones_like(r), 0.5 * float(np.sum(r * r))
    if loss == "soft_l1":
        q = np.sqrt(1.0 + z)
        return 1.0 / q, float(f_scale ** 2 * np.sum(q - 1.0))
    if loss == "huber":
        big = z > 1.0
        w = np.where(big, 1.0 / np.sqrt(np.maximum(z, 1.0)), 1.0)
        rho = np.where(big, 2.0 * np.sqrt(np.maximum(z, 1.0)) - 1.0, z)
        return w, 0.5 * float(f_scale ** 2 * np.sum(rho))
    if loss == "cauchy":
        return 1.0 / (1.0 + z), 0.5 * float(f_scale ** 2 * np.sum(np.log1p(z)))
    raise ValueError(f"unknown loss {loss!r}; choose from {', '.join(_LOSSES)}")


def levenberg_marquardt(prob, x0: np.ndarray, free: np.ndarray,
                         lower: np.ndarray, upper: np.ndarray, loss: str, f_scale: float,
                         x_scale: np.ndarray, max_iter: int = 100,
                         ftol: float = 1e-8) -> _Solution:
    """Robust Levenberg-Marquardt (iteratively reweighted normal equations, Marquardt's
    diagonal scaling, box bounds by projection) over the ``free`` entries of x (``ftol``, the
    fit's tolerance for least_squares, is not used: this solver has its own stopping rule).

    The normal equations are only (n x n) with n ~ 25, so no factorisation of the tall
    Jacobian is needed (scipy's trust-region solvers take an SVD of it every iteration, which
    a threaded BLAS on a busy machine makes ~100x slower than the whole model evaluation).
    Data rows take the robust loss; the prior rows are plain quadratic.
    """
    nd = 3 * len(prob.theta)
    x = np.clip(x0.astype(float), lower, upper)

    def cost_of(x):
        r = prob.residual(x)
        w, c = _loss_weights(r[:nd], loss, f_scale)
        return r, w, c + 0.5 * float(np.sum(r[nd:] ** 2))

    r, w, cost = cost_of(x)
    lam = 1e-3
    nfev = 1
    msg = "maximum number of iterations"
    converged = False
    it = 0
    for it in range(1, max_iter + 1):
        jac = prob.jacobian(x)[:, free]
        jw = jac[:nd] * w[:, None]
        h = jw.T @ jac[:nd] + jac[nd:].T @ jac[nd:]
        g = jw.T @ r[:nd] + jac[nd:].T @ r[nd:]
        d = np.maximum(np.diag(h), 1e-30)
        while True:
            try:
                step = -np.linalg.solve(h + lam * np.diag(d), g)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            x_new = x.copy()
            x_new[free] = np.clip(x[free] + step, lower[free], upper[free])
            r_new, w_new, cost_new = cost_of(x_new)
            nfev += 1
            if cost_new <= cost:
                break
            lam *= 4.0
            if lam > 1e12:
                return fit._Solution(x, cost, it, nfev, converged, "no step decreases the cost")
        small_step = np.all(np.abs(x_new[free] - x[free]) <= 1e-10 * x_scale[free])
        small_cost = cost - cost_new <= 1e-14 * max(cost, 1e-300)
        x, r, w, cost = x_new, r_new, w_new, cost_new
        lam = max(lam / 3.0, 1e-9)
        if small_step or small_cost:
            converged, msg = True, "converged" if small_step else "cost no longer decreases"
            break
    return fit._Solution(x, cost, it, nfev, converged, msg)


def _scipy_solver(tr_solver):
    from scipy.optimize import least_squares

    from spmctl.calibration.fit import _Solution

    def solve(prob, x0, free, lower, upper, loss, f_scale, x_scale, max_iter=100, ftol=1e-8):
        x = np.clip(x0.astype(float), lower, upper)

        def fun(xf):
            xx = x.copy()
            xx[free] = xf
            return prob.residual(xx)

        def jac(xf):
            xx = x.copy()
            xx[free] = xf
            return prob.jacobian(xx)[:, free]

        lo, hi = lower[free], upper[free]
        x0f = np.clip(x[free], lo, hi)
        span = np.where(np.isfinite(hi - lo), hi - lo, 1.0)
        x0f = np.where(x0f <= lo, lo + 1e-9 * span, np.where(x0f >= hi, hi - 1e-9 * span, x0f))
        res = least_squares(fun, x0f, jac=jac, bounds=(lo, hi), method="trf", loss=loss,
                            f_scale=f_scale, x_scale=x_scale[free], max_nfev=max_iter * 4,
                            tr_solver=tr_solver, ftol=ftol)
        out = x.copy()
        out[free] = res.x
        return _Solution(out, float(res.cost), int(res.nfev), int(res.nfev), res.success,
                         res.message)

    return solve


def run(quick: bool = False) -> list[dict]:
    from spmctl.calibration import calibrate

    sess, truth, th, nom = _session()
    own = fit._solve
    solvers = [("hand-written Levenberg-Marquardt (before)", levenberg_marquardt),
               ("least_squares trf, exact (the fit)", own),
               ("least_squares trf, lsmr", _scipy_solver("lsmr"))]
    repeats = 1
    rows, base_time = [], None
    try:
        for name, solver in solvers:
            fit._solve = solver
            times, err = [], None
            for _ in range(repeats):
                t0 = time.perf_counter()
                cal = calibrate(sess, nom)
                times.append(time.perf_counter() - t0)
                err = float(np.percentile((truth.model(th).inv() * cal.model(th)).magnitude(),
                                          95))
            t = float(np.median(times))
            base_time = base_time or t
            row = {"name": f"{name}: calibrate() wall time", "value": t, "unit": "s",
                   "note": f"p95 pose error {err:.2e} rad; median of {repeats}",
                   "section": "calibration"}
            if solver is not levenberg_marquardt:
                row["baseline"] = f"Levenberg-Marquardt, {base_time:.2f} s"
                row["ratio"] = base_time / t
            rows.append(row)
    finally:
        fit._solve = own
    return rows


if __name__ == "__main__":  # pragma: no cover
    for r in run(quick=True):
        print(r)
