"""Analysis layer, unit level: VICON and orientation CSV import, the rigid fit, the base frame
from markers, tables, figures, run folders. Truth is synthetic and independent of the code."""

import json
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from spmctl.analysis.align import compare_rotations
from spmctl.analysis.metrics import error_summary
from spmctl.analysis.markers import kabsch, orientation_from_markers, read_mocap
from spmctl.analysis.mocap import (
    MarkerTrajectories,
    MocapFormatError,
    is_vicon_csv,
    read_orientation_csv,
    read_vicon_csv,
)
from spmctl.analysis.report import (
    error_table,
    markdown_table,
    percentile_table,
    plot_error,
    plot_error_distributions,
    plot_tracking,
    write_table,
)
from spmctl.runfolder import (
    RunFolderError,
    check_run_folder,
    load_reference,
    read_clock,
    read_run_folder,
    read_serial,
    read_telemetry,
)

# a non-symmetric, coplanar layout (m, platform frame), as on the seed's platform
LAYOUT = {"Center": (0.0, 0.0, -0.004), "+Y": (0.0, 0.085, -0.004), "+X": (0.07, 0.0, -0.004),
          "Back": (-0.045, -0.06, -0.004), "Side": (-0.08, 0.02, -0.004)}
NAMES = tuple(LAYOUT)
P = np.array([LAYOUT[n] for n in NAMES])


def _markers(rot: Rotation, lab: Rotation, offset=(0.5, -0.2, 0.8), rate=100.0,
             first_frame=1) -> MarkerTrajectories:
    """Lab-frame markers of platform poses ``rot`` (base), the base at ``lab`` in the lab."""
    pos = np.einsum("ij,nmj->nmi", lab.as_matrix(),
                    np.einsum("nij,mj->nmi", rot.as_matrix(), P)) + np.asarray(offset)
    frame = first_frame + np.arange(len(rot))
    return MarkerTrajectories(frame, (frame - 1) / rate, rate, "SPM", NAMES, pos)


def _vicon_text(markers: MarkerTrajectories, subject="SPM", units="mm", trailing="",
                newline="\n") -> str:
    scale = {"mm": 1e3, "m": 1.0}[units]
    lines = ["Trajectories" + trailing, f"{markers.rate_hz:g}" + trailing,
             ",," + ",".join(f"{subject}:{n},," for n in markers.names)[:-2] + trailing,
             "Frame,Sub Frame," + ",".join(["X,Y,Z"] * len(markers.names)) + trailing,
             ",," + ",".join([units] * 3 * len(markers.names)) + trailing]
    for f, p in zip(markers.frame, markers.position):
        cells = ["" if np.isnan(v) else f"{v * scale:.6f}" for v in p.ravel()]
        lines.append(f"{f},0," + ",".join(cells) + trailing)
    return newline.join(lines) + newline


def _poses(n=60, seed=0, max_angle=0.6):
    rng = np.random.default_rng(seed)
    ypr = np.zeros((n, 3))
    ypr[5:] = rng.uniform(-max_angle, max_angle, (n - 5, 3))  # home for the first 5 frames
    return Rotation.from_euler("ZYX", ypr)


# ------------------------------------------------------------------------ rigid fit
def test_kabsch_recovers_a_known_rotation_exactly_and_never_a_reflection():
    rng = np.random.default_rng(1)
    truth = Rotation.random(50, random_state=2)
    t = rng.normal(size=(50, 3))
    pts = np.einsum("nij,mj->nmi", truth.as_matrix(), P) + t[:, None]
    rot, trans, rms = kabsch(P, pts)
    assert np.max((rot.inv() * truth).magnitude()) < 1e-12
    np.testing.assert_allclose(trans, t, atol=1e-12)
    assert np.all(rms < 1e-12)
    # mirrored points: the best proper rotation, not the reflection (det = +1)
    mirrored = pts * np.array([1.0, 1.0, -1.0])
    rot_m, _, _ = kabsch(P, mirrored)
    assert np.allclose(np.linalg.det(rot_m.as_matrix()), 1.0)


def test_kabsch_with_up_to_n_minus_3_markers_missing_is_exact():
    truth = Rotation.random(200, random_state=3)
    pts = np.einsum("nij,mj->nmi", truth.as_matrix(), P) + np.array([0.3, 0.1, 0.9])
    rng = np.random.default_rng(4)
    for i in range(len(pts)):  # drop 0, 1 or 2 of the 5 markers, any of them
        k = rng.integers(0, 3)
        pts[i, rng.choice(5, size=k, replace=False)] = np.nan
    rot, _, rms = kabsch(P, pts)
    assert np.max((rot.inv() * truth).magnitude()) < 1e-12
    assert np.nanmax(rms) < 1e-12


@pytest.mark.parametrize("lab", [Rotation.from_euler("z", 0.35),
                                 Rotation.from_euler("zyx", [2.0, 0.1, -0.05])])
def test_orientation_from_markers_is_the_platform_pose_in_any_lab(lab):
    """Platform at home for the first frames; the lab frame rotated about its vertical, or
    tilted too (then the marker plane gives the vertical): the fit returns the base-frame pose."""
    truth = _poses()
    meas = orientation_from_markers(_markers(truth, lab), vertical="markers")
    assert len(meas) == len(truth) and meas.dropped.size == 0
    assert np.max((meas.rotation.inv() * truth).magnitude()) < 1e-9
    # vertical="lab" (the default) is right only when the lab is not tilted
    lab_v = orientation_from_markers(_markers(truth, lab))
    err = np.max((lab_v.rotation.inv() * truth).magnitude())
    assert (err < 1e-9) == (lab.as_matrix()[2, 2] > 1 - 1e-12)


def test_yaw_zero_comes_from_center_and_plus_y_markers():
    """A platform parked at yaw 0.2 rad in the reference frame: the base frame's +y is the
    parked Center -> +Y direction, so the poses relative to the parked home come back."""
    truth = _poses()
    park = Rotation.from_euler("z", 0.2)
    meas = orientation_from_markers(_markers(park * truth, Rotation.identity()))
    assert np.max((meas.rotation.inv() * truth).magnitude()) < 1e-9
    assert np.allclose(meas.lab_from_base.as_rotvec(), park.as_rotvec())


def test_dropouts_of_up_to_n_minus_3_markers_keep_every_frame_and_fewer_drop_it():
    truth = _poses(n=80)
    mk = _markers(truth, Rotation.from_euler("z", -1.0))
    pos = mk.position.copy()
    rng = np.random.default_rng(5)
    for i in range(10, 80):
        drop = [1, 3]
        while sorted(drop) == [1, 3]:  # {Center, +X, Side} is nearly collinear: see below
            drop = list(rng.choice(5, size=2, replace=False))
        pos[i, drop] = np.nan
    pos[40, :3] = np.nan  # 2 left: dropped
    pos[41, [1, 2, 4]] = np.nan  # Center and Back only: dropped
    pos[50] = mk.position[50]
    pos[50, [1, 3]] = np.nan  # Center, +X, Side: 4.4 mm RMS from their best line
    mk2 = MarkerTrajectories(mk.frame, mk.t_mocap, mk.rate_hz, mk.subject, mk.names, pos)
    meas = orientation_from_markers(mk2)
    assert list(meas.dropped) == [41, 42, 51]  # frame numbers are 1-based
    keep = np.setdiff1d(np.arange(80), [40, 41, 50])
    assert np.max((meas.rotation.inv() * truth[keep]).magnitude()) < 1e-9
    assert meas.n_markers.min() == 3
    loose = orientation_from_markers(mk2, min_spread_m=0.004)
    assert list(loose.dropped) == [41, 42]
    assert np.max((loose.rotation.inv() * truth[np.setdiff1d(np.arange(80), [40, 41])])
                  .magnitude()) < 1e-9


def test_collinear_markers_are_dropped():
    truth = _poses(n=20)
    lay = P.copy()
    lay[4] = (0.0, -0.05, -0.004)  # Side on the Center-+Y line
    pos = np.einsum("nij,mj->nmi", truth.as_matrix(), lay) + 0.5
    pos[10, [2, 3]] = np.nan  # only the three on one line are left
    frame = np.arange(1, 21)
    meas = orientation_from_markers(MarkerTrajectories(frame, frame / 100.0, 100.0, "SPM",
                                                       NAMES, pos))
    assert list(meas.dropped) == [11]


def test_marker_noise_does_not_bias_the_zero_pose():
    """With 0.3 mm noise the zero pose (mean over the still frames) is within 1 mrad."""
    rng = np.random.default_rng(6)
    truth = Rotation.from_euler("ZYX", np.vstack([np.zeros((100, 3)),
                                                  rng.uniform(-0.5, 0.5, (100, 3))]))
    mk = _markers(truth, Rotation.from_euler("z", 0.35))
    noisy = mk.position + rng.normal(0, 3e-4, mk.position.shape)
    meas = orientation_from_markers(MarkerTrajectories(mk.frame, mk.t_mocap, 100.0, "SPM",
                                                       NAMES, noisy))
    bias = (truth.inv() * meas.rotation).as_rotvec()[:100].mean(axis=0)
    assert np.linalg.norm(bias) < 1e-3


# --------------------------------------------------------------------- VICON files
def test_vicon_round_trip_and_robustness(tmp_path):
    truth = _poses(n=30)
    mk = _markers(truth, Rotation.from_euler("z", 0.35), first_frame=731)
    pos = mk.position.copy()
    pos[7, 2] = np.nan
    mk = MarkerTrajectories(mk.frame, mk.t_mocap, mk.rate_hz, "SPM", NAMES, pos)
    clean = tmp_path / "clean.csv"
    clean.write_text(_vicon_text(mk))
    a = read_vicon_csv(clean)
    assert a.names == NAMES and a.subject == "SPM" and a.rate_hz == 100.0
    np.testing.assert_array_equal(a.frame, mk.frame)
    np.testing.assert_allclose(a.t_mocap, (mk.frame - 1) / 100.0)
    assert a.t_mocap[0] == pytest.approx(7.30)
    np.testing.assert_allclose(a.position, pos, atol=1e-9)  # mm with 6 decimals
    assert np.isnan(a.position[7, 2]).all()
    # BOM, CR-LF, trailing commas, a Devices section before and a Joints section after
    messy = ("\ufeffDevices\r\n1000\r\n,,Force\r\nFrame,Sub Frame,Fx\r\n,,N\r\n1,0,0.5\r\n\r\n"
             + _vicon_text(mk, trailing=",,", newline="\r\n")
             + "\r\nJoints\r\n100\r\n,,SPM:j1\r\n")
    path = tmp_path / "messy.csv"
    path.write_bytes(messy.encode("utf-8"))
    b = read_vicon_csv(path)
    np.testing.assert_array_equal(b.frame, a.frame)
    np.testing.assert_allclose(b.position, a.position, equal_nan=True)
    assert is_vicon_csv(path)
    # units in m read the same
    m_path = tmp_path / "metres.csv"
    m_path.write_text(_vicon_text(mk, units="m"))
    np.testing.assert_allclose(read_vicon_csv(m_path).position, a.position, atol=1e-6,
                               equal_nan=True)


@pytest.mark.parametrize("variant", ["plain", "trailing", "section", "short_row", "spaces",
                                     "partial", "exponent"])
def test_vicon_whole_block_reading_is_the_row_by_row_reading(tmp_path, monkeypatch, variant):
    """The data rows are read in whole arrays where they are plain numbers; the result is the
    row-by-row reading's, bit for bit, in every case (the cases that are not plain go the
    row-by-row way)."""
    from spmctl.analysis import mocap

    rng = np.random.default_rng(5)
    mk = _markers(_poses(n=40), Rotation.from_euler("z", 0.2), first_frame=12)
    pos = mk.position.copy()
    pos[rng.random(pos.shape[:2]) < 0.15] = np.nan
    mk = MarkerTrajectories(mk.frame, mk.t_mocap, mk.rate_hz, "SPM", NAMES, pos)
    lines = _vicon_text(mk, trailing=",," if variant == "trailing" else "").splitlines()
    if variant == "section":  # the next section straight after the data, no blank line
        lines += ["Joints", "100", ",,SPM:j1"]
    elif variant == "short_row":  # a row that stops before its last marker
        lines[9] = ",".join(lines[9].split(",")[:-3])
    elif variant == "spaces":
        lines[8] = lines[8].replace(",", ", ")
    elif variant == "partial":  # one cell of a triple empty: the marker is unseen
        cells = lines[10].split(",")
        cells[3] = ""
        lines[10] = ",".join(cells)
    elif variant == "exponent":
        cells = lines[11].split(",")
        cells[2] = "5.1e2"
        lines[11] = ",".join(cells)
    path = tmp_path / "m.csv"
    path.write_text("\n".join(lines) + "\n")
    whole = mocap._data_block
    got = []
    monkeypatch.setattr(mocap, "_data_block", lambda *a: got.append(whole(*a)) or got[-1])
    fast = read_vicon_csv(path)
    assert (got[0] is None) == (variant in ("short_row", "spaces"))
    monkeypatch.setattr(mocap, "_data_block", lambda *a: None)
    slow = read_vicon_csv(path)
    for key in ("frame", "t_mocap", "position"):
        np.testing.assert_array_equal(getattr(fast, key), getattr(slow, key))
    assert (fast.names, fast.subject, fast.rate_hz) == (slow.names, slow.subject, slow.rate_hz)
    assert np.isnan(fast.position).any()


def _bad(tmp_path, text):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    with pytest.raises(MocapFormatError) as exc:
        read_vicon_csv(p)
    return exc.value


def test_bad_vicon_files_name_the_line(tmp_path):
    truth = _poses(n=5)
    good = _vicon_text(_markers(truth, Rotation.identity())).splitlines()
    # a non-number in data row 2 (line 7)
    lines = list(good)
    lines[6] = lines[6].replace(lines[6].split(",")[3], "abc", 1)
    e = _bad(tmp_path, "\n".join(lines))
    assert e.line == 7 and "line 7" in str(e) and "abc" in str(e)
    # frame rate not a number (line 2)
    lines = list(good)
    lines[1] = "fast"
    assert _bad(tmp_path, "\n".join(lines)).line == 2
    # frames that go backwards (line 8)
    lines = list(good)
    lines[7] = "1" + lines[7][1:]
    e = _bad(tmp_path, "\n".join(lines))
    assert e.line == 8 and "does not follow" in str(e)
    # extra non-empty cells
    lines = list(good)
    lines[5] += ",,7.0"
    assert _bad(tmp_path, "\n".join(lines)).line == 6
    # wrong units
    lines = list(good)
    lines[4] = lines[4].replace("mm", "in")
    assert _bad(tmp_path, "\n".join(lines)).line == 5
    # not a Nexus export
    assert "Trajectories" in str(_bad(tmp_path, "a,b,c\n1,2,3\n"))
    assert "empty" in str(_bad(tmp_path, ""))
    # a marker name off the X,Y,Z grid
    lines = list(good)
    lines[2] = ",,,SPM:Center" + lines[2][len(",,SPM:Center"):]
    assert _bad(tmp_path, "\n".join(lines)).line == 3


def test_several_subjects_need_a_choice(tmp_path):
    mk = _markers(_poses(n=5), Rotation.identity())
    text = _vicon_text(mk).splitlines()
    text[2] = text[2].replace("SPM:Side", "Other:Side")
    p = tmp_path / "two.csv"
    p.write_text("\n".join(text))
    with pytest.raises(MocapFormatError, match="several subjects"):
        read_vicon_csv(p)
    assert read_vicon_csv(p, subject="SPM").names == NAMES[:4]
    with pytest.raises(MocapFormatError, match="no subject"):
        read_vicon_csv(p, subject="Nope")


def test_missing_yaw_markers_raise_with_the_names(tmp_path):
    mk = _markers(_poses(n=5), Rotation.identity())
    with pytest.raises(MocapFormatError, match="Center"):
        orientation_from_markers(mk, center="Centre")


# ------------------------------------------------------------- orientation CSV files
@pytest.mark.parametrize("order", ["wxyz", "xyzw"])
def test_orientation_csv_quaternion_either_order(tmp_path, order):
    truth = Rotation.random(20, random_state=7)
    q = -truth.as_quat()  # x, y, z, w; the sign must not matter
    cols = {"x": q[:, 0], "y": q[:, 1], "z": q[:, 2], "w": q[:, 3]}
    t = 0.01 * np.arange(20)
    head = ["time"] + [f"q{c}" for c in order]
    rows = [",".join(head)] + [",".join([f"{t[i]:.3f}"] + [f"{cols[c][i]:.12f}" for c in order])
                               for i in range(20)]
    rows[5] = rows[5].split(",")[0] + ",,,,"  # an empty row (line 6): dropped
    p = tmp_path / "q.csv"
    p.write_text("\n".join(rows) + "\n")
    got = read_orientation_csv(p)
    keep = np.setdiff1d(np.arange(20), [4])
    assert np.max((got.rotation.inv() * truth[keep]).magnitude()) < 1e-9
    assert list(got.dropped) == [6]
    np.testing.assert_allclose(got.t_mocap, t[keep])
    assert np.all(read_mocap(p).rotation.approx_equal(got.rotation))


@pytest.mark.parametrize("unit,scale", [("deg", 180 / math.pi), ("rad", 1.0), ("", 1.0)])
def test_orientation_csv_ypr_units_from_column_names(tmp_path, unit, scale):
    ypr = np.random.default_rng(8).uniform(-0.5, 0.5, (10, 3))
    suffix = f"_{unit}" if unit else ""
    head = f"t_ms,yaw{suffix},pitch{suffix},roll{suffix}"
    rows = [head] + [f"{10 * i},{a * scale},{b * scale},{c * scale}" for i, (a, b, c)
                     in enumerate(ypr)]
    p = tmp_path / "ypr.csv"
    p.write_text("\n".join(rows))
    got = read_orientation_csv(p)
    np.testing.assert_allclose(got.t_mocap, 0.01 * np.arange(10))
    want = Rotation.from_euler("ZYX", ypr)
    assert np.max((got.rotation.inv() * want).magnitude()) < 1e-9


def test_orientation_csv_errors(tmp_path):
    p = tmp_path / "o.csv"
    p.write_text("yaw,pitch,roll\n1,2,3\n")
    with pytest.raises(MocapFormatError, match="no time column"):
        read_orientation_csv(p)
    p.write_text("t,yaw,pitch\n0,1,2\n")
    with pytest.raises(MocapFormatError, match="neither"):
        read_orientation_csv(p)
    p.write_text("t,yaw,pitch,roll\n0,1,2,3\n0.1,x,2,3\n0.2,1,2,3\n")
    with pytest.raises(MocapFormatError) as exc:
        read_orientation_csv(p)
    assert exc.value.line == 3
    p.write_text("t,yaw,pitch,roll\n0,1,2,3\n0.1,1,2,3\n0.05,1,2,3\n")
    with pytest.raises(MocapFormatError) as exc:
        read_orientation_csv(p)
    assert exc.value.line == 4


# ------------------------------------------------------------------- tables, figures
def _summary(scale):
    return {a: {"max": 4 * scale, "mean": scale, "p5": 0.1 * scale, "p95": 3 * scale}
            for a in ("geodesic", "yaw", "pitch", "roll")}


def test_error_table_layout_and_totals(tmp_path):
    df = error_table({"YT": _summary(0.01), "YPT": _summary(0.03)})
    assert list(df.index) == ["YT", "YPT", "Max", "Average"]
    assert df.loc["YPT", ("Max Error (rad)", "Y")] == pytest.approx(0.12)
    assert df.loc["Max", ("Max Error (rad)", "geodesic")] == pytest.approx(0.12)
    assert df.loc["Average", ("Av Error (rad)", "R")] == pytest.approx(0.02)
    assert np.isnan(df.loc["Max", ("Av Error (rad)", "P")])
    md = markdown_table(df)
    assert md.splitlines()[0].startswith("| Trial | Max Error (rad) / Y")
    assert "| Max | 0.1200 | 0.1200 | 0.1200 | 0.1200 |  |" in md
    csv_path, md_path = write_table(df, tmp_path, "t1")
    assert csv_path.read_text().splitlines()[0].startswith("Trial,Max Error (rad) Y")
    pt = percentile_table({"closed": _summary(0.01), "open": _summary(0.02)})
    assert list(pt.index) == ["95%", "5%"]
    assert pt.loc["95%", ("open (rad)", "P")] == pytest.approx(0.06)
    with pytest.raises(ValueError, match="geodesic"):
        error_table({"x": {"yaw": _summary(1)["yaw"]}})


def test_figures_are_png_files(tmp_path):
    t = np.linspace(0, 2, 50)
    ypr = np.column_stack([np.sin(t), 0.5 * np.cos(t), 0.1 * t])
    rot_ref = Rotation.from_euler("ZYX", ypr)
    rot = Rotation.from_euler("ZYX", ypr + 0.01)
    c = compare_rotations("YPRT", t, rot_ref, rot)
    assert c.summary == error_summary(rot_ref, rot)
    paths = [plot_tracking(t, c.ypr_ref, c.ypr_meas, tmp_path / "a.png"),
             plot_error(t, c.errors, tmp_path / "b.png"),
             plot_error_distributions({"one": c.errors, "two": c.errors}, tmp_path / "c.png")]
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="shape"):
        plot_tracking(t, ypr[:10], ypr, tmp_path / "d.png")


# ------------------------------------------------------------------------ run folders
def test_run_folder_and_reference_resolution(tmp_path):
    from spmctl.host.recorder import Recorder
    from spmctl.trajectory import trial

    traj = trial("YPS", duration_s=2.0)
    run = tmp_path / "run1"
    with Recorder(run, meta={"trial": "YPS", "mode": "open"}) as rec:
        class Reply:
            quat_wxyz = (math.cos(0.1), 0.0, 0.0, math.sin(0.1))
            t_device_us = 1_500_000
            state = 3
            counts = (1, 2, 3)
            fifo_bytes = 40

        rec.telemetry(10.0, Reply())
        rec.clock(1.0, 1.01, 7, 0.5)
    np.savetxt(run / "reference.csv", np.column_stack([traj.t, traj.ypr, traj.ypr_rate]),
               delimiter=",", header="t,yaw,pitch,roll,yaw_rate,pitch_rate,roll_rate",
               comments="", fmt="%.9g")
    rf = read_run_folder(run)
    assert rf.reference.name == "YPS" and rf.meta["mode"] == "open"
    np.testing.assert_allclose(rf.reference.ypr, traj.ypr, atol=1e-8)
    assert rf.telemetry.t_device[0] == pytest.approx(1.5)
    assert rf.telemetry.rotation[0].magnitude() == pytest.approx(0.2)
    assert rf.clock["tag"][0] == 7
    # the readers of single files (what the session analysis and the calibration read) give
    # the whole folder's parts
    assert check_run_folder(run) == run
    tel = read_telemetry(run)
    for name in ("t_host", "t_device", "state", "counts", "fifo"):
        np.testing.assert_array_equal(getattr(tel, name), getattr(rf.telemetry, name))
    np.testing.assert_array_equal(tel.rotation.as_quat(), rf.telemetry.rotation.as_quat())
    assert {k: v.tolist() for k, v in read_clock(run).items()} == {
        k: v.tolist() for k, v in rf.clock.items()}
    assert read_serial(run)["text"] == rf.serial["text"]
    with pytest.raises(RunFolderError, match="reference.csv"):
        check_run_folder(tmp_path)
    assert load_reference(run).name == "YPS"
    assert load_reference("yprt").name == "YPRT"
    assert load_reference(run / "reference.csv").name == "reference"
    with pytest.raises(RunFolderError, match="neither"):
        load_reference(tmp_path / "nothing")
    with pytest.raises(RunFolderError, match="reference.csv"):
        read_run_folder(tmp_path)
    (run / "meta.json").write_text("{bad")
    with pytest.raises(RunFolderError, match="meta.json"):
        read_run_folder(run)
    json.dumps(rf.meta)


@pytest.mark.parametrize("text", [
    "a,b,c\r\n1,2,3\r\n4.5,-6e-3,7\r\n",            # as the recorder writes it
    "\ufeffa,b,c\n1,2,3\n4,5,6",                    # BOM, LF, no last line end
    "c,a,b,extra\n1,2,3,x\n4,5,6,y\n",              # a word in a column not read
    "a,b,c\n1,2,3\n\n4,5,6\n",                      # a blank row
    "a,b,c\n1,2,3\n,,\n4,5,6\n",                    # a row of empty cells
    'a,b,c\n"1",2,3\n4,5,6\n',                      # quotes
    "a,b,c\n1,2,3,9\n4,5,6\n",                      # ragged rows
    "a,b,c\n",                                      # a header alone
    "a, b ,c\n 1,2 ,3\n",                           # spaces around cells
    "a,b,c\n1,nan,inf\n",
])
def test_run_folder_tables_read_whole_as_row_by_row(tmp_path, monkeypatch, text):
    """A run folder's numeric tables are read in whole arrays when plain, row by row otherwise:
    the same numbers (bit for bit) or the same error either way."""
    from spmctl import runfolder

    path = tmp_path / "t.csv"
    path.write_bytes(text.encode("utf-8"))

    def read():
        try:
            return runfolder._read_table(path, ["a", "b", "c"])
        except RunFolderError as exc:
            return str(exc)

    whole = read()
    monkeypatch.setattr(runfolder, "_plain_table", lambda *a: None)
    rows = read()
    assert type(whole) is type(rows)
    if isinstance(rows, str):
        assert whole == rows
    else:
        for c in "abc":
            assert whole[c].dtype == rows[c].dtype and whole[c].shape == rows[c].shape
            np.testing.assert_array_equal(whole[c], rows[c])


def test_write_estimation_is_pandas_text(tmp_path):
    """``runfolder.write_estimation`` writes what ``DataFrame.to_csv`` writes, bit for bit:
    floats of every magnitude, NaN, infinities, status words; an int or a word that needs
    quotes goes through pandas itself."""
    import io
    import math

    import pandas as pd

    from spmctl.runfolder import ESTIMATION, write_estimation

    rng = np.random.default_rng(5)
    special = [0.0, -0.0, 1.0, 1e16, 1e-5, 1e-4, 9.999999999999999e15, 5e-324, math.inf,
               -math.inf, math.nan, 1.7976931348623157e308, 123456789.123]

    def value():
        k = rng.random()
        if k < 0.3:
            return special[rng.integers(len(special))]
        return float(rng.uniform(-1, 1) * 10.0 ** rng.integers(-30, 30))

    logs = [[(value(), value(), value(), value(), "accepted", value(), value(), value(),
              value(), ["absent", "chi2-gate"][i % 2]) for i in range(200)],
            [(1.0, 2.0, 3.0, 4.0, "initial", 5, 6.0, 7.0, 8.0, "absent")],
            [(1.0, 2.0, 3.0, 4.0, 'a "b", c', 5.0, 6.0, 7.0, 8.0, "absent")]]
    for log in logs:
        want = io.StringIO()
        pd.DataFrame(log, columns=list(ESTIMATION[1])).to_csv(want, index=False)
        assert write_estimation(tmp_path, log).read_text() == want.getvalue()
