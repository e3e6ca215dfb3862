"""sim_plant.rogue: the rogue sender's three modes, on the copy-free in-process bus, seen from the
controller's CAN driver (drivers.can_io.CanIo) and from a passive listener on the same channel.

The rig is the lockstep one (airspring_rt.app.simrig): real simulated nodes, the real driver,
the rogue on a bus object of its own. Each period: nodes and rogue transmit, the driver reads
and writes, the nodes receive, the plant advances.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import can
import pytest

from airspring_rt.app.simrig import SimCanRig, build_sim_can
from airspring_rt.config import StandConfig
from airspring_rt.io import Measurements, Outputs
from drivers.can_codec import FrameCodec
from drivers.inprocess_bus import InProcessBus
from sim_plant.faults import FaultError, Faults
from sim_plant.rogue import RogueSender
from sim_plant.stand import SimulatedStand
from tests.conftest import IN_M, PSI_PA

ADC_ID, VALVE_CMD_ID = 0x040, 0x030


@dataclass
class Lab:
    rig: SimCanRig
    listener: InProcessBus
    codec: FrameCodec
    t_ns: int = 0
    heard: list[list[can.Message]] = field(default_factory=list)

    @property
    def stand(self) -> SimulatedStand:
        return self.rig.stand

    def period(self, outputs: Outputs | None = None) -> Measurements:
        rig, t = self.rig, self.t_ns
        rig.before_cycle(t)
        m = rig.io.read(t)
        rig.io.write(outputs or Outputs.safe(), t)
        rig.after_cycle(t, "disarmed", "standby")
        frames = []
        while (msg := self.listener.recv(0.0)) is not None:
            frames.append(msg)
        self.heard.append(frames)
        self.stand.advance(self.stand.cfg.control.period_ns * 1e-9)
        self.t_ns += self.stand.cfg.control.period_ns
        return m

    def run(self, n: int, outputs: Outputs | None = None) -> list[Measurements]:
        return [self.period(outputs) for _ in range(n)]

    def adc_frames(self, k: int) -> list[bytes]:
        return [bytes(m.data) for m in self.heard[k] if m.arbitration_id == ADC_ID]


@pytest.fixture
def lab(sim_cfg: StandConfig) -> Iterator[Lab]:
    stand = SimulatedStand(sim_cfg)
    rig = build_sim_can(sim_cfg, stand, transport="inprocess")
    listener = InProcessBus(rig.channel)
    lab = Lab(rig, listener, rig.ecus.codec)
    lab.run(30)  # the nodes boot and report operational
    yield lab
    listener.shutdown()
    rig.close()


def _volts(counts: float) -> float:
    return counts * 100.0 / 65536


def test_idle_rogue_has_no_bus_and_sends_nothing(lab: Lab) -> None:
    assert not lab.rig.rogue.active
    assert all(len(lab.adc_frames(k)) == 1 for k in range(len(lab.heard)))
    m = lab.period()
    assert m.foreign_frames == 0 and m.alive_anomalies <= 1 and m.nodes_ok


def test_rogue_adc_forges_a_height_with_good_crc_and_its_own_counter(lab: Lab) -> None:
    cfg = lab.stand.cfg
    pot = cfg.sensors.potentiometer
    claim = 0.2 * IN_M
    before = lab.period()
    start = len(lab.heard)
    lab.stand.faults.set("rogue_adc", claim)
    ms = lab.run(40)
    s = lab.rig.io.stats()
    assert s["bad_checksum"] == 0 and s["out_of_range"] == 0
    forged_counts = round((pot.voltage_at_design_height_v + pot.gain_v_per_m * claim) / (
        pot.adc_full_scale_v / 2**pot.adc_bits))  # fmt: skip
    for j, k in enumerate(range(start, start + 40)):
        real, forged = lab.adc_frames(k)  # the node first, the rogue after it
        assert lab.codec.check_static(ADC_ID, forged) is None  # a valid frame in every respect
        v = lab.codec.decode(ADC_ID, forged)
        assert v["AliveCounter"] == j % 16  # its own counter, from 0
        assert v["PotCounts"] == forged_counts
        assert not any(v[f] for f in ("AdcFault", "PotWireFault", "PotAtRail", "PotSupplyFault",
                                      "SpringPressureFault", "SupplyPressureFault"))  # fmt: skip
        true_p = lab.codec.decode(ADC_ID, real)["SpringPressureGauge"]
        assert v["SpringPressureGauge"] == pytest.approx(true_p, abs=0.2 * PSI_PA)
    # the controller believes the forged height whenever the rogue's frame passes its checks
    fooled = sum(m.height_v == pytest.approx(_volts(forged_counts)) and m.height_valid for m in ms)
    assert fooled >= 30
    # ... but the interleaved counters show: at most one of the two senders can be in sequence
    # (which one depends on the phase of the two counters; in the worst phase the rogue's are,
    # and the real node's frames are the ones rejected as repeats)
    assert ms[-1].alive_anomalies - before.alive_anomalies >= 40 - 1
    assert lab.rig.rogue.sent["rogue_adc"] == 40
    lab.stand.faults.clear("rogue_adc")
    lab.run(2)
    assert not lab.rig.rogue.active and len(lab.adc_frames(len(lab.heard) - 1)) == 1


def test_rogue_adc_tracking_sends_the_real_counter_plus_one(lab: Lab) -> None:
    """The forger that follows the real node: every forged frame is in sequence and is used,
    every real frame after it repeats the counter — and each repeat is an anomaly (the driver
    no longer forgives it against its own rejection, which used to net this attack to zero)."""
    claim = -0.3 * IN_M
    before = lab.period()
    start = len(lab.heard)
    lab.stand.faults.set("rogue_adc_tracking", claim)
    ms = lab.run(41)
    assert len(lab.adc_frames(start)) == 1  # its bus opened after the node's frame: it waits
    for k in range(start + 1, start + 41):
        real, forged = lab.adc_frames(k)
        a_real = lab.codec.decode(ADC_ID, real)["AliveCounter"]
        assert lab.codec.decode(ADC_ID, forged)["AliveCounter"] == (a_real + 1) % 16
    fooled = sum(m.height_v < before.height_v - 0.05 for m in ms[1:])
    assert fooled == 40  # CAN cannot tell: the controller reads the forged height every period
    s = lab.rig.io.stats()
    assert s["alive_skip"] == 0 and s["alive_repeat"] == 39  # every real frame after a forgery
    assert ms[-1].alive_anomalies - before.alive_anomalies == 39
    assert lab.rig.rogue.sent["rogue_adc_tracking"] == 40


def test_rogue_adc_replay_resends_old_frames_verbatim(lab: Lab) -> None:
    period = lab.stand.cfg.control.period_ns
    delay_periods = 25
    before = lab.period()
    start = len(lab.heard)
    lab.stand.faults.set("rogue_adc_replay", delay_periods * period * 1e-9)
    ms = lab.run(80)
    for j, k in enumerate(range(start, start + 80)):
        frames = lab.adc_frames(k)
        if j <= delay_periods:
            # nothing old enough recorded yet (it starts listening when the fault is set, after
            # the node's frame of that period)
            assert len(frames) == 1
            continue
        _, replay = frames
        assert replay == lab.adc_frames(k - delay_periods)[0]  # verbatim: old CRC and counter
        assert lab.codec.check_static(ADC_ID, replay) is None
    s = lab.rig.io.stats()
    assert s["bad_checksum"] == 0
    # a replay of a frame 25 frames old jumps the counter by 16 - 25 % 16 = 7, and the next real
    # frame jumps back: two anomalies per period
    replays = 80 - delay_periods - 1
    assert ms[-1].alive_anomalies - before.alive_anomalies >= 2 * replays - 2
    assert lab.rig.rogue.sent["rogue_adc_replay"] == replays


def test_rogue_valve_commands_are_foreign_and_the_valve_node_counts_them(lab: Lab) -> None:
    before = lab.period()
    start = len(lab.heard)
    lab.stand.faults.set("rogue_valve_command", 0.7)
    ms = lab.run(60)
    forged = [
        lab.codec.decode(VALVE_CMD_ID, bytes(m.data))
        for k in range(start, start + 60)
        for m in lab.heard[k]
        if m.arbitration_id == VALVE_CMD_ID
        and lab.codec.decode(VALVE_CMD_ID, bytes(m.data))["ValveEnable"] == 1
    ]
    assert len(forged) == 60  # the controller itself sends ValveEnable = 0 (disarmed)
    assert [v["AliveCounter"] for v in forged] == [j % 16 for j in range(60)]
    assert all(v["ValveOpeningCmd"] == pytest.approx(0.7, abs=2**-15) for v in forged)
    # the controller: one frame per period under its own ID that it did not send
    assert ms[-1].foreign_frames - before.foreign_frames == 60
    # the valve node: the two senders' counters interleave; its heartbeat says so
    node = lab.rig.ecus.valve
    assert node.counters.rx_errors >= 60
    assert ms[-1].node_rx_errors >= 60 - 2 * 25  # up to the last heartbeats received
    lab.stand.faults.clear("rogue_valve_command")
    lab.run(30)  # one more heartbeat
    assert lab.period().node_rx_errors == node.counters.rx_errors


def test_rogue_sender_directly_on_a_bus(sim_cfg: StandConfig) -> None:
    """Without the rig: the sender opens its bus on the first fault and closes it after."""
    stand = SimulatedStand(sim_cfg)
    codec = FrameCodec.from_dbc(sim_cfg.can.dbc)
    channel = "test-rogue-direct"
    opened: list[InProcessBus] = []

    def factory() -> InProcessBus:
        bus = InProcessBus(channel)
        opened.append(bus)
        return bus

    listener = InProcessBus(channel)
    rogue = RogueSender(stand, codec, bus_factory=factory)
    try:
        rogue.transmit(0)
        assert not opened and listener.recv(0.0) is None
        stand.faults.set("rogue_valve_command", 1.0)
        stand.faults.set("rogue_adc", -0.1 * IN_M)
        rogue.transmit(4_000_000)
        got = [m.arbitration_id for m in iter(lambda: listener.recv(0.0), None)]
        assert got == [ADC_ID, VALVE_CMD_ID] and len(opened) == 1
        stand.faults.clear("rogue_valve_command")
        stand.faults.clear("rogue_adc")
        rogue.transmit(8_000_000)
        assert not rogue.active and listener.recv(0.0) is None
        assert rogue.counters()["sent"] == {
            "rogue_adc": 1, "rogue_adc_replay": 0, "rogue_valve_command": 1,
            "rogue_adc_tracking": 0,
        }  # fmt: skip
    finally:
        rogue.close()
        listener.shutdown()


@pytest.mark.parametrize(
    ("name", "value"),
    [("rogue_adc_replay", 0.0), ("rogue_adc_replay", -1.0), ("rogue_valve_command", 1.5),
     ("rogue_adc", float("nan")), ("supply_valve_stuck_open", -0.1),
     ("pressure_sensor_stuck", -1.0), ("height_sensor_drift", float("inf"))],
)  # fmt: skip
def test_bad_fault_values_are_refused(name: str, value: float) -> None:
    with pytest.raises(FaultError):
        Faults().set(name, value)
