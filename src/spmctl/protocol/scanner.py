"""The lenient reading of a command line's parameters, for the text codec (``text``).

``parse_command`` reads the host's tight form by its patterns; any other line (blanks between
tokens, signs, leading zeros, optional fields, the motor tests' aliases, or an error to word)
is read here: a cursor over the text after the prefix, one field component after another, each
error the ``ErrorReply`` the device prints for the line.
"""

from __future__ import annotations

import re

from spmctl.protocol.constants import ErrorCode
from spmctl.protocol.messages import COMMAND_TYPES, Command, ErrorReply, escape_text
from spmctl.protocol.schema import Field

__all__: list[str] = []  # the text codec's internals

_WS = " \t"
_EXCERPT_CHARS = 24


def _excerpt(data: bytes | str) -> str:
    """A short, quoted, printable rendering of (the start of) a line for error messages."""
    text = data.decode("latin-1") if isinstance(data, (bytes, bytearray)) else data
    cut = len(text) > _EXCERPT_CHARS
    text = escape_text(text[:_EXCERPT_CHARS])
    return f'"{text}..."' if cut else f'"{text}"'


def _err(code: ErrorCode, detail: str, line) -> ErrorReply:
    """``detail`` must be printable ASCII already; the excerpt of ``line`` is escaped here."""
    return ErrorReply._fit(code, f"{detail} in {_excerpt(line)}")


class _Fail(Exception):
    """Internal: carries an ErrorReply out of nested parsing; never escapes parse_command."""

    def __init__(self, reply: ErrorReply):
        self.reply = reply


class _Scanner:
    """Cursor over a command's text after its prefix; ``line`` is quoted in its errors."""

    def __init__(self, text: str, line: str):
        self.text = text
        self.line = line
        self.pos = 0

    def at_end(self) -> bool:
        while self.pos < len(self.text) and self.text[self.pos] in _WS:
            self.pos += 1
        return self.pos >= len(self.text)

    def peek(self) -> str:
        return "" if self.at_end() else self.text[self.pos]

    def fail(self, code: ErrorCode, detail: str):
        raise _Fail(_err(code, detail, self.line))

    def describe(self) -> str:
        ch = self.peek()
        return "end of line" if ch == "" else f"'{escape_text(ch)}'"

    def tag(self, tag: str, or_end: bool = False) -> None:
        if not tag:
            return
        if self.peek() == tag:
            self.pos += 1
            return
        alt = " or end of line" if or_end else ""
        self.fail(ErrorCode.MALFORMED, f"expected '{tag}'{alt}, got {self.describe()}")

    def integer(self, field: Field, name: str) -> int:
        """``[+-]?[0-9]+`` after optional whitespace, in the field's range."""
        self.at_end()
        m = _INT_AT.match(self.text, self.pos)
        if m is None:
            self.fail(ErrorCode.MALFORMED,
                      f"expected an integer for {name}, got {self.describe()}")
        self.pos = m.end()
        value = int(m.group())
        if not field.lo <= value <= field.hi:
            unit = f" {field.unit}" if field.unit else ""
            self.fail(ErrorCode.OUT_OF_RANGE,
                      f"{name} = {value}{unit} outside [{field.lo}, {field.hi}]")
        return value

    def end(self) -> None:
        if not self.at_end():
            self.fail(ErrorCode.MALFORMED, f"unexpected {self.describe()}")


_INT_AT = re.compile(r"[+-]?[0-9]+")


def _by_prefix() -> dict[str, list[type[Command]]]:
    out: dict[str, list[type[Command]]] = {}
    for cls in COMMAND_TYPES:
        for p in [cls.spec.prefix] + [a for a, _ in cls.spec.aliases]:
            if cls not in out.setdefault(p, []):
                out[p].append(cls)
    for group in out.values():  # shortest first: a longer form extends a shorter one (M)
        group.sort(key=lambda c: len(c.spec.components()))
    return out


_COMMANDS = _by_prefix()


def _build(cls: type[Command], values: list[int], prefix: str) -> Command:
    spec = cls.spec
    kwargs, k = {}, 0
    for f in spec.fields:
        if f.attr == spec.alias_field:
            kwargs[f.attr] = dict(spec.aliases)[prefix]
            continue
        items = values[k:k + f.count]
        k += f.count
        kwargs[f.attr] = f.from_wire(tuple(items)) if items else f.default
    return cls(**kwargs)


def _parse_fields(group: list[type[Command]], prefix: str, sc: _Scanner) -> Command:
    values: list[int] = []
    done = 0
    for n, cls in enumerate(group):
        comps = cls.spec.components()
        if not comps and sc.peek():
            sc.fail(ErrorCode.MALFORMED, f"command '{prefix}' takes no parameters")
        for j, (f, _, tag, name) in enumerate(comps[done:]):
            if f.optional and sc.at_end():
                return _build(cls, values, prefix)
            sc.tag(tag, or_end=(n > 0 and j == 0))
            values.append(sc.integer(f, name))
        done = len(comps)
        if sc.at_end() or n == len(group) - 1:
            sc.end()
            return _build(cls, values, prefix)
    raise AssertionError("unreachable")  # pragma: no cover
