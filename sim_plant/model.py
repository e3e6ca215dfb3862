"""The faithful nonlinear plant: vehicle on the air spring, after Dixon & Pearson (1966).

Pure: no I/O, no clock, no threads, no global state. ``step(state, inputs, dt_s, params)``
returns the next frozen :class:`PlantState`. SI throughout (N, m, Pa, kg, s); flows are *mass*
flows (kg/s); pressures named ``*_abs_pa`` are absolute, ``*_gauge_pa`` gauge.

Process equations, *not* linearised
-----------------------------------
Motion, eq. (1) with eq. (2) for the area, plus the mechanical stops::

    m ḧ = A(h) p_g + F_e − W − λ_W ḣ + F_stop,   m = W/g,   A(h) = A_H − l Δh,   Δh = h − H

The vehicle weight ``W`` may ramp (a drain); the momentum of the draining water is neglected
(appendix C says so), so only m = W/g changes.

Gas, eq. (4) in absolute pressure with the air mass M (the paper's W_s/g) as a state and the
volume of eq. (2), V(h) = V_H + A_W Δh::

    ṗ = γ p Ṁ/M − γ p V̇/V,    Ṁ = w_c − w_N − w_relief − w_leak         (eqs. (4), (7))

Eq. (4) integrates exactly: d ln p = γ d ln M − γ d ln V, so ``p = K (M/V)^γ`` with K constant
for the whole run — whatever the flows. The model therefore integrates (h, ḣ, M, K) with K̇ = 0
(≠ 0 only with the opt-in heat transfer below) and evaluates p algebraically; it recovers K
from the state at the start of every call (K = p (V/M)^γ). A sealed spring (Ṁ = 0) then keeps
M bit-exact and p V^γ = K M^γ constant to rounding. Eq. (5), pV = M R T, defines the
temperature T = pV/(MR) that eq. (4) implies: it is the configured T at an ``initial_state``
and moves isentropically with the density afterwards. (Consequences worth knowing: filling the
spring from atmospheric — a start ``on_stops`` — heats the air as an adiabatic compression
would, T ∝ p^((γ−1)/γ), ≈1.7× at 41,500 lb, so τ_N = V g/(K_N γ R T) is shorter by that factor
for good, since eq. (4) has no heat transfer; venting cools it the same way (≈143 K after
venting 100,000 lb). The opt-in ``PlantParams.heat_transfer_time_constant_s`` relaxes T
towards the configured temperature at constant density; default ∞ = the paper.)

Flows (mass, kg/s):

* bleed nozzle, eq. (8): choked ``w_N = K_N p / g`` (K_N is a weight-flow coefficient,
  PAPER_NOTES 2) whenever p_atm/p ≤ b_N = (2/(γ+1))^(γ/(γ−1)) = 0.528, i.e. p ≥ 27.8 psia, which
  covers the whole 8,000–100,000 lb operating range (29.2 psia at 8,000 lb). Below that the
  orifice turns subsonic (the same ellipse as the valve), and for |1 − p_down/p_up| < 10⁻³ the
  flow is made linear in Δp (a laminar band, so that the vented spring at p ≈ p_atm is a smooth
  ODE); an open nozzle also lets air *in* when p < p_atm. Zero when the solenoid seals it.
* leak (fault injection): the same orifice law with its own coefficient, in K_N's units.
* supply valve: :class:`airspring_rt.valve.ValveModel` — the same code the controller inverts —
  ``w_c = C f(x) (p_sup/p_sup,rated) φ(p/p_sup)``, f linear or equal-percentage
  ``(R^x − 1)/(R − 1)`` (= R^(x−1) with its 1/R floor subtracted and rescaled so that f(0) = 0
  and f(1) = 1: the shut-off; slope ln R (f + 1/(R−1)), proportional to flow as appendix C
  wants, up to the 1/(R−1) offset), φ the compressible-orifice function (1 choked, ellipse
  subsonic, 0 for p ≥ p_sup: a check valve, no back-flow). x is the *stem* position.
* relief valve: ``capacity · clip((p_g − setpoint)/full_open_overpressure, 0, 1)``.

Valve actuator (the source of figure 10's limit cycle): the positioner/diaphragm position a
follows the command u through a deadband (no motion while |u − a| ≤ deadband/2, then it aims at
the near edge of the band), a first-order lag τ and a rate limit; the stem x follows a through
backlash (stem friction) of width ``hysteresis``: x = clip(x, a − hys/2, a + hys/2). The
actuator travel is [−hys/2, 1 + hys/2] so that the stem can seat; a command ≤ 0 (≥ 1) is *tight
shut-off* (full open): the positioner drives the actuator onto its end at the lag/rate limit,
ignoring the deadband, so "closed" closes exactly. ``valve_stuck`` freezes both.

Stops: one-sided contacts at Δh = ±stop_travel, F = k δ + c(δ) δ̇ clipped to push only (no
sticky pull when separating), so the vehicle can rest on either stop. The damping builds up
linearly over the first ``stop_damping_ramp_m`` (0.1 mm) of penetration, c(δ) = c min(1,
δ/0.1 mm), so that the contact force is continuous at touch-down (Kelvin–Voigt would jump by c·v).
With the config's 2e6 lbf/in the contact mode is √(k/m) = 311 rad/s (49 Hz) on 8,000 lb,
136 rad/s on 41,500 lb and 88 rad/s (14 Hz) on 100,000 lb, and 4,000 lbf·s/in is ζ ≈ 0.31 and
0.09 of critical on 8,000 and 100,000 lb; the static penetration W/k is 0.004 in at 8,000 lb
and 0.05 in at 100,000 lb.

Integrator (chosen on evidence, ``benchmarks/bench_plant.py``)
-------------------------------------------------------------
Classical fixed-step RK4 on (h, ḣ, M, K), sub-stepping each call into n equal steps of
≤ ``max_step_s`` (config ``sim.max_step``, 1 ms) and ≤ 0.5/(√(k_stop/m) + (c_stop + λ_W)/m +
λ_relief) — the fastest contact / relief rate, so a stiffer stop in the config cannot make the
step unstable. The weight is evaluated in closed form at the stage times; the valve stem is
advanced once per sub-step (exact exponential of the lag, then the rate limit and backlash) and
its flow fraction f(x) interpolated linearly across the stages. A sub-step that crosses an edge
of the contact law (touch-down/lift-off, end of the damping ramp) is redone in pieces that end
on the edge (crossing time from the cubic Hermite of h, ḣ), so the kinks of the stop force fall
on step boundaries: without that the stops made RK4 first-order (3.6e-5 m error at 1 ms).

The sub-step limit binds with the config's stops: 1 ms from 8,645 lb up
(``PlantParams.full_step_weight_n``), 0.95 ms at 8,000 lb; with ``max_step`` 4 ms it would be
2.55 ms at 41,500 lb (so a 4 ms call takes two 2 ms sub-steps there).

Measured (benchmark scenario: 41,500 lb, bleed open, a 5,000 lbf pulse that bounces the vehicle
into the upper stop, a 20 s drain at 670 lb/s that bounces it on the upper stop and then holds
it there, valve shut at 30 s and the spring vented, the vehicle coming down to Δh = −0.43 in by
60 s; 60 s at dt = 4 ms; reference DOP853 at rtol 1e-12, which moves by 2e-10 m at rtol 1e-13
and which RK4 at 1/64 ms matches to 3.4e-9 m), largest height error:

    RK4  max_step 4 ms (= 2 ms sub-steps, the contact limit) 2.45e-6 m | 2 ms 2.45e-6 m |
         1 ms 2.59e-6 m | 0.25 ms 8.6e-7 m
    semi-implicit (symplectic) Euler  1 ms 1.9e-4 m | 0.1 ms 9.3e-6 m

(2026-12-16, with the 2e6 lbf/in stops; the figures of 1.3e-7 m at 1 ms quoted before were
measured with the 2e5 lbf/in stops and did not hold after the stops were made stiffer.) The error
is made at the stop impacts, and it converges only about linearly there: the stop force's
push-only clip (k δ + c(δ) δ̇ = 0 at lift-off, δ ≈ c |ḣ|/k ≈ 0.6 mm at 0.3 m/s, inside a contact
zone) is a kink that the contact-edge splitting does not put on a step boundary. Without the clip
(same scenario, reference likewise) RK4 is fourth order again: 4.8e-8 m at 1 ms, 3.2e-9 m at
0.25 ms; before the first impact the 1 ms error is 1e-12 m. So 1 ms RK4 is 1.5× below the
potentiometer ADC step (16 bit, 0.00015 in = 3.8e-6 m) on this scenario, and 70× more accurate
than semi-implicit Euler at the same step; bounce frequency vs eq. (9) within 2e-5.

Cost (``benchmarks/bench_plant.py``, docs/PERFORMANCE.md): :func:`step` is
:func:`step_chunks`, which inlines the right-hand side of :func:`make_derivatives` into the RK4
and hoists its constants, and which the tests check bit for bit against
:func:`_step_reference` (the readable closure/``_rk4`` form, still used for the contact-edge
splits and the heat-transfer option). A step(dt = 4 ms) call costs ≈ 13–22 µs (1.5–1.7× less
than the closure form measured in the same run), and one control period of
:class:`~sim_plant.stand.SimulatedStand` (four 1 ms chunks, four ADC samples) ≈ 30–40 µs, about
3× less than the step-and-measure loop it replaces, with the same bits. With the C fast path
(:data:`FAST_PATH`, ``sim_plant/_fastplant.c``: the same operations in the same order, so the
same bits again) that period costs ≈ 5 µs (docs/PERFORMANCE.md, "The plant in C").
"""

from __future__ import annotations

import hashlib
import math
import os
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from airspring_rt.config import StandConfig
from airspring_rt.fastinit import fast_frozen_init
from airspring_rt.valve import ValveModel

StartMode = Literal["at_height", "on_stops"]
ValveCharacteristic = Literal["linear", "equal_percentage"]

#: |1 − p_down/p_up| below which the bleed/leak orifice flow is linear in Δp (laminar band).
LAMINAR_PRESSURE_RATIO_BAND = 1e-3
#: Extra command beyond an end of travel with which the positioner drives onto its end stop
#: (tight shut-off / full open), fraction of travel.
_END_OVERDRIVE = 0.1
#: The default weight floor, as a fraction of the configured minimum vehicle weight.
_WEIGHT_FLOOR_FRACTION = 0.01

Derivatives = Callable[
    [float, float, float, float, float, float], tuple[float, float, float, float]
]


@dataclass(frozen=True)
class PlantParams:
    """Everything the plant needs, SI floats. Build with :func:`plant_params_from_config`;
    vary with :func:`dataclasses.replace` (derived members are recomputed)."""

    # The spring (eq. (2), DESCRIPTION, TESTS)
    design_height_m: float  # H
    effective_area_m2: float  # A_H
    area_slope_m: float  # l
    volume_design_m3: float  # V_H
    volume_slope_m2: float  # A_W
    sidewall_damping_n_s_per_m: float  # λ_W
    gamma: float
    # The air (eq. (5))
    gas_constant_j_per_kg_k: float
    air_temperature_k: float
    atmospheric_pressure_abs_pa: float
    gravity_m_s2: float
    # The bleed nozzle (eq. (8)): weight flow [N/s] = K_N [m^2/s] * p_abs [Pa]
    bleed_coefficient_m2_s: float
    # Stops
    stop_travel_m: float
    stop_stiffness_n_m: float
    stop_damping_n_s_per_m: float
    # Relief valve
    relief_setpoint_gauge_pa: float
    relief_full_open_overpressure_pa: float
    relief_capacity_kg_s: float
    # Supply and its valve
    supply_pressure_rated_gauge_pa: float
    valve_characteristic: ValveCharacteristic
    valve_rangeability: float
    valve_flow_capacity_kg_s: float
    valve_critical_pressure_ratio: float
    valve_actuator_time_constant_s: float
    valve_actuator_rate_limit_per_s: float
    valve_deadband: float
    valve_hysteresis: float
    valve_stiction: float  # stick band S (Choudhury's two-parameter stiction model), fraction
    valve_slip_jump: float  # slip jump J, fraction (0 <= J <= S)
    # Sensors
    pot_supply_v: float
    pot_gain_v_per_m: float  # G_f
    pot_voltage_at_design_height_v: float
    pot_adc_bits: int
    pot_adc_full_scale_v: float
    pot_noise_rms_v: float
    spring_sensor_range_gauge_pa: float
    spring_sensor_adc_bits: int
    spring_sensor_noise_rms_pa: float
    supply_sensor_range_gauge_pa: float
    supply_sensor_adc_bits: int
    supply_sensor_noise_rms_pa: float
    # Simulation
    max_step_s: float
    weight_floor_n: float
    heat_transfer_time_constant_s: float = math.inf  # ∞: adiabatic, eq. (4) as printed
    # Penetration over which the stop's damping builds up from 0 to stop_damping (keeps the
    # contact force continuous at touch-down, which the fixed-step integrator needs).
    stop_damping_ramp_m: float = 1e-4

    # Derived (recomputed on every construction, also by dataclasses.replace)
    valve: ValveModel = field(init=False, repr=False, compare=False)
    nozzle_critical_pressure_ratio: float = field(init=False, repr=False, compare=False)
    #: ψ at the edge of the orifices' laminar band (:func:`_psi_at_band_edge`).
    orifice_psi_band: float = field(init=False, repr=False, compare=False)
    #: The relief valve's rate γ R T cap/(V_H over) (1/s), part of :func:`substep_limit_s`.
    relief_rate_per_s: float = field(init=False, repr=False, compare=False)
    #: Weight from which on :func:`substep_limit_s` is ``max_step_s`` (∞: never).
    full_step_weight_n: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(
            self,
            "valve",
            ValveModel(
                characteristic=self.valve_characteristic,
                rangeability=self.valve_rangeability,
                flow_capacity_kg_s=self.valve_flow_capacity_kg_s,
                supply_rated_abs_pa=self.supply_pressure_rated_gauge_pa
                + self.atmospheric_pressure_abs_pa,
                critical_pressure_ratio=self.valve_critical_pressure_ratio,
            ),
        )
        g = self.gamma
        b_n = (2.0 / (g + 1.0)) ** (g / (g - 1.0))
        object.__setattr__(self, "nozzle_critical_pressure_ratio", b_n)
        object.__setattr__(self, "orifice_psi_band", _psi_at_band_edge(b_n))
        # Relief: dṗ/dp ≈ γ p/M · cap/over = γ R T cap/(V over), at the configured temperature.
        object.__setattr__(
            self,
            "relief_rate_per_s",
            self.gamma
            * self.rt_m2_s2
            * self.relief_capacity_kg_s
            / (self.volume_design_m3 * self.relief_full_open_overpressure_pa),
        )
        object.__setattr__(self, "full_step_weight_n", _full_step_weight_n(self))

    @property
    def rt_m2_s2(self) -> float:
        """R T of the configured air temperature (J/kg)."""
        return self.gas_constant_j_per_kg_k * self.air_temperature_k

    @property
    def supply_pressure_rated_abs_pa(self) -> float:
        return self.supply_pressure_rated_gauge_pa + self.atmospheric_pressure_abs_pa


def plant_params_from_config(cfg: StandConfig, max_step_s: float | None = None) -> PlantParams:
    """The plant parameters of ``cfg`` (all SI already). ``max_step_s`` defaults to
    ``cfg.sim.max_step_s`` (1 ms when the config has no ``sim`` section)."""
    s, a, lim, v = cfg.spring, cfg.air, cfg.limits, cfg.supply.valve
    pot = cfg.sensors.potentiometer
    sp, su = cfg.sensors.spring_pressure, cfg.sensors.supply_pressure
    if max_step_s is None:
        max_step_s = cfg.sim.max_step_s if cfg.sim is not None else 1e-3
    return PlantParams(
        design_height_m=s.design_height_m,
        effective_area_m2=s.effective_area_m2,
        area_slope_m=s.area_slope_m,
        volume_design_m3=s.volume_design_m3,
        volume_slope_m2=s.volume_slope_m2,
        sidewall_damping_n_s_per_m=s.sidewall_damping_n_s_per_m,
        gamma=s.gamma,
        gas_constant_j_per_kg_k=a.gas_constant_j_per_kg_k,
        air_temperature_k=a.temperature_k,
        atmospheric_pressure_abs_pa=a.atmospheric_pressure_abs_pa,
        gravity_m_s2=a.gravity_m_s2,
        bleed_coefficient_m2_s=cfg.bleed.nozzle_coefficient_m2_s,
        stop_travel_m=lim.stop_travel_m,
        stop_stiffness_n_m=lim.stop_stiffness_n_m,
        stop_damping_n_s_per_m=lim.stop_damping_n_s_per_m,
        relief_setpoint_gauge_pa=lim.relief.setpoint_gauge_pa,
        relief_full_open_overpressure_pa=lim.relief.full_open_overpressure_pa,
        relief_capacity_kg_s=lim.relief.capacity_kg_s,
        supply_pressure_rated_gauge_pa=cfg.supply.pressure_gauge_pa,
        valve_characteristic=v.characteristic,
        valve_rangeability=v.rangeability,
        valve_flow_capacity_kg_s=v.flow_capacity_kg_s,
        valve_critical_pressure_ratio=v.critical_pressure_ratio,
        valve_actuator_time_constant_s=v.actuator_time_constant_s,
        valve_actuator_rate_limit_per_s=v.actuator_rate_limit_per_s,
        valve_deadband=v.deadband,
        valve_hysteresis=v.hysteresis,
        valve_stiction=v.stiction,
        valve_slip_jump=v.slip_jump,
        pot_supply_v=pot.supply_v,
        pot_gain_v_per_m=pot.gain_v_per_m,
        pot_voltage_at_design_height_v=pot.voltage_at_design_height_v,
        pot_adc_bits=pot.adc_bits,
        pot_adc_full_scale_v=pot.adc_full_scale_v,
        pot_noise_rms_v=pot.noise_rms_v,
        spring_sensor_range_gauge_pa=sp.range_gauge_pa,
        spring_sensor_adc_bits=sp.adc_bits,
        spring_sensor_noise_rms_pa=sp.noise_rms_pa,
        supply_sensor_range_gauge_pa=su.range_gauge_pa,
        supply_sensor_adc_bits=su.adc_bits,
        supply_sensor_noise_rms_pa=su.noise_rms_pa,
        max_step_s=max_step_s,
        weight_floor_n=_WEIGHT_FLOOR_FRACTION * cfg.vehicle.weight_min_n,
    )


@fast_frozen_init
@dataclass(frozen=True, slots=True)
class PlantState:
    """The plant's state. ``pressure_abs_pa`` and ``air_mass_kg`` are both kept: with the
    height they fix the gas's entropy constant K = p (V/M)^γ (eq. (4) integrated), hence its
    temperature (eq. (5)). ``supply_pressure_gauge_pa`` is the supply pressure the last step
    saw, kept so that :func:`measure` can read the supply transducer."""

    t_ns: int
    height_m: float  # h, absolute spring height
    velocity_m_s: float  # ḣ
    pressure_abs_pa: float  # p
    air_mass_kg: float  # M = W_s / g
    valve_position: float  # x, the actual stem position 0..1
    valve_actuator_position: float  # a, positioner side of the stem backlash (friction state)
    weight_n: float  # W_v
    supply_pressure_gauge_pa: float


@fast_frozen_init
@dataclass(frozen=True, slots=True)
class PlantInputs:
    """What acts on the plant during one step (held constant over it).

    ``weight_rate_n_s`` changes the weight (negative = drain) until it reaches
    ``weight_target_n`` (``None``: no target; the weight never falls below
    ``PlantParams.weight_floor_n``). ``leak_coefficient_m2_s`` is a leak to atmosphere in the
    units of K_N (fault injection). ``valve_stuck`` freezes the stem and actuator.
    ``supply_isolation_open`` is the upstream shut-off valve between the supply receiver and
    the control valve: when False the control valve passes no flow (the supply pressure
    *reading* is upstream of it and unaffected)."""

    valve_command: float  # opening 0..1 asked of the positioner
    supply_pressure_gauge_pa: float  # 0 = supply lost
    bleed_open: bool = True
    excitation_force_n: float = 0.0  # F_e, up positive
    weight_rate_n_s: float = 0.0
    weight_target_n: float | None = None
    leak_coefficient_m2_s: float = 0.0
    relief_enabled: bool = True
    valve_stuck: bool = False
    supply_isolation_open: bool = True


@dataclass(frozen=True, slots=True)
class Sensors:
    """Quantised, noisy readings as the ADCs deliver them (codes and their values)."""

    height_voltage_v: float  # potentiometer voltage after the ADC
    height_adc_code: int
    spring_pressure_gauge_pa: float
    spring_pressure_adc_code: int
    supply_pressure_gauge_pa: float
    supply_pressure_adc_code: int


# ---------------------------------------------------------------------------------------------
# Algebraic relations


def volume_m3(height_m: float, params: PlantParams) -> float:
    """V = V_H + A_W Δh (eq. (2))."""
    return params.volume_design_m3 + params.volume_slope_m2 * (height_m - params.design_height_m)


def effective_area_m2(height_m: float, params: PlantParams) -> float:
    """A = A_H − l Δh (eq. (2))."""
    return params.effective_area_m2 - params.area_slope_m * (height_m - params.design_height_m)


def spring_force_n(state: PlantState, params: PlantParams) -> float:
    """The air's force on the vehicle, A(h) p_g (eq. (1)); sidewall damping and stops excluded."""
    return effective_area_m2(state.height_m, params) * (
        state.pressure_abs_pa - params.atmospheric_pressure_abs_pa
    )


def stop_force_n(height_m: float, velocity_m_s: float, params: PlantParams) -> float:
    """Force of the mechanical stops on the vehicle (up positive): one-sided, push-only."""
    dh = height_m - params.design_height_m
    k, c, ramp = (
        params.stop_stiffness_n_m,
        params.stop_damping_n_s_per_m,
        params.stop_damping_ramp_m,
    )
    pen = dh - params.stop_travel_m
    if pen > 0.0:
        c_eff = c * min(1.0, pen / ramp) if ramp > 0.0 else c
        return -max(0.0, k * pen + c_eff * velocity_m_s)
    pen = -params.stop_travel_m - dh
    if pen > 0.0:
        c_eff = c * min(1.0, pen / ramp) if ramp > 0.0 else c
        return max(0.0, k * pen - c_eff * velocity_m_s)
    return 0.0


def air_temperature_k(state: PlantState, params: PlantParams) -> float:
    """T = p V / (M R), eq. (5)."""
    return (
        state.pressure_abs_pa
        * volume_m3(state.height_m, params)
        / (state.air_mass_kg * params.gas_constant_j_per_kg_k)
    )


def _orifice_psi(r: float, b: float, psi_band: float) -> float:
    """Flow function of an orifice at pressure ratio r = p_down/p_up ≤ 1 (critical ratio b),
    linear in (1 − r) inside the laminar band; ``psi_band`` is its value at the band's edge."""
    if r <= b:
        return 1.0
    one_minus_r = 1.0 - r
    if one_minus_r < LAMINAR_PRESSURE_RATIO_BAND:
        return psi_band * one_minus_r / LAMINAR_PRESSURE_RATIO_BAND if one_minus_r > 0 else 0.0
    z = (r - b) / (1.0 - b)
    return math.sqrt(1.0 - z * z)


def _psi_at_band_edge(b: float) -> float:
    z = (1.0 - LAMINAR_PRESSURE_RATIO_BAND - b) / (1.0 - b)
    return math.sqrt(1.0 - z * z)


def orifice_flow_kg_s(
    coefficient_m2_s: float, pressure_abs_pa: float, params: PlantParams
) -> float:
    """Mass flow out of the spring through an orifice to atmosphere with weight-flow
    coefficient ``coefficient_m2_s`` (K_N's units): K p ψ(p_atm/p)/g, eq. (8) when choked;
    negative (inflow) when p < p_atm."""
    b = params.nozzle_critical_pressure_ratio
    band = _psi_at_band_edge(b)
    patm = params.atmospheric_pressure_abs_pa
    k = coefficient_m2_s / params.gravity_m_s2
    p = pressure_abs_pa
    if p >= patm:
        return k * p * _orifice_psi(patm / p, b, band)
    return -k * patm * _orifice_psi(p / patm, b, band)


def bleed_flow_kg_s(pressure_abs_pa: float, params: PlantParams) -> float:
    """Bleed-nozzle mass flow with the solenoid open: K_N p / g when choked (eq. (8))."""
    return orifice_flow_kg_s(params.bleed_coefficient_m2_s, pressure_abs_pa, params)


def relief_flow_kg_s(pressure_abs_pa: float, params: PlantParams) -> float:
    """Relief-valve mass flow: ramps from 0 at the set-point to capacity at full open."""
    over = pressure_abs_pa - params.atmospheric_pressure_abs_pa - params.relief_setpoint_gauge_pa
    if over <= 0.0:
        return 0.0
    return params.relief_capacity_kg_s * min(1.0, over / params.relief_full_open_overpressure_pa)


def valve_flow_kg_s(
    opening: float, p_spring_abs_pa: float, p_supply_abs_pa: float, params: PlantParams
) -> float:
    """Supply-valve mass flow at stem position ``opening`` (see :mod:`airspring_rt.valve`)."""
    return params.valve.flow_kg_s(opening, p_spring_abs_pa, p_supply_abs_pa)


def valve_opening_for_flow(
    flow_kg_s: float, p_spring_abs_pa: float, p_supply_abs_pa: float, params: PlantParams
) -> float:
    """Inverse of :func:`valve_flow_kg_s` (clipped to 0..1; 1 if the pressures allow no flow)."""
    return params.valve.opening_for_flow(flow_kg_s, p_spring_abs_pa, p_supply_abs_pa)


def balancing_valve_opening(
    params: PlantParams, pressure_abs_pa: float, supply_pressure_gauge_pa: float | None = None
) -> float:
    """The stem position whose flow equals the open bleed's at ``pressure_abs_pa``: the steady
    opening w_c = K_N p̄ / g of the paper's "spring with constant flow" (appendix B)."""
    p_sup = params.atmospheric_pressure_abs_pa + (
        params.supply_pressure_rated_gauge_pa
        if supply_pressure_gauge_pa is None
        else supply_pressure_gauge_pa
    )
    return valve_opening_for_flow(
        bleed_flow_kg_s(pressure_abs_pa, params), pressure_abs_pa, p_sup, params
    )


def default_inputs(params: PlantParams, valve_command: float = 0.0) -> PlantInputs:
    """Rated supply (isolation valve open), bleed open, no excitation, constant weight, no
    faults."""
    return PlantInputs(
        valve_command=valve_command,
        supply_pressure_gauge_pa=params.supply_pressure_rated_gauge_pa,
        supply_isolation_open=True,
    )


# ---------------------------------------------------------------------------------------------
# Initial states


def initial_state(
    params: PlantParams,
    weight_n: float,
    start: StartMode = "at_height",
    supply_pressure_gauge_pa: float | None = None,
) -> PlantState:
    """An exact static equilibrium.

    ``at_height``: h = H, ḣ = 0, p_g = W/A_H, M from pV = M R T (eq. (5), configured T), the
    valve stem (and actuator) at :func:`balancing_valve_opening` so that with the bleed open and
    that command the state does not move (if the supply cannot pass the bleed's flow the
    opening saturates at 1 and the state is not an equilibrium). ``on_stops``: vented spring at
    p_atm, valve shut (actuator on its closed end), the vehicle resting on the lower stop,
    pressed into it by W/k_stop.
    """
    if weight_n <= 0.0:
        raise ValueError(f"weight must be positive, got {weight_n} N")
    p_sup_g = (
        params.supply_pressure_rated_gauge_pa
        if supply_pressure_gauge_pa is None
        else supply_pressure_gauge_pa
    )
    H = params.design_height_m
    if start == "at_height":
        h = H
        p = weight_n / params.effective_area_m2 + params.atmospheric_pressure_abs_pa
        x = balancing_valve_opening(params, p, p_sup_g)
        a = x
    elif start == "on_stops":
        h = H - params.stop_travel_m - weight_n / params.stop_stiffness_n_m
        p = params.atmospheric_pressure_abs_pa
        x = 0.0
        a = -0.5 * params.valve_hysteresis
    else:
        raise ValueError(f"start must be 'at_height' or 'on_stops', got {start!r}")
    m_air = p * volume_m3(h, params) / params.rt_m2_s2
    return PlantState(
        t_ns=0,
        height_m=h,
        velocity_m_s=0.0,
        pressure_abs_pa=p,
        air_mass_kg=m_air,
        valve_position=x,
        valve_actuator_position=a,
        weight_n=weight_n,
        supply_pressure_gauge_pa=p_sup_g,
    )


# ---------------------------------------------------------------------------------------------
# The right-hand side


def make_derivatives(params: PlantParams, inputs: PlantInputs) -> Derivatives:
    """The continuous right-hand side for constant ``inputs``:
    ``f(h, ḣ, M, K, W, f_valve) -> (ḣ, ḧ, Ṁ, K̇)`` where K is the gas constant of
    p = K (M/V)^γ and ``f_valve`` the characteristic fraction f(x) at the stem position.
    :func:`step` integrates it; the benchmark hands it to ``solve_ivp`` as the same model."""
    H = params.design_height_m
    A_H = params.effective_area_m2
    ell = params.area_slope_m
    V_H = params.volume_design_m3
    A_W = params.volume_slope_m2
    v_min = 1e-3 * V_H
    gam = params.gamma
    patm = params.atmospheric_pressure_abs_pa
    g = params.gravity_m_s2
    lam = params.sidewall_damping_n_s_per_m
    s_stop = params.stop_travel_m
    k_stop = params.stop_stiffness_n_m
    c_stop = params.stop_damping_n_s_per_m
    ramp = params.stop_damping_ramp_m
    c_ramp = c_stop / ramp if ramp > 0.0 else 0.0
    fe = inputs.excitation_force_n
    # Orifices to atmosphere: bleed (when open) and leak share the law; mass-flow coefficient.
    k_out = (
        (params.bleed_coefficient_m2_s if inputs.bleed_open else 0.0)
        + max(0.0, inputs.leak_coefficient_m2_s)
    ) / g
    b_n = params.nozzle_critical_pressure_ratio
    psi_band = _psi_at_band_edge(b_n)
    band = LAMINAR_PRESSURE_RATIO_BAND
    # Supply valve: w_c = cap_now * f(x) * φ(p/p_sup)
    p_sup = max(0.0, inputs.supply_pressure_gauge_pa + patm)
    cap_now = params.valve_flow_capacity_kg_s * p_sup / params.supply_pressure_rated_abs_pa
    # Upstream isolation valve: multiplies the control valve's flow (shut: no flow at all).
    cap_now *= 1.0 if inputs.supply_isolation_open else 0.0
    b_v = params.valve_critical_pressure_ratio
    # Relief
    relief_on = inputs.relief_enabled
    relief_crack_abs = params.relief_setpoint_gauge_pa + patm
    relief_cap = params.relief_capacity_kg_s
    relief_over = params.relief_full_open_overpressure_pa
    # Heat transfer (opt-in; ∞ = eq. (4) as printed)
    tau_th = params.heat_transfer_time_constant_s
    heat = math.isfinite(tau_th)
    R = params.gas_constant_j_per_kg_k
    T_amb = params.air_temperature_k

    def rhs(
        h: float, v: float, m_air: float, k_gas: float, weight_n: float, f_valve: float
    ) -> tuple[float, float, float, float]:
        dh = h - H
        vol = max(V_H + A_W * dh, v_min)
        p = k_gas * (m_air / vol) ** gam
        force = (A_H - ell * dh) * (p - patm) + fe - weight_n - lam * v
        pen = dh - s_stop
        if pen > 0.0:
            fs = k_stop * pen + (c_stop if pen >= ramp else c_ramp * pen) * v
            if fs > 0.0:
                force -= fs
        else:
            pen = -s_stop - dh
            if pen > 0.0:
                fs = k_stop * pen - (c_stop if pen >= ramp else c_ramp * pen) * v
                if fs > 0.0:
                    force += fs
        acc = force * g / weight_n
        # Air mass balance, eq. (7)
        mdot = 0.0
        if f_valve > 0.0 and p < p_sup:
            r = p / p_sup
            if r <= b_v:
                mdot = cap_now * f_valve
            else:
                z = (r - b_v) / (1.0 - b_v)
                mdot = cap_now * f_valve * math.sqrt(max(0.0, 1.0 - z * z))
        if k_out > 0.0:
            if p >= patm:
                r = patm / p
                up = p
                sign = 1.0
            else:
                r = p / patm
                up = patm
                sign = -1.0
            if r <= b_n:
                psi = 1.0
            elif 1.0 - r < band:
                psi = psi_band * (1.0 - r) / band
            else:
                z = (r - b_n) / (1.0 - b_n)
                psi = math.sqrt(1.0 - z * z)
            mdot -= sign * k_out * up * psi
        if relief_on and p > relief_crack_abs:
            over = (p - relief_crack_abs) / relief_over
            mdot -= relief_cap * (over if over < 1.0 else 1.0)
        dk = 0.0
        if heat:
            temp = p * vol / (m_air * R)
            dk = -k_gas * (1.0 - T_amb / temp) / tau_th
        return v, acc, mdot, dk

    return rhs


# ---------------------------------------------------------------------------------------------
# Valve actuator


def actuator_step(
    actuator_position: float,
    stem_position: float,
    command: float,
    dt_s: float,
    params: PlantParams,
) -> tuple[float, float]:
    """Advance the positioner (deadband → first-order lag → rate limit) and the stem (backlash)
    by ``dt_s``; returns (actuator, stem). Exact for the lag and for the rate limit separately;
    at a switch between them the error is second order in dt/τ."""
    tau = params.valve_actuator_time_constant_s
    return _actuator_step(
        actuator_position,
        stem_position,
        command,
        math.exp(-dt_s / tau) if tau > 0.0 else 0.0,
        params.valve_actuator_rate_limit_per_s * dt_s,
        0.5 * params.valve_deadband,
        0.5 * params.valve_hysteresis,
        0.5 * params.valve_stiction,
        0.5 * (params.valve_stiction - params.valve_slip_jump),
    )


def _actuator_step(
    a: float,
    x: float,
    u: float,
    decay: float,
    max_move: float,
    db_half: float,
    hys_half: float,
    stick_half: float = 0.0,
    slip_back: float = 0.0,
) -> tuple[float, float]:
    a_min = -hys_half
    a_max = 1.0 + hys_half
    if u <= 0.0:
        target = a_min - _END_OVERDRIVE
    elif u >= 1.0:
        target = a_max + _END_OVERDRIVE
    else:
        e = u - a
        if e > db_half:
            target = u - db_half
        elif e < -db_half:
            target = u + db_half
        else:
            target = a
    if target != a:
        move = (target - a) * (1.0 - decay)
        if move > max_move:
            move = max_move
        elif move < -max_move:
            move = -max_move
        a += move
        if a < a_min:
            a = a_min
        elif a > a_max:
            a = a_max
    if a <= a_min:  # actuator on its closed end: the stem is seated
        return a, 0.0
    if a >= a_max:  # on its open end: the stem is fully open
        return a, 1.0
    if stick_half > 0.0:
        # Stiction (Choudhury et al.'s two-parameter model): the stem sticks until the actuator
        # has moved the stick band S/2 away from it, then slips and lands (S − J)/2 behind the
        # actuator: a jump of J past where pure backlash would leave it. A stem that must keep
        # moving slowly does so in slips (stick-slip): the source of figure 10's limit cycle.
        d = a - x
        if d > stick_half:
            x = a - slip_back
        elif d < -stick_half:
            x = a + slip_back
    elif x < a - hys_half:
        x = a - hys_half
    elif x > a + hys_half:
        x = a + hys_half
    if x < 0.0:
        x = 0.0
    elif x > 1.0:
        x = 1.0
    return a, x


# ---------------------------------------------------------------------------------------------
# The step


def substep_limit_s(params: PlantParams, weight_n: float) -> float:
    """Largest sub-step used at ``weight_n``: ``max_step_s`` or 0.5 over the fastest contact /
    damping / relief rate, whichever is smaller."""
    m = max(weight_n, params.weight_floor_n) / params.gravity_m_s2
    rate = (
        math.sqrt(params.stop_stiffness_n_m / m)
        + (params.stop_damping_n_s_per_m + params.sidewall_damping_n_s_per_m) / m
    )
    rate += params.relief_rate_per_s  # the relief valve's rate (PlantParams)
    return min(params.max_step_s, 0.5 / rate)


def _full_step_weight_n(params: PlantParams) -> float:
    """A weight from which on :func:`substep_limit_s` returns ``max_step_s`` exactly (∞ if
    none is found): the contact rate falls with the mass, so the limit only grows with the
    weight (also in floating point: every operation in it is monotonic). Solved from
    √k s + c s² = 0.5/max_step − relief rate for s = 1/√m, then checked."""
    try:
        need = 0.5 / params.max_step_s - params.relief_rate_per_s
        if need <= 0.0:
            return math.inf
        k = params.stop_stiffness_n_m
        c = params.stop_damping_n_s_per_m + params.sidewall_damping_n_s_per_m
        if c > 0.0:
            s_inv = (math.sqrt(k + 4.0 * c * need) - math.sqrt(k)) / (2.0 * c)
        else:
            s_inv = need / math.sqrt(k)
        w = params.gravity_m_s2 / (s_inv * s_inv) * (1.0 + 1e-6)
        for _ in range(64):
            if substep_limit_s(params, w) == params.max_step_s:
                return w
            w *= 1.01
    except (ArithmeticError, ValueError):
        pass
    return math.inf


def _ramp_weight(w0: float, change: float, target: float | None, floor: float) -> float:
    w = w0 + change
    if target is not None:
        if change < 0.0:
            w = max(w, min(target, w0))
        elif change > 0.0:
            w = min(w, max(target, w0))
    if change < 0.0 and w < floor:
        w = floor if w0 >= floor else w0
    return w


def _rk4(
    rhs: Derivatives,
    h: float,
    v: float,
    m_air: float,
    k_gas: float,
    dt: float,
    w0: float,
    wm: float,
    w1: float,
    f0: float,
    fm: float,
    f1: float,
) -> tuple[float, float, float, float]:
    """One classical RK4 step of length dt; weight and valve fraction given at the stage times
    (start, middle, end)."""
    half = 0.5 * dt
    d1h, d1v, d1m, d1k = rhs(h, v, m_air, k_gas, w0, f0)
    d2h, d2v, d2m, d2k = rhs(
        h + half * d1h, v + half * d1v, m_air + half * d1m, k_gas + half * d1k, wm, fm
    )
    d3h, d3v, d3m, d3k = rhs(
        h + half * d2h, v + half * d2v, m_air + half * d2m, k_gas + half * d2k, wm, fm
    )
    d4h, d4v, d4m, d4k = rhs(h + dt * d3h, v + dt * d3v, m_air + dt * d3m, k_gas + dt * d3k, w1, f1)
    sixth = dt / 6.0
    return (
        h + sixth * (d1h + 2.0 * (d2h + d3h) + d4h),
        v + sixth * (d1v + 2.0 * (d2v + d3v) + d4v),
        m_air + sixth * (d1m + 2.0 * (d2m + d3m) + d4m),
        k_gas + sixth * (d1k + 2.0 * (d2k + d3k) + d4k),
    )


def _crossing_fraction(y0: float, v0: float, y1: float, v1: float, dt: float) -> float:
    """θ in (0, 1) where the cubic Hermite through (y0, v0) and (y1, v1) over dt crosses 0
    (y0 and y1 of opposite signs): a linear guess refined by Newton steps, kept in the bracket."""
    theta = y0 / (y0 - y1)
    lo, hi = 0.0, 1.0
    for _ in range(4):
        t2 = theta * theta
        t3 = t2 * theta
        y = (
            (2 * t3 - 3 * t2 + 1) * y0
            + (t3 - 2 * t2 + theta) * dt * v0
            + (-2 * t3 + 3 * t2) * y1
            + (t3 - t2) * dt * v1
        )
        if (y > 0.0) == (y0 > 0.0):
            lo = theta
        else:
            hi = theta
        dy = (
            (6 * t2 - 6 * theta) * y0
            + (3 * t2 - 4 * theta + 1) * dt * v0
            + (-6 * t2 + 6 * theta) * y1
            + (3 * t2 - 2 * theta) * dt * v1
        )
        nxt = theta - y / dy if dy != 0.0 else 0.5 * (lo + hi)
        theta = nxt if lo < nxt < hi else 0.5 * (lo + hi)
    return theta


def _zone(dh: float, s_stop: float, s_ramp: float) -> int:
    """Which piece of the contact law Δh is in: 0 free, ±1 on a stop with the damping still
    building up, ±2 on a stop with full damping."""
    if dh > s_stop:
        return 1 if dh <= s_ramp else 2
    if dh < -s_stop:
        return -1 if dh >= -s_ramp else -2
    return 0


def _edge(z0: int, z1: int, s_stop: float, s_ramp: float) -> float:
    """The first contact-law edge met going from zone z0 towards zone z1."""
    zn = z0 + (1 if z1 > z0 else -1)
    if z0 >= 0 and zn >= 0:
        return s_stop if max(z0, zn) == 1 else s_ramp
    return -s_stop if min(z0, zn) == -1 else -s_ramp


def _split_at_contact_edges(
    rhs: Derivatives,
    h: float,
    v: float,
    m_air: float,
    k_gas: float,
    hs: float,
    w_start: float,
    rate: float,
    target: float | None,
    floor: float,
    f0: float,
    f1: float,
    H: float,
    s_stop: float,
    s_ramp: float,
) -> tuple[float, float, float, float]:
    """Redo a sub-step that crossed an edge of the contact law (touch-down, lift-off, end of
    the damping ramp) as pieces that end on the edges, so that the kinks of the contact force
    fall on step boundaries and RK4 keeps its order. At most four splits."""

    def w_at(t: float) -> float:
        return _ramp_weight(w_start, rate * t, target, floor) if rate != 0.0 else w_start

    def f_at(t: float) -> float:
        return f0 + (f1 - f0) * (t / hs)

    t0 = 0.0
    for _ in range(4):
        rest = hs - t0
        fa = f_at(t0)
        wa = w_at(t0)
        y1 = _rk4(
            rhs,
            h,
            v,
            m_air,
            k_gas,
            rest,
            wa,
            w_at(t0 + 0.5 * rest),
            w_at(hs),
            fa,
            0.5 * (fa + f1),
            f1,
        )
        z0 = _zone(h - H, s_stop, s_ramp)
        z1 = _zone(y1[0] - H, s_stop, s_ramp)
        if z0 == z1:
            return y1
        edge = _edge(z0, z1, s_stop, s_ramp)
        theta = _crossing_fraction(h - H - edge, v, y1[0] - H - edge, y1[1], rest)
        if not 1e-6 < theta < 1.0 - 1e-6:
            return y1
        ta = theta * rest
        h, v, m_air, k_gas = _rk4(
            rhs,
            h,
            v,
            m_air,
            k_gas,
            ta,
            wa,
            w_at(t0 + 0.5 * ta),
            w_at(t0 + ta),
            fa,
            f_at(t0 + 0.5 * ta),
            f_at(t0 + ta),
        )
        t0 += ta
    rest = hs - t0
    fa = f_at(t0)
    return _rk4(
        rhs,
        h,
        v,
        m_air,
        k_gas,
        rest,
        w_at(t0),
        w_at(t0 + 0.5 * rest),
        w_at(hs),
        fa,
        0.5 * (fa + f1),
        f1,
    )


def _step_reference(
    state: PlantState, inputs: PlantInputs, dt_s: float, params: PlantParams
) -> PlantState:
    """The readable form of :func:`step`, on the :func:`make_derivatives` closure: the
    specification that :func:`step_chunks` inlines (and bit-for-bit agrees with; the tests
    check), and the path it takes with the opt-in heat transfer."""
    if dt_s <= 0.0:
        if dt_s == 0.0:
            return state
        raise ValueError(f"dt_s must not be negative, got {dt_s}")
    W = state.weight_n
    floor = params.weight_floor_n
    rate = inputs.weight_rate_n_s
    target = inputs.weight_target_n
    w_end = _ramp_weight(W, rate * dt_s, target, floor)
    dt_lim = substep_limit_s(params, min(W, w_end))
    n = max(1, math.ceil(dt_s / dt_lim - 1e-9))
    hs = dt_s / n
    half = 0.5 * hs
    H = params.design_height_m
    s_stop = params.stop_travel_m
    s_ramp = s_stop + params.stop_damping_ramp_m

    h = state.height_m
    v = state.velocity_m_s
    m_air = state.air_mass_kg
    gam = params.gamma
    vol0 = params.volume_design_m3 + params.volume_slope_m2 * (h - params.design_height_m)
    k_gas = state.pressure_abs_pa * (vol0 / m_air) ** gam

    rhs = make_derivatives(params, inputs)
    char = params.valve.characteristic_fraction

    a = state.valve_actuator_position
    x = state.valve_position
    u = inputs.valve_command
    moving_valve = not inputs.valve_stuck
    tau = params.valve_actuator_time_constant_s
    decay = math.exp(-hs / tau) if tau > 0.0 else 0.0
    max_move = params.valve_actuator_rate_limit_per_s * hs
    db_half = 0.5 * params.valve_deadband
    hys_half = 0.5 * params.valve_hysteresis
    stick_half = 0.5 * params.valve_stiction
    slip_back = 0.5 * (params.valve_stiction - params.valve_slip_jump)
    f0 = char(x)
    ramping = rate != 0.0

    for _ in range(n):
        # Valve stem over this sub-step; f(x) is interpolated linearly in time across it.
        f1 = f0
        if moving_valve:
            x_old = x
            a, x = _actuator_step(
                a, x, u, decay, max_move, db_half, hys_half, stick_half, slip_back
            )
            if x != x_old:
                f1 = char(x)
        if ramping:
            wm = _ramp_weight(W, rate * half, target, floor)
            w1 = _ramp_weight(W, rate * hs, target, floor)
        else:
            wm = w1 = W
        h1, v1, m1, k1 = _rk4(rhs, h, v, m_air, k_gas, hs, W, wm, w1, f0, 0.5 * (f0 + f1), f1)
        if _zone(h - H, s_stop, s_ramp) != _zone(h1 - H, s_stop, s_ramp):
            h1, v1, m1, k1 = _split_at_contact_edges(
                rhs, h, v, m_air, k_gas, hs, W, rate, target, floor, f0, f1, H, s_stop, s_ramp
            )
        h, v, m_air, k_gas = h1, v1, m1, k1
        W = w1
        f0 = f1

    vol = params.volume_design_m3 + params.volume_slope_m2 * (h - params.design_height_m)
    vol = max(vol, 1e-3 * params.volume_design_m3)
    return PlantState(
        t_ns=state.t_ns + round(dt_s * 1e9),
        height_m=h,
        velocity_m_s=v,
        pressure_abs_pa=k_gas * (m_air / vol) ** gam,
        air_mass_kg=m_air,
        valve_position=x,
        valve_actuator_position=a,
        weight_n=W,
        supply_pressure_gauge_pa=inputs.supply_pressure_gauge_pa,
    )


def step(state: PlantState, inputs: PlantInputs, dt_s: float, params: PlantParams) -> PlantState:
    """Advance the plant by ``dt_s`` with ``inputs`` held (eqs. (1), (2), (4), (5), (7), (8)).

    Sub-steps of equal length ≤ :func:`substep_limit_s`; RK4 on (h, ḣ, M, K). A sealed spring
    (bleed shut, stem at 0, no leak, below the relief set-point) keeps M bit-exact.
    """
    return step_chunks(state, inputs, dt_s, 1, params)


def step_chunks(
    state: PlantState,
    inputs: PlantInputs,
    chunk_s: float,
    n_chunks: int,
    params: PlantParams,
    forces: Sequence[float] | None = None,
    heights: list[float] | None = None,
    pressures: list[float] | None = None,
) -> PlantState:
    """``n_chunks`` consecutive :func:`step` calls of ``chunk_s`` each in one call, the
    excitation of chunk i being ``forces[i]`` (``None``: ``inputs.excitation_force_n``
    throughout); appends each chunk's final height and absolute pressure to ``heights`` and
    ``pressures`` (what an ADC sampling at the chunk ends sees).

    Bit-for-bit the same as those :func:`step` calls (K is recovered from the state at every
    chunk boundary, as a new call would): one RK4 with the right-hand side of
    :func:`make_derivatives` inlined, its constants hoisted, and the valve actuator and the
    weight ramp skipped while they cannot change. The contact-edge splitting and the opt-in
    heat transfer go through :func:`_step_reference`'s code.

    With the C fast path built (:data:`FAST_PATH`) the call runs in ``sim_plant/_fastplant.c``,
    a transcription of :func:`_step_chunks_py` (the same double operations in the same order:
    the same bits; ``tests/test_fastplant.py``); anything it does not follow (heat transfer,
    an exception the Python code would raise, a field that is not a float) runs here."""
    if _c_step_chunks is not None:
        out = _c_step_chunks(state, inputs, chunk_s, n_chunks, params, forces, heights, pressures)
        if out is not None:
            return out
    return _step_chunks_py(state, inputs, chunk_s, n_chunks, params, forces, heights, pressures)


def _step_chunks_py(
    state: PlantState,
    inputs: PlantInputs,
    chunk_s: float,
    n_chunks: int,
    params: PlantParams,
    forces: Sequence[float] | None = None,
    heights: list[float] | None = None,
    pressures: list[float] | None = None,
) -> PlantState:
    """:func:`step_chunks` in pure Python: the reference of the C fast path and its fallback."""

    if chunk_s <= 0.0 or n_chunks < 1:
        if chunk_s < 0.0:
            raise ValueError(f"dt_s must not be negative, got {chunk_s}")
        if n_chunks < 1:
            raise ValueError(f"n_chunks must be at least 1, got {n_chunks}")
        if heights is not None:
            heights.extend([state.height_m] * n_chunks)
        if pressures is not None:
            pressures.extend([state.pressure_abs_pa] * n_chunks)
        return state
    if forces is not None and len(forces) != n_chunks:
        raise ValueError(f"{len(forces)} forces for {n_chunks} chunks")
    if math.isfinite(params.heat_transfer_time_constant_s):
        for i in range(n_chunks):
            inp = inputs
            if forces is not None and forces[i] != inputs.excitation_force_n:
                inp = replace(inputs, excitation_force_n=forces[i])
            state = _step_reference(state, inp, chunk_s, params)
            if heights is not None:
                heights.append(state.height_m)
            if pressures is not None:
                pressures.append(state.pressure_abs_pa)
        return state

    # Constants (see make_derivatives; same expressions, so the same roundings)
    H = params.design_height_m
    A_H = params.effective_area_m2
    ell = params.area_slope_m
    V_H = params.volume_design_m3
    A_W = params.volume_slope_m2
    v_min = 1e-3 * V_H
    gam = params.gamma
    patm = params.atmospheric_pressure_abs_pa
    g = params.gravity_m_s2
    lam = params.sidewall_damping_n_s_per_m
    s_stop = params.stop_travel_m
    ms_stop = -s_stop
    s_ramp = s_stop + params.stop_damping_ramp_m
    k_stop = params.stop_stiffness_n_m
    c_stop = params.stop_damping_n_s_per_m
    ramp = params.stop_damping_ramp_m
    c_ramp = c_stop / ramp if ramp > 0.0 else 0.0
    b_n = params.nozzle_critical_pressure_ratio
    psi_band = params.orifice_psi_band
    band = LAMINAR_PRESSURE_RATIO_BAND
    b_v = params.valve_critical_pressure_ratio
    relief_crack_abs = params.relief_setpoint_gauge_pa + patm
    relief_cap = params.relief_capacity_kg_s
    relief_over = params.relief_full_open_overpressure_pa
    max_step = params.max_step_s
    w_full = params.full_step_weight_n
    floor = params.weight_floor_n
    tau = params.valve_actuator_time_constant_s
    rate_lim = params.valve_actuator_rate_limit_per_s
    db_half = 0.5 * params.valve_deadband
    hys_half = 0.5 * params.valve_hysteresis
    stick_half = 0.5 * params.valve_stiction
    slip_back = 0.5 * (params.valve_stiction - params.valve_slip_jump)
    # An ideal positioner (no deadband, backlash or stiction): _actuator_step reduces to a
    # target fixed by the command, the lag and rate limit, and the stem = the actuator clipped.
    ideal_positioner = db_half == 0.0 and hys_half == 0.0 and stick_half == 0.0
    a_min = -hys_half
    a_max = 1.0 + hys_half
    char = params.valve.characteristic_fraction
    # f(x) = x on [0, 1] for a linear valve (characteristic_fraction is the identity there, and
    # _actuator_step keeps the stem in [0, 1])
    linear_valve = params.valve.characteristic == "linear"
    # Inputs
    fe = inputs.excitation_force_n
    k_out = (
        (params.bleed_coefficient_m2_s if inputs.bleed_open else 0.0)
        + max(0.0, inputs.leak_coefficient_m2_s)
    ) / g
    p_sup = max(0.0, inputs.supply_pressure_gauge_pa + patm)
    cap_now = params.valve_flow_capacity_kg_s * p_sup / params.supply_pressure_rated_abs_pa
    cap_now *= 1.0 if inputs.supply_isolation_open else 0.0
    relief_on = inputs.relief_enabled
    u = inputs.valve_command
    stuck = inputs.valve_stuck
    # _actuator_step's target for an ideal positioner (its "else: target = a" is the case u == a;
    # a NaN command, which holds the actuator there, takes the general path)
    a_target = a_min - _END_OVERDRIVE if u <= 0.0 else (a_max + _END_OVERDRIVE if u >= 1.0 else u)
    ideal_positioner = ideal_positioner and not math.isnan(u)
    rate = inputs.weight_rate_n_s
    target = inputs.weight_target_n
    ramping = rate != 0.0
    falling = rate < 0.0

    h = state.height_m
    v = state.velocity_m_s
    m_air = state.air_mass_kg
    p_end = state.pressure_abs_pa
    W = state.weight_n
    a = state.valve_actuator_position
    x = state.valve_position
    f0 = char(x)
    dt_ns = round(chunk_s * 1e9)
    rhs: Derivatives | None = None  # the closure, built only if a sub-step must be split
    rhs_fe = fe
    n = 0
    hs = half = sixth = decay = lag_gain = max_move = 0.0
    dt_lim_prev = -1.0
    moving_valve = False
    for ci in range(n_chunks):
        if forces is not None:
            fe = forces[ci]
        # K from the state, as a fresh step() call does
        k_gas = p_end * ((V_H + A_W * (h - H)) / m_air) ** gam
        # substep_limit_s(min(W, weight at the chunk's end)); the limit is max_step from
        # w_full on, and the ramp never ends below W + rate·chunk (_ramp_weight only raises
        # that, to the target or the floor), so the exact weight is needed only near w_full.
        if w_full <= W and (not falling or W + rate * chunk_s >= w_full):
            dt_lim = max_step
        else:
            w_lim = min(W, _ramp_weight(W, rate * chunk_s, target, floor)) if ramping else W
            dt_lim = max_step if w_lim >= w_full else substep_limit_s(params, w_lim)
        if dt_lim != dt_lim_prev:
            dt_lim_prev = dt_lim
            n = max(1, math.ceil(chunk_s / dt_lim - 1e-9))
            hs = chunk_s / n
            half = 0.5 * hs
            sixth = hs / 6.0
            decay = math.exp(-hs / tau) if tau > 0.0 else 0.0
            lag_gain = 1.0 - decay
            max_move = rate_lim * hs
            moving_valve = not stuck
        for _ in range(n):
            # Valve stem over this sub-step; f(x) is interpolated linearly in time across it.
            # A stem/actuator that the step leaves where they were is a fixed point of it:
            # it stays there for the rest of this call (same command, same sub-step).
            f1 = f0
            if moving_valve:
                if ideal_positioner:  # _actuator_step, inlined for this case
                    a1 = a
                    if a_target != a:
                        move = (a_target - a) * lag_gain
                        if move > max_move:
                            move = max_move
                        elif move < -max_move:
                            move = -max_move
                        a1 = a + move
                        if a1 < a_min:
                            a1 = a_min
                        elif a1 > a_max:
                            a1 = a_max
                    x1 = 0.0 if a1 <= a_min else (1.0 if a1 >= a_max else a1)
                else:
                    a1, x1 = _actuator_step(
                        a, x, u, decay, max_move, db_half, hys_half, stick_half, slip_back
                    )
                if x1 != x:
                    f1 = x1 if linear_valve else char(x1)
                elif a1 == a:
                    moving_valve = False
                a = a1
                x = x1
            fm = 0.5 * (f0 + f1)
            if ramping:  # _ramp_weight at half and full sub-step, inlined
                wm = W + rate * half
                w1 = W + rate * hs
                if target is not None:
                    # (ternaries, not min/max: the same values without the builtin calls)
                    if falling:
                        lo = W if target > W else target
                        wm = lo if lo > wm else wm
                        w1 = lo if lo > w1 else w1
                    else:
                        hi = W if target < W else target
                        wm = hi if hi < wm else wm
                        w1 = hi if hi < w1 else w1
                if falling:
                    if wm < floor:
                        wm = floor if floor <= W else W
                    if w1 < floor:
                        w1 = floor if floor <= W else W
            else:
                wm = w1 = W
            # Classical RK4 on (h, ḣ, M); K̇ = 0 without heat transfer, so K stays exact.
            # The four stages evaluate the right-hand side of make_derivatives at
            # (hh, vv, mm, ww, ff); stage j's slopes go to (dh_j, dv_j, dm_j).
            hh = h
            vv = v
            mm = m_air
            ww = W
            ff = f0
            dh1 = dv1 = dm1 = dh2 = dv2 = dm2 = dh3 = dv3 = dm3 = 0.0
            for stage in range(4):
                dh = hh - H
                vol = V_H + A_W * dh
                vol = v_min if v_min > vol else vol
                p = k_gas * (mm / vol) ** gam
                force = (A_H - ell * dh) * (p - patm) + fe - ww - lam * vv
                # the stops (dh > s ⇔ dh − s > 0 in floating point: the same tests as the rhs)
                if dh > s_stop:
                    pen = dh - s_stop
                    fs = k_stop * pen + (c_stop if pen >= ramp else c_ramp * pen) * vv
                    if fs > 0.0:
                        force -= fs
                elif dh < ms_stop:
                    pen = ms_stop - dh
                    fs = k_stop * pen - (c_stop if pen >= ramp else c_ramp * pen) * vv
                    if fs > 0.0:
                        force += fs
                acc = force * g / ww
                mdot = 0.0
                if ff > 0.0 and p < p_sup:
                    r = p / p_sup
                    if r <= b_v:
                        mdot = cap_now * ff
                    else:
                        z = (r - b_v) / (1.0 - b_v)
                        q = 1.0 - z * z
                        mdot = cap_now * ff * math.sqrt(q if q > 0.0 else 0.0)
                if k_out > 0.0:
                    if p >= patm:
                        r = patm / p
                        if r <= b_n:
                            mdot -= k_out * p  # choked: eq. (8)
                        else:
                            if 1.0 - r < band:
                                psi = psi_band * (1.0 - r) / band
                            else:
                                z = (r - b_n) / (1.0 - b_n)
                                psi = math.sqrt(1.0 - z * z)
                            mdot -= k_out * p * psi
                    else:
                        r = p / patm
                        if r <= b_n:
                            psi = 1.0
                        elif 1.0 - r < band:
                            psi = psi_band * (1.0 - r) / band
                        else:
                            z = (r - b_n) / (1.0 - b_n)
                            psi = math.sqrt(1.0 - z * z)
                        mdot -= -1.0 * k_out * patm * psi
                if relief_on and p > relief_crack_abs:
                    over = (p - relief_crack_abs) / relief_over
                    mdot -= relief_cap * (over if over < 1.0 else 1.0)
                if stage == 0:
                    dh1 = vv
                    dv1 = acc
                    dm1 = mdot
                    hh = h + half * vv
                    vv = v + half * acc
                    mm = m_air + half * mdot
                    ww = wm
                    ff = fm
                elif stage == 1:
                    dh2 = vv
                    dv2 = acc
                    dm2 = mdot
                    hh = h + half * vv
                    vv = v + half * acc
                    mm = m_air + half * mdot
                elif stage == 2:
                    dh3 = vv
                    dv3 = acc
                    dm3 = mdot
                    hh = h + hs * vv
                    vv = v + hs * acc
                    mm = m_air + hs * mdot
                    ww = w1
                    ff = f1
                else:
                    hh = h + sixth * (dh1 + 2.0 * (dh2 + dh3) + vv)
                    vv = v + sixth * (dv1 + 2.0 * (dv2 + dv3) + acc)
                    mm = m_air + sixth * (dm1 + 2.0 * (dm2 + dm3) + mdot)
            d0 = h - H
            d1 = hh - H
            if not (-s_stop <= d0 <= s_stop and -s_stop <= d1 <= s_stop) and _zone(
                d0, s_stop, s_ramp
            ) != _zone(d1, s_stop, s_ramp):
                if rhs is None or rhs_fe != fe:
                    rhs_fe = fe
                    rhs = make_derivatives(
                        params,
                        inputs
                        if fe == inputs.excitation_force_n
                        else replace(inputs, excitation_force_n=fe),
                    )
                hh, vv, mm, k_gas = _split_at_contact_edges(
                    rhs, h, v, m_air, k_gas, hs, W, rate, target, floor, f0, f1, H, s_stop, s_ramp
                )
            h = hh
            v = vv
            m_air = mm
            W = w1
            f0 = f1
        vol = V_H + A_W * (h - H)
        vol = v_min if v_min > vol else vol
        p_end = k_gas * (m_air / vol) ** gam
        if heights is not None:
            heights.append(h)
        if pressures is not None:
            pressures.append(p_end)
    # positional: a third cheaper than keywords for a frozen dataclass (field order as declared)
    return PlantState(
        state.t_ns + n_chunks * dt_ns,  # t_ns
        h,  # height_m
        v,  # velocity_m_s
        p_end,  # pressure_abs_pa
        m_air,  # air_mass_kg
        x,  # valve_position
        a,  # valve_actuator_position
        W,  # weight_n
        inputs.supply_pressure_gauge_pa,  # supply_pressure_gauge_pa
    )


# ---------------------------------------------------------------------------------------------
# Sensors


def _adc(value: float, full_scale: float, bits: int) -> tuple[float, int]:
    """Unipolar ADC 0..full_scale, round to nearest code, saturating."""
    n_codes = 1 << bits
    lsb = full_scale / n_codes
    code = round(value / lsb)
    code = min(max(code, 0), n_codes - 1)
    return code * lsb, code


def adc_boxcar(
    params: PlantParams,
    heights: Sequence[float],
    pressures_abs: Sequence[float],
    supply_gauge_pa: float,
    normals: Sequence[float] | None = None,
    start: int = 0,
) -> tuple[float, float, float]:
    """The mean of :func:`measure`'s three quantised readings (pot voltage, spring and supply
    gauge pressures) over samples of the heights and absolute pressures given (the supply
    held): the ADC node's boxcar over a control period. ``normals[start + 3 i : start + 3 i +
    3]`` are sample i's standard normal draws in :func:`measure`'s order (pot, spring, supply),
    so that with the draws :func:`measure` would take from the same generator the result is
    bit-for-bit the mean of those :func:`measure` calls; ``None``: noiseless.

    With :data:`FAST_PATH` it runs in C (round-half-even as Python's round(), the same sums in
    the same order), falling back to :func:`_adc_boxcar_py` wherever that would raise."""
    if _c_adc_boxcar is not None:
        out = _c_adc_boxcar(params, heights, pressures_abs, supply_gauge_pa, normals, start)
        if out is not None:
            return out
    return _adc_boxcar_py(params, heights, pressures_abs, supply_gauge_pa, normals, start)


def _adc_boxcar_py(
    params: PlantParams,
    heights: Sequence[float],
    pressures_abs: Sequence[float],
    supply_gauge_pa: float,
    normals: Sequence[float] | None = None,
    start: int = 0,
) -> tuple[float, float, float]:
    """:func:`adc_boxcar` in pure Python: the reference of the C fast path and its fallback."""
    E_H = params.pot_voltage_at_design_height_v
    G_f = params.pot_gain_v_per_m
    H = params.design_height_m
    e_max = params.pot_supply_v
    sd_e = params.pot_noise_rms_v
    sd_p = params.spring_sensor_noise_rms_pa
    sd_s = params.supply_sensor_noise_rms_pa
    patm = params.atmospheric_pressure_abs_pa
    top_e = (1 << params.pot_adc_bits) - 1
    top_p = (1 << params.spring_sensor_adc_bits) - 1
    top_s = (1 << params.supply_sensor_adc_bits) - 1
    lsb_e = params.pot_adc_full_scale_v / (top_e + 1)
    lsb_p = params.spring_sensor_range_gauge_pa / (top_p + 1)
    lsb_s = params.supply_sensor_range_gauge_pa / (top_s + 1)
    n = len(heights)
    if len(pressures_abs) != n:
        raise ValueError(f"{n} heights but {len(pressures_abs)} pressures")
    if normals is None:
        normals = [0.0] * (3 * n)
        start = 0
    acc_e = acc_p = acc_s = 0.0
    j = start
    for i in range(n):
        # measure()'s arithmetic, with its min/max and _adc inlined (and summed in order)
        e = E_H + G_f * (heights[i] - H)
        e = 0.0 if e < 0.0 else e
        e = e_max if e_max < e else e
        code = round((e + sd_e * normals[j]) / lsb_e)
        acc_e += (0 if code < 0 else (top_e if code > top_e else code)) * lsb_e
        code = round((pressures_abs[i] - patm + sd_p * normals[j + 1]) / lsb_p)
        acc_p += (0 if code < 0 else (top_p if code > top_p else code)) * lsb_p
        code = round((supply_gauge_pa + sd_s * normals[j + 2]) / lsb_s)
        acc_s += (0 if code < 0 else (top_s if code > top_s else code)) * lsb_s
        j += 3
    return acc_e / n, acc_p / n, acc_s / n


def measure(
    state: PlantState, params: PlantParams, rng: np.random.Generator | None = None
) -> Sensors:
    """Sensor readings of ``state``: potentiometer E = E_H + G_f (h − H) clipped to its supply,
    plus noise, into its ADC; gauge spring and supply transducers (noise, saturation at 0 and
    full range, quantisation). ``rng=None``: noiseless. Three normal draws per call whatever
    the noise levels, so runs with different noise settings stay in step."""
    if rng is not None:
        n_pot, n_spring, n_supply = rng.standard_normal(3)
    else:
        n_pot = n_spring = n_supply = 0.0
    e = params.pot_voltage_at_design_height_v + params.pot_gain_v_per_m * (
        state.height_m - params.design_height_m
    )
    e = min(max(e, 0.0), params.pot_supply_v) + params.pot_noise_rms_v * float(n_pot)
    e_q, e_code = _adc(e, params.pot_adc_full_scale_v, params.pot_adc_bits)
    p_g = state.pressure_abs_pa - params.atmospheric_pressure_abs_pa
    p_g += params.spring_sensor_noise_rms_pa * float(n_spring)
    p_q, p_code = _adc(p_g, params.spring_sensor_range_gauge_pa, params.spring_sensor_adc_bits)
    s_g = state.supply_pressure_gauge_pa + params.supply_sensor_noise_rms_pa * float(n_supply)
    s_q, s_code = _adc(s_g, params.supply_sensor_range_gauge_pa, params.supply_sensor_adc_bits)
    return Sensors(
        height_voltage_v=e_q,
        height_adc_code=e_code,
        spring_pressure_gauge_pa=p_q,
        spring_pressure_adc_code=p_code,
        supply_pressure_gauge_pa=s_q,
        supply_pressure_adc_code=s_code,
    )


# ---------------------------------------------------------------------------------------------
# The C fast path (sim_plant/_fastplant.c, built by setup.py when a compiler is there)

#: The environment variable that, set to anything but "" or "0" when this module is imported,
#: keeps the plant on its pure-Python code even where the C fast path is built.
PURE_PLANT_ENV = "AIRSPRING_PURE_PLANT"

_c_step_chunks: Callable[..., PlantState | None] | None = None
_c_adc_boxcar: Callable[..., tuple[float, float, float] | None] | None = None


def _stale_build(built_from: str) -> bool:
    """True if sim_plant/_fastplant.c is here and is not the source the extension was built
    from (an editable install whose .c changed without ``pip install -e .``)."""
    src = os.path.join(os.path.dirname(os.path.abspath(__file__)), "_fastplant.c")
    try:
        with open(src, "rb") as f:
            digest = hashlib.sha256(f.read()).hexdigest()
    except OSError:  # an installed package without its C source: nothing to compare
        return False
    return digest != built_from


if os.environ.get(PURE_PLANT_ENV, "") in ("", "0"):
    try:
        from sim_plant import _fastplant
    except ImportError:  # not built (no compiler): the Python code, silently
        pass
    else:
        if _stale_build(_fastplant.SOURCE_SHA256):
            warnings.warn(
                "sim_plant/_fastplant.c differs from the source the built extension was "
                "compiled from: using the pure-Python plant (rebuild: pip install -e .)",
                RuntimeWarning,
                stacklevel=2,
            )
        else:
            _fastplant.configure(PlantState)
            _c_step_chunks = _fastplant.step_chunks
            _c_adc_boxcar = _fastplant.adc_boxcar

#: True when :func:`step_chunks` (hence :func:`step`) and :func:`adc_boxcar` run in C (the
#: extension is built, from the _fastplant.c that is here, and :data:`PURE_PLANT_ENV` is not
#: set); False: pure Python.
FAST_PATH: bool = _c_step_chunks is not None
