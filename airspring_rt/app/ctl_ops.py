"""The operator commands of ``airspringctl`` that talk MAVLink to a running ``airspringd``.

The daemon's endpoint (``daemon.mavlink.address``) and signing key come from the same config
file the daemon runs (``--config``, else ``AIRSPRING_CONFIG``, else the repository's
``config/sim.yaml`` wherever you are). Before any command the CLI checks that the daemon
answering at that address runs the same stand (``stand_id``): a config for another stand is
refused (exit 2), so a forgotten ``--config`` never commands the wrong stand. Quantities are
written with their units (``set-height "0.1 in"``) and shown in the display units
(:mod:`airspring_rt.app.display`).

Exit status: 0 done; 1 the daemon refused (the reason is printed whole; a refused arm lists
every failing check); 2 bad argument, name or config (one line: what was wrong, what is
allowed); 3 the daemon is unreachable (within ``--timeout``, 2 s).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from airspring_rt.app.display import Display, choose
from airspring_rt.errors import AirspringError

EXIT_OK, EXIT_REFUSED, EXIT_BAD_INPUT, EXIT_UNREACHABLE = 0, 1, 2, 3

# step --square bounds (figure 10 used a 10 s period)
SQUARE_PERIOD_S = (0.5, 600.0)
SQUARE_CYCLES = (1, 100)
PARAM_NAME_MAX = 16  # PARAM_SET's param_id is char[16]


class UnreachableError(Exception):
    pass


class BadInputError(AirspringError):
    """A bad argument: exit 2 with this one line."""


# -- helpers ------------------------------------------------------------------------------


def seconds_0_1_to_60(text: str) -> float:
    """argparse type of --timeout and watch --interval: a finite number of seconds, 0.1 .. 60."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not (math.isfinite(v) and 0.1 <= v <= 60.0):
        raise argparse.ArgumentTypeError(f"{text} s is out of range; allowed 0.1 .. 60")
    return v


def _count(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if n < 0:
        raise argparse.ArgumentTypeError(f"{n} is out of range; allowed 0 (never stop) or more")
    return n


def _display(args: argparse.Namespace, cfg: Any = None) -> Display:
    return Display(choose(getattr(cfg, "display_units", None), getattr(args, "units", None)))


def _cfg(args: argparse.Namespace) -> Any:
    from airspring_rt.app.cli import load_selected_config

    return load_selected_config(args)


def _client(args: argparse.Namespace, *, check_stand: bool = True) -> Any:
    from drivers.mavlink_link import MavlinkClient, MavlinkError, load_signing_key

    cfg = _cfg(args)
    m = cfg.daemon.mavlink
    host, _, port = m.address.rpartition(":")
    try:
        key = load_signing_key(Path(m.signing_key)) if m.signing_key else None
    except MavlinkError as exc:
        raise BadInputError(f"daemon.mavlink.signing_key in {cfg.source}: {exc}") from exc
    try:
        c: Any = MavlinkClient(host.strip("[]"), int(port), signing_key=key, timeout_s=args.timeout)
        c.wait_heartbeat()
    except MavlinkError as exc:
        raise UnreachableError(f"airspringd at {m.address} does not answer: {exc}") from exc
    c.cfg = cfg
    if check_stand:
        st = _full_status(c)
        theirs = st.get("stand_id")
        if theirs is not None and theirs != cfg.stand_id:
            raise BadInputError(
                f"the daemon at {m.address} runs stand '{theirs}' ({st.get('config')}), but "
                f"{cfg.source} is for stand '{cfg.stand_id}'; pass that stand's --config"
            )
        c.last_status = st
    return c


def _full_status(c: Any) -> dict[str, Any]:
    from drivers.mavlink_link import MavlinkError

    try:
        text = c.status_report()
    except MavlinkError as exc:
        raise UnreachableError(str(exc)) from exc
    try:
        st: dict[str, Any] = json.loads(text)
    except ValueError as exc:
        raise UnreachableError(f"the daemon's status is not JSON: {exc}") from exc
    if "error" in st:
        raise AirspringError(f"the daemon could not assemble its status: {st['error']}")
    return st


def quantity(text: str, si_unit: str, what: str, d: Display) -> float:
    """An operator's quantity, or a one-line error in plain words."""
    from airspring_rt.app.units import QuantityError, parse_quantity  # pint: only when needed

    try:
        v = parse_quantity(text, si_unit)
    except QuantityError as exc:
        raise BadInputError(
            f"{what}: cannot use {text!r}: {exc}; write e.g. {d.example(si_unit)}"
        ) from exc
    return v


def _result(ok: bool, reason: str, what: str) -> int:
    if ok:
        print(f"{what}: accepted{': ' + reason if reason else ''}")
        return EXIT_OK
    print(f"{what}: refused: {reason or 'no reason given'}", file=sys.stderr)
    return EXIT_REFUSED


def _split_checks(reason: str) -> list[str]:
    """'arming refused: a: x; v=1; b: y; w=2' -> ['a: x; v=1', 'b: y; w=2'] (each failing
    check starts with its row name and a colon)."""
    body = reason.removeprefix("arming refused: ")
    parts = body.split("; ")
    out: list[str] = []
    for part in parts:
        head = part.split(":", 1)[0]
        if out and (" " in head or ":" not in part or "=" in head):
            out[-1] += "; " + part
        else:
            out.append(part)
    return out


# -- rendering ----------------------------------------------------------------------------


def _values_text(values: list[Any], d: Display) -> str:
    out = []
    for name, v in values:
        if v is None:
            out.append(f"{name}=unknown")
            continue
        for suffix, kind in (("_m2_s", "leak"), ("_n_s", "force_rate"), ("_kg_s", "mass_flow"),
                             ("_m_s", "speed"), ("_pa", "pressure"), ("_n", "force"),
                             ("_m", "length")):  # fmt: skip
            if name.endswith(suffix):
                out.append(f"{name[: -len(suffix)]}={d.text(kind, v)}")
                break
        else:
            out.append(f"{name}={v:.6g}")
    return ", ".join(out)


def height_bar(err_m: float | None, window_m: float | None, width: int = 41) -> str:
    """The height error against the ±exciter window, e.g. ``[----|---*----|----]``."""
    if err_m is None or not window_m:
        return "[" + " " * width + "] (no reading)"
    span = 2.0 * window_m  # the bar shows ±2 windows
    half = width // 2
    pos = half + round(max(-1.0, min(1.0, err_m / span)) * half)
    lo, hi = half - half // 2, half + half // 2
    cells = ["-"] * width
    cells[lo] = cells[hi] = "|"
    cells[half] = "+"
    cells[pos] = "*" if abs(err_m) <= window_m else "X"
    return "[" + "".join(cells) + "]"


def format_status(st: dict[str, Any], d: Display) -> str:
    lines: list[str] = []
    add = lines.append
    add(f"stand      {st.get('stand_id')}  ({st.get('config')})")
    add(f"state      {st.get('state')}   mode {st.get('mode')}   action {st.get('safety_action')}"
        f" -> {st.get('reaction')}")  # fmt: skip
    for cause in st.get("fault_cause", []):
        add(f"fault by   {cause}")
    for title, key in (("trip", "trips_active"), ("latched", "trips_latched")):
        for t in st.get(key, []):
            add(f"{title:<10} {t['name']} ({t.get('action', '?')}): {t.get('reason', '')}")
            if t.get("tripped_detail"):
                add(f"             at trip: {t['tripped_detail']}")
            if t.get("advice"):
                add(f"             advice:  {t['advice']}")
            if t.get("values_now"):
                add(f"             now:     {_values_text(t['values_now'], d)}")
            if t.get("clear_text"):
                add(f"             clear:   {t['clear_text']}; reset now: "
                    f"{t.get('reset_possible', '?')}")  # fmt: skip
    if not st.get("trips_active") and not st.get("trips_latched"):
        add("trips      none")
    ready = st.get("ready_to_arm", {})
    if st.get("armed"):
        add("arming     armed")
    elif ready.get("ready"):
        add("arming     ready to arm (every pre-arm check passes)")
    else:
        why = ready.get("why_not", [])
        add(f"arming     NOT ready: {len(why)} failing check{'s' if len(why) != 1 else ''}")
        for w in why:
            add(f"             - {w}")
    ex = st.get("exciter", {})
    perm = "permitted" if ex.get("permitted_now") else f"not permitted: {ex.get('why_not')}"
    add(f"exciter    {'ON' if ex.get('enabled') else 'off'}, "
        f"{'requested' if ex.get('requested') else 'not requested'}, {perm}")  # fmt: skip
    sp = st.get("setpoint", {})
    win = sp.get("exciter_window_m")
    add(f"set-point  target {d.text('length', sp.get('target_m'), sign=True)}, active "
        f"{d.text('length', sp.get('active_m'), sign=True)} (relative to H)")  # fmt: skip
    err = sp.get("error_m")
    add(f"height err {d.text('small_length', err, sign=True)}  {height_bar(err, win)} "
        f"window ±{d.text('length', win)}")  # fmt: skip
    me = st.get("measurements", {})
    add(f"height     {d.text('length', me.get('height_m'))}   pressure "
        f"{d.text('pressure', me.get('pressure_gauge_pa'))}   supply "
        f"{d.text('pressure', me.get('supply_pressure_gauge_pa'))}")  # fmt: skip
    vc, vp = me.get("valve_command"), me.get("valve_position")
    add(f"valve      command {d.text('fraction', vc)} open, stem {d.text('fraction', vp)};"
        f" bleed {'open' if me.get('bleed_open') else 'closed'}, isolation "
        f"{'open' if me.get('isolation_open') else 'closed'}")  # fmt: skip
    pers = st.get("personnel")
    if pers:
        limit = d.text("pressure", pers.get("personnel_pressure_pa"))
        bound = pers.get("pressure_bound_pa")
        pg = (st.get("measurements") or {}).get("pressure_gauge_pa")
        above = pg is None or pg > (pers.get("personnel_pressure_pa") or 0.0)
        if not pers.get("pressure_unproven"):
            if above:
                add(f"people     KEEP OUT: spring at {d.text('pressure', pg)}, above {limit}")
            else:
                add(f"people     spring at {d.text('pressure', pg)}, below {limit} (transducer, "
                    "switch and force balance agree)")  # fmt: skip
        elif bound is not None:
            add(f"people     KEEP OUT: the pressure readings are distrusted; worst case "
                f"{d.text('pressure', bound)} bleeding down, proven below {limit} only "
                f"once that bound is")  # fmt: skip
        else:
            add(f"people     KEEP OUT: the spring cannot be proven below {limit}")
    w = st.get("weight", {})
    add(f"weight     estimate {d.text('force', w.get('estimate_n'))}; rate announced "
        f"{d.text('force_rate', w.get('announced_rate_n_s'))}, estimated "
        f"{d.text('force_rate', w.get('estimated_rate_n_s'))}")  # fmt: skip
    add(f"gas        leak {d.text('leak', me.get('leak_m2_s'))}, bounce "
        f"{d.text('small_length', me.get('bounce_amplitude_m'))}")  # fmt: skip
    for name, nd in (st.get("nodes") or {}).items():
        if not isinstance(nd, dict):
            add(f"nodes      {name}: {nd}")
            continue
        age = nd.get("heartbeat_age_ms")
        hb = "no heartbeat" if age is None else f"heartbeat {age:.0f} ms old"
        emcy = ", ".join(nd.get("emcy_active") or []) or "none"
        why = f" ({nd['failure']})" if nd.get("failure") else ""
        add(f"node       {name} (id {nd.get('node_id')}) {nd.get('nmt') or 'silent'}, "
            f"{nd.get('phase')}{why}; {hb} (limit {nd.get('heartbeat_timeout_ms', 0):.0f} ms); "
            f"EMCY active: {emcy}")  # fmt: skip
    sim = st.get("sim")
    if sim is not None:
        from sim_plant.faults import FAULTS

        faults = sim.get("faults", {})
        ftext = ", ".join(
            n if FAULTS.get(n) is None else f"{n} {d.si_text(v, FAULTS[n] or '')}"
            for n, v in faults.items()
        )
        inp = sim.get("inputs", {})
        add(f"simulator  faults: {ftext or 'none'}; E-stop "
            f"{'released' if inp.get('estop_ok') else 'PRESSED'}, personnel zone "
            f"{'clear' if inp.get('zone_clear') else 'BREACHED'}")  # fmt: skip
    lp = st.get("loop", {})
    lat = lp.get("lateness", {})
    ex_ = lp.get("execution", {})
    add(f"loop       {lp.get('cycles')} cycles of {lp.get('period_ms', 0):g} ms, missed "
        f"{lp.get('missed_periods')}, late p99 {lat.get('p99_ns', 0) / 1e3:.0f} us max "
        f"{lat.get('max_ns', 0) / 1e3:.0f} us, exec p99 {ex_.get('p99_ns', 0) / 1e3:.0f} us, "
        f"dropped reports {lp.get('dropped_reports')} "
        f"(gaps seen {lp.get('reports_lost')})")  # fmt: skip
    lm = lp.get("last_minute")
    if lm:
        add(f"last min   {lm.get('missed_periods', 0)} missed periods, worst gap "
            f"{lm.get('worst_gap_ms', 0):.1f} ms, p99 lateness {lm.get('late_p99_us', 0):.0f} us, "
            f"p99 execution {lm.get('exec_p99_us', 0):.0f} us (uncapped)")  # fmt: skip
    if "programme" in st:
        add(f"programme  {programme_line(st['programme'])}")
        res = (st["programme"] or {}).get("result")
        if res:
            vals = ", ".join(f"{k} {v['value']:.6g} ± {v['u95']:.2g} {v['unit']}"
                             for k, v in (res.get("fits") or {}).items())  # fmt: skip
            add(f"last run   {res.get('programme')} {res.get('status')} ({res.get('state')})"
                f"{': ' + vals if vals else ''}")  # fmt: skip
    rec = st.get("recording")
    add(f"recording  {'n/a' if rec is None else ('on' if rec else 'paused')}")
    for name, f in (st.get("sink_failures") or {}).items():  # an output that raised
        add(f"sink       {name} failed {f.get('count')} time(s), last in {f.get('last_call')}: "
            f"{f.get('last_error')}")  # fmt: skip
    for msg in st.get("messages", [])[-5:]:
        t = time.strftime("%H:%M:%S", time.localtime(msg.get("wall_time_ns", 0) / 1e9))
        add(f"message    {t} {msg.get('kind')} {msg.get('name')}: {msg.get('detail')}")
    return "\n".join(lines)


# -- commands -----------------------------------------------------------------------------


def cmd_status(args: argparse.Namespace) -> int:
    c = _client(args)
    st = c.last_status
    if args.json:
        from drivers.mavlink_link import MavlinkError

        try:  # the telemetry a ground station sees, for scripts that read it
            tel = c.status()
            st["values"] = tel["values"]
            st["sensors"] = tel["sensors"]
        except MavlinkError:
            pass
        print(json.dumps(st, indent=2, default=str))
    else:
        print(format_status(st, _display(args, c.cfg)))
    return EXIT_OK


def cmd_watch(args: argparse.Namespace) -> int:
    c = _client(args)
    d = _display(args, c.cfg)
    n = 0
    try:
        while args.count == 0 or n < args.count:
            st = c.last_status if n == 0 else _full_status(c)
            sys.stdout.write("\x1b[2J\x1b[H" if sys.stdout.isatty() else "")
            print(time.strftime("%H:%M:%S"), "airspringd", c.cfg.daemon.mavlink.address)
            print(format_status(st, d), flush=True)
            n += 1
            if args.count == 0 or n < args.count:
                time.sleep(args.interval)
    except KeyboardInterrupt:
        pass
    return EXIT_OK


def cmd_checks(args: argparse.Namespace) -> int:
    """Every pre-arm check that fails now, and the config's design checks; never arms."""
    from airspring_rt.app.design import design_checks

    c = _client(args)
    st = c.last_status
    ready = st.get("ready_to_arm", {})
    if st.get("armed"):
        print("pre-arm    armed already (the checks are the interlock rows; see status)")
    elif ready.get("ready"):
        print("pre-arm    PASS: every pre-arm check passes")
    else:
        for w in ready.get("why_not", []):
            print(f"pre-arm    FAIL {w}")
    checks = design_checks(c.cfg)
    for chk in checks:
        if not chk.ok:
            verdict = "FAIL" if chk.blocking else "FAIL (advisory)"
            print(f"design     {verdict} {chk.name}: {chk.detail}")
    passed = [chk.name for chk in checks if chk.ok]
    print(f"design     PASS {len(passed)} of {len(checks)}: {', '.join(passed)}"
          " (`airspringctl design` for the numbers)")  # fmt: skip
    return EXIT_OK if st.get("armed") or ready.get("ready") else EXIT_REFUSED


def cmd_simple(args: argparse.Namespace) -> int:
    d = _display(args, _cfg(args))
    op = args.op
    # values first: a bad one is exit 2 whether or not a daemon answers
    h = quantity(args.height, "m", "set-height", d) if op == "set-height" else 0.0
    rate = quantity(args.rate, "N/s", "weight-rate", d) if op == "weight-rate" else 0.0
    c = _client(args)
    if op == "arm":
        ok, _, reason = c.arm()
        if not ok and reason.startswith("arming refused: "):
            checks = _split_checks(reason)
            print(f"arm: refused: {len(checks)} failing check{'s' if len(checks) != 1 else ''}:",
                  file=sys.stderr)  # fmt: skip
            for chk in checks:
                print(f"  - {chk}", file=sys.stderr)
            return EXIT_REFUSED
    elif op == "disarm":
        ok, _, reason = c.disarm()
    elif op == "reset":
        ok, _, reason = c.reset()
    elif op == "mode":
        ok, _, reason = c.set_mode(args.mode)
        op = f"mode {args.mode}"
    elif op == "set-height":
        ok, _, reason = c.set_height(h)
        op = f"set-height {d.text('length', h, sign=True)}"
    elif op == "weight-rate":
        ok, _, reason = c.weight_rate(rate)
        op = f"weight-rate {d.text('force_rate', rate)}"
    elif op == "exciter":
        ok, _, reason = c.exciter(args.action == "request")
        op = f"exciter {args.action}"
    elif op == "record":
        ok, _, reason = c.record(args.action == "start")
        op = f"record {args.action}"
    else:  # pragma: no cover - argparse restricts op
        raise AssertionError(op)
    return _result(ok, reason, op)


def _bounded(text: str, lo: float, hi: float, what: str, *, integer: bool = False) -> float:
    try:
        v = int(text) if integer else float(text)
    except ValueError:
        kind = "a whole number" if integer else "a number of seconds"
        raise BadInputError(f"{what}: {text!r} is not {kind}; allowed {lo:g} .. {hi:g}") from None
    if not math.isfinite(v) or not lo <= v <= hi:
        raise BadInputError(f"{what}: {text} is out of range; allowed {lo:g} .. {hi:g}")
    return v


def cmd_step(args: argparse.Namespace) -> int:
    """One step, or a square wave of steps for identification (figure 10). The square wave
    is a programme the daemon runs (``square_step``, :mod:`airspring_rt.app.programme_host`):
    its edges fall on the loop's report clock, not the client's; ``--follow`` shows its
    progress until it ends (Ctrl-C aborts it: the set-point goes back where it started)."""
    d = _display(args, _cfg(args))
    size = quantity(args.size, "m", "step", d)
    period = cycles = None
    if args.square is not None:
        period = _bounded(args.square, *SQUARE_PERIOD_S, "step --square (period, s)")
        cycles = int(_bounded(str(args.cycles or 3), *SQUARE_CYCLES, "step --cycles", integer=True))
    elif args.cycles is not None:
        raise BadInputError("step --cycles: only with --square PERIOD_S")
    c = _client(args)
    label = d.text("length", size, sign=True)
    if period is None:
        ok, _, reason = c.step(size)
        return _result(ok, reason, f"step {label}")
    assert cycles is not None
    ok, _, reason = c.programme("start", "square_step", [period, cycles, size])
    what = f"square wave {label}, {cycles} cycles of {period:g} s"
    if not ok or not args.follow:
        code = _result(ok, reason, what)
        if ok:
            print("progress: `airspringctl status` (programme line); stop: "
                  "`airspringctl commission abort`")  # fmt: skip
        return code
    print(f"{what}: started; Ctrl-C aborts it", flush=True)
    return follow_programme(c, "square_step")


def programme_line(pg: dict[str, Any] | None) -> str:
    """The status's programme entry in one line."""
    if not pg or pg.get("programme") is None:
        return "idle"
    text = f"{pg['programme']} {pg.get('status')}"
    if pg.get("status") == "running":
        text += f" {100 * float(pg.get('progress') or 0):.0f} %: {pg.get('phase')}"
        if pg.get("prompt"):
            text += f"; ASKS: {pg['prompt']} (`airspringctl commission input VALUE`)"
    elif pg.get("reason"):
        text += f": {pg['reason']}"
    return text


def follow_programme(c: Any, name: str, interval_s: float = 1.0) -> int:
    """Print the programme's progress until it ends; Ctrl-C aborts it. 0 done, 1 otherwise."""
    shown = ""
    try:
        while True:
            pg = _full_status(c).get("programme") or {}
            line = programme_line(pg)
            if line != shown:
                print(f"{time.strftime('%H:%M:%S')} {line}", flush=True)
                shown = line
            if pg.get("programme") == name and pg.get("status") in ("done", "aborted", "refused"):
                return EXIT_OK if pg.get("status") == "done" else EXIT_REFUSED
            time.sleep(interval_s)
    except KeyboardInterrupt:
        ok, _, reason = c.programme("abort")
        print(f"{name}: Ctrl-C: abort {'sent' if ok else 'refused: ' + reason}")
        return EXIT_REFUSED


def cmd_sim(args: argparse.Namespace) -> int:
    """Fault injection into the daemon's embedded simulator (config/sim.yaml only)."""
    from sim_plant.faults import FAULTS

    d = _display(args, _cfg(args))
    if args.what == "fault":
        name = args.name
        if name not in FAULTS:
            raise BadInputError(f"sim fault: unknown fault {name!r}; known: {', '.join(FAULTS)}")
        unit = FAULTS[name]
        value = 0.0
        if args.clear:
            if args.value is not None:
                raise BadInputError(f"sim fault {name} --clear takes no value")
        elif unit is None:
            if args.value is not None:
                raise BadInputError(f"sim fault {name} takes no value (it is on or off)")
        else:
            if args.value is None:
                raise BadInputError(
                    f"sim fault {name} needs a value, e.g. {d.example(unit)}; "
                    f"to remove it: sim fault {name} --clear"
                )
            value = quantity(args.value, unit, f"sim fault {name}", d)
        c = _client(args)
        ok, _, reason = c.sim_fault(name, value, on=not args.clear)
        shown = "" if unit is None or args.clear else f" {d.si_text(value, unit)}"
        return _result(ok, reason, f"sim fault {name}{shown}{' clear' if args.clear else ''}")
    good = args.name_or_state in ("released", "clear")
    allowed = {"estop": ("pressed", "released"), "personnel_zone": ("breached", "clear")}
    if args.name_or_state not in allowed[args.name]:
        raise BadInputError(
            f"sim input {args.name}: {args.name_or_state!r} is not a state of it; "
            f"allowed: {' | '.join(allowed[args.name])}"
        )
    c = _client(args)
    ok, _, reason = c.sim_input(args.name, good)
    return _result(ok, reason, f"sim input {args.name} {args.name_or_state}")


def _param_name(c: Any, name: str) -> dict[str, float | int]:
    if len(name) > PARAM_NAME_MAX or not name.isascii() or not name:
        raise BadInputError(
            f"params: {name!r} is not a parameter name (at most {PARAM_NAME_MAX} ASCII "
            "characters); see `airspringctl params list`"
        )
    table: dict[str, float | int] = c.params_list()
    if name not in table:
        raise BadInputError(
            f"params: unknown parameter {name!r}; known: {', '.join(sorted(table))}"
        )
    return table


def _param_value(args: argparse.Namespace) -> float:
    try:
        value = float(args.value)
    except ValueError:
        raise BadInputError(f"params set {args.name}: {args.value!r} is not a number") from None
    if not math.isfinite(value) or abs(value) > 3.4e38:
        raise BadInputError(
            f"params set {args.name}: {args.value} is not a finite 32-bit number "
            "(MAVLink parameters are float32)"
        )
    return value


def cmd_params(args: argparse.Namespace) -> int:
    value = _param_value(args) if args.action == "set" else 0.0
    c = _client(args)
    if args.action == "list":
        for name, value in sorted(c.params_list().items()):
            print(f"{name:<16} {value}")
        return EXIT_OK
    table = _param_name(c, args.name)
    if args.action == "get":
        print(f"{args.name} {c.param_get(args.name)}")
        return EXIT_OK
    before = table[args.name]
    ok, now, reason = c.param_set(args.name, value)
    if not ok:
        print(f"params set {args.name} {args.value}: refused: {reason or 'no reason given'}; "
              f"{args.name} stays {now if not math.isnan(float(now)) else before}",
              file=sys.stderr)  # fmt: skip
        return EXIT_REFUSED
    print(f"{args.name} = {now} (was {before}); applied on the next cycle while disarmed")
    return EXIT_OK


def add_parsers(sub: Any, common: Any) -> None:
    """Register the operator commands on ``sub``; ``common(p)`` adds --config/--units/
    --timeout to a subparser (so they go before or after the subcommand)."""
    p = sub.add_parser("status", help="the daemon's state, trips, checks, exciter, loop (--json)")
    common(p)
    p.add_argument("--json", action="store_true", help="machine-readable (SI units in names)")
    p.set_defaults(func=cmd_status)
    p = sub.add_parser("watch", help="a refreshing status with the height error bar")
    common(p)
    p.add_argument("--interval", type=seconds_0_1_to_60, default=1.0,
                   help="seconds between refreshes (0.1 .. 60)")  # fmt: skip
    p.add_argument("--count", type=_count, default=0,
                   help="stop after N refreshes (0: never)")  # fmt: skip
    p.set_defaults(func=cmd_watch)
    p = sub.add_parser("checks", help="every failing pre-arm check and the design checks")
    common(p)
    p.set_defaults(func=cmd_checks)
    for op in ("arm", "disarm", "reset"):
        p = sub.add_parser(op, help=f"{op} the stand")
        common(p)
        p.set_defaults(func=cmd_simple, op=op)
    p = sub.add_parser("mode", help="type0 | type1 | sealed | standby")
    common(p)
    p.add_argument("mode", choices=("type0", "type1", "sealed", "standby"))
    p.set_defaults(func=cmd_simple, op="mode")
    p = sub.add_parser("set-height", help="height command relative to H, e.g. '0.1 in'")
    common(p)
    p.add_argument("height")
    p.set_defaults(func=cmd_simple, op="set-height")
    p = sub.add_parser("weight-rate", help="announce a weight rate, e.g. '-670 lb/s' (drain)")
    common(p)
    p.add_argument("rate")
    p.set_defaults(func=cmd_simple, op="weight-rate")
    p = sub.add_parser("step", help="step the height command, or --square PERIOD_S --cycles N")
    common(p)
    p.add_argument("size", help="e.g. '0.1 in'")
    p.add_argument("--square", default=None, help="period of a square wave, seconds (0.5..600)")
    p.add_argument("--cycles", default=None, help="square-wave cycles (1..100, default 3)")
    p.add_argument("--follow", action="store_true", help="with --square: show progress to the end")
    p.set_defaults(func=cmd_step)
    p = sub.add_parser("exciter", help="request | release the exciter permission")
    common(p)
    p.add_argument("action", choices=("request", "release"))
    p.set_defaults(func=cmd_simple, op="exciter")
    p = sub.add_parser("record", help="start | stop recording")
    common(p)
    p.add_argument("action", choices=("start", "stop"))
    p.set_defaults(func=cmd_simple, op="record")
    p = sub.add_parser("sim", help="the embedded simulator: fault NAME [VALUE] [--clear] | input")
    common(p)
    ssub = p.add_subparsers(dest="what", required=True, metavar="{fault,input}")
    f = ssub.add_parser("fault", help="inject or clear a fault (names: sim_plant/faults.py)")
    common(f)
    f.add_argument("name")
    f.add_argument("value", nargs="?", default=None, help="e.g. '2e-4 in^2/s' for leak")
    f.add_argument("--clear", action="store_true")
    f.set_defaults(func=cmd_sim)
    i = ssub.add_parser("input", help="estop pressed|released, personnel_zone breached|clear")
    common(i)
    i.add_argument("name", choices=("estop", "personnel_zone"))
    i.add_argument("name_or_state", choices=("pressed", "released", "breached", "clear"))
    i.set_defaults(func=cmd_sim)
    p = sub.add_parser("params", help="list | get NAME | set NAME VALUE")
    common(p)
    psub = p.add_subparsers(dest="action", required=True, metavar="{list,get,set}")
    q = psub.add_parser("list", help="every parameter and its value")
    common(q)
    q = psub.add_parser("get", help="one parameter")
    common(q)
    q.add_argument("name")
    q = psub.add_parser("set", help="change one parameter (only while disarmed)")
    common(q)
    q.add_argument("name")
    q.add_argument("value")
    p.set_defaults(func=cmd_params)


def run_op(args: argparse.Namespace) -> int:
    from drivers.mavlink_link import MavlinkError

    try:
        code: int = args.func(args)
        return code
    except UnreachableError as exc:
        print(f"airspringctl: {exc}", file=sys.stderr)
        return EXIT_UNREACHABLE
    except MavlinkError as exc:
        print(f"airspringctl: {exc}", file=sys.stderr)
        return EXIT_UNREACHABLE
