"""The nonlinear plant (sim_plant.model) against the paper's linear theory and its own physics.

Expected numbers are computed here from the paper's formulas (appendix B, eq. (9)), not taken
from the model: k_s = γ A_H p̄/H with p̄ absolute, k_l = l p̄_g with p̄_g = W/A_H gauge
(PAPER_NOTES 3), m = W/g, ω_n = √((k_s + k_l)/m), τ_N = V_H g/(K_N γ R T) (K_N a weight-flow
coefficient, PAPER_NOTES 2), τ_s = τ_N (1 + k_s/k_l). Virtual time only.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq

from airspring_rt.config import StandConfig
from sim_plant.model import (
    _WEIGHT_FLOOR_FRACTION,
    PlantInputs,
    PlantParams,
    PlantState,
    _step_reference,
    actuator_step,
    adc_boxcar,
    air_temperature_k,
    balancing_valve_opening,
    bleed_flow_kg_s,
    default_inputs,
    effective_area_m2,
    initial_state,
    make_derivatives,
    measure,
    plant_params_from_config,
    relief_flow_kg_s,
    spring_force_n,
    step,
    step_chunks,
    stop_force_n,
    substep_limit_s,
    valve_flow_kg_s,
    valve_opening_for_flow,
    volume_m3,
)
from sim_plant.stand import SimulatedStand
from tests.conftest import IN_M, LB_N, PSI_PA

DT_S = 0.004  # the controller's period (250 Hz)


@dataclass(frozen=True)
class Linear:
    """The paper's linear theory at one weight, computed from the formulas directly."""

    p_g: float
    p: float
    m: float
    k_s: float
    k_l: float
    omega_n: float
    zeta_w: float
    tau_N: float

    @property
    def omega_d(self) -> float:
        return self.omega_n * math.sqrt(1.0 - self.zeta_w**2)

    @property
    def tau_s(self) -> float:
        return self.tau_N * (1.0 + self.k_s / self.k_l)


def linear(p: PlantParams, weight_n: float) -> Linear:
    p_g = weight_n / p.effective_area_m2
    p_abs = p_g + p.atmospheric_pressure_abs_pa
    m = weight_n / p.gravity_m_s2
    k_s = p.gamma * p.effective_area_m2 * p_abs / p.design_height_m
    k_l = p.area_slope_m * p_g
    omega_n = math.sqrt((k_s + k_l) / m)
    tau_N = p.volume_design_m3 * p.gravity_m_s2 / (p.bleed_coefficient_m2_s * p.gamma * p.rt_m2_s2)
    return Linear(
        p_g=p_g,
        p=p_abs,
        m=m,
        k_s=k_s,
        k_l=k_l,
        omega_n=omega_n,
        zeta_w=p.sidewall_damping_n_s_per_m / (2.0 * m * omega_n),
        tau_N=tau_N,
    )


@pytest.fixture(scope="module")
def params(sim_cfg: StandConfig) -> PlantParams:
    return plant_params_from_config(sim_cfg)


def sealed(p: PlantParams) -> PlantInputs:
    return replace(default_inputs(p, 0.0), bleed_open=False)


def sealed_state(p: PlantParams, weight_n: float) -> PlantState:
    """At height, valve shut (stem and actuator seated): a sealed-spring equilibrium."""
    return replace(initial_state(p, weight_n), valve_position=0.0, valve_actuator_position=0.0)


def run(
    state: PlantState, inputs: PlantInputs, t_s: float, p: PlantParams, dt_s: float = DT_S
) -> tuple[PlantState, list[PlantState]]:
    out = []
    for _ in range(round(t_s / dt_s)):
        state = step(state, inputs, dt_s, p)
        out.append(state)
    return state, out


def dh_m(s: PlantState, p: PlantParams) -> float:
    return s.height_m - p.design_height_m


# ---------------------------------------------------------------------------------------------
# Sealed spring: eq. (9), (B6), invariants


@pytest.mark.parametrize(
    ("weight_lb", "f_n_paper_hz"), [(8_000, 2.125), (41_500, None), (100_000, 1.660)]
)
def test_free_decay_frequency_matches_eq9(
    params: PlantParams, weight_lb: float, f_n_paper_hz: float | None
) -> None:
    """Bounce on the sealed spring (TESTS, figure 9): the damped frequency from the zero
    crossings is eq. (9)'s ω_n corrected by ζ_W, ω_d = ω_n √(1 − ζ²), within 1 %."""
    w = weight_lb * LB_N
    lin = linear(params, w)
    if f_n_paper_hz is not None:
        assert lin.omega_n / (2 * math.pi) == pytest.approx(f_n_paper_hz, abs=0.002)
    s0 = replace(sealed_state(params, w), velocity_m_s=0.01)  # ≈ 0.035 in amplitude
    _, traj = run(s0, sealed(params), 8.0, params)
    d = [dh_m(s, params) for s in traj]
    crossings = [
        (i + d[i] / (d[i] - d[i + 1])) * DT_S for i in range(len(d) - 1) if d[i] < 0.0 <= d[i + 1]
    ]
    assert len(crossings) >= 10
    omega = 2 * math.pi * (len(crossings) - 1) / (crossings[-1] - crossings[0])
    assert omega == pytest.approx(lin.omega_d, rel=0.01)
    assert omega == pytest.approx(lin.omega_d, rel=1e-3)  # what it really achieves


def test_sealed_spring_conserves_air_and_isentrope(params: PlantParams) -> None:
    """A hard bounce (a 20,000 lbf pulse for 0.1 s) on the sealed spring: M is bit-exact and
    p V^γ constant to 1e-9 (eq. (4) with Ẇ_s = 0)."""
    s = sealed_state(params, 41_500 * LB_N)
    m0 = s.air_mass_kg
    inv0 = s.pressure_abs_pa * volume_m3(s.height_m, params) ** params.gamma
    kick = replace(sealed(params), excitation_force_n=20_000 * LB_N)
    s, t1 = run(s, kick, 0.1, params)
    s, t2 = run(s, sealed(params), 5.0, params)
    travel = max(abs(dh_m(x, params)) for x in t1 + t2)
    assert travel > 0.1 * IN_M  # it really bounced
    for x in t1 + t2:
        assert x.air_mass_kg == m0
        inv = x.pressure_abs_pa * volume_m3(x.height_m, params) ** params.gamma
        assert inv == pytest.approx(inv0, rel=1e-9)


def _ramp_weight_to(
    s: PlantState, p: PlantParams, inputs: PlantInputs, delta_w_n: float, ramp_s: float
) -> tuple[PlantState, PlantInputs]:
    ramp = replace(
        inputs, weight_rate_n_s=delta_w_n / ramp_s, weight_target_n=s.weight_n + delta_w_n
    )
    s, _ = run(s, ramp, ramp_s + 0.2, p)
    assert s.weight_n == pytest.approx(ramp.weight_target_n, rel=1e-12)
    return s, ramp


@pytest.mark.parametrize("weight_lb", [41_500, 100_000])
def test_sealed_static_deflection_B6(params: PlantParams, weight_lb: float) -> None:
    """+1,000 lb on the sealed spring: Δh = −ΔW/(k_s + k_l) (B6) within 5 %, and the exact
    nonlinear statics A(h) (K (M/V(h))^γ − p_atm) = W + ΔW within 1e-3."""
    w = weight_lb * LB_N
    dw = 1000 * LB_N
    lin = linear(params, w)
    s0 = sealed_state(params, w)
    s, ramp = _ramp_weight_to(s0, params, sealed(params), dw, 2.0)
    # Average over an integer number of damped periods to remove the residual bounce.
    period = 2 * math.pi / lin.omega_d
    n_per = 20
    _, traj = run(s, ramp, n_per * period, params, dt_s=period / 200)
    mean_dh = sum(dh_m(x, params) for x in traj) / len(traj)
    b6 = -dw / (lin.k_s + lin.k_l)
    assert mean_dh == pytest.approx(b6, rel=0.05)
    k_gas = s0.pressure_abs_pa * (volume_m3(s0.height_m, params) / s0.air_mass_kg) ** params.gamma

    def residual(dh: float) -> float:
        h = params.design_height_m + dh
        p: float = k_gas * (s0.air_mass_kg / volume_m3(h, params)) ** params.gamma
        return effective_area_m2(h, params) * (p - params.atmospheric_pressure_abs_pa) - w - dw

    exact = float(brentq(residual, 2 * b6, 0.0))
    assert mean_dh == pytest.approx(exact, rel=1e-3)


def _window_mean(
    s: PlantState, inputs: PlantInputs, p: PlantParams, t_s: float, dt_s: float, win_s: float
) -> tuple[PlantState, float]:
    """Run for t_s, returning the mean Δh over the last win_s (kills the residual bounce)."""
    s, _ = run(s, inputs, t_s - win_s, p, dt_s)
    s, traj = run(s, inputs, win_s, p, dt_s)
    return s, sum(dh_m(x, p) for x in traj) / len(traj)


@pytest.mark.parametrize(("delta_lb", "tau_rel"), [(1000.0, 0.05), (100.0, 0.01), (-100.0, 0.01)])
def test_constant_flow_deflection_B9_and_tau_s(
    params: PlantParams, delta_lb: float, tau_rel: float
) -> None:
    """Bleed open, valve held at the opening that balanced it before a weight step: Δh settles
    to −ΔW/k_l (B9) with the time constant τ_s = τ_N (1 + k_s/k_l) ≈ 250 s at 41,500 lb.

    Extrapolated (Aitken Δ²) from window means at 100, 200 and 300 s, which is exact for one
    exponential; with 10 ms sub-steps (the spring mode is 11 rad/s: ω dt = 0.1). The 1,000 lb step
    checks (B9) to 5 % — (B9) is exact for the nonlinear model too, because the choked valve and
    bleed bring p back to p̄ — and τ_s to 5 % (amplitude 0.33 in); ±100 lb checks τ_s to 1 %.
    """
    p = replace(params, max_step_s=0.01)
    w = 41_500 * LB_N
    dw = delta_lb * LB_N
    lin = linear(p, w)
    s = initial_state(p, w)
    hold = default_inputs(p, s.valve_position)
    s = replace(s, weight_n=w + dw)
    win = 10 * 2 * math.pi / lin.omega_d
    means = []
    for _ in range(3):
        s, mean = _window_mean(s, hold, p, 100.0, 0.05, win)
        means.append(mean)
    h1, h2, h3 = means
    h_inf = h3 - (h3 - h2) ** 2 / ((h3 - h2) - (h2 - h1))
    tau = -100.0 / math.log((h3 - h2) / (h2 - h1))
    assert lin.tau_s == pytest.approx(250.0, rel=0.01)
    assert h_inf == pytest.approx(-dw / lin.k_l, rel=0.05)
    assert h_inf == pytest.approx(-dw / lin.k_l, rel=2e-3)  # what it really achieves
    assert tau == pytest.approx(lin.tau_s, rel=tau_rel)


@pytest.mark.parametrize("weight_lb", [8_000, 41_500, 100_000])
def test_equilibrium_initial_state_stays_put(params: PlantParams, weight_lb: float) -> None:
    """initial_state('at_height') with the balancing opening commanded: drift < 1e-6 in / 10 s."""
    s0 = initial_state(params, weight_lb * LB_N)
    assert spring_force_n(s0, params) == pytest.approx(weight_lb * LB_N, rel=1e-12)
    w_c = valve_flow_kg_s(
        s0.valve_position,
        s0.pressure_abs_pa,
        params.supply_pressure_rated_abs_pa,
        params,
    )
    assert w_c == pytest.approx(bleed_flow_kg_s(s0.pressure_abs_pa, params), rel=1e-12)
    s, traj = run(s0, default_inputs(params, s0.valve_position), 10.0, params)
    assert max(abs(dh_m(x, params)) for x in traj) < 1e-6 * IN_M
    assert s.pressure_abs_pa == pytest.approx(s0.pressure_abs_pa, rel=1e-12)
    assert s.t_ns == 10_000_000_000


# ---------------------------------------------------------------------------------------------
# Stops, venting, relief


def _velocity_peaks(traj: list[PlantState], per: int) -> list[float]:
    return [max(abs(x.velocity_m_s) for x in traj[i : i + per]) for i in range(0, len(traj), per)]


@pytest.mark.parametrize("weight_lb", [8_000, 100_000])
def test_resting_on_the_stops_is_stable(params: PlantParams, weight_lb: float) -> None:
    """Dropped onto the lower stop at 0.1 m/s (vented spring, bleed open): the bounce dies out
    monotonically (no chatter growth) and the vehicle rests at −stop − W/k_stop; a vehicle
    already at rest there stays exactly at rest."""
    w = weight_lb * LB_N
    rest = initial_state(params, w, "on_stops")
    assert stop_force_n(rest.height_m, 0.0, params) == pytest.approx(w, rel=1e-12)
    s, traj = run(rest, default_inputs(params, 0.0), 2.0, params)
    assert max(abs(dh_m(x, params) - dh_m(rest, params)) for x in traj) < 1e-12
    s, traj = run(replace(rest, velocity_m_s=-0.1), default_inputs(params, 0.0), 10.0, params)
    peaks = _velocity_peaks(traj, 125)  # 0.5 s windows
    assert all(b <= a for a, b in itertools.pairwise(peaks))
    assert peaks[-1] < 1e-3 * peaks[0]
    assert dh_m(s, params) == pytest.approx(dh_m(rest, params), abs=1e-4 * IN_M)


@pytest.mark.parametrize("weight_lb", [8_000, 100_000])
def test_vented_spring_lands_on_lower_stop_and_stays(params: PlantParams, weight_lb: float) -> None:
    """Bleed open, valve shut: the spring vents, the vehicle lands on the lower stop within
    ~10 s (initial rate −A_H p̄/(k_l τ_s)) and stays there once the spring is at atmospheric.
    4 ms sub-steps (contact mode ≤ 98 rad/s: ω dt ≤ 0.4)."""
    p = replace(params, max_step_s=DT_S)
    w = weight_lb * LB_N
    s = initial_state(p, w)
    s, traj = run(s, default_inputs(p, 0.0), 300.0, p)
    landed = next(i for i, x in enumerate(traj) if dh_m(x, p) < -p.stop_travel_m) * DT_S
    assert 3.0 < landed < 15.0
    late = traj[-round(50.0 / DT_S) :]
    rest = -p.stop_travel_m - w / p.stop_stiffness_n_m
    assert all(abs(dh_m(x, p) - rest) < 1e-4 * IN_M for x in late)
    assert max(abs(x.velocity_m_s) for x in late) < 1e-6
    assert s.pressure_abs_pa == pytest.approx(p.atmospheric_pressure_abs_pa, abs=1.0)
    assert s.valve_position == 0.0


def test_relief_valve_limits_pressure_near_setpoint(params: PlantParams) -> None:
    """Valve stuck full open: the vehicle rides up onto the upper stop and the relief valve
    holds the spring between its set-point and set-point + full-open overpressure; with the
    relief disabled the pressure climbs to (almost) the supply — the check valve stops it there."""
    s0 = initial_state(params, 41_500 * LB_N)
    s_open, _ = run(s0, default_inputs(params, 1.0), 1.0, params)
    assert s_open.valve_position == 1.0
    stuck = replace(default_inputs(params, 0.0), valve_stuck=True)
    s, traj = run(s_open, stuck, 20.0, params)
    assert s.valve_position == 1.0
    assert dh_m(s, params) > params.stop_travel_m
    set_abs = params.relief_setpoint_gauge_pa + params.atmospheric_pressure_abs_pa
    peak = max(x.pressure_abs_pa for x in traj)
    assert peak < set_abs + params.relief_full_open_overpressure_pa
    assert s.pressure_abs_pa == pytest.approx(set_abs, abs=2.0 * PSI_PA)
    assert relief_flow_kg_s(s.pressure_abs_pa, params) > 0.0
    s, _ = run(s_open, replace(stuck, relief_enabled=False), 20.0, params)
    p_sup = params.supply_pressure_rated_abs_pa
    assert set_abs + 50 * PSI_PA < s.pressure_abs_pa < p_sup


def test_supply_lost_no_back_flow(params: PlantParams) -> None:
    """Supply lost with the valve open and the bleed shut: the check valve keeps the air in."""
    s = replace(
        initial_state(params, 41_500 * LB_N), valve_position=1.0, valve_actuator_position=1.0
    )
    lost = PlantInputs(valve_command=1.0, supply_pressure_gauge_pa=0.0, bleed_open=False)
    s2, _ = run(s, lost, 1.0, params)
    assert s2.air_mass_kg == s.air_mass_kg


def test_closed_supply_isolation_valve_stops_the_inflow(params: PlantParams) -> None:
    """The upstream shut-off closed, control valve at its balancing opening, bleed open: no
    inflow, so the spring decays exactly as with the control valve shut; the stem still sits
    where the positioner put it and the supply reading (upstream) is unaffected."""
    s0 = initial_state(params, 41_500 * LB_N)
    assert s0.valve_position > 0.0
    assert default_inputs(params).supply_isolation_open
    isolated = replace(default_inputs(params, s0.valve_position), supply_isolation_open=False)
    s_iso, traj_iso = run(s0, isolated, 2.0, params)
    shut = replace(s0, valve_position=0.0, valve_actuator_position=0.0)
    _, traj_shut = run(shut, default_inputs(params, 0.0), 2.0, params)
    assert s_iso.valve_position == s0.valve_position
    assert s_iso.supply_pressure_gauge_pa == params.supply_pressure_rated_gauge_pa
    lost_kg = s0.air_mass_kg - s_iso.air_mass_kg
    assert lost_kg == pytest.approx(bleed_flow_kg_s(s0.pressure_abs_pa, params) * 2.0, rel=0.05)
    for a, b in zip(traj_iso, traj_shut, strict=True):
        assert a.air_mass_kg == pytest.approx(b.air_mass_kg, rel=1e-12)
        assert a.height_m == pytest.approx(b.height_m, rel=1e-12)
        assert a.pressure_abs_pa == pytest.approx(b.pressure_abs_pa, rel=1e-12)
    # with the isolation valve open the same command holds the equilibrium
    s_open, _ = run(s0, default_inputs(params, s0.valve_position), 2.0, params)
    assert s_open.air_mass_kg == pytest.approx(s0.air_mass_kg, rel=1e-9)


def test_leak_fault_bleeds_the_sealed_spring(params: PlantParams) -> None:
    s = sealed_state(params, 41_500 * LB_N)
    leaky = replace(sealed(params), leak_coefficient_m2_s=params.bleed_coefficient_m2_s)
    s2, _ = run(s, leaky, 1.0, params)
    lost_kg = s.air_mass_kg - s2.air_mass_kg
    assert lost_kg == pytest.approx(bleed_flow_kg_s(s.pressure_abs_pa, params) * 1.0, rel=0.01)


# ---------------------------------------------------------------------------------------------
# Flows


def test_bleed_is_eq8_over_the_operating_range(params: PlantParams) -> None:
    """w_N = K_N p / g exactly (choked) from 8,000 to 100,000 lb, on either stop too."""
    for weight_lb in (8_000, 41_500, 100_000):
        for dh in (-params.stop_travel_m, 0.0, params.stop_travel_m):
            p_abs = (
                weight_lb * LB_N / (params.effective_area_m2 - params.area_slope_m * dh)
                + params.atmospheric_pressure_abs_pa
            )
            expected = params.bleed_coefficient_m2_s * p_abs / params.gravity_m_s2
            assert bleed_flow_kg_s(p_abs, params) == pytest.approx(expected, rel=1e-15)
    assert bleed_flow_kg_s(params.atmospheric_pressure_abs_pa, params) == 0.0
    assert bleed_flow_kg_s(0.9 * params.atmospheric_pressure_abs_pa, params) < 0.0  # inflow


@settings(max_examples=200, deadline=None)
@given(
    opening=st.floats(0.0, 1.0),
    spring_psig=st.floats(0.0, 290.0),
    characteristic=st.sampled_from(["linear", "equal_percentage"]),
)
def test_valve_inverse_round_trips(
    params: PlantParams, opening: float, spring_psig: float, characteristic: str
) -> None:
    """valve_opening_for_flow inverts valve_flow_kg_s (choked and subsonic, both
    characteristics)."""
    p = replace(params, valve_characteristic=characteristic)  # type: ignore[arg-type]
    p_spring = spring_psig * PSI_PA + p.atmospheric_pressure_abs_pa
    p_sup = p.supply_pressure_rated_abs_pa
    w = valve_flow_kg_s(opening, p_spring, p_sup, p)
    back = valve_opening_for_flow(w, p_spring, p_sup, p)
    assert back == pytest.approx(opening, abs=1e-9)


def test_equal_percentage_shut_off_and_gain(params: PlantParams) -> None:
    """f(0) = 0, f(1) = 1 and, away from shut-off, df/dx ≈ ln R · f (appendix C)."""
    p = replace(params, valve_characteristic="equal_percentage")
    p_sup = p.supply_pressure_rated_abs_pa
    p_spring = p.atmospheric_pressure_abs_pa + 50 * PSI_PA  # choked
    full = valve_flow_kg_s(1.0, p_spring, p_sup, p)
    assert valve_flow_kg_s(0.0, p_spring, p_sup, p) == 0.0
    assert full == pytest.approx(p.valve_flow_capacity_kg_s, rel=1e-12)
    r = p.valve_rangeability
    x, dx = 0.8, 1e-6
    f = valve_flow_kg_s(x, p_spring, p_sup, p) / full
    slope = (valve_flow_kg_s(x + dx, p_spring, p_sup, p) - f * full) / (dx * full)
    assert slope == pytest.approx(math.log(r) * (f + 1.0 / (r - 1.0)), rel=1e-4)


def test_inner_loop_flows_match_the_shared_valve_model(params: PlantParams) -> None:
    """The RK4 right-hand side's valve flow is airspring_rt.valve's, at choked and subsonic
    spring pressures."""
    for characteristic in ("linear", "equal_percentage"):
        p = replace(params, valve_characteristic=characteristic)
        inputs = replace(default_inputs(p, 0.3), bleed_open=False, relief_enabled=False)
        rhs = make_derivatives(p, inputs)
        for psig in (20.0, 150.0, 250.0, 299.0):
            p_abs = psig * PSI_PA + p.atmospheric_pressure_abs_pa
            s = replace(initial_state(p, 41_500 * LB_N), pressure_abs_pa=p_abs)
            m_air = s.air_mass_kg
            k_gas = p_abs * (volume_m3(s.height_m, p) / m_air) ** p.gamma
            f = p.valve.characteristic_fraction(0.3)
            _, _, mdot, _ = rhs(s.height_m, 0.0, m_air, k_gas, s.weight_n, f)
            expected = valve_flow_kg_s(0.3, p_abs, p.supply_pressure_rated_abs_pa, p)
            assert mdot == pytest.approx(expected, rel=1e-12)


# ---------------------------------------------------------------------------------------------
# Valve actuator


def _valve_after(
    p: PlantParams, a: float, x: float, command: float, t_s: float
) -> tuple[float, float]:
    s = replace(sealed_state(p, 41_500 * LB_N), valve_actuator_position=a, valve_position=x)
    s, _ = run(s, replace(sealed(p), valve_command=command), t_s, p)
    return s.valve_actuator_position, s.valve_position


def test_deadband_and_hysteresis_hold_the_stem(params: PlantParams) -> None:
    """Deadband 0.02 and backlash 0.02: the stem at 0.30 does not move until the command passes
    0.30 + 0.01 + 0.01 going up, nor 0.30 − 0.01 − 0.01 going down."""
    p = replace(params, valve_deadband=0.02, valve_hysteresis=0.02)
    a0 = x0 = 0.30
    for command in (0.305, 0.315, 0.295, 0.285):  # inside deadband, or moves only the play
        _, x = _valve_after(p, a0, x0, command, 1.0)
        assert x == x0, command
    a, x = _valve_after(p, a0, x0, 0.33, 1.0)
    assert a == pytest.approx(0.32, abs=1e-6)
    assert x == pytest.approx(0.31, abs=1e-6)
    # Reversal: the stem keeps its place until the actuator has crossed the play.
    for command in (0.32, 0.30):
        _, x2 = _valve_after(p, a, x, command, 1.0)
        assert x2 == x, command
    _, x3 = _valve_after(p, a, x, 0.27, 1.0)
    assert x3 == pytest.approx(0.27 + 0.01 + 0.01, abs=1e-6)


def test_actuator_lag_rate_limit_and_tight_shut_off(params: PlantParams) -> None:
    """Full stroke is rate-limited (≥ 1/rate seconds); a command of 0 seats the stem exactly
    even with a deadband; a small step follows the first-order lag."""
    p = replace(params, valve_deadband=0.01, valve_hysteresis=0.01)
    rate = p.valve_actuator_rate_limit_per_s
    _, x = _valve_after(p, -0.005, 0.0, 1.0, 0.9 / rate - 0.02)
    assert x < 0.9
    _, x = _valve_after(p, -0.005, 0.0, 1.0, 1.0 / rate + 0.5)
    assert x == 1.0
    _, x = _valve_after(p, 1.005, 1.0, 0.0, 1.0 / rate + 0.5)
    assert x == 0.0
    lag = replace(params, valve_deadband=0.0, valve_hysteresis=0.0)
    tau = lag.valve_actuator_time_constant_s
    t = 12 * DT_S  # ≈ τ; a 0.01 step moves at ≤ 0.2 /s, under the rate limit
    _, x = _valve_after(lag, 0.30, 0.30, 0.31, t)
    assert x == pytest.approx(0.30 + 0.01 * (1.0 - math.exp(-t / tau)), abs=1e-12)


# ---------------------------------------------------------------------------------------------
# Weight, sub-stepping, sensors


def test_weight_ramps_to_target_then_holds(params: PlantParams) -> None:
    """A 670 lb/s drain to a floor: W falls linearly, holds at the target; m = W/g follows."""
    w0 = 80_000 * LB_N
    s = sealed_state(params, w0)
    drain = replace(sealed(params), weight_rate_n_s=-670 * LB_N, weight_target_n=79_000 * LB_N)
    s1, _ = run(s, drain, 1.0, params)
    assert s1.weight_n == pytest.approx(w0 - 670 * LB_N, rel=1e-12)
    s2, _ = run(s1, drain, 1.0, params)
    assert s2.weight_n == 79_000 * LB_N


def test_substepping_is_consistent(params: PlantParams) -> None:
    """One 4 ms call equals four 1 ms calls (same sub-steps) to rounding."""
    s = replace(initial_state(params, 41_500 * LB_N), velocity_m_s=0.02)
    inputs = replace(default_inputs(params, 0.2), excitation_force_n=500.0)
    a = step(s, inputs, 0.004, params)
    b = s
    for _ in range(4):
        b = step(b, inputs, 0.001, params)
    assert a.height_m == pytest.approx(b.height_m, abs=1e-14)
    assert a.pressure_abs_pa == pytest.approx(b.pressure_abs_pa, rel=1e-13)
    assert a.air_mass_kg == pytest.approx(b.air_mass_kg, rel=1e-13)
    assert a.valve_position == pytest.approx(b.valve_position, abs=1e-15)


def test_temperature_follows_eq4(params: PlantParams) -> None:
    """eq. (4) is isentropic for the gas that stays: T = T̄ (p/p̄)^((γ−1)/γ)."""
    s0 = initial_state(params, 41_500 * LB_N)
    assert air_temperature_k(s0, params) == pytest.approx(params.air_temperature_k, rel=1e-12)
    s, _ = run(s0, default_inputs(params, 0.5), 2.0, params)
    expected = params.air_temperature_k * (s.pressure_abs_pa / s0.pressure_abs_pa) ** (
        (params.gamma - 1.0) / params.gamma
    )
    assert air_temperature_k(s, params) == pytest.approx(expected, rel=1e-9)
    assert s.pressure_abs_pa > 1.1 * s0.pressure_abs_pa


def test_heat_transfer_option_relaxes_temperature(params: PlantParams) -> None:
    p = replace(params, heat_transfer_time_constant_s=5.0)
    s, _ = run(initial_state(p, 41_500 * LB_N), default_inputs(p, 0.5), 2.0, p)
    hot = air_temperature_k(s, p)
    s, _ = run(s, sealed(p), 40.0, p)
    assert abs(air_temperature_k(s, p) - p.air_temperature_k) < 1e-3 * (hot - p.air_temperature_k)


def test_measure_quantises_clips_and_is_deterministic(params: PlantParams) -> None:
    s = initial_state(params, 41_500 * LB_N)
    clean = measure(s, params)
    lsb_v = params.pot_adc_full_scale_v / 2**params.pot_adc_bits
    assert clean.height_voltage_v == pytest.approx(params.pot_voltage_at_design_height_v, abs=lsb_v)
    assert clean.height_voltage_v == clean.height_adc_code * lsb_v
    lsb_p = params.spring_sensor_range_gauge_pa / 2**params.spring_sensor_adc_bits
    p_g = s.pressure_abs_pa - params.atmospheric_pressure_abs_pa
    assert abs(clean.spring_pressure_gauge_pa - p_g) <= 0.5 * lsb_p
    assert clean.supply_pressure_gauge_pa == pytest.approx(
        params.supply_pressure_rated_gauge_pa,
        abs=params.supply_sensor_range_gauge_pa / 2**params.supply_sensor_adc_bits,
    )
    # 1 in up: E_H + G_f * 0.0254
    up = measure(replace(s, height_m=s.height_m + IN_M), params)
    assert up.height_voltage_v == pytest.approx(
        params.pot_voltage_at_design_height_v + params.pot_gain_v_per_m * IN_M, abs=lsb_v
    )
    # Far out of range: clipped to the supply / ADC, never beyond the last code.
    top = measure(replace(s, height_m=s.height_m + 1.0, pressure_abs_pa=1e8), params)
    assert top.height_adc_code == 2**params.pot_adc_bits - 1
    assert top.spring_pressure_adc_code == 2**params.spring_sensor_adc_bits - 1
    vac = measure(replace(s, height_m=s.height_m - 1.0, pressure_abs_pa=1.0), params)
    assert vac.height_adc_code == 0 and vac.spring_pressure_adc_code == 0
    # Noise: seeded runs repeat; spread matches the configured rms.
    a = [measure(s, params, np.random.default_rng(7)) for _ in range(3)]
    b = [measure(s, params, np.random.default_rng(7)) for _ in range(3)]
    assert a == b
    rng = np.random.default_rng(1)
    volts = np.array([measure(s, params, rng).height_voltage_v for _ in range(4000)])
    assert volts.std() == pytest.approx(
        math.hypot(params.pot_noise_rms_v, lsb_v / 12**0.5), rel=0.1
    )


def test_balancing_opening_and_config_round_trip(params: PlantParams, sim_cfg: StandConfig) -> None:
    assert params.volume_design_m3 == pytest.approx(4350 * IN_M**3, rel=1e-9)
    assert params.volume_slope_m2 == pytest.approx(600 * IN_M**2, rel=1e-9)
    assert params.max_step_s == sim_cfg.sim.max_step_s if sim_cfg.sim else True
    p_abs = 41_500 * LB_N / params.effective_area_m2 + params.atmospheric_pressure_abs_pa
    x = balancing_valve_opening(params, p_abs)
    assert valve_flow_kg_s(x, p_abs, params.supply_pressure_rated_abs_pa, params) == pytest.approx(
        params.bleed_coefficient_m2_s * p_abs / params.gravity_m_s2, rel=1e-12
    )


def test_stop_impacts_keep_rk4_accuracy(params: PlantParams) -> None:
    """A 5,000 lbf pulse throws 41,500 lb into the upper stop and it bounces back: at the
    configured 1 ms sub-step the height stays within 1e-6 m — a quarter of one potentiometer
    ADC step — of a 1/32 ms run (measured 8.5e-7 m with the 2e6 lbf/in stop, 5e-8 m with a
    2e5 lbf/in one: the contact mode is 3.2x faster; sub-steps are split at the contact-law
    edges, without that the error was ~1e-5 m)."""
    s0 = initial_state(params, 41_500 * LB_N)
    pulse = replace(default_inputs(params, s0.valve_position), excitation_force_n=5_000 * LB_N)
    free = default_inputs(params, s0.valve_position)
    fine_p = replace(params, max_step_s=params.max_step_s / 32)
    worst = 0.0
    top = 0.0
    a = b = s0
    for i in range(round(2.0 / DT_S)):
        inputs = pulse if i * DT_S < 0.5 else free
        a = step(a, inputs, DT_S, params)
        b = step(b, inputs, DT_S, fine_p)
        worst = max(worst, abs(a.height_m - b.height_m))
        top = max(top, dh_m(b, params))
    assert top > params.stop_travel_m  # it did hit the stop
    assert worst < 1e-6


def test_stiction_sticks_then_slips(params: PlantParams) -> None:
    """Choudhury's two-parameter stiction: the stem holds while the actuator moves less than
    S/2 from it, then slips to (S − J)/2 behind the actuator."""
    p = replace(params, valve_stiction=0.02, valve_slip_jump=0.01, valve_hysteresis=0.0)
    a, x = 0.5, 0.5
    for _ in range(200):  # command 0.505: the actuator moves 0.005 < S/2 = 0.01
        a, x = actuator_step(a, x, 0.505, 1e-3, p)
    assert x == 0.5 and a == pytest.approx(0.505, abs=1e-6)
    for _ in range(200):  # command 0.52: past the stick band -> slip
        a, x = actuator_step(a, x, 0.52, 1e-3, p)
        if x != 0.5:
            break
    assert x == pytest.approx(a - 0.5 * (0.02 - 0.01), abs=1e-9)
    assert a - 0.5 > 0.01 - 1e-3  # it slipped only once the actuator had left the band


# ---------------------------------------------------------------------------------------------
# The fast kernel (step_chunks) against its specification, bit for bit


def _fields(s: PlantState) -> tuple[float, ...]:
    return tuple(float(getattr(s, f)) for f in PlantState.__dataclass_fields__)


def _same_bits(a: PlantState, b: PlantState) -> bool:
    """Equal field by field, and in the sign of zeros (a bit-level check short of NaN)."""
    return all(
        x == y and math.copysign(1.0, x) == math.copysign(1.0, y)
        for x, y in zip(_fields(a), _fields(b), strict=True)
    ) and (a.t_ns == b.t_ns)


_REGIMES = st.fixed_dictionaries(
    {
        "weight_lb": st.sampled_from([300, 2_000, 8_000, 41_500, 100_000]),
        "start": st.sampled_from(["at_height", "on_stops"]),
        "velocity": st.sampled_from([0.0, 0.01, -0.3, 0.5]),
        "stem": st.one_of(st.none(), st.floats(0.0, 1.0)),
        "command": st.sampled_from([0.0, 1.0, 0.05, 0.3, math.nan, -0.2]),
        "bleed_open": st.booleans(),
        "isolation_open": st.booleans(),
        "force_lbf": st.sampled_from([0.0, 5_000.0, -20_000.0]),
        "rate_lb_s": st.sampled_from([0.0, -670.0, 670.0, -1e5]),
        "target_frac": st.sampled_from([None, 0.5, 1.0, 1.5]),
        "leak": st.sampled_from([0.0, 1.0, -1.0]),
        "relief": st.booleans(),
        "stuck": st.booleans(),
        "supply_frac": st.sampled_from([1.0, 0.0, 0.15]),
        "dt": st.sampled_from([0.004, 0.001, 0.0037, 0.035, 0.0]),
        "valve": st.sampled_from(["ideal", "eq%", "deadband", "stiction", "no_lag"]),
        "max_step_ms": st.sampled_from([1.0, 0.25, 4.0]),
        "stiff_stop": st.booleans(),
    }
)


def _regime(
    params: PlantParams, r: dict[str, object]
) -> tuple[PlantParams, PlantState, PlantInputs]:
    kw: dict[str, object] = {"max_step_s": float(r["max_step_ms"]) * 1e-3}  # type: ignore[arg-type]
    valve = r["valve"]
    if valve == "eq%":
        kw["valve_characteristic"] = "equal_percentage"
    elif valve == "deadband":
        kw.update(valve_deadband=0.02, valve_hysteresis=0.01)
    elif valve == "stiction":
        kw.update(valve_stiction=0.02, valve_slip_jump=0.01)
    elif valve == "no_lag":
        kw["valve_actuator_time_constant_s"] = 0.0
    if r["stiff_stop"]:
        kw["stop_stiffness_n_m"] = 100.0 * params.stop_stiffness_n_m
    p = replace(params, **kw)  # type: ignore[arg-type]
    w = float(r["weight_lb"]) * LB_N  # type: ignore[arg-type]
    s = replace(initial_state(p, w, r["start"]), velocity_m_s=r["velocity"])  # type: ignore[arg-type]
    if r["stem"] is not None:
        s = replace(s, valve_position=r["stem"], valve_actuator_position=r["stem"])
    tf = r["target_frac"]
    inputs = PlantInputs(
        valve_command=r["command"],  # type: ignore[arg-type]
        supply_pressure_gauge_pa=float(r["supply_frac"]) * p.supply_pressure_rated_gauge_pa,  # type: ignore[arg-type]
        bleed_open=r["bleed_open"],  # type: ignore[arg-type]
        excitation_force_n=float(r["force_lbf"]) * LB_N,  # type: ignore[arg-type]
        weight_rate_n_s=float(r["rate_lb_s"]) * LB_N,  # type: ignore[arg-type]
        weight_target_n=None if tf is None else float(tf) * w,  # type: ignore[arg-type]
        leak_coefficient_m2_s=float(r["leak"]) * p.bleed_coefficient_m2_s,  # type: ignore[arg-type]
        relief_enabled=r["relief"],  # type: ignore[arg-type]
        valve_stuck=r["stuck"],  # type: ignore[arg-type]
        supply_isolation_open=r["isolation_open"],  # type: ignore[arg-type]
    )
    return p, s, inputs


@settings(max_examples=60, deadline=None)
@given(r=_REGIMES)
def test_step_is_bit_identical_to_the_reference(params: PlantParams, r: dict[str, object]) -> None:
    """The inlined kernel against _step_reference (the make_derivatives/_rk4 form the kernel
    was written from): same bits in every regime — stops and their contact edges, ramps with
    targets and the floor, the positioner's nonlinearities, choked/subsonic/laminar/reverse
    orifice flow, relief, supply lost or isolated, sub-steps shortened at light weights."""
    p, s, inputs = _regime(params, r)
    dt = float(r["dt"])  # type: ignore[arg-type]
    ref = s
    for _ in range(150):
        s = step(s, inputs, dt, p)
        ref = _step_reference(ref, inputs, dt, p)
        assert _same_bits(s, ref), (s, ref)


def test_step_is_bit_identical_with_heat_transfer(params: PlantParams) -> None:
    p = replace(params, heat_transfer_time_constant_s=20.0)
    s = ref = replace(initial_state(p, 41_500 * LB_N), velocity_m_s=0.05)
    inputs = default_inputs(p, 0.3)
    for _ in range(100):
        s = step(s, inputs, DT_S, p)
        ref = _step_reference(ref, inputs, DT_S, p)
    assert _same_bits(s, ref)


@pytest.mark.parametrize("heat", [False, True])
def test_step_chunks_is_a_loop_of_steps(params: PlantParams, heat: bool) -> None:
    """step_chunks(n, forces) = n step() calls with those excitations, and it reports each
    chunk's final height and pressure; forces=None keeps the inputs' excitation."""
    p = replace(params, heat_transfer_time_constant_s=30.0) if heat else params
    s0 = replace(initial_state(p, 41_500 * LB_N), velocity_m_s=0.3)  # reaches the upper stop
    inputs = replace(default_inputs(p, 0.6), weight_rate_n_s=-670 * LB_N, excitation_force_n=7.0)
    forces = [0.0, 3_000.0 * LB_N, -1_000.0, 0.0, 7.0]
    for chunk_forces in (forces, None):
        a, b = s0, s0
        for _ in range(60):
            heights: list[float] = []
            pressures: list[float] = []
            a = step_chunks(a, inputs, 0.0008, 5, p, chunk_forces, heights, pressures)
            for i in range(5):
                f = inputs.excitation_force_n if chunk_forces is None else chunk_forces[i]
                b = step(b, replace(inputs, excitation_force_n=f), 0.0008, p)
                assert heights[i] == b.height_m and pressures[i] == b.pressure_abs_pa
            assert _same_bits(a, b)
    with pytest.raises(ValueError, match="forces"):
        step_chunks(s0, inputs, 0.001, 2, p, [0.0])
    with pytest.raises(ValueError):
        step_chunks(s0, inputs, -0.001, 1, p)
    hs: list[float] = []
    assert step_chunks(s0, inputs, 0.0, 2, p, None, hs) is s0 and hs == [s0.height_m] * 2


def test_full_step_weight(params: PlantParams) -> None:
    """The weight from which on the sub-step limit is max_step: exact above, shorter below."""
    w = params.full_step_weight_n
    # the contact rate binds below ≈ 8,650 lb with the config's stops: at the lightest vehicles
    assert 0.5 * params.weight_floor_n / _WEIGHT_FLOOR_FRACTION < w < 10_000 * LB_N
    for x in (w, w * (1 + 1e-12), 2 * w, 1e9):
        assert substep_limit_s(params, x) == params.max_step_s
    assert substep_limit_s(params, w * 0.999) < params.max_step_s
    # a step so long that the contact rate always binds: never
    assert replace(params, max_step_s=1.0).full_step_weight_n == math.inf


def test_adc_boxcar_is_the_mean_of_measure(params: PlantParams) -> None:
    """Bit for bit the mean of measure() over the samples, with the same normal draws;
    noiseless with normals=None; clipped and saturated like measure()."""
    s = initial_state(params, 41_500 * LB_N)
    heights = [s.height_m + d for d in (0.0, 1e-4, -2.0, 3.0, 1e-6)]
    pressures = [s.pressure_abs_pa + d for d in (0.0, 30.0, -1e7, 1e9, 1.0)]
    states = [
        replace(s, height_m=h, pressure_abs_pa=pr) for h, pr in zip(heights, pressures, strict=True)
    ]
    for rng in (np.random.default_rng(3), None):
        normals = None if rng is None else np.random.default_rng(3).standard_normal(15).tolist()
        readings = [measure(x, params, rng) for x in states]
        mean = (
            sum(m.height_voltage_v for m in readings) / 5,
            sum(m.spring_pressure_gauge_pa for m in readings) / 5,
            sum(m.supply_pressure_gauge_pa for m in readings) / 5,
        )
        assert adc_boxcar(params, heights, pressures, s.supply_pressure_gauge_pa, normals) == mean
    shifted = [9.0, 9.0, *np.random.default_rng(3).standard_normal(15).tolist()]
    got = adc_boxcar(params, heights, pressures, s.supply_pressure_gauge_pa, shifted, 2)
    assert got == adc_boxcar(params, heights, pressures, s.supply_pressure_gauge_pa, shifted[2:], 0)


def _reference_advance(stand: SimulatedStand, dt_s: float) -> None:
    """SimulatedStand.advance as it was written before step_chunks: chunk by chunk, a
    step() and a measure() per chunk (the specification of the fast path)."""
    stand._apply_faults()
    n = max(1, math.ceil(dt_s / stand._chunk_s() - 1e-9))
    h = dt_s / n
    acc_v = acc_p = acc_s = 0.0
    inputs = stand.inputs
    for i in range(n):
        force = stand._external_force(stand.t_s + (i + 0.5) * h)
        if force != inputs.excitation_force_n:
            inputs = replace(inputs, excitation_force_n=force)
        stand.state = step(stand.state, inputs, h, stand.params)
        m = measure(stand.state, stand.params, stand.rng)
        acc_v += m.height_voltage_v
        acc_p += m.spring_pressure_gauge_pa
        acc_s += m.supply_pressure_gauge_pa
    rate = stand._rate_after()
    if rate != stand.inputs.weight_rate_n_s:
        stand.inputs = replace(stand.inputs, weight_rate_n_s=rate)
    stand.t_s += dt_s
    stand._avg = (acc_v / n, acc_p / n, acc_s / n)
    stand.pulses = [p for p in stand.pulses if p.end_s > stand.t_s]


def test_stand_advance_is_bit_identical_to_chunked_step_and_measure(sim_cfg: StandConfig) -> None:
    """The stand's fast path (one step_chunks, the ADC boxcar on batched normals) against the
    chunk-by-chunk loop: same states, same ADC averages, same noise stream; with the exciter,
    a pulse, a drain, valve commands, faults and odd period lengths."""
    a = SimulatedStand(sim_cfg, 80_000 * LB_N, seed=5)
    b = SimulatedStand(sim_cfg, 80_000 * LB_N, seed=5)
    x0 = a.state.valve_position
    dts = [0.004, 0.004, 0.0037, 0.035, 0.0, 0.004]
    for k in range(1_200):
        for s in (a, b):
            s.set_valve(x0 * (1.0 + 0.3 * math.sin(0.01 * k)), k < 1_000)
            if k == 10:
                s.set_exciter(2_000 * LB_N, 3.0)
                s.set_io(False, True, supply_isolation_open=True)
            if k == 50:
                s.add_pulse(5_000 * LB_N, 0.1)
            if k == 100:
                s.set_weight_ramp(-670 * LB_N, 60_000 * LB_N)
            if k == 400:
                s.set_exciter(500 * LB_N, 80.0)  # 20 samples per period: chunks < 1 ms
            if k == 600:
                s.faults.set("leak", s.params.bleed_coefficient_m2_s)
            if k == 800:
                s.set_io(True, False, supply_isolation_open=False)
        dt = dts[k % len(dts)]
        a.advance(dt)
        _reference_advance(b, dt)
        assert a._avg == b._avg
        assert _same_bits(a.state, b.state)
        assert a.t_s == b.t_s and a.inputs == b.inputs
    # the ADC's normals are b's next draws: the two generators are in step
    buf, i0 = a._normals(6)
    assert buf[i0 : i0 + 6] == b.rng.standard_normal(6).tolist()
    # a generator put in its place is used from then on
    a.rng = np.random.default_rng(11)
    buf, i0 = a._normals(3)
    assert buf[i0 : i0 + 3] == np.random.default_rng(11).standard_normal(3).tolist()


def test_pot_reading_dithers_at_rest(sim_cfg: StandConfig) -> None:
    """At rest the averaged potentiometer reading still moves from period to period (2 mV rms
    noise against 1.53 mV counts): a live sensor never repeats bit-identically for long, which
    is what the frozen-sensor detection relies on."""
    stand = SimulatedStand(sim_cfg, 41_500 * LB_N, seed=2)
    volts = []
    for _ in range(250):
        stand.advance(DT_S)
        volts.append(stand.sensed()[0])
    lsb_v = stand.params.pot_adc_full_scale_v / 2**stand.params.pot_adc_bits
    assert len(set(volts)) > 8  # the mean of 4 samples moves in quarter counts
    assert max(sum(1 for _ in g) for _, g in itertools.groupby(volts)) < 5
    assert np.std(volts) == pytest.approx(stand.params.pot_noise_rms_v / 2, rel=0.3)  # 4 samples
    assert max(volts) - min(volts) > 3 * lsb_v
