"""`spmctl run --faults`: a lost step injected into a session is found, reported, repaired.

One short suite on the ideal twin (our calibrated firmware; the ideal build *is* the nominal
geometry, so its calibration is ``Calibration.from_nominal``): the same trial with one given
loss and without. The full acceptance (thesis hardware, calibrated firmware,
8 trials x 3 seeds) is ``benchmarks/lost_steps_twin.py``.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pandas as pd
import pytest

from spmctl.analysis.suite_report import suite_json
from spmctl.experiments import SuiteSettings, run_calibration, run_suite
from spmctl.calibration import Calibration
from spmctl.kinematics.spm import CoaxialSPM
from spmctl.twin.faults import faults_from_dict


def test_loss_found_repaired_and_reported(tmp_path):
    spec = faults_from_dict({"step_loss": {"at": [[6.0, 1, -30]]}})
    cal = Calibration.from_nominal(CoaxialSPM.device()).save(tmp_path / "cal.json")
    common = dict(trials=("YS",), modes=("external-closed",), preset="ideal",
                  firmwares=("spmctl+cal",), workers=1, calibration_file=cal)
    (faulted,) = run_suite(SuiteSettings(out=tmp_path / "f", faults=spec, **common))
    (clean,) = run_suite(SuiteSettings(out=tmp_path / "c", **common))
    f = faulted.faults
    assert f["injected"] == [{"t_s": 6.0, "actuator": 1, "microsteps": -30}]
    assert len(f["detected"]) == 1 and f["repaired"] == [True]
    det = f["detected"][0]
    assert det["actuator"] == 1 and 0.0 <= det["t_s"] - 6.0 <= 0.5
    assert abs(det["microsteps"] + 30) <= 2
    assert clean.faults["detected"] == []
    # repaired: the platform jumped with the rotor and the loop brings it back; 4 s later it
    # tracks as without the fault (within the 1-2 microsteps the estimate may be off)
    sf, sc = faulted.series["external-closed"], clean.series["external-closed"]
    late_f = sf.geodesic[sf.t > 10.0].max()
    late_c = sc.geodesic[sc.t > 10.0].max()
    assert late_f <= late_c + 0.003
    assert faulted.errors["external-closed"]["geodesic"]["p95"] <= 0.01
    # the host recorded the report; the device's view and the JSON schema
    ev = pd.read_csv(faulted.folder / "events.csv")
    assert list(ev.kind) == ["lost_steps"] and int(ev.actuator.iloc[0]) == 1
    dev = json.loads((faulted.folder / "device" / "lost_steps.json").read_text())
    assert dev[0]["repaired"] and dev[0]["actuator"] == 1
    js = suite_json([faulted], ("external-closed",))
    entry = js["spmctl+cal"]["external-closed"]["YS"]
    assert "error_rad" in entry and entry["faults"]["detected"] == f["detected"]


def test_bad_fault_file_is_one_error(tmp_path):
    bad = tmp_path / "f.toml"
    bad.write_text("[step_loss]\nmicrosteps = 'many'\n")
    res = subprocess.run([sys.executable, "-m", "spmctl", "run", "--faults", str(bad),
                          "--out", str(tmp_path / "o")], capture_output=True, text=True,
                         timeout=120)
    text = " ".join(res.stderr.replace("│", " ").split())
    assert res.returncode == 2
    assert "microsteps must be [low, high]" in text and "Traceback" not in text
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_repair_on_thesis_hardware_is_followed_by_no_false_loss(tmp_path):
    # One of the sessions of benchmarks/lost_steps_twin.py that failed before the gyro map
    # stopped learning from a loss's own ticks: thesis hardware, seed 0, YPT, the loss its
    # random draw gives (-34 microsteps on actuator 2, 5.701 s in). The make-up move that
    # follows the repair read as two more losses (-20, -12), each "repaired" by moving the
    # count offset and the rotor further off: p95 0.043 rad. Now: one detection, p95 <= 0.01.
    common = dict(trials=("YPT",), modes=("external-closed",), preset="thesis",
                  firmwares=("spmctl+cal",), seed=0, workers=1)
    base = SuiteSettings(out=tmp_path, **common)
    cal = run_calibration(base)
    spec = faults_from_dict({"step_loss": {"at": [[5.701, 2, -34]]}})
    (r,) = run_suite(SuiteSettings(out=tmp_path / "f", faults=spec, calibration_file=cal,
                                   **common))
    det = r.faults["detected"]
    assert [(d["actuator"], abs(d["microsteps"] + 34) <= 2) for d in det] == [(2, True)]
    assert 0.0 <= det[0]["t_s"] - 5.701 <= 0.5
    assert r.errors["external-closed"]["geodesic"]["p95"] <= 0.01
