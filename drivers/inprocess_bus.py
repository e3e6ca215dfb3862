"""A python-can bus for two ends in one process, without copies: the lockstep transport.

python-can's ``virtual`` interface deep-copies every message for every receiver (≈20 µs per
frame here), which made the CAN path of the lockstep simulation spend a fifth of its time in
``copy.deepcopy``. In lockstep both ends live in one thread and nobody mutates a received
``can.Message`` (the codec builds a new one per send; fault injection builds corrupted copies),
so this bus hands the same object to the other ends. Everything above the bus — the DBC codec,
the CAN driver, the simulated nodes — is the code that runs on ``virtual`` and ``socketcan``.

Deque append/popleft are atomic, so one producer and one consumer thread may share a channel;
the daemon and the tests still use ``virtual``.
"""

from __future__ import annotations

import collections
import threading
from typing import Any

import can
from can.bus import LOG as _LOG

_channels: dict[str, list[InProcessBus]] = {}
_lock = threading.Lock()
_MESSAGE = can.Message


class InProcessBus(can.BusABC):
    def __init__(self, channel: str, receive_own_messages: bool = False, **kwargs: Any) -> None:
        del kwargs
        self.channel_info = f"in-process channel {channel}"
        self._channel = channel
        self._own = receive_own_messages
        self.receive_own_messages = receive_own_messages
        """Whether this end receives the frames it sends (python-can's ``virtual`` attribute)."""
        self._queue: collections.deque[can.Message] = collections.deque()
        self._open = True
        with _lock:
            self._peers = _channels.setdefault(channel, [])
            """Every open end of the channel, this one included (the channel's own list, kept
            up to date in place; it leaves ``_channels`` only once empty, after this end's
            shutdown)."""
            self._peers.append(self)
        super().__init__(channel=channel)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        del timeout
        if not self._open:
            raise can.CanOperationError("bus is shut down")
        for bus in self._peers:
            if bus is not self or self._own:
                bus._queue.append(msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """``BusABC.recv``; for ``timeout=0`` (how lockstep polls) one look at the queue, without
        its clock reads: the same result (a frame that passes the filters, or None)."""
        if timeout != 0.0:
            return super().recv(timeout)
        queue = self._queue
        if not queue:  # (tested, not caught: an empty poll every cycle, an exception each)
            return None
        msg = queue.popleft()  # this end's only consumer: not empty between test and pop
        # BusABC.recv's test (an empty frame is falsy; a can.Message never is) and
        # _matches_filters's own first test (no filters: everything matches), without calls
        if (msg.__class__ is _MESSAGE or msg) and (
            self._filters is None or self._matches_filters(msg)
        ):
            level = self.RECV_LOGGING_LEVEL
            if _LOG.isEnabledFor(level):  # (Logger.log's own test, without its call)
                _LOG.log(level, "Received: %s", msg)
            return msg
        return None

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        queue = self._queue
        return (queue.popleft() if queue else None), False

    def shutdown(self) -> None:
        if self._open:
            self._open = False
            with _lock:
                buses = _channels.get(self._channel, [])
                if self in buses:
                    buses.remove(self)
                if not buses:
                    _channels.pop(self._channel, None)
        super().shutdown()
