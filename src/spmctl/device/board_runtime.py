"""Run the board firmware's own source (``spmctl/device/board/*.py``) under CPython.

The MicroPython modules are executed as they are, each emulator with its own copy, against
stand-ins for what MicroPython provides: ``micropython`` (``const``, the ``viper`` and
``native`` decorators, ``kbd_intr``), ``time`` (``ticks_us`` on the twin's MCU clock, wrapping
like MicroPython's at 2**30), ``machine.mem32`` (``nrf52_model.RegisterFile``), ``machine.I2C``
(``lsm6dso_model.I2cBus``) and ``uctypes.addressof`` (``nrf52_model.Ram``). ``BoardDevice``
plugs the result into ``spmctl.device.emulator.Emulator``: its PWM starts become the twin's
step rates, its ENABLE pin the twin's driver power, its FIFO the twin's IMU samples.
"""

from __future__ import annotations

import array
import binascii
import builtins
import math
import types
from pathlib import Path

from spmctl.device.lsm6dso_model import I2cBus, Lsm6dsoModel
from spmctl.device.nrf52_model import Ram, RegisterFile
from spmctl.errors import PeripheralError

__all__ = ["BOARD_DIR", "BOARD_MODULES", "board_files", "load_board", "native_link",
           "BoardDevice"]

BOARD_DIR = Path(__file__).with_name("board")
"""Where the firmware's MicroPython sources live (installed as package data)."""
BOARD_MODULES = ("spm_regs", "spm_board", "spm_link", "spm_imu", "spm_steps", "spm_fw",
                 "spm_app")
"""The firmware's modules in import order (``main.py`` and ``boot.py`` come on top)."""
TICKS_PERIOD = 1 << 30


def board_files() -> list[Path]:
    """Every file ``spmctl flash`` copies to the board."""
    return [BOARD_DIR / f"{m}.py" for m in BOARD_MODULES] + [BOARD_DIR / "boot.py",
                                                             BOARD_DIR / "main.py"]


def _identity(f=None, *args, **kwargs):
    return f if callable(f) else _identity


def micropython_module() -> types.ModuleType:
    m = types.ModuleType("micropython")
    m.const = lambda x: x
    m.viper = m.native = _identity
    m.kbd_intr = lambda c: None
    m.heap_lock = m.heap_unlock = lambda: 0
    return m


def _ticks_us(clock):
    """``time.ticks_us`` on ``clock()`` (device seconds)."""
    floor = math.floor
    return lambda: floor(clock() * 1e6 + 1e-6) % TICKS_PERIOD


def ticks_module(clock) -> types.ModuleType:
    """MicroPython's ticks on ``clock()`` (device seconds)."""
    t = types.ModuleType("time")
    t.ticks_us = _ticks_us(clock)
    t.ticks_add = lambda a, b: (a + b) % TICKS_PERIOD
    t.ticks_diff = lambda a, b: ((a - b + TICKS_PERIOD // 2) % TICKS_PERIOD) - TICKS_PERIOD // 2
    t.sleep_ms = lambda ms: None
    return t


def load_board(standins: dict[str, types.ModuleType], names=BOARD_MODULES[:-1],
               extra: dict[str, Path] | None = None) -> dict:
    """Execute the board modules (a fresh copy) with ``standins`` for MicroPython's modules,
    then the ``extra`` files (name -> path: e.g. MicroPython test scripts) in order; returns
    {name: module}."""
    loaded: dict[str, types.ModuleType] = {}
    real_import = builtins.__import__

    def _import(name, globals=None, locals=None, fromlist=(), level=0):
        if name in loaded:
            return loaded[name]
        if name in standins:
            return standins[name]
        if name in ("struct", "array", "gc", "sys"):
            return real_import(name, globals, locals, fromlist, level)
        raise ImportError(f"the board firmware imports {name!r}, which has no stand-in")

    env = dict(vars(builtins))
    env["__import__"] = _import
    env.update(ptr8=object, ptr16=object, ptr32=object, uint=int)
    paths = [(name, BOARD_DIR / f"{name}.py") for name in names] + list((extra or {}).items())
    for name, path in paths:
        mod = types.ModuleType(name)
        mod.__file__ = str(path)
        mod.__dict__["__builtins__"] = env
        loaded[name] = mod
        exec(_code(Path(path)), mod.__dict__)
    return loaded


_CODE: dict = {}


def _code(path: Path):
    """The compiled source of ``path``, compiled once per process (and again if it changed)."""
    st = path.stat()
    key = (str(path), st.st_mtime_ns, st.st_size)
    code = _CODE.get(key)
    if code is None:
        code = _CODE[key] = compile(path.read_text(), str(path), "exec")
    return code


_CCITT_TABLE = array.array("H", [binascii.crc_hqx(bytes([i]), 0) for i in range(256)])
"""CRC-16/CCITT-FALSE's table, from ``binascii``: the table-driven update with it is
``binascii.crc_hqx``."""


def native_link(link_module: types.ModuleType) -> None:
    """Give ``spm_link``'s viper loops (``crc16``, ``copy``) C equivalents under CPython, and
    its start-up table (``crc_table``) a copy of the one ``binascii`` gives.

    On the board viper compiles them to machine code; here they would run byte by byte as
    bytecode (~7k CRCs per session; 2048 table steps per board). The replacements compute the
    same values with ``binascii.crc_hqx`` and slice assignment, and hand every call they are
    not sure of (another table, a range outside the buffers, an overlapping move up) to the
    firmware's own loop.
    """
    crc16, copy, crc_table = link_module.crc16, link_module.copy, link_module.crc_table
    table, crc_hqx = _CCITT_TABLE.tobytes(), binascii.crc_hqx

    def crc16_c(tab, buf, start, n):
        end = start + n
        # the table's bytes compared in one go (``==`` on arrays compares value by value)
        if 0 <= start <= end <= len(buf) and type(tab) is array.array and \
                tab.tobytes() == table:
            return crc_hqx(buf[start:end], 0xFFFF)
        return crc16(tab, buf, start, n)

    def copy_c(dst, d, src, s, n):
        if type(dst) is bytearray and type(src) in (bytearray, bytes) and 0 <= n and \
                0 <= d and d + n <= len(dst) and 0 <= s and s + n <= len(src) and \
                (dst is not src or d <= s):
            dst[d:d + n] = src[s:s + n]  # n bytes for n: the buffer keeps its length
        else:
            copy(dst, d, src, s, n)

    def crc_table_c():
        return array.array("H", _CCITT_TABLE)

    crc16_c.__doc__, copy_c.__doc__ = crc16.__doc__, copy.__doc__
    crc_table_c.__doc__ = crc_table.__doc__
    link_module.crc16, link_module.copy, link_module.crc_table = crc16_c, copy_c, crc_table_c


class BoardDevice:
    """The board firmware on a twin: ``receive``, ``tick`` (one slot), ``take_output``.

    ``clock`` (set by the emulator) reads the MCU clock (s) between slots.
    """

    def __init__(self, twin):
        self.twin = twin
        self._clock = twin.mcu_time_s
        self.ram = Ram()
        self.mem = RegisterFile(twin.mcu_time_s, self._pwm_started, self.ram)
        self.imu = Lsm6dsoModel(twin.read_imu, twin.settings.imu.odr_hz)
        self.ticks = ticks_module(twin.mcu_time_s)
        mods = load_board({"micropython": micropython_module(), "time": self.ticks})
        native_link(mods["spm_link"])
        self.modules = mods
        self.board = mods["spm_board"]
        self._out = bytearray()
        self._steps = [0.0, 0.0, 0.0]  # this slot's pulses per actuator (plain floats: 3 a slot)
        self._driving = False
        # the pins as (port model, pin): the firmware's wiring constants, looked up once
        gpio, b = self.mem.gpio, self.board
        self._enable = (gpio[b.ENABLE_PIN[0]], b.ENABLE_PIN[1])
        self._dir = [(gpio[p], n) for p, n in b.DIR_PINS]
        self._step_pins = [tuple(pin) for pin in b.STEP_PINS]
        # per STEP pin, its PWM's registers and the PSEL.OUT[0] bits that connect it there
        self._psel = [(self.mem.pwm[k].reg, n | p << 5) for k, (p, n) in enumerate(b.STEP_PINS)]
        self._slot_s = b.SLOT_US * 1e-6
        self.fw = mods["spm_fw"].Firmware(self.mem, I2cBus(self.imu), self.ticks,
                                          self.ram.addressof, self._write)
        self.fw.start()

    @property
    def clock(self):
        return self._clock

    @clock.setter
    def clock(self, clock) -> None:
        # handed to the ticks and the PWMs themselves: no indirection per read (~10k a session)
        self._clock = clock
        self.ticks.ticks_us = _ticks_us(clock)
        for pwm in self.mem.pwm:
            pwm.clock = clock

    # ------------------------------------------------------------------ emulator interface
    def _write(self, view) -> None:
        self._out += bytes(view)

    def receive(self, data: bytes) -> None:
        if 0 < len(data) <= 128:  # most host writes: one frame
            self.fw.feed(data, len(data))
            self._sync_enable()
            return
        for k in range(0, len(data), 128):
            chunk = data[k:k + 128]
            self.fw.feed(chunk, len(chunk))
            self._sync_enable()

    def take_output(self) -> bytes:
        if not self._out:  # most reads between slots: nothing sent
            return b""
        out = bytes(self._out)
        self._out.clear()
        return out

    def tick(self) -> None:
        steps = self._steps
        steps[0] = steps[1] = steps[2] = 0.0
        self.fw.slot()
        self._sync_enable()
        if self.twin.motors_enabled:
            slot_s = self._slot_s
            self.twin.set_speeds([steps[0] / slot_s, steps[1] / slot_s, steps[2] / slot_s])

    # ------------------------------------------------------------------ pins -> twin
    def _sync_enable(self) -> None:
        port, pin = self._enable  # ENABLE is active low: an output driven low
        on = not port.out >> pin & 1 and bool(port.dir >> pin & 1)
        if on and not self.twin.motors_enabled:
            self.twin.enable_motors()
        elif not on and self.twin.motors_enabled:
            # a stop between slots: the steps made until now stay made
            self.twin.advance_to_device_time(self.clock())
            self.twin.disable_motors()

    def _pwm_started(self, index: int, pulses: int, period_s: float) -> None:
        if index > 2:
            return
        reg, connected = self._psel[index]
        if reg["PSEL_OUT0"] & 0x8000003F != connected:  # CONNECT, PORT, PIN: not P<step pin>
            pin = self.mem.pwm[index].psel()
            raise PeripheralError(f"PWM{index} drives P{pin} but STEP {index} is wired to "
                               f"P{self.board.STEP_PINS[index]}")
        port, dir_pin = self._dir[index]
        forward = port.out >> dir_pin & 1
        self._steps[index] = float(pulses if forward else -pulses)
