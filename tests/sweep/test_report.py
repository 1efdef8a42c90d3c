"""The sweep report on tables whose answers are known."""

import json

import numpy as np
import pandas as pd
import pytest
from scipy.stats import norm

from spmctl.sweep import spec_from_dict, write_sweep_report
from spmctl.sweep.report import (build_scores, feature_sensitivity, grid_sensitivity,
                                 yield_curves, yield_table)
from spmctl.sweep.tasks import FEATURES

SPEC = {"name": "synthetic", "seed": 0, "builds": 60, "trials": ["YPRT", "YT"],
        "modes": ["external-closed"], "firmwares": ["spmctl", "spmctl+cal"],
        "vary": {"mechanism.zero_offset_sigma_deg": [0.25, 0.5]}}


def _table(rng):
    """Scores known by construction: at sigma 0.5 every build is worse by exactly 2 mrad;
    p95 grows 4 mrad per degree of link-angle error and not with anything else; the
    calibrated firmware is 10x better; build 3 failed once at the first point."""
    spec = spec_from_dict(SPEC)
    n = spec.builds
    feats = {f: rng.uniform(0, 1, n) for f in FEATURES}
    base = 0.004 + 0.004 * feats["link_angle_rms_deg"]
    rows = []
    for p, sigma in enumerate([0.25, 0.5]):
        for fw, scale in (("spmctl", 1.0), ("spmctl+cal", 0.1)):
            for b in range(n):
                for trial, extra in (("YPRT", 0.0), ("YT", -0.001)):
                    status = "failed" if (p == 0 and b == 3 and fw == "spmctl"
                                          and trial == "YT") else "ok"
                    rows.append({"key": f"p{p}-b{b}-{fw}-{trial}", "point": p, "build": b,
                                 "firmware": fw, "trial": trial, "mode": "external-closed",
                                 "status": status, "mechanism.zero_offset_sigma_deg": sigma,
                                 "geodesic_p95": scale * (base[b] + 0.002 * p) + extra,
                                 **{f: v[b] for f, v in feats.items()}})
    return spec, pd.DataFrame(rows), base


def test_scores_yield_and_wilson_interval():
    spec, table, base = _table(np.random.default_rng(1))
    scores = build_scores(table)
    assert len(scores) == 2 * 2 * spec.builds
    s0 = scores[(scores.point == 0) & (scores.firmware == "spmctl")].set_index("build").score
    assert np.isinf(s0[3])                               # a failed session never passes
    np.testing.assert_allclose(s0.drop(3), np.delete(base, 3))  # worst trial = YPRT
    ytab = yield_table(scores, 0.006).set_index(["point", "firmware"])
    k = int(np.sum(np.delete(base, 3) <= 0.006))
    row = ytab.loc[(0, "spmctl")]
    assert row["yield"] == k / spec.builds and row.failed == 1
    z, n, phat = norm.ppf(0.975), spec.builds, k / spec.builds  # Wilson's score interval
    centre = (phat + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * np.sqrt(phat * (1 - phat) / n + z * z / (4 * n * n))
    assert row.yield_lo == pytest.approx(centre - half, rel=1e-9)
    assert row.yield_hi == pytest.approx(centre + half, rel=1e-9)
    assert ytab.loc[(1, "spmctl+cal"), "yield"] == 1.0
    th = np.array([0.005, 0.007])
    curves = yield_curves(scores, th)
    np.testing.assert_allclose(curves.loc[(1, "spmctl", "external-closed")].to_numpy(),
                               [np.mean(base + 0.002 <= t) for t in th])


def test_feature_sensitivity_finds_the_one_that_matters():
    spec, table, _ = _table(np.random.default_rng(2))
    sens = feature_sensitivity(build_scores(table))
    g = sens[(sens.point == 1) & (sens.firmware == "spmctl")].set_index("error")
    true = 0.004 * table.groupby("build").link_angle_rms_deg.first().std(ddof=0)
    assert g.index[0] == "link_angle_rms_deg"          # ranked first
    assert g.loc["link_angle_rms_deg", "dp95_per_sd"] == pytest.approx(true, rel=1e-9)
    assert (g.drop("link_angle_rms_deg").dp95_per_sd.abs() < 1e-12).all()


def test_grid_sensitivity_is_the_paired_change():
    spec, table, _ = _table(np.random.default_rng(3))
    sens = grid_sensitivity(build_scores(table), spec).set_index("firmware")
    assert sens.loc["spmctl", "change"] == pytest.approx(0.002, abs=1e-12)
    assert sens.loc["spmctl+cal", "change"] == pytest.approx(0.0002, abs=1e-12)
    assert sens.loc["spmctl", "builds"] == spec.builds - 1   # the failed build left out
    assert sens.loc["spmctl", "ci_lo"] == pytest.approx(0.002, abs=1e-6)


def test_report_files(tmp_path):
    spec, table, _ = _table(np.random.default_rng(4))
    summary = write_sweep_report(table, spec, tmp_path)
    folder = tmp_path / "report"
    for name in ("summary.md", "yield_curves.png", "sensitivity_builds.png",
                 "sensitivity_grid.png", "yield.csv"):
        assert (folder / name).stat().st_size > 0
    assert json.loads((folder / "summary.json").read_text())["name"] == "synthetic"
    assert len(summary["yield"]) == 4


def test_geometry_table_against_the_closed_form_tilt_limit(tmp_path):
    """The reachable tilt of a coaxial design is exactly beta - (180 - alpha1 - alpha2)
    (docs/kinematics.md); the geometry report finds it for every point of the grid."""
    spec = spec_from_dict({**SPEC, "builds": 2, "vary": {"mechanism.alpha1_deg": [45.0, 55.0],
                                                         "mechanism.beta_deg": [95.0]}})
    from spmctl.sweep.report import geometry_table

    geo = geometry_table(spec)
    assert list(geo.alpha1_deg) == [45.0, 55.0]
    expected = geo.beta_deg - (180.0 - geo.alpha1_deg - geo.alpha2_deg)
    np.testing.assert_allclose(geo.workspace_deg, expected, atol=0.06)
    assert (geo.dexterous_deg <= geo.workspace_deg + 1e-9).all()


def test_geometry_report_of_a_sweep_whose_every_session_failed(tmp_path):
    """Every row failed (a spec's duration_s of 10^9 s once did that): the geometry figure's
    log axis had no positive value and the report ended in an internal ValueError."""
    spec = spec_from_dict({**SPEC, "builds": 2, "vary": {"mechanism.alpha1_deg": [45.0, 55.0]}})
    rows = [{"key": f"p{p}-b{b}-{fw}-{trial}", "point": p, "build": b, "firmware": fw,
             "trial": trial, "mode": "external-closed", "status": "failed",
             "mechanism.alpha1_deg": a, "geodesic_p95": np.nan,
             **{f: np.nan for f in FEATURES}}
            for p, a in enumerate([45.0, 55.0]) for b in range(2)
            for fw in ("spmctl", "spmctl+cal") for trial in ("YPRT", "YT")]
    write_sweep_report(pd.DataFrame(rows), spec, tmp_path)
    assert (tmp_path / "report" / "summary.md").stat().st_size > 0
