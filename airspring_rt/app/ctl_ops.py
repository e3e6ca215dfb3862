"""The operator commands of ``airspringctl`` that talk MAVLink to a running ``airspringd``.

The daemon's endpoint (``daemon.mavlink.address``) and signing key come from the same config
file the daemon runs (``--config``, default ``config/sim.yaml``). Quantities are written with
their units (``set-height "0.1 in"``) and shown with their names.

Exit status: 0 done; 1 the daemon refused (the reason is printed; a refused arm lists every
failing check); 2 bad argument or config; 3 the daemon is unreachable (within 2 s).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from airspring_rt.app.config_loader import load_config
from airspring_rt.app.units import QuantityError, parse_quantity
from airspring_rt.errors import ConfigError

EXIT_OK, EXIT_REFUSED, EXIT_BAD_INPUT, EXIT_UNREACHABLE = 0, 1, 2, 3
IN_M = 0.0254
PSI_PA = 6894.757293168


class UnreachableError(Exception):
    pass


def _client(args: argparse.Namespace) -> Any:
    from drivers.mavlink_link import MavlinkClient, MavlinkError, load_signing_key

    cfg = load_config(args.config)
    m = cfg.daemon.mavlink
    host, _, port = m.address.rpartition(":")
    key = load_signing_key(Path(m.signing_key)) if m.signing_key else None
    try:
        c = MavlinkClient(host.strip("[]"), int(port), signing_key=key, timeout_s=args.timeout)
        c.wait_heartbeat()
    except MavlinkError as exc:
        raise UnreachableError(f"airspringd at {m.address} does not answer: {exc}") from exc
    return c


def _length(text: str) -> float:
    try:
        return parse_quantity(text, "m")
    except QuantityError as exc:
        raise ConfigError(
            "<argument>", "height", str(exc), found=text, allowed="e.g. '0.1 in'"
        ) from exc


def _result(ok: bool, reason: str, what: str) -> int:
    if ok:
        print(f"{what}: accepted{': ' + reason if reason else ''}")
        return EXIT_OK
    print(f"{what}: refused: {reason or 'no reason given'}", file=sys.stderr)
    return EXIT_REFUSED


def _fmt_status(st: dict[str, Any]) -> str:
    v = st.get("values", {})
    lines = [
        f"state      {st['state']}{' (armed)' if st.get('armed') else ''}",
        f"mode       {st.get('mode')}",
        f"ready      {'yes' if st.get('ready_to_arm') else 'no'}",
    ]
    if "h_err_m" in v:
        lines.append(
            f"height err {v['h_err_m'] / IN_M * 1000:+.2f} mil ({v['h_err_m'] * 1e3:+.3f} mm)"
        )
    if "h_m" in v:
        lines.append(f"height     {v['h_m'] / IN_M:.4f} in")
    if "p_gauge_pa" in v:
        lines.append(f"pressure   {v['p_gauge_pa'] / PSI_PA:.2f} psig")
    if "valve_cmd" in v:
        lines.append(f"valve      {v['valve_cmd'] * 100:.1f} % open")
    if "late_us" in v:
        lines.append(f"lateness   {v['late_us']:.0f} us (max recent)")
    if "miss_min" in v:
        lines.append(
            f"loop       {v['miss_min']:.0f} missed periods, worst gap "
            f"{v.get('gap_us', 0) / 1e3:.1f} ms, p99 lateness {v.get('late99_us', 0):.0f} us, "
            f"p99 execution {v.get('exec99_us', 0):.0f} us (last minute)"
        )
    bad = [n for n, s in st.get("sensors", {}).items() if s["present"] and not s["healthy"]]
    lines.append(f"unhealthy  {', '.join(bad) if bad else 'none'}")
    for t in st.get("messages", [])[-5:]:
        lines.append(f"message    {t}")
    return "\n".join(lines)


def cmd_status(args: argparse.Namespace) -> int:
    c = _client(args)
    st = c.status()
    print(json.dumps(st, indent=2, default=str) if args.json else _fmt_status(st))
    return EXIT_OK


def cmd_watch(args: argparse.Namespace) -> int:
    c = _client(args)
    n = 0
    try:
        while args.count == 0 or n < args.count:
            st = c.status()
            sys.stdout.write("\x1b[2J\x1b[H" if sys.stdout.isatty() else "")
            print(time.strftime("%H:%M:%S"), "airspringd", args.config)
            print(_fmt_status(st), flush=True)
            n += 1
            time.sleep(args.interval)
    except KeyboardInterrupt:
        pass
    return EXIT_OK


def cmd_simple(args: argparse.Namespace) -> int:
    c = _client(args)
    op = args.op
    if op == "arm":
        ok, _, reason = c.arm()
    elif op == "disarm":
        ok, _, reason = c.disarm()
    elif op == "reset":
        ok, _, reason = c.reset()
    elif op == "mode":
        ok, _, reason = c.set_mode(args.mode)
        op = f"mode {args.mode}"
    elif op == "set-height":
        ok, _, reason = c.set_height(_length(args.height))
        op = f"set-height {args.height}"
    elif op == "exciter":
        ok, _, reason = c.exciter(args.action == "request")
        op = f"exciter {args.action}"
    elif op == "record":
        ok, _, reason = c.record(args.action == "start")
        op = f"record {args.action}"
    else:  # pragma: no cover - argparse restricts op
        raise AssertionError(op)
    return _result(ok, reason, op)


def cmd_step(args: argparse.Namespace) -> int:
    """One step, or a square wave of steps for identification (figure 10)."""
    c = _client(args)
    size = _length(args.size)
    if args.square is None:
        ok, _, reason = c.step(size)
        return _result(ok, reason, f"step {args.size}")
    half_period = float(args.square) / 2.0
    for k in range(args.cycles * 2):  # up by size, back down: a square wave about the start
        ok, _, reason = c.step(size if k % 2 == 0 else -size)
        if not ok:
            return _result(ok, reason, f"square-wave step {k}")
        time.sleep(half_period)
    return _result(True, "", f"square wave {args.size}, {args.cycles} cycles of {args.square} s")


def cmd_sim(args: argparse.Namespace) -> int:
    """Fault injection into the daemon's embedded simulator (config/sim.yaml only)."""
    c = _client(args)
    if args.what == "fault":
        value = 0.0
        if args.value is not None:
            from sim_plant.faults import FAULTS

            unit = FAULTS.get(args.name)
            if unit is None:
                raise ConfigError("<argument>", "value", f"fault {args.name} takes no value")
            try:
                value = parse_quantity(args.value, unit)
            except QuantityError as exc:
                raise ConfigError("<argument>", "value", str(exc), found=args.value) from exc
        ok, _, reason = c.sim_fault(args.name, value, on=not args.clear)
        return _result(ok, reason, f"sim fault {args.name}{' clear' if args.clear else ''}")
    good = args.name_or_state in ("released", "clear")
    ok, _, reason = c.sim_input(args.name, good)
    return _result(ok, reason, f"sim input {args.name} {args.name_or_state}")


def cmd_params(args: argparse.Namespace) -> int:
    c = _client(args)
    if args.action == "list":
        for name, value in sorted(c.params_list().items()):
            print(f"{name:<16} {value}")
        return EXIT_OK
    if args.action == "get":
        print(f"{args.name} {c.param_get(args.name)}")
        return EXIT_OK
    ok, value, reason = c.param_set(args.name, float(args.value))
    return _result(ok, reason, f"{args.name} = {value}")


def add_parsers(sub: Any) -> None:
    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--config", default="config/sim.yaml", help="the daemon's config")
        p.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for answers")

    p = sub.add_parser("status", help="the daemon's state (table, or --json)")
    common(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_status)
    p = sub.add_parser("watch", help="a live, refreshing status view")
    common(p)
    p.add_argument("--interval", type=float, default=1.0)
    p.add_argument("--count", type=int, default=0, help="stop after N refreshes (0: never)")
    p.set_defaults(func=cmd_watch)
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
    p = sub.add_parser("step", help="step the height command, or --square PERIOD_S --cycles N")
    common(p)
    p.add_argument("size", help="e.g. '0.1 in'")
    p.add_argument("--square", default=None, help="period of a square wave, seconds")
    p.add_argument("--cycles", type=int, default=3)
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
    ssub = p.add_subparsers(dest="what", required=True)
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
    p.add_argument("action", choices=("list", "get", "set"))
    p.add_argument("name", nargs="?")
    p.add_argument("value", nargs="?")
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
