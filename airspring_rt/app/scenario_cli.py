"""``airspringctl scenario run FILE --out DIR``: summary.json, run.mcap, plot.png."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import Any

from airspring_rt.app.display import Display, choose
from airspring_rt.app.lockstep import RunResult, run_scenario
from airspring_rt.app.report import analyse, plot_run
from airspring_rt.app.scenario import check_expectations, load_scenario


def json_safe(obj: Any) -> Any:
    """NaN/inf -> None (JSON has no NaN), recursively."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    return obj


def summary_of(result: RunResult) -> dict[str, Any]:
    scn = result.scenario
    cfg = scn.cfg
    h = cfg.spring.design_height_m
    analysed = analyse(result.columns, result.events, h)
    sim_s = scn.duration_s
    return {
        "scenario": scn.file,
        "description": scn.description,
        "config": cfg.source,
        "duration_s": sim_s,
        "loop_rate_hz": cfg.control.loop_rate_hz,
        "io": scn.io,
        "design_height_m": h,
        "initial_weight_n": scn.weight_n,
        "start": scn.start,
        "cycles": result.cycles,
        "wall_s": result.wall_s,
        "realtime_factor": sim_s / result.wall_s if result.wall_s > 0 else None,
        "metrics": analysed["metrics"],
        "steps": analysed["steps"],
        "steps_skipped": analysed["steps_skipped"],
        "trips": analysed["trips"],
        "free_decay": analysed["free_decay"],
        "events": [
            {"t_s": e["t_s"], "kind": e["kind"], "name": e["name"], "detail": e["detail"]}
            for e in result.events
        ],
        "commands": result.commands,
        "final": result.final,
    }


def run_scenario_command(
    file: Path, out: Path, *, quiet: bool = False, units: str | None = None
) -> int:
    """Run, write summary.json / run.mcap / plot.png, print the summary; then check the
    scenario's ``expect:`` (exit 1 naming each failed expectation)."""
    scn = load_scenario(file)  # refuses a malformed scenario (and its expect:) before it runs
    out.mkdir(parents=True, exist_ok=True)
    result = run_scenario(scn, out)
    summary = summary_of(result)
    failures = check_expectations(scn.expect, result, summary)
    summary["expect"] = {"checked": len(scn.expect), "failed": failures}
    (out / "summary.json").write_text(
        json.dumps(json_safe(summary), indent=2, allow_nan=False, default=str)
    )
    cfg = scn.cfg
    d = Display(choose(cfg.display_units, units))
    cols = dict(result.columns)
    plot_run(
        cols, out / "plot.png", f"{file.name}: {scn.description}", cfg.spring.design_height_m,
        events=result.events, exciter_window_m=cfg.limits.exciter_travel_m,
        stop_travel_m=cfg.limits.stop_travel_m, display=d,
    )  # fmt: skip
    if quiet:
        print(out / "summary.json")
    else:
        _print_summary(file, scn, result, summary, d)
        print(f"  wrote {out / 'summary.json'}, {out / 'run.mcap'}, {out / 'plot.png'}")
    for f in failures:
        print(f"{file}: expectation failed: {f}", file=sys.stderr)
    if scn.expect and not failures and not quiet:
        print(f"  expectations: all {len(scn.expect)} met")
    return 1 if failures else 0


def _print_summary(file: Path, scn: Any, result: RunResult, summary: dict[str, Any],
                   d: Display) -> None:  # fmt: skip
    m = summary["metrics"]
    ln, sm = d.unit("length"), d.unit("small_length")
    print(f"{file}: {scn.duration_s:g} s simulated in {result.wall_s:.2f} s "
          f"({summary['realtime_factor']:.0f}x real time), io {scn.io}")  # fmt: skip
    print(f"  max |height error| {sm.text(m['max_abs_height_error_m'] or math.nan)}, final error "
          f"{sm.text(m['final_height_error_m'], sign=True)}, max pressure "
          f"{d.text('pressure', m['max_pressure_gauge_pa'])}, armed "
          f"{m['armed_time_s']:.2f} s")  # fmt: skip
    for s in summary["steps"]:
        true = ""
        if "overshoot_true_percent" in s:
            true = f" (plant truth {s['overshoot_true_percent']:.2f} %)"
        print(
            f"  step {ln.text(s['size_m'], sign=True)} at {s['t_step_s']:.2f} s: overshoot "
            f"{s['overshoot_percent']:.2f} %{true}, settling 5 % {s['settling_5pct_s']:.2f} s"
        )
    for s in summary.get("steps_skipped", []):
        print(f"  step {ln.text(s['size_m'], sign=True)} at {s['t_step_s']:.2f} s: not analysed"
              f" ({s['why']})")  # fmt: skip
    for t in summary.get("trips", []):
        print(f"  {t['kind']} at {t['t_s']:.3f} s: {t['name']}: {t['detail']}")
    refused = [c for c in result.commands if not c["accepted"]]
    for c in refused:
        print(f"  refused at {c['t_s']:.3f} s: {c['do']}: {c['reason']}")
    print(f"  final: {summary['final']}")
