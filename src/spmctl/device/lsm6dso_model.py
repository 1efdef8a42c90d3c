"""Stand-in for ``machine.I2C`` with an LSM6DSO on it, fed by the twin's IMU.

Registers and scales from the LSM6DSO datasheet DS12140 ([DS]) and application note AN5192
([AN]): WHO_AM_I 0x0F = 0x6C; CTRL1_XL 0x10 / CTRL2_G 0x11 (ODR bits 7:4, full scale bits 3:2);
CTRL3_C 0x12 (BDU, IF_INC, SW_RESET); FIFO_CTRL3 0x09 (batch rates), FIFO_CTRL4 0x0A (mode);
FIFO_STATUS1/2 0x3A/0x3B (DIFF_FIFO, FIFO_OVR_IA bit 6); FIFO_DATA_OUT_TAG 0x78 and X/Y/Z
0x79-0x7E, the address wrapping back to 0x78 in a burst [AN 9]. A FIFO word is a tag byte
(TAG_SENSOR bits 7:3: 0x01 gyroscope, 0x02 accelerometer; TAG_CNT bits 2:1; parity bit 0 makes
the byte's bit count even, as modelled here) and three little-endian int16.

Samples come from the twin (``read_imu``) in its units (rad/s, m/s^2) and are written as the
part would: scaled by the configured full scale's sensitivity [DS table 2], rounded and clipped
to int16. The model refuses a configuration the twin cannot produce (another output data rate).
"""

from __future__ import annotations

import math
import struct

import numpy as np

from spmctl.errors import PeripheralError
from spmctl.units import STANDARD_GRAVITY as STANDARD_G

__all__ = ["Lsm6dsoModel", "I2cBus", "ODR_CODES", "decode_fifo_words"]

ADDRESS = 0x6A
ODR_CODES = {1: 12.5, 2: 26.0, 3: 52.0, 4: 104.0, 5: 208.0, 6: 416.0, 7: 833.0, 8: 1666.0,
             9: 3332.0, 10: 6664.0}
"""ODR_XL / ODR_G / BDR codes (bits 7:4 or 3:0) -> Hz [DS 9.3, 9.15, 9.16]."""
ACCEL_G_PER_LSB = {0: 0.061e-3, 2: 0.122e-3, 3: 0.244e-3, 1: 0.488e-3}
"""FS_XL code -> g/LSB: 00 ±2 g, 10 ±4 g, 11 ±8 g, 01 ±16 g [DS table 2, 9.15]."""
GYRO_DPS_PER_LSB = {0: 8.75e-3, 1: 17.5e-3, 2: 35e-3, 3: 70e-3}
"""FS_G code -> dps/LSB: 00 ±250, 01 ±500, 10 ±1000, 11 ±2000 dps [DS table 2, 9.16]."""
FIFO_WORDS = 512
TAG_GYRO, TAG_ACCEL = 0x01, 0x02


def _tag_byte(sensor: int, cnt: int) -> int:
    b = (sensor << 3) | ((cnt & 3) << 1)
    return b | (bin(b).count("1") & 1)


def _int16(x: np.ndarray) -> list[int]:
    """Rounded (ties to even) and clipped to int16, flattened (np.clip's bounds, without its
    per-call overhead)."""
    return np.minimum(np.maximum(np.rint(x), -32768), 32767).astype("<i2").ravel().tolist()


def _int16_floats(values: list[float], lsb: float) -> list[int]:
    """``_int16(values / lsb)`` on finite floats (round and ``np.rint`` both tie to even);
    ValueError or OverflowError for NaN or an infinity."""
    out = [round(v / lsb) for v in values]
    if out and (min(out) < -32768 or max(out) > 32767):
        out = [min(max(k, -32768), 32767) for k in out]
    return out


_GYRO_TAGS = [_tag_byte(TAG_GYRO, c) for c in range(4)]
_ACCEL_TAGS = [_tag_byte(TAG_ACCEL, c) for c in range(4)]
_WORDS = struct.Struct("<BhhhBhhh")
"""A sample's two words: the gyroscope's, then the accelerometer's."""


def decode_fifo_words(raw: bytes) -> list[tuple[int, int, tuple[int, int, int]]]:
    """(sensor tag, TAG_CNT, (x, y, z) raw int16) of each 7-byte FIFO word."""
    out = []
    for k in range(0, len(raw) - len(raw) % 7, 7):
        tag = raw[k]
        xyz = tuple(int.from_bytes(raw[k + 1 + 2 * a:k + 3 + 2 * a], "little", signed=True)
                    for a in range(3))
        out.append((tag >> 3, (tag >> 1) & 3, xyz))
    return out


class Lsm6dsoModel:
    """The part's registers and FIFO. ``source()`` returns the twin's new ``ImuSamples``."""

    def __init__(self, source, nominal_odr_hz: float):
        self.source = source
        self.nominal_odr_hz = float(nominal_odr_hz)
        self._config_ok: tuple | None = None  # the last (FIFO_CTRL3, ODR_XL, ODR_G, rate) passed
        self._scales_of: tuple | None = None  # (FIFO_CTRL3, CTRL1_XL, CTRL2_G, rate) of _lsb
        self._lsb = (0.0, 0.0)
        self.reset()
        self.words_written = 0
        self.overruns = 0

    def reset(self) -> None:
        self.reg = bytearray(128)
        self.reg[0x0F] = 0x6C
        self.reg[0x12] = 0x04  # CTRL3_C reset value: IF_INC = 1 [DS 9.17]
        self.fifo = bytearray()  # the unread words, 7 bytes each, oldest first
        self.overrun = False
        self.cnt = 0

    def _check_config(self) -> None:
        r = self.reg
        key = (r[0x09], r[0x10] >> 4, r[0x11] >> 4, self.nominal_odr_hz)
        if key == self._config_ok:  # these rates passed already
            return
        odr_xl, odr_g = r[0x10] >> 4, r[0x11] >> 4
        bdr_xl, bdr_g = r[0x09] & 0xF, r[0x09] >> 4
        for name, code in (("ODR_XL", odr_xl), ("ODR_G", odr_g), ("BDR_XL", bdr_xl),
                           ("BDR_GY", bdr_g)):
            hz = ODR_CODES.get(code)
            if hz is None or not math.isclose(hz, self.nominal_odr_hz):
                raise PeripheralError(f"LSM6DSO {name} code {code} ({hz} Hz): the twin's IMU "
                                      f"runs at {self.nominal_odr_hz:g} Hz")
        self._config_ok = key

    def _set_scales(self) -> None:
        """Check the rates and set ``_lsb``: (gyroscope rad/s, accelerometer m/s^2) per LSB of
        the configured full scales."""
        self._check_config()
        r = self.reg
        self._lsb = (math.radians(GYRO_DPS_PER_LSB[(r[0x11] >> 2) & 3]),
                     ACCEL_G_PER_LSB[(r[0x10] >> 2) & 3] * STANDARD_G)
        self._scales_of = (r[0x09], r[0x10], r[0x11], self.nominal_odr_hz)

    def _fill(self) -> None:
        samples = self.source()
        if self.reg[0x0A] & 0x7 != 0x6:  # not continuous mode: nothing is batched
            return
        gyro, accel = samples.gyro.tolist(), samples.accel.tolist()
        if not gyro:
            return
        r = self.reg
        if (r[0x09], r[0x10], r[0x11], self.nominal_odr_hz) != self._scales_of:
            self._set_scales()  # checked and computed once per configuration
        g_lsb, a_lsb = self._lsb
        fifo = self.fifo
        end = len(fifo)
        try:
            self._append_words(gyro, accel, g_lsb, a_lsb)
        except (struct.error, ValueError, OverflowError):
            del fifo[end:]  # a reading beyond int16, NaN or infinite: the clipping path
            self._append_clipped(samples, g_lsb, a_lsb)
        if len(fifo) > 7 * FIFO_WORDS:
            del fifo[:len(fifo) - 7 * FIFO_WORDS]
            self.overrun = True
            self.overruns += 1

    def _append_words(self, gyro: list, accel: list, g_lsb: float, a_lsb: float) -> None:
        """Append each sample's two words (gyroscope, then accelerometer: tag byte, x, y, z
        int16 little-endian) for (N, 3) lists of finite readings within int16 once rounded
        (ties to even). struct.error for a reading beyond int16, ValueError or OverflowError
        for NaN or an infinity."""
        # rounded and packed sample by sample: numpy's per-call cost dominates at a slot's ~4
        # samples, and struct's range check is int16's
        fifo, cnt, pack = self.fifo, self.cnt, _WORDS.pack
        for (gx, gy, gz), (ax, ay, az) in zip(gyro, accel):
            fifo += pack(_GYRO_TAGS[cnt], round(gx / g_lsb), round(gy / g_lsb),
                         round(gz / g_lsb), _ACCEL_TAGS[cnt], round(ax / a_lsb),
                         round(ay / a_lsb), round(az / a_lsb))
            cnt = (cnt + 1) & 3
        self.cnt = cnt

    def _append_clipped(self, samples, g_lsb: float, a_lsb: float) -> None:
        """``_append_words`` for any readings: rounded and clipped to int16 (a NaN or infinite
        one through numpy's rounding and clipping)."""
        try:
            gyro = _int16_floats(samples.gyro.ravel().tolist(), g_lsb)
            accel = _int16_floats(samples.accel.ravel().tolist(), a_lsb)
        except (ValueError, OverflowError):
            gyro = _int16(samples.gyro / g_lsb)
            accel = _int16(samples.accel / a_lsb)
        cnt, pack, fifo = self.cnt, _WORDS.pack, self.fifo
        for k in range(0, len(gyro), 3):
            fifo += pack(_GYRO_TAGS[cnt], gyro[k], gyro[k + 1], gyro[k + 2],
                         _ACCEL_TAGS[cnt], accel[k], accel[k + 1], accel[k + 2])
            cnt = (cnt + 1) & 3
        self.cnt = cnt

    def write(self, reg: int, data: bytes) -> None:
        if len(data) != 1:
            raise PeripheralError("the firmware writes LSM6DSO registers one at a time")
        if reg in (0x0F, 0x3A, 0x3B) or reg >= 0x78:
            raise PeripheralError(f"LSM6DSO register {reg:#04x} is read-only [DS 8]")
        if reg == 0x12 and data[0] & 0x01:
            self.reset()
            return
        self.reg[reg] = data[0]

    def read(self, reg: int, n: int) -> bytes:
        if reg == 0x3A:
            self._fill()
            d = len(self.fifo) // 7
            status2 = (d >> 8 & 0x03) | (0x40 if self.overrun else 0)
            self.overrun = False
            return bytes([d & 0xFF, status2])[:n]
        if reg == 0x78:
            if n % 7:
                raise PeripheralError(f"FIFO burst of {n} bytes: words are 7 bytes [AN 9]")
            if n > 7 and not self.reg[0x12] & 0x04:
                raise PeripheralError("FIFO burst without IF_INC (CTRL3_C bit 2) [DS 9.17]")
            if n > len(self.fifo):
                raise PeripheralError(f"FIFO burst of {n // 7} words, {len(self.fifo) // 7} "
                                      f"waiting")
            words = bytes(self.fifo[:n])
            del self.fifo[:n]
            self.words_written += n // 7
            return words
        if reg + n > 0x80:
            raise PeripheralError(f"LSM6DSO read past the register map at {reg:#04x}")
        return bytes(self.reg[reg:reg + n])


class I2cBus:
    """``machine.I2C`` with one device: ``readfrom_mem_into``, ``writeto_mem``."""

    def __init__(self, device: Lsm6dsoModel, address: int = ADDRESS):
        self.device = device
        self.address = address

    def _check(self, addr: int) -> None:
        if addr != self.address:
            raise OSError(19, f"no I2C device at {addr:#04x} (ENODEV)")

    def readfrom_mem_into(self, addr: int, memaddr: int, buf) -> None:
        if addr != self.address:  # (the test inline: two reads a slot)
            self._check(addr)
        view = memoryview(buf).cast("B")
        view[:] = self.device.read(memaddr, len(view))

    def writeto_mem(self, addr: int, memaddr: int, buf) -> None:
        self._check(addr)
        self.device.write(memaddr, bytes(buf))
