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
"""

from __future__ import annotations

import argparse
import itertools
import math
import platform
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

from airspring_rt.app.config_loader import load_config
from sim_plant.model import (
    PlantInputs,
    PlantParams,
    PlantState,
    _actuator_step,
    default_inputs,
    initial_state,
    make_derivatives,
    plant_params_from_config,
    step,
    volume_m3,
)

ROOT = Path(__file__).resolve().parents[1]
LB_N = 4.4482216152605
IN_M = 0.0254
DT_S = 0.004
WEIGHT_N = 41_500 * LB_N
PULSE_N = 5_000 * LB_N
DRAIN_N_S = -670 * LB_N
#: Input-change instants (s); inputs are constant between them.
EVENTS_S = (0.5, 5.0, 25.0, 30.0)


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


def per_call_cost_us(p: PlantParams, n: int = 20_000) -> dict[str, float]:
    """Mean wall time of one step(dt = 4 ms) call in three regimes."""
    cases: dict[str, tuple[PlantState, PlantInputs]] = {}
    s = initial_state(p, WEIGHT_N)
    cases["at height, bleed open, valve balancing"] = (s, default_inputs(p, s.valve_position))
    sealed = replace(s, valve_position=0.0, valve_actuator_position=0.0, velocity_m_s=0.01)
    cases["sealed spring, bouncing"] = (sealed, replace(default_inputs(p), bleed_open=False))
    rest = replace(initial_state(p, WEIGHT_N, "on_stops"), velocity_m_s=-0.05)
    cases["on the lower stop, vented"] = (rest, default_inputs(p))
    costs = {}
    for name, (state0, inp) in cases.items():
        state = state0
        t0 = time.perf_counter()
        for _ in range(n):
            state = step(state, inp, DT_S, p)
        costs[name] = (time.perf_counter() - t0) / n * 1e6
    return costs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds")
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
    print()
    print("one step(dt = 4 ms) call, 1 ms sub-steps:")
    for name, us in per_call_cost_us(p).items():
        print(f"  {name:<40} {us:7.1f} us  ({DT_S * 1e6 / us:5.0f}x real time)")


if __name__ == "__main__":
    main()
