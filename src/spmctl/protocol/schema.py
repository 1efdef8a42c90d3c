"""Declaring a message once: its prefix, its fields with their scales and ranges, its states.

A ``Message`` is transport-neutral: it says *what* a message carries (typed fields, the integer
each value becomes on the wire, the states that accept it), and a codec says *how* it travels.
The text codec (``spmctl.protocol.text``) reads the declarations of ``spmctl.protocol.messages``
to parse and format lines, and ``spmctl.protocol.docs`` renders the tables of docs/protocol.md
from the same declarations. A framed binary protocol declares its messages with the same classes
(``Message.prefix`` then names its frame's type byte, ``Field.wire`` the packed integer type, e.g.
``"<i4"``) and brings its own codec.

``@declare(spec)`` turns a class into a frozen dataclass carrying ``spec``; its attributes must be
the declared fields, and its ``__post_init__`` checks each value against its field (SI value ->
wire integer in range), so a message object is always one the wire can carry.
"""

from __future__ import annotations

import dataclasses
import math
import operator
from dataclasses import dataclass
from functools import cached_property, partial
from enum import IntEnum
from typing import Any

__all__ = ["WIRE_INT_MIN", "WIRE_INT_MAX", "Field", "Message", "declare", "to_wire_int",
           "check_int", "check_vector"]

WIRE_INT_MIN = -(2**31)
"""Smallest integer any numeric field may carry (the MCU's 32-bit ``int``)."""
WIRE_INT_MAX = 2**31 - 1
"""Largest integer any numeric field may carry."""


def to_wire_int(value: float, scale: float, what: str) -> int:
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


_SAFE_MIN, _SAFE_MAX = WIRE_INT_MIN + 1.0, WIRE_INT_MAX - 1.0
"""Scaled values strictly inside these round into int32 (NaN and infinities never are)."""


def check_vector(values, n: int, scale: float, what: str) -> tuple[float, ...]:
    """``n`` real numbers, each of which fits the wire at ``scale``; returned as floats."""
    try:
        items = tuple(map(float, values))
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a sequence of {n} numbers, got {values!r}") from None
    if len(items) != n:
        raise ValueError(f"{what} must have {n} components, got {len(items)}: {values!r}")
    for i, v in enumerate(items):
        if not _SAFE_MIN < v * scale < _SAFE_MAX:  # the exact check words the error
            to_wire_int(v, scale, f"{what}[{i}]")
    return items


def check_int(value, lo: int, hi: int, what: str) -> int:
    """An integer (not a bool, not a float) in [lo, hi]."""
    if isinstance(value, bool):
        raise ValueError(f"{what} must be an integer, got {value!r}")
    try:
        k = operator.index(value)  # int and numpy integers, not floats
    except TypeError:
        raise ValueError(f"{what} must be an integer, got {value!r}") from None
    if not lo <= k <= hi:
        raise ValueError(f"{what} must be in [{lo}, {hi}], got {k}")
    return int(k)


@dataclass(frozen=True)
class Field:
    """One field of a message: an attribute of the message object and its wire form.

    attr: the attribute's name; count: 1 (a scalar) or the length of a tuple; scale: wire
    integer per SI unit for a real-valued field (the wire carries ``round(value * scale)``), None
    for an integer field (carried as is); lo, hi: the range of each wire integer; unit: the wire
    unit (``mrad``, ``us``; for the docs and error messages); label: the name in value errors
    (default ``attr``); names: each component's name in parse errors (default ``attr``); tags:
    the literal before each component in the text form (default: the message's separator
    between components); enum: an ``IntEnum`` the integer must name; null: the wire token of
    None (a nullable real); text: free printable text (rest of the line); optional: the field may
    be left off at the end of a line (then ``default``); max_digits: a narrower text form;
    wire: the packed integer type of a binary codec (``"<i4"``), unused by the text codec.
    """

    attr: str
    count: int = 1
    scale: float | None = None
    lo: int = WIRE_INT_MIN
    hi: int = WIRE_INT_MAX
    unit: str = ""
    label: str = ""
    names: tuple[str, ...] = ()
    tags: tuple[str, ...] = ()
    enum: type[IntEnum] | None = None
    null: str | None = None
    text: bool = False
    optional: bool = False
    default: Any = None
    max_digits: int | None = None
    wire: str = "<i4"

    @property
    def what(self) -> str:
        return self.label or self.attr

    def component_names(self) -> tuple[str, ...]:
        return self.names or (self.attr,) * self.count

    def check(self, value):
        """The attribute's value checked (and normalised) against this field; ValueError names
        the value that the wire cannot carry."""
        if self.text:
            return value
        if value is None and (self.null is not None or (self.optional and self.default is None)):
            return None
        if self.scale is not None:
            if self.count == 1:
                to_wire_int(value, self.scale, self.what)
                return float(value)
            return check_vector(value, self.count, self.scale, self.what)
        if self.enum is not None:
            # a member is its own value (what the enum's call returns for it, without the call)
            return value if type(value) is self.enum else self.enum(value)
        lo, hi = self.lo, self.hi
        if self.count == 1:
            # a plain int in range is what check_int returns for it
            if type(value) is int and lo <= value <= hi:
                return value
            return check_int(value, lo, hi, self.what)
        items = tuple(value)
        if len(items) != self.count:
            raise ValueError(f"{self.what} must have {self.count} components, got {value!r}")
        for c in items:  # plain ints in range come back as they are: no names to build
            if type(c) is not int or not lo <= c <= hi:
                return tuple(check_int(c, lo, hi, f"{self.what}[{i}]")
                             for i, c in enumerate(items))
        return items

    def checker(self):
        """``check`` as a function of the value alone, without the branches that cannot apply
        to this field (bound once per declaration: every message built runs it)."""
        if self.text or self.null is not None or self.optional:
            return self.check
        if self.scale is not None:
            if self.count == 1:
                return self.check
            return partial(check_vector, n=self.count, scale=self.scale, what=self.what)
        if self.enum is not None:
            enum = self.enum
            return lambda value: value if type(value) is enum else enum(value)
        lo, hi = self.lo, self.hi
        if self.count == 1:
            what = self.what
            return lambda value: value if type(value) is int and lo <= value <= hi else \
                check_int(value, lo, hi, what)
        count, check = self.count, self.check

        def check_ints(value):
            # a tuple of plain ints in range is what ``check`` returns for it
            if type(value) is tuple and len(value) == count:
                for c in value:
                    if type(c) is not int or not lo <= c <= hi:
                        return check(value)
                return value
            return check(value)

        return check_ints

    def to_wire(self, value) -> tuple:
        """The wire integers (or the null token, or the text) of a checked value."""
        if self.text or value is None:
            return (value if self.text else self.null,)
        values = (value,) if self.count == 1 else value
        scale = self.scale
        if scale is not None:
            return tuple([round(v * scale) for v in values])
        return tuple([int(v) for v in values])

    def from_wire(self, items: tuple):
        """The attribute's value from its wire components (integers, the null token, text)."""
        if self.text:
            return items[0] or ""
        if self.null is not None and items[0] == self.null:
            return None
        scale = self.scale
        values = [int(v) for v in items] if scale is None else [int(v) / scale for v in items]
        if self.enum is not None:
            values = [self.enum(v) for v in values]
        return values[0] if self.count == 1 else tuple(values)


@dataclass(frozen=True)
class Message:
    """One message, declared once: direction, prefix, fields, states, and its meaning.

    direction: "command" (host -> device) or "reply"; prefix: the first character of the text
    line (after ``#`` for replies) or a binary frame's type; aliases: other prefixes that read
    as this message, each mapped to the value of ``alias_field`` (the seed's motor tests);
    fields: in wire order; sep: the text form's separator between components without a tag;
    states: the device states that accept a command (None: any); target_state: the state a mode
    command enters; meaning, units, syntax: the doc table's columns (``syntax`` overrides the
    generated one); extension: not in the seed's protocol.
    """

    name: str
    direction: str
    prefix: str
    fields: tuple[Field, ...] = ()
    sep: str = ","
    aliases: tuple[tuple[str, int], ...] = ()
    alias_field: str = ""
    states: frozenset | None = None
    target_state: IntEnum | None = None
    meaning: str = ""
    units: str = ""
    syntax: str = ""
    extension: bool = False

    def __post_init__(self):
        if self.direction not in ("command", "reply"):
            raise ValueError(f"direction must be 'command' or 'reply', got {self.direction!r}")

    def components(self) -> list[tuple[Field, int, str, str]]:
        """Every wire component in order: (field, index in field, text tag, name)."""
        return list(self._components)

    @cached_property
    def _components(self) -> tuple[tuple[Field, int, str, str], ...]:
        out = []
        for f in self.fields:
            if f.attr == self.alias_field:
                continue
            for k, name in enumerate(f.component_names()):
                if f.tags:
                    tag = f.tags[k]
                else:
                    tag = "" if not out else self.sep
                out.append((f, k, tag, name))
        return tuple(out)


def declare(spec: Message):
    """Class decorator: a frozen dataclass whose attributes are ``spec``'s fields, checked."""

    def wrap(cls):
        cls.spec = spec
        cls.prefix = spec.prefix
        if spec.target_state is not None:
            cls.target_state = spec.target_state
        hook = cls.__dict__.get("_validate")

        checks = tuple((f.attr, f.checker()) for f in spec.fields)

        def __post_init__(self):
            # the instance's dict, read and written directly: what getattr and
            # object.__setattr__ do for these plain attributes (no slots, no descriptors)
            values = self.__dict__
            for attr, check in checks:
                values[attr] = check(values[attr])
            if hook is not None:
                hook(self)

        cls.__post_init__ = __post_init__
        for f in spec.fields:
            if f.optional:
                setattr(cls, f.attr, f.default)
        cls = dataclass(frozen=True)(cls)

        def of(*values):
            """``cls(*values)`` with every field given, in order: the same checks and the same
            object, without the dataclass __init__'s object.__setattr__ per field (for the
            messages built every tick)."""
            if len(values) != len(checks):
                return cls(*values)  # its TypeError
            obj = object.__new__(cls)
            d = obj.__dict__
            for (attr, check), value in zip(checks, values):
                d[attr] = check(value)
            if hook is not None:
                hook(obj)
            return obj

        cls.of = staticmethod(of)
        attrs = tuple(f.name for f in dataclasses.fields(cls))
        declared = tuple(f.attr for f in spec.fields)
        if attrs != declared:
            raise TypeError(f"{cls.__name__} has attributes {attrs}, its declaration {declared}")
        return cls

    return wrap

