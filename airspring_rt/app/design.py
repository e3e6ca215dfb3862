"""``airspringctl design``: the operating-point table and the design checks.

Everything an engineer wants to see before 100,000 lb goes onto the stand, computed from the
configuration with the paper's formulas (:mod:`airspring_rt.physics`).
"""

from __future__ import annotations

import math
from typing import Any

from airspring_rt import physics as ph
from airspring_rt.app.units import convert
from airspring_rt.config import StandConfig
from airspring_rt.safety.design import Check, _lb, design_checks, design_weights_n

__all__ = ["Check", "design_checks", "design_json", "operating_table", "render_text"]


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
