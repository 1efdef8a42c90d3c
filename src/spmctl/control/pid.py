"""A discrete PID with output and integrator limits, anti-windup and an averaged derivative.

One update per control tick, with the tick's own ``dt`` (s): nothing assumes the loop runs at
its nominal rate. The same class runs one loop (``size=None``, floats in and out) or several
independent loops side by side (``size=n``, arrays of shape (n,)): the trajectory compensator
is three of them, one per rotation-vector component.

Update rule for error ``e_k`` (unit of the error, e.g. rad) over ``dt_k`` (s)::

    d_k   = (e_k - e_{k-1}) / dt_k                 # 0 on the first update after reset
    D_k   = mean of the last min(k, window) values d_k (window = 3 by default)
    I'    = clip(I + ki * e_k * dt_k, -integrator_limit, integrator_limit)
    u'    = kp * e_k + I' + kd * D_k
    if |u'| <= output_limit:  I = I',  u = u'
    else:                     I unchanged (frozen), u = clip(kp e_k + I + kd D_k, ±output_limit)

The integrator term ``I`` is stored in output units (it already carries ``ki``), so
``integrator_limit`` is in the same unit as ``output_limit``. Anti-windup is the seed's rule:
the integrator does not move on a tick whose output would saturate. Per component in the
vector case.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from spmctl.config import check_number

__all__ = ["PIDSettings", "PID", "TRAJECTORY_PID", "check_dt"]


def check_dt(dt) -> float:
    """Validate a time step (s): finite and > 0. Returns it as float."""
    try:
        value = float(dt)
    except (TypeError, ValueError):
        raise ValueError(f"dt must be a number of seconds, got {dt!r}") from None
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"dt must be a finite time step > 0 s, got {dt!r}")
    return value


@dataclass(frozen=True)
class PIDSettings:
    """Gains and limits of one PID loop (the defaults are the seed's trajectory compensator).

    With the error in rad and the output in rad/s:

    kp: proportional gain (rad/s per rad = 1/s). Default 3.
    ki: integral gain (rad/s per rad·s = 1/s²). Default 25.
    kd: derivative gain (rad/s per rad/s, dimensionless). Default 0.15.
    output_limit: symmetric output limit (output unit, rad/s); ``inf`` for none. Default 1.
    integrator_limit: symmetric limit of the integral term ``I`` (output unit, rad/s; the
        term already includes ``ki``); ``inf`` for none. Default 0.3.
    derivative_window: how many of the latest backward differences are averaged (>= 1).
        Default 3.
    """

    kp: float = 3.0
    ki: float = 25.0
    kd: float = 0.15
    output_limit: float = 1.0
    integrator_limit: float = 0.3
    derivative_window: int = 3

    def __post_init__(self):
        for name in ("kp", "ki", "kd"):
            check_number("PIDSettings", name, getattr(self, name), minval=0)
        # inf: no limit
        check_number("PIDSettings", "output_limit", self.output_limit, above=0, finite=False)
        check_number("PIDSettings", "integrator_limit", self.integrator_limit, minval=0,
                     finite=False)
        check_number("PIDSettings", "derivative_window", self.derivative_window, integer=True,
                     minval=1)


TRAJECTORY_PID = PIDSettings()
"""The seed's trajectory compensator: kp 3, ki 25, kd 0.15, output ±1 rad/s, integrator ±0.3."""


class PID:
    """Discrete PID (see the module docstring for the exact update rule).

    Parameters
    ----------
    settings: gains and limits (``PIDSettings``); the seed's trajectory compensator by default.
    size: ``None`` for one loop (``update`` takes and returns a float), or ``n`` for ``n``
        independent loops (``update`` takes and returns arrays of shape (n,)).
    """

    def __init__(self, settings: PIDSettings = TRAJECTORY_PID, size: int | None = None):
        if not isinstance(settings, PIDSettings):
            raise TypeError(f"settings must be PIDSettings, got {type(settings).__name__}")
        if size is not None and (not isinstance(size, int) or isinstance(size, bool)
                                 or size < 1):
            raise ValueError(f"size must be None or an integer >= 1, got {size!r}")
        self.settings = settings
        self.size = size
        self._shape = () if size is None else (size,)
        self.reset()

    def reset(self) -> None:
        """Forget the integrator, the previous error and the derivative history."""
        n = self.size or 1  # the state per loop, on plain floats (numpy's cost dominates at 3)
        self._integral = [0.0] * n
        self._prev_error: list[float] | None = None
        self._diffs: deque[list[float]] = deque(maxlen=self.settings.derivative_window)
        self._saturated = [False] * n
        self._derivative = [0.0] * n

    # ------------------------------------------------------------------ state, read-only
    @property
    def integral(self):
        """Integral term ``I`` (output unit), float or (n,) array (a copy)."""
        return self._out(self._integral)

    @property
    def derivative(self):
        """Averaged derivative of the error used on the last update (error unit per s)."""
        return self._out(self._derivative)

    @property
    def saturated(self):
        """Whether the last update saturated, i.e. the integrator was frozen (bool or (n,))."""
        return self._saturated[0] if self.size is None else np.array(self._saturated)

    def _out(self, x: list[float]):
        return x[0] if self.size is None else np.array(x)

    # ------------------------------------------------------------------ the update
    def update(self, error, dt):
        """One control tick: the error (float or (n,)) over ``dt`` seconds -> output."""
        dt = check_dt(dt)
        if type(error) is np.ndarray and error.shape == self._shape and \
                error.dtype == np.float64:  # a controller's own error: no array made
            el = error.tolist() if self.size is not None else [float(error)]
        else:
            e = np.asarray(error, dtype=float)
            if e.shape != self._shape:
                raise ValueError(f"error must have shape {self._shape or 'scalar'}, got "
                                 f"{e.shape}")
            el = e.tolist() if self.size is not None else [float(e)]
        return self._out(self.update_floats(el, dt))

    def update_floats(self, el: list[float], dt: float) -> list[float]:
        """``update`` on plain floats: the error as n floats (a list, kept as the previous
        error), ``dt`` (s) already checked; the outputs as n floats (no array either way)."""
        if not all(map(math.isfinite, el)):
            raise ValueError(f"error must be finite, got {el!r}")
        s = self.settings
        diffs = self._diffs
        if self._prev_error is not None:
            diffs.append([(x - p) / dt for x, p in zip(el, self._prev_error)])
        self._prev_error = el
        n = len(diffs)
        if n:  # the mean of the window, summed in order (oldest first) as numpy's mean sums it
            acc = [0.0] * len(el)
            for row in diffs:
                acc = [a + d for a, d in zip(acc, row)]
            deriv = [a / n for a in acc]
        else:
            deriv = [0.0] * len(el)
        self._derivative = deriv
        kp, ki, kd = s.kp, s.ki, s.kd
        lim_i, lim_o = s.integrator_limit, s.output_limit
        low_i, low_o = -lim_i, -lim_o
        out, integral, saturated = [], [], []
        # min(max(x, low), lim) and abs() as comparisons (low <= lim): the same values, no
        # builtin calls
        for ek, dk, ik in zip(el, deriv, self._integral):
            base = kp * ek + kd * dk
            candidate = ik + ki * ek * dt
            if candidate < low_i:
                candidate = low_i
            elif candidate > lim_i:
                candidate = lim_i
            total = base + candidate
            sat = total > lim_o or total < low_o
            # anti-windup: on a saturating tick the integrator keeps its old value
            ik = ik if sat else candidate
            u = base + ik
            if u < low_o:
                u = low_o
            elif u > lim_o:
                u = lim_o
            out.append(u)
            integral.append(ik)
            saturated.append(sat)
        self._integral, self._saturated = integral, saturated
        return out
