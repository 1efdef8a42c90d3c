"""``Mekf.feed`` on plain floats against ``Estimator.update`` (its checks on arrays), and
``Estimator.quat_of`` against the quaternion the ``Rotation`` of ``rotation_of`` holds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from spmctl.estimation import Mekf
from spmctl.estimation.base import floats3
from spmctl.rotations.fast import quat_of

G = 9.80665


def _stream(n: int = 300, seed: int = 5):
    rng = np.random.default_rng(seed)
    t = 0.0048 * np.arange(n) + 1e-5 * rng.random(n)
    gyro = rng.normal(0.0, 0.4, (n, 3))
    accel = np.array([0.0, 0.0, G]) + rng.normal(0.0, 0.6, (n, 3))
    yaw = [0.2 * math.sin(0.01 * k) if k % 4 == 3 else None for k in range(n)]
    return t, gyro, accel, yaw


@pytest.mark.parametrize("lever", [(0.0, 0.0, 0.0), (0.01, -0.02, 0.03)])
def test_feed_rows_of_floats_match_update_bit_for_bit(lever):
    t, gyro, accel, yaw = _stream()
    ref, fast = Mekf(lever_arm_m=lever), Mekf(lever_arm_m=lever)
    g_rows, a_rows = gyro.tolist(), accel.tolist()
    for k, tk in enumerate(t.tolist()):
        want = ref.update(tk, gyro[k], accel[k], yaw[k])
        m = fast.feed(tk, g_rows[k], a_rows[k], yaw[k])
        assert quat_of(fast.rotation_of(m)) == quat_of(want)
        assert fast.last[:10] == ref.last[:10] and fast.last.bias.tolist() == \
            ref.last.bias.tolist()


def test_feed_checks_as_update():
    e = Mekf()
    e.feed(0.0, [0.0, 0.0, 0.0], [0.0, 0.0, G])
    for bad, match in (([0.0, math.nan, 0.0], "gyro is not finite"),
                       (np.array([0.0, math.inf, 0.0]), "gyro is not finite"),
                       ([0.0, 0.0], r"gyro must have shape \(3,\)")):
        with pytest.raises(ValueError, match=match):
            e.feed(0.01, bad, [0.0, 0.0, G])
    with pytest.raises(ValueError, match="accel is not finite"):
        e.feed(0.01, [0.0, 0.0, 0.0], (0.0, math.nan, G))
    with pytest.raises(ValueError, match="yaw is infinite"):
        e.feed(0.01, [0.0, 0.0, 0.0], [0.0, 0.0, G], math.inf)
    with pytest.raises(ValueError, match="t must be finite"):
        e.feed(math.nan, [0.0, 0.0, 0.0], [0.0, 0.0, G])
    with pytest.raises(ValueError, match="timestamps must increase"):
        e.feed(0.0, [0.0, 0.0, 0.0], [0.0, 0.0, G])
    # ints and numpy scalars go through the array checks: the same floats
    assert floats3([1, 2, 3], "gyro") == [1.0, 2.0, 3.0]
    assert floats3([np.float64(0.5)] * 3, "gyro") == [0.5, 0.5, 0.5]


def test_quat_of_is_the_quaternion_rotation_of_holds():
    t, gyro, accel, yaw = _stream(100, seed=9)
    e = Mekf()
    for k, tk in enumerate(t.tolist()):
        m = e.feed(tk, gyro[k], accel[k], yaw[k])
        assert list(e.quat_of(m)) == quat_of(e.rotation_of(m))
    m = np.array(e.feed(1.0, gyro[0], accel[0])).reshape(3, 3)
    assert list(e.quat_of(m)) == quat_of(e.rotation_of(m))
