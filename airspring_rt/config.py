"""Typed, frozen configuration of the stand, in SI units.

The YAML files (``config/langley.yaml``, ``config/sim.yaml``) write every quantity with its
unit ("7.25 in", "60 s", "15e-5 in^2/s"); the loader (:mod:`airspring_rt.app.config_loader`,
which alone imports yaml and pint) converts them once, at load time, into these dataclasses.
Attribute names carry their SI unit (``design_height_m``); the YAML key is the name without
it (``design_height``). Each field's metadata declares its YAML key, its SI unit, the range
the loader enforces and a one-line meaning; the loader is driven entirely by that metadata,
so the schema lives in exactly one place.

Pressures: names ending in ``_gauge_pa`` are gauge, ``_abs_pa`` absolute (see the paper
notes, item 3: the paper mixes both and the distinction matters by a factor of up to 2).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal

# Conventional standard gravity: used only to turn a mass written as "8000 lb" into a weight.
STANDARD_GRAVITY_M_S2 = 9.80665
# Exact conversion factors, for defaults written in the paper's units and for messages.
IN_M = 0.0254
PSI_PA = 6894.757293168
LB_N = 4.4482216152605
LB_KG = 0.45359237


def q(
    key: str,
    unit: str,
    lo: str | float | None = None,
    hi: str | float | None = None,
    doc: str = "",
    default: Any = dataclasses.MISSING,
    weight: bool = False,
) -> Any:
    """Declare a quantity field.

    ``unit`` is the SI unit the value is stored in (a pint unit expression, "" for
    dimensionless). ``lo``/``hi`` are inclusive bounds written with units ("1 in").
    ``weight=True`` accepts a mass ("8000 lb") as well as a force and stores newtons.
    """
    meta = {"key": key, "unit": unit, "lo": lo, "hi": hi, "doc": doc, "weight": weight}
    if default is dataclasses.MISSING:
        return field(metadata=meta)
    return field(default=default, metadata=meta)


def section(key: str, doc: str = "", default: Any = dataclasses.MISSING) -> Any:
    """Declare a nested section (a dataclass-typed field)."""
    meta = {"key": key, "doc": doc}
    if default is dataclasses.MISSING:
        return field(metadata=meta)
    return field(default=default, metadata=meta)


def plain(
    key: str, doc: str = "", default: Any = dataclasses.MISSING, *, path: bool = False
) -> Any:
    """Declare a non-quantity field (str, int, bool, choice). ``path=True``: a file name that
    the loader resolves relative to the folder of the file it was written in."""
    meta = {"key": key, "doc": doc, "lo": None, "hi": None, "path": path}
    if default is dataclasses.MISSING:
        return field(metadata=meta)
    return field(default=default, metadata=meta)


def count(key: str, lo: int, hi: int, doc: str = "", default: Any = dataclasses.MISSING) -> Any:
    """Declare an integer field with an inclusive range."""
    meta = {"key": key, "doc": doc, "lo": lo, "hi": hi}
    if default is dataclasses.MISSING:
        return field(metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True, kw_only=True)
class SpringConfig:
    """The bellows pair (paper: DESCRIPTION, eq. (2), TESTS)."""

    bellows_count: int = count("bellows_count", 1, 8, "number of bellows in parallel")
    effective_area_m2: float = q(
        "effective_area", "m^2", "10 in^2", "5000 in^2", "A_H, all bellows, at h = H (fig. 7)"
    )
    area_slope_m: float = q("area_slope", "m", "0 in", "200 in", "l in A = A_H - l*dh (fig. 8)")
    design_height_m: float = q("design_height", "m", "1 in", "40 in", "H, unstressed height")
    volume_per_bellows_m3: float = q(
        "volume_per_bellows", "m^3", "10 in^3", "100000 in^3", "water volume of one bellows at H"
    )
    sidewall_damping_n_s_per_m: float = q(
        "sidewall_damping", "N*s/m", "0 lbf*s/in", "1000 lbf*s/in", "lambda_W (bounce tests)"
    )
    gamma: float = q("gamma", "", 1.0, 1.7, "ratio of specific heats of air")

    @property
    def volume_design_m3(self) -> float:
        """V_H: all bellows at h = H (paper notes item 1: 2 x 2175 in^3)."""
        return self.bellows_count * self.volume_per_bellows_m3

    @property
    def volume_slope_m2(self) -> float:
        """A_W = V_H / H (eq. (2))."""
        return self.volume_design_m3 / self.design_height_m


@dataclass(frozen=True, kw_only=True)
class AirConfig:
    """The gas (eq. (5)) and the surroundings."""

    temperature_k: float = q(
        "temperature", "K", "200 K", "400 K", "spring air temperature T (RT sets tau_N)"
    )
    gas_constant_j_per_kg_k: float = q(
        "gas_constant", "J/(kg*K)", "200 J/(kg*K)", "400 J/(kg*K)", "specific gas constant R"
    )
    atmospheric_pressure_abs_pa: float = q(
        "atmospheric_pressure", "Pa", "8 psi", "16 psi", "p_atm, absolute"
    )
    gravity_m_s2: float = q(
        "gravity", "m/s^2", "9.7 m/s^2", "9.9 m/s^2", "g used in m = W/g (paper: 386 in/s^2)"
    )

    @property
    def rt_m2_s2(self) -> float:
        """R*T in J/kg (= m^2/s^2)."""
        return self.gas_constant_j_per_kg_k * self.temperature_k


@dataclass(frozen=True, kw_only=True)
class BleedConfig:
    """The fixed-area bleed nozzle and its solenoid (eq. (8), appendix A)."""

    nozzle_coefficient_m2_s: float = q(
        "nozzle_coefficient",
        "m^2/s",
        "1e-7 in^2/s",
        "1e-1 in^2/s",
        "K_N: weight flow w_N = K_N * p_abs (paper notes item 2)",
    )


@dataclass(frozen=True, kw_only=True)
class VehicleConfig:
    """The vehicle and its drain programme (SUMMARY, appendix C)."""

    weight_min_n: float = q(
        "weight_min", "N", "100 lbf", "1e6 lbf", "lightest vehicle", weight=True
    )
    weight_max_n: float = q(
        "weight_max", "N", "100 lbf", "1e6 lbf", "heaviest vehicle", weight=True
    )
    reference_weight_fraction: float = q(
        "reference_weight_fraction", "", 0.05, 1.0, "where the tuning rules are evaluated (C)"
    )
    max_drain_rate_n_s: float = q(
        "max_drain_rate", "N/s", "0 lbf/s", "10000 lbf/s", "fastest weight reduction", weight=True
    )
    drain_weight_min_fraction: float = q(
        "drain_weight_min_fraction", "", 0.01, 1.0, "lowest weight reached in a drain test (C)"
    )
    drain_weight_max_fraction: float = q(
        "drain_weight_max_fraction", "", 0.01, 1.0, "heaviest weight at which drains start (C)"
    )

    @property
    def reference_weight_n(self) -> float:
        return self.reference_weight_fraction * self.weight_max_n


@dataclass(frozen=True, kw_only=True)
class ReliefConfig:
    """The relief valves (DESCRIPTION: they keep the spring below the bellows rating)."""

    setpoint_gauge_pa: float = q("setpoint", "Pa", "1 psi", "1000 psi", "cracking pressure")
    full_open_overpressure_pa: float = q(
        "full_open_overpressure", "Pa", "0.1 psi", "100 psi", "rise above set-point to full flow"
    )
    capacity_kg_s: float = q("capacity", "kg/s", "0.001 lb/s", "100 lb/s", "flow when fully open")


@dataclass(frozen=True, kw_only=True)
class LimitsConfig:
    """Travel and pressure limits and the hardware that enforces them."""

    stop_travel_m: float = q("stop_travel", "m", "0.05 in", "3 in", "mechanical stops, +/- about H")
    exciter_travel_m: float = q("exciter_travel", "m", "0.01 in", "3 in", "exciter stroke, +/-")
    personnel_pressure_gauge_pa: float = q(
        "personnel_pressure", "Pa", "1 psi", "200 psi", "zone must be clear above this gauge"
    )
    pressure_rating_gauge_pa: float = q(
        "pressure_rating", "Pa", "1 psi", "2000 psi", "bellows manufacturer's rating, gauge"
    )
    pressure_margin_fraction: float = q(
        "pressure_margin_fraction", "", 0.0, 0.5, "required margin below the relief set-point"
    )
    stop_stiffness_n_m: float = q(
        "stop_stiffness", "N/m", "1000 lbf/in", "1e9 lbf/in", "contact stiffness of the stops"
    )
    stop_damping_n_s_per_m: float = q(
        "stop_damping", "N*s/m", "0 lbf*s/in", "1e7 lbf*s/in", "contact damping of the stops"
    )
    relief: ReliefConfig = section("relief", "relief valves")


@dataclass(frozen=True, kw_only=True)
class RequirementsConfig:
    """Design requirements that ``airspringctl design`` checks."""

    natural_frequency_max_at_min_weight_hz: float = q(
        "natural_frequency_max_at_min_weight", "Hz", "0.1 Hz", "50 Hz", "paper: 4.5 Hz"
    )
    natural_frequency_max_at_max_weight_hz: float = q(
        "natural_frequency_max_at_max_weight", "Hz", "0.1 Hz", "50 Hz", "paper: 1.8 Hz"
    )
    tau_ratio_min: float = q("tau_ratio_min", "", 1.0, 10000.0, "tau_N/tau_n validity (>= 100)")


@dataclass(frozen=True, kw_only=True)
class ValveConfig:
    """The supply control valve and its electropneumatic actuator (appendix C)."""

    characteristic: Literal["linear", "equal_percentage"] = plain(
        "characteristic", "flow vs opening; equal_percentage compensates gain (C1)"
    )
    rangeability: float = q("rangeability", "", 2.0, 1000.0, "equal-percentage: max/min flow")
    flow_capacity_kg_s: float = q(
        "flow_capacity", "kg/s", "0.001 lb/s", "100 lb/s", "full-open choked flow at rated supply"
    )
    critical_pressure_ratio: float = q(
        "critical_pressure_ratio", "", 0.1, 0.9, "downstream/upstream ratio for choking"
    )
    actuator_time_constant_s: float = q(
        "actuator_time_constant", "s", "0.1 ms", "5 s", "first-order lag of the positioner"
    )
    actuator_rate_limit_per_s: float = q(
        "actuator_rate_limit", "1/s", 0.01, 1000.0, "max opening change per second (fraction)"
    )
    deadband: float = q("deadband", "", 0.0, 0.2, "positioner deadband, fraction of travel")
    hysteresis: float = q("hysteresis", "", 0.0, 0.2, "stem friction band, fraction of travel")
    stiction: float = q(
        "stiction", "", 0.0, 0.2, "stick band S of the stem (stick-slip; 0: none)", default=0.0
    )
    slip_jump: float = q(
        "slip_jump", "", 0.0, 0.2, "slip jump J when the stem breaks free (J <= S)", default=0.0
    )


@dataclass(frozen=True, kw_only=True)
class SupplyConfig:
    """The high-pressure air supply."""

    pressure_gauge_pa: float = q("pressure", "Pa", "10 psi", "5000 psi", "rated supply, gauge")
    pressure_low_gauge_pa: float = q(
        "pressure_low", "Pa", "1 psi", "5000 psi", "below this the supply cannot hold max weight"
    )
    valve: ValveConfig = section("valve", "supply control valve")


@dataclass(frozen=True, kw_only=True)
class PotentiometerConfig:
    """Rectilinear film potentiometer on a stabilised DC supply (DESCRIPTION)."""

    supply_v: float = q("supply", "V", "1 V", "200 V", "stabilised supply")
    gain_v_per_m: float = q("gain", "V/m", "0.1 V/in", "1000 V/in", "G_f")
    voltage_at_design_height_v: float = q(
        "voltage_at_design_height", "V", "0 V", "200 V", "E_0 for h = H"
    )
    adc_bits: int = count("adc_bits", 8, 24, "ADC resolution")
    adc_full_scale_v: float = q("adc_full_scale", "V", "1 V", "200 V", "ADC input range 0..FS")
    noise_rms_v: float = q("noise_rms", "V", "0 V", "10 V", "sensor + wiring noise")


@dataclass(frozen=True, kw_only=True)
class PressureSensorConfig:
    """A gauge-pressure transducer into an ADC."""

    range_gauge_pa: float = q("range", "Pa", "1 psi", "10000 psi", "full scale, gauge")
    adc_bits: int = count("adc_bits", 8, 24, "ADC resolution")
    noise_rms_pa: float = q("noise_rms", "Pa", "0 psi", "100 psi", "noise")


@dataclass(frozen=True, kw_only=True)
class SensorsConfig:
    potentiometer: PotentiometerConfig = section("potentiometer")
    spring_pressure: PressureSensorConfig = section("spring_pressure")
    supply_pressure: PressureSensorConfig = section("supply_pressure")


@dataclass(frozen=True, kw_only=True)
class ExplicitGainsConfig:
    """Controller settings written out instead of computed by the paper's rules."""

    G_0: float = q("G_0", "", 1.0, 1e5, "type 0 loop gain G_f G_p G_c A_H/(K_N k_l) at reference")
    tau_a_s: float = q("tau_a", "s", "1 ms", "10 s", "first filter lag")
    tau_b_s: float = q("tau_b", "s", "1 ms", "10 s", "second filter lag")
    G_i: float = q("G_i", "", 1e-4, 100.0, "integral-plus-proportional gain")
    tau_i_s: float = q("tau_i", "s", "1 ms", "100 s", "integral time")


@dataclass(frozen=True, kw_only=True)
class ControlConfig:
    """The digital controller: timing, gains and what it does beyond the paper."""

    loop_rate_hz: float = q("loop_rate", "Hz", "20 Hz", "5000 Hz", "fixed control-loop rate")
    gains: Literal["auto", "explicit"] = plain(
        "gains", "auto: the paper's rules at the reference weight; explicit: explicit_gains"
    )
    g0_scale: float = q("g0_scale", "", 0.01, 10.0, "multiplies the rule's G_0 (figure 10: 1/3)")
    explicit_gains: ExplicitGainsConfig | None = section(
        "explicit_gains", "used when gains: explicit", None
    )
    gain_compensation: Literal["none", "valve", "pressure"] = plain(
        "gain_compensation",
        "none | valve (G_c ∝ w_c as appendix C's valve) | pressure (G_0 held constant, C1)",
    )
    compensation_filter_s: float = q(
        "compensation_filter", "s", "10 ms", "100 s", "low-pass on the pressure used to schedule"
    )
    setpoint_slew_m_s: float = q(
        "setpoint_slew", "m/s", "0 in/s", "10 in/s", "limit on operator set-point changes (0: off)"
    )
    start_slew_m_s: float = q(
        "start_slew",
        "m/s",
        "0.001 in/s",
        "10 in/s",
        "set-point ramp from the measured height at arm",
    )
    feedforward: bool = plain("feedforward", "feed a known weight rate forward into the flow")
    integrator_limit_v: float = q(
        "integrator_limit", "V", "0.1 V", "1e4 V", "bound on the type 1 integrator's output"
    )
    lift_rise_speed_m_s: float = q(
        "lift_rise_speed", "m/s", "0.01 in/s", "2 in/s",
        "lift-off: the fill never exceeds what would raise the floating vehicle this fast",
        default=0.25 * IN_M,
    )  # fmt: skip
    lift_fill_fraction: float = q(
        "lift_fill_fraction", "", 0.1, 0.99,
        "lift-off: fill fast only up to this fraction of the pressure the weight needs",
        default=0.9,
    )  # fmt: skip
    damper_damping_ratio: float = q(
        "damper_damping_ratio", "", 0.0, 0.5,
        "bounce damper (reactions, landing): damping it aims to add, fraction of critical",
        default=0.1,
    )  # fmt: skip

    @property
    def period_ns(self) -> int:
        return round(1e9 / self.loop_rate_hz)


@dataclass(frozen=True, kw_only=True)
class ProtectingInterlockConfig:
    """Timing of a row that protects people or the stops (estop, personnel_zone, overpressure,
    travel_limit, node_lost): it latches, and its debounce stays below 25 ms (six periods at
    250 Hz) so the vent or landing starts before the hazard has moved; the E-stop chain, the
    relief valves and the nodes' watchdogs are the hardware behind it."""

    debounce_s: float = q(
        "debounce", "s", "0 s", "24 ms",
        "the condition must hold this long before the row trips (0: the first cycle); at most "
        "24 ms (six periods at 250 Hz): these rows protect people and the stops, their vent "
        "or landing must start before the hazard has moved",
    )  # fmt: skip


@dataclass(frozen=True, kw_only=True)
class LatchedInterlockConfig:
    """Timing of a row that latches until ``airspringctl reset`` (vent, land, hold)."""

    debounce_s: float = q(
        "debounce", "s", "0 s", "2 s",
        "the condition must hold this long before the row trips (0: the first cycle); at most "
        "twice the longest shipped one (valve_no_effect, 1 s): a latched reaction later than "
        "that answers a hazard that has run its course",
    )  # fmt: skip


@dataclass(frozen=True, kw_only=True)
class ClearingInterlockConfig:
    """Timing of a row that clears by itself (warn, withdraw exciter, damp)."""

    debounce_s: float = q(
        "debounce", "s", "0 s", "10 s",
        "the condition must hold this long before the row trips (0: the first cycle); these "
        "rows warn or withdraw the exciter and clear by themselves, up to 10 s (five times the "
        "leak's 2 s)",
    )  # fmt: skip
    clear_s: float = q(
        "clear", "s", "100 ms", "60 s",
        "the condition must stay false this long before the row clears; under 100 ms a "
        "condition at its threshold in the sensor noise chatters (an event per edge)",
    )  # fmt: skip


def _protecting(debounce_s: float = 0.0) -> Any:
    return ProtectingInterlockConfig(debounce_s=debounce_s)


def _latched(debounce_s: float = 0.0) -> Any:
    return LatchedInterlockConfig(debounce_s=debounce_s)


def _clearing(clear_s: float, debounce_s: float = 0.0) -> Any:
    return ClearingInterlockConfig(debounce_s=debounce_s, clear_s=clear_s)


@dataclass(frozen=True, kw_only=True)
class InterlocksConfig:
    """Debounce and clear time of each interlock row (``airspring_rt.safety.table``), keyed by
    the row's name; a row not written keeps its default. Rows that latch have no ``clear``."""

    # fmt: off
    estop: ProtectingInterlockConfig = section("estop", "", _protecting())
    personnel_zone: ProtectingInterlockConfig = section("personnel_zone", "", _protecting())
    overpressure: ProtectingInterlockConfig = section("overpressure", "", _protecting(0.012))
    travel_limit: ProtectingInterlockConfig = section("travel_limit", "", _protecting(0.020))
    exciter_window: ClearingInterlockConfig = section("exciter_window", "", _clearing(0.5))
    height_sensor: LatchedInterlockConfig = section("height_sensor", "", _latched(0.008))
    pressure_sensor: LatchedInterlockConfig = section("pressure_sensor", "", _latched(0.008))
    gas_balance: LatchedInterlockConfig = section("gas_balance", "", _latched(0.1))
    force_balance: LatchedInterlockConfig = section("force_balance", "", _latched())
    node_lost: ProtectingInterlockConfig = section("node_lost", "", _protecting())
    bus_integrity: LatchedInterlockConfig = section("bus_integrity", "", _latched())
    valve_feedback: LatchedInterlockConfig = section("valve_feedback", "", _latched())
    valve_fault: LatchedInterlockConfig = section("valve_fault", "", _latched(0.008))
    bleed_feedback: LatchedInterlockConfig = section("bleed_feedback", "", _latched())
    isolation_feedback: LatchedInterlockConfig = section("isolation_feedback", "", _latched())
    exciter_feedback: ClearingInterlockConfig = section("exciter_feedback", "", _clearing(0.5))
    leak: ClearingInterlockConfig = section("leak", "", _clearing(5.0, 2.0))
    valve_no_effect: LatchedInterlockConfig = section("valve_no_effect", "", _latched(1.0))
    weight_change: ClearingInterlockConfig = section("weight_change", "", _clearing(3.0))
    bleed_capacity: ClearingInterlockConfig = section("bleed_capacity", "", _clearing(3.0, 0.5))
    supply_pressure_low: LatchedInterlockConfig = section(
        "supply_pressure_low", "", _latched(0.2)
    )
    loop_overrun: LatchedInterlockConfig = section("loop_overrun", "", _latched())
    pressure_switch: ClearingInterlockConfig = section("pressure_switch", "", _clearing(1.0))
    # fmt: on

    def timing_s(self, name: str) -> tuple[float, float]:
        """(debounce, clear) of row ``name`` in seconds; clear 0 for a row that latches."""
        row = getattr(self, name)
        return row.debounce_s, getattr(row, "clear_s", 0.0)


@dataclass(frozen=True, kw_only=True)
class SafetyConfig:
    """Thresholds of the interlocks and estimators (``airspring_rt.safety``). Every one has a
    default argued in ``docs/SAFETY.md``; a stand may tighten or relax them here."""

    stale_age_s: float = q(
        "stale_age", "s", "10 ms", "1 s", "node data older than this is lost", default=0.1
    )
    travel_limit_fraction: float = q(
        "travel_limit_fraction", "", 0.3, 0.95, "travel_limit trips at this fraction of the stops",
        default=0.8,
    )  # fmt: skip
    setpoint_margin_m: float = q(
        "setpoint_margin", "m", "0 in", "0.3 in",
        "a set-point plus its expected overshoot stays this far inside the travel limit",
        default=0.05 * IN_M,
    )  # fmt: skip
    setpoint_overshoot_fraction: float = q(
        "setpoint_overshoot_fraction", "", 0.0, 1.0,
        "expected overshoot of a set-point change (type 0: 6.7 % linear), with margin",
        default=0.1,
    )  # fmt: skip
    max_weight_rate_factor: float = q(
        "max_weight_rate_factor", "", 0.0, 100.0,
        "largest weight rate a command may announce, in units of vehicle.max_drain_rate",
        default=1.5,
    )  # fmt: skip
    weight_rate_warn_fraction: float = q(
        "weight_rate_warn_fraction", "", 0.01, 10.0,
        "an estimated weight rate this far from the announced one is named (weight_change), "
        "in units of vehicle.max_drain_rate",
        default=0.3,
    )  # fmt: skip
    weight_rate_implausible_factor: float = q(
        "weight_rate_implausible_factor", "", 1.0, 1000.0,
        "a spring force changing this much faster than announced is no weight change, "
        "in units of vehicle.max_drain_rate",
        default=4.0,
    )  # fmt: skip
    sample_stuck_time_s: float = q(
        "sample_stuck_time", "s", "50 ms", "10 s",
        "bit-identical readings this long from a sensor that dithers: stuck",
        default=0.5,
    )  # fmt: skip
    height_jump_m: float = q(
        "height_jump", "m", "0.01 in", "1 in", "a change between two samples no vehicle can make",
        default=0.1 * IN_M,
    )  # fmt: skip
    gas_window_s: float = q(
        "gas_window", "s", "50 ms", "10 s", "window of the gas-law (eq. 4) residual",
        default=0.5,
    )  # fmt: skip
    gas_relative_tolerance: float = q(
        "gas_relative_tolerance", "", 0.0, 2.0,
        "gas-law residual allowed per unit of modelled *net* flow (valve model uncertainty "
        "during fills and steps; a steady error is learnt as a leak)",
        default=0.2,
    )  # fmt: skip
    gas_gross_tolerance: float = q(
        "gas_gross_tolerance", "", 0.0, 2.0,
        "gas-law residual allowed per unit of flow through the spring (valve in + nozzle out)",
        default=0.05,
    )  # fmt: skip
    gas_floor_m: float = q(
        "gas_floor", "m", "0 in", "0.5 in",
        "gas-law residual always allowed, as the height change it stands for",
        default=0.02 * IN_M,
    )  # fmt: skip
    leak_warn_fraction: float = q(
        "leak_warn_fraction", "", 0.05, 10.0,
        "an unexplained outflow above this fraction of the bleed nozzle's is named a leak",
        default=0.3,
    )  # fmt: skip
    valve_tolerance: float = q(
        "valve_tolerance", "", 0.005, 0.5,
        "stem position vs the positioner model of the command, fraction of travel",
        default=0.05,
    )  # fmt: skip
    valve_time_s: float = q(
        "valve_time", "s", "10 ms", "10 s", "how long the stem may disagree with its command",
        default=0.3,
    )  # fmt: skip
    valve_open_tolerance: float = q(
        "valve_open_tolerance", "", 0.05, 1.0,
        "stem more open than the positioner model by this fraction of travel (a valve stuck "
        "or driven open) trips after valve_open_time",
        default=0.15,
    )  # fmt: skip
    valve_open_time_s: float = q(
        "valve_open_time", "s", "4 ms", "10 s",
        "how long the stem may be more open than the model by valve_open_tolerance",
        default=0.04,
    )  # fmt: skip
    feedback_time_s: float = q(
        "feedback_time", "s", "10 ms", "10 s",
        "how long a bleed, isolation or exciter feedback may disagree with its command",
        default=0.2,
    )  # fmt: skip
    integrity_window_s: float = q(
        "integrity_window", "s", "0.1 s", "60 s", "window of the CAN integrity counters",
        default=1.0,
    )  # fmt: skip
    foreign_frames_max: int = count(
        "foreign_frames_max",
        0,
        10000,
        "frames on the controller's own IDs per window",
        default=2,
    )
    alive_anomalies_max: int = count(
        "alive_anomalies_max",
        0,
        100000,
        "unexplained alive-counter breaks per window: every repeat, and every skip on an ID "
        "that lost no frame to a bad CRC or length before it",
        default=10,
    )
    node_rx_errors_max: int = count(
        "node_rx_errors_max",
        0,
        100000,
        "frames the nodes rejected per window (CRC, counter)",
        default=50,
    )
    exciter_window_hysteresis_m: float = q(
        "exciter_window_hysteresis", "m", "0 in", "0.2 in",
        "exciter_window clears this far inside the window",
        default=0.02 * IN_M,
    )  # fmt: skip
    envelope_horizon_s: float = q(
        "envelope_horizon", "s", "0 s", "5 s",
        "withdraw the exciter when the oscillation's growth would leave the window this soon",
        default=0.25,
    )  # fmt: skip
    overrun_factor: float = q(
        "overrun_factor", "", 1.05, 10.0, "a cycle later than this many periods is late",
        default=1.5,
    )  # fmt: skip
    overrun_fraction: float = q(
        "overrun_fraction", "", 0.01, 1.0, "loop_overrun: fraction of a second's cycles late",
        default=0.2,
    )  # fmt: skip
    stall_s: float = q(
        "stall", "s", "10 ms", "10 s", "loop_overrun: one gap this long", default=0.1
    )
    pressure_switch_hysteresis_pa: float = q(
        "pressure_switch_hysteresis", "Pa", "0 psi", "10 psi",
        "transducer band around the switch point in which the switch may read either way",
        default=2.0 * PSI_PA,
    )  # fmt: skip
    force_balance_time_s: float = q(
        "force_balance_time", "s", "50 ms", "2 s",
        "force_balance: the spring force out of the vehicle range (or changing too fast) this "
        "long; under 50 ms (a few periods) a bounce's inertia error passes for a contact",
        default=0.3,
    )  # fmt: skip
    weight_change_time_s: float = q(
        "weight_change_time", "s", "0.5 s", "10 s",
        "weight_change: the weight rate off the announced one this long; under 0.5 s (one "
        "bounce period at the heaviest weight) a bounce reads as a weight change",
        default=2.0,
    )  # fmt: skip
    feedforward_margin_m: float = q(
        "feedforward_margin", "m", "0.01 in", "0.2 in",
        "a height error this large the way the announced weight rate's feed-forward pushes, "
        "with the measured rate disagreeing, drops the announcement; under 0.01 in the "
        "loop's own error drops it; above 0.2 in a false announcement carries the vehicle "
        "most of the way to exciter_window (±0.25 in on Langley); below the travel limit",
        default=0.05 * IN_M,
    )  # fmt: skip
    feedforward_lead_s: float = q(
        "feedforward_lead", "s", "0 s", "1 s",
        "the feed-forward check judges the height error this far ahead at the height rate "
        "(0: the error alone); beyond 1 s (two bounce periods) a bounce swamps the rate",
        default=0.2,
    )  # fmt: skip
    damper_settle_s: float = q(
        "damper_settle", "s", "0.5 s", "10 s",
        "the bounce damper acts only once the set-point has stood still this long, so it "
        "never fights a move the loop was asked for: at least one bounce period (a step's own "
        "ring-down); at most 10 s, in which a resonant bounce barely decays unaided (ζ_W)",
        default=2.0,
    )  # fmt: skip
    land_still_rate_m_s: float = q(
        "land_still_rate", "m/s", "2.5 mm/s", "20 mm/s",
        "a landing vents once the vehicle has been still (no bounce, height rate under this) "
        "for one bounce period; above the bleed's own descent (2.2 mm/s), below the 20 mm/s "
        "stop contact limit",
        default=0.005,
    )  # fmt: skip
    interlocks: InterlocksConfig = section(
        "interlocks", "debounce and clear time of each row, by name", InterlocksConfig()
    )


# ------------------------------------------------------------------------ CANopen node table

CANOPEN_ANALOG_INPUTS: dict[str, str] = {
    "height_v": "V",
    "pot_supply_v": "V",
    "spring_pressure_gauge_pa": "Pa",
    "supply_pressure_gauge_pa": "Pa",
    "valve_position": "",
}
"""Analogue measurements a CANopen node table may carry, with the SI unit of their scaling."""
CANOPEN_DIGITAL_INPUTS: tuple[str, ...] = (
    "bleed_closed", "supply_isolation_open", "estop_ok", "zone_clear", "relief_open",
    "pressure_switch_high", "exciter_on", "valve_stuck", "valve_no_supply", "valve_overtemp",
)  # fmt: skip
"""Discrete measurements (one bit of an input object each). The ``valve_*`` ones are the
positioner's alarm contacts; they are optional (an EMCY code may report the same fault)."""
CANOPEN_OPTIONAL_INPUTS: frozenset[str] = frozenset(
    {"valve_stuck", "valve_no_supply", "valve_overtemp"}
)
CANOPEN_ANALOG_OUTPUTS: dict[str, str] = {"valve_opening": ""}
CANOPEN_DIGITAL_OUTPUTS: tuple[str, ...] = (
    "valve_enable", "bleed_energised", "exciter_enable", "beacon", "supply_isolation_open",
)  # fmt: skip
CANOPEN_EMCY_FAULTS: tuple[str, ...] = (
    "height_sensor", "spring_pressure_sensor", "supply_pressure_sensor", "pot_supply", "adc",
    "valve_stuck", "valve_no_supply", "valve_overtemp", "outputs_at_error_value", "node",
)  # fmt: skip
"""What an EMCY code of a node may mean to the controller (``can.canopen.nodes.*.emcy``)."""


@dataclass(frozen=True, kw_only=True)
class CanopenSignalConfig:
    """One signal of a node: the object (``"0x6402:1"``) that carries it and, for a discrete
    signal, its bit; for an analogue one, the linear scaling from two raw points to two values
    with units. Outputs give the value the device takes on a communication error."""

    name: str = field(default="", metadata={"internal": True})
    object: str = plain("object", "index:sub-index of the object, e.g. '0x6402:1'")
    bit: int = count(
        "bit", -1, 63, "bit of the object (discrete signals); -1: the whole object", -1
    )
    invert: bool = plain("invert", "discrete: the signal is true when the bit is 0", False)
    raw_min: int = count(
        "raw_min", -(2**31), 2**32 - 1, "analogue: raw value of the first point", 0
    )
    raw_max: int = count(
        "raw_max", -(2**31), 2**32 - 1, "analogue: raw value of the second point", 0
    )
    min: str | None = plain("min", "analogue: value (with its unit) at raw_min", None)
    max: str | None = plain("max", "analogue: value (with its unit) at raw_max", None)
    error_value: str | None = plain(
        "error_value", "outputs: the value the device applies on a communication error", None
    )
    # Filled by the loader (SI units): value = value_min + (raw - raw_min) * scale.
    value_min: float = field(default=0.0, metadata={"internal": True})
    value_max: float = field(default=0.0, metadata={"internal": True})
    error_value_si: float = field(default=0.0, metadata={"internal": True})
    index: int = field(default=0, metadata={"internal": True})
    subindex: int = field(default=0, metadata={"internal": True})

    @property
    def analog(self) -> bool:
        return self.bit < 0


@dataclass(frozen=True, kw_only=True)
class CanopenEmcyConfig:
    """An EMCY error code (the table's key, ``"0xFF01"``) and what it means."""

    name: str = field(default="", metadata={"internal": True})
    fault: str = plain("fault", "one of the CANOPEN_EMCY_FAULTS names")
    code: int = field(default=0, metadata={"internal": True})


@dataclass(frozen=True, kw_only=True)
class CanopenNodeConfig:
    """One CANopen device of the stand (the table's key is its name, free text)."""

    name: str = field(default="", metadata={"internal": True})
    node_id: int = count("node_id", 1, 127, "CANopen node id")
    eds: str = plain("eds", "the device's EDS file, relative to the file naming it", path=True)
    heartbeat_period_s: float = q(
        "heartbeat_period", "s", "10 ms", "10 s", "producer heartbeat time written to 0x1017",
        default=0.1,
    )  # fmt: skip
    heartbeat_timeout_s: float = q(
        "heartbeat_timeout", "s", "10 ms", "30 s", "the controller's consumer time of this node",
        default=0.3,
    )  # fmt: skip
    pdo_timeout_s: float = q(
        "pdo_timeout", "s", "1 ms", "10 s", "a TPDO older than this is stale", default=0.02
    )
    rpdo_deadline_s: float = q(
        "rpdo_deadline", "s", "0 s", "10 s",
        "the device's RPDO deadline (0x1400+n:5): no command for this long is a communication "
        "error; 0: none",
        default=0.02,
    )  # fmt: skip
    inputs: tuple[CanopenSignalConfig, ...] = field(
        default=(), metadata={"key": "inputs", "table": CanopenSignalConfig, "doc": "measurements"}
    )
    outputs: tuple[CanopenSignalConfig, ...] = field(
        default=(), metadata={"key": "outputs", "table": CanopenSignalConfig, "doc": "commands"}
    )
    emcy: tuple[CanopenEmcyConfig, ...] = field(
        default=(), metadata={"key": "emcy", "table": CanopenEmcyConfig, "doc": "EMCY codes"}
    )


@dataclass(frozen=True, kw_only=True)
class CanopenConfig:
    """The CANopen side of ``can.protocol: canopen``: the controller is NMT master, SYNC
    producer (one SYNC per control period) and heartbeat producer; ``nodes`` is the table the
    I/O port is built from."""

    controller_node_id: int = count("controller_node_id", 1, 127, "our own node id", 1)
    heartbeat_period_s: float = q(
        "heartbeat_period", "s", "10 ms", "10 s", "the controller's own heartbeat", default=0.1
    )
    consumer_time_s: float = q(
        "consumer_time", "s", "10 ms", "30 s",
        "0x1016 on each device: no controller heartbeat for this long is a communication error",
        default=0.3,
    )  # fmt: skip
    communication_error: Literal["pre_operational", "no_change", "stopped"] = plain(
        "communication_error", "0x1029:1, the NMT state a device enters on a communication error",
        "pre_operational",
    )  # fmt: skip
    sdo_timeout_s: float = q("sdo_timeout", "s", "1 ms", "10 s", "one SDO transfer", default=0.1)
    nodes: tuple[CanopenNodeConfig, ...] = field(
        default=(), metadata={"key": "nodes", "table": CanopenNodeConfig, "doc": "the devices"}
    )


@dataclass(frozen=True, kw_only=True)
class CanConfig:
    """CAN bus of the real stand; python-can interface names."""

    interface: Literal["socketcan", "virtual", "udp_multicast"] = plain("interface")
    channel: str = plain("channel", "socketcan: can0; virtual: any name")
    bitrate_bps: int = count("bitrate", 10_000, 1_000_000, "bus bitrate")
    dbc: str = plain(
        "dbc", "frame map, relative to the folder of the file naming it", "airspring.dbc", path=True
    )
    protocol: Literal["dbc", "canopen"] = plain(
        "protocol", "dbc: the project's frame map; canopen: catalogue CiA 401/404 modules", "dbc"
    )
    canopen: CanopenConfig | None = section("canopen", "the node table (protocol: canopen)", None)


@dataclass(frozen=True, kw_only=True)
class MavlinkConfig:
    """The daemon's MAVLink 2 endpoint (UDP). Loopback by default; a stand-network address
    (the control room's ground station) only with ``signing_key`` and ``allow``."""

    address: str = plain(
        "address",
        "host:port the daemon listens on: loopback, or a stand-network address with "
        "signing_key and allow",
    )
    allow: str = plain(
        "allow",
        "comma list of peer networks (CIDR) that may talk to a non-loopback address; "
        "loopback peers always may",
        "",
    )
    system_id: int = count("system_id", 1, 255, "MAVLink system id (QGC needs != 0)")
    component_id: int = count("component_id", 1, 255, "MAVLink component id (QGC: 1)")
    signing_key: str | None = plain(
        "signing_key", "path of the 32-byte signing key (mode 0600); null: unsigned", None
    )
    telemetry_rate_hz: float = q("telemetry_rate", "Hz", "0.1 Hz", "100 Hz", "NAMED_VALUE rate")


@dataclass(frozen=True, kw_only=True)
class RecordConfig:
    """MCAP recording of every cycle and event."""

    directory: str = plain("directory", "where runs are recorded (relative: to the cwd)")
    rotate_size_bytes: float = q("rotate_size", "byte", "1 MiB", "100 GiB", "new file past this")
    rotate_interval_s: float = q("rotate_interval", "s", "1 min", "7 day", "new file after this")
    flush_interval_s: float = q(
        "flush_interval", "s", "50 ms", "10 s", "at most this much is lost on a crash"
    )


@dataclass(frozen=True, kw_only=True)
class RealtimeConfig:
    """What the daemon asks of the kernel (and may insist on)."""

    priority: int = count("priority", 0, 99, "SCHED_FIFO priority; 0: do not ask")
    cpus: str = plain("cpus", "CPU affinity, e.g. '1' or '2,3'; 'all': leave it", "all")
    lock_memory: bool = plain("lock_memory", "mlockall(MCL_CURRENT|MCL_FUTURE)", False)
    require: str = plain(
        "require",
        "comma list of gc_frozen,sched_fifo,mlockall,affinity,timer_slack "
        "that must take effect or arming is refused; 'none'",
        "none",
    )


@dataclass(frozen=True, kw_only=True)
class DaemonConfig:
    mavlink: MavlinkConfig = section("mavlink")
    record: RecordConfig = section("record")
    realtime: RealtimeConfig = section("realtime")
    log_level: Literal["debug", "info", "warning", "error"] = plain("log_level", "", "info")
    io_stall_s: float = q(
        "io_stall", "s", "1 s", "60 s",
        "the loop vents and ends when the I/O process (MAVLink: the operator's disarm) has "
        "been silent this long: hung, not dead",
        default=5.0,
    )  # fmt: skip


@dataclass(frozen=True, kw_only=True)
class SimConfig:
    """The simulated plant that stands in for the hardware (``config/sim.yaml``)."""

    initial_weight_n: float = q(
        "initial_weight", "N", "100 lbf", "1e6 lbf", "vehicle weight at start", weight=True
    )
    start: Literal["at_height", "on_stops"] = plain("start", "initial state of the vehicle")
    max_step_s: float = q(
        "max_step", "s", "1 us", "10 ms", "largest integration sub-step of the plant"
    )
    seed: int = count("seed", 0, 2**31 - 1, "noise generator seed")
    #: ``sim.true_plant`` (overrides in the config's own dotted keys, e.g.
    #: ``spring.effective_area: "600 in^2"``): the simulated stand's *true* constants, built by
    #: the loader into a whole config. The controller keeps this config's values, so a
    #: rehearsal starts from a wrong config, as a real commissioning does. None: the plant is
    #: the config.
    true_plant: StandConfig | None = field(default=None, metadata={"internal": True})
    #: The overrides ``true_plant`` was built from, (dotted key, value as written), for reports.
    true_plant_overrides: tuple[tuple[str, str], ...] = field(
        default=(), metadata={"internal": True}
    )


@dataclass(frozen=True, kw_only=True)
class StandConfig:
    """The whole stand. ``source`` is the file it was loaded from (for messages)."""

    stand_id: str = plain("stand_id", "names recordings and telemetry")
    display_units: Literal["us", "si"] = plain("display_units", "units of human output")
    spring: SpringConfig = section("spring")
    air: AirConfig = section("air")
    bleed: BleedConfig = section("bleed")
    vehicle: VehicleConfig = section("vehicle")
    limits: LimitsConfig = section("limits")
    requirements: RequirementsConfig = section("requirements")
    supply: SupplyConfig = section("supply")
    sensors: SensorsConfig = section("sensors")
    control: ControlConfig = section("control")
    can: CanConfig = section("can")
    daemon: DaemonConfig = section("daemon", "airspringd: MAVLink, recording, real-time")
    safety: SafetyConfig = section("safety", "interlock thresholds", SafetyConfig())
    sim: SimConfig | None = section("sim", "simulated plant; absent on the real stand", None)
    source: str = field(default="<memory>", metadata={"internal": True})
