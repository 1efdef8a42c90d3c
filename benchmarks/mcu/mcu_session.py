# A session against fake peripherals on the emulated Cortex-M4F: identify, enable, N slots with
# steps queued ahead, clock queries, a report asked again every 10th slot; prints one JSON line with the per-slot cost and heap use.
# Run: ../shared/tools/micropython-m4f/run --mount DIR mcu_session.py (DIR: board + fakes).
import gc
import json
import struct
import time
import micropython
import array
import spm_link
import fakes
import spm_fw

N_SLOTS = 600


def main():
    mem = fakes.make_mem()
    starts = 0
    sink = fakes.Sink()
    i2c = fakes.I2C()
    fw = spm_fw.Firmware(mem, i2c, time, lambda b: 0x20001000, sink.write)
    assert fw.start(), 'no IMU'
    table = fw.link.table
    seq = 0
    # identify (allocates: not steady state), enable
    for payload in (struct.pack('<BH', 1, 0), bytes([3])):
        f = fakes.frame(table, seq, payload)
        fw.feed(f, len(f))
        seq += 1
    slot_f = bytearray(16)   # LEN SEQ id slot:u32 n0 n1 n2 CRC CRC SYNC
    clock_f = bytearray(10)  # LEN SEQ id tag:u32 CRC CRC SYNC
    resend_f = bytearray(10)  # LEN SEQ id slot:u32 CRC CRC SYNC
    costs = array.array('I', bytes(4 * N_SLOTS))

    def build_slot(seq, s, n):
        struct.pack_into('<BBBIhhh', slot_f, 0, 16, 0x10 | (seq & 15), 6, s, n, -n, n // 2)
        c = spm_link.crc16(table, slot_f, 0, 13)
        slot_f[13] = c >> 8
        slot_f[14] = c & 0xFF
        slot_f[15] = 0x7E

    def build_u32(f, seq, mid, value):  # CLOCK(tag) or RESEND(slot)
        struct.pack_into('<BBBI', f, 0, 10, 0x10 | (seq & 15), mid, value)
        c = spm_link.crc16(table, f, 0, 7)
        f[7] = c >> 8
        f[8] = c & 0xFF
        f[9] = 0x7E

    for k in range(3):  # three slots queued ahead before the clock runs
        build_slot(seq, k + 1, 0)
        fw.feed(slot_f, 16)
        seq += 1
    gc.collect()
    gc.disable()
    before = gc.mem_alloc()
    heap_error = ''
    failed = -1
    micropython.heap_lock()
    try:
        for k in range(N_SLOTS):
            build_slot(seq, k + 4, (k * 7) % 201 - 100)
            seq += 1
            if k % 12 == 0:
                build_u32(clock_f, seq, 2, k)
                seq += 1
            if k % 10 == 5:  # the host asks for a report again (kept for 16 slots)
                build_u32(resend_f, seq, 8, fw.slot_no - 3)
                seq += 1
            t0 = time.ticks_us()
            fw.feed(slot_f, 16)
            if k % 12 == 0:
                fw.feed(clock_f, 10)
            if k % 10 == 5:
                fw.feed(resend_f, 10)
            i2c.advance(20000)
            fw.slot()
            costs[k] = time.ticks_diff(time.ticks_us(), t0)
            starts += fakes.play(mem)
    except MemoryError:
        failed = k
    micropython.heap_unlock()
    if failed >= 0:
        heap_error = 'allocation in slot %d' % failed
    after = gc.mem_alloc()
    gc.enable()
    n = N_SLOTS if not heap_error else k
    costs = sorted(costs[:n])
    print(json.dumps({
        'slots': n, 'slot_instructions_median': costs[n // 2] * 1000 if n else None,
        'slot_instructions_mean': sum(costs) * 1000 // n if n else None,
        'slot_instructions_max': costs[-1] * 1000 if n else None,
        'heap_bytes_per_slot': (after - before) / max(1, n), 'heap_error': heap_error,
        'fault': fw.fault, 'enabled': fw.enabled, 'counts': fw.counts,
        'pwm_starts': starts, 'frames_out': sink.frames, 'bad_frames': fw.link.bad_frames,
        'out_of_order': fw.link.out_of_order}))


main()
