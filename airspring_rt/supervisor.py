"""The supervisor: arming, the latched fault, the exciter permission (LinuxCNC ``estop_latch``,
PX4 commander's arming checks).

The state machine is data: :data:`TRANSITIONS` maps (state, event) to a :class:`Transition`
(the next state, the guard that must pass, what a refusal says). It is total over
``State × Event`` (the tests check every pair) and ``docs/SAFETY.md`` prints it.

* Start is always ``disarmed``.
* ``arm`` runs the pre-arm checks (:func:`prearm_failures`); a refusal names every failing one.
* Any trip whose action is hold or vent moves every state to ``fault`` (latched); the outputs
  then follow the latched reaction (the highest action seen since the fault began).
* ``reset`` leaves ``fault`` for ``disarmed`` only when no trip is active and the outputs are
  already the vent state, so a reset never changes an output: it never arms, never moves a
  set-point and never opens a valve (from a *hold*, the operator disarms first, which vents).
* The exciter is a separate permission: granted on request only while armed, inside the
  exciter window and with no active trip of withdraw_exciter or above; any such trip withdraws
  it and the operator must ask again.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from airspring_rt import physics as ph
from airspring_rt.config import StandConfig
from airspring_rt.interlocks import (
    IN_M,
    LB_N,
    PSI_PA,
    Action,
    Derived,
    InterlockBank,
    InterlockParams,
)
from airspring_rt.io import Measurements


class State(enum.StrEnum):
    DISARMED = "disarmed"
    ARMED = "armed"
    FAULT = "fault"


class Event(enum.StrEnum):
    ARM = "arm"
    DISARM = "disarm"
    TRIP = "trip"  # an interlock with action hold or vent became active
    RESET = "reset"


class Guard(enum.StrEnum):
    NONE = "none"
    PREARM = "prearm"  # every pre-arm check passes
    RESET_ALLOWED = "reset_allowed"  # no trip active, outputs already vented


@dataclass(frozen=True, slots=True)
class Transition:
    target: State
    guard: Guard = Guard.NONE
    refusal: str = ""  # non-empty: the event is refused in this state, with this reason

    @property
    def refused(self) -> bool:
        return bool(self.refusal)


_D, _A, _F = State.DISARMED, State.ARMED, State.FAULT

TRANSITIONS: dict[tuple[State, Event], Transition] = {
    (_D, Event.ARM): Transition(_A, Guard.PREARM),
    (_D, Event.DISARM): Transition(_D),
    (_D, Event.TRIP): Transition(_F),
    (_D, Event.RESET): Transition(_D),  # nothing to reset
    (_A, Event.ARM): Transition(_A, refusal="already armed"),
    (_A, Event.DISARM): Transition(_D),
    (_A, Event.TRIP): Transition(_F),
    (_A, Event.RESET): Transition(_A),  # nothing to reset; never disarms or re-arms
    (_F, Event.ARM): Transition(_F, refusal="in fault: reset first"),
    (_F, Event.DISARM): Transition(_F),  # stays latched; a hold becomes a vent
    (_F, Event.TRIP): Transition(_F),
    (_F, Event.RESET): Transition(_D, Guard.RESET_ALLOWED),
}


def next_state(state: State, event: Event, guard_ok: bool) -> State:
    """The table, applied: a refused event or a failed guard leaves the state unchanged."""
    tr = TRANSITIONS[(state, event)]
    if tr.refused or (tr.guard is not Guard.NONE and not guard_ok):
        return state
    return tr.target


# -- pre-arm checks -------------------------------------------------------------------------


def design_blockers(cfg: StandConfig) -> tuple[str, ...]:
    """The design checks that block arming: those that bear on safety. (The full list with
    advice is ``airspringctl design``.) Not blocking: the natural-frequency and tau-ratio
    requirements (performance, not safety) and the bleed nozzle's drain capacity: an
    undersized nozzle limits drain tests, and ``bleed_capacity`` guards the drain at run time,
    so constant-weight work stays possible."""
    v, lim = cfg.vehicle, cfg.limits
    out: list[str] = []
    stop = lim.stop_travel_m
    p_upper = ph.pressure_gauge_at_height_pa(cfg, v.weight_max_n, stop)
    relief = lim.relief.setpoint_gauge_pa
    if not (
        1.0 - p_upper / relief >= lim.pressure_margin_fraction
        and relief < lim.pressure_rating_gauge_pa
    ):
        out.append(
            f"design pressure_margin: max weight on the upper stop needs {p_upper / PSI_PA:.1f}"
            f" psig, relief {relief / PSI_PA:.1f} psig, rating "
            f"{lim.pressure_rating_gauge_pa / PSI_PA:.0f} psig"
        )
    if not cfg.supply.pressure_low_gauge_pa > p_upper:
        out.append(
            f"design supply_pressure: low limit {cfg.supply.pressure_low_gauge_pa / PSI_PA:.0f}"
            f" psig does not exceed the {p_upper / PSI_PA:.1f} psig max weight needs"
        )
    op_max = ph.operating_point(cfg, v.weight_max_n)
    if not cfg.supply.valve.flow_capacity_kg_s >= 2.0 * op_max.bleed_flow_kg_s:
        out.append("design valve_capacity: valve below twice the bleed flow at max weight")
    if not lim.exciter_travel_m < stop:
        out.append("design exciter_inside_stops: exciter travel not inside the stops")
    pot = cfg.sensors.potentiometer
    v_lo = ph.voltage_from_height_v(cfg, cfg.spring.design_height_m - stop)
    v_hi = ph.voltage_from_height_v(cfg, cfg.spring.design_height_m + stop)
    if not (v_lo > 0.0 and v_hi < min(pot.adc_full_scale_v, pot.supply_v)):
        out.append("design height_sensor_span: the stops do not map inside the ADC range")
    if not cfg.sensors.spring_pressure.range_gauge_pa > relief:
        out.append("design pressure_sensor_range: transducer range below the relief set-point")
    tau_n = min(ph.operating_point(cfg, v.weight_min_n).tau_n_s, op_max.tau_n_s)
    if not 1.0 / cfg.control.loop_rate_hz <= tau_n / 10.0:
        out.append("design loop_rate: period longer than tau_n/10")
    return tuple(out)


def weight_for_arming(m: Measurements, d: Derived, p: InterlockParams) -> tuple[float, str]:
    """The weight the spring must carry once armed: from the measured pressure at the measured
    height; on the stops (the stop carries part of it) or with a bad reading, the heaviest
    configured vehicle (fail closed)."""
    if d.on_stops or not m.pressure_valid or not m.height_valid:
        return p.weight_max_n, "resting on its stops: assumed the heaviest configured vehicle"
    w = m.spring_pressure_gauge_pa * (p.area_m2 - p.area_slope_m * d.dh_m)
    return w, "estimated from the measured pressure"


def prearm_failures(
    m: Measurements,
    d: Derived,
    p: InterlockParams,
    bank: InterlockBank,
    design: tuple[str, ...],
) -> tuple[str, ...]:
    """Every failing pre-arm check, each named; empty means ready to arm. Fails closed: a
    check that cannot be evaluated (invalid reading) fails."""
    out: list[str] = []
    if not m.estop_ok:
        out.append("estop: E-stop pressed")
    w, how = weight_for_arming(m, d, p)
    p_need = p.pressure_for_weight_pa(w, 0.0)
    if not m.zone_clear and (
        p_need > p.personnel_pressure_pa
        or m.spring_pressure_gauge_pa > p.personnel_pressure_pa
        or not m.pressure_valid
    ):
        out.append(
            f"personnel_zone: zone not clear and the vehicle ({w / LB_N:.0f} lb, {how}) needs "
            f"{p_need / PSI_PA:.1f} psig, above {p.personnel_pressure_pa / PSI_PA:.0f} psig"
        )
    lost = [
        n
        for n, ok in (
            ("adc", m.adc_node_ok),
            ("valve", m.valve_node_ok),
            ("io", m.io_node_ok),
            ("bus", m.bus_ok),
        )
        if not ok
    ]
    ages = max(m.height_age_ns, m.pressure_age_ns, m.valve_age_ns, m.io_age_ns)
    if lost or not m.nodes_ok or ages > p.stale_ns:
        out.append(
            f"node_lost: {'/'.join(lost) or 'a'} node silent (oldest data {ages * 1e-6:.0f} ms)"
        )
    if not m.height_valid or not p.height_v_min <= m.height_v <= p.height_v_max:
        out.append(f"height_sensor: reading invalid ({m.height_v:.3f} V)")
    if not m.pressure_valid or not p.pressure_min_pa <= m.spring_pressure_gauge_pa <= (
        p.pressure_max_pa
    ):
        out.append("pressure_sensor: spring pressure reading invalid")
    if not m.supply_pressure_valid or m.supply_pressure_gauge_pa < p.supply_low_pa:
        out.append(
            f"supply_pressure_low: supply {m.supply_pressure_gauge_pa / PSI_PA:.1f} psig below "
            f"{p.supply_low_pa / PSI_PA:.0f} psig"
        )
    if m.relief_open or m.spring_pressure_gauge_pa > p.overpressure_pa:
        out.append("overpressure: spring pressure at the relief set-point")
    if bank.highest >= Action.HOLD:
        out.append("active trips: " + ", ".join(bank.active_names))
    out.extend(design)
    return tuple(out)


# -- the supervisor's run-time state --------------------------------------------------------


@dataclass
class Supervisor:
    """State, latched reaction and exciter permission. One cycle mutates it."""

    state: State = State.DISARMED
    latched: Action = Action.NONE  # reaction latched while in fault (hold or vent)
    exciter_requested: bool = False

    def fire(self, event: Event, guard_ok: bool = True) -> State:
        old = self.state
        self.state = next_state(old, event, guard_ok)
        if self.state is State.FAULT and event is Event.TRIP:
            self.exciter_requested = False
        if self.state is not State.ARMED:
            self.exciter_requested = False
        if old is State.FAULT and self.state is not State.FAULT:
            self.latched = Action.NONE
        return self.state

    def trip(self, action: Action) -> None:
        if action >= Action.HOLD:
            self.fire(Event.TRIP)
            self.latched = max(self.latched, action)

    def reaction(self, bank_highest: Action) -> Action:
        """The action the outputs follow now."""
        if self.state is State.FAULT:
            return max(self.latched, bank_highest if bank_highest >= Action.HOLD else Action.NONE)
        return bank_highest

    def exciter_refusal(self, d: Derived, p: InterlockParams, bank: InterlockBank) -> str:
        """Why an exciter request cannot be granted now ('' if it can)."""
        if self.state is not State.ARMED:
            return f"exciter needs the stand armed (state {self.state.value})"
        if math.isnan(d.dh_m) or abs(d.dh_m) > p.exciter_window_m:
            return (
                f"exciter_window: height {d.dh_m / IN_M:+.3f} in outside "
                f"±{p.exciter_window_m / IN_M:.3f} in"
            )
        if bank.highest >= Action.WITHDRAW_EXCITER:
            return "active trips: " + ", ".join(bank.active_names)
        return ""
