"""``analysis.align``'s time fit: its analytic Jacobian against finite differences."""

from __future__ import annotations

import numpy as np
from scipy.optimize._numdiff import approx_derivative
from scipy.spatial.transform import Rotation

from spmctl.analysis.align import ReferenceSpline, TimeFit
from spmctl.trajectory import trial


def _fit(seed=0, rng_angle=0.05):
    ref = trial("YPRT", duration_s=6.0)
    spline = ReferenceSpline(ref)
    t = np.arange(0.5, 5.5, 0.01)
    rng = np.random.default_rng(seed)
    true = Rotation.from_euler("ZYX", spline.ypr(t * 1.001 - 0.02))
    noise = Rotation.from_rotvec(rng.normal(0, rng_angle, (len(t), 3)))
    meas = (true * noise).as_quat(canonical=False).T
    return TimeFit(spline, t, meas, t_mc=3.0, half=2.5)


def test_jacobian_is_the_derivative_of_the_residual():
    fit = _fit()
    for x in (np.array([3.0, 0.0]), np.array([2.97, 0.004]), np.array([3.05, -0.01])):
        jac = fit.jac(x)
        assert jac.shape == (3 * len(fit.t), 2)
        for h in (1e-5, 1e-6):  # central differences converge on it (error ~ h^2)
            num = approx_derivative(fit.residual, x, method="3-point", abs_step=h)
            assert np.abs(jac - num).max() < 2e-3 * (h / 1e-5) ** 2 * np.abs(jac).max() + 1e-8


def test_jacobian_at_a_new_point_is_not_the_last_one():
    fit = _fit(seed=1)
    a, b = np.array([3.0, 0.0]), np.array([3.01, 0.002])
    fit.residual(a)
    at_b = fit.jac(b)  # not the point of the last residual: computed afresh
    fit.residual(b)
    np.testing.assert_array_equal(at_b, fit.jac(b))
    assert not np.array_equal(at_b, fit.jac(a))


def test_small_residual_branch_is_continuous():
    fit = _fit(seed=2, rng_angle=1e-6)  # |e| ~ 1e-6 rad: the series of J_l^-1
    x = np.array([2.98, 0.0025])
    num = approx_derivative(fit.residual, x, method="3-point", abs_step=1e-6)
    np.testing.assert_allclose(fit.jac(x), num, atol=1e-6 * np.abs(num).max())
