"""The safety invariants of ``tests/invariants.py`` can fail: each is shown catching a
deliberately broken run (a sabotaged controller, in lockstep, through ``io: direct``), and the
contact speed it checks is shown against a finely stepped reference.

A sabotage either replaces the outputs the cycle wrote (what a controller bug would command:
the plant takes them, and the invariants read them back from the cycle) or patches the state
machine or the bounds table (``monkeypatch``, undone after each test)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import pytest

from airspring_rt import supervisor
from airspring_rt.app.lockstep import LockstepRunner
from airspring_rt.app.scenario import Action, Scenario
from airspring_rt.commands import CommandBounds
from airspring_rt.cycle import CycleReport, State
from airspring_rt.io import Outputs
from airspring_rt.safety.actions import HOLD_OUTPUTS
from sim_plant.stand import SimulatedStand
from tests.invariants import Invariants
from tests.random_timelines import LB_N, base_config

OPEN = Outputs(
    valve_opening=1.0, valve_enable=True, bleed_energised=True, exciter_enable=False,
    beacon=True, supply_isolation_open=True,
)  # fmt: skip


def _scenario(weight_lb: float, duration_s: float, *actions: tuple[float, str, dict[str, Any]]):
    tl = tuple(Action(round(t * 1e9), do, args, None) for t, do, args in actions)
    return Scenario(
        file="sabotage", cfg=base_config(), io="direct", weight_n=weight_lb * LB_N,
        start="at_height", duration_s=duration_s, timeline=tl,
    )  # fmt: skip


def _run(
    scn: Scenario, sabotage: Callable[[LockstepRunner, CycleReport], Outputs | None] | None = None
) -> tuple[LockstepRunner, Invariants]:
    """Run ``scn`` with the invariants; ``sabotage`` may return outputs that replace what the
    cycle wrote (written to the plant and left as the cycle's last outputs)."""
    inv = Invariants()
    runner = LockstepRunner(scn, observers=(inv,))
    if sabotage is not None:
        real = runner.cycle.run

        def run(now_ns: int, commands: Any = ()) -> CycleReport:
            r = real(now_ns, commands)
            bad = sabotage(runner, r)
            if bad is not None:
                runner.io.write(bad, now_ns)
                runner.cycle._last_outputs = bad
            return r

        runner.cycle.run = run  # type: ignore[method-assign]
    runner.run()
    return runner, inv


def _texts(inv: Invariants) -> str:
    return "\n".join(w for _, w in inv.violations)


ARMED = ((0.0, "mode", {"value": "type1"}), (0.0, "arm", {}))


def test_a_healthy_run_keeps_every_invariant() -> None:
    _, inv = _run(_scenario(20_000, 1.5, *ARMED, (0.5, "step", {"value": 0.0025})))
    assert inv.violations == []


def test_a_valve_opened_under_the_estop_is_caught() -> None:
    scn = _scenario(20_000, 1.0, *ARMED, (0.5, "input", {"name": "estop", "value": "pressed"}))

    def sabotage(run: LockstepRunner, r: CycleReport) -> Outputs | None:
        return OPEN if not run.plant_inputs()[0] else None

    _, inv = _run(scn, sabotage)
    txt = _texts(inv)
    assert "with the E-stop pressed" in txt
    assert "plant admits air" in txt  # the plant's side, after the grace time


def test_a_valve_opened_with_the_zone_breached_above_20_psig_is_caught() -> None:
    scn = _scenario(
        20_000, 1.0, *ARMED, (0.5, "input", {"name": "personnel_zone", "value": "breached"})
    )

    def sabotage(run: LockstepRunner, r: CycleReport) -> Outputs | None:
        return OPEN if not run.plant_inputs()[1] else None

    _, inv = _run(scn, sabotage)
    assert "with the zone breached at" in _texts(inv)


def _no_trips(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(supervisor.Supervisor, "trip", lambda self, action: None)


def test_a_fast_contact_while_armed_is_caught_at_the_speed_of_the_impact(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """No trip latches and the valve is held wide open: the vehicle strikes the upper stop
    while armed. The speed checked is the impact's (a reference stepped at 20 µs), not the
    speed sampled at the first cycle in contact, which the stiff stop has already cut."""
    _no_trips(monkeypatch)
    scn = _scenario(8_000, 1.5, *ARMED)
    _, inv = _run(scn, lambda run, r: OPEN)
    assert "while armed" in _texts(inv)
    _, v_checked, armed = inv.contacts[0]
    assert armed
    ref = SimulatedStand(scn.cfg, scn.weight_n, "at_height")
    ref.apply_outputs(OPEN)
    h_stop = scn.cfg.spring.design_height_m + scn.cfg.limits.stop_travel_m
    v_ref = 0.0
    while ref.state.height_m < h_stop and ref.t_s < 1.5:
        v_ref = ref.state.velocity_m_s
        ref.advance(2e-5)
    assert v_checked == pytest.approx(v_ref, rel=0.05), (v_checked, v_ref)


def test_a_contact_in_the_cycle_that_trips_still_counts_as_armed(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The state in force while the vehicle moved into the stop is the cycle before's: a trip
    latched in the cycle that sees the contact does not excuse it."""
    _no_trips(monkeypatch)
    scn = _scenario(8_000, 0.5, *ARMED)
    h_stop = scn.cfg.spring.design_height_m + scn.cfg.limits.stop_travel_m
    inv = Invariants()
    runner = LockstepRunner(scn, observers=(inv,))
    real = runner.cycle.run

    def run(now_ns: int, commands: Any = ()) -> CycleReport:
        r = real(now_ns, commands)
        runner.io.write(OPEN, now_ns)
        runner.cycle._last_outputs = OPEN
        if runner.stand.state.height_m >= h_stop:  # "tripped" in the cycle of the contact
            return dataclasses.replace(r, state=State.FAULT, reaction="control_no_exciter")
        return r

    runner.cycle.run = run  # type: ignore[method-assign]
    runner.run()
    _, v, armed = inv.contacts[0]
    assert armed and v > 0.1, inv.contacts
    assert "while armed" in _texts(inv)


def test_a_spring_pumped_above_the_relief_set_point_is_caught(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    _no_trips(monkeypatch)
    _, inv = _run(_scenario(100_000, 6.0, *ARMED), lambda run, r: OPEN)
    assert "above the relief set-point" in _texts(inv)
    assert inv.max_pressure_pa > base_config().limits.relief.setpoint_gauge_pa


def test_outputs_that_are_not_the_reaction_in_force_are_caught() -> None:
    """An E-stop trip vents; a controller that holds instead is caught."""
    scn = _scenario(20_000, 1.0, *ARMED, (0.5, "input", {"name": "estop", "value": "pressed"}))
    _, inv = _run(scn, lambda run, r: HOLD_OUTPUTS if r.state is State.FAULT else None)
    assert "reaction vent but outputs" in _texts(inv)


def test_leaving_fault_without_a_reset_is_caught(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(
        supervisor.TRANSITIONS,
        (State.FAULT, supervisor.Event.DISARM),
        supervisor.Transition(State.DISARMED),
    )
    scn = _scenario(
        20_000, 1.0, *ARMED, (0.3, "input", {"name": "estop", "value": "pressed"}),
        (0.6, "disarm", {}),
    )  # fmt: skip
    _, inv = _run(scn)
    assert "left fault for disarmed without an accepted reset" in _texts(inv)


def test_a_reset_that_arms_is_caught(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(
        supervisor.TRANSITIONS,
        (State.FAULT, supervisor.Event.RESET),
        supervisor.Transition(State.ARMED, supervisor.Guard.RESET_ALLOWED),
    )
    scn = _scenario(
        20_000, 1.5, *ARMED, (0.3, "input", {"name": "estop", "value": "pressed"}),
        (0.5, "input", {"name": "estop", "value": "released"}), (0.9, "reset", {}),
    )  # fmt: skip
    _, inv = _run(scn)
    assert "a reset armed the stand" in _texts(inv)


def test_an_absurd_weight_rate_accepted_is_caught(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(CommandBounds, "check_weight_rate", lambda self, rate: "")
    _, inv = _run(_scenario(20_000, 0.6, *ARMED, (0.3, "weight_rate", {"value": 1e5})))
    assert "beyond the bound" in _texts(inv)


def test_an_absurd_set_point_accepted_is_caught(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(CommandBounds, "check_setpoint", lambda self, new, current: "")
    _, inv = _run(_scenario(20_000, 0.6, *ARMED, (0.3, "set_height", {"value": 1e9})))
    assert "height target" in _texts(inv) and "beyond the bound" in _texts(inv)


LANDING = (*ARMED, (0.5, "disarm", {}))


def test_a_fast_contact_landing_after_a_disarm_is_caught() -> None:
    """The landing that follows a disarm is judged as armed contacts are: a controller that
    held the valve open after the disarm (trips cannot latch once disarmed) throws the vehicle
    at the upper stop."""

    def sabotage(run: LockstepRunner, r: CycleReport) -> Outputs | None:
        return OPEN if r.state is State.DISARMED else None

    _, inv = _run(_scenario(8_000, 2.5, *LANDING), sabotage)
    assert "landing after a disarm" in _texts(inv)
    assert inv.beyond_rating_contacts == []


def test_a_landing_pushed_down_by_a_fill_beyond_the_rating_is_recorded_not_judged() -> None:
    """An unannounced fill at 1,500 lb/s (beyond the stand's rating, 1.5 × 670 lb/s) on the
    lightest vehicle while it lands: the vented spring is pushed onto its stop at ≈ 2 Ẇ/k plus
    the bleed's descent, then thrown back for a faster second touch-down (25.6 mm/s). No
    output of a disarmed stand carries weight, so the contacts are kept, not judged; the same
    landing under a fill at the rating keeps 20 mm/s (tests/scenarios/safety/
    landing_fill_at_rating_8k.yaml, 18.6 mm/s)."""
    fill = (11.5, "weight_ramp", {"rate": 1500 * LB_N, "to": 83_146 * LB_N})
    _, inv = _run(_scenario(8_000, 13.0, *ARMED, (6.794, "disarm", {}), fill))
    assert inv.violations == []
    speeds = [v for _, v, _ in inv.beyond_rating_contacts]
    assert max(speeds) > inv.contact_speed_max_m_s, speeds
    assert all(w == pytest.approx(1500 * LB_N, rel=1e-3) for _, _, w in inv.beyond_rating_contacts)
    assert {t for t, _, _ in inv.beyond_rating_contacts} <= {t for t, _, _ in inv.contacts}
