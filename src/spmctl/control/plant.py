"""A kinematic pure-integrator plant, for checking controllers without the digital twin.

The seed models the plant as a pure integrator of actuator rate (its Figure 6): the steppers
turn exactly at the commanded rate for the whole tick, and the platform sits wherever the
*true* mechanism's forward kinematics puts it. The true mechanism may differ from the model
the controller uses (other link angles, actuator zero offsets, a transmission-ratio error),
which is what a "kinematic error" means here. No dynamics, no noise, no sensor: the digital
twin (``spmctl.twin``) is the realistic plant; this one is the controller's known-truth bench.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.control.pid import check_dt

__all__ = ["KinematicPlant", "TrackingResult", "track"]


class KinematicPlant:
    """Actuators that integrate commanded rates; the pose from the true model's ``fpk``.

    Parameters
    ----------
    spm_true: the mechanism as it really is (a ``CoaxialSPM``).
    theta0: actuator angles (rad, (3,)) that the controller's step counters hold at the start.
    actuator_offset: true minus believed actuator angle (rad, scalar or (3,)), e.g. a homing
        or belt-tooth error. Default 0.
    rate_scale: true actuator rate per commanded rate (dimensionless), e.g. a pulley-ratio
        error; 1 for none. Default 1.

    The true actuator angles are ``theta = theta0 + actuator_offset + rate_scale·∫rates dt``,
    integrated exactly for rates held constant over each step.
    """

    def __init__(self, spm_true, theta0, actuator_offset=0.0, rate_scale: float = 1.0):
        theta0 = np.asarray(theta0, dtype=float)
        if theta0.shape != (3,) or not np.all(np.isfinite(theta0)):
            raise ValueError(f"theta0 must be 3 finite actuator angles (rad), got {theta0!r}")
        offset = np.broadcast_to(np.asarray(actuator_offset, dtype=float), (3,))
        if not np.all(np.isfinite(offset)):
            raise ValueError(f"actuator_offset must be finite, got {actuator_offset!r}")
        if not (isinstance(rate_scale, (int, float)) and np.isfinite(rate_scale)
                and rate_scale > 0.0):
            raise ValueError(f"rate_scale must be a finite number > 0, got {rate_scale!r}")
        self.spm = spm_true
        self.rate_scale = float(rate_scale)
        self.theta = theta0 + offset
        """True actuator angles (rad, (3,))."""
        self.pose: Rotation = spm_true.fpk(self.theta)
        """True platform orientation (platform -> base)."""

    def step(self, rates, dt: float) -> Rotation:
        """Hold actuator rates (rad/s, (3,)) for ``dt`` seconds; return the new true pose."""
        dt = check_dt(dt)
        r = np.asarray(rates, dtype=float)
        if r.shape != (3,) or not np.all(np.isfinite(r)):
            raise ValueError(f"rates must be 3 finite actuator rates (rad/s), got {rates!r}")
        self.theta = self.theta + self.rate_scale * r * dt
        self.pose = self.spm.fpk(self.theta, guess=self.pose)
        return self.pose


@dataclass(frozen=True)
class TrackingResult:
    """A closed (or open) loop run on a plant, sampled at the controller's ticks.

    t: tick times (s), (N,). rot_ref: reference orientations (N). rot: the plant's pose
    seen by the controller at each tick (N). rates: actuator rates commanded (rad/s), (N, 3).
    error: rotvec(R_ref·R⁻¹) (rad, base frame), (N, 3). geodesic: |error| (rad), (N,).
    """

    t: np.ndarray
    rot_ref: Rotation
    rot: Rotation
    rates: np.ndarray
    error: np.ndarray
    geodesic: np.ndarray

    def to_pandas(self):
        """One row per tick: t (s), the commanded actuator rates (rad/s), the error vector and
        the geodesic error (rad)."""
        import pandas as pd

        cols = {"t": self.t}
        for k in range(3):
            cols[f"rate_{k}"] = self.rates[:, k]
        for k, axis in enumerate("xyz"):
            cols[f"error_{axis}"] = self.error[:, k]
        cols["geodesic"] = self.geodesic
        return pd.DataFrame(cols)

    def plot(self, path=None):
        """Geodesic error (deg) and commanded actuator rates (rad/s) against time; a matplotlib
        ``Figure`` (no backend chosen), also written as PNG when ``path`` is given."""
        from matplotlib.figure import Figure

        fig = Figure(figsize=(8, 5))
        top, bottom = fig.subplots(2, 1, sharex=True)
        top.plot(self.t, np.degrees(self.geodesic), color="k", lw=0.9)
        top.set_ylabel("geodesic error (deg)")
        for k in range(3):
            bottom.plot(self.t, self.rates[:, k], lw=0.8, label=f"actuator {k}")
        bottom.set_ylabel("rate (rad/s)")
        bottom.set_xlabel("t (s)")
        bottom.legend(fontsize=8)
        fig.tight_layout()
        if path is not None:
            fig.savefig(path, dpi=110)
        return fig


def track(controller, plant: KinematicPlant, t, rot_ref: Rotation, omega_ref,
          measure: Callable[[Rotation], Rotation] | None = None) -> TrackingResult:
    """Run a trajectory controller against a plant, one tick per sample of ``t``.

    At tick k the controller sees the measured pose (``measure(true pose)``, or the true pose
    itself when ``measure`` is None), the reference ``rot_ref[k]`` and ``omega_ref[k]``
    (rad/s, base frame) and the time since its last tick (``t[1] - t[0]`` on the first); its
    rates are then held until ``t[k+1]`` (the last tick's for one more step). The result's
    ``rot`` and errors are those of the true pose.
    """
    t = np.asarray(t, dtype=float)
    omega_ref = np.asarray(omega_ref, dtype=float)
    n = len(t)
    if t.ndim != 1 or n < 2 or np.any(np.diff(t) <= 0):
        raise ValueError("t must be 1-D, strictly increasing, with at least 2 ticks")
    if len(rot_ref) != n or omega_ref.shape != (n, 3):
        raise ValueError(f"rot_ref and omega_ref must hold {n} samples, got {len(rot_ref)} "
                         f"and {omega_ref.shape}")
    steps = np.diff(t)
    quats = np.empty((n, 4))
    rates = np.empty((n, 3))
    for k in range(n):
        quats[k] = plant.pose.as_quat()
        dt_k = steps[k - 1] if k > 0 else steps[0]
        seen = plant.pose if measure is None else measure(plant.pose)
        rates[k] = controller.update(rot_ref[k], omega_ref[k], seen, dt_k)
        plant.step(rates[k], steps[k] if k < n - 1 else steps[-1])
    rot = Rotation.from_quat(quats)
    err = (rot_ref * rot.inv()).as_rotvec()
    return TrackingResult(t=t, rot_ref=rot_ref, rot=rot, rates=rates, error=err,
                          geodesic=np.linalg.norm(err, axis=1))
