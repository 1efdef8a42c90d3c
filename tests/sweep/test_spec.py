"""Sweep specs: parsing, one-line errors, planning and seeds."""

import subprocess
import sys

import numpy as np
import pytest

from spmctl.errors import ConfigError
from spmctl.sweep import load_spec, plan_sweep, spec_from_dict
from spmctl.sweep.plan import build_seed
from spmctl.twin import DigitalTwin

BASE = {"name": "t", "seed": 5, "builds": 3, "trials": ["YPRT", "yt"],
        "modes": ["standalone", "external-closed", "external-open"],
        "firmwares": ["spmctl", "spmctl+cal"]}


@pytest.mark.parametrize("change, words", [
    ({"bogus": 1}, "unknown key"),
    ({"builds": 0}, "builds must be positive"),
    ({"builds": 2.5}, "builds must be an integer"),
    ({"trials": ["XYZ"]}, "unknown trials"),
    ({"modes": ["sideways"]}, "unknown modes"),
    ({"firmwares": ["other"]}, "unknown firmwares"),
    ({"preset": "nope"}, "unknown preset"),
    ({"vary": {"mechanism": {"alpha1_deg": [50, 190]}}}, "mechanism.alpha1_deg"),
    ({"vary": {"mechanism": {"nonsense": [1, 2]}}}, "mechanism.nonsense"),
    ({"vary": {"mechanism.alpha1_deg": []}}, "non-empty list"),
    ({"draw": {"clock.period_error_ppm": {"uniform": [5, 1]}}}, "not a valid distribution"),
    ({"draw": {"clock.period_error_ppm": {"triangle": [1, 2, 3]}}}, "not a valid"),
    ({"draw": {"imu.odr_error": {"uniform": [-0.1, 0.9]}}}, "imu.odr_error"),
    ({"settings": {"clock": {"warmup_tau_s": -1}}}, "clock.warmup_tau_s"),
    # once accepted: a plan of 10^11 builds that never started, and sessions of 10^9 s that
    # each failed on a 373 GiB array
    # the name is the default folder runs/sweep/NAME: "/etc/x" or "../.." once led out of it
    ({"name": "/etc/x"}, "name must be a plain folder name"),
    ({"name": "../.."}, "name must be a plain folder name"),
    ({"builds": 99999999999}, "builds must be <= 100000"),
    ({"duration_s": 1e9}, "duration_s must be <= 3600"),
    ({"calibration_duration_s": 1e9}, "calibration_duration_s must be <= 3600"),
])
def test_bad_specs_fail_with_one_line_naming_the_problem(change, words):
    with pytest.raises(ConfigError) as info:
        spec_from_dict({**BASE, **change})
    assert words in str(info.value)
    assert "\n" not in str(info.value)


def test_plan_counts_keys_and_shared_build_seeds():
    spec = spec_from_dict({**BASE, "vary": {"mechanism.link_angle_sigma_deg": [0.1, 0.5]},
                           "draw": {"clock.period_error_ppm": {"normal": [4000, 500]}}})
    plan = plan_sweep(spec)
    # 2 points x 3 builds x 2 firmwares x 2 trials x (closed: 2 modes, open: 1 mode)
    assert len(plan.sessions) == 2 * 3 * 2 * 2 * 2
    assert len(plan.row_keys) == 2 * 3 * 2 * 2 * 3 == len(set(plan.row_keys))
    assert len(plan.calibrations) == 2 * 3
    by_build = {}
    for s in plan.sessions:
        by_build.setdefault(s.build, set()).add((s.seed, s.values[-1]))
    # one build: one seed and one drawn clock at every point, firmware and trial
    assert all(len({seed for seed, _ in v}) == 1 for v in by_build.values())
    assert all(len({d for _, d in v}) == 1 for v in by_build.values())
    assert len({s.seed for s in plan.sessions}) == 3
    again = plan_sweep(spec_from_dict({**BASE, "vary": spec.source["vary"],
                                       "draw": spec.source["draw"]}))
    assert again.sessions == plan.sessions


def test_common_random_numbers_scale_the_same_draws():
    """A build at two sigma levels is the same draw scaled: the paired comparison the grid
    sensitivity relies on (checked on the twin itself)."""
    spec = spec_from_dict({**BASE, "vary": {"mechanism.link_angle_sigma_deg": [0.25, 0.5]}})
    p0, p1 = spec.points()
    seed = build_seed(spec.seed, 1)
    t0 = DigitalTwin(spec.hardware(p0), seed=seed, record=False)
    t1 = DigitalTwin(spec.hardware(p1), seed=seed, record=False)
    d0 = t0.mechanism.alpha1 - t0.nominal.alpha1
    d1 = t1.mechanism.alpha1 - t1.nominal.alpha1
    np.testing.assert_allclose(d1, 2 * d0, rtol=1e-12)


def test_load_spec_errors_name_the_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("builds = [")
    with pytest.raises(ConfigError, match="bad.toml: not valid TOML"):
        load_spec(bad)
    with pytest.raises(ConfigError, match="cannot read spec"):
        load_spec(tmp_path / "missing.toml")
    # an empty file (a save cut short) once ran a default sweep of 20 sessions, exit 0
    for text in ("", "# only a comment\n"):
        bad.write_text(text)
        with pytest.raises(ConfigError, match="bad.toml: the spec is empty"):
            load_spec(bad)


def test_examples_parse():
    from pathlib import Path

    root = Path(__file__).resolve().parents[2] / "examples"
    specs = sorted(root.glob("*.toml"))
    assert len(specs) >= 2
    for path in specs:
        plan = plan_sweep(load_spec(path))
        assert plan.sessions


def test_cli_bad_spec_is_one_line_exit_2(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('builds = 2\ntrials = ["NOPE"]\n')
    res = subprocess.run([sys.executable, "-m", "spmctl", "sweep", str(path), "--workers", "0",
                          "--out", str(tmp_path / "o")], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 2
    text = res.stderr.strip()
    assert "unknown trials" in text and "Traceback" not in text
    assert len(text.splitlines()) == 1
    assert not (tmp_path / "o").exists()
