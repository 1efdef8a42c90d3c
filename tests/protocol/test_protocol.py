"""Tests of spmctl.protocol against the seed's command table, a regex reference grammar written
here from docs/protocol.md, and round-trip / fuzz properties."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from spmctl import protocol as p
from spmctl.protocol import (
    ClockQuery,
    ClockReply,
    DeviceState,
    ErrorCode,
    ErrorReply,
    LineSplitter,
    MovePosition,
    MoveTrajectory,
    Telemetry,
    parse_command,
    parse_reply,
)

I32_MIN, I32_MAX = -(2**31), 2**31 - 1

# ---------------------------------------------------------------------------------------------
# An independent reference grammar (regexes from the spec, not from the implementation)
# ---------------------------------------------------------------------------------------------

_WS = r"[ \t]*"
_N = r"([+-]?[0-9]+)"
_REF = {
    "M": re.compile(
        rf"M{_WS}Y{_WS}{_N}{_WS}P{_WS}{_N}{_WS}R{_WS}{_N}"
        rf"(?:{_WS}y{_WS}{_N}{_WS}p{_WS}{_N}{_WS}r{_WS}{_N})?"
    ),
    "f": re.compile(rf"f{_WS}{_N}{_WS},{_WS}{_N}"),
    "S": re.compile(rf"S(?:{_WS}{_N})?"),
    "Q": re.compile(rf"Q(?:{_WS}{_N})?"),
}
_NOARG = {
    "E": p.EnableMotors(), "D": p.DisableMotors(), "H": p.Home(), "P": p.EnterPosition(),
    "C": p.EnterClosedLoop(), "O": p.EnterOpenLoop(), "T": p.EnterTest(), "I": p.EnterIdle(),
    "A": p.PrintAccel(), "G": p.PrintGyro(), "K": p.PrintEstimate(), "F": p.PrintTable(),
    "0": p.TestMotor(0), "1": p.TestMotor(1), "2": p.TestMotor(2),
    ")": p.TestMotor(0), "!": p.TestMotor(1), "@": p.TestMotor(2),
}
_PREFIXES = set(_NOARG) | set(_REF)


def reference_parse(raw: bytes):
    """('ok', command) or ('err', set of acceptable codes), from the spec's rules."""
    if raw.endswith(b"\n"):
        raw = raw[:-1]
    if raw.endswith(b"\r"):
        raw = raw[:-1]
    if len(raw) > 127:
        return "err", {4}
    if any(not (0x20 <= b <= 0x7E or b == 0x09) for b in raw):
        return "err", {5}
    s = raw.decode("ascii").strip(" \t")
    if not s:
        return "err", {6}
    if s[0] not in _PREFIXES:
        return "err", {1}
    if s[0] in _NOARG:
        return ("ok", _NOARG[s[0]]) if len(s) == 1 else ("err", {2})
    m = _REF[s[0]].fullmatch(s)
    if m is None:
        return "err", {2, 3}  # which one comes first depends on the field order
    vals = [None if g is None else int(g) for g in m.groups()]
    if s[0] == "M":
        if any(v is not None and not I32_MIN <= v <= I32_MAX for v in vals):
            return "err", {3}
        if vals[3] is None:
            return "ok", MovePosition(tuple(v / 1000 for v in vals[:3]))
        return "ok", MoveTrajectory(tuple(v / 1000 for v in vals[:3]),
                                    tuple(v / 1000 for v in vals[3:]))
    if s[0] == "f":
        if not all(0 <= v <= I32_MAX for v in vals):
            return "err", {3}
        return "ok", p.PrintTableAt(*vals)
    if s[0] == "S":
        if vals[0] is not None and not 0 <= vals[0] <= 65535:
            return "err", {3}
        return "ok", p.TelemetryRequest(vals[0])
    if vals[0] is not None and not 0 <= vals[0] <= I32_MAX:
        return "err", {3}
    return "ok", ClockQuery(0 if vals[0] is None else vals[0])


_ERROR_LINE = re.compile(r"#E([0-9]+)( [ -~]*)?")


def assert_good_error(reply: ErrorReply, codes=None):
    assert isinstance(reply, ErrorReply)
    text = p.format_reply(reply)
    assert _ERROR_LINE.fullmatch(text), text
    assert len(text) <= 127
    assert parse_reply(text) == reply  # the host reads back exactly what the device printed
    if codes is not None:
        assert reply.code in codes, (reply, codes)


# ---------------------------------------------------------------------------------------------
# The seed's command table
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("text,expected", sorted(_NOARG.items()))
def test_seed_commands_without_parameters(text, expected):
    assert parse_command(text) == expected
    assert parse_command(text + "\n") == expected
    assert parse_command((text + "\r\n").encode()) == expected
    assert parse_command(f" \t{text}  ") == expected


def test_motor_test_aliases_are_the_shifted_digits():
    # The seed's table says 0/1/2, its firmware read ')', '!', '@' (shift-0/1/2 on US keyboards)
    for digit, alias in zip("012", ")!@"):
        assert parse_command(alias) == parse_command(digit) == p.TestMotor(int(digit))
        assert p.format_command(parse_command(alias)) == digit


def test_position_command_in_mrad_gives_radians():
    cmd = parse_command("MY1000P-500R250\n")
    assert cmd == MovePosition((1.0, -0.5, 0.25))
    assert cmd.ypr_mrad == (1000, -500, 250)


def test_trajectory_command_in_mrad_and_mrad_per_s():
    cmd = parse_command(b"MY785P-524R0y-785p524r3\r\n")
    assert isinstance(cmd, MoveTrajectory)
    assert cmd.ypr == (0.785, -0.524, 0.0)
    assert cmd.ypr_rate == (-0.785, 0.524, 0.003)
    assert p.format_command(cmd) == "MY785P-524R0y-785p524r3"


def test_whitespace_signs_and_leading_zeros():
    assert parse_command(" M Y +007 P\t-0 R 12 ") == MovePosition((0.007, 0.0, 0.012))
    assert parse_command("f 12 , 3") == p.PrintTableAt(12, 3)
    assert parse_command("S 5") == p.TelemetryRequest(5)
    assert parse_command("Q") == ClockQuery(0)
    assert p.format_command(parse_command(" M Y +007 P\t-0 R 12 ")) == "MY7P0R12"


@pytest.mark.parametrize(
    "line,code",
    [
        ("X", ErrorCode.UNKNOWN_COMMAND),
        ("#F", ErrorCode.UNKNOWN_COMMAND),
        ("3", ErrorCode.UNKNOWN_COMMAND),
        ("m Y1P2R3", ErrorCode.UNKNOWN_COMMAND),
        ("Ex", ErrorCode.MALFORMED),
        ("E 1", ErrorCode.MALFORMED),
        ("M", ErrorCode.MALFORMED),
        ("MY1P2", ErrorCode.MALFORMED),
        ("MY1R2P3", ErrorCode.MALFORMED),
        ("MYP1R2", ErrorCode.MALFORMED),
        ("MY1P2R3y4", ErrorCode.MALFORMED),
        ("MY1P2R3y4p5", ErrorCode.MALFORMED),
        ("MY1P2R3y4p5r6x", ErrorCode.MALFORMED),
        ("MY1P2R3Y4", ErrorCode.MALFORMED),
        ("MY1.5P0R0", ErrorCode.MALFORMED),
        ("MY+.5P0R0", ErrorCode.MALFORMED),
        ("MY+P0R0", ErrorCode.MALFORMED),
        ("MY1e3P0R0", ErrorCode.MALFORMED),
        ("MY1 2P0R0", ErrorCode.MALFORMED),
        ("MY- 1P0R0", ErrorCode.MALFORMED),
        ("MY--1P0R0", ErrorCode.MALFORMED),
        ("MY0x10P0R0", ErrorCode.MALFORMED),
        ("f1", ErrorCode.MALFORMED),
        ("f1,", ErrorCode.MALFORMED),
        ("f1,2,3", ErrorCode.MALFORMED),
        ("Sx", ErrorCode.MALFORMED),
        ("MY2147483648P0R0", ErrorCode.OUT_OF_RANGE),
        ("MY0P-2147483649R0", ErrorCode.OUT_OF_RANGE),
        ("MY0P0R0y0p0r99999999999999999999", ErrorCode.OUT_OF_RANGE),
        ("f-1,0", ErrorCode.OUT_OF_RANGE),
        ("S65536", ErrorCode.OUT_OF_RANGE),
        ("Q-1", ErrorCode.OUT_OF_RANGE),
        ("", ErrorCode.EMPTY_LINE),
        (" \t ", ErrorCode.EMPTY_LINE),
        ("\n", ErrorCode.EMPTY_LINE),
        (b"E\x00", ErrorCode.NON_ASCII),
        (b"\xffMY0P0R0", ErrorCode.NON_ASCII),
        (b"MY0P0\x13R0", ErrorCode.NON_ASCII),
        (b"MY0P0\rR0", ErrorCode.NON_ASCII),
        (b"E\x7f", ErrorCode.NON_ASCII),
        ("MY0P0R0\u00b0", ErrorCode.NON_ASCII),
        ("E" + " " * 127, ErrorCode.LINE_TOO_LONG),
    ],
)
def test_bad_lines_get_their_error_code(line, code):
    reply = parse_command(line)
    assert_good_error(reply, {code})


def test_int32_limits_are_inclusive():
    cmd = parse_command(f"MY{I32_MAX}P{I32_MIN}R0")
    assert cmd.ypr_mrad == (I32_MAX, I32_MIN, 0)


def test_line_length_limit_is_127_bytes_before_the_terminator():
    line = "MY1P2R3".ljust(127)
    assert parse_command(line + "\r\n") == MovePosition((0.001, 0.002, 0.003))
    assert parse_command(line + " ").code == ErrorCode.LINE_TOO_LONG
    assert p.MAX_COMMAND_BYTES == 128 and p.MAX_LINE_BYTES == 127


def test_error_codes_are_unique_documented_and_stable():
    codes = [int(c) for c in ErrorCode]
    assert codes == list(range(1, 11))
    assert set(p.ERROR_DESCRIPTIONS) == set(ErrorCode)
    with open(_docs_path()) as fh:
        doc = fh.read()
    for c in ErrorCode:
        assert f"| {int(c)} | `{c.name}` |" in doc


def _docs_path():
    from pathlib import Path

    return Path(__file__).resolve().parents[2] / "docs" / "protocol.md"


def test_out_of_bounds_message_is_the_seeds():
    line = p.format_reply(p.out_of_bounds_error())
    assert line == "#E8 position commands must have less than a 40 degree slope"


def test_every_command_type_is_in_the_state_table():
    assert set(p.VALID_STATES) == set(p.COMMAND_TYPES)


@pytest.mark.parametrize("state", list(DeviceState))
def test_state_table(state):
    any_state = ["E", "D", "H", "P", "C", "O", "T", "I", "S", "S1", "Q7"]
    for text in any_state:
        assert p.is_valid_in(parse_command(text), state)
        assert p.check_state(parse_command(text), state) is None
    pos = parse_command("MY0P0R0")
    traj = parse_command("MY0P0R0y0p0r0")
    assert p.is_valid_in(pos, state) == (state == DeviceState.POSITION)
    assert p.is_valid_in(traj, state) == (state in (DeviceState.OPEN_LOOP,
                                                    DeviceState.CLOSED_LOOP))
    for text in ["0", "1", "2", ")", "!", "@", "A", "G", "K", "F", "f1,2"]:
        assert p.is_valid_in(parse_command(text), state) == (state == DeviceState.TEST)
    if state != DeviceState.POSITION:
        assert_good_error(p.check_state(pos, state), {ErrorCode.INVALID_STATE})


def test_motion_and_immediate_classification():
    assert p.is_motion(parse_command("MY0P0R0")) and p.is_motion(parse_command("MY0P0R0y0p0r0"))
    assert not any(p.is_motion(parse_command(t)) for t in [*_NOARG, "S", "Q", "f0,0"])
    assert p.is_immediate(parse_command("Q3"))
    assert not p.is_immediate(parse_command("S1"))


# ---------------------------------------------------------------------------------------------
# Formatting and quantisation
# ---------------------------------------------------------------------------------------------


def test_formatting_rounds_to_nearest_mrad():
    cmd = MovePosition((0.0004, 0.0006, -0.0006))
    assert p.format_command(cmd) == "MY0P1R-1"
    traj = MoveTrajectory((math.pi / 4, 0, 0), (0.5236, -0.0014999, 2.0))
    assert p.format_command(traj) == "MY785P0R0y524p-1r2000"
    assert p.encode_command(traj) == b"MY785P0R0y524p-1r2000\n"


def test_numpy_inputs_are_accepted():
    cmd = MoveTrajectory(np.array([0.1, 0.2, 0.3]), np.array([1.0, 2.0, 3.0]))
    assert cmd == MoveTrajectory((0.1, 0.2, 0.3), (1.0, 2.0, 3.0))
    assert p.TestMotor(np.int64(2)).motor == 2


@pytest.mark.parametrize(
    "make",
    [
        lambda: MovePosition((float("nan"), 0, 0)),
        lambda: MovePosition((0, float("inf"), 0)),
        lambda: MovePosition((0, 0)),
        lambda: MovePosition((3e6, 0, 0)),
        lambda: MoveTrajectory((0, 0, 0), (0, 0, -2.2e6)),
        lambda: MovePosition(("a", 0, 0)),
        lambda: p.TestMotor(3),
        lambda: p.TestMotor(True),
        lambda: p.TestMotor(1.0),
        lambda: p.PrintTableAt(-1, 0),
        lambda: p.TelemetryRequest(70000),
        lambda: ClockQuery(-5),
        lambda: ErrorReply(2, "bad\nmessage"),
        lambda: ErrorReply(2, "x" * 200),
    ],
)
def test_constructing_bad_objects_raises_value_error(make):
    with pytest.raises(ValueError):
        make()


def test_error_reply_make_escapes_and_truncates():
    reply = ErrorReply.make(ErrorCode.MALFORMED, "a\nb\x13" + "z" * 300)
    text = p.format_reply(reply)
    assert text.startswith("#E2 a\\x0ab\\x13zz") and text.endswith("...")
    assert len(text) == 127


mrad = st.integers(I32_MIN, I32_MAX)
small_mrad = st.integers(-10_000, 10_000)


@given(st.tuples(mrad, mrad, mrad), st.one_of(st.none(), st.tuples(mrad, mrad, mrad)))
def test_integer_mrad_round_trip_is_exact(pose, rate):
    if rate is None:
        cmd = MovePosition(tuple(v / 1000 for v in pose))
        expected = "MY{}P{}R{}".format(*pose)
    else:
        cmd = MoveTrajectory(tuple(v / 1000 for v in pose), tuple(v / 1000 for v in rate))
        expected = "MY{}P{}R{}y{}p{}r{}".format(*pose, *rate)
    assert p.format_command(cmd) == expected
    assert parse_command(expected) == cmd


finite_rad = st.floats(-2.0e6, 2.0e6, allow_nan=False, allow_infinity=False)


@given(st.tuples(finite_rad, finite_rad, finite_rad), st.tuples(finite_rad, finite_rad, finite_rad))
def test_float_round_trip_within_half_a_mrad(ypr, rate):
    cmd = MoveTrajectory(ypr, rate)
    back = parse_command(p.encode_command(cmd))
    assert isinstance(back, MoveTrajectory)
    for a, b in zip(cmd.ypr + cmd.ypr_rate, back.ypr + back.ypr_rate):
        assert abs(a - b) <= 0.5e-3 + 1e-12 * max(1.0, abs(a))
    # and the canonical text is a fixed point
    assert p.format_command(back) == p.format_command(cmd)


# noisy but valid renderings of commands, built together with the object they mean
ws = st.text(alphabet=" \t", max_size=2)


@st.composite
def noisy_number(draw, lo, hi):
    v = draw(st.integers(lo, hi))
    sign = "-" if v < 0 else draw(st.sampled_from(["", "+"]))
    zeros = "0" * draw(st.integers(0, 2))
    return v, f"{sign}{zeros}{abs(v)}"


@st.composite
def noisy_command(draw):
    kind = draw(st.sampled_from(["noarg", "M3", "M6", "f", "S", "Q"]))
    w = lambda: draw(ws)  # noqa: E731
    if kind == "noarg":
        prefix = draw(st.sampled_from(sorted(_NOARG)))
        text, cmd = w() + prefix + w(), _NOARG[prefix]
    elif kind in ("M3", "M6"):
        letters = "YPR" if kind == "M3" else "YPRypr"
        vals, text = [], w() + "M"
        for letter in letters:
            v, s = draw(noisy_number(-100_000, 100_000))
            vals.append(v)
            text += w() + letter + w() + s
        text += w()
        cmd = (MovePosition(tuple(v / 1000 for v in vals)) if kind == "M3" else
               MoveTrajectory(tuple(v / 1000 for v in vals[:3]),
                              tuple(v / 1000 for v in vals[3:])))
    elif kind == "f":
        (i, si), (j, sj) = draw(noisy_number(0, 500)), draw(noisy_number(0, 500))
        text, cmd = f"{w()}f{w()}{si}{w()},{w()}{sj}{w()}", p.PrintTableAt(i, j)
    elif kind == "S":
        if draw(st.booleans()):
            text, cmd = "S" + w(), p.TelemetryRequest(None)
        else:
            n, s = draw(noisy_number(0, 65535))
            text, cmd = f"S{w()}{s}", p.TelemetryRequest(n)
    else:
        n, s = draw(noisy_number(0, I32_MAX))
        text, cmd = f"Q{w()}{s}", ClockQuery(n)
    term = draw(st.sampled_from(["", "\n", "\r\n"]))
    return text + term, cmd


_CANONICAL = re.compile(
    r"[EDHPCOTIAGKF012]|S|S(0|[1-9][0-9]*)|Q(0|[1-9][0-9]*)|f(0|[1-9][0-9]*),(0|[1-9][0-9]*)|"
    r"M(?:[YPRypr](0|-?[1-9][0-9]*)){3}|M(?:[YPRypr](0|-?[1-9][0-9]*)){6}"
)


@given(noisy_command())
def test_noisy_valid_lines_parse_to_what_they_mean_and_format_canonically(case):
    text, expected = case
    cmd = parse_command(text)
    assert cmd == expected
    canon = p.format_command(cmd)
    assert _CANONICAL.fullmatch(canon), canon
    assert parse_command(canon) == cmd
    assert p.format_command(parse_command(canon)) == canon


# ---------------------------------------------------------------------------------------------
# Fuzzing: never an exception, an error for every bad line, never motion from a malformed line
# ---------------------------------------------------------------------------------------------

_NASTY = "0123456789+-YPRyprMEDHf,. \t\x00\x11\x13\r\xff#Q S)!@"


@st.composite
def mutated_line(draw):
    text, _ = draw(noisy_command())
    chars = list(text.rstrip("\r\n"))
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["insert", "delete", "replace"]))
        pos = draw(st.integers(0, len(chars)))
        ch = draw(st.sampled_from(_NASTY))
        if op == "insert":
            chars.insert(pos, ch)
        elif chars and pos < len(chars):
            if op == "delete":
                del chars[pos]
            else:
                chars[pos] = ch
    return "".join(chars).encode("latin-1")


_TOKENS = ["", " ", "\t", "+", "-", ".", "1.5", "--1", "+-1", "-+1", "0x1F", "1e3", "12", "-7",
           "+0", "007", "2147483647", "2147483648", "-2147483648", "-2147483649", "9" * 30, ",",
           "\x00", "\x11", "\r", "\xff", "Y", "P", "R", "y", "p", "r"]


@st.composite
def field_soup(draw):
    """A prefix followed by (mostly well-ordered) field letters and tricky number tokens, so
    that the number scanner is reached with every kind of malformed number."""
    prefix = draw(st.sampled_from(["M", "f", "S", "Q", " M", "E"]))
    text = prefix
    token = st.one_of(st.sampled_from(_TOKENS),
                      st.from_regex(r"[-+. \t0-9ex]{0,6}", fullmatch=True))
    expected = iter("YPRypr" if "M" in prefix else ",,")
    for _ in range(draw(st.integers(0, 7))):
        letter = next(expected, "")
        if draw(st.integers(0, 9)) == 0:
            letter = draw(st.sampled_from(["Y", "P", "R", "y", "p", "r", ",", ""]))
        text += letter + "".join(draw(st.lists(token, min_size=1, max_size=2)))
    return text.encode("latin-1")


lines = st.one_of(
    mutated_line(),
    field_soup(),
    st.binary(max_size=160),
    st.text(alphabet=st.characters(min_codepoint=0, max_codepoint=0x7F), max_size=60)
    .map(lambda s: s.encode("ascii")),
    st.tuples(st.sampled_from(sorted(_PREFIXES)), st.text(alphabet=_NASTY, max_size=40))
    .map(lambda t: (t[0] + t[1]).encode("latin-1")),
)


@settings(max_examples=1500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(lines)
def test_parser_agrees_with_the_reference_grammar_on_any_line(raw):
    result = parse_command(raw)  # must not raise
    verdict, ref = reference_parse(raw)
    if verdict == "ok":
        assert result == ref
    else:
        assert_good_error(result, ref)  # in particular never a motion command


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=80))
def test_parser_never_raises_on_unicode_text(text):
    result = parse_command(text)
    if any(ord(ch) > 0x7F for ch in text):
        assert_good_error(result, {ErrorCode.NON_ASCII, ErrorCode.LINE_TOO_LONG})
    else:
        assert isinstance(result, (p.Command, ErrorReply))


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300), st.lists(st.integers(1, 40), max_size=20))
def test_device_side_stream_fuzz(data, cuts):
    splitter = LineSplitter(strip_flow_control=False)
    events = []
    pos = 0
    for c in cuts:
        events += splitter.feed(data[pos:pos + c])
        pos += c
    events += splitter.feed(data[pos:])
    for ev in events:
        out = p.command_from_event(ev)
        assert out is not None
        if isinstance(ev, p.RawLine):
            verdict, ref = reference_parse(ev.data)
            if verdict == "ok":
                assert out == ref
            else:
                assert_good_error(out, ref)
        else:
            assert_good_error(out, {ErrorCode.LINE_TOO_LONG})


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_parse_reply_never_raises(raw):
    reply = parse_reply(raw)
    assert isinstance(reply, p.Reply)


# ---------------------------------------------------------------------------------------------
# Replies
# ---------------------------------------------------------------------------------------------


def test_reply_examples():
    assert parse_reply(b"#F\r\n") == p.Finished()
    assert parse_reply("#F  ") == p.Finished()
    assert isinstance(parse_reply("#Fx"), p.BadReply)
    assert parse_reply("hello world") == p.TextLine("hello world")
    assert parse_reply("#E7 nope") == ErrorReply(ErrorCode.INVALID_STATE, "nope")
    assert parse_reply("#E42 future") == ErrorReply(42, "future")
    assert parse_reply("#Q5,1000000") == ClockReply(5, 1_000_000)
    assert parse_reply("#A0,0,9807") == p.AccelReading((0.0, 0.0, 9.807))
    assert parse_reply("#G-1000000,0,1") == p.GyroReading((-1.0, 0.0, 1e-6))
    assert parse_reply("#L3,4,N") == p.TableValue(3, 4, None)
    assert parse_reply("#L3,4,-1571") == p.TableValue(3, 4, -1.571)
    assert isinstance(parse_reply("#S1,9,1,0,0,0,0,0,0,0"), p.BadReply)  # no state 9
    assert isinstance(parse_reply("#Z"), p.BadReply)


quat_component = st.integers(-1_000_000, 1_000_000)


@given(
    st.integers(0, 2**63 - 1),
    st.sampled_from(list(DeviceState)),
    st.tuples(quat_component, quat_component, quat_component, quat_component),
    st.tuples(mrad, mrad, mrad),
    st.integers(0, 1024),
)
def test_telemetry_round_trip(t_us, state, q, counts, fifo):
    tel = Telemetry(t_us, state, tuple(v / 1e6 for v in q), counts, fifo)
    text = p.format_reply(tel)
    assert text == "#S{},{},{},{},{},{},{},{},{},{}".format(t_us, int(state), *q, *counts, fifo)
    assert len(text) <= 127
    assert parse_reply(p.encode_reply(tel)) == tel


def test_telemetry_from_rotation_keeps_the_orientation():
    rot = Rotation.from_euler("ZYX", [2.5, 0.3, -0.4])
    tel = Telemetry.from_rotation(123, DeviceState.CLOSED_LOOP, rot, (1, -2, 3), 64)
    assert tel.quat_wxyz[0] >= 0
    back = parse_reply(p.format_reply(tel))
    err = (back.rotation * rot.inv()).magnitude()
    assert err < 5e-6  # 1e-6 quantisation per component


@given(st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(
    lambda q: sum(x * x for x in q) > 1e-6))
def test_telemetry_from_quat_is_from_rotation_of_its_rotation(q):
    rot = Rotation.from_quat(q)
    held = rot.as_quat(canonical=False).tolist()
    a = Telemetry.from_rotation(7, DeviceState.CLOSED_LOOP, rot, (1, -2, 3), 64)
    b = Telemetry.from_quat(7, DeviceState.CLOSED_LOOP, held, (1, -2, 3), 64)
    assert a == b and p.format_reply(a) == p.format_reply(b)


@given(st.sampled_from(list(ErrorCode)), st.text(max_size=300))
def test_error_reply_round_trip_for_any_message(code, message):
    reply = ErrorReply.make(code, message)
    assert_good_error(reply, {code})


# ---------------------------------------------------------------------------------------------
# Line splitter
# ---------------------------------------------------------------------------------------------


def _feed_in_pieces(splitter, data, cuts):
    events, pos = [], 0
    for c in cuts:
        events += splitter.feed(data[pos:pos + c])
        pos += c
    return events + splitter.feed(data[pos:])


def reference_split(data: bytes, limit: int):
    """Independent splitter for streams without flow bytes: regex on the whole buffer."""
    parts = re.split(rb"\r\n|\r|\n", data)
    out = []
    for part in parts[:-1]:
        out.append(("line", part) if len(part) <= limit else ("long", len(part)))
    return out, parts[-1] if len(parts[-1]) <= limit else None


def _summ(events):
    return [("line", e.data) if isinstance(e, p.RawLine) else ("long", e.n_bytes)
            for e in events]


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=400).filter(lambda b: b"\x11" not in b and b"\x13" not in b),
       st.lists(st.integers(1, 50), max_size=30), st.integers(1, 130))
def test_splitter_matches_reference_for_any_chunking(data, cuts, limit):
    splitter = LineSplitter(strip_flow_control=True, max_line_bytes=limit)
    events = _feed_in_pieces(splitter, data, cuts)
    ref, rest = reference_split(data, limit)
    assert _summ(events) == ref
    if rest is not None:
        assert splitter.pending == rest


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.sampled_from(["#F", "#E2 bad", "#S1,0,1000000,0,0,0,0,0,0,0", "#Q1,2",
                              "free text", ""]), max_size=12),
    st.sampled_from(["\n", "\r\n"]),
    st.lists(st.tuples(st.integers(0, 10_000), st.sampled_from([0x11, 0x13])), max_size=10),
    st.lists(st.integers(1, 20), max_size=40),
)
def test_host_splitter_removes_flow_bytes_anywhere(replies, eol, flows, cuts):
    clean = b"".join(r.encode() + eol.encode() for r in replies)
    stream = bytearray(clean)
    inserted = []
    # insert flow bytes at random positions, recording their order in the final stream
    marks = sorted((pos % (len(clean) + 1), i, b) for i, (pos, b) in enumerate(flows))
    for offset, (pos, _, b) in enumerate(marks):
        stream.insert(pos + offset, b)
        inserted.append(b)
    events = _feed_in_pieces(LineSplitter(strip_flow_control=True), bytes(stream), cuts)
    assert [e.data.decode() for e in events if isinstance(e, p.RawLine)] == replies
    assert [e.byte for e in events if isinstance(e, p.FlowByte)] == inserted
    assert all(isinstance(e, (p.RawLine, p.FlowByte)) for e in events)


def test_flow_byte_between_cr_and_lf_keeps_one_terminator():
    s = LineSplitter(strip_flow_control=True)
    ev = s.feed(b"#F\r") + s.feed(b"\x13") + s.feed(b"\n#Q1,2\n")
    assert _summ([e for e in ev if not isinstance(e, p.FlowByte)]) == [("line", b"#F"),
                                                                         ("line", b"#Q1,2")]
    assert [e.xoff for e in ev if isinstance(e, p.FlowByte)] == [True]


def test_overlong_line_tail_is_never_a_command():
    s = LineSplitter(strip_flow_control=False)
    events = s.feed(b"x" * 200 + b"MY0P0R0\n") + s.feed(b"E\n")
    assert _summ(events) == [("long", 207), ("line", b"E")]
    out = p.command_from_event(events[0])
    assert_good_error(out, {ErrorCode.LINE_TOO_LONG})
    assert '"xxxxxxxxxxxxxxxx..."' in out.message


def test_crlf_split_across_reads_and_lone_cr():
    s = LineSplitter(strip_flow_control=False)
    events = s.feed(b"E\r") + s.feed(b"\nD\rH\r\r\n")
    assert _summ(events) == [("line", b"E"), ("line", b"D"), ("line", b"H"), ("line", b"")]


def test_flush_returns_the_partial_line():
    s = LineSplitter(strip_flow_control=True)
    assert s.feed(b"#F\n#S12,") == [p.RawLine(b"#F")]
    assert s.pending == b"#S12,"
    assert s.flush() == b"#S12,"
    assert s.pending == b""
    assert s.feed(b"\n") == [p.RawLine(b"")]


def test_device_splitter_keeps_flow_bytes_in_the_line():
    s = LineSplitter(strip_flow_control=False)
    (ev,) = s.feed(b"MY0\x13P0R0\n")
    assert ev == p.RawLine(b"MY0\x13P0R0")
    assert_good_error(p.command_from_event(ev), {ErrorCode.NON_ASCII})


def test_splitter_rejects_bad_limit():
    with pytest.raises(ValueError):
        LineSplitter(strip_flow_control=True, max_line_bytes=0)


def test_tight_form_reads_as_the_lenient_form():
    """The tight form (what the host sends, read by one pattern per command) and the same
    command with blanks, signs and leading zeros (read by the scanner) give equal objects of
    the same types; out of range, the tight form gets the scanner's error line."""
    from spmctl import protocol as P

    for tight, loose in [(b"MY1P-2R3y4p5r-6\n", b"  M Y+1 P-2 R 03 y4 p 5 r -6 \r\n"),
                         (b"MY-1P0R7", b"M\tY-1P+0R07"), (b"f3,4", b"f 3 , 4"), (b"E", b" E ")]:
        a, b = P.parse_command(tight), P.parse_command(loose)
        assert a == b and type(a) is type(b)
        assert [type(getattr(a, k)) for k in vars(a)] == [type(getattr(b, k)) for k in vars(b)]
    err = P.parse_command(b"MY2147483648P0R0")
    assert isinstance(err, P.ErrorReply) and err.code == P.ErrorCode.OUT_OF_RANGE
    assert P.parse_command(b"f1,-2").message == 'j = -2 outside [0, 2147483647] in "f1,-2"'
