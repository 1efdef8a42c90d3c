"""The serial protocol of the SPM device: the one parser and formatter both ends use.

The specification is ``docs/protocol.md``; this package is its executable form and the one
place where the protocol's constants live. Each message is declared once, in ``messages`` (its
prefix, fields with their wire scales and ranges, the states that accept it, its meaning), with
the machinery in ``schema``; the text codec (``text``) and the document's tables (``docs``) are
driven by those declarations. ``lines`` cuts byte streams into lines; ``constants`` holds the
limits, device states and error codes.

Units: the wire carries integers in milliradians (mrad) and milliradians per second (mrad/s),
as the seed's protocol defines; every object carries SI values (rad, rad/s, m/s^2). Parsing
never raises on bad input; constructing a message with a value the wire cannot carry raises
``ValueError`` naming the value.
"""

from spmctl.protocol.constants import (
    ACCEL_SCALE,
    BAUD,
    ERROR_DESCRIPTIONS,
    FIFO_CAPACITY_BYTES,
    FIFO_HIGH_WATER_BYTES,
    FIFO_LOW_WATER_BYTES,
    GYRO_SCALE,
    MAX_COMMAND_BYTES,
    MAX_LINE_BYTES,
    MAX_REPLY_BYTES,
    MAX_TELEMETRY_PERIOD_TICKS,
    MRAD_PER_RAD,
    OUT_OF_BOUNDS_MESSAGE,
    QUAT_SCALE,
    SEED_OUT_OF_BOUNDS_TEXT,
    WIRE_INT_MAX,
    WIRE_INT_MIN,
    XOFF,
    XON,
    DeviceState,
    ErrorCode,
)
from spmctl.protocol.lines import (
    FlowByte,
    LineSplitter,
    OverlongLine,
    RawLine,
    SplitEvent,
    split_lines,
)
from spmctl.protocol.messages import (
    COMMAND_TYPES,
    REPLY_TYPES,
    VALID_STATES,
    AccelReading,
    BadReply,
    ClockQuery,
    ClockReply,
    LostSteps,
    Command,
    DisableMotors,
    EnableMotors,
    EnterClosedLoop,
    EnterIdle,
    EnterOpenLoop,
    EnterPosition,
    EnterTest,
    ErrorReply,
    EstimateReading,
    Finished,
    GyroReading,
    Home,
    MovePosition,
    MoveTrajectory,
    PrintAccel,
    PrintEstimate,
    PrintGyro,
    PrintTable,
    PrintTableAt,
    Reply,
    TableValue,
    Telemetry,
    TelemetryRequest,
    TestMotor,
    TextLine,
    escape_text,
)
from spmctl.protocol.schema import Field, Message
from spmctl.protocol.text import (
    check_state,
    command_from_event,
    encode_command,
    encode_reply,
    fifo_overflow_error,
    format_command,
    format_reply,
    is_immediate,
    is_motion,
    is_valid_in,
    is_out_of_bounds,
    out_of_bounds_error,
    parse_command,
    parse_reply,
)

__all__ = [
    # constants
    "XON", "XOFF", "BAUD", "MAX_COMMAND_BYTES", "MAX_LINE_BYTES", "MAX_REPLY_BYTES",
    "FIFO_HIGH_WATER_BYTES", "FIFO_LOW_WATER_BYTES", "FIFO_CAPACITY_BYTES",
    "WIRE_INT_MIN", "WIRE_INT_MAX", "MRAD_PER_RAD", "QUAT_SCALE", "ACCEL_SCALE", "GYRO_SCALE",
    "MAX_TELEMETRY_PERIOD_TICKS", "OUT_OF_BOUNDS_MESSAGE", "SEED_OUT_OF_BOUNDS_TEXT",
    # enums
    "DeviceState", "ErrorCode", "ERROR_DESCRIPTIONS",
    # declarations
    "Field", "Message",
    # commands
    "Command", "EnableMotors", "DisableMotors", "Home", "EnterPosition", "EnterClosedLoop",
    "EnterOpenLoop", "EnterTest", "EnterIdle", "MovePosition", "MoveTrajectory", "TestMotor",
    "PrintAccel", "PrintGyro", "PrintEstimate", "PrintTable", "PrintTableAt",
    "TelemetryRequest", "ClockQuery", "COMMAND_TYPES", "VALID_STATES",
    # replies
    "Reply", "Finished", "ErrorReply", "Telemetry", "ClockReply", "LostSteps", "AccelReading",
    "GyroReading", "EstimateReading", "TableValue", "TextLine", "BadReply", "REPLY_TYPES",
    # functions
    "parse_command", "format_command", "encode_command", "parse_reply", "format_reply",
    "encode_reply", "is_valid_in", "check_state", "is_motion", "is_immediate",
    "out_of_bounds_error", "is_out_of_bounds", "fifo_overflow_error", "command_from_event",
    # line splitting
    "LineSplitter", "RawLine", "OverlongLine", "FlowByte", "SplitEvent", "split_lines",
    "escape_text",
]
