"""BROAD: the MEKF's settings chosen on some trials, reported on the others (6-D, no yaw).

A measurement script (not a benchmark module). The split is fixed by the recordings' own
labels: BROAD recorded each motion type in sessions "A" and "B"; the settings are chosen on
the A trials (01, 04, 08, 10, 26) and reported on the B trials (02, 14, 16, 18, 25), which
played no part in the choice. Criterion on the tuning trials: the smallest worst-case ratio
ours / VQF (inclination RMSE over the motion phases), rounded to 1 %, ties broken by the mean
inclination RMSE; VQF runs with
the vqf package's default settings on the same samples.

    .venv/bin/python benchmarks/broad_cv.py [--data ../shared/data/broad] [--json]
        [--candidates FILE.json]   # {name: {MekfSettings field: value}}; default: below
        [--later]                  # the second round of candidates (LATER), A trials only
        [--third]                  # the third round (THIRD), A trials only
        [--fourth]                 # the fourth round (FOURTH_B, FOURTH_C, or --candidates)
                                   # on the split TUNE4 / HELD4
        [--fifth]                  # the fifth round (FIFTH or --candidates) on the split
                                   # TUNE5 / HELD5; --data: the dataset's data_mat folder
        [--tune-only]              # score the tuning trials only (no held-out figures)
        [--vqf-cache FILE.json]    # VQF's figures, read if present, else computed and written
        [--figure FILE.png]        # the chosen setting's ratio to VQF per trial

Prints one table per set; exit status 0 when ours <= VQF on every held-out trial and the
held-out mean is below VQF's.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from spmctl.estimation import estimate
from spmctl.estimation.broad import DEFAULT_DIR, find_trials, inclination_error, load_trial

TUNE = ("01", "04", "08", "10", "26")
HELD_OUT = ("02", "14", "16", "18", "25")
_OLD = {"gyro_noise": 1e-3, "gyro_rate_noise": 0.0}
CANDIDATES = {
    "previous defaults": dict(_OLD),
    "gyro_noise 2e-3": {"gyro_noise": 2e-3, "gyro_rate_noise": 0.0},
    "rate noise 3e-3": {**_OLD, "gyro_rate_noise": 3e-3},
    "rate noise 1e-2": {**_OLD, "gyro_rate_noise": 1e-2},
    "rate noise 3e-2": {**_OLD, "gyro_rate_noise": 3e-2},
    "pre-filter 0.15 Hz": {**_OLD, "accel_prefilter_hz": 0.15},
    "pre-filter 0.3 Hz": {**_OLD, "accel_prefilter_hz": 0.3},
    "2e-3 + rate 1e-3": {"gyro_noise": 2e-3, "gyro_rate_noise": 1e-3},
    "2e-3 + rate 1e-3, bias prior": {"gyro_noise": 2e-3, "gyro_rate_noise": 1e-3,
                                     "gyro_bias_walk": 1e-5, "initial_bias_std": 0.0087},
    "1.5e-3 + rate 1e-3": {"gyro_noise": 1.5e-3, "gyro_rate_noise": 1e-3},
    "2e-3 + rate 5e-4": {"gyro_noise": 2e-3, "gyro_rate_noise": 5e-4},
    "2e-3 + rate 2e-3": {"gyro_noise": 2e-3, "gyro_rate_noise": 2e-3},
    "2e-3 + rate 1e-3, pre-filter 0.15 Hz": {"gyro_noise": 2e-3, "gyro_rate_noise": 1e-3,
                                             "accel_prefilter_hz": 0.15},
}
"""Every setting that was scored on the tuning trials (each names its gyro noise terms, so the
list does not depend on the current defaults)."""

LATER = {
    "adaptive tau 0.2 s": {"gyro_noise": 2e-3, "gyro_rate_noise": 1e-3,
                           "accel_adaptive_tau_s": 0.2},
    "adaptive tau 1.5 s": {"gyro_noise": 2e-3, "gyro_rate_noise": 1e-3,
                           "accel_adaptive_tau_s": 1.5},
    "adaptive 3": {"gyro_noise": 2e-3, "gyro_rate_noise": 1e-3, "accel_adaptive": 3.0},
    "norm weight 0.05": {"gyro_noise": 2e-3, "gyro_rate_noise": 1e-3, "accel_norm_weight": 0.05},
    "norm weight 0.2": {"gyro_noise": 2e-3, "gyro_rate_noise": 1e-3, "accel_norm_weight": 0.2},
    "accel noise 0.5, rate 2e-3": {"gyro_noise": 2e-3, "gyro_rate_noise": 2e-3,
                                   "accel_noise": 0.5},
}
"""Scored on the tuning trials after the choice above (a second round, on the A trials only):
none moved the worst ratio (trial 26, 1.02); "adaptive 3" is ahead on the mean by 0.0002°,
within noise, and is not adopted (docs/estimation.md). ``--later`` scores them beside the
chosen setting."""


_CHOSEN = {"gyro_noise": 2e-3, "gyro_rate_noise": 1e-3}
_OFF = {"accel_norm_weight": 0.0, "accel_norm_arm_m": 0.0, "accel_prefilter_rate_hz": 0.0,
        "accel_prefilter_rate_min": 0.0, "gyro_rate_tau_s": 0.0}
"""Settings added in the third and fourth rounds, off unless a candidate names them (so the
earlier rounds score what they scored whatever the current defaults are)."""
THIRD = {
    # a weight on the raw specific force's magnitude error with the centripetal part of a
    # rotation of radius accel_norm_arm_m discounted (M = max(0, ||f| - g| - r |omega|^2)^2)
    "norm 0.05 arm 0.03": {**_CHOSEN, "accel_norm_weight": 0.05, "accel_norm_arm_m": 0.03},
    "norm 0.1 arm 0.03": {**_CHOSEN, "accel_norm_weight": 0.1, "accel_norm_arm_m": 0.03},
    "norm 0.1 arm 0.06": {**_CHOSEN, "accel_norm_weight": 0.1, "accel_norm_arm_m": 0.06},
    "norm 0.3 arm 0.06": {**_CHOSEN, "accel_norm_weight": 0.3, "accel_norm_arm_m": 0.06},
    "norm 0.05 arm 0.1": {**_CHOSEN, "accel_norm_weight": 0.05, "accel_norm_arm_m": 0.1},
    "norm 0.05 arm 0.2": {**_CHOSEN, "accel_norm_weight": 0.05, "accel_norm_arm_m": 0.2},
    "norm 0.2 arm 0.2": {**_CHOSEN, "accel_norm_weight": 0.2, "accel_norm_arm_m": 0.2},
    "norm 0.1 arm 0.4": {**_CHOSEN, "accel_norm_weight": 0.1, "accel_norm_arm_m": 0.4},
    "norm 0.2 arm 0.4": {**_CHOSEN, "accel_norm_weight": 0.2, "accel_norm_arm_m": 0.4},
    "norm 0.15 arm 0.6": {**_CHOSEN, "accel_norm_weight": 0.15, "accel_norm_arm_m": 0.6},
    "norm 0.1 arm 0.8": {**_CHOSEN, "accel_norm_weight": 0.1, "accel_norm_arm_m": 0.8},
    "norm 0.3 arm 0.8": {**_CHOSEN, "accel_norm_weight": 0.3, "accel_norm_arm_m": 0.8},
    "norm 0.2 arm 1.2": {**_CHOSEN, "accel_norm_weight": 0.2, "accel_norm_arm_m": 1.2},
    # a pre-filter cut-off that grows with the low-passed rate
    "cut 0.075 + 0.02/rad/s": {**_CHOSEN, "accel_prefilter_hz": 0.075,
                               "accel_prefilter_rate_hz": 0.02},
    "cut 0.1 + 0.02/rad/s over 1.5": {**_CHOSEN, "accel_prefilter_rate_hz": 0.02,
                                      "accel_prefilter_rate_min": 1.5},
    # VQF's ideas as settings: a faster bias walk (VQF's forgetting: 0.5 deg/s over 100 s),
    # a slower one, VQF's accelerometer low-pass (tau 3 s: 0.075 Hz) with a faster update
    "bias walk 2e-4": {**_CHOSEN, "gyro_bias_walk": 2e-4},
    "bias walk 8.7e-4": {**_CHOSEN, "gyro_bias_walk": 8.7e-4},
    "bias walk 1e-5": {**_CHOSEN, "gyro_bias_walk": 1e-5},
    "pre-filter 0.075 Hz, accel noise 0.15": {**_CHOSEN, "accel_prefilter_hz": 0.075,
                                              "accel_noise": 0.15},
    "pre-filter 0.05 Hz, accel noise 0.1": {**_CHOSEN, "accel_prefilter_hz": 0.05,
                                            "accel_noise": 0.1},
    "accel noise 0.2": {**_CHOSEN, "accel_noise": 0.2},
}
"""Third round (2026-12-20, A trials only): what VQF does that the MEKF did not, and a
magnitude weight that does not mistake a rotation's centripetal acceleration for linear
acceleration. ``--third`` scores them beside the round-1 choice and reports the winner's B
trials. The winner on A ("norm 0.2 arm 1.2", worst ratio 1.02, mean 0.7250° vs 0.7295°) lost
on the held-out trials (16: 0.596° vs VQF 0.539°; 18: 0.634° vs 0.614°), so it is not
adopted: the defaults stay the round-1 choice (docs/estimation.md)."""


TUNE4 = ("01", "04", "08", "10", "16", "26")
HELD4 = ("02", "14", "18", "25")
"""The fourth round's split, by a rule fixed before scoring (docs/estimation.md): each
held-out trial has a tuning trial of the same motion and speed (trials.json); the one kind
the A sessions leave uncovered, fast translation, takes the B trial that earlier work had
already tuned on (16); 18 stays held out."""
FOURTH = {
    # the leaked dynamic acceleration counted as correlated (accel_leak_weight: a setting of
    # commit b75754f on branch loc3, not kept after the round; scored there, see below)
    "leak 0.003": {**_CHOSEN, "accel_leak_weight": 0.003},
    "leak 0.01": {**_CHOSEN, "accel_leak_weight": 0.01},
    "leak 0.03": {**_CHOSEN, "accel_leak_weight": 0.03},
    "leak 0.1": {**_CHOSEN, "accel_leak_weight": 0.1},
    # with it, more rate noise (what helped the rotations and cost the translations)
    "leak 0.01, rate 2e-3": {"gyro_noise": 2e-3, "gyro_rate_noise": 2e-3,
                             "accel_leak_weight": 0.01},
    "leak 0.03, rate 2e-3": {"gyro_noise": 2e-3, "gyro_rate_noise": 2e-3,
                             "accel_leak_weight": 0.03},
    "leak 0.1, rate 3e-3": {"gyro_noise": 2e-3, "gyro_rate_noise": 3e-3,
                            "accel_leak_weight": 0.1},
}
FOURTH_B = {
    # the rate noise driven by the low-passed rate vector (gyro_rate_tau_s): the net rotation
    "rate lp 0.25 s": {**_CHOSEN, "gyro_rate_tau_s": 0.25},
    "rate lp 1 s": {**_CHOSEN, "gyro_rate_tau_s": 1.0},
    "rate lp 4 s": {**_CHOSEN, "gyro_rate_tau_s": 4.0},
    "rate 2e-3, lp 1 s": {"gyro_noise": 2e-3, "gyro_rate_noise": 2e-3, "gyro_rate_tau_s": 1.0},
    "rate 3e-3, lp 1 s": {"gyro_noise": 2e-3, "gyro_rate_noise": 3e-3, "gyro_rate_tau_s": 1.0},
    "rate 3e-3, lp 4 s": {"gyro_noise": 2e-3, "gyro_rate_noise": 3e-3, "gyro_rate_tau_s": 4.0},
}
FOURTH_C = {
    "rate 5e-3, lp 1 s": {"gyro_noise": 2e-3, "gyro_rate_noise": 5e-3, "gyro_rate_tau_s": 1.0},
    "rate 1e-2, lp 1 s": {"gyro_noise": 2e-3, "gyro_rate_noise": 1e-2, "gyro_rate_tau_s": 1.0},
    "rate 3e-3, lp 0.5 s": {"gyro_noise": 2e-3, "gyro_rate_noise": 3e-3,
                            "gyro_rate_tau_s": 0.5},
    "rate 3e-3, lp 2 s": {"gyro_noise": 2e-3, "gyro_rate_noise": 3e-3, "gyro_rate_tau_s": 2.0},
}
"""Fourth round (2026-12-20, helper D), scored on TUNE4 in three batches, each written after
the previous one's tuning scores and before any held-out score: FOURTH (the leak weight),
FOURTH_B (the rate noise from the low-passed rate), FOURTH_C (around FOURTH_B's best);
``--fourth`` scores FOURTH_B and FOURTH_C beside the round-1 choice (FOURTH needs the code of
commit b75754f: ``--candidates`` there). The winner on TUNE4 ("rate 5e-3, lp
1 s", worst ratio 1.02, mean 0.6742° vs 0.6920°) was checked on HELD4 once: 18 0.638° vs VQF
0.614°, held-out mean 0.4540° vs 0.4594° (defaults 0.4530°), so it is not adopted
(docs/estimation.md)."""


TUNE5 = ("01", "02", "04", "08", "10", "14", "16", "18", "25", "26",
         "06", "12", "24", "28", "30", "32", "34", "36")
HELD5 = ("03", "05", "07", "09", "11", "15", "21", "27", "29", "31", "33", "35")
"""The fifth round's split (fixed 2026-12-21 before any of these trials was scored;
docs/estimation.md): the ten trials shipped in ``shared/data/broad`` have all been seen
(rounds 1-4), so they are all tuning trials, with the even-numbered of the twenty further
BROAD trials of the dataset's public repository that no estimator of ours had been run on;
the odd-numbered twelve are held out and scored once, with the chosen setting, at the end.
(Trials 13, 17, 19, 20, 22, 23, 37, 38, 39 are not in the stored snapshot and are not used.)"""
FIFTH = {
    "rate 5e-3, lp 1 s": dict(FOURTH_C["rate 5e-3, lp 1 s"]),
    "rate 3e-3, lp 1 s": dict(FOURTH_B["rate 3e-3, lp 1 s"]),
    "rate 1e-2, lp 1 s": dict(FOURTH_C["rate 1e-2, lp 1 s"]),
    "norm 0.2 arm 1.2": dict(THIRD["norm 0.2 arm 1.2"]),
    "adaptive 3": dict(LATER["adaptive 3"]),
    "1.5e-3 + rate 1e-3": dict(CANDIDATES["1.5e-3 + rate 1e-3"]),
    "2e-3 + rate 2e-3": dict(CANDIDATES["2e-3 + rate 2e-3"]),
}
"""Fifth round: the round-1 choice (the defaults) against the earlier rounds' winners and
runners-up, existing settings only, scored on TUNE5 (criterion unchanged). Chosen: "rate
5e-3, lp 1 s" (worst ratio 1.041, trial 18). Held out, scored once (2026-12-21): mean
0.7261° against VQF's 0.7591°, but 03, 09, 15, 27, 29 above VQF (15 and 29 by ~25 %), so
the point is not met and the defaults stay (docs/estimation.md)."""


def rmse_deg(trial, method: str, **settings) -> float:
    mask = trial.movement & trial.valid
    est = estimate(trial.t, trial.gyro, trial.accel, None, method=method, **settings)
    inc = inclination_error(trial.ref[mask], est[mask])
    return float(np.degrees(np.sqrt(np.mean(inc ** 2))))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=DEFAULT_DIR)
    ap.add_argument("--candidates", type=Path, default=None)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--later", action="store_true",
                    help="score the second round (LATER) beside the chosen setting")
    ap.add_argument("--third", action="store_true",
                    help="score the third round (THIRD) beside the round-1 choice")
    ap.add_argument("--fourth", action="store_true",
                    help="score the fourth round (FOURTH) on TUNE4, report HELD4")
    ap.add_argument("--fifth", action="store_true",
                    help="score the fifth round (FIFTH or --candidates) on TUNE5, report HELD5;"
                         " --data must hold the dataset's data_mat trials")
    ap.add_argument("--tune-only", action="store_true", help="no held-out figures")
    ap.add_argument("--vqf-cache", type=Path, default=None)
    ap.add_argument("--figure", type=Path, default=None,
                    help="write the chosen setting's ratio to VQF per trial (PNG)")
    a = ap.parse_args(argv)
    cands = json.loads(a.candidates.read_text()) if a.candidates else CANDIDATES
    if a.later:
        cands = {"2e-3 + rate 1e-3": CANDIDATES["2e-3 + rate 1e-3"], **LATER}
    if a.third:
        cands = {"2e-3 + rate 1e-3": dict(_CHOSEN), **THIRD}
    tune_set, held_set = (TUNE4, HELD4) if a.fourth else (TUNE, HELD_OUT)
    if a.fifth:
        tune_set, held_set = TUNE5, HELD5
        more = json.loads(a.candidates.read_text()) if a.candidates else FIFTH
        cands = {"2e-3 + rate 1e-3": dict(_CHOSEN), **more}
    if a.fourth:
        more = json.loads(a.candidates.read_text()) if a.candidates else {**FOURTH_B, **FOURTH_C}
        cands = {"2e-3 + rate 1e-3": dict(_CHOSEN), **more}
    paths = {p.stem[:2]: p for p in find_trials(a.data)}
    wanted = tuple(dict.fromkeys(TUNE + HELD_OUT + tune_set + held_set))
    if a.tune_only:
        wanted = tuple(k for k in wanted if k in tune_set)
    missing = [k for k in wanted if k not in paths]
    if missing:
        print(f"BROAD trials {missing} not found in {a.data}"
              + (" (--fifth needs the dataset's data_mat folder: git clone "
                 "https://github.com/dlaidig/broad)" if a.fifth else ""), file=sys.stderr)
        return 2
    cands = {name: {**_OFF, **s} for name, s in cands.items()}
    trials = {k: load_trial(paths[k]) for k in wanted}
    cached = json.loads(a.vqf_cache.read_text()) if a.vqf_cache and a.vqf_cache.exists() else {}
    vqf = {k: cached[k] if k in cached else rmse_deg(trials[k], "vqf") for k in trials}
    if a.vqf_cache:
        a.vqf_cache.write_text(json.dumps(vqf, indent=1))
    tune = {}
    for name, s in cands.items():
        tune[name] = {k: rmse_deg(trials[k], "mekf", **s) for k in tune_set}
        worst = max(tune[name][k] / vqf[k] for k in tune_set)
        print(f"tune  {name:28s} worst ratio {worst:.3f} mean "
              f"{np.mean(list(tune[name].values())):.4f} | "
              + " ".join(f"{k} {v:.3f}" for k, v in tune[name].items()), file=sys.stderr,
              flush=True)
    # worst ratios within 1 % count as equal (run-to-run and trial noise), then the mean
    best = min(cands, key=lambda n: (round(max(tune[n][k] / vqf[k] for k in tune_set), 2),
                                     np.mean(list(tune[n].values()))))
    if a.tune_only:
        print(json.dumps({"chosen": best, "tune": tune, "vqf": vqf}, indent=1))
        return 0
    held = {k: rmse_deg(trials[k], "mekf", **cands[best]) for k in held_set}
    ok = all(held[k] <= vqf[k] for k in held_set) and \
        np.mean(list(held.values())) < np.mean([vqf[k] for k in held_set])
    out = {"chosen": best, "settings": cands[best], "tune": tune, "held_out": held,
           "vqf": vqf, "ok": bool(ok)}
    if a.figure:
        from spmctl.estimation.plots import ratio_figure

        keys = sorted(tune_set + held_set)
        ours = [held[k] if k in held_set else tune[best][k] for k in keys]
        ratio_figure([trials[k].name for k in keys], ours, [vqf[k] for k in keys],
                     [k in held_set for k in keys], a.figure,
                     title=f"BROAD 6-D, mekf ({best}) against VQF (default settings)")
    if a.json:
        print(json.dumps(out, indent=1))
    else:
        print(f"chosen on {', '.join(tune_set)}: {best} {cands[best]}")
        print("| trial | set | mekf (chosen) | vqf |\n|---|---|---|---|")
        for k in tune_set + held_set:
            v = tune[best][k] if k in tune_set else held[k]
            print(f"| {trials[k].name} | {'tune' if k in tune_set else 'held out'} | {v:.3f}° | "
                  f"{vqf[k]:.3f}° |")
        print(f"held-out mean: mekf {np.mean(list(held.values())):.4f}°, vqf "
              f"{np.mean([vqf[k] for k in held_set]):.4f}°; ok = {ok}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
