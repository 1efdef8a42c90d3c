"""Localisation: cost of one 50 Hz tick of the fused estimator and lost-step watch vs today's update

What one control tick costs the host/firmware, every IMU sample used (208 Hz: 4 or 5 samples
per 20 ms tick), on the same recorded-like inputs (a smooth 3-axis motion of the ``thesis``
twin's built mechanism as the calibrated model, gyro and accelerometer from it):

* baseline ("current"): what the firmware ran per tick before this work: ``Mekf.update`` on
  every sample with the forward-kinematics yaw on the last one (uncalibrated firmware), and the
  calibrated firmware's one ``Calibration.model`` per tick;
* new: the same ``Mekf.update`` per sample, ``Mekf.fuse_pose`` with the calibrated pose on the
  last sample, and ``LostStepDetector.update`` (gyro increment, one pose, one Jacobian) per tick.

Times are wall-clock per tick (``time.perf_counter`` around each tick), medians over the ticks
of ``repeats`` passes, the variants interleaved pass by pass so machine load falls on both.
The ratio is baseline / new (> 1 would be faster). Target: the new tick fits the 20 ms period
of the 50 Hz loop with a wide margin (below a quarter of it, 5 ms, on this machine).
"""

from __future__ import annotations

import math
import time

import numpy as np
from scipy.spatial.transform import Rotation

TITLE = "Localisation: fused update + lost-step watch per 50 Hz tick"


def _inputs(seconds: float):
    from spmctl.calibration import Calibration
    from spmctl.twin import DigitalTwin

    twin = DigitalTwin("thesis", seed=0, record=False)
    cal = Calibration.from_mechanism(twin.mechanism, twin.nominal)
    odr = 208.0
    t = np.arange(1, int(seconds * odr)) / odr
    o = twin.nominal.actuator_origin
    theta = o + 0.2 * np.column_stack([np.sin(2 * np.pi * 0.5 * t),
                                       np.sin(2 * np.pi * 0.4 * t + 1.0),
                                       np.sin(2 * np.pi * 0.6 * t + 2.0)])
    poses = cal.model(theta)
    m = poses.as_matrix()
    rel = Rotation.from_matrix(np.einsum("nji,njk->nik", m[:-1], m[1:])).as_rotvec() * odr
    gyro = np.vstack([rel[:1], rel])
    accel = poses.inv().apply([0.0, 0.0, 9.80665])
    return cal, twin.nominal, t, gyro, accel, theta


def _ticks(t):
    ends = np.arange(0.02, t[-1], 0.02)
    idx = np.searchsorted(t, ends, side="right")
    return [(a, b) for a, b in zip(np.concatenate([[0], idx[:-1]]), idx) if b > a]


def _pass_current(cal, spm, t, gyro, accel, theta, ticks):
    from spmctl.estimation import Mekf

    est = Mekf()
    est.reset(Rotation.identity())
    guess, pose = Rotation.identity(), Rotation.identity()
    out = []
    for a, b in ticks:
        t0 = time.perf_counter()
        for k in range(a, b):
            yaw = None
            if k == b - 1:
                guess = spm.fpk(theta[k], guess=guess)
                yaw = float(guess.as_euler("ZYX")[0])
            est.update(t[k], gyro[k], accel[k], yaw)
        pose = cal.model(theta[b - 1], guess=pose)
        out.append(time.perf_counter() - t0)
    return out


def _pass_new(cal, spm, t, gyro, accel, theta, ticks):
    from spmctl.estimation import Mekf
    from spmctl.estimation.loststeps import LostStepDetector

    est = Mekf(pose_chi2_gate=30.0)
    est.reset(cal.model(theta[0]))
    det = LostStepDetector(lambda th, g: cal.model(th, guess=g), cal.jacobian,
                           2 * math.pi / (200 * 4 * 5.2))
    out = []
    for a, b in ticks:
        t0 = time.perf_counter()
        det.update(t[a:b], gyro[a:b], theta[b - 1])
        for k in range(a, b):
            est.update(t[k], gyro[k], accel[k])
        est.fuse_pose(det.last_pose)  # the firmware reuses the watch's pose
        out.append(time.perf_counter() - t0)
    return out


def run(quick: bool) -> list[dict]:
    seconds, repeats = (4.0, 2) if quick else (10.0, 5)
    cal, spm, t, gyro, accel, theta = _inputs(seconds)
    ticks = _ticks(t)
    cur, new = [], []
    for _ in range(repeats):
        cur += _pass_current(cal, spm, t, gyro, accel, theta, ticks)
        new += _pass_new(cal, spm, t, gyro, accel, theta, ticks)
    c, n = float(np.median(cur)) * 1e6, float(np.median(new)) * 1e6
    n95 = float(np.percentile(new, 95)) * 1e6
    spt = float(np.mean([b - a for a, b in ticks]))
    return [
        {"name": "current tick (MEKF + FK yaw per sample, calibrated pose)", "value": c,
         "unit": "µs", "note": f"{spt:.2f} IMU samples per tick"},
        {"name": "new tick (MEKF + pose fusion + lost-step watch)", "value": n, "unit": "µs",
         "baseline": f"current, {c:.0f} µs", "ratio": c / n, "target": "< 5000 µs (25 % of "
         "the 20 ms tick)", "met": n < 5000.0, "note": f"p95 {n95:.0f} µs"},
    ]


if __name__ == "__main__":
    for row in run(quick=True):
        print(row)
