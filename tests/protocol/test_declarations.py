"""The protocol's one declaration per message drives the codec and docs/protocol.md's tables."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spmctl import protocol as P
from spmctl.protocol.docs import command_table, frame_table, reply_table
from spmctl.protocol.schema import Field, Message, declare

DOC = Path(__file__).resolve().parents[2] / "docs" / "protocol.md"


def test_the_documents_tables_are_the_declarations():
    text = DOC.read_text()
    assert command_table() in text, "docs/protocol.md section 4 differs from the declarations: " \
                                    "paste `python -m spmctl.protocol.docs`"
    assert reply_table() in text, "docs/protocol.md section 5 differs from the declarations"
    assert frame_table() in text, "docs/protocol.md section 11 differs from the declarations"


def test_every_message_is_declared_once_with_a_unique_wire_form():
    seen = {}
    for cls in P.COMMAND_TYPES:
        key = (cls.spec.prefix, len(cls.spec.components()))
        assert key not in seen, f"{cls.__name__} and {seen[key]} share a wire form"
        seen[key] = cls.__name__
        assert cls.prefix == cls.spec.prefix
    assert len({c.spec.prefix for c in P.REPLY_TYPES}) == len(P.REPLY_TYPES)
    # the state table is the declarations'
    assert P.VALID_STATES[P.MoveTrajectory] == {P.DeviceState.OPEN_LOOP,
                                                P.DeviceState.CLOSED_LOOP}
    assert P.VALID_STATES[P.Home] == set(P.DeviceState)
    assert P.Home.target_state is P.DeviceState.HOME


def test_a_class_whose_attributes_differ_from_its_declaration_is_refused():
    spec = Message("Probe", "reply", "Z", fields=(Field("a"), Field("b")))
    with pytest.raises(TypeError, match="declaration"):
        @declare(spec)
        class Probe(P.Reply):
            a: int


def _value(f: Field, draw):
    if f.scale is not None:
        lim = (2**31 - 1) / f.scale
        one = st.floats(-lim, lim, allow_nan=False)
        return draw(one) if f.count == 1 else tuple(draw(one) for _ in range(f.count))
    one = st.integers(f.lo, min(f.hi, 2**31 - 1))
    if f.enum is not None:
        one = st.sampled_from(list(f.enum))
    return draw(one) if f.count == 1 else tuple(draw(one) for _ in range(f.count))


@st.composite
def _messages(draw, types):
    cls = draw(st.sampled_from([t for t in types if t is not P.ErrorReply]))
    return cls(**{f.attr: _value(f, draw) for f in cls.spec.fields})


def _close(a, b, f: Field):
    if f.scale is None or a is None:
        return a == b
    xs = (a,) if f.count == 1 else a
    ys = (b,) if f.count == 1 else b
    return all(math.isclose(x, y, abs_tol=0.5 / f.scale + 1e-9 * abs(x)) for x, y in zip(xs, ys))


@settings(max_examples=300, deadline=None)
@given(_messages(P.COMMAND_TYPES))
def test_every_declared_command_survives_the_wire(cmd):
    back = P.parse_command(P.format_command(cmd))
    assert type(back) is type(cmd), (cmd, back)
    for f in cmd.spec.fields:
        assert _close(getattr(cmd, f.attr), getattr(back, f.attr), f)
    assert P.format_command(back) == P.format_command(cmd)  # canonical form is a fixed point


@settings(max_examples=300, deadline=None)
@given(_messages(P.REPLY_TYPES))
def test_every_declared_reply_survives_the_wire(reply):
    back = P.parse_reply(P.encode_reply(reply))
    assert type(back) is type(reply), (reply, back)
    for f in reply.spec.fields:
        assert _close(getattr(reply, f.attr), getattr(back, f.attr), f)


def test_the_codec_writes_what_the_seed_documents():
    # hand-written wire forms (docs/protocol.md and the thesis appendix), not the codec's output
    assert P.format_command(P.MoveTrajectory((0.1, -0.02, 0.0), (0.0, 0.5, -1.0))) == \
        "MY100P-20R0y0p500r-1000"
    assert P.format_command(P.TestMotor(2)) == "2"
    assert P.parse_command("@") == P.TestMotor(2)
    assert P.format_command(P.TelemetryRequest()) == "S"
    assert P.format_command(P.ClockQuery()) == "Q0"
    assert P.format_reply(P.TableValue(3, 4, None)) == "#L3,4,N"
    assert P.format_reply(P.ErrorReply(3, "")) == "#E3"
