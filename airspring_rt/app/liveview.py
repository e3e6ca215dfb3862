"""The live view: a Foxglove WebSocket server (``foxglove-sdk``) on loopback, one more sink of
the daemon's I/O side (its adapter: :class:`airspring_rt.app.sinks.LiveViewSink`), publishing
the same topics and JSON schemas as the recording (``/airspring/cycle``,
``/airspring/events``, ``/log``), so ``docs/foxglove-layout.json`` works for a live connection
(Foxglove: *Open connection* → ``ws://127.0.0.1:8765``) and for an MCAP file alike.

``airspringd --live-view [PORT]`` (or ``AIRSPRING_LIVE_VIEW=PORT``) starts it; the address is
loopback only (remote viewers use an SSH tunnel, as for MAVLink). Cycle reports are thinned to
``cycle_hz`` (50 Hz by default: the loop's 250 Hz would only load the I/O side); events and
logs go out as they come. A port that cannot be bound is logged and the daemon runs without a
live view: a viewer is never a reason to stop the controller. Messages carry the wall clock as
log time (Foxglove's timeline) and the loop's monotonic ``t_ns`` in the payload, as recorded.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping
from typing import Any

DEFAULT_PORT = 8765
LIVE_ENV = "AIRSPRING_LIVE_VIEW"


class LiveViewError(Exception):
    """The server could not start (the reason names the address)."""


class LiveView:
    """Not thread-safe: the daemon's consumer thread owns it."""

    def __init__(
        self,
        port: int,
        topics: Mapping[str, tuple[str, Mapping[str, Any]]],
        *,
        host: str = "127.0.0.1",
        cycle_topic: str = "/airspring/cycle",
        cycle_hz: float = 50.0,
        name: str = "airspring-rt",
    ) -> None:
        if host not in ("127.0.0.1", "::1", "localhost"):
            raise LiveViewError(f"live view host {host!r}: loopback only")
        import foxglove

        self._ctx = foxglove.Context()
        try:
            self.server = foxglove.start_server(name=name, host=host, port=port, context=self._ctx)
        except Exception as exc:  # the SDK raises its own error types for a taken port
            raise LiveViewError(f"live view at {host}:{port}: {exc}") from exc
        self.host = host
        self.port = int(self.server.port)
        self._channels: dict[str, Any] = {}
        for topic, (schema_name, schema) in topics.items():
            self._channels[topic] = foxglove.Channel(
                topic,
                schema=foxglove.Schema(
                    name=schema_name, encoding="jsonschema", data=json.dumps(schema).encode()
                ),
                message_encoding="json",
                context=self._ctx,
            )
        self._cycle_topic = cycle_topic
        self._cycle_period_ns = int(1e9 / cycle_hz)
        self._next_cycle_ns = 0
        self.published = 0

    def cycle_due(self, t_ns: int) -> bool:
        """True at most ``cycle_hz`` times a second (call before building the message)."""
        if t_ns < self._next_cycle_ns:
            return False
        self._next_cycle_ns = t_ns + self._cycle_period_ns
        return True

    def publish(self, topic: str, message: Mapping[str, Any]) -> None:
        ch = self._channels.get(topic)
        if ch is None:
            return
        ch.log(_json(message), log_time=time.time_ns())
        self.published += 1

    def close(self) -> None:
        self.server.stop()


def _json(message: Mapping[str, Any]) -> str:
    """JSON as the recorder writes it (NaN/inf as null: JSON has no NaN)."""
    return json.dumps(_safe(message), default=str)


def _safe(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_safe(v) for v in obj]
    return obj
