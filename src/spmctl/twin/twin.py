"""The digital twin: steppers, the built mechanism, IMU, MCU clock and motion capture behind
``HardwareInterface``.

Time is processed in chunks: between speed updates the commands are constant, so the stepper
motion over a chunk is computed in closed form (``StepperBank.run``), and the true pose is
solved (batch, warm-started forward kinematics of the *built* geometry) only where something
needs it: the truth record at ``physics_rate_hz``, IMU samples, mocap frames and the speed
updates. One code path serves a chunk of one control tick (a closed-loop device) and a chunk of
a whole open-loop schedule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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
from spmctl.twin.settings import TwinSettings, preset
from spmctl.twin.stepper import StepEvent, StepperBank

__all__ = ["DigitalTwin", "Recording", "TruthRecord", "UpdateRecord"]


@dataclass(frozen=True)
class TruthRecord:
    """The twin's truth at ``physics_rate_hz``: t_true, t_device (N,) s; rotation (N);
    theta (N, 3) true actuator angles (rad, nominal convention); counts (N, 3) int64 firmware
    step counts; rotor (N, 3) rotor positions (microsteps from count 0)."""

    t_true: np.ndarray
    t_device: np.ndarray
    rotation: Rotation
    theta: np.ndarray
    counts: np.ndarray
    rotor: np.ndarray


@dataclass(frozen=True)
class UpdateRecord:
    """Each speed update: t_device, t_true (K,) s; commanded (K, 3) and produced (K, 3) rates
    (microsteps / device s); rotation (K): the true pose at the update; counts (K, 3)."""

    t_device: np.ndarray
    t_true: np.ndarray
    commanded: np.ndarray
    produced: np.ndarray
    rotation: Rotation
    counts: np.ndarray


@dataclass(frozen=True)
class Recording:
    """Everything the twin recorded: truth, updates, IMU samples, mocap frames, step events."""

    truth: TruthRecord
    updates: UpdateRecord
    imu: ImuSamples
    mocap: MocapFrames
    events: tuple[StepEvent, ...]


def _rot(quat_xyzw: np.ndarray) -> Rotation:
    return Rotation.from_quat(np.asarray(quat_xyzw).reshape(-1, 4))


class DigitalTwin(LabView):
    """The twin of one built device.

    Parameters
    ----------
    settings: ``TwinSettings`` or a preset name.
    seed: seeds every random draw (the build's tolerances, the IMU part, noise, the race).
    start: "home" (level, with the yaw that the power-up actuator positions give, as after the
        firmware's homing), "power_up" (actuators where the build left them: nominal origin plus
        the zero offsets), or a Rotation (the true pose at count 0).
    record: keep the truth record and everything measured (``recording()``).
    """

    def __init__(self, settings: TwinSettings | str = "realistic", seed: int = 0,
                 start: str | Rotation = "home", record: bool = True):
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
        self._t = 0.0
        self._mcu_cache = (math.nan, 0.0)
        self._pose_m = self.mechanism.fpk_matrices(self._theta0[None])[0]
        """The pose at ``_t`` (None until asked for: ``_end_pose``), of angles ``_end_theta``."""
        self._end_theta = self._theta0
        # the predictor's anchor: the latest solved pose (9 floats) and its time
        self._anchor_t, self._anchor_f = 0.0, self._pose_m.ravel().tolist()
        self._pending: np.ndarray | None = None
        self._omega_base = (0.0, 0.0, 0.0)  # base-frame rate of the last chunk (rad/s, floats)
        # a control tick solves only the poses the device senses (IMU samples); the others (truth,
        # updates, mocap) wait here as (kind, angles, times, predictor, extra) and are solved in
        # one batch (``_solve_deferred``) when read, from the same predicted starts, to the
        # same tolerance
        self._deferred: list[tuple[str, np.ndarray, np.ndarray, tuple, tuple]] = []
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
        if record:
            self._append_truth(np.array([0.0]), np.array([0.0]), self._pose_m[None],
                               self._theta0[None], np.zeros((1, 3), np.int64), np.zeros((1, 3)))

    # ------------------------------------------------------------------ firmware side
    def enable_motors(self) -> None:
        st = self.steppers
        if not st.enabled:
            st.enabled = True
            st.rate[:] = 0.0
            st.halted[:] = True
            st.stalled[:] = False

    def disable_motors(self) -> None:
        st = self.steppers
        st.enabled = False
        st.rate[:] = 0.0
        st.halted[:] = True
        st.stalled[:] = False
        st.rotor_rate[:] = 0.0  # unpowered: the rotor stops on its detent, no pull-out to model
        self._pending = None

    @property
    def motors_enabled(self) -> bool:
        return self.steppers.enabled

    def set_speeds(self, steps_per_s) -> None:
        s = np.asarray(steps_per_s, dtype=float)
        if s.shape != (3,) or not np.isfinite(s).all():
            raise ValueError(f"speeds must be 3 finite numbers (microsteps/s), got {s!r}")
        self._pending = s.copy()

    def step_counts(self) -> np.ndarray:
        return np.floor(self.steppers.phase + 0.5).astype(np.int64)

    def read_imu(self) -> ImuSamples:
        out = ImuSamples.concatenate(self._imu_fifo)
        self._imu_fifo = []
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
        out = self._cat_frames(self._mocap_fifo)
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
            self._chunk(np.array([d_now]), self._pending[None], d_now)
            self._pending = None
        self._chunk(np.maximum(t, d_now), s, max(float(until_device_s), d_now))

    def _run_pending(self, d_end: float) -> None:
        d_now = self.mcu_time_s()
        if self._pending is not None:
            upd, spd = np.array([d_now]), self._pending[None]
            self._pending = None
        else:
            upd, spd = np.empty(0), np.empty((0, 3))
        self._chunk(upd, spd, d_end)

    # ------------------------------------------------------------------ the chunk
    def _chunk(self, updates: np.ndarray, speeds: np.ndarray, d_end: float) -> None:
        s = self.settings
        t0 = self._t
        d0 = self.mcu_time_s()
        d_end = max(d_end, d0)
        t_end = float(self.clock.true_from_device(d_end))
        if len(updates) == 0 and d_end == d0:
            return
        motion = self.steppers.run(d0, updates, speeds, d_end, self.clock)

        # sample times (true) that need the pose
        f = s.physics_rate_hz
        if self._record:
            k_hi = int(math.floor(t_end * f + 1e-9))
            phys_r = range(self._phys_k, k_hi + 1)
            self._phys_k = max(self._phys_k, k_hi + 1)
        else:
            phys_r = range(0)
        per = self.imu.period_s
        k_imu_hi = int(math.floor((t_end - self._imu_t0) / per + 1e-12))
        imu_r = range(self._imu_k, k_imu_hi + 1)
        self._imu_k = max(self._imu_k, k_imu_hi + 1)
        rate = s.mocap.rate_hz
        k_mo_hi = int(math.floor(self.mocap_clock.clock_from_true(t_end) * rate + 1e-9))
        mo_k = np.arange(self._mocap_k, k_mo_hi + 1)
        self._mocap_k = max(self._mocap_k, k_mo_hi + 1)
        n_upd = len(updates) if self._record else 0
        if len(phys_r) + len(imu_r) + len(mo_k) + n_upd < 32:
            # a control tick's few times on floats (the same formulas), then one array
            t_i, mc = self._imu_t0, self.mocap_clock
            if n_upd == 1:
                upd_l = [self.clock.true_from_device(float(updates[0]))]
            else:
                upd_l = self.clock.true_from_device(updates).tolist() if n_upd else []
            all_t = np.array([k / f for k in phys_r] + [t_i + k * per for k in imu_r]
                             + [mc.true_from_clock(k / rate) for k in mo_k.tolist()] + upd_l
                             + [t_end])
            i0 = 0
            parts = []
            for n in (len(phys_r), len(imu_r), len(mo_k), n_upd):
                parts.append(all_t[i0:i0 + n])
                i0 += n
            phys_t, imu_t, mo_t, upd_t = parts
        else:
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
            pred, rows = self._tick_poses(uniq, theta, sl["imu"])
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
        # mocap
        if len(mo_t):
            if deferred:
                im = sl["mo"]
                self._deferred.append(("mo", theta[im], uniq[im], pred, (mo_k, mo_t)))
            else:
                self._mocap_todo.append((mo_k, mo_t, mats[sl["mo"]]))
        if self._record:
            counts = np.floor(phase + 0.5).astype(np.int64)
            ip = sl["phys"]
            if len(phys_t):
                if deferred:
                    self._deferred.append(("rot", theta[ip], uniq[ip], pred, ()))
                self._append_truth(phys_t, td[ip], None if deferred else mats[ip], theta[ip],
                                   counts[ip], rotor[ip])
            iu = sl["upd"]
            if len(upd_t):
                r = self._rec
                r["u_td"].append(np.asarray(updates, dtype=float))
                r["u_t"].append(upd_t)
                r["u_cmd"].append(np.asarray(speeds, dtype=float))
                r["u_eff"].append(self.steppers.produced)
                if deferred:
                    self._deferred.append(("u_rot", theta[iu], uniq[iu], pred, ()))
                else:
                    self._mats["u_rot"].append(mats[iu])
                r["u_counts"].append(counts[iu])

    def _tick_poses(self, uniq: np.ndarray, theta: np.ndarray, imu: slice
                    ) -> tuple[tuple, list | None]:
        """A control tick's poses. The predictor: the anchor A rotated by the Cayley map of
        (t - t_anchor) omega (a rotation; only a start), cay(s w) A = A + ka (s W A + s W W A
        / 2), ka = s / (1 + s^2 |w|^2 / 4), as (t_anchor, A, W A, W W A, |w|^2 / 4) (floats);
        and the IMU samples' poses (9 floats each) solved on floats from it (None where one
        does not converge: the caller solves the chunk as a batch)."""
        a = self._anchor_f
        t_a = self._anchor_t
        ox, oy, oz = self._omega_base
        a0, a1, a2, a3, a4, a5, a6, a7, a8 = a
        w1 = (oy * a6 - oz * a3, oy * a7 - oz * a4, oy * a8 - oz * a5,
              oz * a0 - ox * a6, oz * a1 - ox * a7, oz * a2 - ox * a8,
              ox * a3 - oy * a0, ox * a4 - oy * a1, ox * a5 - oy * a2)
        b0, b1, b2, b3, b4, b5, b6, b7, b8 = w1
        w2 = (oy * b6 - oz * b3, oy * b7 - oz * b4, oy * b8 - oz * b5,
              oz * b0 - ox * b6, oz * b1 - ox * b7, oz * b2 - ox * b8,
              ox * b3 - oy * b0, ox * b4 - oy * b1, ox * b5 - oy * b2)
        q = 0.25 * (ox * ox + oy * oy + oz * oz)
        pred = (t_a, a, w1, w2, q)
        solve = self.mechanism.newton_floats
        rows = []
        t_new = t_a
        for t_new, th in zip(uniq[imu].tolist(), theta[imu].tolist()):
            sd = t_new - t_a
            ka = sd / (1.0 + q * sd * sd)
            kb = 0.5 * ka * sd
            m = solve(th, [x + ka * y + kb * z for x, y, z in zip(a, w1, w2)])
            if m is None:
                return pred, None
            rows.append(m)
        if rows:
            # the last sample is the new anchor; omega: the small-angle log of M A^T since
            m = rows[-1]
            span = t_new - t_a
            if span > 0:
                h = 0.5 / span
                self._omega_base = (
                    h * ((m[6] * a3 + m[7] * a4 + m[8] * a5) - (m[3] * a6 + m[4] * a7 + m[5] * a8)),
                    h * ((m[0] * a6 + m[1] * a7 + m[2] * a8) - (m[6] * a0 + m[7] * a1 + m[8] * a2)),
                    h * ((m[3] * a0 + m[4] * a1 + m[5] * a2) - (m[0] * a3 + m[1] * a4 + m[2] * a5)))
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
            w2 = wm @ w1
            sd = uniq - t0
            ka = sd / (1.0 + (0.25 * (ox * ox + oy * oy + oz * oz)) * sd * sd)
            guess = pose + ka[:, None, None] * w1 + (0.5 * ka * sd)[:, None, None] * w2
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
                self._end_theta[None], guess=np.reshape(self._anchor_f, (3, 3)))[0]
        return self._pose_m

    def _solve_deferred(self) -> None:
        """The poses a control tick left (``_deferred``), in one batch, to their records."""
        todo = self._deferred
        if not todo:
            return
        self._deferred = []
        # the predicted starts (``_tick_poses``), all at once
        counts = [len(x[1]) for x in todo]
        each = np.array([(x[3][0], x[3][4]) for x in todo])
        t_a, q = (np.repeat(each[:, k], counts) for k in (0, 1))
        sd = np.concatenate([x[2] for x in todo]) - t_a
        ka = sd / (1.0 + q * sd * sd)
        start = np.repeat(np.array([x[3][1:4] for x in todo]), counts, axis=0)  # (N, 3, 9)
        guess = start[:, 0] + ka[:, None] * start[:, 1] + (0.5 * ka * sd)[:, None] * start[:, 2]
        try:
            mats = self.mechanism.solve_from(np.concatenate([x[1] for x in todo]),
                                             guess.reshape(-1, 3, 3))
        except KinematicsError as exc:
            raise KinematicsError(f"the actuators were driven out of the built mechanism's "
                                  f"workspace before t = {self._t:.4f} s: {exc}") from None
        i = 0
        for kind, th, _, _, extra in todo:
            part = mats[i:i + len(th)]
            i += len(th)
            if kind == "mo":
                self._mocap_todo.append((extra[0], extra[1], part))
            else:
                self._mats[kind].append(part)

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

    @staticmethod
    def _cat_frames(parts: list[MocapFrames]) -> MocapFrames:
        if not parts:
            return MocapFrames(np.empty(0, np.int64), np.empty(0), np.empty(0), (),
                               np.empty((0, 0, 3)))
        return MocapFrames(np.concatenate([p.frame for p in parts]),
                           np.concatenate([p.t_mocap for p in parts]),
                           np.concatenate([p.t_true for p in parts]), parts[0].names,
                           np.concatenate([p.position for p in parts]))

    # ------------------------------------------------------------------ recording
    def recording(self) -> Recording:
        """Everything recorded so far (raises if the twin was built with ``record=False``)."""
        if not self._record:
            raise RuntimeError("this twin was built with record=False")
        self._observe_mocap()  # and the deferred poses
        r = self._rec
        for key, mats in self._mats.items():
            if mats:
                r[key].append(quat_xyzw_from_matrix(np.concatenate(mats)))
                mats.clear()
        cat = lambda key, shape: (np.concatenate(r[key]) if r[key]  # noqa: E731
                                  else np.empty(shape))
        truth = TruthRecord(cat("t", (0,)), cat("td", (0,)), _rot(cat("rot", (0, 4))),
                            cat("theta", (0, 3)), cat("counts", (0, 3)).astype(np.int64),
                            cat("rotor", (0, 3)))
        updates = UpdateRecord(cat("u_td", (0,)), cat("u_t", (0,)), cat("u_cmd", (0, 3)),
                               cat("u_eff", (0, 3)), _rot(cat("u_rot", (0, 4))),
                               cat("u_counts", (0, 3)).astype(np.int64))
        return Recording(truth, updates, ImuSamples.concatenate(r["imu"]),
                         self._cat_frames(r["mocap"]), tuple(self.steppers.events))
