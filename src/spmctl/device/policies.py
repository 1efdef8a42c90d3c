"""Firmware behaviours as named policy objects: each kind has one object per behaviour, behind
the same method, chosen by name in a ``FirmwareVariant`` (the seed's behaviour and ours).

=================  ============================  ============================================
kind               the seed                      ours
=================  ============================  ============================================
``yaw_source``     ``table``: bilinear yaw        ``fpk``: exact forward kinematics warm-started
                   lookup table (2° cells)        from the previous pose
``estimator_dt``   ``nominal``: one update per    ``measured``: every IMU sample, dt from the
                   tick, latest sample, 20 ms     device timestamps
``stop``           ``queued``: I and D wait       ``immediate``: I and D act on reception and
                   behind queued motion           clear the FIFO
``targets``        ``none``: noticed only once    ``workspace``: an unreachable or arm-crossing
                   the platform gets there        M target is refused before any motion
``feedforward``    ``held-rate``: J(R_k) w_k for  ``lookahead``: the chord rate to the next
                   the whole tick; on underflow   queued line, Jacobian at mid-tick; on
                   the last rate keeps moving     underflow hold the pose with zero rate
``step_generator`` ``seed-isr``: drops steps      ``timer``: a timer-compare generator that
                   when a speed is set at the     never drops one
                   wrong moment
``step_watch``     ``none``: the step counts      ``gyro``: with a calibration, the counts
                   are trusted                    watched with the gyro (``#W`` on a loss,
                                                  repaired where observable)
=================  ============================  ============================================

A third ``feedforward``, ``none`` (no rate fed forward: the PID alone), is neither firmware's:
it is there for a sweep of the controller (``variants.with_control``).

Each method takes the firmware (``device.firmware.Firmware``) it acts for.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl import protocol as P
from spmctl.errors import ConfigError, KinematicsError
from spmctl.estimation.loststeps import LostStepDetector
from spmctl.rotations import compose_quat_scalar, normalize_quat_scalar
from spmctl.rotations.fast import (
    quat_from_rotvec_scalar,
    quat_of,
    rotation_from_quat_scalar,
    rotvec_from_quat_scalar,
    yaw_from_quat_scalar,
)
from spmctl.units import TICK_S

__all__ = ["POLICIES", "policy"]


# ------------------------------------------------------------------ yaw source
@dataclass(frozen=True)
class TableYaw:
    """The seed's yaw: bilinear interpolation in the yaw lookup table over actuators 1, 2."""

    name = "table"
    needs_table = True

    def yaw(self, fw, theta) -> float | None:
        yaw = fw.table.interpolate(theta)
        return None if not math.isfinite(yaw) else float(yaw)


@dataclass(frozen=True)
class ForwardKinematicsYaw:
    """Ours: the yaw of the exact forward pose, Newton warm-started from the previous one."""

    name = "fpk"
    needs_table = False

    def yaw(self, fw, theta) -> float | None:
        try:  # the pose as its quaternion's floats: only its yaw is needed here
            pose = fw.spm.fpk_quat(theta, fw._pose_guess)
        except KinematicsError:
            return None
        fw._pose_guess = pose
        return yaw_from_quat_scalar(pose)


# ------------------------------------------------------------------ estimator feed
@dataclass(frozen=True)
class LatestSampleFeed:
    """The seed: one filter update per tick with the latest IMU sample, dt = 20 ms."""

    name = "nominal"
    dt_nominal = TICK_S

    def update(self, fw, t_now: float, imu, theta) -> bool:
        if len(imu.t_device):
            fw._last_imu = (imu.gyro[-1], imu.accel[-1])
        yaw = fw._yaw_from_actuators(theta)
        if yaw is None:
            return False
        g, a = fw._last_imu
        fw.estimate = fw.estimator.update(t_now, g, a, yaw)
        return True


@dataclass(frozen=True)
class EverySampleFeed:
    """Ours: every IMU sample with its own timestamp; the yaw of the last sample from the
    actuator angles at that instant (the firmware knows the step rates it set); the estimate
    carried from the last sample to the tick with that sample's rate."""

    name = "measured"
    dt_nominal = None

    def update(self, fw, t_now: float, imu, theta) -> bool:
        t, gyro, accel = imu.t_device, imu.gyro, imu.accel
        if not len(t):
            return fw._yaw_from_actuators(theta) is not None
        counts_at = getattr(fw.hw, "step_counts_at", None)
        est, m = fw.estimator, None
        times = t.tolist()  # the same floats as float(t[k])
        # the samples as rows of plain floats: the filter takes them without an array each
        g_rows, a_rows = gyro.tolist(), accel.tolist()
        last = len(times) - 1
        for k, tk in enumerate(times):
            yaw = None
            if k == last:
                yaw = fw._yaw_from_actuators(fw._angles_at(tk, t_now))
                if yaw is None:
                    break
            if fw._last_t is not None and tk <= fw._last_t:
                continue
            m = est.feed(tk, g_rows[k], a_rows[k], yaw)
            fw._last_t = tk
        if yaw is None and len(t):
            if m is not None:
                fw.estimate = est.rotation_of(m)
            return False
        fw._last_imu = (gyro[-1], accel[-1])
        # the filter's estimate is at the last sample: carry it to the tick
        lag = t_now - times[-1]
        if lag > 0.0 and counts_at is not None:
            # a host plans slots ahead of the samples: carry the estimate over the lag by the
            # motion the kinematics give for the steps scheduled in between
            then = fw._pose_guess
            if fw._yaw_from_actuators(theta) is None:
                if m is not None:
                    fw.estimate = est.rotation_of(m)
                return False
            x, y, z, w = then  # pose_guess * then^-1 * estimate, on plain floats
            carry = compose_quat_scalar(fw._pose_guess, (-x, -y, -z, w))
            # the last sample's estimate as its Rotation would hold it (none built for it)
            q_est = quat_of(fw.estimate) if m is None else est.quat_of(m)
            fw.estimate = rotation_from_quat_scalar(compose_quat_scalar(
                carry, q_est, normalize=False))
            return True
        if m is not None:  # the estimate of the last sample taken (a Rotation built once)
            fw.estimate = est.rotation_of(m)
        if lag > 0.0:
            bias = getattr(fw.estimator, "bias", fw.gyro_bias)
            fw.estimate = fw.estimate * Rotation.from_rotvec((gyro[-1] - bias) * lag)
        return True


# ------------------------------------------------------------------ stop
@dataclass(frozen=True)
class QueuedStop:
    """The seed: I and D wait their turn in the FIFO like every other command."""

    name = "queued"

    def on_reception(self, cmd) -> bool:
        return False


@dataclass(frozen=True)
class ImmediateStop:
    """Ours: I and D act when they arrive and clear the FIFO."""

    name = "immediate"

    def on_reception(self, cmd) -> bool:
        return isinstance(cmd, (P.EnterIdle, P.DisableMotors))


# ------------------------------------------------------------------ targets
@dataclass(frozen=True)
class NoTargetCheck:
    """The seed: a target is taken as it comes."""

    name = "none"

    def ok(self, fw, rot: Rotation) -> bool:
        return True


@dataclass(frozen=True)
class WorkspaceCheck:
    """Ours: a target the mechanism cannot reach, or that crosses two arms, is refused."""

    name = "workspace"

    def ok(self, fw, rot: Rotation) -> bool:
        return fw._target_ok(rot)


# ------------------------------------------------------------------ feedforward
@dataclass(frozen=True)
class HeldRate:
    """The seed: this line's pose and rate for the whole tick (a left Riemann sum); with no
    line this tick the last reference and its rate stay (the platform keeps moving)."""

    name = "held-rate"

    def reference(self, fw, got_line: bool, pose: bool = True) -> tuple[Rotation, object]:
        return fw.ref_rot, fw.ref_omega


@dataclass(frozen=True)
class Lookahead:
    """Ours: the chord rate that carries this tick's pose to the next queued line's, with the
    Jacobian at mid-tick; with no line this tick, the last pose held with zero rate. With
    ``pose`` False (a caller that reads only the rate: the closed loop) the pose returned is
    the line's own."""

    name = "lookahead"

    def reference(self, fw, got_line: bool, pose: bool = True) -> tuple[Rotation, object]:
        if not got_line:
            fw.ref_omega = np.zeros(3)
            return fw.ref_rot, fw.ref_omega
        rot_ff, omega_ff = fw.ref_rot, fw.ref_omega
        nxt = fw._next_reference()
        if nxt is not None:
            # (nxt * ref^-1), its rotation vector, and (half-chord * ref) on plain floats:
            # the Rotation products' quaternions, one Rotation built per tick
            q_ref = quat_of(fw.ref_rot)
            q_inv = (-q_ref[0], -q_ref[1], -q_ref[2], q_ref[3])
            chord = rotvec_from_quat_scalar(normalize_quat_scalar(
                compose_quat_scalar(quat_of(nxt), q_inv, normalize=False)))
            wx, wy, wz = chord[0] / TICK_S, chord[1] / TICK_S, chord[2] / TICK_S
            omega_ff = np.array([wx, wy, wz])
            if pose:  # the mid-tick pose only where it is used (the open loop's Jacobian)
                h = 0.5 * TICK_S
                half = quat_from_rotvec_scalar(h * wx, h * wy, h * wz)
                rot_ff = rotation_from_quat_scalar(compose_quat_scalar(half, q_ref,
                                                                       normalize=False))
        return rot_ff, omega_ff


@dataclass(frozen=True)
class NoFeedforward:
    """Neither firmware's default, for a sweep of the controller: no rate fed forward, the
    closed loop is the PID on the pose error alone (the open loop then holds still)."""

    name = "none"

    def reference(self, fw, got_line: bool, pose: bool = True) -> tuple[Rotation, object]:
        return fw.ref_rot, np.zeros(3)


# ------------------------------------------------------------------ step generator
@dataclass(frozen=True)
class TimerSteps:
    """Ours: a timer-compare step generator (never drops a step)."""

    name = "timer"
    faulty = False


@dataclass(frozen=True)
class SeedIsrSteps:
    """The seed's interrupt-driven generator, which drops steps when a new speed is set at the
    wrong moment (switches the twin's fault model on)."""

    name = "seed-isr"
    faulty = True


# ------------------------------------------------------------------ step watch
@dataclass(frozen=True)
class TrustedCounts:
    """The seed: the step counts are the actuator angles; a lost step goes unnoticed."""

    name = "none"

    def detector(self, fw, cal) -> LostStepDetector | None:
        return None


@dataclass(frozen=True)
class GyroWatch:
    """Ours: with a calibration, the counts' kinematic increments are compared with the gyro
    (``spmctl.estimation.loststeps``) on the calibrated model (the nominal model of a
    0.5°-tolerance build disagrees with the gyro by up to ~19 microsteps around trajectory
    corners, which the watch cannot tell from a loss)."""

    name = "gyro"

    def detector(self, fw, cal) -> LostStepDetector | None:
        # on the quaternions the model's rotations hold: no Rotation built or read a tick
        return LostStepDetector(cal.model_quat, cal.jacobian_rows, fw.step_angle,
                                quaternions=True)


POLICIES: dict[str, dict[str, object]] = {
    kind: {p.name: p for p in impls}
    for kind, impls in {
        "yaw_source": (TableYaw(), ForwardKinematicsYaw()),
        "estimator_dt": (LatestSampleFeed(), EverySampleFeed()),
        "stop": (QueuedStop(), ImmediateStop()),
        "targets": (NoTargetCheck(), WorkspaceCheck()),
        "feedforward": (HeldRate(), Lookahead(), NoFeedforward()),
        "step_generator": (SeedIsrSteps(), TimerSteps()),
        "step_watch": (TrustedCounts(), GyroWatch()),
    }.items()
}
"""Every policy by kind and name."""


def policy(kind: str, name: str):
    """The policy object of this kind and name; ConfigError naming the choices otherwise."""
    try:
        choices = POLICIES[kind]
    except KeyError:
        raise ConfigError(f"unknown firmware policy kind {kind!r}; choose one of "
                          f"{', '.join(POLICIES)}") from None
    try:
        return choices[name]
    except (KeyError, TypeError):
        raise ConfigError(f"{kind} must be one of {', '.join(choices)}, got {name!r}") from None
