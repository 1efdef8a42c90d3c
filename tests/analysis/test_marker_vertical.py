"""The base frame's vertical from the lab (VICON floor calibration) by default; the marker
plane's normal only on request and only for a planar layout (issue 12).

Truth is independent of the analysis: the platform follows the reference exactly, the twin's
mocap model puts markers at different heights in a lab yawed against the base, with noise,
dropouts, a clock-rate error and an offset, and writes the file with the twin's VICON writer.
"""

import dataclasses
import json
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation
from typer.testing import CliRunner

from spmctl.analysis.markers import orientation_from_markers
from spmctl.analysis.mocap import MarkerTrajectories, MocapFormatError, read_vicon_csv
from spmctl.cli.app import app
from spmctl.rotations import rotation_from_ypr
from spmctl.trajectory import trial
from spmctl.twin.mocap import MocapFrames, MocapModel, write_vicon_csv
from spmctl.twin.settings import MocapSettings

# markers on 3D-printed mounts of different heights (m, platform frame): 5 cm of spread
TALL = (("Center", 0.0, 0.0, 0.010), ("+Y", 0.0, 0.085, 0.035), ("+X", 0.070, 0.0, -0.004),
        ("Back", -0.045, -0.060, 0.022), ("Side", -0.080, 0.020, 0.048))
FLAT = tuple((n, x, y, -0.004) for n, x, y, _ in TALL)


def _mocap_file(path, markers=TALL, lab_yaw_deg=23.0, noise_m=5e-5, dropout=0.02,
                clock_ppm=3000.0, offset_s=1.3, seed=0):
    """A VICON file of a platform that follows YPRT exactly: ``t_mocap = offset + rate τ``."""
    traj = trial("YPRT")
    rate = 1.0 + clock_ppm * 1e-6
    settings = MocapSettings(marker_noise_m=noise_m, dropout_prob=dropout, markers=markers,
                             lab_yaw_rad=math.radians(lab_yaw_deg))
    model = MocapModel(settings, np.random.default_rng(seed))
    frame = np.arange(1, int((offset_s + rate * (traj.duration + 1.5)) * 100) + 1)
    t_mocap = (frame - 1) / 100.0
    tau = np.clip((t_mocap - offset_s) / rate, traj.t[0], traj.t[-1])
    ypr, _ = traj.at(tau)
    pos = model.observe(rotation_from_ypr(ypr))
    frames = MocapFrames(frame, t_mocap, tau, model.names, pos)
    return write_vicon_csv(path, frames), traj


@pytest.fixture(scope="module")
def tall_file(tmp_path_factory):
    return _mocap_file(tmp_path_factory.mktemp("vicon") / "tall.csv")[0]


def test_acceptance_analyze_on_tall_markers_in_a_yawed_lab(tall_file, tmp_path):
    res = CliRunner().invoke(app, ["analyze", "--reference", "YPRT", "--mocap", str(tall_file),
                                   "--out", str(tmp_path / "an"), "--json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.stdout)
    assert summary["source"]["vertical"] == "lab"
    assert summary["source"]["layout_off_plane_mm"] > 2  # the layout is far from planar
    assert summary["error_rad"]["geodesic"]["p95"] <= 0.005
    assert summary["samples"] == summary["reference_samples"]
    assert summary["alignment"]["offset_s"] == pytest.approx(1.3, abs=2e-3)
    assert summary["alignment"]["rate_ppm"] == pytest.approx(3000, abs=100)
    assert "lab's +Z (VICON's floor calibration)" in (tmp_path / "an" / "report.md").read_text()


def test_marker_plane_on_request_refuses_a_tall_layout(tall_file, tmp_path):
    out = tmp_path / "an"
    res = CliRunner().invoke(app, ["analyze", "--reference", "YPRT", "--mocap", str(tall_file),
                                   "--out", str(out), "--vertical", "markers"])
    assert res.exit_code == 2
    assert "not coplanar" in res.output and "Traceback" not in res.output
    assert not out.exists()


def test_marker_plane_normal_of_a_tall_layout_is_what_went_wrong(tall_file):
    """The old default: the best plane through tall markers tilts the base frame (the issue's
    0.08 rad); with a loose enough tolerance it can still be had, and it is visibly wrong."""
    mk = read_vicon_csv(tall_file)
    lab = orientation_from_markers(mk)
    plane = orientation_from_markers(mk, vertical="markers", planar_tol_m=0.1)
    tilt = (lab.lab_from_base.inv() * plane.lab_from_base).magnitude()
    assert tilt > 0.05
    assert lab.vertical == "lab" and plane.vertical == "markers"


def _synthetic(markers, lab: Rotation, n=80, seed=1):
    """Noise-free frames: home for 20 frames, then random poses up to 0.5 rad."""
    rng = np.random.default_rng(seed)
    poses = Rotation.concatenate([Rotation.identity(20),
                                  Rotation.from_rotvec(rng.uniform(-0.3, 0.3, (n - 20, 3)))])
    p = np.array([m[1:] for m in markers])
    pos = lab.apply(np.einsum("nij,mj->nmi", poses.as_matrix(), p).reshape(-1, 3))
    pos = pos.reshape(n, len(markers), 3) + np.array([0.4, -0.1, 0.9])
    frame = np.arange(1, n + 1)
    return MarkerTrajectories(frame, (frame - 1) / 100.0, 100.0, "SPM",
                              tuple(m[0] for m in markers), pos), poses


@pytest.mark.parametrize("yaw_deg", [0.0, 23.0, -140.0])
def test_lab_vertical_is_exact_for_a_non_coplanar_layout_in_a_yawed_lab(yaw_deg):
    mk, truth = _synthetic(TALL, Rotation.from_euler("z", yaw_deg, degrees=True))
    meas = orientation_from_markers(mk, static_window_s=0.0)
    assert np.max((meas.rotation.inv() * truth).magnitude()) < 1e-9
    with pytest.raises(MocapFormatError, match="not coplanar"):
        orientation_from_markers(mk, vertical="markers")


def test_marker_plane_in_a_tilted_lab_needs_a_planar_layout():
    tilted = Rotation.from_euler("zyx", [0.4, 0.05, -0.03])
    mk, truth = _synthetic(FLAT, tilted)
    meas = orientation_from_markers(mk, vertical="markers", static_window_s=0.0)
    assert np.max((meas.rotation.inv() * truth).magnitude()) < 1e-9
    assert meas.layout_off_plane_m < 1e-12
    # one marker 3 mm off the plane: over the 0.3 mm tolerance, a clear error
    bumped = tuple((n, x, y, z + (3e-3 if n == "Side" else 0.0)) for n, x, y, z in FLAT)
    mk2, _ = _synthetic(bumped, tilted)
    with pytest.raises(MocapFormatError, match=r"tolerance 0\.30 mm"):
        orientation_from_markers(mk2, vertical="markers")


def test_vertical_must_be_named():
    mk, _ = _synthetic(FLAT, Rotation.identity())
    with pytest.raises(ValueError, match="vertical"):
        orientation_from_markers(mk, vertical="plane")
    assert dataclasses.is_dataclass(mk)
