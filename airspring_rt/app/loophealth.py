"""Honest timing of the loop, kept by the I/O process from the loop's reports.

Over the last minute (60 one-second buckets, no allocation per report): missed periods (whole
periods no cycle ran in, from each report's ``dt_ns``), the worst gap between two cycles,
p99 of the wake-up lateness (uncapped: a 120 ms stall shows as 120 ms, not as what is left of
it after the skipped periods) and p99 of the execution time. These go to ``status``, ``watch``
and NAMED_VALUE (``miss_min``, ``gap_us``, ``late99_us``, ``exec99_us``), a pre-arm warning when
the last minute shows the host cannot hold the period, and the explanation that follows a
``loop_overrun`` trip (:func:`overrun_advice`).
"""

from __future__ import annotations

from dataclasses import dataclass

from airspring_rt.app.rt import Histogram, RealtimeStatus

BUCKETS = 60
NS_PER_S = 1_000_000_000


@dataclass(frozen=True)
class HealthSummary:
    window_s: float
    cycles: int
    missed_periods: int
    worst_gap_ns: int
    late_p99_ns: int
    late_max_ns: int
    exec_p99_ns: int
    exec_max_ns: int


class LoopHealth:
    def __init__(self, period_ns: int) -> None:
        self.period_ns = period_ns
        self._sec = [-1] * BUCKETS
        self._missed = [0] * BUCKETS
        self._gap = [0] * BUCKETS
        self._n = [0] * BUCKETS
        self._late = [Histogram() for _ in range(BUCKETS)]
        self._exec = [Histogram() for _ in range(BUCKETS)]
        self._last_s = -1

    def _bucket(self, sec: int) -> int:
        i = sec % BUCKETS
        if self._sec[i] != sec:
            self._sec[i] = sec
            self._missed[i] = self._gap[i] = self._n[i] = 0
            self._late[i] = Histogram()
            self._exec[i] = Histogram()
        return i

    def add(self, t_ns: int, dt_ns: int, late_ns: int, exec_ns: int) -> None:
        """One report: its cycle time, the gap since the cycle before, lateness, execution."""
        sec = t_ns // NS_PER_S
        self._last_s = max(self._last_s, sec)
        i = self._bucket(sec)
        self._n[i] += 1
        if dt_ns > 0:
            self._missed[i] += max(0, round(dt_ns / self.period_ns) - 1)
            self._gap[i] = max(self._gap[i], dt_ns)
        self._late[i].add(late_ns)
        self._exec[i].add(exec_ns)

    def summary(self, now_ns: int | None = None) -> HealthSummary:
        """The last minute (up to ``now_ns``, or up to the last report)."""
        now_s = self._last_s if now_ns is None else now_ns // NS_PER_S
        late, exe = Histogram(), Histogram()
        n = missed = gap = 0
        for i in range(BUCKETS):
            s = self._sec[i]
            if s < 0 or not (now_s - BUCKETS < s <= now_s):
                continue
            n += self._n[i]
            missed += self._missed[i]
            gap = max(gap, self._gap[i])
            _merge(late, self._late[i])
            _merge(exe, self._exec[i])
        return HealthSummary(
            window_s=float(BUCKETS),
            cycles=n,
            missed_periods=missed,
            worst_gap_ns=gap,
            late_p99_ns=late.quantile_ns(0.99),
            late_max_ns=late.max_ns,
            exec_p99_ns=exe.quantile_ns(0.99),
            exec_max_ns=exe.max_ns,
        )


def _merge(into: Histogram, h: Histogram) -> None:
    for k, c in enumerate(h.counts):
        into.counts[k] += c
    into.n += h.n
    into.max_ns = max(into.max_ns, h.max_ns)


def cannot_hold_period(h: HealthSummary, period_ns: int, stall_ns: int) -> str | None:
    """A pre-arm warning when the last minute shows the host cannot hold the period: any gap
    of half the stall limit or more, or more than 1 % of the periods missed."""
    if h.cycles == 0:
        return None
    periods = h.cycles + h.missed_periods
    if h.worst_gap_ns * 2 < stall_ns and h.missed_periods * 100 <= periods:
        return None
    return (
        f"this host is not holding the {period_ns / 1e6:g} ms period: {h.missed_periods} "
        f"missed periods and a worst gap of {h.worst_gap_ns / 1e6:.1f} ms in the last minute "
        f"(loop_overrun trips at one gap of {stall_ns / 1e6:.0f} ms)"
    )


def overrun_advice(
    detail: str, h: HealthSummary, rt: RealtimeStatus, period_ns: int, priority: int
) -> str:
    """What a ``loop_overrun`` trip measured and what it suggests."""
    head = (
        f"loop_overrun measured: {detail.split(';', 1)[-1].strip()}; last minute: "
        f"{h.missed_periods} missed periods of {period_ns / 1e6:g} ms, worst gap "
        f"{h.worst_gap_ns / 1e6:.1f} ms, lateness p99 {h.late_p99_ns / 1e3:.0f} us, "
        f"execution p99 {h.exec_p99_ns / 1e3:.0f} us. "
    )
    if not rt.sched_fifo:
        why = (
            "the loop runs SCHED_OTHER (daemon.realtime.priority "
            f"{priority}{', refused: ' + '; '.join(rt.notes) if rt.notes else ''}): any load on "
            "this host can stall it for 100 ms; run it with a SCHED_FIFO priority on a CPU of "
            "its own (daemon.realtime.priority, cpus), or unload the host"
        )
    elif h.exec_p99_ns > period_ns // 2:
        why = "the cycle itself takes more than half the period: lower control.loop_rate"
    else:
        why = (
            f"the loop runs SCHED_FIFO {rt.priority} and was still held off: something at a "
            "higher priority or an interrupt storm shares its CPU (daemon.realtime.cpus "
            f"{list(rt.affinity) or 'all'}); isolate that CPU"
        )
    return head + why
