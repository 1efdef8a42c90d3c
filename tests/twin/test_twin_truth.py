"""A twin built with ``truth=False`` measures what one with its truth record measures."""

import numpy as np
import pytest

from spmctl.twin import DigitalTwin
from spmctl.twin.recording import TRUTH_FILES, TWIN_FILES, needs_truth, write_recording


def _drive(truth: bool, per_tick: bool):
    """A realistic twin driven by 60 control ticks (the float path) or by the same speeds as
    one schedule (the array path), with a slip in the middle."""
    tw = DigitalTwin("realistic", seed=4, truth=truth)
    tw.enable_motors()
    tw.inject_fault(0.5, 1, 24)
    t = np.arange(60) * 0.02
    s = np.column_stack([900 * np.sin(3 * t), -700 * np.cos(2 * t), 600 * np.sin(t)])
    if per_tick:
        for tk, sk in zip(t, s):
            tw.advance_to_device_time(float(tk))
            tw.set_speeds(sk.tolist())
            tw.read_imu()
            if tk == 0.6:
                tw.read_mocap()  # a read in the middle: the deferred poses solved in two parts
        tw.advance_to_device_time(1.2)
    else:
        tw.apply_speed_schedule(t, s, 1.2)
    return tw, tw.recording()


@pytest.mark.parametrize("per_tick", [True, False])
def test_a_twin_without_truth_measures_the_same(per_tick):
    tw_a, a = _drive(True, per_tick)
    tw_b, b = _drive(False, per_tick)
    assert a.has_truth and not b.has_truth
    assert len(a.truth.t_true) > 1000 and len(a.updates.t_device) > 0
    # the IMU: the same words, at the same times
    for field in ("t_device", "t_true", "gyro", "accel"):
        np.testing.assert_array_equal(getattr(b.imu, field), getattr(a.imu, field))
    # the mocap: the same frames; the poses are solved in other batches (Newton runs a batch
    # until its worst pose converges), so they agree to the solver's tolerance, not the bit
    np.testing.assert_array_equal(b.mocap.frame, a.mocap.frame)
    np.testing.assert_array_equal(b.mocap.t_true, a.mocap.t_true)
    np.testing.assert_allclose(b.mocap.position, a.mocap.position, rtol=0, atol=1e-7)  # mm
    assert b.events == a.events and [e.kind for e in a.events] == ["loss"]
    # the state the firmware and the lab see
    np.testing.assert_array_equal(tw_b.step_counts(), tw_a.step_counts())
    assert tw_b.mcu_time_s() == tw_a.mcu_time_s()
    assert (tw_b.true_pose().inv() * tw_a.true_pose()).magnitude() < 1e-9


def test_a_recording_without_truth_says_what_it_lacks(tmp_path):
    tw = DigitalTwin("thesis", seed=1, truth=False)
    tw.enable_motors()
    tw.set_speeds([400.0, -300.0, 200.0])
    tw.advance(0.2)
    rec = tw.recording()
    assert len(rec.imu.t_true) > 0 and len(rec.mocap.frame) > 0
    with pytest.raises(RuntimeError, match=r"truth record \(truth.csv\).*truth=False"):
        _ = rec.truth
    with pytest.raises(RuntimeError, match=r"speed updates \(steps.csv\).*truth=False"):
        _ = rec.updates
    measured = tuple(f for f in TWIN_FILES if f not in TRUTH_FILES)
    written = write_recording(rec, tmp_path / "ok", tw.settings, 1, files=measured)
    assert [p.name for p in written] == list(measured)
    with pytest.raises(RuntimeError, match="truth=False"):
        write_recording(rec, tmp_path / "bad", tw.settings, 1, files=("truth.csv",))


def test_needs_truth_names_the_files_read_from_the_truth():
    assert needs_truth(None) and needs_truth(TWIN_FILES)
    assert needs_truth(("mocap.csv", "steps.csv"))
    assert not needs_truth(("mocap.csv", "events.csv", "settings.json", "imu.csv"))
    with pytest.raises(ValueError, match="unknown recording file"):
        needs_truth(("truth.txt",))
