"""A real :class:`can.Message` for one classic data frame, built without ``Message.__init__``.

``can.Message(arbitration_id=..., is_extended_id=False, data=...)`` costs ≈1.1 µs here (keyword
parsing, twelve defaults, the ``bytes`` → ``bytearray`` conversion); every frame the drivers and
the simulated nodes send pays it. :func:`data_frame` builds the same object — the class is
``can.Message`` itself, every slot holds what that call would have put there, ``data`` is a
fresh ``bytearray`` — in ≈0.35 µs, by allocating with ``Message.__new__`` and storing the slots
directly. Nothing is reused: each call returns a new, independent message, so a bus that keeps
the message (the in-process bus hands this very object to the receivers) or mutates it is
unaffected, and any python-can bus (SocketCAN, ``udp_multicast``, ``virtual``) takes it as it
takes any other message.

If the installed python-can's ``Message`` has slots other than the twelve set here (a new
field in a later release), :func:`data_frame` is the plain constructor instead, so a new field
can never be left unset (``tests/test_can_io.py`` compares the two slot by slot).
"""

from __future__ import annotations

from typing import Final

import can

__all__ = ["FAST_DATA_FRAME", "data_frame", "data_frame_slow"]

_FIELDS: Final = frozenset(
    {
        "timestamp",
        "arbitration_id",
        "is_extended_id",
        "is_remote_frame",
        "is_error_frame",
        "channel",
        "is_fd",
        "is_rx",
        "bitrate_switch",
        "error_state_indicator",
        "data",
        "dlc",
    }
)


def data_frame_slow(arbitration_id: int, data: bytes | bytearray) -> can.Message:
    """``can.Message(arbitration_id=arbitration_id, is_extended_id=False, data=data)``."""
    return can.Message(arbitration_id=arbitration_id, is_extended_id=False, data=data)


def _data_frame_fast(
    arbitration_id: int,
    data: bytes | bytearray,
    _new: object = can.Message.__new__,
    _cls: type[can.Message] = can.Message,
    _bytearray: type[bytearray] = bytearray,
) -> can.Message:
    """What :func:`data_frame_slow` returns, slot for slot (python-can 4's defaults)."""
    msg: can.Message = _new(_cls)  # type: ignore[operator]
    msg.timestamp = 0.0
    msg.arbitration_id = arbitration_id
    msg.is_extended_id = False
    msg.is_remote_frame = False
    msg.is_error_frame = False
    msg.channel = None
    msg.is_fd = False
    msg.is_rx = True
    msg.bitrate_switch = False
    msg.error_state_indicator = False
    # Message.__init__ keeps a bytearray as given and copies anything else into a new one
    payload = data if isinstance(data, _bytearray) else _bytearray(data)
    msg.data = payload
    msg.dlc = len(payload)
    return msg


FAST_DATA_FRAME: Final = frozenset(can.Message.__slots__) - {"__weakref__"} == _FIELDS
"""Whether :func:`data_frame` is the fast construction (python-can's slots are the known ones)."""

data_frame = _data_frame_fast if FAST_DATA_FRAME else data_frame_slow
"""A new classic (11-bit) data frame of ``data`` under ``arbitration_id``, exactly as
``can.Message(arbitration_id=arbitration_id, is_extended_id=False, data=data)`` builds it."""
