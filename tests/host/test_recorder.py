"""The recorder's rows are the standard library's CSV rows, byte for byte."""

from __future__ import annotations

import csv
import io

from hypothesis import given, settings
from hypothesis import strategies as st

from spmctl import protocol as P
from spmctl.host.recorder import Recorder, csv_row

_FIELD = st.one_of(
    st.text(alphabet=st.sampled_from(list('ab ,"\r\n\t\\\'é')), max_size=8),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(min_value=-10**15, max_value=10**15),
    st.none(),
    st.booleans(),
)


@settings(max_examples=2000, deadline=None)
@given(st.lists(_FIELD, max_size=7))
def test_a_row_is_what_csv_writer_writes(row):
    out = io.StringIO()
    csv.writer(out).writerow(row)
    assert csv_row(row) == out.getvalue()


def test_the_files_read_back_as_csv(tmp_path):
    with Recorder(tmp_path / "r") as rec:
        rec.line(1.5, "rx", b'#E2 bad, "quoted" line')
        rec.line(2.25, "note", "a\\b\nc")
        rec.telemetry(3.0, P.parse_reply(b"#S1000,4,1000000,0,0,0,1,-2,3,40"))
    with open(rec.folder / "serial.csv", newline="") as f:
        rows = list(csv.reader(f))
    assert rows == [["t_host", "dir", "text"], ["1.500000", "rx", '#E2 bad, "quoted" line'],
                    ["2.250000", "note", "a\\\\b\\x0ac"]]
    with open(rec.folder / "telemetry.csv", newline="") as f:
        rows = list(csv.reader(f))
    assert rows[1] == ["3.000000", "0.001000", "4", "1.0", "0.0", "0.0", "0.0", "1", "-2", "3",
                       "40"]
