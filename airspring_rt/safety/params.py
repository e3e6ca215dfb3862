"""Thresholds and plant constants of the safety logic, computed once from the configuration.

Everything in SI and integer nanoseconds. The configurable thresholds come from the config's
``safety`` section (:class:`airspring_rt.config.SafetyConfig`, with units in the YAML); the
rest are the stand's own constants (areas, volumes, the valve, the nozzle), because the
estimators model the stand (:mod:`airspring_rt.safety.observer`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from airspring_rt import physics as ph
from airspring_rt.config import IN_M, PSI_PA, StandConfig
from airspring_rt.valve import ValveModel


@dataclass(frozen=True, slots=True)
class SafetyParams:
    period_ns: int
    per_s: float
    us_units: bool
    # geometry and gas (eqs. (2), (4), (5), (8))
    design_height_m: float
    gain_v_per_m: float
    voltage_at_design_height_v: float
    height_v_min: float  # plausible pot reading: the stops ± a margin
    height_v_max: float
    height_dithers: bool  # configured noise ≥ half an LSB: a live reading never repeats long
    pressure_dithers: bool
    area_m2: float
    area_slope_m: float
    volume_design_m3: float
    volume_slope_m2: float
    gamma: float
    sidewall_damping_n_s_per_m: float
    rt_cfg_m2_s2: float  # R T at the configured temperature
    gas_constant: float
    atmospheric_pressure_abs_pa: float
    gravity_m_s2: float
    bleed_kg_s_per_pa: float  # K_N / g
    nozzle_coefficient_m2_s: float
    relief_setpoint_pa: float
    relief_full_open_pa: float
    relief_capacity_kg_s: float
    valve: ValveModel
    valve_tau_s: float
    valve_rate_per_s: float
    valve_band: float  # deadband + hysteresis + stiction: where the stem may rest off the command
    # vehicle and limits
    weight_min_n: float
    weight_max_n: float
    max_drain_rate_n_s: float
    drain_floor_n: float  # the lightest weight a drain programme reaches (appendix C: 20 %)
    stop_travel_m: float
    on_stop_margin_m: float  # within this of a stop the vehicle rests on it
    travel_limit_m: float
    exciter_window_m: float
    exciter_hysteresis_m: float
    envelope_horizon_s: float
    bounce_cycles: int  # one bounce period at the reference weight, in cycles
    omega_ref_rad_s: float
    personnel_pressure_pa: float
    pressure_switch_band_pa: float
    overpressure_pa: float
    pressure_min_pa: float
    pressure_max_pa: float
    supply_low_pa: float
    # detection
    stale_ns: int
    stuck_cycles: int
    height_jump_m: float
    gas_window_cycles: int
    gas_k_rel: float
    gas_k_gross: float
    gas_floor_m: float
    leak_warn_fraction: float
    valve_tolerance: float
    valve_time_ns: int
    valve_open_tolerance: float
    valve_open_time_ns: int
    feedback_time_ns: int
    integrity_window_cycles: int
    foreign_frames_max: int
    alive_anomalies_max: int
    node_rx_errors_max: int
    weight_rate_warn_n_s: float
    weight_rate_implausible_n_s: float
    overrun_factor: float
    overrun_window: int
    overrun_max: int
    stall_ns: int
    force_balance_ns: int  # force_balance: the force out of range this long
    weight_change_ns: int  # weight_change: the rate off the announced one this long
    # the cycle's feed-forward check, bounce damper and landing
    feedforward_margin_m: float
    feedforward_lead_s: float
    damper_settle_ns: int
    land_still_rate_m_s: float
    #: (row name, debounce ns, clear ns) for every interlock row, in the config's order; read
    #: once, by :func:`airspring_rt.safety.table.build_table` (never per cycle)
    interlock_timing_ns: tuple[tuple[str, int, int], ...]

    @classmethod
    def from_config(cls, cfg: StandConfig) -> SafetyParams:
        s, lim, a, sc = cfg.spring, cfg.limits, cfg.air, cfg.safety
        pot = cfg.sensors.potentiometer
        sp = cfg.sensors.spring_pressure
        period_ns = cfg.control.period_ns
        per_s = 1e9 / period_ns
        v_span = pot.gain_v_per_m * (lim.stop_travel_m + 0.25 * IN_M)
        lsb_v = pot.adc_full_scale_v / (1 << pot.adc_bits)
        lsb_pa = sp.range_gauge_pa / (1 << sp.adc_bits)
        valve = cfg.supply.valve
        op_ref = ph.operating_point(cfg, cfg.vehicle.reference_weight_n)
        margin = 1.0 - lim.pressure_margin_fraction
        return cls(
            period_ns=period_ns,
            per_s=per_s,
            us_units=cfg.display_units == "us",
            design_height_m=s.design_height_m,
            gain_v_per_m=pot.gain_v_per_m,
            voltage_at_design_height_v=pot.voltage_at_design_height_v,
            height_v_min=max(pot.voltage_at_design_height_v - v_span, 0.0),
            height_v_max=min(pot.voltage_at_design_height_v + v_span, pot.supply_v),
            # a reading averaged over a period of n sub-samples still dithers if σ/√n ≳ LSB/3
            height_dithers=pot.noise_rms_v >= 0.5 * lsb_v,
            pressure_dithers=sp.noise_rms_pa >= 0.5 * lsb_pa,
            area_m2=s.effective_area_m2,
            area_slope_m=s.area_slope_m,
            volume_design_m3=s.volume_design_m3,
            volume_slope_m2=s.volume_slope_m2,
            gamma=s.gamma,
            sidewall_damping_n_s_per_m=s.sidewall_damping_n_s_per_m,
            rt_cfg_m2_s2=a.rt_m2_s2,
            gas_constant=a.gas_constant_j_per_kg_k,
            atmospheric_pressure_abs_pa=a.atmospheric_pressure_abs_pa,
            gravity_m_s2=a.gravity_m_s2,
            bleed_kg_s_per_pa=cfg.bleed.nozzle_coefficient_m2_s / a.gravity_m_s2,
            nozzle_coefficient_m2_s=cfg.bleed.nozzle_coefficient_m2_s,
            relief_setpoint_pa=lim.relief.setpoint_gauge_pa,
            relief_full_open_pa=lim.relief.full_open_overpressure_pa,
            relief_capacity_kg_s=lim.relief.capacity_kg_s,
            valve=ValveModel.from_config(cfg),
            valve_tau_s=valve.actuator_time_constant_s,
            valve_rate_per_s=valve.actuator_rate_limit_per_s,
            valve_band=valve.deadband + valve.hysteresis + valve.stiction,
            weight_min_n=cfg.vehicle.weight_min_n,
            weight_max_n=cfg.vehicle.weight_max_n,
            max_drain_rate_n_s=cfg.vehicle.max_drain_rate_n_s,
            drain_floor_n=cfg.vehicle.drain_weight_min_fraction * cfg.vehicle.weight_max_n,
            stop_travel_m=lim.stop_travel_m,
            on_stop_margin_m=0.05 * IN_M,
            travel_limit_m=sc.travel_limit_fraction * lim.stop_travel_m,
            exciter_window_m=lim.exciter_travel_m,
            exciter_hysteresis_m=sc.exciter_window_hysteresis_m,
            envelope_horizon_s=sc.envelope_horizon_s,
            bounce_cycles=max(2, round(per_s / op_ref.f_n_hz)),
            omega_ref_rad_s=op_ref.omega_n_rad_s,
            personnel_pressure_pa=lim.personnel_pressure_gauge_pa,
            pressure_switch_band_pa=sc.pressure_switch_hysteresis_pa,
            overpressure_pa=margin
            * min(lim.relief.setpoint_gauge_pa, lim.pressure_rating_gauge_pa),
            pressure_min_pa=-2.0 * PSI_PA,
            pressure_max_pa=sp.range_gauge_pa * 0.999,
            supply_low_pa=cfg.supply.pressure_low_gauge_pa,
            stale_ns=round(sc.stale_age_s * 1e9),
            stuck_cycles=max(2, math.ceil(sc.sample_stuck_time_s * per_s)),
            height_jump_m=sc.height_jump_m,
            gas_window_cycles=max(2, round(sc.gas_window_s * per_s)),
            gas_k_rel=sc.gas_relative_tolerance,
            gas_k_gross=sc.gas_gross_tolerance,
            gas_floor_m=sc.gas_floor_m,
            leak_warn_fraction=sc.leak_warn_fraction,
            valve_tolerance=sc.valve_tolerance,
            valve_time_ns=round(sc.valve_time_s * 1e9),
            valve_open_tolerance=sc.valve_open_tolerance,
            valve_open_time_ns=round(sc.valve_open_time_s * 1e9),
            feedback_time_ns=round(sc.feedback_time_s * 1e9),
            integrity_window_cycles=max(1, round(sc.integrity_window_s * per_s)),
            foreign_frames_max=sc.foreign_frames_max,
            alive_anomalies_max=sc.alive_anomalies_max,
            node_rx_errors_max=sc.node_rx_errors_max,
            weight_rate_warn_n_s=sc.weight_rate_warn_fraction * cfg.vehicle.max_drain_rate_n_s,
            weight_rate_implausible_n_s=sc.weight_rate_implausible_factor
            * cfg.vehicle.max_drain_rate_n_s,
            overrun_factor=sc.overrun_factor,
            overrun_window=max(10, round(per_s)),
            overrun_max=max(2, round(sc.overrun_fraction * round(per_s))),
            stall_ns=round(sc.stall_s * 1e9),
            force_balance_ns=round(sc.force_balance_time_s * 1e9),
            weight_change_ns=round(sc.weight_change_time_s * 1e9),
            feedforward_margin_m=sc.feedforward_margin_m,
            feedforward_lead_s=sc.feedforward_lead_s,
            damper_settle_ns=round(sc.damper_settle_s * 1e9),
            land_still_rate_m_s=sc.land_still_rate_m_s,
            interlock_timing_ns=tuple(
                (name, round(db * 1e9), round(cl * 1e9))
                for name, db, cl in (
                    (f.name, *sc.interlocks.timing_s(f.name))
                    for f in dataclasses.fields(sc.interlocks)
                )
            ),
        )

    def timing_ns(self, name: str) -> tuple[int, int]:
        """(debounce, clear) of interlock row ``name`` in ns (a KeyError names an unknown row)."""
        for n, debounce_ns, clear_ns in self.interlock_timing_ns:
            if n == name:
                return debounce_ns, clear_ns
        raise KeyError(name)

    # -- the stand's geometry (eq. 2) -------------------------------------------------------

    def dh_m(self, height_v: float) -> float:
        return (height_v - self.voltage_at_design_height_v) / self.gain_v_per_m

    def area_m2_at(self, dh_m: float) -> float:
        a = self.area_m2 - self.area_slope_m * dh_m
        return 1e-9 if a < 1e-9 else a  # max(a, 1e-9), without the builtin call

    def volume_m3_at(self, dh_m: float) -> float:
        v = self.volume_design_m3 + self.volume_slope_m2 * dh_m
        return 1e-9 if v < 1e-9 else v  # max(v, 1e-9)

    def pressure_for_weight_pa(self, weight_n: float, dh_m: float) -> float:
        """Static gauge pressure that carries ``weight_n`` at H + dh (eq. 2)."""
        return weight_n / self.area_m2_at(dh_m)

    def bleed_flow_kg_s(self, p_abs_pa: float) -> float:
        """Eq. (8) choked, subsonic below the critical ratio (the plant's law, so the observer
        sees the vented spring right); negative (inflow) below atmospheric."""
        k = self.bleed_kg_s_per_pa
        atm = self.atmospheric_pressure_abs_pa
        if p_abs_pa >= atm and atm / p_abs_pa <= ph.AIR_CRITICAL_PRESSURE_RATIO:
            return k * p_abs_pa * 1.0  # choked: orifice_psi is 1 (the drain's common case)
        return ph.orifice_mass_flow_kg_s(k, p_abs_pa, atm)

    def relief_flow_kg_s(self, p_gauge_pa: float) -> float:
        x = (p_gauge_pa - self.relief_setpoint_pa) / self.relief_full_open_pa
        x = 0.0 if x < 0.0 else x  # min(max(x, 0), 1)
        return self.relief_capacity_kg_s * (1.0 if x > 1.0 else x)
