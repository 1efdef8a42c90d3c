"""Board firmware: instructions and heap per 20 ms slot on the emulated Cortex-M4F.

The measurement is ``benchmarks/mcu_budget.py`` (its docstring says what one slot holds and how
instructions become board time); this module puts its rows into ``benchmarks/run.py``'s report.
"""

from __future__ import annotations

TITLE = "Board firmware: work per 20 ms slot on the emulated Cortex-M4F (MicroPython, float32)"


def run(quick: bool) -> list[dict]:
    import mcu_budget

    return mcu_budget.run(quick)
