"""The report of a sweep: yield curves, sensitivity with confidence intervals, geometry.

A build's *score* at a point, for one firmware and mode, is its worst geodesic p95 (rad) over
the sweep's trials; a build whose session failed scores infinity (it does not pass). The
*yield* at a threshold is the fraction of builds whose score is within it (Wilson 95 % interval).

Sensitivity, two ways:

* from the builds themselves (any sweep): a least-squares fit of the score on what each build
  realised of every tolerance (``tasks.FEATURES``, standardised), so each coefficient is the
  change of p95 per one standard deviation of that error across builds; 95 % intervals by
  bootstrap over builds;
* from the grid (a sweep that varies a setting): the paired change of p95 from its lowest to its
  highest level on the same builds (common random numbers), bootstrap 95 % interval.

Figures are drawn with matplotlib's object API (no backend is chosen here).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from spmctl.analysis.report import markdown_table
from spmctl.sweep.spec import SweepSpec
from spmctl.sweep.tasks import FEATURES

__all__ = ["build_scores", "yield_table", "yield_curves", "feature_sensitivity",
           "grid_sensitivity", "geometry_table", "write_sweep_report"]

_BOOT = 400
_GEOMETRY = ("mechanism.alpha1_deg", "mechanism.alpha2_deg", "mechanism.beta_deg")


def build_scores(table: pd.DataFrame) -> pd.DataFrame:
    """One row per (point, build, firmware, mode): ``score`` (worst p95 over the trials, inf
    when a session failed), the build's features and the point's values."""
    df = table.copy()
    df["p95"] = np.where(df.status == "ok", df.geodesic_p95, np.inf)
    keys = ["point", "build", "firmware", "mode"]
    extra = [c for c in df.columns if "." in c] + [f for f in FEATURES if f in df.columns]
    agg = {"p95": "max", **{c: "first" for c in extra}}
    out = df.groupby(keys, sort=True).agg(agg).rename(columns={"p95": "score"})
    return out.reset_index()


def _wilson(k: int, n: int) -> tuple[float, float]:
    if n == 0:
        return math.nan, math.nan
    from scipy.stats import binomtest

    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    return float(ci.low), float(ci.high)


def yield_table(scores: pd.DataFrame, threshold: float) -> pd.DataFrame:
    """Per point, firmware and mode: builds, failures, yield at ``threshold`` with its 95 %
    interval, median and 90th percentile of the score."""
    rows = []
    for (p, fw, mode), g in scores.groupby(["point", "firmware", "mode"], sort=True):
        s = g.score.to_numpy()
        k = int(np.sum(s <= threshold))
        lo, hi = _wilson(k, len(s))
        finite = s[np.isfinite(s)]
        rows.append({"point": p, "firmware": fw, "mode": mode, "builds": len(s),
                     "failed": int(np.sum(~np.isfinite(s))), "yield": k / len(s),
                     "yield_lo": lo, "yield_hi": hi,
                     "p95_median": float(np.median(s)) if len(finite) else math.nan,
                     "p95_q90": float(np.quantile(s, 0.9, method="higher"))
                     if len(finite) else math.nan})
    return pd.DataFrame(rows)


def yield_curves(scores: pd.DataFrame, thresholds: np.ndarray) -> pd.DataFrame:
    """Yield against threshold: one column per threshold, rows (point, firmware, mode)."""
    out = {}
    for key, g in scores.groupby(["point", "firmware", "mode"], sort=True):
        s = g.score.to_numpy()
        out[key] = [float(np.mean(s <= t)) for t in thresholds]
    df = pd.DataFrame.from_dict(out, orient="index", columns=[f"{t:.4g}" for t in thresholds])
    df.index = pd.MultiIndex.from_tuples(df.index, names=["point", "firmware", "mode"])
    return df


def _boot_ci(stat, n: int, rng, reps: int = _BOOT):
    vals = np.array([stat(rng.integers(0, n, n)) for _ in range(reps)])
    return np.nanpercentile(vals, [2.5, 97.5], axis=0)


def feature_sensitivity(scores: pd.DataFrame, seed: int = 0) -> pd.DataFrame:
    """Per firmware and mode: change of p95 (rad) per standard deviation of each realised
    error, least squares over the builds (finite scores), bootstrap 95 % interval."""
    rows = []
    for (p, fw, mode), g in scores.groupby(["point", "firmware", "mode"], sort=True):
        g = g[np.isfinite(g.score)]
        feats = [f for f in FEATURES if f in g and g[f].std() > 0]
        if len(g) < len(feats) + 3 or not feats:
            continue
        x = g[feats].to_numpy(float)
        x = (x - x.mean(0)) / x.std(0)
        a = np.column_stack([np.ones(len(x)), x])
        y = g.score.to_numpy(float)

        def fit(idx, a=a, y=y):
            return np.linalg.lstsq(a[idx], y[idx], rcond=None)[0][1:]

        coef = fit(np.arange(len(y)))
        lo, hi = _boot_ci(fit, len(y), np.random.default_rng(seed))
        for f, c, lo_, hi_ in zip(feats, coef, lo, hi):
            rows.append({"point": p, "firmware": fw, "mode": mode, "error": f,
                         "dp95_per_sd": c, "ci_lo": lo_, "ci_hi": hi_})
    df = pd.DataFrame(rows)
    if len(df):
        df = df.assign(_a=-df.dp95_per_sd.abs()).sort_values(
            ["point", "firmware", "mode", "_a"]).drop(columns="_a")
    return df.reset_index(drop=True)


def grid_sensitivity(scores: pd.DataFrame, spec: SweepSpec, seed: int = 0) -> pd.DataFrame:
    """Per varied setting, firmware and mode: paired change of the builds' median p95 from the
    setting's lowest to its highest level (other settings at their first level), bootstrap
    95 % interval over builds."""
    rows = []
    points = spec.points()
    for key, levels in spec.vary.items():
        if len(levels) < 2 or not all(isinstance(v, (int, float)) for v in levels):
            continue
        lo_v, hi_v = min(levels), max(levels)
        others = {k: v[0] for k, v in spec.vary.items() if k != key}

        def point_of(v, key=key, others=others):
            return next(i for i, pt in enumerate(points)
                        if pt[key] == v and all(pt[k] == o for k, o in others.items()))

        p_lo, p_hi = point_of(lo_v), point_of(hi_v)
        for (fw, mode), g in scores.groupby(["firmware", "mode"], sort=True):
            a = g[g.point == p_lo].set_index("build").score
            b = g[g.point == p_hi].set_index("build").score
            both = a.index.intersection(b.index)
            a, b = a[both].to_numpy(), b[both].to_numpy()
            ok = np.isfinite(a) & np.isfinite(b)
            a, b = a[ok], b[ok]
            if len(a) < 2:
                continue

            def stat(idx, a=a, b=b):
                return np.median(b[idx]) - np.median(a[idx])

            ci = _boot_ci(stat, len(a), np.random.default_rng(seed))
            rows.append({"setting": key, "from": lo_v, "to": hi_v, "firmware": fw,
                         "mode": mode, "builds": len(a), "p95_from": float(np.median(a)),
                         "p95_to": float(np.median(b)), "change": stat(np.arange(len(a))),
                         "ci_lo": ci[0], "ci_hi": ci[1]})
    df = pd.DataFrame(rows)
    if len(df):
        df = df.assign(_a=-df.change.abs()).sort_values(["firmware", "mode", "_a"]).drop(
            columns="_a")
    return df.reset_index(drop=True)


def geometry_table(spec: SweepSpec) -> pd.DataFrame:
    """Per point of a geometry sweep: the nominal design's workspace (tilt reachable in every
    direction, deg), its dexterity-limited part (condition number <= 10) and the condition
    number at home."""
    if not any(k in spec.vary for k in _GEOMETRY):
        return pd.DataFrame()
    from scipy.spatial.transform import Rotation

    from spmctl.kinematics.spm import CoaxialSPM
    from spmctl.kinematics.workspace import analyse_workspace

    rows = []
    for p, values in enumerate(spec.points()):
        m = spec.hardware(values).mechanism
        row = {"point": p, "alpha1_deg": m.alpha1_deg, "alpha2_deg": m.alpha2_deg,
               "beta_deg": m.beta_deg}
        try:
            spm = CoaxialSPM.from_degrees(m.alpha1_deg, m.alpha2_deg, m.beta_deg)
            ws = analyse_workspace(spm, directions=36, yaws=3, coarse_step_deg=1.0,
                                   tol_deg=0.05)
            row.update(workspace_deg=math.degrees(ws.min_tilt_limit),
                       dexterous_deg=math.degrees(ws.min_tilt_limit_dexterity),
                       cond_home=float(spm.condition_number(Rotation.identity())))
        except Exception as exc:  # a design the kinematics rejects is reported, not fatal
            row.update(workspace_deg=math.nan, dexterous_deg=math.nan, cond_home=math.nan,
                       note=str(exc)[:80])
        rows.append(row)
    return pd.DataFrame(rows)


# ---------------------------------------------------------------------------- figures
def _save(fig: Figure, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


def _point_label(spec: SweepSpec, p: int) -> str:
    values = spec.points()[p]
    return ", ".join(f"{k.split('.')[-1]}={v}" for k, v in values.items()) or "all builds"


def plot_yield(curves: pd.DataFrame, spec: SweepSpec, thresholds, path: Path) -> Path:
    points = sorted({k[0] for k in curves.index})
    shown = points[:9]
    ncol = min(3, len(shown))
    nrow = math.ceil(len(shown) / ncol)
    fig = Figure(figsize=(4.8 * ncol, 3.6 * nrow), layout="constrained")
    axes = fig.subplots(nrow, ncol, squeeze=False).ravel()
    for ax, p in zip(axes, shown):
        for (pp, fw, mode), vals in curves.iterrows():
            if pp == p:
                ax.semilogx(thresholds, vals.to_numpy(), label=f"{fw} {mode}")
        ax.axvline(spec.threshold_rad, color="grey", ls="--", lw=0.8)
        ax.set_title(_point_label(spec, p), fontsize=9)
        ax.set_xlabel("p95 threshold (rad)")
        ax.set_ylabel("yield (fraction of builds)")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    for ax in axes[len(shown):]:
        ax.set_visible(False)
    fig.suptitle(f"{spec.name}: builds within a p95 threshold ({spec.builds} builds/point)")
    return _save(fig, path)


def plot_sensitivity(df: pd.DataFrame, label: str, value: str, path: Path, title: str) -> Path:
    """One panel per firmware and mode (each on its own scale): effect and 95 % interval."""
    groups = list(df.groupby(["firmware", "mode"], sort=True))
    rows = max(len(g) for _, g in groups)
    fig = Figure(figsize=(5.0 * len(groups), 1.0 + 0.45 * rows), layout="constrained")
    axes = fig.subplots(1, len(groups), squeeze=False).ravel()
    for i, (ax, ((fw, mode), g)) in enumerate(zip(axes, groups)):
        y = -np.arange(len(g))
        v = g[value].to_numpy()
        ax.errorbar(v, y, xerr=[v - g.ci_lo.to_numpy(), g.ci_hi.to_numpy() - v], fmt="o",
                    color=f"C{i}", capsize=3)
        ax.axvline(0, color="grey", lw=0.8)
        ax.set_yticks(y, [str(x) for x in g[label]], fontsize=8)
        ax.set_xlabel("change of p95 geodesic error (rad)")
        ax.set_title(f"{fw}, {mode}", fontsize=9)
        ax.grid(True, axis="x", alpha=0.3)
    fig.suptitle(f"{title} (95 % intervals)", fontsize=10)
    return _save(fig, path)


def plot_geometry(geo: pd.DataFrame, ytab: pd.DataFrame, path: Path) -> Path:
    fig = Figure(figsize=(10, 4), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    labels = [f"{r.alpha1_deg:g}/{r.alpha2_deg:g}/{r.beta_deg:g}" for r in geo.itertuples()]
    x = np.arange(len(geo))
    ax1.bar(x - 0.2, geo.workspace_deg, 0.4, label="reachable tilt (every direction)")
    ax1.bar(x + 0.2, geo.dexterous_deg, 0.4, label="with condition number <= 10")
    ax1.set_xticks(x, labels, rotation=45, fontsize=7)
    ax1.set_xlabel("alpha1/alpha2/beta (deg)")
    ax1.set_ylabel("tilt (deg)")
    ax1.set_title("workspace and dexterity (nominal design)", fontsize=10)
    ax1.legend(fontsize=7)
    for i, (fw_mode, g) in enumerate(ytab.groupby(["firmware", "mode"], sort=True)):
        g = g.set_index("point").reindex(geo.point)
        v = g.p95_median.to_numpy(float)
        ax2.plot(x, np.where(np.isfinite(v), v, np.nan), "o-", color=f"C{i}",
                 label=" ".join(fw_mode))
        gone = ~np.isfinite(v)  # most builds of the design failed (e.g. out of its workspace)
        if gone.any():
            ax2.plot(x[gone], np.full(gone.sum(), 0.97 - 0.04 * i), "x", color=f"C{i}",
                     transform=ax2.get_xaxis_transform(), ms=8,
                     label=f"{' '.join(fw_mode)}: most builds failed (results.csv says why)")
    ax2.set_xticks(x, labels, rotation=45, fontsize=7)
    if (ytab.p95_median.to_numpy(float) > 0).any():  # a log axis needs one value to show
        ax2.set_yscale("log")
    ax2.set_ylabel("median p95 over builds (rad)")
    ax2.set_title("tracking with the same tolerances", fontsize=10)
    ax2.legend(fontsize=7)
    return _save(fig, path)


# ---------------------------------------------------------------------------- the report
def write_sweep_report(table: pd.DataFrame, spec: SweepSpec, out: str | Path,
                       header: str = "") -> dict:
    """Tables (CSV + Markdown), figures (PNG) and ``summary.md``/``summary.json`` in
    ``out/report``; returns the summary dict (what ``--json`` prints)."""
    folder = Path(out) / "report"
    folder.mkdir(parents=True, exist_ok=True)
    scores = build_scores(table)
    thresholds = np.geomspace(1e-3, 0.5, 60)
    ytab = yield_table(scores, spec.threshold_rad)
    curves = yield_curves(scores, thresholds)
    fsens = feature_sensitivity(scores, seed=spec.seed)
    gsens = grid_sensitivity(scores, spec, seed=spec.seed)
    geo = geometry_table(spec)
    ytab.to_csv(folder / "yield.csv", index=False)
    curves.to_csv(folder / "yield_curves.csv")
    fsens.to_csv(folder / "sensitivity_builds.csv", index=False)
    gsens.to_csv(folder / "sensitivity_grid.csv", index=False)
    figs = {"yield": plot_yield(curves, spec, thresholds, folder / "yield_curves.png")}
    if len(fsens):
        figs["sensitivity_builds"] = plot_sensitivity(
            fsens.assign(label=[f"{e} (point {p})" if len(spec.points()) > 1 else e
                                for e, p in zip(fsens.error, fsens.point)]),
            "label", "dp95_per_sd", folder / "sensitivity_builds.png",
            "p95 change per 1 SD of each realised build error")
    if len(gsens):
        figs["sensitivity_grid"] = plot_sensitivity(
            gsens.assign(label=[f"{s.split('.')[-1]} {a:g}->{b:g}" for s, a, b in
                                zip(gsens.setting, gsens["from"], gsens["to"])]),
            "label", "change", folder / "sensitivity_grid.png",
            "median p95 change, lowest to highest level (same builds)")
    if len(geo):
        geo.to_csv(folder / "geometry.csv", index=False)
        figs["geometry"] = plot_geometry(geo, ytab, folder / "geometry.png")
    points = spec.points()
    lines = [f"# Sweep `{spec.name}`", "", header, "",
             f"{spec.builds} builds per point, {len(points)} point(s), trials "
             f"{', '.join(spec.trials)}; a build passes when its worst p95 geodesic error is "
             f"within {spec.threshold_rad:g} rad.", "", "## Yield", "",
             markdown_table(ytab.assign(point=[_point_label(spec, p) for p in ytab.point])
                            .set_index("point"), 4),
             "![yield](yield_curves.png)", ""]
    if len(fsens):
        lines += ["## Which tolerance costs the most (realised build errors)", "",
                  markdown_table(fsens.set_index("point"), 5),
                  "![sensitivity](sensitivity_builds.png)", ""]
    if len(gsens):
        lines += ["## Sensitivity over the grid (same builds at each level)", "",
                  markdown_table(gsens.set_index("setting"), 5),
                  "![grid sensitivity](sensitivity_grid.png)", ""]
    if len(geo):
        lines += ["## Geometry", "", markdown_table(geo.set_index("point"), 2),
                  "![geometry](geometry.png)", ""]
    (folder / "summary.md").write_text("\n".join(lines))
    summary = {"name": spec.name, "threshold_rad": spec.threshold_rad,
               "builds": spec.builds, "points": points,
               "yield": json.loads(ytab.to_json(orient="records")),
               "sensitivity_builds": json.loads(fsens.to_json(orient="records")),
               "sensitivity_grid": json.loads(gsens.to_json(orient="records")),
               "geometry": json.loads(geo.to_json(orient="records")) if len(geo) else [],
               "figures": {k: str(v) for k, v in figs.items()},
               "report": str(folder / "summary.md")}
    (folder / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
