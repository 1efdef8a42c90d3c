"""Every message of our board firmware's framed link (docs/protocol.md section 11), declared once.

The board (MicroPython, ``spmctl/device/board/spm_fw.py``) cannot import this module, so it
states the same ids and layouts as its own constants; tests check the two agree field by field
(``tests/host/test_frames.py``), and docs/protocol.md's table is rendered from here
(``spmctl.protocol.docs``). ``Message.prefix`` is the payload's first byte (the message id),
``Field.wire`` the packed type of each field (struct codes, little-endian); a ``text`` field is
the rest of the payload.
"""

from __future__ import annotations

from spmctl.protocol.schema import Field, Message

__all__ = ["FRAME_MESSAGES", "frame_message", "wire_format"]


def _f(attr: str, wire: str, count: int = 1, unit: str = "") -> Field:
    return Field(attr, count=count, wire=wire, unit=unit)


def _rest(attr: str, unit: str) -> Field:
    return Field(attr, text=True, unit=unit)


def _cmd(name, mid, meaning, fields=()) -> Message:
    return Message(name, "command", f"0x{mid:02X}", fields=fields, meaning=meaning)


def _reply(name, mid, meaning, fields=()) -> Message:
    return Message(name, "reply", f"0x{mid:02X}", fields=fields, meaning=meaning)


FRAME_MESSAGES: tuple[Message, ...] = (
    _cmd("IDENTIFY", 0x01, "ask for the identity text from `offset`", (_f("offset", "H"),)),
    _reply("IDENTITY", 0x81, "a chunk (<= 160 bytes) of a JSON object: version and constants",
           (_f("offset", "H"), _f("total", "H"), _rest("text", "ASCII"))),
    _cmd("CLOCK", 0x02, "clock query", (_f("tag", "I"),)),
    _reply("CLOCK", 0x82, "the MCU's `ticks_us` (wraps at `ticks_period`)",
           (_f("tag", "I"), _f("ticks_us", "I", unit="us"))),
    _cmd("ENABLE", 0x03, "enable the drivers, at once; clears a latched fault"),
    _cmd("DISABLE", 0x04, "stop and disable, at once; empties the queue"),
    _cmd("ESTOP", 0x05, "stop and disable, at once; latches fault 5"),
    _cmd("SLOT", 0x06, "steps of each motor in that 20 ms slot of the board's clock",
         (_f("slot", "I"), _f("steps", "h", 3, "microsteps"))),
    _cmd("PING", 0x07, "keeps the link alive"),
    _cmd("RESEND", 0x08, "send the report of `slot` again (the board keeps its last "
         "`report_keep`, 16 = 320 ms); GONE when it is not kept", (_f("slot", "I"),)),
    _reply("REPORT", 0x83, "one per slot (docs/device.md); kept for RESEND",
           (_f("slot", "I"), _f("t_us", "I", unit="us"), _f("counts", "i", 3, "microsteps"),
            _f("flags", "B"), _f("fault", "B"), _f("queued", "B"), _f("words", "H"),
            _f("n", "B"), _rest("fifo", "n x 7 bytes: LSM6DSO tag + X, Y, Z int16"))),
    _reply("REFUSED", 0x84, "1 sequence, 2 too many steps, 3 queue full, 4 not enabled; "
           "the motors stop", (_f("reason", "B"), _f("slot", "I"))),
    _reply("ERROR", 0x85, "1 unknown message, 2 bad length; nothing done",
           (_f("code", "B"), _f("id", "B"))),
    _reply("GONE", 0x86, "the report of `slot` is not kept (any more, or yet); `newest` is "
           "the board's latest report", (_f("slot", "I"), _f("newest", "I"))),
)
"""The framed messages, host -> board ("command") and board -> host ("reply")."""


def frame_message(name: str, direction: str) -> Message:
    """The declaration of ``name`` (``CLOCK`` exists in both directions)."""
    for m in FRAME_MESSAGES:
        if m.name == name and m.direction == direction:
            return m
    raise KeyError(f"no {direction} {name!r} in the framed link")


def wire_format(spec: Message) -> str:
    """The ``struct`` format of the message's fixed part, id byte included (``<B...``)."""
    return "<B" + "".join(f.wire * f.count for f in spec.fields if not f.text)
