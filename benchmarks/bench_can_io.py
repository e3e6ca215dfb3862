"""Benchmark: per-cycle I/O cost through CAN versus direct, and lockstep speed with io: can.

Prints (figures, not a test):
* controller-side read + write per cycle: ``DirectIo`` and ``CanIo`` (real codec, python-can
  ``virtual`` bus, the simulated nodes answering), p50/p99 in µs, and their ratio;
* the simulated nodes' own cost per period (transmit + receive);
* lockstep speed of the 65 s drain scenario with ``io: direct`` and ``io: can`` at 250 Hz
  (target: ≥ 20× real time with CAN on this 2-core machine).

Run: ``.venv/bin/python benchmarks/bench_can_io.py``
"""

from __future__ import annotations

import dataclasses
import gc
import time
from pathlib import Path

import numpy as np

from airspring_rt.app.config_loader import load_config
from airspring_rt.app.lockstep import run_scenario
from airspring_rt.app.scenario import load_scenario
from airspring_rt.app.simrig import build_sim_can
from airspring_rt.io import Outputs
from sim_plant.model import balancing_valve_opening
from sim_plant.stand import DirectIo, SimulatedStand

ROOT = Path(__file__).resolve().parents[1]
N = 5000


def _pct(a: list[int]) -> tuple[float, float]:
    arr = np.asarray(a, dtype=float) / 1e3
    return float(np.percentile(arr, 50)), float(np.percentile(arr, 99))


def bench_io() -> dict[str, tuple[float, float]]:
    cfg = load_config(ROOT / "config" / "sim.yaml")
    period = cfg.control.period_ns
    pc = time.perf_counter_ns
    out: dict[str, tuple[float, float]] = {}

    st = SimulatedStand(cfg)
    x = balancing_valve_opening(st.params, st.state.pressure_abs_pa)
    outputs = Outputs(valve_opening=x, valve_enable=True, supply_isolation_open=True)
    d = DirectIo(st)
    times = []
    for k in range(N):
        t0 = pc()
        d.read(k * period)
        d.write(outputs, k * period)
        times.append(pc() - t0)
        st.advance(period * 1e-9)
    out["direct read+write"] = _pct(times)

    st = SimulatedStand(cfg)
    rig = build_sim_can(cfg, st)
    ctrl, nodes = [], []
    for k in range(N):
        t = k * period
        t0 = pc()
        rig.ecus.transmit(t)
        t1 = pc()
        rig.io.read(t)
        rig.io.write(outputs, t)
        t2 = pc()
        rig.ecus.receive(t)
        t3 = pc()
        ctrl.append(t2 - t1)
        nodes.append((t1 - t0) + (t3 - t2))
        st.advance(period * 1e-9)
    rig.close()
    out["CAN read+write (controller side)"] = _pct(ctrl)
    out["simulated nodes transmit+receive"] = _pct(nodes)
    return out


def bench_drain(io: str) -> float:
    scn = load_scenario(ROOT / "tests" / "scenarios" / "drain_feedforward.yaml")
    scn = dataclasses.replace(scn, io=io, duration_s=65.0)
    r = run_scenario(scn)
    return scn.duration_s / r.wall_s


def main() -> None:
    gc.collect()
    gc.freeze()
    res = bench_io()
    print("per-cycle I/O cost (this machine, one run)")
    for name, (p50, p99) in res.items():
        print(f"  {name:<36} p50 {p50:7.1f} us  p99 {p99:7.1f} us")
    ratio = res["CAN read+write (controller side)"][0] / res["direct read+write"][0]
    print(f"  CAN / direct (p50, controller side): {ratio:.1f}x")
    print("lockstep speed, 65 s drain at 250 Hz (simulated s per wall s)")
    for io in ("direct", "can"):
        print(f"  io: {io:<6} {bench_drain(io):6.1f}x real time")


if __name__ == "__main__":
    main()
