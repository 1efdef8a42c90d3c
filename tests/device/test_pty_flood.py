"""The emulated device behind its pseudo-terminal never drops or cuts a reply (issue 12): a
client that floods it gets every reply, whole and in order; back-pressure instead of loss."""

import os
import re
import select
import threading
import time

from spmctl.device.emulator import make_emulator
from spmctl.device.pty import PtyDevice, serve_pty

N_LINES = 20_000
NL = b"\n"
_REPLY = re.compile(rb"#Q(\d+),(\d+)")


def _serve(max_backlog=65536):
    emu = make_emulator("ideal", "spmctl", seed=0, record=False, board=False)
    pty = PtyDevice()
    stop = threading.Event()
    thread = threading.Thread(target=serve_pty, args=(emu, pty),
                              kwargs={"should_stop": stop.is_set, "max_backlog": max_backlog},
                              daemon=True)
    thread.start()
    return pty, stop, thread


def _flood(path, lines: bytes, n_replies: int, read_delay_s=0.0, timeout_s=30.0) -> bytes:
    """Write ``lines`` as fast as the terminal takes them while reading (after
    ``read_delay_s``, so the device's output piles up first); return everything read."""
    fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    got = bytearray()
    view = memoryview(lines)
    start = time.monotonic()
    try:
        while got.count(b"\n") < n_replies:
            assert time.monotonic() - start < timeout_s, f"{got.count(NL)} replies"
            reading = time.monotonic() - start >= read_delay_s
            r, w, _ = select.select([fd] if reading else [], [fd] if view else [], [], 0.05)
            if w:
                try:
                    view = view[os.write(fd, view[:4096]):]
                except BlockingIOError:
                    pass
            if r:
                got += os.read(fd, 65536)
    finally:
        os.close(fd)
    return bytes(got)


def _check(got: bytes, tags: list[int]):
    lines = got.split(b"\n")
    assert lines[-1] == b""
    replies = [_REPLY.fullmatch(ln) for ln in lines[:-1]]
    assert all(replies), [ln for ln, m in zip(lines, replies) if not m][:3]
    assert [int(m.group(1)) for m in replies] == tags  # every reply, once, in order
    t_dev = [int(m.group(2)) for m in replies]
    assert all(b >= a for a, b in zip(t_dev, t_dev[1:]))


def test_a_flood_of_20000_lines_gets_every_reply_whole_and_in_order():
    pty, stop, thread = _serve()
    try:
        tags = list(range(1, N_LINES + 1))
        got = _flood(pty.path, b"".join(b"Q%d\n" % k for k in tags), N_LINES)
        _check(got, tags)
    finally:
        stop.set()
        thread.join(5)
        pty.close()


def test_a_reader_that_waits_gets_everything_too():
    """The client does not read for a while (its output piles up past the backlog limit): the
    device stops taking input instead of dropping or cutting replies."""
    pty, stop, thread = _serve(max_backlog=2048)
    try:
        tags = list(range(1, 3001))
        got = _flood(pty.path, b"".join(b"Q%d\n" % k for k in tags), len(tags),
                     read_delay_s=0.5)
        _check(got, tags)
    finally:
        stop.set()
        thread.join(5)
        pty.close()
