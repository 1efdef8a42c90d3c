"""The serial protocol of the SPM device: the one parser and formatter both ends use.

The specification is ``docs/protocol.md``; this module is its executable form and the one place
where the protocol's constants live. Host -> device lines are *commands*, device -> host lines
are *replies*. Everything on the wire is ASCII text, one line per message, terminated by ``\\n``
(``\\r\\n`` and a lone ``\\r`` are accepted as terminators too).

Units: the wire carries integers in milliradians (mrad) and milliradians per second (mrad/s),
as the seed's protocol defines; every object of this module carries SI values (rad, rad/s,
m/s^2). The conversion happens here and nowhere else: ``format_*`` rounds to the nearest
integer (ties to even), ``parse_*`` divides by the scale exactly once.

Parsing never raises on bad input: :func:`parse_command` returns a :class:`Command` or an
:class:`ErrorReply` (the error line the device prints), :func:`parse_reply` returns a
:class:`Reply` (with :class:`BadReply` for a ``#`` line it cannot read). Constructing a command
object by hand with a bad value (NaN, out of the wire's integer range, a motor index of 3) is a
programming error and raises ``ValueError`` naming the value.
"""

from __future__ import annotations

import math
import operator
import re
from dataclasses import dataclass
from enum import IntEnum
from typing import ClassVar, Union

from scipy.spatial.transform import Rotation

__all__ = [
    # constants
    "XON", "XOFF", "BAUD", "MAX_COMMAND_BYTES", "MAX_LINE_BYTES", "MAX_REPLY_BYTES",
    "FIFO_HIGH_WATER_BYTES", "FIFO_LOW_WATER_BYTES", "FIFO_CAPACITY_BYTES",
    "WIRE_INT_MIN", "WIRE_INT_MAX", "MRAD_PER_RAD", "QUAT_SCALE", "ACCEL_SCALE", "GYRO_SCALE",
    "MAX_TELEMETRY_PERIOD_TICKS", "OUT_OF_BOUNDS_MESSAGE", "SEED_OUT_OF_BOUNDS_TEXT",
    "is_out_of_bounds",
    # enums
    "DeviceState", "ErrorCode", "ERROR_DESCRIPTIONS",
    # commands
    "Command", "EnableMotors", "DisableMotors", "Home", "EnterPosition", "EnterClosedLoop",
    "EnterOpenLoop", "EnterTest", "EnterIdle", "MovePosition", "MoveTrajectory", "TestMotor",
    "PrintAccel", "PrintGyro", "PrintEstimate", "PrintTable", "PrintTableAt",
    "TelemetryRequest", "ClockQuery", "COMMAND_TYPES", "VALID_STATES",
    # replies
    "Reply", "Finished", "ErrorReply", "Telemetry", "ClockReply", "AccelReading",
    "GyroReading", "EstimateReading", "TableValue", "TextLine", "BadReply",
    # functions
    "parse_command", "format_command", "encode_command", "parse_reply", "format_reply",
    "encode_reply", "is_valid_in", "check_state", "is_motion", "is_immediate",
    "out_of_bounds_error", "fifo_overflow_error", "command_from_event",
    # line splitting
    "LineSplitter", "RawLine", "OverlongLine", "FlowByte", "SplitEvent", "split_lines",
    "escape_text",
]

# --------------------------------------------------------------------------------------------
# Constants (the only place they are defined)
# --------------------------------------------------------------------------------------------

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

WIRE_INT_MIN = -(2**31)
"""Smallest integer any numeric field may carry (the MCU's 32-bit ``int``)."""
WIRE_INT_MAX = 2**31 - 1
"""Largest integer any numeric field may carry."""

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

_TAB, _LF, _CR, _SPACE, _DEL = 0x09, 0x0A, 0x0D, 0x20, 0x7F
_WS = " \t"
_EXCERPT_CHARS = 24


# --------------------------------------------------------------------------------------------
# Device states and error codes
# --------------------------------------------------------------------------------------------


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
}
"""One line per error code, for the docs and for ``spmctl console``."""


# --------------------------------------------------------------------------------------------
# Value checks and conversions
# --------------------------------------------------------------------------------------------


def _to_wire_int(value: float, scale: float, what: str) -> int:
    """Round ``value * scale`` to the nearest integer (ties to even), checked against int32."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a real number, got {value!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{what} must be finite, got {value!r}")
    k = round(x * scale)
    if not WIRE_INT_MIN <= k <= WIRE_INT_MAX:
        raise ValueError(
            f"{what} = {value!r} is {k} on the wire, outside [{WIRE_INT_MIN}, {WIRE_INT_MAX}]"
        )
    return k


def _check_vector(values, n: int, scale: float, what: str) -> tuple[float, ...]:
    try:
        items = tuple(float(v) for v in values)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a sequence of {n} numbers, got {values!r}") from None
    if len(items) != n:
        raise ValueError(f"{what} must have {n} components, got {len(items)}: {values!r}")
    for i, v in enumerate(items):
        _to_wire_int(v, scale, f"{what}[{i}]")
    return items


def _check_int(value, lo: int, hi: int, what: str) -> int:
    if isinstance(value, bool):
        raise ValueError(f"{what} must be an integer, got {value!r}")
    try:
        k = operator.index(value)  # int and numpy integers, not floats
    except TypeError:
        raise ValueError(f"{what} must be an integer, got {value!r}") from None
    if not lo <= k <= hi:
        raise ValueError(f"{what} must be in [{lo}, {hi}], got {k}")
    return int(k)


def _mrad(values: tuple[float, ...]) -> tuple[int, ...]:
    return tuple(round(v * MRAD_PER_RAD) for v in values)


# --------------------------------------------------------------------------------------------
# Commands (host -> device)
# --------------------------------------------------------------------------------------------


class Command:
    """Base class of every command. ``prefix`` is the canonical first character on the wire."""

    prefix: ClassVar[str] = ""


@dataclass(frozen=True)
class EnableMotors(Command):
    """``E``: power the stepper drivers. Valid in any state."""

    prefix: ClassVar[str] = "E"


@dataclass(frozen=True)
class DisableMotors(Command):
    """``D``: remove power from the stepper drivers. Valid in any state."""

    prefix: ClassVar[str] = "D"


@dataclass(frozen=True)
class Home(Command):
    """``H``: run the homing procedure (state HOME); the device prints ``#F`` when done."""

    prefix: ClassVar[str] = "H"
    target_state: ClassVar[DeviceState] = DeviceState.HOME


@dataclass(frozen=True)
class EnterPosition(Command):
    """``P``: enter the POSITION state (point-to-point moves with ``M``, ``#F`` on arrival)."""

    prefix: ClassVar[str] = "P"
    target_state: ClassVar[DeviceState] = DeviceState.POSITION


@dataclass(frozen=True)
class EnterClosedLoop(Command):
    """``C``: enter the CLOSED-LOOP TRAJECTORY state."""

    prefix: ClassVar[str] = "C"
    target_state: ClassVar[DeviceState] = DeviceState.CLOSED_LOOP


@dataclass(frozen=True)
class EnterOpenLoop(Command):
    """``O``: enter the OPEN-LOOP TRAJECTORY state."""

    prefix: ClassVar[str] = "O"
    target_state: ClassVar[DeviceState] = DeviceState.OPEN_LOOP


@dataclass(frozen=True)
class EnterTest(Command):
    """``T``: enter the TEST state."""

    prefix: ClassVar[str] = "T"
    target_state: ClassVar[DeviceState] = DeviceState.TEST


@dataclass(frozen=True)
class EnterIdle(Command):
    """``I``: enter the IDLE state (stop moving; motor power unchanged)."""

    prefix: ClassVar[str] = "I"
    target_state: ClassVar[DeviceState] = DeviceState.IDLE


@dataclass(frozen=True)
class MovePosition(Command):
    """``MY<int>P<int>R<int>``: go to a pose. POSITION state only.

    ypr: target yaw, pitch, roll (rad), R = Rz(yaw) Ry(pitch) Rx(roll); carried as integer
    mrad on the wire, so values are quantised to 1e-3 rad when formatted.
    """

    prefix: ClassVar[str] = "M"
    ypr: tuple[float, float, float]

    def __post_init__(self):
        object.__setattr__(self, "ypr", _check_vector(self.ypr, 3, MRAD_PER_RAD, "ypr (rad)"))

    @property
    def ypr_mrad(self) -> tuple[int, int, int]:
        """The pose as it goes on the wire (mrad)."""
        return _mrad(self.ypr)


@dataclass(frozen=True)
class MoveTrajectory(Command):
    """``MY<int>P<int>R<int>y<int>p<int>r<int>``: one trajectory sample. Trajectory states only.

    ypr: reference yaw, pitch, roll (rad); ypr_rate: their time derivatives (rad/s), which are
    not an angular velocity (the device converts with ``omega_from_ypr_rate``). Wire: mrad and
    mrad/s.
    """

    prefix: ClassVar[str] = "M"
    ypr: tuple[float, float, float]
    ypr_rate: tuple[float, float, float]

    def __post_init__(self):
        object.__setattr__(self, "ypr", _check_vector(self.ypr, 3, MRAD_PER_RAD, "ypr (rad)"))
        object.__setattr__(
            self, "ypr_rate", _check_vector(self.ypr_rate, 3, MRAD_PER_RAD, "ypr_rate (rad/s)")
        )

    @property
    def ypr_mrad(self) -> tuple[int, int, int]:
        """The pose as it goes on the wire (mrad)."""
        return _mrad(self.ypr)

    @property
    def ypr_rate_mrad(self) -> tuple[int, int, int]:
        """The rates as they go on the wire (mrad/s)."""
        return _mrad(self.ypr_rate)


_MOTOR_ALIASES = {"0": 0, "1": 1, "2": 2, ")": 0, "!": 1, "@": 2}


@dataclass(frozen=True)
class TestMotor(Command):
    """``0``, ``1``, ``2`` (the seed's firmware read ``)``, ``!``, ``@``): test one motor.

    motor: actuator index 0, 1 or 2. TEST state only. Canonical form: the digit.
    """

    __test__ = False  # not a pytest test class
    prefix: ClassVar[str] = "0"
    motor: int

    def __post_init__(self):
        object.__setattr__(self, "motor", _check_int(self.motor, 0, 2, "motor"))


@dataclass(frozen=True)
class PrintAccel(Command):
    """``A``: print the accelerometer (reply ``#A``). TEST state only."""

    prefix: ClassVar[str] = "A"


@dataclass(frozen=True)
class PrintGyro(Command):
    """``G``: print the gyroscope (reply ``#G``). TEST state only."""

    prefix: ClassVar[str] = "G"


@dataclass(frozen=True)
class PrintEstimate(Command):
    """``K``: print the attitude estimate (reply ``#K``). TEST state only."""

    prefix: ClassVar[str] = "K"


@dataclass(frozen=True)
class PrintTable(Command):
    """``F``: print the yaw-table cell of the current actuator angles (reply ``#L``). TEST only."""

    prefix: ClassVar[str] = "F"


@dataclass(frozen=True)
class PrintTableAt(Command):
    """``f<int>,<int>``: print the yaw-table value at cell (i, j) (reply ``#L``). TEST only.

    i, j: cell indices (unitless) along actuators 1 and 2; the protocol only requires
    0 <= i, j <= WIRE_INT_MAX, the device checks its table size and answers ``#E3`` beyond it.
    """

    prefix: ClassVar[str] = "f"
    i: int
    j: int

    def __post_init__(self):
        object.__setattr__(self, "i", _check_int(self.i, 0, WIRE_INT_MAX, "table index i"))
        object.__setattr__(self, "j", _check_int(self.j, 0, WIRE_INT_MAX, "table index j"))


@dataclass(frozen=True)
class TelemetryRequest(Command):
    """Extension ``S``: telemetry. Valid in any state.

    period_ticks: None (``S``) asks for one ``#S`` line at the next control tick; 0 (``S0``)
    stops periodic telemetry; n >= 1 (``S<n>``) sends one ``#S`` line every n control ticks.
    """

    prefix: ClassVar[str] = "S"
    period_ticks: int | None = None

    def __post_init__(self):
        if self.period_ticks is not None:
            object.__setattr__(
                self,
                "period_ticks",
                _check_int(self.period_ticks, 0, MAX_TELEMETRY_PERIOD_TICKS, "period_ticks"),
            )


@dataclass(frozen=True)
class ClockQuery(Command):
    """Extension ``Q<tag>``: ask for the device clock. Valid in any state, answered at once.

    tag: a number (0 ... WIRE_INT_MAX) the device echoes in its ``#Q`` reply, so that the host
    can pair replies with requests; ``Q`` alone is ``Q0``.
    """

    prefix: ClassVar[str] = "Q"
    tag: int = 0

    def __post_init__(self):
        object.__setattr__(self, "tag", _check_int(self.tag, 0, WIRE_INT_MAX, "tag"))


COMMAND_TYPES: tuple[type[Command], ...] = (
    EnableMotors, DisableMotors, Home, EnterPosition, EnterClosedLoop, EnterOpenLoop,
    EnterTest, EnterIdle, MovePosition, MoveTrajectory, TestMotor, PrintAccel, PrintGyro,
    PrintEstimate, PrintTable, PrintTableAt, TelemetryRequest, ClockQuery,
)
"""Every command type, in the order of docs/protocol.md."""

_ANY = frozenset(DeviceState)
_TEST = frozenset({DeviceState.TEST})
VALID_STATES: dict[type[Command], frozenset[DeviceState]] = {
    EnableMotors: _ANY,
    DisableMotors: _ANY,
    Home: _ANY,
    EnterPosition: _ANY,
    EnterClosedLoop: _ANY,
    EnterOpenLoop: _ANY,
    EnterTest: _ANY,
    EnterIdle: _ANY,
    MovePosition: frozenset({DeviceState.POSITION}),
    MoveTrajectory: frozenset({DeviceState.OPEN_LOOP, DeviceState.CLOSED_LOOP}),
    TestMotor: _TEST,
    PrintAccel: _TEST,
    PrintGyro: _TEST,
    PrintEstimate: _TEST,
    PrintTable: _TEST,
    PrintTableAt: _TEST,
    TelemetryRequest: _ANY,
    ClockQuery: _ANY,
}
"""The states in which the device accepts each command; anything else gets ``#E7``."""


def is_valid_in(command: Command, state: DeviceState) -> bool:
    """True when ``command`` is accepted in ``state`` (see :data:`VALID_STATES`)."""
    return DeviceState(state) in VALID_STATES[type(command)]


def check_state(command: Command, state: DeviceState) -> ErrorReply | None:
    """None when ``command`` is valid in ``state``, else the ``#E7`` error line to print."""
    state = DeviceState(state)
    if state in VALID_STATES[type(command)]:
        return None
    allowed = ", ".join(s.name for s in sorted(VALID_STATES[type(command)]))
    return ErrorReply.make(
        ErrorCode.INVALID_STATE,
        f"'{format_command(command)[:_EXCERPT_CHARS]}' not valid in {state.name} (only {allowed})",
    )


def is_motion(command: Command) -> bool:
    """True for the commands that set a motion target (``M`` in either form)."""
    return isinstance(command, (MovePosition, MoveTrajectory))


def is_immediate(command: Command) -> bool:
    """True for commands the device answers on reception instead of queueing (``Q``)."""
    return isinstance(command, ClockQuery)


# --------------------------------------------------------------------------------------------
# Replies (device -> host)
# --------------------------------------------------------------------------------------------


class Reply:
    """Base class of every device -> host line."""


@dataclass(frozen=True)
class Finished(Reply):
    """``#F``: homing done, or the POSITION move arrived."""


def _printable(text: str) -> bool:
    return all(" " <= ch <= "~" for ch in text)


def escape_text(text: str) -> str:
    """Printable ASCII only: every other character as a backslash escape (error lines, logs)."""
    out = []
    for ch in text:
        if " " <= ch <= "~" and ch != "\\":
            out.append(ch)
        elif ch == "\\":
            out.append("\\\\")
        elif ord(ch) < 0x100:
            out.append(f"\\x{ord(ch):02x}")
        else:
            out.append(f"\\u{ord(ch):04x}")
    return "".join(out)


@dataclass(frozen=True)
class ErrorReply(Reply):
    """``#E<code> <message>``: the device rejected a line or stopped for safety.

    code: an :class:`ErrorCode` (a plain int when a host reads a code it does not know);
    message: printable ASCII, short enough that the whole line fits in MAX_LINE_BYTES.
    Build it with :meth:`make`, which escapes and truncates any text.
    """

    code: int
    message: str

    def __post_init__(self):
        code = _check_int(self.code, 0, 999, "error code")
        try:
            code = ErrorCode(code)
        except ValueError:
            pass
        object.__setattr__(self, "code", code)
        if not isinstance(self.message, str) or not _printable(self.message):
            raise ValueError(f"error message must be printable ASCII, got {self.message!r}")
        # the line is read back with trailing blanks removed: keep the message as it will be read
        object.__setattr__(self, "message", self.message.strip(" "))
        if len(self._text()) > MAX_LINE_BYTES:
            raise ValueError(f"error line longer than {MAX_LINE_BYTES} bytes: {self._text()!r}")

    def _text(self) -> str:
        return f"#E{int(self.code)} {self.message}" if self.message else f"#E{int(self.code)}"

    @classmethod
    def make(cls, code: ErrorCode, message: str) -> ErrorReply:
        """An error line from any text: escaped to printable ASCII, cut to fit one line.

        An empty (or blank) message is replaced by the code's description.
        """
        text = escape_text(str(message)).strip(" ")
        if not text:
            try:
                text = ERROR_DESCRIPTIONS[ErrorCode(code)]
            except ValueError:
                text = "error"
        return cls._fit(code, text)

    @classmethod
    def _fit(cls, code: ErrorCode, text: str) -> ErrorReply:
        """An error line from printable text, cut (with "...") to fit MAX_LINE_BYTES."""
        room = MAX_LINE_BYTES - len(f"#E{int(code)} ")
        if len(text) > room:
            text = text[: room - 3] + "..."
        return cls(code, text)


@dataclass(frozen=True)
class Telemetry(Reply):
    """Extension ``#S<t_us>,<state>,<qw>,<qx>,<qy>,<qz>,<n0>,<n1>,<n2>,<fifo>``.

    t_device_us: device clock at the control tick that produced the line (us, >= 0; a device
    with a 32-bit counter wraps at 2**32, the host unwraps); state: the firmware state;
    quat_wxyz: attitude estimate (platform -> base), scalar first, unit norm, quantised to 1e-6
    on the wire (its sign carries no meaning); counts: actuator positions in steps since homing,
    limbs 0, 1, 2; fifo_bytes: bytes held in the command FIFO.
    """

    t_device_us: int
    state: DeviceState
    quat_wxyz: tuple[float, float, float, float]
    counts: tuple[int, int, int]
    fifo_bytes: int

    def __post_init__(self):
        object.__setattr__(self, "t_device_us", _check_int(self.t_device_us, 0, 2**63 - 1,
                                                           "t_device_us"))
        object.__setattr__(self, "state", DeviceState(self.state))
        object.__setattr__(self, "quat_wxyz", _check_vector(self.quat_wxyz, 4, QUAT_SCALE,
                                                            "quat_wxyz"))
        if len(tuple(self.counts)) != 3:
            raise ValueError(f"counts must have 3 components, got {self.counts!r}")
        object.__setattr__(self, "counts", tuple(
            _check_int(c, WIRE_INT_MIN, WIRE_INT_MAX, f"counts[{i}]")
            for i, c in enumerate(self.counts)))
        object.__setattr__(self, "fifo_bytes", _check_int(self.fifo_bytes, 0, WIRE_INT_MAX,
                                                          "fifo_bytes"))

    @classmethod
    def from_rotation(cls, t_device_us: int, state: DeviceState, rotation: Rotation,
                      counts, fifo_bytes: int) -> Telemetry:
        """Build from a scipy ``Rotation`` (platform -> base); the sign is chosen with w >= 0."""
        x, y, z, w = rotation.as_quat()
        if w < 0:
            x, y, z, w = -x, -y, -z, -w
        return cls(t_device_us, state, (w, x, y, z), tuple(counts), fifo_bytes)

    @property
    def rotation(self) -> Rotation:
        """The estimate as a ``Rotation`` (re-normalised after the wire's quantisation)."""
        w, x, y, z = self.quat_wxyz
        return Rotation.from_quat([x, y, z, w])


@dataclass(frozen=True)
class ClockReply(Reply):
    """Extension ``#Q<tag>,<t_us>``: device clock (us) read when the ``Q<tag>`` arrived."""

    tag: int
    t_device_us: int

    def __post_init__(self):
        object.__setattr__(self, "tag", _check_int(self.tag, 0, WIRE_INT_MAX, "tag"))
        object.__setattr__(self, "t_device_us", _check_int(self.t_device_us, 0, 2**63 - 1,
                                                           "t_device_us"))


@dataclass(frozen=True)
class AccelReading(Reply):
    """``#A<ax>,<ay>,<az>``: specific force (m/s^2) in the IMU's body frame; wire mm/s^2."""

    accel: tuple[float, float, float]

    def __post_init__(self):
        object.__setattr__(self, "accel", _check_vector(self.accel, 3, ACCEL_SCALE,
                                                        "accel (m/s^2)"))


@dataclass(frozen=True)
class GyroReading(Reply):
    """``#G<gx>,<gy>,<gz>``: body-frame angular rate (rad/s); wire urad/s."""

    omega_body: tuple[float, float, float]

    def __post_init__(self):
        object.__setattr__(self, "omega_body", _check_vector(self.omega_body, 3, GYRO_SCALE,
                                                             "omega_body (rad/s)"))


@dataclass(frozen=True)
class EstimateReading(Reply):
    """``#K<qw>,<qx>,<qy>,<qz>``: the attitude estimate, scalar first; wire units of 1e-6."""

    quat_wxyz: tuple[float, float, float, float]

    def __post_init__(self):
        object.__setattr__(self, "quat_wxyz", _check_vector(self.quat_wxyz, 4, QUAT_SCALE,
                                                            "quat_wxyz"))


@dataclass(frozen=True)
class TableValue(Reply):
    """``#L<i>,<j>,<yaw>``: yaw-table cell (i, j); yaw in rad (wire mrad), None = ``N``.

    ``N`` is the wire form of the table's "no solution" marker (the seed stored -999).
    """

    i: int
    j: int
    yaw: float | None

    def __post_init__(self):
        object.__setattr__(self, "i", _check_int(self.i, 0, WIRE_INT_MAX, "table index i"))
        object.__setattr__(self, "j", _check_int(self.j, 0, WIRE_INT_MAX, "table index j"))
        if self.yaw is not None:
            _to_wire_int(self.yaw, MRAD_PER_RAD, "yaw (rad)")
            object.__setattr__(self, "yaw", float(self.yaw))


@dataclass(frozen=True)
class TextLine(Reply):
    """A line that does not start with ``#``: free text (e.g. the seed firmware's traces)."""

    text: str


@dataclass(frozen=True)
class BadReply(Reply):
    """A ``#`` line this module cannot read; ``reason`` says why."""

    text: str
    reason: str


def out_of_bounds_error() -> ErrorReply:
    """The ``#E8`` line the device prints when it stops at the workspace boundary."""
    return ErrorReply(ErrorCode.OUT_OF_BOUNDS, OUT_OF_BOUNDS_MESSAGE)


def is_out_of_bounds(reply: Reply) -> bool:
    """True for the out-of-bounds stop in either firmware's words: our ``#E8`` line or the
    seed's plain text."""
    if isinstance(reply, ErrorReply):
        return reply.code == ErrorCode.OUT_OF_BOUNDS
    return isinstance(reply, TextLine) and reply.text == SEED_OUT_OF_BOUNDS_TEXT


def fifo_overflow_error(line: bytes, held: int, capacity: int) -> ErrorReply:
    """The ``#E9`` line for a command dropped because the FIFO could not hold it."""
    return ErrorReply._fit(
        ErrorCode.FIFO_OVERFLOW,
        f"FIFO full ({held}/{capacity} bytes), dropped {_excerpt(line)}",
    )


# --------------------------------------------------------------------------------------------
# Parsing commands
# --------------------------------------------------------------------------------------------


def _excerpt(data: bytes | str) -> str:
    """A short, quoted, printable rendering of (the start of) a line for error messages."""
    text = data.decode("latin-1") if isinstance(data, (bytes, bytearray)) else data
    cut = len(text) > _EXCERPT_CHARS
    text = escape_text(text[:_EXCERPT_CHARS])
    return f'"{text}..."' if cut else f'"{text}"'


def _err(code: ErrorCode, detail: str, line) -> ErrorReply:
    """``detail`` must be printable ASCII already; the excerpt of ``line`` is escaped here."""
    return ErrorReply._fit(code, f"{detail} in {_excerpt(line)}")


class _Scanner:
    """Cursor over a command's text after its prefix."""

    def __init__(self, text: str):
        self.text = text
        self.pos = 0

    def skip_ws(self) -> None:
        while self.pos < len(self.text) and self.text[self.pos] in _WS:
            self.pos += 1

    def at_end(self) -> bool:
        self.skip_ws()
        return self.pos >= len(self.text)

    def peek(self) -> str:
        self.skip_ws()
        return self.text[self.pos] if self.pos < len(self.text) else ""

    def take(self, ch: str) -> bool:
        if self.peek() == ch:
            self.pos += 1
            return True
        return False

    def integer(self) -> int | None:
        """``[+-]?[0-9]+`` after optional whitespace; None (position unchanged) if absent."""
        self.skip_ws()
        start = self.pos
        i = self.pos
        if i < len(self.text) and self.text[i] in "+-":
            i += 1
        j = i
        while j < len(self.text) and "0" <= self.text[j] <= "9":
            j += 1
        if j == i:
            return None
        self.pos = j
        return int(self.text[start:j])


class _Fail(Exception):
    """Internal: carries an ErrorReply out of nested parsing; never escapes parse_command."""

    def __init__(self, reply: ErrorReply):
        self.reply = reply


def _field(sc: _Scanner, name: str, lo: int, hi: int, unit: str, line) -> int:
    value = sc.integer()
    if value is None:
        got = sc.peek()
        raise _Fail(_err(ErrorCode.MALFORMED,
                         f"expected an integer for {name}, got {_describe(got)}", line))
    if not lo <= value <= hi:
        unit = f" {unit}" if unit else ""
        raise _Fail(_err(ErrorCode.OUT_OF_RANGE,
                         f"{name} = {value}{unit} outside [{lo}, {hi}]", line))
    return value


def _describe(ch: str) -> str:
    return "end of line" if ch == "" else f"'{escape_text(ch)}'"


def _parse_move(sc: _Scanner, line) -> Command:
    values = []
    for letter in "YPR":
        if not sc.take(letter):
            raise _Fail(_err(ErrorCode.MALFORMED,
                             f"expected '{letter}', got {_describe(sc.peek())}", line))
        values.append(_field(sc, letter, WIRE_INT_MIN, WIRE_INT_MAX, "mrad", line))
    if sc.at_end():
        return MovePosition(tuple(v / MRAD_PER_RAD for v in values))
    rates = []
    for letter in "ypr":
        if not sc.take(letter):
            raise _Fail(_err(ErrorCode.MALFORMED,
                             f"expected '{letter}' or end of line, got {_describe(sc.peek())}"
                             if letter == "y" else
                             f"expected '{letter}', got {_describe(sc.peek())}", line))
        rates.append(_field(sc, letter, WIRE_INT_MIN, WIRE_INT_MAX, "mrad/s", line))
    if not sc.at_end():
        raise _Fail(_err(ErrorCode.MALFORMED, f"unexpected {_describe(sc.peek())}", line))
    return MoveTrajectory(tuple(v / MRAD_PER_RAD for v in values),
                          tuple(v / MRAD_PER_RAD for v in rates))


def _parse_table_at(sc: _Scanner, line) -> Command:
    i = _field(sc, "i", 0, WIRE_INT_MAX, "", line)
    if not sc.take(","):
        raise _Fail(_err(ErrorCode.MALFORMED, f"expected ',', got {_describe(sc.peek())}", line))
    j = _field(sc, "j", 0, WIRE_INT_MAX, "", line)
    if not sc.at_end():
        raise _Fail(_err(ErrorCode.MALFORMED, f"unexpected {_describe(sc.peek())}", line))
    return PrintTableAt(i, j)


def _optional_int(sc: _Scanner, name: str, hi: int, line) -> int | None:
    if sc.at_end():
        return None
    value = _field(sc, name, 0, hi, "", line)
    if not sc.at_end():
        raise _Fail(_err(ErrorCode.MALFORMED, f"unexpected {_describe(sc.peek())}", line))
    return value


_NO_ARGS: dict[str, type[Command]] = {
    c.prefix: c
    for c in (EnableMotors, DisableMotors, Home, EnterPosition, EnterClosedLoop, EnterOpenLoop,
              EnterTest, EnterIdle, PrintAccel, PrintGyro, PrintEstimate, PrintTable)
}


def _strip_terminator(data: bytes) -> bytes:
    if data.endswith(b"\n"):
        data = data[:-1]
    if data.endswith(b"\r"):
        data = data[:-1]
    return data


def parse_command(line: bytes | bytearray | str) -> Command | ErrorReply:
    """Parse one command line (host -> device); never raises on any content.

    ``line`` may carry its terminator (one ``\\n``, ``\\r\\n`` or ``\\r``). Returns a command
    object (SI units) or the :class:`ErrorReply` the device prints for this line. The checks,
    in order: length (``#E4``), bytes (``#E5``), blank (``#E6``), prefix (``#E1``), then the
    parameters (``#E2`` malformed, ``#E3`` out of range). State validity is not checked here
    (see :func:`check_state`).
    """
    if isinstance(line, str):
        bad = next((ch for ch in line if ord(ch) > 0x7F), None)
        if bad is not None:
            return _err(ErrorCode.NON_ASCII, f"non-ASCII character U+{ord(bad):04X}", line)
        data = line.encode("ascii")
    elif isinstance(line, (bytes, bytearray, memoryview)):
        data = bytes(line)
    else:
        return ErrorReply.make(ErrorCode.MALFORMED, f"not a line: {type(line).__name__}")
    data = _strip_terminator(data)
    if len(data) > MAX_LINE_BYTES:
        return _err(ErrorCode.LINE_TOO_LONG,
                    f"line of {len(data)} bytes exceeds {MAX_LINE_BYTES}", data)
    for col, b in enumerate(data):
        if b >= 0x80:
            return _err(ErrorCode.NON_ASCII, f"non-ASCII byte 0x{b:02x} at column {col}", data)
        if (b < _SPACE and b != _TAB) or b == _DEL:
            return _err(ErrorCode.NON_ASCII, f"control byte 0x{b:02x} at column {col}", data)
    text = data.decode("ascii").strip(_WS)
    if not text:
        return ErrorReply(ErrorCode.EMPTY_LINE, "empty line")
    prefix, rest = text[0], text[1:]
    try:
        if prefix in _NO_ARGS or prefix in _MOTOR_ALIASES:
            if rest.strip(_WS):
                return _err(ErrorCode.MALFORMED, f"command '{prefix}' takes no parameters", text)
            if prefix in _NO_ARGS:
                return _NO_ARGS[prefix]()
            return TestMotor(_MOTOR_ALIASES[prefix])
        sc = _Scanner(rest)
        if prefix == "M":
            return _parse_move(sc, text)
        if prefix == "f":
            return _parse_table_at(sc, text)
        if prefix == "S":
            return TelemetryRequest(_optional_int(sc, "period", MAX_TELEMETRY_PERIOD_TICKS, text))
        if prefix == "Q":
            tag = _optional_int(sc, "tag", WIRE_INT_MAX, text)
            return ClockQuery(0 if tag is None else tag)
    except _Fail as fail:
        return fail.reply
    return _err(ErrorCode.UNKNOWN_COMMAND, f"unknown command '{prefix}'", text)


def format_command(command: Command) -> str:
    """The canonical wire text of a command, without terminator.

    Canonical: no whitespace, no ``+`` signs, no leading zeros, fields in the documented order,
    the digit form of the motor tests, ``Q`` always with its tag. Values are rounded to the
    nearest integer mrad (mrad/s), ties to even.
    """
    if isinstance(command, MoveTrajectory):
        y, p, r = command.ypr_mrad
        dy, dp, dr = command.ypr_rate_mrad
        return f"MY{y}P{p}R{r}y{dy}p{dp}r{dr}"
    if isinstance(command, MovePosition):
        y, p, r = command.ypr_mrad
        return f"MY{y}P{p}R{r}"
    if isinstance(command, TestMotor):
        return str(command.motor)
    if isinstance(command, PrintTableAt):
        return f"f{command.i},{command.j}"
    if isinstance(command, TelemetryRequest):
        return "S" if command.period_ticks is None else f"S{command.period_ticks}"
    if isinstance(command, ClockQuery):
        return f"Q{command.tag}"
    if type(command) in _NO_ARGS.values():
        return command.prefix
    raise TypeError(f"not a protocol command: {command!r}")


def encode_command(command: Command) -> bytes:
    """The bytes to write for a command: canonical text and ``\\n``."""
    return format_command(command).encode("ascii") + b"\n"


# --------------------------------------------------------------------------------------------
# Parsing and formatting replies
# --------------------------------------------------------------------------------------------

_INT = r"[+-]?\d+"
_REPLY_PATTERNS: dict[str, re.Pattern] = {
    "E": re.compile(r"#E(\d{1,3})(?: (.*))?"),
    "S": re.compile(r"#S(\d+),(\d+)" + 4 * f",({_INT})" + 3 * f",({_INT})" + r",(\d+)"),
    "Q": re.compile(r"#Q(\d+),(\d+)"),
    "A": re.compile(r"#A" + f"({_INT}),({_INT}),({_INT})"),
    "G": re.compile(r"#G" + f"({_INT}),({_INT}),({_INT})"),
    "K": re.compile(r"#K" + f"({_INT}),({_INT}),({_INT}),({_INT})"),
    "L": re.compile(r"#L(\d+),(\d+),(N|" + _INT + ")"),
}


def parse_reply(line: bytes | bytearray | str) -> Reply:
    """Parse one device -> host line; never raises on any content.

    ``line`` may carry its terminator; trailing spaces and tabs are ignored. Lines that do not
    start with ``#`` are :class:`TextLine`; ``#`` lines that do not match a known reply are
    :class:`BadReply`. Bytes outside ASCII are kept as backslash escapes in the text.
    """
    if isinstance(line, (bytes, bytearray, memoryview)):
        text = _strip_terminator(bytes(line)).decode("ascii", errors="backslashreplace")
    elif isinstance(line, str):
        text = line[:-1] if line.endswith("\n") else line
        text = text[:-1] if text.endswith("\r") else text
    else:
        return BadReply(repr(line), f"not a line: {type(line).__name__}")
    text = text.rstrip(_WS)
    if not text.startswith("#"):
        return TextLine(text)
    if text == "#F":
        return Finished()
    kind = text[1:2]
    pattern = _REPLY_PATTERNS.get(kind)
    if pattern is None:
        return BadReply(text, "unknown reply")
    m = pattern.fullmatch(text)
    if m is None:
        return BadReply(text, f"malformed #{kind} reply")
    g = m.groups()
    try:
        if kind == "E":
            return ErrorReply(int(g[0]), g[1] or "")
        if kind == "S":
            return Telemetry(
                t_device_us=int(g[0]),
                state=DeviceState(int(g[1])),
                quat_wxyz=tuple(int(v) / QUAT_SCALE for v in g[2:6]),
                counts=tuple(int(v) for v in g[6:9]),
                fifo_bytes=int(g[9]),
            )
        if kind == "Q":
            return ClockReply(int(g[0]), int(g[1]))
        if kind == "A":
            return AccelReading(tuple(int(v) / ACCEL_SCALE for v in g))
        if kind == "G":
            return GyroReading(tuple(int(v) / GYRO_SCALE for v in g))
        if kind == "K":
            return EstimateReading(tuple(int(v) / QUAT_SCALE for v in g))
        # kind == "L"
        yaw = None if g[2] == "N" else int(g[2]) / MRAD_PER_RAD
        return TableValue(int(g[0]), int(g[1]), yaw)
    except ValueError as exc:  # out-of-range numbers, unknown state, non-printable message
        return BadReply(text, str(exc))


def _ints(values, scale: float) -> str:
    return ",".join(str(round(v * scale)) for v in values)


def format_reply(reply: Reply) -> str:
    """The wire text of a reply, without terminator (integers rounded, ties to even)."""
    if isinstance(reply, Finished):
        return "#F"
    if isinstance(reply, ErrorReply):
        return reply._text()
    if isinstance(reply, Telemetry):
        return (f"#S{reply.t_device_us},{int(reply.state)},{_ints(reply.quat_wxyz, QUAT_SCALE)},"
                f"{','.join(str(c) for c in reply.counts)},{reply.fifo_bytes}")
    if isinstance(reply, ClockReply):
        return f"#Q{reply.tag},{reply.t_device_us}"
    if isinstance(reply, AccelReading):
        return f"#A{_ints(reply.accel, ACCEL_SCALE)}"
    if isinstance(reply, GyroReading):
        return f"#G{_ints(reply.omega_body, GYRO_SCALE)}"
    if isinstance(reply, EstimateReading):
        return f"#K{_ints(reply.quat_wxyz, QUAT_SCALE)}"
    if isinstance(reply, TableValue):
        yaw = "N" if reply.yaw is None else str(round(reply.yaw * MRAD_PER_RAD))
        return f"#L{reply.i},{reply.j},{yaw}"
    if isinstance(reply, TextLine):
        return escape_text(reply.text)
    if isinstance(reply, BadReply):
        return escape_text(reply.text)
    raise TypeError(f"not a protocol reply: {reply!r}")


def encode_reply(reply: Reply) -> bytes:
    """The bytes the device writes for a reply: its text and ``\\n``."""
    return format_reply(reply).encode("ascii") + b"\n"


# --------------------------------------------------------------------------------------------
# Splitting a byte stream into lines
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class RawLine:
    """A complete line from the stream, terminator removed (bytes, any content)."""

    data: bytes


@dataclass(frozen=True)
class OverlongLine:
    """A line longer than the splitter's limit: its bytes were discarded up to the terminator.

    n_bytes: the discarded line's length (bytes, flow-control bytes not counted); head: its
    first 16 bytes, for the error message.
    """

    n_bytes: int
    head: bytes


@dataclass(frozen=True)
class FlowByte:
    """An XON or XOFF byte taken out of the stream (only when the splitter strips them)."""

    byte: int

    @property
    def xoff(self) -> bool:
        """True for XOFF (pause), False for XON (resume)."""
        return self.byte == XOFF


SplitEvent = Union[RawLine, OverlongLine, FlowByte]

_SPECIAL_WITH_FLOW = re.compile(rb"[\n\r\x11\x13]")
_SPECIAL = re.compile(rb"[\n\r]")
_HEAD_BYTES = 16


class LineSplitter:
    """Cuts a byte stream, read in pieces of any size, into lines; usable at both ends.

    A line ends at ``\\n``, at ``\\r\\n`` (one terminator) or at a lone ``\\r``. A line whose
    content exceeds ``max_line_bytes`` is discarded up to its terminator and reported once as
    :class:`OverlongLine`; its tail is never delivered as a line of its own.

    strip_flow_control: when True (the host reading the device), XON and XOFF bytes are taken
    out wherever they occur, even inside a line or between ``\\r`` and ``\\n``, and reported as
    :class:`FlowByte` events in stream order. When False (the device reading the host) they
    stay in the line, which the parser then rejects as control bytes.
    """

    def __init__(self, *, strip_flow_control: bool, max_line_bytes: int = MAX_LINE_BYTES):
        if isinstance(max_line_bytes, bool) or not isinstance(max_line_bytes, int) \
                or max_line_bytes < 1:
            raise ValueError(f"max_line_bytes must be a positive integer, got {max_line_bytes!r}")
        self.strip_flow_control = bool(strip_flow_control)
        self.max_line_bytes = max_line_bytes
        self._pattern = _SPECIAL_WITH_FLOW if self.strip_flow_control else _SPECIAL
        self._buf = bytearray()
        self._overlong = False
        self._overlong_bytes = 0
        self._head = b""
        self._after_cr = False

    @property
    def pending(self) -> bytes:
        """Bytes of the unterminated line read so far (empty while discarding an overlong one)."""
        return bytes(self._buf)

    def flush(self) -> bytes:
        """Forget the unterminated line (e.g. when the link is lost) and return its bytes."""
        data = bytes(self._buf)
        self._buf.clear()
        self._overlong = False
        self._overlong_bytes = 0
        self._after_cr = False
        return data

    def _append(self, chunk: bytes) -> None:
        if not chunk:
            return
        self._after_cr = False
        if self._overlong:
            self._overlong_bytes += len(chunk)
        elif len(self._buf) + len(chunk) > self.max_line_bytes:
            self._overlong = True
            self._overlong_bytes = len(self._buf) + len(chunk)
            self._head = (bytes(self._buf) + chunk[:_HEAD_BYTES])[:_HEAD_BYTES]
            self._buf.clear()
        else:
            self._buf += chunk

    def _end_line(self, out: list) -> None:
        if self._overlong:
            out.append(OverlongLine(self._overlong_bytes, self._head))
            self._overlong = False
            self._overlong_bytes = 0
        else:
            out.append(RawLine(bytes(self._buf)))
            self._buf.clear()

    def feed(self, data: bytes | bytearray | memoryview) -> list[SplitEvent]:
        """Take the next piece of the stream; return the events it completes, in order."""
        data = bytes(data)
        out: list[SplitEvent] = []
        pos = 0
        for m in self._pattern.finditer(data):
            j = m.start()
            self._append(data[pos:j])
            pos = j + 1
            b = data[j]
            if b == XON or b == XOFF:
                out.append(FlowByte(b))
            elif b == _LF:
                if self._after_cr:
                    self._after_cr = False  # second half of \r\n
                else:
                    self._end_line(out)
            else:  # CR
                self._end_line(out)
                self._after_cr = True
        self._append(data[pos:])
        return out


def split_lines(data: bytes, *, strip_flow_control: bool,
                max_line_bytes: int = MAX_LINE_BYTES) -> tuple[list[SplitEvent], bytes]:
    """Split a whole buffer at once: the events and the unterminated rest."""
    splitter = LineSplitter(strip_flow_control=strip_flow_control, max_line_bytes=max_line_bytes)
    events = splitter.feed(data)
    return events, splitter.pending


def command_from_event(event: SplitEvent) -> Command | ErrorReply | None:
    """The device's view of a splitter event: a command, the error line to print, or None.

    None is returned for flow-control bytes (nothing to do). Never raises.
    """
    if isinstance(event, RawLine):
        return parse_command(event.data)
    if isinstance(event, OverlongLine):
        head = escape_text(event.head.decode("latin-1"))
        return ErrorReply._fit(
            ErrorCode.LINE_TOO_LONG,
            f'line of {event.n_bytes} bytes exceeds {MAX_LINE_BYTES} in "{head}..."',
        )
    return None
