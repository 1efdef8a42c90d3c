# The framed link (modelled on Klipper's): every frame is
#   LEN  SEQ  PAYLOAD...  CRC_HI  CRC_LO  SYNC
# LEN counts the whole frame (5 ... 255 bytes), SEQ is 0x10 | (sequence & 0x0F), the CRC is
# CRC-16/CCITT-FALSE (polynomial 0x1021, initial 0xFFFF) over LEN, SEQ and the payload, SYNC is
# 0x7E. Host frames carry the host's sequence number; the firmware accepts only the next one it
# expects, and every frame it sends carries, in SEQ, the next host sequence number it expects:
# that is the acknowledgement (at the latest with the next slot's report, 20 ms on). A bad or out-of-order frame is dropped and answered with an ack
# frame (empty payload) that repeats the expected number, so the host retransmits from there.
# After a bad frame the receiver drops bytes up to and including the next SYNC (resync).
import micropython
from micropython import const

SYNC = const(0x7E)
MIN_FRAME = const(5)
MAX_FRAME = const(255)
SEQ_MARK = const(0x10)
RX_BYTES = const(512)


def crc_table():
    """The 256-entry table of CRC-16/CCITT-FALSE (built once, at start-up)."""
    import array
    t = array.array('H', bytes(512))
    for i in range(256):
        c = i << 8
        for _ in range(8):
            c = ((c << 1) ^ 0x1021) if c & 0x8000 else (c << 1)
        t[i] = c & 0xFFFF
    return t


@micropython.viper
def crc16(table: ptr16, buf: ptr8, start: int, n: int) -> int:
    crc = 0xFFFF
    i = start
    end = start + n
    while i < end:
        crc = ((crc << 8) & 0xFF00) ^ table[((crc >> 8) ^ buf[i]) & 0xFF]
        i += 1
    return crc


@micropython.viper
def copy(dst: ptr8, d: int, src: ptr8, s: int, n: int):
    """dst[d:d + n] = src[s:s + n], front to back (safe for a move down inside one buffer)."""
    i = 0
    while i < n:
        dst[d + i] = src[s + i]
        i += 1


class Link:
    """Frame receiver and sender. ``handler(buf, start, n)`` gets each accepted payload;
    ``write(memoryview)`` sends bytes. Buffers are allocated here, once."""

    def __init__(self, handler, write):
        self.handler = handler
        self.write = write
        self.table = crc_table()
        self.rx = bytearray(RX_BYTES)
        self.rxn = 0
        self.expect = 0          # next host sequence number
        self.syncing = False     # dropping bytes until a SYNC after an error
        self.bad_frames = 0
        self.out_of_order = 0
        self.valid_frames = 0
        self.tx = bytearray(MAX_FRAME)
        self.txv = [memoryview(self.tx)[:k] for k in range(MAX_FRAME + 1)]
        self.ack = bytearray(MIN_FRAME)
        self.ackv = memoryview(self.ack)

    def feed(self, data, n):
        """Take ``n`` received bytes from ``data`` and handle every complete frame."""
        room = RX_BYTES - self.rxn
        if n > room:  # the host overran us: keep what fits, the CRC check drops the rest
            n = room
        copy(self.rx, self.rxn, data, 0, n)
        self.rxn += n
        self.parse()

    @micropython.native
    def parse(self):
        rx = self.rx
        i = 0
        n = self.rxn
        while i < n:
            if self.syncing:
                if rx[i] == SYNC:
                    self.syncing = False
                i += 1
                continue
            if n - i < MIN_FRAME:
                break
            ln = rx[i]
            if ln < MIN_FRAME:
                self.reject()
                continue
            if n - i < ln:
                break
            end = i + ln
            crc = (rx[end - 3] << 8) | rx[end - 2]
            if rx[end - 1] != SYNC or (rx[i + 1] & 0xF0) != SEQ_MARK or \
                    crc16(self.table, rx, i, ln - 3) != crc:
                self.reject()
                continue
            seq = rx[i + 1] & 0x0F
            if seq != self.expect:
                self.out_of_order += 1
                self.send_ack()
            else:  # accepted: the next frame sent (a reply, or this slot's report) acks it
                self.expect = (self.expect + 1) & 0x0F
                self.valid_frames += 1
                if ln > MIN_FRAME:
                    self.handler(rx, i + 2, ln - MIN_FRAME)
            i = end
        if i:
            if i < n:  # a partial frame waits: moved to the front (usually all was taken)
                copy(rx, 0, rx, i, n - i)
            self.rxn = n - i

    def reject(self):
        self.bad_frames += 1
        self.syncing = True
        self.send_ack()

    def send_ack(self):
        a = self.ack
        a[0] = MIN_FRAME
        a[1] = SEQ_MARK | self.expect
        crc = crc16(self.table, a, 0, 2)
        a[2] = crc >> 8
        a[3] = crc & 0xFF
        a[4] = SYNC
        self.write(self.ackv)

    @micropython.native
    def send(self, n):
        """Send the ``n``-byte payload already packed at ``self.tx[2:]``."""
        t = self.tx
        ln = n + MIN_FRAME
        t[0] = ln
        t[1] = SEQ_MARK | self.expect
        crc = crc16(self.table, t, 0, n + 2)
        t[n + 2] = crc >> 8
        t[n + 3] = crc & 0xFF
        t[n + 4] = SYNC
        self.write(self.txv[ln])
