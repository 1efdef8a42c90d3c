# The board's main loop: USB serial in and out, one slot every 20 ms of the MCU clock.
# Nothing runs at import: main.py calls run().
import gc
import sys
import time
import machine
import micropython
import select
import uctypes
import spm_board as B
import spm_fw


def run():
    micropython.kbd_intr(-1)  # the link is binary: 0x03 is data, not Ctrl-C
    out = sys.stdout.buffer
    i2c = machine.I2C(0, scl=machine.Pin(B.I2C_SCL), sda=machine.Pin(B.I2C_SDA), freq=B.I2C_HZ)
    fw = spm_fw.Firmware(machine.mem32, i2c, time, uctypes.addressof, out.write)
    fw.start()
    inp = sys.stdin.buffer
    poller = select.poll()
    poller.register(sys.stdin, select.POLLIN)
    one = bytearray(1)
    gc.collect()  # collect once before the loop; the loop itself allocates nothing
    nxt = time.ticks_add(time.ticks_us(), B.SLOT_US)
    try:
        while True:
            for _ in poller.ipoll(0):
                inp.readinto(one)
                fw.feed(one, 1)
            if time.ticks_diff(time.ticks_us(), nxt) >= 0:
                nxt = time.ticks_add(nxt, B.SLOT_US)
                fw.slot()
    finally:
        fw.stop(0)
        micropython.kbd_intr(3)
