"""The simplest driver of the twin: open-loop velocity feedforward through the nominal Jacobian.

Per control tick ``k`` (device time ``k / rate``) the firmware takes reference sample ``k`` and
sets ``theta_dot = J_nominal(R_ref) omega_ref`` (rad/s), converted to microsteps per second and
saturated to the steppers' limit, as the seed's open-loop mode did. Since these commands depend
only on the reference, the whole schedule goes to the twin as one chunk.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.kinematics.spm import CoaxialSPM
from spmctl.rotations import omega_from_ypr_rate, rotation_from_ypr
from spmctl.trajectory import Trajectory
from spmctl.twin.settings import StepperSettings
from spmctl.twin.twin import DigitalTwin

__all__ = ["OpenLoopSchedule", "open_loop_schedule", "OpenLoopRun", "run_open_loop",
           "approach_schedule"]

CONTROL_RATE_HZ = 50.0
"""The firmware's control loop rate (Hz, MCU clock)."""


@dataclass(frozen=True)
class OpenLoopSchedule:
    """t_device (K,) s; steps_per_s (K, 3) saturated commands; saturated (K, 3) bool where the
    limit cut a command; reference (K) the reference pose of each tick."""

    t_device: np.ndarray
    steps_per_s: np.ndarray
    saturated: np.ndarray
    reference: Rotation


def open_loop_schedule(traj: Trajectory, spm: CoaxialSPM, stepper: StepperSettings,
                       rate_hz: float = CONTROL_RATE_HZ,
                       feedforward: str = "midpoint") -> OpenLoopSchedule:
    """Speed commands for one reference sample per control tick.

    ``feedforward="sample"`` evaluates ``J(R_ref) omega_ref`` at the tick's own sample (the
    seed's firmware); ``"midpoint"`` at the middle of the tick's interval (the reference
    interpolated half a tick ahead), which removes the half-tick lag of a zero-order hold.
    """
    if feedforward not in ("sample", "midpoint"):
        raise ValueError(f"feedforward must be 'sample' or 'midpoint', got {feedforward!r}")
    if not rate_hz > 0:
        raise ValueError(f"rate_hz must be positive, got {rate_hz!r}")
    k = len(traj)
    t_dev = np.arange(k) / rate_hz
    if feedforward == "sample":
        ypr, rate = traj.ypr, traj.ypr_rate
    else:
        ypr, rate = traj.at(traj.t + 0.5 / rate_hz)
    theta_dot = spm.actuator_rates(rotation_from_ypr(ypr), omega_from_ypr_rate(ypr, rate))
    steps = theta_dot / stepper.rad_per_step
    lim = stepper.max_speed_steps_s
    saturated = np.abs(steps) > lim
    return OpenLoopSchedule(t_dev, np.clip(steps, -lim, lim), saturated, traj.rotation)


@dataclass(frozen=True)
class OpenLoopRun:
    """An open-loop run.

    schedule: what was commanded; t_true: lab time (s) of each control tick from the run's
    start (K,); true: the true pose at each tick (K); reference_lab: the reference at each
    tick's lab time (what an external observer compares against; differs from
    ``schedule.reference`` when the MCU clock is off-rate); duration_true_s: lab time the run
    took (s).
    """

    schedule: OpenLoopSchedule
    t_true: np.ndarray
    true: Rotation
    reference_lab: Rotation
    duration_true_s: float


APPROACH_SPEED_STEPS_S = 800.0
"""Top speed (microsteps/s) of the move to the first reference pose."""
DWELL_S = 1.0
"""Wait (s, MCU clock) at the first reference pose before the trajectory starts (the seed's
session waits 1 s after the position command's ``#F``)."""


def approach_schedule(spm: CoaxialSPM, counts: np.ndarray, target: Rotation,
                  stepper: StepperSettings, rate_hz: float = CONTROL_RATE_HZ,
                  speed_steps_s: float = APPROACH_SPEED_STEPS_S,
                  dwell_s: float = DWELL_S) -> tuple[np.ndarray, np.ndarray]:
    """Ticks (device s from now, (K,)) and speeds ((K, 3) microsteps/s) that move the
    actuators from the nominal angles of ``counts`` to ``ipk(target)`` of the nominal model
    at a constant speed, then hold for ``dwell_s``. Empty when already there."""
    step = stepper.rad_per_step
    theta_now = spm.actuator_origin + step * np.asarray(counts, dtype=float)
    goal = spm.ipk(target, reference=theta_now)
    delta = np.round((goal - theta_now) / step)
    if np.max(np.abs(delta)) == 0:
        return np.empty(0), np.empty((0, 3))
    dt = 1.0 / rate_hz
    n = max(1, int(np.ceil(np.max(np.abs(delta)) / (speed_steps_s * dt))))
    n_dwell = int(round(dwell_s * rate_hz))
    speeds = np.vstack([np.tile(delta / (n * dt), (n, 1)), np.zeros((n_dwell, 3))])
    return np.arange(n + n_dwell) * dt, speeds


def run_open_loop(twin: DigitalTwin, traj: Trajectory, rate_hz: float = CONTROL_RATE_HZ,
                  feedforward: str = "midpoint", approach: bool = True) -> OpenLoopRun:
    """Drive ``twin`` (motors enabled here) open loop along ``traj``; one tick per sample.

    With ``approach`` the platform is first moved (open loop, nominal model) to the first
    reference pose and held there ``DWELL_S``, as the seed's session does with its position
    command before it streams; the run's figures start at the trajectory's first tick. Needs a
    twin built with ``record=True`` (the default).
    """
    sched = open_loop_schedule(traj, twin.nominal, twin.settings.stepper, rate_hz, feedforward)
    twin.enable_motors()
    d0 = twin.mcu_time_s()
    n_before = len(twin.recording().updates.t_device)
    if approach:
        pre_t, pre_s = approach_schedule(twin.nominal, twin.step_counts(), sched.reference[0],
                                         twin.settings.stepper, rate_hz)
    else:
        pre_t, pre_s = np.empty(0), np.empty((0, 3))
    lead = len(pre_t) / rate_hz
    times = d0 + np.concatenate([pre_t, lead + sched.t_device])
    speeds = np.vstack([pre_s, sched.steps_per_s])
    twin.apply_speed_schedule(times, speeds, times[-1] + 1.0 / rate_hz)
    upd = twin.recording().updates
    k0 = n_before + len(pre_t)
    sel = slice(k0, k0 + len(sched.t_device))
    t_true = upd.t_true[sel] - upd.t_true[k0]
    ref_lab = rotation_from_ypr(traj.at(traj.t[0] + t_true)[0])
    return OpenLoopRun(sched, t_true, upd.rotation[sel], ref_lab,
                       twin.true_time_s() - upd.t_true[k0])
