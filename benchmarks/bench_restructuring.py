"""Before and after the restructuring (issue 9): the same work, this tree against the commit
before it, in the same run.

The restructuring moved code (rotations/, calibration/, protocol/, hardware.py, policies) and
must not make anything slower. Each workload runs in a fresh process on either side: this
tree's ``src/`` and the baseline commit's ``src/`` (``git archive``, default ``BASELINE``, main
just before the first restructuring commit), alternating sides ``repeats`` times; a row gives
the best CPU seconds over those processes (``time.process_time``: steadier than wall time on a
shared machine; the best, as ``timeit`` takes it, because this virtual machine's speed varies by
tens of per cent from one second to the next) and the ratio baseline / this tree (> 1: faster
now), with the medians' ratio in the note. Workloads, on the device geometry and a fixed
pose draw:

* batch ``fpk`` cold (no guess) and warm (guess 1° off), 100 000 poses in one call;
* batch ``ipk``, 1 000 000 poses in one call;
* single warm ``fpk`` (what a 50 Hz loop calls), 2000 calls;
* the twin's open-loop YPRT on the ``realistic`` preset (20 s of lab time, 1 kHz physics, IMU,
  mocap; what ``spmctl simulate`` runs);
* the MEKF over 20 s of 208 Hz IMU samples (``estimation.estimate``), with the two settings
  whose defaults issue 11 changed (``gyro_noise``, ``gyro_rate_noise``) set to the old defaults
  on both sides, so that both compute the same filter.

Each process runs its workload four times and keeps the fastest (the first warms caches).

Both sides must compute the same numbers: a digest of each workload's output is compared and
the last row says whether every one agreed (to 1e-9). Run alone:
``.venv/bin/python benchmarks/bench_restructuring.py [--quick] [--baseline COMMIT]``.
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TITLE = "Before and after the restructuring (issue 9): same work, same run"
BASELINE = "35290b7"
"""main just before c9b76da, the first restructuring commit (hardware interface, layers)."""
_ROOT = Path(__file__).resolve().parents[1]
WORKLOADS = ("fpk batch cold", "fpk batch warm", "ipk batch", "fpk single warm",
             "twin open-loop YPRT", "MEKF 20 s at 208 Hz")


def _poses(n: int, seed: int = 20_240_602):
    """Reachable device poses (tilt <= 40°), the same on both sides: only numpy and scipy."""
    import numpy as np
    from scipy.spatial.transform import Rotation

    from spmctl import CoaxialSPM

    spm = CoaxialSPM.device()
    rng = np.random.default_rng(seed)
    m = 3 * n
    yaw = rng.uniform(-np.pi, np.pi, m)
    direction = rng.uniform(0.0, 2.0 * np.pi, m)
    tilt = rng.uniform(0.0, np.radians(40.0), m)
    axis = np.stack([np.cos(direction), np.sin(direction), np.zeros(m)], axis=-1)
    rot = Rotation.from_rotvec(tilt[:, None] * axis) * Rotation.from_euler("z", yaw[:, None])
    rot = rot[np.asarray(spm.is_reachable(rot))][:n]
    turn = rng.normal(size=(len(rot), 3))
    turn *= np.radians(1.0) / np.linalg.norm(turn, axis=1, keepdims=True)
    return spm, rot, Rotation.from_rotvec(turn) * rot


def _workload(name: str) -> tuple[float, list[float]]:
    """CPU seconds of one workload and a short digest of its output."""
    import numpy as np

    if name.startswith(("fpk", "ipk")):
        n = {"fpk batch cold": 100_000, "fpk batch warm": 100_000, "ipk batch": 1_000_000,
             "fpk single warm": 2000}[name]
        spm, rot, guess = _poses(n)
        theta = spm.ipk(rot)
        c0 = time.process_time()
        if name == "ipk batch":
            out = spm.ipk(rot)
        elif name == "fpk batch cold":
            out = spm.fpk(theta).as_quat()
        elif name == "fpk batch warm":
            out = spm.fpk(theta, guess=guess).as_quat()
        else:
            out = np.array([spm.fpk(theta[k], guess=guess[k]).as_quat() for k in range(n)])
        cpu = time.process_time() - c0
        out = np.asarray(out) * np.sign(np.asarray(out)[..., -1:]) if out.shape[-1] == 4 else out
        return cpu, [float(np.sum(out)), float(np.sum(np.abs(out)))]
    if name == "twin open-loop YPRT":
        from spmctl.trajectory import trial
        from spmctl.twin import DigitalTwin, run_open_loop

        c0 = time.process_time()
        twin = DigitalTwin("realistic", seed=0)
        run_open_loop(twin, trial("YPRT"))
        cpu = time.process_time() - c0
        counts = np.asarray(twin.step_counts(), dtype=float)
        return cpu, [float(twin.true_time_s()), *map(float, counts)]
    if name == "MEKF 20 s at 208 Hz":
        from scipy.spatial.transform import Rotation

        from spmctl.estimation import estimate

        rng = np.random.default_rng(5)
        t = np.arange(0.0, 20.0, 1.0 / 208.0)
        w = np.stack([0.4 * np.sin(0.7 * t), 0.3 * np.cos(0.5 * t), 0.2 * np.sin(0.3 * t)], 1)
        rot = Rotation.identity()
        accel = np.empty_like(w)
        for k in range(len(t)):
            accel[k] = rot.inv().apply([0.0, 0.0, 9.80665])
            rot = rot * Rotation.from_rotvec(w[k] / 208.0)
        gyro = w + rng.normal(0.0, 0.003, w.shape)
        accel = accel + rng.normal(0.0, 0.05, accel.shape)
        c0 = time.process_time()
        est = estimate(t, gyro, accel, method="mekf", gyro_noise=1e-3, gyro_rate_noise=0.0)
        cpu = time.process_time() - c0
        q = est.as_quat()
        return cpu, [float(np.sum(q * np.sign(q[:, -1:])))]
    raise ValueError(f"unknown workload {name!r}")


def _run_side(src: Path, name: str) -> dict:
    env = dict(os.environ, PYTHONPATH=str(src), OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
               MKL_NUM_THREADS="1")
    proc = subprocess.run([sys.executable, __file__, "--worker", name], env=env,
                          capture_output=True, text=True, check=False)
    if proc.returncode:
        raise RuntimeError(f"{name} under {src} failed: {proc.stderr.strip()[-400:]}")
    res = json.loads(proc.stdout.strip().splitlines()[-1])
    if not Path(res["spmctl"]).resolve().is_relative_to(src.resolve()):
        raise RuntimeError(f"{name} imported {res['spmctl']}, not the code in {src}")
    return res


def run(quick: bool = False, baseline: str = BASELINE) -> list[dict]:
    repeats = 1 if quick else 5
    load0 = os.getloadavg()[0]
    rows, same = [], True
    with tempfile.TemporaryDirectory(prefix="spmctl-baseline-") as tmp:
        tar = subprocess.run(["git", "-C", str(_ROOT), "archive", baseline, "src"],
                             capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=tar, check=True)
        sides = {"baseline": Path(tmp) / "src", "this tree": _ROOT / "src"}
        for name in WORKLOADS:
            got = {k: [] for k in sides}
            for _ in range(repeats):
                for k, src in sides.items():
                    got[k].append(_run_side(src, name))
            old = min(r["cpu_s"] for r in got["baseline"])
            new = min(r["cpu_s"] for r in got["this tree"])
            old_med = statistics.median(r["cpu_s"] for r in got["baseline"])
            new_med = statistics.median(r["cpu_s"] for r in got["this tree"])
            a, b = got["baseline"][0]["digest"], got["this tree"][0]["digest"]
            agree = len(a) == len(b) and all(abs(x - y) <= 1e-9 * max(1.0, abs(x))
                                             for x, y in zip(a, b))
            same &= agree
            rows.append({"name": f"{name}: CPU time", "value": new, "unit": "CPU s",
                         "baseline": f"{baseline}, {old:.3g} CPU s", "ratio": old / new,
                         "target": ">= 0.9x (no regression beyond noise)",
                         "met": old / new >= 0.9,
                         "note": f"best of {repeats} processes (medians {new_med:.3g} vs "
                                 f"{old_med:.3g} CPU s, {old_med / new_med:.2f}x); same output: "
                                 f"{'yes' if agree else 'NO'}"})
    note = f"load average {load0:.2f} -> {os.getloadavg()[0]:.2f}"
    rows.append({"name": "same output on both sides (every workload)", "value": float(same),
                 "unit": "bool", "target": "to 1e-9", "met": same, "note": note})
    return rows


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[1] == "--worker":
        import spmctl

        runs = [_workload(sys.argv[2]) for _ in range(4)]  # the first warms caches
        cpu, digest = min(r[0] for r in runs), runs[-1][1]
        print(json.dumps({"cpu_s": cpu, "digest": digest, "spmctl": spmctl.__file__}))
    else:
        base = sys.argv[sys.argv.index("--baseline") + 1] if "--baseline" in sys.argv \
            else BASELINE
        for row in run("--quick" in sys.argv, base):
            print(row)
