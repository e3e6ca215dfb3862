"""Benchmark: execution time of the control cycle and lockstep simulation speed.

Prints (not a test; the machine is shared and noisy, so the figures are distributions):
* the core's execution time per cycle (controller + supervisor + report, with a do-nothing
  I/O port) and the whole lockstep step with the direct plant (cycle + plant advance), p50/p99;
* lockstep speed (simulated seconds per wall second) of the 60 s drain at 250 Hz and 1 kHz.

Run: ``.venv/bin/python benchmarks/bench_cycle.py``
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from airspring_rt.app.config_loader import load_config
from airspring_rt.app.lockstep import run_scenario
from airspring_rt.app.scenario import load_scenario
from airspring_rt.cycle import Command, CommandKind, ControlCycle, Mode
from airspring_rt.io import Measurements, Outputs
from sim_plant.stand import DirectIo, SimulatedStand

ROOT = Path(__file__).resolve().parents[1]


class _FixedIo:
    """An I/O port that does nothing: isolates the core's own cost."""

    def __init__(self, m: Measurements) -> None:
        self.m = m

    def read(self, now_ns: int) -> Measurements:
        return self.m

    def write(self, outputs: Outputs, now_ns: int) -> None:
        del outputs, now_ns


def _pct(a: list[int]) -> tuple[float, float]:
    arr = np.asarray(a, dtype=float) / 1e3
    return float(np.percentile(arr, 50)), float(np.percentile(arr, 99))


def bench_core(n: int = 20_000) -> tuple[float, float]:
    cfg = load_config(ROOT / "config" / "sim.yaml")
    stand = SimulatedStand(cfg)
    m = DirectIo(stand).read(0)
    cyc = ControlCycle(cfg, _FixedIo(m), time.perf_counter_ns)
    cyc.run(0, [Command(CommandKind.ARM), Command(CommandKind.MODE, mode=Mode.TYPE1)])
    period = cfg.control.period_ns
    times = []
    for k in range(1, n):
        t0 = time.perf_counter_ns()
        cyc.run(k * period)
        times.append(time.perf_counter_ns() - t0)
    return _pct(times)


def bench_lockstep_step(n: int = 5_000) -> tuple[float, float]:
    cfg = load_config(ROOT / "config" / "sim.yaml")
    stand = SimulatedStand(cfg)
    cyc = ControlCycle(cfg, DirectIo(stand), time.perf_counter_ns)
    cyc.run(0, [Command(CommandKind.ARM), Command(CommandKind.MODE, mode=Mode.TYPE1)])
    period = cfg.control.period_ns
    times = []
    for k in range(1, n):
        t0 = time.perf_counter_ns()
        cyc.run(k * period)
        stand.advance(period * 1e-9)
        times.append(time.perf_counter_ns() - t0)
    return _pct(times)


def bench_drain_speed(rate_hz: float) -> float:
    scn = load_scenario(ROOT / "tests" / "scenarios" / "drain_feedforward.yaml")
    cfg = load_config(
        ROOT / "config" / "sim.yaml",
        {"bleed.nozzle_coefficient": "3.2e-4 in^2/s", "control.loop_rate": f"{rate_hz} Hz"},
    )
    scn = dataclasses.replace(scn, cfg=cfg, duration_s=65.0)
    r = run_scenario(scn)
    return scn.duration_s / r.wall_s


def main() -> None:
    c50, c99 = bench_core()
    s50, s99 = bench_lockstep_step()
    print("control cycle execution time (this machine, one run)")
    print(f"  core (controller+supervisor+report, null I/O): p50 {c50:7.1f} us  p99 {c99:7.1f} us")
    print(f"  lockstep step (cycle + direct plant advance):  p50 {s50:7.1f} us  p99 {s99:7.1f} us")
    print("lockstep speed, 65 s drain scenario (simulated s per wall s)")
    for hz in (250.0, 1000.0):
        print(f"  {hz:6.0f} Hz: {bench_drain_speed(hz):6.1f}x real time")


if __name__ == "__main__":
    main()
