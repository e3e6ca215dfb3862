"""One contract for every implementation of the cycle's I/O boundary (python-can's
back-to-back habit): the in-memory simulated stand (``io: direct``) and the CAN driver against
the simulated nodes on python-can's ``virtual`` bus (``io: can``, the daemon's embedded
default) and on the copy-free in-process bus (``io: can`` in lockstep). Each behaviour is
stated once and must hold for all three; the bounds are in control periods (4 ms).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import pytest

from airspring_rt import physics as ph
from airspring_rt.config import StandConfig
from airspring_rt.io import IoPort, Measurements, Outputs
from sim_plant.stand import DirectIo, SimulatedStand
from tests.conftest import IN_M, PSI_PA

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


@pytest.fixture(params=["direct", "can", "can-inprocess"])
def rig(request: pytest.FixtureRequest, sim_cfg: StandConfig) -> Iterator[Harness]:
    if request.param == "direct":
        h = _direct(sim_cfg)
    else:
        h = _can(sim_cfg, "inprocess" if request.param == "can-inprocess" else "virtual")
    # the nodes boot and report "operational" in their next heartbeat (100 ms)
    h.run(_balance(h), 40)
    yield h
    h.close()


def _balance(h: Harness) -> Outputs:
    from sim_plant.model import balancing_valve_opening

    x = balancing_valve_opening(h.stand.params, h.stand.state.pressure_abs_pa)
    return Outputs(valve_opening=x, valve_enable=True, bleed_energised=False)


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
