"""Closed loop on the digital twin: the vector PID + feedforward converges from an offset.

The twin's built mechanism differs from the nominal model the controller knows, so this is the
"imperfect kinematics" case the closed loop exists for. The measurement is the twin's true pose
(as if from a perfect external sensor), so the test judges the controller alone.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.control import DEVICE_LIMITS, ClosedLoopController, OpenLoopController
from spmctl.twin import DigitalTwin

TICK = 0.02


def _run(controller, twin: DigitalTwin, rot_ref: Rotation, omega_ref, seconds: float):
    errors = []
    twin.enable_motors()
    for k in range(int(round(seconds / TICK))):
        meas = twin.true_pose()
        errors.append((rot_ref.inv() * meas).magnitude())
        rates = controller.update(rot_ref, omega_ref, meas, TICK) \
            if isinstance(controller, ClosedLoopController) else \
            controller.update(rot_ref, omega_ref)
        twin.set_speeds(rates / DEVICE_LIMITS.step_angle)
        twin.advance_to_device_time((k + 1) * TICK)
    return np.array(errors)


def test_closed_loop_converges_from_an_offset_on_the_twin():
    twin = DigitalTwin("thesis", seed=3, start="home")
    start = twin.true_pose()
    target = Rotation.from_euler("ZYX", [0.3, 0.15, -0.1]) * start
    err = _run(ClosedLoopController(twin.nominal), twin, target, np.zeros(3), 4.0)
    assert err[0] > 0.3
    # settles to the step resolution (one actuator step is 1.5 mrad)
    assert np.max(err[-25:]) < 3e-3
    # and the error shrinks overall, without a run-away
    assert np.all(err[50:] < err[0])


def test_open_loop_cannot_remove_the_build_errors_the_closed_loop_removes():
    # a slow constant turn: open loop integrates the nominal Jacobian and drifts with the
    # build's errors; the closed loop holds the reference
    omega = np.array([0.0, 0.0, 0.3])
    results = {}
    for name, ctrl in (("open", OpenLoopController), ("closed", ClosedLoopController)):
        twin = DigitalTwin("thesis", seed=3, start="home")
        start = twin.true_pose()
        errs = []
        controller = ctrl(twin.nominal)
        twin.enable_motors()
        for k in range(150):
            ref = Rotation.from_rotvec(omega * k * TICK) * start
            meas = twin.true_pose()
            errs.append((ref.inv() * meas).magnitude())
            rates = (controller.update(ref, omega, meas, TICK) if name == "closed"
                     else controller.update(ref, omega))
            twin.set_speeds(rates / DEVICE_LIMITS.step_angle)
            twin.advance_to_device_time((k + 1) * TICK)
        results[name] = np.array(errs)
    assert results["open"][-1] > 5 * results["closed"][-1]
    assert results["closed"][-1] < 5e-3
