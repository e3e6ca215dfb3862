"""The supervisor's state machine (data, tested exhaustively), the pre-arm checks and property
tests over random sequences of commands, inputs and faults on a cheap model: the real
:class:`ControlCycle` against an I/O port whose measurements hypothesis draws (no plant)."""

from __future__ import annotations

import itertools
from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from airspring_rt.config import StandConfig
from airspring_rt.cycle import Command, CommandKind, ControlCycle, Mode
from airspring_rt.io import Outputs
from airspring_rt.safety.actions import HOLD_OUTPUTS, Action
from airspring_rt.safety.design import design_blockers
from airspring_rt.safety.params import SafetyParams
from airspring_rt.safety.table import build_table
from airspring_rt.supervisor import (
    TRANSITIONS,
    Event,
    Guard,
    State,
    Supervisor,
    next_state,
)
from tests.conftest import PSI_PA
from tests.fakes import EchoIo, healthy

EXPECTED = {
    # (state, event): (target when allowed, guard, refused?)
    (State.DISARMED, Event.ARM): (State.ARMED, Guard.PREARM, False),
    (State.DISARMED, Event.DISARM): (State.DISARMED, Guard.NONE, False),
    (State.DISARMED, Event.TRIP): (State.FAULT, Guard.NONE, False),
    (State.DISARMED, Event.RESET): (State.DISARMED, Guard.NONE, False),
    (State.ARMED, Event.ARM): (State.ARMED, Guard.NONE, True),
    (State.ARMED, Event.DISARM): (State.DISARMED, Guard.NONE, False),
    (State.ARMED, Event.TRIP): (State.FAULT, Guard.NONE, False),
    (State.ARMED, Event.RESET): (State.ARMED, Guard.NONE, False),
    (State.FAULT, Event.ARM): (State.FAULT, Guard.NONE, True),
    (State.FAULT, Event.DISARM): (State.FAULT, Guard.NONE, False),
    (State.FAULT, Event.TRIP): (State.FAULT, Guard.NONE, False),
    (State.FAULT, Event.RESET): (State.DISARMED, Guard.RESET_ALLOWED, False),
}


def test_transition_table_is_total_and_as_specified() -> None:
    assert set(TRANSITIONS) == set(itertools.product(State, Event))
    for key, (target, guard, refused) in EXPECTED.items():
        tr = TRANSITIONS[key]
        assert (tr.target, tr.guard, tr.refused) == (target, guard, refused), key


@pytest.mark.parametrize(("state", "event"), list(itertools.product(State, Event)))
@pytest.mark.parametrize("guard_ok", [True, False])
def test_next_state_every_pair(state: State, event: Event, guard_ok: bool) -> None:
    tr = TRANSITIONS[(state, event)]
    got = next_state(state, event, guard_ok)
    if tr.refused or (tr.guard is not Guard.NONE and not guard_ok):
        assert got is state
    else:
        assert got is tr.target
    # invariants of the table
    if event is Event.RESET:
        assert got is not State.ARMED or state is State.ARMED  # a reset never arms
    if event is Event.TRIP:
        assert got is State.FAULT
    if got is State.ARMED and state is not State.ARMED:
        assert event is Event.ARM and guard_ok  # only a passing arm arms


def test_supervisor_starts_disarmed_and_latches() -> None:
    s = Supervisor()
    assert s.state is State.DISARMED and s.latched is Action.NONE
    s.fire(Event.ARM)
    s.exciter_requested = True
    s.trip(Action.WITHDRAW_EXCITER)  # below hold: no state change
    assert s.state is State.ARMED
    s.trip(Action.HOLD)
    assert s.state is State.FAULT and s.latched is Action.HOLD and not s.exciter_requested
    s.trip(Action.VENT)
    assert s.latched is Action.VENT
    s.fire(Event.RESET, guard_ok=True)
    assert s.state is State.DISARMED and s.latched is Action.NONE


def test_default_config_has_no_blocking_design_failure(langley: StandConfig) -> None:
    """The paper's undersized nozzle only warns (bleed_capacity guards drains)."""
    assert design_blockers(langley) == ()


# -- the cheap model -------------------------------------------------------------------------


def _healthy(t_ns: int) -> object:
    return healthy(t_ns)


_COMMANDS = st.sampled_from(
    [
        Command(CommandKind.ARM),
        Command(CommandKind.DISARM),
        Command(CommandKind.RESET),
        Command(CommandKind.EXCITER_REQUEST),
        Command(CommandKind.EXCITER_RELEASE),
        Command(CommandKind.MODE, mode=Mode.TYPE0),
        Command(CommandKind.MODE, mode=Mode.SEALED),
        Command(CommandKind.MODE, mode=Mode.TYPE1),
        Command(CommandKind.STEP, 0.002),
    ]
)
_INPUTS = st.fixed_dictionaries(
    {},
    optional={
        "estop_ok": st.booleans(),
        "zone_clear": st.booleans(),
        "spring_pressure_gauge_pa": st.sampled_from([0.0, 10 * PSI_PA, 75 * PSI_PA, 200 * PSI_PA]),
        "supply_pressure_gauge_pa": st.sampled_from([300 * PSI_PA, 100 * PSI_PA]),
        "height_v": st.sampled_from([50.0, 51.0, 53.0, 45.0, 0.0]),
        "height_valid": st.booleans(),
        "pressure_valid": st.booleans(),
        "valve_node_ok": st.booleans(),
        "height_age_ns": st.sampled_from([0, 200_000_000]),
    },
)
_STEP = st.tuples(st.lists(_COMMANDS, max_size=3), _INPUTS, st.integers(1, 30))


@settings(max_examples=150, deadline=None)
@given(steps=st.lists(_STEP, min_size=1, max_size=25))
def test_random_sequences_keep_the_invariants(
    steps: list[tuple[list[Command], dict[str, object], int]],
) -> None:
    from airspring_rt.app.config_loader import load_config
    from tests.conftest import ROOT

    cfg = _CFG.get("sim") or _CFG.setdefault("sim", load_config(ROOT / "config" / "sim.yaml"))
    table = build_table(SafetyParams.from_config(cfg))
    action_of = {il.name: il.action for il in table}
    io = EchoIo()
    c = ControlCycle(cfg, io, lambda: 0)
    period = cfg.control.period_ns
    t = 0
    first = c.run(t)
    assert first.state is State.DISARMED or first.trips  # start is always disarmed
    for cmds, inputs, hold_cycles in steps:
        io.m = replace(healthy(t), **inputs)  # type: ignore[arg-type]
        for k in range(hold_cycles):
            t += period
            before = c.state
            only_reset = bool(cmds) and all(x.kind is CommandKind.RESET for x in cmds)
            n_written = len(io.written)
            r = c.run(t, cmds if k == 0 else ())
            out = io.written[-1]
            assert len(io.written) == n_written + 1
            # the supply valve is never commanded open while estop or personnel_zone is active
            if "estop" in r.trips or "personnel_zone" in r.trips:
                assert out.valve_opening == 0.0 and not out.valve_enable
            if not io.m.estop_ok:
                assert out.valve_opening == 0.0 and not out.exciter_enable
            # a reset never arms
            if k == 0 and only_reset:
                assert r.state is not State.ARMED or before is State.ARMED
            # every trip ends in its declared safe outputs in the same cycle
            for ev in r.safety_events:
                if ev.kind == "trip" and action_of[ev.name].latches:
                    assert r.state is not State.ARMED
                    assert not out.exciter_enable
            if r.state is not State.ARMED:
                assert not out.exciter_enable
            if r.reaction == "vent":
                assert out == Outputs.safe()
            if r.reaction == "hold":
                assert out == HOLD_OUTPUTS
            if r.reaction in ("land", "damp", "control_no_exciter"):
                assert not out.exciter_enable and out.bleed_open
            highest = max((action_of[n] for n in r.trips), default=Action.NONE)
            if highest >= Action.WITHDRAW_EXCITER:
                assert not out.exciter_enable
            if highest is Action.VENT:
                assert out == Outputs.safe()


_CFG: dict[str, StandConfig] = {}


def test_reset_changes_no_output(sim_cfg: StandConfig) -> None:
    """From a hold the reset is refused (disarm vents first); from a vent it changes nothing."""
    io = EchoIo()
    c = ControlCycle(sim_cfg, io, lambda: 0)
    p = sim_cfg.control.period_ns
    c.run(0)
    c.run(p, [Command(CommandKind.ARM)])
    io.m = replace(io.m, supply_pressure_gauge_pa=100 * PSI_PA)
    t = 0
    for _ in range(60):
        t += p
        r = c.run(t)
    assert r.state is State.FAULT and r.reaction == "hold"
    held = io.written[-1]
    t += p
    r = c.run(t, [Command(CommandKind.RESET)])
    assert not r.results[0].accepted and io.written[-1] == held
    t += p
    r = c.run(t, [Command(CommandKind.DISARM)])
    assert io.written[-1] == Outputs.safe() and r.state is State.FAULT
    t += p
    r = c.run(t, [Command(CommandKind.RESET)])
    assert r.results[0].accepted and r.state is State.DISARMED
    assert io.written[-1] == Outputs.safe()


def test_boot_is_disarmed_until_the_io_reports(sim_cfg: StandConfig) -> None:
    """Before the nodes have reported once nothing is known: no trip latches, the outputs are
    vented and arming is refused (node_lost); once they report, arming needs no reset."""
    io = EchoIo()
    io.m = replace(
        healthy(0), nodes_ok=False, adc_node_ok=False, estop_ok=False, height_age_ns=10**9
    )
    c = ControlCycle(sim_cfg, io, lambda: 0)
    p = sim_cfg.control.period_ns
    r = c.run(0)
    assert r.state is State.DISARMED and r.trips == () and io.written[-1] == Outputs.safe()
    r = c.run(p, [Command(CommandKind.ARM)])
    assert not r.results[0].accepted and "node_lost" in r.results[0].reason
    assert "estop" in r.results[0].reason
    io.m = healthy(0)
    c.run(2 * p)
    r = c.run(3 * p, [Command(CommandKind.ARM)])
    assert r.results[0].accepted and r.state is State.ARMED


def test_a_sensor_quieter_than_half_a_count_turns_the_stuck_rule_off_and_says_so(
    langley: StandConfig,
) -> None:
    """The stuck-reading rule needs the reading to dither; a config whose noise is below half
    an ADC count gets an advisory design check naming it (it used to be silent)."""
    import dataclasses

    from airspring_rt.safety.design import design_checks

    by = {c.name: c for c in design_checks(langley)}
    assert by["height_stuck_detection"].ok and not by["height_stuck_detection"].blocking
    sens = langley.sensors
    quiet = dataclasses.replace(
        langley,
        sensors=dataclasses.replace(
            sens, potentiometer=dataclasses.replace(sens.potentiometer, noise_rms_v=0.0)
        ),
    )
    c = {c.name: c for c in design_checks(quiet)}["height_stuck_detection"]
    assert not c.ok and "is OFF" in c.detail and not c.blocking
