"""Scenario files: a test sequence to rehearse on the simulated plant.

A scenario names a stand configuration (relative to the scenario file), optional dotted
overrides of it (``set:``, the config's own YAML keys, e.g. ``bleed.nozzle_coefficient``), the
I/O path (``direct`` or ``can``), the plant's initial weight and start, a duration and a
timeline of actions. Every quantity carries its unit. A malformed scenario is refused before
anything runs, with the file, the line and the reason (:class:`ConfigError`).

Timeline actions (``at`` is the time from the start)::

    {at: "0 s", do: arm}                      {at: "0 s", do: disarm}
    {at: "0 s", do: mode, value: type1}       # type0 | type1 | sealed | standby
    {at: "5 s", do: step, value: "0.1 in"}    # change of the height command
    {at: "9 s", do: set_height, value: "0 in"}  # height command relative to H
    {at: "20 s", do: weight_ramp, rate: "670 lb/s", to: "20000 lb"}   # inform: true|false
    {at: "21 s", do: weight_rate, value: "-670 lb/s"}   # announce a rate only (no weight moves)
    {at: "30 s", do: exciter, force: "500 lbf", frequency: "12 Hz"}  # 0 lbf stops
    {at: "32 s", do: force_pulse, force: "5000 lbf", duration: "0.05 s"}
    {at: "33 s", do: exciter_request}         {at: "34 s", do: exciter_release}
    {at: "35 s", do: input, name: estop, value: pressed}   # pressed | released
    {at: "35 s", do: input, name: personnel_zone, value: breached}   # breached | clear
    {at: "36 s", do: supply, pressure: "0 psig"}           # supply pressure (0: supply lost)
    {at: "37 s", do: reset}
    {at: "38 s", do: fault, name: leak, value: "2e-4 in^2/s"}   # see sim_plant/faults.py
    {at: "39 s", do: clear_fault, name: leak}
    {at: "40 s", do: stall, duration: "150 ms"}   # the control loop stops running that long

``weight_ramp`` changes the plant's weight at ``rate`` toward ``to``; with ``inform: true``
(default) the test sequence also tells the controller the rate (feed-forward) from the start
to the end of the ramp, as a drain programme would.

Expectations (``expect:``), validated at load and checked after ``airspringctl scenario run``
(exit 1 naming each one that failed; the safety suite checks the same keys and more)::

    final_state: disarmed          # disarmed | armed | fault
    no_trips: true                 # no interlock tripped
    trip: estop                    # this trip (or the first of a list) happened ...
    action: vent                   # ... its row's action
    stimulus: "2 s"                # ... no earlier than this and
    within: "0.05 s"               # ... at most this long after it
    latched_until: "8 s"           # ... and the stand was not armed from the trip to here
    trips_only: [estop, node_lost] # no other trip
    trips_include: [estop]         # at least these
    refused: [arm]                 # these actions were refused at least once
    true_height_max: "0.3 in"      # plant truth, relative to H
    true_height_min: "-0.3 in"
    pressure_max: "100 psig"       # plant truth
    final_pressure_max: "20 psig"
    max_height_error: "0.01 in"    # |measured − command| while armed
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from airspring_rt.app.config_loader import load_config
from airspring_rt.app.units import QuantityError, parse_quantity
from airspring_rt.app.yamlsrc import Located, load_yaml
from airspring_rt.config import StandConfig
from sim_plant.faults import CAN_ONLY, FAULTS

_TOP_KEYS = {"config", "set", "io", "plant", "duration", "timeline", "description", "expect"}

# action -> {key: (si unit | None for words, required)}
_ACTIONS: dict[str, dict[str, tuple[str | None, bool]]] = {
    "arm": {},
    "disarm": {},
    "reset": {},
    "exciter_request": {},
    "exciter_release": {},
    "mode": {"value": (None, True)},
    "step": {"value": ("m", True)},
    "set_height": {"value": ("m", True)},
    "weight_rate": {"value": ("N/s", True)},
    "weight_ramp": {"rate": ("N/s", True), "to": ("N", True), "inform": (None, False)},
    "exciter": {"force": ("N", True), "frequency": ("Hz", True), "request": (None, False)},
    "force_pulse": {"force": ("N", True), "duration": ("s", True)},
    "input": {"name": (None, True), "value": (None, True)},
    "supply": {"pressure": ("Pa", True)},
    "stall": {"duration": ("s", True)},
    "fault": {"name": (None, True), "value": ("fault", False)},
    "clear_fault": {"name": (None, True)},
}
_WORDS: dict[tuple[str, str], tuple[str, ...]] = {
    ("mode", "value"): ("type0", "type1", "sealed", "standby"),
    ("input", "name"): ("estop", "personnel_zone"),
    ("fault", "name"): tuple(FAULTS),
    ("clear_fault", "name"): tuple(FAULTS),
}
_INPUT_VALUES = {"estop": ("pressed", "released"), "personnel_zone": ("breached", "clear")}
_WEIGHT_KEYS = {("weight_ramp", "rate"), ("weight_ramp", "to"), ("weight_rate", "value")}


@dataclass(frozen=True)
class Action:
    t_ns: int
    do: str
    args: dict[str, Any]
    line: int | None


@dataclass(frozen=True)
class Scenario:
    file: str
    cfg: StandConfig
    io: str
    weight_n: float
    start: str
    duration_s: float
    timeline: tuple[Action, ...]
    description: str = ""
    expect: dict[str, Any] = field(default_factory=dict)


def _q(doc: Located, path: str, raw: Any, unit: str, *, weight: bool = False) -> float:
    kind = "gauge" if unit == "Pa" else None
    try:
        return parse_quantity(raw, unit, pressure_kind=kind, weight=weight)
    except QuantityError as exc:
        raise doc.error(path, str(exc), found=raw, allowed=f"a quantity in {unit}") from exc


def load_scenario(path: str | Path) -> Scenario:
    p = Path(path)
    doc = load_yaml(p)
    d = doc.data
    if not isinstance(d, dict):
        raise doc.error("", "a scenario is a mapping with config, duration and timeline")
    for key in d:
        if key not in _TOP_KEYS:
            raise doc.error(key, "unknown key", found=key, allowed=", ".join(sorted(_TOP_KEYS)))
    for key in ("config", "duration", "timeline"):
        if key not in d:
            raise doc.error(key, "missing key")
    if not isinstance(d["config"], str):
        raise doc.error("config", "must be a file name", found=d["config"])
    cfg_path = (p.parent / d["config"]).resolve()
    if not cfg_path.is_file():
        raise doc.error("config", "configuration file not found", found=str(cfg_path))
    overrides = d.get("set") or {}
    if not isinstance(overrides, dict):
        raise doc.error("set", "must be a mapping of dotted config keys to values", found=overrides)
    cfg = load_config(
        cfg_path,
        overrides,
        overrides_file=str(p),
        overrides_lines=doc.lines,
        overrides_prefix="set",
    )
    io = d.get("io", "direct")
    if io not in ("direct", "can"):
        raise doc.error("io", "not an allowed choice", found=io, allowed="direct | can")
    plant = d.get("plant") or {}
    if not isinstance(plant, dict):
        raise doc.error("plant", "must be a mapping", found=plant)
    for key in plant:
        if key not in ("weight", "start"):
            raise doc.error(f"plant.{key}", "unknown key", found=key, allowed="weight, start")
    sim = cfg.sim
    if "weight" in plant:
        weight = _q(doc, "plant.weight", plant["weight"], "N", weight=True)
    elif sim is not None:
        weight = sim.initial_weight_n
    else:
        raise doc.error("plant.weight", "missing key (the config has no sim section)")
    if not cfg.vehicle.weight_min_n * 0.5 <= weight <= cfg.vehicle.weight_max_n * 1.2:
        raise doc.error(
            "plant.weight", "outside the configured vehicle weight range", found=plant["weight"]
        )
    start = plant.get("start", sim.start if sim else "at_height")
    if start not in ("at_height", "on_stops"):
        raise doc.error(
            "plant.start", "not an allowed choice", found=start, allowed="at_height | on_stops"
        )
    duration = _q(doc, "duration", d["duration"], "s")
    if not 0 < duration <= 24 * 3600:
        raise doc.error("duration", "out of range", found=d["duration"], allowed="0 s .. 24 h")
    tl = d["timeline"]
    if not isinstance(tl, list):
        raise doc.error("timeline", "must be a list of actions", found=tl)
    actions = []
    for i, raw in enumerate(tl):
        base = f"timeline[{i}]"
        if not isinstance(raw, dict):
            raise doc.error(base, "an action is a mapping like {at: '1 s', do: arm}", found=raw)
        if "at" not in raw or "do" not in raw:
            raise doc.error(base, "an action needs 'at' and 'do'", found=raw)
        do = raw["do"]
        if do not in _ACTIONS:
            raise doc.error(f"{base}.do", "unknown action", found=do, allowed=", ".join(_ACTIONS))
        t_s = _q(doc, f"{base}.at", raw["at"], "s")
        if not 0 <= t_s <= duration:
            raise doc.error(f"{base}.at", "outside the scenario's duration", found=raw["at"])
        spec = _ACTIONS[do]
        args: dict[str, Any] = {}
        for key, value in raw.items():
            if key in ("at", "do"):
                continue
            if key not in spec:
                allowed = ", ".join(spec) or "no arguments"
                raise doc.error(
                    f"{base}.{key}", f"unknown argument of {do}", found=key, allowed=allowed
                )
            unit, _ = spec[key]
            if unit == "fault":
                fault_unit = FAULTS.get(str(raw.get("name")))
                if fault_unit is None:
                    raise doc.error(
                        f"{base}.{key}", f"fault {raw.get('name')} takes no value", found=value
                    )
                args[key] = _q(doc, f"{base}.{key}", value, fault_unit)
            elif unit is None:
                words = _WORDS.get((do, key))
                if do == "input" and key == "value":
                    words = _INPUT_VALUES.get(str(raw.get("name")), ())
                if key in ("inform", "request"):
                    if not isinstance(value, bool):
                        raise doc.error(f"{base}.{key}", "must be true or false", found=value)
                elif words is not None and value not in words:
                    raise doc.error(
                        f"{base}.{key}",
                        "not an allowed choice",
                        found=value,
                        allowed=" | ".join(words),
                    )
                args[key] = value
            else:
                args[key] = _q(doc, f"{base}.{key}", value, unit, weight=(do, key) in _WEIGHT_KEYS)
        for key, (_, required) in spec.items():
            if required and key not in args:
                raise doc.error(f"{base}.{key}", f"missing argument of {do}")
        if do == "weight_ramp" and args["rate"] <= 0:
            raise doc.error(
                f"{base}.rate", "a ramp rate is a positive magnitude", found=raw["rate"]
            )
        if do == "fault":
            if FAULTS.get(args["name"]) is not None and "value" not in args:
                raise doc.error(f"{base}.value", f"fault {args['name']} needs a value")
            if args["name"] in CAN_ONLY and io != "can":
                raise doc.error(
                    f"{base}.name", "this fault exists only with io: can", found=args["name"]
                )
        if do in ("force_pulse", "stall") and args["duration"] <= 0:
            raise doc.error(f"{base}.duration", "must be positive", found=raw["duration"])
        actions.append(Action(round(t_s * 1e9), do, args, doc.line(f"{base}.do")))
    actions.sort(key=lambda a: a.t_ns)  # stable: same-time actions keep file order
    expect = d.get("expect") or {}
    if not isinstance(expect, dict):
        raise doc.error("expect", "must be a mapping", found=expect)
    validate_expect(doc, expect, duration)
    return Scenario(
        file=str(p),
        cfg=cfg,
        io=io,
        weight_n=weight,
        start=start,
        duration_s=duration,
        timeline=tuple(actions),
        description=str(d.get("description", "")),
        expect=expect,
    )


# expect key -> kind: "state", "bool", "names" (interlock rows), "actions", "length",
# "pressure", "time", "trip", "action"
EXPECT_KEYS: dict[str, str] = {
    "final_state": "state", "no_trips": "bool", "trip": "trip", "action": "action",
    "stimulus": "time", "within": "time", "latched_until": "time", "trips_only": "names",
    "trips_include": "names", "refused": "actions", "true_height_max": "length",
    "true_height_min": "length", "pressure_max": "pressure", "final_pressure_max": "pressure",
    "max_height_error": "length",
}  # fmt: skip
_STATES = ("disarmed", "armed", "fault")
_UNIT = {"length": "m", "pressure": "Pa", "time": "s"}


def _row_names() -> tuple[str, ...]:
    from airspring_rt.safety.table import NAMES

    return tuple(NAMES)


def validate_expect(doc: Located, expect: dict[str, Any], duration_s: float) -> None:
    """Refuse an ``expect:`` the run could not check: unknown keys, wrong types, unknown
    interlock or action names, quantities without units, ``within`` without ``stimulus``."""
    from airspring_rt.safety.actions import Action

    rows = _row_names()
    for key, raw in expect.items():
        path = f"expect.{key}"
        kind = EXPECT_KEYS.get(str(key))
        if kind is None:
            raise doc.error(path, "unknown expectation", found=key,
                            allowed=", ".join(EXPECT_KEYS))  # fmt: skip
        if kind == "state" and raw not in _STATES:
            raise doc.error(path, "not a state", found=raw, allowed=" | ".join(_STATES))
        elif kind == "bool" and not isinstance(raw, bool):
            raise doc.error(path, "must be true or false", found=raw)
        elif kind in ("names", "trip"):
            names = [raw] if kind == "trip" and isinstance(raw, str) else raw
            if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
                raise doc.error(path, "must be a list of interlock names", found=raw)
            bad = [n for n in names if n not in rows]
            if bad:
                raise doc.error(path, "unknown interlock", found=", ".join(bad),
                                allowed=", ".join(rows))  # fmt: skip
        elif kind == "actions":
            if not isinstance(raw, list) or not all(r in _ACTIONS for r in raw):
                raise doc.error(path, "must be a list of timeline actions", found=raw,
                                allowed=", ".join(_ACTIONS))  # fmt: skip
        elif kind == "action":
            labels = [a.label for a in Action if a is not Action.NONE]
            if raw not in labels:
                raise doc.error(path, "not an action", found=raw, allowed=" | ".join(labels))
        elif kind in _UNIT:
            v = _q(doc, path, raw, _UNIT[kind])
            if kind == "time" and not 0.0 <= v <= duration_s:
                raise doc.error(path, "outside the scenario's duration", found=raw)
    for dep in ("stimulus", "within", "action", "latched_until"):
        if dep in expect and "trip" not in expect:
            raise doc.error(f"expect.{dep}", "needs expect.trip (which trip it is about)")
    if ("within" in expect) != ("stimulus" in expect):
        raise doc.error("expect.within", "stimulus and within go together")


def check_expectations(expect: dict[str, Any], result: Any, summary: dict[str, Any]) -> list[str]:
    """Each failed expectation of a finished run, in plain words (empty: all met)."""
    import numpy as np

    from airspring_rt.config import IN_M, PSI_PA
    from airspring_rt.safety.params import SafetyParams
    from airspring_rt.safety.table import build_table

    if not expect:
        return []
    scn = result.scenario
    cfg = scn.cfg
    fails: list[str] = []
    trips = [e for e in result.events if e["kind"] == "trip"]
    names = [e["name"] for e in trips]
    cols = result.columns
    h0 = cfg.spring.design_height_m

    def q(key: str) -> float:
        kind = EXPECT_KEYS[key]
        gauge = "gauge" if kind == "pressure" else None
        return parse_quantity(expect[key], _UNIT[kind], pressure_kind=gauge)

    if "final_state" in expect and result.final["state"] != expect["final_state"]:
        fails.append(f"final_state: wanted {expect['final_state']}, ended {result.final['state']}")
    if expect.get("no_trips") and names:
        fails.append(f"no_trips: tripped {', '.join(dict.fromkeys(names))}")
    if "trips_only" in expect:
        extra = sorted(set(names) - set(expect["trips_only"]))
        if extra:
            fails.append(f"trips_only: also tripped {', '.join(extra)}")
    for n in expect.get("trips_include", ()):
        if n not in names:
            fails.append(
                f"trips_include: {n} never tripped (tripped: {', '.join(names) or 'none'})"
            )
    for do in expect.get("refused", ()):
        if not any(c["do"] == do and not c["accepted"] for c in result.commands):
            fails.append(f"refused: no {do} was refused")
    th = (cols["true_height_m"] - h0) if "true_height_m" in cols else None
    tp = cols.get("true_pressure_gauge_pa")
    limits = (  # key, series, reduce, sense (+1: at most, -1: at least), unit label, scale
        ("true_height_max", th, np.nanmax, 1, "in", IN_M),
        ("true_height_min", th, np.nanmin, -1, "in", IN_M),
        ("pressure_max", tp, np.nanmax, 1, "psig", PSI_PA),
        ("final_pressure_max", tp, lambda a: a[-1], 1, "psig", PSI_PA),
    )
    for key, series, reduce, sense, label, scale in limits:
        if key not in expect or series is None:
            continue
        got = float(reduce(series))
        if sense * (got - q(key)) > 1e-12:
            fails.append(f"{key}: reached {got / scale:+.4f} {label}, limit {expect[key]}")
    if "max_height_error" in expect:
        got = summary.get("metrics", {}).get("max_abs_height_error_m")
        if got is None or got > q("max_height_error"):
            shown = "never armed" if got is None else f"{got / IN_M:.5f} in"
            fails.append(f"max_height_error: {shown}, limit {expect['max_height_error']}")
    want = expect.get("trip")
    if want is not None:
        wanted = [want] if isinstance(want, str) else list(want)
        first = next((e for e in trips if e["name"] in wanted), None)
        if first is None:
            fails.append(
                f"trip: {' or '.join(wanted)} never tripped (tripped: {', '.join(names) or 'none'})"
            )
        else:
            t_trip = float(first["t_s"])
            if "action" in expect:
                table = {il.name: il for il in build_table(SafetyParams.from_config(cfg))}
                got_action = table[wanted[0]].action.label
                if got_action != expect["action"]:
                    fails.append(
                        f"action: {wanted[0]}'s action is {got_action}, not {expect['action']}"
                    )
            if "stimulus" in expect:
                dt = t_trip - q("stimulus")
                within = q("within")
                if not 0.0 <= dt <= within + 1e-9:
                    fails.append(
                        f"within: {first['name']} tripped {dt * 1e3:.1f} ms after the "
                        f"stimulus, allowed 0 .. {within * 1e3:.1f} ms"
                    )
            if "latched_until" in expect:
                t = cols["t_s"]
                sel = (t >= t_trip + 1e-3) & (t < q("latched_until"))
                if sel.any() and float(np.max(cols["armed"][sel])) > 0.5:
                    fails.append(f"latched_until: armed again before {expect['latched_until']}")
    return fails
