"""Benchmark: detection times and false-alarm rates of the detecting interlocks
(docs/SAFETY.md, "Detection bounds and false alarms (measured)").

Detection: each case injects one fault (or one rogue sender, or one unannounced weight change)
into a lockstep run and measures the time from the stimulus to the first trip of the rows that
may name it, through ``io: direct`` and ``io: can`` (the rogue-sender cases exist on the bus
only). The row's bound is the table's (``Interlock.bound_ns``: from the row's *condition* to
the trip); the figure that matters for a fault is how far the vehicle truly moved from the
stimulus to the trip (the plant's height), printed beside it.

False alarms: the normal scenarios of ``tests/test_normal_runs.py`` (steps, both drains, the
bounce, the exciter sweep, figure 10, the lift-off) through both paths, over ``--seeds`` noise
seeds of the simulator. Every trip event (warnings included) counts against its row; the rate's
bound is the 95 % Poisson upper limit over the simulated time (3.0/T for no event).

Run: ``.venv/bin/python benchmarks/bench_detection.py [--seeds 6] [--write]``; ``--write``
rewrites the measured block of docs/SAFETY.md (``tests/test_safety_docs.py`` checks that its
format is the one this benchmark writes). ``--quick``: one seed, detection cases only through
``io: direct`` (a smoke run; never written).
"""

from __future__ import annotations

import argparse
import datetime
import importlib
import math
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from airspring_rt.app.lockstep import RunResult, run_scenario
from airspring_rt.app.scenario import load_scenario
from airspring_rt.safety.docs import DETECTION_COLUMNS, detection_table, replace_detection_block
from airspring_rt.safety.params import SafetyParams
from airspring_rt.safety.table import build_table

ROOT = Path(__file__).resolve().parents[1]
SIM = ROOT / "config" / "sim.yaml"
DOC = ROOT / "docs" / "SAFETY.md"


@dataclass(frozen=True)
class Case:
    row: str  # the interlock the case is for
    fault: str  # what is injected (the table's words)
    names: tuple[str, ...]  # the rows that may name it (the first of them to trip counts)
    stimulus_s: float  # detection is timed from here
    stimulus: str  # what happens then (the table's words)
    timeline: str  # YAML flow sequence items, one per line
    weight: str = "41500 lb"
    start: str = "at_height"
    duration_s: float = 5.0
    set: str = ""
    can_only: bool = False


_ARM = '  - {at: "0 s", do: mode, value: type1}\n  - {at: "0 s", do: arm}\n'

CASES: tuple[Case, ...] = (
    Case("height_sensor", "height reading frozen (bit-identical), at height", ("height_sensor",),
         2.0, "fault", _ARM + '  - {at: "2 s", do: fault, name: height_sensor_frozen}',
         duration_s=3.5),
    Case("height_sensor", "height reading frozen on the stops (8,000 lb), arm 0.5 s later",
         ("height_sensor",), 0.5, "fault",
         '  - {at: "0 s", do: mode, value: type1}\n'
         '  - {at: "0.5 s", do: fault, name: height_sensor_frozen}\n  - {at: "1 s", do: arm}',
         weight="8000 lb", start="on_stops", duration_s=3.0),
    Case("height_sensor", "height reading jumps 0.2 in", ("height_sensor",), 2.0, "fault",
         _ARM + '  - {at: "2 s", do: fault, name: height_sensor_jump, value: "0.2 in"}',
         duration_s=3.0),
    Case("gas_balance", "height reading stuck but noisy (60,000 lb), then a 0.1 in step",
         ("gas_balance", "height_sensor"), 3.0, "step 1 s after the fault",
         _ARM + '  - {at: "2 s", do: fault, name: height_sensor_stuck}\n'
         '  - {at: "3 s", do: step, value: "0.1 in"}',
         weight="60000 lb", duration_s=6.0, set='bleed.nozzle_coefficient: "3.2e-4 in^2/s"'),
    Case("gas_balance", "height reading drifts 0.05 in/s",
         ("gas_balance", "height_sensor", "force_balance", "travel_limit"), 2.0, "fault",
         _ARM + '  - {at: "2 s", do: fault, name: height_sensor_drift, value: "0.05 in/s"}',
         duration_s=12.0),
    Case("gas_balance", "height reading drifts 0.02 in/s (the vehicle sinks 0.5 mm/s)",
         ("gas_balance", "height_sensor", "force_balance", "travel_limit", "weight_change"),
         2.0, "fault",
         _ARM + '  - {at: "2 s", do: fault, name: height_sensor_drift, value: "0.02 in/s"}',
         duration_s=36.0),
    Case("pressure_sensor", "spring pressure stuck at its value (60,000 lb), then a drain",
         ("gas_balance", "force_balance", "pressure_sensor"), 3.0,
         "670 lb/s drain 1 s after the fault",
         _ARM + '  - {at: "2 s", do: fault, name: pressure_sensor_stuck, value: "108.7 psig"}\n'
         '  - {at: "3 s", do: weight_ramp, rate: "670 lb/s", to: "50000 lb"}',
         weight="60000 lb", duration_s=8.0, set='bleed.nozzle_coefficient: "3.2e-4 in^2/s"'),
    Case("force_balance", "spring pressure reads 0 psig at 75 psig (isolation valve shut)",
         ("force_balance", "pressure_sensor", "gas_balance", "personnel_zone"), 2.0, "fault",
         _ARM + '  - {at: "2 s", do: fault, name: pressure_sensor_stuck, value: "0 psig"}',
         duration_s=5.0),
    Case("gas_balance", "spring pressure reading drifts +1 psi/s",
         ("gas_balance", "force_balance", "pressure_sensor", "overpressure"), 2.0, "fault",
         _ARM + '  - {at: "2 s", do: fault, name: pressure_sensor_drift, value: "1 psi/s"}',
         duration_s=14.0),
    Case("gas_balance", "spring pressure reading drifts −1 psi/s",
         ("gas_balance", "force_balance", "pressure_sensor"), 2.0, "fault",
         _ARM + '  - {at: "2 s", do: fault, name: pressure_sensor_drift, value: "-1 psi/s"}',
         duration_s=14.0),
    Case("valve_feedback", "valve stem frozen, then a 0.1 in step",
         ("valve_feedback", "valve_fault"), 3.0, "fault and step",
         _ARM + '  - {at: "3 s", do: fault, name: valve_stuck}\n'
         '  - {at: "3 s", do: step, value: "0.1 in"}', duration_s=5.0),
    Case("valve_feedback", "supply valve stuck 40 % open at height",
         ("valve_feedback", "valve_fault"), 2.0, "fault",
         _ARM + '  - {at: "2 s", do: fault, name: supply_valve_stuck_open, value: 0.4}',
         duration_s=3.5),
    Case("valve_fault", "supply valve stuck 40 % open at height (the node's own flag)",
         ("valve_fault",), 2.0, "fault",
         _ARM + '  - {at: "2 s", do: fault, name: supply_valve_stuck_open, value: 0.4}',
         duration_s=4.0),
    Case("bleed_feedback", "bleed stuck closed while controlling", ("bleed_feedback",), 2.0,
         "fault", _ARM + '  - {at: "2 s", do: fault, name: bleed_stuck_closed}', duration_s=3.0),
    Case("isolation_feedback", "isolation valve stuck open while disarmed",
         ("isolation_feedback",), 2.0, "fault",
         _ARM + '  - {at: "1 s", do: disarm}\n'
         '  - {at: "2 s", do: fault, name: isolation_stuck_open}', duration_s=3.0),
    Case("node_lost", "valve node silent", ("node_lost",), 2.0, "fault",
         _ARM + '  - {at: "2 s", do: fault, name: valve_node_silent}', duration_s=3.0),
    Case("leak", "leak of 2e-4 in²/s (1.33 K_N), held by the loop", ("leak",), 2.0, "fault",
         _ARM + '  - {at: "2 s", do: fault, name: leak, value: "2e-4 in^2/s"}',
         duration_s=34.0),
    Case("weight_change", "unannounced drain 1,500 lb/s (60,000 lb)", ("weight_change",), 2.0,
         "drain",
         _ARM + '  - {at: "2 s", do: weight_ramp, rate: "1500 lb/s", to: "30000 lb", '
         "inform: false}",
         weight="60000 lb", duration_s=8.0, set='bleed.nozzle_coefficient: "6e-4 in^2/s"'),
    Case("exciter_window", "exciter 5,000 lbf at 1.7 Hz (near f_n)", ("exciter_window",), 2.0,
         "exciter on",
         _ARM + '  - {at: "2 s", do: exciter, force: "5000 lbf", frequency: "1.7 Hz"}',
         duration_s=4.0),
    Case("pressure_switch", "20 psig switch stuck low at 75 psig, disarmed",
         ("pressure_switch",), 0.5, "fault",
         '  - {at: "0 s", do: mode, value: type1}\n'
         '  - {at: "0.5 s", do: fault, name: pressure_switch_stuck_low}', duration_s=2.0),
    Case("personnel_zone", "transducer stuck at 0 psig at 75 psig, then the zone breached",
         ("personnel_zone",), 1.0, "zone breached",
         '  - {at: "0 s", do: mode, value: type1}\n'
         '  - {at: "0.2 s", do: fault, name: pressure_sensor_stuck, value: "0 psig"}\n'
         '  - {at: "1 s", do: input, name: personnel_zone, value: breached}', duration_s=2.0),
    Case("bus_integrity", "forged ADC frames (good CRC, own alive counter)", ("bus_integrity",),
         2.0, "first forged frame",
         _ARM + '  - {at: "2 s", do: fault, name: rogue_adc, value: "-0.3 in"}',
         duration_s=3.0, can_only=True),
    Case("bus_integrity", "ADC frames replayed 1 s late", ("bus_integrity",), 3.0,
         "first replayed frame",
         _ARM + '  - {at: "2 s", do: fault, name: rogue_adc_replay, value: "1 s"}',
         duration_s=4.5, can_only=True),
    Case("bus_integrity", "forged Valve_Command frames (100 %) while vented", ("bus_integrity",),
         3.0, "first forged frame",
         _ARM + '  - {at: "1 s", do: input, name: estop, value: pressed}\n'
         '  - {at: "3 s", do: fault, name: rogue_valve_command, value: 1.0}',
         duration_s=4.0, can_only=True),
    Case("valve_feedback", "forged Valve_Command frames (100 %) while vented",
         ("valve_feedback",), 3.0, "first forged frame",
         _ARM + '  - {at: "1 s", do: input, name: estop, value: pressed}\n'
         '  - {at: "3 s", do: fault, name: rogue_valve_command, value: 1.0}',
         duration_s=4.0, can_only=True),
)  # fmt: skip


def case_yaml(c: Case, io: str) -> str:
    head = [
        f'description: "{c.row}: {c.fault}"',
        f"config: {SIM}",
        f"io: {io}",
        f'plant: {{weight: "{c.weight}", start: {c.start}}}',
        f'duration: "{c.duration_s} s"',
    ]
    if c.set:
        head.append(f"set: {{{c.set}}}")
    return "\n".join([*head, "timeline:", c.timeline, ""])


def run_case(c: Case, io: str, tmp: Path) -> RunResult:
    path = tmp / f"case_{io}.yaml"
    path.write_text(case_yaml(c, io), encoding="utf-8")
    return run_scenario(load_scenario(path))


def moved_m(r: RunResult, from_s: float, to_s: float | None) -> float:
    """How far the vehicle truly moved from where it was at ``from_s`` (the stimulus), the
    largest excursion of the plant's height up to ``to_s`` (the trip; None: the run's end)."""
    t = r.columns["t_s"]
    h = r.columns["true_height_m"]
    i0 = int(np.searchsorted(t, from_s - 1e-9))
    i1 = t.size if to_s is None else int(np.searchsorted(t, to_s + 1e-9))
    if i0 >= t.size:
        return 0.0
    seg = h[i0 : max(i1, i0 + 1)]
    return float(np.max(np.abs(seg - h[i0])))


def first_trip(r: RunResult, names: tuple[str, ...], after_s: float) -> tuple[float, str] | None:
    for e in r.events:
        if e["kind"] == "trip" and e["name"] in names and float(e["t_s"]) >= after_s - 1e-9:
            return float(e["t_s"]) - after_s, str(e["name"])
    return None


def poisson_upper(k: int, exposure: float, conf: float = 0.95) -> float:
    """The ``conf`` upper limit of a Poisson rate with ``k`` events over ``exposure``."""
    if exposure <= 0.0:
        return math.inf

    def cdf(mu: float) -> float:
        term = total = math.exp(-mu)
        for i in range(1, k + 1):
            term *= mu / i
            total += term
        return total

    lo, hi = 0.0, max(10.0, 10.0 * (k + 1))
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if cdf(mid) > 1.0 - conf:
            lo = mid
        else:
            hi = mid
    return hi / exposure


def _ms(dt: tuple[float, str] | None, row: str) -> str:
    if dt is None:
        return "not tripped"
    s = f"{dt[0] * 1e3:.0f} ms" if dt[0] < 10.0 else f"{dt[0]:.1f} s"
    return s if dt[1] == row else f"{s} ({dt[1]})"


def _normal_module() -> object:
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))
    return importlib.import_module("tests.test_normal_runs")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=6, help="noise seeds per normal scenario/path")
    ap.add_argument("--write", action="store_true", help="rewrite docs/SAFETY.md's block")
    ap.add_argument("--quick", action="store_true", help="smoke run: 1 seed, direct only")
    args = ap.parse_args(argv)
    if args.quick and args.write:
        ap.error("--quick results are not written")
    seeds = 1 if args.quick else args.seeds
    paths = ("direct",) if args.quick else ("direct", "can")
    wall0 = time.perf_counter()
    cfg = load_scenario(ROOT / "tests" / "scenarios" / "step_type1.yaml").cfg
    bounds = {il.name: il.bound_ns for il in build_table(SafetyParams.from_config(cfg))}

    # -- detection -----------------------------------------------------------------------
    detected: list[tuple[Case, dict[str, tuple[float, str] | None], float]] = []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        for c in CASES:
            res: dict[str, tuple[float, str] | None] = {}
            moved = 0.0  # the larger over the paths
            for io in paths:
                if io == "direct" and c.can_only:
                    continue
                r = run_case(c, io, tmp)
                res[io] = first_trip(r, c.names, c.stimulus_s)
                hit = res[io]
                until = None if hit is None else c.stimulus_s + hit[0]
                moved = max(moved, moved_m(r, c.stimulus_s, until))
                others = sorted({e["name"] for e in r.events if e["kind"] == "trip"})
                print(f"{c.row:18s} {io:6s} {_ms(res[io], c.row):>24s}  {c.fault}"
                      f"  [trips: {', '.join(others)}]", flush=True)  # fmt: skip
            detected.append((c, res, moved))

    # -- false alarms over the normal scenarios ------------------------------------------
    nm = _normal_module()
    normal: tuple[tuple[str, str], ...] = nm.NORMAL  # type: ignore[attr-defined]
    counts: dict[str, int] = {}
    loud_total = 0
    exposure_s = 0.0
    runs = 0
    for seed in range(1, seeds + 1):
        for name, _ in normal:
            for io in paths:
                r = run_scenario(nm.normal_scenario(name, io, seed))  # type: ignore[attr-defined]
                exposure_s += r.scenario.duration_s
                runs += 1
                loud = nm.loud_events(r)  # type: ignore[attr-defined]
                loud_total += len(loud)
                for _, kind, nm_ in loud:
                    if kind == "trip":
                        counts[nm_] = counts.get(nm_, 0) + 1
                print(f"normal seed {seed} {io:6s} {name:24s} "
                      f"{loud or 'silent'}", flush=True)  # fmt: skip
    hours = exposure_s / 3600.0

    rows: list[tuple[str, ...]] = []
    for c, res, moved in detected:
        k = counts.get(c.row, 0)
        direct = "bus only" if c.can_only else _ms(res.get("direct"), c.row)
        rows.append((
            f"`{c.row}`", c.fault, c.stimulus, direct, _ms(res.get("can"), c.row)
            if "can" in res else "—",
            f"{bounds[c.row] / 1e6:.0f} ms" if bounds[c.row] < 10_000_000_000
            else f"{bounds[c.row] / 1e9:.0f} s",
            f"{moved / 0.0254:.3f} in", f"{k} in {hours:.2f} h",
            f"≤ {poisson_upper(k, hours):.1f} /h",
        ))  # fmt: skip
    stamp = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    footer = (
        f"Measured {stamp} by `benchmarks/bench_detection.py --seeds {seeds}`: detection "
        f"timed from the stimulus to the trip event; the vehicle's true excursion from where "
        f"it was at the stimulus until the trip (the larger of the two paths); false alarms "
        f"over {runs} normal runs "
        f"({len(normal)} scenarios × {len(paths)} I/O paths × {seeds} noise seeds, "
        f"{hours:.2f} simulated hours; every trip and warning counts); "
        f"{loud_total} loud events in all. The rate is the 95 % Poisson upper limit "
        f"(3.0/T with none)."
    )
    body = detection_table(rows) + "\n\n" + footer
    assert len(DETECTION_COLUMNS) == len(rows[0])
    print()
    print(body)
    print(f"\nwall {time.perf_counter() - wall0:.0f} s")
    if args.write:
        DOC.write_text(replace_detection_block(DOC.read_text(encoding="utf-8"), body), "utf-8")
        print(f"wrote {DOC.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
