"""The interlock table: one row per hazard detection, keyword fields, built from the config.

A row names a pure predicate over the cycle's :class:`~airspring_rt.io.Measurements`, the
:class:`~airspring_rt.safety.estimators.Derived` quantities and the
:class:`~airspring_rt.safety.params.SafetyParams`; its :class:`~airspring_rt.safety.actions.
Action`, :class:`ClearRule`, :class:`Scope`, debounce and clear time; what it means to the
pre-arm checks (:class:`Arming`: the pre-arm checks *are* these rows, there is no second
list); whether the control loop can still be trusted while it is active (the reactions that
damp or land need it); the detection bound its scenario holds it to; the plain-language
reason an event carries; why it has the action it has; and the values an event shows.

A new interlock is one row here (plus, if it needs one, an estimator in
:mod:`~airspring_rt.safety.estimators`). ``docs/SAFETY.md``'s tables are generated from this
table (:mod:`airspring_rt.safety.docs`) and a test keeps them equal.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from airspring_rt.io import VALVE_FAULT_NAMES, Measurements
from airspring_rt.safety.actions import Action, Arming, ClearRule, Scope
from airspring_rt.safety.estimators import Derived
from airspring_rt.safety.params import SafetyParams

Predicate = Callable[[Measurements, Derived, SafetyParams], bool]

#: The gas law alone (no force-balance evidence) vents beyond this many tolerances: a sudden
#: leak of 1.33 K_N (the paper's nozzle, 2e-4 in²/s) reaches 2.2 before it is learnt.
GAS_ALONE_RATIO = 4.0
#: valve_no_effect: the loop is losing once the vehicle is this far below its set-point and
#: still sinking (a leak the valve still makes up is the leak warning's, not this row's).
VALVE_LOSING_M = 0.05 * 0.0254
Values = Callable[[Measurements, Derived, SafetyParams], tuple[tuple[str, float], ...]]


@dataclass(frozen=True, slots=True, kw_only=True)
class Interlock:
    name: str
    predicate: Predicate
    action: Action
    clear: ClearRule
    scope: Scope
    arming: Arming
    reason: str  # what it means and what the stand does (event text)
    why: str  # why this action (docs/SAFETY.md)
    condition: str  # the predicate in words (docs/SAFETY.md)
    values: Values
    debounce_ns: int = 0
    clear_ns: int = 0  # when_clear: the condition must stay false this long
    bound_ns: int = 0  # detection bound from condition to trip (tests hold scenarios to it)
    trusts_control: bool = True  # False: while active the loop is blind or cannot act
    prearm: Predicate | None = None  # the pre-arm condition if it differs from the predicate

    @property
    def prearm_predicate(self) -> Predicate:
        return self.prearm or self.predicate


# -- predicates (pure) ---------------------------------------------------------------------


def _estop(m: Measurements, d: Derived, p: SafetyParams) -> bool:
    return not m.estop_ok


def _needs_above_personnel(d: Derived, p: SafetyParams) -> bool:
    w = p.weight_max_n if math.isnan(d.weight_known_n) else d.weight_known_n
    return p.pressure_for_weight_pa(w, 0.0) > p.personnel_pressure_pa


def _personnel_zone(m: Measurements, d: Derived, p: SafetyParams) -> bool:
    if m.zone_clear:
        return False
    return (
        m.spring_pressure_gauge_pa > p.personnel_pressure_pa
        or m.pressure_switch_high
        or d.pressure_unproven
        or (d.armed and _needs_above_personnel(d, p))
    )


def _personnel_prearm(m: Measurements, d: Derived, p: SafetyParams) -> bool:
    """Arming with the zone breached is refused whatever the pressure reads, unless no vehicle
    the stand carries needs more than the personnel pressure even on its lower stop."""
    heaviest = p.pressure_for_weight_pa(p.weight_max_n, -p.stop_travel_m)
    return not m.zone_clear and (heaviest > p.personnel_pressure_pa or _personnel_zone(m, d, p))


def _overpressure(m: Measurements, d: Derived, p: SafetyParams) -> bool:
    return m.relief_open or m.spring_pressure_gauge_pa > p.overpressure_pa


def _travel_limit(m: Measurements, d: Derived, p: SafetyParams) -> bool:
    if not (m.height_valid and p.height_v_min <= m.height_v <= p.height_v_max):  # plausible
        return False
    return d.dh_m > p.travel_limit_m or (d.airborne and d.dh_m < -p.travel_limit_m)


def _exciter_window(m: Measurements, d: Derived, p: SafetyParams) -> bool:
    if not (d.exciter_requested or m.exciter_on):
        return False
    return (
        abs(d.dh_m) > p.exciter_window_m
        or d.envelope_m > p.exciter_window_m
        or d.envelope_p_m > p.exciter_window_m
    )


def _exciter_window_clear(m: Measurements, d: Derived, p: SafetyParams) -> bool:
    """Hysteresis: the trip (and the damper) end only with the height inside the window minus
    the hysteresis and the bounce envelope down to half the window; the exciter's request
    being gone (it was withdrawn) does not by itself clear it."""
    w = p.exciter_window_m - p.exciter_hysteresis_m
    return (
        abs(d.dh_m) < w
        and d.envelope_m < 0.5 * p.exciter_window_m
        and d.envelope_p_m < 0.5 * p.exciter_window_m
    )


def _height_sensor(m: Measurements, d: Derived, p: SafetyParams) -> bool:
    if not (m.height_valid and p.height_v_min <= m.height_v <= p.height_v_max):  # plausible
        return True
    return (
        d.height_stuck_cycles >= p.stuck_cycles
        or d.height_jumped
        or d.float_static_cycles >= p.gas_window_cycles // 2
    )


def _pressure_sensor(m: Measurements, d: Derived, p: SafetyParams) -> bool:
    pg = m.spring_pressure_gauge_pa
    return (
        not (m.pressure_valid and p.pressure_min_pa <= pg <= p.pressure_max_pa)
        or d.pressure_stuck_cycles >= p.stuck_cycles
    )


def _gas_balance(m: Measurements, d: Derived, p: SafetyParams) -> bool:
    """The gas law disagrees with the readings *and* the spring force moves as no announced
    weight change explains (a volume or pressure change the readings do not show); or the gas
    law disagrees by GAS_ALONE_RATIO times its tolerance. A leak alone disagrees with the gas
    law but leaves the force balance still (the loop holds the vehicle): it is learnt and named
    ``leak``; an uninformed weight change alone moves the force balance with the gas law
    consistent: it is named ``weight_change``."""
    if d.gas_ratio > GAS_ALONE_RATIO:
        return True
    r, r_long = d.gas_ratio, d.gas_ratio_long
    if (r_long if r_long > r else r) <= 1.0 or math.isnan(d.weight_est_n):  # max(r, r_long)
        return False
    return abs(d.weight_rate_est_n_s - d.weight_rate_cmd_n_s) > 0.5 * p.weight_rate_warn_n_s


def _force_balance(m: Measurements, d: Derived, p: SafetyParams) -> bool:
    t0 = d.weight_bad_since_ns  # (d.since(t0) inlined: t0 ≥ 0 here)
    return t0 >= 0 and d.t_ns - t0 >= p.force_balance_ns


def _node_lost(m: Measurements, d: Derived, p: SafetyParams) -> bool:
    flags = m.adc_node_ok and m.valve_node_ok and m.io_node_ok and m.bus_ok and m.nodes_ok
    stale = p.stale_ns  # (the oldest age > stale_ns, without max())
    return (
        not flags
        or m.height_age_ns > stale
        or m.pressure_age_ns > stale
        or m.valve_age_ns > stale
        or m.io_age_ns > stale
    )


def _bus_integrity(m: Measurements, d: Derived, p: SafetyParams) -> bool:
    return (
        d.foreign_frames > p.foreign_frames_max
        or d.alive_anomalies > p.alive_anomalies_max
        or d.node_rx_errors > p.node_rx_errors_max
    )


def _valve_feedback(m: Measurements, d: Derived, p: SafetyParams) -> bool:
    t0 = d.valve_bad_since_ns  # (d.since inlined: t0, t1 ≥ 0 where it is used)
    t1 = d.valve_open_since_ns
    return (t0 >= 0 and d.t_ns - t0 >= p.valve_time_ns) or (
        t1 >= 0 and d.t_ns - t1 >= p.valve_open_time_ns
    )


def _valve_fault(m: Measurements, d: Derived, p: SafetyParams) -> bool:
    return m.valve_faults != 0


# (the rows below: the feedback held for feedback_time; d.since inlined, t0 ≥ 0 there)


def _bleed_feedback(m: Measurements, d: Derived, p: SafetyParams) -> bool:
    t0 = d.bleed_bad_since_ns
    return t0 >= 0 and d.t_ns - t0 >= p.feedback_time_ns


def _isolation_feedback(m: Measurements, d: Derived, p: SafetyParams) -> bool:
    t0 = d.isolation_bad_since_ns
    return t0 >= 0 and d.t_ns - t0 >= p.feedback_time_ns


def _exciter_feedback(m: Measurements, d: Derived, p: SafetyParams) -> bool:
    t0 = d.exciter_bad_since_ns
    return t0 >= 0 and d.t_ns - t0 >= p.feedback_time_ns


def _leak(m: Measurements, d: Derived, p: SafetyParams) -> bool:
    return d.leak_m2_s > p.leak_warn_fraction * p.nozzle_coefficient_m2_s


def _valve_no_effect(m: Measurements, d: Derived, p: SafetyParams) -> bool:
    """Asked hard (inflow > 3× the bleed), most of it does not arrive, and the vehicle sinks
    below its set-point (the loop is losing).

    The unexplained outflow is the leak estimate (K_N's units) through the nozzle's own law,
    as the observer inferred it (``GasObserver.leak_coefficient_m2_s``). Until this stop it
    was ``leak × (K_N / g) × p``, K_N applied twice: 10⁻⁸ of the real flow, so this interlock
    could never trip (a leak grown to 27 K_N saturated the valve and the vehicle fell to
    ``travel_limit`` with it silent); no closed-loop test had tripped it. Fixed, it vented a
    vehicle the loop still held against a 7 K_N leak with the valve 54 % open, and the
    vented vehicle struck its stop at 29.6 mm/s: a leak the valve makes up is the ``leak``
    warning's, so this row now also needs the vehicle to be losing height."""
    g_in = d.flow_command_kg_s
    bleed = p.bleed_flow_kg_s(m.spring_pressure_gauge_pa + p.atmospheric_pressure_abs_pa)
    leak_kg_s = d.leak_m2_s / p.nozzle_coefficient_m2_s * bleed
    losing = d.height_error_m < -VALVE_LOSING_M and d.slow_rate_m_s < 0.0
    return losing and d.controlling and g_in > 3.0 * bleed and leak_kg_s > 0.7 * g_in


def _weight_change(m: Measurements, d: Derived, p: SafetyParams) -> bool:
    t0 = d.weight_warn_since_ns  # (d.since(t0) inlined: t0 ≥ 0 here)
    return t0 >= 0 and d.t_ns - t0 >= p.weight_change_ns


def _bleed_capacity(m: Measurements, d: Derived, p: SafetyParams) -> bool:
    if not d.controlling or d.lifting:
        return False
    limit = p.exciter_window_m - p.exciter_hysteresis_m
    measured = (
        d.flow_command_kg_s <= 0.0
        and d.height_error_m > 0.02 * 0.0254
        and d.slow_rate_m_s > 0.0
        and d.dh_m + d.slow_rate_m_s * 5.0 > limit
    )
    return measured or d.drain_rise_m > limit


def _supply_low(m: Measurements, d: Derived, p: SafetyParams) -> bool:
    return not m.supply_pressure_valid or m.supply_pressure_gauge_pa < p.supply_low_pa


def _loop_overrun(m: Measurements, d: Derived, p: SafetyParams) -> bool:
    return d.overruns >= p.overrun_max or d.dt_ns > p.stall_ns


def _pressure_switch(m: Measurements, d: Derived, p: SafetyParams) -> bool:
    t0 = d.switch_disagree_ns  # (held for feedback_time; d.since inlined)
    return t0 >= 0 and d.t_ns - t0 >= p.feedback_time_ns


# -- the values an event shows (rendered on edges only) -----------------------------------

V = tuple[tuple[str, float], ...]


def _v_estop(m: Measurements, d: Derived, p: SafetyParams) -> V:
    return (
        ("estop_ok", float(m.estop_ok)),
        ("spring_pressure_gauge_pa", m.spring_pressure_gauge_pa),
    )


def _v_zone(m: Measurements, d: Derived, p: SafetyParams) -> V:
    return (
        ("zone_clear", float(m.zone_clear)),
        ("spring_pressure_gauge_pa", m.spring_pressure_gauge_pa),
        ("pressure_switch_high", float(m.pressure_switch_high)),
        ("pressure_unproven", float(d.pressure_unproven)),
        ("pressure_bound_pa", d.pressure_bound_pa),  # unknown: the readings are trusted
        ("personnel_pressure_pa", p.personnel_pressure_pa),
        ("weight_known_n", d.weight_known_n),
        ("heaviest_needs_pa", p.pressure_for_weight_pa(p.weight_max_n, -p.stop_travel_m)),
    )


def _v_over(m: Measurements, d: Derived, p: SafetyParams) -> V:
    return (
        ("spring_pressure_gauge_pa", m.spring_pressure_gauge_pa),
        ("threshold_pa", p.overpressure_pa),
        ("relief_open", float(m.relief_open)),
    )


def _v_travel(m: Measurements, d: Derived, p: SafetyParams) -> V:
    return (("dh_m", d.dh_m), ("limit_m", p.travel_limit_m), ("rate_m_s", d.rate_m_s))


def _v_window(m: Measurements, d: Derived, p: SafetyParams) -> V:
    return (
        ("dh_m", d.dh_m),
        ("centre_m", d.center_m),
        ("amplitude_m", d.amplitude_m),
        ("growth_m_s", d.amplitude_rate_m_s),
        ("envelope_m", d.envelope_m),
        ("envelope_pressure_m", d.envelope_p_m),
        ("window_m", p.exciter_window_m),
    )


def _v_height(m: Measurements, d: Derived, p: SafetyParams) -> V:
    return (
        ("height_v", m.height_v),
        ("height_valid", float(m.height_valid)),
        ("identical_samples", float(d.height_stuck_cycles)),
        ("jump_m", d.height_jump_m if d.height_jumped else 0.0),
        ("float_static_cycles", float(d.float_static_cycles)),
        ("gas_residual_m", d.gas_residual_m),
    )


def _v_psensor(m: Measurements, d: Derived, p: SafetyParams) -> V:
    return (
        ("pressure_valid", float(m.pressure_valid)),
        ("spring_pressure_gauge_pa", m.spring_pressure_gauge_pa),
        ("identical_samples", float(d.pressure_stuck_cycles)),
    )


def _v_gas(m: Measurements, d: Derived, p: SafetyParams) -> V:
    return (
        ("gas_residual_m", d.gas_residual_m),
        ("residual_over_tolerance", d.gas_ratio),
        ("long_residual_over_tolerance", d.gas_ratio_long),
        ("dh_m", d.dh_m),
        ("spring_pressure_gauge_pa", m.spring_pressure_gauge_pa),
        ("valve_position", m.valve_position),
        ("leak_m2_s", d.leak_m2_s),
    )


def _v_force(m: Measurements, d: Derived, p: SafetyParams) -> V:
    return (
        ("spring_force_n", d.spring_force_n),
        ("weight_estimate_n", d.weight_est_n),
        ("weight_rate_estimate_n_s", d.weight_rate_est_n_s),
        ("weight_rate_announced_n_s", d.weight_rate_cmd_n_s),
        ("dh_m", d.dh_m),
        ("weight_min_n", p.weight_min_n),
        ("weight_max_n", p.weight_max_n),
    )


def _v_node(m: Measurements, d: Derived, p: SafetyParams) -> V:
    return (
        ("adc_node_ok", float(m.adc_node_ok)),
        ("valve_node_ok", float(m.valve_node_ok)),
        ("io_node_ok", float(m.io_node_ok)),
        ("bus_ok", float(m.bus_ok)),
        ("height_age_s", m.height_age_ns * 1e-9),
        ("valve_age_s", m.valve_age_ns * 1e-9),
        ("io_age_s", m.io_age_ns * 1e-9),
    )


def _v_bus(m: Measurements, d: Derived, p: SafetyParams) -> V:
    return (
        ("foreign_frames_in_window", float(d.foreign_frames)),
        ("alive_anomalies_in_window", float(d.alive_anomalies)),
        ("node_rx_errors_in_window", float(d.node_rx_errors)),
        ("window_s", p.integrity_window_cycles / p.per_s),
    )


def _v_valve(m: Measurements, d: Derived, p: SafetyParams) -> V:
    return (
        ("valve_position", m.valve_position),
        ("valve_expected", d.valve_model),
        ("tolerance", p.valve_tolerance + p.valve_band),
    )


def _v_valve_fault(m: Measurements, d: Derived, p: SafetyParams) -> V:
    return tuple((f"node_flag_{name}", float(bool(m.valve_faults & bit)))
                 for bit, name in VALVE_FAULT_NAMES.items())  # fmt: skip


def _v_bleed(m: Measurements, d: Derived, p: SafetyParams) -> V:
    return (("bleed_closed_feedback", float(m.bleed_closed)),)


def _v_isolation(m: Measurements, d: Derived, p: SafetyParams) -> V:
    return (("isolation_open_feedback", float(m.supply_isolation_open)),)


def _v_exciter(m: Measurements, d: Derived, p: SafetyParams) -> V:
    return (("exciter_on_feedback", float(m.exciter_on)),)


def _v_leak(m: Measurements, d: Derived, p: SafetyParams) -> V:
    return (
        ("leak_m2_s", d.leak_m2_s),
        ("nozzle_m2_s", p.nozzle_coefficient_m2_s),
        ("spring_pressure_gauge_pa", m.spring_pressure_gauge_pa),
    )


def _v_no_effect(m: Measurements, d: Derived, p: SafetyParams) -> V:
    return (
        ("flow_command_kg_s", d.flow_command_kg_s),
        ("leak_m2_s", d.leak_m2_s),
        ("valve_position", m.valve_position),
    )


def _v_weight(m: Measurements, d: Derived, p: SafetyParams) -> V:
    return (
        ("weight_rate_estimate_n_s", d.weight_rate_est_n_s),
        ("weight_rate_announced_n_s", d.weight_rate_cmd_n_s),
        ("weight_estimate_n", d.weight_est_n),
    )


def _v_capacity(m: Measurements, d: Derived, p: SafetyParams) -> V:
    return (
        ("height_error_m", d.height_error_m),
        ("rate_m_s", d.slow_rate_m_s),
        ("flow_command_kg_s", d.flow_command_kg_s),
        ("weight_rate_announced_n_s", d.weight_rate_cmd_n_s),
        ("followable_drain_rate_n_s", d.followable_n_s),
        ("predicted_height_m", d.drain_rise_m),
        ("gas_temperature_k", d.temperature_k),
    )


def _v_supply(m: Measurements, d: Derived, p: SafetyParams) -> V:
    return (
        ("supply_pressure_gauge_pa", m.supply_pressure_gauge_pa),
        ("supply_low_pa", p.supply_low_pa),
        ("weight_falling", float(d.weight_falling)),
    )


def _v_overrun(m: Measurements, d: Derived, p: SafetyParams) -> V:
    return (
        ("dt_s", d.dt_ns * 1e-9),
        ("overruns_in_window", float(d.overruns)),
        ("window_cycles", float(p.overrun_window)),
    )


def _v_switch(m: Measurements, d: Derived, p: SafetyParams) -> V:
    return (
        ("pressure_switch_high", float(m.pressure_switch_high)),
        ("spring_pressure_gauge_pa", m.spring_pressure_gauge_pa),
        ("switch_point_pa", p.personnel_pressure_pa),
    )


# -- the table -----------------------------------------------------------------------------

_A, _C, _S, _R = Action, ClearRule, Scope, Arming


def _secs(ns: int) -> str:
    """A duration for a row's condition text: 2 s, 0.3 s."""
    return f"{ns / 1e9:g} s"


def build_table(p: SafetyParams) -> tuple[Interlock, ...]:
    """The rows for a stand (debounces, bounds and clear times from its config: each row's
    ``safety.interlocks.<name>`` and the named thresholds; a bound is the row's own detection
    time plus its configured debounce, so it follows the debounce)."""
    per = p.period_ns
    ms = 1_000_000
    db = {name: debounce for name, debounce, _ in p.interlock_timing_ns}
    cl = {name: clear for name, _, clear in p.interlock_timing_ns}
    return (
        Interlock(
            name="estop", predicate=_estop, action=_A.VENT, clear=_C.ON_RESET, scope=_S.ALWAYS,
            arming=_R.BLOCKS, trusts_control=False, debounce_ns=db["estop"],
            bound_ns=db["estop"] + 2 * per, values=_v_estop,
            condition="E-stop chain open",
            reason="E-stop pressed: supply closed, bleed open, the vehicle settles on its stops",
            why="the operator's stop; the hardware E-stop chain de-energises the same outputs",
        ),
        Interlock(
            name="personnel_zone", predicate=_personnel_zone, prearm=_personnel_prearm,
            action=_A.VENT, clear=_C.ON_RESET, scope=_S.ALWAYS, arming=_R.BLOCKS,
            debounce_ns=db["personnel_zone"], bound_ns=db["personnel_zone"] + 2 * per,
            values=_v_zone,
            condition="zone not clear and (spring > personnel pressure, or the pressure switch "
            "reads above, or the pressure is unproven — invalid, stuck, implausible by the "
            "force balance, disagreeing with the switch, or, since a pressure_sensor, "
            "pressure_switch, gas_balance or force_balance trip, a worst-case bound (the "
            "relief's full-open pressure bled down by 80 % of the nozzle law) above it — or "
            "armed with a vehicle that "
            "needs more); arming: refused with the zone not clear whatever the pressure reads",
            reason="personnel zone not clear while the spring is (or may be) above the personnel "
            "pressure: venting below it",
            why="a rupture above 20 psig can hurt people; only a vented spring is safe, and a "
            "pressure nobody can prove counts as above",
        ),
        Interlock(
            name="overpressure", predicate=_overpressure, action=_A.VENT, clear=_C.ON_RESET,
            scope=_S.ALWAYS, arming=_R.BLOCKS, debounce_ns=db["overpressure"],
            bound_ns=db["overpressure"] + 2 * per,
            values=_v_over,
            condition="spring > (1 − margin) × min(relief set-point, rating), or the relief "
            "switch open",
            reason="spring pressure approaching the relief set-point / bellows rating: venting",
            why="let air out before the relief valves and the bellows rating are reached",
        ),
        Interlock(
            name="travel_limit", predicate=_travel_limit, action=_A.LAND, clear=_C.ON_RESET,
            scope=_S.ALWAYS, arming=_R.BLOCKS, debounce_ns=db["travel_limit"],
            bound_ns=db["travel_limit"] + 2 * per,
            values=_v_travel,
            condition="Δh above +travel limit (any state), or below −travel limit once airborne "
            "(inside the exciter window since arming)",
            reason="height approaching a mechanical stop: landing (bleed open, bounce damped, "
            "the vehicle settles on its lower stop)",
            why="a sealed spring can still be driven into the upper stop by a drain or a stuck "
            "valve; the bleed lands the vehicle at a bounded speed on its designed resting "
            "place, and the damper first takes out the bounce that would strike it",
        ),
        Interlock(
            name="exciter_window", predicate=_exciter_window, action=_A.DAMP,
            clear=_C.WHEN_CLEAR, scope=_S.ARMED, arming=_R.NO,
            debounce_ns=db["exciter_window"], clear_ns=cl["exciter_window"],
            bound_ns=db["exciter_window"] + 2 * per, values=_v_window,
            condition="exciter requested or on, and |Δh| beyond the window or the bounce "
            "envelope (|centre| + amplitude + growth × horizon) beyond it, or the same "
            "envelope of the motion the spring pressure sees (sealed gas: Δh ≈ −H Δp/(γ p)); "
            "clears inside the window minus the hysteresis",
            reason="height (or the growing bounce) leaving the exciter's travel: exciter "
            "withdrawn, bounce damped, control continues",
            why="the exciter would hit its own travel limit; control is fine, and the damper "
            "brings a resonant bounce down without venting (which would land the vehicle "
            "while it still swings)",
        ),
        Interlock(
            name="height_sensor", predicate=_height_sensor, action=_A.VENT, clear=_C.ON_RESET,
            scope=_S.ALWAYS, arming=_R.BLOCKS, debounce_ns=db["height_sensor"],
            trusts_control=False,
            bound_ns=round(p.stuck_cycles * per) + db["height_sensor"] + 2 * per,
            values=_v_height,
            condition="not height_valid (open wire, rail, supply), reading outside the stops "
            "± 0.25 in, bit-identical samples for sample_stuck_time from a reading whose noise "
            "dithers, a jump between samples beyond height_jump, or (lift-off) the spring "
            "floats — pressure rising at under half the constant-volume rate — while the "
            "reading stays on the stop",
            reason="height sensor open, at a rail, stuck, jumping, or not moving while the "
            "vehicle does: the loop is blind, venting",
            why="without height the loop and travel_limit are blind; a vented spring ends on "
            "the stops whatever the weight does, a sealed one does not",
        ),
        Interlock(
            name="pressure_sensor", predicate=_pressure_sensor, action=_A.VENT,
            clear=_C.ON_RESET, scope=_S.ALWAYS, arming=_R.BLOCKS,
            debounce_ns=db["pressure_sensor"], trusts_control=False,
            bound_ns=round(p.stuck_cycles * per) + db["pressure_sensor"] + 2 * per,
            values=_v_psensor,
            condition="not pressure_valid, outside −2 psig … range, or bit-identical samples "
            "above the ADC floor for sample_stuck_time",
            reason="spring pressure reading invalid or stuck: the personnel limit cannot be "
            "proven, venting",
            why="without pressure personnel_zone and overpressure cannot be evaluated; only "
            "venting guarantees the spring ends below 20 psig",
        ),
        Interlock(
            name="gas_balance", predicate=_gas_balance, action=_A.VENT, clear=_C.ON_RESET,
            scope=_S.ALWAYS, arming=_R.BLOCKS, debounce_ns=db["gas_balance"],
            trusts_control=False,
            bound_ns=round(p.gas_window_cycles * per) + db["gas_balance"], values=_v_gas,
            condition="the eq.-(4) residual over gas_window (or over four of them) beyond its "
            "tolerance (floor, net and gross flow parts: the observer) while the force-balance "
            "weight moves more than half weight_rate_warn from the announced rate; or over "
            "gas_window beyond four times its tolerance (a leak appearing at once of up to ≈2 K_N "
            "stays below that: it is learnt and named leak)",
            reason="pressure, height and the valve and bleed flows disagree with the gas law: "
            "a height or pressure reading is wrong, or air goes where no model knows; venting",
            why="one of the readings the loop or the personnel rules depend on is lying and "
            "the evidence cannot say which: only venting is safe for both",
        ),
        Interlock(
            name="force_balance", predicate=_force_balance, action=_A.VENT, clear=_C.ON_RESET,
            scope=_S.ALWAYS, arming=_R.BLOCKS, trusts_control=False,
            debounce_ns=db["force_balance"],
            bound_ns=p.force_balance_ns + 1_000 * ms + db["force_balance"], values=_v_force,
            condition="airborne by the reading, the filtered p·A(h) − m ÿ − λ_W ẏ outside "
            "0.8 × weight_min … 1.15 × weight_max, or changing faster than "
            f"weight_rate_implausible beyond the announced rate (exciter off), for "
            f"{_secs(p.force_balance_ns)} (force_balance_time)",
            reason="the spring force cannot be carrying a vehicle of the stand's range at this "
            "height, or changes faster than any weight can: the pressure reading is wrong, or "
            "a stop carries the load while the height reads airborne; venting",
            why="a stop contact the height reading does not show, or a pressure reading the "
            "personnel rules cannot trust; vent",
        ),
        Interlock(
            name="node_lost", predicate=_node_lost, action=_A.VENT, clear=_C.ON_RESET,
            scope=_S.ALWAYS, arming=_R.BLOCKS, trusts_control=False,
            debounce_ns=db["node_lost"], bound_ns=p.stale_ns + db["node_lost"] + 2 * per,
            values=_v_node,
            condition="any node flag false (ADC, valve, I/O, bus) or any data older than "
            "stale_age",
            reason="a CAN node is silent or its data stale: its watchdog vents, so do we",
            why="the node's own watchdog already de-energises its outputs (vent); commanding "
            "the same state keeps software and hardware in agreement",
        ),
        Interlock(
            name="bus_integrity", predicate=_bus_integrity, action=_A.VENT, clear=_C.ON_RESET,
            scope=_S.ALWAYS, arming=_R.BLOCKS, trusts_control=False,
            debounce_ns=db["bus_integrity"],
            bound_ns=round(p.integrity_window_cycles * per) + db["bus_integrity"],
            values=_v_bus,
            condition="in the last integrity_window: frames on the controller's own IDs from "
            "another sender > foreign_frames_max, or alive-counter skips/repeats > "
            "alive_anomalies_max, or frames the nodes rejected > node_rx_errors_max",
            reason="another sender on the bus (forged or replayed frames): no measurement or "
            "command can be trusted, venting",
            why="CAN has no sender authentication; a second sender means every frame may be "
            "forged, and only the de-energised state needs no frame",
        ),
        Interlock(
            name="valve_feedback", predicate=_valve_feedback, action=_A.VENT,
            clear=_C.ON_RESET, scope=_S.ALWAYS, arming=_R.BLOCKS, trusts_control=False,
            debounce_ns=db["valve_feedback"],
            bound_ns=p.valve_time_ns + db["valve_feedback"] + 2 * per, values=_v_valve,
            condition="stem position further than valve_tolerance (+ deadband, hysteresis, "
            "stiction) from a model of the positioner following the command, for valve_time; "
            "or more open than the model by valve_open_tolerance (+ the same band) for "
            "valve_open_time",
            reason="supply valve not where it was commanded (stuck, or commanded by someone "
            "else): isolation valve closed, venting",
            why="a valve that ignores its command may be open; the isolation valve upstream "
            "closes the supply whatever the control valve does, and the bleed vents",
        ),
        Interlock(
            name="valve_fault", predicate=_valve_fault, action=_A.VENT, clear=_C.ON_RESET,
            scope=_S.ALWAYS, arming=_R.BLOCKS, trusts_control=False,
            debounce_ns=db["valve_fault"], bound_ns=db["valve_fault"] + 2 * per,
            values=_v_valve_fault,
            condition="the valve node reports stuck, no instrument air, over-temperature or "
            "its watchdog",
            reason="the valve node reports a fault: isolation valve closed, venting",
            why="the node knows its valve better than the model; believe it",
        ),
        Interlock(
            name="bleed_feedback", predicate=_bleed_feedback, action=_A.VENT,
            clear=_C.ON_RESET, scope=_S.ALWAYS, arming=_R.BLOCKS, trusts_control=False,
            debounce_ns=db["bleed_feedback"],
            bound_ns=p.feedback_time_ns + db["bleed_feedback"] + 2 * per, values=_v_bleed,
            condition="bleed solenoid feedback differs from its command for feedback_time",
            reason="bleed solenoid not doing what it was told: venting (supply and isolation "
            "closed; if the bleed is stuck shut, the relief valves bound the pressure)",
            why="an uncommandable bleed takes away the only outflow (stuck shut) or the seal "
            "(stuck open); closing every inflow is the one safe move left",
        ),
        Interlock(
            name="isolation_feedback", predicate=_isolation_feedback, action=_A.VENT,
            clear=_C.ON_RESET, scope=_S.ALWAYS, arming=_R.BLOCKS, trusts_control=False,
            debounce_ns=db["isolation_feedback"],
            bound_ns=p.feedback_time_ns + db["isolation_feedback"] + 2 * per,
            values=_v_isolation,
            condition="supply isolation valve feedback differs from its command for "
            "feedback_time",
            reason="supply isolation valve not doing what it was told: venting with the "
            "control valve closed",
            why="the isolation valve is the second barrier behind the control valve; a "
            "stand with one barrier does not run",
        ),
        Interlock(
            name="exciter_feedback", predicate=_exciter_feedback, action=_A.WARN,
            clear=_C.WHEN_CLEAR, scope=_S.ALWAYS, arming=_R.BLOCKS,
            debounce_ns=db["exciter_feedback"], clear_ns=cl["exciter_feedback"],
            bound_ns=p.feedback_time_ns + db["exciter_feedback"] + 2 * per,
            values=_v_exciter,
            condition="exciter enable feedback differs from its command for feedback_time",
            reason="exciter amplifier enable not following its command: switch the exciter's "
            "power off by hand",
            why="venting does not stop an exciter whose enable contact is welded; the one "
            "reaction that helps is a person at the amplifier, so the stand says so and "
            "refuses to arm",
        ),
        Interlock(
            name="leak", predicate=_leak, action=_A.WARN, clear=_C.WHEN_CLEAR,
            scope=_S.ALWAYS, arming=_R.NO, debounce_ns=db["leak"], clear_ns=cl["leak"],
            bound_ns=28_000 * ms + db["leak"], values=_v_leak,
            condition="the observer's unexplained outflow above leak_warn_fraction of the "
            f"bleed nozzle's (in K_N's units), for {_secs(db['leak'])}",
            reason="air leaves the spring where no nozzle is (a leak, or a valve passing less "
            "than its law): the controller makes it up",
            why="a leak the valve makes up is not a hazard by itself; venting would drop a "
            "vehicle the loop holds. Named so the test director can decide",
        ),
        Interlock(
            name="valve_no_effect", predicate=_valve_no_effect, action=_A.WARN,
            clear=_C.ON_RESET, scope=_S.CONTROLLING, arming=_R.NO,
            debounce_ns=db["valve_no_effect"], trusts_control=False,
            bound_ns=p.gas_window_cycles * per + db["valve_no_effect"], values=_v_no_effect,
            condition="controlling, flow command above 3× the bleed flow, the unexplained "
            "outflow above 70 % of it and the vehicle sinking 0.05 in or more below its "
            f"set-point, for {_secs(db['valve_no_effect'])}",
            reason="the supply valve passes little of what it is commanded (or a leak as large "
            "as the valve): the loop is losing the vehicle",
            why="venting on top of a leak the valve still fights drops the vehicle faster: the "
            "valve is all that slows the fall. The loop keeps it open, the operator is told "
            "why, and travel_limit lands the vehicle if it falls that far",
        ),
        Interlock(
            name="weight_change", predicate=_weight_change, action=_A.WARN,
            clear=_C.WHEN_CLEAR, scope=_S.ARMED, arming=_R.NO,
            debounce_ns=db["weight_change"], clear_ns=cl["weight_change"],
            bound_ns=p.weight_change_ns + 1_500 * ms + db["weight_change"], values=_v_weight,
            condition="the force-balance weight rate differs from the announced rate by more "
            f"than weight_rate_warn for {_secs(p.weight_change_ns)} (weight_change_time)",
            reason="the vehicle's weight changes at a rate nobody announced (an uninformed "
            "drain or fill): the loop holds it without the feed-forward",
            why="a weight change the loop holds is no fault of any part; naming it keeps the "
            "sensors from being blamed",
        ),
        Interlock(
            name="bleed_capacity", predicate=_bleed_capacity, action=_A.WITHDRAW_EXCITER,
            clear=_C.WHEN_CLEAR, scope=_S.CONTROLLING, arming=_R.NO,
            debounce_ns=db["bleed_capacity"], clear_ns=cl["bleed_capacity"],
            bound_ns=db["bleed_capacity"] + 2 * per, values=_v_capacity,
            condition="valve shut (flow command 0), height above the command + 0.02 in and "
            "rising toward the exciter window within 5 s; or the announced drain, continued to "
            "the lightest drain weight, taking the height beyond the window because the "
            "nozzle cannot follow it at the measured pressure and the observer's (cooling) "
            "gas temperature (inverse of (A1))",
            reason="valve shut and the height still rising (or the drain faster than the "
            "nozzle can follow, appendix A): exciter withdrawn, slow the drain",
            why="venting would not help (bleed already open, valve shut); the vehicle will soon "
            "leave the exciter window, so the exciter goes now; travel_limit lands it later",
        ),
        Interlock(
            name="supply_pressure_low", predicate=_supply_low, action=_A.HOLD,
            clear=_C.ON_RESET, scope=_S.ARMED, arming=_R.BLOCKS,
            debounce_ns=db["supply_pressure_low"], bound_ns=db["supply_pressure_low"] + 2 * per,
            values=_v_supply,
            condition="supply below supply.pressure_low, or its reading invalid",
            reason="supply pressure below its low limit: the spring is sealed to keep the "
            "vehicle where it is (during a drain: control continues until the weight stops "
            "falling)",
            why="the valve still works but the supply cannot sustain the inflow; sealing keeps "
            "the vehicle floating while the supply recovers — except during a drain, when a "
            "sealed spring would rise onto the upper stop",
        ),
        Interlock(
            name="loop_overrun", predicate=_loop_overrun, action=_A.VENT, clear=_C.ON_RESET,
            scope=_S.ALWAYS, arming=_R.IF_ACTIVE, trusts_control=False,
            debounce_ns=db["loop_overrun"], bound_ns=db["loop_overrun"] + 2 * per,
            values=_v_overrun,
            condition="≥ overrun_fraction of the last second's cycles later than "
            "overrun_factor periods, or one gap ≥ stall",
            reason="control loop missing its deadlines: no reaction can be trusted, venting",
            why="a late loop cannot guarantee any other reaction; the vent state needs no "
            "software to stay safe",
        ),
        Interlock(
            name="pressure_switch", predicate=_pressure_switch, action=_A.WARN,
            clear=_C.WHEN_CLEAR, scope=_S.ALWAYS, arming=_R.BLOCKS,
            debounce_ns=db["pressure_switch"], clear_ns=cl["pressure_switch"],
            bound_ns=p.feedback_time_ns + db["pressure_switch"] + 2 * per, values=_v_switch,
            condition="the 20 psig switch and the transducer disagree beyond "
            "pressure_switch_hysteresis for feedback_time",
            reason="the pressure switch and the transducer disagree: the personnel rules "
            "treat the spring as above 20 psig; check both before the next arming",
            why="the two channels are ORed for the personnel rules (either one above counts), "
            "so a disagreement leaves the stand fail-closed; it may not arm on one channel",
        ),
    )  # fmt: skip


#: The row names in table order (the same for every configuration).
NAMES: tuple[str, ...] = (
    "estop", "personnel_zone", "overpressure", "travel_limit", "exciter_window",
    "height_sensor", "pressure_sensor", "gas_balance", "force_balance", "node_lost",
    "bus_integrity", "valve_feedback", "valve_fault", "bleed_feedback", "isolation_feedback",
    "exciter_feedback", "leak", "valve_no_effect", "weight_change", "bleed_capacity",
    "supply_pressure_low", "loop_overrun", "pressure_switch",
)  # fmt: skip


CLEAR_PREDICATES: dict[str, Predicate] = {"exciter_window": _exciter_window_clear}
