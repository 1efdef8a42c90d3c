"""Evaluation of estimators on BROAD recordings (Laidig et al., Data 6(7), 2021).

A BROAD trial (``.mat``) holds IMU samples at ~285.7 Hz in the IMU frame and the optical ground
truth ``opt_quat`` (w, x, y, z; NaN where occluded), already expressed for the IMU frame in
the optical global frame (``check_frames`` measures this). The dataset's metrics use
q_err = q_est * q_ref^-1 in the global frame: inclination 2 acos(sqrt(w^2 + z^2)), heading
2 atan(|z/w|); both are invariant to a constant heading offset between the estimator's and the
optical global frame, so the inclination needs no heading alignment. RMSE over the motion
phases (``movement`` = 1, ground truth present).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.errors import BroadFormatError

__all__ = ["BroadTrial", "BroadFormatError", "load_trial", "find_trials", "inclination_error",
           "heading_error",
           "check_frames", "evaluate_trial", "DEFAULT_DIR"]

def _default_dir() -> Path:
    here = Path(__file__).resolve()
    for parent in here.parents[3:]:  # the checkout's parent, then further up (worktrees)
        cand = parent / "shared" / "data" / "broad"
        if cand.is_dir():
            return cand
    return here.parents[4] / "shared" / "data" / "broad"


DEFAULT_DIR = _default_dir()
"""Where the BROAD trials live: ``shared/data/broad`` beside the checkout (or further up)."""


@dataclass(frozen=True)
class BroadTrial:
    """One BROAD recording. t (s) (N,) from the sampling rate; gyro (rad/s) and accel (m/s^2)
    (N, 3), IMU frame; ref: ground truth (IMU -> optical global), with ``valid`` (N,) False
    where occluded; movement (N,) bool."""

    name: str
    t: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray
    ref: Rotation
    valid: np.ndarray
    movement: np.ndarray
    rate_hz: float


def find_trials(folder: str | Path = DEFAULT_DIR) -> list[Path]:
    """The ``.mat`` trials in a folder, sorted by name."""
    return sorted(Path(folder).glob("*.mat"))


def load_trial(path: str | Path) -> BroadTrial:
    """Read one BROAD ``.mat`` file; raises ``BroadFormatError`` naming it when it is not one."""
    from scipy.io import loadmat

    path = Path(path)
    try:
        d = loadmat(path)
        rate = float(np.asarray(d["sampling_rate"]).ravel()[0])
        gyro = np.asarray(d["imu_gyr"], dtype=float)
        accel = np.asarray(d["imu_acc"], dtype=float)
        q = np.asarray(d["opt_quat"], dtype=float)
        movement = np.asarray(d["movement"]).ravel().astype(bool)
    except KeyError as exc:
        raise BroadFormatError(f"{path}: not a BROAD trial: no variable {exc}") from None
    except (ValueError, TypeError, IndexError, OSError, NotImplementedError) as exc:
        raise BroadFormatError(f"{path}: not a BROAD trial (MATLAB .mat): "
                               f"{' '.join(str(exc).split())[:200]}") from None
    n = len(gyro)
    if not (math.isfinite(rate) and rate > 0) or n < 2:
        raise BroadFormatError(f"{path}: not a BROAD trial: sampling rate {rate}, {n} samples")
    if accel.shape != (n, 3) or q.shape != (n, 4) or gyro.shape != (n, 3) \
            or movement.shape != (n,):
        raise BroadFormatError(f"{path.name}: inconsistent shapes gyro {gyro.shape}, accel "
                               f"{accel.shape}, opt_quat {q.shape}, movement "
                               f"{movement.shape}")
    valid = np.all(np.isfinite(q), axis=1) & (np.linalg.norm(np.nan_to_num(q), axis=1) > 0.5)
    q_fill = np.where(valid[:, None], q, np.array([1.0, 0.0, 0.0, 0.0]))
    ref = Rotation.from_quat(q_fill[:, [1, 2, 3, 0]])
    return BroadTrial(path.stem, np.arange(n) / rate, gyro, accel, ref, valid, movement, rate)


def inclination_error(ref: Rotation, est: Rotation) -> np.ndarray:
    """Inclination error (rad) of q_err = q_est * q_ref^-1: 2 acos(sqrt(w^2 + z^2)).

    Equals the angle between the two estimates of the body-frame vertical; sign-free.
    """
    q = (est * ref.inv()).as_quat()  # x, y, z, w
    c = np.sqrt(np.clip(q[:, 3] ** 2 + q[:, 2] ** 2, 0.0, 1.0))
    return 2.0 * np.arccos(c)


def heading_error(ref: Rotation, est: Rotation) -> np.ndarray:
    """Heading error (rad) of q_err = q_est * q_ref^-1: 2 atan(|z/w|), in [0, pi]."""
    q = (est * ref.inv()).as_quat()
    return 2.0 * np.arctan2(np.abs(q[:, 2]), np.abs(q[:, 3]))


def check_frames(trial: BroadTrial, window_s: float = 1.0) -> dict[str, float]:
    """Compare gyro-integrated rotation with the ground truth's relative rotation.

    Over windows of ``window_s`` with ground truth at both ends, the body-frame relative
    rotation ref_a^-1 ref_b is compared with the gyro integral. A misalignment M between the
    IMU frame and the frame of ``opt_quat`` would show as rotation vectors turned by M; it is
    estimated by a least-squares (Wahba) fit. Returns the median angle discrepancy (rad) of
    the windows, the median rotated angle (rad), and the fitted misalignment angle (rad).
    """
    n = len(trial.t)
    step = max(1, int(round(window_s * trial.rate_hz)))
    dt = np.diff(trial.t)
    # integrate the gyro once (midpoint rule) to rotations from sample 0
    inc = Rotation.from_rotvec(0.5 * (trial.gyro[1:] + trial.gyro[:-1]) * dt[:, None])
    q = np.empty((n, 4))
    acc = Rotation.identity()
    q[0] = acc.as_quat()
    for k in range(n - 1):
        acc = acc * inc[k]
        q[k + 1] = acc.as_quat()
    gyro_rot = Rotation.from_quat(q)
    a = np.arange(0, n - step, step)
    b = a + step
    ok = trial.valid[a] & trial.valid[b]
    a, b = a[ok], b[ok]
    rel_ref = trial.ref[a].inv() * trial.ref[b]
    rel_gyr = gyro_rot[a].inv() * gyro_rot[b]
    disc = (rel_ref.inv() * rel_gyr).magnitude()
    big = rel_ref.magnitude() > np.radians(10)
    fit, _ = Rotation.align_vectors(rel_ref[big].as_rotvec(), rel_gyr[big].as_rotvec())
    return {"windows": int(len(a)), "median_discrepancy": float(np.median(disc)),
            "median_rotation": float(np.median(rel_ref.magnitude())),
            "misalignment": float(fit.magnitude())}


def evaluate_trial(trial: BroadTrial, methods=("mekf", "vqf", "imufusion", "seed-ekf"),
                   settings: dict[str, dict] | None = None) -> dict[str, dict]:
    """Run each method 6-D (no yaw) on a trial; inclination RMSE (rad) over motion phases.

    Returns {method: {"inclination_rmse", "inclination_p95", "heading_rmse" (heading offset
    removed by the mean), "seconds"}} and the estimates under "_estimates".
    """
    from spmctl.estimation import estimate

    settings = settings or {}
    mask = trial.movement & trial.valid
    out: dict[str, dict] = {}
    estimates = {}
    for m in methods:
        t0 = time.perf_counter()
        est = estimate(trial.t, trial.gyro, trial.accel, None, method=m, **settings.get(m, {}))
        secs = time.perf_counter() - t0
        inc = inclination_error(trial.ref[mask], est[mask])
        estimates[m] = est
        out[m] = {"inclination_rmse": float(np.sqrt(np.mean(inc ** 2))),
                  "inclination_p95": float(np.percentile(inc, 95)),
                  "seconds": secs}
    out["_estimates"] = estimates
    out["_mask"] = mask
    return out

