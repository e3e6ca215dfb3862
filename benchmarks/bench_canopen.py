"""Benchmark: the CANopen port against the DBC port, same plant, same lockstep transport.

Prints (figures, not a test):
* controller-side read + write per cycle through ``CanIo`` (DBC frame map) and ``CanopenIo``
  (node table, catalogue CiA 401 modules), p50/p99 in µs, interleaved in blocks of 250 cycles
  so that a stall of this shared machine lands in both, and their ratio;
* bus load per control period: frames and bits on the wire (classic CAN 2.0A: 47 + 8·DLC bits
  without stuffing, the worst-case stuffing on top), over the same periods, at the configured
  bit rate;
* with ``--drain``: the paper's full 110 s drain through CANopen against ``io: direct`` (max
  height difference, lockstep speed), which CI runs for 30 s only;
* with ``--safety``: every safety scenario (``tests/scenarios/safety``) through direct, the DBC
  path and CANopen: whether each meets its ``expect`` (the safety suite's own check), its final
  state, its trips and max |Δh| against direct and against the DBC path (``--no-dbc``: direct
  only). CI runs 8 of them through CANopen.

Run: ``.venv/bin/python benchmarks/bench_canopen.py [--drain] [--safety]``
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import sys
import time
from pathlib import Path
from typing import Any

import can
import numpy as np

from airspring_rt.app.config_loader import load_config
from airspring_rt.app.lockstep import run_scenario
from airspring_rt.app.scenario import load_scenario
from airspring_rt.app.simrig import build_sim_can
from airspring_rt.io import Outputs
from drivers.inprocess_bus import InProcessBus
from sim_plant.model import balancing_valve_opening
from sim_plant.stand import SimulatedStand

ROOT = Path(__file__).resolve().parents[1]
BLOCK = 250
BLOCKS = 20


class Tap:
    """A listening end on the rig's in-process channel: every frame anyone sends."""

    def __init__(self, channel: str) -> None:
        self.bus = InProcessBus(channel)
        self.frames = 0
        self.bits = 0
        self.bits_stuffed = 0

    def drain(self) -> None:
        while (msg := self.bus.recv(0.0)) is not None:
            n = len(msg.data)
            self.frames += 1
            self.bits += 47 + 8 * n
            self.bits_stuffed += 47 + 8 * n + (34 + 8 * n - 1) // 4


def _rig(cfg_name: str) -> tuple[Any, Tap, Outputs]:
    cfg = load_config(ROOT / "config" / cfg_name)
    st = SimulatedStand(cfg)
    rig = build_sim_can(cfg, st, transport="inprocess")
    tap = Tap(rig.channel)
    x = balancing_valve_opening(st.params, st.state.pressure_abs_pa)
    out = Outputs(valve_opening=x, valve_enable=True, supply_isolation_open=True)
    return rig, tap, out


def bench_io() -> None:
    rigs = {"dbc": _rig("sim.yaml"), "canopen": _rig("sim-canopen.yaml")}
    period = 4_000_000
    pc = time.perf_counter_ns
    t = {name: 0 for name in rigs}
    times: dict[str, list[int]] = {name: [] for name in rigs}
    for name, (rig, tap, out) in rigs.items():  # warm up: nodes operational
        for _ in range(100):
            rig.before_cycle(t[name])
            rig.io.read(t[name])
            rig.io.write(out, t[name])
            rig.after_cycle(t[name], "disarmed", "standby")
            rig.stand.advance(period * 1e-9)
            t[name] += period
        tap.drain()
        tap.frames = tap.bits = tap.bits_stuffed = 0
    gc.disable()
    try:
        for _ in range(BLOCKS):
            for name, (rig, tap, out) in rigs.items():
                for _ in range(BLOCK):
                    now = t[name]
                    rig.before_cycle(now)
                    t0 = pc()
                    m = rig.io.read(now)
                    rig.io.write(out, now)
                    times[name].append(pc() - t0)
                    rig.after_cycle(now, "disarmed", "standby")
                    rig.stand.advance(period * 1e-9)
                    t[name] += period
                    tap.drain()
                assert m.nodes_ok, (name, m)
    finally:
        gc.enable()
    n = BLOCK * BLOCKS
    cfg = rigs["dbc"][0].stand.cfg
    rate = cfg.can.bitrate_bps
    res = {}
    for name, (rig, tap, _out) in rigs.items():
        arr = np.asarray(times[name], dtype=float) / 1e3
        p50, p99 = float(np.percentile(arr, 50)), float(np.percentile(arr, 99))
        fpp = tap.frames / n
        load = tap.bits / n / (period * 1e-9 * rate)
        load_s = tap.bits_stuffed / n / (period * 1e-9 * rate)
        res[name] = (p50, p99, fpp, load, load_s)
        print(
            f"{name:8s} read+write p50 {p50:7.1f} µs  p99 {p99:7.1f} µs   "
            f"{fpp:5.2f} frames/period  bus load {100 * load:5.1f} % "
            f"({100 * load_s:5.1f} % worst-case stuffing) at {rate // 1000} kbit/s"
        )
        rig.close()
        tap.bus.shutdown()
    print(
        f"canopen/dbc: cost p50 {res['canopen'][0] / res['dbc'][0]:.2f}x, "
        f"p99 {res['canopen'][1] / res['dbc'][1]:.2f}x; bus load "
        f"{res['canopen'][3] / res['dbc'][3]:.2f}x  ({n} cycles each, interleaved)"
    )


def bench_drain() -> None:
    from tests.conftest import canopen_cfg

    scn = load_scenario(ROOT / "tests" / "scenarios" / "drain.yaml")
    t0 = time.perf_counter()
    d = run_scenario(dataclasses.replace(scn, io="direct"))
    t1 = time.perf_counter()
    c = run_scenario(
        dataclasses.replace(scn, io="can", cfg=dataclasses.replace(scn.cfg, can=canopen_cfg().can))
    )
    t2 = time.perf_counter()
    diff = float(np.max(np.abs(c.columns["true_height_m"] - d.columns["true_height_m"])))
    print(
        f"drain 110 s: canopen vs direct max |dh| {diff / 0.0254:.2e} in, finals equal "
        f"{c.final == d.final}; lockstep {scn.duration_s / (t1 - t0):.1f}x (direct) "
        f"{scn.duration_s / (t2 - t1):.1f}x (canopen) real time"
    )


def bench_safety(with_dbc: bool = True) -> None:
    import tests.test_safety_scenarios as safety
    from tests.invariants import Invariants
    from tests.test_canopen_scenarios import through_canopen

    rows = []
    by_length = sorted(
        safety.SCENARIOS, key=lambda n: load_scenario(safety.SAFETY / n).duration_s
    )  # shortest first: a run cut short still reports the most scenarios
    for name in by_length:
        scn = load_scenario(safety.SAFETY / name)
        runs: dict[str, Any] = {}
        for path in ("direct", "can", "canopen") if with_dbc else ("direct", "canopen"):
            if path == "direct" and name in safety.CAN_ONLY:
                continue
            if path == "canopen" and name in safety.CAN_ONLY:
                continue  # the rogue senders speak the DBC frame map
            sc = through_canopen(scn) if path == "canopen" else dataclasses.replace(scn, io=path)
            inv = Invariants()
            r = run_scenario(sc, observers=(inv,))
            safety._CACHE[(name, path)] = (r, inv)
            try:
                safety.test_safety_scenario(name, path)
                ok = "meets"
            except AssertionError as exc:
                ok = f"FAILS ({str(exc)[:80]})"
            runs[path] = (r, ok)
        if "canopen" not in runs:
            continue
        c, ok = runs["canopen"]
        d = runs["direct"][0]
        b = runs["can"][0] if "can" in runs else c
        trips = [e["name"] for e in c.events if e["kind"] == "trip"]
        dbc_trips = [e["name"] for e in b.events if e["kind"] == "trip"]
        direct_trips = [e["name"] for e in d.events if e["kind"] == "trip"]
        h = c.columns["true_height_m"]
        dh = float(np.max(np.abs(h - d.columns["true_height_m"])))
        dh_b = float(np.max(np.abs(h - b.columns["true_height_m"])))
        rows.append(
            (name, ok, c.final == d.final, trips == dbc_trips, trips == direct_trips, dh, dh_b)
        )
        print(
            f"{name:40s} canopen {ok:8s} final==direct {c.final == d.final!s:5s} "
            + (f"trips==dbc {trips == dbc_trips!s:5s} " if with_dbc else "")
            + f"trips==direct {trips == direct_trips!s:5s} max|dh| {dh / 0.0254:.1e} in"
            + (f" (DBC path {dh_b / 0.0254:.1e} in)" if with_dbc else ""),
            flush=True,
        )
    n = len(rows)
    print(
        f"{n} scenarios through CANopen: {sum(r[1] == 'meets' for r in rows)} meet their "
        f"expectations, {sum(r[2] for r in rows)} end as direct, "
        + (f"{sum(r[3] for r in rows)} trip as the DBC path, " if with_dbc else "")
        + f"{sum(r[4] for r in rows)} as direct, "
        f"{sum(r[5] < 1e-4 * 0.0254 for r in rows)} within 1e-4 in of direct"
        + (
            f", {sum(r[6] < 1e-4 * 0.0254 for r in rows)} within 1e-4 in of the DBC path"
            if with_dbc
            else ""
        )
    )


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--drain", action="store_true", help="also the full 110 s drain")
    ap.add_argument("--safety", action="store_true", help="also every safety scenario")
    ap.add_argument("--no-io", action="store_true", help="skip the per-cycle figures")
    ap.add_argument("--no-dbc", action="store_true", help="--safety: direct and CANopen only")
    args = ap.parse_args()
    print(f"python-can {can.__version__}")
    sys.path.insert(0, str(ROOT))
    if not args.no_io:
        bench_io()
    if args.drain:
        bench_drain()
    if args.safety:
        bench_safety(with_dbc=not args.no_dbc)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
