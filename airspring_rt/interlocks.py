"""The interlock table: declarative, pure, evaluated once per cycle (DESIGN.md "Safety is
declarative"; PX4's failsafe: the highest active action wins).

Each :class:`Interlock` names a pure predicate over the cycle's :class:`~airspring_rt.io.
Measurements`, the configured :class:`InterlockParams` and the :class:`Derived` quantities the
:class:`Tracker` keeps (weight estimate, frozen-reading counter, valve-effect window, overrun
rate …), a debounce, an ordered :class:`Action`, a :class:`ClearRule`, a scope (some
predicates only mean something while the loop controls), a detection bound the scenario tests
hold it to, and the plain-language reason an event carries.

The reaction table (what each action does to the outputs, and why each trip gets the action it
has) is :data:`REACTIONS` and :data:`WHY` here and ``docs/SAFETY.md`` for people.

Hot path: :meth:`InterlockBank.evaluate` does no string formatting and allocates nothing unless
an interlock changes state (an *edge*); only then are the values that tripped it rendered.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass

from airspring_rt.config import StandConfig
from airspring_rt.io import Measurements, Outputs

IN_M = 0.0254
PSI_PA = 6894.757293168
LB_N = 4.4482216152605


class Action(enum.IntEnum):
    """Ordered: the highest active action wins."""

    NONE = 0
    WARN = 1  # tell the test director; nothing changes
    WITHDRAW_EXCITER = 2  # exciter permission withdrawn (the request is cancelled)
    HOLD = 3  # spring sealed: supply valve closed, bleed closed, exciter off; latched fault
    VENT = 4  # de-energised: supply valve closed, bleed open, exciter off; latched fault

    @property
    def label(self) -> str:
        return self.name.lower()


class ClearRule(enum.StrEnum):
    WHEN_CLEAR = "when_clear"  # the trip ends when its condition has gone
    ON_RESET = "on_reset"  # the trip ends on an operator reset once its condition has gone
    NEVER = "never"  # only a restart of the daemon ends it


class Scope(enum.StrEnum):
    ALWAYS = "always"  # evaluated in every state
    ARMED = "armed"  # evaluated only while armed (the loop controls); false otherwise


# What each action does to the outputs. De-energised outputs are the vent state (io.Outputs).
HOLD_OUTPUTS = Outputs(
    valve_opening=0.0, valve_enable=False, bleed_energised=True, exciter_enable=False, beacon=True
)
REACTIONS: dict[Action, Outputs | None] = {
    Action.NONE: None,  # no change
    Action.WARN: None,  # no change
    Action.WITHDRAW_EXCITER: None,  # control continues; exciter_enable forced off
    Action.HOLD: HOLD_OUTPUTS,
    Action.VENT: Outputs.safe(),
}


@dataclass(frozen=True, slots=True)
class InterlockParams:
    """Thresholds, computed once from the configuration (SI)."""

    period_ns: int
    gain_v_per_m: float
    voltage_at_design_height_v: float
    on_stop_below_v: float  # below this the vehicle rests on its lower stop
    height_v_min: float  # plausible pot reading: the stops ± a margin
    height_v_max: float
    area_m2: float
    area_slope_m: float
    atmospheric_pressure_abs_pa: float
    weight_max_n: float
    personnel_pressure_pa: float
    overpressure_pa: float
    travel_limit_m: float
    exciter_window_m: float
    stale_ns: int
    frozen_cycles: int
    frozen_pressure_pa: float
    frozen_valve: float
    pressure_min_pa: float
    pressure_max_pa: float
    plausibility_tolerance_pa: float
    plausibility_cycles: int
    supply_low_pa: float
    bleed_kg_s_per_pa: float  # K_N / g
    valve_excess_kg_s: float
    valve_window_ns: int
    valve_effect_pa: float
    valve_effect_m: float
    bleed_margin_m: float
    rise_cycles: int
    rise_m: float
    followable_n_s_per_pa: float  # inverse (A1): followable drain rate per Pa absolute
    overrun_factor: float
    overrun_window: int
    overrun_max: int
    stall_ns: int
    us_units: bool

    @classmethod
    def from_config(cls, cfg: StandConfig, on_stop_below_v: float) -> InterlockParams:
        s, lim, a = cfg.spring, cfg.limits, cfg.air
        pot = cfg.sensors.potentiometer
        period_ns = cfg.control.period_ns
        per_s = 1e9 / period_ns
        margin = 1.0 - lim.pressure_margin_fraction
        v_span = pot.gain_v_per_m * (lim.stop_travel_m + 0.25 * IN_M)
        return cls(
            period_ns=period_ns,
            gain_v_per_m=pot.gain_v_per_m,
            voltage_at_design_height_v=pot.voltage_at_design_height_v,
            on_stop_below_v=on_stop_below_v,
            height_v_min=max(pot.voltage_at_design_height_v - v_span, 0.0),
            height_v_max=min(pot.voltage_at_design_height_v + v_span, pot.supply_v),
            area_m2=s.effective_area_m2,
            area_slope_m=s.area_slope_m,
            atmospheric_pressure_abs_pa=a.atmospheric_pressure_abs_pa,
            weight_max_n=cfg.vehicle.weight_max_n,
            personnel_pressure_pa=lim.personnel_pressure_gauge_pa,
            overpressure_pa=margin
            * min(lim.relief.setpoint_gauge_pa, lim.pressure_rating_gauge_pa),
            travel_limit_m=0.8 * lim.stop_travel_m,
            exciter_window_m=lim.exciter_travel_m,
            stale_ns=100_000_000,
            frozen_cycles=max(2, math.ceil(0.5 * per_s)),
            frozen_pressure_pa=2.0 * PSI_PA,  # > what a 670 lb/s drain moves in 0.5 s
            frozen_valve=0.05,
            pressure_min_pa=-2.0 * PSI_PA,
            pressure_max_pa=cfg.sensors.spring_pressure.range_gauge_pa * 0.999,
            plausibility_tolerance_pa=max(
                10.0 * PSI_PA, 0.2 * cfg.vehicle.weight_max_n / s.effective_area_m2
            ),
            plausibility_cycles=max(1, math.ceil(0.5 * per_s)),
            supply_low_pa=cfg.supply.pressure_low_gauge_pa,
            bleed_kg_s_per_pa=cfg.bleed.nozzle_coefficient_m2_s / a.gravity_m_s2,
            valve_excess_kg_s=0.02 * cfg.supply.valve.flow_capacity_kg_s,
            valve_window_ns=1_000_000_000,
            valve_effect_pa=0.3 * PSI_PA,
            valve_effect_m=0.005 * IN_M,
            bleed_margin_m=0.02 * IN_M,
            rise_cycles=max(2, math.ceil(0.5 * per_s)),
            rise_m=0.002 * IN_M,
            followable_n_s_per_pa=cfg.bleed.nozzle_coefficient_m2_s
            * s.effective_area_m2
            * s.gamma
            * a.rt_m2_s2
            / (s.volume_design_m3 * a.gravity_m_s2),
            overrun_factor=1.5,
            overrun_window=max(10, round(per_s)),
            # 20 % of a second's cycles late: an occasional skipped period changes nothing (the
            # controller steps exact multiples of the period; tau_n ~75 ms), a fifth of them
            # lost means the machine cannot keep the loop; a 100 ms gap is a stall
            overrun_max=max(2, round(0.2 * round(per_s))),
            stall_ns=100_000_000,
            us_units=cfg.display_units == "us",
        )

    def pressure_for_weight_pa(self, weight_n: float, dh_m: float) -> float:
        """Static gauge pressure that carries ``weight_n`` at H + dh (eq. 2)."""
        return weight_n / max(self.area_m2 - self.area_slope_m * dh_m, 1e-9)


@dataclass(slots=True)
class Derived:
    """What the tracker derives each cycle; read by the predicates. Mutated in place."""

    armed: bool = False
    controlling: bool = False
    dh_m: float = 0.0
    height_error_m: float = 0.0  # measured − active command
    on_stops: bool = False
    airborne: bool = False  # armed and has been inside the exciter window since arming
    weight_est_n: float = math.nan  # NaN: unknown (latched at lift-off/arm, follows the rate)
    weight_rate_n_s: float = 0.0  # the programme's known rate (negative: drain)
    pressure_expected_pa: float = math.nan
    implausible_cycles: int = 0
    frozen_cycles: int = 0
    frozen_pressure_ref_pa: float = 0.0
    frozen_valve_ref: float = 0.0
    frozen_moved: bool = False
    flow_command_kg_s: float = 0.0  # last cycle's controller output
    balance_kg_s: float = 0.0  # bleed flow + feed-forward: what holds the spring as it is
    valve_shut: bool = False  # flow command clamped at 0
    valve_window_start_ns: int = -1  # -1: no excess commanded
    valve_ref_pa: float = 0.0
    valve_ref_dh_m: float = 0.0
    rising_m: float = 0.0  # height change over the last rise window (filtered)
    followable_n_s: float = math.inf
    overruns: int = 0  # in the last overrun_window cycles
    dt_ns: int = 0


class Tracker:
    """Keeps :class:`Derived` up to date. Fixed-size buffers allocated once; no per-cycle
    allocation beyond floats."""

    def __init__(self, p: InterlockParams) -> None:
        self.p = p
        self.d = Derived()
        self._last_v = math.nan
        self._h_filt = math.nan
        self._rise_buf = [0.0] * p.rise_cycles
        self._rise_i = 0
        self._rise_n = 0
        self._over_buf = bytearray(p.overrun_window)
        self._over_i = 0

    def disarmed(self) -> None:
        """Called whenever the loop stops controlling (disarm, trip)."""
        d = self.d
        d.airborne = False
        d.weight_est_n = math.nan
        d.pressure_expected_pa = math.nan
        d.implausible_cycles = 0
        d.valve_window_start_ns = -1
        d.frozen_cycles = 0

    def update(
        self,
        now_ns: int,
        dt_ns: int,
        m: Measurements,
        armed: bool,
        controlling: bool,
        height_command_m: float,
        flow_command_kg_s: float,
        feedforward_kg_s: float,
        flow_limit_kg_s: float,
        weight_rate_n_s: float,
    ) -> Derived:
        p, d = self.p, self.d
        d.armed = armed
        d.controlling = controlling
        d.dt_ns = dt_ns
        v = m.height_v
        dh = (v - p.voltage_at_design_height_v) / p.gain_v_per_m
        d.dh_m = dh
        d.height_error_m = dh - height_command_m
        d.on_stops = v < p.on_stop_below_v
        d.weight_rate_n_s = weight_rate_n_s
        pg = m.spring_pressure_gauge_pa
        # -- loop timing
        over = 1 if dt_ns > p.overrun_factor * p.period_ns else 0
        d.overruns += over - self._over_buf[self._over_i]
        self._over_buf[self._over_i] = over
        self._over_i = (self._over_i + 1) % p.overrun_window
        if not armed:
            self.disarmed()
        # -- airborne and the weight estimate
        # (hysteresis: the lower travel limit applies once the vehicle is inside the exciter
        # window, so lifting off the stops never trips it)
        if armed and not d.airborne and abs(dh) < p.exciter_window_m and m.height_valid:
            d.airborne = True
            if m.pressure_valid:
                d.weight_est_n = pg * (p.area_m2 - p.area_slope_m * dh)
        if armed and not math.isnan(d.weight_est_n):
            d.weight_est_n += weight_rate_n_s * dt_ns * 1e-9
            d.pressure_expected_pa = p.pressure_for_weight_pa(d.weight_est_n, dh)
            if d.airborne and not d.on_stops:
                bad = abs(pg - d.pressure_expected_pa) > p.plausibility_tolerance_pa
                d.implausible_cycles = d.implausible_cycles + 1 if bad else 0
        # -- frozen height reading: identical samples while the valve or the pressure moves
        if v == self._last_v and armed and d.airborne:
            if d.frozen_cycles == 0:
                d.frozen_pressure_ref_pa = pg
                d.frozen_valve_ref = m.valve_position
            d.frozen_cycles += 1
            d.frozen_moved = (
                abs(pg - d.frozen_pressure_ref_pa) > p.frozen_pressure_pa
                or abs(m.valve_position - d.frozen_valve_ref) > p.frozen_valve
            )
        else:
            d.frozen_cycles = 0
            d.frozen_moved = False
        self._last_v = v
        # -- valve effect: commanded well above the balance and neither pressure nor height rise
        d.flow_command_kg_s = flow_command_kg_s
        # the balance: what the bleed takes out now, plus what a known weight *increase* needs
        # (during a drain the feed-forward is negative and also carries the bleed's fall-off;
        # ignoring it keeps the check conservative)
        d.balance_kg_s = p.bleed_kg_s_per_pa * (pg + p.atmospheric_pressure_abs_pa) + max(
            feedforward_kg_s, 0.0
        )
        d.valve_shut = controlling and flow_command_kg_s <= 0.0
        excess = controlling and flow_command_kg_s - d.balance_kg_s > p.valve_excess_kg_s
        if not excess:
            d.valve_window_start_ns = -1
        elif (
            d.valve_window_start_ns < 0
            or pg - d.valve_ref_pa > p.valve_effect_pa
            or dh - d.valve_ref_dh_m > p.valve_effect_m
        ):
            d.valve_window_start_ns = now_ns
            d.valve_ref_pa = pg
            d.valve_ref_dh_m = dh
        del flow_limit_kg_s
        # -- is the height rising? (filtered height now vs one rise window ago)
        a = 0.1
        self._h_filt = dh if math.isnan(self._h_filt) else self._h_filt + a * (dh - self._h_filt)
        old = self._rise_buf[self._rise_i]
        self._rise_buf[self._rise_i] = self._h_filt
        self._rise_i = (self._rise_i + 1) % p.rise_cycles
        self._rise_n = min(self._rise_n + 1, p.rise_cycles)
        d.rising_m = self._h_filt - old if self._rise_n == p.rise_cycles else 0.0
        d.followable_n_s = p.followable_n_s_per_pa * (pg + p.atmospheric_pressure_abs_pa)
        return d


# -- predicates (pure) ---------------------------------------------------------------------

Predicate = Callable[[Measurements, Derived, InterlockParams], bool]
Values = Callable[[Measurements, Derived, InterlockParams], tuple[tuple[str, float], ...]]


def _estop(m: Measurements, d: Derived, p: InterlockParams) -> bool:
    return not m.estop_ok


def _needs_above_personnel(d: Derived, p: InterlockParams) -> bool:
    w = p.weight_max_n if math.isnan(d.weight_est_n) else d.weight_est_n
    return p.pressure_for_weight_pa(w, 0.0) > p.personnel_pressure_pa


def _personnel_zone(m: Measurements, d: Derived, p: InterlockParams) -> bool:
    if m.zone_clear:
        return False
    above = not m.pressure_valid or m.spring_pressure_gauge_pa > p.personnel_pressure_pa
    return above or (d.armed and _needs_above_personnel(d, p))


def _overpressure(m: Measurements, d: Derived, p: InterlockParams) -> bool:
    return m.relief_open or m.spring_pressure_gauge_pa > p.overpressure_pa


def _travel_limit(m: Measurements, d: Derived, p: InterlockParams) -> bool:
    if not m.height_valid:
        return False
    return d.dh_m > p.travel_limit_m or (d.airborne and d.dh_m < -p.travel_limit_m)


def _exciter_window(m: Measurements, d: Derived, p: InterlockParams) -> bool:
    return abs(d.dh_m) > p.exciter_window_m


def _height_sensor(m: Measurements, d: Derived, p: InterlockParams) -> bool:
    if not m.height_valid or not p.height_v_min <= m.height_v <= p.height_v_max:
        return True
    return d.frozen_cycles >= p.frozen_cycles and d.frozen_moved


def _pressure_sensor(m: Measurements, d: Derived, p: InterlockParams) -> bool:
    pg = m.spring_pressure_gauge_pa
    if not m.pressure_valid or not p.pressure_min_pa <= pg <= p.pressure_max_pa:
        return True
    return d.implausible_cycles >= p.plausibility_cycles


def _node_lost(m: Measurements, d: Derived, p: InterlockParams) -> bool:
    flags = m.adc_node_ok and m.valve_node_ok and m.io_node_ok and m.bus_ok and m.nodes_ok
    oldest = max(m.height_age_ns, m.pressure_age_ns, m.valve_age_ns, m.io_age_ns)
    return not flags or oldest > p.stale_ns


def _valve_no_effect(m: Measurements, d: Derived, p: InterlockParams) -> bool:
    start = d.valve_window_start_ns
    return start >= 0 and m.t_ns - start >= p.valve_window_ns


def _bleed_capacity(m: Measurements, d: Derived, p: InterlockParams) -> bool:
    if not d.controlling:
        return False
    measured = d.valve_shut and d.height_error_m > p.bleed_margin_m and d.rising_m > p.rise_m
    predicted = -d.weight_rate_n_s > d.followable_n_s
    return measured or predicted


def _supply_low(m: Measurements, d: Derived, p: InterlockParams) -> bool:
    return not m.supply_pressure_valid or m.supply_pressure_gauge_pa < p.supply_low_pa


def _loop_overrun(m: Measurements, d: Derived, p: InterlockParams) -> bool:
    return d.overruns >= p.overrun_max or d.dt_ns > p.stall_ns


# -- the values an event shows (rendered on edges only) -----------------------------------


def _v_pressure(m: Measurements, d: Derived, p: InterlockParams) -> tuple[tuple[str, float], ...]:
    return (
        ("spring_pressure_gauge_pa", m.spring_pressure_gauge_pa),
        ("pressure_expected_pa", d.pressure_expected_pa),
        ("weight_estimate_n", d.weight_est_n),
    )


def _v_estop(m: Measurements, d: Derived, p: InterlockParams) -> tuple[tuple[str, float], ...]:
    return (
        ("estop_ok", float(m.estop_ok)),
        ("spring_pressure_gauge_pa", m.spring_pressure_gauge_pa),
    )


def _v_zone(m: Measurements, d: Derived, p: InterlockParams) -> tuple[tuple[str, float], ...]:
    return (
        ("zone_clear", float(m.zone_clear)),
        ("spring_pressure_gauge_pa", m.spring_pressure_gauge_pa),
        ("personnel_pressure_pa", p.personnel_pressure_pa),
        ("weight_estimate_n", d.weight_est_n),
    )


def _v_over(m: Measurements, d: Derived, p: InterlockParams) -> tuple[tuple[str, float], ...]:
    return (
        ("spring_pressure_gauge_pa", m.spring_pressure_gauge_pa),
        ("threshold_pa", p.overpressure_pa),
        ("relief_open", float(m.relief_open)),
    )


def _v_travel(m: Measurements, d: Derived, p: InterlockParams) -> tuple[tuple[str, float], ...]:
    return (("dh_m", d.dh_m), ("limit_m", p.travel_limit_m))


def _v_window(m: Measurements, d: Derived, p: InterlockParams) -> tuple[tuple[str, float], ...]:
    return (("dh_m", d.dh_m), ("window_m", p.exciter_window_m))


def _v_height(m: Measurements, d: Derived, p: InterlockParams) -> tuple[tuple[str, float], ...]:
    return (
        ("height_v", m.height_v),
        ("height_valid", float(m.height_valid)),
        ("identical_samples", float(d.frozen_cycles)),
        ("valve_position", m.valve_position),
        ("spring_pressure_gauge_pa", m.spring_pressure_gauge_pa),
    )


def _v_psensor(m: Measurements, d: Derived, p: InterlockParams) -> tuple[tuple[str, float], ...]:
    return (("pressure_valid", float(m.pressure_valid)), *_v_pressure(m, d, p))


def _v_node(m: Measurements, d: Derived, p: InterlockParams) -> tuple[tuple[str, float], ...]:
    return (
        ("adc_node_ok", float(m.adc_node_ok)),
        ("valve_node_ok", float(m.valve_node_ok)),
        ("io_node_ok", float(m.io_node_ok)),
        ("bus_ok", float(m.bus_ok)),
        ("height_age_s", m.height_age_ns * 1e-9),
        ("valve_age_s", m.valve_age_ns * 1e-9),
        ("io_age_s", m.io_age_ns * 1e-9),
    )


def _v_valve(m: Measurements, d: Derived, p: InterlockParams) -> tuple[tuple[str, float], ...]:
    return (
        ("flow_command_kg_s", d.flow_command_kg_s),
        ("balance_kg_s", d.balance_kg_s),
        ("valve_position", m.valve_position),
        ("pressure_rise_pa", m.spring_pressure_gauge_pa - d.valve_ref_pa),
        ("height_rise_m", d.dh_m - d.valve_ref_dh_m),
    )


def _v_bleed(m: Measurements, d: Derived, p: InterlockParams) -> tuple[tuple[str, float], ...]:
    return (
        ("height_error_m", d.height_error_m),
        ("rise_in_window_m", d.rising_m),
        ("flow_command_kg_s", d.flow_command_kg_s),
        ("weight_rate_n_s", d.weight_rate_n_s),
        ("followable_drain_rate_n_s", d.followable_n_s),
    )


def _v_supply(m: Measurements, d: Derived, p: InterlockParams) -> tuple[tuple[str, float], ...]:
    return (
        ("supply_pressure_gauge_pa", m.supply_pressure_gauge_pa),
        ("supply_low_pa", p.supply_low_pa),
    )


def _v_overrun(m: Measurements, d: Derived, p: InterlockParams) -> tuple[tuple[str, float], ...]:
    return (
        ("dt_s", d.dt_ns * 1e-9),
        ("overruns_in_window", float(d.overruns)),
        ("window_cycles", float(p.overrun_window)),
    )


@dataclass(frozen=True, slots=True)
class Interlock:
    name: str
    predicate: Predicate
    debounce_ns: int
    action: Action
    clear: ClearRule
    scope: Scope
    bound_ns: int  # detection bound: condition true → trip, what the scenario tests hold
    reason: str  # plain language, what it means and what the stand does
    values: Values
    clear_ns: int = 0  # when_clear: the condition must stay false this long (no flicker)


_P = 4_000_000  # one nominal period at 250 Hz, for the bounds (the tests use the config's)

TABLE: tuple[Interlock, ...] = (
    Interlock("estop", _estop, 0, Action.VENT, ClearRule.ON_RESET, Scope.ALWAYS, 2 * _P,
              "E-stop pressed: supply closed, bleed open, the vehicle settles on its stops",
              _v_estop),
    Interlock("personnel_zone", _personnel_zone, 0, Action.VENT, ClearRule.ON_RESET,
              Scope.ALWAYS, 2 * _P,
              "personnel zone not clear while the spring is (or would be) above the personnel "
              "pressure: venting below it", _v_zone),
    Interlock("overpressure", _overpressure, 12_000_000, Action.VENT, ClearRule.ON_RESET,
              Scope.ALWAYS, 12_000_000 + 2 * _P,
              "spring pressure approaching the relief set-point / bellows rating: venting",
              _v_over),
    Interlock("travel_limit", _travel_limit, 20_000_000, Action.VENT, ClearRule.ON_RESET,
              Scope.ARMED, 20_000_000 + 2 * _P,
              "height approaching a mechanical stop: venting (the vehicle settles on its "
              "lower stop)", _v_travel),
    Interlock("exciter_window", _exciter_window, 0, Action.WITHDRAW_EXCITER,
              ClearRule.WHEN_CLEAR, Scope.ARMED, 2 * _P,
              "height outside the exciter's travel: exciter permission withdrawn", _v_window),
    Interlock("height_sensor", _height_sensor, 8_000_000, Action.VENT, ClearRule.ON_RESET,
              Scope.ALWAYS, 1_000_000_000,
              "height sensor open, at a rail or frozen: the loop is blind, venting",
              _v_height),
    Interlock("pressure_sensor", _pressure_sensor, 8_000_000, Action.VENT, ClearRule.ON_RESET,
              Scope.ALWAYS, 600_000_000,
              "spring pressure reading invalid or implausible for the weight carried: the "
              "personnel limit cannot be proven, venting", _v_psensor),
    Interlock("node_lost", _node_lost, 0, Action.VENT, ClearRule.ON_RESET, Scope.ALWAYS,
              100_000_000 + 2 * _P,
              "a CAN node is silent or its data stale: its watchdog vents, so do we",
              _v_node),
    Interlock("valve_no_effect", _valve_no_effect, 0, Action.VENT, ClearRule.ON_RESET,
              Scope.ARMED, 1_000_000_000 + 2 * _P,
              "supply valve commanded open above the balance and neither pressure nor height "
              "rises: the valve is not trusted, venting", _v_valve),
    Interlock("bleed_capacity", _bleed_capacity, 500_000_000, Action.WITHDRAW_EXCITER,
              ClearRule.WHEN_CLEAR, Scope.ARMED, 500_000_000 + 2 * _P,
              "valve shut and the height still rising (or the drain faster than the nozzle "
              "can follow, appendix A): exciter withdrawn, slow the drain", _v_bleed,
              clear_ns=3_000_000_000),
    Interlock("supply_pressure_low", _supply_low, 200_000_000, Action.HOLD,
              ClearRule.ON_RESET, Scope.ARMED, 200_000_000 + 2 * _P,
              "supply pressure below its low limit: the spring is sealed to keep the vehicle "
              "where it is", _v_supply),
    Interlock("loop_overrun", _loop_overrun, 0, Action.VENT, ClearRule.ON_RESET,
              Scope.ALWAYS, 2 * _P,
              "control loop missing its deadlines: no reaction can be trusted, venting",
              _v_overrun),
)  # fmt: skip

NAMES: tuple[str, ...] = tuple(i.name for i in TABLE)

# Why each trip vents or holds (the reaction table; docs/SAFETY.md shows it).
WHY: dict[str, str] = {
    "estop": "the operator's stop; the hardware chain de-energises the same outputs",
    "personnel_zone": "a rupture above 20 psig can hurt people; only a vented spring is safe",
    "overpressure": "let air out before the relief valves and the bellows rating are reached",
    "travel_limit": "a sealed spring can still be driven into the upper stop by a drain or a "
    "stuck valve; venting lands the vehicle on the lower stop, its designed resting place",
    "exciter_window": "the exciter would hit its own travel limit; control is still fine",
    "height_sensor": "without height the loop and travel_limit are blind; a vented spring ends "
    "on the stops whatever the weight does, a sealed one does not",
    "pressure_sensor": "without pressure personnel_zone and overpressure cannot be evaluated; "
    "only venting guarantees the spring ends below 20 psig",
    "node_lost": "the node's own watchdog already de-energises its outputs (vent); commanding "
    "the same state keeps software and hardware in agreement",
    "valve_no_effect": "a valve that ignores 'open' may ignore 'close'; keep the bleed (the "
    "only outflow) open rather than trap a stuck valve's inflow",
    "bleed_capacity": "venting would not help (bleed already open, valve shut); the vehicle "
    "will soon leave the exciter window, so the exciter goes now; travel_limit vents later",
    "supply_pressure_low": "the valve still works but the supply cannot sustain the inflow; "
    "sealing keeps the vehicle floating while the supply recovers; the other interlocks still "
    "vent on top",
    "loop_overrun": "a late loop cannot guarantee any other reaction; the vent state needs no "
    "software to stay safe",
}


# -- evaluation -----------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class InterlockEvent:
    kind: str  # "trip" | "clear"
    name: str
    t_ns: int
    action: Action
    values: tuple[tuple[str, float], ...]
    reason: str
    detail: str


def _fmt(name: str, value: float, us: bool) -> str:
    if math.isnan(value):
        for suffix in ("_n_s", "_kg_s", "_pa", "_n", "_m"):
            if name.endswith(suffix):
                return f"{name[: -len(suffix)]}=unknown"
        return f"{name}=unknown"
    if us:
        if name.endswith("_pa"):
            return f"{name[:-3]}={value / PSI_PA:.2f} psig"
        if name.endswith("_m"):
            return f"{name[:-2]}={value / IN_M:+.4f} in"
        if name.endswith("_n_s"):
            return f"{name[:-4]}={value / LB_N:.0f} lb/s"
        if name.endswith("_n"):
            return f"{name[:-2]}={value / LB_N:.0f} lb"
        if name.endswith("_kg_s"):
            return f"{name[:-5]}={value / 0.45359237:.4f} lb/s"
    return f"{name}={value:.6g}"


def render_values(values: tuple[tuple[str, float], ...], us: bool) -> str:
    return ", ".join(_fmt(k, v, us) for k, v in values)


class InterlockBank:
    """The table's run-time state: per interlock, whether its condition holds, since when,
    and whether it is tripped (active). Not thread-safe; one cycle calls it."""

    def __init__(self, p: InterlockParams, table: tuple[Interlock, ...] = TABLE) -> None:
        self.p = p
        self.table = table
        n = len(table)
        self.cond = [False] * n
        self.since_ns = [-1] * n
        self.active = [False] * n
        self._names: tuple[str, ...] = ()
        self._highest = Action.NONE
        self._forced = [False] * n
        self.false_since_ns = [-1] * n
        self._was = [False] * n

    @property
    def active_names(self) -> tuple[str, ...]:
        return self._names

    @property
    def highest(self) -> Action:
        return self._highest

    def is_active(self, name: str) -> bool:
        return self.active[NAMES.index(name)] if name in NAMES else False

    def _refresh(self) -> None:
        self._names = tuple(il.name for il, a in zip(self.table, self.active, strict=True) if a)
        self._highest = max(
            (il.action for il, a in zip(self.table, self.active, strict=True) if a),
            default=Action.NONE,
        )

    def _event(
        self, kind: str, k: int, now_ns: int, m: Measurements, d: Derived, extra: str = ""
    ) -> InterlockEvent:
        il = self.table[k]
        vals = il.values(m, d, self.p)
        detail = f"{il.action.label}: {il.reason}; {render_values(vals, self.p.us_units)}{extra}"
        if kind == "clear":
            detail = f"{il.name} cleared ({il.clear.value}); {render_values(vals, self.p.us_units)}"
        return InterlockEvent(kind, il.name, now_ns, il.action, vals, il.reason, detail)

    def evaluate(self, now_ns: int, m: Measurements, d: Derived) -> tuple[InterlockEvent, ...]:
        """One cycle: update conditions, debounce, trip and clear. Returns the edges."""
        events: list[InterlockEvent] | None = None
        p = self.p
        for k, il in enumerate(self.table):
            c = (d.armed or il.scope is Scope.ALWAYS) and il.predicate(m, d, p)
            self._was[k] = self.cond[k]
            self.cond[k] = c
            if c:
                if self.since_ns[k] < 0:
                    self.since_ns[k] = now_ns
                if not self.active[k] and now_ns - self.since_ns[k] >= il.debounce_ns:
                    self.active[k] = True
                    events = events or []
                    events.append(self._event("trip", k, now_ns, m, d))
            else:
                self.since_ns[k] = -1
                if self.false_since_ns[k] < 0 or c != self._was[k]:
                    self.false_since_ns[k] = now_ns
                if (
                    self.active[k]
                    and il.clear is ClearRule.WHEN_CLEAR
                    and not self._forced[k]
                    and now_ns - self.false_since_ns[k] >= il.clear_ns
                ):
                    self.active[k] = False
                    events = events or []
                    events.append(self._event("clear", k, now_ns, m, d))
        if events is None:
            return ()
        self._refresh()
        return tuple(events)

    def force(self, name: str, now_ns: int, why: str) -> InterlockEvent:
        """Trip ``name`` from outside the table (a port raised): it clears only on reset."""
        k = NAMES.index(name)
        il = self.table[k]
        self.active[k] = True
        self._forced[k] = True
        self._refresh()
        return InterlockEvent(
            "trip", name, now_ns, il.action, (), il.reason, f"{il.action.label}: {il.reason}; {why}"
        )

    def blocking_reset(self) -> tuple[str, ...]:
        """Active trips a reset cannot clear now: condition still true, or clear rule never."""
        return tuple(
            il.name
            for k, il in enumerate(self.table)
            if self.active[k] and (self.cond[k] or il.clear is ClearRule.NEVER)
        )

    def reset(self, now_ns: int, m: Measurements, d: Derived) -> tuple[InterlockEvent, ...]:
        """Operator reset: clear every active on-reset trip whose condition has gone."""
        out: list[InterlockEvent] = []
        for k, il in enumerate(self.table):
            if self.active[k] and not self.cond[k] and il.clear is not ClearRule.NEVER:
                self.active[k] = False
                self._forced[k] = False
                out.append(self._event("clear", k, now_ns, m, d))
        if out:
            self._refresh()
        return tuple(out)
