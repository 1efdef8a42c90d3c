"""Steppers and the firmware's step generator, computed a chunk of speed updates at a time.

Model (docs/twin.md has the reasoning):

* **Step generator.** Each channel is a phase accumulator ``phi`` in microsteps, run on the MCU
  clock: a speed ``s`` (microsteps per device second) set at device time ``u`` holds until the
  next update, ``phi(t_d) = phi(u) + s (t_d - u)``. The timer rounds the half-period between pin
  toggles to whole ticks, so the rate actually produced is ``f / (2 round(f / 2|s|))``. The
  firmware's count is the whole microstep ``round(phi)`` (it counts rising edges).
* **Faulty generator** (the seed's ``setSpeed``): a compare value written at or behind the
  running counter fires only after a timer wrap, so the channel falls silent (``phi`` frozen)
  until the next update. Whether a write lands behind follows the seed's rule: the new compare
  is ``last edge + new half-period``; when that lies ahead of the counter by less than the
  write's latency (``race_window_s``) it is missed; when it already lies behind, the firmware
  writes ``counter + 1``, which is missed when the counter ticks during the write (probability
  ``race_window_s * timer_hz``, drawn from the generator). Steps not generated are not counted
  either: the count stays true to the rotor, but the motion falls short of the command.
* **Rotor.** The rotor follows the step train's phase (its inertia smooths the microstep
  staircase), so the true actuator angle is ``phi`` plus the slips. At every jump of the step
  rate (a speed update, or a stalled channel resuming) the rotor accelerates at most
  ``max_accel``; it lags by ``dv^2 / (2 a)`` before it catches up (or by the area between the
  rates when it cannot within the segment). A lag beyond the pull-out angle (1 full step,
  90° electrical) makes it slip back by whole electrical cycles (16 microsteps each) to the next
  stable equilibrium; then it runs synchronised again. Slips move the rotor, not the count.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from spmctl.twin.clock import McuClock
from spmctl.twin.settings import StepGeneratorSettings, StepperSettings

__all__ = ["StepperBank", "Motion", "StepEvent"]

_HALT = 1e-5  # |speed| below this halts a channel (the seed's threshold), microsteps/s


@dataclass(frozen=True)
class StepEvent:
    """A stall of the faulty generator (kind "stall"), a loss of synchronism ("slip"), or an
    injected fault ("loss": step pulses the driver missed; "knock": a slip forced by a torque
    impulse; ``StepperBank.inject``).

    t_device: when it started (s, MCU clock); motor: 0, 1, 2; microsteps: the rotor's loss
    (slip, loss, knock: signed, rotor minus count) or the steps not generated (stall, >= 0,
    rounded);
    duration_s: how long a stall lasted (device s), 0 for a slip.
    """

    kind: str
    t_device: float
    motor: int
    microsteps: float
    duration_s: float


class Motion:
    """Stepper motion over one chunk: evaluate the generator phase and the rotor at device times."""

    def __init__(self, starts, phase0, rate, hold, slip_t, slip_v, slip0):
        self.starts = starts      # (S,) segment start device times
        self.phase0 = phase0      # (S, 3) generator phase at segment starts (microsteps)
        self.rate = rate          # (S, 3) effective rate (microsteps / device s), 0 if halted
        self.hold = hold          # (S, 3) silent time at the segment start (device s), or None: 0
        self.slip_t = slip_t      # list of 3 arrays: device times of slips
        self.slip_v = slip_v      # list of 3 arrays: cumulative slip after each (microsteps)
        self.slip0 = slip0        # (3,) cumulative slip before the chunk

    def _phase_silent(self, t_device) -> tuple[np.ndarray, np.ndarray]:
        td = np.asarray(t_device, dtype=float)
        s_last = self.starts[-1]
        if self.hold is None and len(td) and td.min() >= s_last:
            # every time in the last segment (a control tick's chunk): dt >= 0
            rate = self.rate[-1]  # silent: (3,), broadcast by the caller
            return self.phase0[-1] + rate * (td - s_last)[:, None], rate == 0.0
        seg = np.maximum(np.searchsorted(self.starts, td, side="right") - 1, 0)  # <= S - 1
        dt = td[:, None] - self.starts[seg][:, None]
        if self.hold is not None:
            dt = dt - self.hold[seg]
        rate = self.rate[seg]
        silent = (rate == 0.0) | (dt < 0.0)
        return self.phase0[seg] + rate * np.maximum(dt, 0.0), silent

    def phase(self, t_device) -> np.ndarray:
        """Generator phase (microsteps) at sorted device times (N,) -> (N, 3)."""
        return self._phase_silent(t_device)[0]

    def slip(self, t_device) -> np.ndarray:
        """Cumulative rotor slip (microsteps, rotor minus count) at device times (N,) -> (N, 3)."""
        td = np.asarray(t_device, dtype=float)
        if not (len(self.slip_t[0]) or len(self.slip_t[1]) or len(self.slip_t[2])):
            return np.broadcast_to(self.slip0, (len(td), 3))
        out = np.empty((len(td), 3))
        for k in range(3):
            i = np.searchsorted(self.slip_t[k], td, side="right")
            vals = np.concatenate([[self.slip0[k]], self.slip_v[k]])
            out[:, k] = vals[i]
        return out

    def counts(self, t_device) -> np.ndarray:
        """The firmware's step counts (int64) at device times (N,) -> (N, 3)."""
        return np.floor(self.phase(t_device) + 0.5).astype(np.int64)

    def rotor(self, t_device) -> np.ndarray:
        """Rotor position (microsteps from count 0) at device times (N,) -> (N, 3): the step
        train's phase while it runs, the detent of the current microstep while it is silent,
        plus the slips."""
        return self.phase_and_rotor(t_device)[1]

    def phase_and_rotor(self, t_device) -> tuple[np.ndarray, np.ndarray]:
        """``phase`` and ``rotor`` at the same device times, evaluated once."""
        ph, silent = self._phase_silent(t_device)
        if not silent.any():
            rotor = ph
        else:
            rotor = np.where(silent, np.floor(ph + 0.5), ph)
        if not (len(self.slip_t[0]) or len(self.slip_t[1]) or len(self.slip_t[2])):
            return ph, rotor + self.slip0  # no slip in the chunk: the same for every time
        return ph, rotor + self.slip(t_device)


class TickMotion:
    """``Motion`` of a chunk without holds or slips and at most one update, on plain floats (a
    control tick's): segment starts (1 or 2 floats), the phase at each and its rate (3 floats
    each), the cumulative slip (3 floats). ``rotor_at`` evaluates it as
    ``Motion.phase_and_rotor`` does, with the same operations; ``row`` packs it for
    ``rows_phase_and_rotor``."""

    __slots__ = ("phases", "rates", "slip0", "starts")

    def __init__(self, starts, phases, rates, slip0):
        self.starts, self.phases, self.rates, self.slip0 = starts, phases, rates, slip0

    def rotor_at(self, td: float) -> list[float]:
        """The rotor (3 floats, microsteps from count 0) at device time ``td``."""
        s = self.starts
        j = 1 if len(s) == 2 and td >= s[1] else 0
        dt = td - s[j]
        d, late = max(dt, 0.0), dt < 0.0
        out = []
        for p, r, slip in zip(self.phases[j], self.rates[j], self.slip0):
            ph = p + r * d
            out.append((float(math.floor(ph + 0.5)) if r == 0.0 or late else ph) + slip)
        return out

    def angles_at(self, times, theta0, rad_per_step: float) -> list[list[float]]:
        """``theta0 + rad_per_step * rotor_at(td)`` (3 floats) for each device time of ``times``,
        with ``rotor_at``'s operations, unrolled over the channels."""
        s, (g0, g1, g2), (z0, z1, z2) = self.starts, theta0, self.slip0
        u = s[1] if len(s) == 2 else math.inf
        out = []
        for td in times:
            j = 1 if td >= u else 0
            dt = td - s[j]
            d, late = max(dt, 0.0), dt < 0.0
            (p0, p1, p2), (r0, r1, r2) = self.phases[j], self.rates[j]
            x0, x1, x2 = p0 + r0 * d, p1 + r1 * d, p2 + r2 * d
            if late or r0 == 0.0:
                x0 = float(math.floor(x0 + 0.5))
            if late or r1 == 0.0:
                x1 = float(math.floor(x1 + 0.5))
            if late or r2 == 0.0:
                x2 = float(math.floor(x2 + 0.5))
            out.append([g0 + rad_per_step * (x0 + z0), g1 + rad_per_step * (x1 + z1),
                        g2 + rad_per_step * (x2 + z2)])
        return out

    def row(self) -> tuple[float, ...]:
        """d0, u (inf: no update), phases and rates of both segments, slip (17 floats)."""
        s, p, r = self.starts, self.phases, self.rates
        u, p1, r1 = (s[1], p[1], r[1]) if len(s) == 2 else (math.inf, p[0], r[0])
        return (s[0], u, *p[0], *r[0], *p1, *r1, *self.slip0)

    def motion(self) -> Motion:
        empty = np.empty(0)
        return Motion(np.array(self.starts), np.array(self.phases), np.array(self.rates), None,
                      [empty] * 3, [empty] * 3, np.array(self.slip0))


_SEG0 = [0, 2, 3, 4, 5, 6, 7]  # a row's first segment: start, phases, rates
_SEG1 = [1, 8, 9, 10, 11, 12, 13]  # its second


def rows_phase_and_rotor(rows: np.ndarray, td: np.ndarray,
                         tick: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``TickMotion.rotor_at`` (and the phase) for many times at once: ``rows`` (T, 17) the
    ``row`` of each chunk, ``td`` (N,) device times, ``tick`` (N,) the chunk of each time (None:
    T = N, one row per time) -> phase, rotor (N, 3); the same operations element by element, so
    the same bits. Each time gathers only its segment's start, phases and rates (7 columns)."""
    if tick is None:
        tick = np.arange(len(td))
    seg1 = td >= rows[tick, 1]
    g = np.concatenate((rows[:, _SEG0], rows[:, _SEG1]))[tick + len(rows) * seg1]  # (N, 7)
    dt = td - g[:, 0]
    r0 = g[:, 4:7]
    ph = g[:, 1:4] + r0 * np.maximum(dt, 0.0)[:, None]
    silent = (r0 == 0.0) | (dt < 0.0)[:, None]
    return ph, np.where(silent, np.floor(ph + 0.5), ph) + rows[tick, 14:17]


class StepperBank:
    """Three steppers driven by a step generator; holds their state between chunks."""

    def __init__(self, stepper: StepperSettings, generator: StepGeneratorSettings,
                 rng: np.random.Generator):
        self.stepper = stepper
        self.generator = generator
        self._rng = rng
        # the race's draws not yet taken from ``_rng`` (``_race_draws``): a control tick's 3 are
        # taken with the next that are used (the same stream, fewer generator calls)
        self._owed_draws = 0
        # the state, per channel, as lists of 3 plain floats (bools): a control tick reads and
        # writes it without numpy (``run``'s array path converts)
        self.phase = [0.0, 0.0, 0.0]      # microsteps
        self.rate = [0.0, 0.0, 0.0]       # effective, microsteps / device s
        self.halted = [True, True, True]
        self.stalled = [False, False, False]
        self.rotor_rate = [0.0, 0.0, 0.0]  # microsteps / true s at the end of the last chunk
        self.slip_total = [0.0, 0.0, 0.0]  # microsteps
        self.enabled = False
        self.events: list[StepEvent] = []
        self.faults: list[tuple] = []  # (t_device, motor, microsteps, kind, event size)
        self._done_faults: list[tuple] = []
        self._produced: list | np.ndarray = []  # ``produced``, as rows

    def inject(self, t_device: float, motor: int, microsteps: int, kind: str = "loss",
               duration_s: float = 0.0) -> None:
        """Schedule a fault: from MCU time ``t_device`` (s) the rotor of ``motor`` (0, 1, 2)
        moves by ``microsteps`` (signed) against its count, one microstep at a time spread
        evenly over ``duration_s`` (device s; 0 = at once). ``kind`` "loss" (the driver missed
        step pulses) or "knock" (a torque impulse slipped the rotor by whole electrical
        cycles). Each part takes effect in the chunk that contains its time (or the next one,
        if that time has passed); the fault is listed once in ``events``."""
        if motor not in (0, 1, 2):
            raise ValueError(f"motor must be 0, 1 or 2, got {motor!r}")
        if kind not in ("loss", "knock"):
            raise ValueError(f"kind must be 'loss' or 'knock', got {kind!r}")
        n = int(microsteps)
        if n == 0:
            return
        if not (math.isfinite(duration_s) and duration_s >= 0):
            raise ValueError(f"duration_s must be >= 0, got {duration_s!r}")
        parts = abs(n) if duration_s > 0 else 1
        for j in range(parts):
            amount = float(np.sign(n)) if parts > 1 else float(n)
            t = float(t_device) + duration_s * (j + 0.5) / parts if parts > 1 else t_device
            self.faults.append((float(t), int(motor), amount, kind, n if j == 0 else 0))

    # ------------------------------------------------------------------ helpers
    @property
    def produced(self) -> np.ndarray:
        """The rates (microsteps / device s) the last chunk's updates produced (K, 3)."""
        return np.array(self._produced, dtype=float).reshape(-1, 3)

    def _race_draws(self, k: int) -> np.ndarray:
        """The race's uniform draws of ``k`` updates (k, 3), after the ones owed."""
        owed, self._owed_draws = self._owed_draws, 0
        return self._rng.random(owed + 3 * k)[owed:].reshape(k, 3)

    def rotor_now(self) -> np.ndarray:
        """Rotor positions (microsteps from count 0) at the end of the last chunk (3,)."""
        phase = np.array(self.phase)
        silent = (np.array(self.rate) == 0.0) | np.array(self.stalled) | ~self.enabled
        return np.where(silent, np.floor(phase + 0.5), phase) + np.array(self.slip_total)

    def effective_rate(self, speed: np.ndarray) -> np.ndarray:
        """The rate (microsteps/device s) the timer produces for commanded speeds (..., 3)."""
        s = np.asarray(speed, dtype=float)
        f = self.generator.timer_hz
        if f <= 0:
            return np.where(np.abs(s) < _HALT, 0.0, s)
        tps = self.generator.toggles_per_step
        a = np.abs(s)
        # |s| < _HALT is masked below (the floor keeps the division finite)
        ticks = np.maximum(np.round(f / (tps * np.maximum(a, _HALT))), 1.0)
        return np.where(a < _HALT, 0.0, np.sign(s) * f / (tps * ticks))

    # ------------------------------------------------------------------ one chunk
    def _run_steady(self, d0: float, updates: np.ndarray, speeds: np.ndarray, d_end: float,
                    clock: McuClock) -> Motion | None:
        """``run`` where nothing stalls and no injected fault is due (the caller checks): no
        segment holds, so the phases and the rotor's rate jumps take a few array operations.
        Returns None, with the bank untouched, where a rate jump would slip the rotor (``run``
        then takes its full path)."""
        k = len(updates)
        if k <= 1:
            tm = self._steady_floats(d0, float(updates[0]) if k else None,
                                     speeds[0].tolist() if k else None, d_end, clock)
            return None if tm is None else tm.motion()
        starts = np.concatenate(([d0], updates))
        seg_len = np.maximum(np.concatenate((updates, [d_end])) - starts, 0.0)
        produced = self.effective_rate(speeds) if self.enabled and k else np.zeros((k, 3))
        self._produced = produced
        rate = np.concatenate((np.array(self.rate)[None], produced))
        phase0 = np.empty((k + 1, 3))
        phase0[0] = self.phase
        if k:
            phase0[1:] = np.array(self.phase) + np.cumsum(rate[:-1] * seg_len[:-1, None], axis=0)
        true_rate = rate * (1.0 / (1.0 + clock.period_error(starts)))[:, None]
        nz = (seg_len > 0).nonzero()[0]
        if len(nz):
            # the rotor's rate jumps at the segment starts: a lag past pull-out slips it
            amax = self.stepper.max_accel_steps_s2
            jump = np.abs(true_rate[nz] - np.concatenate((np.array(self.rotor_rate)[None],
                                                          true_rate[nz[:-1]])))
            avail = np.maximum(seg_len[nz], 1e-9)[:, None]
            lag = np.where(jump / amax <= avail, jump * jump / (2.0 * amax),
                           jump * avail - 0.5 * amax * avail * avail)
            if lag.max() > self.stepper.pullout_lag_microsteps:
                return None
            self.rotor_rate = true_rate[nz[-1]].tolist()
        self._owed_draws += 3 * k  # the draws of ``run``'s race, so that the stream is the same
        empty = np.empty(0)
        motion = Motion(starts, phase0, rate, None, [empty] * 3, [empty] * 3,
                        np.array(self.slip_total))
        self.phase = (phase0[-1] + rate[-1] * max(d_end - starts[-1], 0.0)).tolist()
        self.rate = rate[-1].tolist()
        if k:
            self.halted = (rate[-1] == 0.0).tolist()
        self.stalled = [False, False, False]
        return motion

    def tick(self, d0: float, speed: list[float] | None, d_end: float,
             clock: McuClock) -> TickMotion | None:
        """``run`` of a control tick's chunk on plain floats: from ``d0`` to ``d_end``, with the
        update to ``speed`` (3 floats, microsteps / device s) at ``d0`` or none. None, with the
        bank untouched, where ``run``'s short path does not apply (a stall, a due fault, a
        faulty generator's update, a slip): ``run`` then takes the chunk."""
        has = speed is not None
        if (self.generator.faulty and has and self.enabled) or True in self.stalled or (
                self.faults and any(f[0] < d_end and f not in self._done_faults
                                    for f in self.faults)):
            return None
        return self._steady_floats(d0, d0 if has else None, speed, d_end, clock)

    def _steady_floats(self, d0: float, u: float | None, speed, d_end: float,
                       clock: McuClock) -> TickMotion | None:
        """``_run_steady`` for at most one update (at ``u``, to ``speed``), on plain floats: the
        same operations in the same order, per channel; None, with the bank untouched, where a
        rate jump would slip the rotor."""
        # unrolled over the 3 channels (Python's per-operation cost dominates), same order
        ph, r0 = self.phase, self.rate
        if u is not None:
            starts = (d0, u)
            s0 = max(u - d0, 0.0)
            seg = (s0, max(d_end - u, 0.0))
            produced = self._effective_rate_floats(speed) if self.enabled else [0.0, 0.0, 0.0]
            rates = (r0, produced)
            phases = (ph, [ph[0] + r0[0] * s0, ph[1] + r0[1] * s0, ph[2] + r0[2] * s0])
        else:
            starts, seg, rates, phases = (d0,), (max(d_end - d0, 0.0),), (r0,), (ph,)
        amax = self.stepper.max_accel_steps_s2
        pullout = self.stepper.pullout_lag_microsteps
        p0, p1, p2 = self.rotor_rate
        last = None
        for start, length, (a0, a1, a2) in zip(starts, seg, rates):
            if not length > 0:
                continue
            sc = 1.0 / (1.0 + clock.period_error(start))  # device -> true rates
            t0, t1, t2 = a0 * sc, a1 * sc, a2 * sc
            avail = max(length, 1e-9)
            for jump in (abs(t0 - p0), abs(t1 - p1), abs(t2 - p2)):
                lag = (jump * jump / (2.0 * amax) if jump / amax <= avail
                       else jump * avail - 0.5 * amax * avail * avail)
                if lag > pullout:
                    return None
            p0, p1, p2 = t0, t1, t2
            last = (t0, t1, t2)
        if last is not None:
            self.rotor_rate = list(last)
        if u is not None:
            self._produced = [produced]
            self._owed_draws += 3  # the draws of ``run``'s race, so that the stream is the same
        else:
            self._produced = []
        motion = TickMotion(starts, phases, rates, self.slip_total)
        dt = max(d_end - starts[-1], 0.0)
        (q0, q1, q2), rl = phases[-1], rates[-1]
        self.phase = [q0 + rl[0] * dt, q1 + rl[1] * dt, q2 + rl[2] * dt]
        self.rate = rl
        if u is not None:
            self.halted = [rl[0] == 0.0, rl[1] == 0.0, rl[2] == 0.0]
        # ``stalled`` stays all False: no channel was stalled (the callers' condition)
        return motion

    def _effective_rate_floats(self, speed: list[float]) -> list[float]:
        """``effective_rate`` of one command (3 floats), the same operations on floats."""
        f = self.generator.timer_hz
        if f <= 0:
            return [0.0 if abs(s) < _HALT else s for s in speed]
        tps = self.generator.toggles_per_step
        out = []
        for s in speed:
            a = abs(s)
            if a < _HALT:
                out.append(0.0)
            else:
                ticks = max(float(round(f / (tps * a))), 1.0)
                out.append(math.copysign(1.0, s) * f / (tps * ticks))
        return out

    def run(self, d0: float, updates: np.ndarray, speeds: np.ndarray, d_end: float,
            clock: McuClock) -> Motion:
        """Advance from device time ``d0`` to ``d_end`` with speed updates at device times
        ``updates`` (K,) (d0 <= u < ... <= d_end) to commanded ``speeds`` (K, 3) microsteps per
        device second. Returns the chunk's ``Motion``; the bank's state moves to ``d_end``."""
        g = self.generator
        if not ((g.faulty and len(updates) and self.enabled) or True in self.stalled
                or any(f[0] < d_end and f not in self._done_faults for f in self.faults)):
            motion = self._run_steady(d0, updates, speeds, d_end, clock)
            if motion is not None:
                return motion
        # the state as arrays
        stalled, rotor_rate = np.array(self.stalled), np.array(self.rotor_rate)
        k = len(updates)
        starts = np.concatenate([[d0], updates])
        ends = np.concatenate([updates, [d_end]])
        seg_len = np.maximum(ends - starts, 0.0)
        n_seg = k + 1
        if self.enabled:
            new_rate = self.effective_rate(speeds) if k else np.zeros((0, 3))
        else:
            new_rate = np.zeros((k, 3))
        self._produced = new_rate
        rate = np.vstack([np.array(self.rate)[None], new_rate])
        hold = np.zeros((n_seg, 3))
        # a channel that was stalled before this chunk stays silent until its first update
        hold[0] = np.where(stalled, seg_len[0], 0.0)
        wrap = (2.0 ** g.timer_bits) / g.timer_hz if g.timer_hz > 0 else math.inf
        u_draw = self._race_draws(k)  # drawn always, so the stream does not depend on faults

        def phases_from(j0: int, ph0: np.ndarray) -> np.ndarray:
            """Phase at segment starts j0..n_seg-1 given the phase at start j0."""
            adv = rate[j0:] * np.maximum(seg_len[j0:, None] - hold[j0:], 0.0)
            return ph0 + np.vstack([np.zeros((1, 3)), np.cumsum(adv[:-1], axis=0)])

        phase0 = np.empty((n_seg, 3))
        phase0[:] = phases_from(0, np.array(self.phase))
        stall_set = np.zeros((n_seg, 3), dtype=bool)
        stall_set[0] = stalled

        def silent_end() -> np.ndarray:
            """Whether each channel is silent at the end of each segment (n_seg, 3)."""
            out = stall_set & (hold >= seg_len[:, None])
            out[0] = stalled
            return out

        if g.faulty and k and self.enabled:
            tps = g.toggles_per_step
            p_tick = g.race_window_s * g.timer_hz if g.timer_hz > 0 else 0.0
            halted = np.vstack([np.array(self.halted)[None], np.abs(new_rate) == 0.0])
            j = 1
            while j < n_seg:
                # race outcome at updates j.. : vectorised under "no further stall"
                old_rate = rate[j - 1:-1]
                new = rate[j:]
                ph = phase0[j:]
                was_stalled = silent_end()[j - 1:-1]
                with np.errstate(divide="ignore", invalid="ignore"):
                    edge = np.where(old_rate > 0, np.floor(ph * tps) / tps,
                                    np.ceil(ph * tps) / tps)
                    since = np.abs(ph - edge) / np.abs(old_rate)
                    half = 1.0 / (tps * np.abs(new))
                    ahead = half - since
                    from_halt = halted[j - 1:-1] | was_stalled | (old_rate == 0)
                    miss_if = (~from_halt) & (ahead > 0) & (ahead <= g.race_window_s)
                    miss_else = (from_halt | ~(ahead > 0)) & (u_draw[j - 1:] < p_tick)
                miss = (new != 0) & (miss_if | miss_else)
                hits = np.argwhere(miss)
                if hits.size == 0:
                    break
                jj = j + int(hits[0, 0])
                motors = np.flatnonzero(miss[hits[0, 0]])
                stall_set[jj, motors] = True
                hold[jj, motors] = np.minimum(seg_len[jj], wrap)
                phase0[jj:] = phases_from(jj, phase0[jj])
                for mtr in motors:
                    self.events.append(StepEvent("stall", float(starts[jj]), int(mtr),
                                                 float(round(abs(rate[jj, mtr]) * hold[jj, mtr])),
                                                 float(hold[jj, mtr])))
                j = jj + 1
        silent = silent_end()

        # ---------------------------------------------------------- loss of synchronism
        st = self.stepper
        amax = st.max_accel_steps_s2
        scale = 1.0 / (1.0 + clock.period_error(starts))  # device -> true rates
        true_rate = rate * scale[:, None]
        start_rate = np.where((hold > 0) | (stall_set & (seg_len[:, None] == 0)), 0.0, true_rate)
        start_rate[0] = np.where(stalled, 0.0, start_rate[0])
        end_rate = np.where(silent, 0.0, true_rate)
        nz = np.flatnonzero(seg_len > 0)
        prev_end = np.vstack([rotor_rate[None], end_rate[nz[:-1]]])
        dv0 = start_rate[nz] - prev_end
        run_after = np.where(hold[nz] > 0, hold[nz], seg_len[nz, None])
        # rate discontinuities: at each segment start, and where a stalled channel resumes
        t_list, dv_list, avail_list, motor_list = [], [], [], []
        for mtr in range(3):
            t_list.append(starts[nz])
            dv_list.append(dv0[:, mtr])
            avail_list.append(run_after[:, mtr])
            motor_list.append(np.full(len(nz), mtr))
            res = (hold[:, mtr] > 0) & (hold[:, mtr] < seg_len)
            if np.any(res):
                t_list.append(starts[res] + hold[res, mtr])
                dv_list.append(true_rate[res, mtr])
                avail_list.append(seg_len[res] - hold[res, mtr])
                motor_list.append(np.full(int(res.sum()), mtr))
        t_all = np.concatenate(t_list)
        dv_all = np.concatenate(dv_list)
        av_all = np.maximum(np.concatenate(avail_list), 1e-9)
        mo_all = np.concatenate(motor_list)
        adv = np.abs(dv_all)
        t_acc = adv / amax
        lag = np.where(t_acc <= av_all, adv * adv / (2.0 * amax),
                       adv * av_all - 0.5 * amax * av_all * av_all)
        over = lag > st.pullout_lag_microsteps
        slip_t = [np.empty(0)] * 3
        slip_v = [np.empty(0)] * 3
        slip0 = np.array(self.slip_total)
        slip_total = list(self.slip_total)
        n_cyc = np.ceil((lag[over] - st.pullout_lag_microsteps) / st.slip_microsteps)
        te = list(t_all[over] + np.minimum(t_acc[over], av_all[over]))
        amount = list(-np.sign(dv_all[over]) * n_cyc * st.slip_microsteps)
        mo = list(mo_all[over])
        kinds = ["slip"] * len(te)
        # injected faults (``inject``) due in this chunk, listed once (at their first part)
        due = [f for f in self.faults if f[0] < d_end and f not in self._done_faults]
        for f in due:
            self._done_faults.append(f)
            if f[4]:
                self.events.append(StepEvent(f[3], float(max(f[0], d0)), f[1], float(f[4]),
                                             0.0))
            te.append(max(f[0], d0))
            mo.append(f[1])
            amount.append(float(f[2]))
            kinds.append("")
        te, amount, mo = np.asarray(te, float), np.asarray(amount, float), np.asarray(mo, int)
        for mtr in range(3):
            sel = mo == mtr
            if np.any(sel):
                order = np.argsort(te[sel], kind="stable")
                slip_t[mtr] = te[sel][order]
                slip_v[mtr] = slip0[mtr] + np.cumsum(amount[sel][order])
                for tt, aa, kk in zip(te[sel][order], amount[sel][order],
                                      np.asarray(kinds, dtype=object)[sel][order]):
                    if kk:
                        self.events.append(StepEvent(kk, float(tt), mtr, float(aa), 0.0))
                slip_total[mtr] = float(slip_v[mtr][-1])

        motion = Motion(starts, phase0, rate, hold, slip_t, slip_v, slip0)
        # ---------------------------------------------------------- state at d_end
        self.slip_total = slip_total
        self.phase = motion.phase(np.array([d_end]))[0].tolist()
        self.rate = rate[-1].tolist()
        if k:
            self.halted = (np.abs(new_rate[-1]) == 0.0).tolist()
        self.stalled = silent[-1].tolist()
        if len(nz):
            self.rotor_rate = end_rate[nz[-1]].tolist()
        return motion
