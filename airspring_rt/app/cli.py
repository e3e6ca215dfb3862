"""``airspringctl``: the operator's command line.

Exit status: 0 success; 1 a check or command said no (a design check failed, a scenario's
expectations failed, the daemon refused); 2 bad input (arguments, names, values, configuration
or scenario file: one line naming what was wrong and what is allowed); 3 the daemon is
unreachable. No command prints a traceback (``AIRSPRING_DEBUG=1`` shows one for a bug).

The config: ``--config FILE`` (before or after the subcommand), else ``AIRSPRING_CONFIG``,
else ``/etc/airspring-rt/stand.yaml`` where it exists (an installed stand), else the
repository's ``config/sim.yaml`` (found from the installed package, so the current directory
does not matter). Display units: ``--units
us|si``, else ``AIRSPRING_UNITS``, else the config's ``display_units``.

Subcommands register through :data:`SUBCOMMANDS` (each ``(module, function)`` adds its
parsers), so a new one is one line.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
from pathlib import Path
from typing import Any

from airspring_rt.app.ctl_ops import seconds_0_1_to_60
from airspring_rt.errors import AirspringError, ConfigError

EXIT_OK = 0
EXIT_REFUSED = 1
EXIT_BAD_INPUT = 2

REPO_CONFIG = Path(__file__).resolve().parents[2] / "config" / "sim.yaml"
STAND_CONFIG = Path("/etc/airspring-rt/stand.yaml")
CONFIG_ENV = "AIRSPRING_CONFIG"


def default_config() -> Path:
    """The config when neither --config nor AIRSPRING_CONFIG names one: the stand's own
    (``/etc/airspring-rt/stand.yaml``, written by ``make install``) where it exists — an
    installed stand also carries the repository's ``config/sim.yaml``, which must not shadow
    it — else the repository's embedded simulator."""
    return STAND_CONFIG if STAND_CONFIG.is_file() else REPO_CONFIG


def config_path(args: argparse.Namespace) -> Path:
    given = getattr(args, "config", None)
    if given:
        return Path(given)
    env = os.environ.get(CONFIG_ENV, "").strip()
    return Path(env) if env else default_config()


def load_selected_config(args: argparse.Namespace) -> Any:
    """The selected stand config (cached on ``args``). A bad one raises ConfigError."""
    cached = getattr(args, "_cfg", None)
    if cached is not None:
        return cached
    from airspring_rt.app.config_loader import load_config

    path = config_path(args)
    if not path.is_file():
        how = (
            "--config"
            if getattr(args, "config", None)
            else (CONFIG_ENV if os.environ.get(CONFIG_ENV, "").strip() else "the default config")
        )
        raise ConfigError(str(path), "", f"no such file (named by {how})")  # fmt: skip
    cfg = load_config(path)
    args._cfg = cfg
    return cfg


class Parser(argparse.ArgumentParser):
    """argparse, but a mistake is ONE line on stderr and exit 2 (no usage block)."""

    def error(self, message: str) -> Any:
        self.exit(2, f"{self.prog}: {message} (see `{self.prog} --help`)\n")


def common_options(p: argparse.ArgumentParser, *, top: bool = False) -> None:
    """--config, --units, --timeout: accepted before and after the subcommand."""
    dflt = (lambda v: v) if top else (lambda v: argparse.SUPPRESS)
    p.add_argument(
        "--config",
        default=dflt(None),
        help=f"stand config (YAML); default ${CONFIG_ENV}, else {REPO_CONFIG}",
    )
    p.add_argument(
        "--units",
        choices=("us", "si"),
        default=dflt(None),
        help="display units (default $AIRSPRING_UNITS, else the config's)",
    )
    p.add_argument("--timeout", type=seconds_0_1_to_60, default=dflt(2.0),
                   help="seconds to wait for the daemon (0.1 .. 60)")  # fmt: skip


def _cmd_design(args: argparse.Namespace) -> int:
    from airspring_rt.app.design import design_checks, design_json, operating_table, render_text

    if args.config_positional is not None:
        if getattr(args, "config", None) and args.config != args.config_positional:
            raise ConfigError(args.config_positional, "", "two configs given; use --config only")
        args.config = args.config_positional
    cfg = load_selected_config(args)
    rows = operating_table(cfg)
    checks = design_checks(cfg)
    if args.json:
        print(json.dumps(design_json(rows, checks, cfg), indent=2))
    else:
        print(render_text(cfg, rows, checks))
    return EXIT_OK if all(c.ok for c in checks) else EXIT_REFUSED


def _cmd_scenario_run(args: argparse.Namespace) -> int:
    from airspring_rt.app.scenario_cli import run_scenario_command

    return run_scenario_command(
        Path(args.file), Path(args.out), quiet=bool(args.quiet), units=getattr(args, "units", None)
    )


def _cmd_report(args: argparse.Namespace) -> int:
    from airspring_rt.app.ctl_ops import BadInputError
    from airspring_rt.app.report import BadRecordingError, report_command

    try:
        return report_command(
            [Path(p) for p in args.path], plot=not args.no_plot, as_json=bool(args.json),
            units=getattr(args, "units", None),
        )  # fmt: skip
    except BadRecordingError as exc:  # a path that is not a recording: a bad argument
        raise BadInputError(str(exc)) from exc


def _cmd_recover(args: argparse.Namespace) -> int:
    """Rewrite a crashed (or complete) MCAP file into a complete, indexed copy."""
    from drivers.recorder import recover

    src = Path(args.src)
    dst = Path(args.dst) if args.dst else src.with_name(f"{src.stem}.recovered{src.suffix}")
    try:
        if not src.is_file():
            raise FileNotFoundError(f"{src}: no such file (or not a regular file)")
        count = recover(src, dst)
    except Exception as exc:
        reason = " ".join(str(exc).split()) or type(exc).__name__
        print(f"airspringctl recover: {reason}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"{dst}: {count} messages recovered from {src}")
    return EXIT_OK


def _offline_parsers(sub: Any, common: Any) -> None:
    d = sub.add_parser("design", help="operating points and design checks of a stand config")
    common(d)
    d.add_argument("config_positional", nargs="?", default=None, metavar="CONFIG",
                   help="stand config (same as --config)")  # fmt: skip
    d.add_argument("--json", action="store_true", help="machine-readable output (SI units)")
    d.set_defaults(func=_cmd_design)

    s = sub.add_parser("scenario", help="rehearse a test on the simulated plant")
    ssub = s.add_subparsers(dest="scenario_command", required=True)
    sr = ssub.add_parser("run", help="run a scenario file in lockstep virtual time")
    common(sr)
    sr.add_argument("file", help="scenario YAML")
    sr.add_argument(
        "--out", required=True, help="output directory (summary.json, run.mcap, plot.png)"
    )
    sr.add_argument("--quiet", action="store_true", help="print only the summary path")
    sr.set_defaults(func=_cmd_scenario_run)

    r = sub.add_parser("report", help="metrics and plot of a run directory or MCAP file")
    common(r)
    r.add_argument("path", nargs="+", help="run directories, .mcap files or a directory of them")
    r.add_argument("--no-plot", action="store_true", help="do not redraw plot.png")
    r.add_argument("--json", action="store_true", help="machine-readable output")
    r.set_defaults(func=_cmd_report)

    rc = sub.add_parser(
        "recover", help="rewrite a crashed MCAP file (no summary) into a complete, indexed copy"
    )
    common(rc)
    rc.add_argument("src", help="MCAP file, e.g. one left by a killed daemon")
    rc.add_argument("dst", nargs="?", default=None, help="output (default SRC.recovered.mcap)")
    rc.set_defaults(func=_cmd_recover)


#: (module, function): each adds its subcommands with ``function(sub, common)``.
SUBCOMMANDS: list[tuple[str, str]] = [
    ("airspring_rt.app.cli", "_offline_parsers"),
    ("airspring_rt.app.ctl_ops", "add_parsers"),
    ("airspring_rt.app.commission_cli", "add_parsers"),
]


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="airspringctl", description=__doc__.split("\n\n")[0])
    common_options(p, top=True)
    sub = p.add_subparsers(dest="command", required=True, parser_class=Parser)
    for module, func in SUBCOMMANDS:
        getattr(importlib.import_module(module), func)(sub, common_options)
    return p


def main(argv: list[str] | None = None) -> int:
    from airspring_rt.app.ctl_ops import BadInputError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if getattr(args, "func", None) is not None and args.func.__module__.endswith("ctl_ops"):
            from airspring_rt.app.ctl_ops import run_op

            return run_op(args)
        code: int = args.func(args)
    except (ConfigError, BadInputError) as exc:
        print(f"airspringctl: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except AirspringError as exc:
        print(f"airspringctl: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_REFUSED
    except BrokenPipeError:
        return EXIT_OK
    except KeyboardInterrupt:
        print("airspringctl: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug: one line, never a traceback (unless asked for)
        if os.environ.get("AIRSPRING_DEBUG"):
            raise
        print(f"airspringctl: internal error: {type(exc).__name__}: {exc} "
              "(AIRSPRING_DEBUG=1 shows the traceback)", file=sys.stderr)  # fmt: skip
        return EXIT_REFUSED
    return code


if __name__ == "__main__":
    sys.exit(main())
