"""One call from a vehicle recording to a trajectory the device plays: ``cue``.

recording -> low-pass and resample at the firmware's 50 Hz tick -> the mode's cue (classical
filter or optimisation) -> the device's limits -> the kinematic check -> the fidelity of what
the object on the platform feels. ``write_trajectory_csv`` writes the trajectory atomically in
the format ``trajectory.from_csv`` reads (``spmctl stream --trajectory``,
``spmctl simulate --trajectory``).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from spmctl.cueing.classical import LIMIT_KINDS, Cue, classical, finish, limit_tilt_rate, \
    platform_rotation
from spmctl.cueing.envelope import DeviceEnvelope
from spmctl.cueing.fidelity import Fidelity, felt_motion, fidelity
from spmctl.cueing.mpc import optimal
from spmctl.cueing.profiles import CueingProfile, profile as named_profile
from spmctl.cueing.vehicle import VehicleMotion
from spmctl.errors import CueingError, SpmError
from spmctl.files import OutputError, atomic_write, save_figure, write_text
from spmctl.trajectory import Trajectory
from spmctl.units import TICK_S

__all__ = ["CueResult", "cue", "MODES", "write_trajectory_csv", "cue_fidelity"]

MODES = ("classical", "mpc")


@dataclass(frozen=True)
class CueResult:
    """A cue and how well it does: ``trajectory`` (what the device plays), ``fidelity``
    (through the kinematics), ``vehicle`` (the recording as cued, 50 Hz), ``cue`` (rotations,
    limit activity, the kinematic check), ``wall_s`` (cueing time), ``info`` (solver)."""

    cue: Cue
    vehicle: VehicleMotion
    fidelity: Fidelity
    wall_s: float
    info: dict = field(default_factory=dict)

    @property
    def trajectory(self) -> Trajectory:
        return self.cue.trajectory

    @property
    def realtime_factor(self) -> float:
        """Recording seconds cued per wall-clock second."""
        return self.vehicle.duration / max(self.wall_s, 1e-9)

    def to_dict(self) -> dict:
        return {
            "recording": self.vehicle.name,
            "form": self.vehicle.form,
            "notes": list(self.vehicle.notes),
            "mode": self.cue.mode,
            "profile": self.cue.profile.to_dict(),
            "samples": len(self.trajectory),
            "duration_s": self.trajectory.duration,
            "wall_s": self.wall_s,
            "realtime_factor": self.realtime_factor,
            "fidelity": self.fidelity.metrics(),
            "device_check": self.cue.check.to_dict(),
            "max_tilt_deg": float(np.degrees(np.max(
                np.arccos(np.clip(self.cue.rotation.inv().apply([0, 0, 1.0])[:, 2], -1, 1))))),
            "solver": self.info,
        }

    def to_pandas(self):
        df = self.fidelity.to_pandas()
        for k, a in enumerate(("yaw", "pitch", "roll")):
            df[f"platform_{a}_rad"] = self.trajectory.ypr[:, k]
        return df

    def plot(self, others: tuple[Fidelity, ...] = ()):
        """The fidelity figure (``Fidelity.plot``)."""
        return self.fidelity.plot(others=others)

    def write_report(self, out: str | Path, others: tuple[Fidelity, ...] = ()) -> list[Path]:
        """fidelity.png, fidelity.csv and cue.json into the folder ``out`` (created)."""
        import matplotlib.pyplot as plt

        out = Path(out)
        fig = self.plot(others)
        try:
            png = save_figure(fig, out / "fidelity.png", dpi=110)
        finally:
            plt.close(fig)
        csv = write_text(out / "fidelity.csv", self.to_pandas().to_csv(index=False))
        doc = self.to_dict()
        if others:
            doc["compared"] = [o.metrics() for o in others]
        js = write_text(out / "cue.json", json.dumps(doc, indent=2))
        return [png, csv, js]


def cue_fidelity(label: str, cue_: Cue, veh: VehicleMotion) -> Fidelity:
    """What the object feels on the cue's trajectory (through the kinematics) vs ``veh``."""
    prof = cue_.profile
    f, w = felt_motion(cue_.trajectory.t, cue_.rotation, prof.lever_arm_m, prof.mount_yaw_deg)
    return fidelity(label, cue_.trajectory.t, veh.specific_force, veh.omega_body, f, w,
                    cue_.active, LIMIT_KINDS)


def cue(vehicle: VehicleMotion, profile: CueingProfile | str = "brake-controller",
        mode: str = "classical", envelope: DeviceEnvelope | None = None) -> CueResult:
    """Cue ``vehicle`` for the test object of ``profile`` in ``mode`` ("classical" or "mpc")
    within ``envelope`` (default: the seed's device). Raises ``CueingError``/``ConfigError``
    on bad input; never returns a trajectory that fails the device check."""
    prof = named_profile(profile) if isinstance(profile, str) else profile
    if not isinstance(prof, CueingProfile):
        raise CueingError(f"profile must be a name or a CueingProfile, got {profile!r}")
    if mode not in MODES:
        raise CueingError(f"unknown mode {mode!r}; choose one of {', '.join(MODES)}")
    env = envelope or DeviceEnvelope()
    env.tilt_table()  # the workspace table is built once per geometry, outside the timing
    t0 = time.perf_counter()
    veh = vehicle.resample(1.0 / TICK_S, prof.input_cutoff_hz)
    if len(veh) < 3:
        raise CueingError(f"vehicle recording '{vehicle.name}' is shorter than 3 ticks")
    dt = TICK_S
    info: dict = {}
    tilt_hit = None
    if mode == "classical":
        u, extra, rate_hit = classical(veh, prof, dt)
    else:
        u, extra, info, at = optimal(veh, prof, env, dt)
        u, rate_hit = limit_tilt_rate(u, prof.tilt_rate_limit, dt)
        rate_hit |= at[:, 1]
        tilt_hit = at[:, 0]
    rot = platform_rotation(u, extra, prof)
    try:
        c = finish(vehicle.name, veh.t, rot, rate_hit, env, mode, prof, tilt_hit)
    except SpmError as exc:
        raise CueingError(f"cannot cue '{vehicle.name}': {exc}") from None
    wall = time.perf_counter() - t0
    fid = cue_fidelity(f"{mode}, {prof.name}", c, veh)
    return CueResult(c, veh, fid, wall, info)


def write_trajectory_csv(traj: Trajectory, path: str | Path) -> Path:
    """Write ``traj`` as ``t, yaw, pitch, roll, yaw_rate, pitch_rate, roll_rate`` (s, rad,
    rad/s) to ``path`` atomically: a temporary file in the same folder, then a rename, so a
    reader never sees half a file and an old file survives a failed write."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise CueingError(f"cannot write {path}: folder {folder} does not exist")
    data = np.column_stack([traj.t, traj.ypr, traj.ypr_rate])
    try:
        with atomic_write(path, "w", newline="") as fh:
            fh.write("t,yaw,pitch,roll,yaw_rate,pitch_rate,roll_rate\n")
            np.savetxt(fh, data, delimiter=",", fmt="%.9f")
    except OutputError as exc:
        raise CueingError(str(exc)) from None
    return path
