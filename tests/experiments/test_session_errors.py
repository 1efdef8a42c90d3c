"""``experiments.session_errors``' own readings: the trajectory lines the host sent."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from spmctl import protocol as P
from spmctl.experiments import sent_trajectory


def _by_parse_command(serial: dict) -> np.ndarray:
    """What the host sent, every line through ``protocol.parse_command``."""
    rows = []
    for direction, text in zip(serial["dir"], serial["text"]):
        if direction == "tx" and text.startswith("M"):
            cmd = P.parse_command(text)
            if isinstance(cmd, P.MoveTrajectory):
                rows.append((*cmd.ypr, *cmd.ypr_rate))
    return np.array(rows).reshape(-1, 6)


_INT = st.one_of(st.integers(-5000, 5000), st.integers(-2**31 - 2, 2**31 + 1),
                 st.integers(-10**20, 10**20))


@st.composite
def _number(draw):
    v = draw(_INT)
    sign = draw(st.sampled_from(["", "+"])) if v >= 0 else "-"
    return sign + "0" * draw(st.integers(0, 2)) + str(abs(v))


@st.composite
def _line(draw):
    kind = draw(st.integers(0, 5))
    if kind <= 2:  # a trajectory line, tight or with blanks between its tokens
        blank = draw(st.sampled_from(["", "", " ", "\t"])) if kind == 2 else ""
        text = "M" + "".join(blank + tag + blank + draw(_number()) for tag in "YPRypr")
    elif kind == 3:  # a pose line, or one cut short
        text = "MY" + draw(_number()) + "P" + draw(_number()) + "R" + draw(_number())
    else:
        text = draw(st.text(st.sampled_from("MYPRypr0123456789+- \t\r\n,#Eé"), max_size=30))
    if draw(st.integers(0, 9)) == 0:
        text += draw(st.sampled_from(["\n", "\r\n", "\r", " ", "x"]))
    return draw(st.sampled_from(["tx", "tx", "rx"])), text


@settings(max_examples=300, deadline=None)
@given(st.lists(_line(), max_size=12))
def test_sent_trajectory_reads_what_parse_command_reads(lines):
    serial = {"dir": [d for d, _ in lines], "text": [t for _, t in lines]}
    got, want = sent_trajectory(serial), _by_parse_command(serial)
    assert got.shape == want.shape
    assert np.array_equal(got, want)  # the same bits


def test_sent_trajectory_of_a_recorded_shape():
    serial = {"dir": ["tx", "rx", "tx", "tx", "tx"],
              "text": ["MY0P0R0", "#S1,2", "MY0P0R0y789p526r526", "MY16P11R11y-789p526r5",
                       "MY99999999999P0R0y0p0r0"]}
    got = sent_trajectory(serial)
    np.testing.assert_array_equal(got, [[0, 0, 0, 0.789, 0.526, 0.526],
                                        [0.016, 0.011, 0.011, -0.789, 0.526, 0.005]])
    np.testing.assert_array_equal(got, _by_parse_command(serial))


def test_read_serial_reads_rows_and_names_a_bad_one(tmp_path):
    import pytest

    from spmctl.errors import RunFolderError
    from spmctl.runfolder import read_serial

    (tmp_path / "serial.csv").write_text(
        't_host,dir,text\n0.5,tx,E\n\n0.75,rx,"#S1,2"\n1.0,tx\n', encoding="utf-8")
    got = read_serial(tmp_path)
    np.testing.assert_array_equal(got["t_host"], [0.5, 0.75, 1.0])
    assert got["dir"] == ["tx", "rx", "tx"] and got["text"] == ["E", "#S1,2", ""]
    (tmp_path / "serial.csv").write_text("t_host,dir,text\n0.5,tx,E\n\nx,tx,M\n",
                                         encoding="utf-8")
    with pytest.raises(RunFolderError, match=r"serial.csv, line 4: not a serial row"):
        read_serial(tmp_path)
