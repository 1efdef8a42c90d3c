"""The twin's float paths for a control tick agree with its array paths."""

import copy

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.twin import preset
from spmctl.twin.imu import ImuModel


def test_imu_sample_floats_matches_true_signals_and_measure():
    s = preset("realistic")
    base = ImuModel(s.imu, s.gravity, np.random.default_rng(5))
    rots = Rotation.from_rotvec(np.cumsum(np.random.default_rng(1).normal(0, 0.01, (6, 3)), 0))
    m = rots.as_matrix()
    dt = base.period_s
    for n in (1, 3, 5):
        a, b = copy.deepcopy(base), copy.deepcopy(base)
        omega, force = a.true_signals(m[:n], m[1:n + 1], np.array([0.1, -0.2, 0.05]), dt)
        gyro, accel = a.measure(omega, force)
        om_f, gy_f, ac_f = b.sample_floats(m[0].ravel().tolist(), m[1:n + 1].reshape(-1, 9)
                                           .tolist(), [0.1, -0.2, 0.05], dt)
        np.testing.assert_allclose(np.array(om_f), omega, rtol=0, atol=1e-12)
        # quantised to the LSB: the same words (the float sums differ from BLAS's by an ulp)
        np.testing.assert_array_equal(np.array(gy_f), gyro)
        np.testing.assert_array_equal(np.array(ac_f), accel)
        np.testing.assert_allclose(b._walk, a._walk, rtol=0, atol=0)
        assert a._rng.random() == b._rng.random()  # the same draws


def test_newton_floats_agrees_with_the_batch_newton():
    from spmctl.twin import DigitalTwin

    tw = DigitalTwin("realistic", seed=2, record=False)
    mech = tw.mechanism
    rng = np.random.default_rng(3)
    theta = tw._theta0 + rng.normal(0.0, 0.05, (20, 3))
    exact = mech.fpk_matrices(theta)
    starts = Rotation.from_rotvec(rng.normal(0.0, 3e-3, (20, 3))).as_matrix() @ exact
    batch, ok = mech._newton(theta, starts)
    assert ok.all()
    for th, m0, mb in zip(theta, starts, batch):
        m = mech.newton_floats(th.tolist(), m0.ravel().tolist())
        assert m is not None
        np.testing.assert_allclose(np.array(m).reshape(3, 3), mb, rtol=0, atol=1e-11)
    # a start across the workspace: no answer (the caller solves the batch)
    far = Rotation.from_rotvec([0.0, 2.5, 0.0]).as_matrix() @ exact[0]
    assert mech.newton_floats(theta[0].tolist(), far.ravel().tolist()) is None


def test_control_ticks_record_the_same_truth_as_one_batch():
    from spmctl.twin import DigitalTwin

    def run(per_tick):
        tw = DigitalTwin("realistic", seed=1)
        tw.enable_motors()
        t = np.arange(40) * 0.02
        s = np.column_stack([800 * np.sin(3 * t), -600 * np.cos(2 * t), 500 * np.sin(t)])
        if per_tick:
            for tk, sk in zip(t, s):
                tw.advance_to_device_time(float(tk))
                tw.set_speeds(sk)
                tw.read_imu()
            tw.advance_to_device_time(0.8)
        else:
            tw.apply_speed_schedule(t, s, 0.8)
        return tw, tw.recording()

    tw, a = run(True)
    _, b = run(False)
    np.testing.assert_array_equal(a.truth.t_true, b.truth.t_true)
    err = (a.truth.rotation.inv() * b.truth.rotation).magnitude()
    assert err.max() < 1e-9
    assert len(a.mocap.frame) == len(b.mocap.frame)
    np.testing.assert_allclose(a.updates.rotation.as_matrix(), b.updates.rotation.as_matrix(),
                               atol=1e-9)
    # the pose now, solved when asked for
    assert (tw.true_pose().inv() * a.truth.rotation[-1]).magnitude() < 0.02


def test_tick_motion_on_floats_and_in_rows_is_motion_bit_for_bit():
    from spmctl.twin.stepper import TickMotion, rows_phase_and_rotor

    ph0, r0 = [10.2, -3.7, 5.0], [800.0, 0.0, -310.5]
    cases = [TickMotion((1.0,), (ph0,), (r0,), [0.0, 16.0, -16.0]),
             TickMotion((1.0, 1.0), (ph0, ph0), (r0, [0.0, 420.25, -77.0]), [3.0, 0.0, -1.0]),
             TickMotion((1.0, 1.004), (ph0, [13.4, -3.7, 3.758]), (r0, [-5.5, 0.0, 12.0]),
                        [0.0, 0.0, 0.0])]
    for tm in cases:
        for td in ([1.0, 1.003, 1.01, 1.0200001], [0.999, 1.002, 1.004, 1.017]):
            ph, rotor = tm.motion().phase_and_rotor(np.array(td))
            assert [tm.rotor_at(t) for t in td] == rotor.tolist()
            th0, rps = [0.3, -1.1, 2.0], 0.000981747704
            assert tm.angles_at(td, th0, rps) == (np.array(th0) + rps * rotor).tolist()
            ph_r, rotor_r = rows_phase_and_rotor(np.array([tm.row()] * len(td)), np.array(td))
            assert np.array_equal(ph_r, ph) and np.array_equal(rotor_r, rotor)


def test_imu_sample_floats_clips_as_measure():
    # turns of ~0.4 rad per sample: the gyro words saturate, and clip as ``measure`` clips them
    s = preset("realistic")
    base = ImuModel(s.imu, s.gravity, np.random.default_rng(6))
    rots = Rotation.from_rotvec(np.cumsum(np.random.default_rng(2).normal(0, 0.4, (6, 3)), 0))
    m = rots.as_matrix()
    a, b = copy.deepcopy(base), copy.deepcopy(base)
    omega, force = a.true_signals(m[:5], m[1:], np.zeros(3), base.period_s)
    gyro, accel = a.measure(omega, force)
    assert np.any(np.abs(gyro) >= s.imu.gyro_full_scale * (1 - 2.0 ** -14))
    _, gy_f, ac_f = b.sample_floats(m[0].ravel().tolist(), m[1:].reshape(-1, 9).tolist(),
                                    [0.0, 0.0, 0.0], base.period_s)
    np.testing.assert_array_equal(gy_f, gyro)
    np.testing.assert_array_equal(ac_f, accel)
