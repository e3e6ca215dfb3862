"""``airspringctl``: the operator's command line.

Exit status: 0 success; 1 a check or command said no (a design check failed, a scenario's
assertions failed); 2 bad input (arguments, configuration or scenario file).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from airspring_rt.errors import AirspringError, ConfigError

EXIT_OK = 0
EXIT_REFUSED = 1
EXIT_BAD_INPUT = 2

DEFAULT_CONFIG = "config/sim.yaml"


def _cmd_design(args: argparse.Namespace) -> int:
    from airspring_rt.app.config_loader import load_config
    from airspring_rt.app.design import design_checks, design_json, operating_table, render_text

    cfg = load_config(args.config)
    rows = operating_table(cfg)
    checks = design_checks(cfg)
    if args.json:
        print(json.dumps(design_json(rows, checks, cfg), indent=2))
    else:
        print(render_text(cfg, rows, checks))
    return EXIT_OK if all(c.ok for c in checks) else EXIT_REFUSED


def _cmd_scenario_run(args: argparse.Namespace) -> int:
    from airspring_rt.app.scenario_cli import run_scenario_command

    return run_scenario_command(Path(args.file), Path(args.out), quiet=bool(args.quiet))


def _cmd_report(args: argparse.Namespace) -> int:
    from airspring_rt.app.report import report_command

    return report_command(Path(args.path), plot=not args.no_plot, as_json=bool(args.json))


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


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="airspringctl", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)

    d = sub.add_parser("design", help="operating points and design checks of a stand config")
    d.add_argument("config", nargs="?", default=DEFAULT_CONFIG, help="stand config (YAML)")
    d.add_argument("--json", action="store_true", help="machine-readable output (SI units)")
    d.set_defaults(func=_cmd_design)

    s = sub.add_parser("scenario", help="rehearse a test on the simulated plant")
    ssub = s.add_subparsers(dest="scenario_command", required=True)
    sr = ssub.add_parser("run", help="run a scenario file in lockstep virtual time")
    sr.add_argument("file", help="scenario YAML")
    sr.add_argument(
        "--out", required=True, help="output directory (summary.json, run.mcap, plot.png)"
    )
    sr.add_argument("--quiet", action="store_true", help="print only the summary path")
    sr.set_defaults(func=_cmd_scenario_run)

    r = sub.add_parser("report", help="metrics and plot of a run directory or MCAP file")
    r.add_argument("path", help="run directory or .mcap file")
    r.add_argument("--no-plot", action="store_true", help="do not redraw plot.png")
    r.add_argument("--json", action="store_true", help="machine-readable output")
    r.set_defaults(func=_cmd_report)

    rc = sub.add_parser(
        "recover", help="rewrite a crashed MCAP file (no summary) into a complete, indexed copy"
    )
    rc.add_argument("src", help="MCAP file, e.g. one left by a killed daemon")
    rc.add_argument("dst", nargs="?", default=None, help="output (default SRC.recovered.mcap)")
    rc.set_defaults(func=_cmd_recover)

    from airspring_rt.app.ctl_ops import add_parsers

    add_parsers(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if getattr(args, "func", None) is not None and args.func.__module__.endswith("ctl_ops"):
            from airspring_rt.app.ctl_ops import run_op

            return run_op(args)
        code: int = args.func(args)
    except ConfigError as exc:
        print(f"airspringctl: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except AirspringError as exc:
        print(f"airspringctl: {exc}", file=sys.stderr)
        return EXIT_REFUSED
    except BrokenPipeError:
        return EXIT_OK
    return code


if __name__ == "__main__":
    sys.exit(main())
