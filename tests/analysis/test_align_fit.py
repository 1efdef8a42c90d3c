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


def _recording(seed=4):
    from spmctl.analysis.mocap import MeasuredOrientation

    ref = trial("YPRT", duration_s=6.0)
    t = np.arange(0.0, 7.0, 0.01)
    spline = ReferenceSpline(ref)
    rng = np.random.default_rng(seed)
    rot = Rotation.from_euler("ZYX", spline.ypr((t - 0.4) * 1.0003)) * Rotation.from_rotvec(
        rng.normal(0, 0.002, (len(t), 3)))
    return ref, MeasuredOrientation(t, rot, np.arange(len(t)))


def test_align_time_without_rms_is_the_same_fit():
    from spmctl.analysis.align import align_time

    ref, meas = _recording()
    full, bare = align_time(ref, meas), align_time(ref, meas, rms=False)
    assert (bare.offset_s, bare.rate, bare.offset_std_s) == (full.offset_s, full.rate,
                                                             full.offset_std_s)
    assert full.rms_rad > 0 and full.n_used > 0
    assert bare.rms_rad is None and bare.n_used is None
    assert "rms_rad" not in bare.to_dict()


def test_compare_with_the_reference_rotation_given_is_the_same():
    import pytest

    from spmctl.analysis.align import align_time, compare

    ref, meas = _recording(seed=5)
    al = align_time(ref, meas)
    plain = compare(ref, meas, al)
    given = compare(ref, meas, al, reference_rotation=ref.rotation)
    assert given.summary == plain.summary
    np.testing.assert_array_equal(given.rot_ref.as_quat(), plain.rot_ref.as_quat())
    # the geodesic errors are the fit's RMS
    assert np.sqrt(np.mean(plain.errors["geodesic"] ** 2)) == al.rms_rad
    with pytest.raises(ValueError, match="reference_rotation holds"):
        compare(ref, meas, al, reference_rotation=ref.rotation[:-1])


def test_geodesic_series_is_scipys_to_the_bit():
    from spmctl.analysis.metrics import geodesic_series
    from spmctl.rotations import geodesic_error

    rng = np.random.default_rng(11)
    for k in range(8):
        a = Rotation.random(3000, random_state=k)
        b = a * Rotation.from_rotvec(rng.normal(0, 10.0 ** -k, (3000, 3)))
        got, want = geodesic_series(a, b), geodesic_error(a, b)
        assert np.array_equal(got.view(np.int64), want.view(np.int64))


def test_compare_samples_the_recording_as_scipys_slerp_to_the_bit():
    from spmctl.analysis.align import align_time, compare

    ref, meas = _recording(seed=6)
    comp = compare(ref, meas, align_time(ref, meas))
    want = meas.slerp(comp.alignment.mocap_time(comp.t_ref)).as_quat(canonical=False)
    got = comp.rot_meas.as_quat(canonical=False)
    assert np.array_equal(got.view(np.int64), want.view(np.int64))
