"""Lost steps: the gyro's rotation against the kinematic pose's, attributed through the Jacobian.

A stepper that loses steps (missed pulses, a knock) moves the platform while the step counts
stay put. The gyro sees that rotation, the pose computed from the counts does not. Per control
tick the detector compares the two *increments* over the tick, both in the platform frame:

* kappa = log(P_prev^T P): the kinematic pose's rotation (``pose(theta)``, nominal or
  calibrated model, theta the caller's actuator angles at the tick's last IMU sample);
* gamma = log(prod exp((gyro_i - bias) dt_i)): the gyro's, over the same samples.

A 3 x 3 map A with kappa = A gamma (the IMU's mounting, scale and misalignment: a 2° mount
turns a 0.1 rad move by 3.5 mrad) is identified by exponentially forgotten least squares,
regularised towards the identity, from ticks older than the detection window that no event
touched. The tick's residual r = kappa - A gamma is minus the unseen rotation; through the
Jacobian (theta_dot = J omega, omega in the model's world frame) it becomes actuator
microsteps, d = -J P r / step, summed over a sliding window. When a component of the sum
exceeds ``threshold_microsteps`` an event opens; ``settle_s`` later the window's sum is the
estimate: the actuator with the largest component is blamed, the others measure the misfit.
It is *repaired* (the caller moves its count offset by ``microsteps``) when the loss is
observable: the gyro stayed within its range over the window (a saturated gyro cannot
integrate the jump), the single-actuator explanation fits (misfit below ``max_misfit``) and
the estimate rounds to at least one microstep; otherwise the event says why not.

Interface: ``LostStepDetector(pose, jacobian, step_rad)``; per tick ``update(t, gyro, theta,
bias)`` returns a ``LostStepEvent`` or None. After a repaired event the caller adds
``event.microsteps * step_rad`` to that actuator's angle from the next call on (its count
offset); the detector re-bases itself on the same correction.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.config import check_number
from spmctl.errors import ConfigError
from spmctl.estimation.base import build_settings
from spmctl.estimation.mekf_math import log_scalar, mat_mul, mat_tmul, mat_vec
from spmctl.rotations import matrix_from_quat_scalar, matrix_from_rotvec_scalar
from spmctl.rotations.fast import quat_of

__all__ = ["LostStepSettings", "LostStepEvent", "LostStepDetector"]


@dataclass(frozen=True)
class LostStepSettings:
    """Settings of the lost-step detector, with units.

    window_s: length (s) of the sliding window the residual is summed over; it must hold the
        whole jump (>= settle_s plus a tick).
    threshold_microsteps: an event opens when a component of the window's sum exceeds this
        (actuator microsteps).
    settle_s: time (s) from the opening to the estimate (lets a slip finish); the estimate
        sums the ticks from window_s before the opening to the conclusion.
    max_misfit: repair only when |other two components| / |blamed component| <= this.
    gyro_limit: |gyro| (rad/s) above which a sample counts as saturated (the window's
        integral is then unreliable and the loss unobservable).
    map_tau_s: forgetting time (s) of the gyro-to-platform map's least squares.
    map_prior: weight (rad^2) pulling that map towards the identity (the information of
        ~0.05 s of 1 rad/s motion at 50 Hz ticks: directions the motion never excites stay
        at the identity).
    """

    window_s: float = 0.06
    threshold_microsteps: float = 8.0
    settle_s: float = 0.04
    max_misfit: float = 0.5
    gyro_limit: float = 8.0
    map_tau_s: float = 600.0
    map_prior: float = 1e-3

    def __post_init__(self):
        for name in ("window_s", "threshold_microsteps", "settle_s", "max_misfit", "gyro_limit",
                     "map_tau_s", "map_prior"):
            check_number("LostStepSettings", name, getattr(self, name), above=0)
        if self.settle_s >= self.window_s:
            raise ConfigError(f"LostStepSettings.settle_s ({self.settle_s}) must be shorter "
                              f"than window_s ({self.window_s})")


@dataclass(frozen=True)
class LostStepEvent:
    """A detected loss.

    t: when it was concluded (s, the caller's clock: the tick's last IMU sample); t_onset:
    the tick whose window first exceeded the threshold; actuator: 0, 1, 2 (the best
    explanation); microsteps: the estimate, rotor minus count, rounded (the correction to add
    to that actuator's count-derived angle); estimate: all three components (microsteps,
    float); misfit: |other two| / |blamed|; repaired: whether the caller should apply it;
    reason: why not ("" when repaired).
    """

    t: float
    t_onset: float
    actuator: int
    microsteps: int
    estimate: np.ndarray = field(repr=False)
    misfit: float
    repaired: bool
    reason: str

    def to_dict(self) -> dict:
        return {"t_s": self.t, "t_onset_s": self.t_onset, "actuator": self.actuator,
                "microsteps": self.microsteps, "estimate": [float(x) for x in self.estimate],
                "misfit": self.misfit, "repaired": self.repaired, "reason": self.reason}


_EYE9 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)


def _decay_outer(lam: float, s, a, b) -> tuple[float, ...]:
    """``lam * S + outer(a, b)`` with S given as 9 floats (row-major)."""
    a0, a1, a2 = a
    b0, b1, b2 = b
    return (lam * s[0] + a0 * b0, lam * s[1] + a0 * b1, lam * s[2] + a0 * b2,
            lam * s[3] + a1 * b0, lam * s[4] + a1 * b1, lam * s[5] + a1 * b2,
            lam * s[6] + a2 * b0, lam * s[7] + a2 * b1, lam * s[8] + a2 * b2)


def _sum3(rows) -> list[float]:
    """The component-wise sum of 3-vectors (plain floats; 0 for none)."""
    x = y = z = 0.0
    for a, b, c in rows:
        x += a
        y += b
        z += c
    return [x, y, z]


def _single(rot: Rotation) -> Rotation:
    """A single Rotation from a model that may answer with a stack of one."""
    return rot if rot.single else rot[0]


class LostStepDetector:
    """Detects, attributes and sizes lost steps from gyro samples and the kinematic pose.

    pose: ``pose(theta, guess) -> Rotation`` (actuator angles rad -> platform orientation in
    the model's world frame; e.g. ``Calibration.model`` or ``CoaxialSPM.fpk``); jacobian:
    ``jacobian(rotation) -> (3, 3)`` with theta_dot = J omega (omega in that world frame);
    step_rad: actuator angle (rad) per microstep. ``record=True`` keeps one row per tick in
    ``history`` (t, window sum (3,) microsteps, saturated, kappa (3,), gamma (3,), the tick's
    own residual (3,) microsteps). ``quaternions=True``: the model works on the quaternions
    (x, y, z, w) its rotations hold, ``pose(theta, guess) -> quaternion`` and
    ``jacobian(quaternion) -> 3 rows of 3 floats`` (``Calibration.model_quat`` and
    ``jacobian_rows``: no ``Rotation`` built or read a tick), and ``last_pose`` is one.
    """

    def __init__(self, pose, jacobian, step_rad: float, settings: LostStepSettings | None = None,
                 record: bool = False, quaternions: bool = False, **overrides):
        if not (isinstance(step_rad, (int, float)) and step_rad > 0):
            raise ConfigError(f"step_rad must be a positive angle (rad), got {step_rad!r}")
        self.settings = build_settings(LostStepSettings, settings, **overrides)
        self._pose = pose
        self._jacobian = jacobian
        self._quats = bool(quaternions)
        self.step_rad = float(step_rad)
        self.record = bool(record)
        self.reset()

    def reset(self) -> None:
        """Forget everything (the next ``update`` initialises)."""
        self._t_last: float | None = None
        self._theta_prev: np.ndarray | None = None
        self._pose_prev: Rotation | None = None
        self._pm_prev: np.ndarray | None = None
        self.last_pose = None
        """The kinematic pose of the latest ``update``'s angles (a caller may reuse it; its
        quaternion with ``quaternions``)."""
        self._window: deque = deque()   # (t, d (3,) microsteps, saturated)
        self._pending: deque = deque()  # (t, kappa, gamma) not yet in the map fit
        self._s_kg: tuple[float, ...] = (0.0,) * 9  # the map's sums, 9 floats (row-major)
        self._s_gg: tuple[float, ...] = (0.0,) * 9
        self._map: tuple[float, ...] | None = None  # gyro_map as 9 floats, until the sums move
        self._onset: float | None = None
        self.events: list[LostStepEvent] = []
        self.history: list[tuple] = []

    @property
    def gyro_map(self) -> np.ndarray:
        """The identified map A (3, 3) with kinematic rotation = A gyro rotation."""
        return np.array(self._map_list()).reshape(3, 3)

    def _map_list(self) -> tuple[float, ...]:
        """A = (S_kg + p I) (S_gg + p I)^-1 as 9 floats (row-major), rebuilt only when the
        sums moved (the inverse in closed form: the adjugate over the determinant)."""
        if self._map is None:
            p = self.settings.map_prior
            k, g = self._s_kg, self._s_gg
            k = (k[0] + p, k[1], k[2], k[3], k[4] + p, k[5], k[6], k[7], k[8] + p)
            g0, g1, g2, g3, g4, g5, g6, g7, g8 = g
            g0, g4, g8 = g0 + p, g4 + p, g8 + p
            c0, c1, c2 = g4 * g8 - g5 * g7, g5 * g6 - g3 * g8, g3 * g7 - g4 * g6
            det = g0 * c0 + g1 * c1 + g2 * c2
            inv = (c0 / det, (g2 * g7 - g1 * g8) / det, (g1 * g5 - g2 * g4) / det,
                   c1 / det, (g0 * g8 - g2 * g6) / det, (g2 * g3 - g0 * g5) / det,
                   c2 / det, (g1 * g6 - g0 * g7) / det, (g0 * g4 - g1 * g3) / det)
            self._map = mat_mul(k, inv)
        return self._map

    def update(self, t, gyro, theta, bias=(0.0, 0.0, 0.0)) -> LostStepEvent | None:
        """One tick: IMU sample times t (n,) s and gyro (n, 3) rad/s since the last call,
        actuator angles theta (3,) rad at t[-1] (with every correction applied so far), the
        gyro bias (3,) rad/s. Returns an event when one is concluded, else None."""
        t = np.asarray(t, dtype=float).reshape(-1).tolist()
        gyro = np.asarray(gyro, dtype=float).reshape(-1, 3).tolist()
        theta = np.array(theta, dtype=float)  # a copy: kept as the previous tick's angles
        if not t:
            return None
        if self._t_last is None:
            self._init(t[-1], theta)
            return None
        s = self.settings
        bx, by, bz = np.asarray(bias, dtype=float).tolist()
        g = _EYE9  # the gyro's rotation over the tick, on plain floats (9, row-major)
        t_prev = self._t_last
        saturated = False
        lim2 = s.gyro_limit ** 2
        for tk, (wx, wy, wz) in zip(t, gyro):
            dt = tk - t_prev
            if dt <= 0.0:
                continue
            if wx * wx + wy * wy + wz * wz > lim2:
                saturated = True
            g = mat_mul(g, matrix_from_rotvec_scalar((wx - bx) * dt, (wy - by) * dt,
                                                   (wz - bz) * dt))
            t_prev = tk
        t_now = t[-1]
        dt_tick = t_now - self._t_last
        pose = self._pose_at(theta, self._pose_prev)
        pm = self._matrix(pose)
        kappa = log_scalar(mat_tmul(self._pm_prev, pm))
        gamma = log_scalar(g)
        ag = mat_vec(self._map_list(), *gamma)  # A gamma
        r = (kappa[0] - ag[0], kappa[1] - ag[1], kappa[2] - ag[2])
        w = mat_vec(pm, *r)  # minus the rotation the counts missed, world frame (rad)
        step = self.step_rad
        d = [-(j0 * w[0] + j1 * w[1] + j2 * w[2]) / step
             for j0, j1, j2 in self._rows(pose)]
        self._t_last, self._theta_prev, self._pose_prev, self._pm_prev = (
            t_now, theta, pose, pm)
        self.last_pose = pose
        # the map learns from ticks once they leave the window untouched: none while an
        # event is open (its ticks hold the loss; the conclusion drops them), else the loss
        # itself would teach the map to explain the next rotation about that axis away
        self._pending.append((t_now, kappa, gamma))
        lam = math.exp(-max(dt_tick, 0.0) / s.map_tau_s)
        while self._onset is None and self._pending and \
                self._pending[0][0] < t_now - s.window_s:
            _, k, gm = self._pending.popleft()
            self._s_kg = _decay_outer(lam, self._s_kg, k, gm)
            self._s_gg = _decay_outer(lam, self._s_gg, gm, gm)
            self._map = None
        self._window.append((t_now, d, saturated, w))
        keep = s.window_s + s.settle_s + 1e-6 if self._onset is not None else s.window_s
        while self._window and self._window[0][0] < t_now - keep:
            self._window.popleft()
        total = _sum3(e[1] for e in self._window if e[0] > t_now - s.window_s - 1e-9)
        if self.record:
            self.history.append((t_now, *total, saturated, *kappa, *gamma, *d))
        if self._onset is None:
            if max(abs(total[0]), abs(total[1]), abs(total[2])) > s.threshold_microsteps:
                self._onset = t_now
            return None
        if t_now - self._onset < s.settle_s - 1e-9:
            return None
        span = [e for e in self._window if e[0] > self._onset - s.window_s - 1e-9]
        total = np.array(_sum3(e[1] for e in span))
        # the Jacobian at the believed pose is off by the loss itself: once more at the
        # midpoint between the believed and the corrected angles
        i = int(np.argmax(np.abs(total)))
        mid = self._theta_prev.copy()
        mid[i] += 0.5 * total[i] * self.step_rad
        try:
            p_mid = self._pose_at(mid, self._pose_prev)  # numpy's product: an array of J
            total = -(np.asarray(self._jacobian(p_mid)) @ np.array(_sum3(e[3] for e in span))) / \
                self.step_rad
        except ValueError:  # no pose there (KinematicsError is a ValueError): keep the first
            pass
        return self._conclude(t_now, total, any(e[2] for e in span))

    # ------------------------------------------------------------------ internals
    def _pose_at(self, theta, guess):
        """The model's pose (a single ``Rotation``, or its quaternion) at ``theta``."""
        pose = self._pose(theta, guess)
        return pose if self._quats else _single(pose)

    def _matrix(self, pose) -> list[float]:
        """The pose's matrix (9 floats), ``as_matrix()`` bit for bit."""
        return matrix_from_quat_scalar(pose if self._quats else quat_of(pose))

    def _rows(self, pose) -> list:
        """The model's Jacobian at the pose as 3 rows of 3 floats."""
        j = self._jacobian(pose)
        return j if self._quats else j.tolist()

    def _init(self, t: float, theta: np.ndarray) -> None:
        self._t_last = float(t)
        self._theta_prev = theta.copy()
        self._pose_prev = self.last_pose = self._pose_at(theta, None)
        self._pm_prev = self._matrix(self._pose_prev)

    def _conclude(self, t_now: float, total: np.ndarray, saturated: bool) -> LostStepEvent:
        s = self.settings
        i = int(np.argmax(np.abs(total)))
        main = float(total[i])
        others = float(np.linalg.norm(np.delete(total, i)))
        misfit = others / max(abs(main), 1e-12)
        n = int(round(main))
        if saturated:
            reason = "the gyro saturated during the loss: its size is not observable"
        elif misfit > s.max_misfit:
            reason = (f"no single actuator explains the disagreement (misfit {misfit:.2f}): "
                      f"not repaired")
        elif n == 0:
            reason = "below one microstep: nothing to repair"
        else:
            reason = ""
        repaired = reason == ""
        ev = LostStepEvent(t_now, float(self._onset), i, n, total.copy(), misfit, repaired,
                           reason)
        self.events.append(ev)
        self._onset = None
        self._window.clear()
        self._pending.clear()
        if repaired:
            # the caller's angles move by the correction from the next call on
            self._theta_prev = self._theta_prev.copy()
            self._theta_prev[i] += n * self.step_rad
            self._pose_prev = self.last_pose = self._pose_at(self._theta_prev, self._pose_prev)
            self._pm_prev = self._matrix(self._pose_prev)
        return ev
