"""Byte links between the host and a device.

Every link offers the same four things to the host code: ``write(data)``, ``read(timeout)``
(whatever bytes arrived within ``timeout`` seconds, possibly none), ``now()`` (the host's clock,
s) and ``close()``. A lost link raises ``LinkLost`` from ``write`` or ``read``.

* ``SerialLink``: a real port (``/dev/ttyACM0``), the emulated device's pseudo-terminal
  (``/dev/pts/7``) or any pyserial URL (``loop://``, ``socket://host:port``), in real time.
* ``LoopbackLink`` (in ``spmctl.device.loopback``): the emulated device in the same process on a
  virtual clock; reading for ``timeout`` seconds runs the device for that long.
"""

from __future__ import annotations

import time
from typing import Protocol

from spmctl.errors import LinkLost

__all__ = ["Link", "LinkLost", "SerialLink", "open_link"]


class Link(Protocol):
    def write(self, data: bytes) -> None: ...

    def read(self, timeout: float) -> bytes: ...

    def now(self) -> float: ...

    def sleep(self, seconds: float) -> None: ...

    def close(self) -> None: ...


class SerialLink:
    """A pyserial port in real time; ``port`` is a device path or any pyserial URL."""

    def __init__(self, port: str, baud: int = 115200):
        import serial

        if not isinstance(baud, int) or baud <= 0:
            raise ValueError(f"baud must be a positive integer, got {baud!r}")
        self.port = port
        try:
            # no software flow control in the driver: XON/XOFF are handled by the host code,
            # which must see them (the seed's device sends them as application-level bytes)
            self._serial = serial.serial_for_url(port, baudrate=baud, timeout=0,
                                                 write_timeout=2.0, xonxoff=False)
        except (serial.SerialException, ValueError, OSError) as exc:
            raise LinkLost(f"cannot open serial port {port!r}: {exc}") from None
        self._exc = (serial.SerialException, OSError)

    def write(self, data: bytes) -> None:
        try:
            self._serial.write(data)
        except self._exc as exc:
            raise LinkLost(f"serial port {self.port} lost while writing: {exc}") from None

    def read(self, timeout: float) -> bytes:
        try:
            self._serial.timeout = max(0.0, float(timeout))
            first = self._serial.read(1)
            if not first:
                return b""
            self._serial.timeout = 0
            waiting = self._serial.in_waiting
            return first + (self._serial.read(waiting) if waiting else b"")
        except self._exc as exc:
            raise LinkLost(f"serial port {self.port} lost while reading: {exc}") from None
        except TypeError as exc:  # pyserial raises this when the fd vanishes under it
            raise LinkLost(f"serial port {self.port} lost while reading: {exc}") from None

    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        time.sleep(max(0.0, seconds))

    def close(self) -> None:
        try:
            self._serial.close()
        except self._exc:
            pass


def open_link(port: str, baud: int = 115200) -> SerialLink:
    """Open a serial link by device path or pyserial URL."""
    return SerialLink(port, baud)
