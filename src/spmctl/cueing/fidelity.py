"""What the test object on the platform feels, against what the vehicle did.

The object sits at ``r`` (platform frame, from the centre of rotation; 1 cm below it by default)
with its axes turned by the mount yaw. A rotation-only platform gives it the specific force

    f = R_o^T (0, 0, g) + alpha x r + omega x (omega x r)      (object frame)

and the body rate ``omega`` (object frame), with ``omega``, ``alpha`` from the orientation
sequence on SO(3) (central differences of ``log(R_k-1^T R_k+1)``). The orientation comes from
the actuator angles through the forward kinematics, so these are what the mechanism makes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.units import STANDARD_GRAVITY as GRAVITY

__all__ = ["felt_motion", "Fidelity", "fidelity"]


def felt_motion(t: np.ndarray, rot: Rotation, lever_arm_m, mount_yaw_deg: float
                ) -> tuple[np.ndarray, np.ndarray]:
    """Specific force (m/s²) and body rate (rad/s) the object feels, both (N, 3), object
    frame, for platform orientations ``rot`` (N) at times ``t`` (N,)."""
    t = np.asarray(t, dtype=float)
    m = Rotation.from_euler("z", math.radians(mount_yaw_deg))
    obj = rot * m
    n = len(t)
    omega = np.zeros((n, 3))
    if n >= 3:
        omega[1:-1] = (obj[:-2].inv() * obj[2:]).as_rotvec() / (t[2:] - t[:-2])[:, None]
    if n >= 2:
        omega[0] = (obj[0].inv() * obj[1]).as_rotvec() / (t[1] - t[0])
        omega[-1] = (obj[-2].inv() * obj[-1]).as_rotvec() / (t[-1] - t[-2])
    alpha = np.gradient(omega, t, axis=0) if n >= 2 else np.zeros((n, 3))
    r = m.inv().apply(np.asarray(lever_arm_m, dtype=float))
    g = obj.inv().apply(np.array([0.0, 0.0, GRAVITY]))
    f = g + np.cross(alpha, r) + np.cross(omega, np.cross(omega, r))
    return f, omega


def _rmse(a: np.ndarray, b: np.ndarray, mask=None) -> float:
    d = a - b if mask is None else (a - b)[mask]
    return float(np.sqrt(np.mean(d * d))) if d.size else float("nan")


def _corr(a: np.ndarray, b: np.ndarray) -> float | None:
    if np.std(a) < 1e-9 or np.std(b) < 1e-9:
        return None
    return float(np.corrcoef(a, b)[0, 1])


@dataclass(frozen=True)
class Fidelity:
    """The object's sensed motion against the vehicle's, on one time base.

    t (N,) s; f_vehicle, f_felt (N, 3) m/s²; w_vehicle, w_felt (N, 3) rad/s (body frames);
    active (N, K) bool: which limit was active (``kinds`` names the columns); label: what
    produced the felt signals (e.g. "classical, kinematics" or "mpc, twin IMU").
    """

    label: str
    t: np.ndarray
    f_vehicle: np.ndarray
    f_felt: np.ndarray
    w_vehicle: np.ndarray
    w_felt: np.ndarray
    active: np.ndarray
    kinds: tuple[str, ...]

    @property
    def force_rmse(self) -> float:
        """RMS (m/s²) of the horizontal (x, y) specific-force error: the headline measure."""
        d = self.f_felt[:, :2] - self.f_vehicle[:, :2]
        return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))

    def metrics(self) -> dict:
        """RMSE and correlation per axis, the headline, and each limit's share of time."""
        out = {"label": self.label, "samples": int(len(self.t)),
               "duration_s": float(self.t[-1] - self.t[0]),
               "force_rmse_m_s2": self.force_rmse,
               "force_rmse_g": self.force_rmse / GRAVITY}
        for name, a, b, unit in (("force", self.f_vehicle, self.f_felt, "m_s2"),
                                 ("rate", self.w_vehicle, self.w_felt, "rad_s")):
            for k, ax in enumerate("xyz"):
                out[f"{name}_{ax}_rmse_{unit}"] = _rmse(b[:, k], a[:, k])
                out[f"{name}_{ax}_corr"] = _corr(a[:, k], b[:, k])
        share = self.active.mean(axis=0) if len(self.active) else np.zeros(len(self.kinds))
        out["limit_active_share"] = {k: float(s) for k, s in zip(self.kinds, share)}
        out["limit_active_share"]["any"] = float(np.any(self.active, axis=1).mean())
        return out

    def window_error(self, t0: float, t1: float, axis: int = 0) -> float:
        """Largest |felt − vehicle| (m/s²) of one specific-force axis over ``[t0, t1]``."""
        sel = (self.t >= t0) & (self.t <= t1)
        if not np.any(sel):
            raise ValueError(f"no samples in [{t0}, {t1}] s")
        return float(np.max(np.abs(self.f_felt[sel, axis] - self.f_vehicle[sel, axis])))

    def to_pandas(self):
        import pandas as pd

        cols = {"t": self.t}
        for name, arr in (("f_vehicle", self.f_vehicle), ("f_felt", self.f_felt),
                          ("w_vehicle", self.w_vehicle), ("w_felt", self.w_felt)):
            for k, ax in enumerate("xyz"):
                cols[f"{name}_{ax}"] = arr[:, k]
        for k, kind in enumerate(self.kinds):
            cols[f"limit_{kind}"] = self.active[:, k]
        return pd.DataFrame(cols)

    def plot(self, ax=None, others: tuple["Fidelity", ...] = ()):
        """Figure of the specific force (x, y, z, in g) and body rate (x, y, z, deg/s), the
        vehicle's against the felt (and those of ``others``), with the time a limit was active
        shaded. Returns the Figure."""
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(3, 2, figsize=(11, 7.5), sharex=True) if ax is None else (
            ax[0, 0].figure, ax)
        series = (self,) + tuple(others)
        for k, a in enumerate("xyz"):
            fa, wa = axes[k, 0], axes[k, 1]
            fa.plot(self.t, self.f_vehicle[:, k] / GRAVITY, color="k", lw=1.6, label="vehicle")
            wa.plot(self.t, np.degrees(self.w_vehicle[:, k]), color="k", lw=1.6,
                    label="vehicle")
            for s in series:
                fa.plot(s.t, s.f_felt[:, k] / GRAVITY, lw=1.0, label=s.label)
                wa.plot(s.t, np.degrees(s.w_felt[:, k]), lw=1.0, label=s.label)
            on = np.any(self.active, axis=1)
            if np.any(on):
                for axx in (fa, wa):
                    axx.fill_between(self.t, 0, 1, where=on, color="0.85", alpha=0.6,
                                     transform=axx.get_xaxis_transform(), lw=0)
            fa.set_ylabel(f"f_{a} (g)")
            wa.set_ylabel(f"ω_{a} (deg/s)")
        axes[0, 0].legend(fontsize=7, loc="best")
        axes[-1, 0].set_xlabel("t (s)")
        axes[-1, 1].set_xlabel("t (s)")
        fig.suptitle(f"Sensed by the test object vs the vehicle — {self.label} "
                     f"(RMSE {self.force_rmse / GRAVITY:.3f} g; shaded: a limit active)",
                     fontsize=10)
        fig.tight_layout()
        return fig


def fidelity(label: str, t: np.ndarray, f_vehicle: np.ndarray, w_vehicle: np.ndarray,
             f_felt: np.ndarray, w_felt: np.ndarray, active: np.ndarray,
             kinds: tuple[str, ...]) -> Fidelity:
    """A ``Fidelity`` from arrays on one time base (checks the shapes)."""
    n = len(t)
    for name, arr in (("f_vehicle", f_vehicle), ("w_vehicle", w_vehicle), ("f_felt", f_felt),
                      ("w_felt", w_felt)):
        if np.shape(arr) != (n, 3):
            raise ValueError(f"{name} must have shape ({n}, 3), got {np.shape(arr)}")
    act = np.asarray(active, dtype=bool).reshape(n, -1)
    if act.shape[1] != len(kinds):
        raise ValueError(f"active has {act.shape[1]} columns for {len(kinds)} kinds")
    return Fidelity(label, np.asarray(t, float), np.asarray(f_vehicle, float),
                    np.asarray(f_felt, float), np.asarray(w_vehicle, float),
                    np.asarray(w_felt, float), act, tuple(kinds))
