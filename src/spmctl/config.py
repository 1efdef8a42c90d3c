"""Settings checked where they are read, with one uniform message (``ConfigError``).

``check_number("MekfSettings", "gyro_noise", v, unit="rad/s/sqrt(Hz)", above=0)`` returns the
value or raises ``ConfigError("MekfSettings.gyro_noise must be a finite number > 0
(rad/s/sqrt(Hz)), got -1")``; ``check_choice`` does the same for a name out of a set. Every
settings dataclass of spmctl validates its fields with these in ``__post_init__``.
"""

from __future__ import annotations

import math
import os

from spmctl.errors import ConfigError

__all__ = ["check_choice", "check_number", "check_workers", "usable_cores"]

WORKERS_PER_CORE = 4
"""Most local worker processes per core a command starts: each is a Python process of ~0.1-0.2
GB that shares the cores, so more only fills the memory (500 on 2 cores would take ~75 GB)."""


def check_number(owner: str, name: str, value, *, unit: str = "", minval=None, maxval=None,
                 above=None, below=None, integer: bool = False, finite: bool = True,
                 none_ok: bool = False):
    """``value`` if it is a number (an integer when ``integer``; finite unless ``finite`` is
    False, which admits inf) within the given bounds, else ConfigError naming the setting,
    what it must be, its unit and what it got."""
    if value is None and none_ok:
        return None
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) \
        and not (isinstance(value, float) and math.isnan(value))
    if ok and integer:
        ok = isinstance(value, int)
    if ok and finite:
        ok = math.isfinite(value)
    for bound, test in ((minval, lambda v, b: v >= b), (maxval, lambda v, b: v <= b),
                        (above, lambda v, b: v > b), (below, lambda v, b: v < b)):
        if ok and bound is not None:
            ok = test(value, bound)
    if ok:
        return value
    what = "an integer" if integer else ("a finite number" if finite else "a number")
    limits = [f"{op} {b:g}" for op, b in ((">=", minval), ("<=", maxval), (">", above),
                                          ("<", below)) if b is not None]
    text = what + (" " + " and ".join(limits) if limits else "")
    if none_ok:
        text += " or None"
    unit_text = f" ({unit})" if unit else ""
    raise ConfigError(f"{owner}.{name} must be {text}{unit_text}, got {value!r}")


def check_choice(owner: str, name: str, value, choices) -> str:
    """``value`` if it is one of ``choices``, else ConfigError naming them."""
    if value in tuple(choices):
        return value
    raise ConfigError(f"{owner}.{name} must be one of {', '.join(map(str, choices))}, "
                      f"got {value!r}")


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity where the OS tells it)."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (
        os.cpu_count() or 1)


def check_workers(label: str, value):
    """``value`` (worker processes on this machine; 0 or None: the command's default) if it is
    an integer from 0 to ``WORKERS_PER_CORE`` per usable core, else ConfigError naming
    ``label`` (a setting or a flag)."""
    if value is None:
        return None
    cores = usable_cores()
    top = WORKERS_PER_CORE * cores
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= top:
        raise ConfigError(f"{label} must be a whole number of processes from 0 to {top} "
                          f"({WORKERS_PER_CORE} per core of the {cores} here), got {value!r}")
    return value
