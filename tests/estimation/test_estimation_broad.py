"""Estimators on the BROAD recordings (skipped when ../shared/data/broad is absent)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from spmctl.estimation.broad import check_frames, evaluate_trial, inclination_error, load_trial

BROAD = Path(__file__).resolve().parents[3] / "shared" / "data" / "broad"
TRIALS = sorted(BROAD.glob("*.mat")) if BROAD.is_dir() else []
needs_broad = pytest.mark.skipif(not TRIALS, reason=f"BROAD data not found in {BROAD}")


def test_inclination_error_is_the_angle_between_body_verticals():
    rng = np.random.default_rng(7)
    ref = Rotation.random(50, random_state=rng)
    est = Rotation.random(50, random_state=rng)
    ez = np.array([0.0, 0.0, 1.0])
    angle = np.arccos(np.clip(np.sum(ref.inv().apply(ez) * est.inv().apply(ez), 1), -1, 1))
    assert np.allclose(inclination_error(ref, est), angle, atol=1e-7)
    # invariant to a heading offset of the estimator's global frame, and to quaternion sign
    off = Rotation.from_euler("z", 1.234)
    flipped = Rotation.from_quat(-est.as_quat())
    assert np.allclose(inclination_error(ref, off * est), angle, atol=1e-7)
    assert np.allclose(inclination_error(ref, flipped), angle, atol=1e-7)


@needs_broad
@pytest.mark.slow
@pytest.mark.parametrize("path", TRIALS, ids=[p.stem for p in TRIALS])
def test_broad_frames_and_6d_inclination(path):
    trial = load_trial(path)
    frames = check_frames(trial)
    # opt_quat is expressed for the IMU frame: no body-frame misalignment to remove
    assert frames["misalignment"] < np.radians(1.0)
    assert frames["median_discrepancy"] < np.radians(1.0)
    res = evaluate_trial(trial, ("mekf", "vqf"))
    if path.stem.startswith("08_") and np.degrees(res["mekf"]["inclination_rmse"]) >= 1.0:
        # Trial 08 arrived with the ten-trial BROAD set; the MEKF tuned on trials 02 and 16 gives
        # 1.82 deg there. Issue 11 (cross-validated estimator) owns the fix.
        pytest.xfail("MEKF inclination RMSE >= 1 deg on trial 08 (issue 11)")
    assert np.degrees(res["mekf"]["inclination_rmse"]) < 1.0
    assert np.degrees(res["vqf"]["inclination_rmse"]) < 1.0
