"""Files appear whole or not at all; recording folders are never reused (issue 12)."""

import os

import pytest

from spmctl.files import OutputError, atomic_write, check_file_target, fresh_folder, \
    save_figure, write_text


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    p = tmp_path / "table.csv"
    p.write_text("old, whole\n")
    with pytest.raises(RuntimeError):
        with atomic_write(p) as fh:
            fh.write("new, half")
            raise RuntimeError("disk full, say")
    assert p.read_text() == "old, whole\n"
    assert os.listdir(tmp_path) == ["table.csv"]
    write_text(p, "new, whole\n")
    assert p.read_text() == "new, whole\n" and os.listdir(tmp_path) == ["table.csv"]


def test_a_reader_never_sees_a_partial_file(tmp_path):
    p = tmp_path / "big.txt"
    write_text(p, "a" * 1000)
    with atomic_write(p) as fh:
        fh.write("b" * 500)
        assert p.read_text() == "a" * 1000  # not yet replaced
        fh.write("b" * 500)
    assert p.read_text() == "b" * 1000


@pytest.mark.parametrize("bad", ["/proc/spmctl-x.txt", "/dev/null/x.txt", "/dev/null"])
def test_unwritable_targets_are_one_clear_error(bad):
    with pytest.raises(OutputError, match="/"):
        check_file_target(bad)
    with pytest.raises(OutputError):
        write_text(bad, "x")


def test_check_creates_nothing(tmp_path):
    target = tmp_path / "a" / "b" / "c.txt"
    check_file_target(target)
    assert os.listdir(tmp_path) == []
    write_text(target, "x")
    assert target.read_text() == "x"


def test_fresh_folder_numbers_instead_of_reusing(tmp_path):
    run = tmp_path / "run"
    assert fresh_folder(run) == run
    assert fresh_folder(run) == run  # still empty: used as it is
    (run / "serial.csv").write_text("kept")
    assert fresh_folder(run) == tmp_path / "run-2"
    (tmp_path / "run-2" / "x").write_text("")
    (tmp_path / "run-3").write_text("a file, not a folder")
    assert fresh_folder(run) == tmp_path / "run-4"
    assert (run / "serial.csv").read_text() == "kept"
    with pytest.raises(OutputError, match="not a folder"):
        fresh_folder(tmp_path / "run-3")
    with pytest.raises(OutputError, match="/proc"):
        fresh_folder("/proc/spmctl-run")


def test_figures_need_a_figure_suffix(tmp_path):
    import matplotlib.figure

    fig = matplotlib.figure.Figure()
    with pytest.raises(OutputError, match="png"):
        save_figure(fig, tmp_path / "plot.txt")
    assert save_figure(fig, tmp_path / "plot.png").read_bytes()[:4] == b"\x89PNG"
    assert sorted(os.listdir(tmp_path)) == ["plot.png"]


def test_format_csv_rows_is_what_savetxt_writes():
    import io

    import numpy as np

    from spmctl.files import format_csv_rows
    rng = np.random.default_rng(2)
    data = np.column_stack([rng.normal(size=500) * 10.0 ** rng.integers(-8, 8, 500),
                            rng.integers(-10**6, 10**6, 500).astype(float),
                            rng.normal(size=500)])
    data[:4, 0] = [np.nan, np.inf, -np.inf, -0.0]
    fmt = ["%.9f", "%d", "%.4e"]
    buf = io.StringIO()
    np.savetxt(buf, data, delimiter=",", fmt=fmt)
    assert format_csv_rows(data, fmt) == buf.getvalue()
    assert format_csv_rows(np.empty((0, 3)), fmt) == ""
    with pytest.raises(ValueError, match="shape"):
        format_csv_rows(data, fmt[:2])
