"""drivers.can_io: the CAN I/O port against fake nodes on a real python-can virtual bus.

The node side is built from the project codec (TxSequencer/RxChecker), not from the driver, so
the tests check the driver against the frame map of docs/CAN.md. Time is controller time:
``now_ns`` is passed in, the loop period is the DBC's 4 ms.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from airspring_rt.config import StandConfig
from airspring_rt.io import (
    VALVE_FAULT_NO_SUPPLY,
    VALVE_FAULT_OVERTEMP,
    VALVE_FAULT_STUCK,
    VALVE_FAULT_WATCHDOG,
    IoPort,
    Measurements,
    Outputs,
)
from airspring_rt.physics import height_from_voltage_m
from drivers.can_codec import FrameCodec, FrameError, RxChecker, TxSequencer
from drivers.can_io import (
    AGE_NEVER_NS,
    DEFAULT_MAX_FRAMES_PER_READ,
    ECHO_MEMORY,
    RECV_FAILURE_STREAK,
    BusFaults,
    CanIo,
    CanIoError,
    FaultableBus,
    open_bus,
)
from drivers.inprocess_bus import InProcessBus

ROOT = Path(__file__).resolve().parents[1]
MS = 1_000_000
PERIOD = 4 * MS
_channels = itertools.count()

OPERATIONAL, SAFE_STATE, FAULT, BOOT = 1, 2, 3, 0


def unique_channel(tag: str) -> str:
    return f"test-can-io-{tag}-{next(_channels)}"


@pytest.fixture(scope="module")
def codec() -> FrameCodec:
    return FrameCodec.from_dbc(ROOT / "config" / "airspring.dbc")


class Nodes:
    """The ADC, valve and I/O nodes, as a test fake: one bus, one sequencer, one checker."""

    def __init__(self, codec: FrameCodec, channel: str) -> None:
        self.codec = codec
        self.bus = can.Bus(interface="virtual", channel=channel, ignore_config=True)
        self.tx = TxSequencer(codec)
        self.rx = RxChecker(codec)

    def frame(self, name: str, values: dict[str, float]) -> bytes:
        return self.tx.encode(name, values)

    def send_raw(self, frame_id: int, data: bytes, **kw: Any) -> None:
        self.bus.send(can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, **kw))

    def send(self, name: str, values: dict[str, float]) -> bytes:
        data = self.frame(name, values)
        self.send_raw(self.codec.frame_id(name), data)
        return data

    def adc(self, counts: int = 32768, spring_pa: float = 600_000.0, supply_pa: float = 1e6,
            **flags: int) -> bytes:  # fmt: skip
        values: dict[str, float] = {
            "PotCounts": counts,
            "SpringPressureGauge": spring_pa,
            "SupplyPressureGauge": supply_pa,
            "AdcFault": 0,
            "PotWireFault": 0,
            "PotAtRail": 0,
            "PotSupplyFault": 0,
            "SpringPressureFault": 0,
            "SupplyPressureFault": 0,
        }
        values.update(flags)
        return self.send("ADC_Measurement", values)

    def valve_fb(self, position: float = 0.25, **flags: int) -> bytes:
        values: dict[str, float] = {
            "ValvePosition": position,
            "FaultStuck": 0,
            "FaultNoSupply": 0,
            "FaultOvertemp": 0,
            "WatchdogTrip": 0,
        }
        values.update(flags)
        return self.send("Valve_Feedback", values)

    def io_status(self, **flags: int) -> bytes:
        values: dict[str, float] = {
            "EstopChainOk": 1,
            "PersonnelZoneClear": 1,
            "ReliefValveOpen": 0,
            "BleedClosedFb": 1,
            "ExciterEnabledFb": 0,
            "WatchdogTrip": 0,
            "SupplyIsolationOpenFb": 0,
            "SpringPressureSwitchHigh": 0,
        }
        values.update(flags)
        return self.send("IO_Status", values)

    def cyclic(self, **adc: Any) -> None:
        self.io_status()
        self.adc(**adc)
        self.valve_fb()

    def heartbeats(self, adc: int = OPERATIONAL, valve: int = OPERATIONAL,
                   io: int = OPERATIONAL, valve_rx: int = 0, io_rx: int = 0) -> None:  # fmt: skip
        self.send("ADC_Heartbeat", {"NodeState": adc, "PotSupplyVoltage": 100.004})
        self.send("Valve_Heartbeat", {"NodeState": valve, "RxErrorCount": valve_rx})
        self.send("IO_Heartbeat", {"NodeState": io, "RxErrorCount": io_rx})

    def received(self) -> list[tuple[str, FrameError | None, dict[str, float] | None]]:
        out: list[tuple[str, FrameError | None, dict[str, float] | None]] = []
        while (msg := self.bus.recv(0.0)) is not None:
            error, values = self.rx.decode_checked(msg.arbitration_id, msg.data)
            out.append((self.codec.name_of(msg.arbitration_id), error, values))
        return out


@dataclasses.dataclass
class Rig:
    nodes: Nodes
    io: CanIo
    channel: str

    def step(self, t_ns: int, *, adc: bool = True, hb: bool = True, **adc_kw: Any) -> Measurements:
        """One loop period as the lockstep runner does it: nodes send, then read and write.
        Heartbeats go out on the 100 ms grid."""
        if hb and t_ns % (100 * MS) == 0:
            self.nodes.heartbeats()
        self.nodes.io_status()
        if adc:
            self.nodes.adc(**adc_kw)
        self.nodes.valve_fb()
        m = self.io.read(t_ns)
        self.io.write(Outputs.safe(), t_ns)
        return m


@contextmanager
def make_rig(codec: FrameCodec, cfg: StandConfig, tag: str, **kw: Any) -> Iterator[Rig]:
    channel = unique_channel(tag)
    nodes = Nodes(codec, channel)
    bus = open_bus(cfg.can, channel=channel)
    io = CanIo(bus, codec, cfg, **kw)
    try:
        yield Rig(nodes, io, channel)
    finally:
        io.close()
        nodes.bus.shutdown()


@pytest.fixture
def rig(codec: FrameCodec, sim_cfg: StandConfig, request: pytest.FixtureRequest) -> Iterator[Rig]:
    with make_rig(codec, sim_cfg, request.node.name) as r:
        yield r


def check_accounting(stats: dict[str, int]) -> None:
    rejected = sum(
        stats[k]
        for k in (
            "error_frames",
            "remote_frames",
            "fd_frames",
            "unknown_id",
            "wrong_dlc",
            "bad_checksum",
            "out_of_range",
            "alive_repeat",
        )
    )
    own = stats["own_id_frames"] + stats["foreign_frames"]
    assert stats["frames_rx"] == stats["frames_good"] + own + rejected
    assert stats["io_errors"] == rejected
    breaks = stats["alive_skip"] + stats["alive_repeat"]
    assert stats["alive_anomalies"] + stats["alive_explained"] == breaks


# --------------------------------------------------------------------------- set-up


def test_open_bus_is_a_virtual_bus_ignoring_config(sim_cfg: StandConfig) -> None:
    assert sim_cfg.can.interface == "virtual"
    bus = open_bus(sim_cfg.can, channel=unique_channel("open"))
    try:
        assert type(bus).__name__ == "VirtualBus"
    finally:
        bus.shutdown()


def test_adc_bits_must_match_the_dbc(codec: FrameCodec, sim_cfg: StandConfig) -> None:
    pot = dataclasses.replace(sim_cfg.sensors.potentiometer, adc_bits=12)
    cfg = dataclasses.replace(
        sim_cfg, sensors=dataclasses.replace(sim_cfg.sensors, potentiometer=pot)
    )
    bus = open_bus(cfg.can, channel=unique_channel("bits"))
    try:
        with pytest.raises(CanIoError, match="adc_bits"):
            CanIo(bus, codec, cfg)
    finally:
        bus.shutdown()


# --------------------------------------------------------------------------- round trip


def test_before_any_frame_everything_is_invalid_and_fail_safe(rig: Rig) -> None:
    m = rig.io.read(0)
    assert m.height_age_ns == m.valve_age_ns == m.io_age_ns == AGE_NEVER_NS
    assert not (m.height_valid or m.pressure_valid or m.supply_pressure_valid)
    assert not (m.adc_node_ok or m.valve_node_ok or m.io_node_ok or m.nodes_ok)
    assert not m.estop_ok and not m.zone_clear and m.relief_open
    assert m.pressure_switch_high  # the switch reads "above" until the I/O node says otherwise
    assert not m.supply_isolation_open and not m.bleed_closed and not m.exciter_on
    assert m.valve_faults == 0
    assert m.bus_ok
    assert m.io_errors == m.foreign_frames == m.alive_anomalies == m.node_rx_errors == 0
    assert all(math.isfinite(x) for x in (m.height_v, m.pot_supply_v, m.valve_position))


def test_node_frames_become_measurements(rig: Rig, sim_cfg: StandConfig) -> None:
    pot = sim_cfg.sensors.potentiometer
    volts_per_count = pot.adc_full_scale_v / 2**pot.adc_bits
    target_v = 51.234567
    counts = round(target_v / volts_per_count)
    rig.nodes.heartbeats()
    rig.nodes.io_status()
    rig.nodes.adc(counts=counts, spring_pa=612_345.0, supply_pa=1_234_567.0)
    rig.nodes.valve_fb(position=0.3)
    m = rig.io.read(10 * MS)

    assert abs(m.height_v - target_v) <= volts_per_count
    height = height_from_voltage_m(sim_cfg, m.height_v)
    expected = height_from_voltage_m(sim_cfg, target_v)
    assert abs(height - expected) <= volts_per_count / pot.gain_v_per_m  # one ADC count
    assert abs(m.spring_pressure_gauge_pa - 612_345.0) <= 32 / 2
    assert abs(m.supply_pressure_gauge_pa - 1_234_567.0) <= 1000 / 2
    assert abs(m.valve_position - 0.3) <= 2**-16
    assert abs(m.pot_supply_v - 100.004) <= 0.001
    assert m.estop_ok and m.zone_clear and not m.relief_open and m.bleed_closed
    assert not m.exciter_on and not m.supply_isolation_open and not m.pressure_switch_high
    assert m.height_valid and m.pressure_valid and m.supply_pressure_valid
    assert m.adc_node_ok and m.valve_node_ok and m.io_node_ok and m.nodes_ok and m.bus_ok
    assert m.valve_faults == 0
    assert m.foreign_frames == m.alive_anomalies == m.node_rx_errors == 0
    assert m.height_age_ns == m.pressure_age_ns == m.valve_age_ns == m.io_age_ns == 0
    assert m.t_ns == 10 * MS and m.io_errors == 0

    later = rig.io.read(18 * MS)  # ages count in controller time from the read that got it
    assert later.height_age_ns == later.valve_age_ns == later.io_age_ns == 8 * MS
    assert later.height_v == m.height_v
    s = rig.io.stats()
    assert s["frames_rx"] == s["frames_good"] == 6
    check_accounting(s)


def test_write_sends_framed_commands(rig: Rig) -> None:
    outs = [
        Outputs(valve_opening=0.5, valve_enable=True, bleed_energised=True, beacon=True),
        Outputs(valve_opening=0.25, exciter_enable=True, supply_isolation_open=True),
        Outputs.safe(),
    ]
    got = []
    for k, out in enumerate(outs):
        rig.io.write(out, k * PERIOD)
        got.append(rig.nodes.received())
    # every frame passes the node's CRC and counter checks
    for frames in got:
        assert all(error is None and values is not None for _, error, values in frames)
    names = [[name for name, _, _ in frames] for frames in got]
    assert names[0] == ["Valve_Command", "IO_Command", "CTRL_Heartbeat"]
    assert names[1] == names[2] == ["Valve_Command", "IO_Command"]
    cmds = [dict((n, v) for n, _, v in frames) for frames in got]
    vc = [c["Valve_Command"] for c in cmds]
    ic = [c["IO_Command"] for c in cmds]
    assert vc[0] is not None and ic[0] is not None
    assert vc[0]["ValveOpeningCmd"] == 0.5 and vc[0]["ValveEnable"] == 1
    assert ic[0]["BleedSolenoidEnergise"] == 1 and ic[0]["WarningBeacon"] == 1
    assert ic[0]["ExciterEnable"] == 0 and ic[0]["SupplyIsolationOpen"] == 0
    assert [v["AliveCounter"] for v in vc if v] == [0, 1, 2]
    assert [v["AliveCounter"] for v in ic if v] == [0, 1, 2]
    assert ic[1] is not None and ic[1]["ExciterEnable"] == 1
    assert ic[1]["SupplyIsolationOpen"] == 1 and ic[1]["BleedSolenoidEnergise"] == 0
    assert ic[2] is not None and not any(ic[2][k] for k in _IO_OUTPUT_SIGNALS)  # all off
    assert vc[2] is not None and vc[2]["ValveEnable"] == 0 and vc[2]["ValveOpeningCmd"] == 0
    hb = cmds[0]["CTRL_Heartbeat"]
    assert hb is not None and hb["CtrlState"] == 0 and hb["CtrlMode"] == 0  # disarmed, standby
    s = rig.io.stats()
    assert s["frames_tx"] == 7 and s["send_failures"] == 0


_IO_OUTPUT_SIGNALS = (
    "BleedSolenoidEnergise", "ExciterEnable", "WarningBeacon", "SupplyIsolationOpen",
)  # fmt: skip


def test_valve_command_is_clamped(rig: Rig) -> None:
    for k, x in enumerate((math.nan, 1.7, -0.2, math.inf)):
        rig.io.write(Outputs(valve_opening=x, valve_enable=True), k * PERIOD)
    got = [v for n, e, v in rig.nodes.received() if n == "Valve_Command"]
    assert [v["ValveOpeningCmd"] for v in got if v] == [0.0, 1.0, 0.0, 1.0]
    assert rig.io.stats()["encode_failures"] == 0


def test_heartbeat_every_100_ms_of_controller_time(rig: Rig) -> None:
    times = []
    for k in range(250):  # one second at 4 ms
        t = k * PERIOD
        rig.io.write(Outputs.safe(), t)
        if any(n == "CTRL_Heartbeat" for n, _, _ in rig.nodes.received()):
            times.append(t)
    assert times == [k * 100 * MS for k in range(10)]
    # a late call sends one heartbeat and stays on the grid
    rig.io.write(Outputs.safe(), 1_357 * MS)
    rig.io.write(Outputs.safe(), 1_396 * MS)
    rig.io.write(Outputs.safe(), 1_400 * MS)
    hbs = [(e, v) for n, e, v in rig.nodes.received() if n == "CTRL_Heartbeat"]
    assert [e for e, _ in hbs] == [None, None]
    assert [v["AliveCounter"] for _, v in hbs if v] == [10, 11]


def test_set_status_goes_into_the_heartbeat(rig: Rig) -> None:
    rig.io.set_status("armed", "type1")
    rig.io.write(Outputs.safe(), 0)
    hb = [v for n, _, v in rig.nodes.received() if n == "CTRL_Heartbeat"]
    assert hb and hb[0] is not None and hb[0]["CtrlState"] == 1 and hb[0]["CtrlMode"] == 2
    with pytest.raises(CanIoError, match="CtrlState"):
        rig.io.set_status("running", "type1")
    with pytest.raises(CanIoError, match="CtrlMode"):
        rig.io.set_status("fault", "type2")


# --------------------------------------------------------------------------- staleness


def test_adc_timeout_invalidates_height_within_one_period(rig: Rig) -> None:
    for k in range(30):
        m = rig.step(k * PERIOD)
    assert m.height_valid and m.adc_node_ok
    last_good = 29 * PERIOD
    v = m.height_v
    seen = []
    for k in range(30, 40):
        t = k * PERIOD
        m = rig.step(t, adc=False)
        seen.append((t - last_good, m.height_valid, m.adc_node_ok, m.pressure_valid))
        assert m.height_v == v  # stale data keep their last values
        assert m.valve_node_ok and m.io_node_ok
    for age, height_valid, adc_ok, p_valid in seen:
        fresh = age < 20 * MS  # DBC RxTimeoutMs of ADC_Measurement
        assert height_valid == adc_ok == p_valid == fresh, age
    assert rig.io.read(40 * PERIOD).height_age_ns == 44 * MS


def test_heartbeat_loss_loses_the_node_after_300_ms(rig: Rig) -> None:
    first_flag_down = None
    for k in range(200):
        t = k * PERIOD
        m = rig.step(t, hb=t == 0)  # heartbeats only at t = 0
        assert m.height_valid  # the cyclic data stay good
        if first_flag_down is None and not m.adc_node_ok:
            first_flag_down = t
            assert not (m.valve_node_ok or m.io_node_ok or m.nodes_ok)
    assert first_flag_down == 300 * MS


@pytest.mark.parametrize(
    ("states", "flags"),
    [
        ({"adc": FAULT}, (False, True, True)),
        ({"valve": SAFE_STATE}, (True, False, True)),
        ({"io": BOOT}, (True, True, False)),
    ],
)
def test_node_state_other_than_operational_is_not_ok(
    rig: Rig, states: dict[str, int], flags: tuple[bool, bool, bool]
) -> None:
    rig.nodes.heartbeats(**states)
    rig.nodes.cyclic()
    m = rig.io.read(0)
    assert (m.adc_node_ok, m.valve_node_ok, m.io_node_ok) == flags
    assert not m.nodes_ok


def test_watchdog_trips_and_sensor_faults(rig: Rig) -> None:
    rig.nodes.heartbeats()
    rig.nodes.io_status(WatchdogTrip=1, BleedClosedFb=0)
    rig.nodes.adc(PotWireFault=1)
    rig.nodes.valve_fb(WatchdogTrip=1)
    m = rig.io.read(0)
    assert not m.io_node_ok and not m.bleed_closed
    assert m.valve_faults == VALVE_FAULT_WATCHDOG and m.valve_node_ok
    assert not m.height_valid and m.pressure_valid and m.supply_pressure_valid
    rig.nodes.io_status()
    rig.nodes.adc(AdcFault=1)
    rig.nodes.valve_fb(FaultStuck=1)
    m = rig.io.read(PERIOD)
    assert m.io_node_ok and m.valve_faults == VALVE_FAULT_STUCK
    assert not (m.height_valid or m.pressure_valid or m.supply_pressure_valid)
    for flag in ("PotAtRail", "PotSupplyFault"):
        rig.nodes.adc(**{flag: 1})
        assert not rig.io.read(2 * PERIOD).height_valid
    rig.nodes.adc(SupplyPressureFault=1)
    m = rig.io.read(3 * PERIOD)
    assert m.height_valid and m.pressure_valid and not m.supply_pressure_valid


# --------------------------------------------------------------------------- bad frames


def _with_crc(codec: FrameCodec, frame_id: int, data: bytearray) -> bytes:
    data[-1] = codec.checksum(frame_id, bytes(data))
    return bytes(data)


def test_each_bad_frame_is_counted_and_does_not_refresh(rig: Rig, codec: FrameCodec) -> None:
    nodes, io = rig.nodes, rig.io
    adc_id = codec.frame_id("ADC_Measurement")
    hb_id = codec.frame_id("ADC_Heartbeat")
    nodes.heartbeats()
    good = nodes.adc(counts=1000)
    m = io.read(0)
    assert m.height_valid and io.stats()["frames_good"] == 4

    # bad frames of ADC_Measurement, arriving later: none may refresh its age or values
    nodes.send_raw(adc_id, good)  # ALIVE_REPEAT
    nodes.send_raw(adc_id, good[:-1])  # WRONG_DLC
    nodes.send_raw(adc_id, good + b"\x00")  # WRONG_DLC
    corrupt = bytearray(nodes.frame("ADC_Measurement", _adc_values(2000)))
    corrupt[0] ^= 0x01
    nodes.send_raw(adc_id, bytes(corrupt))  # BAD_CHECKSUM
    nodes.send_raw(0x7AB, good)  # UNKNOWN_ID
    nodes.bus.send(
        can.Message(arbitration_id=adc_id, data=good, is_extended_id=True)
    )  # UNKNOWN_ID (extended format)
    nodes.bus.send(can.Message(arbitration_id=adc_id, is_remote_frame=True, dlc=8))
    nodes.bus.send(can.Message(arbitration_id=0x40, is_error_frame=True))
    nodes.bus.send(can.Message(arbitration_id=adc_id, data=good, is_fd=True))
    # ADC_Heartbeat with NodeState raw 5 (range 0..3) and a correct CRC: OUT_OF_RANGE
    hb = bytearray(nodes.frame("ADC_Heartbeat", {"NodeState": 1, "PotSupplyVoltage": 100.0}))
    hb[0] = (hb[0] & 0xF0) | 5
    nodes.send_raw(hb_id, _with_crc(codec, hb_id, hb))
    # a controller frame ID on the bus, which this driver did not send (and virtual does not
    # echo): foreign
    nodes.send_raw(codec.frame_id("Valve_Command"), b"\x00\x00\x00\x00")

    m = io.read(8 * MS)
    s = io.stats()
    assert m.height_age_ns == 8 * MS
    assert m.height_v == pytest.approx(1000 * 100 / 65536)
    assert s["alive_repeat"] == 1
    assert s["wrong_dlc"] == 2
    assert s["bad_checksum"] == 1
    assert s["unknown_id"] == 2
    assert s["remote_frames"] == 1
    assert s["error_frames"] == 1
    assert s["fd_frames"] == 1
    assert s["out_of_range"] == 1
    assert s["own_id_frames"] == 0 and s["foreign_frames"] == 1 == m.foreign_frames
    assert s["alive_skip"] == 0 and m.alive_anomalies == 1  # the repeat
    assert m.io_errors == s["io_errors"] == 10
    check_accounting(s)

    # a skipped counter: the data are good and used, and counted; the frames of this ID lost
    # to a bad CRC and length above explain it, so it is not an anomaly (alive_explained)
    nodes.frame("ADC_Measurement", _adc_values(3000))  # lost on the way
    nodes.adc(counts=4000)
    m = io.read(12 * MS)
    assert io.stats()["alive_skip"] == 1 and m.io_errors == 10 and m.alive_anomalies == 1
    assert io.stats()["alive_explained"] == 1
    assert m.height_age_ns == 0 and m.height_v == pytest.approx(4000 * 100 / 65536)
    check_accounting(io.stats())


def _adc_values(counts: int) -> dict[str, float]:
    return {
        "PotCounts": counts,
        "SpringPressureGauge": 0,
        "SupplyPressureGauge": 0,
        "AdcFault": 0,
        "PotWireFault": 0,
        "PotAtRail": 0,
        "PotSupplyFault": 0,
        "SpringPressureFault": 0,
        "SupplyPressureFault": 0,
    }


def test_stuck_sender_never_becomes_fresh_again(rig: Rig, codec: FrameCodec) -> None:
    """A node repeating one frame (same counter) stays timed out: no flapping to 'ok'."""
    rig.nodes.heartbeats()
    frame = rig.nodes.adc()
    adc_id = codec.frame_id("ADC_Measurement")
    assert rig.io.read(0).height_valid
    for k in range(1, 50):
        rig.nodes.send_raw(adc_id, frame)
        m = rig.io.read(k * PERIOD)
        assert m.height_valid == (k * PERIOD < 20 * MS)
    assert rig.io.stats()["alive_repeat"] == 49


_MAP_IDS = [0x010, 0x020, 0x030, 0x040, 0x050, 0x100, 0x110, 0x120, 0x130]

junk_frames = st.lists(
    st.tuples(
        st.one_of(st.sampled_from(_MAP_IDS), st.integers(0, 0x7FF)),
        st.booleans(),  # extended
        st.binary(min_size=0, max_size=8),
        st.sampled_from(["data", "data", "data", "error", "remote", "fd"]),
    ),
    max_size=40,
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(batches=st.lists(junk_frames, min_size=1, max_size=6))
def test_fuzzed_frames_never_raise_and_are_counted(
    codec: FrameCodec, sim_cfg: StandConfig, batches: list[list[tuple[int, bool, bytes, str]]]
) -> None:
    with make_rig(codec, sim_cfg, "fuzz") as rig:
        sent = 0
        t = 0
        for batch in batches:
            rig.nodes.cyclic()
            sent += 3
            for frame_id, extended, data, kind in batch:
                if kind == "error":
                    msg = can.Message(arbitration_id=frame_id, is_error_frame=True, data=data)
                elif kind == "remote":
                    msg = can.Message(arbitration_id=frame_id, is_remote_frame=True, dlc=len(data))
                elif kind == "fd":
                    msg = can.Message(arbitration_id=frame_id, is_fd=True, data=data * 2)
                else:
                    msg = can.Message(arbitration_id=frame_id, is_extended_id=extended, data=data)
                rig.nodes.bus.send(msg)
                sent += 1
            m = rig.io.read(t)
            rig.io.write(Outputs.safe(), t)
            assert m.io_errors == rig.io.stats()["io_errors"]
            t += PERIOD
        s = rig.io.stats()
        assert s["frames_rx"] == sent
        check_accounting(s)
        # good data still flow: after at most two frames the receiver is back in step (a junk
        # frame that passed the CRC by chance may have resynchronised a counter)
        rig.nodes.heartbeats()
        rig.nodes.heartbeats()
        for counts in (100, 200, 300):
            rig.nodes.cyclic(counts=counts)
        m = rig.io.read(t)
        assert m.height_valid and m.adc_node_ok and m.nodes_ok
        assert m.height_v == pytest.approx(300 * 100 / 65536)
        assert m.height_age_ns == 0


def test_flood_is_drained_at_most_the_bound_per_read(rig: Rig) -> None:
    junk = can.Message(arbitration_id=0x7FE, data=b"\x01\x02", is_extended_id=False)
    for _ in range(10_000):
        rig.nodes.bus.send(junk)
    rig.nodes.heartbeats()
    rig.nodes.cyclic(counts=12345)
    m = rig.io.read(0)
    s = rig.io.stats()
    assert s["frames_rx"] == DEFAULT_MAX_FRAMES_PER_READ
    assert s["unknown_id"] == DEFAULT_MAX_FRAMES_PER_READ
    assert s["drain_limit_hits"] == 1
    assert not m.height_valid
    reads = 1
    while not m.height_valid:
        m = rig.io.read(0)
        reads += 1
        assert reads < 100
    assert reads == math.ceil((10_000 + 6) / DEFAULT_MAX_FRAMES_PER_READ)
    assert m.height_v == pytest.approx(12345 * 100 / 65536)
    check_accounting(rig.io.stats())


# --------------------------------------------------------------------------- bus failure


@contextmanager
def faultable_rig(
    codec: FrameCodec, cfg: StandConfig, *, with_factory: bool = True
) -> Iterator[tuple[Rig, BusFaults, list[can.BusABC]]]:
    channel = unique_channel("busoff")
    nodes = Nodes(codec, channel)
    faults = BusFaults()
    made: list[can.BusABC] = []

    def factory() -> can.BusABC:
        bus = FaultableBus(open_bus(cfg.can, channel=channel), faults)
        made.append(bus)
        return bus

    io = CanIo(factory(), codec, cfg, bus_factory=factory if with_factory else None)
    try:
        yield Rig(nodes, io, channel), faults, made
    finally:
        io.close()
        nodes.bus.shutdown()
        for bus in made:
            bus.shutdown()


def test_bus_off_is_detected_counted_and_reconnected(
    codec: FrameCodec, sim_cfg: StandConfig
) -> None:
    with faultable_rig(codec, sim_cfg) as (rig, faults, made):
        for k in range(25):
            m = rig.step(k * PERIOD)
        assert m.bus_ok and m.nodes_ok
        rig.nodes.received()

        faults.bus_off = True
        t_off = 25 * PERIOD
        k = 25
        while k * PERIOD < t_off + 1_100 * MS:
            m = rig.step(k * PERIOD)  # never raises
            assert not m.bus_ok
            k += 1
        s = rig.io.stats()
        assert s["bus_failures"] == 1
        assert s["send_failures"] >= 2 * (k - 25)
        assert s["reconnects"] == 2  # at +0.5 s and +1.0 s of controller time
        assert len(made) == 3
        assert not m.nodes_ok and not m.height_valid  # nothing received meanwhile
        assert rig.nodes.received() == []  # nothing sent meanwhile

        faults.bus_off = False
        m = rig.step(k * PERIOD)  # recv is back; the write of this period succeeds
        m = rig.step((k + 1) * PERIOD)
        assert m.bus_ok and m.height_valid and m.height_age_ns == 0
        frames = rig.nodes.received()
        assert {n for n, _, _ in frames} >= {"Valve_Command", "IO_Command"}
        # the counters advanced while frames were lost: the node sees one skip, then good
        errors = [e for n, e, _ in frames if n == "Valve_Command"]
        assert errors[0] in (FrameError.ALIVE_SKIP, None) and errors[-1] is None
        m = rig.step((k + 25) * PERIOD)
        assert m.bus_ok and m.nodes_ok


def test_bus_off_without_factory_recovers_on_the_same_bus(
    codec: FrameCodec, sim_cfg: StandConfig
) -> None:
    with faultable_rig(codec, sim_cfg, with_factory=False) as (rig, faults, made):
        rig.step(0)
        faults.bus_off = True
        for k in range(1, 200):
            assert not rig.step(k * PERIOD).bus_ok
        faults.bus_off = False
        rig.step(200 * PERIOD)
        assert rig.step(201 * PERIOD).bus_ok
        assert rig.io.stats()["reconnects"] == 0 and len(made) == 1


def test_failing_factory_is_counted_not_raised(codec: FrameCodec, sim_cfg: StandConfig) -> None:
    channel = unique_channel("factory")
    faults = BusFaults(bus_off=True)
    attempts = []

    def factory() -> can.BusABC:
        attempts.append(1)
        if len(attempts) < 3:
            raise can.CanInitializationError("no such interface")
        return FaultableBus(open_bus(sim_cfg.can, channel=channel), BusFaults())

    io = CanIo(
        FaultableBus(open_bus(sim_cfg.can, channel=channel), faults),
        codec,
        sim_cfg,
        bus_factory=factory,
    )
    try:
        for k in range(500):  # 2 s
            io.write(Outputs.safe(), k * PERIOD)
            m = io.read(k * PERIOD)
        s = io.stats()
        assert s["reconnect_failures"] == 2 and s["reconnects"] == 1
        assert m.bus_ok
    finally:
        io.close()


class _RecvRaises(can.BusABC):
    def __init__(self) -> None:
        self.channel_info = "raises"
        super().__init__(channel="raises")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        raise can.CanOperationError("interface down")


def test_recv_errors_fail_the_bus_after_a_streak(codec: FrameCodec, sim_cfg: StandConfig) -> None:
    io = CanIo(_RecvRaises(), codec, sim_cfg)
    try:
        flags = [io.read(k * PERIOD).bus_ok for k in range(RECV_FAILURE_STREAK + 1)]
        assert flags == [True] * (RECV_FAILURE_STREAK - 1) + [False, False]
        assert io.stats()["recv_failures"] == RECV_FAILURE_STREAK + 1
    finally:
        io.close()


def test_frame_corruption_is_caught_by_the_crc(codec: FrameCodec, sim_cfg: StandConfig) -> None:
    with faultable_rig(codec, sim_cfg) as (rig, faults, _):
        faults.corrupt_rate = 1.0
        for k in range(10):
            m = rig.step(k * PERIOD)
        s = rig.io.stats()
        assert s["bad_checksum"] == s["frames_rx"] > 0
        assert not m.height_valid and not m.nodes_ok and m.bus_ok
        assert all(e is FrameError.BAD_CHECKSUM for _, e, _ in rig.nodes.received())
        faults.corrupt_rate = 0.0
        rig.step(100 * MS)
        assert rig.step(104 * MS).nodes_ok


def test_faultable_bus_rejects_a_bad_rate(sim_cfg: StandConfig) -> None:
    bus = FaultableBus(open_bus(sim_cfg.can, channel=unique_channel("rate")))
    try:
        with pytest.raises(ValueError, match="corrupt_rate"):
            bus.corrupt_rate = 1.5
    finally:
        bus.shutdown()


def test_socketcan_bus_off_error_frame_fails_the_bus_until_restarted(
    codec: FrameCodec, sim_cfg: StandConfig
) -> None:
    channel = unique_channel("errframe")
    nodes = Nodes(codec, channel)
    io = CanIo(open_bus(sim_cfg.can, channel=channel), codec, sim_cfg, socketcan_error_frames=True)
    try:
        io.write(Outputs.safe(), 0)
        assert io.read(0).bus_ok
        nodes.bus.send(can.Message(arbitration_id=0x40, is_error_frame=True, dlc=8))  # BUSOFF
        assert not io.read(PERIOD).bus_ok
        io.write(Outputs.safe(), PERIOD)  # sends succeed, the controller is still bus-off
        assert not io.read(2 * PERIOD).bus_ok
        nodes.bus.send(can.Message(arbitration_id=0x100, is_error_frame=True, dlc=8))
        assert io.read(3 * PERIOD).bus_ok  # RESTARTED
        s = io.stats()
        assert s["error_frames"] == 2 and s["bus_failures"] == 1
    finally:
        io.close()
        nodes.bus.shutdown()


def test_diagnostics_and_the_io_port_protocol(rig: Rig) -> None:
    port: IoPort = rig.io  # CanIo implements the cycle's I/O boundary
    rig.nodes.heartbeats(valve=SAFE_STATE)
    port.read(5 * MS)
    d = rig.io.diagnostics(9 * MS)
    assert d["ADC_Heartbeat_age_ns"] == 4 * MS
    assert d["ADC_Measurement_age_ns"] == AGE_NEVER_NS
    assert d["Valve_Heartbeat_node_state"] == "safe_state"
    assert d["IO_Heartbeat_node_state"] == "operational"
    assert d["bus_ok"] is True


# --------------------------------------------------------------------------- new signals


@pytest.mark.parametrize(
    ("flag", "bit"),
    [
        ("FaultStuck", VALVE_FAULT_STUCK),
        ("FaultNoSupply", VALVE_FAULT_NO_SUPPLY),
        ("FaultOvertemp", VALVE_FAULT_OVERTEMP),
        ("WatchdogTrip", VALVE_FAULT_WATCHDOG),
    ],
)
def test_each_valve_fault_flag_is_its_own_bit(rig: Rig, flag: str, bit: int) -> None:
    rig.nodes.heartbeats()
    rig.nodes.valve_fb(**{flag: 1})
    assert rig.io.read(0).valve_faults == bit
    rig.nodes.valve_fb(FaultStuck=1, FaultNoSupply=1, FaultOvertemp=1, WatchdogTrip=1)
    assert rig.io.read(PERIOD).valve_faults == 15
    rig.nodes.valve_fb()
    assert rig.io.read(2 * PERIOD).valve_faults == 0


def test_isolation_feedback_and_pressure_switch_are_reported(rig: Rig) -> None:
    rig.nodes.heartbeats()
    rig.nodes.io_status(SupplyIsolationOpenFb=1, SpringPressureSwitchHigh=0)
    m = rig.io.read(0)
    assert m.supply_isolation_open and not m.pressure_switch_high
    rig.nodes.io_status(SupplyIsolationOpenFb=0, SpringPressureSwitchHigh=1)
    m = rig.io.read(PERIOD)
    assert not m.supply_isolation_open and m.pressure_switch_high
    # a lost I/O node keeps its last values (flagged by age and io_node_ok), never NaN
    for k in range(2, 80):
        m = rig.io.read(k * PERIOD)
    assert not m.io_node_ok and m.io_age_ns >= 20 * MS and m.pressure_switch_high


# --------------------------------------------------------------------------- integrity counters


@contextmanager
def echo_rig(codec: FrameCodec, cfg: StandConfig) -> Iterator[tuple[CanIo, InProcessBus]]:
    """The driver on a bus that echoes its own frames (as udp_multicast does), and another
    sender on the same channel."""
    channel = unique_channel("echo")
    other = InProcessBus(channel)
    io = CanIo(InProcessBus(channel, receive_own_messages=True), codec, cfg)
    try:
        yield io, other
    finally:
        io.close()
        other.shutdown()


def _frames(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (msg := bus.recv(0.0)) is not None:
        out.append(msg)
    return out


def test_echoes_are_own_frames_and_everything_else_on_our_ids_is_foreign(
    codec: FrameCodec, sim_cfg: StandConfig
) -> None:
    with echo_rig(codec, sim_cfg) as (io, other):
        for k in range(10):
            io.write(Outputs.safe(), k * PERIOD)
            m = io.read(k * PERIOD)
        s = io.stats()
        assert s["own_id_frames"] == s["frames_tx"] == 2 * 10 + 1  # + one heartbeat
        assert s["foreign_frames"] == m.foreign_frames == 0
        seen = _frames(other)
        ours = [msg for msg in seen if msg.arbitration_id == codec.frame_id("Valve_Command")]
        assert len(ours) == 10

        # a second sender of Valve_Command, with a correct CRC and its own counter
        rogue = TxSequencer(codec)
        for _ in range(3):
            data = rogue.encode("Valve_Command", {"ValveOpeningCmd": 1.0, "ValveEnable": 1})
            other.send(can.Message(arbitration_id=0x030, data=data, is_extended_id=False))
        # a verbatim copy of one of our own recent frames whose echo already came back, and
        # one of an old frame no longer remembered
        other.send(ours[-1])
        other.send(ours[0])
        m = io.read(10 * PERIOD)
        assert m.foreign_frames == io.stats()["foreign_frames"] == 5
        assert io.stats()["own_id_frames"] == 21
        assert m.io_errors == 0  # foreign frames are counted apart, not as io_errors
        check_accounting(io.stats())


def test_late_echoes_are_recognised_within_the_echo_memory(
    codec: FrameCodec, sim_cfg: StandConfig
) -> None:
    with echo_rig(codec, sim_cfg) as (io, _):
        for k in range(ECHO_MEMORY):  # echoes read only after ECHO_MEMORY writes
            io.write(Outputs.safe(), k * PERIOD)
        io.read(ECHO_MEMORY * PERIOD)
        assert io.stats()["foreign_frames"] == 0
        assert io.stats()["own_id_frames"] == 2 * ECHO_MEMORY + 1
        for k in range(ECHO_MEMORY + 1):  # one more: the oldest echo of each is forgotten
            io.write(Outputs.safe(), (10 + k) * PERIOD)
        m = io.read(20 * PERIOD)
        assert m.foreign_frames == 2  # Valve_Command and IO_Command


def test_without_echo_every_frame_on_our_ids_is_foreign(rig: Rig, codec: FrameCodec) -> None:
    """virtual, SocketCAN, in-process: the bus never echoes, so even a verbatim copy of the
    frame we have just sent is someone else's."""
    rig.io.write(Outputs(valve_opening=0.5, valve_enable=True), 0)
    sent = {name: values for name, _, values in rig.nodes.received()}
    assert set(sent) == {"Valve_Command", "IO_Command", "CTRL_Heartbeat"}
    data = codec.encode("Valve_Command", {**sent["Valve_Command"]})  # the very same bytes
    rig.nodes.send_raw(codec.frame_id("Valve_Command"), data)
    rig.nodes.send("CTRL_Heartbeat", {"CtrlState": 1, "CtrlMode": 2})
    rig.nodes.send("IO_Command", {n: 1 for n in _IO_OUTPUT_SIGNALS})
    m = rig.io.read(PERIOD)
    assert m.foreign_frames == 3 and rig.io.stats()["own_id_frames"] == 0
    check_accounting(rig.io.stats())


def test_a_faultable_bus_is_looked_through_for_the_echo(
    codec: FrameCodec, sim_cfg: StandConfig
) -> None:
    channel = unique_channel("faultable-echo")
    io = CanIo(FaultableBus(InProcessBus(channel, receive_own_messages=True)), codec, sim_cfg)
    try:
        io.write(Outputs.safe(), 0)
        assert io.read(0).foreign_frames == 0 and io.stats()["own_id_frames"] == 3
    finally:
        io.close()


def test_alive_skips_repeats_and_replays_are_alive_anomalies(rig: Rig, codec: FrameCodec) -> None:
    rig.nodes.heartbeats()
    old = [rig.nodes.adc(counts=1000 + k) for k in range(3)]
    m = rig.io.read(0)
    assert m.alive_anomalies == 0 and m.height_v == pytest.approx(1002 * 100 / 65536)
    # a replay of a frame seen two frames ago: good CRC, an old counter (a jump of 14)
    rig.nodes.send_raw(codec.frame_id("ADC_Measurement"), old[0])
    m = rig.io.read(PERIOD)
    assert m.alive_anomalies == 1 and rig.io.stats()["alive_skip"] == 1
    assert m.height_v == pytest.approx(1000 * 100 / 65536)  # CAN cannot tell: the data are used
    # ... and the real node's next frame breaks the sequence again
    rig.nodes.adc(counts=1003)
    m = rig.io.read(2 * PERIOD)
    assert m.alive_anomalies == 2
    # an immediate duplicate: repeat, not used
    dup = rig.nodes.adc(counts=1004)
    rig.nodes.send_raw(codec.frame_id("ADC_Measurement"), dup)
    m = rig.io.read(3 * PERIOD)
    assert m.alive_anomalies == 3 and rig.io.stats()["alive_repeat"] == 1
    assert m.io_errors == 1
    check_accounting(rig.io.stats())


def test_only_a_corrupted_frame_of_the_same_id_explains_a_skip(rig: Rig, codec: FrameCodec) -> None:
    """A skip after a frame of the same ID lost to a bad CRC is explained (not an anomaly);
    a rejected frame of any other kind or ID explains nothing, and a repeat never is."""
    adc_id = codec.frame_id("ADC_Measurement")
    rig.nodes.heartbeats()
    rig.nodes.adc(counts=1000)
    assert rig.io.read(0).alive_anomalies == 0
    bad = bytearray(rig.nodes.frame("ADC_Measurement", _adc_values(1001)))  # counter advances
    bad[-1] ^= 0x5A  # its CRC byte: rejected, lost
    rig.nodes.send_raw(adc_id, bytes(bad))
    rig.nodes.adc(counts=1002)
    m = rig.io.read(PERIOD)
    s = rig.io.stats()
    assert s["bad_checksum"] == 1 and s["alive_skip"] == 1
    assert m.alive_anomalies == 0 and s["alive_explained"] == 1  # the lost frame explains it
    # frames rejected for other reasons (unknown IDs, error frames, a corrupt heartbeat of
    # another node) do not explain a skip on ADC_Measurement
    for _ in range(20):
        rig.nodes.bus.send(
            can.Message(arbitration_id=0x7FF, data=b"\x00" * 8, is_extended_id=False)
        )
        rig.nodes.bus.send(can.Message(arbitration_id=0x40, is_error_frame=True))
    hb = bytearray(rig.nodes.frame("Valve_Heartbeat", {"NodeState": 1, "RxErrorCount": 0}))
    hb[-1] ^= 0x5A
    rig.nodes.send_raw(codec.frame_id("Valve_Heartbeat"), bytes(hb))
    rig.nodes.frame("ADC_Measurement", _adc_values(1003))  # lost without a trace
    rig.nodes.adc(counts=1004)
    m = rig.io.read(2 * PERIOD)
    assert m.io_errors > 20 and m.alive_anomalies == 1  # the skip counts
    assert rig.io.stats()["alive_explained"] == 1
    check_accounting(rig.io.stats())


def test_a_forger_tracking_the_real_counter_is_an_anomaly_every_frame(
    rig: Rig, codec: FrameCodec
) -> None:
    """A second sender of ADC_Measurement that sends the real node's counter + 1 right after
    it: each forgery is in sequence and used, each real frame is then a repeat, rejected —
    and counted, once per frame (it used to cancel itself against its own rejection)."""
    adc_id = codec.frame_id("ADC_Measurement")
    rig.nodes.heartbeats()
    rig.nodes.adc(counts=1000)
    rig.io.read(0)
    for k in range(1, 11):
        real = rig.nodes.adc(counts=1000 + k)
        alive = int(codec.decode(adc_id, real)["AliveCounter"])
        forged = codec.encode(
            "ADC_Measurement", {**_adc_values(30000), "AliveCounter": (alive + 1) & 0xF}
        )
        rig.nodes.send_raw(adc_id, forged)
        m = rig.io.read(k * PERIOD)
        assert m.alive_anomalies == k - 1  # from the second period on, the real frame repeats
        assert m.height_v == pytest.approx(30000 * 100 / 65536)  # CAN cannot tell
    s = rig.io.stats()
    assert s["alive_repeat"] == 9 and s["alive_skip"] == 0 and s["alive_explained"] == 0
    check_accounting(s)


def test_node_rx_error_counts_are_unwrapped_across_wraps_and_reboots(rig: Rig) -> None:
    """RxErrorCount is 8 bits: differences modulo 256 from the first heartbeat; a decrease in
    (or right after) a boot heartbeat is a reboot, whose counter restarted at 0."""
    steps = [
        # (valve state, valve count, io state, io count, expected total)
        (OPERATIONAL, 250, OPERATIONAL, 7, 0),  # the first heartbeat is the reference
        (OPERATIONAL, 253, OPERATIONAL, 7, 3),
        (OPERATIONAL, 2, OPERATIONAL, 9, 3 + 5 + 2),  # the valve's counter wrapped: +5
        (BOOT, 1, OPERATIONAL, 9, 10 + 1),  # valve rebooted: 1 error since power-up
        (OPERATIONAL, 4, OPERATIONAL, 9, 11 + 3),
        (OPERATIONAL, 4, BOOT, 0, 14),  # the I/O node rebooted without errors
        (OPERATIONAL, 4, BOOT, 0, 14),  # still booting
        (OPERATIONAL, 4, OPERATIONAL, 2, 14 + 2),
        (OPERATIONAL, 3, OPERATIONAL, 2, 16 + 255),  # a decrease without a reboot: a wrap
    ]
    for k, (vs, vc, ios, ic, total) in enumerate(steps):
        rig.nodes.heartbeats(valve=vs, valve_rx=vc, io=ios, io_rx=ic)
        m = rig.io.read(k * 100 * MS)
        assert m.node_rx_errors == total == rig.io.stats()["node_rx_errors"], k
    # a reboot whose first heartbeat already shows errors, seen after the boot heartbeat
    rig.nodes.heartbeats(valve=BOOT, valve_rx=3, io=OPERATIONAL, io_rx=2)
    rig.nodes.heartbeats(valve=OPERATIONAL, valve_rx=1, io=OPERATIONAL, io_rx=2)
    assert rig.io.read(2 * MS * 1000).node_rx_errors == 271 + 1


def test_a_rebooted_node_counts_from_zero_end_to_end(sim_cfg: StandConfig) -> None:
    """Through the simulated nodes: forged valve commands raise the valve node's RxErrorCount;
    the node reboots (its counter restarts at 0): the driver's total does not jump."""
    from airspring_rt.app.simrig import build_sim_can
    from sim_plant.stand import SimulatedStand

    stand = SimulatedStand(sim_cfg)
    rig = build_sim_can(sim_cfg, stand, transport="inprocess")
    try:
        t = 0

        def period() -> Measurements:
            nonlocal t
            rig.before_cycle(t)
            m = rig.io.read(t)
            rig.io.write(Outputs.safe(), t)
            rig.after_cycle(t, "disarmed", "standby")
            stand.advance(PERIOD * 1e-9)
            t += PERIOD
            return m

        for _ in range(60):
            m = period()
        assert m.node_rx_errors == 0 and m.nodes_ok
        stand.faults.set("rogue_valve_command", 0.5)
        for _ in range(60):
            m = period()
        stand.faults.clear("rogue_valve_command")
        for _ in range(30):
            m = period()
        before = m.node_rx_errors
        node_count = rig.ecus.valve.counters.rx_errors
        assert before > 0 and before == node_count + rig.ecus.io.counters.rx_errors
        stand.faults.set("valve_node_silent")
        for _ in range(100):
            period()
        stand.faults.clear("valve_node_silent")
        for _ in range(60):
            m = period()
        assert rig.ecus.valve.rx_error_count < node_count  # restarted at 0
        assert m.node_rx_errors == before  # no jump of ~256
        assert m.valve_node_ok
    finally:
        rig.close()
