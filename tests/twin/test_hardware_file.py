"""``--preset FILE.toml``: a user's own hardware description (issue 12); the example in
docs/twin.md is the one tested."""

import json
import re
from pathlib import Path

import pytest
from typer.testing import CliRunner

from spmctl.cli import app
from spmctl.errors import ConfigError
from spmctl.twin.settings import hardware, preset

DOC = Path(__file__).resolve().parents[2] / "docs" / "twin.md"


@pytest.fixture()
def doc_file(tmp_path):
    text = DOC.read_text()
    block = re.search(r"```toml\n(# my_spm\.toml.*?)```", text, re.S).group(1)
    path = tmp_path / "my_spm.toml"
    path.write_text(block)
    return path


def test_the_documented_file_describes_a_device(doc_file):
    s = hardware(doc_file)
    base = preset("realistic")
    assert s.name == "my-spm"
    assert s.clock.period_error_ppm == 150.0 and s.mechanism.link_angle_sigma_deg == 0.2
    assert [m[0] for m in s.mocap.markers] == ["Center", "+Y", "+X", "Back"]
    assert s.imu.gyro_bias_sigma == base.imu.gyro_bias_sigma  # the rest from its preset
    assert hardware("thesis") == preset("thesis")


def test_without_a_name_the_file_stem_names_it(tmp_path):
    p = tmp_path / "bench-rig.toml"
    p.write_text('preset = "ideal"\n[clock]\nperiod_error_ppm = 10.0\n')
    assert hardware(p).name == "bench-rig"
    with pytest.raises(ConfigError, match="cannot read"):
        hardware(tmp_path / "missing.toml")


def test_simulate_runs_on_the_documented_file(doc_file, tmp_path):
    out = tmp_path / "sim"
    res = CliRunner().invoke(app, ["simulate", "--trial", "YT", "--preset", str(doc_file),
                                   "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["preset"] == "my-spm"
    saved = json.loads((out / "settings.json").read_text())
    assert saved["settings"]["clock"]["period_error_ppm"] == 150.0
    # simulate into the same folder again: a new numbered one, the first left as it was
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    res = CliRunner().invoke(app, ["simulate", "--trial", "YT", "--preset", str(doc_file),
                                   "--out", str(out), "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["preset"] == "my-spm"
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert (tmp_path / "sim-2" / "summary.json").is_file()


def test_run_validates_the_file_before_any_session(tmp_path):
    p = tmp_path / "typo.toml"
    p.write_text("[clock]\nperiod_error_pmm = 3\n")
    res = CliRunner().invoke(app, ["run", "--preset", str(p), "--out", str(tmp_path / "r")])
    assert res.exit_code == 2 and "period_error_pmm" in res.output
    assert not (tmp_path / "r").exists()
