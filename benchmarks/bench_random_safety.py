"""Benchmark: random-sequence safety runs, many seeds, the invariants on every cycle.

Each run is ``tests.random_timelines.random_scenario(seed, io, profile)`` (a seeded random
timeline of arms, disarms, modes, steps, set-heights, weight rates and ramps, absurd values
among them, the exciter, force pulses, inputs, faults and their clearing, rogue senders
through CAN, resets, stalls) in lockstep virtual time with the invariants of
``tests/invariants.py`` checked on every cycle against the plant's truth. Seeds ``--first`` …
``--first + count − 1``; with ``--io both`` each seed runs through one path (even seeds direct,
odd seeds CAN), so ``--count`` is the total number of runs.

Prints the number of runs (per path), the simulated and armed seconds, the wall and CPU time,
runs/s and × real time (for the whole benchmark on ``--jobs`` processes and per process), the
trips seen, and every violation with its seed and path and a one-line reduction (the timeline
cut after the violation and stripped of every action it does not need;
``tests.random_timelines.reduce``). Reproduce one with ``--seed S --io direct|can``. Exits 1
on any violation.

Run: ``.venv/bin/python benchmarks/bench_random_safety.py [--count 10000] [--io both]
[--jobs 1] [--first 0] [--profile full]``. One job by default, so that it shares a machine.
"""

from __future__ import annotations

import argparse
import collections
import multiprocessing
import signal
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests.random_timelines import (  # noqa: E402
    PROFILES,
    Outcome,
    describe,
    random_scenario,
    reduce,
    run_seed,
    run_seed_args,
)


def _jobs(count: int, first: int, io: str, profile: str) -> list[tuple[int, str, str]]:
    seeds = range(first, first + count)
    if io == "both":
        return [(s, "direct" if s % 2 == 0 else "can", profile) for s in seeds]
    return [(s, io, profile) for s in seeds]


def _reduction(o: Outcome) -> str:
    got = reduce(random_scenario(o.seed, o.io, o.profile))
    if got is None:
        return "(did not fail again: not deterministic?)"
    scn, (t, what) = got
    return f"t={t:.3f} s {what} <- {len(scn.timeline)} action(s): {describe(scn)}"


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--count", type=int, default=10_000, help="runs in total (default 10000)")
    ap.add_argument("--io", choices=("direct", "can", "both"), default="both")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    ap.add_argument("--first", type=int, default=0, help="first seed (default 0)")
    ap.add_argument("--seed", type=int, default=None, help="run this one seed only")
    ap.add_argument("--profile", choices=tuple(PROFILES), default="full")
    ap.add_argument("--progress", type=int, default=100, help="print progress every N runs")
    ap.add_argument("--no-reduce", action="store_true", help="do not reduce violations")
    args = ap.parse_args(argv)
    if args.seed is not None:
        jobs = [(args.seed, "direct" if args.io == "both" else args.io, args.profile)]
    else:
        jobs = _jobs(args.count, args.first, args.io, args.profile)
    print(
        f"random-sequence safety: {len(jobs)} run(s), profile {args.profile}, io {args.io}, "
        f"seeds {jobs[0][0]}..{jobs[-1][0]}, {args.jobs} process(es)",
        flush=True,
    )
    t0 = time.perf_counter()
    outcomes: list[Outcome] = []
    bad: list[Outcome] = []
    reductions: dict[str, str] = {}

    def take(o: Outcome) -> None:
        outcomes.append(o)
        if o.violations:
            bad.append(o)
            print(f"VIOLATION {o.key}: {list(o.violations[:3])}", flush=True)
            if not args.no_reduce:
                reductions[o.key] = _reduction(o)
                print(f"  reduced: {reductions[o.key]}", flush=True)
        n = len(outcomes)
        if args.progress and n % args.progress == 0:
            wall = time.perf_counter() - t0
            per = collections.Counter(x.io for x in outcomes)
            print(
                f"... {n}/{len(jobs)} runs ({dict(sorted(per.items()))}), {wall:.0f} s, "
                f"{n / wall:.3f} runs/s, {len(bad)} violating",
                flush=True,
            )

    signal.signal(signal.SIGTERM, _interrupt)
    try:
        if args.jobs <= 1 or len(jobs) == 1:
            for job in jobs:
                take(run_seed(*job))
        else:
            ctx = multiprocessing.get_context("spawn")
            with ctx.Pool(args.jobs) as pool:
                for o in pool.imap_unordered(run_seed_args, jobs, chunksize=4):
                    take(o)
    except KeyboardInterrupt:
        print(f"stopped after {len(outcomes)} of {len(jobs)} runs", flush=True)
    if not outcomes:
        return 1
    wall = time.perf_counter() - t0
    sim = sum(o.sim_s for o in outcomes)
    busy = sum(o.wall_s for o in outcomes)
    cpu = sum(o.cpu_s for o in outcomes)
    per_io = collections.Counter(o.io for o in outcomes)
    trips = collections.Counter(t for o in outcomes for t in o.trips)
    finals = collections.Counter(o.final_state for o in outcomes)
    print(f"runs: {len(outcomes)} ({', '.join(f'{k} {v}' for k, v in sorted(per_io.items()))})")
    armed = sum(o.armed_s for o in outcomes)
    print(f"simulated: {sim:.0f} s ({sim / 3600:.2f} h), armed {armed:.0f} s")
    print(f"actions: {sum(o.actions for o in outcomes)}, refused commands: "
          f"{sum(o.refused for o in outcomes)}")  # fmt: skip
    print(f"wall: {wall:.0f} s on {args.jobs} process(es), cpu {cpu:.0f} s")
    print(f"runs/s: {len(outcomes) / wall:.3f}")
    print(f"x real time: {sim / wall:.1f} (all processes), {sim / busy:.1f} per process")
    for io in sorted(per_io):
        sel = [o for o in outcomes if o.io == io]
        s_io, b_io = sum(o.sim_s for o in sel), sum(o.wall_s for o in sel)
        print(f"  {io}: {len(sel)} runs, {s_io / b_io:.1f}x real time per process")
    print(f"final states: {dict(finals)}")
    print(f"max spring pressure: {max(o.max_pressure_psig for o in outcomes):.1f} psig")
    print(f"stop contacts: {sum(o.contacts for o in outcomes)}; > 20 mm/s in fault or "
          f"disarmed (allowed): {sum(o.fast_contacts for o in outcomes)}, of them landing "
          f"under a weight change beyond the rating (not judged): "
          f"{sum(o.beyond_rating for o in outcomes)}")  # fmt: skip
    print("trips (runs): " + ", ".join(f"{k} {v}" for k, v in trips.most_common()))
    print(f"violations: {len(bad)} run(s)")
    for o in sorted(bad, key=lambda o: (o.io, o.seed)):
        print(f"  {o.key}:")
        for t, what in o.violations[:5]:
            print(f"    t={t:.3f} s  {what}")
        if o.key in reductions:
            print(f"    reduced: {reductions[o.key]}", flush=True)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
