"""Reference trajectories: the seed's trial catalogue, custom CSV trajectories, feasibility checks.

A trajectory is sampled yaw-pitch-roll (rad) and its rates (rad/s) on its own time base
``t`` (s, starting at 0). The one catalogue of the project lives here (``TRIALS``).
"""

from __future__ import annotations

import array
import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.signal import butter, filtfilt
from scipy.spatial.transform import Rotation

from spmctl.errors import TrajectoryError, UnreachableError
from spmctl.rotations import omega_from_ypr_rate, rotation_from_ypr

__all__ = [
    "Trajectory",
    "TRIALS",
    "trial",
    "trial_names",
    "from_csv",
    "calibration_sweep",
    "check_trajectory",
    "SAMPLE_RATE_HZ",
    "DURATION_S",
    "PERIOD_S",
    "AMPLITUDE_RAD",
    "SMOOTHING_CUTOFF_HZ",
]

SAMPLE_RATE_HZ = 50.0
"""Sample rate of the seed's reference trajectories (Hz)."""
DURATION_S = 20.0
"""Length of each trial (s)."""
PERIOD_S = 4.0
"""Period of each wave (s)."""
AMPLITUDE_RAD = np.radians([45.0, 30.0, 30.0])
"""Amplitudes of yaw, pitch, roll (rad)."""
SMOOTHING_CUTOFF_HZ = 10.0
"""Cut-off of the first-order Butterworth low-pass run forward and backward (Hz)."""


@dataclass(frozen=True)
class Trajectory:
    """A sampled yaw-pitch-roll reference.

    Attributes
    ----------
    name: label of the trajectory (a trial name or a file name).
    t: sample times (s), shape (N,), strictly increasing.
    ypr: yaw, pitch, roll (rad), shape (N, 3).
    ypr_rate: their time derivatives (rad/s), shape (N, 3).
    """

    name: str
    t: np.ndarray
    ypr: np.ndarray
    ypr_rate: np.ndarray

    def __post_init__(self):
        t = np.asarray(self.t, dtype=float)
        ypr = np.asarray(self.ypr, dtype=float)
        rate = np.asarray(self.ypr_rate, dtype=float)
        if t.ndim != 1 or len(t) < 2:
            raise TrajectoryError(f"trajectory '{self.name}': t must be 1-D with >= 2 samples, "
                                  f"got shape {t.shape}")
        for label, arr in (("ypr", ypr), ("ypr_rate", rate)):
            if arr.shape != (len(t), 3):
                raise TrajectoryError(f"trajectory '{self.name}': {label} must have shape "
                                      f"({len(t)}, 3), got {arr.shape}")
        for label, arr in (("t", t), ("ypr", ypr), ("ypr_rate", rate)):
            bad = np.flatnonzero(~np.all(np.isfinite(arr.reshape(len(t), -1)), axis=1))
            if bad.size:
                raise TrajectoryError(f"trajectory '{self.name}': {label} is not finite at "
                                      f"sample {bad[0]}", index=int(bad[0]))
        steps = np.diff(t)
        if np.any(steps <= 0):
            i = int(np.flatnonzero(steps <= 0)[0]) + 1
            raise TrajectoryError(f"trajectory '{self.name}': time does not increase at sample "
                                  f"{i} (t = {t[i]:.6g} s)", index=i)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "ypr", ypr)
        object.__setattr__(self, "ypr_rate", rate)

    def __len__(self) -> int:
        return len(self.t)

    @property
    def duration(self) -> float:
        """Time from the first to the last sample (s)."""
        return float(self.t[-1] - self.t[0])

    @property
    def rotation(self) -> Rotation:
        """Reference orientations (stacked Rotation)."""
        return rotation_from_ypr(self.ypr)

    @property
    def omega(self) -> np.ndarray:
        """Reference angular velocity in the base frame (rad/s), shape (N, 3)."""
        return omega_from_ypr_rate(self.ypr, self.ypr_rate)

    def at(self, time) -> tuple[np.ndarray, np.ndarray]:
        """Yaw-pitch-roll and rates linearly interpolated at ``time`` (s); held at the ends."""
        time = np.asarray(time, dtype=float)
        ypr = np.stack([np.interp(time, self.t, self.ypr[:, k]) for k in range(3)], axis=-1)
        rate = np.stack([np.interp(time, self.t, self.ypr_rate[:, k]) for k in range(3)], -1)
        return ypr, rate


# ---------------------------------------------------------------------- the seed's waves
def _triangle(t: np.ndarray, period: float) -> np.ndarray:
    """Unit triangle wave: 0 at t = 0, +1 at period/4, -1 at 3 period/4 (slope 4/period)."""
    x = (t / period + 0.25) % 1.0
    return 1.0 - 4.0 * np.abs(x - 0.5)


def _sine(t: np.ndarray, period: float) -> np.ndarray:
    return np.sin(2.0 * np.pi * t / period)


def _cosine(t: np.ndarray, period: float) -> np.ndarray:
    return np.cos(2.0 * np.pi * t / period)


_WAVES = {"T": _triangle, "S": _sine, "C": _cosine}

# Each trial: (wave of yaw, pitch, roll or None, sign of each amplitude).
TRIALS: dict[str, tuple[tuple[str | None, str | None, str | None], tuple[float, float, float]]] = {
    "YT": (("T", None, None), (1, 1, 1)),
    "YPT": (("T", "T", None), (1, 1, 1)),
    "PRT": ((None, "T", "T"), (1, 1, 1)),
    "YPRT": (("T", "T", "T"), (1, 1, 1)),
    "YS": (("S", None, None), (1, 1, 1)),
    "YPS": (("S", "C", None), (1, 1, 1)),
    "PRS": ((None, "S", "C"), (1, 1, 1)),
    "YPRS": (("S", "S", "C"), (1, 1, 1)),
    "YRT": (("T", None, "T"), (1, 1, -1)),
    "YRS": (("S", None, "C"), (1, 1, -1)),
}
"""The seed's trials. T triangle, S sine, C cosine; YRT and YRS swing roll to -30° first.

YRS is not described in the thesis text; it is the roll analogue of YPS (yaw sine, roll
cosine, roll amplitude -30°) by the same pattern as YRT.
"""

SEED_TRIALS = ("YT", "YPT", "PRT", "YPRT", "YS", "YPS", "PRS", "YPRS")
"""The 8 trials of the seed's result tables, in its order."""


def trial_names() -> list[str]:
    return list(TRIALS)


def _smooth(x: np.ndarray, fs: float, cutoff: float) -> np.ndarray:
    b, a = butter(1, cutoff / (fs / 2.0))
    return filtfilt(b, a, x, axis=0)


def trial(name: str, sample_rate_hz: float = SAMPLE_RATE_HZ, duration_s: float = DURATION_S,
          period_s: float = PERIOD_S, amplitude_rad=AMPLITUDE_RAD) -> Trajectory:
    """One of the seed's trials by name (case-insensitive), e.g. ``trial("YPRT")``.

    Samples at ``sample_rate_hz`` for ``duration_s`` (the last sample at duration), each axis a
    wave of ``period_s`` and its amplitude, smoothed by the 10 Hz zero-phase first-order
    Butterworth; rates are the numerical gradient of the smoothed position.
    """
    key = str(name).upper()
    if key not in TRIALS:
        raise TrajectoryError(f"unknown trial '{name}'; choose one of {', '.join(TRIALS)}")
    if not sample_rate_hz > 2 * SMOOTHING_CUTOFF_HZ:
        raise TrajectoryError(f"sample rate {sample_rate_hz} Hz must exceed "
                              f"{2 * SMOOTHING_CUTOFF_HZ} Hz for the smoothing filter")
    waves, signs = TRIALS[key]
    n = int(round(duration_s * sample_rate_hz)) + 1
    t = np.arange(n) / sample_rate_hz
    amp = np.asarray(amplitude_rad, dtype=float)
    ypr = np.zeros((n, 3))
    for k, (wave, sign) in enumerate(zip(waves, signs)):
        if wave is not None:
            ypr[:, k] = sign * amp[k] * _WAVES[wave](t, period_s)
    ypr = _smooth(ypr, sample_rate_hz, SMOOTHING_CUTOFF_HZ)
    rate = np.gradient(ypr, t, axis=0)
    return Trajectory(key, t, ypr, rate)


def calibration_sweep(duration_s: float = 30.0, sample_rate_hz: float = SAMPLE_RATE_HZ
                      ) -> Trajectory:
    """A slow sweep for kinematic calibration (not one of the seed's trials): yaw, pitch and
    roll as sines of incommensurate periods (7, 5.3, 4.1 s; amplitudes 45°, 25°, 25°), so that
    every limb works through its range and the identified parameters are all excited."""
    n = int(round(duration_s * sample_rate_hz)) + 1
    t = np.arange(n) / sample_rate_hz
    amp = np.radians([45.0, 25.0, 25.0])
    periods = np.array([7.0, 5.3, 4.1])
    phases = np.array([0.0, 0.7, 1.9])
    arg = 2.0 * np.pi * t[:, None] / periods + phases
    ypr = amp * np.sin(arg)
    rate = amp * (2.0 * np.pi / periods) * np.cos(arg)
    return Trajectory("CAL", t, ypr, rate)


def from_csv(path: str | Path) -> Trajectory:
    """A custom trajectory from CSV with a header: ``t, yaw, pitch, roll`` (s, rad) and
    optionally ``yaw_rate, pitch_rate, roll_rate`` (rad/s); rates are derived when absent."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise TrajectoryError(f"cannot read trajectory file {path}: {exc.strerror}") from None
    try:
        text = raw.decode("utf-8-sig")  # a spreadsheet's byte-order mark is not part of "t"
    except UnicodeDecodeError as exc:
        raise TrajectoryError(f"{path}: not UTF-8 text (byte {exc.start}): not a trajectory "
                              "CSV") from None
    del raw
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = [h.strip().lower() for h in next(reader, [])]
        if not header:
            raise TrajectoryError(f"{path}: empty file")
        need = ["t", "yaw", "pitch", "roll"]
        missing = [h for h in need if h not in header]
        if missing:
            raise TrajectoryError(f"{path}: missing column(s) {', '.join(missing)}; the header "
                                  "must name t, yaw, pitch, roll (s, rad) and optionally "
                                  "yaw_rate, pitch_rate, roll_rate (rad/s)")
        rate_cols = ["yaw_rate", "pitch_rate", "roll_rate"]
        has_rates = all(c in header for c in rate_cols)
        cols = need + (rate_cols if has_rates else [])
        idx = [header.index(c) for c in cols]
        values = array.array("d")  # row by row: a large file is not held as lists of cells
        for r, row in enumerate(reader):
            try:
                values.extend([float(row[i]) for i in idx])
            except (ValueError, IndexError):
                raise TrajectoryError(f"{path}: line {r + 2} is not a row of numbers: "
                                      f"{row[:8]!r}", index=r) from None
    except csv.Error as exc:
        raise TrajectoryError(f"{path}: not a CSV file: {exc}") from None
    del text
    data = np.frombuffer(values, dtype=float).reshape(-1, len(cols)).copy()
    if len(data) < 2:
        raise TrajectoryError(f"{path}: needs at least 2 samples, found {len(data)}")
    bad = np.flatnonzero(~np.all(np.isfinite(data), axis=1))
    if bad.size:  # before np.unwrap, which warns on stderr about an inf
        raise TrajectoryError(f"{path}: line {bad[0] + 2} holds a NaN or infinite value",
                              index=int(bad[0]))
    t = data[:, 0]
    ypr = data[:, 1:4]
    if has_rates:
        rate = data[:, 4:7]
    else:
        if np.any(np.diff(t) <= 0):
            i = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
            raise TrajectoryError(f"{path}: time does not increase at sample {i}", index=i)
        rate = np.gradient(np.unwrap(ypr, axis=0), t, axis=0)
    return Trajectory(path.stem, t, ypr, rate)


def check_trajectory(traj: Trajectory, spm, max_actuator_rate: float | None = None,
                     max_cond: float | None = None) -> None:
    """Raise ``TrajectoryError`` naming the first sample that the mechanism cannot execute.

    Checks, per sample: every limb closes (inside the workspace); if ``max_cond`` is given, the
    Jacobian's condition number stays below it (the dexterous workspace); if
    ``max_actuator_rate`` (rad/s) is given, no actuator is asked to turn faster.
    """
    rot = traj.rotation
    reach = spm.is_reachable(rot)
    if not np.all(reach):
        i = int(np.flatnonzero(~reach)[0])
        try:
            spm.ipk(rot[i])
        except UnreachableError as exc:
            detail = str(exc)
        raise TrajectoryError(
            f"trajectory '{traj.name}' leaves the workspace at sample {i} (t = {traj.t[i]:.3f} s, "
            f"ypr = {np.round(np.degrees(traj.ypr[i]), 2).tolist()}°): {detail}", index=i)
    if max_cond is not None or max_actuator_rate is not None:
        try:
            jac = spm.jacobian(rot)
        except UnreachableError as exc:
            raise TrajectoryError(f"trajectory '{traj.name}' reaches a singularity at sample "
                                  f"{exc.index}", index=exc.index) from None
        if max_cond is not None:
            cond = np.linalg.cond(jac)
            if np.any(cond > max_cond):
                i = int(np.flatnonzero(cond > max_cond)[0])
                raise TrajectoryError(
                    f"trajectory '{traj.name}' leaves the dexterous workspace at sample {i} "
                    f"(t = {traj.t[i]:.3f} s): condition number {cond[i]:.1f} > {max_cond}",
                    index=i)
        if max_actuator_rate is not None:
            rates = np.abs(np.einsum("nij,nj->ni", jac, traj.omega))
            over = np.any(rates > max_actuator_rate, axis=1)
            if np.any(over):
                i = int(np.flatnonzero(over)[0])
                raise TrajectoryError(
                    f"trajectory '{traj.name}' asks actuator {int(np.argmax(rates[i]))} for "
                    f"{rates[i].max():.3f} rad/s at sample {i} (t = {traj.t[i]:.3f} s), above "
                    f"the limit {max_actuator_rate:.3f} rad/s", index=i)
