"""Real-time process set-up and the real-time runner.

:func:`prepare_realtime` tries what a stand computer can give a Python control loop —
``gc.freeze()``, SCHED_FIFO at a priority, ``mlockall``, CPU affinity, 1 ns timer slack — and
reports what took effect; nothing fails silently and nothing pretends (DESIGN.md).

:class:`RealtimeRunner` owns time on the stand: an absolute deadline grid on the monotonic
clock (``next += period``), whole missed periods skipped and counted (never bunched), the
measured time handed to the cycle (which uses it as dt), wake-up lateness and execution time
kept as fixed-bucket histograms (no allocation per cycle).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

PR_SET_TIMERSLACK = 29
MCL_CURRENT = 1
MCL_FUTURE = 2


@dataclass
class RealtimeStatus:
    """What :func:`prepare_realtime` achieved; every item says why when it did not."""

    gc_frozen: bool = False
    sched_fifo: bool = False
    priority: int = 0
    mlockall: bool = False
    affinity: tuple[int, ...] = ()
    timer_slack_ns: int | None = None
    notes: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        return {
            "gc_frozen": self.gc_frozen,
            "sched_fifo": self.sched_fifo,
            "priority": self.priority,
            "mlockall": self.mlockall,
            "affinity": list(self.affinity),
            "timer_slack_ns": self.timer_slack_ns,
            "notes": list(self.notes),
        }

    def missing(self, required: list[str]) -> list[str]:
        """The required features (names of the boolean fields) that did not take effect."""
        have = {
            "gc_frozen": self.gc_frozen,
            "sched_fifo": self.sched_fifo,
            "mlockall": self.mlockall,
            "affinity": bool(self.affinity),
            "timer_slack": self.timer_slack_ns == 1,
        }
        return [r for r in required if not have.get(r, False)]


def _libc() -> ctypes.CDLL | None:
    name = ctypes.util.find_library("c")
    if name is None:
        return None
    try:
        return ctypes.CDLL(name, use_errno=True)
    except OSError:
        return None


def prepare_realtime(
    *,
    priority: int = 0,
    cpus: tuple[int, ...] = (),
    lock_memory: bool = False,
    freeze_gc: bool = True,
) -> RealtimeStatus:
    """Apply what is asked and possible; ``priority`` 0 means "do not ask for SCHED_FIFO"."""
    st = RealtimeStatus()
    if freeze_gc:
        gc.collect()
        gc.freeze()
        st.gc_frozen = True
    libc = _libc()
    if libc is not None:
        if libc.prctl(PR_SET_TIMERSLACK, 1, 0, 0, 0) == 0:
            st.timer_slack_ns = 1
        else:
            st.notes.append(f"timer slack: {os.strerror(ctypes.get_errno())}")
    else:
        st.notes.append("timer slack: libc not found")
    if cpus:
        try:
            os.sched_setaffinity(0, set(cpus))
            st.affinity = tuple(sorted(os.sched_getaffinity(0)))
        except OSError as exc:
            st.notes.append(f"affinity {cpus}: {exc.strerror}")
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            st.sched_fifo = True
            st.priority = priority
        except (OSError, AttributeError) as exc:
            st.notes.append(f"SCHED_FIFO {priority}: {getattr(exc, 'strerror', exc)}")
    if lock_memory:
        if libc is not None and libc.mlockall(MCL_CURRENT | MCL_FUTURE) == 0:
            st.mlockall = True
        else:
            err = ctypes.get_errno() if libc is not None else 0
            st.notes.append(f"mlockall: {os.strerror(err) if err else 'libc not found'}")
    return st


class Histogram:
    """Fixed log-spaced buckets in nanoseconds (1 µs .. ~1 s), counts only: no allocation."""

    EDGES_NS: tuple[int, ...] = tuple(
        round(1000 * 10 ** (k / 10)) for k in range(0, 61)
    )  # 1 µs · 10^(k/10): 61 edges up to 1 s

    def __init__(self) -> None:
        self.counts = [0] * (len(self.EDGES_NS) + 1)
        self.n = 0
        self.max_ns = 0

    def add(self, value_ns: int) -> None:
        lo, hi = 0, len(self.EDGES_NS)
        while lo < hi:  # first edge > value
            mid = (lo + hi) // 2
            if self.EDGES_NS[mid] > value_ns:
                hi = mid
            else:
                lo = mid + 1
        self.counts[lo] += 1
        self.n += 1
        self.max_ns = max(self.max_ns, value_ns)

    def quantile_ns(self, q: float) -> int:
        """Upper edge of the bucket holding quantile ``q`` (conservative)."""
        if self.n == 0:
            return 0
        target = q * self.n
        acc = 0
        for i, c in enumerate(self.counts):
            acc += c
            if acc >= target:
                return self.EDGES_NS[i] if i < len(self.EDGES_NS) else self.max_ns
        return self.max_ns

    def summary(self) -> dict[str, int]:
        return {
            "n": self.n,
            "p50_ns": self.quantile_ns(0.5),
            "p99_ns": self.quantile_ns(0.99),
            "p999_ns": self.quantile_ns(0.999),
            "max_ns": self.max_ns,
        }


@dataclass
class RunnerStats:
    cycles: int = 0
    missed_periods: int = 0  # whole periods skipped because a wake-up came too late
    overruns: int = 0  # wake-ups that missed at least one deadline
    lateness: Histogram = field(default_factory=Histogram)  # after skipped periods: < 1 period
    execution: Histogram = field(default_factory=Histogram)
    wakeup: Histogram = field(default_factory=Histogram)  # uncapped: a stall shows whole


class RealtimeRunner:
    """Calls ``step(now_ns)`` on an absolute deadline grid until ``should_stop()``.

    ``step`` returns its own execution time in ns (the cycle measures it). A wake-up later than
    one whole period skips the missed deadlines (they are counted, never run back to back) and
    the step then sees the real elapsed time as its dt.
    """

    def __init__(
        self,
        period_ns: int,
        step: Callable[[int], int],
        *,
        clock: Callable[[], int] = time.monotonic_ns,
        sleep_until: Callable[[int], None] | None = None,
    ) -> None:
        self.period_ns = period_ns
        self.step = step
        self.clock = clock
        self.sleep_until = sleep_until or self._sleep_until
        self.stats = RunnerStats()
        self.last_late_ns = 0  # the step now running: its wake-up lateness, whole periods included

    def _sleep_until(self, deadline_ns: int) -> None:
        # CPython's time.sleep uses clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME) internally
        # from a relative time; the residual error is the timer slack (set to 1 ns at start-up).
        delay = deadline_ns - self.clock()
        if delay > 0:
            time.sleep(delay * 1e-9)

    def run(self, should_stop: Callable[[], bool]) -> RunnerStats:
        period = self.period_ns
        st = self.stats
        deadline = self.clock()
        while not should_stop():
            self.sleep_until(deadline)
            now = self.clock()
            late = now - deadline
            self.last_late_ns = max(late, 0)  # uncapped: a stall shows whole
            st.wakeup.add(self.last_late_ns)
            if late >= period:
                skipped = late // period
                st.missed_periods += skipped
                st.overruns += 1
                deadline += skipped * period
                late -= skipped * period
            st.lateness.add(max(late, 0))
            exec_ns = self.step(now)
            st.execution.add(exec_ns)
            st.cycles += 1
            deadline += period
        return st
