"""The report of ``spmctl run``: the seed's Tables 1-4, figures like its Figures 8-14, and a
side-by-side summary of the seed's firmware and ours. Markdown, CSV and PNG.

Input: the ``SessionOutcome`` list of ``spmctl.experiments.run_suite``. Each outcome carries,
per test mode, an error summary in the one schema (``analysis.metrics``) and, where kept, the
time series behind it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd

from spmctl.files import save_figure, write_text
from spmctl.rotations import wrap_angle

__all__ = ["MODE_TITLES", "suite_json", "seed_table", "write_suite_report"]

MODE_TITLES = {
    "standalone": "Standalone closed loop (reference vs the device's own estimate; seed Table 1)",
    "external-open": "External open loop (reference vs motion capture; seed Table 2)",
    "external-closed": "External closed loop (reference vs motion capture; seed Table 3)",
}
AXES = ("yaw", "pitch", "roll")


def _mode_summary(outcome, mode: str):
    """The error summary a mode is judged by, and where it came from."""
    errs = outcome.errors
    if mode in errs:
        return errs[mode], "mocap" if mode != "standalone" else "estimate"
    if "truth-" + mode in errs:
        return errs["truth-" + mode], "truth"
    return None, None


def _loop_of(mode: str) -> str:
    return "open" if mode == "external-open" else "closed"


def suite_json(results, modes) -> dict:
    """{firmware: {mode: {trial: error schema}}} plus session facts."""
    out: dict = {}
    for r in results:
        for mode in modes:
            if _loop_of(mode) != r.loop:
                continue
            summary, source = _mode_summary(r, mode)
            entry = {"outcome": r.outcome, "source": source, "clock_rate": r.clock_rate}
            if summary is not None:
                entry["error_rad"] = summary
            truth = r.errors.get("truth-" + mode)
            if truth is not None and source != "truth":
                entry["truth_error_rad"] = truth
            if mode in r.notes:
                entry["alignment"] = r.notes[mode]
            if getattr(r, "faults", None):
                entry["faults"] = r.faults
            out.setdefault(r.firmware, {}).setdefault(mode, {})[r.trial] = entry
    return out


def seed_table(results, firmware: str, mode: str) -> pd.DataFrame:
    """One of the seed's Tables 1-3: max and mean |error| per axis per trial, plus the 5th and
    95th percentiles and the geodesic p95; rows 'Max' and 'Average' as in the seed."""
    rows = []
    for r in results:
        if r.firmware != firmware or r.loop != _loop_of(mode):
            continue
        summary, source = _mode_summary(r, mode)
        if summary is None:
            rows.append({"trial": r.trial, "outcome": r.outcome})
            continue
        row = {"trial": r.trial}
        for a in AXES:
            row[f"max_{a[0].upper()}"] = summary[a]["max"]
        for a in AXES:
            row[f"mean_{a[0].upper()}"] = summary[a]["mean"]
        for a in AXES:
            row[f"p95_{a[0].upper()}"] = summary[a]["p95"]
        for a in AXES:
            row[f"p5_{a[0].upper()}"] = summary[a]["p5"]
        row["geodesic_p95"] = summary["geodesic"]["p95"]
        row["geodesic_mean"] = summary["geodesic"]["mean"]
        row["source"] = source
        row["outcome"] = r.outcome
        rows.append(row)
    df = pd.DataFrame(rows).set_index("trial")
    if len(df) and "max_Y" in df:
        num = df.select_dtypes("number")
        df.loc["Max"] = num.max()
        df.loc["Average"] = num.mean()
    return df


def _md(df: pd.DataFrame, cols, digits: int = 3) -> str:
    cols = [c for c in cols if c in df.columns]
    head = "| trial | " + " | ".join(cols) + " |\n|---|" + "---|" * len(cols) + "\n"
    lines = []
    for idx, row in df.iterrows():
        cells = []
        for c in cols:
            v = row[c]
            cells.append(f"{v:.{digits}f}" if isinstance(v, (float, np.floating)) and
                         np.isfinite(v) else ("" if v is None or (isinstance(v, float) and
                                                                   np.isnan(v)) else str(v)))
        lines.append(f"| {idx} | " + " | ".join(cells) + " |")
    return head + "\n".join(lines) + "\n"


def _plot_session(series: pd.DataFrame, title: str, path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(9, 6))
    axes = fig.subplots(2, 1, sharex=True)
    colours = {"yaw": "C0", "pitch": "C1", "roll": "C2"}
    for a in AXES:
        axes[0].plot(series.t, series[f"ref_{a}"], ":", color=colours[a], lw=1.2)
        axes[0].plot(series.t, series[a], "-", color=colours[a], lw=1.0, label=a)
        err = wrap_angle(series[a] - series[f"ref_{a}"])
        axes[1].plot(series.t, err, color=colours[a], lw=0.8, label=a)
    axes[1].plot(series.t, series.geodesic, color="k", lw=0.8, label="geodesic")
    axes[0].set_ylabel("angle (rad)\nreference dotted")
    axes[1].set_ylabel("error (rad)")
    axes[1].set_xlabel("time (s)")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[1].legend(loc="upper right", fontsize=8)
    axes[0].set_title(title, fontsize=10)
    fig.subplots_adjust(left=0.1, right=0.98, bottom=0.08, top=0.95, hspace=0.1)
    save_figure(fig, path, dpi=110)


def _bar_data(results, modes, trial: str) -> list[tuple[str, list[tuple[str, list, list]]]]:
    """Per mode: (mode, [(firmware, means, p95s) over yaw, pitch, roll, geodesic]) of one
    trial, the numbers ``_plot_bars`` draws."""
    firmwares = sorted({r.firmware for r in results})
    keys = ("yaw", "pitch", "roll", "geodesic")
    data = []
    for mode in modes:
        bars = []
        for fw in firmwares:
            match = [r for r in results if r.firmware == fw and r.trial == trial
                     and r.loop == _loop_of(mode)]
            summary = _mode_summary(match[0], mode)[0] if match else None
            if summary is not None:
                bars.append((fw, [summary[a]["mean"] for a in keys],
                             [summary[a]["p95"] for a in keys]))
        data.append((mode, bars))
    return data


def _plot_bars(data, trial: str, path: Path) -> None:
    from matplotlib.figure import Figure

    n_fw = max([len(bars) for _, bars in data] + [1])
    fig = Figure(figsize=(4 * len(data), 4))
    axes = fig.subplots(1, len(data), squeeze=False)
    width = 0.8 / n_fw
    x = np.arange(4)
    for ax, (mode, bars) in zip(axes[0], data):
        for k, (fw, mean, p95) in enumerate(bars):
            ax.bar(x + k * width, mean, width, label=f"{fw} mean", alpha=0.85)
            ax.errorbar(x + k * width, mean, yerr=[np.zeros(4), np.subtract(p95, mean)],
                        fmt="none", ecolor="k", capsize=3)
        ax.set_xticks(x + width * (n_fw - 1) / 2, ["Y", "P", "R", "geo"])
        ax.set_yscale("log")
        ax.set_title(mode, fontsize=10)
        ax.set_ylabel("|error| (rad): mean, bar to p95")
        if bars:
            ax.legend(fontsize=8)
    fig.suptitle(f"{trial}: error by test mode and firmware", fontsize=11)
    # fixed margins: tight_layout measured every label's extent, ~40 % of the figure's cost
    fig.subplots_adjust(left=0.08, right=0.99, bottom=0.08, top=0.86, wspace=0.38)
    save_figure(fig, path, dpi=110)


def _draw(job) -> None:
    """Draw one figure of the report: (function, its arguments)."""
    fn, args = job
    fn(*args)


def _draw_all(jobs: list) -> None:
    """Draw the report's figures, in parallel processes where the machine has more than one
    core (a figure is ~0.3-1 CPU s of matplotlib, and the suite's cores are idle by then)."""
    import os

    workers = min(len(jobs), os.cpu_count() or 1)
    if workers <= 1 or not hasattr(os, "fork"):
        for job in jobs:
            _draw(job)
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("fork")) as pool:
        for fut in [pool.submit(_draw, job) for job in jobs]:
            fut.result()  # a figure that could not be written raises here


_EXPLAIN = {
    "external-open": (
        "Open loop, the seed's firmware drifts out of phase: its MCU runs on an RC oscillator "
        "about 0.4–0.5 % slow, so it plays the trajectory that much stretched (the mocap's "
        "offset-and-rate fit finds +4000 ppm and more, listed per firmware below); our host "
        "measures the device clock with `Q` queries during homing and stretches the trajectory "
        "to match, so ours plays it at the reference's rate."),
    "external-closed": (
        "Closed loop, the seed's EKF feeds the controller a biased, lagging attitude (its "
        "centripetal 'correction' multiplies by g, its pitch/roll formulas belong to another "
        "rotation order, and it assumes dt = 20 ms), so the closed loop tracks the wrong pose "
        "and does worse than the open loop, as in the thesis; its quaternion-sign instability "
        "(docs/estimation.md) needs a yaw near ±180°, which these trials never reach."),
    "standalone": (
        "Judged by its own estimate every firmware looks far better than the motion capture "
        "says: that is how the thesis's standalone figures hid the estimator's error. The "
        "seed's faulty step generator stalls a channel now and then (counts in each firmware's "
        "section); here the stalls last at most one tick and the closed loop absorbs them, so "
        "they do not reach the thesis's 0.31-0.33 rad outliers."),
    "calibration": (
        "`spmctl+cal` is our firmware after `spmctl calibrate`: one session on a calibration "
        "sweep (not one of the trials) against motion capture identifies the built geometry, "
        "the homing offsets and the mocap frames; the firmware then takes its pose from the "
        "calibrated model of its step counts and feeds forward through the calibrated "
        "Jacobian. Without calibration the thesis build's 0.5° tolerances and its IMU "
        "mounting (levelling at homing) leave ~0.08 rad that no filter can see."),
}


def write_suite_report(results, modes, out: Path, settings_text: str = "") -> Path:
    """Write tables (CSV, Markdown), figures (PNG) and summary.md into ``out``."""
    out = Path(out)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    (out / "tables").mkdir(parents=True, exist_ok=True)
    firmwares = list(dict.fromkeys(r.firmware for r in results))
    md = ["# spmctl run: the seed's experiments on the twin", ""]
    if settings_text:
        md += [settings_text, ""]
    failed = [r for r in results if r.outcome != "completed"]
    if failed:
        md += ["Sessions that did not complete:", ""]
        md += [f"- {r.firmware} {r.loop} {r.trial}: {r.outcome} ({r.message})" for r in failed]
        md += [""]
    # side by side
    two = len(firmwares) >= 2
    md += ["## Seed's firmware vs ours (geodesic error p95, rad)", "",
           "| mode | trial | " + " | ".join(firmwares)
           + (f" | {firmwares[0]} / {firmwares[-1]} |" if two else " |"),
           "|---|---|" + "---|" * (len(firmwares) + (1 if two else 0))]
    for mode in modes:
        trials = list(dict.fromkeys(r.trial for r in results if r.loop == _loop_of(mode)))
        for trial in trials:
            vals = []
            for fw in firmwares:
                match = [r for r in results if r.firmware == fw and r.trial == trial
                         and r.loop == _loop_of(mode)]
                s = _mode_summary(match[0], mode)[0] if match else None
                vals.append(s["geodesic"]["p95"] if s else float("nan"))
            cells = " | ".join(f"{v:.4f}" for v in vals)
            ratio = (f" | {vals[0] / vals[-1]:.1f}×" if two and vals[-1] > 0 else
                     (" | |" if two else ""))
            md.append(f"| {mode} | {trial} | {cells}{ratio} |")
    md += [""]
    for mode in (*modes, "calibration"):
        if mode in _EXPLAIN and (mode != "calibration" or "spmctl+cal" in firmwares):
            md += [f"- **{mode}**: {_EXPLAIN[mode]}"]
    md += [""]
    # the seed's tables, per firmware
    for fw in firmwares:
        md += [f"## Firmware `{fw}`", ""]
        for mode in modes:
            df = seed_table(results, fw, mode)
            write_text(out / "tables" / f"{fw}_{mode}.csv", df.to_csv())
            md += [f"### {MODE_TITLES[mode]}", ""]
            md += [_md(df, ["max_Y", "max_P", "max_R", "mean_Y", "mean_P", "mean_R",
                            "geodesic_p95", "source", "outcome"])]
            if "YPRT" in df.index:
                md += ["Table 4 row (YPRT): "
                       + ", ".join(f"p95 {a} {df.loc['YPRT', 'p95_' + a]:.4f}" for a in "YPR")
                       + "; " + ", ".join(f"p5 {a} {df.loc['YPRT', 'p5_' + a]:.4f}"
                                          for a in "YPR"), ""]
        played = {f"{r.trial} {mode}": r.notes[mode]["fitted_rate_ppm"] for r in results
                  for mode in modes if r.firmware == fw and mode in r.notes}
        if played:
            md += ["Rate at which the platform played the trajectory, from the mocap "
                   "(offset-and-rate fit, ppm from the reference's rate): "
                   + ", ".join(f"{k} {v:+.0f}" for k, v in played.items()), ""]
        steps = [r.notes["steps"] for r in results if r.firmware == fw and "steps" in r.notes]
        if steps:
            md += [f"Step generation over its {len(steps)} sessions: "
                   f"{sum(x['stalls'] for x in steps)} stalls of the step generator "
                   f"({sum(x['stalled_microsteps'] for x in steps):.0f} microsteps not "
                   f"generated, longest {1e3 * max(x['longest_stall_s'] for x in steps):.0f} ms), "
                   f"{sum(x['slips'] for x in steps)} losses of synchronism.", ""]
        clock = {r.trial: r.clock_rate for r in results if r.firmware == fw and r.clock_rate}
        if clock:
            md += ["Device clock rate fitted by the host (device s per host s): "
                   + ", ".join(f"{k} {v:.5f}" for k, v in clock.items()), ""]
    # figures
    md += ["## Figures", ""]
    jobs = []
    for r in results:
        if r.trial != "YPRT":
            continue
        for mode, series in r.series.items():
            path = out / "figures" / f"{r.firmware}_{mode}_YPRT.png"
            what = ("the device's own estimate during an open-loop run (like the seed's "
                    "Figure 15)" if mode == "standalone-open" else mode)
            jobs.append((_plot_session, (series, f"{r.firmware} firmware, {what}, YPRT", path)))
            md += [f"![{r.firmware} {mode} YPRT](figures/{path.name})", ""]
    trials = {r.trial for r in results}
    for trial in sorted(trials):
        path = out / "figures" / f"bars_{trial}.png"
        jobs.append((_plot_bars, (_bar_data(results, modes, trial), trial, path)))
        if trial == "YPRT":
            md += [f"![error distributions YPRT](figures/{path.name})", ""]
    _draw_all(jobs)
    write_text(out / "summary.json", json.dumps(suite_json(results, modes), indent=2))
    return write_text(out / "summary.md", "\n".join(md))
