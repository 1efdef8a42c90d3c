"""Clocks: the MCU's time base (rate offset + warming drift) and the motion capture's clock.

True time ``t`` (s) is the twin's physics time. The MCU clock reads ``t_device(t)``; its period
error is ``e(t) = e0 + k * dT(t)`` (dimensionless) with the board warming as
``dT(t) = dT_inf (1 - exp(-t / tau))``, and ``d t / d t_device = 1 + e``: every device second
lasts ``1 + e`` true seconds, so
``t(t_d) = t_d + e0 t_d + k dT_inf (t_d - tau (1 - exp(-t_d/tau)))``
(the drift is written against device time, which makes this map closed form; its inverse is
solved by Newton).
"""

from __future__ import annotations

import math

import numpy as np

from spmctl.twin.settings import ClockSettings

__all__ = ["McuClock", "LinearClock"]


class McuClock:
    """The MCU clock of ``ClockSettings``: maps between true and device seconds (vectorised)."""

    def __init__(self, settings: ClockSettings):
        self.settings = settings
        self._e0 = settings.period_error_ppm * 1e-6
        self._k = settings.tempco_ppm_per_K * 1e-6 * settings.warmup_delta_K
        self._tau = settings.warmup_tau_s

    def period_error(self, t_device) -> np.ndarray:
        """Period error e (dimensionless) at device time(s) ``t_device`` (s)."""
        if isinstance(t_device, float):
            return self._e0 + self._k * (1.0 - math.exp(-t_device / self._tau))
        td = np.asarray(t_device, dtype=float)
        return self._e0 + self._k * (1.0 - np.exp(-td / self._tau))

    def true_from_device(self, t_device) -> np.ndarray:
        """True time (s) at which the MCU clock reads ``t_device`` (s) (a float for a float)."""
        if isinstance(t_device, float):  # a scalar: plain floats, the same formula
            td = t_device
            return td + self._e0 * td + self._k * (td - self._tau * -math.expm1(-td / self._tau))
        td = np.asarray(t_device, dtype=float)
        return td + self._e0 * td + self._k * (td - self._tau * -np.expm1(-td / self._tau))

    def device_from_true(self, t_true) -> np.ndarray:
        """MCU clock reading (s) at true time(s) ``t_true`` (s) (a float for a float)."""
        if isinstance(t_true, float):  # a scalar: the float path
            return self.device_from_true_floats((t_true,))[0]
        e0, k, tau = self._e0, self._k, self._tau
        t = np.asarray(t_true, dtype=float)
        td = t / (1.0 + e0)
        if k == 0.0:
            return td
        for _ in range(2):  # Newton: the slope 1 + e barely changes, two steps reach rounding
            x = -td / tau
            f = td + e0 * td + k * (td - tau * -np.expm1(x)) - t
            td = td - f / (1.0 + (e0 + k * (1.0 - np.exp(x))))
        return td


    def device_from_true_floats(self, times) -> list[float]:
        """``device_from_true`` of plain floats (a control tick's few), the same operations
        with the Newton loop unrolled: one call for them all."""
        e0, k, tau = self._e0, self._k, self._tau
        a = 1.0 + e0
        if k == 0.0:
            return [t / a for t in times]
        expm1, exp = math.expm1, math.exp
        out = []
        for t in times:
            td = t / a
            x = -td / tau
            td = td - (td + e0 * td + k * (td - tau * -expm1(x)) - t) / (
                1.0 + (e0 + k * (1.0 - exp(x))))
            x = -td / tau
            out.append(td - (td + e0 * td + k * (td - tau * -expm1(x)) - t) / (
                1.0 + (e0 + k * (1.0 - exp(x)))))
        return out


class LinearClock:
    """A free-running clock with a constant rate error: reads ``offset + t / (1 + ppm e-6)``."""

    def __init__(self, period_error_ppm: float = 0.0, offset_s: float = 0.0):
        self._scale = 1.0 + period_error_ppm * 1e-6
        self._offset = float(offset_s)

    def true_from_clock(self, t_clock) -> np.ndarray:
        """True time (s) at which the clock reads ``t_clock`` (s) (a float for a float)."""
        t = t_clock if isinstance(t_clock, float) else np.asarray(t_clock, dtype=float)
        return (t - self._offset) * self._scale

    def clock_from_true(self, t_true) -> np.ndarray:
        """Clock reading (s) at true time ``t_true`` (s) (a float for a float)."""
        t = t_true if isinstance(t_true, float) else np.asarray(t_true, dtype=float)
        return self._offset + t / self._scale
