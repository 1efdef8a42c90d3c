# The board firmware's own tests, run in a real MicroPython (the emulated Cortex-M4F) against
# the fake peripherals of benchmarks/mcu/fakes.py. Prints "ok <name>" or "FAIL <name>: why"
# per check and "done" at the end; tests/device/test_board_mpy.py runs it.
import struct
import time
import fakes
import spm_fw
import spm_link

results = []


class Clock:
    def __init__(self):
        self.now = 0

    def ticks_us(self):
        return self.now

    def ticks_add(self, a, b):
        return time.ticks_add(a, b)

    def ticks_diff(self, a, b):
        return time.ticks_diff(a, b)

    def sleep_ms(self, ms):
        pass


def check(name, cond, why=''):
    print(('ok ' if cond else 'FAIL ') + name + ('' if cond else ': ' + why))


def make():
    clock = Clock()
    mem = fakes.make_mem()
    out = []
    fw = spm_fw.Firmware(mem, fakes.I2C(), clock, lambda b: 0x20001000,
                         lambda v: out.append(bytes(v)))
    fw.start()
    return fw, mem, clock, out


def send(fw, seq, payload, corrupt=False):
    f = fakes.frame(fw.link.table, seq, payload)
    if corrupt:
        f[2] ^= 0x40
    fw.feed(f, len(f))


def slot(fw, mem, clock):
    clock.now += 20000
    fw.slot()
    return fakes.play(mem)


def reports(out):
    return [f for f in out if len(f) > 7 and f[2] == 0x83]


def main():
    fw, mem, clock, out = make()
    check('crc16 ccitt-false', spm_link.crc16(fw.link.table, b'123456789', 0, 9) == 0x29B1)
    send(fw, 0, struct.pack('<BH', 1, 0))
    text = b''.join(f[7:-3] for f in out if f[2] == 0x81)
    check('identify', text.startswith(b'{"firmware":"spmfw"') and b'"slot_us":20000' in text,
          repr(text[:40]))
    send(fw, 1, bytes([3]))
    check('enable', fw.enabled and mem[0x50000300 + 0x50C] == 1 << 2)
    slot(fw, mem, clock)
    check('enabled, nothing queued yet: holds', fw.enabled and fw.fault == 0)
    for k, n in enumerate((10, -7, 100)):
        send(fw, 2 + k, struct.pack('<BIhhh', 6, fw.slot_no + 1 + k, n, 0, -n))
    check('three queued', fw.queued == 3)
    started = slot(fw, mem, clock)
    check('slot 1 steps', fw.counts == [10, 0, -10] and started == 2, repr(fw.counts))
    check('PWM0 sequence of 10 pulses + idle', mem[0x4001C524] == 11 and
          mem[0x4001C508] == 32000, '%d %d' % (mem[0x4001C524], mem[0x4001C508]))
    check('direction', mem[0x50000000 + 0x508] & (1 << 23) != 0)
    slot(fw, mem, clock)
    slot(fw, mem, clock)
    check('all executed', fw.counts == [103, 0, -103], repr(fw.counts))
    slot(fw, mem, clock)
    check('dry queue stops and disables', not fw.enabled and fw.fault == 1 and
          mem[0x50000300 + 0x508] == 1 << 2)
    r = reports(out)[-1]
    check('report says dry', r[2 + 22] == 1 and r[2 + 21] & 4 == 4)
    # a bad frame: refused, answered, never acted on
    send(fw, 5, bytes([3]), corrupt=True)
    check('corrupted frame ignored', not fw.enabled and fw.link.bad_frames == 1)
    check('corrupted frame answered', len(out[-1]) == 5 and out[-1][1] == 0x10 | 5)
    send(fw, 9, bytes([3]))
    check('out-of-order frame ignored', not fw.enabled and fw.link.out_of_order == 1)
    send(fw, 5, bytes([3]))
    check('in-order frame accepted after resync', fw.enabled and fw.fault == 0)
    send(fw, 6, struct.pack('<BIhhh', 6, fw.slot_no + 1, 101, 0, 0))
    check('too many steps refused, motors off', not fw.enabled and fw.fault == 3 and
          out[-1][2] == 0x84 and out[-1][3] == 2)
    send(fw, 7, bytes([3]))
    send(fw, 8, struct.pack('<BIhhh', 6, fw.slot_no + 5, 1, 1, 1))
    send(fw, 9, struct.pack('<BIhhh', 6, fw.slot_no + 7, 1, 1, 1))
    check('slot out of sequence refused', not fw.enabled and fw.fault == 3 and
          out[-1][3] == 1)
    send(fw, 10, bytes([3]))
    for k in range(10):
        slot(fw, mem, clock)
    check('host silence of 10 slots tolerated', fw.enabled)
    slot(fw, mem, clock)
    check('host silence stops', not fw.enabled and fw.fault == 2, 'fault %d' % fw.fault)
    send(fw, 11, bytes([3]))
    send(fw, 12, bytes([5]))
    check('estop at once', not fw.enabled and fw.fault == 5 and fw.queued == 0)
    send(fw, 13, bytes([0x42]))
    check('unknown message answered', out[-1][2] == 0x85 and out[-1][3] == 1)
    send(fw, 14, struct.pack('<BI', 2, 77))
    check('clock reply', out[-1][2] == 0x82 and struct.unpack('<II', out[-1][3:11]) ==
          (77, clock.now))
    # every report is kept for RESEND: the same bytes again, or GONE once overwritten
    first = reports(out)[0]
    newest = reports(out)[-1]
    s_new = struct.unpack_from('<I', newest, 3)[0]
    send(fw, 15, struct.pack('<BI', 8, s_new))
    check('resend the newest report', out[-1][2:-3] == newest[2:-3] and out[-1][1] == 0x10 | 0,
          repr(out[-1][:8]))
    send(fw, 0, struct.pack('<BI', 8, s_new - 15))
    check('resend a report 15 slots old', out[-1][2] == 0x83 and
          struct.unpack_from('<I', out[-1], 3)[0] == s_new - 15)
    send(fw, 1, struct.pack('<BI', 8, s_new - 16))
    check('a report 16 slots old is gone', out[-1][2] == 0x86 and
          struct.unpack_from('<II', out[-1], 3) == (s_new - 16, s_new), repr(out[-1]))
    send(fw, 2, struct.pack('<BI', 8, s_new + 1))
    check('a report not made yet is gone', out[-1][2] == 0x86)
    send(fw, 3, struct.pack('<BIB', 8, s_new, 0))
    check('resend of the wrong length refused', out[-1][2] == 0x85 and out[-1][3] == 2)
    check('first report was a report', first[2] == 0x83)
    print('done')


main()
