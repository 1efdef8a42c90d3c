"""Fuzzing the emulated device with bad input (issue 5): random bytes and malformed lines sent
to a homed device holding a pose. Properties: the firmware never raises, the platform never
moves (the twin's true actuator angles, which the firmware never sees, stay exactly the same),
the state does not change, and every bad line gets exactly one ``#E`` line with the code the
spec's check order gives (docs/protocol.md section 6: length, bytes, blank, prefix, parameters,
state).

The expected codes are derived here from the spec's rules, not from the parser.
"""

from __future__ import annotations

import copy
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from spmctl.device.emulator import make_emulator

PREFIXES = set(b"EDHPCOTIM012)!@AGKFfSQ")
"""First characters of every command in the spec's table."""
TERMINATORS = [b"\n", b"\r\n", b"\r"]
POSITION, CLOSED_LOOP = 2, 4
FUZZ = settings(max_examples=100, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture,
                                       HealthCheck.too_slow, HealthCheck.filter_too_much])


def _split(blob: bytes) -> list[bytes]:
    """Lines of a byte stream by the spec's framing: \\r\\n, \\r or \\n ends a line."""
    parts = re.split(rb"\r\n|\r|\n", blob)
    return parts[:-1]  # what follows the last terminator is not a line (yet)


def spec_code(line: bytes) -> int | None:
    """The error code the spec assigns by its first four checks, or None when the line passes
    them (then only the parser's parameter checks or the state can reject it)."""
    if len(line) > 127:
        return 4
    if any(not (0x20 <= b <= 0x7E or b == 0x09) for b in line):
        return 5
    if not line.strip(b" \t"):
        return 6
    if line.lstrip(b" \t")[0] not in PREFIXES:
        return 1
    return None


# ---------------------------------------------------------------------- devices
def _homed(firmware: str, state: int):
    emu = make_emulator("realistic", firmware, seed=11, board=False)
    emu.receive(b"E\nH\n")
    out = b""
    for _ in range(150):
        emu.run_for(0.1)
        out += emu.take_output()
        if b"#F" in out:
            break
    assert b"#F" in out
    if state == POSITION:
        emu.receive(b"P\nMY250P-120R90\n")
        out = b""
        for _ in range(150):
            emu.run_for(0.1)
            out += emu.take_output()
            if b"#F" in out:
                break
        assert out == b"#F\n"
    else:
        emu.receive(b"C\n")
        emu.run_for(0.1)
    emu.run_for(0.5)
    assert emu.take_output() == b""
    assert emu.firmware.state == state
    return emu


@pytest.fixture(scope="module")
def devices():
    return {(fw, st_): _homed(fw, st_) for fw in ("spmctl", "seed")
            for st_ in (POSITION, CLOSED_LOOP)}


def _fire(emu, chunks: list[bytes], n_lines: int) -> list[bytes]:
    """Feed the chunks, run enough ticks for every queued line, return the reply lines.

    "No motion" is checked against a control copy of the device that lives through exactly the
    same lab time without the input: a device holding a pose corrects it now and then (one
    step in ~10 s), so the truth is "the same motion as with no input", and with no correction
    due that is "no motion at all"."""
    state = emu.firmware.state
    ctrl = copy.deepcopy(emu)
    path, ctrl_path = [], []
    out = b""
    for c in chunks + [b""]:
        emu.receive(c)
        for dev, trace in ((emu, path), (ctrl, ctrl_path)):
            dev.run_for(0.003 if c else 0.02 * (n_lines + 3))
            trace.append(dev.twin.true_actuator_angles().copy())
        out += emu.take_output()
    np.testing.assert_array_equal(np.array(path), np.array(ctrl_path))
    np.testing.assert_array_equal(emu.twin.step_counts(), ctrl.twin.step_counts())
    assert ctrl.take_output() == b""
    assert emu.firmware.state == state
    assert emu.twin.motors_enabled
    assert emu.firmware.fifo.size_bytes == 0
    # flow bytes may come when many bad lines queue (state errors go through the FIFO)
    out = out.replace(b"\x11", b"").replace(b"\x13", b"")
    assert out.endswith(b"\n") or out == b""
    return out.split(b"\n")[:-1]


def _chunks(data: bytes, cuts: list[int]) -> list[bytes]:
    cuts = sorted({c % (len(data) + 1) for c in cuts} | {0, len(data)})
    return [data[a:b] for a, b in zip(cuts, cuts[1:])]


# ---------------------------------------------------------------------- random bytes
@FUZZ
@given(blob=st.binary(max_size=400), cuts=st.lists(st.integers(0, 400), max_size=6),
       which=st.sampled_from([("spmctl", POSITION), ("spmctl", CLOSED_LOOP),
                              ("seed", POSITION)]))
def test_random_bytes(devices, blob, cuts, which):
    data = blob + b"\n"
    segs = _split(data)
    codes = [spec_code(s) for s in segs]
    # a random segment that passes the first four checks could be a real command: leave those
    # to the malformed-line test, whose lines are bad by construction
    if any(c is None for c in codes):
        data = b"\n".join(s for s, c in zip(segs, codes) if c is not None) + b"\n"
        segs = _split(data)
        codes = [spec_code(s) for s in segs]
    emu = copy.deepcopy(devices[which])
    got = _fire(emu, _chunks(data, cuts), len(segs))
    assert len(got) == len(segs)
    assert [int(re.match(rb"#E(\d+) ", g).group(1)) for g in got] == codes


# ---------------------------------------------------------------------- malformed lines
_num = st.integers(-5000, 5000).map(lambda v: b"%d" % v)
_ws = st.sampled_from([b"", b" ", b"\t", b"  "])
_junk = st.sampled_from([b"x", b"1", b"-", b"+", b".5", b"Z", b",", b"#", b"e3", b"0x1"])
_bad_number = st.sampled_from([b"", b"-", b"+", b"1.5", b"1e3", b"0x10", b"1 2", b"- 3", b"--1",
                               b"12a", b"a"])
_big = st.sampled_from([b"2147483648", b"-2147483649", b"99999999999999"])


@st.composite
def malformed(draw):
    """(line, set of acceptable codes) for lines the spec rejects by syntax (codes 1-6)."""
    kind = draw(st.integers(0, 9))
    w = draw(_ws)
    if kind == 0:  # unknown prefix
        c = draw(st.sampled_from(sorted(set(range(0x21, 0x7F)) - PREFIXES)))
        return w + bytes([c]) + draw(st.binary(max_size=20).map(
            lambda b: bytes(x for x in b if 0x20 <= x <= 0x7E))), {1}
    if kind == 1:  # a parameterless command with something after it
        p = draw(st.sampled_from([b"E", b"D", b"H", b"P", b"C", b"O", b"T", b"I", b"A", b"G",
                                  b"K", b"F", b"0", b"1", b"2", b")", b"!", b"@"]))
        return w + p + draw(_ws) + draw(_junk), {2}
    if kind == 2:  # M with a malformed number in one field
        fields = [b"Y", b"P", b"R"] + ([b"y", b"p", b"r"] if draw(st.booleans()) else [])
        k = draw(st.integers(0, len(fields) - 1))
        body = b"".join(f + (draw(_bad_number) if i == k else draw(_num))
                        for i, f in enumerate(fields))
        return w + b"M" + body, {2}
    if kind == 3:  # M with a field missing, repeated, reordered or extra
        fields = draw(st.sampled_from([[b"Y"], [b"Y", b"P"], [b"P", b"Y", b"R"],
                                       [b"Y", b"P", b"R", b"y"], [b"Y", b"P", b"R", b"y", b"p"],
                                       [b"Y", b"Y", b"R"], [b"Y", b"P", b"R", b"Y"],
                                       [b"Y", b"P", b"R", b"y", b"p", b"r", b"y"], [],
                                       [b"X", b"P", b"R"]]))
        return w + b"M" + b"".join(f + draw(_num) for f in fields), {2}
    if kind == 4:  # a number beyond the 32-bit int or the field's range
        which = draw(st.integers(0, 3))
        if which == 0:
            return b"MY" + draw(_big) + b"P0R0", {3}
        if which == 1:
            return b"S" + draw(st.sampled_from([b"65536", b"70000", b"-1"])), {2, 3}
        if which == 2:
            return b"Q" + draw(st.sampled_from([b"-1", b"2147483648"])), {2, 3}
        return b"f" + draw(_big) + b",0", {3}
    if kind == 5:  # f without its pair, S and Q with junk
        return draw(st.sampled_from([b"f", b"f1", b"f1,", b"f,2", b"f1,2,3", b"f1;2", b"S1,2",
                                     b"Sx", b"Q1,2", b"Qx", b"S 1 2"])), {2}
    if kind == 6:  # too long
        n = draw(st.integers(128, 300))
        return (b"MY0P0R0" + b" " * n)[:n], {4}
    if kind == 7:  # a non-ASCII or control byte inside a command
        line = draw(st.sampled_from([b"MY100P0R0", b"E", b"P", b"S1", b"Q5"]))
        bad = draw(st.sampled_from([0x00, 0x01, 0x11, 0x13, 0x1B, 0x7F, 0x80, 0xC3, 0xFF]))
        pos = draw(st.integers(0, len(line)))
        return line[:pos] + bytes([bad]) + line[pos:], {5}
    if kind == 8:  # blank
        return draw(st.sampled_from([b"", b" ", b"\t", b" \t  "])), {6}
    # UTF-8 text that looks like a command
    return "MY100P°R0".encode(), {5}


def state_invalid(state: int):
    """Valid commands the state does not accept (the spec's table): each gets #E7."""
    test_only = [b"0", b"1", b"2", b")", b"!", b"@", b"A", b"G", b"K", b"F", b"f1,2"]
    if state == POSITION:
        other = st.tuples(_num, _num, _num, _num, _num, _num).map(
            lambda v: b"MY%sP%sR%sy%sp%sr%s" % v)
    else:
        other = st.tuples(_num, _num, _num).map(lambda v: b"MY%sP%sR%s" % v)
    return st.one_of(st.sampled_from(test_only), other).map(lambda x: (x, {7}))


@FUZZ
@given(data=st.data(), which=st.sampled_from([("spmctl", POSITION), ("spmctl", CLOSED_LOOP),
                                              ("seed", POSITION), ("seed", CLOSED_LOOP)]))
def test_malformed_lines(devices, data, which):
    state = which[1]
    items = data.draw(st.lists(st.one_of(malformed(), state_invalid(state)), min_size=1,
                               max_size=12))
    terms = data.draw(st.lists(st.sampled_from(TERMINATORS), min_size=len(items),
                               max_size=len(items)))
    # a lone \r before an empty line would join with its \n: keep the framing unambiguous
    stream = b""
    for (line, _), t in zip(items, terms):
        if stream.endswith(b"\r") and t != b"\r" and line == b"":
            t = b"\r"
        stream += line + t
    assert len(_split(stream)) == len(items)
    cuts = data.draw(st.lists(st.integers(0, len(stream)), max_size=5))
    emu = copy.deepcopy(devices[which])
    got = _fire(emu, _chunks(stream, cuts), len(items))
    assert len(got) == len(items), (items, got)
    # answers come in two streams, each in the order of the lines: syntax errors at once,
    # state errors (through the FIFO) at their tick
    codes = [int(re.match(rb"#E(\d+) ", g).group(1)) for g in got]
    syntax = [c for c in codes if c != 7]
    expected = [allowed for _, allowed in items if allowed != {7}]
    assert len(syntax) == len(expected)
    for code, allowed, line in zip(syntax, expected, [x for x, a in items if a != {7}]):
        assert code in allowed, (line, code)
    assert codes.count(7) == sum(1 for _, c in items if c == {7})


def test_fifo_overflow_is_reported_not_moved(devices):
    """Many state-invalid lines at once: they queue, XOFF comes, what does not fit is dropped
    with #E9; nothing moves and every line is answered once (E7 or E9)."""
    emu = copy.deepcopy(devices[("spmctl", POSITION)])
    line = b"MY100P100R100y0p0r0\n"  # 20 bytes, invalid in POSITION
    n = 80  # 1600 bytes > 1024
    ctrl = copy.deepcopy(emu)
    emu.receive(line * n)
    out = emu.take_output()
    assert out.count(b"\x13") == 1
    emu.run_for(0.02 * (n + 5))
    ctrl.run_for(0.02 * (n + 5))
    out += emu.take_output()
    assert out.count(b"\x11") == 1
    got = out.replace(b"\x11", b"").replace(b"\x13", b"").split(b"\n")[:-1]
    e9 = [g for g in got if g.startswith(b"#E9 ")]
    e7 = [g for g in got if g.startswith(b"#E7 ")]
    assert len(e9) + len(e7) == n == len(got)
    assert len(e7) == 1024 // len(line)
    np.testing.assert_array_equal(emu.twin.true_actuator_angles(), ctrl.twin.true_actuator_angles())
