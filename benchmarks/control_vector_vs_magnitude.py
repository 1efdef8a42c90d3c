"""Vector PID vs the axis-angle magnitude PID on a mechanism with kinematic errors.

Reproduce (about 10 s):

    .venv/bin/python benchmarks/control_vector_vs_magnitude.py

Writes docs/figures/control_vector_vs_magnitude.png and prints the tables of docs/control.md.
The plant is ``spmctl.control.KinematicPlant``: the actuators integrate the commanded rates;
the true mechanism has link angles (51°, 74°, 101°) instead of the model's (50°, 75°, 100°),
actuator zero errors (0.5°, -0.4°, 0.3°) and a transmission ratio 3 % short (rate_scale 0.97).
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl import CoaxialSPM
from spmctl.control import (
    ClosedLoopController,
    KinematicPlant,
    MagnitudePIDController,
    OpenLoopController,
    PIDSettings,
    track,
)
from spmctl.trajectory import trial

NOM = CoaxialSPM.device()
TRUE = CoaxialSPM.from_degrees(51.0, 74.0, 101.0)
OFFSET = np.radians([0.5, -0.4, 0.3])
RATE_SCALE = 0.97
DT = 0.02
FIGURE = Path(__file__).resolve().parents[1] / "docs" / "figures" / "control_vector_vs_magnitude.png"


def controllers():
    return {
        "open loop": OpenLoopController(NOM),
        "P only (kp 3)": ClosedLoopController(NOM, PIDSettings(ki=0.0, integrator_limit=0.0)),
        "magnitude PID": MagnitudePIDController(NOM),
        "vector PID": ClosedLoopController(NOM),
    }


def plant(rot0: Rotation) -> KinematicPlant:
    return KinematicPlant(TRUE, NOM.ipk(rot0), actuator_offset=OFFSET, rate_scale=RATE_SCALE)


def yaw_ramp_experiment(duration=12.0, w=math.radians(45.0)):
    t = np.arange(0.0, duration + 1e-9, DT)
    r0 = Rotation.from_euler("ZYX", [0.0, 0.25, -0.17])
    rot_ref = Rotation.from_rotvec(np.outer(w * t, [0, 0, 1])) * r0
    omega = np.tile([0.0, 0.0, w], (len(t), 1))
    out = {}
    for name, ctl in controllers().items():
        res = track(ctl, plant(r0), t, rot_ref, omega)
        integ = getattr(getattr(ctl, "pid", None), "integral", None)
        out[name] = (res, integ)
    return t, out, (1 - RATE_SCALE) * w / RATE_SCALE


def trial_experiment(name="YPRT", sigma=0.0, seed=1):
    tr = trial(name)
    rows = {}
    for label, ctl in controllers().items():
        rng = np.random.default_rng(seed)
        measure = None
        if sigma > 0:
            def measure(rot, rng=rng):
                return Rotation.from_rotvec(rng.normal(0.0, sigma, 3)) * rot
        res = track(ctl, plant(tr.rotation[0]), tr.t, tr.rotation, tr.omega, measure=measure)
        g = res.geodesic[tr.t >= 4.0]  # after the first period
        rows[label] = (res, float(np.percentile(g, 95)), float(g.mean()), float(g.max()))
    return tr, rows


def main() -> int:
    t, ramp, i_true = yaw_ramp_experiment()
    late = t > t[-1] - 2.0
    print("Yaw ramp 45°/s at pitch 0.25, roll -0.17 rad, 12 s, 50 Hz; last 2 s:")
    print("| controller | mean error (rad) | max error (rad) | final integrator (rad/s) |")
    print("|---|---|---|---|")
    for name, (res, integ) in ramp.items():
        g = res.geodesic[late]
        integ_s = "-" if integ is None else np.array2string(np.atleast_1d(integ), precision=4)
        print(f"| {name} | {g.mean():.3g} | {g.max():.3g} | {integ_s} |")
    print(f"analytic: P-only error (1-s)w/(s kp) = {i_true / 3.0:.6g} rad; "
          f"vector integrator I_z = (1-s)w/s = {i_true:.6g} rad/s")

    tables = {}
    for sigma in (0.0, 0.002):
        _, rows = trial_experiment(sigma=sigma)
        tables[sigma] = rows
        print(f"\nYPRT (seed rates), t >= 4 s, measurement noise {sigma} rad per axis:")
        print("| controller | p95 (rad) | mean (rad) | max (rad) |")
        print("|---|---|---|---|")
        for name, (_, p95, mean, mx) in rows.items():
            print(f"| {name} | {p95:.4f} | {mean:.4f} | {mx:.4f} |")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    ax = axes[0]
    for name, (res, _) in ramp.items():
        ax.semilogy(res.t, np.maximum(res.geodesic, 1e-12), label=name)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("geodesic error (rad)")
    ax.set_title("Constant kinematic error: yaw ramp 45°/s\n(links +1°/-1°/+1°, "
                 "actuator zeros, transmission -3 %)")
    ax.set_ylim(1e-10, 1.0)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    ax = axes[1]
    for name, (res, p95, _, _) in tables[0.0].items():
        ax.plot(res.t, res.geodesic, label=f"{name} (p95 {p95:.3f})", lw=0.9)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("geodesic error (rad)")
    ax.set_title("YPRT at the seed's rates, same mechanism")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    FIGURE.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(FIGURE, dpi=120)
    print(f"\nwrote {FIGURE}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
