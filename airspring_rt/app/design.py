"""``airspringctl design``: the operating-point table and the design checks.

Everything an engineer wants to see before 100,000 lb goes onto the stand, computed from the
configuration with the paper's formulas (:mod:`airspring_rt.physics`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from airspring_rt import physics as ph
from airspring_rt.app.units import convert
from airspring_rt.config import StandConfig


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


def operating_table(
    cfg: StandConfig, weights_n: list[float] | None = None
) -> list[dict[str, float]]:
    tune = ph.tuning(cfg)
    rows = []
    for w in weights_n or design_weights_n(cfg):
        op = ph.operating_point(cfg, w)
        t_here = ph.tuning(cfg, w)
        rows.append(
            {
                "weight_n": w,
                "pressure_gauge_pa": op.pressure_gauge_pa,
                "pressure_abs_pa": op.pressure_abs_pa,
                "mass_kg": op.mass_kg,
                "k_s_n_m": op.k_s_n_m,
                "k_l_n_m": op.k_l_n_m,
                "f_n_hz": op.f_n_hz,
                "tau_n_s": op.tau_n_s,
                "tau_N_s": op.tau_N_s,
                "tau_s_s": op.tau_s_s,
                "tau_ratio": op.tau_ratio,
                # G_0 and G_i from the rule evaluated at this weight (what the paper tabulates)
                "G_0": t_here.G_0,
                "G_i": t_here.G_i,
                # G_0 that the controller tuned at the reference weight actually has here
                "G_0_fixed_tuning": ph.loop_gain(cfg, w, tune, "none"),
                "G_0_equal_percentage_valve": ph.loop_gain(cfg, w, tune, "valve"),
                "bleed_flow_kg_s": op.bleed_flow_kg_s,
                "zeta_N": op.zeta_N,
                "deflection_sealed_m_per_n": ph.deflection_sealed_m_per_n(op),
                "deflection_type0_m_per_n": ph.deflection_type0_m_per_n(op, t_here.G_0),
            }
        )
    return rows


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
    return checks


def _in(m: float) -> float:
    return m / 0.0254


def _psi(pa: float) -> float:
    return convert(pa, "Pa", "psi")


def _lbs(kg_s: float) -> float:
    return convert(kg_s, "kg/s", "lb/s")


def _in2s(m2s: float) -> float:
    return convert(m2s, "m^2/s", "in^2/s")


def _lb(cfg: StandConfig) -> Any:
    def fmt(n: float) -> str:
        if cfg.display_units == "si":
            return f"{n:,.0f} N"
        return f"{convert(n, 'N', 'lbf'):,.0f} lb"

    return fmt


# Display columns: (key, header, si unit, us unit, format)
_COLUMNS = [
    ("weight_n", "weight", "N", "lbf", "{:>9,.0f}"),
    ("pressure_gauge_pa", "p_g", "Pa", "psi", "{:>8.2f}"),
    ("pressure_abs_pa", "p", "Pa", "psi", "{:>8.2f}"),
    ("k_s_n_m", "k_s", "N/m", "lbf/in", "{:>8.0f}"),
    ("k_l_n_m", "k_l", "N/m", "lbf/in", "{:>8.0f}"),
    ("f_n_hz", "f_n", "Hz", "Hz", "{:>6.3f}"),
    ("tau_n_s", "tau_n", "s", "ms", "{:>6.1f}"),
    ("tau_s_s", "tau_s", "s", "s", "{:>6.1f}"),
    ("G_0", "G_0", "", "", "{:>6.0f}"),
    ("G_i", "G_i", "", "", "{:>7.4f}"),
]


def render_text(cfg: StandConfig, rows: list[dict[str, float]], checks: list[Check]) -> str:
    us = cfg.display_units == "us"
    lines = [f"Design of stand '{cfg.stand_id}' ({cfg.source})", ""]
    head, units = [], []
    for _, name, si, usu, fmt in _COLUMNS:
        width = len(fmt.format(0.0))
        unit = (usu if us else si) or "-"
        if name == "tau_n" and not us:
            unit = "ms"
        head.append(name.rjust(width))
        units.append(f"[{unit.replace('psi', 'psig' if name == 'p_g' else 'psia')}]".rjust(width))
    lines.append("  ".join(head))
    lines.append("  ".join(units))
    for row in rows:
        cells = []
        for key, name, si, usu, fmt in _COLUMNS:
            val = row[key]
            if name == "tau_n":
                val = val * 1e3
            elif us and usu and usu != si:
                val = convert(val, si, usu)
            cells.append(fmt.format(val))
        lines.append("  ".join(cells))
    tune = ph.tuning(cfg)
    lines += [
        "",
        f"Tuning at the reference weight ({_lb(cfg)(tune.reference_weight_n)}): "
        f"tau_a = tau_b = {tune.tau_a_s * 1e3:.1f} ms, G_0 = {tune.G_0:.1f}, G_i = {tune.G_i:.4f}, "
        f"tau_i = {tune.tau_i_s * 1e3:.1f} ms, tau_N = {ph.tau_N_s(cfg):.1f} s",
        "",
        "Checks:",
    ]
    for c in checks:
        tag = "PASS" if c.ok else ("FAIL" if c.blocking else "FAIL (advisory)")
        lines.append(f"  {tag:<15} {c.name:<32} {c.detail}")
    return "\n".join(lines)


def design_json(
    rows: list[dict[str, float]], checks: list[Check], cfg: StandConfig
) -> dict[str, Any]:
    tune = ph.tuning(cfg)
    return {
        "stand_id": cfg.stand_id,
        "config": cfg.source,
        "tuning": {
            "reference_weight_n": tune.reference_weight_n,
            "tau_a_s": tune.tau_a_s,
            "tau_b_s": tune.tau_b_s,
            "G_0": tune.G_0,
            "G_i": tune.G_i,
            "tau_i_s": tune.tau_i_s,
            "tau_N_s": ph.tau_N_s(cfg),
        },
        "operating_points": [
            {k: (None if not math.isfinite(v) else v) for k, v in r.items()} for r in rows
        ],
        "checks": [
            {"name": c.name, "ok": c.ok, "blocking": c.blocking, "detail": c.detail} for c in checks
        ],
    }
