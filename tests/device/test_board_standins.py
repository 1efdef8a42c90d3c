"""The machine stand-ins against the nRF52840 PS and the LSM6DSO datasheet, and the firmware's
step engine checked through them: exact counts, evenly spread, direction, no pulse after."""

from __future__ import annotations

import array
import math

import numpy as np
import pytest

from spmctl.device.board_runtime import load_board, micropython_module, ticks_module
from spmctl.device.lsm6dso_model import I2cBus, Lsm6dsoModel, decode_fifo_words
from spmctl.device.nrf52_model import PWM_BASES, Ram, RegisterFile
from spmctl.errors import PeripheralError
from spmctl.hardware import ImuSamples


class _Clock:
    t = 0.0

    def __call__(self):
        return self.t


def _mem():
    clock, starts = _Clock(), []
    ram = Ram()
    mem = RegisterFile(clock, lambda k, n, period: starts.append((k, n, period)), ram)
    return mem, ram, clock, starts


def _configure(mem, base, pin=11, port=1):
    mem[base + 0x500] = 1
    mem[base + 0x560] = pin | port << 5


def test_pwm_sequence_gives_its_pulses_and_seqend_after_the_last_value():
    mem, ram, clock, starts = _mem()
    b = PWM_BASES[1]
    _configure(mem, b)
    seq = array.array("H", [0x8000 | 32] * 7 + [0x8000])
    mem[b + 0x508] = 4000          # COUNTERTOP: 250 us at DIV_1
    mem[b + 0x50C] = 0
    mem[b + 0x520] = ram.addressof(seq)
    mem[b + 0x524] = len(seq)
    mem[b + 0x008] = 1             # TASKS_SEQSTART[0]
    assert starts == [(1, 7, pytest.approx(250e-6))]
    assert mem[b + 0x110] == 0
    clock.t = 7 * 250e-6 - 1e-6
    assert mem[b + 0x110] == 0
    clock.t = 7 * 250e-6
    assert mem[b + 0x110] == 1     # EVENTS_SEQEND[0]


@pytest.mark.parametrize("what, action", [
    ("disabled", lambda m, b, r, s: m.__setitem__(b + 0x500, 0)),
    ("pulsing tail", lambda m, b, r, s: m.__setitem__(b + 0x520, r.addressof(s[0]))),
    ("pointer outside RAM", lambda m, b, r, s: m.__setitem__(b + 0x520, 0x1000)),
    ("past the buffer", lambda m, b, r, s: m.__setitem__(b + 0x524, 99)),
    ("pin disconnected", lambda m, b, r, s: m.__setitem__(b + 0x560, 0x80000000)),
    ("compare above top", lambda m, b, r, s: m.__setitem__(b + 0x508, 16)),
])
def test_pwm_refuses_what_the_spec_forbids(what, action):
    mem, ram, clock, starts = _mem()
    b = PWM_BASES[0]
    _configure(mem, b)
    pulses = array.array("H", [0x8000 | 32] * 4)
    good = array.array("H", [0x8000 | 32] * 3 + [0x8000])
    mem[b + 0x508] = 100
    mem[b + 0x520] = ram.addressof(good)
    mem[b + 0x524] = 4
    action(mem, b, ram, (pulses, good))
    with pytest.raises(PeripheralError):
        mem[b + 0x008] = 1
    assert starts == []


def test_register_file_refuses_unknown_addresses_bad_values_and_set_events():
    mem, *_ = _mem()
    with pytest.raises(PeripheralError):
        mem[0x40000000] = 1
    with pytest.raises(PeripheralError):
        mem[PWM_BASES[0] + 0x508] = 40000     # COUNTERTOP is 15 bits
    with pytest.raises(PeripheralError):
        mem[PWM_BASES[0] + 0x50C] = 8         # PRESCALER 0 ... 7
    with pytest.raises(PeripheralError):
        mem[PWM_BASES[0] + 0x110] = 1         # software only clears events
    with pytest.raises(PeripheralError):
        mem[PWM_BASES[0] + 0x509] = 1         # not a word address


def test_gpio_outset_outclr_dirset():
    mem, *_ = _mem()
    mem[0x50000300 + 0x518] = 1 << 2
    mem[0x50000300 + 0x508] = (1 << 2) | (1 << 5)
    mem[0x50000300 + 0x50C] = 1 << 5
    g = mem.gpio[1]
    assert g.level(2) and not g.level(5) and g.dir == 1 << 2
    assert mem[0x50000300 + 0x504] == 1 << 2


def _engine():
    mem, ram, clock, starts = _mem()
    mods = load_board({"micropython": micropython_module(), "time": ticks_module(clock)},
                      names=("spm_regs", "spm_board", "spm_steps"))
    eng = mods["spm_steps"].StepEngine(mem, ram.addressof)
    eng.setup()
    return eng, mem, clock, starts, mods["spm_board"]


def test_step_engine_gives_exactly_n_pulses_evenly_spread_within_the_slot():
    eng, mem, clock, starts, board = _engine()
    slot = board.SLOT_US * 1e-6
    for n in range(-board.MAX_STEPS_PER_SLOT, board.MAX_STEPS_PER_SLOT + 1):
        del starts[:]
        eng.start(0, n, 0)
        if n == 0:
            assert starts == []
            continue
        (k, pulses, period), = starts
        assert k == 0 and pulses == abs(n)
        # evenly spread: the n periods fill the slot to within one PWM tick per step
        assert slot - abs(n) * 1e-6 <= pulses * period <= slot
        port, pin = board.DIR_PINS[0]
        assert mem.gpio[port].level(pin) == (n > 0)
        clock.t += slot
        assert not eng.overrun()


def test_step_engine_overrun_and_disable_counts_only_the_pulses_made():
    eng, mem, clock, starts, board = _engine()
    eng.start(2, 5, 0)
    assert eng.overrun()            # the next slot came before SEQEND
    eng.start(1, -10, 0)            # 2 ms periods: pulses at 0, 2, 4, 6 ms before a stop at 7
    counts = [0, -10, 5]
    ticks = ticks_module(clock)
    eng.disable(7000, ticks.ticks_diff, counts)
    assert counts == [0, -4, 2]     # motor 2: 4 ms periods, pulses at 0 and 4 ms
    port, pin = board.ENABLE_PIN
    assert mem.gpio[port].level(pin)  # ENABLE high: drivers off (active low)
    assert not mem.pwm[2].running


def _imu(odr=208.0):
    queue = []

    def source():
        out = ImuSamples.concatenate(queue)
        queue.clear()
        return out
    dev = Lsm6dsoModel(source, odr)
    return dev, I2cBus(dev), queue


def _setup_imu(bus, odr_code=5, fs_xl=2, fs_g=1):
    bus.writeto_mem(0x6A, 0x12, b"\x44")
    bus.writeto_mem(0x6A, 0x10, bytes([odr_code << 4 | fs_xl << 2]))
    bus.writeto_mem(0x6A, 0x11, bytes([odr_code << 4 | fs_g << 2]))
    bus.writeto_mem(0x6A, 0x09, bytes([odr_code << 4 | odr_code]))
    bus.writeto_mem(0x6A, 0x0A, b"\x06")


def test_lsm6dso_fifo_words_scaled_by_the_datasheet_sensitivity():
    dev, bus, queue = _imu()
    buf = bytearray(1)
    bus.readfrom_mem_into(0x6A, 0x0F, buf)
    assert buf[0] == 0x6C
    _setup_imu(bus)
    gyro = np.array([[math.radians(1.0), -math.radians(100.0), 0.0]])
    accel = np.array([[0.0, 9.80665, -2 * 9.80665]])
    queue.append(ImuSamples(np.array([0.01]), gyro, accel, np.array([0.01])))
    st = bytearray(2)
    bus.readfrom_mem_into(0x6A, 0x3A, st)
    assert st[0] == 2 and st[1] & 0x40 == 0
    raw = bytearray(14)
    bus.readfrom_mem_into(0x6A, 0x78, raw)
    (tg, cg, g), (ta, ca, a) = decode_fifo_words(bytes(raw))
    assert (tg, ta) == (1, 2) and cg == ca
    assert g == (round(1 / 0.0175), round(-100 / 0.0175), 0)          # 17.5 mdps/LSB
    assert a == (0, round(1 / 0.122e-3), round(-2 / 0.122e-3))       # 0.122 mg/LSB
    assert all(bin(b).count("1") % 2 == 0 for b in raw[::7])           # parity bit


def test_lsm6dso_refuses_other_rates_bad_bursts_and_reports_overrun():
    dev, bus, queue = _imu()
    _setup_imu(bus, odr_code=6)  # 416 Hz: the twin makes 208
    queue.append(ImuSamples(np.zeros(1), np.zeros((1, 3)), np.zeros((1, 3)), np.zeros(1)))
    with pytest.raises(PeripheralError):
        bus.readfrom_mem_into(0x6A, 0x3A, bytearray(2))
    dev, bus, queue = _imu()
    _setup_imu(bus)
    n = 300
    queue.append(ImuSamples(np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n)))
    st = bytearray(2)
    bus.readfrom_mem_into(0x6A, 0x3A, st)
    assert st[1] & 0x40 and (st[0] | (st[1] & 3) << 8) == 512
    with pytest.raises(PeripheralError):
        bus.readfrom_mem_into(0x6A, 0x78, bytearray(10))   # not whole words
    with pytest.raises(OSError):
        bus.readfrom_mem_into(0x6B, 0x0F, bytearray(1))    # nobody at 0x6B
    with pytest.raises(PeripheralError):
        bus.writeto_mem(0x6A, 0x0F, b"\x00")                # read-only


def test_native_link_gives_the_firmwares_crc16_and_copy():
    """The C equivalents of spm_link's viper loops against the loops themselves: the same CRC
    over any range, the same copy (moves down inside one buffer too), the loop's own
    IndexError outside the buffers, and a table that is not CCITT's left to the loop."""
    from spmctl.device.board_runtime import native_link

    own = load_board({"micropython": micropython_module(), "time": ticks_module(lambda: 0.0)},
                     names=("spm_link",))["spm_link"]
    fast = load_board({"micropython": micropython_module(), "time": ticks_module(lambda: 0.0)},
                      names=("spm_link",))["spm_link"]
    native_link(fast)
    assert fast.crc16 is not own.crc16
    rng = np.random.default_rng(1)
    table = own.crc_table()
    for _ in range(200):
        buf = bytearray(rng.integers(0, 256, int(rng.integers(0, 40))).tolist())
        start = int(rng.integers(0, len(buf) + 1))
        n = int(rng.integers(0, len(buf) - start + 1))
        assert fast.crc16(table, buf, start, n) == own.crc16(table, buf, start, n)
        src = bytes(rng.integers(0, 256, 30).tolist())
        d, s, n = (int(v) for v in rng.integers(0, 12, 3))
        a, b = bytearray(buf), bytearray(buf)
        try:
            own.copy(a, d, src, s, n)
        except IndexError:
            with pytest.raises(IndexError):
                fast.copy(b, d, src, s, n)
        else:
            fast.copy(b, d, src, s, n)
        assert a == b
        a, b = bytearray(src), bytearray(src)
        own.copy(a, d, a, s, n)   # inside one buffer, either way (up: the loop's smear)
        fast.copy(b, d, b, s, n)
        assert a == b
    other = array.array("H", table)
    other[1] ^= 1
    assert fast.crc16(other, b"\x01\x02", 0, 2) == own.crc16(other, b"\x01\x02", 0, 2)
    with pytest.raises(IndexError):
        fast.crc16(table, b"\x01\x02", 1, 5)


def test_lsm6dso_words_round_half_even_and_clip_to_int16_in_every_batch():
    """Each batch's words against numpy's rounding (ties to even) and int16 clipping of the
    readings over the sensitivity, the TAG_CNT running on across batches: in-range batches,
    ones with a reading beyond int16 and ones with NaN or an infinity (numpy's cast of those)."""
    _, bus, queue = _imu()
    _setup_imu(bus)
    g_lsb, a_lsb = math.radians(17.5e-3), 0.122e-3 * 9.80665
    rng = np.random.default_rng(7)
    cnt = None
    for batch in range(40):
        n = int(rng.integers(1, 6))
        gyro = rng.normal(0.0, 0.2, (n, 3))
        accel = rng.normal(0.0, 5.0, (n, 3))
        gyro[0, 0] = g_lsb * (int(rng.integers(-50, 50)) + 0.5)   # an exact tie
        if batch % 4 == 1:
            accel[-1, 1] = 1e3            # beyond ±4 g: clipped
            gyro[0, 2] = -1e3
        if batch % 4 == 2:
            gyro[-1, 0] = np.nan
            accel[0, 2] = np.inf
        queue.append(ImuSamples(np.zeros(n), gyro, accel, np.zeros(n)))
        st = bytearray(2)
        with np.errstate(invalid="ignore"):
            bus.readfrom_mem_into(0x6A, 0x3A, st)
            want_g = np.clip(np.rint(gyro / g_lsb), -32768, 32767).astype("<i2").tolist()
            want_a = np.clip(np.rint(accel / a_lsb), -32768, 32767).astype("<i2").tolist()
        assert st[0] == 2 * n
        raw = bytearray(14 * n)
        bus.readfrom_mem_into(0x6A, 0x78, raw)
        words = decode_fifo_words(bytes(raw))
        assert [w[2] for w in words[0::2]] == [tuple(v) for v in want_g]
        assert [w[2] for w in words[1::2]] == [tuple(v) for v in want_a]
        tags = [(w[0], w[1]) for w in words]
        first = tags[0][1] if cnt is None else cnt
        assert tags == [(s, (first + k) & 3) for k in range(n) for s in (1, 2)]
        cnt = (first + n) & 3


def test_native_link_table_is_the_firmwares():
    """The start-up CRC table ``native_link`` gives: the firmware's own, value for value, as an
    array of the same type, a fresh one per call."""
    from spmctl.device.board_runtime import native_link

    own = load_board({"micropython": micropython_module(), "time": ticks_module(lambda: 0.0)},
                     names=("spm_link",))["spm_link"]
    fast = load_board({"micropython": micropython_module(), "time": ticks_module(lambda: 0.0)},
                      names=("spm_link",))["spm_link"]
    native_link(fast)
    want, got = own.crc_table(), fast.crc_table()
    assert got.typecode == want.typecode and got == want
    assert fast.crc_table() is not got


def test_step_engine_registers_hold_each_counts_prescaler_in_any_order():
    """Step counts in random order (idle slots and re-setups between): after every start the
    PWM's PRESCALER is the smallest that fits the slot's period in COUNTERTOP's 15 bits, and
    the sequence gives the slot's pulses, whichever registers the engine rewrote."""
    eng, mem, clock, starts, board = _engine()
    ticks_per_slot = 16 * board.SLOT_US
    rng = np.random.default_rng(3)
    for j in range(400):
        k = int(rng.integers(0, 3))
        n = int(rng.integers(-board.MAX_STEPS_PER_SLOT, board.MAX_STEPS_PER_SLOT + 1))
        if j % 97 == 96:
            eng.setup()
        del starts[:]
        eng.start(k, n, 0)
        clock.t += board.SLOT_US * 1e-6
        if n == 0:
            assert starts == []
            continue
        p = next(p for p in range(8) if (ticks_per_slot >> p) // abs(n) <= 32767)
        reg = mem.pwm[k].reg
        assert reg["PRESCALER"] == p
        assert reg["COUNTERTOP"] == (ticks_per_slot >> p) // abs(n)
        assert starts == [(k, abs(n), pytest.approx(reg["COUNTERTOP"] * 2 ** p / 16e6))]
