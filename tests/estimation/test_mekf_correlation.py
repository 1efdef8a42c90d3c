"""The MEKF's ``accel_leak_weight``: dynamic acceleration that leaks through the accelerometer
pre-filter, counted as a correlated error (fourth BROAD round, docs/estimation.md)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from spmctl.errors import ConfigError
from spmctl.estimation import Mekf, MekfSettings

G = 9.80665
EZ = np.array([0.0, 0.0, 1.0])
TILT = Rotation.from_euler("ZYX", [0.3, 0.2, -0.1])


def _still_then_sway(dt=0.01, rest_s=20.0, sway_s=60.0, amp=0.6, hz=0.04, scale=1.0):
    """At rest, then a slow sway of the whole body (no rotation): a world-frame acceleration
    of ``amp`` m/s^2 per axis at ``hz`` (below the pre-filter's 0.1 Hz, so it leaks through);
    exact gyro; the accelerometer reads ``scale`` times the true specific force."""
    t = np.arange(int((rest_s + sway_s) / dt)) * dt
    phase = 2 * np.pi * hz * np.clip(t - rest_s, 0.0, None)
    a_world = amp * np.stack([np.sin(phase), np.sin(1.3 * phase + 1.0) - np.sin(1.0),
                              np.sin(0.7 * phase + 2.0) - np.sin(2.0)], axis=1)
    accel = scale * TILT.inv().apply(G * EZ + a_world)
    return t, np.zeros((len(t), 3)), accel, rest_s


def _tilt_error(est):
    up_true = TILT.inv().apply(EZ)
    return np.arccos(np.clip(est.inv().apply(EZ) @ up_true, -1.0, 1.0))


def test_off_by_default_and_validated():
    assert MekfSettings().accel_leak_weight == 0.0
    with pytest.raises(ConfigError, match="accel_leak_weight"):
        MekfSettings(accel_leak_weight=-1.0)


def test_leaked_acceleration_lowers_the_accelerometer_weight_and_the_tilt_error():
    t, gyro, accel, rest_s = _still_then_sway()
    sway = t > rest_s + 10.0
    err, sig = {}, {}
    for w in (0.0, 0.3):
        est = Mekf(record=True, accel_leak_weight=w)
        rot = est.run(t, gyro, accel, initial=TILT)
        err[w] = _tilt_error(rot)[sway]
        sig[w] = np.array([s.accel_sigma for s in est.history])[sway]
    # without the weight the slow sway tilts the estimate; counted as correlated, the sway
    # lowers the accelerometer's weight and the (perfect) gyro holds the attitude
    assert np.median(sig[0.3]) > 3.0 * np.median(sig[0.0])
    assert np.sqrt(np.mean(err[0.3] ** 2)) < 0.8 * np.sqrt(np.mean(err[0.0] ** 2))


def test_magnitude_read_at_rest_is_not_taken_for_leaked_acceleration():
    # an accelerometer that reads 1 % high: |f| = 1.01 g at rest, which is not a leak
    t, gyro, accel, _ = _still_then_sway(rest_s=40.0, sway_s=0.0, scale=1.01)
    est = Mekf(record=True, accel_leak_weight=0.03)
    est.run(t, gyro, accel, initial=TILT)
    sig = np.array([s.accel_sigma for s in est.history[1:]])
    base = MekfSettings().accel_noise
    assert sig[-1] < 1.05 * base  # g_0 has learnt 1.01 g and the leak power has decayed
    assert sig.max() > 1.1 * base  # before the first rest it had not


def _rotation(rate_of_t, dt=0.005, n=2000):
    t = np.arange(n) * dt
    rates = np.array([rate_of_t(x) for x in t])
    rot = [TILT]
    for k in range(1, n):  # interval-mean samples: the rate over the interval ending at t_k
        rot.append(rot[-1] * Rotation.from_rotvec(rates[k] * dt))
    rot = Rotation.concatenate(rot)
    return t, rates, rot.inv().apply(G * EZ)


def test_rate_noise_from_the_net_rotation():
    # shaking (zero-mean rate, 3 rad/s at 2 Hz) accumulates no scale-factor error; a steady
    # spin does: with gyro_rate_tau_s the first adds little attitude noise, the second as before
    shake = _rotation(lambda x: np.array([3.0 * np.sin(2 * np.pi * 2.0 * x), 0.0, 0.0]))
    spin = _rotation(lambda x: np.array([3.0, 0.0, 0.0]))
    att = {}
    for name, (t, gyro, accel) in (("shake", shake), ("spin", spin)):
        for tau in (0.0, 1.0):
            est = Mekf(record=True, gyro_rate_noise=1e-2, gyro_rate_tau_s=tau)
            est.run(t, gyro, accel, initial=TILT)
            pa, up = est.history[-1].covariance[:3, :3], accel[-1] / G
            att[name, tau] = np.trace(pa) - up @ pa @ up  # tilt (yaw is unobservable)
    assert att["shake", 1.0] < 0.5 * att["shake", 0.0]
    assert att["spin", 1.0] == pytest.approx(att["spin", 0.0], rel=0.05)
    assert MekfSettings().gyro_rate_tau_s == 0.0
