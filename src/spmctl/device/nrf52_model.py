"""Stand-ins for the nRF52840 peripherals the board firmware drives through ``machine.mem32``.

Models built from the nRF52840 Product Specification v1.7 ([PS]): the PWM (6.17: COUNTERTOP,
PRESCALER, DECODER, SEQ[0].PTR/CNT/REFRESH/ENDDELAY, PSEL.OUT, TASKS_SEQSTART[0], TASKS_STOP,
EVENTS_SEQEND[0]) and the GPIO ports (6.9: OUTSET, OUTCLR, DIRSET). Every write is checked:
an address no model owns, a value out of a field's range, a start with the PWM disabled or its
pin disconnected, a sequence pointer outside RAM or past the end of its buffer, or a sequence
whose last value still pulses (the PWM repeats its last value after the end, [PS 6.17.2]:
the motor would never stop) raise ``PeripheralError``. ``uctypes.addressof`` is modelled by
``Ram``: buffers get addresses in the nRF52840's data RAM (0x20000000, [PS 4.2.3]) and the PWM's
EasyDMA reads them from there.
"""

from __future__ import annotations

import bisect
import struct
from functools import partial

from spmctl.errors import PeripheralError

__all__ = ["Ram", "Gpio", "Pwm", "RegisterFile", "PWM_BASES", "GPIO_BASES"]

PWM_BASES = (0x4001C000, 0x40021000, 0x40022000, 0x4002D000)
"""PWM0..PWM3 base addresses [PS 4.2.4]."""
GPIO_BASES = (0x50000000, 0x50000300)
"""P0, P1 base addresses [PS 4.2.4]."""
RAM_BASE = 0x20000000
RAM_BYTES = 256 * 1024
PWM_CLOCK_HZ = 16_000_000

_PWM_REGS = {  # offset: (name, largest value)  [PS 6.17.5]
    0x004: ("TASKS_STOP", 1), 0x008: ("TASKS_SEQSTART0", 1), 0x00C: ("TASKS_SEQSTART1", 1),
    0x104: ("EVENTS_STOPPED", 1), 0x110: ("EVENTS_SEQEND0", 1), 0x114: ("EVENTS_SEQEND1", 1),
    0x200: ("SHORTS", 0x1F), 0x500: ("ENABLE", 1), 0x504: ("MODE", 1),
    0x508: ("COUNTERTOP", 32767), 0x50C: ("PRESCALER", 7), 0x510: ("DECODER", 0x103),
    0x514: ("LOOP", 0xFFFF), 0x520: ("SEQ0_PTR", 0xFFFFFFFF), 0x524: ("SEQ0_CNT", 0x7FFF),
    0x528: ("SEQ0_REFRESH", 0xFFFFFF), 0x52C: ("SEQ0_ENDDELAY", 0xFFFFFF),
    0x560: ("PSEL_OUT0", 0xFFFFFFFF), 0x564: ("PSEL_OUT1", 0xFFFFFFFF),
    0x568: ("PSEL_OUT2", 0xFFFFFFFF), 0x56C: ("PSEL_OUT3", 0xFFFFFFFF),
}
_PWM_RESET = {"PSEL_OUT0": 0xFFFFFFFF, "PSEL_OUT1": 0xFFFFFFFF, "PSEL_OUT2": 0xFFFFFFFF,
              "PSEL_OUT3": 0xFFFFFFFF, "COUNTERTOP": 0x3FF}
_GPIO_REGS = {0x504: "OUT", 0x508: "OUTSET", 0x50C: "OUTCLR", 0x514: "DIR", 0x518: "DIRSET",
              0x51C: "DIRCLR"}


def _past_buffer(address: int, nbytes: int) -> PeripheralError:
    return PeripheralError(f"EasyDMA read of {nbytes // 2} values at {address:#x} runs past its "
                           f"buffer (or is not 16-bit aligned)")


class Ram:
    """Data RAM as EasyDMA sees it: ``addressof(buf)`` places a buffer at a fixed address."""

    def __init__(self):
        self._next = RAM_BASE + 0x1000
        self._bufs: list[tuple[int, object]] = []
        self._bases: list[int] = []  # their addresses, ascending (each placed after the last)
        self._ids: dict[int, int] = {}

    def addressof(self, buf) -> int:
        key = id(buf)
        if key not in self._ids:
            size = memoryview(buf).nbytes
            self._ids[key] = self._next
            self._bufs.append((self._next, buf))
            self._bases.append(self._next)
            self._next += (size + 7) // 8 * 8
            if self._next > RAM_BASE + RAM_BYTES:
                raise PeripheralError("out of data RAM")
        return self._ids[key]

    def read_u16(self, address: int, count: int) -> tuple[int, ...]:
        return struct.unpack(f"<{count}H", self.read_bytes(address, 2 * count))

    def read_bytes(self, address: int, nbytes: int) -> bytes:
        """The ``nbytes`` bytes of 16-bit values EasyDMA reads from ``address``."""
        # the buffer placed last at or below the address (buffers lie one after the other in
        # the order they were placed), else the first that holds it
        k = bisect.bisect_right(self._bases, address) - 1
        if k >= 0:
            base, buf = self._bufs[k]
            raw = memoryview(buf).cast("B")
            off = address - base
            if off < len(raw):  # that buffer holds it: the usual case, no list walked
                if off % 2 or off + nbytes > len(raw):
                    raise _past_buffer(address, nbytes)
                return raw[off:off + nbytes].tobytes()
        for base, buf in self._bufs:
            raw = memoryview(buf).cast("B")
            if base <= address < base + len(raw):
                off = address - base
                if off % 2 or off + nbytes > len(raw):
                    raise _past_buffer(address, nbytes)
                return raw[off:off + nbytes].tobytes()
        raise PeripheralError(f"SEQ.PTR {address:#x} is not a buffer in data RAM [PS 6.17]")


class Gpio:
    """One GPIO port's OUT and DIR registers."""

    def __init__(self, base: int):
        self.base = base
        self.out = 0
        self.dir = 0

    def write(self, name: str, value: int) -> None:
        self.action(name)(value)

    def action(self, name: str):
        """What a write to register ``name`` does, as a function of the value."""
        return {"OUT": self._out, "OUTSET": self._outset, "OUTCLR": self._outclr,
                "DIR": self._dir, "DIRSET": self._dirset}.get(name, self._dirclr)

    def _out(self, value: int) -> None:
        self.out = value

    def _outset(self, value: int) -> None:
        self.out |= value

    def _outclr(self, value: int) -> None:
        self.out &= ~value

    def _dir(self, value: int) -> None:
        self.dir = value

    def _dirset(self, value: int) -> None:
        self.dir |= value

    def _dirclr(self, value: int) -> None:
        self.dir &= ~value

    def read(self, name: str) -> int:
        return self.out if name == "OUT" else self.dir if name == "DIR" else 0

    def level(self, pin: int) -> bool:
        return bool(self.out >> pin & 1)


class Pwm:
    """One PWM instance: registers, and the pulse train a SEQSTART produces.

    ``on_start(pulses, period_s)`` is called when a sequence starts (period_s: one PWM period);
    SEQEND is raised once the last value has been applied, (CNT - 1) periods after the start
    (REFRESH 0, one period per value, [PS 6.17.2]).
    """

    def __init__(self, index: int, clock, on_start):
        self.index = index
        self.reg = {name: _PWM_RESET.get(name, 0) for name, _ in _PWM_REGS.values()}
        self.clock = clock
        self.on_start = on_start
        self.seqend_at: float | None = None
        self.running = False
        self.starts = 0
        self._where = f"PWM{index} SEQSTART[0]"
        self._pulses: dict[tuple[bytes, int], int] = {}  # (sequence bytes, COUNTERTOP): pulses

    def psel(self) -> tuple[int, int] | None:
        v = self.reg["PSEL_OUT0"]
        return None if v >> 31 else (v >> 5 & 1, v & 0x1F)

    def write(self, name: str, value: int, ram: Ram) -> None:
        self.action(name, ram)(value)

    def action(self, name: str, ram: Ram):
        """What a write to register ``name`` does, as a function of the value (a task, an
        event cleared, a checked COUNTERTOP, or the value stored)."""
        if name == "TASKS_STOP":
            return self._task_stop
        if name == "TASKS_SEQSTART0":
            start = self._start

            def seqstart0(value: int) -> None:  # a closure: ~3000 starts per session
                if value:
                    start(ram)
            return seqstart0
        if name == "TASKS_SEQSTART1":
            return self._task_seqstart1
        if name == "EVENTS_SEQEND0":
            return self._clear_seqend0
        if name.startswith("EVENTS_"):
            return partial(self._clear_event, name)
        if name == "COUNTERTOP":
            return self._set_countertop
        return partial(self.reg.__setitem__, name)

    def _task_stop(self, value: int) -> None:
        if value:
            self.running = False
            self.seqend_at = None
            self.reg["EVENTS_STOPPED"] = 1

    def _task_seqstart1(self, value: int) -> None:
        raise PeripheralError("SEQ[1] is not configured by this firmware")

    def _clear_seqend0(self, value: int) -> None:
        if value != 0:
            raise PeripheralError(f"PWM{self.index}.EVENTS_SEQEND0: software may only clear "
                                  f"an event")
        self.seqend_at = None
        self.reg["EVENTS_SEQEND0"] = 0

    def _clear_event(self, name: str, value: int) -> None:
        if value != 0:
            raise PeripheralError(f"PWM{self.index}.{name}: software may only clear an event")
        if name == "EVENTS_SEQEND0":
            self.seqend_at = None
        self.reg[name] = value

    def _set_countertop(self, value: int) -> None:
        if value < 3:
            raise PeripheralError(f"PWM{self.index}.COUNTERTOP = {value} (3 ... 32767)")
        self.reg["COUNTERTOP"] = value

    def read(self, name: str) -> int:
        return self.reader(name)()

    def reader(self, name: str):
        """What a read of register ``name`` returns, as a function of nothing."""
        if name == "EVENTS_SEQEND0":
            return self._read_seqend0
        return partial(self.reg.__getitem__, name)

    def _read_seqend0(self) -> int:
        if self.seqend_at is not None and self.clock() >= self.seqend_at - 1e-9:
            self.reg["EVENTS_SEQEND0"] = 1
        return self.reg["EVENTS_SEQEND0"]

    def _pulses_of(self, values: tuple[int, ...], top: int) -> int:
        """The pulses a sequence of ``values`` makes at COUNTERTOP ``top``; PeripheralError
        for one the model refuses."""
        # each distinct value once (a sequence holds two: the pulse and the idle value), its
        # occurrences counted in C: the same checks and count as value by value
        where = self._where
        pulses = 0
        for v in set(values):
            c = v & 0x7FFF
            if c > top:
                raise PeripheralError(f"{where}: a COMPARE above COUNTERTOP {top}")
            if 0 < c < top:
                pulses += values.count(v)
        if 0 < values[-1] & 0x7FFF < top:
            raise PeripheralError(f"{where}: the last value pulses; the PWM repeats it after "
                                  f"the sequence, the motor would never stop")
        return pulses

    def _refuse_start(self) -> None:
        """PeripheralError for the first reason the model refuses a start (if any)."""
        r = self.reg
        where = self._where
        if r["ENABLE"] != 1:
            raise PeripheralError(f"{where} with ENABLE = 0")
        if self.psel() is None:
            raise PeripheralError(f"{where} with channel 0 disconnected (PSEL.OUT[0])")
        if r["MODE"] != 0 or r["DECODER"] != 0 or r["LOOP"] != 0 or r["SEQ0_REFRESH"] != 0 \
                or r["SEQ0_ENDDELAY"] != 0 or r["SHORTS"] != 0:
            raise PeripheralError(f"{where}: the model knows Up mode, Common/RefreshCount "
                                  f"decoding, no loop, refresh, end delay or shortcuts only")
        if r["SEQ0_CNT"] < 1:
            raise PeripheralError(f"{where} with SEQ[0].CNT = 0")

    def _start(self, ram: Ram) -> None:
        r = self.reg
        cnt = r["SEQ0_CNT"]
        # every condition of ``_refuse_start`` in one test (the firmware's starts pass)
        if r["ENABLE"] != 1 or r["PSEL_OUT0"] >> 31 or r["MODE"] or r["DECODER"] or \
                r["LOOP"] or r["SEQ0_REFRESH"] or r["SEQ0_ENDDELAY"] or r["SHORTS"] or cnt < 1:
            self._refuse_start()
        raw = ram.read_bytes(r["SEQ0_PTR"], 2 * cnt)
        top = r["COUNTERTOP"]
        # the pulses of a sequence are a function of its bytes and COUNTERTOP alone: looked up
        # by both (the firmware plays a few dozen distinct sequences, thousands of times)
        pulses = self._pulses.get((raw, top))
        if pulses is None:
            pulses = self._pulses_of(struct.unpack(f"<{cnt}H", raw), top)
            if len(self._pulses) >= 4096:
                self._pulses.clear()
            self._pulses[raw, top] = pulses
        period = top * (1 << r["PRESCALER"]) / PWM_CLOCK_HZ
        self.running = True
        self.starts += 1
        self.seqend_at = self.clock() + (cnt - 1) * period
        r["EVENTS_SEQEND0"] = 0
        self.on_start(self.index, pulses, period)


class RegisterFile:
    """``machine.mem32``: routes each 32-bit access to the model that owns the address."""

    def __init__(self, clock, on_pwm_start, ram: Ram):
        self.ram = ram
        self.pwm = [Pwm(k, clock, on_pwm_start) for k in range(len(PWM_BASES))]
        self.gpio = [Gpio(b) for b in GPIO_BASES]
        self.writes = 0
        # every modelled register by its address, what ``_find`` returns for it (the firmware
        # writes ~17 registers per slot: a dict lookup instead of walking the bases)
        self._regs = {base + off: (self.pwm[k], reg) for k, base in enumerate(PWM_BASES)
                      for off, reg in _PWM_REGS.items()}
        self._regs.update({base + off: (self.gpio[k], (name, 0xFFFFFFFF))
                           for k, base in enumerate(GPIO_BASES)
                           for off, name in _GPIO_REGS.items()})
        # per address, the largest value and what a write does, and what a read returns
        # (bound once: the firmware makes ~20 accesses per slot)
        self._writers = {}
        self._readers = {}
        for address, (model, (name, largest)) in self._regs.items():
            action = model.action(name) if model.__class__ is Gpio else model.action(name, ram)
            self._writers[address] = (largest, action)
            self._readers[address] = model.reader(name) if model.__class__ is Pwm else \
                partial(model.read, name)

    def _find(self, address: int):
        if type(address) is int:  # an int subclass (bool) or another type: the checks below
            hit = self._regs.get(address)
            if hit is not None:
                return hit
        if not isinstance(address, int) or address % 4:
            raise PeripheralError(f"mem32 address {address!r} is not a word address")
        for k, base in enumerate(PWM_BASES):
            if base <= address < base + 0x1000:
                reg = _PWM_REGS.get(address - base)
                if reg is None:
                    break
                return self.pwm[k], reg
        for k, base in enumerate(GPIO_BASES):
            if base + 0x500 <= address < base + 0x800:  # OUT ... PIN_CNF [PS 6.9.2]
                name = _GPIO_REGS.get(address - base)
                if name is None:
                    break
                return self.gpio[k], (name, 0xFFFFFFFF)
        raise PeripheralError(f"mem32[{address:#010x}]: no modelled register there")

    def __setitem__(self, address: int, value: int) -> None:
        hit = self._writers.get(address) if type(address) is int else None
        if hit is None:  # an int subclass (bool) or another type: ``_find`` checks it
            self._find(address)
            hit = self._writers[int(address)]
        largest, action = hit
        if not (isinstance(value, int) and 0 <= value <= largest):
            _, (name, largest) = self._find(address)
            raise PeripheralError(f"mem32[{address:#010x}] ({name}) = {value!r}: outside "
                                  f"0 ... {largest:#x}")
        self.writes += 1
        action(value)

    def __getitem__(self, address: int) -> int:
        read = self._readers.get(address) if type(address) is int else None
        if read is None:  # an int subclass (bool) or another type: ``_find`` checks it
            model, (name, _) = self._find(address)
            return model.read(name)
        return read()
