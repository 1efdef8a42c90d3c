"""The host's frame codec against the firmware's own (its source under CPython) and against
binascii's CRC-16/CCITT-FALSE; the clock fit and the IMU timeline against known truth."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings, strategies as st

from spmctl.device.board_runtime import load_board, micropython_module, ticks_module
from spmctl.host import frames as F
from spmctl.host.mcu import ClockFit, ImuTimeline, Unwrapper

_LINK = load_board({"micropython": micropython_module(), "time": ticks_module(lambda: 0.0)},
                   names=("spm_link",))["spm_link"]
_TABLE = _LINK.crc_table()


def test_crc_check_value():
    assert F.crc16(b"123456789") == 0x29B1  # CRC-16/CCITT-FALSE check value


@given(st.binary(min_size=0, max_size=250))
@settings(max_examples=200, deadline=None)
def test_firmware_crc_equals_the_host_crc(data):
    assert _LINK.crc16(_TABLE, data, 0, len(data)) == F.crc16(data)


@given(st.lists(st.binary(max_size=40), min_size=1, max_size=8), st.binary(max_size=30))
@settings(max_examples=100, deadline=None)
def test_decoder_round_trip_and_resync_after_garbage(payloads, garbage):
    stream = b"".join(F.encode_frame(k, p) for k, p in enumerate(payloads))
    dec = F.FrameDecoder()
    got = dec.feed(garbage + b"\x7e" + stream)
    # garbage may swallow at most the frames up to its resync; every later one is intact
    assert got == [(k & 15, p) for k, p in enumerate(payloads)][len(payloads) - len(got):]
    dec2 = F.FrameDecoder()
    out = []
    for b in stream:  # byte by byte
        out += dec2.feed(bytes([b]))
    assert out == [(k & 15, p) for k, p in enumerate(payloads)]


def test_firmware_receiver_accepts_host_frames_in_order_only():
    got, sent = [], []
    link = _LINK.Link(lambda buf, i, n: got.append(bytes(buf[i:i + n])),
                      lambda v: sent.append(bytes(v)))
    frames = [F.encode_frame(k, bytes([7, k])) for k in range(20)]
    data = b"".join(frames[:3]) + frames[2] + frames[4] + frames[3]
    link.feed(data, len(data))
    assert got == [bytes([7, 0]), bytes([7, 1]), bytes([7, 2]), bytes([7, 3])]
    assert link.out_of_order == 2  # the duplicate and the early frame 4
    # every refusal is answered with an ack repeating the expected number
    assert all(F.FrameDecoder().feed(s) == [(3, b"")] for s in sent[:2])


def test_clock_fit_recovers_rate_and_offset():
    rng = np.random.default_rng(3)
    fit = ClockFit()
    rate, off = 1.0042, 12.5
    for k in range(40):
        t = 0.25 * k
        rtt = 0.002 + abs(rng.normal(0, 0.001))
        fit.add(t, t + rtt, off + rate * (t + rtt / 2))
    assert abs(fit.rate - rate) < 1e-5
    assert abs(fit.mcu_at(5.0) - (off + rate * 5.0)) < 1e-4


def test_unwrapper():
    u = Unwrapper(1 << 30)
    seq = [(1 << 30) - 10, (1 << 30) - 1, 5, 100]
    assert [u(x) for x in seq] == [(1 << 30) - 10, (1 << 30) - 1, (1 << 30) + 5, (1 << 30) + 100]


def test_imu_timeline_times_each_sample_from_the_reads():
    ident = {"gyro_udps_per_lsb": 17500, "accel_ug_per_lsb": 122, "tag_gyro": 1,
             "tag_accel": 2, "imu_odr_hz": 208}
    tl = ImuTimeline(ident)
    period = 1 / (208 * 1.01)        # the part's oscillator 1 % fast
    t0 = 0.0031
    word_g = bytes([1 << 3, 1, 0, 0, 0, 0, 0])
    word_a = bytes([2 << 3, 0, 0, 0, 0, 0x20, 0x1F])
    made = 0
    times = []
    for slot in range(400):
        t_read = 0.02 * slot + 1e-4
        n = int((t_read - t0) // period) + 1 - made if t_read >= t0 else 0
        s = tl.add(t_read, (word_g + word_a) * n)
        made += n
        times += list(s.t_device)
    true = t0 + period * np.arange(made)
    err = np.abs(np.array(times) - true)
    assert err.max() < 0.5 * period   # never worse than half a sample period
    assert err[true > 3.0].max() < 2e-4  # after 3 s of reads (homing takes longer): 0.2 ms
    assert tl.unpaired == 0
    np.testing.assert_allclose(s.gyro[0], [np.radians(17.5e-3), 0, 0])
    np.testing.assert_allclose(s.accel[0], [0, 0, 0x1F20 * 0.122e-3 * 9.80665])


def test_imu_timeline_pairs_irregular_bursts_word_by_word():
    """A burst that starts with an accelerometer word, ends with a gyroscope word, holds an
    unknown tag or two gyroscope words in a row is paired word by word (gyro with the accel
    after it, across reports); regular bursts (gyro, accel, ...) give the same samples."""
    ident = {"gyro_udps_per_lsb": 17500, "accel_ug_per_lsb": 122, "tag_gyro": 1,
             "tag_accel": 2, "imu_odr_hz": 208}

    def word(tag, k):
        return bytes([tag << 3]) + np.array([k, -k, 2 * k], "<i2").tobytes()

    bursts = [[(1, 1), (2, 2), (1, 3), (2, 4)], [(2, 5), (1, 6)], [(2, 7), (1, 8), (1, 9)],
              [(2, 10), (3, 11), (1, 12), (2, 13)], [(1, 14), (2, 15)]]
    tl = ImuTimeline(ident)
    gyro, accel = [], []
    for k, b in enumerate(bursts):
        s = tl.add(0.02 * (k + 1), b"".join(word(t, v) for t, v in b))
        gyro += list(s.gyro[:, 0] / tl.g_scale)
        accel += list(s.accel[:, 0] / tl.a_scale)
    assert np.allclose(gyro, [1, 3, 6, 9, 12, 14]) and np.allclose(accel, [2, 4, 7, 10, 13, 15])
    assert tl.unpaired == 3  # the accel without a gyro, the gyro overwritten, tag 3
    assert tl.count == 6


def test_the_firmware_states_the_declared_frame_messages():
    """The board's MicroPython source restates every declared framed message (its id, and for
    the report its whole layout); the host's codec packs and reads them by the declaration."""
    import struct

    from spmctl.protocol.framed import FRAME_MESSAGES, wire_format

    c = F.fw_constants()
    ids = {k: v for k, v in c.items() if k[:2] in ("M_", "R_")}
    declared = {("M_" if m.direction == "command" else "R_") + m.name: int(m.prefix, 16)
                for m in FRAME_MESSAGES}
    assert ids == declared
    report = next(m for m in FRAME_MESSAGES if m.name == "REPORT")
    assert wire_format(report) == c["REPORT_FMT"]
    assert struct.calcsize(c["REPORT_FMT"]) == c["REPORT_HEAD"]
    # each host message the codec builds is the declared size, and the firmware takes it
    # (a wrong length is answered ERROR 2: that it does not answer so is the check)
    from spmctl.device.emulator import make_emulator

    emu = make_emulator("ideal", "spmctl", seed=0)
    built = {"IDENTIFY": F.msg_identify(0), "CLOCK": F.msg_clock(1), "ENABLE": F.msg_enable(),
             "DISABLE": F.msg_disable(), "ESTOP": F.msg_estop(), "PING": F.msg_ping(),
             "SLOT": F.msg_slot(10**6, (0, 0, 0)), "RESEND": F.msg_resend(1)}
    for k, m in enumerate(m for m in FRAME_MESSAGES if m.direction == "command"):
        payload = built[m.name]
        assert len(payload) == struct.calcsize(wire_format(m)) and payload[0] == declared[
            "M_" + m.name]
        emu.receive(F.encode_frame(k, payload))
        emu.run_ticks(1)
        got = [F.decode_payload(p) for _, p in F.FrameDecoder().feed(emu.take_output())]
        assert not [g for g in got if isinstance(g, F.FwError)], (m.name, got)
        assert got, m.name


def test_resend_returns_the_same_report_and_gone_past_the_window():
    from spmctl.device.emulator import make_emulator

    emu = make_emulator("ideal", "spmctl", seed=0)
    emu.run_ticks(20)
    reports = [F.decode_payload(p) for _, p in F.FrameDecoder().feed(emu.take_output())]
    reports = [r for r in reports if isinstance(r, F.Report)]
    keep = emu.firmware.fw.kept_slot.__len__()
    newest = reports[-1].slot
    for k, s in enumerate((newest, newest - keep + 1, newest - keep, newest + 1)):
        emu.receive(F.encode_frame(k, F.msg_resend(s)))
        got = [F.decode_payload(p) for _, p in F.FrameDecoder().feed(emu.take_output())]
        if newest - keep < s <= newest:
            assert got == [next(r for r in reports if r.slot == s)]
        else:
            assert got == [F.Gone(s, newest)]


class _Wire:
    """A byte link that keeps what the host wrote and hands it frames to read."""

    def __init__(self):
        self.sent, self.inbox, self.t = [], [], 0.0

    def write(self, data):
        self.sent.append(bytes(data))

    def read(self, timeout):
        self.t += timeout
        return self.inbox.pop(0) if self.inbox else b""

    def now(self):
        return self.t


def test_only_an_empty_frame_is_a_negative_acknowledgement():
    """A report that expects the number of a frame still on the wire (it crossed it) is no
    reason to send everything again; an empty frame repeating that number (the board refused
    a frame) is, at once."""
    import struct

    from spmctl.host.mcu import McuLink

    wire = _Wire()
    mcu = McuLink(wire)
    report = struct.pack("<BIIiiiBBBHB", F.fw_constants()["R_REPORT"], 1, 0, 0, 0, 0, 0, 0, 0,
                         0, 0)
    mcu.send(F.msg_ping())
    wire.inbox.append(F.encode_frame(1, report))      # acks frame 0
    mcu.poll(0.001)
    mcu.send(F.msg_ping())                            # frame 1 on the wire
    wire.inbox.append(F.encode_frame(1, report))      # a report that crossed it
    mcu.poll(0.001)
    assert mcu.retransmissions == 0 and len(wire.sent) == 2
    wire.inbox.append(F.encode_frame(1, b""))         # the board refused frame 1
    mcu.poll(0.001)
    assert mcu.retransmissions == 1 and wire.sent[-1] == F.encode_frame(1, F.msg_ping())


def test_imu_timeline_refuses_a_partial_fifo_word():
    ident = {"gyro_udps_per_lsb": 17500, "accel_ug_per_lsb": 122, "tag_gyro": 1,
             "tag_accel": 2, "imu_odr_hz": 208}
    tl = ImuTimeline(ident)
    try:
        tl.add(0.02, bytes(7 * 2 + 3))
    except ValueError as exc:
        assert "7-byte words" in str(exc)
    else:
        raise AssertionError("a partial word was accepted")
    assert tl.count == 0
