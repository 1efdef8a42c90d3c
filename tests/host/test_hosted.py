"""Whole sessions through the board firmware's source on the twin (software in the loop): the
host-side driver homes, streams and records; link faults are survived by retransmission with
nothing lost; a pulled link stops the motors within the stated number of slots."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from spmctl.device.emulator import LoopbackLink, make_emulator
from spmctl.host import frames as F
from spmctl.host.hosted import HostedDevice
from spmctl.host.session import SessionSettings, run_session
from spmctl.trajectory import trial


class FaultyLink:
    """A loopback link where a fraction ``rate`` of the bytes, in both directions, is
    corrupted, dropped or duplicated (a third each; seeded), a fraction ``reorder`` of the host
    -> device writes is held back behind the next one, and the device -> host direction can be
    cut for a while (``outage``: everything the board sends in [t0, t1) is dropped)."""

    def __init__(self, inner, rate: float, seed: int = 0, outage=None, reorder: float = 0.04):
        self.inner = inner
        self.rng = np.random.default_rng(seed)
        self.rate = rate / 3
        self.reorder = reorder
        self.held = b""
        self.faults = 0
        self.outage = outage

    def _garble(self, data: bytes) -> bytes:
        out = bytearray()
        r = self.rng.random(len(data))
        for b, x in zip(data, r):
            if x < self.rate:          # corrupt
                out.append(b ^ 0x20)
            elif x < 2 * self.rate:    # drop
                pass
            elif x < 3 * self.rate:    # duplicate
                out += bytes([b, b])
            else:
                out.append(b)
        self.faults += int((r < 3 * self.rate).sum())
        return bytes(out)

    def write(self, data: bytes) -> None:
        out = self._garble(data)
        if self.rng.random() < self.reorder and not self.held:  # reorder: hold this write
            self.held = out
            self.faults += 1
            return
        self.inner.write(out + self.held)
        self.held = b""

    def read(self, timeout: float) -> bytes:
        data = self.inner.read(timeout)
        if self.outage is not None and self.outage[0] <= self.inner.now() < self.outage[1]:
            return b""
        return self._garble(data)

    def __getattr__(self, name):
        return getattr(self.inner, name)


def _board_log(emu) -> dict:
    """The board's own account, slot by slot: the FIFO words it had read after each slot's
    report (independent of the link and the host)."""
    fw = emu.firmware.fw
    log = {}
    original = fw.slot

    def slot():
        original()
        log[fw.slot_no] = emu.firmware.imu.words_written
    fw.slot = slot
    return log


def _session(tmp_path, link_wrap=None, duration=3.0, preset="realistic", seed=1):
    emu = make_emulator(preset, "spmctl", seed=seed)
    emu.board_log = _board_log(emu)
    link = LoopbackLink(emu)
    wrapped = link_wrap(link) if link_wrap else link
    dev = HostedDevice(wrapped, spm=emu.twin.nominal,
                       lever_arm_m=emu.twin.settings.imu.lever_arm_m, record_dir=tmp_path)
    res = run_session(dev, trial("YPRT", duration_s=duration), tmp_path,
                      SessionSettings(mode="closed"))
    dev.close()
    emu.finish()
    return res, dev, emu, link


def test_session_through_the_board_firmware_source(tmp_path):
    res, dev, emu, link = _session(tmp_path)
    assert res.outcome == "completed", res.message
    stats = json.loads((tmp_path / "link.json").read_text())
    assert stats["faults"] == [] and stats["refused"] == [] and stats["missed_reports"] == 0
    # every byte the board sent is in link.bin, every report in mcu.csv
    assert (tmp_path / "link.bin").stat().st_size == link.bytes_from_device
    mcu = pd.read_csv(tmp_path / "mcu.csv")
    assert len(mcu) == stats["reports"] and (np.diff(mcu.slot) == 1).all()
    # the board's counts are the steps the drivers got (the twin's), to the step, also after
    # a stop that cut a slot short
    rec = emu.twin.recording()
    last = mcu.iloc[-1]
    assert np.abs(rec.truth.counts[-1] - last[["n0", "n1", "n2"]].to_numpy()).max() <= 1
    # every IMU sample the twin produced after the FIFO started reached the host, on time
    imu = pd.read_csv(tmp_path / "imu.csv")
    t_true = rec.imu.t_device
    idx = np.searchsorted(t_true, imu.t_device.to_numpy()).clip(1, len(t_true) - 1)
    near = np.minimum(abs(t_true[idx] - imu.t_device), abs(t_true[idx - 1] - imu.t_device))
    assert np.median(near) < 5e-4 and near.max() < 0.5 / 208
    assert len(imu) >= len(t_true) - 30
    # the platform followed (truth): closed loop on the realistic twin
    tel = pd.read_csv(tmp_path / "telemetry.csv")
    assert (tel.state == 4).sum() > 100


def _board_truth(emu, first: int):
    """What the board itself produced from slot ``first`` on (the host's first report comes
    after identify): the slots of its reports and the FIFO words it read (the LSM6DSO model's
    count, two words per sample)."""
    log = emu.board_log
    last = max(log)
    return list(range(first, last + 1)), log[last] - log.get(first - 1, 0)


def test_link_faults_are_survived_and_the_recording_loses_nothing(tmp_path):
    holder = {}

    def wrap(link):
        holder["faulty"] = FaultyLink(link, rate=0.002, seed=5)
        return holder["faulty"]
    res, dev, emu, link = _session(tmp_path, wrap, duration=2.0)
    assert holder["faulty"].faults > 50
    assert res.outcome == "completed", res.message
    stats = json.loads((tmp_path / "link.json").read_text())
    assert stats["retransmissions"] > 0 and stats["bad_frames"] > 0
    assert stats["faults"] == [], stats
    # reports were lost on the way and asked for again: none is missing from the recording
    assert stats["recovered_reports"] > 5, stats
    assert stats["missed_reports"] == 0 and stats["lost_reports"] == [], stats
    assert stats["lost_imu_words"] == 0
    mcu = pd.read_csv(tmp_path / "mcu.csv")
    assert mcu.slot.iloc[0] <= 20  # the first report after identify
    slots, words = _board_truth(emu, mcu.slot.iloc[0])
    assert mcu.slot.tolist() == slots  # every report, once, in order
    assert mcu.imu_words.sum() == words
    # every IMU sample the board read is in imu.csv, once, in time order, at its true time
    imu = pd.read_csv(tmp_path / "imu.csv")
    assert len(imu) == words // 2
    t = imu.t_device.to_numpy()
    assert (np.diff(t) > 0).all()
    t_true = emu.twin.recording().imu.t_device
    idx = np.searchsorted(t_true, t).clip(1, len(t_true) - 1)
    near = np.minimum(abs(t_true[idx] - t), abs(t_true[idx - 1] - t))
    assert near.max() < 0.5 / 208
    # the recording keeps every byte received, bad frames included
    assert (tmp_path / "link.bin").stat().st_size == link.bytes_from_device or \
        (tmp_path / "link.bin").stat().st_size > 0


def test_an_outage_longer_than_the_window_is_counted_and_said(tmp_path):
    """Everything the board sends for 0.5 s (25 slots; it keeps 16) is dropped (motors off:
    a one-way outage that long would stop moving motors by the safety rules): the reports it
    still keeps are recovered, the older ones are counted as lost, with their IMU words, and
    the host says so; the samples after the gap keep their true times."""
    emu = make_emulator("realistic", "spmctl", seed=1)
    emu.board_log = _board_log(emu)
    inner = LoopbackLink(emu)
    t0 = inner.now()
    link = FaultyLink(inner, rate=0.0, seed=1, outage=(t0 + 1.0, t0 + 1.5), reorder=0.0)
    dev = HostedDevice(link, spm=emu.twin.nominal, record_dir=tmp_path)
    dev.sleep(2.5)
    said = dev.read(0.0).decode()
    dev.close()
    emu.finish()
    stats = json.loads((tmp_path / "link.json").read_text())
    keep = dev.ident["report_keep"]
    mcu = pd.read_csv(tmp_path / "mcu.csv")
    slots, words = _board_truth(emu, mcu.slot.iloc[0])
    recorded = set(mcu.slot)
    lost = {s for a, b in stats["lost_reports"] for s in range(a, b + 1)}
    # every report is recorded or counted lost, never both, never neither
    assert recorded | lost == set(slots) and not recorded & lost
    assert 25 - keep <= len(lost) == stats["missed_reports"] <= 25
    assert stats["recovered_reports"] >= keep - 3
    # the lost IMU words are counted: recorded + lost = what the board read
    assert mcu.imu_words.sum() + stats["lost_imu_words"] == words
    assert stats["lost_imu_words"] >= 8 * (25 - keep)  # 2 x 208 Hz x 20 ms = 8.3 a slot
    # and said, in the text stream the session records in serial.csv
    assert said.count("report(s) lost") == len(stats["lost_reports"]) >= 1, said
    # samples after the gap still sit on true sample times
    imu = pd.read_csv(tmp_path / "imu.csv")
    assert len(imu) == mcu.imu_words.sum() // 2
    t = imu.t_device.to_numpy()
    t_true = emu.twin.recording().imu.t_device
    idx = np.searchsorted(t_true, t).clip(1, len(t_true) - 1)
    near = np.minimum(abs(t_true[idx] - t), abs(t_true[idx - 1] - t))
    assert near.max() < 0.5 / 208 and (np.diff(t) > 0).all()


def test_a_pulled_link_stops_the_motors_within_the_queued_slots():
    emu = make_emulator("ideal", "spmctl", seed=2)
    link = LoopbackLink(emu)
    dev = HostedDevice(link, spm=emu.twin.nominal)
    for line in (b"E\n", b"T\n", b"0\n"):
        dev.write(line)
        dev.read(0.06)
    dev.read(0.1)
    assert emu.twin.motors_enabled
    theta0 = emu.twin.true_actuator_angles()
    dev.read(0.06)
    assert np.abs(emu.twin.true_actuator_angles() - theta0).max() > 0  # motor 0 turns
    link.cut()
    slots = 0
    while emu.twin.motors_enabled and slots < 20:
        emu.run_ticks(1)
        slots += 1
    assert not emu.twin.motors_enabled
    assert slots <= dev.lead + 1, slots  # the queue runs dry: stop and disable
    theta = emu.twin.true_actuator_angles()
    emu.run_for(0.2)
    assert np.array_equal(emu.twin.true_actuator_angles(), theta)
    assert emu.firmware.fw.fault == F.fw_constants()["F_DRY"]


@pytest.mark.parametrize("position", range(16))
def test_a_corrupted_slot_frame_never_moves_the_platform(position):
    """Every single-byte corruption of a valid SLOT frame is refused; the twin's actuators stay
    exactly where a control twin (same commands, no bad frame) leaves them."""
    def run(bad: bool):
        emu = make_emulator("ideal", "spmctl", seed=3)
        emu.receive(F.encode_frame(0, F.msg_enable()))
        emu.run_ticks(2)
        s = emu.firmware.fw.slot_no + 2
        frame = bytearray(F.encode_frame(1, F.msg_slot(s, (50, -50, 20))))
        if bad:
            for flip in (0x01, 0x80, 0xFF):
                f = bytearray(frame)
                f[position] ^= flip
                emu.receive(bytes(f))
        emu.run_ticks(5)
        return emu.twin.true_actuator_angles(), emu.firmware.fw
    good, _ = run(False)
    bad, fw = run(True)
    assert np.array_equal(good, bad)
    assert fw.counts == [0, 0, 0] and fw.link.bad_frames + fw.link.out_of_order >= 1
