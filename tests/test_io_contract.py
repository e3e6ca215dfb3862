"""One contract for every implementation of the cycle's I/O boundary (python-can's
back-to-back habit): the in-memory simulated stand (``io: direct``) and the CAN driver against
the simulated nodes on python-can's ``virtual`` bus (``io: can``, the daemon's embedded
default) and on the copy-free in-process bus (``io: can`` in lockstep). Each behaviour is
stated once and must hold for all three; the bounds are in control periods (4 ms).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import pytest

from airspring_rt import physics as ph
from airspring_rt.config import StandConfig
from airspring_rt.io import (
    AGE_NEVER_NS,
    VALVE_FAULT_NO_SUPPLY,
    VALVE_FAULT_STUCK,
    IoPort,
    Measurements,
    Outputs,
)
from sim_plant.stand import DirectIo, SimulatedStand
from tests.conftest import IN_M, PSI_PA

PORTS = ["direct", "can", "can-inprocess", "canopen"]
"""``canopen``: the same stand through catalogue CiA 401 modules (``config/sim-canopen.yaml``:
the driver built from the node table, the simulated devices from the EDS files)."""

HOLD = Outputs(valve_opening=0.0, valve_enable=True, bleed_energised=False)


@dataclass
class Harness:
    stand: SimulatedStand
    io: IoPort
    before: Callable[[int], None]
    after: Callable[[int], None]
    set_estop: Callable[[bool], None]
    close: Callable[[], None]
    t_ns: int = 0

    def period(self, outputs: Outputs) -> Measurements:
        """One lockstep period: the nodes report, the controller reads and writes, the nodes
        take the commands, the plant moves."""
        self.before(self.t_ns)
        m = self.io.read(self.t_ns)
        self.io.write(outputs, self.t_ns)
        self.after(self.t_ns)
        self.stand.advance(self.stand.cfg.control.period_ns * 1e-9)
        self.t_ns += self.stand.cfg.control.period_ns
        return m

    def run(self, outputs: Outputs, n: int) -> Measurements:
        m = self.period(outputs)
        for _ in range(n - 1):
            m = self.period(outputs)
        return m


def _direct(cfg: StandConfig) -> Harness:
    st = SimulatedStand(cfg)
    io = DirectIo(st)

    def estop(ok: bool) -> None:
        io.estop_ok = ok

    return Harness(st, io, lambda t: None, lambda t: None, estop, lambda: None)


def _can(cfg: StandConfig, transport: str = "virtual") -> Harness:
    from airspring_rt.app.simrig import build_sim_can

    st = SimulatedStand(cfg)
    rig = build_sim_can(cfg, st, transport=transport)  # type: ignore[arg-type]

    def before(t: int) -> None:
        rig.before_cycle(t)

    def estop(ok: bool) -> None:
        rig.ecus.estop_ok = ok

    return Harness(st, rig.io, before, rig.ecus.receive, estop, rig.close)


def _make(kind: str, cfg: StandConfig) -> Harness:
    if kind == "direct":
        return _direct(cfg)
    if kind == "canopen":
        from tests.conftest import canopen_cfg

        return _can(canopen_cfg(), "inprocess")
    return _can(cfg, "inprocess" if kind == "can-inprocess" else "virtual")


@pytest.fixture(params=PORTS)
def rig(request: pytest.FixtureRequest, sim_cfg: StandConfig) -> Iterator[Harness]:
    h = _make(request.param, sim_cfg)
    # the nodes boot and report "operational" in their next heartbeat (100 ms)
    h.run(_balance(h), 40)
    yield h
    h.close()


@pytest.fixture(params=PORTS)
def fresh(request: pytest.FixtureRequest, sim_cfg: StandConfig) -> Iterator[Harness]:
    """A harness that has not exchanged anything yet."""
    h = _make(request.param, sim_cfg)
    yield h
    h.close()


def _balance(h: Harness) -> Outputs:
    from sim_plant.model import balancing_valve_opening

    x = balancing_valve_opening(h.stand.params, h.stand.state.pressure_abs_pa)
    return Outputs(
        valve_opening=x, valve_enable=True, bleed_energised=False, supply_isolation_open=True
    )


def test_readings_match_the_plant(rig: Harness) -> None:
    m = rig.run(_balance(rig), 10)
    cfg = rig.stand.cfg
    h = ph.height_from_voltage_m(cfg, m.height_v)
    assert h == pytest.approx(rig.stand.state.height_m, abs=0.002 * IN_M)
    p_true = rig.stand.state.pressure_abs_pa - cfg.air.atmospheric_pressure_abs_pa
    assert m.spring_pressure_gauge_pa == pytest.approx(p_true, abs=0.2 * PSI_PA)
    assert m.supply_pressure_gauge_pa == pytest.approx(cfg.supply.pressure_gauge_pa, abs=2 * PSI_PA)
    assert m.nodes_ok and m.height_valid and m.pressure_valid and m.estop_ok and m.zone_clear
    assert m.height_age_ns <= cfg.control.period_ns


def test_commands_reach_the_actuators(rig: Harness) -> None:
    rig.run(
        Outputs(valve_opening=0.3, valve_enable=True, bleed_energised=True, exciter_enable=True), 3
    )
    assert rig.stand.inputs.valve_command == pytest.approx(0.3, abs=1e-4)
    assert rig.stand.inputs.bleed_open is False and rig.stand.exciter_enabled
    m = rig.run(Outputs(valve_opening=0.3, valve_enable=True, bleed_energised=True), 30)
    assert m.bleed_closed and m.valve_position == pytest.approx(0.3, abs=0.01)


def test_safe_outputs_vent_and_close(rig: Harness) -> None:
    rig.run(
        Outputs(valve_opening=0.3, valve_enable=True, bleed_energised=True, exciter_enable=True), 3
    )
    rig.run(Outputs.safe(), 3)
    assert rig.stand.inputs.valve_command == 0.0
    assert rig.stand.inputs.bleed_open and not rig.stand.exciter_enabled


@pytest.mark.parametrize(
    ("node", "flag"), [("adc", "adc_node_ok"), ("valve", "valve_node_ok"), ("io", "io_node_ok")]
)
def test_silent_node_is_detected_within_its_timeout(rig: Harness, node: str, flag: str) -> None:
    """Lost within the 300 ms heartbeat timeout plus one period; readings stay finite;
    back when the node returns."""
    out = _balance(rig)
    rig.run(out, 5)
    rig.stand.faults.set(f"{node}_node_silent")
    bound = 300_000_000 // rig.stand.cfg.control.period_ns + 2
    lost_after = None
    for k in range(bound + 5):
        m = rig.period(out)
        if not getattr(m, flag) and lost_after is None:
            lost_after = k
    assert lost_after is not None and lost_after <= bound
    assert not m.nodes_ok
    assert m.height_v == m.height_v  # not NaN
    if node == "valve":
        assert rig.stand.inputs.valve_command == 0.0  # the dead positioner closes the valve
    if node == "io":
        assert rig.stand.inputs.bleed_open and not rig.stand.exciter_enabled
    rig.stand.faults.clear(f"{node}_node_silent")
    m = rig.run(Outputs.safe(), 120)
    assert getattr(m, flag)


def test_stale_measurements_are_flagged_fast(rig: Harness) -> None:
    """Height data older than 5 periods is not valid any more, before the node is declared lost."""
    out = _balance(rig)
    rig.run(out, 5)
    rig.stand.faults.set("adc_node_silent")
    m = rig.run(out, 7)
    assert m.height_age_ns >= 5 * rig.stand.cfg.control.period_ns


def test_estop_and_open_sensor_reach_the_controller(rig: Harness) -> None:
    out = _balance(rig)
    rig.run(out, 3)
    rig.set_estop(False)
    m = rig.run(out, 2)
    assert not m.estop_ok
    rig.stand.faults.set("height_sensor_open")
    m = rig.run(out, 2)
    assert not m.height_valid


def _set_spring_pressure(stand: SimulatedStand, gauge_pa: float) -> None:
    stand.state = dataclasses.replace(
        stand.state, pressure_abs_pa=gauge_pa + stand.params.atmospheric_pressure_abs_pa
    )


def test_a_clean_run_has_no_integrity_events(rig: Harness) -> None:
    m = rig.run(_balance(rig), 30)
    assert m.io_errors == m.foreign_frames == m.alive_anomalies == m.node_rx_errors == 0
    assert m.valve_faults == 0 and m.bus_ok and m.nodes_ok


def test_isolation_valve_is_closed_unless_commanded_open(rig: Harness) -> None:
    out = _balance(rig)
    shut = dataclasses.replace(out, supply_isolation_open=False)  # the default
    assert Outputs().supply_isolation_open is False
    m = rig.run(shut, 3)
    assert not m.supply_isolation_open and not rig.stand.inputs.supply_isolation_open
    rig.period(out)
    assert rig.stand.inputs.supply_isolation_open  # the plant takes it within one period
    m = rig.run(out, 2)
    assert m.supply_isolation_open  # and the feedback reports it one period later
    m = rig.run(Outputs.safe(), 3)
    assert not m.supply_isolation_open and not rig.stand.inputs.supply_isolation_open


def test_dead_io_node_closes_the_isolation_valve(rig: Harness) -> None:
    out = _balance(rig)
    rig.run(out, 3)
    rig.stand.faults.set("io_node_silent")
    rig.run(out, 3)
    assert not rig.stand.inputs.supply_isolation_open and rig.stand.inputs.bleed_open


def test_pressure_switch_reads_the_spring_against_the_personnel_pressure(rig: Harness) -> None:
    setpoint = rig.stand.cfg.limits.personnel_pressure_gauge_pa
    out = Outputs(bleed_energised=True)  # sealed, valve closed: the pressure stays put
    assert rig.run(out, 2).pressure_switch_high  # at height: ≈75 psig
    readings = []
    for psi in (-1.0, -0.25, 0.25, -0.25, -1.0):
        _set_spring_pressure(rig.stand, setpoint + psi * PSI_PA)
        readings.append(rig.run(out, 3).pressure_switch_high)
    assert readings == [False, False, True, True, False]  # up at 20 psig, down at 19.5 psig
    rig.stand.faults.set("pressure_switch_stuck_low")
    _set_spring_pressure(rig.stand, setpoint + 30 * PSI_PA)
    assert not rig.run(out, 3).pressure_switch_high
    rig.stand.faults.clear("pressure_switch_stuck_low")
    assert rig.run(out, 3).pressure_switch_high


def test_nothing_received_reads_fail_safe(fresh: Harness) -> None:
    """Every node silent from the start: no source has ever reported, every port reads the
    fail-safe values (Measurements.never): not ok, infinitely old, isolation closed, the
    pressure switch above, E-stop and zone not ok, relief open."""
    for node in ("adc", "valve", "io"):
        fresh.stand.faults.set(f"{node}_node_silent")
    m = fresh.run(_balance(fresh), 10)
    never = Measurements.never(m.t_ns)
    for name in ("supply_isolation_open", "pressure_switch_high", "estop_ok", "zone_clear",
                 "relief_open", "bleed_closed", "exciter_on", "height_valid", "pressure_valid",
                 "supply_pressure_valid", "adc_node_ok", "valve_node_ok", "io_node_ok",
                 "nodes_ok", "height_age_ns", "valve_age_ns", "io_age_ns", "valve_faults",
                 "foreign_frames", "node_rx_errors"):  # fmt: skip
        assert getattr(m, name) == getattr(never, name), name
    assert m.height_age_ns == AGE_NEVER_NS


def test_no_instrument_air_is_a_valve_fault(rig: Harness) -> None:
    rig.stand.faults.set("supply_lost")
    m = rig.run(_balance(rig), 5)
    assert m.valve_faults & VALVE_FAULT_NO_SUPPLY


def test_supply_valve_stuck_open_is_reported_stuck(rig: Harness) -> None:
    out = Outputs(valve_opening=0.0, valve_enable=True, bleed_energised=False)
    rig.run(out, 10)
    rig.stand.faults.set("supply_valve_stuck_open", 0.5)
    stuck_at = None
    for k in range(150):
        m = rig.period(out)
        if m.valve_faults & VALVE_FAULT_STUCK and stuck_at is None:
            stuck_at = k
    assert m.valve_position == pytest.approx(0.5, abs=0.01)
    # the stem travels (~13 periods), then 200 ms of no motion: the same rule on every port
    assert stuck_at is not None and 50 <= stuck_at <= 90
    assert m.valve_faults == VALVE_FAULT_STUCK


@pytest.mark.parametrize("fault", ["bleed_stuck_closed", "isolation_stuck_open"])
def test_stuck_discretes_are_reported_as_they_are(rig: Harness, fault: str) -> None:
    rig.stand.faults.set(fault)
    m = rig.run(Outputs.safe(), 4)
    if fault == "bleed_stuck_closed":
        assert m.bleed_closed and not rig.stand.inputs.bleed_open
    else:
        assert m.supply_isolation_open and rig.stand.inputs.supply_isolation_open


def test_height_sensor_faults_read_the_same_through_every_port(rig: Harness) -> None:
    cfg = rig.stand.cfg
    gain = cfg.sensors.potentiometer.gain_v_per_m
    out = Outputs(bleed_energised=True)  # sealed: the vehicle stays put
    base = rig.run(out, 5).height_v
    rig.stand.faults.set("height_sensor_jump", 0.05 * IN_M)
    m = rig.run(out, 3)
    assert m.height_v - base == pytest.approx(0.05 * IN_M * gain, abs=0.01)
    assert m.height_valid
    rig.stand.faults.clear("height_sensor_jump")
    rig.stand.faults.set("height_sensor_drift", 0.1 * IN_M)  # per second
    m = rig.run(out, 125)  # 0.5 s
    assert m.height_v - base == pytest.approx(0.05 * IN_M * gain, abs=0.02)
    rig.stand.faults.clear("height_sensor_drift")
    rig.stand.faults.set("height_sensor_jump", -10 * IN_M)  # to the rail: flagged
    assert not rig.run(out, 3).height_valid


def test_pressure_sensor_stuck_reads_the_same_through_every_port(rig: Harness) -> None:
    rig.stand.faults.set("pressure_sensor_stuck", 0.0)  # a transducer valve left shut
    m = rig.run(_balance(rig), 3)
    assert m.spring_pressure_gauge_pa <= 0.1 * PSI_PA and m.pressure_valid
    rig.stand.faults.set("pressure_sensor_stuck", 50 * PSI_PA)
    m = rig.run(_balance(rig), 3)
    assert m.spring_pressure_gauge_pa == pytest.approx(50 * PSI_PA, abs=0.2 * PSI_PA)
