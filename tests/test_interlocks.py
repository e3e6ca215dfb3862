"""The interlock table: complete, declarative, each predicate true and false where it should be,
debounce, clear rules, the highest action wins, and loop_overrun's late-cycle rate (the
scenario action ``stall`` covers its gap rule end to end:
tests/scenarios/safety/loop_overrun.yaml)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from airspring_rt.config import StandConfig
from airspring_rt.cycle import ControlCycle, State
from airspring_rt.interlocks import (
    NAMES,
    REACTIONS,
    TABLE,
    WHY,
    Action,
    ClearRule,
    Derived,
    InterlockBank,
    InterlockParams,
)
from airspring_rt.io import Measurements, Outputs
from tests.conftest import IN_M, PSI_PA

FIXED = (
    "estop", "personnel_zone", "overpressure", "travel_limit", "exciter_window", "height_sensor",
    "pressure_sensor", "node_lost", "valve_no_effect", "bleed_capacity", "supply_pressure_low",
    "loop_overrun",
)  # fmt: skip


def _params(cfg: StandConfig) -> InterlockParams:
    return InterlockParams.from_config(cfg, 50.0 - 10.0 / IN_M * 0.45 * IN_M)


def _m(**kw: object) -> Measurements:
    base: dict[str, object] = dict(
        t_ns=0, height_v=50.0, pot_supply_v=100.0, spring_pressure_gauge_pa=75 * PSI_PA,
        supply_pressure_gauge_pa=300 * PSI_PA, valve_position=0.05, bleed_closed=False,
        estop_ok=True, zone_clear=True, relief_open=False, exciter_on=False,
    )  # fmt: skip
    base.update(kw)
    return Measurements(**base)  # type: ignore[arg-type]


def test_table_names_are_the_fixed_ones_and_complete() -> None:
    assert NAMES == FIXED
    for il in TABLE:
        assert WHY.get(il.name)
        assert il.reason and il.bound_ns >= il.debounce_ns
        assert il.action in REACTIONS
    assert Action.WARN < Action.WITHDRAW_EXCITER < Action.HOLD < Action.VENT
    assert REACTIONS[Action.VENT] == Outputs.safe()  # de-energised = vent
    hold = REACTIONS[Action.HOLD]
    assert hold is not None and not hold.bleed_open and not hold.valve_enable
    # the safety-critical ones vent and latch
    for name in ("estop", "personnel_zone", "overpressure", "node_lost"):
        il = TABLE[NAMES.index(name)]
        assert il.action is Action.VENT and il.clear is ClearRule.ON_RESET and il.debounce_ns < 20e6


@pytest.mark.parametrize(
    ("name", "m", "d", "expected"),
    [
        ("estop", {"estop_ok": False}, {}, True),
        ("estop", {}, {}, False),
        ("personnel_zone", {"zone_clear": False}, {}, True),  # 75 psig
        ("personnel_zone", {"zone_clear": False, "spring_pressure_gauge_pa": 5 * PSI_PA}, {},
         False),
        # armed with a vehicle that needs more than 20 psig, even before the pressure is there
        ("personnel_zone", {"zone_clear": False, "spring_pressure_gauge_pa": 5 * PSI_PA},
         {"armed": True}, True),
        ("personnel_zone", {"zone_clear": False, "spring_pressure_gauge_pa": 5 * PSI_PA},
         {"armed": True, "weight_est_n": 8000 * 4.448}, False),
        ("personnel_zone", {"zone_clear": False, "pressure_valid": False,
                            "spring_pressure_gauge_pa": 0.0}, {}, True),
        ("overpressure", {"spring_pressure_gauge_pa": 196 * PSI_PA}, {}, True),
        ("overpressure", {"spring_pressure_gauge_pa": 190 * PSI_PA}, {}, False),
        ("overpressure", {"relief_open": True}, {}, True),
        ("travel_limit", {}, {"dh_m": 0.41 * IN_M}, True),
        ("travel_limit", {}, {"dh_m": -0.41 * IN_M}, False),  # still lifting off the stops
        ("travel_limit", {}, {"dh_m": -0.41 * IN_M, "airborne": True}, True),
        ("exciter_window", {}, {"dh_m": 0.26 * IN_M}, True),
        ("exciter_window", {}, {"dh_m": -0.24 * IN_M}, False),
        ("height_sensor", {"height_valid": False}, {}, True),
        ("height_sensor", {"height_v": 0.0}, {}, True),  # rail
        ("height_sensor", {}, {"frozen_cycles": 1000, "frozen_moved": False}, False),
        ("height_sensor", {}, {"frozen_cycles": 1000, "frozen_moved": True}, True),
        ("pressure_sensor", {"pressure_valid": False}, {}, True),
        ("pressure_sensor", {"spring_pressure_gauge_pa": -5 * PSI_PA}, {}, True),
        ("pressure_sensor", {}, {"implausible_cycles": 1000}, True),
        ("pressure_sensor", {}, {}, False),
        ("node_lost", {"valve_node_ok": False, "nodes_ok": False}, {}, True),
        ("node_lost", {"height_age_ns": 150_000_000}, {}, True),
        ("node_lost", {"height_age_ns": 8_000_000}, {}, False),
        ("valve_no_effect", {"t_ns": 2_000_000_000}, {"valve_window_start_ns": 0}, True),
        ("valve_no_effect", {"t_ns": 500_000_000}, {"valve_window_start_ns": 0}, False),
        ("bleed_capacity", {}, {"controlling": True, "valve_shut": True,
                                "height_error_m": 0.03 * IN_M, "rising_m": 0.003 * IN_M}, True),
        ("bleed_capacity", {}, {"controlling": True, "valve_shut": True,
                                "height_error_m": 0.03 * IN_M, "rising_m": 0.0}, False),
        ("bleed_capacity", {}, {"controlling": True, "weight_rate_n_s": -3000.0 * 4.448,
                                "followable_n_s": 700 * 4.448}, True),
        ("supply_pressure_low", {"supply_pressure_gauge_pa": 200 * PSI_PA}, {}, True),
        ("supply_pressure_low", {"supply_pressure_valid": False}, {}, True),
        ("supply_pressure_low", {}, {}, False),
        ("loop_overrun", {}, {"overruns": 50}, True),
        ("loop_overrun", {}, {"dt_ns": 150_000_000}, True),
        ("loop_overrun", {}, {"overruns": 10, "dt_ns": 4_000_000}, False),
    ],
)  # fmt: skip
def test_predicate(
    sim_cfg: StandConfig, name: str, m: dict[str, object], d: dict[str, object], expected: bool
) -> None:
    p = _params(sim_cfg)
    il = TABLE[NAMES.index(name)]
    derived = dataclasses.replace(Derived(), **d)  # type: ignore[arg-type]
    assert il.predicate(_m(**m), derived, p) is expected


def test_debounce_clear_rules_and_highest_action(sim_cfg: StandConfig) -> None:
    p = _params(sim_cfg)
    bank = InterlockBank(p)
    d = Derived(armed=True, controlling=True, airborne=True)
    period = p.period_ns
    # overpressure has a 12 ms debounce: not before, yes at 12 ms
    hi = _m(spring_pressure_gauge_pa=197 * PSI_PA)
    assert bank.evaluate(0, hi, d) == ()
    assert bank.evaluate(2 * period, hi, d) == ()
    ev = bank.evaluate(3 * period, hi, d)
    assert [e.name for e in ev] == ["overpressure"] and ev[0].kind == "trip"
    assert ev[0].values[0] == ("spring_pressure_gauge_pa", 197 * PSI_PA)
    assert "psig" in ev[0].detail
    assert bank.highest is Action.VENT
    # on_reset: stays after the condition clears, until a reset
    ok = _m()
    assert bank.evaluate(4 * period, ok, d) == ()
    assert bank.active_names == ("overpressure",)
    # exciter_window (when_clear) comes and goes by itself; highest stays vent
    d.dh_m = 0.3 * IN_M
    assert [e.name for e in bank.evaluate(5 * period, ok, d)] == ["exciter_window"]
    assert bank.highest is Action.VENT
    d.dh_m = 0.0
    assert [e.kind for e in bank.evaluate(6 * period, ok, d)] == ["clear"]
    # reset clears the on-reset trip whose condition has gone
    assert bank.blocking_reset() == ()
    assert [e.name for e in bank.reset(7 * period, ok, d)] == ["overpressure"]
    assert bank.highest is Action.NONE and bank.active_names == ()


def test_reset_refused_while_condition_holds(sim_cfg: StandConfig) -> None:
    bank = InterlockBank(_params(sim_cfg))
    d = Derived()
    m = _m(estop_ok=False)
    bank.evaluate(0, m, d)
    assert bank.blocking_reset() == ("estop",)
    assert bank.reset(1, m, d) == ()
    assert bank.active_names == ("estop",)


def test_never_clear_rule(sim_cfg: StandConfig) -> None:
    p = _params(sim_cfg)
    table = (dataclasses.replace(TABLE[0], clear=ClearRule.NEVER),)
    bank = InterlockBank(p, table)
    d = Derived()
    bank.evaluate(0, _m(estop_ok=False), d)
    bank.evaluate(1, _m(), d)
    assert bank.blocking_reset() == ("estop",)
    assert bank.reset(2, _m(), d) == ()


class _FakeIo:
    """An IoPort returning fixed healthy measurements at height (no plant)."""

    def __init__(self) -> None:
        self.written: list[Outputs] = []

    def read(self, now_ns: int) -> Measurements:
        return _m(t_ns=now_ns)

    def write(self, outputs: Outputs, now_ns: int) -> None:
        self.written.append(outputs)


def _cycle(cfg: StandConfig) -> tuple[ControlCycle, _FakeIo]:
    io = _FakeIo()
    return ControlCycle(cfg, io, lambda: 0), io


def test_loop_overrun_rate(sim_cfg: StandConfig) -> None:
    """Isolated late cycles are tolerated; a fifth of a second's cycles late trips loop_overrun
    (vent)."""
    from airspring_rt.cycle import Command, CommandKind

    c, io = _cycle(sim_cfg)
    period = sim_cfg.control.period_ns
    t = 0
    c.run(t, [Command(CommandKind.ARM)])
    assert c.state is State.ARMED
    tripped_at = None
    for _ in range(1, 400):
        t += 2 * period if _ % 100 == 0 else period  # one late cycle in 100: fine
        r = c.run(t)
        assert "loop_overrun" not in r.trips
    for late in range(1, 61):
        t += 2 * period
        r = c.run(t)
        if r.trips and tripped_at is None:
            tripped_at = late
            assert r.trips == ("loop_overrun",) and r.state is State.FAULT
            assert io.written[-1] == Outputs.safe()
    # 50 in the window: it still holds some of the isolated ones, so a few less new ones
    assert tripped_at is not None and 45 <= tripped_at <= 50


def test_loop_stall_trips_at_once(sim_cfg: StandConfig) -> None:
    c, _ = _cycle(sim_cfg)
    c.run(0)
    r = c.run(200_000_000)  # 200 ms without a cycle
    assert r.trips == ("loop_overrun",)
    ev = r.safety_events[0]
    assert ev.kind == "trip" and ev.name == "loop_overrun" and "dt_s=0.2" in ev.detail


def test_port_exception_becomes_node_lost(sim_cfg: StandConfig) -> None:
    class Boom(_FakeIo):
        def read(self, now_ns: int) -> Measurements:
            raise RuntimeError("cable cut")

    io = Boom()
    c = ControlCycle(sim_cfg, io, lambda: 0)
    r = c.run(0)
    assert r.state is State.FAULT and r.trips == ("node_lost",)
    assert io.written[-1] == Outputs.safe()
    assert "cable cut" in r.safety_events[0].detail
    assert math.isnan(r.height_m)
