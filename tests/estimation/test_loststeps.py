"""Lost-step detector against a synthetic device whose truth is known exactly.

The platform follows forward kinematics of the *true* actuator angles; the detector only sees
whole-microstep counts (what the firmware has) and gyro samples, the interval-mean body rate
of the true motion seen through a rotated, scaled sensor (a 2° mount and 1 % scale factor).
A loss moves the true angle of one actuator by whole microsteps at one instant.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from spmctl.errors import ConfigError
from spmctl.estimation.loststeps import LostStepDetector, LostStepSettings
from spmctl.kinematics.spm import CoaxialSPM

STEP = 2.0 * math.pi / (200 * 4 * 5.2)
ODR = 208.0
TICK = 0.02


def _session(loss=None, seconds=4.0, amp=0.25, gyro_scale=1.0, seed=0, makeup_s=None,
             amps=None, detector=None, **settings):
    """Feed a detector one synthetic session; loss = (t_s, actuator, microsteps); makeup_s:
    when (s) the firmware steps that rotor back by the loss (counts and rotor together, at
    1000 microsteps/s, as after a repair); amps: per-actuator amplitudes (rad)."""
    spm = CoaxialSPM.device()
    rng = np.random.default_rng(seed)
    mount = Rotation.from_rotvec(np.radians([2.0, -1.5, 1.0]))
    scale = np.diag([1.01, 0.995, 1.005]) * gyro_scale
    origin = spm.actuator_origin
    t = np.arange(1, int(seconds * ODR)) / ODR
    # a smooth motion of all three actuators (rad), different frequencies
    amps = np.full(3, amp) if amps is None else np.asarray(amps, dtype=float)
    base = origin + amps * np.column_stack([np.sin(2 * np.pi * 0.7 * t),
                                           np.sin(2 * np.pi * 0.5 * t + 1.0),
                                           np.sin(2 * np.pi * 0.9 * t + 2.0)])
    counts = np.round((base - origin) / STEP)
    true = base.copy()
    if loss is not None:  # missed pulses: one microstep at a time over 20 ms
        t_l, a, n = loss
        for j in range(abs(n)):
            true[t >= t_l + 0.02 * (j + 0.5) / abs(n), a] += np.sign(n) * STEP
        if makeup_s is not None:  # the make-up move: counts and rotor back by -n
            for j in range(abs(n)):
                sel = t >= makeup_s + (j + 0.5) / 1000.0
                true[sel, a] -= np.sign(n) * STEP
                counts[sel, a] -= np.sign(n)
    poses = spm.fpk(true, guess=Rotation.identity())
    mats = poses.as_matrix()
    rel = Rotation.from_matrix(np.einsum("nji,njk->nik", mats[:-1], mats[1:]))
    omega_body = rel.as_rotvec() * ODR
    gyro = (mount.inv().apply(omega_body)) @ scale.T + 1e-4 * rng.standard_normal((len(t) - 1, 3))
    det = detector or LostStepDetector(lambda th, g: spm.fpk(th, guess=g), spm.jacobian, STEP,
                                       **settings)
    events = []
    tick_ends = np.arange(TICK, t[-1], TICK)
    k0 = 1
    offset = np.zeros(3)
    for te in tick_ends:
        k1 = int(np.searchsorted(t, te, side="right"))
        if k1 <= k0:
            continue
        theta = origin + (counts[k1 - 1] + offset) * STEP
        ev = det.update(t[k0:k1], gyro[k0 - 1:k1 - 1], theta)
        if ev is not None:
            events.append(ev)
            if ev.repaired:
                offset[ev.actuator] += ev.microsteps
        k0 = k1
    return events, offset, det


def test_no_fault_no_detection():
    events, offset, det = _session()
    assert events == []
    # the identified map carries the mount and the scale factor (kinematic = A gyro)
    m = Rotation.from_rotvec(np.radians([2.0, -1.5, 1.0])).as_matrix()
    expected = m @ np.linalg.inv(np.diag([1.01, 0.995, 1.005]))
    assert np.abs(det.gyro_map - expected).max() < 0.01


@pytest.mark.parametrize("actuator,microsteps", [(0, -16), (1, 37), (2, -64)])
def test_loss_found_attributed_sized_and_repaired(actuator, microsteps):
    events, offset, _ = _session(loss=(2.013, actuator, microsteps))
    assert len(events) == 1
    ev = events[0]
    assert ev.actuator == actuator
    assert ev.repaired and ev.reason == ""
    assert 0.0 <= ev.t - 2.013 <= 0.1
    assert abs(ev.microsteps - microsteps) <= 1
    others = np.delete(ev.estimate, actuator)
    assert np.all(np.abs(others) < 1.5 + 0.05 * abs(microsteps))  # Jacobian linearisation
    assert offset[actuator] == ev.microsteps  # repaired once, nothing after


def test_make_up_move_after_a_repair_is_not_a_loss():
    # A loss about an axis the motion does not excite (actuator 2 still), repaired, then the
    # firmware steps the rotor back. The loss's own ticks must not enter the gyro-to-platform
    # map: when they did (here: the conclusion came a tick after the onset tick had left the
    # 50 ms window), the map learnt to explain part of any rotation about that axis away and
    # the make-up move read as a new loss (-24 microsteps after -64; on the twin -33, then
    # -20, then -12, each "repair" moving the platform further off).
    events, offset, det = _session(loss=(2.013, 2, -64), makeup_s=2.3, amps=(0.25, 0.2, 0.0),
                                   window_s=0.05, settle_s=0.045)
    assert [(e.actuator, e.microsteps) for e in events] == [(2, -64)]
    assert offset[2] == -64
    m = Rotation.from_rotvec(np.radians([2.0, -1.5, 1.0])).as_matrix()
    expected = m @ np.linalg.inv(np.diag([1.01, 0.995, 1.005]))
    assert np.abs(det.gyro_map - expected).max() < 0.03  # 0.12 when the loss was learnt


def test_saturated_gyro_is_not_repaired():
    # a gyro whose limit the motion exceeds cannot integrate the jump
    spm = CoaxialSPM.device()
    det = LostStepDetector(lambda th, g: spm.fpk(th, guess=g), spm.jacobian, STEP,
                           gyro_limit=1e-3)
    th = np.full(3, spm.actuator_origin)
    det.update([0.0], [[0.0, 0.0, 0.0]], th)
    det.update([0.02], [[0.0, 0.0, 0.0]], th)
    ev = None
    jump = 40 * STEP  # actuator 0 turned 40 microsteps the counts did not see
    rot = spm.fpk(th + np.array([jump, 0, 0]))
    w = rot.as_rotvec() / 0.02  # body = base at identity
    for k, gyro in enumerate([w, np.zeros(3), np.zeros(3), np.zeros(3)]):
        ev = det.update([0.04 + 0.02 * k], [gyro], th) or ev
    assert ev is not None and ev.actuator == 0 and not ev.repaired
    assert "saturated" in ev.reason
    assert abs(ev.microsteps - 40) <= 1


def test_settings_checked():
    with pytest.raises(ConfigError, match="settle_s"):
        LostStepSettings(window_s=0.02, settle_s=0.04)
    with pytest.raises(ConfigError, match="unknown"):
        LostStepDetector(None, None, STEP, windw_s=1.0)


def test_quaternion_model_gives_the_rotation_models_history_and_events():
    # the firmware's watch runs on the quaternions the model's rotations hold
    # (Calibration.model_quat, jacobian_rows): the same sums, maps and events, bit for bit
    from spmctl.calibration import Calibration

    cal = Calibration.from_nominal(CoaxialSPM.device())
    runs = [_session(loss=(2.013, 1, 37), detector=LostStepDetector(
        pose, jac, STEP, record=True, quaternions=quats)) for pose, jac, quats in (
            (lambda th, g: cal.model(th, guess=g), cal.jacobian, False),
            (cal.model_quat, cal.jacobian_rows, True))]
    (ev_r, off_r, det_r), (ev_q, off_q, det_q) = runs
    assert len(ev_r) == 1 and ev_r[0].repaired
    assert [e.to_dict() for e in ev_r] == [e.to_dict() for e in ev_q]
    assert np.array_equal(off_r, off_q) and repr(det_r.history) == repr(det_q.history)
    assert det_q.last_pose == det_r.last_pose.as_quat(canonical=False).tolist()
