"""Workspace analysis, the yaw lookup table and their commands."""

from __future__ import annotations

import json
import math
import shutil
import subprocess

import numpy as np
import pytest
from typer.testing import CliRunner

from spmctl import CoaxialSPM
from spmctl.cli.app import app
from spmctl.kinematics.lookup import NO_POSE, YawTable, build_yaw_table
from spmctl.kinematics.workspace import analyse_workspace
from spmctl.rotations import rotation_from_yaw_tilt as tilt_rotation
from spmctl.rotations import wrap_angle, ypr_from_rotation

DEVICE = CoaxialSPM.device()
runner = CliRunner()


def analytic_worst_tilt(spm: CoaxialSPM) -> float:
    """Tilt (rad) at which a limb's platform axis, tilted straight up, leaves its reach.

    Limb i closes iff rho^2 >= k^2 with k = (cos a2 + cos a1 v_z)/sin a1 and rho^2 = 1 - v_z^2:
    (cos a2 + cos a1 z)^2 = sin^2 a1 (1 - z^2) has the root z* = cos a1 cos a2 ± sin a1 sin a2
    ... i.e. z* = cos(a1 - a2) or cos(a1 + a2): the axis may rise to |a1 - a2| from the
    vertical? No: from u = -z, w is at a1 and v at a2 from w, so v is at most a1 + a2 from -z,
    i.e. at least pi - (a1 + a2) from +z. Tilting toward the limb raises v by the tilt, from
    beta to pi - (a1 + a2) from the vertical.
    """
    return spm.beta - (math.pi - (spm.alpha1 + spm.alpha2))


@pytest.mark.parametrize("spm", [DEVICE, CoaxialSPM.textbook(), CoaxialSPM.from_degrees(40, 80, 95)])
def test_workspace_minimum_matches_the_analytic_limit(spm):
    res = analyse_workspace(spm, directions=120, yaws=3)
    assert res.min_tilt_limit == pytest.approx(analytic_worst_tilt(spm), abs=math.radians(0.01))
    assert res.yaw_spread < math.radians(0.01)  # reachability does not depend on yaw
    assert np.all(res.dexterity <= res.geometric + 1e-12)
    assert np.all(res.separation <= res.geometric + 1e-12)


def test_workspace_limits_are_boundaries():
    res = analyse_workspace(DEVICE, directions=36, yaws=1)
    for az, lim in zip(res.azimuth, res.geometric):
        inside = tilt_rotation(0.0, az, lim - math.radians(0.05))
        outside = tilt_rotation(0.0, az, lim + math.radians(0.05))
        assert DEVICE.is_reachable(inside)
        # beyond the limit the device's mode is gone: a limb cannot close or the mode changes
        try:
            ok_out = DEVICE.is_reachable(outside) and DEVICE.condition_number(outside) < 1e6
            det_side = np.sign(np.linalg.det(DEVICE.a_matrix(
                outside.as_matrix()[None], DEVICE.ipk(outside)[None])[0]))
            assert not (ok_out and det_side == DEVICE._home_det_sign)
        except ValueError:
            pass


def test_workspace_rejects_bad_options():
    with pytest.raises(ValueError, match="max_cond"):
        analyse_workspace(DEVICE, max_cond=0.5)
    with pytest.raises(ValueError, match="directions"):
        analyse_workspace(DEVICE, directions=0)


@pytest.fixture(scope="module")
def table():
    return build_yaw_table(DEVICE, step_deg=4.0)


def test_table_nodes_are_exact_fpk(table):
    rng = np.random.default_rng(1)
    # interior nodes: their whole 3x3 neighbourhood has poses, so no interpolation corner is
    # missing whichever way rounding puts the node
    f = np.isfinite(table.yaw)
    interior = f.copy()
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            interior &= np.roll(np.roll(f, di, 0), dj, 1)
    ok = np.argwhere(interior)
    pick = ok[rng.choice(len(ok), 50, replace=False)]
    grid = table.start + table.step * pick
    theta = np.column_stack([np.full(len(pick), table.origin), grid])
    exact = ypr_from_rotation(DEVICE.fpk(theta))[:, 0]
    np.testing.assert_allclose(wrap_angle(table.interpolate(theta) - exact), 0.0, atol=1e-9)
    # a common shift of all actuators (yaw decoupling) changes only the yaw
    shifted = theta + 1.234
    np.testing.assert_allclose(wrap_angle(table.interpolate(shifted) - (exact - 1.234)), 0.0,
                               atol=1e-9)


def test_table_flags_cells_without_pose(table):
    missing = np.argwhere(~np.isfinite(table.yaw))
    assert len(missing) > 0
    i, j = missing[0]
    theta = np.array([table.origin, table.start + i * table.step, table.start + j * table.step])
    assert np.isnan(table.interpolate(theta))
    with pytest.raises(ValueError):
        DEVICE.fpk(theta)


def test_table_interpolation_error_shrinks_with_spacing(table):
    coarse = table.error_against_fpk(DEVICE, samples=3000)
    fine = build_yaw_table(DEVICE, step_deg=2.0).error_against_fpk(DEVICE, samples=3000)
    assert fine["missing_fraction"] == 0.0
    assert fine["max_rad"] < 1e-3
    # bilinear interpolation: error ~ h^2, so halving the step cuts it about 4x
    assert 2.5 < coarse["p95_rad"] / fine["p95_rad"] < 6.0


def test_table_npz_round_trip(tmp_path, table):
    table.save_npz(tmp_path / "t.npz")
    back = YawTable.load_npz(tmp_path / "t.npz")
    np.testing.assert_array_equal(back.yaw, table.yaw)
    assert (back.origin, back.start, back.step) == (table.origin, table.start, table.step)
    (tmp_path / "bad.npz").write_bytes(b"not a table")
    with pytest.raises(ValueError, match="not a yaw table"):
        YawTable.load_npz(tmp_path / "bad.npz")


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs a C compiler")
def test_c_header_compiles_and_matches(tmp_path, table):
    (tmp_path / "table.h").write_text(table.c_header())
    i, j = np.argwhere(np.isfinite(table.yaw))[7]
    mi, mj = np.argwhere(~np.isfinite(table.yaw))[0]
    (tmp_path / "main.c").write_text(
        '#include <stdio.h>\n#include "table.h"\n'
        "int main(void) {\n"
        f'  printf("%d %d %.9g %.9g %.9g %.9g %.9g\\n", SPM_YAW_TABLE_N1, SPM_YAW_TABLE_N2,\n'
        f"         SPM_YAW_TABLE_ORIGIN_RAD, SPM_YAW_TABLE_STEP_RAD, spm_yaw_table[{i}][{j}],\n"
        f"         spm_yaw_table[{mi}][{mj}], SPM_YAW_TABLE_START_RAD);\n"
        "  return 0;\n}\n")
    exe = tmp_path / "a.out"
    subprocess.run(["gcc", "-std=c99", "-Wall", "-Werror", "-o", str(exe), str(tmp_path / "main.c")],
                   check=True, capture_output=True)
    out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout.split()
    assert int(out[0]) == int(out[1]) == table.n
    assert float(out[2]) == pytest.approx(table.origin, abs=1e-6)
    assert float(out[3]) == pytest.approx(table.step, abs=1e-7)
    assert float(out[4]) == pytest.approx(table.yaw[i, j], abs=1e-6)
    assert float(out[5]) == NO_POSE
    assert float(out[6]) == pytest.approx(-math.pi, abs=1e-6)


def test_build_rejects_bad_step():
    with pytest.raises(ValueError, match="divide 360"):
        build_yaw_table(DEVICE, step_deg=7.0)


# --------------------------------------------------------------------- commands
def test_workspace_command_json(tmp_path):
    res = runner.invoke(app, ["workspace", "--json", "--directions", "72", "--yaws", "2",
                              "--out", str(tmp_path / "ws.png")])
    assert res.exit_code == 0, res.output
    data = json.loads(res.output)
    assert data["min_tilt_limit_deg"] == pytest.approx(45.0, abs=0.01)
    assert data["min_tilt_limit_dexterity_deg"] <= data["min_tilt_limit_deg"]
    assert (tmp_path / "ws.png").stat().st_size > 1000


def test_workspace_command_other_geometry_and_bad_flags(tmp_path):
    res = runner.invoke(app, ["workspace", "--alpha1-deg", "45", "--alpha2-deg", "90",
                              "--beta-deg", "90", "--json", "--directions", "36", "--yaws", "1",
                              "--out", str(tmp_path / "w.png")])
    assert res.exit_code == 0
    assert json.loads(res.output)["min_tilt_limit_deg"] == pytest.approx(45.0, abs=0.01)
    bad = runner.invoke(app, ["workspace", "--alpha2-deg", "170"])
    assert bad.exit_code == 2 and "alpha2" in bad.output
    bad = runner.invoke(app, ["workspace", "--max-cond", "abc"])
    assert bad.exit_code == 2


def test_fpk_table_command(tmp_path):
    stem = tmp_path / "table"
    res = runner.invoke(app, ["fpk-table", "--step-deg", "6", "--out", str(stem), "--json",
                              "--samples", "500"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.output)
    assert data["n"] == 60 and data["cells"] == 3600
    assert data["interpolation_error"]["max_rad"] > 0
    assert (tmp_path / "table.npz").exists() and (tmp_path / "table.h").exists()
    bad = runner.invoke(app, ["fpk-table", "--step-deg", "7", "--out", str(stem)])
    assert bad.exit_code == 2 and "divide 360" in bad.output
