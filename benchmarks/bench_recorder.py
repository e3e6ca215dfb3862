"""Benchmark of drivers.recorder (prints figures; not a test).

1. Sustained records/s to disk for a typical 25-field cycle report, zstd / lz4 / none
   (64 KiB chunks, 0.5 s flush with fsync, JSON encoding included).
2. Per-call ``write`` durations for 64 KiB vs 1 MiB zstd chunks: ordinary calls vs the calls
   that close a chunk (compression runs inside them), to show the stall.
3. File size per hour at 250 Hz (virtual clock, 0.5 s flush), per compression.
4. ``RecorderThread.offer`` cost on the producer side.

Usage: ``python benchmarks/bench_recorder.py [--messages N] [--dir DIR]``. Figures move from run
to run on a shared VM (FACTS.md: 5-35 ms hypervisor stalls): compare them within one run.
"""

from __future__ import annotations

import argparse
import gc
import math
import random
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivers.recorder import (
    Compression,
    McapRecorder,
    RecorderThread,
    read_messages,
    schema_for_fields,
)

FIELDS: dict[str, type] = {
    "seq": int,
    "t_ns": int,
    "dt_s": float,
    "exec_ns": int,
    "overruns": int,
    "height_m": float,
    "height_setpoint_m": float,
    "height_error_m": float,
    "height_rate_m_s": float,
    "pressure_pa": float,
    "supply_pressure_pa": float,
    "adc_counts": int,
    "valve_cmd": float,
    "valve_pos": float,
    "lag1_state": float,
    "lag2_state": float,
    "integral_state": float,
    "weight_n": float,
    "exciter_force_n": float,
    "bleed_open": bool,
    "supply_open": bool,
    "zone_clear": bool,
    "state": str,
    "interlock": str,
    "controller": str,
}
assert len(FIELDS) == 25
SCHEMA = schema_for_fields(FIELDS, title="airspring.CycleReport")
RATE_HZ = 250
PERIOD_NS = 1_000_000_000 // RATE_HZ
COMPRESSIONS: tuple[Compression, ...] = ("zstd", "lz4", None)


def report(seq: int, rng: random.Random) -> dict[str, Any]:
    """A plausible cycle report: smooth signals plus sensor noise (full-precision floats)."""
    t = seq / RATE_HZ
    h = 0.18415 + 2e-4 * math.sin(2 * math.pi * 0.5 * t) + rng.gauss(0, 2e-6)
    return {
        "seq": seq,
        "t_ns": seq * PERIOD_NS,
        "dt_s": 0.004 + rng.gauss(0, 2e-6),
        "exec_ns": 40_000 + rng.randrange(20_000),
        "overruns": seq // 100_000,
        "height_m": h,
        "height_setpoint_m": 0.18415,
        "height_error_m": 0.18415 - h,
        "height_rate_m_s": 2e-4 * math.pi * math.cos(math.pi * t) + rng.gauss(0, 1e-5),
        "pressure_pa": 310_000.0 + 500 * math.sin(math.pi * t) + rng.gauss(0, 20),
        "supply_pressure_pa": 690_000.0 + rng.gauss(0, 50),
        "adc_counts": 32_768 + round(h * 1e5) % 1000,
        "valve_cmd": 0.4 + 0.1 * math.sin(math.pi * t),
        "valve_pos": 0.4 + 0.1 * math.sin(math.pi * t - 0.1),
        "lag1_state": 0.01 * math.sin(math.pi * t - 0.2),
        "lag2_state": 0.01 * math.sin(math.pi * t - 0.4),
        "integral_state": 1e-3 * t,
        "weight_n": 200_000.0 - 2980.0 * t,
        "exciter_force_n": 0.0,
        "bleed_open": True,
        "supply_open": seq % 7 != 0,
        "zone_clear": True,
        "state": "HOLD",
        "interlock": "OK",
        "controller": "type1",
    }


def reports(n: int) -> list[dict[str, Any]]:
    rng = random.Random(1966)
    return [report(i, rng) for i in range(n)]


def sustained(msgs: list[dict[str, Any]], directory: Path, compression: Compression) -> None:
    path = directory / f"sustained_{compression}.mcap"
    start = time.perf_counter()
    with McapRecorder(path, compression=compression, overwrite=True) as rec:
        rec.register("/cycle", "airspring.CycleReport", SCHEMA)
        for i, msg in enumerate(msgs):
            rec.write("/cycle", i * PERIOD_NS, msg)
    elapsed = time.perf_counter() - start
    size = path.stat().st_size
    print(
        f"  {compression or 'none':5s} {len(msgs) / elapsed:9.0f} records/s "
        f"({elapsed / len(msgs) * 1e6:5.1f} µs each)   {size / len(msgs):6.1f} B/record on disk"
    )


def stalls(
    msgs: list[dict[str, Any]], directory: Path, chunk_size: int, flush_interval_s: float | None
) -> None:
    path = directory / f"stall_{chunk_size}_{flush_interval_s}.mcap"
    ordinary: list[int] = []
    closing: list[int] = []
    with McapRecorder(
        path,
        chunk_size=chunk_size,
        flush_interval_s=flush_interval_s,
        overwrite=True,
        compression="zstd",
    ) as rec:
        rec.register("/cycle", "airspring.CycleReport", SCHEMA)
        stream = rec._stream  # to see which calls wrote a chunk (benchmark only)
        for i, msg in enumerate(msgs):
            before = stream.tell()
            t0 = time.perf_counter_ns()
            rec.write("/cycle", i * PERIOD_NS, msg)
            dt = time.perf_counter_ns() - t0
            (closing if stream.tell() != before else ordinary).append(dt)
    ordinary.sort()
    q = statistics.quantiles(ordinary, n=1000)
    worst = max(ordinary + closing)
    flush = "no timer" if flush_interval_s is None else f"{flush_interval_s} s+fsync"
    print(
        f"  {chunk_size // 1024:5d} KiB, {flush:10s}: ordinary p50 {q[499] / 1e3:5.1f} µs  "
        f"p99.9 {q[998] / 1e3:7.1f} µs  max {ordinary[-1] / 1e6:6.2f} ms | "
        f"{len(closing):4d} chunk-closing calls: median "
        f"{statistics.median(closing) / 1e6:6.2f} ms  max {max(closing) / 1e6:6.2f} ms | "
        f"worst write {worst / 1e6:6.2f} ms"
    )


def per_hour(directory: Path, compression: Compression, seconds: int) -> None:
    """A virtual-clock run of ``seconds`` at 250 Hz with the production flush settings."""
    now = [0]
    path = directory / f"hour_{compression}.mcap"
    rng = random.Random(7)
    n = seconds * RATE_HZ
    with McapRecorder(
        path, compression=compression, overwrite=True, fsync=False, clock=lambda: now[0]
    ) as rec:
        rec.register("/cycle", "airspring.CycleReport", SCHEMA)
        for i in range(n):
            now[0] = i * PERIOD_NS
            rec.write("/cycle", now[0], report(i, rng))
    size = path.stat().st_size
    mb_per_hour = size / seconds * 3600 / 1e6
    print(f"  {compression or 'none':5s} {mb_per_hour:8.1f} MB/hour   ({size / n:6.1f} B/record)")
    assert sum(1 for _ in read_messages(path)) == n


def offer_cost(msgs: list[dict[str, Any]], directory: Path) -> None:
    rec = McapRecorder(directory / "offer.mcap", overwrite=True)
    rec.register("/cycle", "airspring.CycleReport", SCHEMA)
    thread = RecorderThread(rec, queue_size=len(msgs) + 1)
    durations = [0] * len(msgs)
    gc.collect()
    gc.freeze()  # as the daemon does after configure: no gen-2 pass over the reports
    for i, msg in enumerate(msgs):  # the thread is not started: measures offer alone
        t0 = time.perf_counter_ns()
        thread.offer("/cycle", i * PERIOD_NS, msg)
        durations[i] = time.perf_counter_ns() - t0
    gc.unfreeze()
    start = time.perf_counter()
    thread.stop()  # starts the thread, drains the queue, closes
    drain = time.perf_counter() - start
    q = statistics.quantiles(durations, n=100)
    stats = thread.stats()
    print(
        f"  offer p50 {q[49]:.0f} ns  p99 {q[98]:.0f} ns  max {max(durations) / 1e3:.1f} µs; "
        f"thread drained {stats.written} in {drain:.2f} s ({stats.written / drain:.0f}/s)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--messages", type=int, default=50_000)
    parser.add_argument("--hour-seconds", type=int, default=120, help="virtual seconds to size")
    parser.add_argument("--dir", type=Path, default=None, help="directory on the disk to test")
    args = parser.parse_args()
    msgs = reports(args.messages)
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        directory = Path(tmp)
        print(f"recorder benchmark: {args.messages} 25-field reports in {directory}")
        print("sustained to disk (64 KiB chunks, 0.5 s flush + fsync, JSON encode included):")
        for compression in COMPRESSIONS:
            sustained(msgs, directory, compression)
        print("write() call durations, zstd (chunk-closing = the call compressed and wrote):")
        for chunk_size, flush_interval_s in (
            (64 * 1024, None),
            (1024 * 1024, None),
            (64 * 1024, 0.5),
        ):
            stalls(msgs, directory, chunk_size, flush_interval_s)
        print(f"file size at {RATE_HZ} Hz (virtual clock, 0.5 s flush):")
        for compression in COMPRESSIONS:
            per_hour(directory, compression, args.hour_seconds)
        print("RecorderThread (producer side):")
        offer_cost(msgs[:20_000], directory)


if __name__ == "__main__":
    main()
