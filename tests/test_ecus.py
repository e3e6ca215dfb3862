"""The simulated CAN nodes (sim_plant.ecus) against a small test-side controller.

The "controller" here is a :class:`TxSequencer` and a :class:`RxChecker` on a second python-can
``virtual`` bus object on the same channel: it sees exactly what the real driver would. Every
test but the real-time smoke test runs in lockstep virtual time, in the runner's order
(transmit, controller, receive, advance), so it is deterministic.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from airspring_rt.app.config_loader import load_config
from airspring_rt.config import StandConfig
from drivers.can_codec import FrameCodec, FrameError, RxChecker, TxSequencer
from sim_plant import process
from sim_plant.ecus import NodeState, SimulatedEcus
from sim_plant.stand import SimulatedStand

ROOT = Path(__file__).resolve().parents[1]
PERIOD_NS = 4_000_000
MS = 1_000_000
IN_M = 0.0254
COUNT_V = 100.0 / 65536

_channels = itertools.count()


@cache
def _cfg() -> StandConfig:
    return load_config(ROOT / "config" / "sim.yaml")


@cache
def _codec() -> FrameCodec:
    return FrameCodec.from_dbc(ROOT / "config" / "airspring.dbc")


def _channel() -> str:
    return f"test-ecus-{os.getpid()}-{next(_channels)}"


@dataclass
class Frames:
    """What the test controller received in one period: decoded good frames and errors."""

    good: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    errors: Counter[str] = field(default_factory=Counter)
    ids: list[int] = field(default_factory=list)

    def one(self, name: str) -> dict[str, Any]:
        frames = self.good.get(name, [])
        assert len(frames) == 1, f"{name}: {len(frames)} frames"
        return frames[0]

    def count(self, name: str) -> int:
        return len(self.good.get(name, []))


class Rig:
    """Stand + ECUs on one virtual bus object, the test controller on another."""

    def __init__(self, *, seed: int = 1) -> None:
        self.codec = _codec()
        self.stand = SimulatedStand(_cfg())
        ch = self.channel = _channel()
        self.ecu_bus = can.Bus(interface="virtual", channel=ch, ignore_config=True)
        self.ctrl_bus = can.Bus(interface="virtual", channel=ch, ignore_config=True)
        self.ecus = SimulatedEcus(
            self.stand, self.ecu_bus, self.codec, period_ns=PERIOD_NS, seed=seed
        )
        self.tx = TxSequencer(self.codec)
        self.rx = RxChecker(self.codec)
        self.k = 0
        # The command the test controller sends each period (None: send nothing).
        self.valve_cmd: tuple[float, int] | None = (0.0, 0)
        # (bleed, exciter, beacon[, supply isolation open]); the isolation defaults to closed
        self.io_cmd: tuple[int, ...] | None = (0, 0, 0)
        self.heartbeat = True

    @property
    def t_ns(self) -> int:
        return self.k * PERIOD_NS

    def close(self) -> None:
        self.ecu_bus.shutdown()
        self.ctrl_bus.shutdown()

    def send(self, name: str, values: dict[str, float]) -> None:
        data = self.tx.encode(name, values)
        self.send_raw(self.codec.frame_id(name), data)

    def send_raw(self, frame_id: int, data: bytes, *, extended: bool = False) -> None:
        self.ctrl_bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=extended))

    def read(self) -> Frames:
        out = Frames()
        while (msg := self.ctrl_bus.recv(timeout=0)) is not None:
            out.ids.append(msg.arbitration_id)
            error, values = self.rx.decode_checked(msg.arbitration_id, msg.data, msg.is_extended_id)
            if error is not None:
                out.errors[error.value] += 1
            if values is not None:
                out.good.setdefault(self.codec.name_of(msg.arbitration_id), []).append(values)
        return out

    def controller(self) -> None:
        if self.valve_cmd is not None:
            opening, enable = self.valve_cmd
            self.send("Valve_Command", {"ValveOpeningCmd": opening, "ValveEnable": enable})
        if self.io_cmd is not None:
            bleed, exciter, beacon, *rest = self.io_cmd
            self.send(
                "IO_Command",
                {"BleedSolenoidEnergise": bleed, "ExciterEnable": exciter, "WarningBeacon": beacon,
                 "SupplyIsolationOpen": rest[0] if rest else 0},
            )  # fmt: skip
        if self.heartbeat and self.k % 25 == 0:
            self.send("CTRL_Heartbeat", {"CtrlState": 0, "CtrlMode": 0})

    def period(self) -> Frames:
        """One lockstep period: transmit, controller (read then write), receive, advance."""
        self.ecus.transmit(self.t_ns)
        frames = self.read()
        self.controller()
        self.ecus.receive(self.t_ns)
        self.stand.advance(PERIOD_NS / 1e9)
        self.k += 1
        return frames

    def run(self, n: int) -> list[Frames]:
        return [self.period() for _ in range(n)]


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig()
    yield r
    r.close()


def _valve_applied(stand: SimulatedStand) -> float:
    """The valve command the plant integrates with (after the stand applied its faults)."""
    return float(stand.truth()["valve_command"])


# ------------------------------------------------------------------------------ (1) ADC


def test_adc_frames_every_period_carry_the_stands_values(rig: Rig) -> None:
    rig.valve_cmd = (0.3, 1)
    p = rig.stand.params
    for _ in range(60):
        rig.ecus.transmit(rig.t_ns)
        v, p_spring, p_supply = rig.stand.sensed()
        frames = rig.read()
        assert not frames.errors
        m = frames.one("ADC_Measurement")
        volts = m["PotCounts"] * COUNT_V
        assert abs(volts - v) <= 0.5 * COUNT_V + 1e-9
        h_can = p.design_height_m + (volts - 50.0) / p.pot_gain_v_per_m
        h_stand = p.design_height_m + (v - 50.0) / p.pot_gain_v_per_m
        assert abs(h_can - h_stand) <= 0.00015 * IN_M  # one count
        assert abs(m["SpringPressureGauge"] - p_spring) <= 16.0 + 1e-6  # half of 32 Pa
        assert abs(m["SupplyPressureGauge"] - p_supply) <= 500.0 + 1e-6  # half of 1 kPa
        assert m["PotWireFault"] == m["PotAtRail"] == m["PotSupplyFault"] == 0
        assert m["SpringPressureFault"] == m["SupplyPressureFault"] == m["AdcFault"] == 0
        if rig.k % 25 == 0:
            hb = frames.one("ADC_Heartbeat")
            assert hb["PotSupplyVoltage"] == pytest.approx(100.0, abs=0.002)
            assert hb["NodeState"] == NodeState.OPERATIONAL
        else:
            assert frames.count("ADC_Heartbeat") == 0
        rig.controller()
        rig.ecus.receive(rig.t_ns)
        rig.stand.advance(PERIOD_NS / 1e9)
        rig.k += 1
    assert rig.ecus.adc.counters.sent == 60 + 3


def test_adc_flags_sensor_faults_and_pot_supply(rig: Rig) -> None:
    rig.run(2)
    rig.stand.faults.set("height_sensor_open")
    rig.stand.faults.set("pressure_sensor_open")
    rig.ecus.pot_supply_v = 102.0
    rig.run(24)  # the next heartbeat is due at k = 25
    m = rig.period().one("ADC_Measurement")
    assert m["PotCounts"] == 0
    assert m["PotWireFault"] == 1 and m["PotAtRail"] == 1 and m["PotSupplyFault"] == 1
    assert m["SpringPressureFault"] == 1 and m["SpringPressureGauge"] == 0
    frames = rig.period()
    assert frames.count("ADC_Heartbeat") == 0
    rig.stand.faults.clear("height_sensor_open")
    rig.stand.faults.clear("pressure_sensor_open")
    rig.ecus.pot_supply_v = 100.5  # inside ±1 %
    rig.run(22)
    frames = rig.period()  # k = 50: heartbeat
    m = frames.one("ADC_Measurement")
    assert m["PotWireFault"] == m["PotAtRail"] == m["PotSupplyFault"] == 0
    assert frames.one("ADC_Heartbeat")["PotSupplyVoltage"] == pytest.approx(100.5, abs=0.002)


# ------------------------------------------------------------------------------ (2) valve


def test_valve_command_is_applied_and_feedback_returns_the_position(rig: Rig) -> None:
    rig.valve_cmd = (0.37, 1)
    rig.period()
    assert _valve_applied(rig.stand) == pytest.approx(0.37, abs=2**-15)
    frames = rig.run(60)[-1]
    fb = frames.one("Valve_Feedback")
    # Feedback of period k is the stem position after the advance of period k-1.
    assert fb["WatchdogTrip"] == 0 and fb["FaultStuck"] == 0 and fb["FaultNoSupply"] == 0
    assert fb["ValvePosition"] == pytest.approx(0.37, abs=0.005)
    rig.ecus.transmit(rig.t_ns)
    fb = rig.read().one("Valve_Feedback")
    assert abs(fb["ValvePosition"] - rig.stand.state.valve_position) <= 2**-16
    rig.valve_cmd = (0.8, 0)  # ValveEnable = 0: drive closed whatever the opening
    rig.run(1)
    assert _valve_applied(rig.stand) == 0.0
    assert not rig.ecus.valve.tripped


def test_valve_stuck_is_flagged_when_the_stem_does_not_follow(rig: Rig) -> None:
    rig.valve_cmd = (0.2, 1)
    rig.run(50)
    rig.stand.faults.set("valve_stuck")
    rig.valve_cmd = (0.6, 1)
    flags = [f.one("Valve_Feedback")["FaultStuck"] for f in rig.run(80)]
    first = flags.index(1)
    assert 200 / 4 <= first <= 200 / 4 + 3  # stuck_time 200 ms after the error appeared
    assert all(flags[first:])
    rig.stand.faults.clear("valve_stuck")
    flags = [f.one("Valve_Feedback")["FaultStuck"] for f in rig.run(50)]
    assert flags[-1] == 0
    assert not any(f.one("Valve_Feedback")["FaultStuck"] for f in rig.run(5))


# ------------------------------------------------------------------------------ (3) valve watchdog


def test_valve_watchdog_trips_on_missing_command_and_latches(rig: Rig) -> None:
    rig.valve_cmd = (0.4, 1)
    rig.run(10)
    t_last = rig.t_ns - PERIOD_NS  # the last good command was received at receive(t_last)
    rig.valve_cmd = None
    trip_t = None
    for _ in range(10):
        t = rig.t_ns
        rig.period()
        if rig.ecus.valve.tripped:
            trip_t = t
            break
        assert _valve_applied(rig.stand) == pytest.approx(0.4, abs=2**-15)
    assert trip_t is not None
    assert t_last + 20 * MS <= trip_t <= t_last + 20 * MS + PERIOD_NS
    assert _valve_applied(rig.stand) == 0.0
    assert rig.ecus.valve.counters.watchdog_trips == 1
    frames = rig.period()
    assert frames.one("Valve_Feedback")["WatchdogTrip"] == 1

    # Latched: good commands with ValveEnable = 1 do not open it.
    rig.valve_cmd = (0.4, 1)
    for f in rig.run(30):
        assert f.one("Valve_Feedback")["WatchdogTrip"] == 1
        assert _valve_applied(rig.stand) == 0.0
        if f.count("Valve_Heartbeat"):
            assert f.one("Valve_Heartbeat")["NodeState"] == NodeState.SAFE_STATE
    # A good command with ValveEnable = 0 clears it; then it follows again.
    rig.valve_cmd = (0.4, 0)
    rig.run(1)
    assert not rig.ecus.valve.tripped
    rig.valve_cmd = (0.4, 1)
    rig.run(1)
    assert _valve_applied(rig.stand) == pytest.approx(0.4, abs=2**-15)
    f = rig.period()
    assert f.one("Valve_Feedback")["WatchdogTrip"] == 0
    assert rig.ecus.valve.counters.watchdog_trips == 1


def test_valve_watchdog_trips_on_missing_controller_heartbeat(rig: Rig) -> None:
    rig.valve_cmd = (0.4, 1)
    rig.run(26)  # heartbeats at k = 0 and 25
    t_last = 25 * PERIOD_NS
    rig.heartbeat = False
    while not rig.ecus.valve.tripped:
        t = rig.t_ns
        rig.period()
        assert t <= t_last + 300 * MS
    assert t == t_last + 300 * MS
    assert _valve_applied(rig.stand) == 0.0
    # An enable = 0 command while the heartbeat is still missing does not clear the latch.
    rig.valve_cmd = (0.0, 0)
    rig.run(5)
    assert rig.ecus.valve.tripped
    rig.heartbeat = True
    while rig.k % 25:
        rig.period()
    rig.run(1)
    assert not rig.ecus.valve.tripped


# ------------------------------------------------------------------------------ (4) IO watchdog


def _io_outputs(stand: SimulatedStand) -> tuple[bool, bool]:
    truth = stand.truth()
    return bool(truth["bleed_open"]), bool(stand.exciter_enabled)


def test_io_watchdog_trips_on_missing_controller_heartbeat_and_latches(rig: Rig) -> None:
    rig.io_cmd = (1, 1, 0)  # bleed closed, exciter on
    rig.run(26)
    assert _io_outputs(rig.stand) == (False, True)
    assert rig.period().one("IO_Status")["BleedClosedFb"] == 1
    rig.heartbeat = False
    t_last = 25 * PERIOD_NS
    while not rig.ecus.io.tripped:
        t = rig.t_ns
        rig.period()
    assert t == t_last + 300 * MS
    assert _io_outputs(rig.stand) == (True, False)  # bleed open, exciter off
    assert rig.ecus.beacon_on
    status = rig.period().one("IO_Status")
    assert status["WatchdogTrip"] == 1
    assert status["BleedClosedFb"] == 0 and status["ExciterEnabledFb"] == 0
    # Latched: heartbeat back and energising commands change nothing.
    rig.heartbeat = True
    for f in rig.run(30):
        assert _io_outputs(rig.stand) == (True, False)
        if f.count("IO_Heartbeat"):
            assert f.one("IO_Heartbeat")["NodeState"] == NodeState.SAFE_STATE
    rig.io_cmd = (0, 1, 1)  # exciter still requested: not all off
    rig.run(3)
    assert rig.ecus.io.tripped
    rig.io_cmd = (0, 0, 1)
    rig.run(1)
    assert not rig.ecus.io.tripped
    rig.io_cmd = (1, 1, 0)
    rig.run(2)
    assert _io_outputs(rig.stand) == (False, True)
    assert rig.period().one("IO_Status")["WatchdogTrip"] == 0


def test_io_watchdog_trips_on_missing_io_command(rig: Rig) -> None:
    rig.io_cmd = (1, 0, 0)
    rig.run(10)
    t_last = rig.t_ns - PERIOD_NS
    rig.io_cmd = None
    while not rig.ecus.io.tripped:
        t = rig.t_ns
        rig.period()
        assert t <= t_last + 20 * MS + PERIOD_NS
    assert t_last + 20 * MS <= t
    assert _io_outputs(rig.stand) == (True, False)
    assert rig.ecus.io.counters.watchdog_trips == 1
    assert not rig.ecus.valve.tripped  # the valve node still gets its commands


def test_nodes_trip_at_start_up_when_the_controller_never_speaks(rig: Rig) -> None:
    rig.valve_cmd = rig.io_cmd = None
    rig.heartbeat = False
    frames = rig.run(7)
    assert frames[0].one("Valve_Heartbeat")["NodeState"] == NodeState.BOOT
    assert rig.ecus.valve.tripped and rig.ecus.io.tripped
    assert _valve_applied(rig.stand) == 0.0


def test_io_inputs_and_relief_are_reported(rig: Rig) -> None:
    rig.ecus.estop_ok = False
    rig.ecus.zone_clear = False
    s = rig.period().one("IO_Status")
    assert s["EstopChainOk"] == 0 and s["PersonnelZoneClear"] == 0 and s["ReliefValveOpen"] == 0
    rig.ecus.estop_ok = rig.ecus.zone_clear = True
    s = rig.period().one("IO_Status")
    assert s["EstopChainOk"] == 1 and s["PersonnelZoneClear"] == 1


# ------------------------------------------------------------------------------ (5) silent nodes


NODE_FRAMES = {
    "adc": ("ADC_Measurement", "ADC_Heartbeat"),
    "valve": ("Valve_Feedback", "Valve_Heartbeat"),
    "io": ("IO_Status", "IO_Heartbeat"),
}


@pytest.mark.parametrize("node", ["adc", "valve", "io"])
def test_node_silent_fault_stops_its_frames(rig: Rig, node: str) -> None:
    rig.valve_cmd = (0.3, 1)
    rig.io_cmd = (1, 0, 0)
    rig.run(5)
    rig.stand.faults.set(f"{node}_node_silent")
    silent = set(NODE_FRAMES[node])
    for frames in rig.run(60):
        names = {rig.codec.name_of(i) for i in frames.ids}
        assert not names & silent
        others = {n for k, v in NODE_FRAMES.items() if k != node for n in v[:1]}
        assert others <= names
    if node == "valve":
        assert _valve_applied(rig.stand) == 0.0  # outputs dead, commands not processed
        assert rig.ecus.valve_opening_cmd == 0.0
    if node == "io":
        assert _io_outputs(rig.stand) == (True, False)
        assert rig.ecus.io.counters.watchdog_trips == 0  # a dead node does not run a watchdog
    rig.stand.faults.clear(f"{node}_node_silent")
    rig.rx.reset()  # the controller forgot the node's counters on its timeout
    frames = rig.period()
    first = NODE_FRAMES[node][0]
    assert frames.count(first) == 1
    assert rig.ecus.counters()[node]["reboots"] == 1
    if node == "valve":
        rig.run(1)
        assert _valve_applied(rig.stand) == pytest.approx(0.3, abs=2**-15)  # boot: follows


# ------------------------------------------------------------------------------ (6) corruption


def _corrupted_run(seed: int) -> tuple[int, int, Counter[str]]:
    r = Rig(seed=seed)
    try:
        r.valve_cmd = (0.3, 1)
        r.stand.faults.set("frame_corruption", 0.5)
        total = 0
        errors: Counter[str] = Counter()
        for frames in r.run(400):
            total += len(frames.ids)
            errors.update(frames.errors)
        return total, r.ecus.counters()["adc"]["corrupted"], errors
    finally:
        r.close()


def test_frame_corruption_half_the_frames_fail_the_crc() -> None:
    total, adc_corrupted, errors = _corrupted_run(seed=7)
    assert total == 3 * 400 + 3 * 16
    bad = errors[FrameError.BAD_CHECKSUM.value]
    assert 0.4 * total <= bad <= 0.6 * total
    assert set(errors) <= {FrameError.BAD_CHECKSUM.value, FrameError.ALIVE_SKIP.value}
    assert 0 < adc_corrupted < 400 + 16
    # Deterministic: the same seed gives the same run, another seed another one.
    assert _corrupted_run(seed=7) == (total, adc_corrupted, errors)
    assert _corrupted_run(seed=8)[2] != errors


# ------------------------------------------------------------------------------ (7) bad frames


def test_bad_frames_to_the_ecus_are_counted_and_ignored(rig: Rig) -> None:
    rig.valve_cmd = (0.3, 1)
    rig.run(3)
    codec = rig.codec
    vid = codec.frame_id("Valve_Command")
    good = rig.tx.encode("Valve_Command", {"ValveOpeningCmd": 0.9, "ValveEnable": 1})
    rig.ecus.transmit(rig.t_ns)
    rig.read()
    rig.send_raw(vid, good[:3])  # wrong DLC
    rig.send_raw(vid, good[:3] + bytes([good[3] ^ 0x01]))  # bad CRC
    rig.send_raw(0x7FF, b"\x00")  # not in the map
    rig.send_raw(vid, good, extended=True)  # right number, wrong format
    rig.send_raw(codec.frame_id("ADC_Measurement"), bytes(8))  # someone else's frame
    out_of_range = codec.encode(
        "Valve_Command", {"ValveOpeningCmd": 0.5, "ValveEnable": 1, "AliveCounter": 0}
    )
    raw = bytearray(out_of_range)
    raw[0:2] = (40000).to_bytes(2, "little")  # opening raw > 32768
    raw[3] = codec.checksum(vid, bytes(raw))
    rig.send_raw(vid, bytes(raw))
    rig.ctrl_bus.send(can.Message(arbitration_id=vid, is_remote_frame=True, dlc=4))
    rig.ecus.receive(rig.t_ns)
    assert rig.ecus.valve_opening_cmd == pytest.approx(0.3, abs=2**-15)  # none of them used
    c = rig.ecus.counters()
    assert c["valve"]["rejected"] == {"wrong_dlc": 1, "bad_checksum": 1, "out_of_range": 1}
    assert c["unknown_id"] == 2 and c["ignored"] == 1 and c["dropped"] == 1
    # A repeated frame (same counter) is not used and does not refresh the watchdog.
    rig.send_raw(vid, good)
    rig.send_raw(vid, good)
    rig.ecus.receive(rig.t_ns)
    assert rig.ecus.valve.counters.rejected["alive_repeat"] == 1
    assert rig.ecus.valve_opening_cmd == pytest.approx(0.9, abs=2**-15)
    # RxErrorCount in the next heartbeat
    rig.valve_cmd = None
    while rig.k % 25:
        rig.period()
    hb = rig.period().one("Valve_Heartbeat")
    assert hb["RxErrorCount"] == rig.ecus.valve.counters.rx_errors & 0xFF >= 4


_ACCEPTED = (0x020, 0x030, 0x100)


@st.composite
def _frames(draw: st.DrawFn) -> tuple[int, bytes, bool]:
    kind = draw(st.sampled_from(["accepted", "map", "any", "extended"]))
    if kind == "accepted":
        fid = draw(st.sampled_from(_ACCEPTED))
    elif kind == "map":
        fid = draw(st.sampled_from([m.frame_id for m in _codec().messages]))
    elif kind == "any":
        fid = draw(st.integers(0, 0x7FF))
    else:
        fid = draw(st.integers(0, 0x1FFFFFFF))
    data = draw(st.binary(min_size=0, max_size=8))
    return fid, data, kind == "extended"


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    frames=st.lists(_frames(), min_size=1, max_size=30),
    repeats=st.lists(
        st.sampled_from(["Valve_Command", "IO_Command", "CTRL_Heartbeat"]), max_size=5
    ),
)
def test_fuzzed_frames_never_raise_and_are_all_counted(
    frames: list[tuple[int, bytes, bool]], repeats: list[str]
) -> None:
    r = Rig()
    try:
        r.run(2)
        before = r.ecus.counters()
        for fid, data, ext in frames:
            r.send_raw(fid, data, extended=ext)
        for name in repeats:  # a good frame and its duplicate
            frame = TxSequencer(r.codec).encode(name, _zero_values(r.codec, name))
            r.send_raw(r.codec.frame_id(name), frame)
            r.send_raw(r.codec.frame_id(name), frame)
        r.ecus.receive(r.t_ns)
        r.run(3)  # and the nodes carry on
        after = r.ecus.counters()
        per_node = {"valve": 0, "io": 0}
        other = 0
        for fid, _, ext in frames:
            if ext or fid not in _ACCEPTED:
                other += 1
            else:
                for node in (("valve",) if fid == 0x030 else ("io",) if fid == 0x020 else
                             ("valve", "io")):  # fmt: skip
                    per_node[node] += 1
        for name in repeats:
            for node in {"Valve_Command": ("valve",), "IO_Command": ("io",)}.get(
                name, ("valve", "io")
            ):
                per_node[node] += 2
        for node, n in per_node.items():
            b, a = before[node], after[node]
            handled = (a["received"] - b["received"]) + (a["rx_errors"] - b["rx_errors"])
            skips = a["rejected"].get("alive_skip", 0) - b["rejected"].get("alive_skip", 0)
            # the 3 periods after add 3 commands (+ no heartbeat) per node
            assert handled - skips == n + 3
        assert (after["unknown_id"] + after["ignored"]) - (
            before["unknown_id"] + before["ignored"]
        ) == other
    finally:
        r.close()


def _zero_values(codec: FrameCodec, name: str) -> dict[str, float]:
    return {s: 0 for s in codec.message(name).signal_names if s not in ("AliveCounter", "Crc8")}


# ------------------------------------------------------------------------------ (8) real time


def test_realtime_smoke() -> None:
    codec = _codec()
    stand = SimulatedStand(_cfg())
    ch = _channel()
    ecu_bus = can.Bus(interface="virtual", channel=ch, ignore_config=True)
    ctrl_bus = can.Bus(interface="virtual", channel=ch, ignore_config=True)
    ecus = SimulatedEcus(stand, ecu_bus, codec, period_ns=PERIOD_NS)
    stop = threading.Event()
    thread = threading.Thread(target=ecus.run_realtime, args=(stop,), daemon=True)
    adc_id = codec.frame_id("ADC_Measurement")
    rx = RxChecker(codec)
    n_adc = 0
    try:
        # until 30 ADC frames (~0.12 s at 250 Hz), not for a fixed time: a slow host may
        # deliver fewer in any given window
        deadline = time.monotonic() + 5.0
        thread.start()
        stall_s, t_prev = 0.0, time.monotonic()  # this loop's longest turn: a host stall
        while n_adc < 30 and time.monotonic() < deadline:
            t = time.monotonic()
            stall_s, t_prev = max(stall_s, t - t_prev), t
            msg = ctrl_bus.recv(timeout=0.01)
            if msg is not None and msg.arbitration_id == adc_id:
                error, values = rx.decode_checked(msg.arbitration_id, msg.data)
                assert values is not None, error
                n_adc += 1
        t_stop = time.monotonic()
        stop.set()
        thread.join(timeout=5.0)
        join_s = time.monotonic() - t_stop
        assert not thread.is_alive()
    finally:
        stop.set()
        ecu_bus.shutdown()
        ctrl_bus.shutdown()
    assert n_adc >= 30
    rt = ecus.realtime
    assert rt.periods >= 30
    # the absolute grid, exactly, whatever the host did: every period either ran or was
    # counted skipped (the last iteration's deadline was reached; the next lies within one
    # period of its end)
    grid = rt.periods + rt.skipped_periods
    assert (grid - 1) * PERIOD_NS <= rt.elapsed_ns, (grid, rt.elapsed_ns)
    assert (grid + 1) * PERIOD_NS / 1e9 > stand.t_s, (grid, stand.t_s)
    # the stand advanced by the measured dt: its time is the loop's, less the stretch after the
    # last iteration (its work and sleep: at most a period and the longest dt seen, plus a
    # stall this thread saw and the time until the thread saw the stop)
    gap_s = rt.elapsed_ns / 1e9 - stand.t_s
    bound_s = (PERIOD_NS + rt.max_dt_ns) / 1e9 + stall_s + join_s
    assert -1e-9 <= gap_s <= bound_s, (gap_s, bound_s, rt.as_dict())
    # no controller: both command nodes tripped after 20 ms and stayed safe
    assert ecus.valve.tripped and ecus.io.tripped


# ------------------------------------------------------------------------------ (9) process


def test_process_main_runs_and_writes_counters(tmp_path: Path) -> None:
    status = tmp_path / "status.json"
    ch = _channel()
    listener = can.Bus(interface="virtual", channel=ch, ignore_config=True)
    try:
        rc = process.main(
            ["--interface", "virtual", "--channel", ch, "--duration", "0.5",
             "--status-file", str(status), "--log-level", "WARNING"]
        )  # fmt: skip
        assert rc == 0
        seen = 0
        while listener.recv(timeout=0) is not None:
            seen += 1
    finally:
        listener.shutdown()
    data = json.loads(status.read_text())
    c = data["counters"]
    assert c["adc"]["sent"] >= 50 and c["valve"]["sent"] >= 50 and c["io"]["sent"] >= 50
    assert seen == c["adc"]["sent"] + c["valve"]["sent"] + c["io"]["sent"]
    assert data["interface"] == "virtual" and data["channel"] == ch
    assert 0.45 <= data["wall_s"] <= 10.0  # a 0.5 s run; the upper bound: it did end


def test_process_exits_0_on_sigterm(tmp_path: Path) -> None:
    status = tmp_path / "status.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim_plant.process", "--interface", "virtual",
         "--channel", _channel(), "--status-file", str(status)],
        cwd=ROOT, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert proc.stderr is not None
        deadline = time.monotonic() + 20
        for line in proc.stderr:
            if "simulating" in line or time.monotonic() > deadline:
                break
        time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    c = json.loads(status.read_text())["counters"]
    assert c["adc"]["sent"] > 0


# ------------------------------------------------------------------------------ (10) isolation


def _set_spring_pressure(stand: SimulatedStand, gauge_pa: float) -> None:
    stand.state = dataclasses.replace(
        stand.state, pressure_abs_pa=gauge_pa + stand.params.atmospheric_pressure_abs_pa
    )


def test_isolation_valve_follows_the_command_and_reports_the_plant(rig: Rig) -> None:
    rig.io_cmd = (1, 0, 0, 1)  # bleed closed, isolation open
    rig.run(3)
    assert rig.stand.inputs.supply_isolation_open and rig.ecus.isolation_open_cmd
    assert rig.period().one("IO_Status")["SupplyIsolationOpenFb"] == 1
    rig.io_cmd = (1, 0, 0, 0)
    rig.run(1)
    assert not rig.stand.truth()["supply_isolation_open"]  # the plant takes it next step
    assert rig.period().one("IO_Status")["SupplyIsolationOpenFb"] == 0
    assert not rig.stand.inputs.supply_isolation_open


def test_closed_isolation_valve_stops_the_supply_flow(rig: Rig) -> None:
    """With the valve wide open and the bleed sealed, the spring fills only while the
    isolation valve is open."""
    rig.valve_cmd = (1.0, 1)
    rig.io_cmd = (1, 0, 0, 0)
    rig.run(30)
    m0 = rig.stand.state.air_mass_kg
    rig.run(50)
    assert rig.stand.state.air_mass_kg == pytest.approx(m0, rel=1e-6)
    rig.io_cmd = (1, 0, 0, 1)
    rig.run(50)
    assert rig.stand.state.air_mass_kg > m0 * 1.001


def test_io_watchdog_closes_the_isolation_valve_and_an_all_off_command_clears(rig: Rig) -> None:
    rig.io_cmd = (1, 0, 0, 1)
    rig.run(5)
    assert rig.stand.inputs.supply_isolation_open
    rig.io_cmd = None
    while not rig.ecus.io.tripped:
        rig.period()
    rig.run(1)
    assert not rig.stand.inputs.supply_isolation_open and not rig.ecus.isolation_open_cmd
    rig.io_cmd = (0, 0, 1, 1)  # isolation still asked open: not all off, stays latched
    for f in rig.run(5):
        assert f.one("IO_Status")["SupplyIsolationOpenFb"] == 0
    assert rig.ecus.io.tripped
    rig.io_cmd = (0, 0, 1, 0)
    rig.run(1)
    assert not rig.ecus.io.tripped
    rig.io_cmd = (1, 0, 0, 1)
    rig.run(2)
    assert rig.stand.inputs.supply_isolation_open


def test_silent_io_node_closes_the_isolation_valve(rig: Rig) -> None:
    rig.io_cmd = (1, 0, 0, 1)
    rig.run(5)
    rig.stand.faults.set("io_node_silent")
    rig.run(2)
    assert not rig.stand.inputs.supply_isolation_open


# ------------------------------------------------------------------------------ (11) switch


def test_pressure_switch_reads_above_the_personnel_pressure_with_hysteresis(rig: Rig) -> None:
    setpoint = _cfg().limits.personnel_pressure_gauge_pa
    psi = 6894.757293168

    def switch_at(gauge_pa: float) -> int:
        _set_spring_pressure(rig.stand, gauge_pa)
        rig.ecus.transmit(rig.t_ns)
        value = int(rig.read().one("IO_Status")["SpringPressureSwitchHigh"])
        rig.controller()
        rig.ecus.receive(rig.t_ns)
        rig.k += 1
        return value

    # the sweep goes up through the band and back down (no plant step: pressure as set)
    readings = [
        (p, switch_at(setpoint + p * psi))
        for p in (-5.0, -0.6, -0.4, 0.0, 0.1, 0.0, -0.3, -0.49, -0.51, -0.3, 0.0, 0.05)
    ]
    assert readings == [
        (-5.0, 0), (-0.6, 0), (-0.4, 0), (0.0, 0), (0.1, 1), (0.0, 1), (-0.3, 1),
        (-0.49, 1), (-0.51, 0), (-0.3, 0), (0.0, 0), (0.05, 1),
    ]  # fmt: skip
    # stuck low: reads below whatever the pressure
    rig.stand.faults.set("pressure_switch_stuck_low")
    assert switch_at(setpoint + 50 * psi) == 0
    rig.stand.faults.clear("pressure_switch_stuck_low")
    assert switch_at(setpoint + 50 * psi) == 1


def test_pressure_switch_starts_from_the_initial_pressure() -> None:
    cfg = _cfg()
    assert SimulatedStand(cfg).pressure_switch_high()  # at height: ~75 psig
    on_stops = SimulatedStand(cfg, start="on_stops")
    p = on_stops.state.pressure_abs_pa - on_stops.params.atmospheric_pressure_abs_pa
    assert p < cfg.limits.personnel_pressure_gauge_pa
    assert not on_stops.pressure_switch_high()


# ------------------------------------------------------------------------------ (12) new faults


def _counts(frames: list[Frames]) -> list[int]:
    return [int(f.one("ADC_Measurement")["PotCounts"]) for f in frames]


def _flags(f: Frames) -> tuple[int, ...]:
    m = f.one("ADC_Measurement")
    return tuple(int(m[k]) for k in ("AdcFault", "PotWireFault", "PotAtRail", "PotSupplyFault",
                                     "SpringPressureFault", "SupplyPressureFault"))  # fmt: skip


def test_pressure_sensor_stuck_reads_the_value_plus_noise_without_a_flag(rig: Rig) -> None:
    psi = 6894.757293168
    rig.run(3)
    rig.stand.faults.set("pressure_sensor_stuck", 35 * psi)
    frames = rig.run(200)
    readings = [f.one("ADC_Measurement")["SpringPressureGauge"] for f in frames]
    noise = rig.stand.params.spring_sensor_noise_rms_pa
    mean = sum(readings) / len(readings)
    sd = (sum((r - mean) ** 2 for r in readings) / len(readings)) ** 0.5
    assert mean == pytest.approx(35 * psi, abs=4 * noise / 200**0.5 + 16)
    assert 0.7 * noise <= sd <= 1.3 * noise + 16  # the configured noise (and 32 Pa steps)
    assert all(_flags(f) == (0,) * 6 for f in frames)
    true_p = rig.stand.state.pressure_abs_pa - rig.stand.params.atmospheric_pressure_abs_pa
    assert abs(true_p - 35 * psi) > 20 * psi  # the plant is far from what the sensor says
    # a transducer isolation valve left shut: 0 psig (never below: no flag either)
    rig.stand.faults.set("pressure_sensor_stuck", 0.0)
    frames = rig.run(50)
    assert all(f.one("ADC_Measurement")["SpringPressureGauge"] <= 3 * noise for f in frames)
    assert all(_flags(f) == (0,) * 6 for f in frames)
    rig.stand.faults.clear("pressure_sensor_stuck")
    p = rig.run(2)[-1].one("ADC_Measurement")["SpringPressureGauge"]
    true_p = rig.stand.state.pressure_abs_pa - rig.stand.params.atmospheric_pressure_abs_pa
    assert p == pytest.approx(true_p, abs=0.1 * psi)


def test_height_sensor_stuck_holds_its_onset_value_with_noise(rig: Rig) -> None:
    rig.valve_cmd = (0.0, 1)  # the spring vents: the true height falls
    rig.run(3)
    rig.ecus.transmit(rig.t_ns)
    onset = rig.read().one("ADC_Measurement")["PotCounts"]
    rig.controller()
    rig.ecus.receive(rig.t_ns)
    rig.k += 1  # no advance: the onset value is this period's reading
    h0 = rig.stand.state.height_m
    rig.stand.faults.set("height_sensor_stuck")
    frames = rig.run(150)
    counts = _counts(frames)
    assert rig.stand.state.height_m < h0 - 0.02 * IN_M  # the vehicle moved, the reading did not
    noise_counts = rig.stand.params.pot_noise_rms_v / COUNT_V
    mean = sum(counts) / len(counts)
    assert mean == pytest.approx(onset, abs=4 * noise_counts / 150**0.5 + 1)
    assert len(set(counts)) > 3  # noisy, not frozen
    sd = (sum((c - mean) ** 2 for c in counts) / len(counts)) ** 0.5
    assert 0.7 * noise_counts <= sd <= 1.3 * noise_counts + 0.5
    assert all(_flags(f) == (0,) * 6 for f in frames)
    # frozen, by contrast, repeats one exact value
    rig.stand.faults.clear("height_sensor_stuck")
    rig.stand.faults.set("height_sensor_frozen")
    assert len(set(_counts(rig.run(20)))) == 1


def _pot_counts_of_truth(stand: SimulatedStand) -> float:
    p = stand.params
    volts = p.pot_voltage_at_design_height_v + p.pot_gain_v_per_m * (
        stand.state.height_m - p.design_height_m
    )
    return volts / COUNT_V


def _offsets(rig: Rig, n: int) -> list[float]:
    """Reading minus truth, in counts, for n periods (truth of the step the reading averaged)."""
    out = []
    for _ in range(n):
        truth = _pot_counts_of_truth(rig.stand)
        out.append(rig.period().one("ADC_Measurement")["PotCounts"] - truth)
    return out


def test_height_sensor_drift_grows_at_its_rate_from_the_onset(rig: Rig) -> None:
    rig.valve_cmd = (_balancing(rig.stand), 1)
    rig.run(5)
    rate = 0.2 * IN_M  # per second
    rig.stand.faults.set("height_sensor_drift", rate)
    offsets = _offsets(rig, 250)  # 1 s
    gain_counts = rig.stand.params.pot_gain_v_per_m / COUNT_V
    noise = 4 * rig.stand.params.pot_noise_rms_v / COUNT_V + 1
    for k in (0, 50, 125, 249):
        assert offsets[k] == pytest.approx(rate * k * PERIOD_NS * 1e-9 * gain_counts, abs=noise)
    assert all(_flags(f) == (0,) * 6 for f in rig.run(3))
    rig.stand.faults.clear("height_sensor_drift")
    assert abs(_offsets(rig, 3)[-1]) <= noise


def test_height_sensor_jump_is_a_constant_offset(rig: Rig) -> None:
    rig.valve_cmd = (_balancing(rig.stand), 1)
    rig.run(5)
    jump = -0.1 * IN_M
    rig.stand.faults.set("height_sensor_jump", jump)
    offsets = _offsets(rig, 100)
    expected = jump * rig.stand.params.pot_gain_v_per_m / COUNT_V
    noise = 4 * rig.stand.params.pot_noise_rms_v / COUNT_V + 1
    assert all(o == pytest.approx(expected, abs=noise) for o in offsets)
    assert all(_flags(f) == (0,) * 6 for f in rig.run(3))


def test_a_drift_to_the_rail_is_flagged_by_the_adc_node(rig: Rig) -> None:
    rig.run(3)
    rig.stand.faults.set("height_sensor_jump", -10 * IN_M)  # beyond the electrical stroke
    m = rig.run(2)[-1].one("ADC_Measurement")
    assert m["PotCounts"] == 0 and m["PotAtRail"] == 1 and m["PotWireFault"] == 0


def _balancing(stand: SimulatedStand) -> float:
    from sim_plant.model import balancing_valve_opening

    return balancing_valve_opening(stand.params, stand.state.pressure_abs_pa)


def test_supply_valve_stuck_open_goes_there_at_the_actuator_rate_and_is_flagged(rig: Rig) -> None:
    rig.valve_cmd = (0.0, 1)
    rig.run(20)
    assert rig.stand.state.valve_position == pytest.approx(0.0, abs=1e-3)
    rig.stand.faults.set("supply_valve_stuck_open", 0.6)
    positions = []
    flags = []
    for _ in range(120):
        f = rig.period()
        positions.append(rig.stand.state.valve_position)
        flags.append(f.one("Valve_Feedback")["FaultStuck"])
    rate = rig.stand.params.valve_actuator_rate_limit_per_s * PERIOD_NS * 1e-9
    steps = [b - a for a, b in zip([0.0, *positions], positions, strict=False)]
    assert max(steps) <= rate + 1e-9  # never faster than the actuator
    assert positions[-1] == pytest.approx(0.6, abs=0.01)  # and it stays whatever commanded
    assert rig.ecus.valve_opening_cmd == 0.0
    first = flags.index(1)
    # the node's own rule: not while the stem is travelling; stuck_time (200 ms = 50 periods)
    # after it stopped moving by a tenth of the tolerance (it is within 1 % of 0.6 after ~30)
    near = next(k for k, x in enumerate(positions) if abs(x - 0.6) < 0.006)
    assert 200 / 4 < near + 200 / 4 <= first <= near + 200 / 4 + 10
    assert all(flags[first:])
    rig.valve_cmd = (0.6, 1)  # commanding where it is stuck: no error, no flag
    assert rig.run(3)[-1].one("Valve_Feedback")["FaultStuck"] == 0


def test_bleed_stuck_closed_stays_sealed_and_its_feedback_tells_the_truth(rig: Rig) -> None:
    rig.io_cmd = (0, 0, 0)  # bleed open
    rig.run(3)
    assert rig.stand.inputs.bleed_open
    rig.stand.faults.set("bleed_stuck_closed")
    for f in rig.run(10)[1:]:
        assert f.one("IO_Status")["BleedClosedFb"] == 1
        assert not rig.stand.inputs.bleed_open
    rig.stand.faults.set("io_node_silent")  # a dead node cannot open a stuck bleed either
    rig.run(2)
    assert not rig.stand.inputs.bleed_open
    rig.stand.faults.clear("io_node_silent")
    rig.stand.faults.clear("bleed_stuck_closed")
    rig.run(3)
    assert rig.stand.inputs.bleed_open


def test_isolation_stuck_open_stays_open_and_reads_open(rig: Rig) -> None:
    rig.run(3)
    assert not rig.stand.inputs.supply_isolation_open
    rig.stand.faults.set("isolation_stuck_open")
    for f in rig.run(10)[1:]:
        assert f.one("IO_Status")["SupplyIsolationOpenFb"] == 1
    assert rig.stand.inputs.supply_isolation_open and not rig.ecus.isolation_open_cmd
    rig.stand.faults.clear("isolation_stuck_open")
    rig.run(2)
    assert not rig.stand.inputs.supply_isolation_open


# ------------------------------------------------------------------------------ (13) 2nd sender


def test_a_second_sender_of_valve_commands_raises_rx_error_count(rig: Rig) -> None:
    """Two senders of Valve_Command interleave two alive counters: the node counts the breaks
    (CAN cannot tell it who sent what) and its heartbeat says so. After a reboot the node's
    RxErrorCount starts from 0 again."""
    rogue_bus = can.Bus(interface="virtual", channel=rig.channel, ignore_config=True)
    rogue = TxSequencer(rig.codec)
    try:
        rig.valve_cmd = (0.2, 1)
        rig.run(30)
        base = rig.ecus.valve.counters.rx_errors
        assert base == 0
        counts = []
        for _ in range(60):
            data = rogue.encode("Valve_Command", {"ValveOpeningCmd": 0.9, "ValveEnable": 1})
            rogue_bus.send(can.Message(arbitration_id=0x030, data=data, is_extended_id=False))
            f = rig.period()
            if f.count("Valve_Heartbeat"):
                counts.append(f.one("Valve_Heartbeat")["RxErrorCount"])
        rejected = rig.ecus.valve.counters.rejected
        assert rejected.get("alive_skip", 0) + rejected.get("alive_repeat", 0) >= 60
        assert counts == sorted(counts) and counts[-1] > counts[0] > 0
        assert rig.ecus.io.counters.rx_errors == 0  # the I/O node does not take Valve_Command
        rig.stand.faults.set("valve_node_silent")
        rig.run(5)
        rig.stand.faults.clear("valve_node_silent")
        hb = [f.one("Valve_Heartbeat") for f in rig.run(30) if f.count("Valve_Heartbeat")]
        assert hb and hb[0]["NodeState"] == NodeState.BOOT and hb[0]["RxErrorCount"] == 0
    finally:
        rogue_bus.shutdown()
