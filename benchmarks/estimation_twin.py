"""Estimators on the digital twin: geodesic error on open-loop YPRT, per hardware preset.

A measurement script (not a benchmark module): it runs the twin open loop along the seed's
YPRT trial (``run_open_loop``, 50 Hz, (45, 30, 30) deg/s ramps), takes the IMU samples the
firmware would read and feeds them to ``mekf`` and ``seed-ekf`` with the same inputs:

* yaw from forward kinematics as the device firmware makes it (``device/firmware.py``): on the
  last IMU sample of each 20 ms tick, ``CoaxialSPM.device().fpk(theta)`` of the nominal geometry
  with ``theta = origin + step * counts``, the counts at the tick carried back to the sample
  with the step rates in force (the firmware knows the rates it set); and, for comparison,
  the true yaw on the same samples;
* the lever arm the firmware knows (``settings.imu.lever_arm_m``); the gyro bias unknown to the
  filters (mekf estimates it; the seed's EKF has none).

Error: geodesic angle |log(R_true^-1 R_est)| (rad) at each IMU sample after the first
``--skip`` seconds of the trajectory, the truth interpolated (slerp) from the twin's 1 kHz record
to the sample's lab time. The estimate is of the sensor frame, so a mounting error of the
sensor stays in the figure.

    .venv/bin/python benchmarks/estimation_twin.py [--presets ideal realistic thesis]
        [--seed 1] [--skip 3] [--figure docs/figures/estimation_twin.png] [--json]

Also prints the cost of one ``Mekf.update`` call (µs), the way the device emulator calls it.

``--ab-baseline SRC`` instead times the MEKF's per-sample update of this tree against the
``spmctl`` package under SRC (e.g. main before a change: ``git archive <commit> src | tar -x
-C /tmp/base``, then ``--ab-baseline /tmp/base/src``) in the same run: the first preset's
twin inputs, each variant in its own process, ``--rounds`` rounds alternating A B A B, CPU time
(``time.process_time``) over the samples. Two call patterns: ``firmware`` (what
``device/firmware.py`` does per 20 ms tick: ``advance`` per sample, ``fuse_pose`` on the last
one, ``last`` read for the estimation log) and ``update`` (``Mekf.update`` per sample, yaw on
the last sample of each tick). Prints µs per sample and the ratio baseline / this tree.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from spmctl.estimation import estimate, make_estimator
from spmctl.kinematics.spm import CoaxialSPM
from spmctl.rotations import ypr_from_rotation
from spmctl.trajectory import trial
from spmctl.twin import DigitalTwin, run_open_loop


def twin_inputs(preset: str, seed: int = 1, trial_name: str = "YPRT",
                rest_s: float = 2.0) -> dict:
    """Run the twin open loop on ``trial_name``; returns the estimator inputs and the truth.

    Keys: t (N,) device s; t_true (N,) lab s; gyro, accel (N, 3); yaw_fk (N,) rad, NaN except
    on the last sample of each tick; yaw_true (N,) rad; truth Rotation (N); t_traj0: lab time
    of the trajectory's first tick; lever_arm_m (3,); gyro_bias0 (3,): the mean of the first
    200 gyro samples, as the firmware's homing measures the bias; truth_sensor: the true
    attitude of the sensor frame (truth times the drawn mounting rotation), for the
    estimator's own error without the mounting error no IMU-only estimator can see.

    The platform first rests ``rest_s`` at home (the firmware homes and runs its filter at
    rest before a session), then the trajectory runs.
    """
    tw = DigitalTwin(preset, seed=seed)
    traj = trial(trial_name)
    tw.advance(rest_s)
    run = run_open_loop(tw, traj)
    rec = tw.recording()
    imu, truth, upd = rec.imu, rec.truth, rec.updates
    # truth at each IMU sample's lab time
    slerp = Slerp(truth.t_true, truth.rotation)
    t_true = np.clip(imu.t_true, truth.t_true[0], truth.t_true[-1])
    r_true = slerp(t_true)
    # yaw as the firmware makes it: per tick, on the last sample read at that tick
    spm = CoaxialSPM.device()
    step = tw.settings.stepper.rad_per_step
    yaw_fk = np.full(len(imu), np.nan)
    ticks = upd.t_device
    last = np.searchsorted(imu.t_device, ticks, side="right") - 1  # last sample at each tick
    idx, theta = [], []
    for j in range(1, len(ticks)):
        k = last[j]
        if k < 0 or (j > 1 and k == last[j - 1]):
            continue
        speeds = upd.commanded[j - 1]  # in force since the previous tick
        counts = upd.counts[j] - speeds * (ticks[j] - imu.t_device[k])
        idx.append(k)
        theta.append(spm.actuator_origin + step * counts)
    poses = spm.fpk(np.array(theta))
    yaw_fk[np.array(idx)] = ypr_from_rotation(poses)[:, 0]
    t0 = upd.t_true[len(upd.t_true) - len(run.schedule.t_device)]
    return {"t": imu.t_device, "t_true": imu.t_true, "gyro": imu.gyro, "accel": imu.accel,
            "yaw_fk": yaw_fk, "yaw_true": ypr_from_rotation(r_true)[:, 0], "truth": r_true,
            "t_traj0": float(t0), "lever_arm_m": np.asarray(tw.settings.imu.lever_arm_m),
            "gyro_bias0": imu.gyro[:200].mean(axis=0),
            "truth_sensor": r_true * tw.imu.errors.mount}


def geodesic(est: Rotation, truth: Rotation) -> np.ndarray:
    return (truth.inv() * est).magnitude()


def run_methods(d: dict, skip_s: float = 3.0, mekf_settings: dict | None = None) -> dict:
    """mekf and seed-ekf with FK yaw and with true yaw; p95/mean/max of the geodesic error.

    mekf takes every IMU sample (the yaw on the last sample of each tick), as our firmware
    calls it; seed-ekf is called as the seed's firmware calls it: once per tick with the
    latest sample, the yaw of that tick, dt = 20 ms and the homing bias subtracted.
    """
    sel_all = d["t_true"] >= d["t_traj0"] + skip_s
    tick = np.isfinite(d["yaw_fk"])
    out = {}
    for yaw_name in ("yaw_fk", "yaw_true"):
        for method in ("mekf", "seed-ekf"):
            if method == "mekf":
                kw = {"lever_arm_m": tuple(d["lever_arm_m"]),
                      "initial_bias": tuple(d["gyro_bias0"])} | dict(mekf_settings or {})
                yaw = np.where(tick, d[yaw_name], np.nan)
                est = estimate(d["t"], d["gyro"], d["accel"], yaw, method=method, **kw)
                e = geodesic(est, d["truth"])
                sel = sel_all
            else:
                kw = {"dt_nominal": 0.02, "gyro_bias": tuple(d["gyro_bias0"])}
                est = estimate(d["t"][tick], d["gyro"][tick], d["accel"][tick],
                               d[yaw_name][tick], method=method, **kw)
                e = np.full(len(tick), np.nan)
                e[tick] = geodesic(est, d["truth"][tick])
                sel = sel_all & tick
            es = geodesic(est, d["truth_sensor"][tick] if method != "mekf"
                          else d["truth_sensor"])
            out[(method, yaw_name)] = {"p95": float(np.percentile(e[sel], 95)),
                                       "p95_sensor": float(np.percentile(
                                           es[sel[tick] if method != "mekf" else sel], 95)),
                                       "mean": float(np.mean(e[sel])),
                                       "max": float(np.max(e[sel])), "error": e}
    return out


def time_update(d: dict, n: int = 3000, repeats: int = 5) -> float:
    """µs per ``Mekf.update`` call (per-sample interface, as the firmware calls it), best of
    ``repeats`` passes over ``n`` samples."""
    t, g, a, y = d["t"], d["gyro"], d["accel"], d["yaw_fk"]
    n = min(n, len(t))
    yaws = [None if np.isnan(v) else float(v) for v in y[:n]]
    best = math.inf
    for _ in range(repeats):
        est = make_estimator("mekf", lever_arm_m=tuple(d["lever_arm_m"]))
        t0 = time.perf_counter()
        for k in range(n):
            est.update(t[k], g[k], a[k], yaws[k])
        best = min(best, (time.perf_counter() - t0) / n * 1e6)
    return best


_AB_CHILD = r"""
import json, math, sys, time
import numpy as np
from scipy.spatial.transform import Rotation
from spmctl.estimation import Mekf
d = np.load(sys.argv[1])
n, passes = int(sys.argv[2]), int(sys.argv[3])
t, g, a, y = d["t"][:n], d["gyro"][:n], d["accel"][:n], d["yaw_fk"][:n]
tick = np.isfinite(y)
yaws = [float(v) if k else None for v, k in zip(y, tick)]
poses = Rotation.from_quat(d["pose_quat"][:n])
pose_at = {k: poses[k] for k in np.flatnonzero(tick)}
kw = {"lever_arm_m": tuple(d["lever_arm_m"]), "initial_bias": tuple(d["gyro_bias0"])}
nan3 = (math.nan,) * 3

def firmware():
    est, log = Mekf(**kw), []
    t0 = time.process_time()
    for k in range(n):
        est.advance(float(t[k]), g[k], a[k])
        if tick[k]:
            est.fuse_pose(pose_at[k])
        st = est.last
        innov = tuple(st.pose_innovation) if st.pose_status != "absent" else nan3
        log.append((float(t[k]), *st.accel_innovation, st.accel_status, *innov, st.pose_nis,
                    st.pose_status))
    return time.process_time() - t0

def update():
    est = Mekf(**kw)
    t0 = time.process_time()
    for k in range(n):
        est.update(t[k], g[k], a[k], yaws[k])
    return time.process_time() - t0

out = {}
for name, fn in (("firmware", firmware), ("update", update)):
    fn()  # warm-up
    out[name] = sorted(fn() / n * 1e6 for _ in range(passes))
print(json.dumps(out))
"""


def ab_compare(d: dict, baseline_src: str, rounds: int = 5, n: int = 3000,
               passes: int = 3) -> dict:
    """µs per sample (CPU) of this tree's Mekf and of the one under ``baseline_src``, each in
    its own process, rounds alternating; returns per pattern the medians over rounds of each
    variant's best pass and the median of the per-round ratios baseline / new."""
    here = str(Path(__file__).resolve().parents[1] / "src")
    times = {"new": [], "base": []}
    with tempfile.TemporaryDirectory() as tmp:
        npz = os.path.join(tmp, "inputs.npz")
        np.savez(npz, t=d["t"], gyro=d["gyro"], accel=d["accel"], yaw_fk=d["yaw_fk"],
                 pose_quat=d["truth_sensor"].as_quat(), lever_arm_m=d["lever_arm_m"],
                 gyro_bias0=d["gyro_bias0"])
        for _ in range(rounds):
            for name, src in (("base", baseline_src), ("new", here)):
                env = dict(os.environ, PYTHONPATH=src)
                res = subprocess.run([sys.executable, "-c", _AB_CHILD, npz, str(n), str(passes)],
                                     env=env, capture_output=True, text=True, check=True)
                times[name].append(json.loads(res.stdout.strip().splitlines()[-1]))
    out = {}
    for pattern in ("firmware", "update"):
        base = [r[pattern][0] for r in times["base"]]
        new = [r[pattern][0] for r in times["new"]]
        out[pattern] = {"base_us": float(np.median(base)), "new_us": float(np.median(new)),
                        "ratio": float(np.median(np.array(base) / np.array(new))),
                        "ratios": [b / x for b, x in zip(base, new)]}
    return out


def figure(results: dict, data: dict, path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    presets = list(results)
    fig, axes = plt.subplots(len(presets), 1, figsize=(9, 2.6 * len(presets)), sharex=True,
                             squeeze=False)
    for ax, p in zip(axes[:, 0], presets):
        d, r = data[p], results[p]
        tt = d["t_true"] - d["t_traj0"]
        ok = np.isfinite(r[("seed-ekf", "yaw_fk")]["error"])
        ax.semilogy(tt[ok], np.maximum(r[("seed-ekf", "yaw_fk")]["error"][ok], 1e-5), lw=0.7,
                    color="tab:red", label="seed-ekf (FK yaw)")
        ax.semilogy(tt, np.maximum(r[("mekf", "yaw_true")]["error"], 1e-5), lw=0.7,
                    color="tab:gray", label="mekf (true yaw)")
        ax.semilogy(tt, np.maximum(r[("mekf", "yaw_fk")]["error"], 1e-5), lw=0.8,
                    color="tab:blue", label="mekf (FK yaw)")
        ax.axhline(0.005, color="k", ls="--", lw=0.7)
        ax.set_ylabel("geodesic error (rad)")
        ax.set_title(f"{p}: YPRT open loop, p95 mekf "
                     f"{r[('mekf', 'yaw_fk')]['p95'] * 1e3:.2f} mrad, seed-ekf "
                     f"{r[('seed-ekf', 'yaw_fk')]['p95'] * 1e3:.0f} mrad", fontsize=9)
        ax.set_xlim(0, tt.max())
        ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].legend(fontsize=8, loc="upper right", ncol=3)
    axes[-1, 0].set_xlabel("time from trajectory start (s, lab)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", nargs="+", default=["ideal", "realistic", "thesis"])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--skip", type=float, default=3.0, help="s of trajectory left out")
    ap.add_argument("--figure", default=None)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--ab-baseline", default=None, metavar="SRC",
                    help="time this tree's MEKF update against the spmctl under SRC instead")
    ap.add_argument("--rounds", type=int, default=5, help="A/B rounds (--ab-baseline)")
    args = ap.parse_args(argv)
    if args.ab_baseline:
        ab = ab_compare(twin_inputs(args.presets[0], args.seed), args.ab_baseline, args.rounds)
        if args.json:
            print(json.dumps(ab, indent=1))
            return
        print(f"MEKF per-sample CPU, {args.presets[0]} twin inputs, {args.rounds} rounds A/B "
              f"(baseline {args.ab_baseline})")
        for pattern, r in ab.items():
            print(f"{pattern:<9} baseline {r['base_us']:7.1f} µs  this tree {r['new_us']:7.1f} µs"
                  f"  ratio {r['ratio']:.2f}x (rounds: "
                  f"{', '.join(f'{x:.2f}' for x in r['ratios'])})")
        return
    results, data = {}, {}
    for p in args.presets:
        data[p] = twin_inputs(p, args.seed)
        results[p] = run_methods(data[p], args.skip)
    us = time_update(data[args.presets[0]])
    if args.json:
        print(json.dumps({p: {f"{m}/{y}": {k: v for k, v in r.items() if k != "error"}
                              for (m, y), r in res.items()} for p, res in results.items()}
                         | {"mekf_update_us": us}, indent=1))
    else:
        print(f"YPRT open loop, seed {args.seed}, error after {args.skip:g} s "
              "(geodesic, rad: p95 / mean / max)")
        print("(sensor: p95 against the sensor frame's true attitude, mounting error removed)")
        print(f"{'preset':<10} {'method':<9} {'FK yaw (firmware): p95 mean max sensor':>40} "
              f"{'true yaw: p95 sensor':>22}")
        for p, res in results.items():
            for m in ("mekf", "seed-ekf"):
                a, b = res[(m, "yaw_fk")], res[(m, "yaw_true")]
                print(f"{p:<10} {m:<9} {a['p95']:9.4f} {a['mean']:9.4f} {a['max']:9.4f} "
                      f"{a['p95_sensor']:9.4f} {b['p95']:10.4f} {b['p95_sensor']:10.4f}")
        print(f"Mekf.update: {us:.0f} µs per call")
    if args.figure:
        figure(results, data, args.figure)


if __name__ == "__main__":
    main()
