"""The interlock table: complete, declarative, each predicate true and false where it should be,
debounce, clear rules and hysteresis, the highest action wins, pre-arm checks derived from the
rows, reactions shaped by the situation, and loop_overrun's late-cycle rate (the scenario action
``stall`` covers its gap rule end to end: tests/scenarios/safety/loop_overrun.yaml)."""

from __future__ import annotations

import dataclasses
import math

import pytest

from airspring_rt.commands import Command, CommandKind
from airspring_rt.config import StandConfig
from airspring_rt.cycle import ControlCycle, State
from airspring_rt.io import Outputs
from airspring_rt.safety.actions import (
    BASE_REACTION,
    CONTEXT_RULES,
    HOLD_OUTPUTS,
    VENT_OUTPUTS,
    Action,
    Arming,
    ClearRule,
    Context,
    Reaction,
    choose_reaction,
    isolation_open,
)
from airspring_rt.safety.bank import InterlockBank
from airspring_rt.safety.estimators import Derived, Estimators
from airspring_rt.safety.params import SafetyParams
from airspring_rt.safety.table import NAMES, build_table
from tests.conftest import IN_M, LB_N, PSI_PA
from tests.fakes import EchoIo, healthy


def _params(cfg: StandConfig) -> SafetyParams:
    return SafetyParams.from_config(cfg)


def test_table_names_and_rows_are_complete(sim_cfg: StandConfig) -> None:
    table = build_table(_params(sim_cfg))
    assert tuple(il.name for il in table) == NAMES
    assert len(set(NAMES)) == len(NAMES)
    for il in table:
        assert il.reason and il.why and il.condition, il.name
        assert il.bound_ns >= il.debounce_ns, il.name
        assert il.action in BASE_REACTION
    assert (
        Action.WARN < Action.WITHDRAW_EXCITER < Action.DAMP < Action.HOLD < Action.LAND
        < Action.VENT
    )  # fmt: skip
    assert Outputs.safe() == VENT_OUTPUTS  # de-energised = vent
    assert not HOLD_OUTPUTS.bleed_open and not HOLD_OUTPUTS.valve_enable
    assert not HOLD_OUTPUTS.supply_isolation_open
    by = {il.name: il for il in table}
    # the people- and stop-protecting rows run in every state and latch
    for name in ("estop", "personnel_zone", "overpressure", "travel_limit", "node_lost"):
        il = by[name]
        assert il.action.latches and il.clear is ClearRule.ON_RESET and il.debounce_ns < 25e6
        assert il.scope.value == "always", name
    # every decoded node flag is read by some row
    for name in ("valve_fault", "bleed_feedback", "isolation_feedback", "exciter_feedback",
                 "pressure_switch", "bus_integrity"):  # fmt: skip
        assert name in by
    # rows that blind the loop say so (the reactions that damp or land need a trusted loop)
    for name in ("height_sensor", "pressure_sensor", "gas_balance", "valve_feedback", "node_lost",
                 "bus_integrity", "loop_overrun"):  # fmt: skip
        assert not by[name].trusts_control, name


def _d(**kw: object) -> Derived:
    d = Derived(t_ns=10**10, pressure_unproven=False)
    return dataclasses.replace(d, **kw)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("name", "m", "d", "expected"),
    [
        ("estop", {"estop_ok": False}, {}, True),
        ("estop", {}, {}, False),
        ("personnel_zone", {"zone_clear": False}, {}, True),  # 75 psig
        ("personnel_zone", {"zone_clear": False, "spring_pressure_gauge_pa": 5 * PSI_PA,
                            "pressure_switch_high": False}, {}, False),
        # the switch reads above while the transducer reads low: above counts
        ("personnel_zone", {"zone_clear": False, "spring_pressure_gauge_pa": 0.0,
                            "pressure_switch_high": True}, {}, True),
        # a pressure nobody can prove counts as above
        ("personnel_zone", {"zone_clear": False, "spring_pressure_gauge_pa": 0.0,
                            "pressure_switch_high": False}, {"pressure_unproven": True}, True),
        # armed with a vehicle that needs more than 20 psig, before the pressure is there
        ("personnel_zone", {"zone_clear": False, "spring_pressure_gauge_pa": 5 * PSI_PA,
                            "pressure_switch_high": False}, {"armed": True}, True),
        ("personnel_zone", {"zone_clear": False, "spring_pressure_gauge_pa": 5 * PSI_PA,
                            "pressure_switch_high": False},
         {"armed": True, "weight_known_n": 8000 * LB_N}, False),
        ("overpressure", {"spring_pressure_gauge_pa": 196 * PSI_PA}, {}, True),
        ("overpressure", {"spring_pressure_gauge_pa": 190 * PSI_PA}, {}, False),
        ("overpressure", {"relief_open": True}, {}, True),
        ("travel_limit", {}, {"dh_m": 0.41 * IN_M}, True),
        ("travel_limit", {}, {"dh_m": -0.41 * IN_M}, False),  # lifting off the stops
        ("travel_limit", {}, {"dh_m": -0.41 * IN_M, "airborne": True}, True),
        ("exciter_window", {}, {"dh_m": 0.26 * IN_M, "exciter_requested": True}, True),
        ("exciter_window", {}, {"dh_m": 0.26 * IN_M}, False),  # no exciter: no trip
        ("exciter_window", {}, {"dh_m": -0.24 * IN_M, "exciter_requested": True}, False),
        ("exciter_window", {"exciter_on": True}, {"envelope_m": 0.3 * IN_M}, True),
        ("height_sensor", {"height_valid": False}, {}, True),
        ("height_sensor", {"height_v": 0.0}, {}, True),  # rail
        ("height_sensor", {}, {"height_stuck_cycles": 1000}, True),
        ("height_sensor", {}, {"height_stuck_cycles": 10}, False),
        ("height_sensor", {}, {"height_jumped": True}, True),
        ("height_sensor", {}, {"float_static_cycles": 1000}, True),
        ("pressure_sensor", {"pressure_valid": False}, {}, True),
        ("pressure_sensor", {"spring_pressure_gauge_pa": -5 * PSI_PA}, {}, True),
        ("pressure_sensor", {}, {"pressure_stuck_cycles": 1000}, True),
        ("pressure_sensor", {}, {}, False),
        ("gas_balance", {}, {"gas_ratio": 4.5}, True),  # alone, far beyond
        ("gas_balance", {}, {"gas_ratio": 1.5, "weight_est_n": 41500 * LB_N}, False),  # a leak
        ("gas_balance", {}, {"gas_ratio": 1.5, "weight_est_n": 41500 * LB_N,
                             "weight_rate_est_n_s": 300 * LB_N}, True),  # and the load moves
        ("gas_balance", {}, {"gas_ratio_long": 1.5, "weight_est_n": 41500 * LB_N,
                             "weight_rate_est_n_s": -300 * LB_N}, True),
        ("gas_balance", {}, {"gas_ratio": 0.9, "weight_est_n": 41500 * LB_N,
                             "weight_rate_est_n_s": 300 * LB_N}, False),  # a weight change
        ("force_balance", {}, {"weight_bad_since_ns": 10**10 - 400_000_000}, True),
        ("force_balance", {}, {"weight_bad_since_ns": 10**10 - 100_000_000}, False),
        ("node_lost", {"valve_node_ok": False, "nodes_ok": False}, {}, True),
        ("node_lost", {"height_age_ns": 150_000_000}, {}, True),
        ("node_lost", {"height_age_ns": 8_000_000}, {}, False),
        ("bus_integrity", {}, {"foreign_frames": 3}, True),
        ("bus_integrity", {}, {"alive_anomalies": 11}, True),
        ("bus_integrity", {}, {"node_rx_errors": 51}, True),
        ("bus_integrity", {}, {"foreign_frames": 2, "alive_anomalies": 10}, False),
        ("valve_feedback", {}, {"valve_bad_since_ns": 10**10 - 400_000_000}, True),
        ("valve_feedback", {}, {"valve_bad_since_ns": 10**10 - 100_000_000}, False),
        ("valve_fault", {"valve_faults": 1}, {}, True),
        ("valve_fault", {}, {}, False),
        ("bleed_feedback", {}, {"bleed_bad_since_ns": 10**10 - 300_000_000}, True),
        ("isolation_feedback", {}, {"isolation_bad_since_ns": 10**10 - 300_000_000}, True),
        ("exciter_feedback", {}, {"exciter_bad_since_ns": 10**10 - 300_000_000}, True),
        ("leak", {}, {"leak_m2_s": 1e-4 * IN_M**2}, True),  # 0.67 K_N
        ("leak", {}, {"leak_m2_s": 2e-5 * IN_M**2}, False),
        ("weight_change", {}, {"weight_warn_since_ns": 10**10 - 2_500_000_000}, True),
        ("bleed_capacity", {}, {"controlling": True, "flow_command_kg_s": 0.0,
                                "height_error_m": 0.2 * IN_M, "dh_m": 0.2 * IN_M,
                                "slow_rate_m_s": 0.01 * IN_M}, True),
        ("bleed_capacity", {}, {"controlling": True, "flow_command_kg_s": 0.0,
                                "height_error_m": 0.03 * IN_M, "dh_m": 0.03 * IN_M,
                                "slow_rate_m_s": 0.001 * IN_M}, False),  # not toward the window
        ("bleed_capacity", {}, {"controlling": True, "drain_rise_m": 0.3 * IN_M}, True),
        ("supply_pressure_low", {"supply_pressure_gauge_pa": 200 * PSI_PA}, {}, True),
        ("supply_pressure_low", {"supply_pressure_valid": False}, {}, True),
        ("supply_pressure_low", {}, {}, False),
        ("loop_overrun", {}, {"overruns": 50}, True),
        ("loop_overrun", {}, {"dt_ns": 150_000_000}, True),
        ("loop_overrun", {}, {"overruns": 10, "dt_ns": 4_000_000}, False),
        ("pressure_switch", {}, {"switch_disagree_ns": 10**10 - 300_000_000}, True),
    ],
)  # fmt: skip
def test_predicate(
    sim_cfg: StandConfig, name: str, m: dict[str, object], d: dict[str, object], expected: bool
) -> None:
    p = _params(sim_cfg)
    il = build_table(p)[NAMES.index(name)]
    assert il.predicate(healthy(**m), _d(**d), p) is expected


def test_debounce_clear_rules_and_highest_action(sim_cfg: StandConfig) -> None:
    p = _params(sim_cfg)
    bank = InterlockBank(p)
    d = _d(armed=True, controlling=True, airborne=True, exciter_requested=True)
    period = p.period_ns
    # overpressure has a 12 ms debounce: not before, yes at 12 ms
    hi = healthy(spring_pressure_gauge_pa=197 * PSI_PA)
    assert bank.evaluate(0, hi, d) == ()
    assert bank.evaluate(2 * period, hi, d) == ()
    ev = bank.evaluate(3 * period, hi, d)
    assert [e.name for e in ev] == ["overpressure"] and ev[0].kind == "trip"
    assert ev[0].values[0] == ("spring_pressure_gauge_pa", 197 * PSI_PA)
    assert "psig" in ev[0].detail
    assert bank.highest is Action.VENT and bank.control_trusted
    # on_reset: stays after the condition clears, until a reset
    ok = healthy()
    assert bank.evaluate(4 * period, ok, d) == ()
    assert bank.active_names == ("overpressure",)
    # exciter_window (when_clear, with hysteresis and a clear time)
    d.dh_m = 0.3 * IN_M
    d.envelope_m = 0.3 * IN_M
    assert [e.name for e in bank.evaluate(5 * period, ok, d)] == ["exciter_window"]
    assert bank.highest is Action.VENT
    d.dh_m = 0.24 * IN_M  # inside the window but not inside the hysteresis: stays
    d.envelope_m = 0.24 * IN_M
    assert bank.evaluate(6 * period, ok, d) == ()
    assert bank.evaluate(6 * period + 10**9, ok, d) == ()
    d.dh_m = 0.1 * IN_M
    d.envelope_m = 0.1 * IN_M
    t = 7 * period + 10**9
    assert bank.evaluate(t, ok, d) == ()  # clear must hold 0.5 s
    assert [e.kind for e in bank.evaluate(t + 500_000_000, ok, d)] == ["clear"]
    # reset clears the on-reset trip whose condition has gone
    assert bank.blocking_reset() == ()
    assert [e.name for e in bank.reset(t + 10**9, ok, d)] == ["overpressure"]
    assert bank.highest is Action.NONE and bank.active_names == ()


def test_exciter_window_does_not_chatter_at_its_threshold(sim_cfg: StandConfig) -> None:
    """Hovering about the window edge for 0.3 s (the issue saw 11 edges) gives one trip."""
    p = _params(sim_cfg)
    bank = InterlockBank(p)
    d = _d(armed=True, controlling=True, airborne=True, exciter_requested=True)
    edges = []
    for k in range(75):
        x = (0.25 + (0.001 if k % 2 else -0.001)) * IN_M
        d.dh_m = x
        d.envelope_m = x
        edges += bank.evaluate(k * p.period_ns, healthy(), d)
    assert [e.kind for e in edges] == ["trip"]


def test_reset_refused_while_condition_holds(sim_cfg: StandConfig) -> None:
    bank = InterlockBank(_params(sim_cfg))
    d = _d()
    m = healthy(estop_ok=False)
    bank.evaluate(0, m, d)
    assert bank.blocking_reset() == ("estop",)
    assert bank.reset(1, m, d) == ()
    assert bank.active_names == ("estop",)
    assert not bank.control_trusted


def test_never_clear_rule(sim_cfg: StandConfig) -> None:
    p = _params(sim_cfg)
    table = (dataclasses.replace(build_table(p)[0], clear=ClearRule.NEVER),)
    bank = InterlockBank(p, table)
    d = _d()
    bank.evaluate(0, healthy(estop_ok=False), d)
    bank.evaluate(1, healthy(), d)
    assert bank.blocking_reset() == ("estop",)
    assert bank.reset(2, healthy(), d) == ()


def test_prearm_checks_are_the_rows(sim_cfg: StandConfig) -> None:
    """Every row whose arming rule blocks refuses arming with its own reason; the zone refuses
    with any pressure reading."""
    p = _params(sim_cfg)
    bank = InterlockBank(p)
    d = _d()
    assert bank.prearm_failures(healthy(), d) == ()
    blocks = [il.name for il in bank.table if il.arming is Arming.BLOCKS]
    assert {"estop", "personnel_zone", "height_sensor", "node_lost", "bus_integrity",
            "valve_fault", "supply_pressure_low", "pressure_switch"} <= set(blocks)  # fmt: skip
    got = bank.prearm_failures(
        healthy(zone_clear=False, spring_pressure_gauge_pa=0.0, pressure_switch_high=False), d
    )
    assert len(got) == 1 and got[0].startswith("personnel_zone:")
    assert "heaviest_needs=" in got[0]
    fails = bank.prearm_failures(
        healthy(estop_ok=False, supply_pressure_gauge_pa=100 * PSI_PA, valve_faults=1), d
    )
    assert [f.split(":")[0] for f in fails] == ["estop", "valve_fault", "supply_pressure_low"]


@pytest.mark.parametrize("rule", CONTEXT_RULES)
def test_context_rules_apply(rule: object) -> None:
    from airspring_rt.safety.actions import ContextRule

    assert isinstance(rule, ContextRule)
    ctx = Context(control_trusted=True)
    name = rule.when.lstrip("!")
    setattr(ctx, name, not rule.when.startswith("!"))
    if name != "control_trusted" and rule.action in (Action.HOLD, Action.LAND, Action.DAMP):
        pass
    got, why = choose_reaction(rule.action, ctx)
    assert got is rule.reaction and why == rule.why


def test_hold_during_a_drain_keeps_controlling() -> None:
    assert choose_reaction(Action.HOLD, Context(control_trusted=True))[0] is Reaction.HOLD
    r, why = choose_reaction(Action.HOLD, Context(weight_falling=True, control_trusted=True))
    assert r is Reaction.CONTROL_NO_EXCITER and "drain" in why
    r, _ = choose_reaction(Action.HOLD, Context(pressure_excess=True, control_trusted=True))
    assert r is Reaction.VENT
    assert choose_reaction(Action.LAND, Context(control_trusted=False))[0] is Reaction.VENT
    assert choose_reaction(Action.VENT, Context(control_trusted=True))[0] is Reaction.VENT
    # a drain does not keep a blind loop running: an untrusted hold vents, drain or not
    r, _ = choose_reaction(Action.HOLD, Context(weight_falling=True, control_trusted=False))
    assert r is Reaction.VENT


def test_the_isolation_valve_is_open_only_while_a_trusted_loop_commands_the_valve() -> None:
    """Issue 15 (supply isolation valve), review item 6: the one rule."""
    for armed in (False, True):
        for trusted in (False, True):
            for damping in (False, True):
                k = {"armed": armed, "trusted": trusted, "damping": damping}
                assert not isolation_open(Reaction.VENT, **k)
                assert not isolation_open(Reaction.HOLD, **k)
                assert isolation_open(Reaction.CONTROL, **k) is armed
                assert isolation_open(Reaction.DAMP, **k) is armed
                assert isolation_open(Reaction.CONTROL_NO_EXCITER, **k) is (armed or trusted)
                assert isolation_open(Reaction.LAND, **k) is (trusted and damping)


def _cycle(cfg: StandConfig) -> tuple[ControlCycle, EchoIo]:
    io = EchoIo()
    return ControlCycle(cfg, io, lambda: 0), io


def test_loop_overrun_rate(sim_cfg: StandConfig) -> None:
    """Isolated late cycles are tolerated; a fifth of a second's cycles late trips loop_overrun
    (vent)."""
    c, io = _cycle(sim_cfg)
    period = sim_cfg.control.period_ns
    t = 0
    c.run(t)
    t += period
    c.run(t, [Command(CommandKind.ARM)])
    assert c.state is State.ARMED
    tripped_at = None
    for k in range(1, 400):
        t += 2 * period if k % 100 == 0 else period  # one late cycle in 100: fine
        r = c.run(t)
        assert "loop_overrun" not in r.trips
    for late in range(1, 61):
        t += 2 * period
        r = c.run(t)
        if "loop_overrun" in r.trips and tripped_at is None:
            tripped_at = late
            assert r.state is State.FAULT
            assert io.written[-1] == Outputs.safe()
    assert tripped_at is not None and 45 <= tripped_at <= 50


def test_loop_stall_trips_at_once(sim_cfg: StandConfig) -> None:
    c, _ = _cycle(sim_cfg)
    c.run(0)
    r = c.run(200_000_000)  # 200 ms without a cycle
    assert r.trips == ("loop_overrun",)
    ev = next(e for e in r.safety_events if e.kind == "trip")
    assert ev.name == "loop_overrun" and "dt_s=0.2" in ev.detail


def test_port_exception_becomes_node_lost(sim_cfg: StandConfig) -> None:
    class Boom(EchoIo):
        def read(self, now_ns: int) -> object:  # type: ignore[override]
            raise RuntimeError("cable cut")

    io = Boom()
    c = ControlCycle(sim_cfg, io, lambda: 0)  # type: ignore[arg-type]
    r = c.run(0)
    assert r.state is State.FAULT and r.trips == ("node_lost",)
    assert io.written[-1] == Outputs.safe()
    assert "cable cut" in r.safety_events[0].detail
    assert math.isnan(r.height_m)


def test_stage_exception_fails_safe_and_the_loop_goes_on(sim_cfg: StandConfig) -> None:
    """An exception inside a stage (estimators, bank, controller) must not unwind the runner:
    once an estimator overflowed on a starved host and killed the daemon. Now it is a vented,
    latched fault naming the stage, and the next cycles run."""
    c, io = _cycle(sim_cfg)
    period = sim_cfg.control.period_ns
    c.run(0)
    c.run(period, [Command(CommandKind.ARM)])
    assert c.state is State.ARMED

    def boom(*a: object, **k: object) -> object:
        raise OverflowError("math range error")

    real = c._est.update
    c._est.update = boom  # type: ignore[method-assign]
    r = c.run(2 * period)
    assert r.state is State.FAULT and r.trips == ("node_lost",)
    assert io.written[-1] == Outputs.safe()
    assert "cycle stage: OverflowError" in r.safety_events[0].detail
    c._est.update = real  # type: ignore[method-assign]
    r = c.run(3 * period)
    assert r.state is State.FAULT and io.written[-1] == Outputs.safe()


def _bound_run(est: Estimators, seconds: float, t0_ns: int, **kw: object) -> int:
    """Feed a vented, landed stand (transducer and switch both reading low) for ``seconds``."""
    period = 4_000_000
    t = t0_ns
    for _ in range(round(seconds * 1e9 / period)):
        t += period
        fields: dict[str, object] = {
            "spring_pressure_gauge_pa": 0.0, "pressure_switch_high": False,
            "valve_position": 0.0, "height_v": 40.0, **kw,
        }  # fmt: skip
        m = healthy(t, **fields)
        est.update(
            m, period, armed=False, controlling=False, lifting=False, exciter_requested=False,
            last=Outputs.safe(), height_command_m=0.0, flow_command_kg_s=0.0,
            weight_rate_cmd_n_s=0.0,
        )  # fmt: skip
    return t


def test_a_distrusted_pressure_is_bounded_from_the_relief_down_by_the_nozzle(
    sim_cfg: StandConfig,
) -> None:
    """After a pressure-distrust trip the personnel rules take a bound, not the readings: it
    starts at the relief valve's full-open pressure, falls only while the bleed reads open and
    the supply is shut, and a reset forgets it only once it is below 20 psig."""
    p = SafetyParams.from_config(sim_cfg)
    est = Estimators(p)
    t = _bound_run(est, 0.2, 0)
    assert math.isnan(est.d.pressure_bound_pa) and not est.d.pressure_unproven
    est.distrust_pressure()
    top = p.relief_setpoint_pa + p.relief_full_open_pa
    assert est.d.pressure_bound_pa == top
    t = _bound_run(est, 5.0, t, bleed_closed=True)  # sealed: nothing goes out
    assert est.d.pressure_bound_pa == top and est.d.pressure_unproven
    t = _bound_run(est, 5.0, t, supply_isolation_open=True, valve_position=0.3)  # fed
    assert est.d.pressure_bound_pa == top
    # bleeding: the bound falls, slower than the plant's real (adiabatic, full-K_N) decay
    t = _bound_run(est, 20.0, t)
    after_20 = est.d.pressure_bound_pa
    assert 20 * PSI_PA < after_20 < top
    est.reset()  # refused: the spring may still be above 20 psig
    assert est.d.pressure_bound_pa == after_20 and est.d.pressure_unproven
    # bleeding on until the bound proves the spring below 20 psig (isothermal, 80 % of K_N)
    n = 0
    while est.d.pressure_bound_pa > 20 * PSI_PA and n < 100:
        t = _bound_run(est, 10.0, t)
        n += 1
    below_s = 30.0 + 10.0 * n
    print(f"bound from {top / PSI_PA:.0f} psig below 20 psig after {below_s:.0f} s of bleeding")
    assert 60.0 < below_s < 600.0
    assert not est.d.pressure_unproven
    est.reset()
    assert math.isnan(est.d.pressure_bound_pa)


def test_the_weight_rate_bound_itself_is_accepted(sim_cfg: StandConfig) -> None:
    """1,005 lb/s typed (sim.yaml: 1.5 × 670 lb/s) was refused 'beyond the bound ±1005 lb/s':
    the two conversions to N/s differ in the last bit."""
    from airspring_rt.app.units import parse_quantity
    from airspring_rt.commands import CommandBounds

    b = CommandBounds.from_config(sim_cfg)
    for txt in ("1005 lb/s", "-1005 lb/s"):
        assert b.check_weight_rate(parse_quantity(txt, "N/s", weight=True)) == "", txt
    over = parse_quantity("1005.1 lb/s", "N/s", weight=True)
    assert "beyond the bound" in b.check_weight_rate(over)
