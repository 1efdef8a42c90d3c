"""Kinematics: forward kinematics against the seed's method, and batch throughput.

Run through ``python benchmarks/run.py`` (which pins numpy to one thread before importing it).

What is measured, all on the device geometry (alpha1, alpha2, beta) = (50°, 75°, 100°) and on
poses drawn once from a fixed seed (uniform yaw in [-pi, pi), tilt direction uniform, tilt
angle uniform in [0°, 40°], kept only when reachable):

* Per solve, on the same ``n_poses`` poses: the seed's method (``seed_fpk.SeedFPK``) as it was
  and with mirror-image and upside-down solutions filtered out, our ``CoaxialSPM.fpk(theta)``
  without a guess (cold) and ``fpk(theta, guess=...)`` from the true pose turned by 1° about a
  random axis (warm). A pose counts as correct when the geodesic angle to the truth is below
  1e-6 rad. Times are wall-clock per call (``time.perf_counter``): each pose is solved
  ``repeats`` times and the median kept, then the median and 95th percentile over the poses are
  reported. The four methods are timed pose by pose, interleaved, so that load from other jobs
  on a shared machine falls on all of them alike.
  The seed's acceptance check runs ``seed_fpk.SeedFPK.ipk_matrix``, a closed form equivalent to
  ``CoaxialSPM.ipk`` written on raw matrices (a mirror image is not a ``Rotation``); it skips the
  seed's yaw-pitch-roll unwinding, so the baseline is if anything faster than the seed's code.
  Which start the seed accepts is sensitive to rounding (a 1e-15 rad change of the actuator
  angles changed the accepted start on 8 of 30 poses in our check), so the split between mirror
  and upside-down failures moves between library versions; the fraction correct stays near half.
  Beside wall time each median row notes the process's CPU time; where the two agree, the
  spread between runs on a shared machine comes from contention for the core and its caches
  (which slows every method), not from waiting for the core.
* Batch throughput (poses/s), ``n_batch`` poses in one vectorised call, median over repeats:
  ``fpk`` cold and warm (guess 1° off), and ``ipk``. Compared with the reference figures of the
  fastest open SPM implementation (a compiled Rust library, one pose per call,
  single-threaded: 16 µs per forward and 0.44 µs per inverse solve); those figures are quoted,
  not measured in this run.
"""

from __future__ import annotations

import gc
import math
import time
from collections import Counter
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from seed_fpk import SeedFPK
from spmctl import CoaxialSPM, KinematicsError
from spmctl.rotations import geodesic_error

__all__ = ["BenchConfig", "random_reachable_poses", "perturb", "run"]

TITLE = "Kinematics: forward kinematics vs the seed, batch throughput"
GEOMETRY_DEG = (50.0, 75.0, 100.0)
MAX_TILT = math.radians(40.0)  # rad
WARM_OFFSET = math.radians(1.0)  # rad, how far the warm-start guess is from the truth
CORRECT_TOL = 1e-6  # rad, geodesic angle to the truth
# Reference figures of the compiled Rust SPM library (one pose per call, one thread).
RUST_FPK_S = 16e-6  # s per forward solve (quoted)
RUST_FPK_RATE = 61_000.0  # poses/s (quoted)
RUST_IPK_S = 0.44e-6  # s per inverse solve (quoted)
RUST_IPK_RATE = 2_300_000.0  # poses/s (quoted)
TARGET_WARM_SPEEDUP = 50.0  # x over the seed's median
TARGET_FPK_RATE = 100_000.0  # poses/s
TARGET_IPK_RATE = 3_000_000.0  # poses/s


@dataclass(frozen=True)
class BenchConfig:
    """Sizes of one run.

    n_poses: poses in the per-solve comparison (>= 200 as issue 2 asks).
    n_batch: poses per batch call.
    seed_repeats, single_repeats: timings per pose for the seed's method and for ours (median).
    batch_repeats: timed batch calls (median).
    seed: the random seed of the pose draw (int).
    """

    n_poses: int = 400
    n_batch: int = 100_000
    seed_repeats: int = 3
    single_repeats: int = 9
    batch_repeats: int = 7
    seed: int = 20_240_602

    def __post_init__(self):
        for name in ("n_poses", "n_batch", "seed_repeats", "single_repeats", "batch_repeats"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")


QUICK = BenchConfig(n_poses=200, n_batch=100_000, seed_repeats=1, single_repeats=5,
                    batch_repeats=3)
FULL = BenchConfig()


def random_reachable_poses(model: CoaxialSPM, n: int, rng: np.random.Generator,
                           max_tilt: float = MAX_TILT) -> Rotation:
    """``n`` reachable orientations: uniform yaw, uniform tilt direction, tilt uniform in
    [0, max_tilt] rad (R = R_tilt * Rz(yaw)). Draws in blocks until ``n`` are reachable."""
    if n < 1:
        raise ValueError(f"n must be positive, got {n!r}")
    kept: list[np.ndarray] = []
    have = 0
    while have < n:
        m = max(64, 2 * (n - have))
        yaw = rng.uniform(-np.pi, np.pi, m)
        direction = rng.uniform(0.0, 2.0 * np.pi, m)
        tilt = rng.uniform(0.0, max_tilt, m)
        axis = np.stack([np.cos(direction), np.sin(direction), np.zeros(m)], axis=-1)
        rot = (Rotation.from_rotvec(tilt[:, None] * axis)
               * Rotation.from_rotvec(yaw[:, None] * np.array([0.0, 0.0, 1.0])))
        ok = model.is_reachable(rot)
        kept.append(rot.as_quat()[ok])
        have += int(np.count_nonzero(ok))
    return Rotation.from_quat(np.concatenate(kept)[:n])


def perturb(rot: Rotation, angle: float, rng: np.random.Generator) -> Rotation:
    """Each orientation turned by exactly ``angle`` rad about a uniformly random base-frame axis."""
    axis = rng.normal(size=(len(rot), 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return Rotation.from_rotvec(angle * axis) * rot


def _timed(fn, repeats: int) -> tuple[float, float, object]:
    """Median wall time and median CPU time of this process (s) over ``repeats`` calls of fn(),
    with the garbage collector off; and the last result. CPU time leaves out the time the
    process waited for the core, so it is the steadier figure on a shared machine."""
    wall, cpu = [], []
    out = None
    enabled = gc.isenabled()
    gc.disable()
    try:
        for _ in range(repeats):
            c0 = time.process_time()
            t0 = time.perf_counter()
            out = fn()
            t1 = time.perf_counter()
            c1 = time.process_time()
            wall.append(t1 - t0)
            cpu.append(c1 - c0)
    finally:
        if enabled:
            gc.enable()
    return float(np.median(wall)), float(np.median(cpu)), out


def _classify_seed(result_matrix, truth: Rotation) -> str:
    """'correct', 'mirror', 'upside-down', 'wrong' (another proper, upright pose) or 'none'."""
    if result_matrix is None:
        return "none"
    if np.linalg.det(result_matrix) <= 0.0:
        return "mirror"
    if result_matrix[2, 2] <= 0.0:
        return "upside-down"
    err = float(geodesic_error(truth, Rotation.from_matrix(result_matrix)))
    return "correct" if err < CORRECT_TOL else "wrong"


def _per_solve(model: CoaxialSPM, cfg: BenchConfig, rng: np.random.Generator) -> dict:
    """Time the four methods pose by pose, interleaved, so that load from other jobs on a
    shared machine falls on all of them alike."""
    truth = random_reachable_poses(model, cfg.n_poses, rng)
    theta = model.ipk(truth)
    guesses = perturb(truth, WARM_OFFSET, rng)
    seeds = {"seed": SeedFPK(model, filtered=False),
             "seed-filtered": SeedFPK(model, filtered=True)}
    labels = ("seed", "seed-filtered", "ours cold", "ours warm")
    out = {label: {"times": [], "cpu": [], "kinds": Counter(), "calls": []} for label in labels}

    def ours(j: int, guess):
        try:
            return model.fpk(theta[j], guess=guess)
        except KinematicsError:
            return None

    for j in range(cfg.n_poses):
        for label, solver in seeds.items():
            t, c, res = _timed(lambda: solver.solve(theta[j]), cfg.seed_repeats)
            out[label]["times"].append(t)
            out[label]["cpu"].append(c)
            out[label]["kinds"][_classify_seed(res.matrix, truth[j])] += 1
            out[label]["calls"].append(res.n_calls)
        for label, guess in (("ours cold", None), ("ours warm", guesses[j])):
            t, c, res = _timed(lambda: ours(j, guess), cfg.single_repeats)
            out[label]["times"].append(t)
            out[label]["cpu"].append(c)
            if res is None:
                out[label]["kinds"]["none"] += 1
            else:
                err = float(geodesic_error(truth[j], res))
                out[label]["kinds"]["correct" if err < CORRECT_TOL else "wrong"] += 1
    for label in labels:
        out[label]["times"] = np.array(out[label]["times"])
        out[label]["cpu"] = np.array(out[label]["cpu"])
        out[label]["calls"] = np.array(out[label]["calls"])
        if label.startswith("ours"):
            del out[label]["calls"]
    return out


def _batch(model: CoaxialSPM, cfg: BenchConfig, rng: np.random.Generator) -> dict:
    truth = random_reachable_poses(model, cfg.n_batch, rng)
    theta = model.ipk(truth)
    guesses = perturb(truth, WARM_OFFSET, rng)
    res = {}
    for label, fn in (("fpk cold", lambda: model.fpk(theta)),
                      ("fpk warm", lambda: model.fpk(theta, guess=guesses)),
                      ("ipk", lambda: model.ipk(truth))):
        t, _, value = _timed(fn, cfg.batch_repeats)
        if label == "ipk":
            correct = float(np.mean(np.all(np.abs(value - theta) < 1e-12, axis=1)))
        else:
            correct = float(np.mean(geodesic_error(truth, value) < CORRECT_TOL))
        res[label] = {"time": t, "rate": cfg.n_batch / t, "correct": correct}
    return res


def _us(seconds: float) -> float:
    return seconds * 1e6


def run(quick: bool) -> list[dict]:
    """Run the kinematics benchmark; rows as described in ``benchmarks/run.py``."""
    cfg = QUICK if quick else FULL
    model = CoaxialSPM.from_degrees(*GEOMETRY_DEG)
    rng = np.random.default_rng(cfg.seed)
    single = _per_solve(model, cfg, rng)
    batch = _batch(model, cfg, rng)

    rows: list[dict] = []
    sec1 = (f"Forward kinematics per solve: {cfg.n_poses} random reachable poses (tilt <= 40°, "
            f"any yaw, seed {cfg.seed}), median of {cfg.seed_repeats} (seed) / "
            f"{cfg.single_repeats} (ours) timings per pose")
    seed_med = float(np.median(single["seed"]["times"]))
    seed_p95 = float(np.percentile(single["seed"]["times"], 95))
    seed_desc = f"seed, median {_us(seed_med):.0f} µs"
    seed_cpu_med = float(np.median(single["seed"]["cpu"]))
    for label in ("seed", "seed-filtered", "ours cold", "ours warm"):
        d = single[label]
        k = d["kinds"]
        frac = 100.0 * k["correct"] / cfg.n_poses
        note = ", ".join(f"{name} {k[name]}" for name in
                         ("mirror", "upside-down", "wrong", "none") if k[name]) or "all correct"
        is_ours = label.startswith("ours")
        rows.append({
            "section": sec1, "name": f"{label}: correct poses", "value": frac, "unit": "%",
            "target": "100 %" if is_ours else None,
            "met": (k["correct"] == cfg.n_poses) if is_ours else None,
            "note": note,
        })
        med = float(np.median(d["times"]))
        p95 = float(np.percentile(d["times"], 95))
        cpu_med = float(np.median(d["cpu"]))
        extra = f"CPU time: median {_us(cpu_med):.1f} µs"
        if label != "seed":
            extra += f" ({seed_cpu_med / cpu_med:.1f}× vs seed's {_us(seed_cpu_med):.0f} µs)"
        if "calls" in d:
            extra += (f"; fsolve calls per solve: median {np.median(d['calls']):.0f}, "
                      f"max {np.max(d['calls'])}")
        rows.append({
            "section": sec1, "name": f"{label}: median time per solve", "value": _us(med),
            "unit": "µs", "baseline": seed_desc if label != "seed" else None,
            "ratio": seed_med / med if label != "seed" else None,
            "target": f">= {TARGET_WARM_SPEEDUP:.0f}x" if label == "ours warm" else None,
            "met": (seed_med / med >= TARGET_WARM_SPEEDUP) if label == "ours warm" else None,
            "note": extra,
        })
        rows.append({
            "section": sec1, "name": f"{label}: 95th-percentile time per solve",
            "value": _us(p95), "unit": "µs",
            "baseline": f"seed, p95 {_us(seed_p95):.0f} µs" if label != "seed" else None,
            "ratio": seed_p95 / p95 if label != "seed" else None,
        })
    warm_med = float(np.median(single["ours warm"]["times"]))
    rows.append({
        "section": sec1, "name": "ours warm: median time per solve vs the Rust library",
        "value": _us(warm_med), "unit": "µs", "baseline": "Rust, 16 µs per forward solve",
        "ratio": RUST_FPK_S / warm_med,
        "note": "one Python call per pose; reference figure quoted, not measured here",
    })

    sec2 = (f"Batch throughput, one core: {cfg.n_batch} poses per call, median of "
            f"{cfg.batch_repeats} calls; baseline = the Rust library's quoted figures "
            "(one pose per call, single-threaded)")
    for label, ref_s, ref_rate, target in (
            ("fpk cold", RUST_FPK_S, RUST_FPK_RATE, TARGET_FPK_RATE),
            ("fpk warm", RUST_FPK_S, RUST_FPK_RATE, TARGET_FPK_RATE),
            ("ipk", RUST_IPK_S, RUST_IPK_RATE, TARGET_IPK_RATE)):
        d = batch[label]
        rows.append({
            "section": sec2, "name": f"batch {label}", "value": d["rate"], "unit": "poses/s",
            "baseline": f"Rust, {ref_rate:,.0f} poses/s ({_us(ref_s):g} µs per pose)",
            "ratio": d["rate"] / ref_rate, "target": f">= {target:,.0f} poses/s",
            "met": d["rate"] >= target,
            "note": f"{_us(d['time']) / 1e3:.1f} ms per call; {100 * d['correct']:.2f} % correct"
                    + (" (guess 1° off)" if label == "fpk warm" else ""),
        })
    return rows
