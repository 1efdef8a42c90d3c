"""The controller's settings in a sweep spec (``control.kp`` ...): checked where they are read
(one line naming the key), and really run by the session's firmware, ours (control on the
host against the board) and the seed's (on the emulated device) alike."""

import pytest

from spmctl.errors import ConfigError
from spmctl.sweep import plan_sweep, spec_from_dict
from spmctl.sweep.tasks import run_session_task

BASE = {"name": "gains", "seed": 3, "builds": 1, "preset": "ideal", "trials": ["YT"],
        "modes": ["external-closed"], "firmwares": ["spmctl", "seed"], "duration_s": 0.5}


@pytest.mark.parametrize("change, words", [
    ({"vary": {"control.kq": [1.0, 2.0]}}, "unknown control setting(s) ['kq']"),
    ({"vary": {"control.kp": [3.0, -1.0]}}, "PIDSettings.kp must be a finite number >= 0"),
    ({"settings": {"control": {"ki": "fast"}}}, "PIDSettings.ki must be a finite number"),
    ({"draw": {"control.kd": {"normal": [0.1, 0.5]}}}, "control.kd"),
    ({"vary": {"control.feedforward": ["lookahead", "sideways"]}},
     "control.feedforward must be one of held-rate, lookahead, none, got 'sideways'"),
    ({"vary": {"control.output_limit": [0.0]}}, "PIDSettings.output_limit must be"),
])
def test_bad_control_setting_is_one_line(change, words):
    with pytest.raises(ConfigError) as info:
        spec_from_dict({**BASE, **change})
    assert words in str(info.value) and "\n" not in str(info.value)


def test_plan_carries_gains_and_shares_the_build_calibration():
    spec = spec_from_dict({**BASE, "builds": 2, "firmwares": ["spmctl", "spmctl+cal"],
                           "settings": {"control": {"ki": 0.0}},
                           "vary": {"control.kp": [1.0, 3.0]}})
    plan = plan_sweep(spec)
    assert {s.control for s in plan.sessions} == {(("ki", 0.0), ("kp", 1.0)),
                                                  (("ki", 0.0), ("kp", 3.0))}
    # the gains change what the firmware does, not the device: one calibration per build
    assert len(plan.calibrations) == 2
    assert {s.calibration for s in plan.sessions if s.firmware == "spmctl+cal"} == {
        c.key for c in plan.calibrations}


def test_a_varied_gain_changes_the_session_on_both_firmwares():
    """No feedforward and a P-only loop: with kp = 0 nothing commands the platform, so motion
    capture sees it stand still (the session cannot be aligned: a failed row saying so); with
    kp = 3 it follows the trajectory with the lag of a P loop on a 0.79 rad/s ramp."""
    spec = spec_from_dict({**BASE, "settings": {"control": {"feedforward": "none", "ki": 0.0,
                                                            "kd": 0.0}},
                           "vary": {"control.kp": [0.0, 3.0]}})
    rows = {(s.firmware, dict(s.control)["kp"]): run_session_task(s)["rows"][0]
            for s in plan_sweep(spec).sessions}
    for fw in ("spmctl", "seed"):
        still, moving = rows[(fw, 0.0)], rows[(fw, 3.0)]
        assert still["status"] == "failed" and "no motion" in still["message"]
        assert moving["status"] == "ok"
        # a P loop lags a ramp (the default feedforward tracks it within ~1 mrad on 'ideal')
        assert 0.03 < moving["geodesic_p95"] < 0.3
