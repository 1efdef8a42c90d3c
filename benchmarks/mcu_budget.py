"""The board firmware's work per 20 ms slot, measured in a real MicroPython on an emulated
Cortex-M4F (float32, the nRF52840's core).

Usage::

    python benchmarks/mcu_budget.py [--json]

It compiles the firmware with mpy-cross (``-march=armv7emsp``), runs
``benchmarks/mcu/mcu_session.py`` against fake peripherals (``benchmarks/mcu/fakes.py``: a
dict for ``machine.mem32``, an LSM6DSO FIFO filling at 208 Hz) for 600 slots, each slot one
host SLOT frame received and parsed (plus a clock query every 12th), the queue popped, three
PWM sequences programmed, the FIFO status read and ~8 words burst-read, the report packed,
CRC'd and written, under ``micropython.heap_lock()``. QEMU runs with ``-icount shift=0``:
1 us of ``ticks_us`` is 1000 instructions. Board time = instructions x 1.8 cycles per
instruction / 64 MHz (the factor from the tool's README); the fakes are Python where the
board's mem32 and I2C are C, so the figures are upper bounds; I2C bus time (~1.5 ms at 400 kHz
for the status and the burst) is not CPU time and is not included.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
CPI = 1.8
MCU_HZ = 64e6
SLOT_S = 0.02
TARGETS = {"slot_instructions_median": 100_000, "slot_instructions_max": 300_000}


def measure() -> dict:
    from spmctl.device.mpy import compile_board, run_on_m4f

    with tempfile.TemporaryDirectory() as tmp:
        compile_board(tmp, extra=(HERE / "mcu" / "fakes.py",))
        out = run_on_m4f(tmp, HERE / "mcu" / "mcu_session.py")
    line = [x for x in out.splitlines() if x.startswith("{")][-1]
    res = json.loads(line)
    for key in ("slot_instructions_median", "slot_instructions_max"):
        res[key.replace("instructions", "ms_on_board")] = round(res[key] * CPI / MCU_HZ * 1e3, 3)
    res["cycles_per_instruction"] = CPI
    res["slot_share_median"] = round(res["slot_ms_on_board_median"] / (SLOT_S * 1e3), 3)
    res["met"] = bool(res["slots"] >= 500 and res["heap_bytes_per_slot"] == 0 and
                      all(res[k] <= v for k, v in TARGETS.items()) and not res["heap_error"])
    return res


def run(quick: bool = False) -> list[dict]:
    """Rows for ``benchmarks/run.py``."""
    r = measure()
    note = f"{r['slots']} slots, heap {r['heap_bytes_per_slot']} B/slot, CPI {CPI} at 64 MHz"
    return [
        {"name": "slot instructions, median", "value": r["slot_instructions_median"],
         "unit": "instr", "target": "<= 100000", "met": r["slot_instructions_median"] <= 1e5,
         "note": f"{r['slot_ms_on_board_median']} ms on the board; {note}"},
        {"name": "slot instructions, max", "value": r["slot_instructions_max"], "unit": "instr",
         "target": "<= 300000", "met": r["slot_instructions_max"] <= 3e5,
         "note": f"{r['slot_ms_on_board_max']} ms on the board"},
        {"name": "heap bytes per slot", "value": r["heap_bytes_per_slot"], "unit": "B",
         "target": "== 0", "met": r["heap_bytes_per_slot"] == 0 and not r["heap_error"]},
    ]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args(argv)
    try:
        res = measure()
    except Exception as exc:  # noqa: BLE001 - one line, not a traceback
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(res))
    else:
        for k, v in res.items():
            print(f"{k:32s} {v}")
    return 0 if res["met"] else 1


if __name__ == "__main__":
    sys.exit(main())
