"""The CAN hot path's shortcuts do what the long way does.

* :func:`drivers.can_frame.data_frame` builds, slot for slot, what ``can.Message(...)`` builds,
  a new independent object each time (nothing is reused between frames);
* :meth:`TxSequencer.sender` makes the bytes ``encode`` makes, shares its alive counter, and
  fails the way it fails (on the project DBC and on random layouts, in any argument order);
* the inlined ``recv(0.0)`` of :class:`FaultableBus` and :class:`InProcessBus` still applies
  the bus's filters;
* ``CanIo`` builds :class:`Measurements` positionally: the field order it assumes is the
  dataclass's.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import random
from pathlib import Path

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from airspring_rt.io import Measurements
from drivers import can_io
from drivers.can_codec import ALIVE_SIGNAL, EncodeError, FrameCodec, TxSequencer
from drivers.can_frame import FAST_DATA_FRAME, data_frame, data_frame_slow
from drivers.can_io import BusFaults, FaultableBus
from drivers.inprocess_bus import InProcessBus
from tests.test_can_codec import load_dbc_text, message_values, random_layouts

ROOT = Path(__file__).resolve().parents[1]
FAST = settings(deadline=None, suppress_health_check=[HealthCheck.too_slow])
_channels = itertools.count()
_SLOTS = tuple(s for s in can.Message.__slots__ if s != "__weakref__")


def _codec() -> FrameCodec:
    return FrameCodec.from_dbc(ROOT / "config" / "airspring.dbc")


def _slots(msg: can.Message) -> dict[str, object]:
    return {s: getattr(msg, s) for s in _SLOTS}


# --------------------------------------------------------------------------- data_frame


def test_the_installed_python_can_gets_the_fast_construction() -> None:
    assert FAST_DATA_FRAME, "can.Message has slots data_frame does not know: it is the slow one"


@pytest.mark.parametrize("payload", [b"", b"\x01", bytes(range(8)), bytearray(b"\xff\x00\x7f")])
def test_data_frame_is_the_constructors_message_slot_for_slot(payload: bytes) -> None:
    fast = data_frame(0x123, payload)
    slow = data_frame_slow(0x123, payload)
    ref = can.Message(arbitration_id=0x123, is_extended_id=False, data=payload)
    assert type(fast) is can.Message
    assert _slots(fast) == _slots(slow) == _slots(ref)
    assert all(type(getattr(fast, s)) is type(getattr(ref, s)) for s in _SLOTS)
    assert fast.equals(ref) and str(fast) == str(ref) and repr(fast) == repr(ref)
    assert type(fast.data) is bytearray
    # a bytearray is kept (as Message.__init__ keeps it), anything else is copied into one
    assert (fast.data is payload) == isinstance(payload, bytearray)


def test_every_data_frame_is_a_new_independent_message() -> None:
    payload = b"\x10\x20\x30"
    a = data_frame(0x10, payload)
    b = data_frame(0x10, payload)
    assert a is not b and a.data is not b.data
    a.data[0] ^= 0xFF  # a receiver (or a fault) changing one frame changes no other
    a.timestamp = 12.5
    a.is_rx = False
    assert bytes(b.data) == payload and b.timestamp == 0.0 and b.is_rx
    assert bytes(data_frame(0x10, payload).data) == payload


def test_a_data_frame_crosses_a_real_python_can_bus() -> None:
    ch = f"test-hot-path-virtual-{next(_channels)}"
    tx = can.Bus(interface="virtual", channel=ch, ignore_config=True)
    rx = can.Bus(interface="virtual", channel=ch, ignore_config=True)
    try:
        tx.send(data_frame(0x30, b"\x00\x40\x01\xc8"))
        got = rx.recv(1.0)
        assert got is not None
        assert got.arbitration_id == 0x30 and not got.is_extended_id
        assert bytes(got.data) == b"\x00\x40\x01\xc8" and got.dlc == 4
    finally:
        tx.shutdown()
        rx.shutdown()


# --------------------------------------------------------------------------- senders


def _random_values(codec: FrameCodec, name: str, rng: random.Random) -> dict[str, float]:
    info = codec.message(name)
    out: dict[str, float] = {}
    for s in info.signals:
        if s.name not in codec.user_signals(name):
            continue
        lo, hi = s.raw_minimum, s.raw_maximum
        raw = rng.uniform(lo, hi) if rng.random() < 0.5 else rng.randint(int(lo), int(hi))
        out[s.name] = raw * s.scale + s.offset if (s.scale, s.offset) != (1, 0) else raw
    return out


@pytest.mark.parametrize("name", [m.name for m in _codec().messages])
def test_a_sender_makes_the_bytes_encode_makes_and_shares_its_counter(name: str) -> None:
    codec = _codec()
    rng = random.Random(name)
    order = list(codec.user_signals(name))
    rng.shuffle(order)
    by_map, by_args = TxSequencer(codec), TxSequencer(codec)
    send = by_args.sender(name, order)
    default = by_args.sender(name)
    for k in range(40):
        values = _random_values(codec, name, rng)
        expected = by_map.encode(name, values)
        if k % 3 == 0:
            got = default(*(values[s] for s in codec.user_signals(name)))
        else:
            got = send(*(values[s] for s in order))
        assert got == expected, (k, values)
        assert by_args.next_counter(name) == by_map.next_counter(name)
        if k == 20:  # a reboot: both restart at 0
            by_map.reset(name)
            by_args.reset()
    # a value out of range fails in both, and neither counter advances
    bad = {s: math.nan for s in order}
    before = by_args.next_counter(name)
    if order:
        with pytest.raises(EncodeError):
            by_map.encode(name, bad)
        with pytest.raises(EncodeError):
            send(*(bad[s] for s in order))
        assert by_args.next_counter(name) == before == by_map.next_counter(name)
        with pytest.raises(TypeError):
            send(*(values[s] for s in order[:-1]))


def test_a_sender_must_name_exactly_the_messages_signals() -> None:
    tx = TxSequencer(_codec())
    with pytest.raises(EncodeError):
        tx.sender("Valve_Command", ("ValveOpeningCmd",))
    with pytest.raises(EncodeError):
        tx.sender("Valve_Command", ("ValveOpeningCmd", "ValveEnable", ALIVE_SIGNAL))
    with pytest.raises(EncodeError):
        tx.sender("Valve_Command", ("ValveOpeningCmd", "ValveOpeningCmd"))
    with pytest.raises(KeyError):
        tx.sender("NoSuchMessage")


@FAST
@given(text=random_layouts(), data=st.data())
def test_senders_match_encode_on_random_layouts(text: str, data: st.DataObject) -> None:
    codec = FrameCodec.from_database(load_dbc_text(text))
    info = codec.message("M")
    order = data.draw(st.permutations(codec.user_signals("M")))
    a, b = TxSequencer(codec), TxSequencer(codec)
    send = b.sender("M", order)
    for _ in range(3):
        values = data.draw(message_values(info))
        user = {k: v for k, v in values.items() if k in codec.user_signals("M")}
        try:
            expected = a.encode("M", user)
        except EncodeError:
            with pytest.raises(EncodeError):
                send(*(user[s] for s in order))
            continue
        assert send(*(user[s] for s in order)) == expected


# --------------------------------------------------------------------------- buses


def _frame(fid: int) -> can.Message:
    return can.Message(arbitration_id=fid, is_extended_id=False, data=b"\x01")


def test_the_inlined_polls_still_apply_the_filters() -> None:
    ch = f"test-hot-path-{next(_channels)}"
    tx = InProcessBus(ch)
    plain = InProcessBus(ch)
    faultable = FaultableBus(InProcessBus(ch), BusFaults())
    filtered = InProcessBus(ch)
    try:
        filtered.set_filters([{"can_id": 0x10, "can_mask": 0x7FF}])
        faultable.set_filters([{"can_id": 0x20, "can_mask": 0x7FF}])
        for fid in (0x10, 0x20, 0x30):
            tx.send(_frame(fid))

        def drain(bus: can.BusABC) -> list[int]:
            out = []
            for _ in range(3):
                msg = bus.recv(0.0)
                if msg is not None:
                    out.append(msg.arbitration_id)
            return out

        assert drain(plain) == [0x10, 0x20, 0x30]
        assert drain(faultable) == [0x20]
        assert drain(filtered) == [0x10]
        assert plain.recv(0.0) is None and faultable.recv(0.0) is None
    finally:
        for bus in (tx, plain, faultable, filtered):
            bus.shutdown()


# --------------------------------------------------------------------------- Measurements


def test_the_measurement_field_order_can_io_passes_positionally_is_the_dataclasss() -> None:
    names = tuple(f.name for f in dataclasses.fields(Measurements))
    assert names == can_io._MEASUREMENT_FIELDS
