"""``airspringctl scenario run FILE --out DIR``: summary.json, run.mcap, plot.png."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from airspring_rt.app.lockstep import RunResult, run_scenario
from airspring_rt.app.report import analyse, plot_run
from airspring_rt.app.scenario import load_scenario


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
        "free_decay": analysed["free_decay"],
        "events": [
            {"t_s": e["t_s"], "kind": e["kind"], "name": e["name"], "detail": e["detail"]}
            for e in result.events
        ],
        "commands": result.commands,
        "final": result.final,
    }


def run_scenario_command(file: Path, out: Path, *, quiet: bool = False) -> int:
    scn = load_scenario(file)  # refuses a malformed scenario before anything runs
    out.mkdir(parents=True, exist_ok=True)
    result = run_scenario(scn, out)
    summary = summary_of(result)
    (out / "summary.json").write_text(
        json.dumps(json_safe(summary), indent=2, allow_nan=False, default=str)
    )
    cols = dict(result.columns)
    plot_run(
        cols, out / "plot.png", f"{file.name}: {scn.description}", scn.cfg.spring.design_height_m
    )
    if quiet:
        print(out / "summary.json")
        return 0
    m = summary["metrics"]
    in_m = 0.0254
    print(f"{file}: {scn.duration_s:g} s simulated in {result.wall_s:.2f} s "
          f"({summary['realtime_factor']:.0f}x real time), io {scn.io}")  # fmt: skip
    print(f"  max |height error| {m['max_abs_height_error_m'] / in_m:.5f} in, final error "
          f"{m['final_height_error_m'] / in_m:+.5f} in, max pressure "
          f"{m['max_pressure_gauge_pa'] / 6894.757:.1f} psig")  # fmt: skip
    for s in summary["steps"]:
        print(
            f"  step {s['size_m'] / in_m:+.3f} in at {s['t_step_s']:.2f} s: overshoot "
            f"{s['overshoot_percent']:.1f} %, settling 5 % {s['settling_5pct_s']:.2f} s"
        )
    refused = [c for c in result.commands if not c["accepted"]]
    for c in refused:
        print(f"  refused at {c['t_s']:.3f} s: {c['do']}: {c['reason']}")
    print(f"  final: {summary['final']}")
    print(f"  wrote {out / 'summary.json'}, {out / 'run.mcap'}, {out / 'plot.png'}")
    return 0
