"""Planning a sweep: points x builds x firmwares x loops x trials, each task one session.

Seeds. Build ``b`` gets its seed from ``SeedSequence([spec.seed, b])``: the same built device
(the same draws of every tolerance, scaled by the point's sigmas) at every point of the grid and
for every firmware, so points and firmwares are compared on the same builds (common random
numbers). All sessions of one build share its seed, as the suite's sessions on one device do.
Values under ``[draw]`` come from ``SeedSequence([spec.seed, b, 1])``, one per key in the spec's
order. So a task's result depends on the spec alone, never on where or when it runs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spmctl.experiments import CALIBRATED
from spmctl.sweep.spec import SweepSpec
from spmctl.twin.settings import TwinSettings

__all__ = ["CalibrationTask", "SessionTask", "Plan", "plan_sweep", "build_seed"]

_OPEN_MODES = ("external-open",)
_CLOSED_MODES = ("standalone", "external-closed")


@dataclass(frozen=True)
class CalibrationTask:
    """The calibration session of one build at one point (needed by ``spmctl+cal``)."""

    key: str
    point: int
    build: int
    seed: int
    hardware: TwinSettings
    duration_s: float | None


@dataclass(frozen=True)
class SessionTask:
    """One twin session; it gives one row per mode in ``modes``."""

    key: str
    point: int
    values: tuple  # ((dotted key, value), ...): the point's and the build's drawn values
    build: int
    seed: int
    firmware: str
    loop: str
    trial: str
    modes: tuple[str, ...]
    hardware: TwinSettings
    duration_s: float | None
    calibration: str | None  # key of the CalibrationTask it needs
    control: tuple = ()  # ((name, value), ...): the controller's settings (spec ``control.``)

    def row_keys(self) -> list[str]:
        return [f"{self.key}/{m}" for m in self.modes]


@dataclass(frozen=True)
class Plan:
    spec: SweepSpec
    calibrations: tuple[CalibrationTask, ...]
    sessions: tuple[SessionTask, ...]

    @property
    def row_keys(self) -> list[str]:
        return [k for s in self.sessions for k in s.row_keys()]


def build_seed(spec_seed: int, build: int) -> int:
    """The seed of build ``build`` (a 32-bit integer)."""
    return int(np.random.SeedSequence([spec_seed, build]).generate_state(1)[0])


def _drawn(spec: SweepSpec, build: int) -> dict:
    if not spec.draw:
        return {}
    rng = np.random.default_rng(np.random.SeedSequence([spec.seed, build, 1]))
    return {k: d.draw(rng) for k, d in spec.draw.items()}


def plan_sweep(spec: SweepSpec) -> Plan:
    """Every task of the sweep, in a fixed order (the order of the table)."""
    loops = []
    if any(m in _CLOSED_MODES for m in spec.modes):
        loops.append(("closed", tuple(m for m in spec.modes if m in _CLOSED_MODES)))
    if any(m in _OPEN_MODES for m in spec.modes):
        loops.append(("open", tuple(m for m in spec.modes if m in _OPEN_MODES)))
    cals, sessions = [], []
    cal_of: dict = {}  # (build, hardware) -> the key of its calibration
    for p, values in enumerate(spec.points()):
        for b in range(spec.builds):
            seed = build_seed(spec.seed, b)
            drawn = _drawn(spec, b)
            hw = spec.hardware({**values, **drawn})
            control = tuple(spec.control({**values, **drawn}).items())
            cal_key = None
            if CALIBRATED in spec.firmwares:
                # one calibration per built device: points that differ only in what the
                # firmware does (its gains) share their build's
                cal_key = cal_of.get((b, hw))
                if cal_key is None:
                    cal_key = cal_of[(b, hw)] = f"p{p:03d}-b{b:05d}-CAL"
                    cals.append(CalibrationTask(cal_key, p, b, seed, hw,
                                                spec.calibration_duration_s))
            for fw in spec.firmwares:
                for loop, modes in loops:
                    for trial in spec.trials:
                        sessions.append(SessionTask(
                            key=f"p{p:03d}-b{b:05d}-{fw}-{loop}-{trial}", point=p,
                            values=tuple({**values, **drawn}.items()), build=b, seed=seed,
                            firmware=fw, loop=loop, trial=trial, modes=modes, hardware=hw,
                            duration_s=spec.duration_s,
                            calibration=cal_key if fw == CALIBRATED else None,
                            control=control))
    return Plan(spec, tuple(cals), tuple(sessions))
