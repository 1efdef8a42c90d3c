"""Tables, figures and a markdown report of tracking errors, laid out like the seed's.

Tables (pandas DataFrames, written as CSV and Markdown):

* ``error_table``: per trial, max and mean |error| per axis (rad), the seed's Tables 1-3 with
  the geodesic error beside Y, P, R; a "Max" row (max of the max columns) and an "Average"
  row (mean of the mean columns), as the seed's.
* ``percentile_table``: per test, the 95th and 5th percentiles of |error| per axis (rad), the
  seed's Table 4.

Figures (matplotlib ``Figure`` objects, no backend chosen, PNG; each function takes data and returns the path):

* ``plot_tracking``: reference (dotted) and measured (solid) yaw, pitch, roll over time
  (the seed's Figures 8, 10, 12, 15);
* ``plot_error``: the signed per-axis errors and the geodesic error over time (Figures 9, 11,
  13);
* ``plot_error_distributions``: |error| per axis per test as box plots, whiskers at the 5th and
  95th percentiles, means marked (Figure 14).

``write_report`` puts the tables, figures and a markdown page for a set of ``Comparison``s
into a folder.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from spmctl.analysis.metrics import AXES
from spmctl.files import save_figure, write_text

__all__ = [
    "AXIS_LABELS",
    "error_table",
    "percentile_table",
    "markdown_table",
    "write_table",
    "plot_tracking",
    "plot_error",
    "plot_error_distributions",
    "write_report",
]

AXIS_LABELS = {"yaw": "Y", "pitch": "P", "roll": "R", "geodesic": "geodesic"}
"""Column labels of the axes in tables (the seed's Y, P, R)."""
_TABLE_AXES = ("yaw", "pitch", "roll", "geodesic")


def _check_summary(label: str, summary: Mapping) -> None:
    for axis in _TABLE_AXES:
        if axis not in summary:
            raise ValueError(f"summary of {label!r} has no {axis!r} entry (the error schema "
                             f"of analysis.metrics has {', '.join(AXES)})")


def error_table(summaries: Mapping[str, Mapping[str, Mapping[str, float]]],
                totals: bool = True):
    """The seed's Tables 1-3: rows = trials (in the given order), columns = (stat, axis) with
    stat "Max Error (rad)" / "Av Error (rad)" and axis Y, P, R, geodesic.

    summaries: {trial: error_summary} (the schema of ``analysis.metrics.error_summary``).
    totals: append the "Max" and "Average" rows (NaN in the cells the seed left empty).
    """
    import pandas as pd

    if not summaries:
        raise ValueError("error_table needs at least one summary")
    cols = pd.MultiIndex.from_tuples(
        [("Max Error (rad)", AXIS_LABELS[a]) for a in _TABLE_AXES]
        + [("Av Error (rad)", AXIS_LABELS[a]) for a in _TABLE_AXES])
    rows = []
    for label, s in summaries.items():
        _check_summary(label, s)
        rows.append([s[a]["max"] for a in _TABLE_AXES] + [s[a]["mean"] for a in _TABLE_AXES])
    df = pd.DataFrame(rows, index=pd.Index(list(summaries), name="Trial"), columns=cols)
    if totals:
        n = len(_TABLE_AXES)
        vals = df.to_numpy()
        df.loc["Max"] = list(vals[:, :n].max(axis=0)) + [np.nan] * n
        df.loc["Average"] = [np.nan] * n + list(vals[:, n:].mean(axis=0))
    return df


def percentile_table(summaries: Mapping[str, Mapping[str, Mapping[str, float]]]):
    """The seed's Table 4: rows "95%" and "5%", columns = (test, axis) with axis Y, P, R,
    geodesic; summaries: {test label: error_summary}."""
    import pandas as pd

    if not summaries:
        raise ValueError("percentile_table needs at least one summary")
    cols, p95, p5 = [], [], []
    for label, s in summaries.items():
        _check_summary(label, s)
        for a in _TABLE_AXES:
            cols.append((f"{label} (rad)", AXIS_LABELS[a]))
            p95.append(s[a]["p95"])
            p5.append(s[a]["p5"])
    return pd.DataFrame([p95, p5], index=pd.Index(["95%", "5%"], name="Test"),
                        columns=pd.MultiIndex.from_tuples(cols))


def markdown_table(df, digits: int = 4) -> str:
    """A DataFrame as a GitHub Markdown table; two-level columns become "top / sub" headers;
    NaN cells are left empty (as the seed's tables leave them)."""
    def fmt(v) -> str:
        if isinstance(v, (float, np.floating)):
            return "" if math.isnan(v) else f"{v:.{digits}f}"
        return str(v)

    if getattr(df.columns, "nlevels", 1) > 1:
        heads = [" / ".join(str(x) for x in c) for c in df.columns]
    else:
        heads = [str(c) for c in df.columns]
    index_name = df.index.name or ""
    lines = ["| " + " | ".join([index_name] + heads) + " |",
             "|" + "---|" * (len(heads) + 1)]
    for idx, row in zip(df.index, df.itertuples(index=False)):
        lines.append("| " + " | ".join([str(idx)] + [fmt(v) for v in row]) + " |")
    return "\n".join(lines) + "\n"


def write_table(df, folder: str | Path, stem: str, digits: int = 4) -> tuple[Path, Path]:
    """Write ``df`` as ``folder/stem.csv`` (full precision) and ``folder/stem.md``."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    csv_path, md_path = folder / f"{stem}.csv", folder / f"{stem}.md"
    flat = df.copy()
    if getattr(flat.columns, "nlevels", 1) > 1:
        flat.columns = [" ".join(str(x) for x in c) for c in flat.columns]
    write_text(csv_path, flat.to_csv(float_format="%.9g"))
    write_text(md_path, markdown_table(df, digits))
    return csv_path, md_path


# ---------------------------------------------------------------------------- figures
def _figure(**kw):
    """A figure that belongs to no GUI: drawn and saved without a backend being chosen."""
    from matplotlib.figure import Figure

    return Figure(**kw)


_COLOURS = {"yaw": "tab:blue", "pitch": "tab:orange", "roll": "tab:green",
            "geodesic": "black"}


def _save(fig, path: str | Path) -> Path:
    return save_figure(fig, path, dpi=120)


def _check_series(t, arr, name: str) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(t, dtype=float)
    arr = np.asarray(arr, dtype=float)
    if t.ndim != 1 or arr.shape != (len(t), 3):
        raise ValueError(f"{name} must have shape ({len(t)}, 3) for {len(t)} times, "
                         f"got {arr.shape}")
    return t, arr


def plot_tracking(t, ypr_ref, ypr_meas, path: str | Path, title: str = "",
                  degrees: bool = False, t_meas=None) -> Path:
    """Reference (dotted) and measured (solid) yaw, pitch, roll over time (s).

    ypr_ref: (N, 3) rad at times ``t``; ypr_meas: (K, 3) rad at ``t_meas`` (default ``t``);
    ``degrees`` plots in degrees (the axis says so).
    """
    t, ref = _check_series(t, ypr_ref, "ypr_ref")
    tm, meas = _check_series(t if t_meas is None else t_meas, ypr_meas, "ypr_meas")
    k = 180.0 / math.pi if degrees else 1.0
    fig = _figure(figsize=(9, 4.2))
    ax = fig.subplots()
    for i, axis in enumerate(("yaw", "pitch", "roll")):
        ax.plot(t, k * ref[:, i], ":", color=_COLOURS[axis], lw=1.6, label=f"{axis} reference")
        ax.plot(tm, k * meas[:, i], "-", color=_COLOURS[axis], lw=1.0, label=f"{axis} measured")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("angle (deg)" if degrees else "angle (rad)")
    ax.set_title(title or "Reference (dotted) and measured (solid)")
    ax.grid(alpha=0.3)
    ax.legend(ncol=3, fontsize=8, loc="upper right")
    fig.tight_layout()
    return _save(fig, path)


def plot_error(t, errors: Mapping[str, np.ndarray], path: str | Path, title: str = "") -> Path:
    """Signed yaw, pitch, roll errors and the geodesic error (rad) over time (s); ``errors``
    as ``Comparison.errors`` / ``metrics.error_series`` (any subset of the four)."""
    t = np.asarray(t, dtype=float)
    fig = _figure(figsize=(9, 4.2))
    ax = fig.subplots()
    for axis in ("yaw", "pitch", "roll", "geodesic"):
        if axis in errors:
            e = np.asarray(errors[axis], dtype=float)
            if e.shape != t.shape:
                raise ValueError(f"errors[{axis!r}] has shape {e.shape}, times {t.shape}")
            ax.plot(t, e, color=_COLOURS[axis], lw=1.0 if axis != "geodesic" else 0.8,
                    ls="-" if axis != "geodesic" else "--", label=axis)
    ax.axhline(0.0, color="grey", lw=0.5)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("error (rad)")
    ax.set_title(title or "Error (measured - reference; geodesic angle dashed)")
    ax.grid(alpha=0.3)
    ax.legend(ncol=4, fontsize=8, loc="upper right")
    fig.tight_layout()
    return _save(fig, path)


def plot_error_distributions(groups: Mapping[str, Mapping[str, np.ndarray]],
                             path: str | Path, title: str = "",
                             axes: Sequence[str] = ("yaw", "pitch", "roll", "geodesic")
                             ) -> Path:
    """|error| (rad) per axis per test as box plots: box = quartiles, line = median, whiskers
    at the 5th and 95th percentiles (the seed's Table 4), diamond = mean.

    groups: {test label: {axis: errors (K,)}} (e.g. ``{c.label: c.errors}``).
    """
    if not groups:
        raise ValueError("plot_error_distributions needs at least one group")
    labels = list(groups)
    n_ax = len(axes)
    fig = _figure(figsize=(max(6.0, 1.3 * len(labels) * n_ax * 0.45 + 2), 4.5))
    ax = fig.subplots()
    width = 0.8 / n_ax
    for j, axis in enumerate(axes):
        data = []
        for g in labels:
            if axis not in groups[g]:
                raise ValueError(f"group {g!r} has no {axis!r} errors")
            data.append(np.abs(np.asarray(groups[g][axis], dtype=float)))
        pos = np.arange(len(labels)) + (j - (n_ax - 1) / 2) * width
        bp = ax.boxplot(data, positions=pos, widths=width * 0.9, whis=(5, 95),
                        showfliers=False, patch_artist=True, showmeans=True,
                        medianprops={"color": "black"},
                        meanprops={"marker": "D", "markersize": 3,
                                   "markerfacecolor": "white", "markeredgecolor": "black"})
        for patch in bp["boxes"]:
            patch.set_facecolor(_COLOURS.get(axis, "grey"))
            patch.set_alpha(0.55)
        ax.plot([], [], "s", color=_COLOURS.get(axis, "grey"), alpha=0.55, label=axis)
    ax.set_xticks(np.arange(len(labels)))
    ax.set_xticklabels(labels, rotation=20 if len(labels) > 3 else 0, ha="right"
                       if len(labels) > 3 else "center", fontsize=8)
    ax.set_ylabel("|error| (rad)")
    ax.set_title(title or "|error| per test (whiskers: 5th-95th percentile, diamond: mean)")
    ax.grid(axis="y", alpha=0.3)
    ax.legend(fontsize=8, ncol=len(axes))
    fig.tight_layout()
    return _save(fig, path)


# ---------------------------------------------------------------------------- report
def _slug(text: str) -> str:
    out = "".join(ch if ch.isalnum() or ch in "+-" else "_" for ch in text)
    return "_".join(p for p in out.split("_") if p) or "x"


def write_report(folder: str | Path, comparisons: Sequence, title: str = "Tracking error",
                 notes: Sequence[str] = (), summary: Mapping | None = None) -> Path:
    """Tables (CSV + Markdown), figures (PNG), each comparison's samples (CSV) and
    ``report.md`` for ``comparisons`` (``analysis.align.Comparison``s, distinct labels).

    notes: paragraphs written under the title; summary: written as ``summary.json`` too.
    Returns the path of ``report.md``.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if not comparisons:
        raise ValueError("write_report needs at least one comparison")
    labels = [c.label for c in comparisons]
    if len(set(labels)) != len(labels):
        raise ValueError(f"comparison labels must be distinct, got {labels}")
    summaries = {c.label: c.summary for c in comparisons}
    err_df = error_table(summaries)
    pct_df = percentile_table(summaries)
    write_table(err_df, folder, "error_table")
    write_table(pct_df, folder, "percentile_table")
    fig_dist = plot_error_distributions({c.label: c.errors for c in comparisons},
                                        folder / "error_distributions.png")
    lines = [f"# {title}", ""]
    lines += [f"{n}\n" for n in notes]
    lines += ["## Max and mean |error| (as the seed's Tables 1-3)", "", markdown_table(err_df),
              "## Percentiles of |error| (as the seed's Table 4)", "", markdown_table(pct_df),
              "## Distributions (as the seed's Figure 14)", "",
              f"![|error| per test]({fig_dist.name})", ""]
    for c in comparisons:
        slug = _slug(c.label)
        f_track = plot_tracking(c.t_ref, c.ypr_ref, c.ypr_meas,
                                folder / f"tracking_{slug}.png",
                                title=f"{c.label}: reference (dotted) and measured (solid)")
        f_err = plot_error(c.t_ref, c.errors, folder / f"error_{slug}.png",
                           title=f"{c.label}: error (measured - reference)")
        write_text(folder / f"samples_{slug}.csv",
                   c.to_pandas().to_csv(index=False, float_format="%.9g"))
        lines += [f"## {c.label}", ""]
        if c.alignment is not None:
            a = c.alignment
            extra = ""
            if a.offset_std_s is not None:
                extra = f" (1σ {a.offset_std_s * 1e3:.3f} ms"
                extra += f", {a.rate_std * 1e6:.1f} ppm)" if a.rate_std is not None else ")"
            lines += [f"Alignment `{a.method}`: t_mocap = {a.offset_s:.6f} s + "
                      f"{a.rate:.8f} · t_ref (rate {a.rate_ppm:+.1f} ppm){extra}; "
                      f"{len(c.t_ref)} of {c.n_reference} reference samples covered.", ""]
        lines += [f"![tracking]({f_track.name})", "", f"![error]({f_err.name})", ""]
    if summary is not None:
        write_text(folder / "summary.json", json.dumps(summary, indent=2, default=float))
    report = write_text(folder / "report.md", "\n".join(lines))
    return report
