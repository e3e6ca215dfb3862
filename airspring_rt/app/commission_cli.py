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


def add_parser(sub: Any) -> None:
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


def add_parsers(sub: Any, common: Any) -> None:
    """``airspringctl commission …``, registered in :data:`airspring_rt.app.cli.SUBCOMMANDS`."""
    del common  # the rehearsal names its config positionally
    add_parser(sub)
