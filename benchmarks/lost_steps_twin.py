"""Lost steps on the twin: detection, attribution and repair, with and without faults.

A measurement script (not a benchmark module). For each device seed: one calibration session
(``experiments.run_calibration``), then the seed's 8 trials in closed loop on ``thesis``
hardware with our calibrated firmware (``spmctl+cal``), once with a fault file and once
without. The default fault: one random loss of 16-64 microsteps (random sign, actuator and
time, >= 3 s from the trajectory's ends) per session, ``[step_loss] per_session = 1,
microsteps = [16, 64], seed = 7`` (``spmctl run --faults`` reads the same file).

Per faulted session a loss counts as *found* when the host got a ``#W`` report on the same
actuator 0..0.5 s after it happened; any other report (in either run) is a false detection.
Closed-loop error: motion capture against the reference, geodesic p95 (rad), as
``spmctl run`` reports it ("external-closed").

    .venv/bin/python benchmarks/lost_steps_twin.py [--seeds 0 1 2] [--trials YT,...]
        [--faults FILE.toml] [--out runs/lost_steps] [--figure docs/figures/lost_steps.png]
        [--json]

Exit status 0 when every acceptance point holds (all found within 0.5 s on the right
actuator, no false detection, every faulted p95 <= 0.01 rad), 1 otherwise.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from spmctl.experiments import SuiteSettings, calibration_path, run_calibration, run_suite
from spmctl.trajectory import SEED_TRIALS
from spmctl.twin.faults import faults_from_dict, load_faults

DEFAULT_FAULTS = {"step_loss": {"per_session": 1, "microsteps": [16, 64], "seed": 7}}
LATENCY_S = 0.5
P95_LIMIT = 0.01


def judge(outcome, latency_s: float = LATENCY_S) -> dict:
    """One session's verdict: found / missed / false detections, latency, p95."""
    f = outcome.faults or {"injected": [], "detected": []}
    det = list(f["detected"])
    found, latencies = 0, []
    for inj in f["injected"]:
        hit = next((d for d in det if d["actuator"] == inj["actuator"] and
                    0.0 <= d["t_s"] - inj["t_s"] <= latency_s), None)
        if hit is not None:
            found += 1
            latencies.append(hit["t_s"] - inj["t_s"])
            det.remove(hit)
    err = outcome.errors.get("external-closed", {}).get("geodesic", {})
    return {"trial": outcome.trial, "outcome": outcome.outcome,
            "injected": f["injected"], "detected": f["detected"], "found": found,
            "missed": len(f["injected"]) - found, "false": len(det),
            "latency_s": latencies, "p95": err.get("p95")}


def run(seeds, trials, spec, out: Path, workers: int) -> dict:
    rows = {"faults": [], "clean": []}
    for seed in seeds:
        base = SuiteSettings(trials=trials, modes=("external-closed",), preset="thesis",
                             firmwares=("spmctl+cal",), seed=seed, workers=workers,
                             out=out / f"seed{seed}")
        t0 = time.perf_counter()
        run_calibration(base)
        cal = calibration_path(base)
        for name, faults in (("faults", spec), ("clean", None)):
            st = SuiteSettings(trials=trials, modes=("external-closed",), preset="thesis",
                               firmwares=("spmctl+cal",), seed=seed, workers=workers,
                               out=out / f"seed{seed}" / name, faults=faults,
                               calibration_file=cal)
            for r in run_suite(st):
                v = judge(r)
                v["seed"] = seed
                rows[name].append(v)
        print(f"seed {seed}: {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    return rows


def summary(rows: dict) -> dict:
    f, c = rows["faults"], rows["clean"]
    lat = [x for r in f for x in r["latency_s"]]
    p95f = [r["p95"] for r in f if r["p95"] is not None]
    p95c = [r["p95"] for r in c if r["p95"] is not None]
    s = {"sessions_with_faults": len(f), "sessions_clean": len(c),
         "injected": sum(len(r["injected"]) for r in f), "found": sum(r["found"] for r in f),
         "missed": sum(r["missed"] for r in f),
         "false_with_faults": sum(r["false"] for r in f),
         "false_clean": sum(len(r["detected"]) for r in c),
         "latency_max_s": max(lat) if lat else None,
         "p95_max_faults": max(p95f) if p95f else None,
         "p95_max_clean": max(p95c) if p95c else None,
         "incomplete": sum(r["outcome"] != "completed" or r["p95"] is None for r in f + c)}
    s["ok"] = (s["missed"] == 0 and s["false_with_faults"] == 0 and s["false_clean"] == 0
               and s["incomplete"] == 0 and s["p95_max_faults"] is not None
               and s["p95_max_faults"] <= P95_LIMIT)
    return s


def figure(rows: dict, path: Path) -> Path:
    import matplotlib.pyplot as plt

    f, c = rows["faults"], rows["clean"]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    labels = [f"{r['trial']}/{r['seed']}" for r in f]
    x = range(len(f))
    ax[0].bar([i - 0.2 for i in x], [r["p95"] or 0 for r in f], 0.4, label="one loss, repaired")
    ax[0].bar([i + 0.2 for i in x], [r["p95"] or 0 for r in c], 0.4, label="no fault")
    ax[0].axhline(P95_LIMIT, color="k", lw=0.8, ls="--")
    ax[0].set_xticks(list(x), labels, rotation=90, fontsize=6)
    ax[0].set_ylabel("external closed-loop p95 (rad)")
    ax[0].legend(fontsize=7)
    inj = [(r["injected"][0]["microsteps"], r["detected"][0]["microsteps"]) for r in f
           if r["injected"] and r["detected"]]
    ax[1].scatter([a for a, _ in inj], [b for _, b in inj], s=12)
    lim = max([abs(v) for p in inj for v in p] + [64]) * 1.1
    ax[1].plot([-lim, lim], [-lim, lim], "k-", lw=0.5)
    ax[1].set_xlabel("injected loss (microsteps, rotor - count)")
    ax[1].set_ylabel("estimated (microsteps)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--trials", default=",".join(SEED_TRIALS))
    ap.add_argument("--faults", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=Path("runs/lost_steps"))
    ap.add_argument("--workers", type=int, default=0)
    ap.add_argument("--figure", type=Path, default=None)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    spec = load_faults(a.faults) if a.faults else faults_from_dict(DEFAULT_FAULTS)
    rows = run(a.seeds, tuple(t.strip().upper() for t in a.trials.split(",")), spec, a.out,
               a.workers)
    s = summary(rows)
    if a.figure:
        figure(rows, a.figure)
    if a.json:
        print(json.dumps({"summary": s, "sessions": rows}, indent=1, default=float))
    else:
        for r in rows["faults"]:
            print(f"{r['seed']} {r['trial']:5s} injected {r['injected']} detected "
                  f"{r['detected']} p95 {r['p95']:.4f}" if r["p95"] is not None else r)
        for r in rows["clean"]:
            if r["detected"]:
                print(f"FALSE {r['seed']} {r['trial']} {r['detected']}")
        print(json.dumps(s, indent=1))
    return 0 if s["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
