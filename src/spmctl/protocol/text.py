"""The text codec: one ASCII line per message, driven by the declarations of ``messages``.

Commands are read leniently (spaces and tabs between tokens, a sign on any number, leading
zeros) and written canonically; replies are written by the device and read strictly. Parsing
never raises on bad input: :func:`parse_command` returns a command or the :class:`ErrorReply`
the device prints for the line, :func:`parse_reply` returns a reply (with :class:`BadReply` for
a ``#`` line it cannot read). Units: the wire carries integers (mrad, mrad/s, ...), the objects
SI values; the conversion is the fields' ``scale`` and happens here and nowhere else.
"""

from __future__ import annotations

import re

from spmctl.protocol.constants import (
    MAX_LINE_BYTES,
    OUT_OF_BOUNDS_MESSAGE,
    SEED_OUT_OF_BOUNDS_TEXT,
    DeviceState,
    ErrorCode,
)
from spmctl.protocol.lines import OverlongLine, RawLine, SplitEvent
from spmctl.protocol.messages import (
    COMMAND_TYPES,
    REPLY_TYPES,
    VALID_STATES,
    BadReply,
    ClockQuery,
    Command,
    ErrorReply,
    MovePosition,
    MoveTrajectory,
    Reply,
    TextLine,
    escape_text,
)
from spmctl.protocol.scanner import (
    _COMMANDS,
    _EXCERPT_CHARS,
    _WS,
    _err,
    _excerpt,
    _Fail,
    _parse_fields,
    _Scanner,
)
from spmctl.protocol.schema import WIRE_INT_MAX, WIRE_INT_MIN, Field

__all__ = [
    "parse_command", "format_command", "encode_command", "parse_reply", "format_reply",
    "encode_reply", "is_valid_in", "check_state", "is_motion", "is_immediate",
    "out_of_bounds_error", "fifo_overflow_error", "command_from_event",
]



# --------------------------------------------------------------------------------------------
# States
# --------------------------------------------------------------------------------------------


def is_valid_in(command: Command, state: DeviceState) -> bool:
    """True when ``command`` is accepted in ``state`` (see :data:`VALID_STATES`)."""
    return DeviceState(state) in VALID_STATES[type(command)]


def check_state(command: Command, state: DeviceState) -> ErrorReply | None:
    """None when ``command`` is valid in ``state``, else the ``#E7`` error line to print."""
    if type(state) is not DeviceState:  # a member already is its own value (no enum call)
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


def out_of_bounds_error() -> ErrorReply:
    """The ``#E8`` line the device prints when it stops at the workspace boundary."""
    return ErrorReply(ErrorCode.OUT_OF_BOUNDS, OUT_OF_BOUNDS_MESSAGE)


def is_out_of_bounds(reply) -> bool:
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


_BAD_BYTE = re.compile(rb"[^\t\x20-\x7e]")
"""A byte no command line may hold: outside ASCII, or a control byte other than tab."""


def _fast_patterns() -> dict[str, list[tuple]]:
    """Per prefix: (class, pattern of its tight form, fields) for the commands without
    optional or aliased fields. The tight form (tags and integers, no blanks) is what the
    host sends; a line that matches it is the command the scanner would read, provided its
    integers lie in range (else the scanner words the error)."""
    out: dict[str, list[tuple]] = {}
    for cls in COMMAND_TYPES:
        spec = cls.spec
        if spec.alias_field or "_validate" in vars(cls) or any(
                f.optional or f.text or f.null is not None or f.enum is not None
                for f in spec.fields):
            continue
        body = "".join(re.escape(tag) + r"([+-]?[0-9]+)" for _, _, tag, _ in spec.components())
        out.setdefault(spec.prefix, []).append(
            (cls, re.compile(re.escape(spec.prefix) + body), _int_fields(spec.fields)))
    return out


def _fast_byte_patterns() -> dict[bytes, list[tuple]]:
    """``_FAST`` on bytes: a line of bytes in its tight form is ASCII tags and digits, what the
    checks before the pattern (bytes, blanks, decoding) would pass unchanged."""
    return {prefix.encode(): [(cls, re.compile(pattern.pattern.encode()), fields)
                              for cls, pattern, fields in group]
            for prefix, group in _fast_patterns().items()}


def _int_fields(fields) -> tuple:
    """(attr, first group, last group + 1, scale, lo, hi, count) per field of integers."""
    out, k = [], 0
    for f in fields:
        out.append((f.attr, k, k + f.count, f.scale, f.lo, f.hi, f.count))
        k += f.count
    return tuple(out)


def _checked(cls, kwargs: dict):
    """A message object from values its declaration's checks have been seen to pass (wire
    integers in range, read back as ``Field.from_wire`` reads them): built without running
    them again. Only for declarations without a ``_validate`` hook."""
    obj = object.__new__(cls)
    obj.__dict__.update(kwargs)  # what object.__setattr__ per attribute does, in one call
    return obj


def _fast_build(cls: type[Command], fields, groups: tuple) -> Command | None:
    """The command of a tight-form match, or None when an integer is out of its range."""
    ints = list(map(int, groups))
    kwargs = {}
    for attr, a, b, scale, lo, hi, count in fields:
        items = ints[a:b]
        if not (lo <= min(items) and max(items) <= hi):
            return None
        if scale is not None:  # Field.from_wire
            items = [v / scale for v in items]
        kwargs[attr] = items[0] if count == 1 else tuple(items)
    return _checked(cls, kwargs)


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
    if type(line) is bytes:  # the host's tight form first: no copy, no decoding
        data = _strip_terminator(line)
        fast = _FAST_BYTES.get(data[:1]) if len(data) <= MAX_LINE_BYTES else None
        for cls, pattern, fields in fast or ():
            m = pattern.fullmatch(data)
            if m is not None:
                cmd = _fast_build(cls, fields, m.groups())
                if cmd is not None:
                    return cmd
                break  # out of range: the reading below words the error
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
    bad = _BAD_BYTE.search(data)
    if bad is not None:
        col = bad.start()
        b = data[col]
        if b >= 0x80:
            return _err(ErrorCode.NON_ASCII, f"non-ASCII byte 0x{b:02x} at column {col}", data)
        return _err(ErrorCode.NON_ASCII, f"control byte 0x{b:02x} at column {col}", data)
    text = data.decode("ascii").strip(_WS)
    if not text:
        return ErrorReply(ErrorCode.EMPTY_LINE, "empty line")
    prefix = text[0]
    fast = _FAST.get(text[0])
    if fast is not None:  # the canonical form of a valid command: no scanner needed
        for cls, pattern, fields in fast:
            m = pattern.fullmatch(text)
            if m is not None:
                cmd = _fast_build(cls, fields, m.groups())
                if cmd is not None:
                    return cmd
                break
    group = _COMMANDS.get(prefix)
    if group is None:
        return _err(ErrorCode.UNKNOWN_COMMAND, f"unknown command '{prefix}'", text)
    try:
        return _parse_fields(group, prefix, _Scanner(text[1:], text))
    except _Fail as fail:
        return fail.reply


_FAST = _fast_patterns()
_FAST_BYTES = _fast_byte_patterns()


def _layout(spec) -> tuple:
    """(attr, field, tags, skip_when_empty) per field of the text form, cached per message."""
    lay = _LAYOUTS.get(spec.name)
    if lay is None:
        comps = iter(spec.components())
        lay = tuple((f.attr, f, tuple(next(comps)[2] for _ in range(f.count)), f.optional)
                    for f in spec.fields if f.attr != spec.alias_field)
        _LAYOUTS[spec.name] = lay
    return lay


_LAYOUTS: dict[str, tuple] = {}


def _template(spec) -> tuple | None:
    """For a message whose fields are all numbers that are always there: its text form as a
    %-template (each tag, then the integer) and (attr, count, scale) per field; else None."""
    plan = _TEMPLATES.get(spec.name, _UNPLANNED)
    if plan is not _UNPLANNED:  # one lookup per message formatted
        return plan
    lay = _layout(spec)
    plan = None
    if not any(optional or f.text or f.null is not None for _, f, _, optional in lay):
        template = "".join(tag.replace("%", "%%") + "%s" for _, _, tags, _ in lay
                           for tag in tags)
        plan = (template, tuple((attr, f.count, f.scale) for attr, f, _, _ in lay))
    _TEMPLATES[spec.name] = plan
    return plan


_TEMPLATES: dict[str, tuple | None] = {}
_UNPLANNED = object()


def _format(spec, obj) -> str:
    plan = _template(spec)
    if plan is not None:  # Field.to_wire of each field, filled into the text form at once
        template, fields = plan
        wire = []
        for attr, count, scale in fields:
            value = getattr(obj, attr)
            if count == 1:  # a scalar without a list of one
                wire.append(int(value) if scale is None else round(value * scale))
            elif scale is not None:
                wire += [round(v * scale) for v in value]
            else:
                wire += map(int, value)
        return template % tuple(wire)
    out = []
    for attr, f, tags, optional in _layout(spec):
        value = getattr(obj, attr)
        if optional and (value is None or (f.text and not value)):
            continue
        out += [f"{tag}{v}" for tag, v in zip(tags, f.to_wire(value))]
    return "".join(out)


def format_command(command: Command) -> str:
    """The canonical wire text of a command, without terminator.

    Canonical: no whitespace, no ``+`` signs, no leading zeros, fields in the documented order,
    the digit form of the motor tests, ``Q`` always with its tag. Values are rounded to the
    nearest integer mrad (mrad/s), ties to even.
    """
    spec = getattr(type(command), "spec", None)
    if not isinstance(command, Command) or spec is None:
        raise TypeError(f"not a protocol command: {command!r}")
    if spec.alias_field:
        value = getattr(command, spec.alias_field)
        return next(a for a, v in spec.aliases if v == value) + _format(spec, command)
    return spec.prefix + _format(spec, command)


def encode_command(command: Command) -> bytes:
    """The bytes to write for a command: canonical text and ``\\n``."""
    return format_command(command).encode("ascii") + b"\n"


# --------------------------------------------------------------------------------------------
# Parsing and formatting replies
# --------------------------------------------------------------------------------------------


def _component_pattern(f: Field) -> str:
    if f.text:
        return "(.*)"
    if f.null is not None:
        return f"({re.escape(f.null)}|[+-]?\\d+)"
    if f.lo >= 0 or f.enum is not None:
        return f"(\\d{{1,{f.max_digits}}})" if f.max_digits else r"(\d+)"
    return r"([+-]?\d+)"


def _reply_pattern(cls) -> re.Pattern:
    parts = [re.escape("#" + cls.spec.prefix)]
    for f, _, tag, _ in cls.spec.components():
        piece = re.escape(tag) + _component_pattern(f)
        parts.append(f"(?:{piece})?" if f.optional else piece)
    return re.compile("".join(parts))


def _reply_slices(cls) -> tuple:
    """(attr, field, first group, last group + 1, wire range) per field of a reply's pattern;
    the range is that of ``Field.check`` (None: no integers to check, or ``check`` does more
    than a range)."""
    out, k = [], 0
    for f in cls.spec.fields:
        if f.text or f.enum is not None:
            bounds = None
        elif f.scale is not None:
            bounds = (WIRE_INT_MIN, WIRE_INT_MAX)  # what to_wire_int allows
        else:
            bounds = (f.lo, f.hi)
        out.append((f.attr, f, k, k + f.count, bounds))
        k += f.count
    return tuple(out)


def _numeric_plan(cls) -> tuple | None:
    """(attr, first group, last group + 1, scale, lo, hi, enum members by value, count) per
    field of a reply whose fields are all integers that are always there (their wire range as
    ``_reply_slices`` says); None for the others."""
    if "_validate" in vars(cls) or any(f.text or f.null is not None or f.optional
                                       for f in cls.spec.fields):
        return None
    out = []
    for attr, f, a, b, bounds in _reply_slices(cls):
        members = None if f.enum is None else {int(m): m for m in f.enum}
        lo, hi = bounds if bounds is not None else (None, None)
        out.append((attr, a, b, f.scale, lo, hi, members, f.count))
    return tuple(out)


_REPLIES = {cls.spec.prefix: (cls, _reply_pattern(cls), _reply_slices(cls),
                              "_validate" not in vars(cls), _numeric_plan(cls))
            for cls in REPLY_TYPES}

_NUMERIC_BYTES = {("#" + prefix).encode(): (cls, re.compile(pattern.pattern.encode()), numeric)
                  for prefix, (cls, pattern, _, _, numeric) in _REPLIES.items()
                  if numeric is not None}
"""The numeric replies' patterns on bytes: a line of bytes that matches is ASCII digits and
tags, which decoding and stripping (``parse_reply``'s first steps) would leave as they are."""


def _numeric_reply(cls, plan: tuple, groups: tuple) -> Reply | None:
    """The reply of a numeric pattern's match when every value is one its checks pass (what
    the general reading below gives then), else None."""
    ints = list(map(int, groups))
    kwargs = {}
    for attr, a, b, scale, lo, hi, members, count in plan:
        if count == 1:  # a scalar: the steps below on the value itself
            v = ints[a]
            if members is not None:
                v = members.get(v)
                if v is None:
                    return None
            elif not lo <= v <= hi:
                return None
            elif scale is not None:
                v = v / scale
            kwargs[attr] = v
            continue
        items = ints[a:b]
        if members is not None:
            items = [members.get(v) for v in items]
            if None in items:
                return None
        elif not (lo <= min(items) and max(items) <= hi):
            return None
        elif scale is not None:
            items = [v / scale for v in items]
        kwargs[attr] = tuple(items)
    return _checked(cls, kwargs)


def _in_range(items: tuple, f: Field, bounds) -> bool:
    """True when ``Field.check`` would pass the value read from ``items`` unchanged."""
    if bounds is None:
        return f.enum is not None  # read as the enum already; text goes through the checks
    if f.null is not None and items[0] == f.null:
        return True
    ints = [int(v) for v in items]
    return bounds[0] <= min(ints) and max(ints) <= bounds[1]


def parse_reply(line: bytes | bytearray | str) -> Reply:
    """Parse one device -> host line; never raises on any content.

    ``line`` may carry its terminator; trailing spaces and tabs are ignored. Lines that do not
    start with ``#`` are :class:`TextLine`; ``#`` lines that do not match a known reply are
    :class:`BadReply`. Bytes outside ASCII are kept as backslash escapes in the text.
    """
    if type(line) is bytes:  # a numeric reply first (telemetry: one per tick), undecoded
        data = _strip_terminator(line)
        fast = _NUMERIC_BYTES.get(data[:2])
        if fast is not None:
            cls, pattern, numeric = fast
            m = pattern.fullmatch(data)
            if m is not None:
                reply = _numeric_reply(cls, numeric, m.groups())
                if reply is not None:
                    return reply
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
    kind = text[1:2]
    entry = _REPLIES.get(kind)
    if entry is None:
        return BadReply(text, "unknown reply")
    cls, pattern, slices, plain, numeric = entry
    m = pattern.fullmatch(text)
    if m is None:
        return BadReply(text, f"malformed #{kind} reply")
    groups = m.groups()
    if numeric is not None:
        reply = _numeric_reply(cls, numeric, groups)
        if reply is not None:
            return reply
    try:
        kwargs = {}
        for attr, f, a, b, bounds in slices:
            items = groups[a:b]
            if f.optional and items[0] is None:
                kwargs[attr] = f.default
                plain = False
            else:
                kwargs[attr] = f.from_wire(items)
                plain = plain and _in_range(items, f, bounds)
        return _checked(cls, kwargs) if plain else cls(**kwargs)
    except ValueError as exc:  # out-of-range numbers, unknown state, non-printable message
        return BadReply(text, str(exc))


def format_reply(reply: Reply) -> str:
    """The wire text of a reply, without terminator (integers rounded, ties to even)."""
    if isinstance(reply, (TextLine, BadReply)):
        return escape_text(reply.text)
    spec = getattr(type(reply), "spec", None)
    if not isinstance(reply, Reply) or spec is None:
        raise TypeError(f"not a protocol reply: {reply!r}")
    return "#" + spec.prefix + _format(spec, reply)


def encode_reply(reply: Reply) -> bytes:
    """The bytes the device writes for a reply: its text and ``\\n``."""
    return format_reply(reply).encode("ascii") + b"\n"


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

