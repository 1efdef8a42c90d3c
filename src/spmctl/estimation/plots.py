"""Figures of estimator results (matplotlib imported only here, inside the functions)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from spmctl.files import save_figure


def broad_figure(trials: list, results: list[dict], path: str | Path) -> Path:
    """Inclination error (deg) over time for each trial and method; motion phases shaded."""
    from matplotlib.figure import Figure

    from spmctl.estimation.broad import inclination_error

    fig = Figure(figsize=(9, 3.2 * len(trials)))
    axes = fig.subplots(len(trials), 1, squeeze=False)
    for ax, trial, res in zip(axes[:, 0], trials, results):
        valid = trial.valid
        for m, est in res["_estimates"].items():
            e = np.full(len(trial.t), np.nan)
            e[valid] = np.degrees(inclination_error(trial.ref[valid], est[valid]))
            ax.plot(trial.t, e, lw=0.8,
                    label=f"{m} ({np.degrees(res[m]['inclination_rmse']):.2f}°)")
        ax.fill_between(trial.t, 0, 1, where=trial.movement, transform=ax.get_xaxis_transform(),
                        color="0.9", zorder=0)
        ax.set_yscale("log")
        ax.set_ylim(1e-2, 180)
        ax.set_title(f"{trial.name}: inclination error, 6-D (RMSE over motion phases)")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("error (deg)")
        ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)


def ratio_figure(names: list[str], ours: list[float], reference: list[float],
                 held_out: list[bool], path: str | Path, title: str = "") -> Path:
    """One bar per trial: our inclination RMSE over the reference's (1 = parity), tuning and
    held-out trials told apart; the held-out mean ratio of the means as a line."""
    from matplotlib.figure import Figure

    ratio = np.asarray(ours, float) / np.asarray(reference, float)
    held = np.asarray(held_out, bool)
    fig = Figure(figsize=(10, 4.2))
    ax = fig.subplots()
    x = np.arange(len(names))
    ax.bar(x[~held], ratio[~held], color="0.7", label="tuning trial")
    ax.bar(x[held], ratio[held], color="tab:blue", label="held-out trial")
    ax.axhline(1.0, color="k", lw=0.8)
    if held.any():
        m = np.mean(np.asarray(ours)[held]) / np.mean(np.asarray(reference)[held])
        ax.axhline(m, color="tab:blue", ls="--", lw=0.8,
                   label=f"held-out mean ratio {m:.3f}")
    ax.set_xticks(x, [n[:2] for n in names])
    ax.set_xlabel("BROAD trial")
    ax.set_ylabel("inclination RMSE, ours / VQF")
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)
