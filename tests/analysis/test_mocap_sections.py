"""``analysis.mocap``: the sections of a Nexus export found wherever and however they are
written (the title search), the data read the same way."""

from __future__ import annotations

import numpy as np
import pytest

from spmctl.analysis.mocap import MocapFormatError, is_vicon_csv, read_vicon_csv

HEAD = ["100", ",,{s}:Center,,,{s}:+Y,,,{s}:+X,,", "Frame,Sub Frame,X,Y,Z,X,Y,Z,X,Y,Z",
        ",,mm,mm,mm,mm,mm,mm,mm,mm,mm"]
ROWS = ["1,0,1.5,2.5,3.5,4.5,5.5,6.5,7.5,8.5,9.5", "2,0,1.6,2.6,3.6,4.6,5.6,6.6,7.6,8.6,9.6"]


def _file(tmp_path, title="Trajectories", subject="SPM", before=(), after=(), name="m.csv"):
    lines = [*before, title, *[h.format(s=subject) for h in HEAD], *ROWS, *after]
    path = tmp_path / name
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@pytest.mark.parametrize("title", ["Trajectories", "TRAJECTORIES", "  trajectories ,,,",
                                   "\tTrajectories\t,"])
def test_the_title_line_is_found_however_written(tmp_path, title):
    m = read_vicon_csv(_file(tmp_path, title))
    np.testing.assert_array_equal(m.frame, [1, 2])
    assert m.names == ("Center", "+Y", "+X")


def test_sections_before_and_after_and_words_that_are_not_titles(tmp_path):
    before = ["Devices", "1000", ",,Force Plate", "Frame,Sub Frame,Fx", ",,N", "1,0,3.5", "",
              "a note on the Trajectories below", ""]
    after = ["", "Joints", "100", ",,SPM:j1", "Frame,Sub Frame,RX", ",,deg", "1,0,1"]
    path = _file(tmp_path, before=before, after=after)
    assert is_vicon_csv(path)
    m = read_vicon_csv(path)
    np.testing.assert_allclose(m.position[1, 0], [1.6e-3, 2.6e-3, 3.6e-3], rtol=1e-15)


def test_a_subject_whose_lower_case_is_longer(tmp_path):
    # "İ".lower() is two characters: the search for the titles must still find the line
    m = read_vicon_csv(_file(tmp_path, subject="İSPM", before=["İİİ"]))
    assert m.subject == "İSPM" and len(m) == 2
    plain = read_vicon_csv(_file(tmp_path, name="plain.csv"))
    np.testing.assert_array_equal(m.position, plain.position)


def test_no_title_is_still_a_clear_error(tmp_path):
    path = tmp_path / "x.csv"
    path.write_text("Trajectories are below\n100\n1,2,3\n", encoding="utf-8")
    with pytest.raises(MocapFormatError, match="no 'Trajectories' section"):
        read_vicon_csv(path)


@pytest.mark.parametrize("end", [[], [""], [" , ,\t", "junk that is not read"],
                                 [",,,", "3,0,1,2,3,4,5,6,7,8,9"], ["Joints", "100"]])
def test_the_data_end_at_a_blank_row_a_title_or_the_file_end(tmp_path, end):
    m = read_vicon_csv(_file(tmp_path, after=end))
    np.testing.assert_array_equal(m.frame, [1, 2])


def test_rows_of_other_widths_read_the_same(tmp_path, monkeypatch):
    from spmctl.analysis import mocap

    lines = [ROWS[0] + ",", ROWS[1]]  # a trailing empty cell on one row only
    path = tmp_path / "w.csv"
    path.write_text("\n".join(["Trajectories", *[h.format(s="SPM") for h in HEAD], *lines])
                    + "\n", encoding="utf-8")
    whole = mocap._data_block
    got = []
    monkeypatch.setattr(mocap, "_data_block", lambda *a: got.append(whole(*a)) or got[-1])
    m = read_vicon_csv(path)
    assert got == [None]  # not the plain case: read row by row
    np.testing.assert_array_equal(m.frame, [1, 2])
    assert m.position.shape == (2, 3, 3)
