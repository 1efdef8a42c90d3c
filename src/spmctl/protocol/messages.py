"""Every message of the serial protocol, declared once (prefix, fields, scales, states, meaning).

Commands go host -> device, replies device -> host. Each class is a frozen dataclass made by
``@declare(Message(...))``: the declaration is the one place a message's wire form is written
down; the text codec (``spmctl.protocol.text``) and docs/protocol.md's tables
(``spmctl.protocol.docs``) are driven by it. Objects carry SI values (rad, rad/s, m/s^2);
constructing one with a value the wire cannot carry (NaN, outside int32, a motor index of 3)
raises ``ValueError`` naming the value.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from scipy.spatial.transform import Rotation

from spmctl.protocol.constants import (
    ACCEL_SCALE,
    ERROR_DESCRIPTIONS,
    GYRO_SCALE,
    MAX_LINE_BYTES,
    MAX_TELEMETRY_PERIOD_TICKS,
    MRAD_PER_RAD,
    QUAT_SCALE,
    DeviceState,
    ErrorCode,
)
from spmctl.protocol.schema import Field, Message, declare

__all__ = [
    "Command", "EnableMotors", "DisableMotors", "Home", "EnterPosition", "EnterClosedLoop",
    "EnterOpenLoop", "EnterTest", "EnterIdle", "MovePosition", "MoveTrajectory", "TestMotor",
    "PrintAccel", "PrintGyro", "PrintEstimate", "PrintTable", "PrintTableAt",
    "TelemetryRequest", "ClockQuery", "COMMAND_TYPES", "VALID_STATES",
    "Reply", "Finished", "ErrorReply", "Telemetry", "ClockReply", "LostSteps", "AccelReading",
    "GyroReading", "EstimateReading", "TableValue", "TextLine", "BadReply", "REPLY_TYPES",
    "escape_text",
]

_S = DeviceState
_TEST = frozenset({_S.TEST})
_U63 = 2**63 - 1


def _cmd(name, prefix, meaning, **kw) -> Message:
    return Message(name, "command", prefix, meaning=meaning, **kw)


def _ypr(attr: str, letters: str, unit: str, label: str) -> Field:
    return Field(attr, count=3, scale=MRAD_PER_RAD, unit=unit, label=label,
                 names=tuple(letters), tags=tuple(letters))


def _ints(attr: str, names: str, scale: float, label: str, unit: str = "") -> Field:
    return Field(attr, count=len(names.split()), scale=scale, label=label, unit=unit,
                 names=tuple(names.split()))


# --------------------------------------------------------------------------------------------
# Commands (host -> device)
# --------------------------------------------------------------------------------------------


class Command:
    """Base class of every command. ``prefix`` is the canonical first character on the wire;
    ``spec`` the message's declaration."""

    prefix: ClassVar[str] = ""
    spec: ClassVar[Message]


@declare(_cmd("EnableMotors", "E", "enable motor power"))
class EnableMotors(Command):
    """``E``: power the stepper drivers. Valid in any state."""


@declare(_cmd("DisableMotors", "D", "disable motor power"))
class DisableMotors(Command):
    """``D``: remove power from the stepper drivers. Valid in any state."""


@declare(_cmd("Home", "H", "home; `#F` when done, then IDLE", target_state=_S.HOME))
class Home(Command):
    """``H``: run the homing procedure (state HOME); the device prints ``#F`` when done."""


@declare(_cmd("EnterPosition", "P", "enter POSITION", target_state=_S.POSITION))
class EnterPosition(Command):
    """``P``: enter the POSITION state (point-to-point moves with ``M``, ``#F`` on arrival)."""


@declare(_cmd("EnterClosedLoop", "C", "enter CLOSED_LOOP trajectory",
              target_state=_S.CLOSED_LOOP))
class EnterClosedLoop(Command):
    """``C``: enter the CLOSED-LOOP TRAJECTORY state."""


@declare(_cmd("EnterOpenLoop", "O", "enter OPEN_LOOP trajectory", target_state=_S.OPEN_LOOP))
class EnterOpenLoop(Command):
    """``O``: enter the OPEN-LOOP TRAJECTORY state."""


@declare(_cmd("EnterTest", "T", "enter TEST", target_state=_S.TEST))
class EnterTest(Command):
    """``T``: enter the TEST state."""


@declare(_cmd("EnterIdle", "I", "enter IDLE", target_state=_S.IDLE))
class EnterIdle(Command):
    """``I``: enter the IDLE state (stop moving; motor power unchanged)."""


@declare(_cmd("MovePosition", "M", "go to this yaw, pitch, roll; `#F` on arrival",
              fields=(_ypr("ypr", "YPR", "mrad", "ypr (rad)"),), units="mrad",
              states=frozenset({_S.POSITION})))
class MovePosition(Command):
    """``MY<int>P<int>R<int>``: go to a pose. POSITION state only.

    ypr: target yaw, pitch, roll (rad), R = Rz(yaw) Ry(pitch) Rx(roll); carried as integer
    mrad on the wire, so values are quantised to 1e-3 rad when formatted.
    """

    ypr: tuple[float, float, float]

    @property
    def ypr_mrad(self) -> tuple[int, int, int]:
        """The pose as it goes on the wire (mrad)."""
        return self.spec.fields[0].to_wire(self.ypr)


@declare(_cmd("MoveTrajectory", "M", "one trajectory sample: pose and its rates",
              fields=(_ypr("ypr", "YPR", "mrad", "ypr (rad)"),
                      _ypr("ypr_rate", "ypr", "mrad/s", "ypr_rate (rad/s)")),
              units="mrad, mrad/s", states=frozenset({_S.OPEN_LOOP, _S.CLOSED_LOOP})))
class MoveTrajectory(Command):
    """``MY<int>P<int>R<int>y<int>p<int>r<int>``: one trajectory sample. Trajectory states only.

    ypr: reference yaw, pitch, roll (rad); ypr_rate: their time derivatives (rad/s), which are
    not an angular velocity (the device converts with ``omega_from_ypr_rate``). Wire: mrad and
    mrad/s.
    """

    ypr: tuple[float, float, float]
    ypr_rate: tuple[float, float, float]

    @property
    def ypr_mrad(self) -> tuple[int, int, int]:
        """The pose as it goes on the wire (mrad)."""
        return self.spec.fields[0].to_wire(self.ypr)

    @property
    def ypr_rate_mrad(self) -> tuple[int, int, int]:
        """The rates as they go on the wire (mrad/s)."""
        return self.spec.fields[1].to_wire(self.ypr_rate)


@declare(_cmd("TestMotor", "0", "test motor 0, 1, 2", fields=(Field("motor", lo=0, hi=2),),
              aliases=(("0", 0), ("1", 1), ("2", 2), (")", 0), ("!", 1), ("@", 2)),
              alias_field="motor", states=_TEST))
class TestMotor(Command):
    """``0``, ``1``, ``2`` (the seed's firmware read ``)``, ``!``, ``@``): test one motor.

    motor: actuator index 0, 1 or 2. TEST state only. Canonical form: the digit.
    """

    __test__ = False  # not a pytest test class
    motor: int


@declare(_cmd("PrintAccel", "A", "print accelerometer (`#A`)", states=_TEST))
class PrintAccel(Command):
    """``A``: print the accelerometer (reply ``#A``). TEST state only."""


@declare(_cmd("PrintGyro", "G", "print gyroscope (`#G`)", states=_TEST))
class PrintGyro(Command):
    """``G``: print the gyroscope (reply ``#G``). TEST state only."""


@declare(_cmd("PrintEstimate", "K", "print attitude estimate (`#K`)", states=_TEST))
class PrintEstimate(Command):
    """``K``: print the attitude estimate (reply ``#K``). TEST state only."""


@declare(_cmd("PrintTable", "F", "print the yaw-table cell of the current actuator angles "
              "(`#L`)", states=_TEST))
class PrintTable(Command):
    """``F``: print the yaw-table cell of the current actuator angles (reply ``#L``). TEST only."""


@declare(_cmd("PrintTableAt", "f", "print yaw-table cell (i, j) (`#L`)",
              fields=(Field("i", lo=0, label="table index i"),
                      Field("j", lo=0, label="table index j")),
              units="cell index, 0 ... 2^31-1", states=_TEST))
class PrintTableAt(Command):
    """``f<int>,<int>``: print the yaw-table value at cell (i, j) (reply ``#L``). TEST only.

    i, j: cell indices (unitless) along actuators 1 and 2; the protocol only requires
    0 <= i, j <= WIRE_INT_MAX, the device checks its table size and answers ``#E3`` beyond it.
    """

    i: int
    j: int


@declare(_cmd("TelemetryRequest", "S", "*extension*: telemetry (section 8)",
              fields=(Field("period_ticks", lo=0, hi=MAX_TELEMETRY_PERIOD_TICKS,
                            names=("period",), optional=True, default=None),),
              units="control ticks", extension=True))
class TelemetryRequest(Command):
    """Extension ``S``: telemetry. Valid in any state.

    period_ticks: None (``S``) asks for one ``#S`` line at the next control tick; 0 (``S0``)
    stops periodic telemetry; n >= 1 (``S<n>``) sends one ``#S`` line every n control ticks.
    """

    period_ticks: int | None


@declare(_cmd("ClockQuery", "Q", "*extension*: clock query (section 8)",
              fields=(Field("tag", lo=0, optional=True, default=0),), units="tag",
              extension=True))
class ClockQuery(Command):
    """Extension ``Q<tag>``: ask for the device clock. Valid in any state, answered at once.

    tag: a number (0 ... WIRE_INT_MAX) the device echoes in its ``#Q`` reply, so that the host
    can pair replies with requests; ``Q`` alone is ``Q0``.
    """

    tag: int


COMMAND_TYPES: tuple[type[Command], ...] = (
    EnableMotors, DisableMotors, Home, EnterPosition, EnterClosedLoop, EnterOpenLoop,
    EnterTest, EnterIdle, MovePosition, MoveTrajectory, TestMotor, PrintAccel, PrintGyro,
    PrintEstimate, PrintTable, PrintTableAt, TelemetryRequest, ClockQuery,
)
"""Every command type, in the order of docs/protocol.md."""

VALID_STATES: dict[type[Command], frozenset[DeviceState]] = {
    c: c.spec.states if c.spec.states is not None else frozenset(DeviceState)
    for c in COMMAND_TYPES
}
"""The states in which the device accepts each command (from the declarations); anything else
gets ``#E7``."""


# --------------------------------------------------------------------------------------------
# Replies (device -> host)
# --------------------------------------------------------------------------------------------


class Reply:
    """Base class of every device -> host line."""


def _reply(name, prefix, meaning, **kw) -> Message:
    return Message(name, "reply", prefix, meaning=meaning, **kw)


@declare(_reply("Finished", "F", 'homing done, or POSITION move arrived (the seed\'s "movement '
                'finished")'))
class Finished(Reply):
    """``#F``: homing done, or the POSITION move arrived."""


def _printable(text: str) -> bool:
    return all(" " <= ch <= "~" for ch in text)


def escape_text(text: str) -> str:
    """Printable ASCII only: every other character as a backslash escape (error lines, logs)."""
    if text.isascii() and text.isprintable() and "\\" not in text:
        return text  # printable ASCII without a backslash escapes to itself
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


@declare(_reply("ErrorReply", "E", "error (section 6)",
                fields=(Field("code", lo=0, hi=999, max_digits=3, label="error code"),
                        Field("message", text=True, tags=(" ",), optional=True, default=""))))
class ErrorReply(Reply):
    """``#E<code> <message>``: the device rejected a line or stopped for safety.

    code: an :class:`ErrorCode` (a plain int when a host reads a code it does not know);
    message: printable ASCII, short enough that the whole line fits in MAX_LINE_BYTES.
    Build it with :meth:`make`, which escapes and truncates any text.
    """

    code: int
    message: str

    def _validate(self):
        try:
            object.__setattr__(self, "code", ErrorCode(self.code))
        except ValueError:
            pass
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


@declare(_reply("AccelReading", "A", "accelerometer, body frame", units="mm/s^2",
                fields=(_ints("accel", "ax ay az", ACCEL_SCALE, "accel (m/s^2)"),)))
class AccelReading(Reply):
    """``#A<ax>,<ay>,<az>``: specific force (m/s^2) in the IMU's body frame; wire mm/s^2."""

    accel: tuple[float, float, float]


@declare(_reply("GyroReading", "G", "gyroscope, body frame", units="urad/s",
                fields=(_ints("omega_body", "gx gy gz", GYRO_SCALE, "omega_body (rad/s)"),)))
class GyroReading(Reply):
    """``#G<gx>,<gy>,<gz>``: body-frame angular rate (rad/s); wire urad/s."""

    omega_body: tuple[float, float, float]


@declare(_reply("EstimateReading", "K", "attitude estimate, scalar first", units="1e-6",
                fields=(_ints("quat_wxyz", "qw qx qy qz", QUAT_SCALE, "quat_wxyz"),)))
class EstimateReading(Reply):
    """``#K<qw>,<qx>,<qy>,<qz>``: the attitude estimate, scalar first; wire units of 1e-6."""

    quat_wxyz: tuple[float, float, float, float]


@declare(_reply("TableValue", "L", "yaw-table cell (i, j); `N` = no solution (the seed's -999)",
                units="mrad",
                fields=(Field("i", lo=0, label="table index i"),
                        Field("j", lo=0, label="table index j"),
                        Field("yaw", scale=MRAD_PER_RAD, null="N", unit="mrad",
                              label="yaw (rad)"))))
class TableValue(Reply):
    """``#L<i>,<j>,<yaw>``: yaw-table cell (i, j); yaw in rad (wire mrad), None = ``N``.

    ``N`` is the wire form of the table's "no solution" marker (the seed stored -999).
    """

    i: int
    j: int
    yaw: float | None


@declare(_reply("Telemetry", "S", "*extension*: telemetry (section 8)", syntax="#S...",
                extension=True,
                fields=(Field("t_device_us", lo=0, hi=_U63, unit="us", names=("t_us",)),
                        Field("state", enum=DeviceState),
                        _ints("quat_wxyz", "qw qx qy qz", QUAT_SCALE, "quat_wxyz", "1e-6"),
                        Field("counts", count=3, names=("n0", "n1", "n2"), unit="steps"),
                        Field("fifo_bytes", lo=0, names=("fifo",), unit="bytes"))))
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

    @classmethod
    def from_rotation(cls, t_device_us: int, state: DeviceState, rotation: Rotation,
                      counts, fifo_bytes: int) -> Telemetry:
        """Build from a scipy ``Rotation`` (platform -> base); the sign is chosen with w >= 0."""
        return cls.from_quat(t_device_us, state, rotation.as_quat(), counts, fifo_bytes)

    @classmethod
    def from_quat(cls, t_device_us: int, state: DeviceState, quat_xyzw, counts,
                  fifo_bytes: int) -> Telemetry:
        """``from_rotation`` of the ``Rotation`` that holds the unit quaternion ``quat_xyzw``
        (x, y, z, w; 4 floats), without asking it (scipy's ``as_quat`` costs ~5 µs)."""
        x, y, z, w = quat_xyzw
        if w < 0:
            x, y, z, w = -x, -y, -z, -w
        # an integer array's counts as plain ints (what the check makes of numpy integers,
        # without its per-item path)
        if hasattr(counts, "dtype") and counts.dtype.kind in "iu":
            counts = counts.tolist()
        return cls.of(t_device_us, state, (w, x, y, z), tuple(counts), fifo_bytes)

    @property
    def rotation(self) -> Rotation:
        """The estimate as a ``Rotation`` (re-normalised after the wire's quantisation)."""
        w, x, y, z = self.quat_wxyz
        return Rotation.from_quat([x, y, z, w])


@declare(_reply("ClockReply", "Q", "*extension*: clock reply (section 8)", units="us",
                extension=True,
                fields=(Field("tag", lo=0), Field("t_device_us", lo=0, hi=_U63,
                                                  names=("t_us",)))))
class ClockReply(Reply):
    """Extension ``#Q<tag>,<t_us>``: device clock (us) read when the ``Q<tag>`` arrived."""

    tag: int
    t_device_us: int


@declare(_reply("LostSteps", "W", "*extension*: lost steps found (section 8)",
                units="us, microsteps", extension=True,
                fields=(Field("t_device_us", lo=0, hi=_U63, names=("t_us",), unit="us"),
                        Field("actuator", lo=0, hi=2),
                        Field("microsteps", unit="microsteps"),
                        Field("repaired", lo=0, hi=1))))
class LostSteps(Reply):
    """Extension ``#W<t_us>,<actuator>,<microsteps>,<repaired>``: the device found that an
    actuator lost steps (``spmctl.estimation.loststeps``). t_device_us: device clock when it
    concluded (us); actuator: 0, 1, 2; microsteps: the estimated loss, rotor minus count
    (signed); repaired: 1 when the device corrected its count offset by it, 0 when the loss
    was not observable (then the pose from the counts is off by it).
    """

    t_device_us: int
    actuator: int
    microsteps: int
    repaired: int


REPLY_TYPES: tuple[type[Reply], ...] = (
    Finished, ErrorReply, AccelReading, GyroReading, EstimateReading, TableValue, Telemetry,
    ClockReply, LostSteps,
)
"""Every declared reply, in the order of docs/protocol.md."""


@dataclass(frozen=True)
class TextLine(Reply):
    """A line that does not start with ``#``: free text (e.g. the seed firmware's traces)."""

    text: str


@dataclass(frozen=True)
class BadReply(Reply):
    """A ``#`` line this module cannot read; ``reason`` says why."""

    text: str
    reason: str
