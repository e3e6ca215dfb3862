"""The paper's type 0 and type 1 height controllers (figure 4, figure 11), digitally.

Signal flow, in the paper's voltages (G_f volts per metre of height)::

    type 0:  u = E_0 − G_f h                          (error detector)
    type 1:  E_0 = G_i (e_1 + (1/τ_i) ∫ e_1 dt),      e_1 = E_1 − G_f h   (PI stage, note 7)
    both:    Δw = K_w · s_c · u / ((τ_a s + 1)(τ_b s + 1))   (G_p G_c and the two-lag filter)
             w_cmd = w_bias + Δw + w_ff,   clamped to 0 .. w_max(p_spring, p_supply)

``K_w = G_p G_c / g`` is the mass-flow gain per volt that gives the loop gain G_0 at the
reference weight: G_0 = G_f G_p G_c A_H / (K_N k_l). ``s_c`` is the gain compensation over
the weight range: 1 (``none``), p̄/p̄_ref (``valve``: an equal-percentage valve's G_c ∝ w_c =
K_N p̄, appendix C) or p̄_g/p̄_g,ref (``pressure``: G_0 held constant, relation C1), from the
measured spring pressure through a low-pass filter slower than the bounce.

``w_bias`` is the steady inflow that the paper's operator set with E_0: the bleed flow
K_N p/g at the moment control starts (arming, or a return from ``sealed``). It is frozen
while controlling, so type 0 shows the paper's steady deflection (B11) after a weight change
and type 1's integrator supplies the rest (B13).

What the analog system did by hardware, done digitally (see the tests for each):

* Exact discretisation: the two lags are advanced with the zero-order-hold matrix exponential
  of their state-space model, the PI integral integrates the held error exactly. The
  constants are computed at configure time for the nominal period and for whole multiples
  of it (skipped cycles), so the hot path only multiplies.
* Anti-windup: the integrator stops when the flow command is clamped and the error pushes
  further into the clamp (conditional integration); it is also bounded.
* Bumpless start: at entry the active set-point is the centre of the vehicle's motion (the
  measured height when it is still; a bounce's centre when it bounces) and it ramps to the
  target at ``start_slew``; the filter states are those of a loop at rest there. Arming at
  height does not kick the vehicle; on the stops the lift-off programme runs first.
* Lift-off from the stops with a fill whose speed is bounded for every weight, and a bounce
  damper the safety reactions and the landing engage (beyond the paper).
* Bumpless type 0 ↔ type 1: the integrator (to type 1) or the bias and filter states (to
  type 0) are set so that the flow command is continuous.
* Set-point slew limit (off for step tests). A slewed set-point moves as a ramp whose speed
  rises to the slew and brakes to the target at slew/T_n (T_n = 2π/ω_n at the reference
  weight): a constant acceleration that lasts one bounce period leaves the spring mode at
  rest at both ends of the ramp (its forcing spectrum has a zero at ω_n), so a ramp, whose
  own air is fed forward (next item), does not ring the vehicle when it starts and stops.
* Ramp feed-forward (beyond the paper): at constant pressure the height moves at
  ḣ = R T ṁ_net / (p A_W) (eqs. (4), (5): the volume grows with the mass, p V = m R T,
  V = V_H + A_W Δh), so a set-point ramping at ṡ needs the net inflow ṁ = ṡ p A_W / (R T) on
  top of the bleed. It is added from the *programme* (the set-point's motion, the slow
  filtered pressure), not from measurements, so the loop gain, stiffness and damping at
  ω_n are those of the paper's loop; the loop only corrects what the programme did not
  foresee. Without it the loop holds the vehicle back until its error supplies that flow
  (type 0 lags the ramp; type 1 winds its integrator up and then overshoots).
* Weight-rate feed-forward (beyond the paper): while the weight changes at a known rate
  Ẇ (scenario ``weight_ramp`` or an operator command), the spring must lose air at
  ṁ = V Ẇ/(A_H γ R T) (eq. 4 at constant volume; the same balance as A1) and the bleed flow
  falls with the pressure, K_N Δp/g with Δp = ∫Ẇ dt/A_H. Both are added to the flow command
  from the *programme*, not from measurements, so the loop's stiffness and damping at ω_n are
  unchanged (the controller does not see more of the bounce than before).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

from airspring_rt import physics as ph
from airspring_rt.config import StandConfig
from airspring_rt.errors import DesignError
from airspring_rt.fastinit import fast_frozen_init

ControlMode = Literal["type0", "type1"]

LIFT_NONE = 0
LIFT_FILL = 1  # constant volume, fast, up to lift_fill_fraction of the pressure W needs
LIFT_FLOAT = 2  # no faster than would raise a floating vehicle at lift_rise_speed
#: Lift-off: the height reading this far above its lowest while the fast fill runs means the
#: vehicle floats (0.01 in: 50 times the Langley pot's 2 mV rms noise at 10 V/in, a fifth of
#: the 0.05 in on-stop band); the fill then gives way to the float phase at once.
LIFT_MOTION_M = 0.01 * 0.0254

#: An announced drain is not fed forward while the set-point is within this of the on-stop
#: band's top (0.15 in above the stop): see :func:`step`.
STOP_CLEARANCE_M = 0.1 * 0.0254

_MAX_CACHED_PERIODS = 64


def _expm3(a: list[list[float]]) -> list[list[float]]:
    """Matrix exponential of a 3×3 matrix (scaling and squaring, 20-term Taylor): exact to
    rounding for the well-conditioned filter matrices here (|a|·dt ≪ 1 after scaling)."""
    norm = max(sum(abs(x) for x in row) for row in a)
    squarings = max(0, math.ceil(math.log2(norm)) + 1) if norm > 0.5 else 0
    scale = 2.0**-squarings
    m = [[x * scale for x in row] for row in a]
    result = [[1.0 if i == j else 0.0 for j in range(3)] for i in range(3)]
    term = [row[:] for row in result]
    for k in range(1, 21):
        term = [
            [sum(term[i][n] * m[n][j] for n in range(3)) / k for j in range(3)] for i in range(3)
        ]
        result = [[result[i][j] + term[i][j] for j in range(3)] for i in range(3)]
    for _ in range(squarings):
        result = [
            [sum(result[i][n] * result[n][j] for n in range(3)) for j in range(3)] for i in range(3)
        ]
    return result


@dataclass(frozen=True, slots=True)
class LagDiscretisation:
    """x[k+1] = Φ x[k] + Γ u[k] for the two lags in series (zero-order hold on u)."""

    phi11: float
    phi21: float
    phi22: float
    gam1: float
    gam2: float

    @classmethod
    def exact(cls, tau_a_s: float, tau_b_s: float, dt_s: float) -> LagDiscretisation:
        a = [
            [-dt_s / tau_a_s, 0.0, dt_s / tau_a_s],
            [dt_s / tau_b_s, -dt_s / tau_b_s, 0.0],
            [0.0, 0.0, 0.0],
        ]
        e = _expm3(a)
        return cls(phi11=e[0][0], phi21=e[1][0], phi22=e[1][1], gam1=e[0][2], gam2=e[1][2])


@dataclass(frozen=True)
class ControllerParams:
    """Everything the controller needs, computed once at configure time."""

    period_s: float
    gain_v_per_m: float  # G_f
    voltage_at_design_height_v: float
    flow_gain_kg_s_per_v: float  # K_w = G_p G_c / g
    G_0: float
    tau_a_s: float
    tau_b_s: float
    G_i: float
    tau_i_s: float
    compensation: Literal["none", "valve", "pressure"]
    compensation_alpha_per_s: float  # 1/τ of the scheduling filter
    reference_pressure_gauge_pa: float
    reference_pressure_abs_pa: float
    atmospheric_pressure_abs_pa: float
    bleed_coefficient_kg_s_per_pa: float  # K_N / g: bleed mass flow per Pa absolute
    feedforward: bool
    ff_mass_per_weight_kg_per_n: float  # V_H / (A_H γ R T): air mass to lose per N of weight
    area_m2: float
    isentropic_exponent: float  # (γ-1)/γ
    setpoint_slew_v_s: float  # 0: off
    start_slew_v_s: float
    integrator_limit_v: float
    on_stop_below_v: float  # measured height below this: the vehicle rests on the lower stop
    stop_clear_v: float  # set-point clear of the lower stop: a drain is fed forward above
    lift_rise_v_s: float  # lift_rise_speed in volts per second
    ramp_accel_per_s: float  # a ramp reaches its slew in one bounce period: 1/T_n
    # lift-off (see step()): geometry and gas of eqs. (2), (4), (5)
    lift_rise_speed_m_s: float
    lift_fill_fraction: float
    lift_fill_tau_s: float  # the fast fill approaches its pressure with this time constant
    lift_motion_v: float  # the reading this far above its rest on the stop: the vehicle floats
    weight_min_n: float
    area_at_lower_stop_m2: float  # A_H + l · stop travel
    volume_at_lower_stop_m3: float
    volume_slope_m2: float  # A_W
    gamma: float
    gas_constant: float
    rt_cfg_m2_s2: float
    gravity_m_s2: float
    # the bounce damper (reactions and landing)
    damper_zeta: float
    omega_ref_rad_s: float
    lags: tuple[LagDiscretisation, ...]  # index k-1: k whole periods

    def lag_for(self, dt_s: float) -> LagDiscretisation:
        if dt_s == self.period_s and self.lags:  # the usual case: k = 1 below
            return self.lags[0]
        k = round(dt_s / self.period_s)
        if 1 <= k <= len(self.lags) and abs(k * self.period_s - dt_s) <= 1e-3 * self.period_s:
            return self.lags[k - 1]
        return LagDiscretisation.exact(self.tau_a_s, self.tau_b_s, dt_s)

    @classmethod
    def from_config(cls, cfg: StandConfig) -> ControllerParams:
        c = cfg.control
        ref_w = cfg.vehicle.reference_weight_n
        ref = ph.operating_point(cfg, ref_w)
        if c.gains == "auto":
            t = ph.tuning(cfg, ref_w, g0_scale=c.g0_scale)
            g0, ta, tb, gi, ti = t.G_0, t.tau_a_s, t.tau_b_s, t.G_i, t.tau_i_s
        else:
            eg = c.explicit_gains
            if eg is None:
                raise DesignError("control.gains is explicit but control.explicit_gains is absent")
            g0, ta, tb, gi, ti = eg.G_0, eg.tau_a_s, eg.tau_b_s, eg.G_i, eg.tau_i_s
        g = cfg.air.gravity_m_s2
        kn = cfg.bleed.nozzle_coefficient_m2_s
        gf = cfg.sensors.potentiometer.gain_v_per_m
        flow_gain_per_m = g0 * kn * ref.k_l_n_m / (cfg.spring.effective_area_m2 * g)
        period = 1.0 / c.loop_rate_hz
        s = cfg.spring
        return cls(
            period_s=period,
            gain_v_per_m=gf,
            voltage_at_design_height_v=cfg.sensors.potentiometer.voltage_at_design_height_v,
            flow_gain_kg_s_per_v=flow_gain_per_m / gf,
            G_0=g0,
            tau_a_s=ta,
            tau_b_s=tb,
            G_i=gi,
            tau_i_s=ti,
            compensation=c.gain_compensation,
            compensation_alpha_per_s=1.0 / c.compensation_filter_s,
            reference_pressure_gauge_pa=ref.pressure_gauge_pa,
            reference_pressure_abs_pa=ref.pressure_abs_pa,
            atmospheric_pressure_abs_pa=cfg.air.atmospheric_pressure_abs_pa,
            bleed_coefficient_kg_s_per_pa=kn / g,
            feedforward=c.feedforward,
            ff_mass_per_weight_kg_per_n=s.volume_design_m3
            / (s.effective_area_m2 * s.gamma * cfg.air.rt_m2_s2),
            area_m2=s.effective_area_m2,
            isentropic_exponent=(s.gamma - 1.0) / s.gamma,
            setpoint_slew_v_s=c.setpoint_slew_m_s * gf,
            start_slew_v_s=c.start_slew_m_s * gf,
            integrator_limit_v=c.integrator_limit_v,
            on_stop_below_v=cfg.sensors.potentiometer.voltage_at_design_height_v
            - gf * (cfg.limits.stop_travel_m - 0.05 * 0.0254),
            stop_clear_v=cfg.sensors.potentiometer.voltage_at_design_height_v
            - gf * (cfg.limits.stop_travel_m - 0.05 * 0.0254 - STOP_CLEARANCE_M),
            lift_rise_speed_m_s=c.lift_rise_speed_m_s,
            lift_rise_v_s=c.lift_rise_speed_m_s * gf,
            ramp_accel_per_s=ref.omega_n_rad_s / (2.0 * math.pi),
            lift_fill_fraction=c.lift_fill_fraction,
            lift_fill_tau_s=1.0,
            lift_motion_v=max(gf * LIFT_MOTION_M, 10.0 * cfg.sensors.potentiometer.noise_rms_v),
            weight_min_n=cfg.vehicle.weight_min_n,
            area_at_lower_stop_m2=s.effective_area_m2 + s.area_slope_m * cfg.limits.stop_travel_m,
            volume_at_lower_stop_m3=s.volume_design_m3
            - s.volume_slope_m2 * cfg.limits.stop_travel_m,
            volume_slope_m2=s.volume_slope_m2,
            gamma=s.gamma,
            gas_constant=cfg.air.gas_constant_j_per_kg_k,
            rt_cfg_m2_s2=cfg.air.rt_m2_s2,
            gravity_m_s2=g,
            damper_zeta=c.damper_damping_ratio,
            omega_ref_rad_s=ref.omega_n_rad_s,
            lags=tuple(
                LagDiscretisation.exact(ta, tb, k * period)
                for k in range(1, _MAX_CACHED_PERIODS + 1)
            ),
        )


@fast_frozen_init
@dataclass(frozen=True, slots=True)
class ControllerState:
    mode: ControlMode
    setpoint_v: float  # the active (slewed) set-point, E_0 (type 0) or E_1 (type 1)
    target_v: float  # where the operator wants it
    slew_v_s: float  # the slew in force for the current move (0: jump)
    lag1: float  # first lag output (V)
    lag2: float  # second lag output (V)
    integral_vs: float  # ∫ e_1 dt (V·s), type 1
    bias_kg_s: float  # w_bias
    schedule_pressure_pa: float  # filtered gauge pressure for gain compensation
    ff_pressure_offset_pa: float  # ∫Ẇ dt / A_H since control started (feed-forward)
    entry_pressure_abs_pa: float  # where control started: reference of the gas-temperature estimate
    lift_phase: int = LIFT_NONE  # LIFT_FILL / LIFT_FLOAT while lifting off the lower stop
    lift_weight_n: float = 0.0  # the weight the lift fills for (known, or the lightest)
    lift_rest_v: float = math.inf  # the resting height reading while lifting (the stop)
    setpoint_rate_v_s: float = 0.0  # the ramp's speed (V/s): accelerates and brakes (step())

    @property
    def lifting(self) -> bool:
        return self.lift_phase != LIFT_NONE


@fast_frozen_init
@dataclass(frozen=True, slots=True)
class ControlInput:
    height_v: float  # potentiometer voltage G_f h (+ offset)
    spring_pressure_gauge_pa: float
    flow_limit_kg_s: float  # what the valve can pass now, full open
    weight_rate_n_s: float  # known programme weight rate (negative: drain); 0 if none
    center_v: float = math.nan  # centre of the bounce (NaN: use height_v)
    gas_temperature_k: float = math.nan  # the observer's T (NaN: the configured one)
    damping: bool = False  # engage the bounce damper
    oscillation_v: float = 0.0  # the bounce alone, G_f (h − centre), drift removed


@fast_frozen_init
@dataclass(frozen=True, slots=True)
class ControlOutput:
    flow_command_kg_s: float  # clamped to 0 .. flow_limit
    flow_unclamped_kg_s: float
    error_v: float  # u, the type 0 error detector output
    e1_v: float  # type 1 error (E_1 − G_f h); equals −(height error) in volts
    e0_command_v: float  # E_0 fed to the type 0 loop
    gain_scale: float
    feedforward_kg_s: float
    saturated: bool


def volts_for_height(p: ControllerParams, height_m: float, design_height_m: float) -> float:
    return p.voltage_at_design_height_v + p.gain_v_per_m * (height_m - design_height_m)


def enter(
    p: ControllerParams,
    mode: ControlMode,
    meas: ControlInput,
    target_v: float,
    lift_weight_n: float = math.nan,
) -> ControllerState:
    """Start controlling bumplessly: the active set-point is the *centre* of the vehicle's
    motion (the measured height when nothing moves), the loop is at equilibrium there and the
    set-point ramps to ``target_v`` at start_slew. Entering at the top of a bounce therefore
    aims at the bounce's centre, not at its top, and never adds to the excursion.

    On the lower stop with a target above it, the lift-off programme runs first
    (:func:`step`); ``lift_weight_n`` is the weight it fills for (NaN: unknown, the lightest
    configured vehicle: the slow phase then finds the float point)."""
    v = meas.height_v
    c = meas.center_v if math.isfinite(meas.center_v) else v
    bias = p.bleed_coefficient_kg_s_per_pa * (
        meas.spring_pressure_gauge_pa + p.atmospheric_pressure_abs_pa
    )
    # type 1: E_0 = G_i (e_1 + I/τ_i) equals the set-point c with e_1 = c − v
    integral = p.tau_i_s * (c / p.G_i - (c - v)) if mode == "type1" else 0.0
    lifting = v < p.on_stop_below_v and target_v > v
    w_lift = lift_weight_n if math.isfinite(lift_weight_n) else p.weight_min_n
    return ControllerState(
        mode=mode,
        setpoint_v=c,
        target_v=target_v,
        slew_v_s=p.start_slew_v_s,
        lag1=0.0,
        lag2=0.0,
        integral_vs=_clamp_integral(p, integral),
        bias_kg_s=bias,
        schedule_pressure_pa=max(meas.spring_pressure_gauge_pa, 0.0),
        ff_pressure_offset_pa=0.0,
        entry_pressure_abs_pa=max(meas.spring_pressure_gauge_pa, 0.0)
        + p.atmospheric_pressure_abs_pa,
        lift_phase=LIFT_FILL if lifting else LIFT_NONE,
        lift_weight_n=max(w_lift, p.weight_min_n),
        lift_rest_v=v,
    )


def _gas_rt(p: ControllerParams, meas: ControlInput) -> float:
    t = meas.gas_temperature_k
    return p.gas_constant * t if math.isfinite(t) and t > 0.0 else p.rt_cfg_m2_s2


def lift_flow_kg_s(
    p: ControllerParams, s: ControllerState, meas: ControlInput
) -> tuple[float, int]:
    """The lift-off programme's inflow and phase, on the lower stop.

    The danger of lifting a light vehicle is speed: once the spring floats, the volume grows
    instead of the pressure, at ḣ = R T ṁ_net / (p A_W) (eqs. (4), (5) at constant p), so a
    fill that is modest for 100,000 lb (p ≈ 196 psia) throws 8,000 lb (29 psia) up seven
    times faster. So the programme fills in two phases:

    * **fill**: the vehicle cannot float below the pressure the lightest possible weight
      needs on the stop, W/A(h_stop); up to ``lift_fill_fraction`` of it the spring is a
      constant volume and fills fast: ṁ = w_N + V (p_fill − p)/(γ R T τ) (eq. 4), as the
      valve allows. The fill ends early once the reading rises ``lift_motion`` above its
      resting value (the lowest, rising at no more than half ``lift_rise_speed``):
      the vehicle floats already, so the weight the fill aimed for was more than 1/0.9 of
      the real one (random seed 21320: an estimate learnt from a drifting pressure reading
      filled at 30 % valve past the float point of 8,000 lb and threw the vehicle up at
      30 mm/s). This only limits the harm: at 8,000 lb the vehicle moves at 10 mm/s by the
      time it has outrun its rest by 0.01 in, and that seed then still struck the stop at
      33.5 mm/s instead of 37.6; the weight must not be learnt from a reading
      found wrong (:meth:`~airspring_rt.safety.estimators.Estimators.distrust_weight`);
    * **float**: beyond, the inflow is the bleed flow plus what raises a floating vehicle at
      ``lift_rise_speed``, ṁ = w_N + v p A_W / (R T): whatever the weight, the vehicle
      leaves the stop no faster than that. At constant volume this raises the pressure by
      γ v A_W / V per second (4.8 %/s at 0.25 in/s), so a heavy vehicle whose weight is
      unknown takes ≈ 40 s from 14 to 181 psig; a known weight (the last one airborne) fills
      fast to 90 % of it.
    """
    pg = meas.spring_pressure_gauge_pa
    p_abs = max(pg + p.atmospheric_pressure_abs_pa, 1.0)
    rt = _gas_rt(p, meas)
    bleed = ph.orifice_mass_flow_kg_s(
        p.bleed_coefficient_kg_s_per_pa, p_abs, p.atmospheric_pressure_abs_pa
    )
    p_fill = p.lift_fill_fraction * s.lift_weight_n / p.area_at_lower_stop_m2
    phase = s.lift_phase
    if phase == LIFT_FILL and (pg >= p_fill or meas.height_v > s.lift_rest_v + p.lift_motion_v):
        phase = LIFT_FLOAT
    if phase == LIFT_FILL:
        w = bleed + p.volume_at_lower_stop_m3 * (p_fill - pg) / (p.gamma * rt * p.lift_fill_tau_s)
        # and never faster than the float rate at the pressure the fill aims for
        w = max(w, bleed + p.lift_rise_speed_m_s * p_abs * p.volume_slope_m2 / rt)
    else:
        w = bleed + p.lift_rise_speed_m_s * p_abs * p.volume_slope_m2 / rt
    return min(max(w, 0.0), meas.flow_limit_kg_s), phase


def damper_flow_kg_s(p: ControllerParams, meas: ControlInput) -> float:
    """The bounce damper's flow: air in while the vehicle is above the bounce's centre.

    A mass flow in phase with the displacement, w = K (h − h_c), makes the pressure lag the
    displacement by a quarter period, i.e. a force in phase with −ḣ: damping (flow in phase
    with −h, what a plain height loop does at high gain, would *anti*-damp). For a force
    c ω a at amplitude a the gain is K = c ω² V / (A γ R T) with c = 2 ζ m ω (the gas law at
    constant volume, eq. 4); m from the pressure (W = p_g A), ω at the reference weight.
    The valve cannot take air out, so below the centre the flow saturates at what the caller
    adds it to: half-wave damping, about half the aimed ζ at large amplitudes."""
    if not meas.damping or not math.isfinite(meas.oscillation_v):
        return 0.0
    osc_m = meas.oscillation_v / p.gain_v_per_m
    m_kg = max(meas.spring_pressure_gauge_pa, 0.0) * p.area_m2 / p.gravity_m_s2
    w = p.omega_ref_rad_s
    k = (
        2.0
        * p.damper_zeta
        * m_kg
        * w**3
        * p.volume_at_lower_stop_m3
        / (p.area_m2 * p.gamma * _gas_rt(p, meas))
    )
    return k * osc_m


def _clamp_integral(p: ControllerParams, integral_vs: float) -> float:
    lim = p.integrator_limit_v * p.tau_i_s / p.G_i
    # min(max(integral_vs, -lim), lim), without the builtin calls (the same values, NaN too)
    lo = -lim
    x = lo if lo > integral_vs else integral_vs
    return lim if lim < x else x


def set_target(p: ControllerParams, s: ControllerState, target_v: float) -> ControllerState:
    """An operator set-point change: jump (slew off) or ramp at setpoint_slew."""
    if p.setpoint_slew_v_s <= 0.0:
        return replace(s, target_v=target_v, setpoint_v=target_v, slew_v_s=0.0)
    return replace(s, target_v=target_v, slew_v_s=p.setpoint_slew_v_s)


def switch_mode(
    p: ControllerParams, s: ControllerState, mode: ControlMode, meas: ControlInput
) -> ControllerState:
    """Bumpless type 0 ↔ type 1: the type 0 error u = E_0 − G_f h is the same just before and
    just after the switch, so the filter and the flow command are continuous."""
    if mode == s.mode:
        return s
    v = meas.height_v
    if mode == "type1":
        # E_0 (type 0's set-point) must equal G_i (e_1 + I/τ_i) with e_1 = E_1 − v.
        e1 = s.setpoint_v - v
        integral = p.tau_i_s * (s.setpoint_v / p.G_i - e1)
        return replace(s, mode=mode, integral_vs=_clamp_integral(p, integral))
    # type 1 -> type 0: E_0 was G_i(e_1 + I/τ_i); the operator's set-point is E_1. Move the
    # difference d = E_0 − E_1 out of the error and into the bias (and the filter states).
    e1 = s.setpoint_v - v
    e0 = p.G_i * (e1 + s.integral_vs / p.tau_i_s)
    d = e0 - s.setpoint_v
    k = p.flow_gain_kg_s_per_v * _gain_scale(p, s.schedule_pressure_pa)
    return replace(
        s,
        mode=mode,
        lag1=s.lag1 - d,
        lag2=s.lag2 - d,
        bias_kg_s=s.bias_kg_s + k * d,
        integral_vs=0.0,
    )


def _gain_scale(p: ControllerParams, pressure_gauge_pa: float) -> float:
    if p.compensation == "none":
        return 1.0
    # bounded: a vented spring (vehicle on its stops) must still get a usable gain to fill
    # (min/max as conditional expressions: the same values, NaN included)
    low = 0.2 * p.reference_pressure_gauge_pa
    pg = low if low > pressure_gauge_pa else pressure_gauge_pa
    if p.compensation == "pressure":
        s = pg / p.reference_pressure_gauge_pa
    else:
        s = (pg + p.atmospheric_pressure_abs_pa) / p.reference_pressure_abs_pa
    return 5.0 if s > 5.0 else s


def step(
    p: ControllerParams, s: ControllerState, meas: ControlInput, dt_s: float
) -> tuple[ControllerState, ControlOutput]:
    """Advance the controller by one (measured) period. Pure: no clock, no I/O.

    Lift-off: armed with the vehicle on its lower stop, the loop has no height to act on
    (the stop carries the weight) and any integral or filter state built up while the spring
    fills would throw the vehicle at the upper stop when it lifts. So the lift-off programme
    (:func:`lift_flow_kg_s`) fills until the vehicle leaves the stop, never faster than would
    raise it at ``lift_rise_speed``, and the controller then starts bumplessly from there
    (:func:`enter`): set-point at the measured height, bias at the bleed flow of the pressure
    that now carries the vehicle, ramp to the target.

    The hand-over is at ``on_stop_below`` (0.05 in above the stop: 1.3 mm), where a light
    vehicle's bounce easily reaches the stop: its centre is where its air mass puts it, and a
    disturbance (a blow of 18 mm/s at 8,704 lb: 27.5 mm/s, 2.2 mm of bounce at ω_n ≈ 12.6
    rad/s) brings it back onto the stop at u = ω √(a² − d²) unless the centre has risen by
    d ≳ 1.5 mm by the time it comes down (a quarter to half a period). The float flow of the
    lift (bleed + the air that raises a floating vehicle at ``lift_rise_speed``, eqs. (4),
    (5)) is what raises that centre. So the loop keeps it, as a feed-forward, not as a
    feedback term: the set-point leaves the stop band ramping at ``lift_rise_speed`` (at
    least; it starts at that speed, the vehicle's), and the ramp's own air ṡ p A_W / (R T)
    (see the module docstring) is then exactly the float flow's rise term, so the flow
    command is continuous across the hand-over (bias = the bleed at the pressure, plus the
    ramp's air = the lift's float flow) and the centre keeps rising at the lift speed
    whatever the loop's error does. The loop's own output adds to it with the paper's gain
    and lags, so its stability margins are the loop's own: nothing here depends on the
    measured height except through the unchanged loop (a floor of the float flow near the
    stop, tried first, is a second, high-gain feedback path without phase margin: it
    relay-oscillated the type 1 lifts into travel_limit). The ramp brakes into the target
    over one bounce period, so the lift ends with less overshoot than the old 0.1 in/s ramp.

    An announced drain is not fed forward while the set-point is below ``stop_clear``
    (0.1 in above the on-stop band): its feed-forward takes air out as fast as the bleed at
    8,000 lb (285 lb/s), which at the hand-over shut the valve and set a vehicle floating
    1.3 mm above its stop back onto it (random seed 24757, where the announcement was false).
    Withholding it there is safe either way: a real drain makes the vehicle lighter, so
    without its feed-forward it rises (away from the stop; the loop takes it back), and the
    feed-forward starts once the set-point is clear. Nor is its pressure offset integrated
    meanwhile: the loop has taken up what the drain did by then.

    ``meas.damping``: the bounce damper's flow (:func:`damper_flow_kg_s`) is added.
    """
    if s.lifting:
        if meas.height_v < p.on_stop_below_v:
            w, phase = lift_flow_kg_s(p, s, meas)
            # the rest reading follows a slow rise (the stop's pads unloading as the spring
            # takes the weight: 0.05 in at 100,000 lb on 2e6 lbf/in, < 0.01 in/s) at half
            # the rise speed, so only a vehicle that floats outruns it by lift_motion
            rest = s.lift_rest_v + 0.5 * p.lift_rise_speed_m_s * p.gain_v_per_m * dt_s
            rest = meas.height_v if meas.height_v < rest else rest
            if phase != s.lift_phase or rest != s.lift_rest_v:
                s = replace(s, lift_phase=phase, lift_rest_v=rest)
            out = ControlOutput(w, w, 0.0, s.target_v - meas.height_v, meas.height_v, 1.0,
                                0.0, w >= meas.flow_limit_kg_s)  # fmt: skip
            return s, out
        # off the stop: hand over to the loop, bumplessly, from the measured height (the
        # vehicle rises at most lift_rise_speed; nothing to average over yet)
        s = enter(p, s.mode, replace(meas, center_v=math.nan), s.target_v)
        # the set-point leaves the stop band at the lift's speed with the float flow's rise
        # term as the ramp's feed-forward (see the docstring)
        s = replace(s, slew_v_s=max(s.slew_v_s, p.lift_rise_v_s), setpoint_rate_v_s=p.lift_rise_v_s)
    # the active set-point moves toward the target
    sp = s.setpoint_v
    v = meas.height_v
    ramp_v = 0.0  # the set-point's move this period while it ramps (not a jump)
    rate = 0.0
    if sp != s.target_v:
        if s.slew_v_s <= 0.0:
            sp = s.target_v
        else:
            # the ramp's speed: toward v_des (the slew, or slower: what can still stop at
            # the target at the acceleration, v² = 2 a d) at a = slew / T_n
            d = s.target_v - sp
            acc = s.slew_v_s * p.ramp_accel_per_s
            dv = acc * dt_s
            v_des = math.copysign(min(s.slew_v_s, math.sqrt(2.0 * acc * abs(d))), d)
            r0 = s.setpoint_rate_v_s
            rate = v_des if abs(v_des - r0) <= dv else r0 + math.copysign(dv, v_des - r0)
            mv = rate * dt_s
            if (mv > 0.0) == (d > 0.0) and abs(d) <= abs(mv) + 0.5 * dv * dt_s:  # arrived
                sp, rate = s.target_v, 0.0
            else:
                sp += mv
            ramp_v = sp - s.setpoint_v
    e1 = sp - v
    e0_cmd = p.G_i * (e1 + s.integral_vs / p.tau_i_s) if s.mode == "type1" else sp
    u = e0_cmd - v
    # gain compensation from the filtered pressure (min/max below as conditional expressions:
    # the same values, NaN included, without the builtin calls)
    a = dt_s * p.compensation_alpha_per_s
    a = a if a < 1.0 else 1.0
    sched_p = s.schedule_pressure_pa + a * (meas.spring_pressure_gauge_pa - s.schedule_pressure_pa)
    scale = _gain_scale(p, sched_p)
    k = p.flow_gain_kg_s_per_v * scale
    # feed-forward from the known weight rate (a drain: only with the set-point clear of the
    # lower stop, see the docstring) and from the set-point's ramp
    ff = 0.0
    ff_offset = s.ff_pressure_offset_pa
    if p.feedforward:
        wr = meas.weight_rate_n_s
        if wr < 0.0 and sp < p.stop_clear_v:
            wr = 0.0  # a drain near the lower stop: the loop alone (see the docstring)
        ff_offset += wr * dt_s / p.area_m2
        # eq. (4) is adiabatic: as the spring empties the remaining air expands and cools,
        # T/T_0 = (p/p_0)^((γ-1)/γ), and each pascal of pressure drop then needs more mass
        # out (Ṁ = V ṗ / (γ R T)). The temperature estimate uses the slow filtered pressure.
        if wr != 0.0:
            p_abs = sched_p + p.atmospheric_pressure_abs_pa
            t_ratio = (p_abs / s.entry_pressure_abs_pa) ** p.isentropic_exponent
            ff = p.ff_mass_per_weight_kg_per_n * wr / t_ratio
        ff += p.bleed_coefficient_kg_s_per_pa * ff_offset
    if ramp_v != 0.0:
        # the ramp's own air: ṁ = ḣ p A_W / (R T) (eqs. 4, 5 at constant p)
        p_abs = sched_p + p.atmospheric_pressure_abs_pa
        ff += ramp_v / (p.gain_v_per_m * dt_s) * p_abs * p.volume_slope_m2 / _gas_rt(p, meas)
    # the output uses the filter state reached so far (its input u is held over this period)
    w = s.bias_kg_s + k * s.lag2 + ff + damper_flow_kg_s(p, meas)
    w_cmd = 0.0 if w < 0.0 else w
    limit = meas.flow_limit_kg_s
    w_cmd = limit if limit < w_cmd else w_cmd
    saturated = w_cmd != w
    lag = p.lag_for(dt_s)
    lag1 = lag.phi11 * s.lag1 + lag.gam1 * u
    lag2 = lag.phi21 * s.lag1 + lag.phi22 * s.lag2 + lag.gam2 * u
    integral = s.integral_vs
    if s.mode == "type1":
        # conditional integration: hold while clamped and e_1 pushes further into the clamp
        pushes_up = e1 > 0.0
        resting = v < p.on_stop_below_v  # no height response on the stop: don't integrate
        if not resting and (
            not saturated or (w > w_cmd and not pushes_up) or (w < w_cmd and pushes_up)
        ):
            integral = _clamp_integral(p, integral + e1 * dt_s)
    # (positional, in field order: mode, setpoint, target, slew, lag1, lag2, integral, bias,
    # schedule pressure, feed-forward offset, entry pressure, lift phase, lift weight, lift
    # rest, set-point rate)
    new = ControllerState(
        s.mode, sp, s.target_v, s.slew_v_s, lag1, lag2, integral, s.bias_kg_s, sched_p,
        ff_offset, s.entry_pressure_abs_pa, LIFT_NONE, s.lift_weight_n, math.inf, rate,
    )  # fmt: skip
    # (flow command, unclamped, error u, e1, E0, gain scale, feed-forward, saturated)
    out = ControlOutput(w_cmd, w, u, e1, e0_cmd, scale, ff, saturated)
    return new, out
