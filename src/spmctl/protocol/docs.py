"""docs/protocol.md's command and reply tables, rendered from the message declarations.

``python -m spmctl.protocol.docs`` prints them; a test checks that the document holds exactly
these tables, so the specification cannot drift from the codec.
"""

from __future__ import annotations

from spmctl.protocol.framed import FRAME_MESSAGES
from spmctl.protocol.messages import COMMAND_TYPES, REPLY_TYPES
from spmctl.protocol.schema import WIRE_INT_MAX, Message

__all__ = ["command_table", "reply_table", "frame_table"]


def _num(k: int) -> str:
    return "2^31-1" if k == WIRE_INT_MAX else str(k)


def _syntax(spec: Message, lead: str = "") -> str:
    comps = spec.components()
    text = lead + "".join(f"{tag}<{name if lead else 'int'}>" for _, _, tag, name in comps)
    return text


def _parameters(spec: Message) -> str:
    comps = spec.components()
    if spec.syntax:
        return spec.syntax
    if not comps:
        return "none"
    if all(f.optional for f, *_ in comps):
        f = comps[0][0]
        return f"none or `<int>` {_num(f.lo)} ... {_num(f.hi)}"
    return f"`{_syntax(spec)}`"


def _prefix(spec: Message) -> str:
    if not spec.aliases:
        return f"`{spec.prefix}`"
    seen: dict[int, str] = {}
    for alias, value in spec.aliases:
        seen.setdefault(value, alias)
    canonical = set(seen.values())
    others = [a for a, _ in spec.aliases if a not in canonical]
    return " ".join(f"`{a}`" for a in seen.values()) + \
        (" (also " + " ".join(f"`{a}`" for a in others) + ")" if others else "")


def _states(spec: Message) -> str:
    if spec.states is None:
        return "any"
    return ", ".join(s.name for s in sorted(spec.states))


def _object(cls) -> str:
    attrs = ", ".join(f.attr for f in cls.spec.fields)
    return f"`{cls.__name__}({attrs})`"


def _row(*cells: str) -> str:
    return "|" + "|".join(f" {c} " if c else " " for c in cells) + "|"


def command_table() -> str:
    """Section 4's table: one row per declared command."""
    rows = ["| prefix | parameters | units | valid in | meaning | object |",
            "|---|---|---|---|---|---|"]
    for cls in COMMAND_TYPES:
        s = cls.spec
        rows.append(_row(_prefix(s), _parameters(s), s.units, _states(s), s.meaning,
                         _object(cls)))
    return "\n".join(rows) + "\n"


def reply_table() -> str:
    """Section 5's table: one row per declared reply."""
    rows = ["| line | meaning | wire units | object |", "|---|---|---|---|"]
    for cls in REPLY_TYPES:
        s = cls.spec
        line = s.syntax or _syntax(s, lead="#" + s.prefix)
        rows.append(_row(f"`{line}`", s.meaning, s.units, _object(cls)))
    return "\n".join(rows) + "\n"


_WIRE = {"B": "u8", "H": "u16", "I": "u32", "h": "i16", "i": "i32"}


def _frame_fields(spec: Message) -> str:
    out = []
    for f in spec.fields:
        if f.text:
            out.append(f"{f.attr} ({f.unit})")
        else:
            kind = _WIRE[f.wire]
            out.append(f"{f.attr} {f'{f.count}×' if f.count > 1 else ''}{kind}")
    return ", ".join(out)


def frame_table() -> str:
    """Section 11's table: one row per message of the board firmware's framed link."""
    rows = ["| id | direction | fields | meaning |", "|---|---|---|---|"]
    for s in FRAME_MESSAGES:
        way = "host -> board" if s.direction == "command" else "board -> host"
        rows.append(_row(f"{s.prefix} {s.name}", way, _frame_fields(s), s.meaning))
    rows.append(_row("(empty)", "board -> host", "",
                     "an acknowledgement: SEQ holds the next host number expected"))
    return "\n".join(rows) + "\n"


if __name__ == "__main__":  # pragma: no cover
    print(command_table())
    print(reply_table())
    print(frame_table())
