"""Motion cueing: the MPC against the classical filter, and how much faster than real time

Both modes cue each manoeuvre for the default test object (profile ``brake-controller``) within
the same device limits; the fidelity measure is the RMS of the horizontal specific-force error
the test object feels (through the kinematics) against the vehicle's. The realtime factor is
recording seconds cued per wall-clock second (median over repeats; the workspace table, built
once per geometry, is outside the timing). Rerun: ``python benchmarks/run.py --only cueing``.
"""

from __future__ import annotations

import time

import numpy as np

from spmctl.cueing import cue, manoeuvre

TITLE = "Motion cueing: MPC vs classical, realtime factor"
G = 9.80665


def run(quick: bool = False) -> list[dict]:
    rows = []
    repeats = 2 if quick else 5
    for name in ("braking-0.5g", "braking-0.8g", "braking-0.5g-hold7s", "lane-change",
                 "turn", "hill-start"):
        veh = manoeuvre(name).vehicle
        res, walls = {}, {}
        for mode in ("classical", "mpc"):
            w = []
            for _ in range(repeats):
                t0 = time.perf_counter()
                res[mode] = cue(veh, "brake-controller", mode)
                w.append(time.perf_counter() - t0)
            walls[mode] = float(np.median(w))
        c = res["classical"].fidelity.force_rmse
        m = res["mpc"].fidelity.force_rmse
        gated = name in ("braking-0.5g", "braking-0.8g", "lane-change")
        rows.append({"section": "specific-force RMSE, brake-controller profile", "name": name,
                     "value": m / G, "unit": "g (mpc)",
                     "baseline": f"classical, {c / G:.4f} g", "ratio": c / max(m, 1e-12),
                     "target": "mpc <= 0.8x classical" if gated else "",
                     "met": (m <= 0.8 * c) if gated else None})
        rt = veh.duration / walls["mpc"]
        rows.append({"section": "realtime factor (recording s per wall s)", "name": name,
                     "value": rt, "unit": "x (mpc)",
                     "baseline": f"real time; classical {veh.duration / walls['classical']:.0f}x",
                     "ratio": rt, "target": "> 1x", "met": rt > 1.0})
    return [{k: v for k, v in r.items() if v is not None and v != ""} for r in rows]
