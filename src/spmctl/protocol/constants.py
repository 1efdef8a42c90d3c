"""The protocol's constants, device states and error codes (the only place they are defined)."""

from __future__ import annotations

from enum import IntEnum

from spmctl.protocol.schema import WIRE_INT_MAX, WIRE_INT_MIN

__all__ = [
    "XON", "XOFF", "BAUD", "MAX_COMMAND_BYTES", "MAX_LINE_BYTES", "MAX_REPLY_BYTES",
    "FIFO_HIGH_WATER_BYTES", "FIFO_LOW_WATER_BYTES", "FIFO_CAPACITY_BYTES",
    "WIRE_INT_MIN", "WIRE_INT_MAX", "MRAD_PER_RAD", "QUAT_SCALE", "ACCEL_SCALE", "GYRO_SCALE",
    "MAX_TELEMETRY_PERIOD_TICKS", "OUT_OF_BOUNDS_MESSAGE", "SEED_OUT_OF_BOUNDS_TEXT",
    "DeviceState", "ErrorCode",
    "ERROR_DESCRIPTIONS",
]

XON = 0x11
"""Flow control byte: the device's FIFO has room again, the host may send."""
XOFF = 0x13
"""Flow control byte: the device's FIFO is filling, the host must pause."""
BAUD = 115200
"""Serial rate of the seed's USB serial port (bit/s)."""

MAX_COMMAND_BYTES = 128
"""Largest command the device accepts, counting its ``\\n`` terminator (bytes)."""
MAX_LINE_BYTES = MAX_COMMAND_BYTES - 1
"""Largest command line content, without terminator (bytes)."""
MAX_REPLY_BYTES = 1024
"""Default limit on a reply line's content on the host side (bytes); ours are <= 127."""

FIFO_HIGH_WATER_BYTES = 512
"""The device sends XOFF when its command FIFO holds at least this many bytes."""
FIFO_LOW_WATER_BYTES = 256
"""The device sends XON (after an XOFF) when its FIFO falls below this many bytes."""
FIFO_CAPACITY_BYTES = 1024
"""Hard limit of the device's command FIFO (bytes); a command that does not fit is dropped
with an ``#E9`` error line."""

MRAD_PER_RAD = 1000.0
"""Wire scale of angles (mrad per rad) and of rates (mrad/s per rad/s)."""
QUAT_SCALE = 1_000_000
"""Wire scale of quaternion components (integer units of 1e-6)."""
ACCEL_SCALE = 1000.0
"""Wire scale of accelerations (mm/s^2 per m/s^2)."""
GYRO_SCALE = 1_000_000.0
"""Wire scale of gyroscope rates (urad/s per rad/s)."""
MAX_TELEMETRY_PERIOD_TICKS = 65535
"""Largest telemetry period ``S<n>`` (control ticks)."""

OUT_OF_BOUNDS_MESSAGE = "position commands must have less than a 40 degree slope"
"""Our firmware's message when a pose is outside the workspace (sent as an ``#E8`` line)."""
SEED_OUT_OF_BOUNDS_TEXT = ("Platform Out of Bounds! Ensure that position commands have less "
                           "than a 40 degree slope.")
"""The seed firmware's line, exactly, when a pose is outside the workspace (plain text, no
error code); a host reads it as the out-of-bounds stop (``is_out_of_bounds``)."""


class DeviceState(IntEnum):
    """Firmware states with the seed's numbering (also the number in telemetry lines)."""

    IDLE = 0
    HOME = 1
    POSITION = 2
    OPEN_LOOP = 3
    CLOSED_LOOP = 4
    TEST = 5


class ErrorCode(IntEnum):
    """Codes of the ``#E<code> <message>`` error lines. The numbers are part of the protocol."""

    UNKNOWN_COMMAND = 1
    MALFORMED = 2
    OUT_OF_RANGE = 3
    LINE_TOO_LONG = 4
    NON_ASCII = 5
    EMPTY_LINE = 6
    INVALID_STATE = 7
    OUT_OF_BOUNDS = 8
    FIFO_OVERFLOW = 9
    DRIVE_FAULT = 10


ERROR_DESCRIPTIONS: dict[ErrorCode, str] = {
    ErrorCode.UNKNOWN_COMMAND: "the first character is not a command prefix",
    ErrorCode.MALFORMED: "missing, misplaced or malformed parameter, or trailing characters",
    ErrorCode.OUT_OF_RANGE: "a number outside the range its field allows",
    ErrorCode.LINE_TOO_LONG: f"a line longer than {MAX_LINE_BYTES} bytes before its terminator",
    ErrorCode.NON_ASCII: "a byte outside printable ASCII (tab excepted)",
    ErrorCode.EMPTY_LINE: "an empty or blank line",
    ErrorCode.INVALID_STATE: "a valid command that the current state does not accept",
    ErrorCode.OUT_OF_BOUNDS: "a pose outside the workspace: motors disabled, state IDLE",
    ErrorCode.FIFO_OVERFLOW: "the command FIFO was full: the command was dropped",
    ErrorCode.DRIVE_FAULT: "the step firmware stopped and disabled the motors (its fault "
                           "code in the message): state IDLE",
}
"""One line per error code, for the docs and for ``spmctl console``."""
