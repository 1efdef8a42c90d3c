"""The MEKF's ``gyro_rate_tau_s``: the rate-proportional attitude noise driven by the net
rotation (the low-passed rate vector) instead of the instantaneous rate (fourth BROAD round,
docs/estimation.md; off by default)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from spmctl.errors import ConfigError
from spmctl.estimation import Mekf, MekfSettings

G = 9.80665
EZ = np.array([0.0, 0.0, 1.0])
TILT = Rotation.from_euler("ZYX", [0.3, 0.2, -0.1])


def _rotation(rate_of_t, dt=0.005, n=2000):
    t = np.arange(n) * dt
    rates = np.array([rate_of_t(x) for x in t])
    rot = [TILT]
    for k in range(1, n):  # interval-mean samples: the rate over the interval ending at t_k
        rot.append(rot[-1] * Rotation.from_rotvec(rates[k] * dt))
    rot = Rotation.concatenate(rot)
    return t, rates, rot.inv().apply(G * EZ)


def test_off_by_default_and_validated():
    assert MekfSettings().gyro_rate_tau_s == 0.0
    with pytest.raises(ConfigError, match="gyro_rate_tau_s"):
        MekfSettings(gyro_rate_tau_s=-1.0)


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
