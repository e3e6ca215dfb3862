"""The I/O process's outputs behind one interface: a :class:`ReportSink` per output.

The daemon's I/O process (:mod:`airspring_rt.app.daemon`) takes every cycle report off the
loop's ring and turns some of them, and its own decisions, into events. What a report or an
event *becomes* on each output is the output's adapter here, and nothing else:

=========================  ===========================================================
adapter                    what it does with a report / an event
=========================  ===========================================================
:class:`LogSink`           — / one structlog line (``kind``, ``name=``, ``detail=``)
:class:`RecorderSink`      ``/airspring/cycle`` / ``/airspring/events`` and ``/log`` in
                           the MCAP file (wall-clock log time), while recording is on
:class:`LiveViewSink`      the same topics on the Foxglove live view, cycles thinned to
                           the view's rate
:class:`MavlinkSink`       telemetry from the latest report after each batch / a
                           STATUSTEXT when the event carries one
:class:`SubscriberSink`    ``fn(report, late_ns)`` (commissioning programmes, tests)
=========================  ===========================================================

The interface (:class:`ReportSink`): ``start()`` once the loop runs, ``on_report(report,
late_ns)`` for every report in order, ``on_event(event)`` for every :class:`Event`,
``flush(now_ns)`` after each batch of reports drained off the ring (for what is sent at its
own rate, as telemetry), ``close()`` at the end. :class:`BaseSink` gives each a no-op.

The daemon registers its sinks in one list (:class:`Sinks`); a new output is one adapter
plus one registration. :class:`Sinks` calls every sink in registration order and isolates
them: a sink that raises is counted (per sink, in ``airspringctl status`` as
``sink_failures``), logged the first time for each (sink, call, exception type) and then at
most once per :data:`FAILURE_LOG_INTERVAL_NS` with the count since, and never stops the
other sinks or the daemon. Runs in the I/O process's consumer thread only; nothing here may
block.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Callable, Iterator, Mapping
from typing import TYPE_CHECKING, Any, Protocol

from airspring_rt.app.lockstep import CYCLE_TOPIC, EVENTS_TOPIC, report_to_dict
from airspring_rt.cycle import CycleReport
from drivers.mavlink_link import MavlinkComponent, report_view
from drivers.recorder import LogLevel, RecorderThread, log_message

if TYPE_CHECKING:
    from airspring_rt.app.liveview import LiveView

LOG_TOPIC = "/log"
FAILURE_LOG_INTERVAL_NS = 10_000_000_000  # a sink failing every cycle: one line per 10 s


@dataclasses.dataclass(frozen=True, slots=True)
class Event:
    """Something the I/O process records, logs and shows: a state change, a safety event, a
    command result, a refusal, a parameter change. ``level`` is ``"info"`` or ``"warning"``;
    ``statustext``, when set, is what ground stations are told (severity 4 for a warning,
    6 otherwise)."""

    t_ns: int  # the loop's clock (CLOCK_MONOTONIC)
    kind: str
    name: str
    detail: str
    level: str = "info"
    statustext: str | None = None

    def message(self) -> dict[str, object]:
        """The ``/airspring/events`` message."""
        t = self.t_ns
        return {"t_ns": t, "t_s": t * 1e-9, "kind": self.kind, "name": self.name,
                "detail": self.detail}  # fmt: skip

    def log_level(self) -> LogLevel:
        return LogLevel.WARNING if self.level == "warning" else LogLevel.INFO

    def log_text(self) -> str:
        """The ``/log`` message's text."""
        return f"{self.kind} {self.name}: {self.detail}"


class ReportSink(Protocol):
    """One output of the I/O process (see the module docstring)."""

    name: str

    def start(self) -> None: ...

    def on_report(self, report: CycleReport, late_ns: int) -> None: ...

    def on_event(self, event: Event) -> None: ...

    def flush(self, now_ns: int) -> None: ...

    def close(self) -> None: ...


class BaseSink:
    """No-op defaults: an adapter overrides what its output needs."""

    name = "sink"

    def start(self) -> None:
        return None

    def on_report(self, report: CycleReport, late_ns: int) -> None:
        return None

    def on_event(self, event: Event) -> None:
        return None

    def flush(self, now_ns: int) -> None:
        return None

    def close(self) -> None:
        return None


class LogSink(BaseSink):
    """Each event as one structured log line; nothing per cycle."""

    name = "log"

    def __init__(self, log: Any) -> None:
        self.log = log

    def on_event(self, event: Event) -> None:
        getattr(self.log, event.level)(event.kind, name=event.name, detail=event.detail)


class RecorderSink(BaseSink):
    """Every report and event into the MCAP recorder thread while ``recording()``; log time
    is the wall clock of the loop's ``t_ns`` (``wall``), so a file has one clock."""

    name = "recorder"

    def __init__(
        self, recorder: RecorderThread, wall: Callable[[int], int], recording: Callable[[], bool]
    ) -> None:
        self.recorder = recorder
        self._wall = wall
        self._recording = recording

    def start(self) -> None:
        self.recorder.start()

    def on_report(self, report: CycleReport, late_ns: int) -> None:
        if self._recording():
            self.recorder.offer(CYCLE_TOPIC, self._wall(report.t_ns), report_to_dict(report))

    def on_event(self, event: Event) -> None:
        if self._recording():
            wall = self._wall(event.t_ns)
            self.recorder.offer(EVENTS_TOPIC, wall, event.message())
            self.recorder.offer(LOG_TOPIC, wall, log_message(wall, event.log_level(),
                                                             event.log_text()))  # fmt: skip

    def close(self) -> None:
        self.recorder.stop()


class LiveViewSink(BaseSink):
    """The recording's topics on the Foxglove live view: cycles at the view's rate, every
    event (log time: now)."""

    name = "live_view"

    def __init__(self, live: LiveView) -> None:
        self.live = live

    def on_report(self, report: CycleReport, late_ns: int) -> None:
        if self.live.cycle_due(report.t_ns):
            self.live.publish(CYCLE_TOPIC, report_to_dict(report))

    def on_event(self, event: Event) -> None:
        self.live.publish(EVENTS_TOPIC, event.message())
        self.live.publish(
            LOG_TOPIC, log_message(time.time_ns(), event.log_level(), event.log_text())
        )

    def close(self) -> None:
        self.live.close()


class MavlinkSink(BaseSink):
    """MAVLink telemetry from the latest report, published after each batch of reports (the
    component paces it to ``telemetry_hz``), with the worst lateness since the last one;
    an event's ``statustext`` to every ground station. ``extra()`` adds the I/O process's own
    fields (recording, recorder health, the loop's timing). The component itself (commands,
    parameters) belongs to the daemon, which closes it."""

    name = "mavlink"

    def __init__(self, mav: MavlinkComponent, extra: Callable[[], Mapping[str, object]]) -> None:
        self.mav = mav
        self._extra = extra
        self._last: CycleReport | None = None
        self._late_recent_ns = 0

    def on_report(self, report: CycleReport, late_ns: int) -> None:
        self._last = report
        self._late_recent_ns = max(self._late_recent_ns, late_ns)

    def on_event(self, event: Event) -> None:
        if event.statustext is not None:
            self.mav.statustext(4 if event.level == "warning" else 6, event.statustext)

    def telemetry(self, last: CycleReport) -> dict[str, object]:
        """What MAVLink telemetry and ``airspringctl status`` show of the latest report."""
        lat, self._late_recent_ns = self._late_recent_ns, 0
        return report_view(
            last, lateness_ns=lat, ready_to_arm=last.state.value == "disarmed" and not last.trips,
            **self._extra(),
        )  # fmt: skip

    def flush(self, now_ns: int) -> None:
        if self._last is not None:
            self.mav.publish(self.telemetry(self._last), now_ns)


class SubscriberSink(BaseSink):
    """``fn(report, late_ns)`` for every report (:meth:`Daemon.subscribe`)."""

    def __init__(self, fn: Callable[[CycleReport, int], None], name: str) -> None:
        self.fn = fn
        self.name = name

    def on_report(self, report: CycleReport, late_ns: int) -> None:
        self.fn(report, late_ns)


@dataclasses.dataclass
class SinkFailures:
    """One sink's failures: how many, and the last one."""

    count: int = 0
    last_error: str | None = None
    last_call: str | None = None


class Sinks:
    """The registered sinks, called in order, each isolated from the others (see the module
    docstring). ``log`` receives the failure lines (``sink failed``)."""

    def __init__(self, log: Any, *, clock: Callable[[], int] = time.monotonic_ns) -> None:
        self.log = log
        self._clock = clock
        self._sinks: list[ReportSink] = []
        self.failures: dict[str, SinkFailures] = {}
        # (sink, call, exception type) -> (when last logged, failures not logged since)
        self._logged: dict[tuple[str, str, str], tuple[int, int]] = {}

    def register(self, sink: ReportSink, *, at: int | None = None) -> None:
        """Add ``sink`` last (or at index ``at``): it gets each report and event after the
        sinks before it."""
        if at is None:
            self._sinks.append(sink)
        else:
            self._sinks.insert(at, sink)

    def __iter__(self) -> Iterator[ReportSink]:
        return iter(self._sinks)

    def __len__(self) -> int:
        return len(self._sinks)

    def names(self) -> list[str]:
        return [s.name for s in self._sinks]

    def _failed(self, sink: ReportSink, call: str, exc: Exception) -> None:
        f = self.failures.setdefault(sink.name, SinkFailures())
        f.count += 1
        f.last_error = f"{type(exc).__name__}: {exc}"
        f.last_call = call
        key = (sink.name, call, type(exc).__name__)
        now = self._clock()
        seen = self._logged.get(key)
        if seen is not None and now - seen[0] < FAILURE_LOG_INTERVAL_NS:
            self._logged[key] = (seen[0], seen[1] + 1)
            return
        self._logged[key] = (now, 0)
        with contextlib.suppress(Exception):  # the log may be the failing sink's output
            self.log.warning(
                "sink failed", sink=sink.name, call=call, error=f.last_error, failures=f.count,
                since_last_line=0 if seen is None else seen[1],
            )  # fmt: skip

    def start(self) -> None:
        for s in self._sinks:
            try:
                s.start()
            except Exception as exc:
                self._failed(s, "start", exc)

    def on_report(self, report: CycleReport, late_ns: int) -> None:
        for s in self._sinks:
            try:
                s.on_report(report, late_ns)
            except Exception as exc:
                self._failed(s, "on_report", exc)

    def on_event(self, event: Event) -> None:
        for s in self._sinks:
            try:
                s.on_event(event)
            except Exception as exc:
                self._failed(s, "on_event", exc)

    def flush(self, now_ns: int) -> None:
        for s in self._sinks:
            try:
                s.flush(now_ns)
            except Exception as exc:
                self._failed(s, "flush", exc)

    def close(self) -> None:
        for s in self._sinks:
            try:
                s.close()
            except Exception as exc:
                self._failed(s, "close", exc)

    def status(self) -> dict[str, dict[str, object]]:
        """The sinks that failed: {name: {count, last_error, last_call}} (empty: none)."""
        return {name: dataclasses.asdict(f) for name, f in self.failures.items()}
