"""The digital twin: steppers, the built mechanism, IMU, MCU clock and motion capture behind
``HardwareInterface``.

Time is processed in chunks: between speed updates the commands are constant, so the stepper
motion over a chunk is computed in closed form (``StepperBank.run``), and the true pose is
solved (batch, warm-started forward kinematics of the *built* geometry) only where something
needs it: the truth record at ``physics_rate_hz``, IMU samples, mocap frames and the speed
updates. A control tick's chunk (a closed-loop device) runs on plain floats and computes only
what the device senses; its records wait (``records.TickLog``) and are computed in one batch
when read. The array path serves the rest (a whole open-loop schedule).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.errors import KinematicsError
from spmctl.hardware import ImuSamples
from spmctl.kinematics.spm import CoaxialSPM
from spmctl.twin.clock import LinearClock, McuClock
from spmctl.twin.lab import LabView
from spmctl.twin.imu import ImuModel
from spmctl.kinematics.general import TrueMechanism
from spmctl.rotations import quat_xyzw_from_matrix
from spmctl.twin.mocap import MocapFrames, MocapModel
from spmctl.twin.predictor import cayley_starts, omega_since, predictor
from spmctl.twin.records import Recording, TickLog, assemble, cat_frames
from spmctl.twin.settings import TwinSettings, preset
from spmctl.twin.stepper import StepperBank, TickMotion

__all__ = ["DigitalTwin", "Recording"]


class DigitalTwin(LabView):
    """The twin of one built device.

    Parameters
    ----------
    settings: ``TwinSettings`` or a preset name.
    seed: seeds every random draw (the build's tolerances, the IMU part, noise, the race).
    start: "home" (level, with the yaw that the power-up actuator positions give, as after the
        firmware's homing), "power_up" (actuators where the build left them: nominal origin plus
        the zero offsets), or a Rotation (the true pose at count 0).
    record: keep what is recorded (``recording()``).
    truth: with ``record``, keep the truth record at ``physics_rate_hz`` and the speed updates
        as well (default); False keeps only what is measured (IMU samples, mocap frames, step
        events): the poses of the truth and of the updates are then never solved (a sweep's
        session reads neither). What the twin does and measures is the same.
    """

    def __init__(self, settings: TwinSettings | str = "realistic", seed: int = 0,
                 start: str | Rotation = "home", record: bool = True, truth: bool = True):
        if isinstance(settings, str):
            settings = preset(settings)
        if not isinstance(settings, TwinSettings):
            raise TypeError(f"settings must be TwinSettings or a preset name, got "
                            f"{type(settings).__name__}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        self.settings = s = settings
        self.seed = int(seed)
        ss = np.random.SeedSequence(self.seed).spawn(5)
        rng_mech, rng_imu, rng_mocap, rng_gen, rng_phase = (np.random.default_rng(x) for x in ss)
        ms = s.mechanism
        self.nominal = CoaxialSPM.from_degrees(ms.alpha1_deg, ms.alpha2_deg, ms.beta_deg)
        """The nominal model (what controllers know)."""
        self.mechanism = TrueMechanism.perturbed(
            self.nominal, rng_mech, math.radians(ms.link_angle_sigma_deg),
            math.radians(ms.joint_azimuth_sigma_deg), math.radians(ms.zero_offset_sigma_deg))
        """The built mechanism (truth)."""
        self.clock = McuClock(s.clock)
        self.steppers = StepperBank(s.stepper, s.generator, rng_gen)
        self.imu = ImuModel(s.imu, s.gravity, rng_imu)
        self.mocap = MocapModel(s.mocap, rng_mocap)
        self.mocap_clock = LinearClock(s.mocap.clock_error_ppm, s.mocap.start_offset_s)
        self._rad_per_step = s.stepper.rad_per_step
        self._record = record
        self._truth = record and truth  # the truth and update records (and their poses)

        origin = self.nominal.actuator_origin
        power_up = origin + self.mechanism.zero_offset
        if isinstance(start, Rotation):
            if start.single is False:
                raise ValueError("start must be a single Rotation")
            theta0 = self.mechanism.ipk(start, reference=np.full(3, origin))
        elif start == "power_up":
            theta0 = power_up
        elif start == "home":
            yaw = self.mechanism.fpk(power_up).as_euler("ZYX")[0]
            theta0 = self.mechanism.ipk(Rotation.from_euler("z", yaw),
                                        reference=np.full(3, origin))
        else:
            raise ValueError(f"start must be 'home', 'power_up' or a Rotation, got {start!r}")
        self._theta0 = np.asarray(theta0, dtype=float)
        self._theta0_f = self._theta0.tolist()
        self._t = 0.0
        self._mcu_cache = (math.nan, 0.0)
        self._pose_m = self.mechanism.fpk_matrices(self._theta0[None])[0]
        """The pose at ``_t`` (None until asked for: ``_end_pose``), of angles ``_end_theta``."""
        self._end_theta = self._theta0
        # the predictor's anchor: the latest solved pose (9 floats) and its time
        self._anchor_t, self._anchor_f = 0.0, self._pose_m.ravel().tolist()
        self._pending: list[float] | None = None  # the speeds set (3 floats)
        self._omega_base = (0.0, 0.0, 0.0)  # base-frame rate of the last chunk (rad/s, floats)
        # a control tick solves only the poses the device senses (IMU samples); the others (truth,
        # updates, mocap) wait here in blocks (``_solve_deferred``) and are solved in one batch
        # when read, from the same predicted starts, to the same tolerance
        self._deferred: list[tuple] = []
        self._ticks = TickLog()  # the control ticks whose records wait (``_flush_ticks``)
        # IMU: samples at t0 + k * period on the sensor's own oscillator
        self._imu_t0 = float(rng_phase.random()) * self.imu.period_s
        self._imu_k = 0
        self._imu_prev_f = self._pose_m.ravel().tolist()  # the last sample's pose (9 floats)
        self._imu_prev_omega = [0.0, 0.0, 0.0]
        # mocap: frames when the mocap clock reads whole multiples of 1 / rate
        self._mocap_k = int(math.ceil(self.mocap_clock.clock_from_true(0.0) * s.mocap.rate_hz))
        self._mocap_first = self._mocap_k
        self._phys_k = 1
        self._imu_fifo: list[ImuSamples] = []
        self._mocap_fifo: list[MocapFrames] = []
        # frames whose poses are solved but not yet seen (``_observe_mocap``): nobody reads them
        # during a tick, and the model's draws do not depend on how the frames are grouped
        self._mocap_todo: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self._rec: dict[str, list] = {k: [] for k in (
            "t", "td", "rot", "theta", "counts", "rotor", "u_td", "u_t", "u_cmd", "u_eff",
            "u_rot", "u_counts", "imu", "mocap")}
        # poses are kept as matrices and turned into quaternions in one batch when the
        # recording is read (the same bits as per chunk: the conversion is row by row)
        self._mats: dict[str, list] = {"rot": [], "u_rot": []}
        if self._truth:
            self._append_truth(np.array([0.0]), np.array([0.0]), self._pose_m[None],
                               self._theta0[None], np.zeros((1, 3), np.int64), np.zeros((1, 3)))

    # ------------------------------------------------------------------ firmware side
    def enable_motors(self) -> None:
        st = self.steppers
        if not st.enabled:
            st.enabled = True
            st.rate, st.halted, st.stalled = [0.0] * 3, [True] * 3, [False] * 3

    def disable_motors(self) -> None:
        st = self.steppers
        st.enabled = False
        st.rate, st.halted, st.stalled = [0.0] * 3, [True] * 3, [False] * 3
        st.rotor_rate = [0.0] * 3  # unpowered: the rotor stops on its detent, no pull-out to model
        self._pending = None

    @property
    def motors_enabled(self) -> bool:
        return self.steppers.enabled

    def set_speeds(self, steps_per_s) -> None:
        v = steps_per_s
        if type(v) is list and len(v) == 3:  # a list of 3 finite floats: no array
            x, y, z = v
            if (type(x) is float and type(y) is float and type(z) is float
                    and math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
                self._pending = [x, y, z]
                return
        s = np.asarray(steps_per_s, dtype=float)
        v = s.tolist() if s.shape == (3,) else None  # 3 floats: checked without numpy's cost
        if v is None or not (math.isfinite(v[0]) and math.isfinite(v[1]) and math.isfinite(v[2])):
            raise ValueError(f"speeds must be 3 finite numbers (microsteps/s), got {s!r}")
        self._pending = v

    def step_counts(self) -> np.ndarray:
        p0, p1, p2 = self.steppers.phase  # floor(phase + 0.5) on floats: ints, no float array
        return np.array((math.floor(p0 + 0.5), math.floor(p1 + 0.5), math.floor(p2 + 0.5)),
                        dtype=np.int64)

    def read_imu(self) -> ImuSamples:
        fifo, self._imu_fifo = self._imu_fifo, []
        if len(fifo) != 1:
            return ImuSamples.concatenate(fifo)
        out = fifo[0]  # a control tick's samples as they are, read-only: the record holds them
        out.t_device.flags.writeable = out.gyro.flags.writeable = False
        out.accel.flags.writeable = out.t_true.flags.writeable = False
        return out

    def mcu_time_s(self) -> float:
        # the firmware and the emulator ask many times per tick: remember the last answer
        if self._mcu_cache[0] != self._t:
            self._mcu_cache = (self._t, float(self.clock.device_from_true(self._t)))
        return self._mcu_cache[1]

    # ------------------------------------------------------------------ lab side
    def true_time_s(self) -> float:
        return self._t

    def true_pose(self) -> Rotation:
        return Rotation.from_quat(quat_xyzw_from_matrix(self._end_pose()))

    def true_actuator_angles(self) -> np.ndarray:
        return self._theta0 + self._rad_per_step * self.steppers.rotor_now()

    def read_mocap(self) -> MocapFrames:
        self._observe_mocap()
        out = cat_frames(self._mocap_fifo)
        self._mocap_fifo = []
        return out

    def inject_fault(self, t_true_s: float, motor: int, microsteps: int,
                     kind: str = "loss", duration_s: float = 0.0) -> None:
        """Lab side: from lab time ``t_true_s``, over ``duration_s`` (s), the rotor of
        ``motor`` moves by ``microsteps`` (signed, rotor minus count) without the count
        changing: a "loss" (the driver missed step pulses) or a "knock" (a torque impulse
        slipped it by whole electrical cycles). The platform moves with the rotor; the event
        is listed in the recording."""
        self.steppers.inject(float(self.clock.device_from_true(t_true_s)), motor, microsteps,
                             kind, duration_s)

    # ------------------------------------------------------------------ time
    def advance(self, dt_true_s: float) -> None:
        if not dt_true_s >= 0 or not math.isfinite(dt_true_s):
            raise ValueError(f"dt_true_s must be a finite time >= 0 s, got {dt_true_s!r}")
        d_end = float(self.clock.device_from_true(self._t + dt_true_s))
        self._run_pending(d_end)

    def advance_to_device_time(self, t_device_s: float) -> None:
        if not math.isfinite(t_device_s):
            raise ValueError(f"t_device_s must be finite, got {t_device_s!r}")
        d_now = self.mcu_time_s()
        self._run_pending(max(float(t_device_s), d_now))

    def apply_speed_schedule(self, t_device, steps_per_s, until_device_s: float) -> None:
        t = np.asarray(t_device, dtype=float).reshape(-1)
        s = np.asarray(steps_per_s, dtype=float)
        if s.shape != (len(t), 3):
            raise ValueError(f"steps_per_s must have shape ({len(t)}, 3), got {s.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(s))):
            raise ValueError("the schedule contains NaN or infinite values")
        d_now = self.mcu_time_s()
        if len(t) and (np.any(np.diff(t) <= 0) or t[0] < d_now - 1e-12):
            raise ValueError("schedule times must increase and not lie in the past "
                             f"(MCU clock now {d_now:.6f} s)")
        if len(t) and until_device_s < t[-1]:
            raise ValueError(f"until_device_s = {until_device_s} s is before the last update")
        if self._pending is not None:
            self._chunk(np.array([d_now]), np.array([self._pending]), d_now)
            self._pending = None
        self._chunk(np.maximum(t, d_now), s, max(float(until_device_s), d_now))

    def _run_pending(self, d_end: float) -> None:
        d_now = self.mcu_time_s()
        spd = self._pending
        self._pending = None
        if self._tick(d_now, d_end, spd):
            return
        if spd is not None:
            self._chunk(np.array([d_now]), np.array([spd]), d_end)
        else:
            self._chunk(np.empty(0), np.empty((0, 3)), d_end)

    # ------------------------------------------------------------------ the chunk
    def _chunk(self, updates: np.ndarray, speeds: np.ndarray, d_end: float) -> None:
        t0 = self._t
        d0 = self.mcu_time_s()
        d_end = max(d_end, d0)
        t_end = float(self.clock.true_from_device(d_end))
        if len(updates) == 0 and d_end == d0:
            return
        motion = self.steppers.run(d0, updates, speeds, d_end, self.clock)
        self._samples(motion, updates, speeds, t0, t_end, self._sample_ranges(t_end))

    def _sample_ranges(self, t_end: float) -> tuple[range, range, range]:
        """The indices of the truth, IMU and mocap samples up to ``t_end`` not yet taken."""
        f = self.settings.physics_rate_hz
        if self._truth:
            k_hi = math.floor(t_end * f + 1e-9)  # an int already
            phys_r = range(self._phys_k, k_hi + 1)
            self._phys_k = max(self._phys_k, k_hi + 1)
        else:
            phys_r = range(0)
        k_imu_hi = math.floor((t_end - self._imu_t0) / self.imu.period_s + 1e-12)
        imu_r = range(self._imu_k, k_imu_hi + 1)
        self._imu_k = max(self._imu_k, k_imu_hi + 1)
        rate = self.settings.mocap.rate_hz
        k_mo_hi = math.floor(self.mocap_clock.clock_from_true(t_end) * rate + 1e-9)
        mo_r = range(self._mocap_k, k_mo_hi + 1)
        self._mocap_k = max(self._mocap_k, k_mo_hi + 1)
        return phys_r, imu_r, mo_r

    def _tick(self, d0: float, d_end: float, sp: list[float] | None) -> bool:
        """A control tick's chunk (the update, if any, now) on plain floats: the steppers
        (``StepperBank.tick``), the IMU samples' times, angles and poses; the truth, update and
        mocap samples wait in ``_ticks`` and are computed in one batch when read
        (``_flush_ticks``), with the same operations. False, with nothing changed, where the
        steppers need ``run``; a chunk of many samples, or whose float solve fails, continues
        on the array path."""
        d_end = max(d_end, d0)
        if sp is None and d_end == d0:
            return True
        motion = self.steppers.tick(d0, sp, d_end, self.clock)
        if motion is None:
            return False
        t0, t_end = self._t, self.clock.true_from_device(d_end)
        ranges = phys_r, imu_r, mo_r = self._sample_ranges(t_end)
        n_upd = 1 if sp is not None and self._truth else 0
        pred = None
        if len(phys_r) + len(imu_r) + len(mo_r) + n_upd < 32 and len(imu_r) <= 8:
            pred = self._tick_imu(motion, imu_r, t_end)
        if pred is None:
            if sp is not None:
                self._samples(motion.motion(), np.array([d0]), np.array([sp]), t0, t_end, ranges)
            else:
                self._samples(motion.motion(), np.empty(0), np.empty((0, 3)), t0, t_end, ranges)
            return True
        upd = (d0, self.clock.true_from_device(d0), sp, motion.rates[1]) if n_upd else None
        self._ticks.add(motion.row(), phys_r, mo_r, upd, pred)
        return True

    def _tick_imu(self, motion: TickMotion, imu_r: range, t_end: float) -> tuple | None:
        """``_tick``'s IMU samples and the state at ``t_end``; returns the predictor, or None
        (nothing changed) where a pose's float solve fails."""
        per, t0 = self.imu.period_s, self._imu_t0
        imu_t = [t0 + k * per for k in imu_r]
        td = self.clock.device_from_true_floats(imu_t + [t_end])
        td_i, td_end = td[:-1], td[-1]
        thetas = motion.angles_at(td, self._theta0_f, self._rad_per_step)
        pred, rows = self._tick_poses(imu_t, thetas[:-1])
        if rows is None:
            return None
        self._pose_m, self._end_theta = None, thetas[-1]
        self._t = t_end
        self._mcu_cache = (t_end, td_end)  # what ``mcu_time_s`` would compute
        if imu_t:
            omega, gyro, accel = self.imu.sample_floats(
                self._imu_prev_f, rows, self._imu_prev_omega, per)
            self._imu_prev_omega = omega[-1]
            self._imu_prev_f = list(rows[-1])
            samples = ImuSamples(np.array(td_i), gyro, accel, np.array(imu_t))
            self._imu_fifo.append(samples)
            if self._record:
                self._rec["imu"].append(samples)
        return pred

    def _samples(self, motion, updates: np.ndarray, speeds: np.ndarray, t0: float,
                 t_end: float, ranges: tuple[range, range, range]) -> None:
        """The array path of a chunk: the samples of ``ranges`` from the steppers' ``motion``."""
        self._flush_ticks()  # the records stay in time order
        s = self.settings
        f, per, rate = s.physics_rate_hz, self.imu.period_s, s.mocap.rate_hz
        phys_r, imu_r, mo_r = ranges
        mo_k = np.arange(mo_r.start, mo_r.stop)
        n_upd = len(updates) if self._truth else 0
        phys_t = np.arange(phys_r.start, phys_r.stop) / f
        imu_t = self._imu_t0 + np.arange(imu_r.start, imu_r.stop) * per
        mo_t = self.mocap_clock.true_from_clock(mo_k / rate)
        if n_upd == 1:  # one update: the float path
            upd_t = np.array([self.clock.true_from_device(float(updates[0]))])
        else:
            upd_t = self.clock.true_from_device(updates) if n_upd else np.empty(0)
        all_t = np.concatenate([phys_t, imu_t, mo_t, upd_t, [t_end]])
        parts = (("phys", phys_t), ("imu", imu_t), ("mo", mo_t), ("upd", upd_t))
        sl, i0 = {}, 0
        if len(all_t) <= 32:
            # a control tick's chunk: the samples as they come, each part a slice (a time
            # twice is solved twice, at no cost: a short solve costs per call, not per pose)
            uniq = all_t
            for name, arr in parts:
                sl[name] = slice(i0, i0 + len(arr))
                i0 += len(arr)
            i_end = len(all_t) - 1
        else:
            # np.unique(all_t, return_inverse=True), without its wrapper's cost
            order = np.argsort(all_t, kind="stable")
            srt = all_t[order]
            first = np.empty(len(srt), dtype=bool)
            first[0] = True
            np.not_equal(srt[1:], srt[:-1], out=first[1:])
            uniq = srt[first]
            inv = np.empty(len(srt), dtype=np.intp)
            inv[order] = np.cumsum(first) - 1
            for name, arr in parts:
                sl[name] = inv[i0:i0 + len(arr)]
                i0 += len(arr)
            i_end = inv[-1]
        td = self.clock.device_from_true(uniq)
        phase, rotor = motion.phase_and_rotor(td)
        theta = self._theta0 + self._rad_per_step * rotor
        pred = rows = None
        if len(uniq) <= 32:
            pred, rows = self._tick_poses(uniq[sl["imu"]].tolist(), theta[sl["imu"]].tolist())
        deferred = rows is not None
        if not deferred:
            self._solve_deferred()  # the records stay in time order
            mats = self._solve_all(uniq, theta, i_end, t0, t_end)
            m_imu = mats[sl["imu"]]
            rows = m_imu.reshape(-1, 9).tolist() if len(imu_t) <= 8 else None
        else:
            self._pose_m, self._end_theta = None, theta[i_end]
        self._t = t_end

        # IMU
        if len(imu_t):
            if len(imu_t) <= 8:  # a control tick's few samples: on floats
                omega, gyro, accel = self.imu.sample_floats(
                    self._imu_prev_f, rows, self._imu_prev_omega, per)
                self._imu_prev_omega = omega[-1]
                self._imu_prev_f = list(rows[-1])
            else:
                if deferred:
                    m_imu = np.array(rows).reshape(-1, 3, 3)
                m_prev = np.concatenate([np.reshape(self._imu_prev_f, (1, 3, 3)), m_imu[:-1]])
                omega, force = self.imu.true_signals(m_prev, m_imu,
                                                     np.array(self._imu_prev_omega), per)
                gyro, accel = self.imu.measure(omega, force)
                self._imu_prev_omega = omega[-1].tolist()
                self._imu_prev_f = m_imu[-1].ravel().tolist()
            samples = ImuSamples(td[sl["imu"]], gyro, accel, imu_t)
            self._imu_fifo.append(samples)
            if self._record:
                self._rec["imu"].append(samples)
        if deferred:  # the poses of the mocap, truth and update samples wait, in that order
            parts = [(sl["mo"], 0)] + ([(sl["phys"], 1), (sl["upd"], 2)] if self._truth else [])
            kinds = np.concatenate([np.full(len(uniq[i]), k, np.int8) for i, k in parts])
            n = len(kinds)
            self._deferred.append((
                np.concatenate([theta[i] for i, _ in parts]),
                np.concatenate([uniq[i] for i, _ in parts]), np.full(n, pred[0]),
                np.full(n, pred[4]), np.broadcast_to(np.array(pred[1:4]), (n, 3, 9)), kinds,
                mo_k, mo_t))
        elif len(mo_t):
            self._mocap_todo.append((mo_k, mo_t, mats[sl["mo"]]))
        if self._truth:
            counts = np.floor(phase + 0.5).astype(np.int64)
            ip = sl["phys"]
            if len(phys_t):
                self._append_truth(phys_t, td[ip], None if deferred else mats[ip], theta[ip],
                                   counts[ip], rotor[ip])
            iu = sl["upd"]
            if len(upd_t):
                r = self._rec
                r["u_td"].append(np.asarray(updates, dtype=float))
                r["u_t"].append(upd_t)
                r["u_cmd"].append(np.asarray(speeds, dtype=float))
                r["u_eff"].append(self.steppers.produced)
                if not deferred:
                    self._mats["u_rot"].append(mats[iu])
                r["u_counts"].append(counts[iu])

    def _tick_poses(self, times: list[float], thetas: list[list[float]]
                    ) -> tuple[tuple, list | None]:
        """A control tick's poses at the IMU samples' ``times`` (true s) and actuator angles,
        solved on floats from the predictor (``twin.predictor``: the anchor carried forward by
        the last rate): returns the predictor (t_anchor, A, W A, W W A, |w|^2 / 4) and the poses
        (9 floats each; None where one does not converge: the caller solves a batch)."""
        pred = t_a, a, w1, w2, q = predictor(self._anchor_t, self._anchor_f, self._omega_base)
        a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
        b0, b1, b2, b3, b4, b5, b6, b7, b8 = w1
        solve = self.mechanism.newton_floats
        rows, t_new = [], t_a
        c0, c1, c2, c3, c4, c5, c6, c7, c8 = w2
        for t_new, th in zip(times, thetas):
            sd = t_new - t_a
            ka = sd / (1.0 + q * sd * sd)
            kb = 0.5 * ka * sd
            m = solve(th, (a0 + ka * b0 + kb * c0, a1 + ka * b1 + kb * c1, a2 + ka * b2 + kb * c2,
                           a3 + ka * b3 + kb * c3, a4 + ka * b4 + kb * c4, a5 + ka * b5 + kb * c5,
                           a6 + ka * b6 + kb * c6, a7 + ka * b7 + kb * c7, a8 + ka * b8 + kb * c8))
            if m is None:
                return pred, None
            rows.append(m)
        if rows:
            # the last sample is the new anchor; omega: the rate since the old one
            m = rows[-1]
            span = t_new - t_a
            if span > 0:
                self._omega_base = omega_since(m, a, span)
            self._anchor_t, self._anchor_f = t_new, m
        return pred, rows

    def _solve_all(self, uniq: np.ndarray, theta: np.ndarray, i_end, t0: float,
                   t_end: float) -> np.ndarray:
        """Every pose of a chunk in one batch (a long chunk, or a tick whose float solve
        failed), from the pose at ``t0``; it becomes the anchor."""
        pose = self._end_pose()
        guess = pose
        ox, oy, oz = self._omega_base
        if len(uniq) <= 32 and (ox or oy or oz):  # the predictor of ``_tick_poses``, from t0
            wm = np.array([[0.0, -oz, oy], [oz, 0.0, -ox], [-oy, ox, 0.0]])
            w1 = wm @ pose
            guess = cayley_starts(uniq - t0, 0.25 * (ox * ox + oy * oy + oz * oz),
                                  pose.ravel(), w1.ravel(), (wm @ w1).ravel()).reshape(-1, 3, 3)
        try:
            mats = self.mechanism.fpk_matrices(theta, guess=guess)
        except KinematicsError as exc:
            raise KinematicsError(
                f"the actuators were driven out of the built mechanism's workspace between "
                f"t = {t0:.4f} s and {t_end:.4f} s (lab time): {exc}") from None
        span = t_end - t0
        if span > 0:
            r = (mats[i_end] @ pose.T).ravel().tolist()
            # small-angle log: only a predictor
            h = 0.5 / span
            self._omega_base = (h * (r[7] - r[5]), h * (r[2] - r[6]), h * (r[3] - r[1]))
        self._pose_m, self._end_theta = mats[i_end], theta[i_end]
        self._anchor_t, self._anchor_f = t_end, self._pose_m.ravel().tolist()
        return mats

    def _end_pose(self) -> np.ndarray:
        """The pose at ``_t`` (solved when first asked for after a control tick)."""
        if self._pose_m is None:
            self._pose_m = self.mechanism.fpk_matrices(
                np.array([self._end_theta], dtype=float),
                guess=np.reshape(self._anchor_f, (3, 3)))[0]
        return self._pose_m

    def _flush_ticks(self) -> None:
        """The records of the control ticks in ``_ticks``, in one batch (``TickLog.flush``);
        their poses join ``_deferred``."""
        out = self._ticks.flush(self.clock, self.mocap_clock, self.settings, self._theta0,
                                self._rad_per_step)
        if out is None:
            return
        truth, upd, block = out
        if truth is not None:
            self._append_truth(*truth[:2], None, *truth[2:])
        if upd is not None:
            for key, x in zip(("u_td", "u_t", "u_cmd", "u_eff", "u_counts"), upd):
                self._rec[key].append(x)
        self._deferred.append(block)

    def _solve_deferred(self) -> None:
        """The poses the control ticks left (``_deferred``: blocks of angles, times, the
        predictor's anchor time, |w|^2 / 4 and (A, W A, W W A) per pose, kinds 0 mocap, 1 truth,
        2 update, and the mocap frames), in one batch, to their records."""
        self._flush_ticks()
        todo = self._deferred
        if not todo:
            return
        self._deferred = []
        theta, times, t_a, q, start, kinds = (  # one block (a session read at its end) as it is
            np.concatenate([x[i] for x in todo]) if len(todo) > 1 else todo[0][i]
            for i in range(6))
        # the predicted starts (``_tick_poses``), all at once
        guess = cayley_starts(times - t_a, q, start[:, 0], start[:, 1], start[:, 2])
        try:
            mats = self.mechanism.solve_from(theta, guess.reshape(-1, 3, 3))
        except KinematicsError as exc:
            raise KinematicsError(f"the actuators were driven out of the built mechanism's "
                                  f"workspace before t = {self._t:.4f} s: {exc}") from None
        mo = kinds == 0
        if mo.any():
            self._mocap_todo.append((np.concatenate([x[6] for x in todo]),
                                     np.concatenate([x[7] for x in todo]), mats[mo]))
        for code, key in ((1, "rot"), (2, "u_rot")):
            sel = kinds == code
            if sel.any():
                self._mats[key].append(mats[sel])

    def _observe_mocap(self) -> None:
        """The frames of ``_mocap_todo`` through the mocap model, in one batch."""
        self._solve_deferred()
        todo = self._mocap_todo
        if not todo:
            return
        mo_k = np.concatenate([x[0] for x in todo])
        mo_t = np.concatenate([x[1] for x in todo])
        pos = self.mocap.observe(np.concatenate([x[2] for x in todo]))
        self._mocap_todo = []
        frames = MocapFrames(mo_k - self._mocap_first + 1, mo_k / self.settings.mocap.rate_hz,
                             mo_t, self.mocap.names, pos)
        self._mocap_fifo.append(frames)
        if self._record:
            self._rec["mocap"].append(frames)

    def _append_truth(self, t, td, mats, theta, counts, rotor) -> None:
        r = self._rec
        r["t"].append(np.asarray(t, dtype=float))
        r["td"].append(np.asarray(td, dtype=float))
        if mats is not None:
            self._mats["rot"].append(mats)
        r["theta"].append(theta)
        r["counts"].append(counts)
        r["rotor"].append(rotor)

    # ------------------------------------------------------------------ recording
    def recording(self) -> Recording:
        """Everything recorded so far (raises if the twin was built with ``record=False``;
        without the truth record and the updates if it was built with ``truth=False``)."""
        if not self._record:
            raise RuntimeError("this twin was built with record=False")
        self._observe_mocap()  # and the deferred poses
        return assemble(self._rec, self._mats, tuple(self.steppers.events), self._truth)
