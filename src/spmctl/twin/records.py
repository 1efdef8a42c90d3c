"""The twin's records (``Recording``: truth, updates, IMU samples, mocap frames, events),
their assembly when read, and the control ticks whose records wait (``TickLog``): what the twin's firmware never reads (the truth at
``physics_rate_hz``, the speed updates, the mocap frames) is computed for many ticks in one
batch when the recording is read, with the operations a tick's own chunk would use, element by
element (the same bits): the device times, the steppers' phase and rotor (``TickMotion``), the
actuator angles and counts; their poses then wait as one block of ``DigitalTwin._deferred``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.hardware import ImuSamples
from spmctl.rotations import quat_xyzw_from_matrix
from spmctl.twin.clock import LinearClock, McuClock
from spmctl.twin.mocap import MocapFrames
from spmctl.twin.settings import TwinSettings
from spmctl.twin.stepper import StepEvent, rows_phase_and_rotor

__all__ = ["Recording", "TickLog", "TruthRecord", "UpdateRecord", "assemble", "cat_frames"]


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
    """Everything the twin recorded: truth, updates, IMU samples, mocap frames, step events.

    A twin built with ``truth=False`` records only what is measured: its ``truth`` and
    ``updates`` raise (``has_truth`` is False)."""

    truth_record: TruthRecord | None
    update_record: UpdateRecord | None
    imu: ImuSamples
    mocap: MocapFrames
    events: tuple[StepEvent, ...]

    @property
    def has_truth(self) -> bool:
        """Whether the truth record and the updates were kept."""
        return self.truth_record is not None

    @property
    def truth(self) -> TruthRecord:
        """The truth at ``physics_rate_hz`` (RuntimeError if it was not kept)."""
        if self.truth_record is None:
            raise RuntimeError(_NO_TRUTH.format("truth record (truth.csv)"))
        return self.truth_record

    @property
    def updates(self) -> UpdateRecord:
        """The speed updates (RuntimeError if they were not kept)."""
        if self.update_record is None:
            raise RuntimeError(_NO_TRUTH.format("speed updates (steps.csv)"))
        return self.update_record


_NO_TRUTH = ("this recording has no {}: its twin was built with truth=False, which keeps only "
             "what is measured (IMU samples, mocap frames, step events)")


def _rot(quat_xyzw: np.ndarray) -> Rotation:
    return Rotation.from_quat(np.asarray(quat_xyzw).reshape(-1, 4))


def cat_frames(parts: list[MocapFrames]) -> MocapFrames:
    """Mocap frames in order, as one."""
    if not parts:
        return MocapFrames(np.empty(0, np.int64), np.empty(0), np.empty(0), (),
                           np.empty((0, 0, 3)))
    return MocapFrames(np.concatenate([p.frame for p in parts]),
                       np.concatenate([p.t_mocap for p in parts]),
                       np.concatenate([p.t_true for p in parts]), parts[0].names,
                       np.concatenate([p.position for p in parts]))


def assemble(rec: dict[str, list], mats: dict[str, list], events: tuple,
             truth: bool = True) -> Recording:
    """The ``Recording`` of the twin's record lists (``rec``: arrays per chunk, by field) and
    of its solved poses (``mats``: matrices per chunk for "rot" and "u_rot", turned into
    quaternions here in one batch, row by row: the same bits as per chunk; emptied);
    ``truth``: whether the truth and update records were kept."""
    r = rec
    for key, ms in mats.items():
        if ms:
            r[key].append(quat_xyzw_from_matrix(np.concatenate(ms)))
            ms.clear()
    imu, mocap = ImuSamples.concatenate(r["imu"]), cat_frames(r["mocap"])
    if not truth:
        return Recording(None, None, imu, mocap, events)
    cat = lambda key, shape: (np.concatenate(r[key]) if r[key]  # noqa: E731
                              else np.empty(shape))
    tr = TruthRecord(cat("t", (0,)), cat("td", (0,)), _rot(cat("rot", (0, 4))),
                        cat("theta", (0, 3)), cat("counts", (0, 3)).astype(np.int64),
                        cat("rotor", (0, 3)))
    updates = UpdateRecord(cat("u_td", (0,)), cat("u_t", (0,)), cat("u_cmd", (0, 3)),
                           cat("u_eff", (0, 3)), _rot(cat("u_rot", (0, 4))),
                           cat("u_counts", (0, 3)).astype(np.int64))
    return Recording(tr, updates, imu, mocap, events)


def _ks(ranges: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The indices of (T, 2) half-open ranges, concatenated, and the range of each."""
    n = ranges[:, 1] - ranges[:, 0]
    which = np.repeat(np.arange(len(n)), n)
    return ranges[which, 0] + (np.arange(len(which)) - (np.cumsum(n) - n)[which]), which


class TickLog:
    """Per tick: its motion (``TickMotion.row``), the truth and mocap sample indices it took,
    its update (device and true time, commanded and produced rates; or None) and the pose
    predictor of ``DigitalTwin._tick_poses`` (t_anchor, A, W A, W W A, |w|^2 / 4)."""

    def __init__(self):
        self._rows: list[tuple] = []
        self._ranges: list[tuple[int, int, int, int]] = []
        self._upd: list[tuple] = []
        self._upd_tick: list[int] = []
        self._pred: list[tuple] = []

    def add(self, row: tuple, phys: range, mocap: range, upd: tuple | None,
            pred: tuple) -> None:
        if upd is not None:
            self._upd_tick.append(len(self._rows))
            self._upd.append(upd)
        self._rows.append(row)
        t_a, a, w1, w2, q = pred
        self._pred.append((t_a, q, *a, *w1, *w2))  # flat: one array of them costs little
        self._ranges.append((phys.start, phys.start + len(phys), mocap.start,
                             mocap.start + len(mocap)))

    def flush(self, clock: McuClock, mocap_clock: LinearClock, settings: TwinSettings,
              theta0: np.ndarray, rad_per_step: float):
        """The waiting ticks' records, and the log emptied: None if there were none, else
        (truth (t, t_device, theta, counts, rotor) or None, updates (t_device, t_true,
        commanded, produced, counts) or None, the poses' block of ``DigitalTwin._deferred``:
        mocap, truth and update samples tick by tick, in that order)."""
        if not self._rows:
            return None
        rows = np.array(self._rows, dtype=float)  # (T, 17); a dtype given: no type discovery
        ranges = np.array(self._ranges, dtype=np.int64)
        upd, upd_tick = self._upd, np.array(self._upd_tick, dtype=np.intp)
        pred = np.array(self._pred, dtype=float)  # (T, 29): t_anchor, |w|^2 / 4, A, W A, W W A
        self.__init__()
        # the samples kind by kind (each in time order): mocap, truth, updates
        mo_k, mo_tick = _ks(ranges[:, 2:4])
        ph_k, ph_tick = _ks(ranges[:, 0:2])
        mo_t = mocap_clock.true_from_clock(mo_k / settings.mocap.rate_hz)
        ph_t = ph_k / settings.physics_rate_hz
        up_t = np.array([u[1] for u in upd], dtype=float)
        times = np.concatenate([mo_t, ph_t, up_t])
        tick = np.concatenate([mo_tick, ph_tick, upd_tick])
        n_mo, n_ph = len(mo_t), len(ph_t)
        kinds = np.repeat(np.array([0, 1, 2], np.int8), [n_mo, n_ph, len(up_t)])
        td = clock.device_from_true(times)
        phase, rotor = rows_phase_and_rotor(rows, td, tick)
        theta = theta0 + rad_per_step * rotor
        counts = np.floor(phase + 0.5).astype(np.int64)
        ip, iu = slice(n_mo, n_mo + n_ph), slice(n_mo + n_ph, None)
        truth = (ph_t, td[ip], theta[ip], counts[ip], rotor[ip]) if n_ph else None
        updates = None
        if upd:
            updates = (np.array([u[0] for u in upd], dtype=float), up_t,
                       np.array([u[2] for u in upd], dtype=float),
                       np.array([u[3] for u in upd], dtype=float), counts[iu])
        # the poses tick by tick (the order of a tick's own block), with its predictor
        order = np.argsort(tick * 3 + kinds, kind="stable")
        tick = tick[order]
        block = (theta[order], times[order], pred[tick, 0], pred[tick, 1],
                 pred[:, 2:].reshape(-1, 3, 9)[tick], kinds[order], mo_k, mo_t)
        return truth, updates, block
