"""Faults to inject into the twin: step losses at the motor and knocks, at given or random times.

A fault moves one actuator's rotor against its step count (``DigitalTwin.inject_fault``):

* ``step_loss``: the driver missed step pulses (a marginal pulse, a brown-out of the driver's
  logic): the rotor is ``microsteps`` (any whole number, signed: rotor minus count) off.
* ``knock``: a torque impulse on the platform pulls one rotor out of synchronism: it slips by
  whole electrical cycles (``slip_microsteps`` = 16 each), in the impulse's direction.

A fault file (TOML) has a table per kind; every key is optional except as noted::

    [step_loss]
    per_session = 1          # random losses per session, at random times and actuators
    microsteps = [16, 64]    # range of each loss's size (inclusive); the sign is drawn
    seed = 7                 # with the session's identity, seeds the draws
    actuators = [0, 1, 2]    # which actuators may lose steps
    margin_s = 3.0           # no random fault closer than this to the trajectory's ends (s)
    sign = "either"          # "either", "lag" (negative) or "lead" (positive)
    duration_s = 0.02        # each loss spread over this long (the pulses it missed)
    at = [[4.5, 1, -20]]     # given faults: [t_s after the trajectory starts, actuator, microsteps]

    [knock]
    per_session = 0
    cycles = [1, 2]          # electrical cycles slipped (16 microsteps each)
    seed = 7
    actuators = [0, 1, 2]
    margin_s = 3.0
    duration_s = 0.005       # the slip's own time (rotor dynamics)
    at = [[6.0, 2, -1]]      # [t_s, actuator, signed cycles]

Times are seconds after the trajectory starts (the first tick of the open or closed loop).
A loss of tens of microsteps at once would turn the platform faster than the gyro's range
(±500 dps): spread over ``duration_s`` it stays within it, as missed pulses at the step rate do.
"""

from __future__ import annotations

import math
import tomllib
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from spmctl.errors import ConfigError

__all__ = ["Fault", "FaultKind", "FaultSpec", "load_faults", "faults_from_dict"]

_KINDS = ("step_loss", "knock")
# the largest fault size a file may give, in its own unit (microsteps or cycles): a loss is
# injected one microstep at a time, so a size of 10^12 would never finish
_MAX_SIZE = 10_000


@dataclass(frozen=True)
class Fault:
    """One fault: t_s after the trajectory starts (s), actuator 0|1|2, microsteps (signed,
    rotor minus count), kind "loss" or "knock", duration_s: over how long (s)."""

    t_s: float
    actuator: int
    microsteps: int
    kind: str = "loss"
    duration_s: float = 0.0

    def to_dict(self) -> dict:
        return {"t_s": self.t_s, "actuator": self.actuator, "microsteps": self.microsteps,
                "kind": self.kind, "duration_s": self.duration_s}


@dataclass(frozen=True)
class FaultKind:
    """One table of a fault file (see the module docstring); sizes in microsteps."""

    per_session: int = 0
    size: tuple[int, int] = (16, 64)
    seed: int = 0
    actuators: tuple[int, ...] = (0, 1, 2)
    margin_s: float = 3.0
    sign: str = "either"
    at: tuple[tuple[float, int, int], ...] = ()
    duration_s: float = 0.02


@dataclass(frozen=True)
class FaultSpec:
    """A fault file: ``step_loss`` and ``knock`` tables, and the stepper's slip size."""

    step_loss: FaultKind = FaultKind()
    knock: FaultKind = FaultKind(size=(1, 1), duration_s=0.005)
    slip_microsteps: int = 16

    def draw(self, duration_s: float, key: str, device_seed: int = 0) -> list[Fault]:
        """The faults of one session whose trajectory lasts ``duration_s``; ``key`` (e.g.
        "spmctl+cal/closed/YPRT") and ``device_seed`` make each session's draw its own."""
        out: list[Fault] = []
        for name, kind, unit, label in (("step_loss", self.step_loss, 1, "loss"),
                                        ("knock", self.knock, self.slip_microsteps, "knock")):
            for t, a, n in kind.at:
                out.append(Fault(float(t), int(a), int(n) * unit, label, kind.duration_s))
            if kind.per_session:
                rng = np.random.default_rng([kind.seed, device_seed,
                                             zlib.crc32(f"{name}/{key}".encode())])
                lo, hi = kind.margin_s, duration_s - kind.margin_s
                if hi <= lo:
                    lo, hi = 0.25 * duration_s, 0.75 * duration_s
                for _ in range(kind.per_session):
                    t = float(rng.uniform(lo, hi))
                    a = int(rng.choice(kind.actuators))
                    n = int(rng.integers(kind.size[0], kind.size[1] + 1))
                    sgn = {"lag": -1, "lead": 1}.get(kind.sign) or int(rng.choice([-1, 1]))
                    out.append(Fault(round(t, 3), a, sgn * n * unit, label, kind.duration_s))
        return sorted(out, key=lambda f: f.t_s)


def _int_pair(value, where: str) -> tuple[int, int]:
    if isinstance(value, int) and not isinstance(value, bool):
        value = [value, value]
    if (not isinstance(value, list) or len(value) != 2 or
            not all(isinstance(v, int) and not isinstance(v, bool) for v in value) or
            not 0 < value[0] <= value[1] <= _MAX_SIZE):
        raise ConfigError(f"{where} must be [low, high], whole numbers with 0 < low <= high "
                          f"<= {_MAX_SIZE}, got {value!r}")
    return int(value[0]), int(value[1])


def _kind(table, name: str) -> FaultKind:
    if not isinstance(table, dict):
        raise ConfigError(f"[{name}] must be a table")
    size_key = "microsteps" if name == "step_loss" else "cycles"
    known = {"per_session", size_key, "seed", "actuators", "margin_s", "sign", "at",
             "duration_s"}
    unknown = sorted(set(table) - known)
    if unknown:
        raise ConfigError(f"unknown key(s) {unknown} in [{name}]; known: {sorted(known)}")
    per = table.get("per_session", 0)
    if not isinstance(per, int) or isinstance(per, bool) or not 0 <= per <= 100:
        raise ConfigError(f"[{name}] per_session must be a whole number 0..100, got {per!r}")
    default = (16, 64) if name == "step_loss" else (1, 1)
    size = _int_pair(table.get(size_key, list(default)), f"[{name}] {size_key}")
    seed = table.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ConfigError(f"[{name}] seed must be a whole number >= 0, got {seed!r}")
    acts = table.get("actuators", [0, 1, 2])
    if (not isinstance(acts, list) or not acts or
            not all(a in (0, 1, 2) and not isinstance(a, bool) for a in acts)):
        raise ConfigError(f"[{name}] actuators must be a non-empty list of 0, 1, 2, got "
                          f"{acts!r}")
    margin = table.get("margin_s", 3.0)
    if not isinstance(margin, (int, float)) or isinstance(margin, bool) or \
            not math.isfinite(margin) or margin < 0:
        raise ConfigError(f"[{name}] margin_s must be a number >= 0 (s), got {margin!r}")
    dur = table.get("duration_s", 0.02 if name == "step_loss" else 0.005)
    if not isinstance(dur, (int, float)) or isinstance(dur, bool) or \
            not math.isfinite(dur) or not 0 <= dur <= 1.0:
        raise ConfigError(f"[{name}] duration_s must be a number in [0, 1] (s), got {dur!r}")
    sign = table.get("sign", "either")
    if sign not in ("either", "lag", "lead"):
        raise ConfigError(f"[{name}] sign must be 'either', 'lag' or 'lead', got {sign!r}")
    at = []
    items = table.get("at", [])
    if not isinstance(items, list):
        raise ConfigError(f"[{name}] at must be a list of [t_s, actuator, {size_key}], got "
                          f"{items!r}")
    for item in items:
        if (not isinstance(item, list) or len(item) != 3 or
                not isinstance(item[0], (int, float)) or isinstance(item[0], bool) or
                not math.isfinite(item[0]) or item[0] < 0 or item[1] not in (0, 1, 2) or
                isinstance(item[1], bool) or
                not isinstance(item[2], int) or isinstance(item[2], bool) or
                not 0 < abs(item[2]) <= _MAX_SIZE):
            raise ConfigError(f"[{name}] at: each item must be [t_s >= 0, actuator 0|1|2, "
                              f"non-zero whole {size_key} within ±{_MAX_SIZE}], got {item!r}")
        at.append((float(item[0]), int(item[1]), int(item[2])))
    return FaultKind(per, size, seed, tuple(int(a) for a in acts), float(margin), sign,
                     tuple(at), float(dur))


def faults_from_dict(d: dict, slip_microsteps: int = 16) -> FaultSpec:
    """A ``FaultSpec`` from a parsed fault file; bad content is a ``ConfigError``."""
    unknown = sorted(set(d) - set(_KINDS))
    if unknown:
        raise ConfigError(f"unknown table(s) {unknown} in the fault file; known: "
                          f"{list(_KINDS)}")
    return FaultSpec(_kind(d.get("step_loss", {}), "step_loss"),
                     _kind(d.get("knock", {}), "knock"), int(slip_microsteps))


def load_faults(path: str | Path, slip_microsteps: int = 16) -> FaultSpec:
    """Read a fault file (TOML); any problem is one ``ConfigError`` line naming the file."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"cannot read fault file {path}: {exc.strerror}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"fault file {path} is not valid TOML: {exc}") from None
    try:
        return faults_from_dict(data, slip_microsteps)
    except ConfigError as exc:
        raise ConfigError(f"fault file {path}: {exc}") from None
