# The firmware: a queue of step slots executed on the MCU clock, the IMU FIFO read once per
# slot, the framed link, and the safety rules. It computes nothing about the platform: the host
# sends, per 20 ms slot, an exact signed step count for each motor, at least three slots ahead.
#
# Messages (payload byte 0 is the message id; integers little-endian):
#   host -> MCU                              MCU -> host
#   0x01 IDENTIFY  offset:u16                0x81 IDENTITY  offset:u16 total:u16 text...
#   0x02 CLOCK     tag:u32                   0x82 CLOCK     tag:u32 ticks_us:u32
#   0x03 ENABLE    (clears a latched fault)  0x83 REPORT    (one per slot, layout below)
#   0x04 DISABLE                             0x84 REFUSED   reason:u8 slot:u32
#   0x05 ESTOP     (disable, fault latched)  0x85 ERROR     code:u8 msg_id:u8
#   0x06 SLOT      slot:u32 n0 n1 n2:i16
#   0x07 PING                                0x86 GONE      slot:u32 newest:u32
#   0x08 RESEND    slot:u32
# REPORT: id:u8 slot:u32 t_us:u32 count0..2:i32 flags:u8 fault:u8 queued:u8 words:u16
#         nwords:u8, then nwords raw LSM6DSO FIFO words (tag byte + X, Y, Z int16 LE).
# Board frames are not retransmitted on their own; instead the last KEEP_REPORTS reports are
# kept (pre-allocated copies) and RESEND(slot) sends that slot's report again, byte for byte,
# or GONE(slot, newest report's slot) when it is no longer kept (or was never made).
# ENABLE, DISABLE and ESTOP act on reception. A slot is refused (the motors stop and are
# disabled) when its number is not the next one, it asks more than MAX_STEPS_PER_SLOT, or the
# queue is full. A dry queue once slots have come (ENABLE holds until the first), host silence
# for SILENCE_SLOTS slots, a sequence that overran its slot or a slot found late stop the
# motors and disable them too.
import struct
import micropython
from micropython import const
import spm_board as B
import spm_link
import spm_imu
import spm_steps

VERSION = '0.2.0'
M_IDENTIFY = const(0x01)
M_CLOCK = const(0x02)
M_ENABLE = const(0x03)
M_DISABLE = const(0x04)
M_ESTOP = const(0x05)
M_SLOT = const(0x06)
M_PING = const(0x07)
M_RESEND = const(0x08)
R_IDENTITY = const(0x81)
R_CLOCK = const(0x82)
R_REPORT = const(0x83)
R_REFUSED = const(0x84)
R_ERROR = const(0x85)
R_GONE = const(0x86)
F_NONE = const(0)
F_DRY = const(1)
F_SILENCE = const(2)
F_REFUSED = const(3)
F_OVERRUN = const(4)
F_ESTOP = const(5)
F_LATE = const(6)
REFUSE_SEQUENCE = const(1)
REFUSE_STEPS = const(2)
REFUSE_FULL = const(3)
REFUSE_DISABLED = const(4)
ERR_UNKNOWN = const(1)
ERR_LENGTH = const(2)
FLAG_ENABLED = const(1)
FLAG_STEPPED = const(2)
FLAG_DRY = const(4)
FLAG_IMU_OVERRUN = const(8)
FLAG_LINK_ERRORS = const(16)
REPORT_HEAD = const(27)
REPORT_FMT = '<BIIiiiBBBHB'
_Q = const(16)  # = spm_board.QUEUE_SLOTS
_KEEP = const(16)  # = spm_board.KEEP_REPORTS (a power of two)
_IDENT_CHUNK = const(160)


def identity_text(ticks_period):
    return ('{"firmware":"spmfw","version":"%s","slot_us":%d,"steps_per_rev":%d,'
            '"microsteps":%d,"pulley_ratio":%s,"max_step_rate":%d,"max_steps_per_slot":%d,'
            '"queue_slots":%d,"silence_slots":%d,"imu":"LSM6DSO","imu_odr_hz":%d,'
            '"accel_ug_per_lsb":%d,"gyro_udps_per_lsb":%d,"tag_gyro":%d,"tag_accel":%d,'
            '"max_words":%d,"report_keep":%d,"ticks_period":%d}') % (
        VERSION, B.SLOT_US, B.STEPS_PER_REV, B.MICROSTEPS, B.PULLEY_RATIO, B.MAX_STEP_RATE,
        B.MAX_STEPS_PER_SLOT, B.QUEUE_SLOTS, B.SILENCE_SLOTS, spm_imu.R.IMU_ODR_HZ,
        spm_imu.R.ACCEL_UG_PER_LSB, spm_imu.R.GYRO_UDPS_PER_LSB, spm_imu.R.TAG_GYRO,
        spm_imu.R.TAG_ACCEL, spm_imu.MAX_WORDS, B.KEEP_REPORTS, ticks_period)


def _i16(buf, j):
    v = buf[j] | (buf[j + 1] << 8)
    return v - 65536 if v & 0x8000 else v


class Firmware:
    """``mem``: machine.mem32; ``i2c``: machine.I2C; ``clock``: the time module (ticks);
    ``addressof``: uctypes.addressof; ``write(memoryview)``: bytes to the host."""

    def __init__(self, mem, i2c, clock, addressof, write):
        self.clock = clock
        self.link = spm_link.Link(self.on_frame, write)
        # feed(data, n): received bytes to the link (its own method: no call layer per byte)
        self.feed = self.link.feed
        self.engine = spm_steps.StepEngine(mem, addressof)
        self.imu = spm_imu.Lsm6dso(i2c)
        self.ident = identity_text(clock.ticks_add(0, -1) + 1).encode()
        self.q_slot = [0] * _Q
        self.q_steps = [0] * (3 * _Q)
        self.head = 0
        self.queued = 0
        self.last_queued = 0
        self.slot_no = 0
        self.enabled = False
        self.armed = False       # a slot was queued since ENABLE: from then on a dry queue stops
        self.fault = F_NONE
        self.counts = [0, 0, 0]
        self.words = 0
        self.bad_seen = 0
        self.imu_ok = False
        self.last_rx = clock.ticks_us()
        self.silence_us = B.SILENCE_SLOTS * B.SLOT_US
        tx = memoryview(self.link.tx)
        at = 2 + REPORT_HEAD
        self.word_views = [tx[at:at + 7 * n] for n in range(spm_imu.MAX_WORDS + 1)]
        # the last _KEEP reports' payloads, by slot number modulo _KEEP, for RESEND
        self.kept = [bytearray(REPORT_HEAD + 7 * spm_imu.MAX_WORDS) for _ in range(_KEEP)]
        self.kept_slot = [-1] * _KEEP
        self.kept_n = [0] * _KEEP

    def start(self):
        """Set the peripherals up (motors disabled)."""
        self.engine.setup()
        self.imu_ok = self.imu.setup(self.clock.sleep_ms)
        return self.imu_ok

    # ------------------------------------------------------------------ link input
    @micropython.native
    def on_frame(self, buf, i, n):
        self.last_rx = self.clock.ticks_us()
        mid = buf[i]
        if mid == M_SLOT and n == 11:
            s = buf[i + 1] | (buf[i + 2] << 8) | (buf[i + 3] << 16) | (buf[i + 4] << 24)
            self.take_slot(s, _i16(buf, i + 5), _i16(buf, i + 7), _i16(buf, i + 9))
        elif mid == M_CLOCK and n == 5:
            self._clock_reply(buf, i)
        elif mid == M_PING and n == 1:
            pass
        elif mid == M_RESEND and n == 5:
            self._resend(buf[i + 1] | (buf[i + 2] << 8) | (buf[i + 3] << 16) |
                         (buf[i + 4] << 24))
        elif mid == M_ENABLE and n == 1:
            self.fault = F_NONE
            self.enabled = True
            self.armed = False
            self.engine.enable()
        elif mid == M_DISABLE and n == 1:
            self.stop(F_NONE)
        elif mid == M_ESTOP and n == 1:
            self.stop(F_ESTOP)
        elif mid == M_IDENTIFY and n == 3:
            self._identify(buf[i + 1] | (buf[i + 2] << 8))
        elif mid in (M_SLOT, M_CLOCK, M_PING, M_ENABLE, M_DISABLE, M_ESTOP, M_IDENTIFY, M_RESEND):
            self._error(ERR_LENGTH, mid)
        else:
            self._error(ERR_UNKNOWN, mid)

    def _clock_reply(self, buf, i):
        t = self.link.tx
        t[2] = R_CLOCK
        for k in range(4):
            t[3 + k] = buf[i + 1 + k]
        struct.pack_into('<I', t, 7, self.clock.ticks_us())
        self.link.send(9)

    def _identify(self, offset):
        text = self.ident
        total = len(text)
        n = min(_IDENT_CHUNK, max(0, total - offset))
        t = self.link.tx
        struct.pack_into('<BHH', t, 2, R_IDENTITY, offset, total)
        for k in range(n):
            t[7 + k] = text[offset + k]
        self.link.send(5 + n)

    def _resend(self, s):
        k = s & (_KEEP - 1)
        if self.kept_slot[k] == s:
            n = self.kept_n[k]
            spm_link.copy(self.link.tx, 2, self.kept[k], 0, n)
            self.link.send(n)
        else:
            struct.pack_into('<BII', self.link.tx, 2, R_GONE, s, self.slot_no)
            self.link.send(9)

    def _error(self, code, mid):
        struct.pack_into('<BBB', self.link.tx, 2, R_ERROR, code, mid)
        self.link.send(3)

    def _refuse(self, reason, s):
        struct.pack_into('<BBI', self.link.tx, 2, R_REFUSED, reason, s)
        self.link.send(6)

    @micropython.native
    def take_slot(self, s, n0, n1, n2):
        if not self.enabled:
            self._refuse(REFUSE_DISABLED, s)
            return
        m = B.MAX_STEPS_PER_SLOT
        if n0 > m or n0 < -m or n1 > m or n1 < -m or n2 > m or n2 < -m:
            reason = REFUSE_STEPS
        elif self.queued >= _Q:
            reason = REFUSE_FULL
        elif (self.queued and s != self.last_queued + 1) or \
                (not self.queued and s <= self.slot_no):
            reason = REFUSE_SEQUENCE
        else:
            k = (self.head + self.queued) % _Q
            self.q_slot[k] = s
            self.q_steps[3 * k] = n0
            self.q_steps[3 * k + 1] = n1
            self.q_steps[3 * k + 2] = n2
            self.queued += 1
            self.last_queued = s
            self.armed = True
            return
        self._refuse(reason, s)
        self.stop(F_REFUSED)

    def stop(self, fault):
        """Stop the pulses, disable the drivers, empty the queue."""
        c = self.clock
        self.engine.disable(c.ticks_us(), c.ticks_diff, self.counts)
        self.enabled = False
        self.queued = 0
        if fault != F_NONE:
            self.fault = fault

    # ------------------------------------------------------------------ the slot
    @micropython.native
    def slot(self):
        """One 20 ms slot, called on the slot boundary of the MCU clock."""
        c = self.clock
        s = self.slot_no + 1
        self.slot_no = s
        now = c.ticks_us()
        flags = 0
        if self.enabled:
            if c.ticks_diff(now, self.last_rx) > self.silence_us:
                self.stop(F_SILENCE)
            elif self.engine.overrun():
                self.stop(F_OVERRUN)
        if self.queued:
            h = self.head
            hs = self.q_slot[h]
            if hs < s:
                self.stop(F_LATE)
            elif hs == s:
                self.head = (h + 1) % _Q
                self.queued -= 1
                e = self.engine
                q = self.q_steps
                cnt = self.counts
                for k in range(3):
                    n = q[3 * h + k]
                    e.start(k, n, now)
                    cnt[k] += n
                flags |= FLAG_STEPPED
        elif self.enabled:
            flags |= FLAG_DRY  # nothing to step: the motors hold
            if self.armed:
                self.stop(F_DRY)
        if self.enabled:
            flags |= FLAG_ENABLED
        n = 0
        over = self.imu.overruns
        if self.imu_ok:
            n = self.imu.waiting()
            if n > spm_imu.MAX_WORDS:
                n = spm_imu.MAX_WORDS
        t_us = c.ticks_us()
        if n:
            self.imu.burst(self.word_views[n])
        if self.imu.overruns != over:
            flags |= FLAG_IMU_OVERRUN
        bad = self.link.bad_frames + self.link.out_of_order
        if bad != self.bad_seen:
            self.bad_seen = bad
            flags |= FLAG_LINK_ERRORS
        self.words = (self.words + n) & 0xFFFF
        cnt = self.counts
        struct.pack_into(REPORT_FMT, self.link.tx, 2, R_REPORT, s, t_us, cnt[0], cnt[1], cnt[2],
                         flags, self.fault, self.queued, self.words, n)
        n = REPORT_HEAD + 7 * n
        k = s & (_KEEP - 1)
        spm_link.copy(self.kept[k], 0, self.link.tx, 2, n)
        self.kept_slot[k] = s
        self.kept_n[k] = n
        self.link.send(n)
