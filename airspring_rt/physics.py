"""The paper's linear design physics (Dixon & Pearson 1966), as functions of the configuration.

Everything here is SI (N, m, Pa, kg, s). Weights are forces (N); flows are *mass* flows
(kg/s) except where a name says ``weight``. The paper works in "pounds mass" per second of
weight flow; its nozzle coefficient K_N is a weight-flow coefficient, w_N [lb/s] = K_N p [psi],
so the mass flow is K_N p / g (PAPER_NOTES 2) and R T / g is a length (≈345,000 in at 80 °F).

Gauge vs absolute (PAPER_NOTES 3): absolute p̄ in k_s = γ A_H p̄ / H, in w_N = K_N p and in
(A1); gauge p̄_g in k_l = l p̄_g, in m = A_H p̄_g / g and in (C2); W_v = A_H p̄_g at h = H.

Numbers the tests reproduce (paper inputs, config/langley.yaml):
f_n = 2.12 Hz at 8,000 lb and 1.66 Hz at 100,000 lb (eq. 9), τ_N ≈ 60 s, G_0 ≈ 427 at
41,500 lb, and the tested nozzle fails (A1) for a 670 lb/s drain down to 20 % of maximum.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from airspring_rt.config import StandConfig
from airspring_rt.errors import DesignError

Compensation = Literal["none", "valve", "pressure"]


@dataclass(frozen=True)
class OperatingPoint:
    """The linearised suspension about h = H at one vehicle weight (appendix B)."""

    weight_n: float
    pressure_gauge_pa: float  # p̄_g = W_v / A_H
    pressure_abs_pa: float  # p̄ = p̄_g + p_atm
    mass_kg: float  # m = W_v / g = A_H p̄_g / g
    k_s_n_m: float  # adiabatic stiffness γ A_H p̄ / H
    k_l_n_m: float  # area-change stiffness l p̄_g
    omega_n_rad_s: float  # eq. (9)
    f_n_hz: float
    tau_n_s: float  # √(m / (k_s + k_l)) = 1/ω_n
    tau_N_s: float  # V_H / (K_N γ R T) (weight-flow K_N: V_H g / (K_N γ R T) in SI)
    tau_s_s: float  # τ_N (1 + k_s / k_l)
    zeta_w: float  # λ_W / (2 τ_n (k_s + k_l))
    lambda_N_n_s_per_m: float  # bleed-nozzle damping at ω_n: k_s τ_n² / τ_N (PAPER_NOTES 6)
    zeta_N: float  # (λ_W + λ_N) / (2 τ_n (k_s + k_l))
    bleed_flow_kg_s: float  # steady flow through the nozzle, K_N p̄ / g
    critical_damping_n_s_per_m: float  # 2 √(m (k_s + k_l))

    @property
    def stiffness_n_m(self) -> float:
        """Sealed-spring stiffness k_s + k_l."""
        return self.k_s_n_m + self.k_l_n_m

    @property
    def tau_ratio(self) -> float:
        """τ_N / τ_n; the linear analysis needs ≥ 100 (B8)."""
        return self.tau_N_s / self.tau_n_s


def pressure_gauge_at_height_pa(cfg: StandConfig, weight_n: float, delta_h_m: float = 0.0) -> float:
    """Static gauge pressure carrying ``weight_n`` at h = H + Δh: W / (A_H − l Δh), eq. (2)."""
    area = cfg.spring.effective_area_m2 - cfg.spring.area_slope_m * delta_h_m
    if area <= 0:
        raise DesignError(f"effective area {area} m^2 is not positive at dh={delta_h_m} m")
    return weight_n / area


def tau_N_s(cfg: StandConfig) -> float:
    """Spring and bleed-nozzle time constant τ_N = V_H / (K_N γ R T) (symbols list).

    K_N is a weight-flow coefficient, so in SI τ_N = V_H g / (K_N γ R T). ≈60 s for the tested
    nozzle (TESTS) with R T / g ≈ 345,000 in (PAPER_NOTES 2).
    """
    s, a = cfg.spring, cfg.air
    return (
        s.volume_design_m3
        * a.gravity_m_s2
        / (cfg.bleed.nozzle_coefficient_m2_s * s.gamma * a.rt_m2_s2)
    )


def operating_point(cfg: StandConfig, weight_n: float) -> OperatingPoint:
    """k_s, k_l, m, ω_n (eq. 9), τ_n, τ_N, τ_s, ζ_W, λ_N, ζ_N at ``weight_n`` and h = H."""
    if weight_n <= 0:
        raise DesignError(f"vehicle weight must be positive, got {weight_n} N")
    s, a = cfg.spring, cfg.air
    p_g = weight_n / s.effective_area_m2
    p = p_g + a.atmospheric_pressure_abs_pa
    m = weight_n / a.gravity_m_s2
    k_s = s.gamma * s.effective_area_m2 * p / s.design_height_m
    k_l = s.area_slope_m * p_g
    k = k_s + k_l
    omega_n = math.sqrt(k / m)
    tau_n = 1.0 / omega_n
    t_N = tau_N_s(cfg)
    lam_N = k_s * tau_n**2 / t_N
    return OperatingPoint(
        weight_n=weight_n,
        pressure_gauge_pa=p_g,
        pressure_abs_pa=p,
        mass_kg=m,
        k_s_n_m=k_s,
        k_l_n_m=k_l,
        omega_n_rad_s=omega_n,
        f_n_hz=omega_n / (2 * math.pi),
        tau_n_s=tau_n,
        tau_N_s=t_N,
        tau_s_s=t_N * (1.0 + k_s / k_l) if k_l > 0 else math.inf,
        zeta_w=s.sidewall_damping_n_s_per_m / (2 * tau_n * k),
        lambda_N_n_s_per_m=lam_N,
        zeta_N=(s.sidewall_damping_n_s_per_m + lam_N) / (2 * tau_n * k),
        bleed_flow_kg_s=cfg.bleed.nozzle_coefficient_m2_s * p / a.gravity_m_s2,
        critical_damping_n_s_per_m=2 * math.sqrt(m * k),
    )


# ---------------------------------------------------------------------------------------------
# Tuning rules (main text, appendix B, appendix C)


@dataclass(frozen=True)
class Tuning:
    """The paper's controller settings, evaluated at a reference weight (appendix C: 50 %)."""

    reference_weight_n: float
    tau_a_s: float  # = τ_b = √2 τ_n
    tau_b_s: float
    G_0: float  # loop gain G_f G_p G_c A_H / (K_N k_l) = 0.224 τ_s / τ_a − 1
    G_i: float  # (G_0 + 1) / (10 √2 G_0)
    tau_i_s: float  # = τ_n
    # G_f G_p G_c: mass flow per metre of height error that gives G_0 at the reference
    # weight, i.e. G_0 K_N k_l / (A_H g) (the 1/g turns weight flow into mass flow).
    flow_gain_kg_s_per_m: float


def tuning(
    cfg: StandConfig, reference_weight_n: float | None = None, g0_scale: float = 1.0
) -> Tuning:
    """The paper's rules τ_a = τ_b = √2 τ_n, G_0 = 0.224 τ_s/τ_a − 1, G_i = (G_0+1)/(10√2 G_0),
    τ_i = τ_n (main text; B3, B4; appendix C), at ``reference_weight_n`` (default: the configured
    fraction of maximum weight, 50 %). ``g0_scale`` multiplies G_0 (figure 10 used ⅓,
    PAPER_NOTES 10); G_i is then computed from the scaled G_0.
    """
    w = cfg.vehicle.reference_weight_n if reference_weight_n is None else reference_weight_n
    op = operating_point(cfg, w)
    tau_a = math.sqrt(2.0) * op.tau_n_s
    g0 = (0.224 * op.tau_s_s / tau_a - 1.0) * g0_scale
    if g0 <= 0:
        raise DesignError(f"the tuning rule gives a non-positive loop gain G_0={g0:.3g}")
    g_i = (g0 + 1.0) / (10.0 * math.sqrt(2.0) * g0)
    flow_gain = (
        g0
        * cfg.bleed.nozzle_coefficient_m2_s
        * op.k_l_n_m
        / (cfg.spring.effective_area_m2 * cfg.air.gravity_m_s2)
    )
    return Tuning(
        reference_weight_n=w,
        tau_a_s=tau_a,
        tau_b_s=tau_a,
        G_0=g0,
        G_i=g_i,
        tau_i_s=op.tau_n_s,
        flow_gain_kg_s_per_m=flow_gain,
    )


def loop_gain(
    cfg: StandConfig, weight_n: float, tune: Tuning, compensation: Compensation = "none"
) -> float:
    """G_0 at ``weight_n`` for a fixed controller tuned at ``tune.reference_weight_n``.

    ``none``: constant valve gain; G_0 = G_f G_p G_c A_H / (K_N l p̄_g) ∝ 1/p̄_g (appendix C).
    ``valve``: an equal-percentage valve, G_c ∝ w_c = K_N p̄ in steady state: G_0 ∝ p̄/p̄_g (C1),
    which the paper finds varies ≈±10 % over 20–80 % of maximum weight (PAPER_NOTES 14).
    ``pressure``: gain scheduled on the measured pressure so that G_0 is constant.
    """
    ref = operating_point(cfg, tune.reference_weight_n)
    op = operating_point(cfg, weight_n)
    if compensation == "none":
        return tune.G_0 * ref.pressure_gauge_pa / op.pressure_gauge_pa
    if compensation == "valve":
        return (
            tune.G_0
            * (op.pressure_abs_pa / op.pressure_gauge_pa)
            / (ref.pressure_abs_pa / ref.pressure_gauge_pa)
        )
    return tune.G_0


# ---------------------------------------------------------------------------------------------
# Steady-state deflections (appendix B)


def deflection_sealed_m_per_n(op: OperatingPoint) -> float:
    """(B6): Δh/ΔW_v = −1/(k_s + k_l), spring sealed."""
    return -1.0 / (op.k_s_n_m + op.k_l_n_m)


def deflection_constant_flow_m_per_n(op: OperatingPoint) -> float:
    """(B9): Δh/ΔW_v = −1/k_l, spring with constant inflow and open bleed."""
    return -1.0 / op.k_l_n_m


def deflection_type0_m_per_n(op: OperatingPoint, g0: float) -> float:
    """(B11): Δh/ΔW_v = −1/(k_l (1 + G_0)), type 0 control."""
    return -1.0 / (op.k_l_n_m * (1.0 + g0))


def deflection_type1_m_per_n(op: OperatingPoint) -> float:
    """(B13): Δh/ΔW_v = 0, type 1 control (integral action)."""
    del op
    return 0.0


def drain_deflection_m(
    cfg: StandConfig, tune: Tuning, weight_rate_n_s: float, weight0_n: float, t_s: float
) -> float:
    """(C2): the quasi-steady deflection of type 1 with a gain-compensating valve during a drain
    at ``weight_rate_n_s`` (positive = weight reduction, PAPER_NOTES 12), t seconds after it
    started at ``weight0_n``: Δh = Ẇ τ_i p̄_g / (k_l G_0 G_i (p̄_g − Ẇ t / A_H)), with k_l, G_0
    at the reference weight and p̄_g at the start.
    """
    ref = operating_point(cfg, tune.reference_weight_n)
    p_g0 = weight0_n / cfg.spring.effective_area_m2
    p_now = p_g0 - weight_rate_n_s * t_s / cfg.spring.effective_area_m2
    return weight_rate_n_s * tune.tau_i_s * p_g0 / (ref.k_l_n_m * tune.G_0 * tune.G_i * p_now)


# ---------------------------------------------------------------------------------------------
# Bleed nozzle (appendix A)


def minimum_nozzle_coefficient_m2_s(
    cfg: StandConfig, weight_rate_n_s: float, weight_n: float
) -> float:
    """(A1): K_N = Ẇ_v V_H / (A_H γ R T p) — the smallest nozzle that, with the supply valve
    shut, still lets the spring pressure fall as fast as the weight does (so the controller can
    hold height). Absolute p at ``weight_n``. SI form with weight-flow K_N: Ẇ V_H g/(A_H γ R T p).
    """
    s, a = cfg.spring, cfg.air
    p = weight_n / s.effective_area_m2 + a.atmospheric_pressure_abs_pa
    return (
        weight_rate_n_s
        * s.volume_design_m3
        * a.gravity_m_s2
        / (s.effective_area_m2 * s.gamma * a.rt_m2_s2 * p)
    )


def minimum_nozzle_coefficient_adiabatic_m2_s(
    cfg: StandConfig, weight_rate_n_s: float, weight_n: float, weight_start_n: float
) -> float:
    """(A1) for a spring that follows eq. (4) adiabatically through a drain that started at
    ``weight_start_n``: the air left has expanded isentropically and cooled to
    T = T_0 (p/p_0)^((γ−1)/γ), so each pascal of pressure drop needs more mass out and the
    nozzle must be larger by T_0/T (≈1.39 from 80,000 to 20,000 lb on the Langley stand).
    The paper's (A1) takes T constant; the real spring lies between the two (heat exchange
    with the bellows over a 90 s drain).
    """
    s, a = cfg.spring, cfg.air
    p0 = weight_start_n / s.effective_area_m2 + a.atmospheric_pressure_abs_pa
    p = weight_n / s.effective_area_m2 + a.atmospheric_pressure_abs_pa
    t_ratio = (p / p0) ** ((s.gamma - 1.0) / s.gamma)
    return float(minimum_nozzle_coefficient_m2_s(cfg, weight_rate_n_s, weight_n) / t_ratio)


def max_followable_drain_rate_n_s(cfg: StandConfig, weight_n: float) -> float:
    """Inverse of (A1): the fastest drain the configured nozzle can follow at ``weight_n``."""
    s, a = cfg.spring, cfg.air
    p = weight_n / s.effective_area_m2 + a.atmospheric_pressure_abs_pa
    return (
        cfg.bleed.nozzle_coefficient_m2_s
        * s.effective_area_m2
        * s.gamma
        * a.rt_m2_s2
        * p
        / (s.volume_design_m3 * a.gravity_m_s2)
    )


def drain_flow_feedforward_kg_s(
    cfg: StandConfig, weight_rate_n_s: float, pressure_abs_pa: float, volume_m3: float | None = None
) -> float:
    """Extra net air mass flow that keeps h constant while the weight changes at
    ``weight_rate_n_s`` (negative = drain): from eq. (4) at constant V, ṗ = γ p ṁ/M = γ R T ṁ/V,
    and A_H ṗ_g = Ẇ_v, so ṁ = V Ẇ_v / (A_H γ R T). (The same balance gives (A1).)
    ``pressure_abs_pa`` is unused by the isothermal-gas form but kept for the caller's symmetry.
    """
    del pressure_abs_pa
    s, a = cfg.spring, cfg.air
    v = s.volume_design_m3 if volume_m3 is None else volume_m3
    return v * weight_rate_n_s / (s.effective_area_m2 * s.gamma * a.rt_m2_s2)


# ---------------------------------------------------------------------------------------------
# Control-system stiffness and damping (appendix B, figures 5 and 6)


@dataclass(frozen=True)
class ControlForce:
    """Stiffness and damping the controller adds at one frequency, paper sign convention:
    k in phase with +Δh (it *reduces* the spring's stiffness, PAPER_NOTES 8), λ positive =
    damping. ``*_exact`` come from the linear model of figure 11 without the paper's
    approximations; the printed formulas agree with them at ω = ω_n (PAPER_NOTES 9)."""

    omega_rad_s: float
    k0_n_m: float
    lambda0_n_s_per_m: float
    k1_n_m: float
    lambda1_n_s_per_m: float
    k0_exact_n_m: float
    lambda0_exact_n_s_per_m: float
    k1_exact_n_m: float
    lambda1_exact_n_s_per_m: float


def control_force(
    cfg: StandConfig, weight_n: float, tune: Tuning, omega_rad_s: float, g0: float | None = None
) -> ControlForce:
    """k_0, λ_0, k_1, λ_1 at ``omega_rad_s`` (appendix B, as printed) and their exact values.

    Linear model: the control flow Δw_c = (G_0 K_N k_l/A_H) e/((τ_a s+1)(τ_b s+1)) raises the
    pressure by Δw_c/(K_N (τ_N s + 1)), so the control force on the vehicle is
    F_c = −K(s) Δh with K_0(s) = G_0 k_l / ((τ_N s + 1)(τ_a s + 1)(τ_b s + 1)) and, for type 1,
    K_1 = K_0 (1 + C(s)), C = G_i (1 + 1/(τ_i s)) (PAPER_NOTES 7). Paper convention:
    the force −K Δh = −Re K Δh − (Im K/ω) Δḣ, so k = −Re K(jω) and λ = +Im K(jω)/ω.
    The printed formulas drop the 1 in (τ_N s + 1) and, for type 1, are exact only at ω_n.
    """
    op = operating_point(cfg, weight_n)
    G0 = loop_gain(cfg, weight_n, tune) if g0 is None else g0
    w = omega_rad_s
    k_l, tN, ta, ti, Gi = op.k_l_n_m, op.tau_N_s, tune.tau_a_s, tune.tau_i_s, tune.G_i
    phi2 = 2.0 * math.atan(ta * w)
    den = tN * w * ((ta * w) ** 2 + 1.0)
    k0 = k_l * G0 * math.sin(phi2) / den
    lam0 = -k_l * G0 * math.cos(phi2) / (w * den)
    theta = math.atan(ti * w)
    mag_i = (
        Gi * k_l * G0 * math.sqrt((ti * w) ** 2 + 1.0) / (ti * tN * w**2 * ((ta * w) ** 2 + 1.0))
    )
    k1 = k0 + mag_i * math.sin(phi2 + theta)
    lam1 = lam0 - mag_i * math.cos(phi2 + theta) / w
    s = complex(0.0, w)
    K0 = G0 * k_l / ((tN * s + 1.0) * (ta * s + 1.0) * (tune.tau_b_s * s + 1.0))
    K1 = K0 * (1.0 + Gi * (1.0 + 1.0 / (ti * s)))
    return ControlForce(
        omega_rad_s=w,
        k0_n_m=k0,
        lambda0_n_s_per_m=lam0,
        k1_n_m=k1,
        lambda1_n_s_per_m=lam1,
        k0_exact_n_m=-K0.real,
        lambda0_exact_n_s_per_m=K0.imag / w,
        k1_exact_n_m=-K1.real,
        lambda1_exact_n_s_per_m=K1.imag / w,
    )


# ---------------------------------------------------------------------------------------------
# Sensor scaling


def height_from_voltage_m(cfg: StandConfig, voltage_v: float) -> float:
    """Spring height h from the potentiometer voltage: h = H + (E − E_H)/G_f."""
    pot = cfg.sensors.potentiometer
    return (
        cfg.spring.design_height_m + (voltage_v - pot.voltage_at_design_height_v) / pot.gain_v_per_m
    )


def voltage_from_height_v(cfg: StandConfig, height_m: float) -> float:
    """Potentiometer voltage at height h (before clipping to the supply)."""
    pot = cfg.sensors.potentiometer
    return pot.voltage_at_design_height_v + pot.gain_v_per_m * (
        height_m - cfg.spring.design_height_m
    )


# ---------------------------------------------------------------------------------------------
# Orifice flow (eq. (8) and beyond): the bleed nozzle and a leak, shared by the plant model and
# the safety observer so the two agree on what a vented spring does.

#: Critical pressure ratio of air, (2/(γ+1))^(γ/(γ−1)) at γ = 1.4.
AIR_CRITICAL_PRESSURE_RATIO = 0.528
#: |1 − p_down/p_up| below which the orifice flow is linear in Δp (a laminar band).
LAMINAR_PRESSURE_RATIO_BAND = 1e-3


def orifice_psi(r: float, b: float = AIR_CRITICAL_PRESSURE_RATIO) -> float:
    """Flow function at pressure ratio r = p_down/p_up ≤ 1: 1 choked (r ≤ b), the subsonic
    ellipse √(1 − ((r − b)/(1 − b))²) above, linear in (1 − r) inside the laminar band."""
    if r <= b:
        return 1.0
    one_minus_r = 1.0 - r
    if one_minus_r < LAMINAR_PRESSURE_RATIO_BAND:
        if one_minus_r <= 0.0:
            return 0.0
        z = (1.0 - LAMINAR_PRESSURE_RATIO_BAND - b) / (1.0 - b)
        return math.sqrt(1.0 - z * z) * one_minus_r / LAMINAR_PRESSURE_RATIO_BAND
    z = (r - b) / (1.0 - b)
    return math.sqrt(1.0 - z * z)


def orifice_mass_flow_kg_s(
    k_kg_s_per_pa: float,
    pressure_abs_pa: float,
    atmospheric_abs_pa: float,
    b: float = AIR_CRITICAL_PRESSURE_RATIO,
) -> float:
    """Mass flow out of the spring through an orifice to atmosphere: k p ψ(p_atm/p) with
    k = K/g (K in K_N's weight-flow units), eq. (8) when choked; negative (inflow) below
    atmospheric."""
    p = pressure_abs_pa
    if p >= atmospheric_abs_pa:
        return k_kg_s_per_pa * p * orifice_psi(atmospheric_abs_pa / p, b)
    return -k_kg_s_per_pa * atmospheric_abs_pa * orifice_psi(p / atmospheric_abs_pa, b)
