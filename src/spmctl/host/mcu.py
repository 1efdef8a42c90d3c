"""The host's link to the board firmware: reliable frames, identify, clock fit, IMU samples.

``McuLink`` runs over any byte ``Link``. Host frames are numbered and kept until acknowledged
(every firmware frame carries the next host number it expects); after ``rto_s`` without
progress, or on a repeated acknowledgement, every unacknowledged frame is sent again in order
(go-back-N, as in Klipper). The firmware drops anything out of order, so duplicates and
reordering cost only a retransmission.

``ImuTimeline`` turns the per-slot FIFO bursts into samples with MCU timestamps: sample i of
the sensor's stream is taken at a + b·i, b fitted (least squares) from the read times and the
sample counts, a the tightest value that puts no sample after the read that fetched it.
``ClockFit`` regresses MCU time on host time from the clock queries.

``ReportWindow`` puts the board's reports back in slot order: a report lost on the way is asked
for again (the board keeps its last ``report_keep``), the ones after it wait for it, and one that
can no longer come (the board says GONE, or has overwritten it) is returned as ``LostReports``.
"""

from __future__ import annotations

import math
import struct
from collections import deque
from dataclasses import dataclass
from itertools import chain

import numpy as np

from spmctl.files import write_all
from spmctl.host import frames as F
from spmctl.host.link import LinkLost
from spmctl.hardware import ImuSamples

__all__ = ["McuLink", "ImuTimeline", "ClockFit", "Unwrapper", "ReportWindow", "LostReports"]


class Unwrapper:
    """MCU ticks (wrapping at ``period``) -> a monotonic count."""

    def __init__(self, period: int):
        self.period = int(period)
        self.base = 0
        self.last: int | None = None

    def __call__(self, ticks: int) -> int:
        if self.last is not None and ticks < self.last - self.period // 2:
            self.base += self.period
        self.last = ticks
        return self.base + ticks


def _median(x: np.ndarray) -> float:
    """``np.median`` of a 1-D array by partition (the same value; ~10x cheaper at 200)."""
    k = len(x) // 2
    if len(x) % 2:
        return float(np.partition(x, k)[k])
    p = np.partition(x, (k - 1, k))
    return float((p[k - 1] + p[k]) / 2.0)


class ClockFit:
    """MCU seconds as a linear function of host seconds, from clock-query round trips: the
    last ``keep`` round trips, those whose round-trip time is within 0.1 ms of the median
    (a reply delayed on the way would bias the fit), least squares."""

    def __init__(self, keep: int = 200):
        self._ring = np.empty((int(keep), 3))  # (host mid-time, round trip, MCU time) rows
        self._n = 0
        self.rate = 1.0
        self.offset: float | None = None
        self._mid0 = 0.0

    def add(self, t_send: float, t_recv: float, t_mcu: float) -> None:
        ring = self._ring
        ring[self._n % len(ring)] = (0.5 * (t_send + t_recv), t_recv - t_send, t_mcu)
        self._n += 1
        # the kept rows in no particular order: a least-squares fit does not see the order,
        # and the host times only grow, so the earliest is the smallest
        rows = ring[:min(self._n, len(ring))]
        keep = rows[:, 1] <= _median(rows[:, 1]) + 1e-4
        mid, mcu = rows[keep, 0], rows[keep, 2]
        self._mid0 = mid0 = float(mid.min())
        x = mid - mid0
        if len(mid) >= 3 and float(x.max()) > 0.5:
            xc = x - x.mean()
            ym = float(mcu.mean())
            self.rate = float(xc @ (mcu - ym) / (xc @ xc))
            self.offset = ym - self.rate * float(x.mean())
        else:
            self.offset = float(np.mean(mcu - self.rate * x))

    def mcu_at(self, t_host: float) -> float | None:
        if self.offset is None:
            return None
        return self.offset + self.rate * (t_host - self._mid0)


_FIFO_WORD = struct.Struct("<B3h")
"""One LSM6DSO FIFO word as the board forwards it: the tag byte (tag in bits 7-3), then x, y, z
as little-endian int16."""
_new_samples = object.__new__

_SENSOR_OF_TAG = bytes(b >> 3 for b in range(256))
"""A FIFO word's tag byte -> its sensor tag (``bytes.translate``'s table)."""
FIFO_WORDS_MAX = 512
"""The LSM6DSO's FIFO holds at most this many words (a burst never brings more)."""


class ImuTimeline:
    """Decode FIFO words into ImuSamples (rad/s, m/s^2) with MCU timestamps (s)."""

    def __init__(self, ident: dict, window: int = 256):
        self.g_scale = math.radians(ident["gyro_udps_per_lsb"] * 1e-6)
        from spmctl.units import STANDARD_GRAVITY as GRAVITY

        self.a_scale = ident["accel_ug_per_lsb"] * 1e-6 * GRAVITY
        self.tag_gyro, self.tag_accel = ident["tag_gyro"], ident["tag_accel"]
        self.period = 1.0 / ident["imu_odr_hz"]
        self.reads: deque = deque(maxlen=window)
        self._ring = np.empty((window, 2))  # the same reads, in no order (for their minimum)
        self._n_reads = 0
        self.count = 0
        self._gyro = None
        self.unpaired = 0
        self._since_fit = 0
        # read time - period x index of each read in the ring (for the earliest start), kept
        # for the period it was computed with: the same differences, only the new row's
        self._offsets = [math.nan] * window
        self._offsets_period: float | None = None
        self._offsets_min = math.inf  # their minimum (the earliest start)
        # the sensor tags of a burst of words in turn (``_pair``), and its unpackers by length
        tags = (self.tag_gyro, self.tag_accel)
        self._in_turn = bytes(tags) * FIFO_WORDS_MAX if all(0 <= t < 32 for t in tags) else b""
        self._layouts: dict[int, tuple] = {}

    def _pair(self, raw: bytes) -> tuple:
        """Each gyroscope word with the accelerometer word after it (across reports):
        (gyro, accel) raw counts, as flat sequences (x, y, z of each sample in turn)."""
        words = len(raw) // _FIFO_WORD.size
        # the usual burst (words of the two sensors in turn, none held from the report
        # before): the tags checked in one comparison, each sensor's counts unpacked in one call
        if self._gyro is None and not words & 1 and not len(raw) % _FIFO_WORD.size and \
                raw[::_FIFO_WORD.size].translate(_SENSOR_OF_TAG) == self._in_turn[:words]:
            gyro_of, accel_of = self._unpackers(words // 2)
            return gyro_of(raw), accel_of(raw)
        if len(raw) % _FIFO_WORD.size:
            raise ValueError(f"{len(raw)} bytes of FIFO words: not a whole number of "
                             f"{_FIFO_WORD.size}-byte words")
        tag_gyro, tag_accel = self.tag_gyro, self.tag_accel
        gyro, accel = [], []
        held = self._gyro
        for tag, x, y, z in _FIFO_WORD.iter_unpack(raw):
            tag >>= 3
            if tag == tag_gyro:
                if held is not None:
                    self.unpaired += 1
                held = (x, y, z)
            elif tag == tag_accel and held is not None:
                gyro += held
                accel += (x, y, z)
                held = None
            else:
                self.unpaired += 1
        self._gyro = held
        return gyro, accel

    def _unpackers(self, pairs: int) -> tuple:
        """The unpacking of ``pairs`` (gyroscope word, accelerometer word) pairs into the
        gyroscope's counts and into the accelerometer's (the tag bytes and the other sensor's
        words skipped)."""
        both = self._layouts.get(pairs)
        if both is None:
            both = self._layouts[pairs] = (struct.Struct("<" + "x3h7x" * pairs).unpack,
                                           struct.Struct("<" + "7xx3h" * pairs).unpack)
        return both

    def add(self, t_read: float, raw: bytes) -> ImuSamples:
        return self.add_rows(t_read, raw)[0]

    def add_rows(self, t_read: float, raw: bytes) -> tuple[ImuSamples, list[float]]:
        """``add``, and the samples' values as plain floats, row after row (t_device, gyro x,
        y, z, accel x, y, z per sample: imu.csv's numbers, without reading them back from the
        arrays)."""
        gyro, accel = self._pair(raw)
        n = len(gyro) // 3
        first = self.count
        self.count += n
        last = self.count - 1
        self.reads.append((last, t_read))
        ring = self._ring
        size = len(ring)
        k = self._n_reads % size
        ring[k, 0] = last  # two scalar stores: a row from a tuple costs three times as much
        ring[k, 1] = t_read
        self._n_reads += 1
        self._since_fit += 1
        early = len(self.reads) < 60
        m = min(self._n_reads, size)
        if (self._since_fit >= 25 or early) and len(self.reads) >= 5 and \
                self.reads[-1][0] - self.reads[0][0] > 10:
            # least-squares slope of read time on sample count (the ring holds the same reads
            # as ``reads``, in another order, which a least-squares fit does not see)
            r = ring[:m]
            x = r[:, 0] - r[:, 0].mean()
            self.period = float(x @ (r[:, 1] - r[:, 1].mean()) / (x @ x))
            self._since_fit = 0
        offsets = self._offsets  # a list: one value read and one written per report
        if self._offsets_period != self.period:
            r = ring[:m]
            diffs = r[:, 1] - self.period * r[:, 0]
            offsets[:m] = diffs.tolist()
            self._offsets_period = self.period
            self._offsets_min = float(diffs.min())
        else:  # the new row's: ring[k, 1] - period * ring[k, 0], on the floats it holds
            new = t_read - self.period * last
            gone = offsets[k] if self._n_reads > size else math.inf
            offsets[k] = new
            # the minimum kept up to date: looked for again only when its row is overwritten
            # (numpy's minimum: a NaN is the minimum)
            if not gone > self._offsets_min or math.isnan(new):
                self._offsets_min = float(np.min(offsets[:m]))
            elif new < self._offsets_min:
                self._offsets_min = new
        if n == 0:
            return ImuSamples.empty(), []
        a, period = self._offsets_min, self.period
        # a + period * index and the scaled counts on floats (numpy's per-call cost dominates
        # at ~4 samples; the products are the ones numpy's would be)
        t = [a + period * i for i in range(first, first + n)]
        g_scale, a_scale = self.g_scale, self.a_scale
        gyro = [v * g_scale for v in gyro]
        accel = [v * a_scale for v in accel]
        # each sample's row (t, gyroscope x, y, z, accelerometer x, y, z), interleaved in C
        rows = list(chain.from_iterable(zip(t, gyro[0::3], gyro[1::3], gyro[2::3],
                                            accel[0::3], accel[1::3], accel[2::3])))
        # the frozen dataclass's fields set in one update (its __init__ sets each through
        # object.__setattr__, a third of the arrays' cost again)
        samples = _new_samples(ImuSamples)
        samples.__dict__.update(t_device=np.array(t), gyro=np.array(gyro).reshape(n, 3),
                                accel=np.array(accel).reshape(n, 3),
                                t_true=np.array([math.nan] * n))
        return samples, rows

    def skip(self, words: int) -> None:
        """``words`` FIFO words the host never got (reports lost for good): the samples after
        them keep their true indices, so their times stay right."""
        self.count += max(0, int(words)) // 2
        self._gyro = None


class McuLink:
    """Reliable frames to the board over ``link``; ``poll`` returns the messages received."""

    def __init__(self, link, rto_s: float = 0.06, window: int = 12, silence_s: float = 2.0):
        self.link = link
        self.rto_s = rto_s
        self.window = window
        self.silence_s = silence_s
        self.decoder = F.FrameDecoder()
        self.next_seq = 0          # absolute number of the next new host frame
        self.base = 0              # absolute number of the oldest unacknowledged frame
        self.pending: deque = deque()  # (payload, time first sent) of base, base+1, ...
        self.backlog: deque = deque()  # not yet sent (window full)
        self.last_retransmit = -math.inf
        self.last_rx = link.now()
        self.retransmissions = 0
        self.dup_acks = 0
        self.bad_payloads = 0
        self.raw_log = None        # a binary file: every byte received, in order
        self.ticks_period = 1 << 30

    def now(self) -> float:
        return self.link.now()

    def send(self, payload: bytes) -> None:
        self.backlog.append(payload)
        self._push()

    def _push(self) -> None:
        while self.backlog and len(self.pending) < self.window:
            payload = self.backlog.popleft()
            self.link.write(F.encode_frame(self.next_seq, payload))
            self.pending.append((payload, self.link.now()))
            self.next_seq += 1

    def _retransmit(self) -> None:
        now = self.link.now()
        data = b"".join(F.encode_frame(self.base + k, p) for k, (p, _) in
                        enumerate(self.pending))
        if data:
            self.link.write(data)
            self.retransmissions += 1
            self.last_retransmit = now
            self.pending = deque((p, now) for p, _ in self.pending)

    def _ack(self, expect: int, nak: bool) -> None:
        d = (expect - self.base) & 0x0F
        if 0 < d <= len(self.pending):
            for _ in range(d):
                self.pending.popleft()
            self.base += d
            self._push()
        elif d == 0 and self.pending and nak:
            # an empty frame repeating the number the board expects: it refused a frame (bad
            # or out of order); go back to it, at most once per third of the timeout. (A report
            # that expects the same number only crossed our newer frames on the wire.)
            self.dup_acks += 1
            if self.link.now() - self.last_retransmit > self.rto_s / 3:
                self._retransmit()

    def poll(self, timeout: float) -> list:
        data = self.link.read(timeout)
        now = self.link.now()
        out = []
        if data:
            self.last_rx = now
            if self.raw_log is not None:
                write_all(self.raw_log, data)
                self.raw_log.flush()
            for seq, payload in self.decoder.feed(data):
                self._ack(seq, nak=not payload)
                try:
                    out.append(F.decode_payload(payload))
                except ValueError:
                    self.bad_payloads += 1
        elif now - self.last_rx > self.silence_s:
            raise LinkLost(f"the board firmware sent nothing for {now - self.last_rx:.2f} s")
        if self.pending and now - self.pending[0][1] > self.rto_s:
            self._retransmit()
        return out

    def request(self, payload: bytes, want, timeout: float = 1.0, retry_s: float = 0.1):
        """Send the query ``payload`` (again every ``retry_s``: a reply may be lost) and wait
        for the first reply ``want(msg)`` accepts; None after ``timeout``."""
        end = self.link.now() + timeout
        next_send = -math.inf
        while self.link.now() < end:
            if self.link.now() >= next_send:
                self.send(payload)
                next_send = self.link.now() + retry_s
            for msg in self.poll(0.005):
                if want(msg):
                    return msg
        return None

    def identify(self, timeout: float = 2.0) -> dict:
        """The firmware's identity (version and constants); LinkLost if it never answers."""
        text = b""
        total = None
        while total is None or len(text) < total:
            msg = self.request(F.msg_identify(len(text)),
                               lambda m: isinstance(m, F.Identity) and m.offset == len(text),
                               timeout)
            if msg is None:
                raise LinkLost("no identity from the device: not the spmfw firmware?")
            total = msg.total
            if not msg.chunk and len(text) < total:
                raise LinkLost("the device's identity stopped short")
            text += msg.chunk
        ident = F.parse_identity(text)
        self.ticks_period = int(ident["ticks_period"])
        return ident


@dataclass(frozen=True)
class LostReports:
    """The board's reports of slots ``first`` ... ``last`` never arrived and cannot any more."""

    first: int
    last: int


class ReportWindow:
    """The board's reports in slot order, the missing ones asked for again.

    ``add(report)`` takes each report as it arrives (in any order, duplicates too) and returns
    what is now ready, in slot order: reports, and ``LostReports`` for a run that can no longer
    come. A missing slot holds the reports after it back until it arrives, the board answers
    GONE (``gone``), or ``keep`` newer reports have been seen (the board keeps only its last
    ``keep``). ``due(now)`` lists the missing slots to ask for: at once, then every
    ``retry_s``. ``flush()`` gives up on whatever is still missing (the session's end).
    """

    def __init__(self, keep: int, retry_s: float = 0.025):
        self.keep = int(keep)
        self.retry_s = retry_s
        self.next: int | None = None     # the slot to release next
        self.newest: int | None = None   # the newest slot seen
        self.held: dict = {}             # slot -> report waiting behind a gap
        self.asked: dict = {}            # missing slot -> host time last asked for
        self.gone: set = set()
        self.recovered = 0
        self.lost = 0
        self.duplicates = 0

    def add(self, report) -> list:
        s = report.slot
        if s == self.next and not self.held and not self.asked and s == self.newest + 1:
            # the next report in order, nothing missing (one a slot): what the steps below
            # give it, at once
            self.newest = s
            self.next = s + 1
            return [report]
        if self.next is None:
            self.next = self.newest = s
        if s < self.next or s in self.held:
            self.duplicates += 1
            return []
        if self.asked.pop(s, None) is not None:
            self.recovered += 1
        for m in range(max(self.newest + 1, s - self.keep + 1), s):
            self.asked[m] = -math.inf
        self.newest = max(self.newest, s)
        self.held[s] = report
        return self._release()

    def mark_gone(self, slot: int, newest: int) -> list:
        """The board answered GONE for ``slot``; its newest report is ``newest`` (reports after
        ours that never arrived are then missing too)."""
        if self.next is None:
            return []
        if slot in self.asked:
            self.gone.add(slot)
        if newest > self.newest:
            for m in range(max(self.newest + 1, newest - self.keep + 1), newest + 1):
                self.asked[m] = -math.inf
            self.newest = newest
        return self._release()

    def due(self, now: float) -> list[int]:
        out = [m for m, t in self.asked.items()
               if now - t >= self.retry_s and m not in self.gone]
        for m in out:
            self.asked[m] = now
        return out

    def flush(self) -> list:
        self.gone.update(self.asked)
        return self._release()

    def _release(self) -> list:
        out: list = []
        while self.next is not None and self.next <= self.newest:
            s = self.next
            r = self.held.pop(s, None)
            if r is None:
                if s not in self.gone and self.newest - s < self.keep:
                    break  # still on the board: wait for it
                self.asked.pop(s, None)
                self.gone.discard(s)
                self.lost += 1
                if out and isinstance(out[-1], LostReports) and out[-1].last == s - 1:
                    out[-1] = LostReports(out[-1].first, s)
                else:
                    out.append(LostReports(s, s))
            else:
                out.append(r)
            self.next = s + 1
        return out
