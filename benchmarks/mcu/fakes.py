# Fake peripherals for running the board firmware in a real MicroPython without the nRF52840:
# a register file (a dict) whose started sequences ``play`` between slots, and an LSM6DSO on a
# fake I2C bus whose FIFO gains one gyro + one accelerometer word per 1/208 s the caller
# ``advance``s. The clock is MicroPython's own ``time``. Runs on the emulated Cortex-M4F.
import micropython


SEQSTART_TO_SEQEND = ((0x4001C008, 0x4001C110), (0x40021008, 0x40021110),
                      (0x40022008, 0x40022110))


def make_mem():
    """mem32 stand-in: a plain dict (its item store is C code, like machine.mem32's) holding
    every register the firmware touches, so no store in the loop inserts a key."""
    regs = {}
    for base in (0x4001C000, 0x40021000, 0x40022000):
        for off in (0x004, 0x008, 0x104, 0x110, 0x200, 0x500, 0x504, 0x508, 0x50C, 0x510,
                    0x514, 0x520, 0x524, 0x528, 0x52C, 0x560, 0x564, 0x568, 0x56C):
            regs[base + off] = 0
    for base in (0x50000000, 0x50000300):
        for off in (0x504, 0x508, 0x50C, 0x514, 0x518, 0x51C):
            regs[base + off] = 0
    return regs


def play(regs):
    """What the PWMs do between two slots: a started sequence plays out (SEQEND); returns
    the number of sequences that were started."""
    n = 0
    for start, end in SEQSTART_TO_SEQEND:
        if regs[start]:
            regs[start] = 0
            regs[end] = 1
            n += 1
    return n


class I2C:
    """LSM6DSO: WHO_AM_I, and a FIFO that fills at 208 Hz of the time ``advance`` adds."""

    def __init__(self):
        self.words = 0
        self.us = 0

    def advance(self, us):
        self.us += us
        new = self.us * 208 // 1000000
        if new:
            self.us -= new * 1000000 // 208
            self.words += 2 * new

    def writeto_mem(self, addr, reg, buf):
        pass

    def readfrom_mem_into(self, addr, reg, buf):
        if reg == 0x0F:
            buf[0] = 0x6C
        elif reg == 0x12:
            buf[0] = 0x44
        elif reg == 0x3A:
            buf[0] = self.words & 0xFF
            buf[1] = (self.words >> 8) & 3
        elif reg == 0x78:
            n = len(buf) // 7
            fill_words(buf, n)
            self.words -= n


@micropython.viper
def fill_words(buf: ptr8, n: int):
    i = 0
    while i < n:
        b = 7 * i
        buf[b] = 0x08 if i & 1 == 0 else 0x10
        buf[b + 1] = 1
        buf[b + 2] = 0
        buf[b + 3] = 2
        buf[b + 4] = 0
        buf[b + 5] = 3
        buf[b + 6] = 0
        i += 1


class Sink:
    """The host side of the link: counts bytes the firmware wrote."""

    def __init__(self):
        self.bytes = 0
        self.frames = 0

    def write(self, view):
        self.bytes += len(view)
        self.frames += 1


def crc(table, buf, n):
    c = 0xFFFF
    for i in range(n):
        c = ((c << 8) & 0xFF00) ^ table[((c >> 8) ^ buf[i]) & 0xFF]
    return c


def frame(table, seq, payload):
    """A host frame (allocates: for building test input only)."""
    head = bytearray([len(payload) + 5, 0x10 | (seq & 15)]) + payload
    c = crc(table, head, len(head))
    return head + bytearray([c >> 8, c & 0xFF, 0x7E])
