"""The device firmware's logic in Python: state machine, command handling, 50 Hz control.

The firmware sees only its hardware (``spmctl.hardware.HardwareInterface``: motors, step counts,
IMU, its own clock) and the serial bytes the host sends. ``receive(data)`` takes bytes from the host,
``tick()`` runs one control period (call it every 20 ms of *device* time), ``take_output()``
returns the bytes it wrote to the host. Everything it prints goes through ``spmctl.protocol``.

States (the seed's numbers): IDLE 0, HOME 1, POSITION 2, OPEN_LOOP 3, CLOSED_LOOP 4, TEST 5.
Safety: a malformed or invalid command never moves the platform; a pose outside the workspace
(no forward solution, or two neighbouring arms closer than 25°) disables the motors, goes IDLE
and prints ``#E8 position commands must have less than a 40 degree slope`` (the seed variant:
its own line, "Platform Out of Bounds! Ensure that position commands have less than a 40 degree
slope.").
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
import numpy as np
from scipy.spatial.transform import Rotation

from spmctl import protocol as P
from spmctl.control import (
    DEVICE_LIMITS,
    ActuatorLimits,
    ClosedLoopController,
    OpenLoopController,
    SetpointController,
)
from spmctl.device.fifo import CommandFifo
from spmctl.device.variants import FirmwareVariant
from spmctl.errors import KinematicsError
from spmctl.estimation import make_estimator
from spmctl.estimation.loststeps import LostStepDetector
from spmctl.estimation.mekf import Mekf
from spmctl.kinematics.lookup import YawTable, build_yaw_table
from spmctl.kinematics.spm import CoaxialSPM
from spmctl.rotations import rotation_from_ypr, ypr_from_rotation
from spmctl.rotations.fast import (omega_from_ypr_rate_scalar, quat_from_ypr_scalar, quat_of,
                                   rotation_from_quat_scalar, ypr_floats)
from spmctl.hardware import HardwareInterface
from spmctl.units import STANDARD_GRAVITY, TICK_S

__all__ = ["Firmware", "TICK_S", "MIN_ARM_GAP", "cached_yaw_table"]

MIN_ARM_GAP = math.radians(25.0)
"""Closest two neighbouring actuator arms may come (rad), the seed's safety rule."""
_TURN, _THIRD_TURN = 2.0 * np.pi, 2.0 * np.pi / 3.0

HOME_SETTLE_S = 0.5
HOME_BIAS_SAMPLES = 200
HOME_FILTER_UPDATES = 50
TEST_MOTOR_STEPS_PER_S = 200.0
TEST_MOTOR_S = 0.5
# the states a tick compares with, read once (an enum member's lookup costs ~0.4 us a time)
_HOME, _POSITION, _OPEN, _CLOSED, _TEST = (P.DeviceState[n] for n in (
    "HOME", "POSITION", "OPEN_LOOP", "CLOSED_LOOP", "TEST"))


def _pose_of_ypr(ypr) -> Rotation:
    """``rotation_from_ypr`` of one yaw-pitch-roll (rad) on plain floats (a line's pose)."""
    return rotation_from_quat_scalar(quat_from_ypr_scalar(*ypr_floats(ypr)))


@lru_cache(maxsize=4)
def cached_yaw_table(geometry: tuple[float, float, float], step_deg: float = 2.0) -> YawTable:
    """The firmware's yaw table, built once per process and geometry (it takes a few s)."""
    return build_yaw_table(CoaxialSPM(*geometry), step_deg)


@dataclass
class _Homing:
    phase: str = "settle"
    until: float = 0.0
    gyro_sum: np.ndarray = None  # type: ignore[assignment]
    samples: int = 0
    updates: int = 0


class Firmware:
    """One device's firmware: feed it host bytes, tick it at 50 Hz, read what it prints."""

    def __init__(self, hw: HardwareInterface, variant: FirmwareVariant,
                 spm: CoaxialSPM | None = None, limits: ActuatorLimits = DEVICE_LIMITS,
                 yaw_table: YawTable | None = None, calibration=None):
        self.hw = hw
        self.clock = hw.mcu_time_s
        """Reads the MCU clock (s) outside a tick; an emulator may interpolate it."""
        self.variant = variant
        self.spm = spm or CoaxialSPM.device()
        self.limits = limits
        self.step_angle = limits.step_angle
        self.table = yaw_table
        if variant.yaw.needs_table and self.table is None:
            self.table = cached_yaw_table(self.spm.link_angles)
        self.state = P.DeviceState.IDLE
        self.motors_on = False
        self.fifo = CommandFifo()
        self._peeked = (None, None, None)  # the line _next_reference saw: (line, cmd, its pose)
        self.splitter = P.LineSplitter(strip_flow_control=False)
        self.out = bytearray()
        self.count_offset = np.zeros(3, dtype=np.int64)
        self.speeds = np.zeros(3)  # steps/s currently set
        self.telemetry_period = 0
        self.ticks = 0
        self.setpoint = SetpointController(self.spm, limits=limits)
        self.open_loop = OpenLoopController(self.spm, limits=limits)
        self.closed_loop = ClosedLoopController(self.spm, variant.pid, limits=limits)
        self.target: Rotation = Rotation.identity()
        self.position_reported = True
        self.ref_rot: Rotation | None = None
        self.ref_omega = np.zeros(3)
        self.homing: _Homing | None = None
        self.test_until = 0.0
        self.gyro_bias = np.zeros(3)
        self.estimator = None
        self.estimate: Rotation = Rotation.identity()
        self._pose_guess = [0.0, 0.0, 0.0, 1.0]  # the last forward pose's quaternion (x, y, z, w)
        self._last_imu = (np.zeros(3), np.array([0.0, 0.0, STANDARD_GRAVITY]))
        self._last_t = None
        self.out_of_bounds_events = 0
        self.out_of_bounds_reason = ""
        self.calibration = calibration
        if calibration is not None:
            # the calibrated model also gives the Jacobian the controllers feed forward through
            self.setpoint = SetpointController(calibration, limits=limits)
            self.open_loop = OpenLoopController(calibration, limits=limits)
            self.closed_loop = ClosedLoopController(calibration, variant.pid, limits=limits)
        """A ``spmctl.calibration.Calibration`` (or None): once homed, the pose
        estimate is the calibrated model of the actuator angles (the build's true geometry and
        the homing offsets, identified against motion capture), not the IMU's."""
        self.homed = False
        self.detector: LostStepDetector | None = None
        """Watches the counts with the gyro once homed (the variant's ``step_watch``)."""
        self.lost_step_events: list = []
        self._makeup = np.zeros(3)  # microsteps still to step after a repaired loss
        self.estimation_log: list[tuple] = []
        """With a calibration: per IMU sample (t_device, accel innovation (3), accel status,
        pose innovation (3) (NaN except on a tick's last sample), pose NIS, pose status)."""
        self.log_estimation = True
        """Whether that log is kept (the fused filter serves it alone; a sweep turns it off)."""
        self._reset_estimator(Rotation.identity())

    # ------------------------------------------------------------------ host I/O
    def print(self, reply: P.Reply) -> None:
        self.out += P.encode_reply(reply)

    def take_output(self) -> bytes:
        data = bytes(self.out)
        self.out.clear()
        return data

    def receive(self, data: bytes) -> None:
        """Bytes from the host: split into lines, answer immediate ones, queue the rest."""
        for event in self.splitter.feed(data):
            cmd = P.command_from_event(event)
            if cmd is None:
                continue
            if isinstance(cmd, P.ErrorReply):
                self.print(cmd)
                continue
            if isinstance(cmd, P.ClockQuery):
                self.print(P.ClockReply(cmd.tag, int(self.clock() * 1e6)))
                continue
            if self.variant.stopping.on_reception(cmd):
                _, flow = self.fifo.clear()
                self.out += flow
                self.execute(cmd)
                continue
            result = self.fifo.push(event.data, cmd)  # its parse travels with the line
            self.out += result.flow
            if result.error is not None:
                self.print(result.error)

    # ------------------------------------------------------------------ kinematics helpers
    def actuator_angles(self) -> np.ndarray:
        """Actuator angles (rad) the firmware believes in: origin + counts since homing."""
        return np.array(self._angles_of(np.asarray(self.hw.step_counts(), dtype=np.int64)))

    def _angles_of(self, counts: np.ndarray) -> list[float]:
        """origin + (counts - count_offset) * step_angle (rad), on floats (numpy's cost)."""
        o, step = self.spm.actuator_origin, self.step_angle
        (c0, c1, c2), (f0, f1, f2) = counts.tolist(), self.count_offset.tolist()
        return [o + (c0 - f0) * step, o + (c1 - f1) * step, o + (c2 - f2) * step]

    @staticmethod
    def arm_gaps(theta: np.ndarray) -> np.ndarray:
        return (2.0 * np.pi / 3.0 + theta - np.roll(theta, -1)) % (2.0 * np.pi)

    @classmethod
    def arms_clear(cls, theta: np.ndarray) -> bool:
        """True when every pair of neighbouring arms is at least ``MIN_ARM_GAP`` apart. The
        three gaps of uncrossed arms sum to 2π; arms that crossed make one gap negative, which
        the modulo turns into a gap near 2π, so the sum then reads 4π."""
        a, b, c = theta.tolist() if isinstance(theta, np.ndarray) else theta
        # arm_gaps on plain floats (the same operations; numpy's per-call cost dominates at 3)
        g0, g1, g2 = (_THIRD_TURN + a - b) % _TURN, (_THIRD_TURN + b - c) % _TURN, \
            (_THIRD_TURN + c - a) % _TURN
        return min(g0, g1, g2) >= MIN_ARM_GAP and abs(g0 + g1 + g2 - _TURN) < 1e-6

    def _yaw_from_actuators(self, theta: np.ndarray) -> float | None:
        """Yaw (rad) from actuator angles, or None when there is no pose."""
        if not self.arms_clear(theta):
            return None
        return self.variant.yaw.yaw(self, theta)

    def _target_ok(self, rot: Rotation) -> bool:
        theta = self.spm.ipk_if_reachable(rot, reference=self.actuator_angles())
        return theta is not None and self.arms_clear(theta)

    # ------------------------------------------------------------------ estimation
    def _reset_estimator(self, rot: Rotation) -> None:
        v = self.variant
        settings = dict(v.estimator_settings)
        if v.estimator == "seed-ekf":
            settings.setdefault("dt_nominal", v.feed.dt_nominal)
            settings["gyro_bias"] = tuple(self.gyro_bias)
        else:
            settings["initial_bias"] = tuple(self.gyro_bias)
            if v.lever_arm_body_m is not None:
                settings["lever_arm_m"] = tuple(v.lever_arm_body_m)
        self.estimator = make_estimator(v.estimator, **settings)
        self.estimator.reset(rot)
        self.estimate = rot
        self._pose_guess = quat_of(rot)

    def _estimate(self, t_now: float) -> bool:
        """Update the attitude estimate; False when the platform left the workspace."""
        imu = self.hw.read_imu()
        return self.variant.feed.update(self, t_now, imu, self.actuator_angles())

    # ------------------------------------------------------------------ motors
    def set_rates(self, rates: np.ndarray) -> None:
        """Actuator rates (rad/s) -> step rates, whole vector scaled to the limit."""
        # on plain floats (numpy's per-call cost dominates at 3, its reductions ~15 us each)
        step = self.step_angle
        s0, s1, s2 = (r / step for r in np.asarray(rates, dtype=float).tolist())
        m0, m1, m2 = self._makeup.tolist()
        if m0 or m1 or m2:
            # a repaired loss: step the rotor back to where the counts say, at up to a fifth of
            # the speed limit on top of the loop's own rates (the loop alone takes ~1 s; half
            # the limit made the rotor pull out of synchronism on top of a fast trajectory)
            cap = 0.2 * self.limits.max_step_rate * TICK_S
            e0, e1, e2 = (min(max(m, -cap), cap) for m in (m0, m1, m2))
            self._makeup = np.array([m0 - e0, m1 - e1, m2 - e2])
            s0, s1, s2 = s0 + e0 / TICK_S, s1 + e1 / TICK_S, s2 + e2 / TICK_S
        peak = max(abs(s0), abs(s1), abs(s2))
        lim = self.limits.max_step_rate
        if peak > lim:
            s0, s1, s2 = (x * (lim / peak) for x in (s0, s1, s2))
        steps = np.array([s0, s1, s2])
        self.speeds = steps
        self.hw.set_speeds(steps if self.motors_on else np.zeros(3))

    def halt(self) -> None:
        self.speeds = np.zeros(3)
        self.hw.set_speeds(self.speeds)

    def out_of_bounds(self, reason: str = "") -> None:
        self.out_of_bounds_events += 1
        self.out_of_bounds_reason = reason
        self.halt()
        self.motors_on = False
        self.hw.disable_motors()
        self.state = P.DeviceState.IDLE
        self.homing = None
        if self.variant.seed_text:  # the seed's own words, no error code
            self.print(P.TextLine(P.SEED_OUT_OF_BOUNDS_TEXT))
        else:
            self.print(P.out_of_bounds_error())

    def drive_fault(self, message: str) -> None:
        """The step drive stopped by itself (the board firmware's safety): IDLE, motors off."""
        self.speeds = np.zeros(3)
        self.motors_on = False
        self.state = P.DeviceState.IDLE
        self.homing = None
        self.print(P.ErrorReply.make(P.ErrorCode.DRIVE_FAULT, message))

    # ------------------------------------------------------------------ commands
    def execute(self, cmd: P.Command) -> None:
        err = P.check_state(cmd, self.state)
        if err is not None:
            self.print(err)
            return
        s = P.DeviceState
        if isinstance(cmd, P.MoveTrajectory):  # first: the command of nearly every tick
            _, peeked, rot = self._peeked
            if cmd is not peeked:
                rot = _pose_of_ypr(cmd.ypr)
            if not self.variant.target_check.ok(self, rot):
                self.out_of_bounds("trajectory pose outside the workspace")
                return
            self.ref_rot = rot
            self.ref_omega = np.array(omega_from_ypr_rate_scalar(ypr_floats(cmd.ypr),
                                                                 ypr_floats(cmd.ypr_rate)))
        elif isinstance(cmd, P.EnableMotors):
            self.motors_on = True
            self.hw.enable_motors()
        elif isinstance(cmd, P.DisableMotors):
            self.halt()
            self._makeup[:] = 0.0
            self.motors_on = False
            self.hw.disable_motors()
            if self.state == s.HOME:  # homing cannot finish unpowered: give it up
                self.state = s.IDLE
                self.homing = None
        elif isinstance(cmd, P.Home):
            self.halt()
            self.detector = None
            self._makeup[:] = 0.0
            self.state = s.HOME
            self.homing = _Homing(phase="settle", until=self.hw.mcu_time_s() + HOME_SETTLE_S,
                                  gyro_sum=np.zeros(3))
        elif isinstance(cmd, P.EnterPosition):
            self.state = s.POSITION
            self.target = self.estimate
            self.position_reported = True
            self.setpoint.reset()
        elif isinstance(cmd, (P.EnterClosedLoop, P.EnterOpenLoop)):
            self.state = s.CLOSED_LOOP if isinstance(cmd, P.EnterClosedLoop) else s.OPEN_LOOP
            self.closed_loop.reset()
            self.open_loop.reset()
            self.ref_rot, self.ref_omega = None, np.zeros(3)
        elif isinstance(cmd, P.EnterTest):
            self.halt()
            self.state = s.TEST
        elif isinstance(cmd, P.EnterIdle):
            self.halt()
            self.state = s.IDLE
            self.homing = None
        elif isinstance(cmd, P.MovePosition):
            rot = rotation_from_ypr(cmd.ypr)
            if not self.variant.target_check.ok(self, rot):
                self.out_of_bounds("position target outside the workspace")
                return
            self.target = rot
            self.position_reported = False
            self.setpoint.reset()
        elif isinstance(cmd, P.TelemetryRequest):
            if cmd.period_ticks is None:
                self._telemetry()
            else:
                self.telemetry_period = cmd.period_ticks
        elif isinstance(cmd, P.TestMotor):
            speeds = np.zeros(3)
            speeds[cmd.motor] = TEST_MOTOR_STEPS_PER_S
            self.speeds = speeds
            self.hw.set_speeds(speeds if self.motors_on else np.zeros(3))
            self.test_until = self.hw.mcu_time_s() + TEST_MOTOR_S
        elif isinstance(cmd, P.PrintAccel):
            self.print(P.AccelReading(tuple(self._last_imu[1])))
        elif isinstance(cmd, P.PrintGyro):
            self.print(P.GyroReading(tuple(self._last_imu[0] - self.gyro_bias)))
        elif isinstance(cmd, P.PrintEstimate):
            x, y, z, w = self.estimate.as_quat()
            self.print(P.EstimateReading((w, x, y, z)))
        elif isinstance(cmd, (P.PrintTable, P.PrintTableAt)):
            self._print_table(cmd)

    def _print_table(self, cmd) -> None:
        table = self.table or cached_yaw_table(self.spm.link_angles)
        if isinstance(cmd, P.PrintTableAt):
            i, j = cmd.i, cmd.j
            if i >= table.n or j >= table.n:
                self.print(P.ErrorReply.make(P.ErrorCode.OUT_OF_RANGE,
                                             f"table index ({i}, {j}) outside {table.n}x{table.n}"))
                return
        else:
            theta = self.actuator_angles()
            c = table.origin - theta[0]
            i = int(np.floor(((theta[1] + c - table.start) % (2 * np.pi)) / table.step)) % table.n
            j = int(np.floor(((theta[2] + c - table.start) % (2 * np.pi)) / table.step)) % table.n
        value = table.yaw[i, j]
        self.print(P.TableValue(i, j, float(value) if math.isfinite(value) else None))

    def _telemetry(self) -> None:
        # counts since homing on plain ints; the quaternion as held (quat_of ~1 µs, as_quat ~5)
        (c0, c1, c2), (f0, f1, f2) = (np.asarray(self.hw.step_counts(), dtype=np.int64).tolist(),
                                      self.count_offset.tolist())  # unpacked: no zip, no listcomp
        self.print(P.Telemetry.from_quat(int(self.hw.mcu_time_s() * 1e6), self.state, quat_of(
            self.estimate), [c0 - f0, c1 - f1, c2 - f2], self.fifo.size_bytes))

    # ------------------------------------------------------------------ the 50 Hz loop
    def tick(self) -> None:
        """One control period: take one command, estimate, control, report."""
        t_now = self.hw.mcu_time_s()
        self.ticks += 1
        popped = self.fifo.pop()
        self.out += popped.flow
        got_line = False
        if popped.line is not None:
            cmd = popped.command  # parsed on reception
            if cmd is None:  # a line queued without its parse
                cmd = P.parse_command(popped.line)
            if isinstance(cmd, P.ErrorReply):
                self.print(cmd)
            else:
                got_line = isinstance(cmd, P.MoveTrajectory)
                self.execute(cmd)
        moving = self.state in (_HOME, _POSITION, _OPEN, _CLOSED)
        if self.homing is not None and self.homing.phase in ("settle", "bias"):
            # homing measures the gyro bias at rest, before the filter runs
            self._home_step(t_now)
        else:
            if self.calibration is not None and self.homed and self.state != _HOME:
                # the calibrated model of the actuator angles is the pose; the filter rests
                # (homing restarts it) and its samples are only taken off the sensor
                ok = self._calibrated_estimate(t_now)
            else:
                ok = self._estimate(t_now)
            if not ok and moving and self.motors_on:
                self.out_of_bounds("no pose for the actuator angles (or arms too close)")
            elif self.state == _HOME:
                self._home_step(t_now)
            elif self.state == _POSITION:
                self._position_step()
            elif self.state in (_OPEN, _CLOSED):
                self._trajectory_step(got_line)
            elif self.state == _TEST and t_now >= self.test_until:
                self.halt()
        if self.telemetry_period and self.ticks % self.telemetry_period == 0:
            self._telemetry()

    def _home_step(self, t_now: float) -> None:
        h = self.homing
        if h.phase == "settle":
            self.halt()
            self.hw.read_imu()  # discard samples taken while moving
            if t_now >= h.until:
                h.phase = "bias"
            return
        if h.phase == "bias":
            self.halt()
            imu = self.hw.read_imu()
            t, gyro, accel = imu.t_device, imu.gyro, imu.accel
            take = min(len(t), HOME_BIAS_SAMPLES - h.samples)
            h.gyro_sum += gyro[:take].sum(axis=0)
            h.samples += take
            if take:
                self._last_imu = (gyro[take - 1], accel[take - 1])
            if h.samples >= HOME_BIAS_SAMPLES:
                self.gyro_bias = h.gyro_sum / h.samples
                # the filter restarts level with the yaw the actuators say
                yaw = self._yaw_from_actuators(self.actuator_angles())
                self._reset_estimator(Rotation.from_euler("z", yaw or 0.0))
                self._last_t = None
                h.phase = "converge"
            return
        if h.phase == "converge":
            # the filter runs at rest (one update per tick for the seed, every IMU sample for
            # ours) before the platform is driven home
            self.halt()
            h.updates += 1
            if h.updates >= HOME_FILTER_UPDATES:
                h.phase = "drive"
                self.setpoint.reset()
            return
        # drive to yaw-pitch-roll 0
        rates = self.setpoint.update(Rotation.identity(), self.estimate)
        if self.setpoint.arrived:
            self.halt()
            counts = np.asarray(self.hw.step_counts(), dtype=np.int64)
            self.count_offset = counts.copy()
            self._pose_guess = [0.0, 0.0, 0.0, 1.0]
            ypr = ypr_from_rotation(self.estimate)
            self._reset_estimator_keep(rotation_from_ypr([0.0, ypr[1], ypr[2]]))
            self.print(P.Finished())
            self.state = P.DeviceState.IDLE
            self.homing = None
            self.homed = True
            self._start_watch()
            return
        self.set_rates(rates)

    def _reset_estimator_keep(self, rot: Rotation) -> None:
        """After the actuator counts are reset the yaw measurement jumps by design: restart the
        estimate at the new yaw, keeping pitch and roll."""
        self.estimator.reset(rot)
        self.estimate = rot

    def _start_watch(self) -> None:
        """Once homed, with a calibration: the fused filter restarted at the calibrated pose
        and the variant's step watch (``policies``: ``gyro``, the lost-step watch on the
        calibrated model)."""
        cal = self.calibration
        if cal is None:
            return
        try:
            rot = cal.model(self.actuator_angles())
        except (KinematicsError, ValueError):
            rot = self.estimate
        self._reset_estimator_keep(rot)
        self._last_t = None
        self.detector = self.variant.watch.detector(self, cal)

    def _angles_at(self, t: float, t_now: float) -> np.ndarray:
        """Actuator angles (rad) at device time ``t``: from the step schedule where the
        hardware knows it (a host planning slots), else carried back from now at the rates
        in force."""
        counts_at = getattr(self.hw, "step_counts_at", None)
        if counts_at is not None:
            return np.array(self._angles_of(np.asarray(counts_at(t))))
        return self.actuator_angles() - self.speeds * self.step_angle * (t_now - t)

    def _watch_steps(self, imu, t_now: float) -> None:
        """Feed the detector; a concluded loss is reported (#W) and, where observable,
        repaired in the count offset."""
        if self.detector is None or not len(imu):
            return
        theta = self._angles_at(float(imu.t_device[-1]), t_now)
        try:
            ev = self.detector.update(imu.t_device, imu.gyro, theta, self.gyro_bias)
        except (KinematicsError, ValueError):
            self.detector.reset()
            return
        if ev is None:
            return
        if not ev.repaired and ev.misfit > self.detector.settings.max_misfit:
            return  # no single actuator's loss explains it: not lost steps (kept in .events)
        self.lost_step_events.append(ev)
        if ev.repaired:
            self.count_offset[ev.actuator] -= ev.microsteps
            self._makeup[ev.actuator] -= ev.microsteps
        self.print(P.LostSteps(max(0, int(round(ev.t * 1e6))), ev.actuator, ev.microsteps,
                               int(ev.repaired)))

    def _calibrated_estimate(self, t_now: float) -> bool:
        """The pose from the calibrated model of the actuator angles (after the lost-step
        watch); beside it the filter fuses gyro, accelerometer and that pose at every IMU
        sample, its innovations logged. False when the model has no pose."""
        imu = self.hw.read_imu()
        repaired = len(self.lost_step_events)
        self._watch_steps(imu, t_now)
        theta = self.actuator_angles()
        try:
            if len(imu):
                self._last_imu = (imu.gyro[-1], imu.accel[-1])
                det = self.detector
                pose = det.last_pose if det is not None and det.last_pose is not None and \
                    repaired == len(self.lost_step_events) else None
                self._fuse(imu, t_now, pose)
            # warm-started from the last tick's (a host plans its slots ~4 ticks ahead of the
            # samples: the tick before is closer than the pose at the last sample)
            self.estimate = self.calibration.model(theta, guess=self.estimate)
        except (KinematicsError, ValueError):
            return False
        return True

    def _fuse(self, imu, t_now: float, pose: list | None) -> None:
        """The filter over the tick's samples, the pose at the last (``pose``'s quaternion,
        else the model's at the angles then) fused there, each sample's innovations logged."""
        est = self.estimator
        if not (self.log_estimation and isinstance(est, Mekf)):  # only ours fuses a pose
            return
        n = len(imu)
        gyro, accel, log = imu.gyro.tolist(), imu.accel.tolist(), self.estimation_log
        for k, t in enumerate(imu.t_device.tolist()):
            if self._last_t is not None and t <= self._last_t:
                continue
            est.feed(t, gyro[k], accel[k])  # rows of plain floats: no array per sample
            self._last_t = t
            if k == n - 1:
                est.feed_pose_quat(pose if pose is not None else quat_of(self.calibration.model(
                    self._angles_at(t, t_now), guess=self.estimate)))
            log.append((t, *est.last.log_fields()))

    def _position_step(self) -> None:
        rates = self.setpoint.update(self.target, self.estimate)
        if self.setpoint.arrived:
            if not self.position_reported:
                self.print(P.Finished())
                self.position_reported = True
        self.set_rates(rates)

    def _trajectory_step(self, got_line: bool) -> None:
        if self.ref_rot is None:
            self.halt()
            return
        rot_ff, omega_ff = self.variant.reference.reference(self, got_line, self.state == _OPEN)
        if self.state == _OPEN:
            rates = self.open_loop.update(rot_ff, omega_ff)
        else:
            rates = self.closed_loop.update(self.ref_rot, omega_ff, self.estimate, TICK_S)
        self.set_rates(rates)

    def _next_reference(self) -> Rotation | None:
        """The pose of the next queued trajectory line, if the next command is one."""
        entry = self.fifo.peek_entry()
        if entry is None:
            return None
        line, cmd = entry
        if line is not self._peeked[0]:
            if cmd is None:  # a line queued without its parse
                cmd = P.parse_command(line)
            rot = _pose_of_ypr(cmd.ypr) if isinstance(cmd, P.MoveTrajectory) else None
            self._peeked = (line, cmd, rot)
        return self._peeked[2]
