"""``airspringctl commission``: commissioning a stand (the paper's TESTS as programmes).

``airspringctl commission rehearse [CONFIG] --out DIR [--perturb SEED --spread 0.15]``
runs the whole commissioning in lockstep against the simulated stand of CONFIG (its
``sim.true_plant``; ``--perturb`` draws one, every identified constant off by up to ±spread)
and writes into DIR: ``stand.yaml`` (the stand config the rehearsal ran, with its true plant),
``calibrated.yaml`` (the overlay: ``base: stand.yaml``, identified values with unit,
uncertainty, test and time; never applied automatically), ``report.md`` with figure-7…10
analogues (PNG), ``summary.json`` and ``commissioning.mcap`` (the raw data of every test).

Exit status: 0 every programme completed and the calibrated step meets the design targets;
1 a programme was aborted or refused, or the targets are missed; 2 bad input.

``airspringctl commission build --from DIR [DIR ...] --out OUT [--stand CONFIG] [--after DIR
...] [--recording MCAP ...]`` does the
same for a live stand (:mod:`airspring_rt.app.commission_build`): it reads the daemon's
programme results (each DIR a result directory or one holding them, e.g.
``RECORD_DIR/programmes``), identifies over the last completed result of each programme
together, and writes ``calibrated.yaml`` (``base:`` the stand's config), ``report.md`` with
its figures, ``summary.json`` and ``results/`` (a copy of every result used). Exit status 0
an overlay written from completed programmes only; 1 a result used was aborted, or no
overlay (with ``--after DIR``: also the overlay's steps miss a design target); 2 bad input
(a missing directory, no results, configs that disagree). ``--after DIR`` takes the
``step_type0``/``step_type1`` results run with the overlay loaded and reports them against the
stand config's (the figure-10 table and figure); ``--recording`` cuts each programme's span
out of the daemon's recordings into ``commissioning.mcap``.

On the running daemon (the live stand, or the embedded simulator of ``config/sim.yaml``),
one programme at a time (:mod:`airspring_rt.app.programme_host`):

``airspringctl commission run NAME [--weight W] [--size S] [--decay S] [--weights W ...]
[--rate R --duration S] [--out DIR] [--no-follow]`` starts it (refused, with the reason,
when its preconditions fail), shows its progress until it ends (Ctrl-C aborts it) and,
with ``--out``, writes its result;
``commission abort``; ``commission input VALUE`` answers its prompt (e.g. a weight);
``commission result --out DIR`` writes the last programme's ``summary.json`` (fits, config
values, status: done or aborted and why), ``traces.json`` (the raw data) and ``NAME.png``.
Exit status 0 done, 1 refused or aborted, 2 bad input, 3 daemon unreachable.
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
from typing import Any

EXIT_OK = 0
EXIT_REFUSED = 1
EXIT_BAD_INPUT = 2


def _stand_file(config: Path, out: Path, overrides: dict[str, str] | None) -> Path:
    """``out/stand.yaml``: ``base:`` the given config, plus the drawn true plant."""
    rel = os.path.relpath(config.resolve(), out.resolve())
    lines = [
        "# The stand config this commissioning rehearsal ran (generated).",
        f"base: {rel}",
    ]
    if overrides:
        from airspring_rt.app.config_loader import load_config

        sim = load_config(config).sim
        assert sim is not None
        lines += [
            "sim:",
            f'  initial_weight: "{sim.initial_weight_n / 4.4482216152605:.0f} lb"',
            f"  start: {sim.start}",
            f'  max_step: "{sim.max_step_s * 1e3:g} ms"',
            f"  seed: {sim.seed}",
            "  true_plant:               # the simulated stand's true constants (not the config)",
        ]
        lines += [f'    {k}: "{v}"' for k, v in overrides.items()]
    path = out / "stand.yaml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def rehearse_command(args: argparse.Namespace) -> int:
    from airspring_rt.app.commission import rehearse, write_outputs
    from airspring_rt.app.config_loader import load_config
    from airspring_rt.config import LB_N
    from sim_plant.true_plant import perturbed_overrides

    config = Path(args.config)
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"airspringctl commission: --out {out}: {exc.strerror or exc}")
        return EXIT_BAD_INPUT
    overrides = None
    if args.perturb is not None:
        if not 0.0 <= args.spread < 1.0:
            print(f"airspringctl commission: --spread {args.spread} must lie in 0 .. 1")
            return EXIT_BAD_INPUT
        overrides = perturbed_overrides(load_config(config), args.perturb, args.spread)
    stand = _stand_file(config, out, overrides)
    cfg = load_config(stand)
    if cfg.sim is None:
        print(f"airspringctl commission: {config}: a rehearsal needs a sim section")
        return EXIT_BAD_INPUT
    v = cfg.vehicle
    weight_n = args.weight * LB_N
    if not (math.isfinite(weight_n) and v.weight_min_n <= weight_n <= v.weight_max_n):
        print(
            f"airspringctl commission: --weight {args.weight:g} lb outside the stand's "
            f"vehicle.weight_min .. weight_max ({v.weight_min_n / LB_N:.0f} .. "
            f"{v.weight_max_n / LB_N:.0f} lb)"
        )
        return EXIT_BAD_INPUT
    reh = rehearse(cfg, out, weight_n=weight_n)
    report = write_outputs(reh, out)
    print(report.read_text(encoding="utf-8") if not args.quiet else str(report))
    failed = [p.name for p in reh.programmes.values() if p.status != "done"]
    ok = not failed and reh.after is not None and all(reh.after.meets().values())
    return EXIT_OK if ok else EXIT_REFUSED


def build_command(args: argparse.Namespace) -> int:
    from airspring_rt.app.commission_build import BuildError, build

    try:
        reh, used = build([Path(d) for d in args.from_dirs], Path(args.out),
                          Path(args.stand) if args.stand else None,
                          [Path(d) for d in args.after or []],
                          [Path(d) for d in args.recording or []])  # fmt: skip
    except BuildError as exc:
        print(f"airspringctl commission build: {exc}")
        return EXIT_BAD_INPUT
    report = Path(args.out) / "report.md"
    print(report.read_text(encoding="utf-8") if not args.quiet else str(report))
    if reh.overlay_path is not None:
        print(f"overlay: {reh.overlay_path} (not applied: load it with airspringd --config)")
    not_done = [r.name for r in used if r.status != "done"]
    ok = reh.calibrated is not None and not not_done
    if args.after:  # the calibration checked: the steps with the overlay meet the targets
        ok = ok and reh.after is not None and all(reh.after.meets().values())
    return EXIT_OK if ok else EXIT_REFUSED


def add_parser(sub: Any, common: Any = None) -> None:
    c = sub.add_parser("commission", help="commission a stand: the paper's TESTS as programmes")
    csub = c.add_subparsers(dest="commission_command", required=True)
    r = csub.add_parser(
        "rehearse", help="the whole commissioning in lockstep against the simulated stand"
    )
    r.add_argument("config", nargs="?", default="config/sim.yaml", help="stand config (YAML)")
    r.add_argument("--out", required=True, help="output directory")
    r.add_argument(
        "--perturb", type=int, default=None, metavar="SEED",
        help="draw a true plant off the config by up to ±spread (seeded)",
    )  # fmt: skip
    r.add_argument("--spread", type=float, default=0.15, help="with --perturb (default 0.15)")
    r.add_argument(
        "--weight", type=float, default=41_500.0, help="commissioning weight, lb (41500)"
    )
    r.add_argument("--quiet", action="store_true", help="print only the report's path")
    r.set_defaults(func=rehearse_command)
    b = csub.add_parser(
        "build", help="the overlay, gains and report from the daemon's programme results"
    )
    b.add_argument("--from", dest="from_dirs", nargs="+", required=True, metavar="DIR",
                   help="result directories, or directories holding them "
                   "(RECORD_DIR/programmes)")  # fmt: skip
    b.add_argument("--out", required=True, help="output directory")
    b.add_argument("--stand", default=None, metavar="CONFIG",
                   help="the stand's config (default: the one the results name)")  # fmt: skip
    b.add_argument("--after", nargs="+", default=None, metavar="DIR",
                   help="step_type0/step_type1 results run with the overlay loaded")  # fmt: skip
    b.add_argument("--recording", nargs="+", default=None, metavar="MCAP",
                   help="the daemon's recordings (files or RECORD_DIR): each programme's "
                   "span into commissioning.mcap")  # fmt: skip
    b.add_argument("--quiet", action="store_true", help="print only the report's path")
    b.set_defaults(func=build_command)
    if common is not None:
        add_live_parsers(csub, common)


# -- the daemon's programmes ------------------------------------------------------------------

#: ``commission run`` options -> the programme argument (p3..p7 position) they fill
_RUN_OPTIONS = {"weight_n": 0, "amplitude_m": 1, "size_m": 1, "step_m": 1, "from_m": 1,
                "decay_s": 2, "to_m": 2, "rate_n_s": 0, "duration_s": 1}  # fmt: skip


def _weight(text: str, what: str) -> float:
    """A weight: a force ('184.6 kN') or, as the paper writes it, a mass ('41500 lb')."""
    from airspring_rt.app.ctl_ops import BadInputError
    from airspring_rt.app.units import QuantityError, parse_quantity

    try:
        return parse_quantity(text, "N", weight=True)
    except QuantityError as exc:
        raise BadInputError(f"{what}: cannot use {text!r}: {exc}; write e.g. '41500 lb'") from exc


def _rate(text: str, what: str) -> float:
    """A drain rate: '300 lb/s' (as the paper writes it) or '1334 N/s'."""
    from airspring_rt.app.ctl_ops import BadInputError
    from airspring_rt.app.units import QuantityError, parse_quantity

    try:
        return parse_quantity(text, "N/s", weight=True)
    except QuantityError as exc:
        raise BadInputError(f"{what}: cannot use {text!r}: {exc}; write e.g. '300 lb/s'") from exc


def _programme_args(name: str, args: argparse.Namespace, d: Any) -> list[float]:
    from airspring_rt.app.ctl_ops import BadInputError, quantity
    from airspring_rt.app.programme_host import ARGUMENTS

    out = [0.0] * 5
    meaning = ARGUMENTS[name]
    if name == "effective_area":
        ws = args.weights or []
        if not 3 <= len(ws) <= 5:
            raise BadInputError("commission run effective_area: give 3 to 5 --weights")
        for i, w in enumerate(ws):
            out[i] = _weight(w, "--weights")
        return out
    given = {
        ("weight_n",): (args.weight, "N", "--weight"),
        ("amplitude_m", "size_m", "step_m"): (args.size, "m", "--size"),
        ("decay_s",): (args.decay, "s", "--decay"),
        ("from_m",): (args.from_height, "m", "--from-height"),
        ("to_m",): (args.to_height, "m", "--to-height"),
        ("rate_n_s",): (args.rate, "N/s", "--rate"),
        ("duration_s",): (args.duration, "s", "--duration"),
    }
    for keys, (text, unit, opt) in given.items():
        if text is None:
            continue
        slot = next((i for i, m in enumerate(meaning) if m.split(" ")[0] in keys), None)
        if slot is None:
            raise BadInputError(f"commission run {name}: takes no {opt}")
        if unit == "N/s":  # a drain rate: a weight (or mass) per second
            out[slot] = _rate(text, opt)
        else:
            out[slot] = _weight(text, opt) if unit == "N" else quantity(text, unit, opt, d)
    return out


def _live(fn: Any) -> Any:
    """Run ``fn`` as an operator command (daemon unreachable: exit 3)."""

    def run(args: argparse.Namespace) -> int:
        from airspring_rt.app.ctl_ops import run_op

        args.func = fn
        return run_op(args)

    return run


def cmd_run(args: argparse.Namespace) -> int:
    from airspring_rt.app.ctl_ops import _client, _display, _result, follow_programme

    c = _client(args)
    d = _display(args, c.cfg)
    p = _programme_args(args.name, args, d)
    ok, _, reason = c.programme("start", args.name, p)
    if not ok or args.no_follow:
        return _result(ok, reason, f"commission run {args.name}")
    print(f"{args.name}: started; Ctrl-C aborts it", flush=True)
    code = follow_programme(c, args.name)
    if args.out is not None:
        code = max(code, _write_result(c, Path(args.out), args.timeout))
    return code


def cmd_abort(args: argparse.Namespace) -> int:
    from airspring_rt.app.ctl_ops import _client, _result

    ok, _, reason = _client(args).programme("abort")
    return _result(ok, reason, "commission abort")


def cmd_input(args: argparse.Namespace) -> int:
    from airspring_rt.app.ctl_ops import _client, _display, _result, quantity

    c = _client(args)
    if args.unit == "N":
        v = _weight(args.value, "commission input")
    else:
        v = quantity(args.value, args.unit, "commission input", _display(args, c.cfg))
    ok, _, reason = c.programme("input", args=[v])
    return _result(ok, reason, "commission input")


def cmd_result(args: argparse.Namespace) -> int:
    from airspring_rt.app.ctl_ops import _client

    return _write_result(_client(args), Path(args.out), args.timeout)


def _write_result(c: Any, out: Path, timeout_s: float) -> int:
    """The last programme's result into ``out``: summary.json, traces.json, NAME.png."""
    import json
    import shutil
    import time

    from airspring_rt.app.ctl_ops import EXIT_BAD_INPUT, _full_status

    deadline = time.monotonic() + max(30.0, timeout_s)
    while True:
        res = (_full_status(c).get("programme") or {}).get("result")
        if res is None:
            print("commission result: no programme has ended since the daemon started")
            return EXIT_REFUSED
        if res.get("state") != "fitting" or time.monotonic() > deadline:
            break
        time.sleep(0.5)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"airspringctl commission: --out {out}: {exc.strerror or exc}")
        return EXIT_BAD_INPUT
    src = Path(res["dir"]) if res.get("dir") else None
    if src is not None and (src / "summary.json").is_file():  # the daemon runs on this host
        for f in ("summary.json", "traces.json"):
            shutil.copyfile(src / f, out / f)
    else:
        (out / "summary.json").write_text(json.dumps(res, indent=2) + "\n", encoding="utf-8")
    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    fig = (
        _figure(summary, out / "traces.json", out, c.cfg)
        if (out / "traces.json").is_file()
        else None
    )
    print(f"{res['programme']}: {res['status']}{': ' + res['reason'] if res.get('reason') else ''}")
    for k, v in (summary.get("fits") or {}).items():
        cfg_v = v.get("config")
        vs = f" (config {cfg_v:.6g}, {100 * (v['value'] / cfg_v - 1):+.2f} %)" if cfg_v else ""
        meets = ""
        if "meets" in v:
            meets = f" [{v['target']}: {'yes' if v['meets'] else 'NO'}]"
        print(f"  {k} = {v['value']:.6g} ± {v['u95']:.2g} {v['unit']}{vs}{meets}")
    for k, why in (summary.get("fit_caveats") or {}).items():
        print(f"  note, {k}: {why}")
    for k, why in (summary.get("fit_failures") or {}).items():
        print(f"  not fitted, {k}: {why}")
    print(f"written: {out / 'summary.json'}" + (f", {fig}" if fig else ""))
    return EXIT_OK if res["status"] == "done" else EXIT_REFUSED


def _figure(summary: dict[str, Any], traces_path: Path, out: Path, cfg: Any) -> Path | None:
    """Height and spring pressure of every recorded stretch, the fits in the title."""
    import json

    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:  # the optional [plot] extra
        return None
    from airspring_rt.config import IN_M

    traces = json.loads(traces_path.read_text(encoding="utf-8"))
    psi = 6894.757293168
    fig, ax = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    t0 = summary.get("start_t_s") or 0.0
    h0 = cfg.spring.design_height_m
    for tr in traces:
        c = tr["cols"]
        t = [x - t0 for x in c["t_s"]]
        ax[0].plot(t, [(h - h0) / IN_M if h is not None else None for h in c["height_m"]],
                   lw=0.7, label=f"{tr['tag']}: h − H")  # fmt: skip
        ax[0].plot(t, [(h - h0) / IN_M for h in c["height_command_m"]], lw=0.5, ls="--",
                   label=f"{tr['tag']}: command")  # fmt: skip
        ax[1].plot(t, [p / psi if p is not None else None for p in c["pressure_gauge_pa"]],
                   lw=0.7, label=tr["tag"])  # fmt: skip
    ax[0].set_ylabel("height relative to H [in]")
    ax[1].set_ylabel("spring pressure [psig]")
    ax[1].set_xlabel("time since the programme started [s]")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(loc="upper right", fontsize=7)
    fits_text = "; ".join(f"{k} {v['value']:.4g} ± {v['u95']:.2g} {v['unit']}"
                          for k, v in (summary.get("fits") or {}).items())  # fmt: skip
    fig.suptitle(f"{summary.get('title', summary.get('programme'))}: {summary.get('status')}\n"
                 f"{fits_text}", fontsize=9)  # fmt: skip
    fig.tight_layout()
    path = out / f"{summary.get('programme')}.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def add_live_parsers(csub: Any, common: Any) -> None:
    from drivers.mavlink_link import PROGRAMME_NAMES

    r = csub.add_parser("run", help="run one programme on the daemon (the live stand)")
    common(r)
    r.add_argument("name", choices=PROGRAMME_NAMES)
    r.add_argument("--weight", default=None, help="vehicle weight, e.g. '41500 lb' (else asked)")
    r.add_argument("--size", default=None, help="bounce amplitude / step size, e.g. '0.06 in'")
    r.add_argument("--decay", default=None, help="sealed_bounce: free decay recorded, e.g. '20 s'")
    r.add_argument("--from-height", default=None, help="bleed_nozzle: start above H ('0 in')")
    r.add_argument("--to-height", default=None, help="bleed_nozzle: end below H ('0.22 in')")
    r.add_argument("--weights", nargs="+", default=None, help="effective_area: 3..5 weights")
    r.add_argument("--rate", default=None, help="effective_area_drain: drain rate ('300 lb/s')")
    r.add_argument("--duration", default=None, help="effective_area_drain: recorded ('15 s')")
    r.add_argument("--out", default=None, help="write the result here when it ends")
    r.add_argument("--no-follow", action="store_true", help="start it and return")
    r.set_defaults(func=_live(cmd_run))
    a = csub.add_parser("abort", help="abort the daemon's programme (partial data kept)")
    common(a)
    a.set_defaults(func=_live(cmd_abort))
    i = csub.add_parser("input", help="answer the programme's prompt, e.g. '41500 lb'")
    common(i)
    i.add_argument("value")
    i.add_argument("--unit", default="N", help="SI unit of the answer (N for a weight)")
    i.set_defaults(func=_live(cmd_input))
    o = csub.add_parser("result", help="write the last programme's result (JSON, figure)")
    common(o)
    o.add_argument("--out", required=True, help="output directory")
    o.set_defaults(func=_live(cmd_result))


def add_parsers(sub: Any, common: Any) -> None:
    """``airspringctl commission …``, registered in :data:`airspring_rt.app.cli.SUBCOMMANDS`."""
    add_parser(sub, common)
