"""docs/protocol.md's command and reply tables, rendered from the message declarations.

``python -m spmctl.protocol.docs`` prints them; a test checks that the document holds exactly
these tables, so the specification cannot drift from the codec.
"""

from __future__ import annotations

from spmctl.protocol.messages import COMMAND_TYPES, REPLY_TYPES
from spmctl.protocol.schema import WIRE_INT_MAX, Message

__all__ = ["command_table", "reply_table"]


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


if __name__ == "__main__":  # pragma: no cover
    print(command_table())
    print(reply_table())
