"""Calibration fit: the reweighted Levenberg-Marquardt against scipy.optimize.least_squares.

The same problem (``spmctl.calibration.fit``: residuals, analytic Jacobian, box bounds, x_scale,
soft-L1 loss with the scale re-chosen per pass) solved by the fit's own
``_levenberg_marquardt`` and by ``scipy.optimize.least_squares`` (method ``trf`` with the
default exact trust-region solver, and with ``tr_solver="lsmr"``) swapped in for it. Data: a
built device (link angles 0.5° off nominal, seed 3) traced through trial YPRS, the mocap at
100 Hz with 1 mrad noise and 3 % outlier frames (the test suite's noisy session). Reported per
solver: wall time of ``calibrate`` (median of the repeats) and the 95th-percentile pose error
of the identified model against the true one on the session's poses (rad). scipy's loss
applies to every residual row, the prior rows included, while the fit's own solver keeps the
prior rows quadratic; the error column shows what that costs.
Run alone: ``.venv/bin/python benchmarks/bench_calibration.py``.
"""

from __future__ import annotations

import time

import numpy as np

TITLE = "Calibration: Levenberg-Marquardt vs scipy least_squares"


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


def _scipy_solver(tr_solver):
    from scipy.optimize import least_squares

    from spmctl.calibration.fit import _Solution

    def solve(prob, x0, free, lower, upper, loss, f_scale, x_scale, max_iter=100):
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
                            tr_solver=tr_solver)
        out = x.copy()
        out[free] = res.x
        return _Solution(out, float(res.cost), int(res.nfev), int(res.nfev), res.success,
                         res.message)

    return solve


def run(quick: bool = False) -> list[dict]:
    import spmctl.calibration.fit as fit
    from spmctl.calibration import calibrate

    sess, truth, th, nom = _session()
    own = fit._levenberg_marquardt
    solvers = [("Levenberg-Marquardt (ours)", own),
               ("least_squares trf, exact", _scipy_solver("exact")),
               ("least_squares trf, lsmr", _scipy_solver("lsmr"))]
    repeats = 1
    rows, base_time = [], None
    try:
        for name, solver in solvers:
            fit._levenberg_marquardt = solver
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
            if solver is not own:
                row["baseline"] = f"ours, {base_time:.2f} s"
                row["ratio"] = base_time / t
            rows.append(row)
    finally:
        fit._levenberg_marquardt = own
    return rows


if __name__ == "__main__":  # pragma: no cover
    for r in run(quick=True):
        print(r)
