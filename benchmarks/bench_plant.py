"""Plant-model speed and accuracy: sim_plant.model.step (fixed-step RK4 with sub-steps) against
the same right-hand side integrated by scipy's solve_ivp. Prints figures; not a test.

    .venv/bin/python benchmarks/bench_plant.py [--seconds 60] [--restart-seconds 5]

Scenario (41,500 lb, config/sim.yaml, bleed open, 250 Hz input grid): a 5,000 lbf force pulse
for 0.5 s (bounce), a 670 lb/s drain from 5 to 25 s (the vehicle rides up onto the upper stop),
the valve held at the opening that balanced the bleed until 30 s and then shut (the spring
vents and the vehicle comes down onto the lower stop). Errors are the largest |h − h_ref| on
the 4 ms grid; the reference is DOP853 at rtol 1e-12 on the same right-hand side, cross-checked
against RK4 at 1/64 ms sub-steps.

solve_ivp integrates y = (h, ḣ, M, K, a, W): the plant's own ``make_derivatives`` for the first
four, the positioner lag/rate limit as an ODE for a (the config has no deadband or backlash, so
the stem is a), and dW/dt = rate. It runs segment by segment between the few input changes (its
best case: inputs known in advance), and — how a lock-step closed loop would have to use it —
restarted every 4 ms ("per-period restarts").

Speed against the code before the fast kernel, in the same run: ``legacy_step`` below is the
old ``step`` verbatim (the ``make_derivatives`` closure and ``_rk4`` per sub-step, a
``PlantState`` per call) and ``legacy_advance`` the old ``SimulatedStand.advance`` (a ``step``
and a ``measure`` per 1 ms chunk); both are checked to give the same bits as the new code.
``--lockstep`` also runs ``tests/scenarios/drain_feedforward.yaml`` through the lockstep runner
with either advance (needs a working core). ``--speed-only`` skips the accuracy study.
"""

from __future__ import annotations

import argparse
import gc
import itertools
import math
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from airspring_rt.app.config_loader import load_config
from sim_plant.model import (
    PlantInputs,
    PlantParams,
    PlantState,
    _actuator_step,
    _ramp_weight,
    _rk4,
    _split_at_contact_edges,
    _zone,
    default_inputs,
    initial_state,
    make_derivatives,
    measure,
    plant_params_from_config,
    step,
    volume_m3,
)
from sim_plant.stand import SimulatedStand

ROOT = Path(__file__).resolve().parents[1]
LB_N = 4.4482216152605
IN_M = 0.0254
DT_S = 0.004
WEIGHT_N = 41_500 * LB_N
PULSE_N = 5_000 * LB_N
DRAIN_N_S = -670 * LB_N
#: Input-change instants (s); inputs are constant between them.
EVENTS_S = (0.5, 5.0, 25.0, 30.0)


# ---------------------------------------------------------------------------------------------
# The code before the fast kernel, kept to measure against in the same run


def legacy_substep_limit_s(params: PlantParams, weight_n: float) -> float:
    m = max(weight_n, params.weight_floor_n) / params.gravity_m_s2
    rate = (
        math.sqrt(params.stop_stiffness_n_m / m)
        + (params.stop_damping_n_s_per_m + params.sidewall_damping_n_s_per_m) / m
    )
    rate += (
        params.gamma
        * params.rt_m2_s2
        * params.relief_capacity_kg_s
        / (params.volume_design_m3 * params.relief_full_open_overpressure_pa)
    )
    return min(params.max_step_s, 0.5 / rate)


def legacy_step(
    state: PlantState, inputs: PlantInputs, dt_s: float, params: PlantParams
) -> PlantState:
    """sim_plant.model.step before the fast kernel, verbatim."""
    if dt_s <= 0.0:
        if dt_s == 0.0:
            return state
        raise ValueError(f"dt_s must not be negative, got {dt_s}")
    W = state.weight_n
    floor = params.weight_floor_n
    rate = inputs.weight_rate_n_s
    target = inputs.weight_target_n
    w_end = _ramp_weight(W, rate * dt_s, target, floor)
    dt_lim = legacy_substep_limit_s(params, min(W, w_end))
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


def legacy_advance(self: SimulatedStand, dt_s: float) -> None:
    """SimulatedStand.advance before the fast kernel: a step and a measure per chunk."""
    self._apply_faults()
    n = max(1, math.ceil(dt_s / self._chunk_s() - 1e-9))
    h = dt_s / n
    acc_v = acc_p = acc_s = 0.0
    inputs = self.inputs
    for i in range(n):
        force = self._external_force(self.t_s + (i + 0.5) * h)
        if force != inputs.excitation_force_n:
            inputs = replace(inputs, excitation_force_n=force)
        self.state = legacy_step(self.state, inputs, h, self.params)
        s = measure(self.state, self.params, self.rng)
        acc_v += s.height_voltage_v
        acc_p += s.spring_pressure_gauge_pa
        acc_s += s.supply_pressure_gauge_pa
    rate = self._rate_after()
    if rate != self.inputs.weight_rate_n_s:
        self.inputs = replace(self.inputs, weight_rate_n_s=rate)
    self.t_s += dt_s
    self._avg = (acc_v / n, acc_p / n, acc_s / n)
    self.pulses = [p for p in self.pulses if p.end_s > self.t_s]


def scenario_inputs(t_s: float, base: PlantInputs, balance: float) -> PlantInputs:
    """Inputs for the grid interval starting at t_s."""
    return replace(
        base,
        excitation_force_n=PULSE_N if t_s < 0.5 else 0.0,
        weight_rate_n_s=DRAIN_N_S if 5.0 <= t_s < 25.0 else 0.0,
        valve_command=balance if t_s < 30.0 else 0.0,
    )


@dataclass
class Result:
    name: str
    substep: str
    heights_m: np.ndarray
    wall_s: float
    sim_s: float


def run_step(p: PlantParams, seconds: float, name: str, substep: str) -> Result:
    s = initial_state(p, WEIGHT_N)
    base = default_inputs(p, s.valve_position)
    balance = s.valve_position
    n = round(seconds / DT_S)
    inputs = [scenario_inputs(i * DT_S, base, balance) for i in range(n)]
    out = np.empty(n + 1)
    out[0] = s.height_m
    t0 = time.perf_counter()
    for i in range(n):
        s = step(s, inputs[i], DT_S, p)
        out[i + 1] = s.height_m
    wall = time.perf_counter() - t0
    return Result(name, substep, out, wall, seconds)


def run_semi_implicit_euler(p: PlantParams, seconds: float, substeps: int) -> Result:
    """Symplectic (semi-implicit) Euler on the same right-hand side: v first, then h with the
    new v; M, K explicit. Same valve and weight handling as step()."""
    s = initial_state(p, WEIGHT_N)
    base = default_inputs(p, s.valve_position)
    balance = s.valve_position
    n = round(seconds / DT_S)
    hs = DT_S / substeps
    tau = p.valve_actuator_time_constant_s
    decay = math.exp(-hs / tau)
    h, v, m_air = s.height_m, s.velocity_m_s, s.air_mass_kg
    k_gas = s.pressure_abs_pa * (volume_m3(h, p) / m_air) ** p.gamma
    a, x, w = s.valve_actuator_position, s.valve_position, s.weight_n
    out = np.empty(n + 1)
    out[0] = h
    char = p.valve.characteristic_fraction
    t0 = time.perf_counter()
    for i in range(n):
        inp = scenario_inputs(i * DT_S, base, balance)
        rhs = make_derivatives(p, inp)
        for _ in range(substeps):
            a, x = _actuator_step(
                a, x, inp.valve_command, decay, p.valve_actuator_rate_limit_per_s * hs, 0.0, 0.0
            )
            _, acc, dm, dk = rhs(h, v, m_air, k_gas, w, char(x))
            v += hs * acc
            h += hs * v
            m_air += hs * dm
            k_gas += hs * dk
            w += hs * inp.weight_rate_n_s
        out[i + 1] = h
    wall = time.perf_counter() - t0
    return Result("semi-implicit Euler", f"{hs * 1e3:g} ms", out, wall, seconds)


def _ivp_rhs(p: PlantParams, inp: PlantInputs) -> Callable[[float, np.ndarray], list[float]]:
    rhs = make_derivatives(p, inp)
    char = p.valve.characteristic_fraction
    tau = p.valve_actuator_time_constant_s
    rate = p.valve_actuator_rate_limit_per_s
    u = inp.valve_command
    target = -0.1 if u <= 0.0 else (1.1 if u >= 1.0 else u)  # tight shut-off overdrive
    w_rate = inp.weight_rate_n_s

    def f(t: float, y: np.ndarray) -> list[float]:
        h, v, m_air, k_gas, a, w = (float(q) for q in y)
        da = min(rate, max(-rate, (target - a) / tau))
        if (a <= 0.0 and da < 0.0) or (a >= 1.0 and da > 0.0):
            da = 0.0
        x = min(1.0, max(0.0, a))
        dh, dv, dm, dk = rhs(h, v, m_air, k_gas, w, char(x))
        return [dh, dv, dm, dk, da, w_rate]

    return f


def run_ivp(
    p: PlantParams,
    seconds: float,
    method: str,
    rtol: float,
    restart_every_period: bool = False,
) -> Result:
    s = initial_state(p, WEIGHT_N)
    base = default_inputs(p, s.valve_position)
    balance = s.valve_position
    k0 = s.pressure_abs_pa * (volume_m3(s.height_m, p) / s.air_mass_kg) ** p.gamma
    y = np.array(
        [s.height_m, 0.0, s.air_mass_kg, k0, s.valve_actuator_position, s.weight_n], dtype=float
    )
    scale = np.array([0.2, 0.1, 0.5, k0, 1.0, WEIGHT_N])
    n = round(seconds / DT_S)
    grid = np.arange(n + 1) * DT_S
    out = np.empty(n + 1)
    out[0] = y[0]
    if restart_every_period:
        bounds = [(i, i + 1) for i in range(n)]
    else:
        cuts = [0] + [round(e / DT_S) for e in EVENTS_S if e < seconds] + [n]
        bounds = list(itertools.pairwise(cuts))
    t0 = time.perf_counter()
    for i0, i1 in bounds:
        inp = scenario_inputs(i0 * DT_S, base, balance)
        sol = solve_ivp(
            _ivp_rhs(p, inp),
            (grid[i0], grid[i1]),
            y,
            method=method,
            t_eval=grid[i0 + 1 : i1 + 1],
            rtol=rtol,
            atol=rtol * scale,
        )
        if not sol.success:
            raise RuntimeError(sol.message)
        out[i0 + 1 : i1 + 1] = sol.y[0]
        y = sol.y[:, -1]
    wall = time.perf_counter() - t0
    label = f"solve_ivp {method}" + (
        f" 4 ms restarts, {seconds:g} s" if restart_every_period else ""
    )
    return Result(label, f"rtol {rtol:g}", out, wall, seconds)


def itertools_pairwise(xs: list[int]) -> list[tuple[int, int]]:
    return list(itertools.pairwise(xs))


def _best_of(fn: Callable[[], float], repeats: int) -> float:
    return min(fn() for _ in range(repeats))


def per_call_cost_us(
    p: PlantParams, n: int = 5_000, repeats: int = 5
) -> dict[str, tuple[float, float]]:
    """Wall time of one step(dt = 4 ms) call in three regimes, (new, legacy) in µs: best of
    ``repeats`` interleaved runs of ``n`` calls (the machine stalls the guest now and then)."""
    cases: dict[str, tuple[PlantState, PlantInputs]] = {}
    s = initial_state(p, WEIGHT_N)
    cases["at height, bleed open, valve balancing"] = (s, default_inputs(p, s.valve_position))
    sealed = replace(s, valve_position=0.0, valve_actuator_position=0.0, velocity_m_s=0.01)
    cases["sealed spring, bouncing"] = (sealed, replace(default_inputs(p), bleed_open=False))
    rest = replace(initial_state(p, WEIGHT_N, "on_stops"), velocity_m_s=-0.05)
    cases["on the lower stop, vented"] = (rest, default_inputs(p))

    def timed(fn: Callable[..., PlantState], state0: PlantState, inp: PlantInputs) -> float:
        state = state0
        gc.disable()
        t0 = time.perf_counter()
        for _ in range(n):
            state = fn(state, inp, DT_S, p)
        wall = time.perf_counter() - t0
        gc.enable()
        return wall / n * 1e6

    costs = {}
    for name, (state0, inp) in cases.items():
        a, b = state0, state0
        for _ in range(500):
            a, b = step(a, inp, DT_S, p), legacy_step(b, inp, DT_S, p)
            assert a == b, "step and legacy_step disagree"
        new = old = math.inf
        for _ in range(repeats):
            new = min(new, timed(step, state0, inp))
            old = min(old, timed(legacy_step, state0, inp))
        costs[name] = (new, old)
    return costs


def _drain_stand(cfg: Any, exciter: bool) -> tuple[SimulatedStand, float]:
    """80,000 lb at height, draining at 670 lb/s towards 20,000 lb, the exciter on or off."""
    st = SimulatedStand(cfg, 80_000 * LB_N, "at_height", seed=1)
    st.set_io(False, exciter, supply_isolation_open=True)
    if exciter:
        st.set_exciter(1_000 * LB_N, 2.0)
    st.set_weight_ramp(DRAIN_N_S, 20_000 * LB_N)
    return st, st.state.valve_position


def per_period_cost_us(
    cfg: Any, n: int = 5_000, repeats: int = 5
) -> dict[str, tuple[float, float]]:
    """Wall time of one SimulatedStand.advance(4 ms) — what lockstep pays for the plant per
    period — (new, legacy) in µs, best of ``repeats`` interleaved runs of ``n`` periods. The
    valve command changes every period, as under the controller."""

    def timed(adv: Callable[[SimulatedStand, float], None], exciter: bool) -> float:
        st, x0 = _drain_stand(cfg, exciter)
        gc.disable()
        t0 = time.perf_counter()
        for k in range(n):
            st.set_valve(x0 * (1.0 + 0.05 * math.sin(0.01 * k)), True)
            adv(st, DT_S)
        wall = time.perf_counter() - t0
        gc.enable()
        return wall / n * 1e6

    costs = {}
    for exciter in (False, True):
        a, x0 = _drain_stand(cfg, exciter)
        b, _ = _drain_stand(cfg, exciter)
        for k in range(500):
            for st in (a, b):
                st.set_valve(x0 * (1.0 + 0.05 * math.sin(0.01 * k)), True)
            a.advance(DT_S)
            legacy_advance(b, DT_S)
            assert a.state == b.state and a._avg == b._avg, "advance and legacy disagree"
        new = old = math.inf
        for _ in range(repeats):
            new = min(new, timed(SimulatedStand.advance, exciter))
            old = min(old, timed(legacy_advance, exciter))
        costs["drain, 670 lb/s, exciter " + ("on (2 Hz)" if exciter else "off")] = (new, old)
    return costs


def lockstep_speed(repeats: int = 2) -> list[tuple[str, float, float, float]]:
    """tests/scenarios/drain_feedforward.yaml through the lockstep runner (io: direct, not
    recorded) with the new and the legacy advance, alternately: (which, × real time, µs per
    cycle, of which the plant µs per period). Checks that the runs agree."""
    from airspring_rt.app import lockstep
    from airspring_rt.app.scenario import load_scenario

    scn = load_scenario(ROOT / "tests" / "scenarios" / "drain_feedforward.yaml")
    new_advance = SimulatedStand.advance
    plant = [0.0]

    def timed(adv: Callable[[SimulatedStand, float], None]) -> Callable[..., None]:
        def run(self: SimulatedStand, dt_s: float) -> None:
            t0 = time.perf_counter()
            adv(self, dt_s)
            plant[0] += time.perf_counter() - t0

        return run

    out = []
    columns: dict[str, Any] = {}
    try:
        for _ in range(repeats):
            for name, adv in (("new", new_advance), ("legacy", legacy_advance)):
                SimulatedStand.advance = timed(adv)  # type: ignore[method-assign]
                plant[0] = 0.0
                t0 = time.perf_counter()
                r = lockstep.run_scenario(scn)
                wall = time.perf_counter() - t0
                out.append(
                    (name, scn.duration_s / wall, wall / r.cycles * 1e6, plant[0] / r.cycles * 1e6)
                )
                columns[name] = r.columns
    finally:
        SimulatedStand.advance = new_advance  # type: ignore[method-assign]
    for c, col in columns["new"].items():
        if c != "exec_ns" and not np.array_equal(col, columns["legacy"][c], equal_nan=True):
            raise AssertionError(f"lockstep column {c} differs between the two advances")
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds")
    ap.add_argument("--speed-only", action="store_true", help="skip the accuracy study")
    ap.add_argument("--lockstep", action="store_true", help="also time the lockstep drain scenario")
    ap.add_argument(
        "--restart-seconds",
        type=float,
        default=5.0,
        help="simulated seconds for the solve_ivp per-period-restart runs",
    )
    args = ap.parse_args()
    cfg = load_config(ROOT / "config" / "sim.yaml")
    p = replace(plant_params_from_config(cfg), max_step_s=1e-3)
    T = args.seconds

    print(f"python {platform.python_version()} on {platform.machine()} ({platform.processor()})")
    speed_report(cfg, p, args.lockstep)
    if args.speed_only:
        return
    print()
    print(f"scenario: {T:g} s at dt = {DT_S * 1e3:g} ms, 41,500 lb, bounce + drain + vent")
    ref = run_ivp(p, T, "DOP853", 1e-12)
    fine = run_step(replace(p, max_step_s=1e-3 / 64), T, "plant.step RK4", "1/64 ms")
    print(
        f"reference DOP853 rtol 1e-12: {ref.wall_s:.1f} s wall; "
        f"RK4 at 1/64 ms differs from it by {np.max(np.abs(fine.heights_m - ref.heights_m)):.2e} m"
    )
    d = ref.heights_m - p.design_height_m
    print(
        f"trajectory: Δh from {d.min() / IN_M:+.3f} to {d.max() / IN_M:+.3f} in "
        f"(stops at ±{p.stop_travel_m / IN_M:g} in)"
    )

    results: list[Result] = []
    for ms in (0.25, 1.0, 2.0, 4.0):
        results.append(
            run_step(replace(p, max_step_s=ms * 1e-3), T, "plant.step RK4", f"{ms:g} ms")
        )
    results.append(run_semi_implicit_euler(p, T, 4))
    results.append(run_semi_implicit_euler(p, T, 40))
    ours = next(r for r in results if r.substep == "1 ms")
    err_ours = float(np.max(np.abs(ours.heights_m - ref.heights_m)))

    matched: dict[str, Result] = {}
    for method in ("RK45", "LSODA"):
        for rtol in (1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11):
            r = run_ivp(p, T, method, rtol)
            results.append(r)
            err = float(np.max(np.abs(r.heights_m - ref.heights_m)))
            if err <= err_ours and method not in matched:
                matched[method] = r
    for method, r in list(matched.items()):
        rtol = float(r.substep.split()[-1])
        Tr = min(args.restart_seconds, T)
        rr = run_ivp(p, Tr, method, rtol, restart_every_period=True)
        results.append(rr)
        matched[method + " restarts"] = rr

    print()
    hdr = (
        f"{'method':<38} {'step / tol':>14} {'max |Δh| err':>14} {'wall s':>8} {'sim s/wall s':>13}"
    )
    print(hdr)
    print("-" * len(hdr))
    for r in results:
        n = len(r.heights_m)
        err = float(np.max(np.abs(r.heights_m - ref.heights_m[:n])))
        print(
            f"{r.name:<38} {r.substep:>14} {err:>11.2e} m {r.wall_s:>8.2f} "
            f"{r.sim_s / r.wall_s:>13.0f}"
        )
    print()
    print(
        f"plant.step at 1 ms sub-steps: max height error {err_ours:.2e} m "
        f"({err_ours / IN_M:.2e} in), {ours.sim_s / ours.wall_s:.0f}x real time"
    )
    for method, r in matched.items():
        ratio = (ours.sim_s / ours.wall_s) / (r.sim_s / r.wall_s)
        print(
            f"  speed ratio plant.step / solve_ivp {method:<15} at {r.substep:<11} "
            f"(first rtol whose error ≤ ours): {ratio:.1f}"
        )
    for method in ("RK45", "LSODA"):
        if method not in matched:
            print(f"  solve_ivp {method}: no rtol down to 1e-11 reached our error")


def speed_report(cfg: Any, p: PlantParams, lockstep: bool) -> None:
    print("one step(dt = 4 ms) call, 1 ms sub-steps (best of 5; legacy = the code before):")
    for name, (us, old) in per_call_cost_us(p).items():
        print(
            f"  {name:<40} {us:6.1f} us  legacy {old:6.1f} us  ratio {old / us:4.2f}  "
            f"({DT_S * 1e6 / us:4.0f}x real time)"
        )
    print("one SimulatedStand.advance(4 ms): 4 chunks, 4 ADC samples (best of 5):")
    for name, (us, old) in per_period_cost_us(cfg).items():
        print(f"  {name:<40} {us:6.1f} us  legacy {old:6.1f} us  ratio {old / us:4.2f}")
    if lockstep:
        print("lockstep, drain_feedforward.yaml, io: direct, not recorded:")
        try:
            runs = lockstep_speed()
        except Exception as exc:  # the core may be mid-rewrite
            print(f"  not run: {type(exc).__name__}: {exc}")
            return
        for name, speed, cycle_us, plant_us in runs:
            print(
                f"  {name:<7} {speed:5.1f}x real time, {cycle_us:6.1f} us per cycle, plant "
                f"{plant_us:5.1f} us, the rest {cycle_us - plant_us:5.1f} us"
            )


if __name__ == "__main__":
    main()
