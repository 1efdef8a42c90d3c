"""The suite behind ``spmctl run``: a small run end to end, and its input checks."""

from __future__ import annotations


import pytest
from typer.testing import CliRunner

from spmctl.cli.app import app
from spmctl.errors import ConfigError
from spmctl.experiments import SuiteSettings, run_suite
from spmctl.analysis.suite_report import suite_json, write_suite_report



@pytest.mark.slow
def test_open_loop_phase_drift_seed_vs_ours(tmp_path):
    settings = SuiteSettings(trials=("YT",), modes=("external-open",),
                             firmwares=("seed", "spmctl"), workers=1, out=tmp_path)
    results = run_suite(settings)
    assert [r.outcome for r in results] == ["completed", "completed"]
    seed, ours = results
    # the thesis preset's MCU runs ~0.4 % fast: the seed's firmware plays the trajectory that
    # much fast, ours (host clock correction) at the reference's rate
    assert seed.notes["external-open"]["fitted_rate_ppm"] > 2000
    assert abs(ours.notes["external-open"]["fitted_rate_ppm"]) < 300
    assert 0.99 < ours.clock_rate < 0.999  # device s per host s: the fast clock, measured
    # the mocap path agrees with the twin's truth on what it measured
    for r in results:
        mocap = r.errors["external-open"]["geodesic"]["p95"]
        truth = r.errors["truth-external-open"]["geodesic"]["p95"]
        assert mocap == pytest.approx(truth, rel=0.5)
    report = write_suite_report(results, settings.modes, tmp_path / "report")
    assert report.exists() and (tmp_path / "report" / "figures" / "bars_YT.png").exists()
    data = suite_json(results, settings.modes)
    entry = data["seed"]["external-open"]["YT"]
    assert set(entry["error_rad"]) == {"geodesic", "yaw", "pitch", "roll"}
    assert set(entry["error_rad"]["geodesic"]) == {"max", "mean", "p5", "p95"}


def test_bad_suite_settings_are_rejected():
    with pytest.raises(ConfigError, match="unknown trial"):
        SuiteSettings(trials=("XYZ",))
    with pytest.raises(ConfigError, match="unknown mode"):
        SuiteSettings(modes=("sideways",))
    with pytest.raises(ConfigError, match="unknown firmware"):
        SuiteSettings(firmwares=("marlin",))
    runner = CliRunner()
    res = runner.invoke(app, ["run", "--trials", "YT,NOPE"])
    assert res.exit_code == 2 and "unknown trial" in res.output
    res = runner.invoke(app, ["run", "--preset", "perfect"])
    assert res.exit_code == 2 and "unknown preset" in res.output


def test_a_session_writing_only_the_motion_capture_gives_the_same_errors(tmp_path):
    """The sweep writes only some of the twin's files (``twin_files``): the errors are read back
    from the same mocap.csv, so they are the same; the files left out are not written."""
    from spmctl.experiments import run_twin_session
    from spmctl.twin.recording import TWIN_FILES

    full = run_twin_session("thesis", "spmctl", "closed", "YT", 2, tmp_path / "full",
                            duration_s=3.0)
    some = run_twin_session("thesis", "spmctl", "closed", "YT", 2, tmp_path / "some",
                            duration_s=3.0, twin_files=("mocap.csv", "settings.json"))
    assert full.errors and some.errors == full.errors
    assert sorted(p.name for p in (full.folder / "twin").iterdir()) == sorted(TWIN_FILES)
    assert sorted(p.name for p in (some.folder / "twin").iterdir()) == ["mocap.csv",
                                                                        "settings.json"]
    mocap = "twin/mocap.csv"
    assert (some.folder / mocap).read_bytes() == (full.folder / mocap).read_bytes()
    # a sweep asks for the modes it keeps: those alone are computed, the same numbers
    one = run_twin_session("thesis", "spmctl", "closed", "YT", 2, tmp_path / "one",
                           duration_s=3.0, twin_files=("mocap.csv",),
                           modes=("external-closed",))
    assert set(one.errors) == {"external-closed"} and set(one.series) == {"external-closed"}
    assert one.errors["external-closed"] == full.errors["external-closed"]
    assert one.notes["external-closed"] == full.notes["external-closed"]
    # without the offset-and-rate fit first, the offset fit starts from the cross-correlation
    # and finds the same optimum (to rounding); the facts hold the offset alone
    from spmctl.experiments import session_errors
    from spmctl.trajectory import trial

    errors, _, notes = session_errors(one.folder, trial("YT", duration_s=3.0), "closed", None,
                                      one.folder / "twin" / "mocap.csv", lambda t: t,
                                      modes=("external-closed",), rate_fit=False)
    assert set(notes["external-closed"]) == {"offset_s"}
    for axis, stats in full.errors["external-closed"].items():
        for key, value in stats.items():
            assert errors["external-closed"][axis][key] == pytest.approx(value, abs=1e-9)
    with pytest.raises(ValueError, match="unknown recording file"):
        run_twin_session("thesis", "spmctl", "closed", "YT", 2, tmp_path / "bad",
                         duration_s=1.0, twin_files=("truth.txt",))
