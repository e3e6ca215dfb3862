"""Benchmark: what a configuration swap costs the loop process (issue 11: a SIGHUP reload or a
PARAM_SET used to build a new ControlCycle inside the loop thread, 16-18 ms). Now the I/O
process builds and validates the cycle and sends it pickled through the ring. The loop used
to unpickle it when it drained its inbound ring, inside whichever period that was, armed
included; now the ring carries the pickled bytes and the loop unpickles them only at the swap,
between cycles while disarmed. This prints the build and the pickle (I/O side), the drain of
the message (loop side, any period: the bytes only) and the unpickle at the swap (loop side,
a disarmed period) for config/sim.yaml and config/langley.yaml, against the period, each the
median and worst of N repetitions.

    .venv/bin/python benchmarks/bench_cycle_swap.py [--n 50]
"""

from __future__ import annotations

import argparse
import pickle
import statistics
import time
from pathlib import Path

from airspring_rt.app.config_loader import load_config
from airspring_rt.app.loopproc import build_cycle
from airspring_rt.app.rt import RealtimeStatus

ROOT = Path(__file__).resolve().parents[1]


def _ms(xs: list[int]) -> str:
    return f"median {statistics.median(xs) * 1e-6:7.3f} ms, worst {max(xs) * 1e-6:7.3f} ms"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=50)
    a = ap.parse_args()
    for name in ("sim.yaml", "langley.yaml"):
        cfg = load_config(ROOT / "config" / name)
        period_ms = cfg.control.period_ns * 1e-6
        build: list[int] = []
        dump: list[int] = []
        load: list[int] = []
        drain: list[int] = []
        size = 0
        for _ in range(a.n):
            t0 = time.perf_counter_ns()
            cyc = build_cycle(cfg, RealtimeStatus())
            t1 = time.perf_counter_ns()
            data = pickle.dumps(cyc, protocol=pickle.HIGHEST_PROTOCOL)
            msg = pickle.dumps(("cycle", data), protocol=pickle.HIGHEST_PROTOCOL)
            t2 = time.perf_counter_ns()
            pickle.loads(msg)  # the loop drains the message: bytes only
            t3 = time.perf_counter_ns()
            pickle.loads(data)  # the loop swaps it in
            t4 = time.perf_counter_ns()
            build.append(t1 - t0)
            dump.append(t2 - t1)
            drain.append(t3 - t2)
            load.append(t4 - t3)
            size = len(msg)
        print(f"{name}: period {period_ms:g} ms, pickled cycle {size} B")
        print(f"  build (I/O process)            {_ms(build)}")
        print(f"  pickle (I/O process)           {_ms(dump)}")
        print(f"  drain (loop, any period)       {_ms(drain)}")
        print(f"  unpickle (loop, at the swap, disarmed) {_ms(load)}, "
              f"median {statistics.median(load) * 1e-6 / period_ms:.1%} of the period")  # fmt: skip


if __name__ == "__main__":
    main()
