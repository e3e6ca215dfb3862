"""MAVLink transport: a real component and real clients on UDP 127.0.0.1 (ephemeral ports).

Tests that use the blocking :class:`MavlinkClient` run the component in a thread
(:class:`Stand`, with a tiny supervisor that answers commands as the daemon would); the
others drive the component in the test thread with an injected clock.
"""

from __future__ import annotations

import dataclasses
import math
import os
import queue
import select
import socket
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from airspring_rt.cycle import CommandKind, Mode
from drivers.mavlink_link import (
    CUSTOM_MODES,
    MAV_CMD_STAND_EXCITER,
    MAV_CMD_STAND_PROGRAMME,
    MAV_CMD_STAND_RECORD,
    MAV_CMD_STAND_RESET,
    MAV_CMD_STAND_SEAL,
    MAV_CMD_STAND_SET_HEIGHT,
    MAV_CMD_STAND_STEP,
    MAV_CMD_STAND_WEIGHT_RATE,
    NAMED_VALUES,
    SYS_STATUS_BITS,
    TRIP_SUBSYSTEMS,
    Inbound,
    InboundKind,
    MavlinkClient,
    MavlinkComponent,
    MavlinkError,
    ParamSpec,
    ParamTable,
    ParamType,
    SigningKeyError,
    _chunks,
    load_signing_key,
    report_view,
)

KEY = bytes(range(1, 33))
WRONG_KEY = bytes(range(2, 34))
LOOPBACK = "127.0.0.1"

Handler = Callable[[Inbound], tuple[bool, str]]


class Stand:
    """A component polled by a thread, acking commands through a tiny supervisor."""

    def __init__(self, comp: MavlinkComponent, handler: Handler | None = None) -> None:
        self.comp = comp
        self.port = comp.address[1]
        self.handler = handler or self._supervise
        self.inbound: list[Inbound] = []
        self.state = "disarmed"
        self.mode = Mode.TYPE1
        self.ready = True
        self._calls: queue.SimpleQueue[tuple[Callable[[], Any], queue.SimpleQueue[Any]]] = (
            queue.SimpleQueue()
        )
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _supervise(self, i: Inbound) -> tuple[bool, str]:
        if i.kind is InboundKind.ARM:
            if not self.ready:
                return False, "not ready: personnel zone occupied"
            self.state = "armed"
            return True, "armed"
        if i.kind is InboundKind.DISARM:
            self.state = "disarmed"
            return True, "disarmed"
        if i.kind is InboundKind.MODE:
            assert i.mode is not None
            self.mode = i.mode
        return True, "ok"

    def report(self) -> dict[str, object]:
        return {
            "state": self.state,
            "mode": self.mode,
            "height_m": 0.184,
            "height_error_m": 1e-4,
            "pressure_gauge_pa": 2.0e5,
            "supply_pressure_gauge_pa": 6.0e5,
            "valve_command": 0.3,
            "valve_position": 0.29,
            "io_errors": 0,
            "faults": (),
            "exec_ns": 60_000,
            "dt_ns": 1_000_000,
            "lateness_ns": 25_000,
            "ready_to_arm": self.ready,
            "missed_per_min": 3,
            "worst_gap_ns": 9_000_000,
            "late_p99_ns": 31_000,
            "exec_p99_ns": 70_000,
        }

    def _run(self) -> None:
        comp = self.comp
        while not self._stop.is_set():
            select.select([comp], [], [], 0.005)
            for i in comp.poll():
                self.inbound.append(i)
                ok, reason = self.handler(i)
                comp.ack(i, ok, reason)
            while True:
                try:
                    fn, answer = self._calls.get_nowait()
                except queue.Empty:
                    break
                answer.put(fn())
            comp.publish(self.report())

    def call(self, fn: Callable[[], Any]) -> Any:
        """Run fn in the component's thread (it is single-threaded) and return its result."""
        answer: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._calls.put((fn, answer))
        return answer.get(timeout=2)

    def __enter__(self) -> Stand:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.comp.close()


def _params(writable: Callable[[], bool] = lambda: True) -> ParamTable:
    return ParamTable(
        [
            ParamSpec("CTL_KP", 2.0, 0.0, 10.0, writable_now=writable),
            ParamSpec("CTL_TAU_S", 0.5, 0.01, 5.0),
            ParamSpec("TM_RATE_HZ", 10, 1, 50, type=ParamType.INT),
        ]
    )


def _component(**kw: Any) -> MavlinkComponent:
    kw.setdefault("params", _params())
    return MavlinkComponent(LOOPBACK, 0, **kw)


@pytest.fixture
def stand() -> Iterator[Stand]:
    with Stand(_component()) as s:
        yield s


@pytest.fixture
def client(stand: Stand) -> Iterator[MavlinkClient]:
    with MavlinkClient(LOOPBACK, stand.port, timeout_s=1.5) as c:
        yield c


class RawPeer:
    """A hand-driven MAVLink peer: exact control over targets, confirmation, signing."""

    def __init__(self, port: int, key: bytes | None = None, link_id: int = 7) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.connect((LOOPBACK, port))
        self.frames: list[bytes] = []
        self.mav = mavlink.MAVLink(self, 255, 190)
        if key is not None:
            self.mav.signing.secret_key = key
            self.mav.signing.sign_outgoing = True
            self.mav.signing.link_id = link_id
            self.mav.signing.timestamp = (time.time_ns() // 10_000) - 142007040000000

    def write(self, buf: bytes) -> None:
        self.frames.append(bytes(buf))

    def send(self, msg: Any) -> bytes:
        self.mav.send(msg)
        frame = self.frames.pop()
        self.sock.send(frame)
        return frame

    def recv(self, timeout: float = 1.0) -> list[Any]:
        self.sock.settimeout(timeout)
        try:
            data = self.sock.recv(65535)
        except TimeoutError:
            return []
        return mavlink.MAVLink(None).parse_buffer(bytearray(data)) or []

    def wait(self, kind: str, timeout: float = 1.0) -> Any:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for m in self.recv(deadline - time.monotonic()):
                if m.get_type() == kind:
                    return m
        raise AssertionError(f"no {kind}")

    def drain(self) -> None:
        while self.recv(0.05):
            pass

    def close(self) -> None:
        self.sock.close()


def _poll_until(
    comp: MavlinkComponent,
    cond: Callable[[], bool],
    inbound: list[Inbound] | None = None,
    timeout: float = 1.0,
) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, comp.stats()
        select.select([comp], [], [], 0.01)
        got = comp.poll()
        if inbound is not None:
            inbound.extend(got)


# -- heartbeat, status, identity ------------------------------------------------------------


def test_heartbeat_seen_and_status(client: MavlinkClient) -> None:
    hb = client.wait_heartbeat()
    assert (client.target_system, client.target_component) == (1, 1)
    assert hb.type == mavlink.MAV_TYPE_GENERIC and hb.autopilot == mavlink.MAV_AUTOPILOT_GENERIC
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    s = client.status()
    assert s["state"] == "disarmed" and s["armed"] is False and s["mode"] == "type1"
    assert s["ready_to_arm"] is True
    sensors = s["sensors"]
    assert isinstance(sensors, dict) and set(sensors) == set(SYS_STATUS_BITS)
    assert sensors["height_sensor"] == {"present": True, "enabled": True, "healthy": True}
    assert sensors["height_control"]["enabled"] is False  # disarmed: not controlling
    values = s["values"]
    assert isinstance(values, dict) and set(values) == set(NAMED_VALUES)
    assert values["mode"] == 2 and math.isclose(values["late_us"], 25.0)
    assert math.isclose(values["p_gauge_pa"], 2.0e5)
    assert values["miss_min"] == 3 and math.isclose(values["gap_us"], 9000.0)
    assert math.isclose(values["late99_us"], 31.0) and math.isclose(values["exec99_us"], 70.0)


def test_wait_heartbeat_times_out_with_clear_error() -> None:
    # a bound socket that never answers: no ICMP refusal, so the timeout is what fires
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as mute:
        mute.bind((LOOPBACK, 0))
        with MavlinkClient(LOOPBACK, mute.getsockname()[1], timeout_s=0.3) as c:
            t0 = time.monotonic()
            with pytest.raises(MavlinkError, match="no heartbeat"):
                c.wait_heartbeat()
            elapsed = time.monotonic() - t0
            # the timeout fired, not a hang: 2 s of slack for a stalled host
            assert 0.3 <= elapsed < 0.3 + 2.0, elapsed


def test_nothing_listening_is_refused_quickly() -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((LOOPBACK, 0))
        port = s.getsockname()[1]
    with MavlinkClient(LOOPBACK, port, timeout_s=1.0) as c, pytest.raises(MavlinkError):
        c.wait_heartbeat()


def test_report_view_of_a_dataclass() -> None:
    @dataclasses.dataclass(frozen=True, slots=True)
    class R:
        state: str
        faults: tuple[str, ...]

    r = R("armed", ("estop",))
    v = report_view(r, lateness_ns=5)
    assert v == {"state": "armed", "faults": ("estop",), "lateness_ns": 5}
    assert v["faults"] is r.faults
    with pytest.raises(TypeError):
        report_view(object())


def test_mode_table_is_one_to_one_and_kinds_match_the_cycle() -> None:
    assert sorted(CUSTOM_MODES) == [0, 1, 2, 3]
    assert set(CUSTOM_MODES.values()) == set(Mode)
    for k in InboundKind:
        if k in (
            InboundKind.RECORD_START,
            InboundKind.RECORD_STOP,
            InboundKind.SIM_FAULT,
            InboundKind.SIM_INPUT,
            InboundKind.STATUS,  # read-only, answered by the daemon's I/O side
            InboundKind.PROGRAMME,  # run by the daemon's I/O side (programme_host)
        ):
            continue
        assert CommandKind(k.value).value == k.value


def test_rejects_a_type_that_ground_stations_hide() -> None:
    with pytest.raises(ValueError, match="mav_type"):
        MavlinkComponent(LOOPBACK, 0, mav_type=mavlink.MAV_TYPE_GCS)


# -- commands -------------------------------------------------------------------------------

CASES: list[tuple[int, list[float], InboundKind, float, Mode | None]] = [
    (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [1], InboundKind.ARM, 0.0, None),
    (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [0], InboundKind.DISARM, 0.0, None),
    (mavlink.MAV_CMD_DO_SET_MODE, [1, 0], InboundKind.MODE, 0.0, Mode.STANDBY),
    (mavlink.MAV_CMD_DO_SET_MODE, [1, 1], InboundKind.MODE, 0.0, Mode.TYPE0),
    (mavlink.MAV_CMD_DO_SET_MODE, [1, 2], InboundKind.MODE, 0.0, Mode.TYPE1),
    (mavlink.MAV_CMD_DO_SET_MODE, [1, 3], InboundKind.MODE, 0.0, Mode.SEALED),
    (MAV_CMD_STAND_SET_HEIGHT, [0.002], InboundKind.SET_HEIGHT, 0.002, None),
    (MAV_CMD_STAND_STEP, [-0.001], InboundKind.STEP, -0.001, None),
    (MAV_CMD_STAND_SEAL, [], InboundKind.MODE, 0.0, Mode.SEALED),
    (MAV_CMD_STAND_EXCITER, [1], InboundKind.EXCITER_REQUEST, 0.0, None),
    (MAV_CMD_STAND_EXCITER, [0], InboundKind.EXCITER_RELEASE, 0.0, None),
    (MAV_CMD_STAND_RESET, [], InboundKind.RESET, 0.0, None),
    (MAV_CMD_STAND_RECORD, [1], InboundKind.RECORD_START, 0.0, None),
    (MAV_CMD_STAND_RECORD, [0], InboundKind.RECORD_STOP, 0.0, None),
    (MAV_CMD_STAND_WEIGHT_RATE, [-2980.0], InboundKind.WEIGHT_RATE, -2980.0, None),
    (MAV_CMD_STAND_PROGRAMME, [1, 7, 10.0, 3, 0.002], InboundKind.PROGRAMME, 1.0, None),
    (MAV_CMD_STAND_PROGRAMME, [0], InboundKind.PROGRAMME, 0.0, None),
]


def test_programme_command_refuses_bad_actions_and_names(client: MavlinkClient) -> None:
    from drivers.mavlink_link import PROGRAMME_NAMES

    for params, says in (([3, 0], "p1 must be 1"), ([1, len(PROGRAMME_NAMES)], "p2 must index"),
                         ([1, 0.5], "p2 must index"), ([1, -1], "p2 must index")):  # fmt: skip
        ok, result, reason = client.command(MAV_CMD_STAND_PROGRAMME, params)
        assert not ok and result == mavlink.MAV_RESULT_DENIED and says in reason, reason


def test_commands_are_mapped_and_acked(stand: Stand, client: MavlinkClient) -> None:
    for cmd, params, kind, value, mode in CASES:
        n = len(stand.inbound)
        accepted, result, reason = client.command(cmd, params)
        assert (accepted, result, reason) == (True, mavlink.MAV_RESULT_ACCEPTED, "")
        assert len(stand.inbound) == n + 1
        i = stand.inbound[-1]
        assert (i.kind, i.mode, i.command_id) == (kind, mode, cmd)
        assert math.isclose(i.value, value, rel_tol=1e-6)  # params travel as float32
        assert (i.source_system, i.source_component) == (255, 190) and not i.signed
        c = i.to_command(seq=5)
        if kind in (InboundKind.RECORD_START, InboundKind.RECORD_STOP, InboundKind.PROGRAMME):
            assert c is None
        else:
            assert c is not None and c.kind.value == kind.value and c.mode == mode
            assert c.source == "mavlink:255/190" and c.seq == 5
    counts = stand.comp.stats()["commands"]
    assert isinstance(counts, dict) and counts[MAV_CMD_STAND_RECORD] == 2


def test_client_helpers_and_status_transitions(stand: Stand, client: MavlinkClient) -> None:
    assert client.set_mode("type0")[0]
    assert client.arm()[0]
    s = client.status()
    assert (s["state"], s["armed"], s["mode"]) == ("armed", True, "type0")
    sensors = s["sensors"]
    assert isinstance(sensors, dict) and sensors["height_control"]["enabled"] is True
    assert client.step(0.001)[0] and client.set_height(0.0)[0] and client.seal()[0]
    assert client.exciter(True)[0] and client.record(True)[0] and client.weight_rate(-10)[0]
    assert client.disarm()[0] and client.reset()[0]
    assert client.status()["state"] == "disarmed"
    with pytest.raises(MavlinkError, match="unknown mode"):
        client.set_mode("turbo")


def test_refusal_carries_the_reason(stand: Stand, client: MavlinkClient) -> None:
    stand.ready = False
    accepted, result, reason = client.arm()
    assert (accepted, result) == (False, mavlink.MAV_RESULT_DENIED)
    assert reason == "not ready: personnel zone occupied"
    assert client.status()["ready_to_arm"] is False


def test_long_reason_is_split_into_statustext_chunks() -> None:
    long = "arm refused: " + ", ".join(f"check {i} failed (±{i} mm)" for i in range(6))
    assert len(long.encode()) > 100

    def refuse(i: Inbound) -> tuple[bool, str]:
        return False, long

    with (
        Stand(_component(), refuse) as s,
        MavlinkClient(LOOPBACK, s.port, timeout_s=1.5) as c,
    ):
        accepted, _, reason = c.arm()
        assert not accepted and reason == long.replace("±", "+/-")


@pytest.mark.parametrize("n", [0, 1, 49, 50, 51, 100, 150, 199, 200, 500, 12799, 20000])
def test_statustext_chunking(n: int) -> None:
    """Nothing is cut below chunk_seq's 256 chunks (12,799 bytes); beyond, cut with '...'."""
    chunks = _chunks("x" * n)
    assert all(len(c) <= 50 for c in chunks) and len(b"".join(chunks)) == min(n, 12799)
    assert len(chunks) == 1 or len(chunks[-1]) < 50
    assert len(chunks) <= 256


def test_refusal_longer_than_200_characters_arrives_whole() -> None:
    """The old 200-byte cap dropped the end of a three-reason arm refusal (issue: the
    active-trips list was lost)."""
    long = "; ".join(f"check_{i}: needs {181.2 + i:.1f} psig, found {i:.1f} psig" for i in range(9))
    assert len(long) > 350

    def refuse(i: Inbound) -> tuple[bool, str]:
        return False, long

    with (
        Stand(_component(), refuse) as s,
        MavlinkClient(LOOPBACK, s.port, timeout_s=1.5) as c,
    ):
        accepted, _, reason = c.arm()
        assert not accepted and reason == long


def test_unknown_command_is_unsupported_at_once(stand: Stand, client: MavlinkClient) -> None:
    for cmd in (410, 511, 12345):  # MAVProxy's GET_HOME_POSITION, SET_MESSAGE_INTERVAL, junk
        accepted, result, _ = client.command(cmd, [1, 2, 3])
        assert (accepted, result) == (False, mavlink.MAV_RESULT_UNSUPPORTED)
    assert stand.inbound == []
    assert stand.comp.stats()["unsupported"] == 3


def test_link_denies_malformed_parameters(stand: Stand, client: MavlinkClient) -> None:
    accepted, result, reason = client.command(mavlink.MAV_CMD_DO_SET_MODE, [1, 7])
    assert (accepted, result) == (False, mavlink.MAV_RESULT_DENIED)
    assert "unknown custom mode 7" in reason
    accepted, _, reason = client.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [0.5])
    assert not accepted and "1 or 0" in reason
    accepted, _, reason = client.command(MAV_CMD_STAND_STEP, [math.nan])
    assert not accepted and "finite" in reason
    assert stand.inbound == []


@pytest.mark.parametrize("cmd", [31002, 31004, 400, 31003])  # SEAL, RESET, ARM, EXCITER
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_parameterless_commands_refuse_non_finite_params(
    stand: Stand, client: MavlinkClient, cmd: int, bad: float
) -> None:
    """Issue case 5: a NaN or infinity in any of the seven parameters is refused, also for the
    commands that take none."""
    params = [1.0, bad, 0.0, 0.0] if cmd in (400, 31003) else [bad]
    accepted, result, reason = client.command(cmd, params)
    assert (accepted, result) == (False, mavlink.MAV_RESULT_DENIED)
    assert "not finite" in reason
    assert stand.inbound == []


def test_target_component_zero_accepted_others_ignored(stand: Stand) -> None:
    peer = RawPeer(stand.port)
    try:
        for n, (ts, tc) in enumerate([(1, 0), (0, 0), (1, 1)], start=1):
            peer.send(peer.mav.command_long_encode(ts, tc, 400, 0, 1, 0, 0, 0, 0, 0, 0))
            ack = peer.wait("COMMAND_ACK")
            assert ack.result == mavlink.MAV_RESULT_ACCEPTED and ack.target_system == 255
            assert len(stand.inbound) == n
        peer.send(peer.mav.command_long_encode(1, 5, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        peer.send(peer.mav.command_long_encode(2, 0, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        deadline = time.monotonic() + 1
        while stand.comp.stats()["not_for_us"] != 2:
            assert time.monotonic() < deadline
            time.sleep(0.01)
        assert len(stand.inbound) == 3
    finally:
        peer.close()


def test_command_int_is_mapped_too(stand: Stand) -> None:
    peer = RawPeer(stand.port)
    try:
        peer.send(
            peer.mav.command_int_encode(1, 1, 0, MAV_CMD_STAND_STEP, 0, 0, 0.002, 0, 0, 0, 0, 0, 0)
        )
        assert peer.wait("COMMAND_ACK").result == mavlink.MAV_RESULT_ACCEPTED
        assert stand.inbound[-1].kind is InboundKind.STEP
    finally:
        peer.close()


def test_retransmission_is_not_executed_twice(stand: Stand) -> None:
    peer = RawPeer(stand.port)
    try:
        step = [0.001, 0, 0, 0, 0, 0, 0]
        peer.send(peer.mav.command_long_encode(1, 1, MAV_CMD_STAND_STEP, 0, *step))
        peer.wait("COMMAND_ACK")
        peer.send(peer.mav.command_long_encode(1, 1, MAV_CMD_STAND_STEP, 1, *step))
        assert peer.wait("COMMAND_ACK").result == mavlink.MAV_RESULT_ACCEPTED  # answer resent
        assert len(stand.inbound) == 1 and stand.comp.stats()["retransmissions"] == 1
        peer.send(peer.mav.command_long_encode(1, 1, MAV_CMD_STAND_STEP, 0, *step))  # a new one
        peer.wait("COMMAND_ACK")
        assert len(stand.inbound) == 2
    finally:
        peer.close()


def test_autopilot_version_answered(stand: Stand) -> None:
    peer = RawPeer(stand.port)
    try:
        for cmd, p1 in ((mavlink.MAV_CMD_REQUEST_MESSAGE, 148), (520, 1)):
            peer.send(peer.mav.command_long_encode(1, 1, cmd, 0, p1, 0, 0, 0, 0, 0, 0))
            av = peer.wait("AUTOPILOT_VERSION")
            assert av.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            assert av.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    finally:
        peer.close()


# -- parameters -----------------------------------------------------------------------------


def test_params_list_get_set(stand: Stand, client: MavlinkClient) -> None:
    assert client.params_list() == {"CTL_KP": 2.0, "CTL_TAU_S": 0.5, "TM_RATE_HZ": 10}
    assert client.param_get("CTL_KP") == 2.0
    assert client.param_get("TM_RATE_HZ") == 10
    ok, value, reason = client.param_set("CTL_KP", 3.25)
    assert (ok, value, reason) == (True, 3.25, "")
    assert client.param_get("CTL_KP") == 3.25
    ok, value, reason = client.param_set("TM_RATE_HZ", 20)
    assert (ok, value) == (True, 20) and isinstance(value, int)
    assert stand.call(stand.comp.params.drain_changes) == [("CTL_KP", 3.25), ("TM_RATE_HZ", 20)]
    with pytest.raises(MavlinkError, match="unknown parameter NOPE"):
        client.param_get("NOPE")
    ok, _, reason = client.param_set("NOPE", 1)
    assert not ok and reason == "unknown parameter NOPE"


def test_params_out_of_range_or_locked_keep_the_old_value() -> None:
    writable = threading.Event()
    with (
        Stand(_component(params=_params(writable.is_set))) as s,
        MavlinkClient(LOOPBACK, s.port, timeout_s=1.5) as c,
    ):
        ok, value, reason = c.param_set("CTL_KP", 3.0)
        assert (ok, value, reason) == (False, 2.0, "only while disarmed")
        writable.set()
        ok, value, reason = c.param_set("CTL_KP", 11.0)
        assert (ok, value) == (False, 2.0) and "outside [0, 10]" in reason
        ok, value, reason = c.param_set("TM_RATE_HZ", 2.5)
        assert (ok, value) == (False, 10) and "integer" in reason
        ok, value, _ = c.param_set("CTL_KP", 10.0)  # the bound itself is allowed
        assert (ok, value) == (True, 10.0)
        st_ = s.comp.stats()
        assert (st_["params_set"], st_["params_refused"]) == (1, 3)


def test_param_value_after_every_set_even_refused(stand: Stand) -> None:
    peer = RawPeer(stand.port)
    try:
        peer.send(peer.mav.param_set_encode(1, 1, b"CTL_KP", 99.0, 9))
        text = peer.wait("STATUSTEXT")
        pv = peer.wait("PARAM_VALUE")
        assert text.text.startswith("CTL_KP: 99 outside")
        assert (pv.param_id, pv.param_value, pv.param_count, pv.param_index) == (
            "CTL_KP",
            2.0,
            3,
            0,
        )
    finally:
        peer.close()


def test_empty_param_table_still_answers_the_list() -> None:
    with (
        Stand(_component(params=ParamTable())) as s,
        MavlinkClient(LOOPBACK, s.port, timeout_s=5.0) as c,
    ):
        # An empty table must answer (the client returns {} rather than re-requesting until
        # its timeout and raising); a time bound only needs to tell an answer from the 5 s
        # timeout, with room for a stalled host.
        t0 = time.monotonic()
        assert c.params_list() == {}
        assert time.monotonic() - t0 < 3.0
        assert s.call(s.comp.stats)["param_lists"] >= 1


def test_param_spec_validation() -> None:
    with pytest.raises(ValueError, match=r"1\.\.16"):
        ParamSpec("THIS_NAME_IS_TOO_LONG", 1, 0, 2)
    with pytest.raises(ValueError, match="default"):
        ParamSpec("X", 3, 0, 2)
    with pytest.raises(ValueError, match="duplicate"):
        ParamTable([ParamSpec("X", 1, 0, 2), ParamSpec("X", 1, 0, 2)])


def test_on_change_callback_can_veto() -> None:
    def veto(name: str, value: float) -> None:
        if value > 5:
            raise RuntimeError("unstable with this gain")

    t = ParamTable([ParamSpec("CTL_KP", 2.0, 0.0, 10.0)], on_change=veto)
    assert t.try_set("CTL_KP", 4.0) == (True, 4.0, "")
    ok, value, reason = t.try_set("CTL_KP", 6.0)
    assert (ok, value) == (False, 4.0) and "unstable" in reason
    assert t.get("CTL_KP") == 4.0 and t.drain_changes() == [("CTL_KP", 4.0)]


# -- signing --------------------------------------------------------------------------------


@pytest.fixture
def signed_stand() -> Iterator[Stand]:
    with Stand(_component(signing_key=KEY)) as s:
        yield s


def test_signed_commands_accepted(signed_stand: Stand) -> None:
    with MavlinkClient(LOOPBACK, signed_stand.port, signing_key=KEY, timeout_s=1.5) as c:
        assert c.arm() == (True, mavlink.MAV_RESULT_ACCEPTED, "")
        assert signed_stand.inbound[-1].signed
        assert c.param_set("CTL_KP", 4.0)[0]
    assert signed_stand.comp.stats()["refused_unsigned"] == 0


def test_unsigned_and_wrong_key_refused_and_counted(signed_stand: Stand) -> None:
    with MavlinkClient(LOOPBACK, signed_stand.port, timeout_s=1.5) as c:
        accepted, result, reason = c.arm()
        assert (accepted, result, reason) == (
            False, mavlink.MAV_RESULT_DENIED, "unsigned command refused",
        )  # fmt: skip
        ok, value, reason = c.param_set("CTL_KP", 4.0)
        assert (ok, value, reason) == (False, 2.0, "unsigned param set refused")
    with MavlinkClient(LOOPBACK, signed_stand.port, signing_key=WRONG_KEY, timeout_s=1.5) as c:
        accepted, _, reason = c.arm()
        assert not accepted and reason == "bad signature: command refused"
    assert signed_stand.inbound == []
    s = signed_stand.comp.stats()
    assert (s["refused_unsigned"], s["refused_bad_signature"]) == (2, 1)


def test_telemetry_readable_without_key_and_signed(signed_stand: Stand) -> None:
    with MavlinkClient(LOOPBACK, signed_stand.port, timeout_s=1.5) as c:
        assert c.status()["state"] == "disarmed"
        assert c.params_list()["CTL_KP"] == 2.0
        assert c.command(410)[1] == mavlink.MAV_RESULT_UNSUPPORTED  # answered, not "refused"
    peer = RawPeer(signed_stand.port)
    try:
        peer.send(peer.mav.heartbeat_encode(6, 8, 0, 0, 0))
        hb = peer.wait("HEARTBEAT")
        assert hb.get_header().incompat_flags & mavlink.MAVLINK_IFLAG_SIGNED
    finally:
        peer.close()


def test_replayed_signed_frame_refused(signed_stand: Stand) -> None:
    peer = RawPeer(signed_stand.port, key=KEY)
    try:
        frame = peer.send(peer.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        assert peer.wait("COMMAND_ACK").result == mavlink.MAV_RESULT_ACCEPTED
        peer.sock.send(frame)  # an eavesdropper replays it
        assert peer.wait("COMMAND_ACK").result == mavlink.MAV_RESULT_DENIED
        assert len(signed_stand.inbound) == 1
        assert signed_stand.comp.stats()["refused_replay"] == 1
    finally:
        peer.close()


def test_forged_future_timestamp_does_not_lock_out_the_operator(signed_stand: Stand) -> None:
    forger = RawPeer(signed_stand.port, key=WRONG_KEY, link_id=7)
    forger.mav.signing.timestamp += 10**12  # far future, same stream as the operator below
    operator = RawPeer(signed_stand.port, key=KEY, link_id=7)
    try:
        forger.send(forger.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        assert forger.wait("COMMAND_ACK").result == mavlink.MAV_RESULT_DENIED
        operator.send(operator.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        assert operator.wait("COMMAND_ACK").result == mavlink.MAV_RESULT_ACCEPTED
    finally:
        forger.close()
        operator.close()


def test_key_file_permissions_and_format(tmp_path: Path) -> None:
    hexfile = tmp_path / "key.hex"
    hexfile.write_text(KEY.hex() + "\n")
    os.chmod(hexfile, 0o644)
    with pytest.raises(SigningKeyError, match="chmod 600"):
        load_signing_key(hexfile)
    os.chmod(hexfile, 0o600)
    assert load_signing_key(hexfile) == KEY
    raw = tmp_path / "key.bin"
    raw.write_bytes(KEY)
    os.chmod(raw, 0o600)
    assert load_signing_key(raw) == KEY
    for bad in (b"short", bytes(32), b"zz" * 32):
        raw.write_bytes(bad)
        with pytest.raises(SigningKeyError):
            load_signing_key(raw)
    with pytest.raises(SigningKeyError, match="cannot read"):
        load_signing_key(tmp_path / "missing")
    with pytest.raises(SigningKeyError):
        MavlinkComponent(LOOPBACK, 0, signing_key=b"too short")


# -- malformed input ------------------------------------------------------------------------


def _frames() -> list[bytes]:
    out: list[bytes] = []
    mav = mavlink.MAVLink(None, 255, 190)

    class Sink:
        def write(self, b: bytes) -> None:
            out.append(bytes(b))

    mav.file = Sink()
    mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    mav.param_set_send(1, 1, b"CTL_KP", 3.0, 9)
    mav.param_request_list_send(1, 1)
    mav.statustext_send(4, b"hello")
    return out


FRAMES = _frames()


@st.composite
def garbage(draw: st.DrawFn) -> bytes:
    frame = draw(st.sampled_from(FRAMES))
    how = draw(st.sampled_from(["random", "truncate", "flip", "prefix", "append"]))
    if how == "random":
        return draw(st.binary(min_size=0, max_size=300))
    if how == "truncate":
        return frame[: draw(st.integers(1, len(frame) - 1))]
    if how == "flip":
        i = draw(st.integers(0, len(frame) - 1))
        return frame[:i] + bytes([frame[i] ^ draw(st.integers(1, 255))]) + frame[i + 1 :]
    if how == "prefix":
        return draw(st.binary(min_size=1, max_size=20)) + frame
    return frame + draw(st.binary(min_size=1, max_size=20))


@pytest.fixture(scope="module")
def fuzz_target() -> Iterator[tuple[MavlinkComponent, socket.socket]]:
    comp = _component()
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.connect((LOOPBACK, comp.address[1]))
    yield comp, sock
    sock.close()
    comp.close()


@settings(
    max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=garbage())
def test_malformed_datagrams_never_raise(
    fuzz_target: tuple[MavlinkComponent, socket.socket], data: bytes
) -> None:
    comp, sock = fuzz_target
    before = comp.stats()["datagrams"]
    assert isinstance(before, int)
    sock.send(data)
    _poll_until(comp, lambda: comp.stats()["datagrams"] == before + 1)


@pytest.mark.skipif(not socket.has_ipv6, reason="no IPv6")
def test_ipv6_loopback() -> None:
    try:
        comp = MavlinkComponent("::1", 0, params=_params())
    except OSError:
        pytest.skip("::1 not configured")
    with Stand(comp) as s, MavlinkClient("::1", s.port, timeout_s=1.0) as c:
        assert c.arm()[0] and c.params_list()["CTL_KP"] == 2.0


def test_malformed_counted_and_component_keeps_working() -> None:
    with _component() as comp:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.connect((LOOPBACK, comp.address[1]))
        cl = FRAMES[0]
        bad_crc = cl[:-1] + bytes([cl[-1] ^ 0xFF])
        for d in (b"", b"\x00" * 40, b"\xfd\x09", cl[:12], bad_crc, os.urandom(200)):
            sock.send(d)
        _poll_until(comp, lambda: comp.stats()["datagrams"] == 6)
        assert comp.stats()["malformed"] == 6
        sock.send(cl + b"\x01\x02")  # a good frame with trailing junk: executed, and counted
        inbound: list[Inbound] = []
        _poll_until(comp, lambda: bool(inbound), inbound)
        assert inbound[0].kind is InboundKind.ARM and comp.stats()["malformed"] == 7
        sock.close()


# -- STATUSTEXT rate limit ------------------------------------------------------------------


class FakeClock:
    def __init__(self) -> None:
        self.t = 1_000_000_000

    def __call__(self) -> int:
        return self.t


def test_statustext_burst_is_limited_and_reported() -> None:
    clock = FakeClock()
    comp = _component(clock=clock, statustext_burst=10, statustext_rate_hz=5.0)
    peer = RawPeer(comp.address[1])
    try:
        peer.send(peer.mav.heartbeat_encode(6, 8, 0, 0, 0))
        _poll_until(comp, lambda: comp.stats()["peers"] == 1)
        sent = [comp.statustext(mavlink.MAV_SEVERITY_WARNING, f"trip {i}") for i in range(100)]
        assert sent.count(True) == 10 and sent.count(False) == 90
        s = comp.stats()
        assert (s["statustext_sent"], s["statustext_suppressed"]) == (10, 90)
        clock.t += 1_000_000_000  # one second later, tokens are back
        comp.poll()
        texts: list[str] = []
        deadline = time.monotonic() + 1
        while len(texts) < 11 and time.monotonic() < deadline:
            texts += [m.text for m in peer.recv(0.2) if m.get_type() == "STATUSTEXT"]
        assert texts[:10] == [f"trip {i}" for i in range(10)]
        assert texts[10] == "90 messages suppressed"
        assert comp.stats()["statustext_pending_report"] == 0
    finally:
        peer.close()
        comp.close()


def test_heartbeat_rate_and_stale_report() -> None:
    clock = FakeClock()
    comp = _component(clock=clock, stale_after_s=2.0)
    peer = RawPeer(comp.address[1])
    try:
        peer.send(peer.mav.heartbeat_encode(6, 8, 0, 0, 0))
        _poll_until(comp, lambda: comp.stats()["peers"] == 1)
        assert peer.wait("HEARTBEAT").system_status == mavlink.MAV_STATE_BOOT  # no report yet
        peer.drain()
        comp.publish({"state": "armed", "mode": Mode.TYPE0})
        early = [m.get_type() for m in peer.recv(0.1)]
        assert "HEARTBEAT" not in early  # paced at 1 Hz, not sent per report
        clock.t += 1_000_000_000
        comp.publish({"state": "armed", "mode": Mode.TYPE0})
        hb = peer.wait("HEARTBEAT")
        assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert (hb.custom_mode, hb.system_status) == (1, mavlink.MAV_STATE_ACTIVE)
        clock.t += 3_000_000_000  # the loop stopped reporting
        comp.poll()
        assert peer.wait("HEARTBEAT").system_status == mavlink.MAV_STATE_CRITICAL
    finally:
        peer.close()
        comp.close()


def test_every_trip_marks_the_part_it_concerns_and_only_travel_is_a_fence_breach() -> None:
    """SYS_STATUS health per trip: a ground station (QGC's health list, MAVProxy's "fence
    breach" on GEOFENCE) shows the part a trip concerns, not a geofence for every interlock."""
    from airspring_rt.safety.table import NAMES

    assert set(TRIP_SUBSYSTEMS) == set(NAMES)
    assert all(v is None or v in SYS_STATUS_BITS for v in TRIP_SUBSYSTEMS.values())
    fence = {n for n, v in TRIP_SUBSYSTEMS.items() if v == "travel_fence"}
    assert fence == {"travel_limit", "exciter_window", "bleed_capacity"}
    clock = FakeClock()
    comp = _component(clock=clock)
    peer = RawPeer(comp.address[1])
    base = {"state": "armed", "mode": Mode.TYPE1, "height_m": 0.0, "pressure_gauge_pa": 1e5,
            "supply_pressure_gauge_pa": 2e6, "valve_position": 0.0, "io_errors": 0}  # fmt: skip
    try:
        comp.publish({**base, "faults": (), "trips": ()})
        clean = comp.sensor_flags()
        for name in NAMES:
            comp.publish({**base, "faults": (name,), "trips": (name,)})
            flags = comp.sensor_flags()
            sick = {n for n, (_, _, h) in flags.items() if not h and clean[n][2]}
            want = TRIP_SUBSYSTEMS[name]
            assert sick == (set() if want is None else {want}), name
            assert flags["travel_fence"][2] == (name not in fence), name
        # the bits on the wire: overpressure clears ABSOLUTE_PRESSURE's health, not GEOFENCE's
        peer.send(peer.mav.heartbeat_encode(6, 8, 0, 0, 0))
        _poll_until(comp, lambda: comp.stats()["peers"] == 1)
        clock.t += 2_000_000_000
        comp.publish({**base, "faults": ("overpressure",), "trips": ("overpressure",)})
        ss = peer.wait("SYS_STATUS")
        while ss.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE:
            ss = peer.wait("SYS_STATUS")  # the one sent before this report
        assert ss.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_GEOFENCE
        assert ss.onboard_control_sensors_present & mavlink.MAV_SYS_STATUS_GEOFENCE
        # a fault that is no row (an I/O write failure) marks height control, not the fence
        comp.publish({**base, "state": "armed", "faults": ("io.write: OSError: x",), "trips": ()})
        flags = comp.sensor_flags()
        assert not flags["height_control"][2] and flags["travel_fence"][2]
        # malformed: a lone name is one trip, a non-iterable none; the telemetry goes on
        comp.publish({**base, "faults": "travel_limit", "trips": "travel_limit"})
        assert not comp.sensor_flags()["travel_fence"][2]
        comp.publish({**base, "faults": 5, "trips": None})
        assert comp.sensor_flags()["travel_fence"][2]
    finally:
        peer.close()
        comp.close()


# -- a third-party ground station -----------------------------------------------------------


def test_pymavlink_mavutil_as_a_plain_ground_station(stand: Stand) -> None:
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(f"udpout:{LOOPBACK}:{stand.port}", source_system=255)
    try:
        conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = conn.wait_heartbeat(timeout=2)
        assert hb is not None
        conn.target_system = hb.get_srcSystem()  # FACTS: take it from the heartbeat's source
        conn.param_fetch_all()
        names: set[str] = set()
        deadline = time.monotonic() + 2
        while len(names) < 3 and time.monotonic() < deadline:
            m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
            if m is not None:
                names.add(m.param_id)
        assert names == {"CTL_KP", "CTL_TAU_S", "TM_RATE_HZ"}
        conn.arducopter_arm()
        ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=2)
        assert ack is not None and ack.command == 400 and ack.result == 0
        assert stand.state == "armed"
        conn.mav.command_long_send(1, 0, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 0, 0, 0, 0, 0, 0, 0)
        deadline = time.monotonic() + 2
        while not conn.motors_armed():
            assert time.monotonic() < deadline
            conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
    finally:
        conn.close()


def test_sim_fault_names_match_the_simulator() -> None:
    from drivers.mavlink_link import SIM_FAULT_NAMES
    from sim_plant.faults import FAULTS

    assert tuple(FAULTS) == SIM_FAULT_NAMES


def test_a_validly_signed_far_future_packet_neither_locks_out_nor_moves_our_clock(
    signed_stand: Stand,
) -> None:
    """Issue 11: one frame with the right key stamped 10 years ahead used to raise our signing
    clock, and every later command (DISARM included) was refused as a replay until restart."""
    ahead = RawPeer(signed_stand.port, key=KEY, link_id=3)
    ahead.mav.signing.timestamp += 10 * 365 * 86_400 * 100_000  # 10 years in 10 µs units
    try:
        ahead.send(ahead.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        assert ahead.wait("COMMAND_ACK").result == mavlink.MAV_RESULT_DENIED
        st = signed_stand.comp.stats()
        assert st["refused_future"] == 1 and st["refused_replay"] == 0
        hb = ahead.wait(
            "HEARTBEAT", timeout=3.0
        )  # our own signing clock still follows the wall clock
        ts = int.from_bytes(hb._msgbuf[-12:-6], "little")
        assert abs(ts / 100_000 - (time.time() - 1420070400)) < 5.0
    finally:
        ahead.close()
    with MavlinkClient(LOOPBACK, signed_stand.port, signing_key=KEY, timeout_s=1.5) as c:
        assert c.arm()[0] and c.disarm()[0]  # the operator is not locked out
    just_inside = RawPeer(signed_stand.port, key=KEY, link_id=4)
    just_inside.mav.signing.timestamp += 5 * 100_000  # 5 s ahead: within the 10 s skew
    try:
        just_inside.send(just_inside.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        assert just_inside.wait("COMMAND_ACK").result == mavlink.MAV_RESULT_ACCEPTED
    finally:
        just_inside.close()


def test_a_frame_captured_before_a_restart_is_refused_after_it(tmp_path: Path) -> None:
    state = tmp_path / "streams.json"
    with Stand(_component(signing_key=KEY, signing_state=state)) as first:
        peer = RawPeer(first.port, key=KEY)
        try:
            frame = peer.send(peer.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
            assert peer.wait("COMMAND_ACK").result == mavlink.MAV_RESULT_ACCEPTED
        finally:
            peer.close()
    assert state.stat().st_mode & 0o077 == 0  # kept private
    with Stand(_component(signing_key=KEY, signing_state=state)) as second:  # "restarted"
        eve = RawPeer(second.port)
        try:
            eve.sock.send(frame)  # well under a minute old
            assert eve.wait("COMMAND_ACK").result == mavlink.MAV_RESULT_DENIED
            assert second.comp.stats()["refused_replay"] == 1 and not second.inbound
        finally:
            eve.close()
        with MavlinkClient(LOOPBACK, second.port, signing_key=KEY, timeout_s=1.5) as c:
            assert c.arm()[0]  # a fresh frame on the same stream still gets in


def test_an_unreadable_stream_table_refuses_to_start(tmp_path: Path) -> None:
    state = tmp_path / "streams.json"
    state.write_text("{not json")
    with pytest.raises(MavlinkError, match="stream table"):
        _component(signing_key=KEY, signing_state=state)


# -- inbound protection (issue 11) ------------------------------------------------------------


def test_a_peer_beyond_a_full_table_is_refused_with_a_statustext_not_by_evicting() -> None:
    with Stand(_component(max_peers=2, idle_evict_s=60.0)) as s:
        a, b, c = RawPeer(s.port), RawPeer(s.port), RawPeer(s.port)
        try:
            for p in (a, b):
                p.send(p.mav.heartbeat_encode(6, 8, 0, 0, 0))
                p.wait("HEARTBEAT")
            c.send(c.mav.heartbeat_encode(6, 8, 0, 0, 0))
            refusal = c.wait("STATUSTEXT", timeout=2.0)
            assert refusal.text == "refused: peer table full (2 ground stations)"
            c.send(c.mav.heartbeat_encode(6, 8, 0, 0, 0))  # again: no second text within 10 s
            assert not [m for m in c.recv(0.5) if m.get_type() == "STATUSTEXT"]
            for p in (a, b):  # the two already in keep their telemetry
                assert p.wait("NAMED_VALUE_FLOAT", timeout=2.0)
            st = s.comp.stats()
            assert st["peers_refused"] == 2 and st["peers_forgotten"] == 0
            c.send(c.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
            assert not [m for m in c.recv(0.5) if m.get_type() == "COMMAND_ACK"]
            assert not s.inbound  # a refused peer's command goes nowhere
        finally:
            for p in (a, b, c):
                p.close()


def test_a_peer_silent_for_the_idle_limit_makes_room() -> None:
    """One-shot clients (each airspringctl call is a new port) must not fill the table."""
    # The component's clock is a fake stepped by the test: the idle limit is then exact, not
    # a race between the test's sleeps and the polling thread on a loaded host.
    clock = FakeClock()
    ms = 1_000_000
    with Stand(_component(max_peers=2, idle_evict_s=0.3, clock=clock)) as s:
        old, live, new = RawPeer(s.port), RawPeer(s.port), RawPeer(s.port)

        def until(key: str, n: int) -> None:
            deadline = time.monotonic() + 5.0
            while s.call(s.comp.stats)[key] < n:
                assert time.monotonic() < deadline, (key, n, s.call(s.comp.stats))
                time.sleep(0.01)

        try:
            old.send(old.mav.heartbeat_encode(6, 8, 0, 0, 0))
            until("peers", 1)
            clock.t += 150 * ms
            live.send(live.mav.heartbeat_encode(6, 8, 0, 0, 0))
            until("peers", 2)
            clock.t += 100 * ms  # old silent 250 ms: not yet idle, the table is full
            new.send(new.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
            until("peers_refused", 1)
            assert s.call(s.comp.stats)["peers_forgotten"] == 0
            clock.t += 100 * ms
            n = s.call(s.comp.stats)["datagrams"]
            live.send(live.mav.heartbeat_encode(6, 8, 0, 0, 0))  # live keeps talking
            until("datagrams", n + 1)
            clock.t += 100 * ms  # old silent 450 ms, live 100 ms: old goes
            new.send(new.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
            assert new.wait("COMMAND_ACK", timeout=5.0).result == mavlink.MAV_RESULT_ACCEPTED
            st = s.call(s.comp.stats)
            assert st["peers_forgotten"] == 1 and st["peers_refused"] == 1, st
            assert st["peers"] == 2, st
        finally:
            for p in (old, live, new):
                p.close()


def test_a_flooding_peer_is_rate_limited_before_parsing_and_others_are_answered() -> None:
    with Stand(_component(peer_rate_hz=50.0, peer_burst=20)) as s:
        flood, op = RawPeer(s.port), RawPeer(s.port)
        try:
            frame = flood.send(flood.mav.param_request_list_encode(1, 1))
            t0 = time.monotonic()
            for _ in range(2000):
                flood.sock.send(frame)
            time.sleep(0.3)
            op.send(op.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
            assert op.wait("COMMAND_ACK", timeout=2.0).result == mavlink.MAV_RESULT_ACCEPTED
            st = s.comp.stats()
            allowed = 20 + 50 * (time.monotonic() - t0) + 2  # the burst plus the rate
            assert st["param_lists"] <= allowed, st  # however many the kernel let through
            assert st["rate_limited"] >= st["datagrams"] - allowed - 2 > 0, st
        finally:
            flood.close()
            op.close()
    with Stand(_component()) as s2:
        big = RawPeer(s2.port)
        try:
            big.sock.send(b"\xfd" * 3000)
            deadline = time.monotonic() + 5.0
            while s2.comp.stats()["oversized"] < 1:
                assert time.monotonic() < deadline, s2.comp.stats()
                time.sleep(0.02)
            assert s2.comp.stats()["oversized"] == 1
        finally:
            big.close()


def test_status_request_is_answered_whole_and_unsigned() -> None:
    """STAND_STATUS (read-only) reaches the daemon even unsigned when signing is on, and a
    reply of several kB arrives whole through chunked STATUSTEXT, to the asker only."""
    import json as _json

    from drivers.mavlink_link import MAV_CMD_STAND_STATUS, STATUS_PREFIX

    big = {"checks": [f"check_{i}: needs {i:.1f} psig; p={i / 3:.4f}" for i in range(120)]}
    text = STATUS_PREFIX + _json.dumps(big)
    assert 4000 < len(text) < 12_000
    comp = MavlinkComponent("127.0.0.1", 0, signing_key=bytes(range(32)))
    try:
        port = comp.address[1]
        with MavlinkClient(LOOPBACK, port, timeout_s=3.0) as c:  # unsigned client
            got: dict[str, object] = {}

            def serve() -> None:
                deadline = time.monotonic() + 3.0
                while time.monotonic() < deadline and not got:
                    for inb in comp.poll():
                        if inb.kind is InboundKind.STATUS:
                            assert inb.command_id == MAV_CMD_STAND_STATUS
                            comp.reply_text(inb, text)
                            got["ok"] = True
                    comp.publish({"state": "disarmed"})
                    time.sleep(0.005)

            th = threading.Thread(target=serve)
            th.start()
            c.target_system, c.target_component = 1, 1
            reply = c.status_report()
            th.join()
        assert _json.loads(reply) == big
        assert all(t != reply for _, t in c.texts)  # not mistaken for an event text
    finally:
        comp.close()
