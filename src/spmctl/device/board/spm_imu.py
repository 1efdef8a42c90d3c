# The LSM6DSO on I2C: accelerometer and gyroscope at 208 Hz, both batched into the on-chip FIFO
# in continuous mode; once per slot the firmware reads how many words wait and bursts them out
# raw (tag + 6 bytes each) straight into the report frame. The host decodes tags and scales.
import micropython
from micropython import const
import spm_regs as R

MAX_WORDS = const(24)  # words moved per slot (208 Hz x 2 sensors = 8.3 per slot; backlog after)


class Lsm6dso:
    def __init__(self, i2c):
        self.i2c = i2c
        self.one = bytearray(1)
        self.status = bytearray(2)
        self.overruns = 0

    def _w(self, reg, value):
        self.one[0] = value
        self.i2c.writeto_mem(R.IMU_ADDR, reg, self.one)

    def setup(self, sleep_ms):
        """Reset and configure; False when no LSM6DSO answers."""
        self.i2c.readfrom_mem_into(R.IMU_ADDR, R.WHO_AM_I, self.one)
        if self.one[0] != R.WHO_AM_I_VALUE:
            return False
        self._w(R.CTRL3_C, R.CTRL3_RESET)
        for _ in range(10):  # [DS 9.17] SW_RESET clears itself when done (~50 us)
            sleep_ms(1)
            self.i2c.readfrom_mem_into(R.IMU_ADDR, R.CTRL3_C, self.one)
            if not self.one[0] & R.CTRL3_RESET:
                break
        self._w(R.CTRL3_C, R.CTRL3_RUN)
        self._w(R.CTRL1_XL, (R.ODR_208 << 4) | (R.FS_XL_4G << 2))
        self._w(R.CTRL2_G, (R.ODR_208 << 4) | (R.FS_G_500 << 2))
        self._w(R.FIFO_CTRL3, (R.ODR_208 << 4) | R.ODR_208)
        self._w(R.FIFO_CTRL4, R.FIFO_CONTINUOUS)
        return True

    @micropython.native
    def waiting(self):
        """Unread FIFO words (DIFF_FIFO); counts an overrun flag."""
        s = self.status
        self.i2c.readfrom_mem_into(R.IMU_ADDR, R.FIFO_STATUS1, s)
        if s[1] & 0x40:
            self.overruns += 1
        return s[0] | ((s[1] & 0x03) << 8)

    def burst(self, view):
        """Read len(view) // 7 words into ``view`` (a pre-made memoryview)."""
        self.i2c.readfrom_mem_into(R.IMU_ADDR, R.FIFO_DATA_OUT_TAG, view)
