"""The host-side session driver for the board firmware: estimation and control on the PC.

The board only executes step slots and streams its IMU FIFO (``spmctl/device/board``). The
PC runs our firmware logic (``spmctl.device.firmware.Firmware`` with the ``spmctl`` variant:
homing with settle, gyro bias and level; position, open-loop feed-forward and closed-loop
vector PID + feed-forward; the estimator over every streamed sample with its MCU timestamp;
the pose through forward kinematics or the calibrated model of the step counts) against
``BoardHardware``, a hardware interface whose speeds become step slots sent ``lead_slots``
ahead of the board's clock and whose IMU and clock come from the board's reports.

``HostedDevice`` offers the seed's text protocol to ``spmctl.host.session`` (the same session,
run folder and analysis as for the seed's firmware) and drives the board over ``McuLink``.
Besides the session's files it records ``mcu.csv`` (every slot report), ``imu.csv`` (every IMU
sample, SI units, MCU time) and ``link.bin`` (every byte the board sent), flushed per write,
and ``link.json`` (link statistics: retransmissions, bad frames, faults) when it closes.
"""

from __future__ import annotations

import json
import math
from collections import deque
from pathlib import Path

import numpy as np

from spmctl import protocol as P
from spmctl.control import ActuatorLimits
from spmctl.device.firmware import Firmware
from spmctl.device.variants import FirmwareVariant, variant as get_variant
from spmctl.host import frames as F
from spmctl.errors import LinkLost
from spmctl.files import write_all
from spmctl.host.mcu import ClockFit, ImuTimeline, LostReports, McuLink, ReportWindow, Unwrapper
from spmctl.hardware import HardwareInterface, ImuSamples

__all__ = ["BoardHardware", "HostedDevice", "probe_board", "REALTIME_LEAD_SLOTS"]

REALTIME_LEAD_SLOTS = 10
"""Slots planned ahead on a link in real time (a serial port): the host may be descheduled for
up to 200 ms before the board's queue runs dry. In process, on a virtual clock, 4 suffice."""


FIRST_SLOT_MARGIN = 2
"""The first slot after ENABLE goes at least this many slots past the board's slot as the host
knows it: reports that waited in the port's buffer (the host was busy building its logic, or
descheduled) make the board's slot look older than it is, and a first slot in the past is
refused (and stops the motors). Until then the logic's ticks run and nothing is stepped."""


_IMU_ROW = b"%.6f,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g\r\n"
"""One imu.csv row: MCU time (s), gyroscope (rad/s), accelerometer (m/s^2)."""


class BoardHardware(HardwareInterface):
    """What the host-side firmware logic sees of the board: the slot being planned."""

    def __init__(self, dev: "HostedDevice"):
        self.dev = dev

    def enable_motors(self) -> None:
        self.dev.set_enabled(True)

    def disable_motors(self) -> None:
        self.dev.set_enabled(False)

    @property
    def motors_enabled(self) -> bool:
        return self.dev.enabled

    def set_speeds(self, steps_per_s) -> None:
        # plain floats, a copy (the slot plan's arithmetic is on floats)
        self.dev.speeds = np.asarray(steps_per_s, dtype=float).tolist()

    def step_counts(self) -> np.ndarray:
        # the logic asks ~3 times a tick: the array of the list planned (a new list each
        # slot, never changed in place) made once, a copy of it handed out each time
        dev = self.dev
        counts, array = dev._counts_array
        if counts is not dev.planned_counts:
            counts = dev.planned_counts
            array = np.array(counts, dtype=np.int64)
            dev._counts_array = (counts, array)
        return array.copy()

    def read_imu(self) -> ImuSamples:
        return self.dev.take_imu()

    def step_counts_at(self, t_device: float) -> np.ndarray:
        """The counts the scheduled slots give at MCU time ``t_device`` (steps spread
        evenly over each slot)."""
        return self.dev.counts_at(t_device)

    def mcu_time_s(self) -> float:
        return self.dev.planned_time


class HostedDevice:
    """The board firmware plus the host-side control, behind the seed's text protocol.

    ``link``: a byte link to the board (a serial port, or ``LoopbackLink`` to the emulator).
    ``variant``: firmware logic (default ``spmctl``); ``calibration``: a ``Calibration``;
    ``spm``: the nominal model the controllers use; ``lever_arm_m``: the IMU's position.
    """

    def __init__(self, link, variant: str | FirmwareVariant = "spmctl", calibration=None,
                 spm=None, lever_arm_m=None, lead_slots: int = 4,
                 record_dir: str | Path | None = None, clock_query_s: float = 0.25):
        import dataclasses

        self.link = link
        self._lost: LinkLost | None = None
        self.mcu = McuLink(link)
        self._files = []
        self._mcu_csv = self._imu_csv = None
        self._record_dir = None if record_dir is None else Path(record_dir)
        if record_dir is not None:
            self._open_records(Path(record_dir))
        self.ident = self.mcu.identify()
        i = self.ident
        self.slot_s = i["slot_us"] * 1e-6
        self.max_steps = int(i["max_steps_per_slot"])
        self.queue_slots = int(i["queue_slots"])
        limits = ActuatorLimits(int(i["steps_per_rev"]), int(i["microsteps"]),
                                float(i["pulley_ratio"]), float(i["max_step_rate"]))
        v = get_variant(variant) if isinstance(variant, str) else variant
        if lever_arm_m is not None and v.lever_arm_body_m is None:
            v = dataclasses.replace(v, lever_arm_body_m=tuple(lever_arm_m))
        self.lead = int(lead_slots)
        # a lost slot frame must be sent again well before the queue runs dry: at most half
        # the lead (40 ms in process, where acknowledgements come with the next report)
        self.mcu.rto_s = min(self.mcu.rto_s, 0.5 * self.lead * self.slot_s)
        self.unwrap = Unwrapper(int(i["ticks_period"]))
        self.clock_fit = ClockFit()
        self.timeline = ImuTimeline(i)
        self.enabled = False
        self.speeds = [0.0, 0.0, 0.0]
        # the slot plan on plain floats and ints (numpy's per-call cost dominates at 3)
        self._frac = [0.0, 0.0, 0.0]  # steps asked for and not yet sent, per motor
        self.planned_counts = [0, 0, 0]  # the counts after the slots planned
        self._counts_array: tuple = (None, None)  # (planned_counts, as an array)
        self.planned_slot: int | None = None
        self.planned_time = 0.0
        self._anchor: tuple[int, float] | None = None
        self._imu: list[ImuSamples] = []
        # (t_start, counts before, steps) per slot: the plan's lists of ints
        self._history: deque = deque(maxlen=64)
        self._clock_tags: dict[int, float] = {}
        self._next_tag = 1
        self._next_query = -math.inf
        self.clock_query_s = clock_query_s
        self.last_report: F.Report | None = None
        self.fault = 0
        self.faults: list[str] = []
        self.refused: list[F.Refused] = []
        self.slots_sent = 0
        self.reports = 0
        self.missed_reports = 0    # reports that never arrived, not even when asked again
        self.lost: list[tuple[int, int]] = []  # their slot ranges
        self.lost_imu_words = 0    # FIFO words the board read that never reached the host
        self._words_end: int | None = None  # the board's word counter after the last report
        self.window = ReportWindow(int(i["report_keep"]))
        self._caught_up = False
        self._armed = False
        self._last_send = 0.0
        self.max_send_gap_s = 0.0  # the longest wait between two slots sent (host busy)
        self.fw = Firmware(BoardHardware(self), v, spm=spm, limits=limits,
                           calibration=calibration)
        self.fw.clock = self.mcu_now
        self.now = link.now  # the link's clock itself: the session reads it ~5 times a slot

    # ------------------------------------------------------------------ records
    def _open_records(self, folder: Path) -> None:
        folder.mkdir(parents=True, exist_ok=True)
        # created exclusively: an earlier recording is never truncated; unbuffered: each write
        # goes to the operating system at once (what a flush after each write did)
        raw = open(folder / "link.bin", "xb", buffering=0)
        fm = open(folder / "mcu.csv", "xb", buffering=0)
        fi = open(folder / "imu.csv", "xb", buffering=0)
        self._files = [raw, fm, fi]
        self.mcu.raw_log = raw  # written by McuLink.poll at every read
        # rows written as csv.writer writes them (commas, "\r\n"; numbers only, nothing to
        # quote), formatted in one go per report, ASCII bytes
        self._mcu_csv, self._imu_csv = fm, fi
        write_all(fm, b"t_host,slot,t_device,n0,n1,n2,flags,fault,queued,imu_words\r\n")
        write_all(fi, b"t_device,gx,gy,gz,ax,ay,az\r\n")

    # ------------------------------------------------------------------ board side
    def mcu_now(self) -> float:
        t = self.clock_fit.mcu_at(self.link.now())
        return self.planned_time if t is None else t

    def set_enabled(self, on: bool) -> None:
        self.mcu.send(F.msg_enable() if on else F.msg_disable())
        if on != self.enabled:
            self._armed = False  # no slot sent since ENABLE: the board's queue is empty
        self.enabled = on
        self._frac = [0.0, 0.0, 0.0]
        self.speeds = [0.0, 0.0, 0.0]

    def counts_at(self, t: float) -> np.ndarray:
        for t0, before, steps in reversed(self._history):
            if t >= t0:
                w = min(1.0, (t - t0) / self.slot_s)
                return np.array([b + s * w for b, s in zip(before, steps)], dtype=float)
        return np.array(self._history[0][1] if self._history else self.planned_counts,
                        dtype=float)

    def take_imu(self) -> ImuSamples:
        # one report per tick is the rule: its samples as they are (fresh arrays, held nowhere
        # else), without concatenate's copies
        out = self._imu[0] if len(self._imu) == 1 else ImuSamples.concatenate(self._imu)
        self._imu = []
        return out

    def _on_report(self, r: F.Report) -> None:
        """A report as it arrives (any order): the clock anchor and the board's latest state
        at once (faults act at once); the recording and the IMU in slot order."""
        if self._anchor is None:
            self._anchor = (r.slot, self.unwrap(r.t_us) * 1e-6)
            self.planned_slot = r.slot + self.lead
        if self.last_report is None or r.slot > self.last_report.slot:
            self.last_report = r
            if r.fault and r.fault != self.fault:
                name = F.fault_name(r.fault)
                self.faults.append(name)
                self.enabled = False
                self.fw.drive_fault(f"step firmware stopped the motors: {name}")
            self.fault = r.fault
        self._take_ordered(self.window.add(r))

    def _on_gone(self, msg: F.Gone) -> None:
        if self.window.next is not None and msg.slot == self.window.newest + 1 and \
                msg.newest <= self.window.newest:
            self._caught_up = True  # the board has no report newer than ours
        self._take_ordered(self.window.mark_gone(msg.slot, msg.newest))

    def _take_ordered(self, items: list) -> None:
        for item in items:
            if isinstance(item, LostReports):
                n = item.last - item.first + 1
                self.missed_reports += n
                self.lost.append((item.first, item.last))
                self.fw.print(P.TextLine(
                    f"spmfw: {n} report(s) lost, slots {item.first}-{item.last} (not kept on "
                    f"the board any more); their IMU samples are counted in link.json"))
            else:
                self._record(item)

    def _record(self, r: F.Report) -> None:
        now = self.link.now()
        t_dev = self.unwrap(r.t_us) * 1e-6
        self.reports += 1
        n_words = len(r.raw) // 7
        if self._words_end is not None:  # words the board read that no report brought
            gap = (r.words - n_words - self._words_end) & 0xFFFF
            if gap:
                self.lost_imu_words += gap
                self.timeline.skip(gap)
        self._words_end = r.words
        samples, rows = self.timeline.add_rows(t_dev, r.raw)
        if rows:  # (seven numbers a sample: no ImuSamples.__len__ call)
            self._imu.append(samples)
        if self._mcu_csv is not None:
            c0, c1, c2 = r.counts
            write_all(self._mcu_csv, b"%.6f,%d,%.6f,%d,%d,%d,%d,%d,%d,%d\r\n" % (
                now, r.slot, t_dev, c0, c1, c2, r.flags, r.fault, r.queued, n_words))
            if rows:  # every row's numbers, formatted by one %
                write_all(self._imu_csv, _IMU_ROW * (len(rows) // 7) % tuple(rows))

    def _plan(self) -> None:
        """Run the control logic for every slot up to ``lead`` slots past the last report."""
        report = self.last_report
        if report is None:
            return
        s0, t0 = self._anchor
        # the slot the board is in: its last report, or later by the clock when reports were
        # lost (the queue must not run dry because a report did not arrive)
        now_slot = report.slot
        fit = self.clock_fit  # ClockFit.mcu_at, and max and min below, inline: ~5 calls a slot
        if fit.offset is not None:
            t_mcu = fit.offset + fit.rate * (self.link.now() - fit._mid0)
            by_clock = s0 + int((t_mcu - t0) // self.slot_s)
            if by_clock > now_slot:  # noqa: PLR1730 - max without the call
                now_slot = by_clock
        # never more than the board can queue beyond the last slot it reported
        last = now_slot + self.lead
        if last > report.slot + self.queue_slots - 1:  # noqa: PLR1730 - min without the call
            last = report.slot + self.queue_slots - 1
        while self.planned_slot <= last:
            p = self.planned_slot
            self.planned_time = t0 + (p - s0) * self.slot_s
            self.fw.tick()
            if self.enabled and (self._armed or p > now_slot + FIRST_SLOT_MARGIN):
                if self._armed:  # how long the board's queue went without a new slot
                    t = self.link.now()
                    self.max_send_gap_s = max(self.max_send_gap_s, t - self._last_send)
                    self._last_send = t
                else:
                    self._last_send = self.link.now()
                self._armed = True
                slot_s, m = self.slot_s, self.max_steps
                frac = [f + v * slot_s for f, v in zip(self._frac, self.speeds)]
                # rounded ties to even (np.rint's rule) within np.clip's bounds; a NaN stays
                # NaN (msg_slot refuses it)
                n = [round(x) if x == x else x for x in [min(max(f, -m), m) for f in frac]]
                self._frac = [f - k for f, k in zip(frac, n)]
                self.mcu.send(F.msg_slot(p, n))
                counts = self.planned_counts
                # the lists as they are (neither is changed later): counts_at's arithmetic
                # turns their ints into floats as float() did
                self._history.append((self.planned_time, counts, n))
                self.planned_counts = [c + k for c, k in zip(counts, n)]
                self.slots_sent += 1
            self.planned_slot = p + 1

    def service(self, timeout: float) -> None:
        """Talk to the board for up to ``timeout`` s (or until the logic printed something)."""
        # the clock read once where it may have moved (after a poll), without the lookups
        clock = self.link.now
        poll, window, fw = self.mcu.poll, self.window, self.fw
        now = clock()
        end = now + max(0.0, timeout)
        while True:
            if now >= self._next_query:
                tag = self._next_tag
                self._next_tag = tag % 0x3FFFFFFF + 1
                self._clock_tags[tag] = now
                self.mcu.send(F.msg_clock(tag))
                self._next_query = now + self.clock_query_s
            # max(0.0, min(0.005, end - now)) without the two calls
            wait = end - now
            wait = 0.005 if wait > 0.005 else wait if wait > 0.0 else 0.0  # noqa: FURB136
            for msg in poll(wait):
                if isinstance(msg, F.Report):
                    self._on_report(msg)
                elif isinstance(msg, F.ClockTime):
                    sent = self._clock_tags.pop(msg.tag, None)
                    if sent is not None:
                        self.clock_fit.add(sent, clock(),
                                           self.unwrap_clock(msg.ticks_us) * 1e-6)
                elif isinstance(msg, F.Refused):
                    self.refused.append(msg)
                elif isinstance(msg, F.Gone):
                    self._on_gone(msg)
            if window.asked:
                for s in window.due(clock()):
                    self.mcu.send(F.msg_resend(s))
            self._plan()
            now = clock()
            if fw.out or now >= end - 1e-9:
                return

    def unwrap_clock(self, ticks: int) -> int:
        """Clock replies interleave with reports: unwrap against the report counter."""
        last = self.unwrap.last
        if last is None:
            return ticks
        base = self.unwrap.base
        period = self.unwrap.period
        value = base + ticks
        if ticks < last - period // 2:
            value += period
        return value

    # ------------------------------------------------------------------ text link (Session)
    def write(self, data: bytes) -> None:
        if self._lost is not None:  # nothing typed now can reach the board
            raise LinkLost(str(self._lost))
        self.fw.receive(bytes(data))

    def read(self, timeout: float) -> bytes:
        if self._lost is not None:
            raise LinkLost(str(self._lost))
        if not self.fw.out:
            try:
                self.service(timeout)
            except LinkLost as exc:
                self._lost = exc
                raise
        return self.fw.take_output() if self.fw.out else b""  # most reads: nothing printed

    def now(self) -> float:
        return self.link.now()

    def sleep(self, seconds: float) -> None:
        self.service(seconds)

    def stats(self) -> dict:
        m = self.mcu
        return {"firmware": self.ident.get("firmware"), "version": self.ident.get("version"),
                "reports": self.reports, "missed_reports": self.missed_reports,
                "recovered_reports": self.window.recovered, "lost_reports": self.lost,
                "lost_imu_words": self.lost_imu_words,
                "duplicate_reports": self.window.duplicates,
                "max_send_gap_s": round(self.max_send_gap_s, 4),
                "slots_sent": self.slots_sent, "retransmissions": m.retransmissions,
                "dup_acks": m.dup_acks, "bad_frames": m.decoder.bad_frames,
                "bad_payloads": m.bad_payloads, "faults": self.faults,
                "refused": [(r.reason, r.slot) for r in self.refused],
                "imu_samples": self.timeline.count, "imu_unpaired": self.timeline.unpaired}

    def close(self) -> None:
        try:
            self.mcu.send(F.msg_disable())
            # listen until the board has passed the last slot planned (telemetry runs ``lead``
            # slots ahead of it), so that its reports, and a twin's record, cover them all; then
            # while reports lost on the way are asked for again, and (asking for the report
            # after our newest) until the board has none newer than ours
            end = self.link.now() + (self.lead + 1) * self.slot_s
            give_up = end + 0.5
            self._caught_up = self.window.next is None
            probe = -math.inf
            while self.link.now() < end or ((self.window.asked or not self._caught_up) and
                                            self.link.now() < give_up):
                if self.link.now() >= end and self.link.now() - probe > 0.05 and \
                        self.window.next is not None:
                    probe = self.link.now()
                    self._caught_up = False
                    self.mcu.send(F.msg_resend(self.window.newest + 1))
                bad = self.mcu.decoder.bad_frames
                for msg in self.mcu.poll(0.01):
                    if isinstance(msg, F.Report):
                        self._on_report(msg)
                        self._caught_up = False  # newer than the probe's answer: ask again
                    elif isinstance(msg, F.Gone):
                        self._on_gone(msg)
                if self.mcu.decoder.bad_frames != bad:
                    self._caught_up = False  # that may have been a report
                for s in self.window.due(self.link.now()):
                    self.mcu.send(F.msg_resend(s))
        except Exception:  # noqa: BLE001 - closing must not raise
            pass
        try:
            self._take_ordered(self.window.flush())
        except Exception:  # noqa: BLE001
            pass
        for f in self._files:
            f.close()
        self._files = []
        if self._record_dir is not None:
            (self._record_dir / "link.json").write_text(json.dumps(self.stats(), indent=1))
        self.link.close()


def probe_board(link, timeout: float = 0.6) -> dict | None:
    """The identity of our firmware on ``link``, or None when something else answers (the
    seed's text firmware: the probe's bytes are then ended with a newline, which it refuses
    with one error line and otherwise ignores)."""
    from spmctl.host.link import LinkLost

    try:
        return McuLink(link, silence_s=timeout + 1.0).identify(timeout=timeout)
    except (LinkLost, ValueError):
        link.write(b"\n")
        return None
