"""Tests of spmctl.host.mcu: the IMU timeline's pairing of FIFO words."""

from __future__ import annotations

import math
import struct

import numpy as np

from spmctl.host.mcu import ImuTimeline

IDENT = {"gyro_udps_per_lsb": 17500, "accel_ug_per_lsb": 122, "tag_gyro": 1, "tag_accel": 2,
         "imu_odr_hz": 208.0}


def _word(sensor: int, cnt: int, xyz) -> bytes:
    return struct.pack("<B3h", sensor << 3 | cnt << 1, *xyz)


def _burst(n: int, seed: int = 0) -> tuple[bytes, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    g = rng.integers(-32768, 32768, (n, 3))
    a = rng.integers(-32768, 32768, (n, 3))
    raw = b"".join(_word(1, k & 3, g[k]) + _word(2, k & 3, a[k]) for k in range(n))
    return raw, g, a


def test_a_burst_of_words_in_turn_pairs_as_word_by_word():
    """A whole burst (gyroscope and accelerometer words in turn) gives the samples that the
    same words give when split after a gyroscope word (paired across the two reads)."""
    raw, g, _ = _burst(5)
    whole = ImuTimeline(IDENT).add(0.02, raw)
    split = ImuTimeline(IDENT)
    first, second = split.add(0.01, raw[:21]), split.add(0.02, raw[21:])
    g_scale = math.radians(IDENT["gyro_udps_per_lsb"] * 1e-6)
    np.testing.assert_array_equal(whole.gyro, [[v * g_scale for v in row] for row in g.tolist()])
    np.testing.assert_array_equal(whole.gyro, np.concatenate([first.gyro, second.gyro]))
    np.testing.assert_array_equal(whole.accel, np.concatenate([first.accel, second.accel]))
    assert whole.gyro.flags.c_contiguous and whole.accel.shape == (5, 3)
    assert len(whole.t_device) == len(whole.t_true) == 5


def test_words_out_of_turn_are_counted_unpaired():
    raw, _, _ = _burst(3)
    tl = ImuTimeline(IDENT)
    out = tl.add(0.02, raw[:7] + raw)  # a gyroscope word with no accelerometer word after it
    assert len(out) == 3 and tl.unpaired == 1
