"""The loop's timing as the I/O process sees it: missed periods, worst gap, uncapped p99."""

from __future__ import annotations

from airspring_rt.app.loophealth import LoopHealth, cannot_hold_period, overrun_advice
from airspring_rt.app.rt import RealtimeStatus

P = 4_000_000  # 250 Hz


def _feed(h: LoopHealth, t0: int, n: int, *, late: int = 50_000, exe: int = 400_000) -> int:
    t = t0
    for _ in range(n):
        t += P
        h.add(t, P, late, exe)
    return t


def test_a_stall_shows_whole_not_capped_below_a_period() -> None:
    h = LoopHealth(P)
    t = _feed(h, 10**12, 2000)
    t += 120_000_000  # one 120 ms stall: 29 periods without a cycle
    h.add(t, 120_000_000, 116_000_000, 400_000)
    s = h.summary()
    assert s.missed_periods == 29 and s.worst_gap_ns == 120_000_000
    assert s.late_max_ns == 116_000_000  # not ≈ 3,990 µs as the capped figure showed
    assert s.late_p99_ns < 100_000  # one stall in 2000 cycles is above p99 …
    for _ in range(30):  # … thirty are not
        t += 120_000_000
        h.add(t, 120_000_000, 116_000_000, 400_000)
    assert h.summary().late_p99_ns >= 100_000_000


def test_the_window_is_one_minute() -> None:
    h = LoopHealth(P)
    t = 10**12
    h.add(t, 200_000_000, 190_000_000, 1)
    assert h.summary().missed_periods == 49
    t = _feed(h, t, 250 * 61)  # 61 s of clean cycles
    s = h.summary()
    assert s.missed_periods == 0 and s.worst_gap_ns == P
    assert h.summary(t + 120 * 10**9).cycles == 0  # nothing heard for two minutes


def test_prearm_warning_only_when_the_host_cannot_hold_the_period() -> None:
    h = LoopHealth(P)
    t = _feed(h, 10**12, 5000)
    assert cannot_hold_period(h.summary(), P, 100_000_000) is None
    h.add(t + 60_000_000, 60_000_000, 56_000_000, 1)  # half the stall limit or more
    w = cannot_hold_period(h.summary(), P, 100_000_000)
    assert w is not None and "worst gap of 60.0 ms" in w and "100 ms" in w
    h2 = LoopHealth(P)
    t = 10**12
    for _ in range(300):  # 2 % of periods missed in 8 ms gaps
        t += 2 * P
        h2.add(t, 2 * P, 10_000, 1)
        t = _feed(h2, t, 49)
    assert cannot_hold_period(h2.summary(), P, 100_000_000) is not None


def test_overrun_advice_names_what_was_measured_and_what_to_do() -> None:
    h = LoopHealth(P)
    t = _feed(h, 10**12, 100)
    h.add(t + 116_000_000, 116_000_000, 112_000_000, 400_000)
    detail = "vent: control loop missing its deadlines; dt_s=0.116, overruns_in_window=7"
    other = overrun_advice(detail, h.summary(), RealtimeStatus(), P, 0)
    assert "dt_s=0.116" in other and "worst gap 116.0 ms" in other and "28 missed" in other
    assert "SCHED_OTHER" in other and "priority 0" in other and "SCHED_FIFO" in other
    fifo = overrun_advice(
        detail, h.summary(), RealtimeStatus(sched_fifo=True, priority=70, affinity=(1,)), P, 70
    )
    assert "SCHED_FIFO 70" in fifo and "[1]" in fifo and "SCHED_OTHER" not in fifo
