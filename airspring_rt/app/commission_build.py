"""``airspringctl commission build``: a live stand's programme results into the deliverables
of a commissioning (the calibrated overlay, the re-tuned gains, the report with its figures).

The daemon writes one directory per ended programme (``RECORD_DIR/programmes/<time>-<name>/``:
``summary.json`` and ``traces.json``, :mod:`airspring_rt.app.programme_host`). ``build`` reads
any number of them (a result directory, or a directory holding result directories), keeps the
last *completed* result of each programme (the last aborted one when none completed, so the
report says so), runs :func:`~airspring_rt.app.commission.identify` over all of them together
and writes, as ``commission rehearse`` does, ``calibrated.yaml`` (``base:`` the stand's config;
never applied: loading it is the operator's step), ``report.md`` with ``figure7..10.png``,
``summary.json``, a copy of every result used under ``results/`` and, given the daemon's
recordings, each programme's span of them in ``commissioning.mcap`` (:func:`copy_spans`).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from airspring_rt import physics as ph
from airspring_rt.app.commission import (
    WRITTEN,
    Rehearsal,
    StepCheck,
    identify,
    overlay_text,
)
from airspring_rt.config import StandConfig
from airspring_rt.programmes import fits
from airspring_rt.programmes.base import Programme, Trace

__all__ = ["BuildError", "LoadedResult", "build", "find_results", "load_results"]


class BuildError(ValueError):
    """Bad input to ``commission build`` (exit status 2): the reason, for the operator."""


def _num(x: Any) -> float:
    return math.nan if x is None else float(x)


class LoadedResult(Programme):
    """One programme's result, read back from the daemon's result directory (what
    :func:`identify` and the report read of a programme: status, times, traces, notes)."""

    def __init__(self, cfg: StandConfig, path: Path) -> None:
        super().__init__(cfg)
        try:
            summary = json.loads((path / "summary.json").read_text(encoding="utf-8"))
            raw = json.loads((path / "traces.json").read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise BuildError(f"{path}: not a readable programme result: {exc}") from exc
        self.path = path
        self.summary_json: dict[str, Any] = summary
        self.name = str(summary["programme"])
        self.title = str(summary.get("title") or self.name)
        self.status = str(summary["status"])
        self.reason = str(summary.get("reason") or "")
        self.start_t_s = _num(summary.get("start_t_s"))
        self.end_t_s = _num(summary.get("end_t_s"))
        self.notes = [str(n) for n in summary.get("notes") or []]
        self.ended_utc = str(summary.get("ended_utc") or "")
        self.traces = [
            Trace(
                str(t["tag"]),
                {k: _num(v) for k, v in (t.get("meta") or {}).items()},
                {k: [_num(v) for v in col] for k, col in t["cols"].items()},
            )
            for t in raw
        ]

    def script(self) -> Any:  # pragma: no cover - a result is not run
        raise NotImplementedError


def find_results(paths: Sequence[Path]) -> list[Path]:
    """Every result directory under ``paths`` (each one, or the result directories it holds,
    in name order: the daemon's names start with the UTC time)."""
    out: list[Path] = []
    for p in paths:
        if not p.is_dir():
            raise BuildError(f"{p}: no such directory")
        if (p / "summary.json").is_file():
            out.append(p)
            continue
        found = sorted(c for c in p.iterdir() if (c / "summary.json").is_file())
        if not found:
            raise BuildError(
                f"{p}: no programme results in it (a directory with summary.json and "
                "traces.json, or one holding such directories, e.g. RECORD_DIR/programmes)"
            )
        out += found
    if not out:
        raise BuildError("no programme results given")
    return out


def _stand_config(dirs: list[Path], config: Path | None) -> tuple[Path, StandConfig]:
    from airspring_rt.app.config_loader import load_config
    from airspring_rt.errors import ConfigError

    ids: set[str] = set()
    named: set[str] = set()
    for d in dirs:
        s = json.loads((d / "summary.json").read_text(encoding="utf-8"))
        ids.add(str(s.get("stand_id")))
        if s.get("config"):
            named.add(str(s["config"]))
    if config is None:
        if len(named) != 1:
            raise BuildError(
                "the results name " + (f"{len(named)} stand configs ({', '.join(sorted(named))})"
                                       if named else "no stand config")
                + ": give the stand's config with --stand"
            )  # fmt: skip
        config = Path(next(iter(named)))
    try:
        cfg = load_config(config)
    except (ConfigError, OSError) as exc:
        raise BuildError(f"stand config {config}: {exc}") from exc
    if ids != {cfg.stand_id}:
        raise BuildError(
            f"the results are of stand(s) {', '.join(sorted(ids))}, the config {config} is of "
            f"{cfg.stand_id}"
        )
    return config, cfg


def load_results(
    paths: Sequence[Path], config: Path | None = None
) -> tuple[Path, StandConfig, dict[str, LoadedResult], list[LoadedResult]]:
    """(stand config path, config, the result used per programme, every result read)."""
    dirs = find_results(paths)
    config_path, cfg = _stand_config(dirs, config)
    every = [LoadedResult(cfg, d) for d in dirs]
    used: dict[str, LoadedResult] = {}
    for r in every:  # later wins; a completed result over an aborted one
        if r.status == "done" or used.get(r.name) is None or used[r.name].status != "done":
            used[r.name] = r
    return config_path, cfg, used, every


def _weight(cfg: StandConfig, progs: dict[str, LoadedResult]) -> float:
    """The commissioning weight: the bounce's (or the area sweep's), else the reference."""
    for name, tag in (("sealed_bounce", "decay"), ("area_slope", "point")):
        p = progs.get(name)
        if p is not None:
            for t in p.traces:
                w = t.meta.get("weight_n", math.nan)
                if t.tag == tag and math.isfinite(w):
                    return w
    return ph.tuning(cfg).reference_weight_n


def _steps(cfg: StandConfig, used: dict[str, LoadedResult], label: str) -> StepCheck | None:
    """The figure-10 check of the completed step results among ``used`` (None: there are none)."""
    sr: dict[str, fits.StepResult | None] = {}
    for m in ("type0", "type1"):
        p = used.get(f"step_{m}")
        done = p is not None and p.status == "done"
        tr = [t for t in p.traces if t.tag == "step"] if p is not None and done else []
        sr[m] = fits.fit_step(tr[0], cfg, m) if tr else None
    if sr["type0"] is None and sr["type1"] is None:
        return None
    return StepCheck(label, sr["type0"], sr["type1"])


def _samples(r: LoadedResult) -> dict[int, float]:
    """The recorded samples of ``r`` (loop time ns -> height): the recording must hold cycle
    reports with exactly these, or its span is not this programme's."""
    out: dict[int, float] = {}
    for t in r.traces:
        for t_s, h in zip(t.cols.get("t_s") or [], t.cols.get("height_m") or [], strict=False):
            if math.isfinite(t_s) and math.isfinite(h):
                out[round(t_s * 1e9)] = h
    return out


#: Share of a programme's recorded samples the recording must hold (the recorder may drop).
SPAN_MATCH = 0.9


def copy_spans(
    recordings: Sequence[Path], results: Sequence[LoadedResult], dst: Path
) -> tuple[dict[str, int], list[str]]:
    """Cut each programme's span (its start to end on the loop clock) out of the daemon's
    recordings (MCAP files, or directories of them) into ``dst``: the cycle reports, the
    events in between, and a start and an end event per programme on ``/commission/programme``.
    A span counts only where the recording holds 90 % of the programme's recorded samples
    exactly (another run's recording does not). Keys: the result directories' names.
    (messages per result, results not found)."""
    from airspring_rt.app.commission import _PROGRAMME_SCHEMA, PROGRAMME_TOPIC
    from airspring_rt.app.lockstep import _EVENT_SCHEMA, CYCLE_TOPIC, EVENTS_TOPIC, _report_schema
    from drivers.recorder import McapRecorder, read_messages

    files: list[Path] = []
    for p in recordings:
        if p.is_dir():
            files += sorted(p.glob("*.mcap"))
        elif p.is_file():
            files.append(p)
        else:
            raise BuildError(f"--recording {p}: no such file or directory")
    if not files:
        raise BuildError("--recording: no .mcap file in " + ", ".join(map(str, recordings)))
    spans = [(r, round(r.start_t_s * 1e9), round(r.end_t_s * 1e9), _samples(r)) for r in results
             if math.isfinite(r.start_t_s) and math.isfinite(r.end_t_s)]  # fmt: skip
    cycles: dict[str, list[tuple[int, str, Any]]] = {r.path.name: [] for r, *_ in spans}
    matched = dict.fromkeys(cycles, 0)
    try:
        for f in files:
            for _, log_ns, data in read_messages(f, CYCLE_TOPIC):
                t = data.get("t_ns") if isinstance(data, dict) else None
                if not isinstance(t, int):
                    continue
                for r, a, b, samples in spans:
                    if a <= t <= b:
                        cycles[r.path.name].append((log_ns, CYCLE_TOPIC, data))
                        if t in samples and samples[t] == data.get("height_m"):
                            matched[r.path.name] += 1
    except (OSError, ValueError) as exc:
        raise BuildError(f"--recording: cannot read it: {exc}") from exc
    found = {r.path.name for r, _, _, smp in spans
             if smp and matched[r.path.name] >= SPAN_MATCH * len(smp)}  # fmt: skip
    windows = {n: (c[0][0], c[-1][0]) for n, c in cycles.items() if n in found and c}
    events: dict[str, list[tuple[int, str, Any]]] = {n: [] for n in windows}
    for f in files:
        for _, log_ns, data in read_messages(f, EVENTS_TOPIC):
            for n, (lo, hi) in windows.items():
                if lo <= log_ns <= hi:
                    events[n].append((log_ns, EVENTS_TOPIC, data))
    rec = McapRecorder(dst, overwrite=True, flush_interval_s=None, fsync=False)
    counts: dict[str, int] = {}
    try:
        rec.register(CYCLE_TOPIC, "airspring.CycleReport", _report_schema())
        rec.register(EVENTS_TOPIC, "airspring.Event", _EVENT_SCHEMA)
        rec.register(PROGRAMME_TOPIC, "airspring.commission.Event", _PROGRAMME_SCHEMA)
        for n, (lo, hi) in sorted(windows.items(), key=lambda kv: kv[1]):
            r = next(x for x, *_ in spans if x.path.name == n)
            rows = sorted(cycles[n] + events[n], key=lambda m: m[0])
            start = {"t_s": r.start_t_s, "programme": r.name, "kind": "start",
                     "detail": f"{r.title} ({n})"}  # fmt: skip
            rec.write(PROGRAMME_TOPIC, lo, start)
            for log_ns, topic, data in rows:
                rec.write(topic, log_ns, data)
            end = {"t_s": r.end_t_s, "programme": r.name, "kind": r.status,
                   "detail": r.reason or "completed"}  # fmt: skip
            rec.write(PROGRAMME_TOPIC, hi, end)
            counts[n] = len(rows)
    finally:
        rec.close()
    return counts, sorted(r.path.name for r, *_ in spans if r.path.name not in found)


def build(
    paths: Sequence[Path],
    out_dir: Path,
    config: Path | None = None,
    after: Sequence[Path] = (),
    recordings: Sequence[Path] = (),
) -> tuple[Rehearsal, list[LoadedResult]]:
    """Identify over every result in ``paths`` and write the deliverables into ``out_dir``.
    ``after``: results of ``step_type0``/``step_type1`` run with the overlay loaded (a
    previous build's), compared in the report with the steps under the stand config."""
    from airspring_rt.app.commission import write_outputs
    from airspring_rt.app.config_loader import load_config
    from airspring_rt.errors import ConfigError

    wall0 = time.perf_counter()
    config_path, cfg, used, _every = load_results(paths, config)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise BuildError(f"--out {out_dir}: {exc.strerror or exc}") from exc
    progs: dict[str, Programme] = dict(used)
    failures: dict[str, str] = {}
    ident = identify(cfg, progs, failures)
    try:
        before = _steps(cfg, used, "stand config")
    except (ValueError, np.linalg.LinAlgError) as exc:
        before = None
        failures["steps"] = f"{type(exc).__name__}: {exc}"
    after_used: dict[str, LoadedResult] = {}
    if after:
        after_dirs = find_results(after)
        for d in after_dirs:
            r = LoadedResult(cfg, d)
            if r.name.startswith("step_") and (r.status == "done" or r.name not in after_used):
                after_used[r.name] = r
        if not after_used:
            raise BuildError("--after: no step_type0 or step_type1 result among "
                             + ", ".join(str(a) for a in after))  # fmt: skip
    results = out_dir / "results"
    for sub, r in [("", r) for r in used.values()] + [("after", r) for r in after_used.values()]:
        dst = results / sub / r.path.name  # the raw data of every test used
        dst.mkdir(parents=True, exist_ok=True)
        for f in ("summary.json", "traces.json"):
            shutil.copyfile(r.path / f, dst / f)
    overlay_path = None
    calibrated = None
    if any(k in WRITTEN for k in ident):
        base = os.path.relpath(config_path.resolve(), out_dir.resolve())
        stamp = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())
        times = {r.name: r.ended_utc for r in used.values() if r.ended_utc}
        overlay_path = out_dir / "calibrated.yaml"
        overlay_path.write_text(
            overlay_text(base, cfg, ident, "the stand's programme results", stamp, times),
            encoding="utf-8",
        )
        try:
            calibrated = load_config(overlay_path)
        except ConfigError as exc:  # an identified value outside the schema's range
            failures["overlay"] = str(exc)
    else:
        failures["overlay"] = "no constant of the config was identified: no overlay written"
    after_check = None
    if after_used:
        try:
            after_check = _steps(calibrated or cfg, after_used, "calibrated overlay")
        except (ValueError, np.linalg.LinAlgError) as exc:
            failures["after"] = f"{type(exc).__name__}: {exc}"
    listing = ", ".join(f"`results/{r.path.name}`" for r in used.values())
    raw = f"Raw data: each test's `summary.json` and `traces.json`, copied into {listing}."
    if recordings:
        spans, missing = copy_spans(recordings, list(used.values()) + list(after_used.values()),
                                    out_dir / "commissioning.mcap")  # fmt: skip
        raw += (" `commissioning.mcap`: each programme's span of the daemon's recording ("
                + ", ".join(f"{n} {k:,} messages" for n, k in spans.items()) + "; "
                "`/airspring/cycle`, `/airspring/events`, `/commission/programme`).")  # fmt: skip
        if missing:
            failures["recording"] = ("no span of the recording holds "
                                     + ", ".join(missing))  # fmt: skip
            raw += f" **Not in the recording given:** {', '.join(missing)}."
    reh = Rehearsal(
        cfg, cfg, _weight(cfg, used), progs, ident, {}, overlay_path, calibrated, before,
        after_check,
        [], time.perf_counter() - wall0, failures,
        origin=f"built from {len(used)} programme results of the stand",
        raw_data=raw,
    )  # fmt: skip
    write_outputs(reh, out_dir)
    return reh, list(used.values())
