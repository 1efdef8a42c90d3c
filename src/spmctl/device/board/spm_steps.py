# The step engine: one nRF52840 PWM per motor plays exactly N STEP pulses per slot, evenly
# spread (one per PWM period, period = slot / N rounded down to a PWM clock tick), then holds the
# pin low. A sequence of N "pulse" values followed by one "idle" value is played once; the PWM
# keeps applying the last (idle) value, so no further pulse can come, however late the next
# start is. The values live in one read-only table per prescaler: [pulse] * MAX + [idle];
# SEQ[0].PTR points N values before its end.
import micropython
from micropython import const
import spm_regs as R
import spm_board as B

_MAXN = const(100)  # = spm_board.MAX_STEPS_PER_SLOT


class StepEngine:
    """Drive three STEP/DIR pairs through PWM0..PWM2 with machine.mem32 (``mem``)."""

    def __init__(self, mem, addressof):
        import array
        self.mem = mem
        bases = (R.PWM0, R.PWM1, R.PWM2)
        self.seqstart = tuple(b + R.PWM_TASKS_SEQSTART0 for b in bases)
        self.seqend = tuple(b + R.PWM_EVENTS_SEQEND0 for b in bases)
        self.stop_task = tuple(b + R.PWM_TASKS_STOP for b in bases)
        self.top = tuple(b + R.PWM_COUNTERTOP for b in bases)
        self.pre = tuple(b + R.PWM_PRESCALER for b in bases)
        self.ptr = tuple(b + R.PWM_SEQ0_PTR for b in bases)
        self.cnt = tuple(b + R.PWM_SEQ0_CNT for b in bases)
        self.bases = bases
        ports = (R.P0, R.P1)
        self.dir_fwd = tuple(ports[p] + R.GPIO_OUTSET for p, _ in B.DIR_PINS)
        self.dir_rev = tuple(ports[p] + R.GPIO_OUTCLR for p, _ in B.DIR_PINS)
        self.dir_mask = tuple(1 << n for _, n in B.DIR_PINS)
        self.en_port = ports[B.ENABLE_PIN[0]]
        self.en_mask = 1 << B.ENABLE_PIN[1]
        self.step_pins = tuple((ports[p], 1 << n) for p, n in B.STEP_PINS)
        # per step count N: prescaler, COUNTERTOP and sequence address (computed once)
        self.n_pre = array.array('B', bytes(_MAXN + 1))
        self.n_top = array.array('H', bytes(2 * (_MAXN + 1)))
        self.n_ptr = [0] * (_MAXN + 1)
        self.tables = []
        for p in range(5):  # DIV_1 ... DIV_16 cover 10+ ... 1 steps per slot
            ticks = 16 * B.PULSE_US >> p
            t = array.array('H', [R.SEQ_FALLING | ticks] * _MAXN + [R.SEQ_FALLING])
            self.tables.append(t)
        for n in range(1, _MAXN + 1):
            p = 0
            while (R.PWM_CLOCK_HZ // 1000000 * B.SLOT_US >> p) // n > R.PWM_TOP_MAX:
                p += 1
            self.n_pre[n] = p
            self.n_top[n] = (R.PWM_CLOCK_HZ // 1000000 * B.SLOT_US >> p) // n
            self.n_ptr[n] = addressof(self.tables[p]) + 2 * (_MAXN - n)
        # N = 0: the idle configuration (the idle value alone, at one step's prescaler)
        self.n_pre[0] = self.n_pre[1]
        self.n_ptr[0] = addressof(self.tables[0]) + 2 * _MAXN
        self.busy = [False, False, False]
        self.t_start = [0, 0, 0]   # ticks_us when each motor's sequence started
        self.n_run = [0, 0, 0]     # its signed step count
        self.fwd = [False, False, False]  # what DIR is set to
        self.n_set = [0, 0, 0]     # the step count the PWM's registers are set for (0: none)

    def setup(self):
        """Configure the pins and the three PWMs; drivers disabled."""
        m = self.mem
        m[self.en_port + R.GPIO_OUTSET] = self.en_mask   # ENABLE high: drivers off
        m[self.en_port + R.GPIO_DIRSET] = self.en_mask
        for k in range(3):
            port, mask = self.step_pins[k]
            m[port + R.GPIO_OUTCLR] = mask                # STEP low while the PWM is off
            m[port + R.GPIO_DIRSET] = mask
            m[self.dir_rev[k]] = self.dir_mask[k]
            m[self.dir_rev[k] - R.GPIO_OUTCLR + R.GPIO_DIRSET] = self.dir_mask[k]
            b = self.bases[k]
            m[b + R.PWM_TASKS_STOP] = 1
            m[b + R.PWM_MODE] = 0           # Up counter
            m[b + R.PWM_DECODER] = 0        # Common load, RefreshCount
            m[b + R.PWM_LOOP] = 0           # play once
            m[b + R.PWM_SHORTS] = 0
            m[b + R.PWM_SEQ0_REFRESH] = 0   # one period per value
            m[b + R.PWM_SEQ0_ENDDELAY] = 0
            p_port = 1 if port == R.P1 else 0
            pin = B.STEP_PINS[k][1]
            m[b + R.PWM_PSEL_OUT0] = pin | (p_port << 5)  # CONNECT bit 31 = 0
            m[b + R.PWM_PSEL_OUT1] = R.PSEL_DISCONNECTED
            m[b + R.PWM_PSEL_OUT2] = R.PSEL_DISCONNECTED
            m[b + R.PWM_PSEL_OUT3] = R.PSEL_DISCONNECTED
            m[b + R.PWM_PRESCALER] = self.n_pre[0]      # a valid idle configuration
            m[b + R.PWM_COUNTERTOP] = self.n_top[1]
            m[b + R.PWM_SEQ0_PTR] = self.n_ptr[0]
            m[b + R.PWM_SEQ0_CNT] = 1
            m[b + R.PWM_EVENTS_SEQEND0] = 0
            m[b + R.PWM_ENABLE] = 1
            self.busy[k] = False
            self.fwd[k] = False   # DIR low (written above)
            self.n_set[k] = 0     # the idle configuration is no step count's

    def enable(self):
        self.mem[self.en_port + R.GPIO_OUTCLR] = self.en_mask

    def disable(self, now, ticks_diff, counts):
        """Stop every PWM and power the drivers down; take the pulses a running sequence will
        not make off ``counts`` (pulse j leaves at j periods after the start)."""
        m = self.mem
        for k in range(3):
            m[self.stop_task[k]] = 1
            if self.busy[k]:
                n = self.n_run[k]
                a = n if n > 0 else -n
                ticks = ticks_diff(now, self.t_start[k]) * (16 >> self.n_pre[a])
                made = ticks // self.n_top[a] + 1
                if made < a:
                    counts[k] -= (a - made) if n > 0 else (made - a)
            self.busy[k] = False
        m[self.en_port + R.GPIO_OUTSET] = self.en_mask

    @micropython.native
    def overrun(self):
        """True when a sequence started last slot has not reached its end (SEQEND)."""
        m = self.mem
        for k in range(3):
            if self.busy[k] and not m[self.seqend[k]]:
                return True
        return False

    @micropython.native
    def start(self, k, n, now):
        """Start ``n`` steps (signed, |n| <= MAX) on motor ``k`` now (``now``: ticks_us)."""
        m = self.mem
        if n == 0:
            self.busy[k] = False
            return
        self.t_start[k] = now
        self.n_run[k] = n
        fwd = n > 0
        if fwd != self.fwd[k]:  # DIR and the PWM's registers hold: written when they change
            if fwd:
                m[self.dir_fwd[k]] = self.dir_mask[k]
            else:
                m[self.dir_rev[k]] = self.dir_mask[k]
            self.fwd[k] = fwd
        if not fwd:
            n = -n
        if n != self.n_set[k]:
            p = self.n_pre[n]
            if p != self.n_pre[self.n_set[k]]:  # written when it changes (10 ... 100 steps: 0)
                m[self.pre[k]] = p
            m[self.top[k]] = self.n_top[n]
            m[self.ptr[k]] = self.n_ptr[n]
            m[self.cnt[k]] = n + 1      # n pulses, then the idle value
            self.n_set[k] = n
        m[self.seqend[k]] = 0
        m[self.seqstart[k]] = 1
        self.busy[k] = True
