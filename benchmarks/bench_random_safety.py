"""Benchmark: random-sequence safety runs, many seeds, the invariants on every cycle.

Each run is ``tests.random_timelines.random_scenario(seed, io)`` (a seeded random timeline of
arms, disarms, modes, steps, set-heights, weight rates and ramps, the exciter, force pulses,
inputs, faults and their clearing, rogue senders through CAN, resets, stalls) in lockstep virtual
time with the invariants of ``tests/invariants.py`` checked on every cycle against the plant's
truth. Seeds ``--first`` … ``--first + count − 1``; with ``--io both`` each seed runs through one
path (even seeds direct, odd seeds CAN), so ``--count`` is the total number of runs.

Prints the number of runs (per path), the simulated seconds, the wall time, × real time (for the
whole benchmark on ``--jobs`` processes and per process), the trips seen, and every violation
with its seed and path (reproduce with ``--seed S --io direct|can``). Exits 1 on any violation.

Run: ``.venv/bin/python benchmarks/bench_random_safety.py [--count 10000] [--io both]
[--jobs 2] [--first 0]``. 10,000 runs take ≈ 2.5 h on 2 cores (≈ 27 s simulated each).
"""

from __future__ import annotations

import argparse
import collections
import multiprocessing
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests.random_timelines import Outcome, run_seed, run_seed_args  # noqa: E402


def _jobs(count: int, first: int, io: str) -> list[tuple[int, str]]:
    seeds = range(first, first + count)
    if io == "both":
        return [(s, "direct" if s % 2 == 0 else "can") for s in seeds]
    return [(s, io) for s in seeds]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=10_000, help="runs in total (default 10000)")
    ap.add_argument("--io", choices=("direct", "can", "both"), default="both")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--first", type=int, default=0, help="first seed (default 0)")
    ap.add_argument("--seed", type=int, default=None, help="run this one seed only")
    ap.add_argument("--progress", type=int, default=500, help="print progress every N runs")
    args = ap.parse_args(argv)
    if args.seed is not None:
        jobs = [(args.seed, "direct" if args.io == "both" else args.io)]
    else:
        jobs = _jobs(args.count, args.first, args.io)
    t0 = time.perf_counter()
    outcomes: list[Outcome] = []
    bad: list[Outcome] = []

    def take(o: Outcome) -> None:
        outcomes.append(o)
        if o.violations:
            bad.append(o)
            print(f"VIOLATION {o.key}: {list(o.violations[:5])}", flush=True)
        n = len(outcomes)
        if args.progress and n % args.progress == 0:
            wall = time.perf_counter() - t0
            print(f"... {n}/{len(jobs)} runs, {wall:.0f} s, {len(bad)} violating", flush=True)

    if args.jobs <= 1 or len(jobs) == 1:
        for seed, io in jobs:
            take(run_seed(seed, io))
    else:
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(args.jobs) as pool:
            for o in pool.imap_unordered(run_seed_args, jobs, chunksize=4):
                take(o)
    wall = time.perf_counter() - t0
    sim = sum(o.sim_s for o in outcomes)
    busy = sum(o.wall_s for o in outcomes)
    per_io = collections.Counter(o.io for o in outcomes)
    trips = collections.Counter(t for o in outcomes for t in o.trips)
    finals = collections.Counter(o.final_state for o in outcomes)
    print(f"runs: {len(outcomes)} ({', '.join(f'{k} {v}' for k, v in sorted(per_io.items()))})")
    print(f"simulated: {sim:.0f} s ({sim / 3600:.2f} h)")
    print(f"wall: {wall:.0f} s on {args.jobs} process(es)")
    print(f"x real time: {sim / wall:.1f} (all processes), {sim / busy:.1f} per process")
    print(f"final states: {dict(finals)}")
    print(f"max spring pressure: {max(o.max_pressure_psig for o in outcomes):.1f} psig")
    fast = sum(o.fast_contacts for o in outcomes)
    print(f"stop contacts > 20 mm/s in fault or disarmed (allowed): {fast}")
    print("trips (runs): " + ", ".join(f"{k} {v}" for k, v in trips.most_common()))
    print(f"violations: {len(bad)} run(s)")
    for o in sorted(bad, key=lambda o: (o.io, o.seed)):
        print(f"  {o.key}:")
        for t, what in o.violations:
            print(f"    t={t:.3f} s  {what}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
