"""The I/O process's one sink interface (airspring_rt.app.sinks): every output gets every
report and event in order, and a sink that raises is counted, logged rate-limited, and stops
neither the other sinks nor the daemon."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from airspring_rt.app.sinks import FAILURE_LOG_INTERVAL_NS, BaseSink, Event, Sinks
from airspring_rt.cycle import CycleReport
from drivers.mavlink_link import STATUS_PREFIX
from drivers.recorder import read_messages
from tests.test_daemon import _free_port, _write_config


class _Log:
    def __init__(self) -> None:
        self.events: list[tuple[str, str, dict[str, Any]]] = []

    def __getattr__(self, level: str) -> Callable[..., None]:
        return lambda event, **kw: self.events.append((level, event, kw))


class _Boom(BaseSink):
    """Raises on every call."""

    name = "boom"

    def start(self) -> None:
        raise RuntimeError("start")

    def on_report(self, report: CycleReport, late_ns: int) -> None:
        raise RuntimeError("report")

    def on_event(self, event: Event) -> None:
        raise ValueError("event")

    def flush(self, now_ns: int) -> None:
        raise RuntimeError("flush")

    def close(self) -> None:
        raise RuntimeError("close")


class _Keep(BaseSink):
    name = "keep"

    def __init__(self) -> None:
        self.events: list[Event] = []
        self.closed = False

    def on_event(self, event: Event) -> None:
        self.events.append(event)

    def close(self) -> None:
        self.closed = True


def test_a_failing_sink_is_counted_logged_rate_limited_and_isolated() -> None:
    now = [0]
    log = _Log()
    sinks = Sinks(log, clock=lambda: now[0])
    keep = _Keep()
    sinks.register(keep)
    sinks.register(_Boom(), at=0)  # first: the sink after it must still get everything
    assert sinks.names() == ["boom", "keep"]
    for i in range(100):
        sinks.on_event(Event(i, "state", "armed", "armed normal"))
        now[0] += 1_000_000  # 1 ms
    assert len(keep.events) == 100
    assert sinks.failures["boom"].count == 100
    lines = [kw for lvl, ev, kw in log.events if ev == "sink failed"]
    assert len(lines) == 1 and lines[0]["sink"] == "boom" and lines[0]["call"] == "on_event"
    assert lines[0]["error"] == "ValueError: event"
    now[0] += FAILURE_LOG_INTERVAL_NS
    sinks.on_event(Event(0, "state", "armed", "armed normal"))
    lines = [kw for lvl, ev, kw in log.events if ev == "sink failed"]
    assert len(lines) == 2 and lines[1]["since_last_line"] == 99 and lines[1]["failures"] == 101
    sinks.close()  # another kind of failure: logged at once
    assert keep.closed
    lines = [kw for lvl, ev, kw in log.events if ev == "sink failed"]
    assert len(lines) == 3 and lines[2]["call"] == "close"
    st = sinks.status()
    assert st == {"boom": {"count": 102, "last_error": "RuntimeError: close",
                           "last_call": "close"}}  # fmt: skip


def test_a_failing_log_does_not_loop_through_its_own_failure_line() -> None:
    class BadLog:
        def __getattr__(self, level: str) -> Callable[..., None]:
            def fail(event: str, **kw: object) -> None:
                raise OSError("stdout closed")

            return fail

    from airspring_rt.app.sinks import LogSink

    log = BadLog()
    sinks = Sinks(log)
    keep = _Keep()
    sinks.register(LogSink(log))
    sinks.register(keep)
    sinks.on_event(Event(1, "trip", "x", "y", "warning"))
    assert sinks.failures["log"].count == 1 and len(keep.events) == 1


def test_a_sink_raising_on_every_call_leaves_recording_and_telemetry_intact(
    tmp_path: Path,
) -> None:
    """The daemon in this process for 3 s with a sink that raises on every call registered
    first: every cycle is still recorded, telemetry still goes out after each batch, the
    daemon stops cleanly, and status counts the failures."""
    from airspring_rt.app import daemon as daemon_mod
    from airspring_rt.app.config_loader import load_config

    overlay = _write_config(tmp_path, _free_port())
    rec_dir = tmp_path / "runs"
    log = _Log()
    dmn = daemon_mod.Daemon(
        load_config(overlay), overlay, record_dir=rec_dir, log=log, duration_s=3.0
    )
    dmn.sinks.register(_Boom(), at=0)
    published: list[dict[str, object]] = []
    publish = dmn.mav.publish

    def spy(report: Any, now_ns: int | None = None) -> None:
        published.append(dict(report))
        publish(report, now_ns)

    dmn.mav.publish = spy  # type: ignore[method-assign]
    assert dmn.run() == 0

    # recording: every cycle once, and the events
    assert dmn.recorder is not None
    st = dmn.recorder.stats()
    assert st.errors == 0 and st.lost == 0 and st.dropped == 0, st
    (path,) = rec_dir.glob("*.mcap")
    msgs = list(read_messages(path))
    cycles = [m.message for m in msgs if m.topic == "/airspring/cycle"]
    assert [c["seq"] for c in cycles] == list(range(1, len(cycles) + 1))
    assert len(cycles) == dmn.shared.cycles > 100
    events = [m.message for m in msgs if m.topic == "/airspring/events"]
    assert any(e["kind"] == "state" for e in events)
    assert any(m.topic == "/log" for m in msgs)

    # telemetry: published after the batches, the latest report's view
    assert len(published) > 10
    assert published[-1]["state"] == "disarmed" and published[-1]["recording"] is True

    # the failures: counted per sink, in status, logged once per kind (not once per cycle)
    fails = dmn.sinks.failures["boom"]
    assert fails.count > len(cycles)  # start, every report, event, flush, and close
    status = json.loads(dmn._status_text(dmn._last, None).removeprefix(STATUS_PREFIX))
    assert status["sink_failures"]["boom"]["count"] == fails.count
    from airspring_rt.app.ctl_ops import format_status
    from airspring_rt.app.display import Display, choose

    text = format_status(status, Display(choose("us", None)))
    assert f"sink       boom failed {fails.count} time(s), last in close: " in text
    lines = [kw for lvl, ev, kw in log.events if ev == "sink failed"]
    assert {kw["call"] for kw in lines} == {"start", "on_report", "on_event", "flush", "close"}
    assert len(lines) <= 10, lines  # a 3 s run: one line per kind
