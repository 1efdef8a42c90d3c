"""Tests of the device's command FIFO: byte accounting, the seed's XON/XOFF watermarks,
overflow reporting, and a paced host that honours flow control."""

from __future__ import annotations

from collections import deque

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from spmctl.device import CommandFifo, FifoSettings
from spmctl.errors import ConfigError
from spmctl.protocol import (
    XOFF,
    XON,
    ErrorCode,
    LineSplitter,
    MoveTrajectory,
    command_from_event,
    encode_command,
    format_reply,
    is_immediate,
    parse_command,
    parse_reply,
)

XOFF_B, XON_B = bytes([XOFF]), bytes([XON])
LINE32 = b"M" + b"Y" * 30  # 31 bytes + terminator = 32 bytes in the FIFO


def test_defaults_are_the_seeds():
    s = FifoSettings()
    assert (s.high_water_bytes, s.low_water_bytes, s.max_command_bytes) == (512, 256, 128)
    assert s.capacity_bytes >= s.high_water_bytes - 1 + s.max_command_bytes
    assert (XON, XOFF) == (0x11, 0x13)


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(high_water_bytes=256, low_water_bytes=256),
        dict(low_water_bytes=600),
        dict(capacity_bytes=600),
        dict(max_command_bytes=1),
        dict(capacity_bytes=0),
        dict(high_water_bytes=512.0),
        dict(low_water_bytes=True),
    ],
)
def test_bad_settings_are_rejected(kwargs):
    with pytest.raises(ConfigError):
        FifoSettings(**kwargs)


def test_byte_accounting_counts_the_terminator():
    fifo = CommandFifo()
    for line in (b"E", b"MY0P0R0", b"MY785P-524R0y-785p524r3"):
        assert fifo.push(line).accepted
    assert fifo.size_bytes == 2 + 8 + 24
    assert len(fifo) == 3
    assert [fifo.pop().line for _ in range(3)] == [b"E", b"MY0P0R0", b"MY785P-524R0y-785p524r3"]
    assert fifo.size_bytes == 0 and fifo.pop().line is None


def test_xoff_exactly_at_512_bytes_and_xon_below_256():
    fifo = CommandFifo()
    flows = [fifo.push(LINE32).flow for _ in range(16)]
    assert flows[:15] == [b""] * 15 and flows[15] == XOFF_B  # 16 * 32 = 512
    assert fifo.halted and fifo.size_bytes == 512
    assert fifo.push(LINE32).flow == b""  # already halted: one XOFF only
    sizes_flows = []
    while len(fifo):
        r = fifo.pop()
        sizes_flows.append((fifo.size_bytes, r.flow))
    xon_at = [size for size, flow in sizes_flows if flow == XON_B]
    assert xon_at == [224]  # the first size below 256 (256 itself does not release)
    assert all(flow in (b"", XON_B) for _, flow in sizes_flows)
    assert fifo.xoff_sent == 1 and fifo.xon_sent == 1 and not fifo.halted


def test_hysteresis_between_the_watermarks():
    fifo = CommandFifo()
    for _ in range(16):
        fifo.push(LINE32)
    for _ in range(9):
        fifo.pop()  # down to 224: XON
    assert not fifo.halted
    flows = [fifo.push(LINE32).flow for _ in range(8)]  # up to 480: still below 512
    assert flows == [b""] * 8
    assert fifo.push(LINE32).flow == XOFF_B  # 512 again


def test_overflow_is_reported_never_silent():
    fifo = CommandFifo()
    results = [fifo.push(LINE32) for _ in range(40)]  # 1280 bytes offered, 1024 fit
    accepted = [r for r in results if r.accepted]
    rejected = [r for r in results if not r.accepted]
    assert len(accepted) == 32 and fifo.size_bytes == 1024
    assert len(rejected) == 8 and fifo.dropped == 8
    for r in rejected:
        assert r.error.code == ErrorCode.FIFO_OVERFLOW
        text = format_reply(r.error)
        assert text.startswith("#E9 FIFO full (1024/1024 bytes), dropped \"MYYY")
        assert len(text) <= 127 and parse_reply(text) == r.error
    assert fifo.peak_bytes == 1024
    # after one pop there is room for exactly one more 32-byte command
    fifo.pop()
    assert fifo.push(LINE32).accepted and not fifo.push(LINE32).accepted


def test_command_length_limit():
    fifo = CommandFifo()
    assert fifo.push(b"E" * 127).accepted
    r = fifo.push(b"E" * 128)
    assert not r.accepted and r.error.code == ErrorCode.LINE_TOO_LONG
    assert fifo.rejected_too_long == 1 and fifo.dropped == 0
    assert fifo.size_bytes == 128


def test_caller_mistakes_raise():
    fifo = CommandFifo()
    with pytest.raises(TypeError):
        fifo.push("E")
    with pytest.raises(ValueError):
        fifo.push(b"E\nD")
    with pytest.raises(ValueError):
        fifo.push(b"E\r")


def test_a_parsed_command_travels_with_its_line():
    fifo = CommandFifo()
    parsed = object()
    fifo.push(b"MY0P0R0", parsed)
    fifo.push(b"MY1P0R0")
    assert fifo.peek() == b"MY0P0R0"
    assert fifo.peek_entry() == (b"MY0P0R0", parsed)
    first = fifo.pop()
    assert first.line == b"MY0P0R0" and first.command is parsed
    assert fifo.peek_entry() == (b"MY1P0R0", None)
    assert fifo.pop().command is None and fifo.peek_entry() is None


def test_clear_releases_flow_control():
    fifo = CommandFifo()
    for _ in range(20):
        fifo.push(LINE32)
    assert fifo.halted
    n, flow = fifo.clear()
    assert n == 20 and flow == XON_B and fifo.size_bytes == 0 and not fifo.halted


ops = st.lists(
    st.one_of(st.integers(0, 140).map(lambda n: ("push", n)), st.just(("pop", 0))),
    max_size=300,
)


@settings(max_examples=200, deadline=None)
@given(ops, st.sampled_from([FifoSettings(), FifoSettings(100, 40, 300, 128)]))
def test_fifo_against_a_list_model(sequence, cfg):
    fifo = CommandFifo(cfg)
    model: deque[bytes] = deque()
    flow_log = []
    for k, (op, n) in enumerate(sequence):
        if op == "push":
            line = bytes([65 + k % 26]) * n
            fits = n + 1 <= cfg.max_command_bytes and \
                sum(len(x) + 1 for x in model) + n + 1 <= cfg.capacity_bytes
            r = fifo.push(line)
            assert r.accepted == fits
            assert (r.error is None) == fits
            if fits:
                model.append(line)
            flow = r.flow
        else:
            r = fifo.pop()
            assert r.line == (model.popleft() if model else None)
            flow = r.flow
        size = sum(len(x) + 1 for x in model)
        assert fifo.size_bytes == size <= cfg.capacity_bytes
        assert len(fifo) == len(model)
        if flow:
            flow_log.append(flow)
        if flow == XOFF_B:
            assert size >= cfg.high_water_bytes
        if flow == XON_B:
            assert size < cfg.low_water_bytes
        # hysteresis state is a function of the history only through the watermarks
        if size >= cfg.high_water_bytes:
            assert fifo.halted
        if size < cfg.low_water_bytes:
            assert not fifo.halted
    # XOFF and XON alternate, starting with XOFF
    assert all(f == (XOFF_B if i % 2 == 0 else XON_B) for i, f in enumerate(flow_log))
    pushes = sum(1 for op, _ in sequence if op == "push")
    assert fifo.accepted + fifo.dropped + fifo.rejected_too_long == pushes


def _paced_session(lines, host_lines_per_tick, reaction_ticks, cfg=None):
    """A host that writes ``host_lines_per_tick`` lines per 20 ms tick (twice the seed's rate
    for 2), and reacts to XON/XOFF ``reaction_ticks`` ticks late; the device pops one per tick."""
    fifo = CommandFifo(cfg)
    pending = deque(lines)
    executed, flows = [], []
    host_paused, notices = False, deque()
    tick = 0
    while pending or len(fifo):
        while notices and notices[0][0] <= tick:
            _, flow = notices.popleft()
            host_paused = flow == XOFF_B
        if not host_paused:
            for _ in range(host_lines_per_tick):
                if pending:
                    r = fifo.push(pending.popleft())
                    assert r.accepted, r.error
                    if r.flow:
                        flows.append(r.flow)
                        notices.append((tick + reaction_ticks, r.flow))
        p = fifo.pop()
        if p.line is not None:
            executed.append(p.line)
        if p.flow:
            flows.append(p.flow)
            notices.append((tick + reaction_ticks, p.flow))
        tick += 1
        assert tick < 10 * len(lines) + 100
    return fifo, executed, flows


def test_paced_host_never_overflows_and_loses_nothing():
    from spmctl.trajectory import trial

    tr = trial("YPRT")
    lines = [encode_command(MoveTrajectory(tr.ypr[k], tr.ypr_rate[k]))[:-1]
             for k in range(len(tr.t))]
    fifo, executed, flows = _paced_session(lines, host_lines_per_tick=2, reaction_ticks=3)
    assert executed == lines  # every command, in order
    assert fifo.dropped == 0
    assert XOFF_B in flows and fifo.xoff_sent >= 2
    assert fifo.peak_bytes <= fifo.settings.capacity_bytes
    assert fifo.peak_bytes >= fifo.settings.high_water_bytes


def test_device_side_pipeline_reports_every_bad_line_and_queues_the_good_ones():
    # What the device will do: split, parse at reception, answer errors, queue good commands.
    stream = (b"E\r\nH\nMY1P2R3\nbogus\n\xff\xfe\nMY1P2\n" + b"M" * 300 + b"\nQ9\n"
              b"MY0P0R0y1p2r3\n\n")
    splitter = LineSplitter(strip_flow_control=False)
    fifo = CommandFifo()
    errors, immediate = [], []
    for ev in splitter.feed(stream):
        out = command_from_event(ev)
        if hasattr(out, "code"):
            errors.append(int(out.code))
        elif is_immediate(out):
            immediate.append(out)
        else:
            assert fifo.push(ev.data).accepted
    assert errors == [1, 5, 2, 4, 6]
    assert [q.tag for q in immediate] == [9]
    queued = []
    while len(fifo):
        queued.append(parse_command(fifo.pop().line))
    assert [type(c).__name__ for c in queued] == [
        "EnableMotors", "Home", "MovePosition", "MoveTrajectory"]
