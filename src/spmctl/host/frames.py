"""The host's side of the board firmware's framed link (spec: the header of
``spmctl/device/board/spm_link.py`` and ``spm_fw.py``, docs/protocol.md section 9).

Frame: LEN SEQ PAYLOAD CRC_HI CRC_LO SYNC, CRC-16/CCITT-FALSE over LEN, SEQ and the payload
(here ``binascii.crc_hqx``; the firmware has its own table-driven one, tested against this).
Message ids, fault codes and the report layout are read from the firmware's own source, so
they are defined once.
"""

from __future__ import annotations

import binascii
import json
import struct
from dataclasses import dataclass
from functools import lru_cache

from spmctl.protocol.framed import frame_message, wire_format

__all__ = ["SYNC", "crc16", "encode_frame", "FrameDecoder", "fw_constants", "Identity",
           "ClockTime", "Report", "Refused", "FwError", "Gone", "Ack", "decode_payload", "describe",
           "msg_identify", "msg_clock", "msg_enable", "msg_disable", "msg_estop", "msg_slot",
           "msg_ping", "msg_resend", "fault_name", "refuse_name", "parse_identity"]

SYNC = 0x7E
MIN_FRAME = 5
MAX_FRAME = 255
SEQ_MARK = 0x10


def crc16(data: bytes) -> int:
    return binascii.crc_hqx(bytes(data), 0xFFFF)


_TRAILER = struct.Struct(">HB")
"""CRC_HI CRC_LO SYNC."""


def encode_frame(seq: int, payload: bytes) -> bytes:
    if len(payload) > MAX_FRAME - MIN_FRAME:
        raise ValueError(f"payload of {len(payload)} bytes does not fit a frame")
    head = bytes((len(payload) + MIN_FRAME, SEQ_MARK | (seq & 0x0F))) + payload
    return head + _TRAILER.pack(binascii.crc_hqx(head, 0xFFFF), SYNC)


@lru_cache(maxsize=1)
def fw_constants() -> dict:
    """The firmware's message ids, codes and layouts, from its source (``spm_fw``)."""
    from spmctl.device.board_runtime import load_board, micropython_module, ticks_module

    mods = load_board({"micropython": micropython_module(),
                       "time": ticks_module(lambda: 0.0)},
                      names=("spm_regs", "spm_board", "spm_link", "spm_imu", "spm_steps",
                             "spm_fw"))
    fw = mods["spm_fw"]
    out = {k: v for k, v in vars(fw).items() if k.isupper() and isinstance(v, (int, str))}
    out["MAX_STEPS_PER_SLOT"] = mods["spm_board"].MAX_STEPS_PER_SLOT
    return out


def _names(prefix: str) -> dict[int, str]:
    c = fw_constants()
    return {v: k[len(prefix):].lower() for k, v in c.items() if k.startswith(prefix)}


def fault_name(code: int) -> str:
    return _names("F_").get(code, f"fault {code}")


def refuse_name(code: int) -> str:
    return _names("REFUSE_").get(code, f"reason {code}")


class FrameDecoder:
    """Splits received bytes into frames: ``feed(data)`` -> [(seq, payload)]; a bad frame is
    counted and skipped up to the next SYNC (the firmware's resync rule)."""

    def __init__(self):
        self.buf = bytearray()
        self.bad_frames = 0
        self.frames = 0
        self._syncing = False

    def feed(self, data: bytes) -> list[tuple[int, bytes]]:
        self.buf += data
        out = []
        b = self.buf
        i = 0
        while i < len(b):
            if self._syncing:
                if b[i] == SYNC:
                    self._syncing = False
                i += 1
                continue
            if len(b) - i < MIN_FRAME:
                break
            ln = b[i]
            if ln < MIN_FRAME:
                self.bad_frames += 1
                self._syncing = True
                continue
            if len(b) - i < ln:
                break
            frame = bytes(b[i:i + ln])
            if frame[-1] != SYNC or frame[1] & 0xF0 != SEQ_MARK or \
                    crc16(frame[:-3]) != int.from_bytes(frame[-3:-1], "big"):
                self.bad_frames += 1
                self._syncing = True
                continue
            self.frames += 1
            out.append((frame[1] & 0x0F, frame[2:-3]))
            i += ln
        del b[:i]
        return out


# ---------------------------------------------------------------------------- host -> MCU
@lru_cache(maxsize=None)
def _layout(name: str, direction: str) -> tuple[struct.Struct, int]:
    """The fixed part's packing and the id of a declared message (``spmctl.protocol.framed``)."""
    spec = frame_message(name, direction)
    return struct.Struct(wire_format(spec)), int(spec.prefix, 16)


def _pack(name: str, *values) -> bytes:
    """A host -> board message from its declaration."""
    packing, mid = _layout(name, "command")
    return packing.pack(mid, *values)


def _unpack(name: str, payload: bytes) -> tuple:
    """The fixed fields of a board -> host message (without the id), from its declaration."""
    return _layout(name, "reply")[0].unpack_from(payload)[1:]


def msg_identify(offset: int) -> bytes:
    return _pack("IDENTIFY", offset)


def msg_clock(tag: int) -> bytes:
    return _pack("CLOCK", tag & 0x3FFFFFFF)


def msg_enable() -> bytes:
    return _pack("ENABLE")


def msg_disable() -> bytes:
    return _pack("DISABLE")


def msg_estop() -> bytes:
    return _pack("ESTOP")


def msg_ping() -> bytes:
    return _pack("PING")


def msg_resend(slot: int) -> bytes:
    """Ask the board for its report of ``slot`` again (kept for ``report_keep`` slots)."""
    return _pack("RESEND", slot & 0xFFFFFFFF)


def msg_slot(slot: int, steps) -> bytes:
    n0, n1, n2 = map(int, steps)
    return _pack("SLOT", slot, n0, n1, n2)


# ---------------------------------------------------------------------------- MCU -> host
@dataclass(frozen=True)
class Ack:
    pass


@dataclass(frozen=True)
class Identity:
    offset: int
    total: int
    chunk: bytes


@dataclass(frozen=True)
class ClockTime:
    tag: int
    ticks_us: int


@dataclass(frozen=True)
class Report:
    """One slot's report: the slot number, MCU ticks (us) at the IMU read, the step counts
    after this slot's steps, flags, latched fault, slots still queued, FIFO words so far (mod
    2**16) and this slot's raw FIFO words (7 bytes each)."""

    slot: int
    t_us: int
    counts: tuple[int, int, int]
    flags: int
    fault: int
    queued: int
    words: int
    raw: bytes

    @property
    def enabled(self) -> bool:
        return bool(self.flags & fw_constants()["FLAG_ENABLED"])


@dataclass(frozen=True)
class Refused:
    reason: int
    slot: int


@dataclass(frozen=True)
class Gone:
    """The board no longer keeps (or never made) the report of ``slot``; ``newest`` is the
    slot of its latest report."""

    slot: int
    newest: int


@dataclass(frozen=True)
class FwError:
    code: int
    msg_id: int


_FIXED = {"CLOCK": ClockTime, "REFUSED": Refused, "GONE": Gone, "ERROR": FwError}


@lru_cache(maxsize=1)
def _reply_ids() -> dict[int, str]:
    from spmctl.protocol.framed import FRAME_MESSAGES

    return {int(m.prefix, 16): m.name for m in FRAME_MESSAGES if m.direction == "reply"}


_new = object.__new__


def decode_payload(payload: bytes):
    """The message in a frame's payload; ValueError for one that does not parse."""
    if not payload:
        return Ack()
    mid = payload[0]
    name = _reply_ids().get(mid)
    try:
        if name == "REPORT":  # _unpack's reading, the layout looked up once (one a slot)
            packing = _layout(name, "reply")[0]
            _, s, t, c0, c1, c2, flags, fault, queued, words, n = packing.unpack_from(payload)
            raw = bytes(payload[packing.size:])
            if len(raw) != 7 * n:
                raise ValueError(f"report says {n} FIFO words, carries {len(raw)} bytes")
            # the frozen dataclass's fields set in one update (its __init__ sets each of the
            # eight through object.__setattr__)
            report = _new(Report)
            report.__dict__.update(slot=s, t_us=t, counts=(c0, c1, c2), flags=flags,
                                   fault=fault, queued=queued, words=words, raw=raw)
            return report
        if name == "IDENTITY":
            off, total = _unpack(name, payload)
            return Identity(off, total, bytes(payload[5:]))
        if name in _FIXED:
            if len(payload) != _layout(name, "reply")[0].size:
                raise struct.error("wrong length")
            return _FIXED[name](*_unpack(name, payload))
    except struct.error as exc:
        raise ValueError(f"message {mid:#04x} of {len(payload)} bytes: {exc}") from None
    raise ValueError(f"unknown message id {mid:#04x}")


_DESCRIBE = {
    Report: lambda m: (f"slot {m.slot} t={m.t_us} us counts={list(m.counts)} "
                       f"{'enabled' if m.enabled else 'disabled'} queued={m.queued} "
                       f"imu_words={len(m.raw) // 7} fault={fault_name(m.fault)}"),
    ClockTime: lambda m: f"clock tag {m.tag}: {m.ticks_us} us",
    Identity: lambda m: f"identity bytes {m.offset}+{len(m.chunk)} of {m.total}",
    Refused: lambda m: f"REFUSED slot {m.slot}: {refuse_name(m.reason)} (motors stopped)",
    Gone: lambda m: f"GONE report of slot {m.slot} (the newest is {m.newest})",
    FwError: lambda m: "ERROR {} (message id {:#04x})".format(
        {1: "unknown message", 2: "bad length"}.get(m.code, f"code {m.code}"), m.msg_id),
}


def describe(seq: int, msg) -> str:
    """One readable line for ``spmctl console``."""
    if isinstance(msg, Ack):
        return f"ack  (expects host frame {seq})"
    show = _DESCRIBE.get(type(msg))
    return show(msg) if show else repr(msg)


def parse_identity(text: bytes) -> dict:
    try:
        out = json.loads(text.decode("ascii"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"identity text does not parse: {exc}") from None
    if not isinstance(out, dict) or out.get("firmware") != "spmfw":
        raise ValueError("identity is not the spmfw firmware's")
    return out
