"""ReportWindow: the board's reports back in slot order whatever the link did to them, each slot
once, as its report or as counted lost; against a simulated board that keeps its last reports."""

from __future__ import annotations

from dataclasses import dataclass

from hypothesis import given, settings, strategies as st

from spmctl.host.mcu import LostReports, ReportWindow


@dataclass(frozen=True)
class R:
    slot: int


def _expand(items):
    out = []
    for x in items:
        if isinstance(x, LostReports):
            out += [("lost", s) for s in range(x.first, x.last + 1)]
        else:
            out.append(("report", x.slot))
    return out


@given(n=st.integers(1, 120), keep=st.sampled_from([4, 8, 16]),
       dropped=st.sets(st.integers(2, 120)), gone=st.sets(st.integers(2, 120)),
       swaps=st.lists(st.integers(0, 119), max_size=30), dups=st.sets(st.integers(1, 120)))
@settings(max_examples=300, deadline=None)
def test_every_slot_comes_out_once_in_order(n, keep, dropped, gone, swaps, dups):
    order = list(range(1, n + 1))
    for i in swaps:  # neighbours swapped: writes reordered
        if i + 1 < n:
            order[i], order[i + 1] = order[i + 1], order[i]
    delivered = [s for s in order if s not in dropped]
    # the link repeats some delivered reports once more, after the rest (a dropped report never
    # comes back on its own: only a RESEND brings it)
    arrivals = delivered + [s for s in delivered if s in dups]
    gone &= dropped  # the board answers GONE only for what it does not have
    w = ReportWindow(keep, retry_s=0.0)
    out = []
    newest = 0  # the board's newest report so far
    for k, s in enumerate(arrivals):
        newest = max(newest, s)
        out += w.add(R(s))
        for m in w.due(float(k)):  # the board answers from its last ``keep`` reports
            if m in gone or newest - m >= keep:
                out += w.mark_gone(m, newest)
            else:
                out += w.add(R(m))
    out += w.flush()
    got = _expand(out)
    if not arrivals:
        assert got == []
        return
    # truth: a dropped report is lost when the board said GONE, or when the first report to
    # arrive after it was ``keep`` or more slots on (the board had overwritten it by then)
    expect = []
    for s in range(arrivals[0], max(arrivals) + 1):
        later = next(v for v in arrivals if v > s) if s < max(arrivals) else s
        lost = s in dropped and (s in gone or later - s >= keep)
        expect.append(("lost" if lost else "report", s))
    assert got == expect
    assert w.lost == sum(1 for kind, _ in got if kind == "lost")
