"""The design checks: what must hold before a vehicle goes onto the stand, computed from the
configuration with the paper's formulas (:mod:`airspring_rt.physics`).

One table for everyone: ``airspringctl design`` prints it and the cycle refuses arming on the
failing *blocking* checks (:func:`design_blockers`), so the CLI and the daemon can never answer
differently. Advisory checks (performance, not safety: the natural-frequency and tau-ratio
requirements, the bleed nozzle's drain capacity — ``bleed_capacity`` guards a drain at run
time) are reported but do not block.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from airspring_rt import physics as ph
from airspring_rt.config import IN_M, LB_KG, LB_N, PSI_PA, StandConfig


@dataclass(frozen=True)
class Check:
    name: str
    ok: bool
    detail: str
    blocking: bool = True  # advisory checks are reported but need not stop constant-weight work


def design_weights_n(cfg: StandConfig, n: int = 7) -> list[float]:
    """The table's weights: the range ends, the reference weight and even steps between."""
    lo, hi = cfg.vehicle.weight_min_n, cfg.vehicle.weight_max_n
    pts = {lo + (hi - lo) * i / (n - 1) for i in range(n)}
    pts.add(cfg.vehicle.reference_weight_n)
    return sorted(pts)


def design_checks(cfg: StandConfig) -> list[Check]:
    v, lim, req = cfg.vehicle, cfg.limits, cfg.requirements
    checks: list[Check] = []
    op_min = ph.operating_point(cfg, v.weight_min_n)
    op_max = ph.operating_point(cfg, v.weight_max_n)
    lb = _lb(cfg)

    checks.append(
        Check(
            "natural_frequency_min_weight",
            op_min.f_n_hz < req.natural_frequency_max_at_min_weight_hz,
            f"f_n = {op_min.f_n_hz:.3f} Hz at {lb(v.weight_min_n)} (eq. 9); "
            f"required below {req.natural_frequency_max_at_min_weight_hz:g} Hz",
        )
    )
    checks.append(
        Check(
            "natural_frequency_max_weight",
            op_max.f_n_hz < req.natural_frequency_max_at_max_weight_hz,
            f"f_n = {op_max.f_n_hz:.3f} Hz at {lb(v.weight_max_n)} (eq. 9); "
            f"required below {req.natural_frequency_max_at_max_weight_hz:g} Hz",
        )
    )
    worst = min(
        (ph.operating_point(cfg, w) for w in design_weights_n(cfg, 25)), key=lambda o: o.tau_ratio
    )
    checks.append(
        Check(
            "tau_ratio",
            worst.tau_ratio >= req.tau_ratio_min,
            f"min tau_N/tau_n = {worst.tau_ratio:.0f} at {lb(worst.weight_n)} "
            f"(tau_N {worst.tau_N_s:.1f} s, tau_n {worst.tau_n_s * 1e3:.1f} ms); "
            f"the linear analysis needs >= {req.tau_ratio_min:g} (B8)",
        )
    )
    w_drain_lo = v.drain_weight_min_fraction * v.weight_max_n
    kn_min = ph.minimum_nozzle_coefficient_m2_s(cfg, v.max_drain_rate_n_s, w_drain_lo)
    kn = cfg.bleed.nozzle_coefficient_m2_s
    follow = ph.max_followable_drain_rate_n_s(cfg, w_drain_lo)
    checks.append(
        Check(
            "bleed_nozzle_capacity",
            kn >= kn_min,
            f"K_N = {_in2s(kn):.3g} in^2/s; (A1) needs >= {_in2s(kn_min):.3g} in^2/s for "
            f"{lb(v.max_drain_rate_n_s)}/s at {lb(w_drain_lo)} "
            f"({100 * v.drain_weight_min_fraction:.0f} % of max); this nozzle follows at most "
            f"{lb(follow)}/s there",
            blocking=False,
        )
    )
    w_drain_hi = v.drain_weight_max_fraction * v.weight_max_n
    kn_adiabatic = ph.minimum_nozzle_coefficient_adiabatic_m2_s(
        cfg, v.max_drain_rate_n_s, w_drain_lo, w_drain_hi
    )
    checks.append(
        Check(
            "bleed_nozzle_capacity_adiabatic",
            kn >= kn_adiabatic,
            f"a drain from {lb(w_drain_hi)} cools the air (eq. 4, isentropic): (A1) then needs "
            f">= {_in2s(kn_adiabatic):.3g} in^2/s at {lb(w_drain_lo)}",
            blocking=False,
        )
    )
    stop = lim.stop_travel_m
    p_upper = ph.pressure_gauge_at_height_pa(cfg, v.weight_max_n, stop)
    relief = lim.relief.setpoint_gauge_pa
    margin = 1.0 - p_upper / relief
    checks.append(
        Check(
            "pressure_margin",
            margin >= lim.pressure_margin_fraction and relief < lim.pressure_rating_gauge_pa,
            f"max weight on the upper stop needs {_psi(p_upper):.1f} psig; relief cracks at "
            f"{_psi(relief):.1f} psig ({100 * margin:.1f} % margin, need "
            f">= {100 * lim.pressure_margin_fraction:.0f} %); rating "
            f"{_psi(lim.pressure_rating_gauge_pa):.0f} psig",
        )
    )
    p_sup = cfg.supply.pressure_gauge_pa
    p_low = cfg.supply.pressure_low_gauge_pa
    checks.append(
        Check(
            "supply_pressure",
            p_low > p_upper,
            f"supply {_psi(p_sup):.0f} psig (low alarm {_psi(p_low):.0f} psig) must exceed the "
            f"{_psi(p_upper):.1f} psig that max weight needs on the upper stop",
        )
    )
    bleed_max = op_max.bleed_flow_kg_s
    cap = cfg.supply.valve.flow_capacity_kg_s
    checks.append(
        Check(
            "valve_capacity",
            cap >= 2.0 * bleed_max,
            f"valve {_lbs(cap):.3f} lb/s full open vs bleed {_lbs(bleed_max):.4f} lb/s at max "
            f"weight (need >= 2x to lift and to follow upsets)",
        )
    )
    checks.append(
        Check(
            "exciter_inside_stops",
            lim.exciter_travel_m < lim.stop_travel_m,
            f"exciter travel +/-{_in(lim.exciter_travel_m):.3f} in inside stops "
            f"+/-{_in(stop):.3f} in",
        )
    )
    pot = cfg.sensors.potentiometer
    v_lo = ph.voltage_from_height_v(cfg, cfg.spring.design_height_m - stop)
    v_hi = ph.voltage_from_height_v(cfg, cfg.spring.design_height_m + stop)
    lsb_m = pot.adc_full_scale_v / 2**pot.adc_bits / pot.gain_v_per_m
    checks.append(
        Check(
            "height_sensor_span",
            v_lo > 0.0 and v_hi < min(pot.adc_full_scale_v, pot.supply_v),
            f"stops map to {v_lo:.1f} .. {v_hi:.1f} V inside the ADC's 0 .. "
            f"{pot.adc_full_scale_v:g} V and the {pot.supply_v:g} V supply (open wire/rail "
            f"readings stay distinguishable)",
        )
    )
    checks.append(
        Check(
            "height_sensor_resolution",
            lsb_m <= 0.01 * lim.exciter_travel_m,
            f"1 LSB = {_in(lsb_m) * 1e3:.3f} mil; need <= 1 % of the exciter travel "
            f"({_in(lim.exciter_travel_m) * 10:.2f} mil)",
        )
    )
    rng = cfg.sensors.spring_pressure.range_gauge_pa
    checks.append(
        Check(
            "pressure_sensor_range",
            rng > lim.relief.setpoint_gauge_pa,
            f"spring transducer {_psi(rng):.0f} psig covers the relief set-point "
            f"{_psi(relief):.0f} psig",
        )
    )
    tau_n_min = min(op_min.tau_n_s, op_max.tau_n_s)
    period = 1.0 / cfg.control.loop_rate_hz
    checks.append(
        Check(
            "loop_rate",
            period <= tau_n_min / 10.0,
            f"period {period * 1e3:.2f} ms vs tau_n {tau_n_min * 1e3:.1f} ms (need <= tau_n/10; "
            f"{cfg.control.loop_rate_hz / op_min.f_n_hz:.0f} samples per spring period)",
        )
    )
    w_person = lim.personnel_pressure_gauge_pa * cfg.spring.effective_area_m2
    checks.append(
        Check(
            "personnel_zone",
            True,
            f"spring above {_psi(lim.personnel_pressure_gauge_pa):.0f} psig for vehicles over "
            f"{lb(w_person)}: the zone must be clear to arm with any heavier vehicle",
            blocking=False,
        )
    )
    tune = ph.tuning(cfg)
    g_lo = ph.loop_gain(cfg, w_drain_lo, tune, "none")
    g_hi = ph.loop_gain(cfg, v.drain_weight_max_fraction * v.weight_max_n, tune, "none")
    checks.append(
        Check(
            "loop_gain_spread",
            True,
            f"fixed tuning: G_0 {g_lo:.0f} .. {g_hi:.0f} over the drain range (nominal "
            f"{tune.G_0:.0f}); with an equal-percentage valve "
            f"{ph.loop_gain(cfg, w_drain_lo, tune, 'valve'):.0f} .. "
            f"{ph.loop_gain(cfg, v.drain_weight_max_fraction * v.weight_max_n, tune, 'valve'):.0f}"
            f" (C1)",
            blocking=False,
        )
    )
    # a stuck reading is told from a live one by its noise: a reading that never repeats for
    # stuck_cycles is alive. With less noise than half an ADC count the readings repeat
    # honestly, so the stuck-reading rule is off and a frozen sensor is caught only by the
    # slower rules (the gas balance, a lift that does not move).
    sens = cfg.sensors
    pot, sp = sens.potentiometer, sens.spring_pressure
    for name, noise, lsb, unit, scale in (
        ("height", pot.noise_rms_v, pot.adc_full_scale_v / (1 << pot.adc_bits), "V", 1.0),
        ("spring pressure", sp.noise_rms_pa, sp.range_gauge_pa / (1 << sp.adc_bits), "psi",
         1.0 / PSI_PA),
    ):  # fmt: skip
        live = noise >= 0.5 * lsb
        checks.append(
            Check(
                f"{name.replace(' ', '_')}_stuck_detection",
                live,
                f"{name} noise {noise * scale:.3g} {unit} rms "
                + (">=" if live else "<")
                + f" half an ADC count ({0.5 * lsb * scale:.3g} {unit}): the stuck-reading rule "
                + ("is on" if live else "is OFF; a frozen sensor is found only by the slower "
                   "gas-balance and lift rules — measure the noise (commissioning) and set it"),
                blocking=False,
            )
        )  # fmt: skip
    return checks


def design_blockers(cfg: StandConfig) -> tuple[str, ...]:
    """The failing blocking checks, as pre-arm failure texts."""
    return tuple(
        f"design {c.name}: {c.detail}" for c in design_checks(cfg) if c.blocking and not c.ok
    )


def _in(m: float) -> float:
    return m / IN_M


def _psi(pa: float) -> float:
    return pa / PSI_PA


def _lbs(kg_s: float) -> float:
    return kg_s / LB_KG


def _in2s(m2s: float) -> float:
    return m2s / IN_M**2


def _lb(cfg: StandConfig) -> Callable[[float], str]:
    def fmt(n: float) -> str:
        if cfg.display_units == "si":
            return f"{n:,.0f} N"
        return f"{n / LB_N:,.0f} lb"

    return fmt
