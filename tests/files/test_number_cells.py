"""``files.number_cells`` and ``float_rows``: whole tables read as ``float`` reads each cell."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from spmctl.files import float_rows, number_cells


def _by_float(rows: list[str], width: int):
    """The reference: every cell through ``float`` (an empty one NaN), None for a row of
    another width or a cell ``float`` refuses."""
    out = []
    for row in rows:
        cells = row.split(",")
        if len(cells) != width:
            return None
        try:
            out.append([float(c) if c else np.nan for c in cells])
        except ValueError:
            return None
    return np.array(out, dtype=float).reshape(len(rows), width)


_CELL = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False).map(repr),
    st.floats(allow_nan=False, allow_infinity=False).map(lambda v: f"{v:.6f}"),
    st.integers(-10**30, 10**30).map(str),
    st.from_regex(r"\A[+-]?[0-9]{0,25}(\.[0-9]{0,25})?([eE][+-]?[0-9]{1,3})?\Z"),
    st.text("0123456789.+-eE", max_size=8),
    st.just(""),
)


@settings(max_examples=400, deadline=None)
@given(st.integers(1, 4).flatmap(lambda w: st.tuples(
    st.just(w), st.lists(st.lists(_CELL, min_size=w, max_size=w).map(",".join), max_size=6))))
def test_number_cells_reads_what_float_reads(case):
    width, rows = case
    got, want = number_cells(rows, width), _by_float(rows, width)
    # (the cells hold only a number's characters; a blank row of a one-column table is the
    # one plain case refused, which the callers then read row by row)
    assert (got is None) == (want is None) or width == 1 and "" in rows
    if got is not None:
        assert got.shape == want.shape
        assert np.array_equal(got.view(np.int64), want.view(np.int64))  # the same bits


def test_number_cells_refuses_what_is_not_plain():
    assert number_cells(["1,2", "3"], 2) is None  # a short row
    assert number_cells(["1,2", "3,4,5"], 2) is None  # a long one
    assert number_cells(["1,2,3", "4"], 2) is None  # commas in all, but not per row
    assert number_cells(["1, 2"], 2) is None  # a space
    assert number_cells(["1,nan"], 2) is None  # a word
    assert number_cells(["1,1_0"], 2) is None  # float() reads it; not a plain number
    assert number_cells(["1,2é"], 2) is None
    assert number_cells(["1,--2"], 2) is None
    np.testing.assert_array_equal(number_cells(["1,", ",-0"], 2), [[1, np.nan], [np.nan, -0.0]])
    assert np.signbit(number_cells(["-0,0"], 2)[0]).tolist() == [True, False]


def test_float_rows_has_no_empty_cells():
    assert float_rows(["1,", "2,3"], 2) is None
    np.testing.assert_array_equal(float_rows(["1,5e2", "2,3"], 2), [[1, 500], [2, 3]])
    assert float_rows(["1,2", "nan,3"], 2) is None  # read the slow way (float's nan)
