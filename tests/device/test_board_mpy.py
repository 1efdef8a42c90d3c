"""The board firmware as MicroPython: it compiles with mpy-cross, its own tests pass in CPython
(through the stand-ins) and in a real MicroPython on the emulated Cortex-M4F, and a session
against fake peripherals there keeps the per-slot budget with no heap allocation."""

from __future__ import annotations

import contextlib
import io
import json
import shutil
import sys
from pathlib import Path

import pytest

from spmctl.device.board_runtime import BOARD_MODULES, board_files, load_board, \
    micropython_module, ticks_module
from spmctl.device.mpy import compile_board, find_m4f_runner, mpy_cross_command, run_on_m4f

ROOT = Path(__file__).resolve().parents[2]
SELFTEST = Path(__file__).with_name("mpy") / "fw_selftest.py"
FAKES = ROOT / "benchmarks" / "mcu" / "fakes.py"
needs_m4f = pytest.mark.skipif(find_m4f_runner() is None or shutil.which("qemu-system-arm")
                               is None or mpy_cross_command() is None,
                               reason="the emulated Cortex-M4F (qemu + micropython-m4f) is absent")


def _check_output(text: str) -> None:
    lines = [x for x in text.splitlines() if x.startswith(("ok ", "FAIL ", "done"))]
    fails = [x for x in lines if x.startswith("FAIL")]
    assert not fails, fails
    assert lines and lines[-1] == "done", text[-500:]
    assert len(lines) >= 20


@pytest.mark.skipif(mpy_cross_command() is None, reason="mpy-cross is not installed")
def test_every_firmware_module_compiles_with_mpy_cross(tmp_path):
    out = compile_board(tmp_path)
    assert [p.stem for p in out] == list(BOARD_MODULES)
    assert all(p.stat().st_size > 0 for p in out)
    # boot.py and main.py too (they are copied as source)
    compile_board(tmp_path / "top", extra=tuple(board_files()[-2:]))


def test_firmware_selftest_passes_under_cpython():
    """The same MicroPython test script, run through the CPython stand-ins."""
    standins = {"micropython": micropython_module(), "time": ticks_module(lambda: 0.0)}
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        load_board(standins, extra={"fakes": FAKES, "fw_selftest": SELFTEST})
    _check_output(buf.getvalue())


@needs_m4f
def test_firmware_selftest_and_imports_on_the_emulated_m4f(tmp_path):
    compile_board(tmp_path, extra=(FAKES,))
    script = tmp_path / "all.py"
    script.write_text("import " + ", ".join(BOARD_MODULES) + "\nprint('imports ok')\n" +
                      SELFTEST.read_text())
    out = run_on_m4f(tmp_path, script)
    assert "imports ok" in out
    _check_output(out)


@needs_m4f
def test_mcu_budget_on_the_emulated_m4f():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import mcu_budget
    finally:
        sys.path.pop(0)
    res = mcu_budget.measure()
    assert res["slots"] >= 500 and res["fault"] == 0 and res["enabled"]
    assert res["heap_bytes_per_slot"] == 0 and not res["heap_error"]
    assert res["slot_instructions_median"] <= 100_000
    assert res["slot_instructions_max"] <= 300_000
    assert res["pwm_starts"] > 1000  # the work measured is real: sequences were started
    json.dumps(res)
